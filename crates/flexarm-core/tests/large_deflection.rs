//! Large deflection against an independent, geometrically exact reference.
//!
//! The reference ([`Elastica`]) is a planar inextensible Euler-Bernoulli
//! strip clamped to a hub whose angle `theta(t)` is prescribed. It shares
//! nothing with the floating-frame model but the material constants: its
//! unknown is the rotation field `phi(s)` of the centre line (measured in
//! the hub frame), expanded in integrated Legendre polynomials,
//!
//! ```text
//!   phi(s) = sum_k a_k psi_k(s / L),   psi_k' = P_{k-1}(2 xi - 1),
//!   rho(s) = int_0^s (cos phi, sin phi)          exact: no stretch, no series
//! ```
//!
//! so the strain energy `1/2 int EI phi'^2` is exactly diagonal in `a`, and
//! the kinetic energy `1/2 int m |rho' + theta' S rho|^2` is taken by
//! quadrature of the exact positions. Its equations of motion (d'Alembert,
//! `int m J^T (rho'' + 2 theta' S rho' + theta'' S rho - theta'^2 rho) +
//! K a = 0`, `J = d rho / d a`) are integrated by the classical fourth-order
//! Runge-Kutta rule. Its own convergence (Ritz order, quadrature, step) is
//! tested below before it is used as the reference.

use std::f64::consts::PI;

use flexarm_core::model::{BoundaryCondition, Payload};
use flexarm_core::nonlinear::{Move, NonlinearSim, Options, Profile};
use flexarm_core::sim::{Derivative, Excitation, Quantity};
use nalgebra::{DMatrix, DVector};

mod common;

/// A planar inextensible strip on a hub with prescribed rotation.
struct Elastica {
    flexural_rigidity: f64,
    mass_per_length: f64,
    /// `psi_k(s_j / L)` at the quadrature nodes, row `j`, column `k`.
    psi: DMatrix<f64>,
    /// Node spacing, m.
    h: f64,
    /// Diagonal stiffness `EI / (L (2k - 1))`.
    stiffness: DVector<f64>,
}

/// A cycloidal hub move by `angle` in `duration` (then held).
#[derive(Clone, Copy)]
struct Cycloid {
    angle: f64,
    duration: f64,
}

impl Cycloid {
    /// `(theta, theta', theta'')`.
    fn at(&self, t: f64) -> (f64, f64, f64) {
        if t >= self.duration {
            return (self.angle, 0.0, 0.0);
        }
        let tau = t / self.duration;
        let (s, c) = (2.0 * PI * tau).sin_cos();
        (
            self.angle * (tau - s / (2.0 * PI)),
            self.angle / self.duration * (1.0 - c),
            self.angle * 2.0 * PI / (self.duration * self.duration) * s,
        )
    }
}

/// Legendre polynomials `P_0 ..= P_n` at `x`.
fn legendre(n: usize, x: f64) -> Vec<f64> {
    let mut p = vec![1.0, x];
    for k in 1..n {
        let next = ((2 * k + 1) as f64 * x * p[k] - k as f64 * p[k - 1]) / (k + 1) as f64;
        p.push(next);
    }
    p.truncate(n + 1);
    p
}

/// Cumulative integral of nodal values `f` (spacing `h`) from node 0, by
/// the cubic through four neighbouring nodes on each interval (fourth
/// order; one-sided at the ends).
fn cumulative(f: &[f64], h: f64, out: &mut [f64]) {
    let n = f.len() - 1;
    out[0] = 0.0;
    for j in 0..n {
        let piece = if j == 0 {
            9.0 * f[0] + 19.0 * f[1] - 5.0 * f[2] + f[3]
        } else if j == n - 1 {
            9.0 * f[n] + 19.0 * f[n - 1] - 5.0 * f[n - 2] + f[n - 3]
        } else {
            -f[j - 1] + 13.0 * f[j] + 13.0 * f[j + 1] - f[j + 2]
        };
        out[j + 1] = out[j] + piece * h / 24.0;
    }
}

/// Simpson weights on `n + 1` nodes (`n` even).
fn simpson(n: usize, h: f64) -> Vec<f64> {
    (0..=n)
        .map(|j| {
            h / 3.0
                * if j == 0 || j == n {
                    1.0
                } else if j % 2 == 1 {
                    4.0
                } else {
                    2.0
                }
        })
        .collect()
}

impl Elastica {
    /// `ritz` rotation functions, `intervals` (even) quadrature intervals.
    fn new(length: f64, flexural_rigidity: f64, mass_per_length: f64, ritz: usize, intervals: usize) -> Self {
        let h = length / intervals as f64;
        let psi = DMatrix::from_fn(intervals + 1, ritz, |j, k| {
            let xi = j as f64 * h / length;
            let x = 2.0 * xi - 1.0;
            let k = k + 1; // psi_k, 1-based
            if k == 1 {
                xi
            } else {
                let p = legendre(k, x);
                (p[k] - p[k - 2]) / (2.0 * (2 * k - 1) as f64)
            }
        });
        let stiffness = DVector::from_fn(ritz, |k, _| flexural_rigidity / (length * (2 * k + 1) as f64));
        Elastica {
            flexural_rigidity,
            mass_per_length,
            psi,
            h,
            stiffness,
        }
    }

    fn ritz(&self) -> usize {
        self.psi.ncols()
    }

    /// Mass matrix and generalized forces (less `M a''`) at `(a, a')` with
    /// the hub at `(theta', theta'')`; also the hub-frame tip `(x, y)`.
    fn dynamics(&self, a: &[f64], ad: &[f64], rate: f64, acc: f64) -> (DMatrix<f64>, DVector<f64>) {
        let (nodes, n) = (self.psi.nrows(), self.ritz());
        let m = self.mass_per_length;
        let phi: Vec<f64> = (0..nodes)
            .map(|j| (0..n).map(|k| self.psi[(j, k)] * a[k]).sum())
            .collect();
        let phid: Vec<f64> = (0..nodes)
            .map(|j| (0..n).map(|k| self.psi[(j, k)] * ad[k]).sum())
            .collect();
        let (sin, cos): (Vec<f64>, Vec<f64>) = phi.iter().map(|p| p.sin_cos()).unzip();
        let mut buf = vec![0.0; nodes];
        let mut integrate = |f: Vec<f64>| {
            cumulative(&f, self.h, &mut buf);
            buf.clone()
        };
        let rx = integrate(cos.clone());
        let ry = integrate(sin.clone());
        // rho' and the rho'' part quadratic in the rates.
        let vx = integrate((0..nodes).map(|j| -sin[j] * phid[j]).collect());
        let vy = integrate((0..nodes).map(|j| cos[j] * phid[j]).collect());
        let cx = integrate((0..nodes).map(|j| -cos[j] * phid[j] * phid[j]).collect());
        let cy = integrate((0..nodes).map(|j| -sin[j] * phid[j] * phid[j]).collect());
        let mut jx = DMatrix::zeros(nodes, n);
        let mut jy = DMatrix::zeros(nodes, n);
        for k in 0..n {
            let col = integrate((0..nodes).map(|j| -sin[j] * self.psi[(j, k)]).collect());
            jx.column_mut(k).copy_from_slice(&col);
            let col = integrate((0..nodes).map(|j| cos[j] * self.psi[(j, k)]).collect());
            jy.column_mut(k).copy_from_slice(&col);
        }
        let w = simpson(nodes - 1, self.h);
        let mut mass = DMatrix::zeros(n, n);
        let mut force = DVector::zeros(n);
        for j in 0..nodes {
            let wm = w[j] * m;
            // Inertial acceleration of the node less the J a'' part.
            let gx = cx[j] - 2.0 * rate * vy[j] - acc * ry[j] - rate * rate * rx[j];
            let gy = cy[j] + 2.0 * rate * vx[j] + acc * rx[j] - rate * rate * ry[j];
            for k in 0..n {
                force[k] -= wm * (jx[(j, k)] * gx + jy[(j, k)] * gy);
                for l in 0..=k {
                    mass[(k, l)] += wm * (jx[(j, k)] * jx[(j, l)] + jy[(j, k)] * jy[(j, l)]);
                }
            }
        }
        for k in 0..n {
            for l in 0..k {
                mass[(l, k)] = mass[(k, l)];
            }
            force[k] -= self.stiffness[k] * a[k];
        }
        (mass, force)
    }

    /// Hub-frame tip position `(x, y)` of the shape `a`.
    fn tip(&self, a: &[f64]) -> (f64, f64) {
        let (nodes, n) = (self.psi.nrows(), self.ritz());
        let phi: Vec<f64> = (0..nodes)
            .map(|j| (0..n).map(|k| self.psi[(j, k)] * a[k]).sum())
            .collect();
        let mut buf = vec![0.0; nodes];
        cumulative(&phi.iter().map(|p| p.cos()).collect::<Vec<_>>(), self.h, &mut buf);
        let x = buf[nodes - 1];
        cumulative(&phi.iter().map(|p| p.sin()).collect::<Vec<_>>(), self.h, &mut buf);
        (x, buf[nodes - 1])
    }

    /// Largest `|phi(s)|` of the shape `a`, rad.
    fn largest_slope(&self, a: &[f64]) -> f64 {
        (0..self.psi.nrows())
            .map(|j| {
                (0..self.ritz())
                    .map(|k| self.psi[(j, k)] * a[k])
                    .sum::<f64>()
                    .abs()
            })
            .fold(0.0, f64::max)
    }

    /// `a''` from `(a, a')` at time `t`.
    fn accelerations(&self, a: &[f64], ad: &[f64], hub: &Cycloid, t: f64) -> Vec<f64> {
        let (_, rate, acc) = hub.at(t);
        let (mass, force) = self.dynamics(a, ad, rate, acc);
        mass.cholesky()
            .expect("the reference mass matrix is positive definite")
            .solve(&force)
            .as_slice()
            .to_vec()
    }

    /// Hub-frame tip deflection every `dt` for `samples` samples, by RK4
    /// with `substeps` steps per sample; also the largest tip slope, rad.
    fn spin_up(&self, hub: &Cycloid, dt: f64, samples: usize, substeps: usize) -> (Vec<f64>, f64) {
        let n = self.ritz();
        let (mut a, mut ad) = (vec![0.0; n], vec![0.0; n]);
        let h = dt / substeps as f64;
        let mut out = Vec::with_capacity(samples);
        let mut slope = 0.0f64;
        let axpy =
            |x: &[f64], y: &[f64], s: f64| -> Vec<f64> { x.iter().zip(y).map(|(x, y)| x + s * y).collect() };
        for sample in 0..samples {
            out.push(self.tip(&a).1);
            slope = slope.max(self.largest_slope(&a));
            for sub in 0..substeps {
                let t = (sample * substeps + sub) as f64 * h;
                let k1a = ad.clone();
                let k1v = self.accelerations(&a, &ad, hub, t);
                let (a2, v2) = (axpy(&a, &k1a, h / 2.0), axpy(&ad, &k1v, h / 2.0));
                let k2v = self.accelerations(&a2, &v2, hub, t + h / 2.0);
                let (a3, v3) = (axpy(&a, &v2, h / 2.0), axpy(&ad, &k2v, h / 2.0));
                let k3v = self.accelerations(&a3, &v3, hub, t + h / 2.0);
                let (a4, v4) = (axpy(&a, &v3, h), axpy(&ad, &k3v, h));
                let k4v = self.accelerations(&a4, &v4, hub, t + h);
                for i in 0..n {
                    a[i] += h / 6.0 * (k1a[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]);
                    ad[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
                }
            }
        }
        (out, slope)
    }

    /// Natural frequencies (rad/s) of small vibration about the straight
    /// strip at rest.
    fn frequencies(&self) -> Vec<f64> {
        let n = self.ritz();
        let (mass, _) = self.dynamics(&vec![0.0; n], &vec![0.0; n], 0.0, 0.0);
        let k = DMatrix::from_diagonal(&self.stiffness);
        let l = mass.cholesky().unwrap().l();
        let li = l.clone().try_inverse().unwrap();
        let a = &li * k * li.transpose();
        let mut w: Vec<f64> = a.symmetric_eigenvalues().iter().map(|x| x.sqrt()).collect();
        w.sort_by(f64::total_cmp);
        w
    }
}

fn peak(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
}

const L: f64 = 0.5;

/// The reference's sample interval: every other sample is the 1 ms grid.
const REFERENCE_DT: f64 = 5e-4;
/// 3 s.
const SAMPLES: usize = 6001;

fn strip_reference(ritz: usize, intervals: usize) -> Elastica {
    let s = common::strip();
    Elastica::new(L, s.flexural_rigidity, s.mass_per_length, ritz, intervals)
}

/// The three spin-ups of the strip (0.5 s cycloidal hub moves): peak tip
/// deflections of 10 %, 21 % and 36 % of the length, the last with slopes
/// beyond 0.5 rad.
const MOVES: [Cycloid; 3] = [
    Cycloid {
        angle: 0.6,
        duration: 0.5,
    },
    Cycloid {
        angle: 1.2,
        duration: 0.5,
    },
    Cycloid {
        angle: 2.2,
        duration: 0.5,
    },
];

/// The reference response of each of [`MOVES`] (8 Ritz functions, 100
/// quadrature intervals, RK4 at 0.125 ms), computed once, and its largest
/// slope.
fn reference(i: usize) -> &'static (Vec<f64>, f64) {
    static CELLS: [std::sync::OnceLock<(Vec<f64>, f64)>; 3] = [
        std::sync::OnceLock::new(),
        std::sync::OnceLock::new(),
        std::sync::OnceLock::new(),
    ];
    CELLS[i].get_or_init(|| strip_reference(8, 100).spin_up(&MOVES[i], REFERENCE_DT, SAMPLES, 4))
}

/// The floating-frame model of the strip (one element per frame when
/// `frames` equals `elements`) on the hub move, sampled every `dt`:
/// the hub-frame tip deflection.
fn model(hub: &Cycloid, elements: usize, frames: usize, dt: f64) -> Vec<f64> {
    let arm = common::single_link(L, elements, 0.0, Payload::default(), common::undamped());
    let mv = Move {
        joint: 0,
        from: 0.0,
        to: hub.angle,
        start: 0.0,
        duration: hub.duration,
        profile: Profile::Cycloidal,
    };
    let options = Options {
        frames_per_link: frames,
        ..Options::default()
    };
    let samples = ((SAMPLES - 1) as f64 * REFERENCE_DT / dt).round() as usize + 1;
    NonlinearSim::new(
        &arm,
        BoundaryCondition::ClampedFree,
        &options,
        &[mv],
        Excitation::None,
        dt,
    )
    .unwrap()
    .run(samples)
    .unwrap()
    .signal(0, Quantity::ElasticDeflection, Derivative::Position)
    .to_vec()
}

/// `max |model - reference| / max |reference|` over 3 s, the reference
/// taken on the model's sample grid.
fn error(model: &[f64], reference: &[f64]) -> f64 {
    let every = (reference.len() - 1) / (model.len() - 1);
    let on_grid: Vec<f64> = reference.iter().step_by(every).copied().collect();
    max_diff(model, &on_grid) / peak(&on_grid)
}

/// The reference's small-vibration frequencies are the cantilever's,
/// `(beta_k L)^2 sqrt(EI / (m L^4))` with `beta L = 1.875104, 4.694091,
/// 7.854757`: a check of its mass (quadrature of the exact kinematics) and
/// stiffness. Ritz on polynomials converges spectrally: within 1e-7 on the
/// first three with 12 functions.
#[test]
fn reference_vibrates_as_the_cantilever() {
    let e = strip_reference(12, 200);
    let unit = (e.flexural_rigidity / (e.mass_per_length * L.powi(4))).sqrt();
    let w = e.frequencies();
    for (k, bl) in [1.875104068711961f64, 4.694091132974175, 7.854757438237613]
        .iter()
        .enumerate()
    {
        let exact = bl * bl * unit;
        assert!(
            ((w[k] - exact) / exact).abs() < 1e-7,
            "mode {k}: {} vs {exact}",
            w[k]
        );
    }
}

/// The reference has converged: with 10 Ritz functions (two more), twice
/// the quadrature intervals and half the step, the 21 % spin-up's tip
/// deflection moves by under 1e-5 of its peak (seen: 3.5e-7), far below
/// the 2e-3 the model is held to.
#[test]
fn reference_has_converged() {
    let (coarse, _) = reference(1);
    let (fine, _) = strip_reference(10, 200).spin_up(&MOVES[1], REFERENCE_DT, SAMPLES, 8);
    let change = max_diff(coarse, &fine) / peak(&fine);
    assert!(change < 1e-5, "reference moved by {change:e} of its peak");
}

/// The issue's criterion: for spin-ups whose peak tip deflection is 10 %
/// and 21 % of the length, the segmented model (16 frames, one element
/// each) at the default 1 ms step follows the geometrically exact
/// reference within 0.2 % of the peak over 3 s (seen: 0.15 % and 0.16 %,
/// most of it the step's phase error: at 0.5 ms, 0.041 % and 0.053 %).
/// One frame per link, the rotating-beam model, is 0.6 % and 2.0 % off, so
/// the test separates the two.
#[test]
fn spin_ups_follow_the_geometrically_exact_reference() {
    for (i, range) in [(0, 0.10..0.12), (1, 0.20..0.22)] {
        let (exact, _) = reference(i);
        let tip = peak(exact) / L;
        assert!(range.contains(&tip), "move {i}: peak {tip} L");
        let segmented = error(&model(&MOVES[i], 16, 16, 1e-3), exact);
        assert!(
            segmented < 2e-3,
            "move {i}: 16 frames at 1 ms, {segmented:e} of the peak"
        );
        let fine_step = error(&model(&MOVES[i], 16, 16, 5e-4), exact);
        assert!(fine_step < 1e-3, "move {i}: 16 frames at 0.5 ms, {fine_step:e}");
        let single = error(&model(&MOVES[i], 16, 1, 5e-4), exact);
        assert!(single > 5e-3, "move {i}: one frame, {single:e}");
    }
}

/// The segmented model converges to the reference as the frames multiply
/// (21 % spin-up, 0.5 ms): 4, 8 and 16 frames on 16 elements are 1.2 %,
/// 0.17 % and 0.053 % off; each doubling must cut the error by at least
/// 2.5 (the local second-order truncation in each frame falls as the
/// square of its length, and its slope with it).
#[test]
fn the_error_falls_as_the_frames_multiply() {
    let (exact, _) = reference(1);
    let errors: Vec<f64> = [4, 8, 16]
        .iter()
        .map(|&f| error(&model(&MOVES[1], 16, f, 5e-4), exact))
        .collect();
    for pair in errors.windows(2) {
        assert!(pair[1] < pair[0] / 2.5, "{errors:?}");
    }
}

/// Slopes beyond 0.5 rad: a spin-up whose tip deflection peaks at 36 % of
/// the length runs to the end and stays within 0.2 % of the reference
/// (seen: 0.083 % at 0.5 ms).
#[test]
fn slopes_beyond_half_a_radian_run_and_agree() {
    let (exact, slope) = reference(2);
    assert!(*slope > 0.5, "reference slope {slope} rad");
    let e = error(&model(&MOVES[2], 16, 16, 5e-4), exact);
    assert!(e < 2e-3, "{e:e} of the peak");
}

/// Splitting the links into frames changes only the nonlinear terms: about
/// the straight arm at rest the three-link arm's frequencies are the same
/// with 1, 2 and 4 frames per link (seen: 4e-9, the dense eigen-solver's
/// round-off), and with damping off a large free motion keeps its energy to
/// 1e-5 as one frame per link does (seen: 1.8e-6 each, the step's).
#[test]
fn frames_keep_the_linear_limit_and_the_energy() {
    use flexarm_core::nonlinear::Nonlinear;
    let arm = common::three_link(8, common::undamped());
    for bc in BoundaryCondition::BOTH {
        let frequencies = |frames: usize| {
            let options = Options {
                frames_per_link: frames,
                ..Options::default()
            };
            let m = Nonlinear::new(&arm, bc, &options).unwrap();
            m.linearised(&vec![0.0; m.size()]).unwrap().0
        };
        let one = frequencies(1);
        for frames in [2, 4] {
            let many = frequencies(frames);
            for (a, b) in one.iter().zip(&many).take(8).filter(|(a, _)| **a > 1e-3) {
                assert!(
                    ((a - b) / a).abs() < 1e-7,
                    "{bc}, {frames} frames: {b} vs {a} rad/s"
                );
            }
        }
    }
    let options = Options {
        frames_per_link: 4,
        spectral_radius: 1.0,
        ..Options::default()
    };
    let excitation = Excitation::InitialState {
        angles: [0.3, -0.5, 0.8],
        velocities: [4.0, 0.0, -4.0],
    };
    let r = NonlinearSim::new(
        &arm,
        BoundaryCondition::PinnedFree,
        &options,
        &[],
        excitation,
        1e-3,
    )
    .unwrap()
    .run(3001)
    .unwrap();
    let drift = common::energy_drift(&r.energy);
    assert!(drift < 1e-5, "energy drift {drift:e}");
}

/// The frame count is checked: 1 to 16, and at most the elements per link.
#[test]
fn the_frame_count_is_checked() {
    use flexarm_core::nonlinear::Nonlinear;
    let arm = common::single_link(L, 8, 0.0, Payload::default(), common::undamped());
    for bad in [0, 9, 17] {
        let options = Options {
            frames_per_link: bad,
            ..Options::default()
        };
        let e = Nonlinear::new(&arm, BoundaryCondition::ClampedFree, &options).unwrap_err();
        assert!(e.to_string().contains("solver.frames_per_link"), "{bad}: {e}");
    }
}

/// Issue 26, defect 6: the frames' error estimate the run reports (and
/// warns by, `nonlinear::frames_error`, `c(frames) d^2` of the peak at a
/// peak tip deflection `d` of the link length) against the geometrically
/// exact reference: for spin-ups of 2.6 % to 21 % deflection and 1, 4 and
/// 8 frames at the default 1 ms step, the measured error less the 16-frame
/// run's (the step's own, 1.5e-3 of the peak here) is within 0.6 to 1.6
/// times the estimate wherever the estimate is above 2e-4 (seen: 0.89 to
/// 1.02; below 2e-4 the difference is the step's and does not scale), and
/// the estimate flags the issue's case (one frame, 17 %: 1.49 % off an
/// ANCF beam) and not the configured 16 frames.
#[test]
fn the_frames_error_estimate_matches_the_reference() {
    use flexarm_core::nonlinear::{frames_error, frames_for, FRAMES_BUDGET};
    for angle in [0.15, 0.3, 0.6, 1.2] {
        let mv = Cycloid { angle, duration: 0.5 };
        let (exact, _) = strip_reference(8, 100).spin_up(&mv, REFERENCE_DT, SAMPLES, 4);
        let tip = peak(&exact) / L;
        let floor = error(&model(&mv, 16, 16, 1e-3), &exact);
        for frames in [1usize, 4, 8] {
            let estimate = frames_error(frames, tip);
            if estimate < 2e-4 {
                continue;
            }
            let measured = error(&model(&mv, 16, frames, 1e-3), &exact) - floor;
            let ratio = measured / estimate;
            assert!(
                (0.6..1.6).contains(&ratio),
                "angle {angle} ({tip:.3} L), {frames} frames: {measured:e} measured, {estimate:e} estimated"
            );
        }
    }
    assert!(frames_error(1, 0.17) > FRAMES_BUDGET);
    assert!(frames_error(16, 0.17) < FRAMES_BUDGET);
    assert_eq!(frames_for(0.17), Some(8));
    assert_eq!(frames_for(0.02), Some(1));
}
