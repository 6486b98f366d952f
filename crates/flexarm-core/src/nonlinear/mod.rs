//! Large-motion arm: a floating-frame finite element multibody model.
//!
//! Each link's elastic deflection `w_i(x)` is measured in a frame attached
//! to its root (clamped there: `w_i(0) = w_i'(0) = 0`), discretised with the
//! same Hermite elements as the linear model. Coordinates:
//!
//! ```text
//!   q = [theta_1 .. theta_k, w_1 (2 n_1 nodal values), .., w_k]
//!   phi_i = phi_{i-1} + s_{i-1} + theta_i          frame angle of link i
//!   R_i   = R_{i-1} + A(phi_{i-1}) (L_{i-1}, d_{i-1})   its root
//! ```
//!
//! with `d`, `s` the tip deflection and tip slope of a link in its own frame.
//! Joint rotations are exact; the kinetic energy of the deformed links is
//! integrated exactly over the shape functions (the per-link invariants
//! `∫ m N`, `∫ m x N`, `∫ m N N^T`), so the mass matrix depends on the
//! configuration and the velocity terms (Coriolis, centrifugal) follow.
//!
//! Centrifugal stiffening: the axial foreshortening `u_f = 1/2 ∫ w'^2` of a
//! link rotating at `omega` adds `-1/2 omega^2 w^T G w` to the kinetic
//! energy, `G = ∫ N' N'^T P(x) dx`, `P(x) = ∫_x^L m xi dxi + m_out L` the
//! centrifugal tension per `omega^2` (`m_out`: everything outboard of the
//! link, carried at its tip). Kept as a term of the Lagrangian, so the model
//! still conserves `T + V` exactly with damping off. Its rotor inertia acts
//! on the frame angle of the link (docs/physics.md §3: the outboard slope).
//!
//! Large deflection ([`Options::frames_per_link`]): each link may be split
//! into segments of whole elements, each a body with its own floating frame
//! welded to the tip tangent of the body inboard (no coordinate of its
//! own), so that each frame carries a small deflection. A split model also
//! lets each body's tip (the next one's root) follow the shortening
//! `1/2 ∫ w'^2` of its centre line and takes each body's own shortened mass
//! `U = ∫ m u_f` into its kinetic energy; its `G` then holds only its own
//! mass (docs/physics-choices.md). Bodies, not links, are what the passes
//! below walk; joints are the first body of each link.
//!
//! Generalized forces come from a recursive pass: frame velocities and
//! accelerations outward, link loads inward ([`Nonlinear::forces`]). The
//! mass matrix is never needed densely in a step: it is constant on the
//! interior elastic coordinates, and the configuration enters only through
//! the joint angles and the tip coordinates of inboard links, so the
//! iteration matrix is solved by a Schur complement on those few
//! coordinates ([`solver`]).

#![allow(clippy::needless_range_loop)] // index loops read better in the numerical kernels

pub mod motion;
pub mod run;
pub mod solver;

use nalgebra::{DMatrix, DVector};

use crate::error::ModelError;
use crate::fem;
use crate::modal::generalized_symmetric;
use crate::model::{Arm, BoundaryCondition, Structural};
pub use motion::{Command, Move, Profile, Spin};
pub use run::{frames_error, frames_for, Alpha, NonlinearSim, State, StepCount, FRAMES_BUDGET};

/// PD servo of a pinned-free joint toward its commanded angle (the
/// arm's [`crate::model::Servo`]).
pub use crate::model::Servo;

/// Links up to this many elastic coordinates (16 elements) keep their
/// scratch on the stack; longer ones take it from the heap.
pub(crate) const SMALL: usize = 32;

/// `len` scratch values: from `stack` when it is long enough, else `heap`.
pub(crate) fn scratch<'a>(stack: &'a mut [f64], heap: &'a mut Vec<f64>, len: usize) -> &'a mut [f64] {
    if len <= stack.len() {
        &mut stack[..len]
    } else {
        heap.resize(len, 0.0);
        &mut heap[..]
    }
}

/// A link's finite element matrix by rows of its band: nodes couple only
/// to their neighbours, so `m_ij = 0` for `|i - j| > 3`, and row `i` keeps
/// `m[i][i - 3 ..= i + 3]` (zeros outside the matrix). A product runs over
/// the input padded by three zeros on each side, seven terms a row.
#[derive(Debug, Clone, Default)]
pub(crate) struct Band {
    rows: Vec<[f64; 7]>,
}

impl Band {
    fn from_dense(m: &DMatrix<f64>) -> Self {
        let n = m.nrows();
        let rows = (0..n)
            .map(|i| {
                let mut r = [0.0; 7];
                for (o, x) in r.iter_mut().enumerate() {
                    let j = i as isize + o as isize - 3;
                    if j >= 0 && (j as usize) < n {
                        *x = m[(i, j as usize)];
                    }
                }
                r
            })
            .collect();
        Band { rows }
    }

    /// `y = B x`.
    #[inline(always)]
    pub(crate) fn apply(&self, x: &[f64], y: &mut [f64]) {
        with_padded(x, |xp| {
            for ((yi, row), win) in y.iter_mut().zip(&self.rows).zip(xp.windows(7)) {
                *yi = band_row(row, win);
            }
        });
    }

    /// `x^T B x`, without forming `B x`.
    #[inline(always)]
    pub(crate) fn quadratic(&self, x: &[f64]) -> f64 {
        with_padded(x, |xp| {
            let mut s = [0.0; 2];
            for (i, (row, win)) in self.rows.iter().zip(xp.windows(7)).enumerate() {
                s[i % 2] += x[i] * band_row(row, win);
            }
            s[0] + s[1]
        })
    }

    /// `y += B x`.
    #[inline(always)]
    pub(crate) fn apply_add(&self, x: &[f64], y: &mut [f64]) {
        with_padded(x, |xp| {
            for ((yi, row), win) in y.iter_mut().zip(&self.rows).zip(xp.windows(7)) {
                *yi += band_row(row, win);
            }
        });
    }
}

#[inline(always)]
fn band_row(row: &[f64; 7], x: &[f64]) -> f64 {
    (row[0] * x[0] + row[1] * x[1])
        + (row[2] * x[2] + row[3] * x[3])
        + (row[4] * x[4] + row[5] * x[5])
        + row[6] * x[6]
}

/// Runs `f` on `x` with three zeros before and after it.
#[inline(always)]
fn with_padded<R>(x: &[f64], f: impl FnOnce(&[f64]) -> R) -> R {
    let n = x.len();
    let mut stack = [0.0; SMALL + 6];
    let mut heap = Vec::new();
    let xp: &mut [f64] = if n + 6 <= stack.len() {
        &mut stack[..n + 6]
    } else {
        heap.resize(n + 6, 0.0);
        &mut heap[..]
    };
    xp[3..n + 3].copy_from_slice(x);
    f(xp)
}

/// `(E w, K w)`, `E = M_t - G` (softening less stiffening).
#[inline(always)]
pub(crate) fn on_deflection(b: &Body, w: &[f64], ew: &mut [f64], kw: &mut [f64]) {
    b.softening_band.apply(w, ew);
    elastic_forces(b, w, kw);
}

/// `K w` element by element in difference form. With `g = (w_j - w_i) /
/// h` the chord slope of an element and `a = w'_i - g`, `b = w'_j - g`
/// (small: `h` times the curvature), its end forces are `+-6 EI / h^2 (a +
/// b)` and its end moments `EI / h (4 a + 2 b)`, `EI / h (2 a + 4 b)`: the
/// same as the Hermite stiffness matrix, but the large nodal deflections
/// cancel (in `w_j - w_i`) before they are multiplied by `EI / h^3`, where
/// the matrix's band sums seven terms of that size per force. With the band
/// form, Newton on 128 and 200 elements per link took 2.7 to 3.0
/// corrections per step, the last ones wandering at 1e-7 of the
/// accelerations; with this one it takes 1.1, as on coarse meshes.
#[inline(always)]
pub(crate) fn elastic_forces(b: &Body, w: &[f64], kw: &mut [f64]) {
    kw.fill(0.0);
    let h = b.element_length;
    let (c_force, c_moment) = (6.0 * b.flexural_rigidity / (h * h), b.flexural_rigidity / h);
    let mut left = (0.0, 0.0);
    for e in 0..b.dofs / 2 {
        let (wi, ti) = left;
        let (wj, tj) = (w[2 * e], w[2 * e + 1]);
        let g = (wj - wi) / h;
        let (a, bb) = (ti - g, tj - g);
        let f = c_force * (a + bb);
        if e > 0 {
            kw[2 * e - 2] += f;
            kw[2 * e - 1] += c_moment * (4.0 * a + 2.0 * bb);
        }
        kw[2 * e] -= f;
        kw[2 * e + 1] += c_moment * (2.0 * a + 4.0 * bb);
        left = (wj, tj);
    }
}

/// `1/2 w^T K w`, the strain energy, element by element in the difference
/// form of [`elastic_forces`]: `EI / h (2 a^2 + 2 a b + 2 b^2)`.
#[inline(always)]
pub(crate) fn strain_energy(b: &Body, w: &[f64]) -> f64 {
    let h = b.element_length;
    let mut left = (0.0, 0.0);
    let mut sum = 0.0;
    for e in 0..b.dofs / 2 {
        let (wi, ti) = left;
        let (wj, tj) = (w[2 * e], w[2 * e + 1]);
        let g = (wj - wi) / h;
        let (a, bb) = (ti - g, tj - g);
        sum += a * a + a * bb + bb * bb;
        left = (wj, tj);
    }
    2.0 * b.flexural_rigidity / h * sum
}

/// `M w'' + C w'` into `out`.
#[inline(always)]
fn on_rates(b: &Body, wd: &[f64], wdd: &[f64], out: &mut [f64]) {
    b.mass_band.apply(wdd, out);
    match &b.rate_damping {
        RateDamping::None => {}
        RateDamping::Dense => gemv(&b.damping, wd, out, 1.0),
        RateDamping::Band(band) => band.apply_add(wd, out),
        RateDamping::LowRank { u, d } => {
            let (n, data) = (u.nrows(), u.as_slice());
            for (k, dk) in d.iter().enumerate() {
                let col = &data[k * n..(k + 1) * n];
                let t = dk * dot(col, wd);
                for (o, c) in out.iter_mut().zip(col) {
                    *o += t * c;
                }
            }
        }
    }
}

/// One link in its floating frame: the constants of its kinetic and
/// strain energy. Local coordinates: nodes 1..=n, `(w, w')` each.
#[derive(Debug, Clone)]
pub(crate) struct Body {
    /// The link this body is part of (0-based).
    pub link: usize,
    /// The joint that turns it relative to its parent's tip, `None` for
    /// a segment welded to the one inboard (the parent's tip tangent).
    pub joint: Option<usize>,
    /// Where it starts along its link's straight centre line, m.
    pub root: f64,
    /// Index of the first elastic coordinate in `q`.
    pub offset: usize,
    pub dofs: usize,
    pub length: f64,
    /// `∫ m` (+ tip mass), `∫ m x`, `∫ m x^2` (+ rotary inertias).
    pub mass_total: f64,
    pub first_moment: f64,
    pub second_moment: f64,
    /// `∫ m N` (translational), `∫ m x N` (+ rotary payload on the tip slope).
    pub a: DVector<f64>,
    pub b: DVector<f64>,
    /// `∫ m N N^T` with every tip mass and rotary inertia.
    pub mass: DMatrix<f64>,
    /// Translational part only (the centrifugal and Coriolis terms).
    pub mass_t: DMatrix<f64>,
    pub stiffness: DMatrix<f64>,
    /// `EI` and the element length of the (uniform) link.
    pub flexural_rigidity: f64,
    pub element_length: f64,
    pub damping: DMatrix<f64>,
    /// Geometric stiffness per `omega^2` (zero when stiffening is off).
    pub geometric: DMatrix<f64>,
    pub mass_band: Band,
    /// `E = M_t - G`: every deflection-dependent inertia term is `E w`.
    pub softening_band: Band,
    /// How `C w'` is applied in a step (`damping` is the same matrix).
    pub rate_damping: RateDamping,
    /// `int N' N'^T` of one element: the axial shortening of the centre
    /// line is `f = 1/2 sum_e w_e^T H_e w_e`.
    pub shortening: nalgebra::Matrix4<f64>,
    /// `F = int N' N'^T mu(x)`, `mu(x)` the body's mass beyond `x` (tip
    /// mass included): `U = 1/2 w^T F w = int m u_f` is how far the
    /// shortening moves the body's first moment inward (segmented models
    /// only; zero with one frame per link).
    pub inward_band: Band,
    /// Whether the tip of the body (the root of the next) follows the
    /// shortening of its centre line (segmented models only).
    pub shortens: bool,
}

/// A link's structural damping as a step applies it: dense on short links;
/// on long ones banded (Rayleigh) or of low rank (the modal ratio on the
/// modes up to [`DAMPING_CUTOFF_HZ`]), so that a step's cost stays linear
/// in the element count.
#[derive(Debug, Clone)]
pub(crate) enum RateDamping {
    /// No structural damping.
    None,
    /// `Body::damping` as it is.
    Dense,
    /// `alpha M + beta K`, by band rows.
    Band(Band),
    /// `U diag(d) U^T`, `U = M Phi` over the damped modes.
    LowRank { u: DMatrix<f64>, d: DVector<f64> },
}

/// Links of at most this many elastic coordinates (32 elements) keep their
/// damping and their iteration block dense (cheapest at that size).
pub(crate) const DENSE_LINK: usize = 64;

/// The modal damping ratio acts on each link's cantilever modes up to this
/// frequency: the linear model's default cutoff at 1 ms, the longest step.
/// The modes above it cannot be followed by the step; its own dissipation
/// (the spectral radius) damps them instead.
pub const DAMPING_CUTOFF_HZ: f64 = 20_000.0;

impl Body {
    pub fn tip(&self) -> (usize, usize) {
        (self.offset + self.dofs - 2, self.offset + self.dofs - 1)
    }

    /// The largest elastic slope `|w'|` at the body's nodes in `q`, rad.
    pub(crate) fn largest_slope(&self, q: &[f64]) -> f64 {
        (0..self.dofs / 2).fold(0.0, |m, node| m.max(q[self.offset + 2 * node + 1].abs()))
    }

    /// `U = 1/2 w^T F w` ([`Body::inward_band`]), with `buf` as scratch.
    #[inline(always)]
    pub(crate) fn inward(&self, w: &[f64], buf: &mut [f64]) -> f64 {
        if !self.shortens {
            return 0.0;
        }
        self.inward_band.apply(w, buf);
        0.5 * dot(buf, w)
    }

    /// `sum_e x_e^T H_e y_e = int x' y'` over the body's elements (its root
    /// node clamped), `H_e` the element's `int N' N'^T`.
    #[inline(always)]
    fn slope_product(&self, x: &[f64], y: &[f64]) -> f64 {
        let h = &self.shortening;
        let mut sum = 0.0;
        let mut left = ([0.0, 0.0], [0.0, 0.0]);
        for e in 0..self.dofs / 2 {
            let xe = [left.0[0], left.0[1], x[2 * e], x[2 * e + 1]];
            let ye = [left.1[0], left.1[1], y[2 * e], y[2 * e + 1]];
            for r in 0..4 {
                let hy = h[(r, 0)] * ye[0] + h[(r, 1)] * ye[1] + h[(r, 2)] * ye[2] + h[(r, 3)] * ye[3];
                sum += xe[r] * hy;
            }
            left = ([x[2 * e], x[2 * e + 1]], [y[2 * e], y[2 * e + 1]]);
        }
        sum
    }

    /// `out -= c H w` (the shortening gradient `H w` scaled by `c`).
    #[inline(always)]
    fn sub_shortening_gradient(&self, w: &[f64], c: f64, out: &mut [f64]) {
        let h = &self.shortening;
        let mut left = [0.0, 0.0];
        for e in 0..self.dofs / 2 {
            let we = [left[0], left[1], w[2 * e], w[2 * e + 1]];
            for r in 0..4 {
                let hw = h[(r, 0)] * we[0] + h[(r, 1)] * we[1] + h[(r, 2)] * we[2] + h[(r, 3)] * we[3];
                if e > 0 || r >= 2 {
                    out[2 * e + r - 2] -= c * hw;
                }
            }
            left = [w[2 * e], w[2 * e + 1]];
        }
    }

    /// The tip of the body in its frame, `r = (L - f, d)` with the axial
    /// shortening `f = 1/2 int w'^2` of the inextensible centre line, and
    /// its first two time derivatives in that frame.
    #[inline(always)]
    fn tip_place(&self, q: &[f64], v: &[f64], a: &[f64]) -> [[f64; 2]; 3] {
        let r = self.offset..self.offset + self.dofs;
        let (w, wd, wdd) = (&q[r.clone()], &v[r.clone()], &a[r]);
        let id = self.dofs - 2;
        if !self.shortens {
            return [[self.length, w[id]], [0.0, wd[id]], [0.0, wdd[id]]];
        }
        let f = 0.5 * self.slope_product(w, w);
        let fd = self.slope_product(w, wd);
        let fdd = self.slope_product(w, wdd) + self.slope_product(wd, wd);
        [[self.length - f, w[id]], [-fd, wd[id]], [-fdd, wdd[id]]]
    }

    /// [`Body::tip_place`] without the accelerations.
    #[inline(always)]
    fn tip_place_velocity(&self, q: &[f64], v: &[f64]) -> [[f64; 2]; 2] {
        let r = self.offset..self.offset + self.dofs;
        let (w, wd) = (&q[r.clone()], &v[r]);
        let id = self.dofs - 2;
        if !self.shortens {
            return [[self.length, w[id]], [0.0, wd[id]]];
        }
        let f = 0.5 * self.slope_product(w, w);
        let fd = self.slope_product(w, wd);
        [[self.length - f, w[id]], [-fd, wd[id]]]
    }
}

/// Velocity and acceleration, in the axes of frame `f`, of the point at
/// `r` (moving at `r'`, `r''` in that frame):
/// `a = a_0 + alpha S r - omega^2 r + 2 omega S r' + r''`, `S` the quarter turn.
#[inline(always)]
fn tip_point(f: &Frame, p: &[[f64; 2]; 3]) -> ([f64; 2], [f64; 2]) {
    let w = f.vel[2];
    let [r, rd, rdd] = p;
    (
        [f.vel[0] - w * r[1] + rd[0], f.vel[1] + w * r[0] + rd[1]],
        [
            f.acc[0] - f.acc[2] * r[1] - w * w * r[0] - 2.0 * w * rd[1] + rdd[0],
            f.acc[1] + f.acc[2] * r[0] - w * w * r[1] + 2.0 * w * rd[0] + rdd[1],
        ],
    )
}

/// Frame of one link: relative rotation `beta` to its parent's tip frame,
/// twist `(v_x, v_y, omega)` and acceleration in its own axes.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Frame {
    pub cos: f64,
    pub sin: f64,
    pub vel: [f64; 3],
    pub acc: [f64; 3],
}

/// The floating-frame model of an arm under one boundary condition.
#[derive(Debug, Clone)]
pub struct Nonlinear {
    /// The condition it models.
    pub bc: BoundaryCondition,
    pub(crate) bodies: Vec<Body>,
    /// Hub friction `b_j` (zero with damping off), N m s/rad.
    pub friction: Vec<f64>,
    /// PD servo gains of each pinned-free joint.
    pub servo: Vec<Servo>,
    /// Whether the centrifugal stiffening term is in.
    pub stiffening: bool,
    /// Floating frames per link ([`Options::frames_per_link`]).
    pub frames_per_link: usize,
    /// Number of joints (and links).
    links: usize,
    size: usize,
}

/// Most floating frames a link may be split into.
pub const MAX_FRAMES_PER_LINK: usize = 16;

/// `f` with scratch for the frames of every body of `model`: on the stack
/// for one frame per link (the hot case), else on the heap.
#[inline(always)]
pub(crate) fn with_frames<R>(model: &Nonlinear, f: impl FnOnce(&mut [Frame]) -> R) -> R {
    let n = model.bodies.len();
    if n <= crate::model::arm::MAX_LINKS {
        let mut frames = [Frame::default(); crate::model::arm::MAX_LINKS];
        f(&mut frames[..n])
    } else {
        f(&mut vec![Frame::default(); n])
    }
}

/// The free partition of the model linearised about a pose at rest.
#[derive(Debug, Clone)]
pub struct Linearisation {
    /// Mass matrix of the free coordinates.
    pub mass: DMatrix<f64>,
    /// Stiffness matrix of the free coordinates (servo springs included).
    pub stiffness: DMatrix<f64>,
    /// Damping matrix of the free coordinates (hub friction, servo rates, structure).
    pub damping: DMatrix<f64>,
}

/// The eigenvalues of the state matrix `a` with `Im >= 0`, ascending in
/// modulus.
fn upper_eigenvalues(a: &DMatrix<f64>) -> Vec<nalgebra::Complex<f64>> {
    let mut lambda: Vec<_> = a
        .complex_eigenvalues()
        .iter()
        .copied()
        .filter(|l| l.im >= 0.0)
        .collect();
    lambda.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
    lambda
}

/// Undamped frequencies (rad/s, ascending) and damped eigenvalues
/// (`Im >= 0`, ascending in modulus) of the lowest modes.
pub type LowestModes = (Vec<f64>, Vec<nalgebra::Complex<f64>>);

impl Linearisation {
    /// Natural frequencies (rad/s, ascending) and mass-normalised shapes.
    pub fn undamped(&self) -> Result<(Vec<f64>, DMatrix<f64>), ModelError> {
        let (lambda, shapes) = generalized_symmetric(&self.mass, &self.stiffness)?;
        Ok((lambda.iter().map(|l| l.max(0.0).sqrt()).collect(), shapes))
    }

    /// The lowest modes, up to `lambda_cut = omega^2` and the next
    /// `beyond`, of a linearisation too large for the dense solvers
    /// (`rigid` zero frequencies): shift-invert Lanczos on the sparse
    /// pencil ([`crate::eigen::lowest_modes`]), the coordinates `last`
    /// ordered last so that their dense rows (the pose couples the joint
    /// angles and inboard tips to every outboard deflection) cause no fill
    /// in the factor. Their damped
    /// eigenvalues are those of the damping projected on these modes
    /// (Rayleigh-Ritz: exact to first order in the damping, the modes
    /// the step cannot see left out). `None`: the dense solvers are needed.
    pub fn lowest(
        &self,
        rigid: usize,
        lambda_cut: f64,
        beyond: usize,
        last: &[usize],
    ) -> Result<Option<LowestModes>, ModelError> {
        let n = self.mass.nrows();
        let order: Vec<usize> = (0..n)
            .filter(|i| !last.contains(i))
            .chain(last.iter().copied())
            .collect();
        let permuted = |m: &DMatrix<f64>| DMatrix::from_fn(n, n, |i, j| m[(order[i], order[j])]);
        let pencil = crate::eigen::SparsePencil::new(
            nalgebra_sparse::CscMatrix::from(&permuted(&self.mass)),
            nalgebra_sparse::CscMatrix::from(&permuted(&self.stiffness)),
        );
        let Some((found, _)) = crate::eigen::lowest_modes(&pencil, rigid, lambda_cut, beyond, None)? else {
            return Ok(None);
        };
        let omega: Vec<f64> = found.lambda.iter().map(|l| l.max(0.0).sqrt()).collect();
        let phi = &found.shapes;
        let c = phi.transpose() * permuted(&self.damping) * phi;
        let m = omega.len();
        let mut a = DMatrix::zeros(2 * m, 2 * m);
        a.view_mut((0, m), (m, m)).fill_with_identity();
        for (i, w) in omega.iter().enumerate() {
            a[(m + i, i)] = -w * w;
        }
        a.view_mut((m, m), (m, m)).copy_from(&(-c));
        Ok(Some((omega, upper_eigenvalues(&a))))
    }

    /// The eigenvalues `lambda` of `[[0, I], [-M^-1 K, -M^-1 C]]` with
    /// `Im >= 0`, ascending in `|lambda|`.
    pub fn eigenvalues(&self) -> Result<Vec<nalgebra::Complex<f64>>, ModelError> {
        let n = self.mass.nrows();
        let chol = self
            .mass
            .clone()
            .cholesky()
            .ok_or(ModelError::MassNotPositiveDefinite("nonlinear mass matrix"))?;
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        a.view_mut((0, n), (n, n)).fill_with_identity();
        a.view_mut((n, 0), (n, n))
            .copy_from(&(-chol.solve(&self.stiffness)));
        a.view_mut((n, n), (n, n))
            .copy_from(&(-chol.solve(&self.damping)));
        Ok(upper_eigenvalues(&a))
    }
}

/// Model options beyond the arm (the servo gains are the arm's joints').
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Centrifugal (geometric) stiffening; off only to show what it does.
    pub stiffening: bool,
    /// Spectral radius at infinity of the generalized-alpha step, `0..=1`
    /// ([`run::Alpha`]): 1 is the average-acceleration rule (no numerical
    /// dissipation), smaller values damp the modes the step does not
    /// resolve.
    pub spectral_radius: f64,
    /// Floating frames per link, `1..=`[`MAX_FRAMES_PER_LINK`] (at most the
    /// link's element count): each link is split into this many segments
    /// of whole elements, each with its own frame, welded to the tip
    /// tangent of the one inboard. 1 is one frame per link; more follow
    /// larger deflections (the deflection each frame carries, and the
    /// error of the second-order foreshortening in it, shrink with the
    /// segment), docs/physics-choices.md.
    pub frames_per_link: usize,
    /// The input shaper the commanded moves are convolved with
    /// ([`motion::Command::shaped`]), if any.
    pub shaper: Option<crate::control::shaper::Shaper>,
}

/// The default [`Options::spectral_radius`].
pub const DEFAULT_SPECTRAL_RADIUS: f64 = 0.9;

impl Default for Options {
    /// Stiffening on, spectral radius [`DEFAULT_SPECTRAL_RADIUS`], one
    /// frame per link.
    fn default() -> Self {
        Options {
            stiffening: true,
            spectral_radius: DEFAULT_SPECTRAL_RADIUS,
            frames_per_link: 1,
            shaper: None,
        }
    }
}

fn element_dofs(e: usize) -> [Option<usize>; 4] {
    if e == 0 {
        [None, None, Some(0), Some(1)]
    } else {
        [Some(2 * e - 2), Some(2 * e - 1), Some(2 * e), Some(2 * e + 1)]
    }
}

fn assemble(target: &mut DMatrix<f64>, e: usize, m: &nalgebra::Matrix4<f64>) {
    let dofs = element_dofs(e);
    for (r, dr) in dofs.iter().enumerate() {
        for (c, dc) in dofs.iter().enumerate() {
            if let (Some(i), Some(j)) = (dr, dc) {
                target[(*i, *j)] += m[(r, c)];
            }
        }
    }
}

impl Nonlinear {
    /// The model of `arm` under `bc`.
    pub fn new(arm: &Arm, bc: BoundaryCondition, options: &Options) -> Result<Self, ModelError> {
        let k = arm.joint_count();
        if bc == BoundaryCondition::Servo {
            return Err(ModelError::Unsupported(
                "the nonlinear model has no separate servo condition: its pinned-free joints \
                 carry the servo (servo_kp, servo_kd); use --bc pinned-free",
            ));
        }
        let (mp, ip) = arm.payload.effective();
        let links = arm.links();
        let joints = arm.joints();
        let frames = options.frames_per_link;
        if frames == 0 || frames > MAX_FRAMES_PER_LINK {
            return Err(ModelError::OutOfRange {
                what: "solver.frames_per_link",
                index: 0,
                value: frames as f64,
                allowed: "1 to 16",
            });
        }
        if let Some(i) = links.iter().position(|l| l.elements < frames) {
            return Err(ModelError::OutOfRange {
                what: "solver.frames_per_link, more than the elements of link",
                index: i + 1,
                value: frames as f64,
                allowed: "at most the link's elements (a frame holds whole elements)",
            });
        }
        // One frame per link: the rotating-beam model, whose centrifugal
        // tension (own mass and everything outboard, per omega^2 about the
        // link's root) is a term of the kinetic energy; the chain keeps each
        // tip at (L, d). More: each body's tip follows the shortening of its
        // centre line, so the outboard bodies' loads and the root's axial
        // acceleration tension it through the chain (docs/physics-choices.md).
        let segmented = frames > 1;
        // Mass outboard of each link's tip (its tip mass included).
        let outboard: Vec<f64> = (0..k)
            .map(|i| {
                let beyond: f64 = (i + 1..k)
                    .map(|j| links[j].length * links[j].section.mass_per_length + joints[j].mass)
                    .sum();
                beyond + mp
            })
            .collect();
        if frames > 1 && arm.damping.enabled && matches!(arm.damping.structural, Structural::ModalRatio(_)) {
            // Each segment's own modes lie far above its link's: a modal
            // ratio on them would not damp the link's modes as it says.
            return Err(ModelError::Unsupported(
                "more than one floating frame per link takes Rayleigh structural damping \
                 (damping.rayleigh_alpha, damping.rayleigh_beta: the stiffness part is the \
                 link's exactly) or none (damping.enabled = false), not a modal ratio",
            ));
        }
        let mut bodies = Vec::with_capacity(k * frames);
        let mut offset = k;
        for (i, link) in links.iter().enumerate() {
            let h = link.length / link.elements as f64;
            let m = link.section.mass_per_length;
            let mut done = 0;
            for segment in 0..frames {
                // Whole elements per segment, the spare ones inboard.
                let elements = link.elements / frames + usize::from(segment < link.elements % frames);
                let root = done as f64 * h;
                done += elements;
                let (first, last) = (segment == 0, segment + 1 == frames);
                let n = 2 * elements;
                let l = elements as f64 * h;
                let mut body = Body {
                    link: i,
                    joint: first.then_some(i),
                    root,
                    offset,
                    dofs: n,
                    length: l,
                    mass_total: m * l,
                    first_moment: m * l * l / 2.0,
                    second_moment: m * l * l * l / 3.0
                        + if first { joints[i].reflected_inertia() } else { 0.0 },
                    a: DVector::zeros(n),
                    b: DVector::zeros(n),
                    mass: DMatrix::zeros(n, n),
                    mass_t: DMatrix::zeros(n, n),
                    stiffness: DMatrix::zeros(n, n),
                    flexural_rigidity: link.section.flexural_rigidity,
                    element_length: h,
                    damping: DMatrix::zeros(n, n),
                    geometric: DMatrix::zeros(n, n),
                    mass_band: Band::default(),
                    softening_band: Band::default(),
                    rate_damping: RateDamping::None,
                    shortening: nalgebra::Matrix4::zeros(),
                    inward_band: Band::default(),
                    shortens: segmented,
                };
                let ke = fem::element_stiffness(link.section.flexural_rigidity, h);
                let me = fem::element_mass(m, h);
                for (s, wq) in fem::gauss4() {
                    let dn = fem::shape_dx(s, h);
                    body.shortening += dn * dn.transpose() * (wq * h);
                }
                // The point mass at the body's tip (the next joint's motor, or
                // the payload): the outboard bodies are carried by the chain,
                // whose roots follow the shortened tip.
                let tip_mass = match (last, i + 1 < k) {
                    (false, _) => 0.0,
                    (true, true) => joints[i + 1].mass,
                    (true, false) => mp,
                };
                let mut inward = DMatrix::zeros(n, n);
                for e in 0..elements {
                    assemble(&mut body.stiffness, e, &ke);
                    assemble(&mut body.mass_t, e, &me);
                    let mut ge = nalgebra::Matrix4::zeros();
                    let mut fe = nalgebra::Matrix4::zeros();
                    for (s, wq) in fem::gauss4() {
                        let x = (e as f64 + s) * h;
                        let nv = fem::shape(s, h);
                        let dn = fem::shape_dx(s, h);
                        // Centrifugal tension per omega^2 of the body's own
                        // mass turning about its root (and, with one frame
                        // per link, of the links outboard).
                        let carried = if segmented { tip_mass } else { outboard[i] };
                        let tension = m * (l * l - x * x) / 2.0 + carried * l;
                        ge += dn * dn.transpose() * (tension * wq * h);
                        fe += dn * dn.transpose() * ((m * (l - x) + tip_mass) * wq * h);
                        for (r, d) in element_dofs(e).iter().enumerate() {
                            if let Some(d) = d {
                                body.a[*d] += m * wq * h * nv[r];
                                body.b[*d] += m * wq * h * x * nv[r];
                            }
                        }
                    }
                    if options.stiffening {
                        assemble(&mut body.geometric, e, &ge);
                        if segmented {
                            assemble(&mut inward, e, &fe);
                        }
                    }
                }
                body.inward_band = Band::from_dense(&inward);
                let (d, s) = (n - 2, n - 1);
                if last {
                    body.mass_total += tip_mass;
                    body.first_moment += tip_mass * l;
                    body.second_moment += tip_mass * l * l;
                    body.a[d] += tip_mass;
                    body.b[d] += tip_mass * l;
                    body.mass_t[(d, d)] += tip_mass;
                }
                body.mass = body.mass_t.clone();
                if last && i + 1 == k {
                    body.second_moment += ip;
                    body.b[s] += ip;
                    body.mass[(s, s)] += ip;
                }
                (body.damping, body.rate_damping) = structural_damping(arm, &body.mass, &body.stiffness)?;
                body.mass_band = Band::from_dense(&body.mass);
                body.softening_band = Band::from_dense(&(&body.mass_t - &body.geometric));
                offset += n;
                bodies.push(body);
            }
        }
        Ok(Nonlinear {
            bc,
            bodies,
            friction: (0..k).map(|j| arm.hub_friction(j)).collect(),
            servo: arm.joints().iter().map(|j| j.servo).collect(),
            stiffening: options.stiffening,
            frames_per_link: frames,
            links: k,
            size: offset,
        })
    }

    /// Number of coordinates.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Number of joints (and links).
    pub fn joints(&self) -> usize {
        self.links
    }

    /// Number of bodies (floating frames): the links times
    /// [`Nonlinear::frames_per_link`].
    pub fn bodies(&self) -> usize {
        self.bodies.len()
    }

    /// The rotation of body `b` relative to its parent's tip tangent (the
    /// hub for body 0) in the coordinates, rates or accelerations `x`: its
    /// joint's angle plus the parent's tip slope.
    #[inline(always)]
    fn turn(&self, b: usize, x: &[f64]) -> f64 {
        let slope = if b > 0 { x[self.bodies[b - 1].tip().1] } else { 0.0 };
        slope + self.bodies[b].joint.map_or(0.0, |j| x[j])
    }

    /// Coordinates, rates or accelerations `x` of this model as the linear
    /// pinned-free model's physical coordinates, linearised about the
    /// straight pose (docs/physics.md §11.6): `theta_1`, then each link's
    /// nodes (absolute transverse displacement and slope), the root slope
    /// of links 2 and 3 before their nodes. Body `b` of frame angle `phi_b`
    /// and root displacement `R_b` puts its node at `x` on `R_b + phi_b x +
    /// w_b(x)` with slope `phi_b + w_b'(x)`; `phi_b` is its turn on its
    /// parent's tip tangent, `R_{b+1} = R_b + phi_b L_b + d_b`. `None` where
    /// the joints are prescribed (clamped-free).
    pub fn linear_coordinates(&self, x: &[f64]) -> Option<Vec<f64>> {
        if self.prescribed() > 0 {
            return None;
        }
        let mut out = Vec::with_capacity(self.size() + self.joints());
        let (mut phi, mut root) = (0.0, 0.0);
        for (b, body) in self.bodies.iter().enumerate() {
            if b > 0 {
                let last = &self.bodies[b - 1];
                let (d, _) = last.tip();
                root += phi * last.length + x[d];
            }
            phi = if b > 0 { phi } else { 0.0 } + self.turn(b, x);
            if body.joint.is_some() {
                // A link's first body: theta_1, or the link's root slope.
                out.push(phi);
            }
            for node in 0..body.dofs / 2 {
                let at = (node + 1) as f64 * body.element_length;
                let (w, slope) = (x[body.offset + 2 * node], x[body.offset + 2 * node + 1]);
                out.push(root + phi * at + w);
                out.push(phi + slope);
            }
        }
        Some(out)
    }

    /// The first and the last body of link `i`.
    pub(crate) fn link_bodies(&self, i: usize) -> (usize, usize) {
        let f = self.frames_per_link;
        (i * f, i * f + f - 1)
    }

    /// Joint angles are prescribed (clamped-free) or free (pinned-free).
    pub fn prescribed(&self) -> usize {
        if self.bc.joints_free() {
            0
        } else {
            self.joints()
        }
    }

    /// Frames of every link: outward pass over `(q, v, a)`.
    #[inline(always)]
    pub(crate) fn frames(&self, q: &[f64], v: &[f64], a: &[f64], frames: &mut [Frame]) {
        for i in 0..self.bodies.len() {
            frames[i] = if i == 0 {
                Frame {
                    cos: 1.0,
                    sin: 0.0,
                    vel: [0.0, 0.0, v[0]],
                    acc: [0.0, 0.0, a[0]],
                }
            } else {
                let p = &self.bodies[i - 1];
                let f = frames[i - 1];
                let (vt, at) = tip_point(&f, &p.tip_place(q, v, a));
                let w = f.vel[2];
                let (sin, cos) = self.turn(i, q).sin_cos();
                Frame {
                    cos,
                    sin,
                    vel: [
                        cos * vt[0] + sin * vt[1],
                        -sin * vt[0] + cos * vt[1],
                        w + self.turn(i, v),
                    ],
                    acc: [
                        cos * at[0] + sin * at[1],
                        -sin * at[0] + cos * at[1],
                        f.acc[2] + self.turn(i, a),
                    ],
                }
            };
        }
    }

    /// Relative rotations `(cos, sin)` of every body to its parent's tip.
    pub(crate) fn rotations(&self, q: &[f64], r: &mut [(f64, f64)]) {
        r[0] = (1.0, 0.0);
        for i in 1..self.bodies.len() {
            let (s, c) = self.turn(i, q).sin_cos();
            r[i] = (c, s);
        }
    }

    /// Frame twists only (the velocity half of [`Nonlinear::frames`]).
    #[inline(always)]
    pub(crate) fn frames_velocity(&self, q: &[f64], v: &[f64], rot: &[(f64, f64)], frames: &mut [Frame]) {
        for i in 0..self.bodies.len() {
            frames[i].vel = if i == 0 {
                [0.0, 0.0, v[0]]
            } else {
                let p = &self.bodies[i - 1];
                let f = frames[i - 1];
                let [r, rd] = p.tip_place_velocity(q, v);
                let w = f.vel[2];
                let vt = [f.vel[0] - w * r[1] + rd[0], f.vel[1] + w * r[0] + rd[1]];
                let (cos, sin) = rot[i];
                [
                    cos * vt[0] + sin * vt[1],
                    -sin * vt[0] + cos * vt[1],
                    w + self.turn(i, v),
                ]
            };
        }
    }

    /// Generalized forces `Q = M(q) a + h(q, v) + K q + C v` (inertia with
    /// the velocity terms and centrifugal stiffening, elastic and structural
    /// forces; no joint torque or hub friction) into `out`.
    #[inline(always)]
    pub fn forces(&self, q: &[f64], v: &[f64], a: &[f64], out: &mut [f64]) {
        with_frames(self, |frames| {
            self.frames(q, v, a, frames);
            self.loads::<true>(q, v, a, frames, out);
        });
    }

    /// The joint rows of [`Nonlinear::forces`] only, into `out` (one value
    /// per joint), with the frames of `(q, v, a)` already computed: the
    /// torques the joints carry. Skips the deflection rows.
    #[inline(always)]
    pub(crate) fn joint_forces(&self, q: &[f64], v: &[f64], a: &[f64], frames: &[Frame], out: &mut [f64]) {
        self.loads::<false>(q, v, a, frames, out);
    }

    /// The inward pass of [`Nonlinear::forces`] over the frames of `(q, v,
    /// a)`: every row (`ROWS`), or the joint rows only (`out` then holds
    /// one value per joint).
    #[inline(always)]
    fn loads<const ROWS: bool>(&self, q: &[f64], v: &[f64], a: &[f64], frames: &[Frame], out: &mut [f64]) {
        out.fill(0.0);
        let mut child: Option<(f64, f64, f64)> = None; // (F_x, F_y, N) of body i+1, its axes
        for i in (0..self.bodies.len()).rev() {
            let body = &self.bodies[i];
            let f = frames[i];
            let r = body.offset..body.offset + body.dofs;
            let (w, wd, wdd) = (&q[r.clone()], &v[r.clone()], &a[r.clone()]);
            let [ax, ay, alpha] = f.acc;
            let omega = f.vel[2];
            let aw = dot(body.a.as_slice(), w);
            let awd = dot(body.a.as_slice(), wd);
            let awdd = dot(body.a.as_slice(), wdd);
            let bwdd = dot(body.b.as_slice(), wdd);
            let out_w: &mut [f64] = if ROWS { &mut out[r.clone()] } else { &mut [] };
            // M w'' + K w + C w' - omega^2 (M_t - G) w + a a_y + b alpha
            let nd = body.dofs;
            let mut stack = [0.0; 2 * SMALL];
            let mut heap = Vec::new();
            let buf = scratch(&mut stack, &mut heap, 2 * nd);
            let (ew, kw) = buf.split_at_mut(nd);
            if ROWS {
                on_deflection(body, w, ew, kw);
                on_rates(body, wd, wdd, out_w);
            } else {
                body.softening_band.apply(w, ew);
            }
            let wew = dot(ew, w);
            let wewd = dot(ew, wd);
            let w2 = omega * omega;
            // The shortening's inward shift U of the first moment, with
            // the root's axial acceleration: -a_x F w on the deflection.
            let (mut inward, mut inward_d, mut inward_dd) = (0.0, 0.0, 0.0);
            if body.shortens {
                let mut stack = [0.0; 2 * SMALL];
                let mut heap = Vec::new();
                let buf = scratch(&mut stack, &mut heap, 2 * nd);
                let (fw, fwd) = buf.split_at_mut(nd);
                body.inward_band.apply(w, fw);
                body.inward_band.apply(wd, fwd);
                inward = 0.5 * dot(fw, w);
                inward_d = dot(fw, wd);
                inward_dd = dot(fw, wdd) + dot(fwd, wd);
                if ROWS {
                    for j in 0..nd {
                        out_w[j] -= ax * fw[j];
                    }
                }
            }
            if ROWS {
                for j in 0..nd {
                    out_w[j] += kw[j] - w2 * ew[j];
                }
                for j in 0..nd {
                    out_w[j] += body.a[j] * ay + body.b[j] * alpha;
                }
            }
            let first = body.first_moment - inward;
            let mut fx =
                body.mass_total * ax - alpha * aw - omega * omega * first - 2.0 * omega * awd - inward_dd;
            let mut fy =
                body.mass_total * ay + alpha * first - omega * omega * aw + awdd - 2.0 * omega * inward_d;
            let mut n =
                -ax * aw + ay * first + alpha * (body.second_moment + wew) + 2.0 * omega * wewd + bwdd;
            if let Some((cx, cy, cn)) = child {
                // The child's load at the shortened tip (L - f, d): its
                // axial part works through the shortening, -px H w.
                let g = frames[i + 1];
                let (px, py) = (g.cos * cx - g.sin * cy, g.sin * cx + g.cos * cy);
                let (id, is) = body.tip();
                let d = q[id];
                let mut reach = body.length;
                if body.shortens {
                    reach -= 0.5 * body.slope_product(w, w);
                    if ROWS {
                        body.sub_shortening_gradient(w, px, &mut out[r.clone()]);
                    }
                }
                fx += px;
                fy += py;
                n += cn + reach * py - d * px;
                if ROWS {
                    out[id] += py;
                    out[is] += cn;
                }
            }
            if let Some(j) = body.joint {
                out[j] = n;
            }
            child = Some((fx, fy, n));
        }
    }

    /// Kinetic energy (with the foreshortening term) and strain energy, J.
    #[inline(always)]
    pub fn energy(&self, q: &[f64], v: &[f64]) -> (f64, f64) {
        let mut rot = vec![(1.0, 0.0); self.bodies.len()];
        self.rotations(q, &mut rot);
        with_frames(self, |frames| {
            self.frames_velocity(q, v, &rot, frames);
            self.energy_in(q, v, frames)
        })
    }

    /// [`Nonlinear::energy`] with the frames of `(q, v)` already computed.
    #[inline(always)]
    pub(crate) fn energy_in(&self, q: &[f64], v: &[f64], frames: &[Frame]) -> (f64, f64) {
        let (mut t, mut u) = (0.0, 0.0);
        for (i, body) in self.bodies.iter().enumerate() {
            let r = body.offset..body.offset + body.dofs;
            let (w, wd) = (&q[r.clone()], &v[r]);
            let [vx, vy, omega] = frames[i].vel;
            let nd = body.dofs;
            let (mut inward, mut inward_d) = (0.0, 0.0);
            if body.shortens {
                let mut stack = [0.0; SMALL];
                let mut heap = Vec::new();
                let fw = scratch(&mut stack, &mut heap, nd);
                body.inward_band.apply(w, fw);
                (inward, inward_d) = (0.5 * dot(fw, w), dot(fw, wd));
            }
            let wdmwd = body.mass_band.quadratic(wd);
            let wew = body.softening_band.quadratic(w);
            u += strain_energy(body, w);
            t += 0.5
                * (body.mass_total * (vx * vx + vy * vy)
                    - 2.0 * vx * omega * dot(body.a.as_slice(), w)
                    - 2.0 * vx * inward_d
                    + 2.0 * vy * omega * (body.first_moment - inward)
                    + omega * omega * (body.second_moment + wew)
                    + 2.0 * vy * dot(body.a.as_slice(), wd)
                    + 2.0 * omega * dot(body.b.as_slice(), wd)
                    + wdmwd);
        }
        (t, u)
    }

    /// Mass matrix `M(q)`, column by column from [`Nonlinear::forces`]
    /// (exact: the forces are linear in the accelerations).
    pub fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64> {
        let n = self.size;
        let zero = vec![0.0; n];
        let mut base = vec![0.0; n];
        self.forces(q, &zero, &zero, &mut base);
        let mut m = DMatrix::zeros(n, n);
        let mut e = vec![0.0; n];
        let mut col = vec![0.0; n];
        for j in 0..n {
            e[j] = 1.0;
            self.forces(q, &zero, &e, &mut col);
            e[j] = 0.0;
            for i in 0..n {
                m[(i, j)] = col[i] - base[i];
            }
        }
        (&m + m.transpose()) * 0.5
    }

    /// Elastic stiffness (block diagonal over the links).
    pub fn stiffness_matrix(&self) -> DMatrix<f64> {
        let n = self.size;
        let mut k = DMatrix::zeros(n, n);
        for b in &self.bodies {
            k.view_mut((b.offset, b.offset), (b.dofs, b.dofs))
                .copy_from(&b.stiffness);
        }
        k
    }

    /// The free partition linearised about the pose `q` at rest: mass,
    /// stiffness (with the pinned-free servos' `kp`) and damping
    /// (structural, hub friction and the servos' `kd`).
    pub fn linearisation(&self, q: &[f64]) -> Linearisation {
        let p = self.prescribed();
        let n = self.size - p;
        let free = |m: DMatrix<f64>| m.view((p, p), (n, n)).into_owned();
        let mut c = DMatrix::zeros(self.size, self.size);
        for b in &self.bodies {
            c.view_mut((b.offset, b.offset), (b.dofs, b.dofs))
                .copy_from(&b.damping);
        }
        let (mass, mut stiffness, mut damping) =
            (free(self.mass_matrix(q)), free(self.stiffness_matrix()), free(c));
        if p == 0 {
            for (j, s) in self.servo.iter().enumerate() {
                stiffness[(j, j)] += s.kp;
                damping[(j, j)] += s.kd + self.friction[j];
            }
        }
        Linearisation {
            mass,
            stiffness,
            damping,
        }
    }

    /// Natural frequencies (rad/s, ascending) and mass-normalised shapes of
    /// the linearisation about `q` ([`Linearisation::undamped`]).
    pub fn linearised(&self, q: &[f64]) -> Result<(Vec<f64>, DMatrix<f64>), ModelError> {
        self.linearisation(q).undamped()
    }

    /// Damped eigenvalues of the linearisation about `q`
    /// ([`Linearisation::eigenvalues`]).
    pub fn linearised_eigenvalues(&self, q: &[f64]) -> Result<Vec<nalgebra::Complex<f64>>, ModelError> {
        self.linearisation(q).eigenvalues()
    }

    /// Every node of the deformed arm in the plane, joint 1 first: `(x, z)`
    /// in m, and the index of each joint among them.
    pub fn node_positions(&self, q: &[f64]) -> (Vec<(f64, f64)>, Vec<usize>) {
        let (mut root, mut phi) = ((0.0, 0.0), 0.0);
        let mut pts = vec![(0.0, 0.0)];
        let mut joints = Vec::with_capacity(self.joints());
        for (i, body) in self.bodies.iter().enumerate() {
            if body.joint.is_some() {
                joints.push(pts.len() - 1);
            }
            phi += self.turn(i, q);
            let (s, c) = phi.sin_cos();
            let nodes = body.dofs / 2;
            let h = body.length / nodes as f64;
            let w = &q[body.offset..body.offset + body.dofs];
            // The shortening up to each node, element by element.
            let mut shortened = 0.0;
            let mut left = [0.0, 0.0];
            for a in 1..=nodes {
                if body.shortens {
                    let we = [left[0], left[1], w[2 * a - 2], w[2 * a - 1]];
                    let hw = body.shortening * nalgebra::Vector4::from(we);
                    shortened += 0.5 * nalgebra::Vector4::from(we).dot(&hw);
                    left = [w[2 * a - 2], w[2 * a - 1]];
                }
                let (x, y) = (a as f64 * h - shortened, w[2 * a - 2]);
                pts.push((root.0 + c * x - s * y, root.1 + s * x + c * y));
            }
            root = *pts.last().expect("a node");
        }
        (pts, joints)
    }

    /// Root and tip of every body in the plane, each as `[position,
    /// velocity, acceleration]` (`x` along the straight arm at zero joint
    /// angles), with the body's angle, from the frames of `(q, v, a)`:
    /// handed to `visit` body by body, outward.
    #[inline(always)]
    fn body_motion(
        &self,
        q: &[f64],
        v: &[f64],
        a: &[f64],
        frames: &[Frame],
        mut visit: impl FnMut(usize, &BodyMotion),
    ) {
        let (mut root, mut phi) = ([0.0, 0.0], 0.0);
        for (i, body) in self.bodies.iter().enumerate() {
            let f = frames[i];
            phi += self.turn(i, q);
            let place = body.tip_place(q, v, a);
            let (vt, at) = tip_point(&f, &place);
            let (s, c) = phi.sin_cos();
            let rot = |p: [f64; 2]| [c * p[0] - s * p[1], s * p[0] + c * p[1]];
            let local = rot(place[0]);
            let tip = [root[0] + local[0], root[1] + local[1]];
            visit(
                i,
                &BodyMotion {
                    angle: phi,
                    root: [root, rot([f.vel[0], f.vel[1]]), rot([f.acc[0], f.acc[1]])],
                    tip: [tip, rot(vt), rot(at)],
                },
            );
            root = tip;
        }
    }

    /// Tip positions `(x_i, z_i)` of every link in the plane, with their
    /// velocities and accelerations (`x` along the straight arm at zero
    /// joint angles), from the frames of `(q, v, a)`.
    #[inline(always)]
    pub(crate) fn tip_motion(
        &self,
        q: &[f64],
        v: &[f64],
        a: &[f64],
        frames: &[Frame],
    ) -> [[[f64; 2]; 3]; crate::model::arm::MAX_LINKS] {
        let mut out = [[[0.0; 2]; 3]; crate::model::arm::MAX_LINKS];
        self.body_motion(q, v, a, frames, |i, m| {
            if i + 1 == self.bodies.len() || self.bodies[i + 1].joint.is_some() {
                out[self.bodies[i].link] = m.tip;
            }
        });
        out
    }

    /// Each link's tip deflection in its root frame (the frame of its first
    /// body), with its rate and acceleration in that rotating frame, m,
    /// m/s, m/s^2. One frame per link: the tip coordinate itself; more:
    /// the tip's place relative to the root, `r = R_0^T (p - p_0)`,
    /// `r' = R_0^T (v - v_0) - omega S r`, `r'' = R_0^T (a - a_0) - alpha
    /// S r + omega^2 r - 2 omega S r'` (`S` the quarter turn), its
    /// transverse part.
    #[inline(always)]
    pub(crate) fn link_deflections(
        &self,
        q: &[f64],
        v: &[f64],
        a: &[f64],
        frames: &[Frame],
    ) -> [[f64; 3]; crate::model::arm::MAX_LINKS] {
        let mut out = [[0.0; 3]; crate::model::arm::MAX_LINKS];
        if self.frames_per_link == 1 {
            for (i, o) in out.iter_mut().enumerate().take(self.joints()) {
                let d = self.bodies[i].tip().0;
                *o = [q[d], v[d], a[d]];
            }
            return out;
        }
        let mut root = BodyMotion::default();
        self.body_motion(q, v, a, frames, |i, m| {
            let link = self.bodies[i].link;
            let (first, last) = self.link_bodies(link);
            if i == first {
                root = *m;
            }
            if i != last {
                return;
            }
            let (s, c) = root.angle.sin_cos();
            let back = |p: [f64; 2], o: [f64; 2]| {
                let d = [p[0] - o[0], p[1] - o[1]];
                [c * d[0] + s * d[1], -s * d[0] + c * d[1]]
            };
            let (omega, alpha) = (frames[first].vel[2], frames[first].acc[2]);
            let r = back(m.tip[0], root.root[0]);
            let rv = back(m.tip[1], root.root[1]);
            let rd = [rv[0] + omega * r[1], rv[1] - omega * r[0]];
            let ra = back(m.tip[2], root.root[2]);
            let rdd_y = ra[1] - alpha * r[0] + omega * omega * r[1] - 2.0 * omega * rd[0];
            out[link] = [r[1], rd[1], rdd_y];
        });
        out
    }
}

/// Where one body is: its angle in the plane, and its root and tip as
/// `[position, velocity, acceleration]`.
#[derive(Debug, Clone, Copy, Default)]
struct BodyMotion {
    angle: f64,
    root: [[f64; 2]; 3],
    tip: [[f64; 2]; 3],
}

/// A link's structural damping matrix, and how a step applies it
/// ([`RateDamping`]): the modal ratio `zeta` on the link's cantilever modes
/// up to [`DAMPING_CUTOFF_HZ`], `C = sum_k 2 zeta omega_k (M phi_k)(M
/// phi_k)^T`, or Rayleigh `alpha M + beta K`.
fn structural_damping(
    arm: &Arm,
    m: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, RateDamping), ModelError> {
    let n = m.nrows();
    if !arm.damping.enabled {
        return Ok((DMatrix::zeros(n, n), RateDamping::None));
    }
    Ok(match arm.damping.structural {
        Structural::ModalRatio(zeta) => {
            let (lambda, phi) = generalized_symmetric(m, k)?;
            let cut = std::f64::consts::TAU * DAMPING_CUTOFF_HZ;
            let kept: Vec<usize> = (0..n)
                .filter(|&i| {
                    let w = lambda[i].max(0.0).sqrt();
                    w <= cut && zeta * w > 0.0
                })
                .collect();
            let d = DVector::from_iterator(
                kept.len(),
                kept.iter().map(|&i| 2.0 * zeta * lambda[i].max(0.0).sqrt()),
            );
            let u = m * phi.select_columns(&kept);
            let dense = &u * DMatrix::from_diagonal(&d) * u.transpose();
            let how = if kept.is_empty() {
                RateDamping::None
            } else if n <= DENSE_LINK {
                RateDamping::Dense
            } else {
                RateDamping::LowRank { u, d }
            };
            (dense, how)
        }
        Structural::Rayleigh { alpha, beta } => {
            let dense = m * alpha + k * beta;
            let how = if alpha == 0.0 && beta == 0.0 {
                RateDamping::None
            } else if n <= DENSE_LINK {
                RateDamping::Dense
            } else {
                RateDamping::Band(Band::from_dense(&dense))
            };
            (dense, how)
        }
    })
}

/// Dot product with four running sums (the additions pipeline; the order
/// is fixed, so results do not depend on the CPU).
#[inline(always)]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a4, b4) = (a[..n].chunks_exact(4), b[..n].chunks_exact(4));
    let (ra, rb) = (a4.remainder(), b4.remainder());
    let mut s = [0.0; 4];
    for (x, y) in a4.zip(b4) {
        for k in 0..4 {
            s[k] += x[k] * y[k];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

/// `y = m x + beta y` for a small dense column-major matrix (`beta` 0 or 1).
#[inline(always)]
pub(crate) fn gemv(m: &DMatrix<f64>, x: &[f64], y: &mut [f64], beta: f64) {
    let (n, data) = (m.nrows(), m.as_slice());
    if beta == 0.0 {
        y.fill(0.0);
    }
    for (j, xj) in x.iter().enumerate() {
        if *xj != 0.0 {
            let col = &data[j * n..(j + 1) * n];
            for (yi, mij) in y.iter_mut().zip(col) {
                *yi += mij * xj;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The difference form of `K w` is the Hermite stiffness matrix: on a
    /// rough deflection of every link of the lab arm at 1, 8 and 200
    /// elements it equals the matrix product to the product's own
    /// round-off (1e-12 of the largest force at up to 8 elements, 1e-9 at
    /// 200, where the product's terms are `EI |w| / h^3`, 10^6 times the
    /// forces they sum to).
    #[test]
    fn elastic_forces_are_the_stiffness_matrix() {
        let lab = crate::scenario::Scenario::lab().arm;
        for elements in [1, 8, 200] {
            let arm = lab.with_elements(elements).unwrap();
            let model = Nonlinear::new(&arm, BoundaryCondition::PinnedFree, &Options::default()).unwrap();
            for body in &model.bodies {
                let n = body.dofs;
                let x = |i: usize| (i / 2 + 1) as f64 * body.element_length / body.length;
                let w: Vec<f64> = (0..n)
                    .map(|i| {
                        let smooth = if i % 2 == 0 {
                            0.01 * x(i) * x(i)
                        } else {
                            0.02 * x(i) / body.length
                        };
                        smooth + 1e-5 * ((i as f64) * 1.3).sin()
                    })
                    .collect();
                let dense = &body.stiffness * DVector::from_column_slice(&w);
                let mut kw = vec![0.0; n];
                elastic_forces(body, &w, &mut kw);
                let err = dense
                    .iter()
                    .zip(&kw)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let tolerance = if elements <= 8 { 1e-12 } else { 1e-9 };
                assert!(
                    err <= tolerance * dense.amax(),
                    "{elements} el: {err:e} of {:e}",
                    dense.amax()
                );
                // The energies of the same deflection: strain `1/2 w^T K w`
                // (a sum of positive element terms, so it holds to 1e-12 of
                // itself at any mesh), and the band quadratic forms.
                let half_wkw = 0.5 * dot(&kw, &w);
                let u = strain_energy(body, &w);
                assert!(
                    (u - half_wkw).abs() <= 1e-12 * u,
                    "{elements} el: {u:e} vs {half_wkw:e}"
                );
                for band in [&body.mass_band, &body.softening_band] {
                    let mut bw = vec![0.0; n];
                    band.apply(&w, &mut bw);
                    let (quadratic, product) = (band.quadratic(&w), dot(&bw, &w));
                    assert!(
                        (quadratic - product).abs() <= 1e-13 * product.abs(),
                        "{quadratic:e} vs {product:e}"
                    );
                }
            }
        }
    }
}
