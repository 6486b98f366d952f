#![allow(clippy::needless_range_loop)] // mode and joint numbers index several arrays at once
//! The servo condition: joints on PD servos of finite gain, between
//! pinned-free (no servo) and clamped-free (an infinitely stiff one).
//!
//! ```text
//!  (J)~kp~========== o      hub of inertia J on a torsional spring kp
//! ```
//!
//! - the single link against the spring-hub frequency equation
//!   (`flexarm_core::analytic::hub_spring_roots`) at five gains;
//! - `kp = kd = 0` is pinned-free;
//! - as `kp` grows the flexible frequencies tend to clamped-free's at the
//!   rate derived in docs/physics.md §9: `omega_c - omega(kp) = omega_c
//!   k_arm / (2 kp) + O(kp^-2)`, `k_arm = sum_j M_j^2 / omega_c^2`, `M_j`
//!   the torque of joint `j` in the mass-normalised clamped-free mode.

mod common;
use common::*;
use flexarm_core::analytic;
use flexarm_core::modal::{default_cutoff_hz, modal_basis, truncated_basis};
use flexarm_core::model::{second_order, Arm, BoundaryCondition, Damping, Payload, Servo};

fn flexible(arm: &Arm, bc: BoundaryCondition) -> Vec<f64> {
    let b = modal_basis(&second_order(arm, bc)).unwrap();
    b.omega[b.rigid..].to_vec()
}

fn with_gain(arm: &Arm, kp: f64, kd: f64) -> Arm {
    arm.with_servo(|_| Servo { kp, kd }).unwrap()
}

/// One link on a hub of inertia J held by a spring kp: the finite element
/// servo condition at 32 elements against the frequency equation, every
/// root below beta L = 6 (the servo mode and the first flexible ones, at
/// least two per gain), for kappa = kp L / EI from 1e-2 (nearly pinned) to
/// 1e4 (nearly clamped). The Hermite discretisation error of a mode is
/// about (beta h)^4 / 1440 (observed: 2.5e-6 at beta L = 7.85), below
/// 8e-7 for beta L < 6 at 32 elements, so 1e-6 tests the spring, not the
/// mesh.
#[test]
fn single_link_matches_the_spring_hub_equation() {
    let s = strip();
    let l: f64 = 0.6;
    let mu = 0.3;
    let j = mu * s.mass_per_length * l.powi(3);
    let arm = single_link(l, 32, j, Payload::default(), undamped());
    for kappa in [1e-2, 1e-1, 1.0, 10.0, 1e2, 1e4] {
        let kp = kappa * s.flexural_rigidity / l;
        let w = flexible(&with_gain(&arm, kp, 0.0), BoundaryCondition::Servo);
        assert_eq!(
            w.len(),
            modal_basis(&second_order(&arm, BoundaryCondition::PinnedFree))
                .unwrap()
                .len()
        );
        let roots: Vec<f64> = analytic::hub_spring_roots(mu, kappa, 4)
            .into_iter()
            .filter(|r| *r < 6.0)
            .collect();
        assert!(roots.len() >= 2, "kappa {kappa}: {roots:?}");
        for (k, root) in roots.iter().enumerate() {
            let exact = analytic::omega(*root, s.flexural_rigidity, s.mass_per_length, l);
            assert!(
                rel(w[k], exact) < 1e-6,
                "kappa {kappa} mode {}: {} vs {exact} ({:e})",
                k + 1,
                w[k],
                rel(w[k], exact)
            );
        }
    }
}

/// No gain is no servo: the same model as pinned-free, rigid modes and
/// all, to 1e-9 (the two are assembled identically; the tolerance leaves
/// room only for a differently ordered sum).
#[test]
fn zero_gain_is_pinned_free() {
    let arm = three_link(8, Damping::default());
    let servo = modal_basis(&second_order(
        &with_gain(&arm, 0.0, 0.0),
        BoundaryCondition::Servo,
    ))
    .unwrap();
    let pinned = modal_basis(&second_order(&arm, BoundaryCondition::PinnedFree)).unwrap();
    assert_eq!(servo.rigid, 3);
    for (a, b) in servo.omega.iter().zip(&pinned.omega) {
        assert!((a - b).abs() <= 1e-9 * b.max(1.0), "{a} vs {b}");
    }
    let (ms, mp) = (servo.modes(), pinned.modes());
    for (a, b) in ms.iter().zip(&mp) {
        assert!((a.damping_ratio - b.damping_ratio).abs() < 1e-9);
    }
}

/// `k_arm` of the first clamped-free mode of `arm`: the joint torques of the
/// mass-normalised mode, `M = (K phi - omega^2 M phi)` on the joint-angle
/// coordinates, summed as `sum M_j^2 / omega^2` (N m/rad).
fn arm_stiffness(arm: &Arm) -> (f64, f64) {
    let sys = second_order(arm, BoundaryCondition::ClampedFree);
    let b = modal_basis(&sys).unwrap();
    let p = sys.prescribed;
    let n = sys.size();
    let w = b.omega[0];
    let mut phi = nalgebra::DVector::zeros(n);
    phi.rows_mut(p, n - p).copy_from(&b.shapes.column(0));
    let reaction = &sys.stiffness_dense() * &phi - &sys.mass_dense() * &phi * (w * w);
    let k_arm: f64 = (0..p).map(|j| reaction[j] * reaction[j]).sum::<f64>() / (w * w);
    (w, k_arm)
}

/// The flexible frequency of the servo model nearest to `target`.
fn nearest(ws: &[f64], target: f64) -> f64 {
    *ws.iter()
        .min_by(|a, b| (*a - target).abs().total_cmp(&(*b - target).abs()))
        .unwrap()
}

/// The stiff limit, on the three-link arm with hub and hinge inertias,
/// a payload and no damping:
/// - at kp = 1e6 k_arm every one of the first four clamped-free frequencies
///   is matched by a servo frequency within 1e-6;
/// - the first one approaches from below at the derived rate: the scaled
///   error (omega_c - omega) / omega_c * kp / k_arm is 1/2, within 1 % at
///   kp = 1e3 and 1e4 k_arm (the O(kp^-2) term is 1e-3 of the first there),
///   and the error falls tenfold per decade of gain.
#[test]
fn stiff_servo_tends_to_clamped_free_at_the_derived_rate() {
    let arm = three_link(8, undamped());
    let (w1, k_arm) = arm_stiffness(&arm);
    let clamped = flexible(&arm, BoundaryCondition::ClampedFree);
    assert!((clamped[0] - w1).abs() < 1e-12 * w1);
    let servo = flexible(&with_gain(&arm, 1e6 * k_arm, 0.0), BoundaryCondition::Servo);
    for k in 0..4 {
        let w = nearest(&servo, clamped[k]);
        assert!(
            rel(w, clamped[k]) < 1e-6,
            "mode {}: {w} vs {} ({:e})",
            k + 1,
            clamped[k],
            rel(w, clamped[k])
        );
    }
    let scaled = |g: f64| {
        let w = nearest(
            &flexible(&with_gain(&arm, g * k_arm, 0.0), BoundaryCondition::Servo),
            w1,
        );
        assert!(w < w1, "a finite servo is softer than a clamp");
        (w1 - w) / w1 * g
    };
    let (s3, s4) = (scaled(1e3), scaled(1e4));
    for s in [s3, s4] {
        assert!((s - 0.5).abs() < 5e-3, "scaled error {s} (expected 1/2)");
    }
    let ratio = (s3 / 1e3) / (s4 / 1e4);
    assert!((ratio - 10.0).abs() < 0.1, "error ratio per decade {ratio}");
}

/// Energy with damping off and kd = 0: the servo spring is in the energy
/// form, so a tip release conserves it to round-off over 10 s.
#[test]
fn servo_energy_is_conserved_without_damping() {
    use flexarm_core::sim::{Excitation, Simulator};
    let arm = with_gain(&three_link(8, undamped()), 5.0, 0.0);
    let sim = Simulator::new(&arm, BoundaryCondition::Servo, 1e-3).unwrap();
    let r = sim
        .run(&Excitation::TipDeflection { amplitude: 0.01 }, 10_001)
        .unwrap();
    let e0 = r.energy[0];
    assert!(e0 > 0.0);
    let drift = energy_drift(&r.energy);
    assert!(drift < 1e-9, "energy drift {drift:e}");
    // The joints move (the servo is not a clamp) and come back (it is a spring).
    let th = r.signal(
        0,
        flexarm_core::sim::Quantity::JointAngle,
        flexarm_core::sim::Derivative::Position,
    );
    let peak = th.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(peak > 1e-5 && peak < 1.0, "joint 1 peak {peak}");
}

/// The servo torque output is the PD law: `tau = u - kp theta - kd theta'`.
#[test]
fn servo_torque_is_the_pd_law() {
    use flexarm_core::sim::{Derivative, Excitation, Quantity, Simulator};
    let (kp, kd) = (4.0, 0.3);
    let arm = with_gain(&three_link(8, Damping::default()), kp, kd);
    let sim = Simulator::new(&arm, BoundaryCondition::Servo, 1e-3).unwrap();
    let r = sim
        .run(
            &Excitation::TorquePulse {
                joint: 1,
                torque: 0.05,
                duration: 0.05,
            },
            2_000,
        )
        .unwrap();
    for j in 0..3 {
        let th = r.signal(j, Quantity::JointAngle, Derivative::Position);
        let om = r.signal(j, Quantity::JointAngle, Derivative::Velocity);
        let tau = r.torque(j);
        for k in [10, 40, 70, 500, 1999] {
            let u = if j == 1 && k < 50 { 0.05 } else { 0.0 };
            let expect = u - kp * th[k] - kd * om[k];
            assert!(
                (tau[k] - expect).abs() < 1e-12 * (1.0 + expect.abs()),
                "joint {j} sample {k}"
            );
        }
    }
}

/// The locus's prepared pencil (one mass factor for every gain) gives the
/// modes a full build of the servo model gives (the same eigenproblem,
/// reduced once rather than per gain): each `omega^2` to 1e-10 relative
/// plus the dense solver's own round-off, `1e-15 omega_max^2` absolute
/// (seen: 1.5e-8 relative on a 1 rad/s mode of this arm, whose stiffness
/// spectrum reaches 1.7e10 rad^2/s^2).
#[test]
fn gain_pencil_matches_a_full_build() {
    use flexarm_core::modal::GainPencil;
    let arm = three_link(8, Damping::default());
    let pencil = GainPencil::new(&second_order(&arm, BoundaryCondition::Servo)).unwrap();
    for (kp, kd) in [(0.0, 0.0), (0.3, 0.01), (40.0, 0.5), (1e4, 3.0)] {
        let servo = vec![Servo { kp, kd }; 3];
        let fast = pencil.basis(&servo);
        let full = modal_basis(&second_order(&with_gain(&arm, kp, kd), BoundaryCondition::Servo)).unwrap();
        assert_eq!(fast.rigid, full.rigid);
        let top = full.omega.last().unwrap().powi(2);
        for (a, b) in fast.omega.iter().zip(&full.omega) {
            assert!(
                (a * a - b * b).abs() <= 1e-10 * b * b + 1e-15 * top,
                "kp {kp}: {a} vs {b}"
            );
        }
        for (a, b) in fast.modes().iter().zip(&full.modes()) {
            let tol = 1e-6 + 1e-15 * top / (a.frequency_hz * std::f64::consts::TAU).powi(2).max(1.0);
            assert!(
                (a.damping_ratio - b.damping_ratio).abs() < tol,
                "kp {kp}: {a:?} vs {b:?}"
            );
        }
    }
}

/// Issue 26, defects 2 and 3: one link (L 0.5 m, EI 1/3 N m^2, m 0.157
/// kg/m) on a hub of inertia 2.1e-3 kg m^2, and on none, held by a spring
/// from `kappa = kp L / EI = 1e-9` (all but pinned-free) to `1e8` (all but
/// clamped-free), at 8 to 200 elements, with the engine's own basis (the
/// default cutoff of a 1 ms sample interval, 20 kHz: dense at the coarse
/// meshes, Lanczos and static correction at the fine ones):
///
/// - no error anywhere (hub inertia 0, `kappa = 1e-9`, 128 elements failed
///   to factor `K - sigma M` before);
/// - every retained frequency is above the continuum's
///   (`analytic::hub_spring_roots`, accurate to an ulp: checked against a
///   40-digit solve of the same equation) less 4 ulps, as a
///   consistent-mass Rayleigh-Ritz model must be (the soft mode came out
///   10 % low at `kappa = 1e-6`, the first flexible one 1e-5 low at 128
///   elements, from round-off of the stored `K`);
/// - the first four are within twice the Hermite element's error
///   estimate `(beta h)^4 / 1440` (module docs of `analytic`) plus 1e-13,
///   and where the error is above 1e-11 it falls by 13 to 19 times per
///   halving of `h` (the `h^4` rate, 16).
#[test]
fn servo_converges_from_above_from_soft_to_stiff_at_every_mesh() {
    let s = strip();
    let l = 0.5;
    for j in [2.1e-3, 0.0] {
        let mu = j / (s.mass_per_length * l * l * l);
        for kappa in [1e-9, 1e-6, 1e-3, 0.1, 1.0, 10.0, 1e3, 1e5, 1e8] {
            let kp = kappa * s.flexural_rigidity / l;
            let roots = analytic::hub_spring_roots(mu, kappa, 60);
            let exact: Vec<f64> = roots
                .iter()
                .map(|r| analytic::omega(*r, s.flexural_rigidity, s.mass_per_length, l))
                .collect();
            let mut previous: Option<Vec<f64>> = None;
            for n in [8usize, 16, 32, 64, 128, 200] {
                let arm = with_gain(&single_link(l, n, j, Payload::default(), undamped()), kp, 0.0);
                let sys = second_order(&arm, BoundaryCondition::Servo);
                let b = truncated_basis(&sys, default_cutoff_hz(1e-3))
                    .unwrap_or_else(|e| panic!("J {j} kappa {kappa:e} n {n}: {e}"));
                assert_eq!(b.rigid, 0);
                assert!(b.retained <= exact.len(), "{}", b.retained);
                let err: Vec<f64> = (0..b.retained).map(|k| b.omega[k] / exact[k] - 1.0).collect();
                for (k, e) in err.iter().enumerate() {
                    assert!(
                        *e >= -4.0 * f64::EPSILON,
                        "J {j} kappa {kappa:e} n {n} mode {}: {e:e} below",
                        k + 1
                    );
                }
                for k in 0..4 {
                    let bound = 2.0 * (roots[k] / n as f64).powi(4) / 1440.0 + 1e-13;
                    assert!(
                        err[k] <= bound,
                        "J {j} kappa {kappa:e} n {n} mode {}: {:e} above {bound:e}",
                        k + 1,
                        err[k]
                    );
                    if let Some(p) = &previous {
                        if err[k] > 1e-11 {
                            let rate = p[k] / err[k];
                            assert!(
                                (13.0..19.0).contains(&rate),
                                "J {j} kappa {kappa:e} n {n} mode {}: falls {rate}x",
                                k + 1
                            );
                        }
                    }
                }
                previous = (n * 2 <= 200).then(|| err[..4].to_vec());
            }
        }
    }
}
