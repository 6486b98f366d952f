//! The lowest modes of a large model, by shift-invert Lanczos on a sparse
//! factorisation (docs/physics.md §10).
//!
//! The mass and stiffness of a chain of beam elements are banded (each
//! element couples four consecutive coordinates; hinges and lumped
//! inertias stay inside the band). The lowest eigenpairs of
//! `K phi = lambda M phi` are those of the operator
//!
//! ```text
//! Op = (K - sigma M)^-1 M,     Op phi = theta phi,   theta = 1 / (lambda - sigma)
//! ```
//!
//! self-adjoint in the `M` inner product, with `sigma < 0` so that
//! `A = K - sigma M` is positive definite even when `K` is singular (the
//! hinges' rigid modes). `A` is factored once (sparse Cholesky; in the
//! chain's natural order the factor keeps the band, no fill outside it),
//! and the Lanczos recursion in the `M` inner product, with full
//! reorthogonalisation, builds `Op`'s Krylov space: the largest `theta`,
//! i.e. the lowest `lambda`, converge first.
//!
//! Why this is more accurate than a dense solver on a fine mesh: the
//! Ritz values of `Op` are accurate to about `eps theta_max` absolutely,
//! so the lowest `lambda` are found to a relative error near `eps`
//! whatever the mesh, whereas a dense reduction `L^-1 K L^-T` of the whole
//! pencil makes an absolute error of about `eps lambda_max` in every
//! eigenvalue, and `lambda_max / lambda_1` grows as the fourth power of the
//! element count (13 decades at 200 elements per link).
//!
//! The shift is placed at minus the first flexible eigenvalue, found by a
//! short first pass at `sigma = -1`; that keeps the rigid modes and the
//! first flexible mode on the same scale of `theta`.
//!
//! Even so, the stored `K` limits the accuracy: its entries carry an ulp
//! of error and cancel down to the small stiffness of a smooth shape. So
//! where the model has an exact inverse by statics (clamped-free:
//! `model::Flexibility`; pinned-free on its flexible modes:
//! `model::HingedFlexibility`), that is the operator, with `sigma = 0`;
//! only the servo condition factors `K - sigma M`.

use nalgebra::{DMatrix, DMatrixView, DMatrixViewMut, DVector};
use nalgebra_sparse::factorization::CscCholesky;
use nalgebra_sparse::{CooMatrix, CscMatrix};

use crate::error::ModelError;
use crate::model::multiply;

/// Largest Lanczos space built before giving up (the caller then solves
/// densely).
const MAX_STEPS: usize = 600;

/// A symmetric pencil `(K, M)` in compressed sparse columns.
#[derive(Debug, Clone)]
pub struct SparsePencil {
    m: CscMatrix<f64>,
    k: CscMatrix<f64>,
}

/// `A X`, column by column, for a sparse `A`.
pub(crate) fn times(a: &CscMatrix<f64>, x: &DMatrix<f64>) -> DMatrix<f64> {
    let mut y = DMatrix::zeros(a.nrows(), x.ncols());
    for c in 0..x.ncols() {
        multiply(a, x.column(c).as_slice(), y.column_mut(c).as_mut_slice());
    }
    y
}

/// `A^-1 = (K - sigma M)^-1` of a pencil, applied in place.
pub trait Inverse: Send + Sync {
    /// The shift `sigma` (< 0 when `K` may be singular; 0 for an exact
    /// flexibility).
    fn sigma(&self) -> f64;
    /// `b <- A^-1 b`.
    fn solve(&self, b: &mut [f64]);
    /// The `M`-orthonormal zero-frequency modes, when the inverse is an
    /// exact flexibility of a singular `K` that annihilates them (it acts
    /// on the flexible modes only, which the Lanczos space then holds).
    fn rigid_modes(&self) -> Option<&DMatrix<f64>> {
        None
    }
}

/// The factor of `A = K - sigma M`.
struct Shifted {
    sigma: f64,
    factor: CscCholesky<f64>,
}

impl Inverse for Shifted {
    fn sigma(&self) -> f64 {
        self.sigma
    }
    fn solve(&self, b: &mut [f64]) {
        let n = b.len();
        self.factor.solve_mut(DMatrixViewMut::from_slice(b, n, 1));
    }
}

impl SparsePencil {
    /// From the free partitions (symmetric; `m` positive definite).
    pub fn new(m: CscMatrix<f64>, k: CscMatrix<f64>) -> Self {
        SparsePencil { m, k }
    }

    /// Number of coordinates.
    pub fn size(&self) -> usize {
        self.m.nrows()
    }

    /// `y = M x`.
    pub fn mul_mass(&self, x: &[f64], y: &mut [f64]) {
        multiply(&self.m, x, y);
    }

    /// `M X` for a block of columns.
    pub fn mass_times(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        times(&self.m, x)
    }

    /// `K X` for a block of columns.
    pub fn stiffness_times(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        times(&self.k, x)
    }

    /// `M^-1 b` for a block of columns (a sparse Cholesky factor of the
    /// banded mass: linear in the mesh).
    pub fn mass_solve(&self, b: &DMatrix<f64>) -> Result<DMatrix<f64>, ModelError> {
        let factor = CscCholesky::factor(&self.m)
            .map_err(|_| ModelError::MassNotPositiveDefinite("free partition"))?;
        let mut x = b.clone();
        factor.solve_mut(&mut x);
        Ok(x)
    }

    fn shifted(&self, sigma: f64) -> Result<Shifted, ModelError> {
        let n = self.size();
        let mut coo = CooMatrix::new(n, n);
        for (a, scale) in [(&self.k, 1.0), (&self.m, -sigma)] {
            for (c, col) in a.col_iter().enumerate() {
                for (r, v) in col.row_indices().iter().zip(col.values()) {
                    coo.push(*r, c, scale * v);
                }
            }
        }
        let a = CscMatrix::from(&coo);
        let factor =
            CscCholesky::factor(&a).map_err(|_| ModelError::MassNotPositiveDefinite("shifted stiffness"))?;
        Ok(Shifted { sigma, factor })
    }
}

/// A Lanczos run: the `M`-orthonormal basis and the tridiagonal matrix.
struct Krylov {
    n: usize,
    /// Basis vectors, column-major `n x steps`.
    v: Vec<f64>,
    /// `M v` of each basis vector.
    mv: Vec<f64>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
    /// The space is invariant (no further vector).
    exhausted: bool,
}

impl Krylov {
    fn new(pencil: &SparsePencil, op: &dyn Inverse) -> Self {
        let n = pencil.size();
        // A deterministic start with a component along every mode (a
        // pseudo-random vector), smoothed once by the operator.
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut x: Vec<f64> = (0..n)
            .map(|_| {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        let mut y = vec![0.0; n];
        pencil.mul_mass(&x, &mut y);
        op.solve(&mut y);
        x.copy_from_slice(&y);
        let mut k = Krylov {
            n,
            v: Vec::new(),
            mv: Vec::new(),
            alpha: Vec::new(),
            beta: Vec::new(),
            exhausted: false,
        };
        let mut mx = vec![0.0; n];
        pencil.mul_mass(&x, &mut mx);
        let norm = dot(&x, &mx).sqrt();
        k.v.extend(x.iter().map(|v| v / norm));
        k.mv.extend(mx.iter().map(|v| v / norm));
        k
    }

    fn steps(&self) -> usize {
        self.alpha.len()
    }

    /// One Lanczos step: `alpha_j`, `beta_j` and the next basis vector.
    fn step(&mut self, pencil: &SparsePencil, op: &dyn Inverse) {
        let n = self.n;
        let j = self.steps();
        let mut w = self.mv[j * n..(j + 1) * n].to_vec();
        op.solve(&mut w);
        let cols = j + 1;
        // The three-term recurrence first: `w - alpha v_j - beta v_{j-1}`.
        let mut alpha = dot(&self.mv[j * n..(j + 1) * n], &w);
        let previous = j.checked_sub(1).map(|i| (i, self.beta[i]));
        for (k, wk) in w.iter_mut().enumerate() {
            *wk -= alpha * self.v[j * n + k];
            if let Some((i, b)) = previous {
                *wk -= b * self.v[i * n + k];
            }
        }
        // Then classical Gram-Schmidt against the whole basis, which only
        // removes what rounding left; once more when that pass removed more
        // than 1 - 1/sqrt(2) of the vector's norm (the criterion of Daniel,
        // Gragg, Kaufman and Stewart, 1976: a pass that keeps more leaves
        // the vector orthogonal to working accuracy). The basis being
        // M-orthonormal, the norm before a pass is `|kept|^2 + |c|^2`.
        let mut mw = vec![0.0; n];
        let mut norm = 0.0;
        for _ in 0..2 {
            let mv = DMatrixView::from_slice(&self.mv[..cols * n], n, cols);
            let wv = DVector::from_column_slice(&w);
            let c = mv.tr_mul(&wv);
            alpha += c[j];
            let removed = c.norm_squared();
            let v = DMatrixView::from_slice(&self.v[..cols * n], n, cols);
            let corr = v * c;
            for (wi, ci) in w.iter_mut().zip(corr.iter()) {
                *wi -= ci;
            }
            pencil.mul_mass(&w, &mut mw);
            let kept = dot(&w, &mw).max(0.0);
            norm = kept.sqrt();
            if kept > removed {
                break;
            }
        }
        self.alpha.push(alpha);
        let beta = norm;
        let scale = self.alpha.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        self.beta.push(beta);
        if beta <= 1e-14 * scale || cols >= n {
            self.exhausted = true;
            return;
        }
        self.v.extend(w.iter().map(|x| x / beta));
        self.mv.extend(mw.iter().map(|x| x / beta));
    }

    /// Ritz values `theta` (descending) with their vectors in the basis
    /// (columns of `S`) and error bounds `|beta_j s_ji|`.
    fn ritz(&self) -> (Vec<f64>, DMatrix<f64>, Vec<f64>) {
        let j = self.steps();
        let t = DMatrix::from_fn(j, j, |r, c| {
            if r == c {
                self.alpha[r]
            } else if r == c + 1 {
                self.beta[c]
            } else if c == r + 1 {
                self.beta[r]
            } else {
                0.0
            }
        });
        let eig = t.symmetric_eigen();
        let mut order: Vec<usize> = (0..j).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let last = if self.exhausted { 0.0 } else { self.beta[j - 1] };
        let theta = order.iter().map(|&i| eig.eigenvalues[i]).collect();
        let s = DMatrix::from_fn(j, j, |r, c| eig.eigenvectors[(r, order[c])]);
        let bounds = order
            .iter()
            .map(|&i| (last * eig.eigenvectors[(j - 1, i)]).abs())
            .collect();
        (theta, s, bounds)
    }

    /// The Ritz vectors `V S[:, ..count]`.
    fn vectors(&self, s: &DMatrix<f64>, count: usize) -> DMatrix<f64> {
        let j = self.steps();
        let v = DMatrixView::from_slice(&self.v[..j * self.n], self.n, j);
        v * s.columns(0, count)
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The lowest modes found: eigenvalues ascending, `M`-orthonormal shapes.
#[derive(Debug, Clone)]
pub struct LowModes {
    /// `lambda = omega^2`, ascending (the first `rigid` are round-off of 0).
    pub lambda: Vec<f64>,
    /// Mode shapes (columns), `Phi^T M Phi = I`.
    pub shapes: DMatrix<f64>,
}

/// What [`lowest_modes`] found, and the inverse it used (for static
/// solves on the same pencil).
pub type Found = (LowModes, Box<dyn Inverse>);

/// Every mode with `lambda <= lambda_cut`, and the next `beyond` ones, of
/// the pencil, which has `rigid` zero eigenvalues. With `exact`, an exact
/// inverse of `K` (`sigma = 0`; the clamped-free stiffness by beam
/// statics), `Op = K^-1 M`; else `K - sigma M` is factored, `sigma` at
/// minus the first flexible eigenvalue. `None` when the Lanczos space
/// reaches `MAX_STEPS` (600) or the model's size first (ask a dense solver).
pub fn lowest_modes(
    pencil: &SparsePencil,
    rigid: usize,
    lambda_cut: f64,
    beyond: usize,
    exact: Option<Box<dyn Inverse>>,
) -> Result<Option<Found>, ModelError> {
    let n = pencil.size();
    let op: Box<dyn Inverse> = if let Some(op) = exact {
        op
    } else {
        // First pass: the scale of the first flexible eigenvalue.
        let probe = pencil.shifted(-1.0)?;
        let mut k = Krylov::new(pencil, &probe);
        while k.steps() < (rigid + 12).min(n) && !k.exhausted {
            k.step(pencil, &probe);
        }
        let (theta, _, _) = k.ritz();
        let first = theta
            .get(rigid)
            .map_or(1.0, |t| (1.0 / t - 1.0).max(f64::MIN_POSITIVE));
        Box::new(pencil.shifted(-first)?)
    };
    let sigma = op.sigma();
    let mut k = Krylov::new(pencil, op.as_ref());
    let limit = MAX_STEPS.min(n);
    let mut check = (rigid + beyond + 8).min(limit);
    loop {
        while k.steps() < check && !k.exhausted {
            k.step(pencil, op.as_ref());
        }
        let (theta, s, bounds) = k.ritz();
        let theta_max = theta.first().copied().unwrap_or(1.0).abs();
        // Ritz pairs ascending in lambda; converged when the residual bound
        // is small against theta itself or at the round-off of Op.
        let lambda: Vec<f64> = theta
            .iter()
            .map(|t| if *t > 0.0 { sigma + 1.0 / t } else { f64::INFINITY })
            .collect();
        let below = lambda.iter().filter(|l| **l <= lambda_cut).count();
        let want = (below + beyond).min(k.steps());
        let converged = (0..want).all(|i| bounds[i] <= 1e-11 * theta[i].abs() + 2e-14 * theta_max);
        // The wanted pairs must have settled and at least one Ritz value
        // beyond them must exist (so `below` is not cut by the space size).
        if converged && (want < k.steps() || k.exhausted) && below < k.steps() {
            let mut shapes = k.vectors(&s, want);
            let mut lambda = lambda[..want].to_vec();
            if let Some(r) = op.rigid_modes() {
                // The exact flexibility left the rigid modes out: they lead.
                let mut all = DMatrix::zeros(n, r.ncols() + want);
                all.columns_mut(0, r.ncols()).copy_from(r);
                all.columns_mut(r.ncols(), want).copy_from(&shapes);
                shapes = all;
                lambda.splice(0..0, std::iter::repeat_n(0.0, r.ncols()));
            }
            return Ok(Some((LowModes { lambda, shapes }, op)));
        }
        if k.exhausted || k.steps() >= limit {
            return Ok(None);
        }
        // Each check costs an eigensolve of the tridiagonal matrix: grow
        // the space fast while it is smaller than what is wanted, then in
        // small steps (the wanted pairs settle at 1.5 to 2 times their
        // count).
        let growth = if want < k.steps() { check / 8 } else { check / 2 };
        check = (check + growth + 4).min(limit);
    }
}

/// The static response of the modes missing from `phi` (`M`-orthonormal
/// columns holding every zero-frequency mode) to the loads `f`:
/// `sum_{k not in phi} phi_k phi_k^T f / lambda_k`, the residual
/// flexibility. Solved as `K x = f_r`, `f_r = f - M Phi Phi^T f`; with
/// `K = A + sigma M`, by the iteration `x <- A^-1 (f_r - sigma M x)`, whose
/// error falls by `|sigma| / (lambda_first_missing - sigma)` per pass (one
/// pass is exact when `sigma = 0`).
pub fn residual_flexibility(
    op: &dyn Inverse,
    pencil: &SparsePencil,
    phi: &DMatrix<f64>,
    f: &DMatrix<f64>,
) -> DMatrix<f64> {
    let n = pencil.size();
    let sigma = op.sigma();
    let passes = if sigma == 0.0 { 1 } else { 4 };
    let mut out = DMatrix::zeros(n, f.ncols());
    let mut tmp = vec![0.0; n];
    let project = |x: &mut [f64], tmp: &mut Vec<f64>| {
        pencil.mul_mass(x, tmp);
        let c = phi.tr_mul(&DVector::from_column_slice(tmp));
        let corr = phi * c;
        for (xi, ci) in x.iter_mut().zip(corr.iter()) {
            *xi -= ci;
        }
    };
    for c in 0..f.ncols() {
        let fc = f.column(c);
        let coef = phi.tr_mul(&fc);
        let mphi = phi * coef;
        let mut mphi_m = vec![0.0; n];
        pencil.mul_mass(mphi.as_slice(), &mut mphi_m);
        let fr: Vec<f64> = fc.iter().zip(&mphi_m).map(|(a, b)| a - b).collect();
        let mut x = vec![0.0; n];
        for _ in 0..passes {
            pencil.mul_mass(&x, &mut tmp);
            let mut rhs: Vec<f64> = fr.iter().zip(&tmp).map(|(f, m)| f - sigma * m).collect();
            op.solve(&mut rhs);
            x = rhs;
            project(&mut x, &mut tmp);
        }
        out.set_column(c, &DVector::from_column_slice(&x));
    }
    out
}
