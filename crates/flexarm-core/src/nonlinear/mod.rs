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
pub use run::{Alpha, NonlinearSim, State, StepCount};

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
}

/// Velocity and acceleration, in the axes of frame `f`, of the tip point
/// `(l, d)` of a link whose tip deflection moves at `dd`, `ddd`:
/// `a = a_0 + alpha S r - omega^2 r + 2 omega S r' + r''`, `S` the quarter turn.
#[inline(always)]
fn tip_point(f: &Frame, l: f64, d: f64, dd: f64, ddd: f64) -> ([f64; 2], [f64; 2]) {
    let w = f.vel[2];
    (
        [f.vel[0] - w * d, f.vel[1] + w * l + dd],
        [
            f.acc[0] - f.acc[2] * d - w * w * l - 2.0 * w * dd,
            f.acc[1] + f.acc[2] * l - w * w * d + ddd,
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
    size: usize,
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
}

/// The default [`Options::spectral_radius`].
pub const DEFAULT_SPECTRAL_RADIUS: f64 = 0.9;

impl Default for Options {
    /// Stiffening on, spectral radius [`DEFAULT_SPECTRAL_RADIUS`].
    fn default() -> Self {
        Options {
            stiffening: true,
            spectral_radius: DEFAULT_SPECTRAL_RADIUS,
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
        // Mass outboard of each link's tip (for the centrifugal tension).
        let outboard: Vec<f64> = (0..k)
            .map(|i| {
                let beyond: f64 = (i + 1..k)
                    .map(|j| links[j].length * links[j].section.mass_per_length + joints[j].mass)
                    .sum();
                beyond + mp
            })
            .collect();
        let mut bodies = Vec::with_capacity(k);
        let mut offset = k;
        for (i, link) in links.iter().enumerate() {
            let n = 2 * link.elements;
            let h = link.length / link.elements as f64;
            let m = link.section.mass_per_length;
            let l = link.length;
            let mut body = Body {
                offset,
                dofs: n,
                length: l,
                mass_total: m * l,
                first_moment: m * l * l / 2.0,
                second_moment: m * l * l * l / 3.0 + joints[i].reflected_inertia(),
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
            };
            let ke = fem::element_stiffness(link.section.flexural_rigidity, h);
            let me = fem::element_mass(m, h);
            for e in 0..link.elements {
                assemble(&mut body.stiffness, e, &ke);
                assemble(&mut body.mass_t, e, &me);
                let mut ge = nalgebra::Matrix4::zeros();
                for (s, wq) in fem::gauss4() {
                    let x = (e as f64 + s) * h;
                    let nv = fem::shape(s, h);
                    let dn = fem::shape_dx(s, h);
                    let tension = m * (l * l - x * x) / 2.0 + outboard[i] * l;
                    ge += dn * dn.transpose() * (tension * wq * h);
                    for (r, d) in element_dofs(e).iter().enumerate() {
                        if let Some(d) = d {
                            body.a[*d] += m * wq * h * nv[r];
                            body.b[*d] += m * wq * h * x * nv[r];
                        }
                    }
                }
                if options.stiffening {
                    assemble(&mut body.geometric, e, &ge);
                }
            }
            // Point mass at the tip: the next joint's motor, or the payload.
            let tip_mass = if i + 1 < k { joints[i + 1].mass } else { mp };
            let (d, s) = (n - 2, n - 1);
            body.mass_total += tip_mass;
            body.first_moment += tip_mass * l;
            body.second_moment += tip_mass * l * l;
            body.a[d] += tip_mass;
            body.b[d] += tip_mass * l;
            body.mass_t[(d, d)] += tip_mass;
            body.mass = body.mass_t.clone();
            if i + 1 == k {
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
        Ok(Nonlinear {
            bc,
            bodies,
            friction: (0..k).map(|j| arm.hub_friction(j)).collect(),
            servo: arm.joints().iter().map(|j| j.servo).collect(),
            stiffening: options.stiffening,
            size: offset,
        })
    }

    /// Number of coordinates.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.bodies.len()
    }

    /// Joint angles are prescribed (clamped-free) or free (pinned-free).
    pub fn prescribed(&self) -> usize {
        if self.bc.joints_free() {
            0
        } else {
            self.joints()
        }
    }

    /// Index of the elastic tip deflection of link `i` in `q`.
    pub fn tip_deflection_index(&self, i: usize) -> usize {
        self.bodies[i].tip().0
    }

    /// Frames of every link: outward pass over `(q, v, a)`.
    #[inline(always)]
    pub(crate) fn frames(&self, q: &[f64], v: &[f64], a: &[f64], frames: &mut [Frame]) {
        for i in 0..self.joints() {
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
                let (id, is) = p.tip();
                let (vt, at) = tip_point(&f, p.length, q[id], v[id], a[id]);
                let w = f.vel[2];
                let (sin, cos) = (q[is] + q[i]).sin_cos();
                Frame {
                    cos,
                    sin,
                    vel: [
                        cos * vt[0] + sin * vt[1],
                        -sin * vt[0] + cos * vt[1],
                        w + v[is] + v[i],
                    ],
                    acc: [
                        cos * at[0] + sin * at[1],
                        -sin * at[0] + cos * at[1],
                        f.acc[2] + a[is] + a[i],
                    ],
                }
            };
        }
    }

    /// Relative rotations `(cos, sin)` of every link to its parent's tip.
    pub(crate) fn rotations(&self, q: &[f64]) -> [(f64, f64); crate::model::arm::MAX_LINKS] {
        let mut r = [(1.0, 0.0); crate::model::arm::MAX_LINKS];
        for i in 1..self.joints() {
            let (s, c) = (q[self.bodies[i - 1].tip().1] + q[i]).sin_cos();
            r[i] = (c, s);
        }
        r
    }

    /// Frame twists only (the velocity half of [`Nonlinear::frames`]).
    #[inline(always)]
    pub(crate) fn frames_velocity(&self, q: &[f64], v: &[f64], rot: &[(f64, f64)], frames: &mut [Frame]) {
        for i in 0..self.joints() {
            frames[i].vel = if i == 0 {
                [0.0, 0.0, v[0]]
            } else {
                let p = &self.bodies[i - 1];
                let f = frames[i - 1];
                let (id, is) = p.tip();
                let (d, dd, l) = (q[id], v[id], p.length);
                let w = f.vel[2];
                let vt = [f.vel[0] - w * d, f.vel[1] + w * l + dd];
                let (cos, sin) = rot[i];
                [
                    cos * vt[0] + sin * vt[1],
                    -sin * vt[0] + cos * vt[1],
                    w + v[is] + v[i],
                ]
            };
        }
    }

    /// Generalized forces `Q = M(q) a + h(q, v) + K q + C v` (inertia with
    /// the velocity terms and centrifugal stiffening, elastic and structural
    /// forces; no joint torque or hub friction) into `out`.
    #[inline(always)]
    pub fn forces(&self, q: &[f64], v: &[f64], a: &[f64], out: &mut [f64]) {
        let mut frames = [Frame::default(); crate::model::arm::MAX_LINKS];
        self.frames(q, v, a, &mut frames);
        out.fill(0.0);
        let mut child: Option<(f64, f64, f64)> = None; // (F_x, F_y, N) of link i+1, its axes
        for i in (0..self.joints()).rev() {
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
            let out_w = &mut out[r.clone()];
            // M w'' + K w + C w' - omega^2 (M_t - G) w + a a_y + b alpha
            let nd = body.dofs;
            let mut stack = [0.0; 2 * SMALL];
            let mut heap = Vec::new();
            let buf = scratch(&mut stack, &mut heap, 2 * nd);
            let (ew, kw) = buf.split_at_mut(nd);
            on_deflection(body, w, ew, kw);
            on_rates(body, wd, wdd, out_w);
            let wew = dot(ew, w);
            let wewd = dot(ew, wd);
            let w2 = omega * omega;
            for j in 0..nd {
                out_w[j] += kw[j] - w2 * ew[j];
            }
            for j in 0..nd {
                out_w[j] += body.a[j] * ay + body.b[j] * alpha;
            }
            let mut fx =
                body.mass_total * ax - alpha * aw - omega * omega * body.first_moment - 2.0 * omega * awd;
            let mut fy = body.mass_total * ay + alpha * body.first_moment - omega * omega * aw + awdd;
            let mut n = -ax * aw
                + ay * body.first_moment
                + alpha * (body.second_moment + wew)
                + 2.0 * omega * wewd
                + bwdd;
            if let Some((cx, cy, cn)) = child {
                let g = frames[i + 1];
                let (px, py) = (g.cos * cx - g.sin * cy, g.sin * cx + g.cos * cy);
                let (id, is) = body.tip();
                let d = q[id];
                fx += px;
                fy += py;
                n += cn + body.length * py - d * px;
                out[id] += py;
                out[is] += cn;
            }
            out[i] = n;
            child = Some((fx, fy, n));
        }
    }

    /// Kinetic energy (with the foreshortening term) and strain energy, J.
    #[inline(always)]
    pub fn energy(&self, q: &[f64], v: &[f64]) -> (f64, f64) {
        let mut frames = [Frame::default(); crate::model::arm::MAX_LINKS];
        self.frames_velocity(q, v, &self.rotations(q), &mut frames);
        self.energy_in(q, v, &frames)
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
            let mut stack = [0.0; 3 * SMALL];
            let mut heap = Vec::new();
            let buf = scratch(&mut stack, &mut heap, 3 * nd);
            let (ew, rest) = buf.split_at_mut(nd);
            let (kw, mwd) = rest.split_at_mut(nd);
            on_deflection(body, w, ew, kw);
            body.mass_band.apply(wd, mwd);
            let wdmwd = dot(mwd, wd);
            u += 0.5 * dot(kw, w);
            t += 0.5
                * (body.mass_total * (vx * vx + vy * vy) - 2.0 * vx * omega * dot(body.a.as_slice(), w)
                    + 2.0 * vy * omega * body.first_moment
                    + omega * omega * (body.second_moment + dot(ew, w))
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
            joints.push(pts.len() - 1);
            phi += q[i] + if i > 0 { q[self.bodies[i - 1].tip().1] } else { 0.0 };
            let (s, c) = phi.sin_cos();
            let nodes = body.dofs / 2;
            let h = body.length / nodes as f64;
            for a in 1..=nodes {
                let (x, w) = (a as f64 * h, q[body.offset + 2 * a - 2]);
                pts.push((root.0 + c * x - s * w, root.1 + s * x + c * w));
            }
            root = *pts.last().expect("a node");
        }
        (pts, joints)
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
        let (mut root, mut phi) = ([0.0, 0.0], 0.0);
        for (i, body) in self.bodies.iter().enumerate() {
            let f = frames[i];
            phi += q[i] + if i > 0 { q[self.bodies[i - 1].tip().1] } else { 0.0 };
            let (id, _) = body.tip();
            let (d, l) = (q[id], body.length);
            let (vt, at) = tip_point(&f, l, d, v[id], a[id]);
            let (s, c) = phi.sin_cos();
            let rot = |p: [f64; 2]| [c * p[0] - s * p[1], s * p[0] + c * p[1]];
            let local = rot([l, d]);
            let tip = [root[0] + local[0], root[1] + local[1]];
            out[i] = [tip, rot(vt), rot(at)];
            root = tip;
        }
        out
    }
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
            }
        }
    }
}
