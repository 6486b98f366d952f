//! Control design against closed forms and against itself: the Riccati
//! equations' scalar and double-integrator solutions, the residuals on the
//! arm's design model, the discrete design tending to the continuous one
//! as the period shrinks, estimator-controller duality, and the errors.

use flexarm_core::control::{self, riccati, ControlError, DesignModel, Weights};
use flexarm_core::model::BoundaryCondition;
use flexarm_core::scenario::Scenario;
use flexarm_core::sim::Simulator;
use nalgebra::{dmatrix, DMatrix};

fn m1(v: f64) -> DMatrix<f64> {
    DMatrix::from_element(1, 1, v)
}

/// The scalar CARE `2 a x − b² x² / r + q = 0`: `x = r (a + √(a² + b² q / r)) / b²`,
/// over unstable, marginal and stable `a` and twelve decades of scale.
/// Tolerance 1e-13 relative: the closed form's own round-off is a few ulps,
/// the doubling's relative accuracy about 1e-15 per pass.
#[test]
fn scalar_care_matches_its_closed_form() {
    for a in [-3.0, -1e-3, 0.0, 1e-3, 2.0] {
        for scale in [1e-6, 1e-2, 1.0, 1e3, 1e6] {
            let (b, q, r) = (0.7 * scale, 2.0, 0.3);
            let x = riccati::care(&m1(a), &m1(b), &m1(q), &m1(r)).unwrap()[(0, 0)];
            // Written without cancellation: q / (√D − a) for a < 0.
            let root = (a * a + b * b * q / r).sqrt();
            let want = if a >= 0.0 {
                r * (a + root) / (b * b)
            } else {
                q / (root - a)
            };
            assert!(
                (x - want).abs() <= 1e-13 * want,
                "a {a} scale {scale}: {x} vs {want}"
            );
        }
    }
}

/// The scalar DARE `x = a² x − a² b² x² / (r + b² x) + q`, i.e.
/// `b² x² + (r(1 − a²) − q b²) x − q r = 0`, positive root.
#[test]
fn scalar_dare_matches_its_closed_form() {
    for a in [-1.5, -0.5, 0.0, 0.999, 1.0, 1.2] {
        for b in [1e-3, 0.1, 1.0, 30.0] {
            let (q, r) = (0.5, 2.0);
            let x = riccati::dare(&m1(a), &m1(b), &m1(q), &m1(r)).unwrap()[(0, 0)];
            let p = r * (1.0 - a * a) - q * b * b;
            // The root without cancellation: 2 q r / (−p + √(p² + 4 b² q r)) or its conjugate.
            let disc = (p * p + 4.0 * b * b * q * r).sqrt();
            let want = if p <= 0.0 {
                (-p + disc) / (2.0 * b * b)
            } else {
                2.0 * q * r / (p + disc)
            };
            assert!((x - want).abs() <= 1e-12 * want, "a {a} b {b}: {x} vs {want}");
        }
    }
}

/// The double integrator with `Q = I`, `R = 1`: `X = [[√3, 1], [1, √3]]`,
/// `K = [1, √3]`, poles `(−√3 ± i)/2`.
#[test]
fn double_integrator_lqr() {
    let a = dmatrix![0.0, 1.0; 0.0, 0.0];
    let b = dmatrix![0.0; 1.0];
    let d = control::lqr(&a, &b, &DMatrix::identity(2, 2), &m1(1.0)).unwrap();
    let s3 = 3f64.sqrt();
    let want = dmatrix![s3, 1.0; 1.0, s3];
    assert!((&d.riccati - want).amax() < 1e-14, "{}", d.riccati);
    assert!((d.gain[(0, 0)] - 1.0).abs() < 1e-14 && (d.gain[(0, 1)] - s3).abs() < 1e-14);
    for (re, im) in &d.poles {
        assert!(
            (re + s3 / 2.0).abs() < 1e-14 && (im.abs() - 0.5).abs() < 1e-14,
            "{re} {im}"
        );
    }
}

/// The lab arm's design model up to 500 Hz (the Nyquist frequency of
/// its 1 ms sample interval).
fn design_model(elements: usize, bc: BoundaryCondition) -> DesignModel {
    let s = Scenario::lab();
    let arm = s.arm.with_elements(elements).unwrap();
    DesignModel::of(&Simulator::new(&arm, bc, s.sample_interval).unwrap()).up_to(500.0)
}

/// On the lab arm's design model (every mode, 102 to 136 states with
/// frequencies from 0 to 18 kHz, and up to 500 Hz), both Riccati equations are solved to a relative
/// residual of 1e-13 (round-off of the residual's own products at these
/// norms is about 1e-15), and the closed loops are stable.
#[test]
fn the_arm_design_model_solves_to_round_off() {
    for elements in [8, 64] {
        for bc in [BoundaryCondition::PinnedFree, BoundaryCondition::ClampedFree] {
            let s = Scenario::lab();
            let arm = s.arm.with_elements(elements).unwrap();
            let all = DesignModel::of(&Simulator::new(&arm, bc, s.sample_interval).unwrap());
            for m in [all.clone(), all.up_to(500.0)] {
                let (q, r) = m.weights(&Weights::default());
                let (a, b) = (&m.ss.a, &m.ss.b);
                let x = riccati::care(a, b, &q, &r).unwrap();
                let res = riccati::care_residual(a, b, &q, &r, &x);
                assert!(res < 1e-13, "{elements} el {bc}: CARE residual {res}");
                let d = control::lqr(a, b, &q, &r).unwrap();
                assert!(d.poles.iter().all(|p| p.0 < 0.0));
                let (ad, bd) = control::zoh(a, b, 1e-3);
                let xd = riccati::dare(&ad, &bd, &q, &r).unwrap();
                let res = riccati::dare_residual(&ad, &bd, &q, &r, &xd);
                assert!(res < 1e-13, "{elements} el {bc}: DARE residual {res}");
                let dd = control::dlqr(&ad, &bd, &q, &r).unwrap();
                assert!(dd.poles.iter().all(|p| p.0.hypot(p.1) < 1.0));
            }
        }
    }
}

/// A discrete design at period `h` tends to the continuous one at rate
/// `O(h)` (the DARE with `Q h`, `R h` is the CARE's first-order
/// discretisation): the gap halves when `h` halves. This is the check that
/// the two solvers, built differently (the CARE through a Cayley
/// transform), solve the same problem.
#[test]
fn discrete_lqr_tends_to_continuous() {
    let m = design_model(8, BoundaryCondition::PinnedFree);
    let (q, r) = m.weights(&Weights::default());
    let (a, b) = (&m.ss.a, &m.ss.b);
    let kc = control::lqr(a, b, &q, &r).unwrap().gain;
    let gap = |h: f64| {
        let (ad, bd) = control::zoh(a, b, h);
        let kd = control::dlqr(&ad, &bd, &(&q * h), &(&r * h)).unwrap().gain;
        (kd - &kc).norm() / kc.norm()
    };
    // h = 1e-6 is 0.3 % of the highest mode's period (500 Hz): in the
    // asymptotic range (the gap is 0.07 at 1e-5, 0.0073 at 1e-6).
    let (g1, g2) = (gap(2e-6), gap(1e-6));
    assert!(g2 < 1e-2, "{g2}");
    assert!((g1 / g2 - 2.0).abs() < 0.1, "ratio {}", g1 / g2);
}

/// The Kalman filter is the LQR of the dual system: `L = K(Aᵀ, Cᵀ)ᵀ`.
#[test]
fn kalman_is_the_dual_lqr() {
    let m = design_model(8, BoundaryCondition::PinnedFree);
    let (a, b) = (&m.ss.a, &m.ss.b);
    let rows: Vec<usize> = ["theta1", "theta2", "theta3", "y3"]
        .iter()
        .map(|n| m.ss.outputs.iter().position(|o| o == n).unwrap())
        .collect();
    let c = DMatrix::from_fn(rows.len(), a.ncols(), |i, j| m.ss.c[(rows[i], j)]);
    let qn = DMatrix::identity(3, 3) * 1e-2;
    let rn = DMatrix::from_diagonal(&nalgebra::dvector![1e-6, 1e-6, 1e-6, 1e-4]);
    let w = b * &qn * b.transpose();
    let w = (&w + w.transpose()) * 0.5;
    let l = control::lqe(a, b, &c, &qn, &rn).unwrap();
    let k = control::lqr(&a.transpose(), &c.transpose(), &w, &rn).unwrap();
    assert!((&l.gain - k.gain.transpose()).amax() <= 1e-12 * l.gain.amax());
    assert!(l.poles.iter().all(|p| p.0 < 0.0));
    let (ad, bd) = control::zoh(a, b, 2e-3);
    let ld = control::dlqe(&ad, &bd, &c, &qn, &rn).unwrap();
    assert!(ld.poles.iter().all(|p| p.0.hypot(p.1) < 1.0));
}

#[test]
fn bad_problems_are_refused_by_name() {
    let a = dmatrix![1.0];
    let b = dmatrix![1.0];
    let e = control::lqr(&a, &b, &m1(1.0), &m1(0.0)).unwrap_err();
    assert_eq!(e, ControlError::NotPositiveDefinite("R"));
    let e = control::lqr(&a, &b, &m1(-1.0), &m1(1.0)).unwrap_err();
    assert_eq!(e, ControlError::NotPositiveSemidefinite("Q"));
    let e = control::lqr(&dmatrix![0.0, 1.0; 2.0, 0.0], &b, &m1(1.0), &m1(1.0)).unwrap_err();
    assert!(matches!(e, ControlError::Shape(_)), "{e}");
    // An unstable mode no input reaches is named by its eigenvalue (the
    // PBH test), continuous and discrete.
    let e = control::lqr(&a, &m1(0.0), &m1(1.0), &m1(1.0)).unwrap_err();
    assert!(
        matches!(e, ControlError::Unreachable(l) if l.re == 1.0 && !l.discrete),
        "{e}"
    );
    let e = control::dlqr(&m1(2.0), &m1(0.0), &m1(1.0), &m1(1.0)).unwrap_err();
    assert!(
        matches!(e, ControlError::Unreachable(l) if l.re == 2.0 && l.discrete),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("the inputs cannot move the mode at z = 2.000000"),
        "{e}"
    );
    // A stable mode no input reaches is no obstacle; an integrator (z = 1)
    // among them is, and is the one named.
    let a2 = dmatrix![1.0, 0.0; 0.0, 0.5];
    let e = control::dlqr(&a2, &dmatrix![0.0; 1.0], &DMatrix::identity(2, 2), &m1(1.0)).unwrap_err();
    assert!(matches!(e, ControlError::Unreachable(l) if l.re == 1.0), "{e}");
    assert!(control::dlqr(&a2, &dmatrix![1.0; 0.0], &DMatrix::identity(2, 2), &m1(1.0)).is_ok());
    // The estimator's dual: a sensor that does not see the integrator.
    let e = control::dlqe(
        &a2,
        &DMatrix::identity(2, 2),
        &dmatrix![0.0, 1.0],
        &DMatrix::identity(2, 2),
        &m1(1.0),
    )
    .unwrap_err();
    assert!(matches!(e, ControlError::Unobserved(l) if l.re == 1.0), "{e}");
    assert!(
        e.to_string()
            .contains("the sensors do not see the mode at z = 1.000000"),
        "{e}"
    );
    // A mode on the boundary that the weights leave out: an undamped
    // oscillator (z on the unit circle) with Q = 0 has no stabilising
    // solution however well the input reaches it.
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    let rot = dmatrix![c, s; -s, c];
    let e = control::dlqr(&rot, &dmatrix![0.0; 1.0], &DMatrix::zeros(2, 2), &m1(1.0)).unwrap_err();
    assert!(
        matches!(e, ControlError::Unweighted(l) if (l.re - c).abs() < 1e-12 && (l.im - s).abs() < 1e-12),
        "{e}"
    );
    let e = control::lqr(&a, &b, &m1(f64::NAN), &m1(1.0)).unwrap_err();
    assert_eq!(e, ControlError::NonFinite("Q"));
}
