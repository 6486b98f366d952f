//! Modal analysis of a [`SecondOrder`] model.
//!
//! ```text
//! K_ff phi = omega^2 M_ff phi          (free partition, generalized symmetric)
//! M_ff = L L^T,  L^-1 K_ff L^-T = U diag(omega^2) U^T,  Phi = L^-T U
//! Phi^T M_ff Phi = I,  Phi^T K_ff Phi = diag(omega^2)
//! D = Phi^T C_hub Phi + D_struct       (modal damping matrix)
//!   D_struct = diag(2 zeta omega_k) on flexible modes       (modal ratio)
//!            = alpha I + beta diag(omega^2) on every mode    (Rayleigh)
//! ```
//!
//! Damped eigenvalues are those of the first-order state matrix
//! `[[0, I], [-Omega^2, -D]]`, exact for non-proportional damping (hub
//! friction couples the modes). When `D` is diagonal they are computed per
//! mode in closed form. Hub friction is low-rank, `D = D_0 + F F^T` with
//! `D_0` diagonal and `F` (`n x k`, one column `sqrt(b_j) Phi^T r_j` per
//! joint), so each eigenvalue near mode `i` is a root of the scalar secular
//! function (matrix determinant lemma on `det(s^2 + s D + Omega^2)`)
//!
//! ```text
//! g_i(s) = p_i(s) + s F_i A_i(s)^-1 F_i^T,   p_j(s) = s^2 + s d0_j + omega_j^2
//! A_i(s) = I_k + s sum_{j != i} F_j^T F_j / p_j(s)
//! ```
//!
//! found by Newton's method from the uncoupled eigenvalue (O(n k^2) per
//! step instead of the O(n^3) dense eigensolver). If any root fails to
//! converge, is real, or repeats another, the dense eigensolver is used.

use nalgebra::{Complex, DMatrix, DVector, Matrix3, Vector3};

type C64 = Complex<f64>;

use crate::error::ModelError;
use crate::model::{SecondOrder, Structural};

/// Mass-normalised modes of the free coordinates.
#[derive(Debug, Clone)]
pub struct ModalBasis {
    /// Natural angular frequencies, rad/s, ascending; rigid modes are 0.
    pub omega: Vec<f64>,
    /// Mode shapes (columns) over the free coordinates, `Phi^T M Phi = I`.
    pub shapes: DMatrix<f64>,
    /// The first `rigid` modes have zero frequency.
    pub rigid: usize,
    /// Modal damping matrix `Phi^T C Phi = D_0 + F F^T`, 1/s.
    pub damping: DMatrix<f64>,
    /// Diagonal structural part `D_0`, 1/s.
    structural: Vec<f64>,
    /// Rows `F_j` of `F` padded to three joints, and their outer products.
    rows: Vec<Vector3<f64>>,
    outer: Vec<Matrix3<f64>>,
}

/// One mode as reported: undamped natural frequency and the damped
/// eigenvalue's damping ratio.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Mode {
    /// Undamped natural frequency, Hz (0 for rigid modes).
    pub frequency_hz: f64,
    /// `-Re(lambda)/|lambda|` of the matching damped eigenvalue (0 for rigid modes).
    pub damping_ratio: f64,
    /// `Im(lambda)/(2 pi)`, Hz: the frequency a free vibration shows.
    pub damped_frequency_hz: f64,
    /// Whether it is a zero-frequency (rigid-body) mode.
    pub rigid: bool,
}

fn free_block(m: &DMatrix<f64>, p: usize) -> DMatrix<f64> {
    let n = m.nrows() - p;
    m.view((p, p), (n, n)).into_owned()
}

/// Eigenvalues (ascending) and mass-normalised eigenvectors of the
/// symmetric pencil `(k, m)`, `m` positive definite: `k phi = lambda m phi`.
pub fn generalized_symmetric(
    m: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Result<(Vec<f64>, DMatrix<f64>), ModelError> {
    let l = m
        .clone()
        .cholesky()
        .ok_or(ModelError::MassNotPositiveDefinite("free partition"))?
        .l();
    let y = l
        .solve_lower_triangular(k)
        .ok_or(ModelError::Singular("mass factor"))?;
    let mut a = l
        .solve_lower_triangular(&y.transpose())
        .ok_or(ModelError::Singular("mass factor"))?;
    a = (&a + a.transpose()) * 0.5;
    let eig = a.symmetric_eigen();
    let mut order: Vec<usize> = (0..eig.eigenvalues.len()).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let n = order.len();
    let mut u = DMatrix::zeros(n, n);
    for (c, &i) in order.iter().enumerate() {
        u.set_column(c, &eig.eigenvectors.column(i));
    }
    let shapes = l
        .transpose()
        .solve_upper_triangular(&u)
        .ok_or(ModelError::Singular("mass factor"))?;
    Ok((order.iter().map(|&i| eig.eigenvalues[i]).collect(), shapes))
}

/// Modes of the free partition of `sys`.
pub fn modal_basis(sys: &SecondOrder) -> Result<ModalBasis, ModelError> {
    let p = sys.prescribed;
    let m = free_block(&sys.mass, p);
    let k = free_block(&sys.stiffness, p);
    let (lambda, shapes) = generalized_symmetric(&m, &k)?;
    let n = lambda.len();
    let omega: Vec<f64> = lambda
        .iter()
        .enumerate()
        .map(|(c, l)| {
            if c < sys.rigid_modes {
                0.0
            } else {
                l.max(0.0).sqrt()
            }
        })
        .collect();
    // C_hub = sum_j b_j r_j r_j^T over the joints the model leaves free, so
    // Phi^T C_hub Phi = F F^T with F_j = sqrt(b_j) Phi^T r_j.
    let k = sys.joints();
    let mut hub_factor = DMatrix::zeros(n, k);
    for j in 0..k {
        let r = sys.joint_angle.row(j).columns(p, n).transpose();
        let b = sys.joint_friction[j];
        if b > 0.0 {
            hub_factor.set_column(j, &(shapes.transpose() * &r * b.sqrt()));
        }
    }
    let structural: Vec<f64> = match sys.structural {
        None => vec![0.0; n],
        Some(Structural::ModalRatio(zeta)) => omega
            .iter()
            .enumerate()
            .map(|(i, w)| if i < sys.rigid_modes { 0.0 } else { 2.0 * zeta * w })
            .collect(),
        Some(Structural::Rayleigh { alpha, beta }) => omega.iter().map(|w| alpha + beta * w * w).collect(),
    };
    let mut damping = &hub_factor * hub_factor.transpose();
    for (i, d) in structural.iter().enumerate() {
        damping[(i, i)] += d;
    }
    let rows: Vec<Vector3<f64>> = (0..n)
        .map(|j| Vector3::from_fn(|r, _| if r < k { hub_factor[(j, r)] } else { 0.0 }))
        .collect();
    let outer = rows.iter().map(|r| r * r.transpose()).collect();
    Ok(ModalBasis {
        omega,
        shapes,
        rigid: sys.rigid_modes,
        damping,
        structural,
        rows,
        outer,
    })
}

impl ModalBasis {
    /// Number of modes.
    pub fn len(&self) -> usize {
        self.omega.len()
    }

    /// Whether there is no mode.
    pub fn is_empty(&self) -> bool {
        self.omega.is_empty()
    }

    /// Whether the modal damping matrix is diagonal (proportional damping).
    pub fn is_diagonal(&self) -> bool {
        let n = self.len();
        let scale = self.damping.abs().max().max(f64::MIN_POSITIVE);
        (0..n).all(|i| (0..n).all(|j| i == j || self.damping[(i, j)].abs() <= 1e-14 * scale))
    }

    /// Modal coordinates `eta` of free coordinates `q_f`: `eta = Phi^T M q_f`.
    pub fn project(&self, mass_free: &DMatrix<f64>, q_free: &DVector<f64>) -> DVector<f64> {
        self.shapes.transpose() * (mass_free * q_free)
    }

    /// Every mode with its damped eigenvalue (see [`Mode`]).
    pub fn modes(&self) -> Vec<Mode> {
        let n = self.len();
        let mut ratios: Vec<(f64, f64)> = (0..n)
            .map(|i| per_mode_damping(self.omega[i], self.damping[(i, i)]))
            .collect();
        if !self.is_diagonal() {
            if let Some(coupled) = self.secular_damping().or_else(|| self.dense_damping()) {
                ratios[self.rigid..].copy_from_slice(&coupled);
            }
        }
        (0..n)
            .map(|i| {
                let rigid = i < self.rigid;
                let (zeta, wd) = if rigid { (0.0, 0.0) } else { ratios[i] };
                Mode {
                    frequency_hz: self.omega[i] / std::f64::consts::TAU,
                    damping_ratio: zeta,
                    damped_frequency_hz: wd / std::f64::consts::TAU,
                    rigid,
                }
            })
            .collect()
    }

    /// The secular function `g_i(s)` and its derivative, with the hub
    /// friction scaled by `t` (`D = D_0 + t F F^T`). With `c_j = s t / p_j`,
    /// `A = I + sum_j c_j F_j^T F_j`, `x = A^-1 F_i^T`:
    /// `g = p_i + s t F_i x`, `g' = p_i' + t F_i x - s t x^T A' x`.
    fn secular(&self, i: usize, s: C64, t: f64) -> Option<(C64, C64)> {
        let f = &self.outer;
        let p = |j: usize| s * s + s * self.structural[j] + self.omega[j] * self.omega[j];
        let dp = |j: usize| s * 2.0 + self.structural[j];
        let mut a = Matrix3::<C64>::identity();
        let mut da = Matrix3::<C64>::zeros();
        for j in (0..self.len()).filter(|&j| j != i) {
            let pj = p(j);
            let c = s * t / pj;
            let dc = (pj - s * dp(j)) * t / (pj * pj);
            let o = f[j].map(|v| C64::new(v, 0.0));
            a += o * c;
            da += o * dc;
        }
        let fi = self.rows[i].map(|v| C64::new(v, 0.0));
        let x = a.lu().solve(&fi)?;
        let fx = fi.dot(&x);
        let g = p(i) + s * t * fx;
        let dg = dp(i) + fx * t - s * t * x.dot(&(da * x));
        Some((g, dg))
    }

    /// Newton's method on `g_i` at friction scale `t` from `s`.
    fn newton(&self, i: usize, mut s: C64, t: f64) -> Option<C64> {
        for _ in 0..60 {
            let (g, dg) = self.secular(i, s, t)?;
            let step = g / dg;
            if !step.re.is_finite() || !step.im.is_finite() {
                return None;
            }
            s -= step;
            if step.norm() <= 1e-14 * s.norm() {
                return (s.im > 0.0).then_some(s);
            }
        }
        None
    }

    /// The uncoupled eigenvalue of mode `i` (`D_0` only).
    fn uncoupled(&self, i: usize) -> Option<Complex<f64>> {
        let (w, d) = (self.omega[i], self.structural[i]);
        (d < 2.0 * w).then(|| Complex::new(-0.5 * d, (w * w - 0.25 * d * d).sqrt()))
    }

    /// Follows mode `i`'s eigenvalue from no friction (`t = 0`) to full
    /// friction in `steps` Newton solves.
    fn continuation(&self, i: usize, steps: usize) -> Option<Complex<f64>> {
        let mut s = self.uncoupled(i)?;
        for step in 1..=steps {
            s = self.newton(i, s, step as f64 / steps as f64)?;
        }
        Some(s)
    }

    /// Damped eigenvalues `lambda` (Im > 0) of every flexible mode by the
    /// secular equation, in mode order; `None` if the solve is not clean
    /// (then use [`dense_eigenvalues`](Self::dense_eigenvalues)).
    pub fn secular_eigenvalues(&self) -> Option<Vec<Complex<f64>>> {
        let n = self.len();
        let first: Vec<Option<Complex<f64>>> = (self.rigid..n)
            .map(|i| {
                let w = self.omega[i];
                let d = self.damping[(i, i)];
                let start = (d < 2.0 * w).then(|| Complex::new(-0.5 * d, (w * w - 0.25 * d * d).sqrt()))?;
                self.newton(i, start, 1.0)
            })
            .collect();
        let clash = |roots: &[Option<Complex<f64>>], m: usize| match roots[m] {
            None => true,
            Some(r) => roots
                .iter()
                .enumerate()
                .any(|(o, q)| o != m && q.is_some_and(|q| (q - r).norm() <= 1e-8 * r.norm())),
        };
        let mut roots = first.clone();
        for (m, root) in roots.iter_mut().enumerate() {
            if clash(&first, m) {
                *root = self.continuation(self.rigid + m, 32);
            }
        }
        if (0..roots.len()).any(|m| clash(&roots, m)) {
            return None;
        }
        roots.into_iter().collect()
    }

    fn secular_damping(&self) -> Option<Vec<(f64, f64)>> {
        let roots = self.secular_eigenvalues()?;
        Some(roots.iter().map(|l| (-l.re / l.norm(), l.im)).collect())
    }

    /// Damped eigenvalues (Im > 0) of the flexible modes from the dense
    /// eigensolver of the state matrix, sorted by modulus; `None` if they
    /// cannot be matched one-to-one with the flexible modes (some mode
    /// overdamped).
    pub fn dense_eigenvalues(&self) -> Option<Vec<Complex<f64>>> {
        let n = self.len();
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        for i in 0..n {
            a[(i, n + i)] = 1.0;
            a[(n + i, i)] = -self.omega[i] * self.omega[i];
        }
        a.view_mut((n, n), (n, n)).copy_from(&(-&self.damping));
        let mut lambdas: Vec<Complex<f64>> = a
            .complex_eigenvalues()
            .iter()
            .filter(|l| l.im > 0.0)
            .copied()
            .collect();
        lambdas.sort_by(|x, y| x.norm().total_cmp(&y.norm()));
        (lambdas.len() == n - self.rigid).then_some(lambdas)
    }

    fn dense_damping(&self) -> Option<Vec<(f64, f64)>> {
        let l = self.dense_eigenvalues()?;
        Some(l.iter().map(|l| (-l.re / l.norm(), l.im)).collect())
    }
}

/// `(zeta, omega_d)` of `eta'' + d eta' + omega^2 eta = 0`.
fn per_mode_damping(omega: f64, d: f64) -> (f64, f64) {
    if omega <= 0.0 {
        return (0.0, 0.0);
    }
    let zeta = d / (2.0 * omega);
    let wd = if zeta < 1.0 {
        omega * (1.0 - zeta * zeta).sqrt()
    } else {
        0.0
    };
    (zeta, wd)
}
