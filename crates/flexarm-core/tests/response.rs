#![allow(clippy::needless_range_loop)] // mode and joint numbers index several arrays at once
//! Time response: energy, damping, spectrum, and the two realisations.

mod common;
use common::*;
use flexarm_core::model::{BoundaryCondition, Damping, Payload, Structural};
use flexarm_core::signal;
use flexarm_core::sim::{Derivative, Excitation, Quantity, Simulator};
use nalgebra::DVector;

/// Damping off: the exact discretisation conserves total energy (the only
/// error is round-off, ~1e-16 per step) to 1e-9 over 10^5 samples, for both
/// boundary conditions of a 3-link arm with payload and motor masses.
#[test]
fn energy_is_conserved_without_damping() {
    let arm = three_link(6, undamped());
    for bc in BoundaryCondition::BOTH {
        let sim = Simulator::new(&arm, bc, 1e-3).unwrap();
        let r = sim
            .run(&Excitation::TipDeflection { amplitude: 0.02 }, 100_000)
            .unwrap();
        let e0 = r.energy[0];
        assert!(e0 > 0.0);
        let drift = energy_drift(&r.energy);
        assert!(drift < 1e-9, "{bc}: energy drift {drift:e}");
        // Not a frozen system: the last link's tip deflection swings through
        // most of its initial value (pinned-free oscillates about the offset
        // that the released shape leaves in the rigid modes).
        let w = r.signal(2, Quantity::ElasticDeflection, Derivative::Position);
        let range = w.iter().copied().fold(f64::MIN, f64::max) - w.iter().copied().fold(f64::MAX, f64::min);
        assert!(range > 0.5 * w[0].abs(), "{bc}: tip deflection range {range}");
    }
}

/// Released from the static tip-deflection shape, the initial energy is the
/// strain energy of that shape, F * delta / 2, for both conditions alike.
#[test]
fn initial_energy_is_the_static_strain_energy() {
    let arm = three_link(6, undamped());
    let p = Simulator::new(&arm, BoundaryCondition::PinnedFree, 1e-3).unwrap();
    let c = Simulator::new(&arm, BoundaryCondition::ClampedFree, 1e-3).unwrap();
    let ex = Excitation::TipDeflection { amplitude: 0.01 };
    let ep = p.run(&ex, 2).unwrap().energy[0];
    let ec = c.run(&ex, 2).unwrap().energy[0];
    assert!(rel(ep, ec) < 1e-10, "{ep} vs {ec}");
}

/// A mode-k initial shape in the clamped-free model decays at
/// zeta * omega_k: measured by the envelope log decrement to 1 %.
#[test]
fn decay_rate_of_each_mode_matches_its_damping_ratio() {
    let zeta = 0.02;
    let damping = Damping {
        enabled: true,
        structural: Structural::ModalRatio(zeta),
    };
    let arm = single_link(0.5, 12, 0.0, Payload::default(), damping);
    let sim = Simulator::new(&arm, BoundaryCondition::ClampedFree, 2e-4).unwrap();
    let n = sim.system.size();
    for mode in 0..3 {
        let omega = sim.basis.omega[mode];
        let shape = sim.basis.shapes.column(mode).into_owned();
        let mut q = DVector::zeros(n);
        q.rows_mut(1, n - 1).copy_from(&shape);
        let z = sim.state_from_physical(&q, &DVector::zeros(n), &DVector::zeros(1));
        let mut stepper = sim.start(&Excitation::None).unwrap();
        stepper.set_state(&sim, z);
        let periods = 40.0;
        let samples = (periods * std::f64::consts::TAU / omega / 2e-4) as usize;
        let mut r =
            flexarm_core::sim::Response::new(sim.bc(), flexarm_core::schema::Layout::joints(1), samples);
        stepper.advance(&sim, samples, &mut r).unwrap();
        let w = r.signal(0, Quantity::ElasticDeflection, Derivative::Position);
        let d = signal::decay(w, 2e-4).unwrap();
        assert!(
            rel(d.rate_per_s, zeta * omega) < 0.01,
            "mode {}: {} vs {}",
            mode + 1,
            d.rate_per_s,
            zeta * omega
        );
        // The modal report agrees exactly.
        assert!(rel(sim.modes()[mode].damping_ratio, zeta) < 1e-12);
    }
}

/// Free response: the dominant spectral peak of w_1 is the first flexible
/// natural frequency, within one bin.
#[test]
fn dominant_peak_of_w1_is_the_first_flexible_frequency() {
    let arm = single_link(0.5, 10, 2e-3, Payload::default(), Damping::default());
    for bc in BoundaryCondition::BOTH {
        let sim = Simulator::new(&arm, bc, 1e-3).unwrap();
        let r = sim
            .run(&Excitation::TipDeflection { amplitude: 0.01 }, 20_000)
            .unwrap();
        let w = r.signal(0, Quantity::ElasticDeflection, Derivative::Position);
        let s = signal::amplitude_spectrum(w, 1e-3).unwrap();
        let peak = s.peaks(1, 0.0)[0];
        let f1 = sim.modes().iter().find(|m| !m.rigid).unwrap().frequency_hz;
        assert!(
            (peak.frequency_hz - f1).abs() < s.resolution_hz,
            "{bc}: {peak:?} vs {f1}"
        );
    }
}

/// The modal realisation used for stepping and the physical state space
/// (x = [q; q']) are the same system: same eigenvalues, and the same
/// outputs when the physical model is stepped independently with the
/// matrix exponential of its own A.
#[test]
fn modal_and_physical_realisations_agree() {
    let arm = three_link(3, Damping::default());
    for bc in BoundaryCondition::BOTH {
        let sim = Simulator::new(&arm, bc, 1e-3).unwrap();
        let phys = sim.physical_state_space().unwrap();
        let mut ev_m: Vec<f64> = sim
            .realisation
            .a
            .complex_eigenvalues()
            .iter()
            .map(|l| l.norm())
            .collect();
        let mut ev_p: Vec<f64> = phys.a.complex_eigenvalues().iter().map(|l| l.norm()).collect();
        ev_m.sort_by(f64::total_cmp);
        ev_p.sort_by(f64::total_cmp);
        // Backward-stable bound: eigenvalues of the physical A (norm ~1e10
        // from the stiffest element modes, and non-normal) carry an absolute
        // error ~eps ||A|| and a relative one amplified by the eigenvector
        // condition; 1e-6 covers both. The time-domain check below is tighter.
        let floor = 100.0 * f64::EPSILON * phys.a.norm();
        for (a, b) in ev_m.iter().zip(&ev_p) {
            assert!((a - b).abs() < 1e-6 * a.abs() + floor, "{bc}: {a} vs {b}");
        }
        // Step the physical model with a torque step at joint 2.
        let ex = Excitation::TorquePulse {
            joint: 1,
            torque: 0.05,
            duration: 0.02,
        };
        let r = sim.run(&ex, 200).unwrap();
        let dt = 1e-3;
        let n = phys.a.nrows();
        let prop = flexarm_core::integrate::Propagator::new(&phys.a, &phys.b, dt);
        let mut z = DVector::zeros(n + 3);
        for k in 0..200 {
            let u = if k < 20 { 0.05 } else { 0.0 };
            z[n + 1] = u;
            let y = &phys.c * z.rows(0, n) + &phys.d * z.rows(n, 3);
            for (i, name) in phys.outputs.iter().enumerate() {
                let a = r.columns[i][k];
                let scale = r.columns[i].iter().map(|v| v.abs()).fold(1e-12, f64::max);
                assert!(
                    (a - y[i]).abs() < 1e-6 * scale,
                    "{bc} {name} sample {k}: {a} vs {}",
                    y[i]
                );
            }
            z = prop.step(&z);
        }
    }
}

/// Accelerations come from the equations of motion; they must agree with
/// the derivative of the velocity (central differences, O(dt^2)).
#[test]
fn accelerations_are_consistent_with_velocities() {
    let arm = three_link(4, Damping::default());
    for bc in BoundaryCondition::BOTH {
        let dt = 1e-5;
        let sim = Simulator::new(&arm, bc, dt).unwrap();
        let r = sim
            .run(&Excitation::TipDeflection { amplitude: 0.01 }, 2000)
            .unwrap();
        for j in 0..3 {
            for q in [
                Quantity::JointAngle,
                Quantity::ElasticDeflection,
                Quantity::AbsoluteDisplacement,
            ] {
                let v = r.signal(j, q, Derivative::Velocity);
                let a = r.signal(j, q, Derivative::Acceleration);
                let scale = a.iter().map(|x| x.abs()).fold(0.0, f64::max);
                if scale == 0.0 {
                    continue;
                }
                for k in [500, 1000, 1500] {
                    let fd = (v[k + 1] - v[k - 1]) / (2.0 * dt);
                    assert!(
                        (fd - a[k]).abs() < 2e-3 * scale,
                        "{bc} joint {} {q:?} sample {k}: {fd} vs {}",
                        j + 1,
                        a[k]
                    );
                }
            }
        }
    }
}

/// Clamped-free: the servos hold the joints during a free response, and
/// the servo torque balances the root bending moment.
#[test]
fn clamped_free_joints_stay_held_and_report_servo_torque() {
    let arm = three_link(6, Damping::default());
    let sim = Simulator::new(&arm, BoundaryCondition::ClampedFree, 1e-3).unwrap();
    let r = sim
        .run(&Excitation::TipDeflection { amplitude: 0.01 }, 2000)
        .unwrap();
    for j in 0..3 {
        assert!(signal::peak_abs(r.signal(j, Quantity::JointAngle, Derivative::Position)) == 0.0);
        assert!(
            signal::peak_abs(r.torque(j)) > 0.0,
            "joint {} servo torque",
            j + 1
        );
    }
    // At release, the static root moment of a tip force F on the cantilever
    // is F * L_total; the servo at joint 1 must supply it: torque1(0) = -F L.
    // F = k_tip * delta, k_tip from the static solution: energy = F delta / 2.
    let e0 = r.energy[0];
    let f = 2.0 * e0 / 0.01;
    let t0 = r.torque(0)[0];
    assert!(
        rel(t0.abs(), f * arm.length()) < 1e-6,
        "{t0} vs {}",
        f * arm.length()
    );
}

/// The damped eigenvalues from the secular equation (used by `modes`) equal
/// those of the dense state-matrix eigensolver. Tolerance 1e-6 relative: the
/// dense solver is backward stable (~1e-12 here), the secular roots carry
/// the cancellation of p_i(s) against the coupling term (~1e-8 seen).
#[test]
fn secular_damped_eigenvalues_match_the_dense_eigensolver() {
    let arms = [
        three_link(8, Damping::default()),
        three_link(
            4,
            Damping {
                enabled: true,
                structural: Structural::Rayleigh {
                    alpha: 0.1,
                    beta: 1e-5,
                },
            },
        ),
        single_link(0.5, 10, 2e-3, Payload::default(), Damping::default()),
    ];
    for (a, arm) in arms.iter().enumerate() {
        let mut arm = arm.clone();
        // Real hub friction on every joint.
        let joints: Vec<_> = arm
            .joints()
            .iter()
            .map(|j| flexarm_core::model::Joint {
                shaft_damping: 5e-3,
                ..*j
            })
            .collect();
        arm = flexarm_core::model::Arm::new(arm.links().to_vec(), joints, arm.payload, arm.damping).unwrap();
        let b = flexarm_core::modal::modal_basis(&flexarm_core::model::second_order(
            &arm,
            BoundaryCondition::PinnedFree,
        ))
        .unwrap();
        assert!(!b.is_diagonal());
        let dense = b.dense_eigenvalues().unwrap();
        let mut secular = b.secular_eigenvalues().expect("secular solve");
        secular.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
        for (d, s) in dense.iter().zip(&secular) {
            assert!((d - s).norm() < 1e-6 * d.norm(), "arm {a}: {d} vs {s}");
        }
    }
}

/// The decoupled-mode kernel (clamped-free, proportional damping) and the
/// dense propagator give the same samples: it is the same matrix with its
/// exact zeros skipped.
#[test]
fn decoupled_kernel_equals_dense_propagation() {
    let arm = three_link(5, Damping::default());
    let sim = Simulator::new(&arm, BoundaryCondition::ClampedFree, 1e-3).unwrap();
    assert!(sim.decoupled());
    let a = &sim.realisation.a;
    let b = &sim.realisation.b;
    let dense = flexarm_core::integrate::Propagator::new(a, b, 1e-3);
    let ex = Excitation::TorquePulse {
        joint: 0,
        torque: 0.2,
        duration: 0.05,
    };
    let r = sim.run(&ex, 300).unwrap();
    let mut z = sim.initial_state(&ex).unwrap();
    let nx = a.nrows();
    for k in 0..300 {
        z[nx] = if k < 50 { 0.2 } else { 0.0 };
        let y = &sim.realisation.c * z.rows(0, nx) + &sim.realisation.d * z.rows(nx, 3);
        for i in 0..y.len() {
            let scale = r.columns[i].iter().map(|v| v.abs()).fold(1e-300, f64::max);
            assert!(
                (r.columns[i][k] - y[i]).abs() <= 1e-12 * scale,
                "{} at {k}",
                r.names[i]
            );
        }
        z = dense.step(&z);
    }
    // Pinned-free with hub friction couples the modes: dense kernel.
    assert!(!Simulator::new(&arm, BoundaryCondition::PinnedFree, 1e-3)
        .unwrap()
        .decoupled());
}

/// Input signals reach the model through a zero-order hold at the sample
/// instants, added to each other: the engine driven by a sine on joint 2,
/// a PRBS on joint 1 and a chirp on joint 3 equals the physical state
/// space stepped by its own matrix exponential with the same held samples
/// (computed here from the formulas, not by the input module), to the
/// 1e-6 of the test above, on both conditions. Every mode is kept (no
/// static correction, which the physical model does not have).
#[test]
fn inputs_are_held_samples_added_to_the_model() {
    use flexarm_core::input::{prbs, Input, Waveform};
    use flexarm_core::scenario::Scenario;
    let mut scenario = Scenario::lab();
    scenario.arm = three_link(3, Damping::default());
    scenario.excitation = Excitation::None;
    scenario.solver.max_frequency_hz = Some(f64::INFINITY);
    let dt = scenario.sample_interval;
    let (f, f0, f1, sweep, bit) = (7.0, 1.0, 40.0, 0.25, 0.004);
    let input = |joint: usize, waveform: Waveform| Input {
        joint,
        start: 0.0,
        stop: f64::INFINITY,
        waveform,
    };
    scenario.inputs = vec![
        input(
            1,
            Waveform::Sine {
                amplitude: 0.02,
                frequency_hz: f,
                phase: 0.3,
            },
        ),
        input(
            0,
            Waveform::Prbs {
                amplitude: 0.05,
                bit_time: bit,
                order: 5,
            },
        ),
        Input {
            start: 0.05,
            ..input(
                2,
                Waveform::Chirp {
                    amplitude: 0.01,
                    f0_hz: f0,
                    f1_hz: f1,
                    duration: sweep,
                },
            )
        },
    ];
    let bits = prbs(5);
    let samples = 400;
    let held = |k: usize| -> [f64; 3] {
        let t = k as f64 * dt;
        let sine = 0.02 * (std::f64::consts::TAU * f * t + 0.3).sin();
        let b = bits[(k as f64 * dt / bit + 1e-9).floor() as usize % bits.len()];
        let tau = t - 0.05;
        let chirp = if (-1e-12..=sweep + 1e-12).contains(&tau) {
            0.01 * (std::f64::consts::TAU * (f0 * tau + (f1 - f0) * tau * tau / (2.0 * sweep))).sin()
        } else {
            0.0
        };
        [if b { 0.05 } else { -0.05 }, sine, chirp]
    };
    for bc in BoundaryCondition::BOTH {
        let mut engine = flexarm_core::engine::build(&scenario, bc).unwrap();
        let r = engine.run(samples).unwrap();
        let phys = engine.state_space().unwrap();
        let n = phys.a.nrows();
        let prop = flexarm_core::integrate::Propagator::new(&phys.a, &phys.b, dt);
        let mut z = DVector::zeros(n + 3);
        let mut moved = 0.0f64;
        for k in 0..samples {
            let u = held(k);
            for j in 0..3 {
                z[n + j] = u[j];
            }
            let y = &phys.c * z.rows(0, n) + &phys.d * z.rows(n, 3);
            for (i, name) in phys.outputs.iter().enumerate() {
                let a = r.columns[i][k];
                let scale = r.columns[i].iter().map(|v| v.abs()).fold(1e-12, f64::max);
                assert!(
                    (a - y[i]).abs() < 1e-6 * scale,
                    "{bc} {name} sample {k}: {a} vs {}",
                    y[i]
                );
            }
            moved = moved.max(y[0].abs());
            z = prop.step(&z);
        }
        assert!(moved > 1e-6, "{bc}: the inputs moved joint 1 by {moved} rad only");
        // The torque columns are the inputs on the free joints.
        if bc == BoundaryCondition::PinnedFree {
            for k in 0..samples {
                for j in 0..3 {
                    let tau = r.signal(j, Quantity::Torque, Derivative::Position)[k];
                    assert!(
                        (tau - held(k)[j]).abs() < 1e-15,
                        "joint {} sample {k}: {tau}",
                        j + 1
                    );
                }
            }
        }
    }
}

/// A strain gauge reads `(t/2) w''`. Released from the static shape of a
/// tip force `F` on a cantilever (clamped-free, one link), the curvature
/// is `F (L - x) / EI = 3 delta (L - x) / L^3` for a tip deflection
/// `delta`; the cubic Hermite elements hold that cubic field exactly, so
/// the reading at t = 0 equals it at any place and any mesh to round-off
/// (1e-9 relative, every mode kept so the released shape is whole). Then
/// its rate row is the derivative of its row: central differences of the
/// reading over the free vibration agree with the rate reading to O(dt^2)
/// (2e-3 of the peak rate at 10 us).
#[test]
fn a_strain_gauge_reads_the_beam_s_curvature() {
    use flexarm_core::scenario::Scenario;
    let (length, delta, half) = (0.5, 0.01, 0.0005);
    for elements in [1, 3, 8] {
        let mut s = Scenario::lab();
        s.arm = single_link(length, elements, 2.1e-3, Payload::default(), undamped());
        s.excitation = Excitation::TipDeflection { amplitude: delta };
        s.solver.max_frequency_hz = Some(f64::INFINITY);
        let mut e = flexarm_core::engine::build(&s, BoundaryCondition::ClampedFree).unwrap();
        let z = e.peek_state().unwrap();
        for x in [0.0, 0.1, 0.25, 0.37, 0.5] {
            let (row, _) = e.strain_rows(0, x, half).unwrap();
            let reading: f64 = row.iter().zip(&z).map(|(a, b)| a * b).sum();
            let exact = half * 3.0 * delta * (length - x) / length.powi(3);
            let scale = half * 3.0 * delta / length.powi(2);
            assert!(
                (reading - exact).abs() < 1e-9 * scale,
                "{elements} elements, x = {x}: {reading} vs {exact}"
            );
        }
        assert!(
            e.strain_rows(1, 0.0, half).is_err(),
            "a link the arm does not have"
        );
    }
    // The rate row against the reading's central differences.
    let mut s = Scenario::lab();
    s.arm = single_link(length, 6, 2.1e-3, Payload::default(), undamped());
    s.excitation = Excitation::TipDeflection { amplitude: delta };
    s.sample_interval = 1e-5;
    s.solver.max_frequency_hz = Some(2000.0);
    let mut e = flexarm_core::engine::build(&s, BoundaryCondition::PinnedFree).unwrap();
    let (strain, rate) = e.strain_rows(0, 0.1, half).unwrap();
    let dot = |row: &[f64], z: &[f64]| -> f64 { row.iter().zip(z).map(|(a, b)| a * b).sum() };
    let mut readings = Vec::new();
    let mut rates = Vec::new();
    let mut out = e.new_response(1);
    for _ in 0..3000 {
        let z = e.peek_state().unwrap();
        readings.push(dot(&strain, &z));
        rates.push(dot(&rate, &z));
        e.advance(1, &mut out).unwrap();
    }
    let peak = rates.iter().fold(0.0f64, |m, r| m.max(r.abs()));
    assert!(peak > 0.0);
    for k in (100..2900).step_by(97) {
        let fd = (readings[k + 1] - readings[k - 1]) / (2.0 * 1e-5);
        assert!(
            (fd - rates[k]).abs() < 2e-3 * peak,
            "sample {k}: {fd} vs {}",
            rates[k]
        );
    }
}
