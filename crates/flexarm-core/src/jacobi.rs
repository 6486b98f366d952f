//! The cyclic Jacobi eigensolver for symmetric matrices, for the
//! eigenvalues whose relative accuracy matters (docs/physics.md §10.4).
//!
//! The QR algorithm (nalgebra's `symmetric_eigen`) is backward stable: it
//! finds every eigenvalue to about `eps |A|` absolute, so the small ones of
//! a matrix whose eigenvalues span ten decades come out with a relative
//! error of `eps lambda_max / lambda`. Jacobi's method, rotating away one
//! off-diagonal entry at a time until each is below `1e-14 sqrt(a_pp
//! a_qq)` (what is left moves an eigenvalue by its square, 1e-28 of it),
//! is accurate relative to each eigenvalue when the matrix is well
//! conditioned after scaling by its diagonal, `A = D H D` with `H` well
//! conditioned (Demmel and Veselic, "Jacobi's method is more accurate than
//! QR", SIAM J. Matrix Anal. Appl. 13, 1992): the error of each eigenvalue
//! is about `eps cond(H)` of itself, however graded `D` is. That is the
//! shape of a flexibility matrix in an almost-modal basis (a nearly
//! diagonal matrix whose entries span the spectrum), and of a soft servo's
//! (a few huge entries, the soft directions, beside the flexible modes').
//! No maintained Rust linear-algebra crate offers a Jacobi eigensolver.

use nalgebra::DMatrix;

/// Sweeps before giving up (a sweep visits every pair once; a nearly
/// diagonal matrix settles in two or three, a dense one in about ten).
const MAX_SWEEPS: usize = 60;

/// Eigenvalues (unsorted, in the order of the diagonal they converge
/// from) and orthonormal eigenvectors (columns) of the symmetric `a` (its
/// lower triangle is read). `None` if it does not converge in
/// `MAX_SWEEPS` (60) sweeps or meets a non-finite entry.
pub fn symmetric_eigen(a: &DMatrix<f64>) -> Option<(Vec<f64>, DMatrix<f64>)> {
    let n = a.nrows();
    // Column-major, both triangles kept equal: a rotation of the pair
    // (p, q) combines columns p and q (contiguous), then mirrors them into
    // rows p and q.
    let mut a: Vec<f64> = DMatrix::from_fn(n, n, |i, j| if i >= j { a[(i, j)] } else { a[(j, i)] })
        .as_slice()
        .to_vec();
    if a.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mut v = DMatrix::<f64>::identity(n, n).as_slice().to_vec();
    let at = |i: usize, j: usize| j * n + i;
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for q in 1..n {
            for p in 0..q {
                let apq = a[at(p, q)];
                if apq == 0.0 {
                    continue;
                }
                let (app, aqq) = (a[at(p, p)], a[at(q, q)]);
                if apq.abs() <= 1e-14 * (app * aqq).abs().sqrt() {
                    continue;
                }
                rotated = true;
                // tan of the angle that zeroes a_pq, the smaller root
                // (Rutishauser's formulation).
                let theta = (aqq - app) / (2.0 * apq);
                let t = if theta.abs() > 1e150 {
                    0.5 / theta
                } else {
                    theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
                };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                rotate(&mut a, n, p, q, c, s);
                a[at(p, p)] = app - t * apq;
                a[at(q, q)] = aqq + t * apq;
                a[at(p, q)] = 0.0;
                a[at(q, p)] = 0.0;
                for r in (0..n).filter(|&r| r != p && r != q) {
                    a[at(p, r)] = a[at(r, p)];
                    a[at(q, r)] = a[at(r, q)];
                }
                rotate(&mut v, n, p, q, c, s);
            }
        }
        if !rotated {
            let values = (0..n).map(|i| a[at(i, i)]).collect();
            return Some((values, DMatrix::from_vec(n, n, v)));
        }
        if a.iter().any(|x| !x.is_finite()) {
            return None;
        }
    }
    None
}

/// Columns `p < q` of the column-major `n x n` matrix `m` replaced by
/// `c m_p - s m_q` and `s m_p + c m_q`.
fn rotate(m: &mut [f64], n: usize, p: usize, q: usize, c: f64, s: f64) {
    let (left, right) = m.split_at_mut(q * n);
    let (cp, cq) = (&mut left[p * n..(p + 1) * n], &mut right[..n]);
    for (x, y) in cp.iter_mut().zip(cq.iter_mut()) {
        let (a, b) = (*x, *y);
        *x = c * a - s * b;
        *y = s * a + c * b;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A matrix with known eigenvalues: `Q diag(lambda) Q^T` for a product
    /// of rotations `Q`; the eigenvalues back to a few ulps and the
    /// vectors orthonormal and satisfying `A v = lambda v`.
    #[test]
    fn recovers_a_known_spectrum() {
        let n = 7;
        let lambda: Vec<f64> = (0..n).map(|i| (i as f64 + 1.0).powi(3) - 20.0).collect();
        let mut q = DMatrix::<f64>::identity(n, n);
        for k in 0..n - 1 {
            let (c, s) = ((0.3 + k as f64).cos(), (0.3 + k as f64).sin());
            let mut g = DMatrix::<f64>::identity(n, n);
            g[(k, k)] = c;
            g[(k + 1, k + 1)] = c;
            g[(k, k + 1)] = -s;
            g[(k + 1, k)] = s;
            q = &q * g;
        }
        let a = &q * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(lambda.clone())) * q.transpose();
        let (mut got, v) = symmetric_eigen(&a).unwrap();
        let residual =
            (&a * &v - &v * DMatrix::from_diagonal(&nalgebra::DVector::from_vec(got.clone()))).amax();
        assert!(residual < 1e-12 * 323.0, "{residual}");
        assert!((v.transpose() * &v - DMatrix::<f64>::identity(n, n)).amax() < 1e-14);
        got.sort_by(f64::total_cmp);
        for (g, l) in got.iter().zip(&lambda) {
            assert!((g - l).abs() < 1e-12 * 323.0, "{g} vs {l}");
        }
    }

    /// A graded matrix `D H D` (`H` well conditioned, `D` spanning twenty
    /// decades): each eigenvalue to 1e-14 of itself, against the
    /// eigenvalues of the 2x2 blocks it decouples into computed in closed
    /// form. QR would leave the smallest with an absolute error of about
    /// `eps` times the largest, 1e-4 of themselves here.
    #[test]
    fn is_accurate_relative_to_each_eigenvalue_of_a_graded_matrix() {
        // Two decoupled 2x2 blocks [[d1^2, e d1 d2], [e d1 d2, d2^2]].
        let blocks: [(f64, f64, f64); 2] = [(1e10, 1e9, 0.3), (1e-5, 3e-6, -0.2)];
        let mut a = DMatrix::zeros(4, 4);
        let mut exact = Vec::new();
        for (b, (d1, d2, e)) in blocks.iter().enumerate() {
            let (x, y, z) = (d1 * d1, d2 * d2, e * d1 * d2);
            a[(2 * b, 2 * b)] = x;
            a[(2 * b + 1, 2 * b + 1)] = y;
            a[(2 * b, 2 * b + 1)] = z;
            a[(2 * b + 1, 2 * b)] = z;
            // The product of the roots is x y - z^2 = x y (1 - e^2), so the
            // small root is that over the large one: no cancellation.
            let big = 0.5 * (x + y) + (0.25 * (x - y) * (x - y) + z * z).sqrt();
            exact.push(big);
            exact.push(x * y * (1.0 - e * e) / big);
        }
        let (mut got, _) = symmetric_eigen(&a).unwrap();
        got.sort_by(f64::total_cmp);
        exact.sort_by(f64::total_cmp);
        for (g, x) in got.iter().zip(&exact) {
            assert!(((g - x) / x).abs() < 1e-14, "{g} vs {x}");
        }
    }

    #[test]
    fn refuses_non_finite_entries() {
        let mut a = DMatrix::<f64>::identity(3, 3);
        a[(1, 0)] = f64::NAN;
        assert!(symmetric_eigen(&a).is_none());
    }
}
