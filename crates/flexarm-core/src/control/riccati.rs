//! The algebraic Riccati equations of optimal control and estimation,
//! solved by the structure-preserving doubling algorithm (SDA).
//!
//! Discrete (DARE): `X = Aᵀ X A − Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A + Q`.
//! Continuous (CARE): `Aᵀ X + X A − X B R⁻¹ Bᵀ X + Q = 0`.
//!
//! SDA (Chu, Fan, Lin, Wang, *Linear Algebra Appl.* 396, 2005; Huang, Li,
//! Lin, *Structure-Preserving Doubling Algorithms for Nonlinear Matrix
//! Equations*, SIAM 2018) iterates on the symplectic pencil's standard form
//! `(Â, Ĝ, Ĥ)`, starting from `(A, B R⁻¹ Bᵀ, Q)` for the DARE:
//!
//! ```text
//! W = I + G H,   A' = A W⁻¹ A,   G' = G + A W⁻¹ G Aᵀ,   H' = H + Aᵀ H W⁻¹ A
//! ```
//!
//! `H` converges quadratically to the stabilising solution when `(A, B)` is
//! stabilisable and `(A, Q)` detectable; each step squares the ratio of
//! the closed loop's eigenvalues inside and outside the unit circle. It
//! needs only linear solves, no ordered Schur form. The CARE is mapped to
//! a DARE with the same stabilising solution by the Cayley transform
//! `(H + γI)(H − γI)⁻¹` of its Hamiltonian (derivation in
//! `docs/physics.md`, "The control layer"): with `A_γ = A − γI` and
//! `W_γ = A_γᵀ + Q A_γ⁻¹ G`,
//!
//! ```text
//! Â = I + 2γ W_γ⁻ᵀ,   Ĝ = 2γ A_γ⁻¹ G W_γ⁻¹,   Ĥ = 2γ W_γ⁻¹ Q A_γ⁻¹.
//! ```
//!
//! The solution is checked, not trusted: finite, symmetric, positive
//! semidefinite to round-off, and its closed loop stable; otherwise the
//! pair is reported as not stabilisable (or the weights as not detectable).

use nalgebra::DMatrix;

use super::ControlError;

/// Largest number of doubling steps (each squares the convergence ratio:
/// 60 steps reach a ratio of `1 − 1e-17` per original step).
const MAX_STEPS: usize = 60;

/// A doubling step that changes the iterate by less than this part of its
/// size, and by no less than half the step before, has reached round-off.
const STAGNANT: f64 = 1e-11;

/// Symmetric part of `m`, in place.
fn symmetrize(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    for i in 0..n {
        for j in 0..i {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

fn solve(a: &DMatrix<f64>, b: &DMatrix<f64>, what: &'static str) -> Result<DMatrix<f64>, ControlError> {
    a.clone()
        .lu()
        .solve(b)
        .filter(|x| x.iter().all(|v| v.is_finite()))
        .ok_or(ControlError::Singular(what))
}

/// Checks the shapes and symmetry of a Riccati problem.
fn check(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<(), ControlError> {
    let n = a.nrows();
    let m = b.ncols();
    if a.ncols() != n || b.nrows() != n || q.shape() != (n, n) || r.shape() != (m, m) || n == 0 || m == 0 {
        return Err(ControlError::Shape(format!(
            "A is {}x{}, B {}x{}, Q {}x{}, R {}x{}",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols(),
            q.nrows(),
            q.ncols(),
            r.nrows(),
            r.ncols()
        )));
    }
    for (name, w) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if !w.iter().all(|v| v.is_finite()) {
            return Err(ControlError::NonFinite(name));
        }
    }
    super::positive_semidefinite(q, "Q")?;
    super::positive_definite(r, "R")?;
    Ok(())
}

/// Checks a Riccati problem and forms its `G = B R⁻¹ Bᵀ` and `Q`,
/// both symmetrised: the start of either equation.
fn prepared(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ControlError> {
    check(a, b, q, r)?;
    let mut g = b * solve(r, &b.transpose(), "R")?;
    symmetrize(&mut g);
    let mut q = q.clone();
    symmetrize(&mut q);
    Ok((g, q))
}

/// Doubling on the standard form `(a, g, h)` until `h` settles: the
/// DARE's stabilising solution.
fn doubling(
    mut a: DMatrix<f64>,
    mut g: DMatrix<f64>,
    mut h: DMatrix<f64>,
) -> Result<DMatrix<f64>, ControlError> {
    let n = a.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let mut last_change = f64::INFINITY;
    for _ in 0..MAX_STEPS {
        let w = &eye + &g * &h;
        let lu = w.lu();
        let (Some(wa), Some(wg)) = (lu.solve(&a), lu.solve(&g)) else {
            return Err(ControlError::NotStabilisable);
        };
        let h_next = &h + a.transpose() * &h * &wa;
        let mut g_next = &g + &a * wg * a.transpose();
        let a_next = &a * wa;
        symmetrize(&mut g_next);
        let mut h_next = h_next;
        symmetrize(&mut h_next);
        if !h_next.iter().all(|v| v.is_finite()) {
            return Err(ControlError::NotStabilisable);
        }
        let change = (&h_next - &h).norm();
        let size = h_next.norm();
        h = h_next;
        g = g_next;
        a = a_next;
        if change <= 1e-15 * size || size == 0.0 {
            return Ok(h);
        }
        // Converged to the round-off of the products (the iterates of a
        // large or poorly scaled problem wander at 1e-14 or so of their
        // size, where the quadratic convergence would have them fall): the
        // change has stopped falling. Accepted here and checked by the
        // caller (a stable closed loop, a positive semidefinite solution).
        if change <= STAGNANT * size && change >= 0.5 * last_change {
            return Ok(h);
        }
        last_change = change;
        // Once A has vanished, nothing changes any more.
        if a.norm() == 0.0 {
            return Ok(h);
        }
    }
    Err(ControlError::NotConverged)
}

/// The stabilising solution of the DARE
/// `X = Aᵀ X A − Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A + Q`.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, ControlError> {
    let (g, qs) = prepared(a, b, q, r)?;
    let solved = doubling(a.clone(), g, qs).and_then(|x| {
        let k = dlqr_gain(a, b, r, &x)?;
        let closed = a - b * &k;
        // Within 1e-9 of the unit circle is not stabilised (a time
        // constant of 1e9 samples; the loop's verdict calls it marginal).
        if spectral_radius(&closed) >= 1.0 - 1e-9 {
            return Err(ControlError::NotStabilisable);
        }
        super::positive_semidefinite(&x, "the Riccati solution")
            .map_err(|_| ControlError::NotStabilisable)?;
        Ok(x)
    });
    solved.map_err(|e| diagnosed(e, a, b, q, true))
}

/// A failure to converge or to stabilise, explained where the PBH test
/// finds why: a mode on or beyond the stability boundary (`|λ| >= 1`
/// discrete, `Re λ >= 0` continuous) that `b` cannot move
/// ([`ControlError::Unreachable`]) or that `q` does not weigh
/// ([`ControlError::Unweighted`]). Otherwise the error as it was.
fn diagnosed(
    e: ControlError,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    discrete: bool,
) -> ControlError {
    if !matches!(e, ControlError::NotConverged | ControlError::NotStabilisable) {
        return e;
    }
    if let Some(l) = lost_mode(a, b, discrete) {
        return ControlError::Unreachable(l);
    }
    if let Some(l) = lost_mode(&a.transpose(), q, discrete) {
        return ControlError::Unweighted(l);
    }
    e
}

/// The first eigenvalue `λ` of `a` on or beyond the stability boundary
/// (within 1e-9) at which `[a − λI, b]` loses rank: its smallest singular
/// value below 1e-9 of the norm of `[a, b]` (the PBH test; a mode moved
/// that weakly is, for a design, not moved).
fn lost_mode(a: &DMatrix<f64>, b: &DMatrix<f64>, discrete: bool) -> Option<super::Eigenvalue> {
    use nalgebra::Complex;
    let n = a.nrows();
    let scale = a.norm().max(b.norm());
    let boundary = |l: &Complex<f64>| {
        if discrete {
            l.norm() >= 1.0 - 1e-9
        } else {
            l.re >= -1e-9 * scale.max(1.0)
        }
    };
    for l in a
        .complex_eigenvalues()
        .iter()
        .filter(|l| l.im >= 0.0 && boundary(l))
    {
        let m = DMatrix::from_fn(n, n + b.ncols(), |i, j| {
            if j < n {
                Complex::new(a[(i, j)], 0.0) - if i == j { *l } else { Complex::new(0.0, 0.0) }
            } else {
                Complex::new(b[(i, j - n)], 0.0)
            }
        });
        let smallest = m.singular_values().min();
        if smallest <= 1e-9 * scale {
            return Some(super::Eigenvalue {
                re: l.re,
                im: l.im,
                discrete,
            });
        }
    }
    None
}

/// The stabilising solution of the CARE `Aᵀ X + X A − X B R⁻¹ Bᵀ X + Q = 0`.
///
/// Doubling on the Cayley transform, then defect correction: with the
/// residual `E = AᵀX + XA − XGX + Q` of the current `X` and its closed loop
/// `A_c = A − G X`, the correction `Δ` solves the CARE
/// `A_cᵀ Δ + Δ A_c − Δ G Δ + E = 0` (expand the CARE at `X + Δ`), whose
/// solution is as small as `E`; each pass gains the doubling's relative
/// accuracy again, until the residual stops falling.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, ControlError> {
    let weights = q;
    let (g, q) = prepared(a, b, q, r)?;
    let mut x = cayley_doubling(a, &g, &q).map_err(|e| diagnosed(e, a, b, weights, false))?;
    let mut residual = care_defect(a, &g, &q, &x);
    let mut size = care_residual(a, b, &q, r, &x);
    for _ in 0..3 {
        if size < 1e-15 {
            break;
        }
        let closed = a - &g * &x;
        let Ok(delta) = cayley_doubling(&closed, &g, &residual) else {
            break;
        };
        let mut next = &x + delta;
        symmetrize(&mut next);
        let next_size = care_residual(a, b, &q, r, &next);
        if next_size.is_nan() || next_size >= 0.5 * size {
            break;
        }
        x = next;
        size = next_size;
        residual = care_defect(a, &g, &q, &x);
    }
    let k = solve(r, &(b.transpose() * &x), "R")?;
    let closed = a - b * k;
    let stable = closed
        .complex_eigenvalues()
        .iter()
        .all(|l| l.re < 0.0 && l.re.is_finite());
    if !stable {
        return Err(diagnosed(ControlError::NotStabilisable, a, b, &q, false));
    }
    super::positive_semidefinite(&x, "the Riccati solution").map_err(|_| ControlError::NotStabilisable)?;
    Ok(x)
}

/// `AᵀX + XA − XGX + Q`, symmetrised.
fn care_defect(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>, x: &DMatrix<f64>) -> DMatrix<f64> {
    let atx = a.transpose() * x;
    let mut e = &atx + atx.transpose() - x * g * x + q;
    symmetrize(&mut e);
    e
}

/// Doubling on the Cayley transform of the CARE `(a, g, q)`.
fn cayley_doubling(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<DMatrix<f64>, ControlError> {
    let n = a.nrows();
    let gamma = cayley_shift(a, g, q);
    let eye = DMatrix::<f64>::identity(n, n);
    let ag = a - &eye * gamma;
    let ag_inv = solve(&ag, &eye, "A - γI")?;
    let w = ag.transpose() + q * &ag_inv * g;
    let w_inv = solve(&w, &eye, "the Cayley transform")?;
    let a0 = &eye + w_inv.transpose() * (2.0 * gamma);
    let mut g0 = &ag_inv * g * &w_inv * (2.0 * gamma);
    let mut h0 = &w_inv * q * &ag_inv * (2.0 * gamma);
    symmetrize(&mut g0);
    symmetrize(&mut h0);
    doubling(a0, g0, h0)
}

/// The Cayley transform's shift γ > 0: the geometric mean of the largest
/// and the smallest nonzero magnitude among the Hamiltonian's scales
/// (|eigenvalues of A|, and `sqrt(‖G‖ ‖Q‖)`, the size of the feedback's
/// own poles), so that the transformed eigenvalues stay away from the unit
/// circle at both ends of a wide spectrum (a flexible arm's spans 0 to
/// thousands of rad/s).
fn cayley_shift(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> f64 {
    let eigenvalues = a.complex_eigenvalues();
    let mut scales: Vec<f64> = eigenvalues
        .iter()
        .map(|l| l.norm())
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let coupling = (g.norm() * q.norm()).sqrt().sqrt();
    if coupling.is_finite() && coupling > 0.0 {
        scales.push(coupling);
    }
    let hi = scales.iter().copied().fold(0.0, f64::max);
    let lo = scales.iter().copied().fold(f64::INFINITY, f64::min);
    let mut gamma = if hi > 0.0 { (hi * lo).sqrt() } else { 1.0 };
    // Not an eigenvalue of A (A − γI must be invertible).
    if eigenvalues
        .iter()
        .any(|l| (l.re - gamma).abs() < 1e-8 * gamma && l.im.abs() < 1e-8 * gamma)
    {
        gamma *= 1.1;
    }
    gamma
}

/// `K = (R + Bᵀ X B)⁻¹ Bᵀ X A`.
pub(crate) fn dlqr_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Result<DMatrix<f64>, ControlError> {
    let bx = b.transpose() * x;
    solve(&(r + &bx * b), &(bx * a), "R + BᵀXB")
}

/// Largest magnitude among the eigenvalues of `m`.
pub(crate) fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, |a: f64, b| if b.is_nan() { f64::INFINITY } else { a.max(b) })
}

/// The relative residual of a CARE solution, `‖AᵀX + XA − XGX + Q‖ / (‖AᵀX‖ + ‖XGX‖ + ‖Q‖)`.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> f64 {
    let Some(rinv_bt) = r.clone().lu().solve(&b.transpose()) else {
        return f64::INFINITY;
    };
    let xgx = x * b * rinv_bt * x;
    let atx = a.transpose() * x;
    let res = &atx + atx.transpose() - &xgx + q;
    res.norm() / (2.0 * atx.norm() + xgx.norm() + q.norm())
}

/// The relative residual of a DARE solution.
pub fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> f64 {
    let bx = b.transpose() * x;
    let Some(k) = (r + &bx * b).lu().solve(&(&bx * a)) else {
        return f64::INFINITY;
    };
    let axa = a.transpose() * x * a;
    let corr = a.transpose() * bx.transpose() * k;
    let res = &axa - &corr + q - x;
    res.norm() / (axa.norm() + corr.norm() + q.norm() + x.norm())
}

/// Eigenvalues of `m` as `(re, im)`, sorted by real part then imaginary.
pub fn eigenvalues(m: &DMatrix<f64>) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = m.complex_eigenvalues().iter().map(|l| (l.re, l.im)).collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    v
}
