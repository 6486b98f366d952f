//! The output path of `flexarm run` on the built-in default scenario
//! (3 links x 8 elements, 10 s at 1 ms: 10 001 rows of 32 numbers per
//! condition), the responses computed beforehand.
//!
//! - `csv_10s/<condition>`: the rows formatted as CSV (shortest round-trip
//!   numbers) into a sink, in chunks of 512 samples as `run` streams
//!   them (its `STREAM_CHUNK`). The whole default `run` writes both, one
//!   per thread; it must end within 30 ms.

use criterion::{criterion_group, criterion_main, Criterion};
use flexarm::export::stream::CsvStream;
use flexarm::model::BoundaryCondition;
use std::hint::black_box;

fn csv(c: &mut Criterion) {
    let s = flexarm::config::builtin();
    let mut g = c.benchmark_group("csv_10s");
    for bc in BoundaryCondition::BOTH {
        let mut engine = flexarm::engine::build(&s, bc).unwrap();
        let chunks: Vec<_> = (0..s.samples())
            .step_by(512)
            .map(|done| engine.run(512.min(s.samples() - done)).unwrap())
            .collect();
        g.bench_function(bc.name(), |b| {
            b.iter(|| {
                let mut w = CsvStream::new(std::io::sink(), &chunks[0]).unwrap();
                for chunk in &chunks {
                    w.push(chunk).unwrap();
                }
                black_box(w.finish().unwrap());
            });
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = csv
}
criterion_main!(benches);
