//! The nonlinear model's step: the generalized-alpha coefficients on a
//! single oscillator (their spectral radius, order and dissipation), step
//! rejection on a hard moment, and the diagnosis of a run that cannot go on.

use flexarm_core::error::ModelError;
use flexarm_core::model::BoundaryCondition;
use flexarm_core::nonlinear::{Alpha, NonlinearSim, Options};
use flexarm_core::scenario::Scenario;
use flexarm_core::sim::Excitation;

/// One step of `x'' = -omega^2 q` by the [`Alpha`] updates (`h = 1`) from
/// `[q, v, x, p]` (the acceleration solved exactly: the residual is linear
/// in it).
fn one_step(alpha: &Alpha, omega_h: f64, [q, v, x, p]: [f64; 4]) -> [f64; 4] {
    let (h, w2) = (1.0, omega_h * omega_h);
    let residual = |x1: f64| x1 + w2 * alpha.position(q, v, p, alpha.pseudo(x1, x, p), h);
    let (r0, r1) = (residual(0.0), residual(1.0));
    let x1 = -r0 / (r1 - r0);
    let p1 = alpha.pseudo(x1, x, p);
    [
        alpha.position(q, v, p, p1, h),
        alpha.velocity(v, p, p1, h),
        x1,
        p1,
    ]
}

/// `steps` steps from `q = 1, v = 0` at rest acceleration: `(q, v)` after each.
fn oscillator(alpha: &Alpha, omega_h: f64, steps: usize) -> Vec<(f64, f64)> {
    let w2 = omega_h * omega_h;
    let mut z = [1.0, 0.0, -w2, -w2];
    (0..steps)
        .map(|_| {
            z = one_step(alpha, omega_h, z);
            (z[0], z[1])
        })
        .collect()
}

/// Spectral radius of the step's amplification matrix at `omega_h` (its
/// columns: one step from each unit state).
fn spectral_radius(alpha: &Alpha, omega_h: f64) -> f64 {
    let mut a = nalgebra::DMatrix::zeros(4, 4);
    for c in 0..4 {
        let mut e = [0.0; 4];
        e[c] = 1.0;
        for (r, v) in one_step(alpha, omega_h, e).iter().enumerate() {
            a[(r, c)] = *v;
        }
    }
    a.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

/// The amplitude `sqrt(q^2 + (v / omega)^2)` of an oscillator state.
fn amplitude((q, v): (f64, f64), omega: f64) -> f64 {
    (q * q + (v / omega).powi(2)).sqrt()
}

/// A mode far beyond the step (`omega h = 1e6`) loses the factor `rho` per
/// step: the spectral radius of the step's amplification matrix is `rho`
/// to 1e-3 for rho = 0, 0.5, 0.8, 0.9 and 1.
#[test]
fn unresolved_modes_lose_the_spectral_radius_per_step() {
    for rho in [0.0, 0.5, 0.8, 0.9, 1.0] {
        let measured = spectral_radius(&Alpha::new(rho), 1e6);
        assert!((measured - rho).abs() < 1e-3, "rho {rho}: measured {measured}");
    }
}

/// Second order: the phase error after one period halves twice when the
/// step halves (ratio 4 within 5 %), at rho 1 and 0.9. The dissipation of a
/// resolved mode is third order: at the default arm's first flexible mode
/// (10 Hz at 1 ms, omega h = 0.063) rho = 0.9 loses under 1e-5 of the
/// amplitude per period, and rho = 1 nothing (to 1e-12).
#[test]
fn resolved_modes_keep_phase_to_second_order_and_lose_little() {
    let phase_error = |alpha: &Alpha, n: usize| {
        let omega_h = std::f64::consts::TAU / n as f64;
        let (q, v) = oscillator(alpha, omega_h, n)[n - 1];
        (-v / omega_h).atan2(q).abs()
    };
    for rho in [1.0, 0.9] {
        let alpha = Alpha::new(rho);
        let (e1, e2) = (phase_error(&alpha, 50), phase_error(&alpha, 100));
        assert!((e1 / e2 - 4.0).abs() < 0.2, "rho {rho}: {e1:e} / {e2:e}");
    }
    let n = 100;
    let omega_h = std::f64::consts::TAU / n as f64;
    let loss = |rho: f64| 1.0 - amplitude(oscillator(&Alpha::new(rho), omega_h, n)[n - 1], omega_h);
    assert!(loss(1.0).abs() < 1e-12, "rho 1: {:e}", loss(1.0));
    let l9 = loss(0.9);
    assert!(l9 > 0.0 && l9 < 1e-5, "rho 0.9: {l9:e}");
}

/// The lab arm's joints flung apart at 30 rad/s from rest ([30, 0, -30]):
/// the very first step fails at 1 ms and is taken again in halves (so the
/// run goes on), and within a tenth of a second link 3 is bent beyond the
/// model's range (seen: 0.41 rad at t = 0.031 s, the first sample past 0.4 rad). The error says so, names
/// the link, and gives the time on the sample grid.
#[test]
fn a_hard_moment_costs_steps_and_a_lost_cause_is_named() {
    let arm = Scenario::lab().arm;
    let excitation = Excitation::InitialState {
        angles: [0.0; 3],
        velocities: [30.0, 0.0, -30.0],
    };
    let dt = 1e-3;
    let mut sim = NonlinearSim::new(
        &arm,
        BoundaryCondition::PinnedFree,
        &Options::default(),
        &[],
        excitation,
        dt,
    )
    .unwrap();
    let mut state = sim.initial_state().unwrap();
    let mut out = sim.response(200);
    let err = sim.advance(&mut state, 200, &mut out).unwrap_err();
    let count = sim.step_count(&state);
    assert!(count.rejected >= 1 && count.steps >= 2, "{count:?}");
    assert!(count.smallest_step_s < dt, "{count:?}");
    match &err {
        ModelError::DeflectionBeyondRange {
            link, slope, time, ..
        } => {
            assert_eq!(*link, 3, "{err}");
            assert!(*slope > flexarm_core::nonlinear::run::SLOPE_RANGE, "{err}");
            assert!(((time / dt) - (time / dt).round()).abs() < 1e-9, "{err}");
            assert!(*time > 0.01 && *time < 0.1, "{err}");
            assert!(out.len() >= 10, "samples before the failure are kept");
            let text = err.to_string();
            let when = format!("t = {} s", flexarm_core::error::seconds(*time));
            assert!(
                text.contains("link 3 bent beyond the range") && text.contains(&when),
                "{text}"
            );
        }
        other => panic!("expected a deflection beyond range, got: {other}"),
    }
}

/// A spectral radius outside 0..=1 is refused by the model itself.
#[test]
fn the_spectral_radius_is_checked() {
    let arm = Scenario::lab().arm;
    for rho in [-0.1, 1.5, f64::NAN] {
        let options = Options {
            spectral_radius: rho,
            ..Options::default()
        };
        let e = NonlinearSim::new(
            &arm,
            BoundaryCondition::PinnedFree,
            &options,
            &[],
            Excitation::None,
            1e-3,
        );
        assert!(matches!(e, Err(ModelError::OutOfRange { .. })), "{rho}: {e:?}");
    }
}
