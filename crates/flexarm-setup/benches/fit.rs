//! `flexarm fit`'s cost as a user meets it: the three-parameter fit of the
//! default arm (link 3's flexural rigidity, the damping ratio, the payload
//! mass, each 25 % to 30 % off) to 10 s of a hidden arm's clamped-free tip
//! response `y3` sampled every 1 ms (10 001 residuals), from the default
//! scenario. Target < 5 s on the 2-core machine. The number of simulations
//! is printed once (it does not change between iterations: the fit is
//! deterministic).
//!
//! `fit/one_simulation`: one residual evaluation (a scenario parsed, the
//! engine built, 10 s run and interpolated at the data's times), the unit
//! the fit's cost is made of.

use std::sync::atomic::AtomicBool;

use criterion::{criterion_group, criterion_main, Criterion};
use flexarm_core::model::BoundaryCondition;
use flexarm_setup::config;
use flexarm_setup::fit::{fit, Measured, Offset, Problem, Target};
use std::hint::black_box;

fn problem() -> Problem {
    let hidden = config::load(
        None,
        &[
            "link.3.flexural_rigidity=0.73".into(),
            "damping.ratio=0.013".into(),
            "payload.mass=0.064".into(),
        ],
    )
    .unwrap();
    let bc = BoundaryCondition::ClampedFree;
    let r = flexarm_core::engine::build(&hidden, bc)
        .unwrap()
        .run(hidden.samples())
        .unwrap();
    let y3 = r.names.iter().position(|n| n == "y3").unwrap();
    let data = Measured::new(
        "<hidden arm>".into(),
        &["t".into(), "y3".into()],
        r.time.clone(),
        vec![r.columns[y3].clone()],
    )
    .unwrap();
    Problem::new(
        config::DEFAULT_SCENARIO,
        config::DEFAULT_SOURCE,
        &[],
        bc,
        &[
            "link.3.flexural_rigidity".into(),
            "damping.ratio".into(),
            "payload.mass".into(),
        ],
        Target::Time {
            data,
            signals: vec!["y3".into()],
            offset: Offset::Given(0.0),
        },
    )
    .unwrap()
}

fn fits(c: &mut Criterion) {
    let p = problem();
    let once = fit(&p, &AtomicBool::new(false), &mut |_| {}).unwrap();
    eprintln!(
        "fit: {} simulations, {} iterations, estimates {:?}",
        once.evaluations,
        once.iterations,
        once.estimates.iter().map(|e| e.value).collect::<Vec<_>>()
    );
    let mut g = c.benchmark_group("fit");
    g.sample_size(10);
    g.bench_function("three_keys_10s_at_1ms", |b| {
        b.iter(|| black_box(fit(&p, &AtomicBool::new(false), &mut |_| {}).unwrap()));
    });
    g.bench_function("one_simulation", |b| {
        b.iter(|| black_box(p.residuals(&[0.6, 0.011, 0.05]).unwrap()));
    });
    g.finish();
}

criterion_group!(benches, fits);
criterion_main!(benches);
