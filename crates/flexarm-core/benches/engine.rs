//! Engine benchmarks on the built-in default scenario (configs/default.toml:
//! 3 links x 8 elements, 1 ms samples).
//!
//! - `modes`: both boundary-condition models built and analysed (natural
//!   frequencies, mode shapes, damped eigenvalues). Target < 2 ms.
//! - `run_10s_both`: both models built, discretised and run for 10 s at
//!   1 ms (10 001 samples of every output and the energy), in parallel, no
//!   file writing. Target < 20 ms.
//! - `fine_mesh/modes/E` and `fine_mesh/run/E`: the same two at `E`
//!   elements per link (8 to 200), as the command line does them (one
//!   thread per condition): both engines built (modes by the truncated
//!   basis, Lanczos above 150 free coordinates, damped eigenvalues on the
//!   retained modes), and a 10 s run of both conditions.
//!   `fine_mesh/modes_one_thread/E`: the two bases one after the other.
//!   Targets at 200: modes < 50 ms, run < 100 ms; cost no faster than
//!   linear in `E`.
//! - `locus_200`: the root locus of the servo condition over the default
//!   200 gains (every pole of every gain, both limits), kd as a damping
//!   ratio of 0.7. Target < 100 ms.
//! - `control/...`: LQR and Kalman designs (see [`control_design`]).
//! - `closed_loop/...`: 10 s with a controller in the loop (see [`closed_loop`]).

use criterion::{criterion_group, criterion_main, Criterion};
use flexarm_core::modal::modal_basis;
use flexarm_core::model::{second_order, BoundaryCondition};
use std::hint::black_box;

fn modes(c: &mut Criterion) {
    let s = flexarm_setup::config::builtin();
    c.bench_function("modes", |b| {
        b.iter(|| {
            for bc in BoundaryCondition::BOTH {
                let basis = modal_basis(&second_order(&s.arm, bc)).unwrap();
                black_box(basis.modes());
            }
        });
    });
}

fn run(c: &mut Criterion) {
    let s = flexarm_setup::config::builtin();
    assert_eq!(s.samples(), 10_001);
    c.bench_function("run_10s_both", |b| {
        b.iter(|| black_box(flexarm_core::study::solve(&s, &BoundaryCondition::BOTH).unwrap()));
    });
    let mut g = c.benchmark_group("run_10s_single_thread");
    for bc in BoundaryCondition::BOTH {
        g.bench_function(bc.name(), |b| {
            b.iter(|| {
                let sim = flexarm_core::sim::Simulator::new(&s.arm, bc, s.sample_interval).unwrap();
                black_box(sim.run(&s.excitation, s.samples()).unwrap())
            });
        });
    }
    g.finish();
}

/// One case of a sweep: both models built and analysed and run for 5 s,
/// sequentially (a sweep runs cases in parallel, one per core).
fn sweep_case(c: &mut Criterion) {
    let s = flexarm_setup::config::load(None, &["simulation.duration=5".to_string()]).unwrap();
    c.bench_function("sweep_case_5s", |b| {
        b.iter(|| black_box(flexarm_core::study::solve_with(&s, &BoundaryCondition::BOTH, false).unwrap()));
    });
}

fn locus(c: &mut Criterion) {
    let s = flexarm_setup::config::builtin();
    let gains = flexarm_core::locus::default_gains(&s.arm).unwrap();
    assert_eq!(gains.len(), 200);
    c.bench_function("locus_200", |b| {
        b.iter(|| {
            black_box(
                flexarm_core::locus::locus(
                    &s.arm,
                    &gains,
                    flexarm_core::locus::RateGain::DEFAULT,
                    s.solver.cutoff_hz(s.sample_interval),
                    &|| {},
                )
                .unwrap(),
            )
        });
    });
}

fn fine_mesh(c: &mut Criterion) {
    let mut g = c.benchmark_group("fine_mesh");
    g.sample_size(10);
    for e in [8usize, 32, 64, 128, 200] {
        let set: Vec<String> = (1..=3).map(|l| format!("link.{l}.elements={e}")).collect();
        let s = flexarm_setup::config::load(None, &set).unwrap();
        let cutoff = s.solver.cutoff_hz(s.sample_interval);
        // As `flexarm modes` does it: both engines built on their own
        // threads (modes, shapes, damped eigenvalues).
        g.bench_function(format!("modes/{e}"), |b| {
            b.iter(|| black_box(flexarm_core::study::engines(&s, &BoundaryCondition::BOTH).unwrap()));
        });
        // One thread: the two bases one after the other.
        g.bench_function(format!("modes_one_thread/{e}"), |b| {
            b.iter(|| {
                for bc in BoundaryCondition::BOTH {
                    let basis =
                        flexarm_core::modal::truncated_basis(&second_order(&s.arm, bc), cutoff).unwrap();
                    black_box(basis.modes());
                }
            });
        });
        g.bench_function(format!("run/{e}"), |b| {
            b.iter(|| black_box(flexarm_core::study::solve(&s, &BoundaryCondition::BOTH).unwrap()));
        });
    }
    g.finish();
}

/// The servo condition's modes as `flexarm modes --bc servo` finds them
/// (a spring and a rate gain on every joint: the basis by pinned-free's
/// modes and Jacobi's method, the poles of strongly coupled damping
/// assigned by their eigenvectors), from 8 to 200 elements per link.
fn servo_modes(c: &mut Criterion) {
    let mut g = c.benchmark_group("servo_modes");
    g.sample_size(10);
    for e in [8usize, 16, 64, 200] {
        let mut set: Vec<String> = (1..=3).map(|l| format!("link.{l}.elements={e}")).collect();
        for (j, (kp, kd)) in [(30.0, 0.5), (7.0, 0.1), (1.0, 0.02)].iter().enumerate() {
            set.push(format!("joint.{}.servo_kp={kp}", j + 1));
            set.push(format!("joint.{}.servo_kd={kd}", j + 1));
        }
        let s = flexarm_setup::config::load(None, &set).unwrap();
        let cutoff = s.solver.cutoff_hz(s.sample_interval);
        g.bench_function(format!("{e}"), |b| {
            b.iter(|| {
                let basis = flexarm_core::modal::truncated_basis(
                    &second_order(&s.arm, BoundaryCondition::Servo),
                    cutoff,
                )
                .unwrap();
                black_box(basis.modes())
            });
        });
    }
    g.finish();
}

/// `control/lqr/E`, `control/dlqr/E`, `control/lqe/E`: the LQR (continuous,
/// and discrete at 1 kHz) and the continuous Kalman filter (joint angles
/// and the tip) on the design model of the default arm at `E` elements
/// per link, the modes up to 500 Hz (28 states, the same at every mesh),
/// weights as `flexarm design` defaults. The model is built outside the
/// timing. Target at 200: an LQR design under 100 ms.
fn control_design(c: &mut Criterion) {
    use flexarm_core::control::{self, DesignModel, Weights};
    let mut g = c.benchmark_group("control");
    g.sample_size(20);
    for e in [8usize, 200] {
        let set: Vec<String> = (1..=3).map(|l| format!("link.{l}.elements={e}")).collect();
        let s = flexarm_setup::config::load(None, &set).unwrap();
        let sim = flexarm_core::sim::Simulator::new(&s.arm, BoundaryCondition::PinnedFree, s.sample_interval)
            .unwrap();
        let m = DesignModel::of(&sim).up_to(500.0);
        let (q, r) = m.weights(&Weights::default());
        let (a, b) = (&m.ss.a, &m.ss.b);
        g.bench_function(format!("lqr/{e}"), |bch| {
            bch.iter(|| black_box(control::lqr(a, b, &q, &r).unwrap()));
        });
        let (ad, bd) = control::zoh(a, b, 1e-3);
        g.bench_function(format!("dlqr/{e}"), |bch| {
            bch.iter(|| black_box(control::dlqr(&ad, &bd, &q, &r).unwrap()));
        });
        let rows: Vec<usize> = ["theta1", "theta2", "theta3", "y3"]
            .iter()
            .map(|n| m.ss.outputs.iter().position(|o| o == n).unwrap())
            .collect();
        let cm = nalgebra::DMatrix::from_fn(rows.len(), a.ncols(), |i, j| m.ss.c[(rows[i], j)]);
        let qn = nalgebra::DMatrix::identity(3, 3) * 1e-4;
        let rn = nalgebra::DMatrix::identity(4, 4) * 1e-6;
        g.bench_function(format!("lqe/{e}"), |bch| {
            bch.iter(|| black_box(control::lqe(a, b, &cm, &qn, &rn).unwrap()));
        });
    }
    g.finish();
}

/// `closed_loop/open` and `closed_loop/lqr`, `closed_loop/pd`: 10 s of
/// the default arm pinned-free, open and with a controller at 1 kHz in the
/// loop (sample by sample: the sensors read, the law, the hold), the
/// engine built outside the timing. Target: the loop at most 2x open.
fn closed_loop(c: &mut Criterion) {
    let mut g = c.benchmark_group("closed_loop");
    g.sample_size(20);
    for (name, set) in [
        ("open", vec![]),
        ("lqr", vec!["control.kind=lqr".to_string()]),
        (
            "pd",
            vec!["control.kind=pd".to_string(), "joint.1.servo_kp=30".to_string()],
        ),
    ] {
        let s = flexarm_setup::config::load(None, &set).unwrap();
        let samples = s.samples();
        g.bench_function(name, |b| {
            b.iter_batched(
                || flexarm_core::engine::build(&s, BoundaryCondition::PinnedFree).unwrap(),
                |mut e| black_box(e.run(samples).unwrap()),
                criterion::BatchSize::LargeInput,
            );
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = modes, run, sweep_case, locus, fine_mesh, servo_modes, control_design, closed_loop
}
criterion_main!(benches);
