//! The unit's cost against the engine's own (the default arm, 1 ms
//! samples, pinned-free and clamped-free):
//!
//! - `engine/<bc>`: 1000 samples of the engine one at a time, a new joint
//!   torque held before each (what a controller in the loop costs the
//!   engine).
//! - `unit/<bc>`: 1000 communication steps of 1 ms through the unit's
//!   instance, as an importer makes them: the torque inputs set, one step,
//!   every output read.
//!
//! Both are built outside the timing (per batch). Target: a unit step
//! within 2x of the engine's.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use flexarm_core::engine;
use flexarm_core::model::BoundaryCondition;
use flexarm_fmu::describe::Causality;
use flexarm_fmu::instance::Instance;
use std::hint::black_box;

const STEPS: usize = 1000;

fn steps(c: &mut Criterion) {
    let text = flexarm_setup::config::DEFAULT_SCENARIO;
    let s = flexarm_setup::config::parse(text, "default", &[]).unwrap();
    let dt = s.sample_interval;
    let mut g = c.benchmark_group("fmu_1000_steps");
    for bc in BoundaryCondition::BOTH {
        g.bench_function(format!("engine/{}", bc.name()), |b| {
            b.iter_batched(
                || engine::build(&s, bc).unwrap(),
                |mut e| {
                    let mut out = e.new_response(STEPS);
                    for k in 0..STEPS {
                        let u = 1e-3 * (k as f64 * dt).sin();
                        e.hold_torques(&[u, 0.0, -u]).unwrap();
                        e.advance(1, &mut out).unwrap();
                    }
                    black_box(out)
                },
                BatchSize::LargeInput,
            );
        });
        g.bench_function(format!("unit/{}", bc.name()), |b| {
            b.iter_batched(
                || {
                    let mut i = Instance::new(text, "default", bc, None).unwrap();
                    i.setup(0.0).unwrap();
                    i.enter_initialization().unwrap();
                    i.exit_initialization().unwrap();
                    i
                },
                |mut i| {
                    let inputs: Vec<u32> = i
                        .description
                        .of(Causality::Input)
                        .map(|(r, _)| r as u32)
                        .collect();
                    let outputs: Vec<u32> = i
                        .description
                        .of(Causality::Output)
                        .map(|(r, _)| r as u32)
                        .collect();
                    let mut y = vec![0.0; outputs.len()];
                    for k in 0..STEPS {
                        let u = 1e-3 * (k as f64 * dt).sin();
                        i.set_real(&inputs[..3], &[u, 0.0, -u]).unwrap();
                        i.step(k as f64 * dt, dt).unwrap();
                        i.get_real(&outputs, &mut y).unwrap();
                    }
                    black_box(y)
                },
                BatchSize::LargeInput,
            );
        });
    }
    g.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
