//! Euler-Bernoulli beam elements with Hermite cubic shape functions.
//!
//! Element `e` of length `h` carries the nodal vector `[y_a, y'_a, y_b, y'_b]`
//! (transverse displacement and slope at its two ends). With `s = x / h`:
//!
//! ```text
//! N1 = 1 - 3s^2 + 2s^3      N2 = h (s - 2s^2 + s^3)
//! N3 = 3s^2 - 2s^3          N4 = h (s^3 - s^2)
//!
//! K_e = EI/h^3 [ 12   6h  -12   6h ;  6h  4h^2  -6h  2h^2 ;
//!               -12  -6h   12  -6h ;  6h  2h^2  -6h  4h^2 ]
//! M_e = m h/420 [ 156  22h   54  -13h ;  22h  4h^2  13h  -3h^2 ;
//!                  54  13h  156  -22h ; -13h -3h^2 -22h  4h^2 ]
//! ```
//!
//! `k_ij = ∫ EI N_i'' N_j'' dx` and `m_ij = ∫ m N_i N_j dx` (consistent mass).
//!
//! Erratum (paper eq. 8): the paper writes the stiffness integral with first
//! derivatives of the shape functions. Bending stiffness needs the second
//! derivatives; the matrix above is the correct one.
//!
//! Kernels here use math names for matrices (`k`, `m`) and keep the units in
//! the documentation; public model types spell quantities out.

use nalgebra::{Matrix4, Vector4};

/// Element stiffness matrix (N/m, N, N m units per DOF pair).
pub fn element_stiffness(flexural_rigidity: f64, h: f64) -> Matrix4<f64> {
    let c = flexural_rigidity / (h * h * h);
    let h2 = h * h;
    Matrix4::new(
        12.0,
        6.0 * h,
        -12.0,
        6.0 * h,
        6.0 * h,
        4.0 * h2,
        -6.0 * h,
        2.0 * h2,
        -12.0,
        -6.0 * h,
        12.0,
        -6.0 * h,
        6.0 * h,
        2.0 * h2,
        -6.0 * h,
        4.0 * h2,
    ) * c
}

/// Consistent element mass matrix.
pub fn element_mass(mass_per_length: f64, h: f64) -> Matrix4<f64> {
    let c = mass_per_length * h / 420.0;
    let h2 = h * h;
    Matrix4::new(
        156.0,
        22.0 * h,
        54.0,
        -13.0 * h,
        22.0 * h,
        4.0 * h2,
        13.0 * h,
        -3.0 * h2,
        54.0,
        13.0 * h,
        156.0,
        -22.0 * h,
        -13.0 * h,
        -3.0 * h2,
        -22.0 * h,
        4.0 * h2,
    ) * c
}

/// Hermite shape functions at `s = x/h` in `[0, 1]`.
pub fn shape(s: f64, h: f64) -> Vector4<f64> {
    let s2 = s * s;
    let s3 = s2 * s;
    Vector4::new(
        1.0 - 3.0 * s2 + 2.0 * s3,
        h * (s - 2.0 * s2 + s3),
        3.0 * s2 - 2.0 * s3,
        h * (s3 - s2),
    )
}

/// First derivatives `dN/dx` at `s = x/h`.
pub fn shape_dx(s: f64, h: f64) -> Vector4<f64> {
    let s2 = s * s;
    Vector4::new(
        (-6.0 * s + 6.0 * s2) / h,
        1.0 - 4.0 * s + 3.0 * s2,
        (6.0 * s - 6.0 * s2) / h,
        3.0 * s2 - 2.0 * s,
    )
}

/// Second derivatives `d2N/dx2` at `s = x/h`.
pub fn shape_dxx(s: f64, h: f64) -> Vector4<f64> {
    Vector4::new(
        (-6.0 + 12.0 * s) / (h * h),
        (-4.0 + 6.0 * s) / h,
        (6.0 - 12.0 * s) / (h * h),
        (6.0 * s - 2.0) / h,
    )
}

/// Four-point Gauss-Legendre rule on `[0, 1]`: `(s, weight)`. Exact for
/// polynomials up to degree 7, which covers every mass integrand here
/// (products of a cubic and a cubic-plus-linear field, degree 6).
pub fn gauss4() -> [(f64, f64); 4] {
    let a = (3.0 / 7.0 - 2.0 / 7.0 * (6.0f64 / 5.0).sqrt()).sqrt();
    let b = (3.0 / 7.0 + 2.0 / 7.0 * (6.0f64 / 5.0).sqrt()).sqrt();
    let wa = (18.0 + 30.0f64.sqrt()) / 36.0;
    let wb = (18.0 - 30.0f64.sqrt()) / 36.0;
    [
        (0.5 * (1.0 - b), 0.5 * wb),
        (0.5 * (1.0 - a), 0.5 * wa),
        (0.5 * (1.0 + a), 0.5 * wa),
        (0.5 * (1.0 + b), 0.5 * wb),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed-form element matrices equal the quadrature of their
    /// defining integrals (this is what catches the paper's eq. 8 error).
    #[test]
    fn element_matrices_match_their_integrals() {
        let (ei, m, h) = (3.7, 0.9, 0.23);
        let mut k = Matrix4::zeros();
        let mut mm = Matrix4::zeros();
        for (s, w) in gauss4() {
            let b = shape_dxx(s, h);
            let n = shape(s, h);
            k += b * b.transpose() * (ei * w * h);
            mm += n * n.transpose() * (m * w * h);
        }
        assert!((k - element_stiffness(ei, h)).abs().max() < 1e-12 * k.abs().max());
        assert!((mm - element_mass(m, h)).abs().max() < 1e-14 * mm.abs().max());
    }

    #[test]
    fn element_mass_sums_to_element_mass() {
        // Rigid translation [1, 0, 1, 0]: u^T M u = m h.
        let u = Vector4::new(1.0, 0.0, 1.0, 0.0);
        let me = element_mass(2.0, 0.5);
        assert!(((u.transpose() * me * u)[0] - 1.0).abs() < 1e-14);
    }

    #[test]
    fn rigid_motions_are_stress_free() {
        let ke = element_stiffness(5.0, 0.3);
        let translation = Vector4::new(1.0, 0.0, 1.0, 0.0);
        let rotation = Vector4::new(0.0, 1.0, 0.3, 1.0);
        assert!((ke * translation).norm() < 1e-12);
        assert!((ke * rotation).norm() < 1e-10);
    }
}
