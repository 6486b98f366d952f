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
//! Damped eigenvalues come from the first-order state matrix
//! `[[0, I], [-Omega^2, -D]]`, which is exact for non-proportional damping
//! (hub friction couples the modes). When `D` is diagonal they are computed
//! per mode in closed form.

use nalgebra::{DMatrix, DVector};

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
    /// Modal damping matrix `Phi^T C Phi`, 1/s.
    pub damping: DMatrix<f64>,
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
    pub rigid: bool,
}

fn free_block(m: &DMatrix<f64>, p: usize) -> DMatrix<f64> {
    let n = m.nrows() - p;
    m.view((p, p), (n, n)).into_owned()
}

/// Modes of the free partition of `sys`.
pub fn modal_basis(sys: &SecondOrder) -> Result<ModalBasis, ModelError> {
    let p = sys.prescribed;
    let m = free_block(&sys.mass, p);
    let k = free_block(&sys.stiffness, p);
    let l = m
        .clone()
        .cholesky()
        .ok_or(ModelError::MassNotPositiveDefinite("free partition"))?
        .l();
    let y = l
        .solve_lower_triangular(&k)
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
    let mut omega = Vec::with_capacity(n);
    for (c, &i) in order.iter().enumerate() {
        u.set_column(c, &eig.eigenvectors.column(i));
        let lambda = eig.eigenvalues[i];
        omega.push(if c < sys.rigid_modes {
            0.0
        } else {
            lambda.max(0.0).sqrt()
        });
    }
    let shapes = l
        .transpose()
        .solve_upper_triangular(&u)
        .ok_or(ModelError::Singular("mass factor"))?;
    let c_hub = free_block(&sys.hub_damping, p);
    let mut damping = shapes.transpose() * c_hub * &shapes;
    match sys.structural {
        None => {}
        Some(Structural::ModalRatio(zeta)) => {
            for (i, w) in omega.iter().enumerate().skip(sys.rigid_modes) {
                damping[(i, i)] += 2.0 * zeta * w;
            }
        }
        Some(Structural::Rayleigh { alpha, beta }) => {
            for (i, w) in omega.iter().enumerate() {
                damping[(i, i)] += alpha + beta * w * w;
            }
        }
    }
    Ok(ModalBasis {
        omega,
        shapes,
        rigid: sys.rigid_modes,
        damping,
    })
}

impl ModalBasis {
    pub fn len(&self) -> usize {
        self.omega.len()
    }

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
            if let Some(coupled) = self.coupled_damping() {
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

    /// Damping ratio and damped angular frequency of each flexible mode from
    /// the eigenvalues of the coupled state matrix. `None` if the eigenvalues
    /// cannot be matched one-to-one with the flexible modes (some mode
    /// overdamped); callers then keep the per-mode values.
    fn coupled_damping(&self) -> Option<Vec<(f64, f64)>> {
        let n = self.len();
        let mut a = DMatrix::zeros(2 * n, 2 * n);
        for i in 0..n {
            a[(i, n + i)] = 1.0;
            a[(n + i, i)] = -self.omega[i] * self.omega[i];
        }
        a.view_mut((n, n), (n, n)).copy_from(&(-&self.damping));
        let lambdas = a.complex_eigenvalues();
        let mut pairs: Vec<(f64, f64)> = lambdas
            .iter()
            .filter(|l| l.im > 0.0)
            .map(|l| (l.norm(), l.im))
            .collect();
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
        let flexible = n - self.rigid;
        if pairs.len() != flexible {
            return None;
        }
        let lambda_re = |(norm, im): (f64, f64)| (norm * norm - im * im).max(0.0).sqrt();
        Some(
            pairs
                .into_iter()
                .map(|pair| (lambda_re(pair) / pair.0, pair.1))
                .collect(),
        )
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
