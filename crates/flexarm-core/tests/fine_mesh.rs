//! Fine meshes: the lowest modes found by shift-invert Lanczos against the
//! exact continuum frequencies of the three-link chain, the truncated time
//! response (retained modes plus static correction) against the all-mode
//! one, and energy conservation in modal coordinates up to 200 elements
//! per link.

use flexarm_core::modal::truncated_basis;
use flexarm_core::model::second_order;
mod common;
use common::energy_drift;
use flexarm_core::model::{Arm, BoundaryCondition, Damping, Structural};
use flexarm_core::scenario::Scenario;
use flexarm_core::sim::{Excitation, Simulator};
use nalgebra::{DMatrix, RowDVector};

/// The continuum frequency determinant of a chain of uniform
/// Euler-Bernoulli links (docs/physics.md §10.5), written here
/// independently of the finite elements. Link `l` has
/// `y_l(x) = c1 e^{-b(L-x)} + c2 e^{-bx} + c3 cos bx + c4 sin bx`
/// (bounded on `[0, L]`, so no hyperbolic overflow), `b^4 = omega^2 m / EI`.
/// Conditions, from the stationary `1/2 int EI y''^2 - omega^2 (kinetic)`:
/// - joint 1: `y = 0`; pinned: `EI y'' = -omega^2 J_1 y'`; clamped: `y' = 0`;
/// - joint `j > 1` at the end of link `a`, start of link `b`: `y_a = y_b`;
///   shear `EI_b y_b''' - EI_a y_a''' = omega^2 m_j y`; pinned (a hinge):
///   `EI_a y_a'' = 0` and `EI_b y_b'' = -omega^2 J_j y_b'`; clamped (held):
///   `y_a' = y_b'` and `EI_a y_a'' - EI_b y_b'' = omega^2 J_j y'`;
/// - tip: `EI y''' = -omega^2 M y`, `EI y'' = omega^2 I y'` (payload).
struct Chain {
    /// `(length, EI, m)` per link.
    links: Vec<(f64, f64, f64)>,
    /// Rotor inertia acting on the slope outboard of each joint.
    rotor: Vec<f64>,
    /// Motor mass at each joint (joint 1's rests on the ground).
    mass: Vec<f64>,
    payload: (f64, f64),
}

impl Chain {
    fn of(arm: &Arm) -> Chain {
        Chain {
            links: arm
                .links()
                .iter()
                .map(|l| (l.length, l.section.flexural_rigidity, l.section.mass_per_length))
                .collect(),
            rotor: arm
                .joints()
                .iter()
                .map(flexarm_core::model::Joint::reflected_inertia)
                .collect(),
            mass: arm.joints().iter().map(|j| j.mass).collect(),
            payload: arm.payload.effective(),
        }
    }

    /// Rows `[y, y', y'', y''']` over the 4 coefficients of link `l` at
    /// `x = 0` (`end = false`) or `x = L`.
    fn rows(&self, l: usize, omega: f64, end: bool) -> [[f64; 4]; 4] {
        let (len, ei, m) = self.links[l];
        let b = (omega * omega * m / ei).sqrt().sqrt();
        let x = if end { len } else { 0.0 };
        let e1 = (-b * (len - x)).exp();
        let e2 = (-b * x).exp();
        let (s, c) = (b * x).sin_cos();
        let mut r = [[0.0; 4]; 4];
        for (d, row) in r.iter_mut().enumerate() {
            let p = b.powi(d as i32);
            let sign2 = if d % 2 == 0 { 1.0 } else { -1.0 };
            // d-th derivatives of cos and sin: cos, -sin, -cos, sin, ...
            let (dc, ds) = match d {
                0 => (c, s),
                1 => (-s, c),
                2 => (-c, -s),
                _ => (s, -c),
            };
            *row = [p * e1, sign2 * p * e2, p * dc, p * ds];
        }
        r
    }

    fn determinant(&self, omega: f64, clamped: bool) -> f64 {
        let n = self.links.len();
        let w2 = omega * omega;
        let mut a = DMatrix::<f64>::zeros(4 * n, 4 * n);
        let mut row = 0;
        let put = |a: &mut DMatrix<f64>, row: usize, l: usize, v: [f64; 4]| {
            for (c, x) in v.iter().enumerate() {
                a[(row, 4 * l + c)] += x;
            }
        };
        let comb = |u: [f64; 4], su: f64, v: [f64; 4], sv: f64| {
            let mut o = [0.0; 4];
            for i in 0..4 {
                o[i] = su * u[i] + sv * v[i];
            }
            o
        };
        // joint 1
        let r0 = self.rows(0, omega, false);
        let ei0 = self.links[0].1;
        put(&mut a, row, 0, r0[0]);
        row += 1;
        if clamped {
            put(&mut a, row, 0, r0[1]);
        } else {
            put(&mut a, row, 0, comb(r0[2], ei0, r0[1], w2 * self.rotor[0]));
        }
        row += 1;
        for j in 1..n {
            let ra = self.rows(j - 1, omega, true);
            let rb = self.rows(j, omega, false);
            let (eia, eib) = (self.links[j - 1].1, self.links[j].1);
            // y_a - y_b = 0
            put(&mut a, row, j - 1, ra[0]);
            put(&mut a, row, j, rb[0].map(|v| -v));
            row += 1;
            // EI_b y_b''' - EI_a y_a''' - omega^2 m_j y_a = 0
            put(&mut a, row, j, rb[3].map(|v| eib * v));
            put(&mut a, row, j - 1, comb(ra[3], -eia, ra[0], -w2 * self.mass[j]));
            row += 1;
            if clamped {
                put(&mut a, row, j - 1, ra[1]);
                put(&mut a, row, j, rb[1].map(|v| -v));
                row += 1;
                // EI_a y_a'' - EI_b y_b'' - omega^2 J y_b' = 0
                put(&mut a, row, j - 1, ra[2].map(|v| eia * v));
                put(&mut a, row, j, comb(rb[2], -eib, rb[1], -w2 * self.rotor[j]));
                row += 1;
            } else {
                put(&mut a, row, j - 1, ra[2]);
                row += 1;
                put(&mut a, row, j, comb(rb[2], eib, rb[1], w2 * self.rotor[j]));
                row += 1;
            }
        }
        let rt = self.rows(n - 1, omega, true);
        let eit = self.links[n - 1].1;
        let (mp, ip) = self.payload;
        put(&mut a, row, n - 1, comb(rt[3], eit, rt[0], w2 * mp));
        row += 1;
        put(&mut a, row, n - 1, comb(rt[2], eit, rt[1], -w2 * ip));
        row += 1;
        assert_eq!(row, 4 * n);
        a.determinant()
    }

    /// The root of the determinant near `omega` (a finite element
    /// estimate), by bisection on the bracket that changes sign.
    fn root_near(&self, omega: f64, clamped: bool) -> Option<f64> {
        for width in [1e-6, 1e-5, 1e-4, 1e-3] {
            let (mut lo, mut hi) = (omega * (1.0 - width), omega * (1.0 + width));
            let (mut flo, fhi) = (self.determinant(lo, clamped), self.determinant(hi, clamped));
            if flo.signum() == fhi.signum() {
                continue;
            }
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                let f = self.determinant(mid, clamped);
                if f.signum() == flo.signum() {
                    lo = mid;
                    flo = f;
                } else {
                    hi = mid;
                }
                if hi - lo <= 1e-15 * hi {
                    break;
                }
            }
            return Some(0.5 * (lo + hi));
        }
        None
    }
}

fn lab_arm(elements: usize) -> Arm {
    Scenario::lab().arm.with_elements(elements).unwrap()
}

/// The first six flexible frequencies of each condition of the three-link
/// lab arm (hub and rotor inertias, motor masses, payload) at 200 elements
/// per link against the continuum determinant, to 1e-7 relative. The mesh
/// error at 200 elements is about `(beta h)^4 / 1440 < 1e-9` for these
/// modes, so 1e-7 is left to the solver: a dense eigensolver is 1e-5 to
/// 1e-4 off here (round-off on a stiffness spectrum spanning 13 decades).
/// At 8 elements per link the same comparison fails (the mesh error of the
/// sixth mode is about 1e-4), so the reference discriminates.
#[test]
fn two_hundred_elements_match_the_continuum_chain() {
    let fine = lab_arm(200);
    let chain = Chain::of(&fine);
    for (bc, clamped) in [
        (BoundaryCondition::PinnedFree, false),
        (BoundaryCondition::ClampedFree, true),
    ] {
        let basis = truncated_basis(&second_order(&fine, bc), 2e4).unwrap();
        let flexible: Vec<f64> = basis.omega[basis.rigid..basis.rigid + 6].to_vec();
        let mut worst = 0.0f64;
        for (i, w) in flexible.iter().enumerate() {
            let exact = chain
                .root_near(*w, clamped)
                .unwrap_or_else(|| panic!("{bc}: no continuum root near mode {} ({w} rad/s)", i + 1));
            let err = (w - exact).abs() / exact;
            worst = worst.max(err);
            assert!(
                err < 1e-7,
                "{bc} mode {}: {w} vs continuum {exact} ({err:e})",
                i + 1
            );
        }
        eprintln!("{bc}: worst relative error of the first 6 at 200 el/link {worst:.2e}");
        // The coarse mesh misses by far more than the tolerance.
        let coarse = truncated_basis(&second_order(&lab_arm(8), bc), 2e4).unwrap();
        let w6 = coarse.omega[coarse.rigid + 5];
        let exact = chain.root_near(flexible[5], clamped).unwrap();
        assert!(
            (w6 - exact).abs() / exact > 1e-6,
            "{bc}: 8 elements already within 1e-6"
        );
    }
}

/// Refining never loses accuracy: the frequencies of both conditions fall
/// monotonically onto the continuum values from above, as a conforming
/// Rayleigh-Ritz approximation must, up to 200 elements per link (both are
/// solved with an exact flexibility by statics, so no round-off floor of
/// the stored stiffness stops them).
#[test]
fn low_modes_improve_with_the_mesh() {
    let chain = Chain::of(&lab_arm(8));
    for (bc, clamped) in [
        (BoundaryCondition::PinnedFree, false),
        (BoundaryCondition::ClampedFree, true),
    ] {
        let mut last: Option<Vec<f64>> = None;
        for e in [8, 16, 32, 64, 128, 200] {
            let b = truncated_basis(&second_order(&lab_arm(e), bc), 2e4).unwrap();
            let err: Vec<f64> = b.omega[b.rigid..b.rigid + 6]
                .iter()
                .map(|w| {
                    let exact = chain.root_near(*w, clamped).unwrap();
                    (w - exact) / exact
                })
                .collect();
            if let Some(prev) = &last {
                for (i, (now, before)) in err.iter().zip(prev).enumerate() {
                    if clamped {
                        assert!(
                            *now > 0.0 && now < before,
                            "{bc} {e} el mode {}: {now:e} after {before:e}",
                            i + 1
                        );
                    } else {
                        assert!(
                            now.abs() <= before.abs().max(1e-8),
                            "{bc} {e} el mode {}: {now:e} after {before:e}",
                            i + 1
                        );
                    }
                }
            }
            last = Some(err);
        }
    }
}

/// `configs/single-link.toml`'s arm (a 0.5 m steel strip on a geared
/// joint, 1 % damping) at `elements` elements.
fn strip_arm(elements: usize) -> Arm {
    use flexarm_core::model::{Joint, Link, Payload, Section, Servo};
    Arm::new(
        vec![Link {
            length: 0.5,
            elements,
            section: Section::rectangular(200e9, 7850.0, 0.02, 0.001),
        }],
        vec![Joint {
            gear_ratio: 70.0,
            motor_inertia: 3.9e-7,
            gear_inertia: 0.0,
            hub_inertia: 2e-4,
            motor_damping: 1e-6,
            shaft_damping: 4e-3,
            mass: 0.0,
            servo: Servo::default(),
        }],
        Payload {
            enabled: false,
            ..Payload::default()
        },
        Damping {
            enabled: true,
            structural: Structural::ModalRatio(0.01),
        },
    )
    .unwrap()
}

/// Samples after a step of the load inside which the truncated model's
/// velocities, torques and accelerations are not held to 1e-6.
const RINGING: usize = 20;

/// The worst differences of a truncated response from the all-mode one,
/// each against the column's peak in the all-mode response: positions at
/// t = 0, servo torques at t = 0, and in the ringing window (first
/// [`RINGING`] samples after each step) positions, velocities, torques;
/// and every column after it.
#[derive(Debug, Default)]
struct Worst {
    position_at_step: f64,
    torque_at_step: f64,
    position_ringing: f64,
    velocity_ringing: f64,
    torque_ringing: f64,
    settled: f64,
}

fn truncation_error(arm: &Arm, samples: usize) -> Worst {
    let dt = 1e-3;
    let pulse = 0.05;
    let excitations = [
        (Excitation::TipDeflection { amplitude: 0.02 }, vec![0]),
        (
            Excitation::TorquePulse {
                joint: 0,
                torque: 0.05,
                duration: pulse,
            },
            vec![0, (pulse / dt).round() as usize],
        ),
        (
            Excitation::TorqueStep {
                joint: arm.joint_count() - 1,
                torque: 0.02,
            },
            vec![0],
        ),
    ];
    let mut w = Worst::default();
    for bc in BoundaryCondition::ALL {
        let cut = Simulator::new(arm, bc, dt).unwrap();
        let all = Simulator::with_cutoff(arm, bc, dt, f64::INFINITY).unwrap();
        assert!(
            cut.basis.retained < all.basis.len(),
            "{bc}: {} retained",
            cut.basis.retained
        );
        for (e, steps) in &excitations {
            let a = cut.run(e, samples).unwrap();
            let b = all.run(e, samples).unwrap();
            for (i, name) in a.names.iter().enumerate() {
                let peak = b.columns[i].iter().fold(0.0f64, |m, v| m.max(v.abs()));
                if peak == 0.0 {
                    continue;
                }
                let (acc, vel, torque) = (
                    name.ends_with("_acc"),
                    name.ends_with("_vel"),
                    name.starts_with("torque"),
                );
                let position = !acc && !vel && !torque;
                for k in 0..a.len() {
                    let d = (a.columns[i][k] - b.columns[i][k]).abs() / peak;
                    let at_step = steps.contains(&k);
                    let ringing = steps.iter().any(|s| (*s..s + RINGING).contains(&k));
                    let slot = if !ringing {
                        &mut w.settled
                    } else if at_step && position {
                        &mut w.position_at_step
                    } else if at_step && torque {
                        &mut w.torque_at_step
                    } else if position {
                        &mut w.position_ringing
                    } else if vel {
                        &mut w.velocity_ringing
                    } else if torque {
                        &mut w.torque_ringing
                    } else {
                        continue;
                    };
                    *slot = slot.max(d);
                }
            }
        }
    }
    w
}

/// The truncated time response (the modes up to the default cutoff, 20 /
/// dt = 20 kHz at 1 ms, and the static correction of the rest) against the
/// response with every mode, for a tip-deflection release, a torque pulse
/// and a torque step, every condition, 1 % damping, on the three-link lab
/// arm at 32 elements per link (67 of pinned-free's 195 modes kept) and on
/// `configs/single-link.toml`'s strip at 32 elements (issue 26, defect 5:
/// its velocities were 5.5e-4 off at 1 ms, its servo torque 6.5e-5 off at
/// the instant of release). The bounds docs/physics.md §10.3 states, with
/// what was seen (lab arm / strip):
///
/// - at each step of the load (t = 0, the end of the pulse): every
///   position and every servo torque within 1e-8 of its peak (3.0e-10 /
///   5.5e-13 and 5.5e-11 / 2.2e-13): the released shape is in the basis,
///   and so is the dropped part of `M^-1 M_fp`, which makes the reaction
///   torque `M_pf q''` exact at the instant;
/// - from [`RINGING`] samples after each step on: every column,
///   accelerations included, within 1e-6 (2.0e-7 / 7.3e-11);
/// - in that window: positions within 1e-5 (8.2e-6 / 1.1e-8), velocities
///   within 1e-2 (3.9e-3 / 8.3e-4), torques within 1e-4 (6.5e-7 /
///   3.1e-5); accelerations are not bounded there.
///
/// What the window holds is the all-mode model ringing in its modes above
/// 20 kHz: a load applied or released at once excites every mode with a
/// weight that does not fall with frequency in the acceleration, and the
/// 1 % damping removes that ringing within a few ms. That ringing is not a
/// property of the arm but of the mesh: the all-mode acceleration of
/// pinned-free's second hinge at release grows eightfold per halving of
/// the elements (checked below), so there is nothing converged for the
/// truncated model to match there. (`configs/single-link.toml` itself, at
/// its 8 elements, keeps every mode: nothing is truncated.)
#[test]
fn truncation_with_static_correction_matches_all_modes() {
    let lab = lab_arm(std::env::var("FINE_EL").map_or(32, |v| v.parse().unwrap()));
    for (name, arm, samples) in [("lab arm", lab, 10_001), ("strip", strip_arm(32), 5_001)] {
        let w = truncation_error(&arm, samples);
        eprintln!("{name}: {w:?}");
        assert!(w.position_at_step < 1e-8, "{name}: {w:?}");
        assert!(w.torque_at_step < 1e-8, "{name}: {w:?}");
        assert!(w.settled < 1e-6, "{name}: {w:?}");
        assert!(w.position_ringing < 1e-5, "{name}: {w:?}");
        assert!(w.velocity_ringing < 1e-2, "{name}: {w:?}");
        assert!(w.torque_ringing < 1e-4, "{name}: {w:?}");
    }
    let all =
        Simulator::with_cutoff(&strip_arm(8), BoundaryCondition::ClampedFree, 1e-3, f64::INFINITY).unwrap();
    let cut = Simulator::new(&strip_arm(8), BoundaryCondition::ClampedFree, 1e-3).unwrap();
    assert_eq!(
        cut.basis.retained,
        all.basis.len(),
        "single-link.toml keeps every mode"
    );
    let dt = 1e-3;
    // The all-mode acceleration at release is a property of the mesh: the
    // hinge at joint 2 of pinned-free, whose held moment is released at
    // once, accelerates as h^-3 (9.6e5, 7.7e6, 6.1e7, 4.9e8 rad/s^2 at 8,
    // 16, 32, 64 elements per link).
    let hinge_acc = |e: usize| {
        let sim =
            Simulator::with_cutoff(&lab_arm(e), BoundaryCondition::PinnedFree, dt, f64::INFINITY).unwrap();
        let r = sim
            .run(&Excitation::TipDeflection { amplitude: 0.02 }, 1)
            .unwrap();
        r.signal(
            1,
            flexarm_core::sim::Quantity::JointAngle,
            flexarm_core::sim::Derivative::Acceleration,
        )[0]
    };
    let (coarse, fine) = (hinge_acc(16), hinge_acc(32));
    assert!(
        fine.abs() > 4.0 * coarse.abs(),
        "all-mode hinge acceleration at release {coarse} vs {fine}"
    );
}

/// The static correction is what keeps a released shape exact: at a low
/// cutoff (200 Hz: 15 natural modes of clamped-free), the natural modes
/// alone miss the tip deflection of the tip-deflection shape by 2e-6
/// (more than 1e-6), the modes with the static-correction modes give it to 1e-12.
#[test]
fn static_correction_keeps_the_released_shape() {
    let arm = lab_arm(32);
    let sys = second_order(&arm, BoundaryCondition::ClampedFree);
    let basis = truncated_basis(&sys, 200.0).unwrap();
    let shape = flexarm_core::model::tip_deflection_shape(&arm, 0.02).unwrap();
    let q = sys.coordinates_from_nodal(&shape);
    let p = sys.prescribed;
    let nf = sys.free();
    let qf = q.rows(p, nf).into_owned();
    let mass = sys.mass_dense();
    let mf = mass.view((p, p), (nf, nf));
    let natural = basis.shapes.columns(0, basis.retained);
    let with = &basis.shapes * basis.shapes.tr_mul(&(mf * &qf));
    let without = natural * natural.tr_mul(&(mf * &qf));
    let tip: RowDVector<f64> = sys.absolute_tip.row(2).columns(p, nf).into_owned();
    let t = |v: &nalgebra::DVector<f64>| (&tip * v)[0];
    let exact = t(&qf);
    assert!(
        (t(&with) - exact).abs() < 1e-12 * exact.abs(),
        "{} vs {exact}",
        t(&with)
    );
    let miss = (t(&without) - exact).abs() / exact.abs();
    assert!(miss > 1e-6, "modes alone already give the tip within {miss:e}");
}

/// Damping off, the total energy is conserved to 1e-12 relative over 10 s
/// at every mesh up to 200 elements per link (evaluated in modal
/// coordinates, where each undamped mode is a rotation).
#[test]
fn energy_is_conserved_on_fine_meshes() {
    let off = Damping {
        enabled: false,
        structural: Structural::ModalRatio(0.0),
    };
    for e in [8, 32, 64, 200] {
        let arm = lab_arm(e).with_damping(off).unwrap();
        for bc in BoundaryCondition::ALL {
            let sim = Simulator::new(&arm, bc, 1e-3).unwrap();
            let r = sim
                .run(&Excitation::TipDeflection { amplitude: 0.02 }, 10_001)
                .unwrap();
            let drift = energy_drift(&r.energy);
            eprintln!("{e} el {bc}: energy drift {drift:.2e}");
            assert!(drift < 1e-12, "{e} el {bc}: energy drift {drift:e}");
        }
    }
}

/// The clamped-free flexibility by beam statics is the inverse of the
/// assembled stiffness: `K_ff x = f` to round-off of `K_ff`'s products
/// (1e-10 relative to `|K| |x|`), for random nodal loads, on a coarse and a
/// fine mesh; the other conditions have none.
#[test]
fn clamped_flexibility_inverts_the_stiffness() {
    for e in [3, 8, 50] {
        let sys = second_order(&lab_arm(e), BoundaryCondition::ClampedFree);
        let flex = sys.flexibility().expect("clamped-free has a flexibility");
        let p = sys.prescribed;
        let nf = sys.free();
        let f = nalgebra::DVector::from_fn(nf, |i, _| ((i * 7919) % 13) as f64 - 6.0);
        let mut x = vec![0.0; nf];
        flex.apply(f.as_slice(), &mut x);
        let x = nalgebra::DVector::from_vec(x);
        let stiffness = sys.stiffness_dense();
        let k = stiffness.view((p, p), (nf, nf));
        let r = k * &x - &f;
        let scale = (k.abs() * x.abs()).amax();
        assert!(
            r.amax() < 1e-10 * scale,
            "{e} el: residual {} of {scale}",
            r.amax()
        );
    }
    assert!(second_order(&lab_arm(8), BoundaryCondition::PinnedFree)
        .flexibility()
        .is_none());
    assert!(second_order(&lab_arm(8), BoundaryCondition::Servo)
        .flexibility()
        .is_none());
}

/// The hinged (pinned-free) flexibility by inertia relief: for a load
/// relieved of its rigid part, `K x = b'` to the round-off of `K`'s
/// products, and `x` is `M`-orthogonal to the hinge rotations, which the
/// operator annihilates.
#[test]
fn hinged_flexibility_inverts_the_stiffness_on_the_flexible_modes() {
    for e in [3, 8, 50] {
        let sys = second_order(&lab_arm(e), BoundaryCondition::PinnedFree);
        let op = sys.exact_inverse().expect("pinned-free has an exact flexibility");
        let r = op.rigid_modes().expect("the hinge rotations").clone();
        assert_eq!(r.ncols(), 3);
        let m = sys.mass_dense();
        let k = sys.stiffness_dense();
        let b = nalgebra::DVector::from_fn(sys.size(), |i, _| ((i * 7919) % 13) as f64 - 6.0);
        let relieved = &b - &m * &r * r.tr_mul(&b);
        let mut x = b.clone();
        op.solve(x.as_mut_slice());
        let residual = &k * &x - &relieved;
        let scale = (k.abs() * x.abs()).amax();
        assert!(
            residual.amax() < 1e-10 * scale,
            "{e} el: residual {} of {scale}",
            residual.amax()
        );
        let rigid_part = r.tr_mul(&(&m * &x)).amax() / (x.amax() * m.amax());
        assert!(rigid_part < 1e-12, "{e} el: rigid part {rigid_part:e}");
        // and the rigid modes are rigid: no strain energy
        assert!((r.tr_mul(&(&k * &r))).amax() < 1e-9 * k.amax() * r.amax() * r.amax());
    }
}

/// Every natural mode the Lanczos path reports, the retained ones and the
/// `REPORTED_BEYOND` past the cutoff (which `modes --json` lists, marked
/// not retained), is a mode of the model, in order, none missed or
/// doubled: at 32 elements per link (195 free coordinates, above the dense
/// limit) against the dense solution of every mode of the same pencil.
/// The modes past the cutoff meet a convergence test whose bound is partly
/// absolute (the round-off of the shift-invert operator), so their shapes
/// are looser than the retained ones'; their frequencies are still
/// accurate, an eigenvalue's error being the square of its residual.
/// Tolerances: the dense solver's round-off on this 11-decade stiffness
/// spectrum is absolute in `lambda`, so relative it is worst at the first
/// flexible mode (8.7e-9 seen, clamped-free) and below 1e-14 from 10 kHz
/// up; every mode is held to 2e-8 and those past the cutoff (about 20 kHz)
/// to 1e-12. A missed or doubled mode shifts the rest of the list by whole
/// frequency gaps (a per cent or more).
#[test]
fn reported_modes_are_the_dense_modes() {
    let arm = lab_arm(32);
    for bc in [BoundaryCondition::PinnedFree, BoundaryCondition::ClampedFree] {
        let sys = second_order(&arm, bc);
        assert!(
            sys.free() > flexarm_core::modal::DENSE_LIMIT,
            "{bc}: not the Lanczos path"
        );
        let sparse = truncated_basis(&sys, 2e4).unwrap();
        let dense = truncated_basis(&sys, f64::INFINITY).unwrap();
        let mut reported = sparse.omega[..sparse.retained].to_vec();
        reported.extend(&sparse.discarded);
        assert_eq!(
            sparse.discarded.len(),
            flexarm_core::modal::REPORTED_BEYOND,
            "{bc}: modes past the cutoff"
        );
        assert!(reported.len() < dense.omega.len(), "{bc}: nothing dropped");
        let mut worst = 0.0f64;
        for (i, (w, d)) in reported.iter().zip(&dense.omega).enumerate().skip(sparse.rigid) {
            let err = (w - d).abs() / d;
            let tol = if i >= sparse.retained { 1e-12 } else { 2e-8 };
            worst = worst.max(err);
            assert!(
                err < tol,
                "{bc} mode {}: Lanczos {w} vs dense {d} ({err:e})",
                i + 1
            );
        }
        eprintln!(
            "{bc}: {} modes reported ({} past the cutoff), worst relative difference from dense {worst:.1e}",
            reported.len(),
            sparse.discarded.len()
        );
    }
}
