//! The floating-frame nonlinear model against the linear model, against
//! closed-form rotating-beam results and against an independent rigid
//! three-link model written here.

#![allow(clippy::needless_range_loop)] // the rigid reference model indexes its 3x3 matrices

mod common;

use flexarm_core::modal::modal_basis;
use flexarm_core::model::{
    second_order, Arm, BoundaryCondition, Damping, Link, Payload, Section, Structural,
};
use flexarm_core::nonlinear::{Command, Move, Nonlinear, NonlinearSim, Options, Profile, Servo, Spin};
use flexarm_core::scenario::Scenario;
use flexarm_core::sim::{Derivative, Excitation, Quantity, Response, Simulator};
use std::f64::consts::PI;

fn undamped(mut arm: Arm) -> Arm {
    arm.damping.enabled = false;
    arm
}

fn default_arm() -> Arm {
    Scenario::lab().arm
}

/// Open-loop pinned-free motion from joint `angles` and `rates`, 1 ms samples.
fn free_motion(arm: &Arm, angles: [f64; 3], rates: [f64; 3], samples: usize) -> Response {
    free_motion_with(arm, angles, rates, samples, &Options::default())
}

/// As [`free_motion`] with model `options`.
fn free_motion_with(
    arm: &Arm,
    angles: [f64; 3],
    rates: [f64; 3],
    samples: usize,
    options: &Options,
) -> Response {
    let excitation = Excitation::InitialState {
        angles,
        velocities: rates,
    };
    NonlinearSim::new(arm, BoundaryCondition::PinnedFree, options, &[], excitation, 1e-3)
        .unwrap()
        .run(samples)
        .unwrap()
}

/// Relative deviation `max |a - b| / max |b|`.
fn deviation(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / scale
}

/// Linearised about the straight pose at rest, the floating-frame model's
/// mass and stiffness give the linear model's natural frequencies. The two
/// are built independently (per-link frames and a recursive force pass
/// here; one global field and closed-form or quadrature mass there), so
/// agreement to 1e-6 (seen: 1e-10) checks the kinematics, the lumped masses
/// and the stiffness of both.
#[test]
fn linearisation_reproduces_the_linear_frequencies() {
    let arms = [
        default_arm(),
        common::single_link(
            0.5,
            12,
            2e-4,
            Payload {
                enabled: true,
                mass: 0.05,
                inertia: 1e-5,
            },
            common::undamped(),
        ),
        common::three_link(4, common::undamped()),
    ];
    for arm in &arms {
        for bc in BoundaryCondition::BOTH {
            let nl = Nonlinear::new(arm, bc, &Options::default()).unwrap();
            let (omega, _) = nl.linearised(&vec![0.0; nl.size()]).unwrap();
            let linear = modal_basis(&second_order(arm, bc)).unwrap();
            assert_eq!(omega.len(), linear.omega.len());
            let top = linear.omega.last().copied().unwrap();
            for (k, (w, l)) in omega.iter().zip(&linear.omega).enumerate() {
                if *l == 0.0 {
                    assert!(*w < 1e-6 * top, "{bc}: rigid mode {k} at {w} rad/s");
                } else {
                    assert!(((w - l) / l).abs() < 1e-6, "{bc} mode {k}: {w} vs linear {l}");
                }
            }
        }
    }
}

/// Small motion: released from a 1e-4 m tip deflection, the nonlinear
/// response equals the linear one to 1e-3 of its amplitude (joint angles,
/// elastic and absolute tip deflections of every link) over 0.5 s. The
/// linear model is integrated exactly, the nonlinear one by the trapezoidal
/// rule, whose error falls as h^2 (seen: 3e-3 at 0.1 ms, 1.3e-3 at 50 us,
/// about 4e-4 at the 25 us used here).
/// Releasing the held shape excites hinge modes far above anything a time
/// step resolves (docs/physics.md §7, Excitation), so both models get the same
/// stiffness-proportional damping `C = 1e-5 K` (damping ratio 3e-4 at the
/// first flexible mode, over 0.5 at 1e5 rad/s) and the same hub friction.
/// Nonlinear terms are `(w/L)^2 ~ 1e-8` here.
#[test]
fn small_motion_matches_the_linear_model() {
    let mut arm = default_arm();
    arm.damping = Damping {
        enabled: true,
        structural: Structural::Rayleigh {
            alpha: 0.0,
            beta: 1e-5,
        },
    };
    let excitation = Excitation::TipDeflection { amplitude: 1e-4 };
    let (dt, samples) = (2.5e-5, 20_001);
    for bc in BoundaryCondition::BOTH {
        let nl = NonlinearSim::new(&arm, bc, &Options::default(), &[], excitation, dt)
            .unwrap()
            .run(samples)
            .unwrap();
        let lin = Simulator::new(&arm, bc, dt)
            .unwrap()
            .run(&excitation, samples)
            .unwrap();
        for j in 0..3 {
            for q in [Quantity::ElasticDeflection, Quantity::AbsoluteDisplacement] {
                let d = deviation(
                    nl.signal(j, q, Derivative::Position),
                    lin.signal(j, q, Derivative::Position),
                );
                assert!(d < 1e-3, "{bc} joint {} {q:?}: {d:e}", j + 1);
            }
            if bc == BoundaryCondition::PinnedFree {
                let q = Quantity::JointAngle;
                let d = deviation(
                    nl.signal(j, q, Derivative::Position),
                    lin.signal(j, q, Derivative::Position),
                );
                assert!(d < 1e-3, "{bc} joint {} angle: {d:e}", j + 1);
            }
        }
    }
}

/// The same keys mean the same servo in both models: the nonlinear
/// model's pinned-free joints on their PD servos (servo_kp, servo_kd)
/// against the linear model's `servo` condition, on the tip release of
/// 1e-4 m above (same damping, same step), every joint angle, elastic and
/// absolute tip displacement within 1e-3 of its peak. The gains put the
/// servo modes between the rigid and the first flexible modes.
#[test]
fn pd_servo_matches_the_linear_servo_condition() {
    let mut arm = default_arm();
    arm.damping = Damping {
        enabled: true,
        structural: Structural::Rayleigh {
            alpha: 0.0,
            beta: 1e-5,
        },
    };
    let gains = [
        Servo { kp: 3.0, kd: 0.2 },
        Servo { kp: 1.5, kd: 0.05 },
        Servo { kp: 0.4, kd: 0.01 },
    ];
    let arm = arm.with_servo(|j| gains[j]).unwrap();
    let excitation = Excitation::TipDeflection { amplitude: 1e-4 };
    let (dt, samples) = (2.5e-5, 20_001);
    let nl = NonlinearSim::new(
        &arm,
        BoundaryCondition::PinnedFree,
        &Options::default(),
        &[],
        excitation,
        dt,
    )
    .unwrap()
    .run(samples)
    .unwrap();
    let lin = Simulator::new(&arm, BoundaryCondition::Servo, dt)
        .unwrap()
        .run(&excitation, samples)
        .unwrap();
    for j in 0..3 {
        for q in [
            Quantity::JointAngle,
            Quantity::ElasticDeflection,
            Quantity::AbsoluteDisplacement,
        ] {
            let (a, b) = (
                nl.signal(j, q, Derivative::Position),
                lin.signal(j, q, Derivative::Position),
            );
            let d = deviation(a, b);
            assert!(d < 1e-3, "joint {} {q:?}: {d:e}", j + 1);
        }
    }
    // The servo is doing something: the joint angles swing and settle
    // back toward zero, unlike the open-loop drift.
    let th = lin.signal(0, Quantity::JointAngle, Derivative::Position);
    assert!(th.iter().any(|x| x.abs() > 1e-7));
}

/// Undamped, open-loop pinned-free arm thrown from a bent pose with large
/// joint rates (up to 4 rad/s): the generalized-alpha step at spectral
/// radius 1 (the average-acceleration rule) at 1 ms keeps the total energy
/// (kinetic with the foreshortening term, plus strain) within 1e-5 of its
/// initial value over 10 s (seen: 1.8e-6). At the default 0.9 the step
/// dissipates only what it cannot resolve, and the energy of this motion,
/// carried by resolved modes, keeps to the same 1e-5 (seen: 1.6e-6).
#[test]
fn free_motion_conserves_energy() {
    let arm = undamped(default_arm());
    let average = Options {
        spectral_radius: 1.0,
        ..Options::default()
    };
    let r = free_motion_with(&arm, [0.3, -0.5, 0.8], [4.0, 0.0, -4.0], 10_001, &average);
    let e0 = r.energy[0];
    let drift = common::energy_drift(&r.energy);
    assert!(drift < 1e-5, "energy drift {drift:e} of {e0} J");
    let r9 = free_motion(&arm, [0.3, -0.5, 0.8], [4.0, 0.0, -4.0], 10_001);
    let drift9 = common::energy_drift(&r9.energy);
    assert!(drift9 < 1e-5, "rho 0.9: energy drift {drift9:e}");
    // The motion is large: joint 1 turns through several revolutions.
    let th = r.signal(0, Quantity::JointAngle, Derivative::Position);
    assert!(th.iter().fold(0.0f64, |m, x| m.max(x.abs())) > 10.0);
}

/// An independent rigid planar 3-link arm: uniform rods, point masses at
/// joints 2 and 3 and at the tip, rotor inertias on the link angles, tip
/// rotary inertia. `M(theta)` from the body Jacobians, Coriolis terms from
/// the Christoffel symbols of `M` (central differences), RK4 at 0.1 ms.
struct Rigid {
    length: [f64; 3],
    mass: [f64; 3],
    /// Point masses at joint 2, joint 3, tip.
    point: [f64; 3],
    /// Rotor inertia on each absolute link angle, payload inertia on link 3.
    rotor: [f64; 3],
    tip_inertia: f64,
}

impl Rigid {
    fn of(arm: &Arm) -> Self {
        let l = arm.links();
        let j = arm.joints();
        let (mp, ip) = arm.payload.effective();
        Rigid {
            length: [l[0].length, l[1].length, l[2].length],
            mass: [0, 1, 2].map(|i| l[i].length * l[i].section.mass_per_length),
            point: [j[1].mass, j[2].mass, mp],
            rotor: [0, 1, 2].map(|i| j[i].reflected_inertia()),
            tip_inertia: ip,
        }
    }

    /// Mass matrix in relative joint angles.
    fn mass_matrix(&self, th: [f64; 3]) -> [[f64; 3]; 3] {
        let phi = [th[0], th[0] + th[1], th[0] + th[1] + th[2]];
        // Jacobian of a point at distance r along link i: d(pos)/d(theta_j).
        let jac = |i: usize, r: f64| {
            let mut jx = [0.0; 3];
            let mut jy = [0.0; 3];
            for k in 0..=i {
                let len = if k == i { r } else { self.length[k] };
                // Link k's segment rotates with theta_0..theta_k.
                for jj in 0..=k {
                    jx[jj] -= len * phi[k].sin();
                    jy[jj] += len * phi[k].cos();
                }
            }
            (jx, jy)
        };
        let mut m = [[0.0; 3]; 3];
        let mut add_point = |mass: f64, (jx, jy): ([f64; 3], [f64; 3])| {
            for a in 0..3 {
                for b in 0..3 {
                    m[a][b] += mass * (jx[a] * jx[b] + jy[a] * jy[b]);
                }
            }
        };
        for i in 0..3 {
            // Rod i: its centre of mass plus rotation about it.
            add_point(self.mass[i], jac(i, self.length[i] / 2.0));
        }
        add_point(self.point[0], jac(0, self.length[0]));
        add_point(self.point[1], jac(1, self.length[1]));
        add_point(self.point[2], jac(2, self.length[2]));
        for i in 0..3 {
            let inertia = self.mass[i] * self.length[i].powi(2) / 12.0
                + self.rotor[i]
                + if i == 2 { self.tip_inertia } else { 0.0 };
            // Angular velocity of link i is sum_{j <= i} theta_j'.
            for a in 0..=i {
                for b in 0..=i {
                    m[a][b] += inertia;
                }
            }
        }
        m
    }

    fn acceleration(&self, th: [f64; 3], w: [f64; 3]) -> [f64; 3] {
        let m = self.mass_matrix(th);
        let eps = 1e-6;
        let mut dm = [[[0.0; 3]; 3]; 3];
        for k in 0..3 {
            let (mut p, mut q) = (th, th);
            p[k] += eps;
            q[k] -= eps;
            let (mp, mq) = (self.mass_matrix(p), self.mass_matrix(q));
            for a in 0..3 {
                for b in 0..3 {
                    dm[k][a][b] = (mp[a][b] - mq[a][b]) / (2.0 * eps);
                }
            }
        }
        // c_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) w_j w_k
        let mut rhs = [0.0; 3];
        for i in 0..3 {
            for j in 0..3 {
                for k in 0..3 {
                    rhs[i] -= (dm[k][i][j] - 0.5 * dm[i][j][k]) * w[j] * w[k];
                }
            }
        }
        let m = nalgebra::Matrix3::from_fn(|a, b| m[a][b]);
        let x = m.lu().solve(&nalgebra::Vector3::from(rhs)).unwrap();
        [x[0], x[1], x[2]]
    }

    fn run(&self, th: [f64; 3], w: [f64; 3], h: f64, steps: usize, every: usize) -> Vec<[f64; 3]> {
        let mut out = vec![th];
        let (mut th, mut w) = (th, w);
        let add = |a: [f64; 3], b: [f64; 3], s: f64| [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]];
        for n in 1..=steps {
            let k1 = (w, self.acceleration(th, w));
            let (t2, w2) = (add(th, k1.0, h / 2.0), add(w, k1.1, h / 2.0));
            let k2 = (w2, self.acceleration(t2, w2));
            let (t3, w3) = (add(th, k2.0, h / 2.0), add(w, k2.1, h / 2.0));
            let k3 = (w3, self.acceleration(t3, w3));
            let (t4, w4) = (add(th, k3.0, h), add(w, k3.1, h));
            let k4 = (w4, self.acceleration(t4, w4));
            for i in 0..3 {
                th[i] += h / 6.0 * (k1.0[i] + 2.0 * k2.0[i] + 2.0 * k3.0[i] + k4.0[i]);
                w[i] += h / 6.0 * (k1.1[i] + 2.0 * k2.1[i] + 2.0 * k3.1[i] + k4.1[i]);
            }
            if n % every == 0 {
                out.push(th);
            }
        }
        out
    }
}

/// Rigid limit: with links 1e6 times stiffer (flexible modes 1000x higher,
/// quasi-static deflections 1e6x smaller) the free joint trajectories of the
/// pinned-free arm match the rigid model above to 1e-4 rad over 2 s.
#[test]
fn stiff_links_match_an_independent_rigid_model() {
    let base = default_arm();
    let links: Vec<Link> = base
        .links()
        .iter()
        .map(|l| Link {
            section: Section {
                flexural_rigidity: l.section.flexural_rigidity * 1e6,
                ..l.section
            },
            ..*l
        })
        .collect();
    let arm = Arm::new(
        links,
        base.joints().to_vec(),
        base.payload,
        Damping {
            enabled: false,
            structural: Structural::ModalRatio(0.0),
        },
    )
    .unwrap();
    let (angles, rates) = ([0.2, 0.9, -0.6], [1.5, -1.0, 2.0]);
    let r = free_motion(&arm, angles, rates, 2001);
    let rigid = Rigid::of(&arm).run(angles, rates, 1e-4, 20_000, 10);
    let mut worst = 0.0f64;
    for (k, th) in rigid.iter().enumerate() {
        for (j, x) in th.iter().enumerate() {
            worst = worst.max((r.signal(j, Quantity::JointAngle, Derivative::Position)[k] - x).abs());
        }
    }
    assert!(worst < 1e-4, "joint angles differ by {worst:e} rad");
    // And the motion is not small: joint 3 swings by more than 1 rad.
    let th3 = r.signal(2, Quantity::JointAngle, Derivative::Position);
    assert!(
        th3.iter().fold(f64::NEG_INFINITY, |m, x| m.max(*x))
            - th3.iter().fold(f64::INFINITY, |m, x| m.min(*x))
            > 1.0
    );
}

/// A single 0.5 m steel strip spun up by its hub (clamped-free: hub angle
/// prescribed) from rest to `Omega = 5 sqrt(EI / (m L^4))`, 1.42 times its
/// first cantilever frequency, in 2 s. In the plane of rotation the first
/// frequency of a spinning cantilever is `omega^2 = omega_flap^2 - Omega^2`,
/// and for a uniform beam with zero hub radius at that speed the flapwise
/// root is `omega_flap = 6.4495 sqrt(EI / (m L^4))` (Hodges & Rutkowski,
/// AIAA J. 19 (1981), table of the first flap mode), so
/// `omega = 4.0738 sqrt(EI / (m L^4))`. With the centrifugal stiffening the
/// tip deflection stays bounded, rings at that frequency (within 1 %) and
/// settles (1 % damping) towards zero, the steady value under a constant
/// spin. Without it, `omega^2 = omega_1^2 - Omega^2 < 0`: the same run
/// diverges, so the test would catch a missing stiffening term.
#[test]
fn spin_up_stays_bounded_by_centrifugal_stiffening() {
    let arm = common::single_link(
        0.5,
        16,
        2e-4,
        Payload::default(),
        Damping {
            enabled: true,
            structural: Structural::ModalRatio(0.01),
        },
    );
    let section = arm.links()[0].section;
    let unit = (section.flexural_rigidity / (section.mass_per_length * 0.5f64.powi(4))).sqrt();
    let omega1 = 1.875104f64.powi(2) * unit;
    let spin = 5.0 * unit;
    assert!(spin > 1.4 * omega1);
    let command = |stiffening: bool| {
        let c = Command::hold(vec![0.0])
            .with_spin(Spin {
                joint: 0,
                delta: spin,
                start: 0.0,
                duration: 2.0,
            })
            .unwrap();
        NonlinearSim::with_command(
            &arm,
            BoundaryCondition::ClampedFree,
            &Options {
                stiffening,
                ..Options::default()
            },
            c,
            Excitation::None,
            1e-3,
        )
        .unwrap()
    };
    let r = command(true).run(30_001).unwrap();
    let w = r.signal(0, Quantity::ElasticDeflection, Derivative::Position);
    let peak = w.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    // Quasi-static lag under the largest hub acceleration (pi Omega / T):
    // tip deflection of a cantilever under p(x) = m x alpha is 11 m alpha L^5 / (120 EI).
    let alpha = PI * spin / 2.0;
    let lag = 11.0 * section.mass_per_length * alpha * 0.5f64.powi(5) / (120.0 * section.flexural_rigidity);
    assert!(peak < 3.0 * lag, "peak {peak:e} m vs quasi-static {lag:e} m");
    let tail = &w[w.len() - 1000..];
    let late = tail.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(late < 0.1 * peak, "still {late:e} m after 30 s (peak {peak:e} m)");
    // Frequency of the oscillation after the spin-up (2..12 s).
    let after = &w[2_000..12_000];
    let spectrum = flexarm_core::signal::amplitude_spectrum(after, 1e-3).unwrap();
    let f = spectrum.peaks(1, 0.0)[0].frequency_hz;
    let expected = (6.4495f64.powi(2) - 25.0).sqrt() * unit / (2.0 * PI);
    assert!(
        ((f - expected) / expected).abs() < 0.01,
        "{f} Hz vs rotating-beam {expected} Hz"
    );
    // Without the stiffening term the rotating beam softens as it spins
    // (`omega^2 = omega_1^2 - Omega^2`): the spin-up's own acceleration
    // bends it past the model's range before the end, and the run stops
    // saying so instead of reporting a deflection that has run away.
    let e = command(false).run(30_001).unwrap_err();
    match e {
        flexarm_core::error::ModelError::DeflectionBeyondRange { link, time, .. } => {
            assert_eq!(link, 1);
            assert!(time < 2.0, "{time} s: during the spin-up");
        }
        other => panic!("expected the deflection beyond range, got {other}"),
    }
}

/// Centrifugal buckling, named: with the stiffening term off, the strip's
/// bending stiffness in its rotating frame, `K - Omega^2 M`, is lost when
/// the spin passes its first cantilever frequency (20.5 rad/s). Spun up
/// slowly to 1.5 times that, it stays nearly straight until then, and the
/// run stops at a rate above it, naming link 1 and the rate.
#[test]
fn a_link_spun_past_its_frequency_without_stiffening_buckles() {
    let arm = common::single_link(0.5, 8, 2e-4, Payload::default(), common::undamped());
    let section = arm.links()[0].section;
    let unit = (section.flexural_rigidity / (section.mass_per_length * 0.5f64.powi(4))).sqrt();
    let omega1 = 1.875104f64.powi(2) * unit;
    let c = Command::hold(vec![0.0])
        .with_spin(Spin {
            joint: 0,
            delta: 1.5 * omega1,
            start: 0.0,
            duration: 10.0,
        })
        .unwrap();
    let options = Options {
        stiffening: false,
        ..Options::default()
    };
    let sim = NonlinearSim::with_command(
        &arm,
        BoundaryCondition::ClampedFree,
        &options,
        c,
        Excitation::None,
        1e-3,
    )
    .unwrap();
    let e = sim.run(15_001).unwrap_err();
    match e {
        flexarm_core::error::ModelError::CentrifugalBuckling { link, rate, .. } => {
            assert_eq!(link, 1);
            assert!(
                rate > omega1 && rate <= 1.5 * omega1 * 1.001,
                "{rate} rad/s vs {omega1}"
            );
        }
        other => panic!("expected centrifugal buckling, got {other}"),
    }
    assert!(
        e.to_string().contains("buckles under its centrifugal load"),
        "{e}"
    );
}

/// Servo gains for the default arm's pinned-free joints (about 2 Hz, 0.7
/// of critical on the rigid inertias).
fn servos() -> Vec<Servo> {
    vec![
        Servo { kp: 30.0, kd: 3.0 },
        Servo { kp: 7.0, kd: 0.8 },
        Servo { kp: 1.0, kd: 0.1 },
    ]
}

/// Frequency (Hz) of the strongest spectral peak of `x`.
fn dominant(x: &[f64], dt: f64) -> f64 {
    flexarm_core::signal::amplitude_spectrum(x, dt)
        .unwrap()
        .peaks(1, 0.0)[0]
        .frequency_hz
}

/// Rest-to-rest move of joint 1 by 1 rad in 1 s (cycloidal): after the move
/// the arm rings, and the ringing frequency of the last link's tip
/// deflection is, within 1 %, a (damped) natural frequency of the model
/// linearised at the final pose (clamped-free: the cantilever, 1.86 Hz;
/// pinned-free: with the servos' `kp` as springs and `kd` as dampers, where
/// the ringing is the lowest, servo-dominated mode). Structural damping off
/// so the ringing lasts.
#[test]
fn rest_to_rest_move_leaves_residual_vibration_at_the_linearised_frequency() {
    let arm = undamped(default_arm());
    let mv = Move {
        joint: 0,
        from: 0.0,
        to: 1.0,
        start: 0.0,
        duration: 1.0,
        profile: Profile::Cycloidal,
    };
    for bc in BoundaryCondition::BOTH {
        let servo = match bc {
            BoundaryCondition::PinnedFree => servos(),
            _ => vec![Servo::default(); 3],
        };
        let arm = arm.with_servo(|j| servo[j]).unwrap();
        let options = Options::default();
        let sim = NonlinearSim::new(&arm, bc, &options, &[mv], Excitation::None, 1e-3).unwrap();
        let r = sim.run(21_001).unwrap();
        let w = r.signal(2, Quantity::ElasticDeflection, Derivative::Position);
        let residual = &w[1_000..];
        let amplitude = residual.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(amplitude > 1e-5, "{bc}: no residual vibration ({amplitude:e} m)");
        let f = dominant(residual, 1e-3);
        let model = Nonlinear::new(&arm, bc, &options).unwrap();
        let mut q_final = vec![0.0; model.size()];
        q_final[0] = 1.0;
        let (omega, _) = model.linearised(&q_final).unwrap();
        let nearest = model
            .linearised_eigenvalues(&q_final)
            .unwrap()
            .iter()
            .map(|l| l.im / (2.0 * PI))
            .filter(|f| *f > 0.01)
            .min_by(|a, b| (a - f).abs().total_cmp(&(b - f).abs()))
            .unwrap();
        assert!(
            ((f - nearest) / nearest).abs() < 0.01,
            "{bc}: ringing at {f} Hz, linearised {nearest} Hz"
        );
        if bc == BoundaryCondition::ClampedFree {
            // The first cantilever mode: 1.86 Hz for the default arm.
            assert!((nearest / (omega[0] / (2.0 * PI)) - 1.0).abs() < 1e-6);
        }
        // The joint reaches its target (the PD servo of pinned-free settles
        // within a few of its periods).
        let th = r.signal(0, Quantity::JointAngle, Derivative::Position);
        assert!(
            (th[6_000] - 1.0).abs() < 1e-2,
            "{bc}: joint 1 at {} rad at 6 s",
            th[6_000]
        );
    }
}

/// The reported accelerations are those of the equations of motion: at
/// samples along a large free motion the generalized forces
/// `M(q) a + h(q, v) + K q` vanish (open loop, undamped) to the Newton
/// tolerance, and the tip positions keep the link lengths.
#[test]
fn outputs_are_consistent() {
    let arm = undamped(default_arm());
    let excitation = Excitation::InitialState {
        angles: [0.4, -0.3, 0.5],
        velocities: [2.0, 0.5, -1.0],
    };
    let mut sim = NonlinearSim::new(
        &arm,
        BoundaryCondition::PinnedFree,
        &Options::default(),
        &[],
        excitation,
        1e-3,
    )
    .unwrap();
    let mut state = sim.initial_state().unwrap();
    let mut r = sim.response(2001);
    sim.record(&state, &mut r);
    let n = sim.model.size();
    let mut f = vec![0.0; n];
    for _ in 0..4 {
        sim.advance(&mut state, 500, &mut r).unwrap();
        sim.model.forces(&state.q, &state.v, &state.a, &mut f);
        let mut g = vec![0.0; n];
        let zero = vec![0.0; n];
        sim.model.forces(&state.q, &state.v, &zero, &mut g);
        // Compare with the size of the inertia forces at this state.
        let scale = f.iter().zip(&g).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let worst = f.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(worst < 1e-6 * scale, "residual {worst:e} vs inertia {scale:e}");
    }
    let (x1, z1) = r.tip_position(0).unwrap();
    for k in [0, 1000, 2000] {
        let reach = (x1[k] * x1[k] + z1[k] * z1[k]).sqrt();
        assert!((reach - 0.4).abs() < 1e-3, "link 1 reach {reach}");
    }
    assert_eq!(
        &r.names[r.names.len() - 6..],
        ["x1", "z1", "x2", "z2", "x3", "z3"]
    );
    assert_eq!(r.len(), 2001);
}

/// A prescribed joint's torque is what the equations of motion need at
/// the reported state: at every sample of the first 0.1 s of a commanded
/// move (where the accelerations change fastest, and Newton's last
/// correction is largest), `torque_j = Q_j(q, v, a) + c_j theta_j'` to
/// round-off. Taken from the residual before the last correction, as it
/// once was, they were off by up to 2.4e-3 of their peak there.
#[test]
fn prescribed_torques_belong_to_the_reported_state() {
    let mv = Move {
        joint: 0,
        from: 0.0,
        to: 1.0,
        start: 0.0,
        duration: 1.0,
        profile: Profile::Cycloidal,
    };
    // One frame per link, damped; two, undamped (a modal damping ratio is
    // refused with more than one).
    for (arm, frames) in [(default_arm(), 1), (undamped(default_arm()), 2)] {
        let options = Options {
            frames_per_link: frames,
            ..Options::default()
        };
        let mut sim = NonlinearSim::new(
            &arm,
            BoundaryCondition::ClampedFree,
            &options,
            &[mv],
            Excitation::None,
            1e-3,
        )
        .unwrap();
        let mut state = sim.initial_state().unwrap();
        let mut r = sim.response(101);
        sim.record(&state, &mut r);
        let n = sim.model.size();
        let mut f = vec![0.0; n];
        let mut worst = [0.0f64; 3];
        for k in 1..=100 {
            sim.advance(&mut state, 1, &mut r).unwrap();
            sim.model.forces(&state.q, &state.v, &state.a, &mut f);
            for j in 0..3 {
                let torque = r.signal(j, Quantity::Torque, Derivative::Position)[k];
                let expected = f[j] + sim.model.friction[j] * state.v[j];
                worst[j] = worst[j].max((torque - expected).abs());
            }
        }
        for j in 0..3 {
            let torque = r.signal(j, Quantity::Torque, Derivative::Position);
            let peak = torque.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(peak > 1e-3, "{frames} frames, joint {}: no torque", j + 1);
            assert!(
                worst[j] <= 1e-12 * peak,
                "{frames} frames, joint {}: torque off its state by {:e} of {peak:e}",
                j + 1,
                worst[j]
            );
        }
    }
}

/// Stiff links at the full step: 32 elements per link (elastic modes up
/// to about 5e5 rad/s, 500 times 1/h) at 1 ms through 2 s of
/// large free motion: the implicit rule stays bounded and, undamped, keeps
/// the energy within 1e-5.
#[test]
fn thirty_two_elements_per_link_at_one_millisecond() {
    let base = undamped(default_arm());
    let links: Vec<Link> = base.links().iter().map(|l| Link { elements: 32, ..*l }).collect();
    let arm = Arm::new(links, base.joints().to_vec(), base.payload, base.damping).unwrap();
    let r = free_motion(&arm, [0.3, -0.5, 0.8], [3.0, 0.0, -3.0], 2001);
    let drift = common::energy_drift(&r.energy);
    assert!(drift < 1e-5, "energy drift {drift:e}");
    let w = r.signal(2, Quantity::ElasticDeflection, Derivative::Position);
    assert!(
        w.iter().all(|x| x.is_finite() && x.abs() < 0.05),
        "tip deflection out of bounds"
    );
}
