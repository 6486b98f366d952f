//! Nonlinear (floating-frame) model benchmark: the 10 s commanded move of
//! configs/nonlinear-move.toml (the default 3-link arm, 8 elements per
//! link, 1 ms steps and samples, PD servos in pinned-free), both boundary
//! conditions. Target: < 50 ms for the 10 s (200x faster than real time).
//!
//! - `both_parallel`: `study::solve`, as `flexarm run` does it (the two
//!   conditions on two threads), including building and linearising.
//! - `both_parallel_run_only`: the two runs on two threads, without the
//!   linearised modes.
//! - `pinned-free`, `clamped-free`: one condition's run on one thread.
//! - `modes_both`: the linearisation (undamped and damped) of both.
//! - `nonlinear_mesh/run_both/E`: the same 10 s move at E elements per
//!   link, both conditions on two threads (the cost should grow about
//!   linearly in E).
//! - `large_deflection/run_both/F`: configs/large-deflection.toml (a steel
//!   strip swung to 21 % tip deflection, 16 elements, 3 s at 1 ms) split
//!   into F floating frames, both conditions on two threads.

use criterion::{criterion_group, criterion_main, Criterion};
use flexarm_core::model::BoundaryCondition;
use flexarm_core::nonlinear::NonlinearSim;
use flexarm_core::scenario::{ModelKind, Scenario};
use flexarm_core::study;
use std::hint::black_box;

fn scenario() -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/nonlinear-move.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let s = flexarm_setup::config::parse(&text, path, &[]).unwrap();
    assert_eq!(s.samples(), 10_001);
    s
}

/// `samples` samples of each of `sims`, each on its own thread.
fn run_both(sims: &[NonlinearSim], samples: usize) -> usize {
    std::thread::scope(|scope| {
        let h: Vec<_> = sims
            .iter()
            .map(|sim| scope.spawn(move || sim.run(samples).unwrap()))
            .collect();
        h.into_iter()
            .map(|h| black_box(h.join().unwrap().len()))
            .sum::<usize>()
    })
}

fn nonlinear(c: &mut Criterion) {
    let s = scenario();
    let mut g = c.benchmark_group("nonlinear_move_10s");
    g.bench_function("both_parallel", |b| {
        b.iter(|| black_box(study::solve(&s, &BoundaryCondition::BOTH).unwrap()));
    });
    // The floating-frame model itself, below the engine interface.
    let moves = &s.moves;
    let ModelKind::Nonlinear { options } = &s.model else {
        panic!("a nonlinear scenario")
    };
    let sims: Vec<_> = BoundaryCondition::BOTH
        .iter()
        .map(|&bc| NonlinearSim::new(&s.arm, bc, options, moves, s.excitation, s.sample_interval).unwrap())
        .collect();
    g.bench_function("both_parallel_run_only", |b| {
        b.iter(|| run_both(&sims, s.samples()));
    });
    for sim in &sims {
        g.bench_function(sim.bc().name(), |b| {
            b.iter(|| black_box(sim.run(s.samples()).unwrap()));
        });
    }
    g.bench_function("modes_both", |b| {
        b.iter(|| {
            sims.iter()
                .map(|s| black_box(s.modes().unwrap().len()))
                .sum::<usize>()
        });
    });
    g.finish();
    let mut g = c.benchmark_group("nonlinear_mesh");
    g.sample_size(10);
    for elements in [8, 16, 32, 64, 128, 200] {
        let arm = s.arm.with_elements(elements).unwrap();
        let sims: Vec<_> = BoundaryCondition::BOTH
            .iter()
            .map(|&bc| NonlinearSim::new(&arm, bc, options, moves, s.excitation, s.sample_interval).unwrap())
            .collect();
        g.bench_function(format!("run_both/{elements}"), |b| {
            b.iter(|| run_both(&sims, s.samples()));
        });
    }
    g.finish();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/large-deflection.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let strip = flexarm_setup::config::parse(&text, path, &[]).unwrap();
    let moves = &strip.moves;
    let ModelKind::Nonlinear { options } = &strip.model else {
        panic!("a nonlinear scenario")
    };
    let mut g = c.benchmark_group("large_deflection");
    g.sample_size(10);
    for frames in [1, 4, 16] {
        let options = flexarm_core::nonlinear::Options {
            frames_per_link: frames,
            ..options.clone()
        };
        let sims: Vec<_> = BoundaryCondition::BOTH
            .iter()
            .map(|&bc| {
                NonlinearSim::new(
                    &strip.arm,
                    bc,
                    &options,
                    moves,
                    strip.excitation,
                    strip.sample_interval,
                )
                .unwrap()
            })
            .collect();
        g.bench_function(format!("run_both/{frames}"), |b| {
            b.iter(|| run_both(&sims, strip.samples()));
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = nonlinear
}
criterion_main!(benches);
