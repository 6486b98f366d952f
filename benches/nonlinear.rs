//! Nonlinear (floating-frame) model benchmark: a 10 s commanded move of the
//! default 3-link arm (configs/nonlinear-move.toml: 8 elements per link,
//! 1 ms steps and samples, PD servos in pinned-free), both boundary
//! conditions. Target: < 50 ms for the 10 s (200x faster than real time).

use criterion::{criterion_group, criterion_main, Criterion};
use flexarm::model::BoundaryCondition;
use flexarm::nonlinear::{Move, NonlinearSim, Options, Profile, Servo};
use flexarm::sim::Excitation;
use std::hint::black_box;

fn sims() -> Vec<NonlinearSim> {
    let s = flexarm::config::Scenario::builtin();
    let servo = vec![
        Servo { kp: 30.0, kd: 3.0 },
        Servo { kp: 7.0, kd: 0.8 },
        Servo { kp: 1.0, kd: 0.1 },
    ];
    let options = Options { servo, stiffening: true };
    let mv = |joint, to| Move { joint, from: 0.0, to, start: 0.0, duration: 2.0, profile: Profile::Cycloidal };
    let moves = [mv(0, 1.0), mv(1, -0.8), mv(2, 0.6)];
    BoundaryCondition::BOTH
        .iter()
        .map(|&bc| NonlinearSim::new(&s.arm, bc, &options, &moves, Excitation::None, 1e-3).unwrap())
        .collect()
}

fn nonlinear(c: &mut Criterion) {
    let sims = sims();
    let mut g = c.benchmark_group("nonlinear_move_10s");
    for sim in &sims {
        g.bench_function(sim.bc().name(), |b| b.iter(|| black_box(sim.run(10_001).unwrap())));
    }
    g.bench_function("both_parallel", |b| {
        b.iter(|| {
            std::thread::scope(|scope| {
                let h: Vec<_> = sims.iter().map(|s| scope.spawn(move || s.run(10_001).unwrap())).collect();
                h.into_iter().map(|h| black_box(h.join().unwrap().len())).sum::<usize>()
            })
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = nonlinear
}
criterion_main!(benches);
