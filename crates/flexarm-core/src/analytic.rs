//! Closed-form Euler-Bernoulli results to test the finite elements against.
//!
//! Every case is a uniform beam of length `L`, rigidity `EI`, mass per
//! length `m`, with `omega_k = (beta_k L)^2 sqrt(EI / (m L^4))`. Each
//! frequency equation is written for `lambda = beta L` and solved by
//! bisection on sign changes of a determinant scaled by `exp(-lambda)` (so
//! no hyperbolic overflow).
//!
//! Hub inertia (pinned root on a free hub of inertia `J`, free tip):
//! `Y = a (cosh - cos) + b sinh + c sin`, `Y(0) = 0`; the hub obeys
//! `J theta'' = EI y''(0)`, i.e. `-omega^2 J Y'(0) = EI Y''(0)`, which with
//! `mu = J / (m L^3)` reads `a + mu lambda^3 (b + c) / 2 = 0`; the free tip
//! gives `Y''(L) = Y'''(L) = 0`:
//!
//! ```text
//! | 1              mu l^3 / 2   mu l^3 / 2 |
//! | ch + co        sh           -sn        | = 0     (ch = cosh l, sn = sin l, ...)
//! | sh - sn        ch           -co        |
//! ```
//!
//! `mu -> inf` gives `1 + cos cosh = 0` (clamped-free), `mu -> 0` gives
//! `tan = tanh` (hinged-free).
//!
//! Hub inertia and a torsional spring (the servo condition with `kd = 0`:
//! a position servo of gain `k_p` on the hub angle): the hub now obeys
//! `J theta'' + k_p theta = EI y''(0)`, i.e.
//! `(k_p - omega^2 J) Y'(0) = EI Y''(0)`. With `Y'(0) = beta (b + c)`,
//! `Y''(0) = 2 a beta^2`, `omega^2 = beta^4 EI / m` and `kappa = k_p L / EI`
//! it reads `a + (mu l^3 - kappa / l) (b + c) / 2 = 0`: the first row of the
//! determinant above with `mu l^3 / 2` replaced by `(mu l^3 - kappa / l) / 2`.
//! `kappa = 0` is the hub-inertia equation; as `kappa -> inf` the row tends
//! to `b + c = 0`, `Y'(0) = 0`, and the roots to `1 + cos cosh = 0`
//! (clamped-free). With `kappa > 0` the hub's rigid mode becomes the first
//! root, the servo mode (`l^4 -> kappa / (mu + 1/3)` as `kappa -> 0`).
//!
//! Tip mass (clamped root, tip mass `M` and rotary inertia `I` at the free
//! end): `Y = a (cosh - cos) + b (sinh - sin)`, with
//! `EI Y''(L) = omega^2 I Y'(L)` and `EI Y'''(L) = -omega^2 M Y(L)`; with
//! `alpha = M / (m L)`, `j = I / (m L^3)`:
//!
//! ```text
//! | ch + co - j l^3 (sh + sn)        sh + sn - j l^3 (ch - co)  |
//! | sh - sn + alpha l (ch - co)      ch + co + alpha l (sh - sn) | = 0
//! ```

/// Angular frequency (rad/s) of root `lambda = beta L`.
pub fn omega(lambda: f64, flexural_rigidity: f64, mass_per_length: f64, length: f64) -> f64 {
    lambda * lambda * (flexural_rigidity / (mass_per_length * length.powi(4))).sqrt()
}

/// The first `count` roots of `f` above `start`, by scanning in steps of
/// `step` and bisecting each sign change to machine precision.
pub fn roots(f: impl Fn(f64) -> f64, start: f64, step: f64, count: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(count);
    let mut a = start;
    let mut fa = f(a);
    while out.len() < count {
        let b = a + step;
        let fb = f(b);
        if fa == 0.0 {
            out.push(a);
        } else if fa.signum() != fb.signum() {
            let (mut lo, mut hi, mut flo) = (a, b, fa);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                let fm = f(mid);
                if fm.signum() == flo.signum() {
                    lo = mid;
                    flo = fm;
                } else {
                    hi = mid;
                }
                if hi - lo <= 4.0 * f64::EPSILON * hi {
                    break;
                }
            }
            out.push(0.5 * (lo + hi));
        }
        a = b;
        fa = fb;
    }
    out
}

/// Roots of `1 + cos(l) cosh(l) = 0` (clamped-free).
pub fn clamped_free_roots(count: usize) -> Vec<f64> {
    roots(
        |l| (-l).exp() + l.cos() * 0.5 * (1.0 + (-2.0 * l).exp()),
        0.5,
        0.05,
        count,
    )
}

/// Flexible roots of `tan(l) = tanh(l)` (hinged-free, no hub inertia).
pub fn hinged_free_roots(count: usize) -> Vec<f64> {
    // sin cosh - cos sinh = 0, scaled by exp(-l).
    roots(
        |l| {
            let e = (-2.0 * l).exp();
            l.sin() * 0.5 * (1.0 + e) - l.cos() * 0.5 * (1.0 - e)
        },
        1.0,
        0.05,
        count,
    )
}

/// Flexible roots of a pinned beam on a free hub with `mu = J / (m L^3)`.
pub fn hub_inertia_roots(mu: f64, count: usize) -> Vec<f64> {
    roots(
        |l| {
            let e = (-l).exp();
            let (ch, sh) = (0.5 * (1.0 + e * e), 0.5 * (1.0 - e * e)); // cosh, sinh times e
            let (co, sn) = (l.cos() * e, l.sin() * e);
            let g = mu * l.powi(3) / 2.0;
            // 3x3 determinant, rows scaled by e (rows 2, 3).
            let r2 = [ch + co, sh, -sn];
            let r3 = [sh - sn, ch, -co];
            let minor = |i: usize, j: usize| r2[i] * r3[j] - r2[j] * r3[i];
            minor(1, 2) - g * minor(0, 2) + g * minor(0, 1)
        },
        1.0,
        0.02,
        count,
    )
}

/// Roots of a pinned beam on a hub with `mu = J / (m L^3)` restrained by a
/// torsional spring `kappa = k_p L / EI`. With `kappa = 0` the flexible
/// roots (as [`hub_inertia_roots`]); with `kappa > 0` the servo mode first.
///
/// Eliminating `b` and `c` from the determinant above (module docs) with
/// the Krylov functions `S = (ch + co)/2`, `T = (sh + sn)/2`, `U = (ch -
/// co)/2`, `V = (sh - sn)/2` and the identities `S^2 - T V = (1 + ch co)/2`,
/// `U T - S V = (ch sn - co sh)/2` gives the equation in the form
///
/// ```text
/// (kappa - mu l^4) (1 + cosh l cos l) = l (cosh l sin l - cos l sinh l)
/// ```
///
/// whose two sides are the clamped-free (`kappa -> inf`) and the hinged
/// (`kappa = mu = 0`) frequency functions. Below `l = 1` both are summed
/// from the power series of `S, T, U, V` (positive terms: a soft spring's
/// root `l^4 ~ kappa / (mu + 1/3)` to an ulp, where the closed forms
/// cancel to nothing); above, from the closed forms scaled by `exp(-l)`.
pub fn hub_spring_roots(mu: f64, kappa: f64, count: usize) -> Vec<f64> {
    let f = |l: f64| {
        let (clamped, hinged) = if l < 1.0 {
            let [s, t, u, v] = krylov(l);
            (2.0 * (s * s - t * v), 2.0 * (u * t - s * v))
        } else {
            let e = (-l).exp();
            let (ch, sh) = (0.5 * (1.0 + e * e), 0.5 * (1.0 - e * e));
            (e + ch * l.cos(), ch * l.sin() - l.cos() * sh)
        };
        let g = kappa - mu * l.powi(4);
        // Divided by 1 + |g| so that a stiff spring does not swamp the
        // sign test (the roots are unchanged).
        (g * clamped - l * hinged) / (1.0 + g.abs())
    };
    // The soft spring's root lies near (kappa / (mu + 1/3))^(1/4): start
    // the scan well below it.
    if kappa == 0.0 || count == 0 {
        return roots(f, 1.0, 0.005, count);
    }
    let soft = (kappa / (mu + 1.0 / 3.0)).powf(0.25);
    let mut out = roots(f, (0.25 * soft).min(1e-4), (0.25 * soft).clamp(1e-7, 0.005), 1);
    // Past the first root, a fixed step.
    out.extend(roots(f, out[0] * (1.0 + 1e-9), 0.005, count - 1));
    out
}

/// The Krylov functions `[S, T, U, V]` of `l` (`(cosh + cos)/2`, `(sinh +
/// sin)/2`, `(cosh - cos)/2`, `(sinh - sin)/2`) by their power series
/// `sum l^(4k + i) / (4k + i)!` (`i = 0, 1, 2, 3`): positive terms, so
/// accurate to an ulp for small `l`.
fn krylov(l: f64) -> [f64; 4] {
    let mut out = [0.0; 4];
    let mut term = 1.0;
    for n in 0..80 {
        out[n % 4] += term;
        term *= l / (n + 1) as f64;
        // For l < 1, V (~ l^3 / 6) is the smallest: every sum settled.
        if n >= 3 && term < 1e-19 * out[3] {
            break;
        }
    }
    out
}

/// Roots of a cantilever with tip mass ratio `alpha = M/(mL)` and tip
/// inertia ratio `j = I/(m L^3)`.
pub fn tip_mass_roots(alpha: f64, j: f64, count: usize) -> Vec<f64> {
    roots(
        |l| {
            let e = (-l).exp();
            let (ch, sh) = (0.5 * (1.0 + e * e), 0.5 * (1.0 - e * e));
            let (co, sn) = (l.cos() * e, l.sin() * e);
            let jl = j * l.powi(3);
            let al = alpha * l;
            let a11 = ch + co - jl * (sh + sn);
            let a12 = sh + sn - jl * (ch - co);
            let a21 = sh - sn + al * (ch - co);
            let a22 = ch + co + al * (sh - sn);
            a11 * a22 - a12 * a21
        },
        0.3,
        0.02,
        count,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// docs/physics.md §6 table.
    #[test]
    fn tabulated_roots() {
        let c = clamped_free_roots(4);
        for (r, t) in c.iter().zip([1.875104, 4.694091, 7.854757, 10.995541]) {
            assert!((r - t).abs() < 1e-6, "{r} vs {t}");
        }
        let h = hinged_free_roots(4);
        for (r, t) in h.iter().zip([3.926602, 7.068583, 10.210176, 13.351769]) {
            assert!((r - t).abs() < 1e-6, "{r} vs {t}");
        }
    }

    #[test]
    fn hub_inertia_spans_hinged_to_clamped() {
        let small = hub_inertia_roots(1e-9, 2);
        let large = hub_inertia_roots(1e9, 2);
        let h = hinged_free_roots(2);
        let c = clamped_free_roots(2);
        for i in 0..2 {
            assert!((small[i] - h[i]).abs() < 1e-5, "{small:?} {h:?}");
            assert!((large[i] - c[i]).abs() < 1e-5, "{large:?} {c:?}");
        }
        let mid = hub_inertia_roots(0.5, 1)[0];
        assert!(mid > c[0] && mid < h[0]);
    }

    /// The spring hub spans the hub-inertia equation (`kappa = 0`) to
    /// clamped-free (`kappa -> inf`); the servo mode tends to the rigid-hub
    /// oscillator `l^4 = kappa / (mu + 1/3)` for a soft spring.
    #[test]
    fn hub_spring_spans_hub_inertia_to_clamped() {
        let mu = 0.4;
        let free = hub_spring_roots(mu, 0.0, 3);
        let hub = hub_inertia_roots(mu, 3);
        for i in 0..3 {
            assert!((free[i] - hub[i]).abs() < 1e-12, "{free:?} {hub:?}");
        }
        // kappa = 1e-8: the servo mode first, then the hub-inertia roots
        // moved by O(kappa).
        let soft = hub_spring_roots(mu, 1e-8, 3);
        let rigid = (1e-8f64 / (mu + 1.0 / 3.0)).powf(0.25);
        assert!((soft[0] / rigid - 1.0).abs() < 1e-6, "{} vs {rigid}", soft[0]);
        assert!((soft[1] - hub[0]).abs() < 1e-6);
        // kappa = 1e9: the flexible roots are clamped-free's to O(1/kappa);
        // the servo mode lies far above.
        let stiff = hub_spring_roots(mu, 1e9, 2);
        let c = clamped_free_roots(2);
        for i in 0..2 {
            assert!((stiff[i] - c[i]).abs() < 1e-7, "{stiff:?} {c:?}");
        }
    }

    #[test]
    fn tip_mass_zero_is_clamped_free() {
        let r = tip_mass_roots(0.0, 0.0, 3);
        let c = clamped_free_roots(3);
        for i in 0..3 {
            assert!((r[i] - c[i]).abs() < 1e-9);
        }
        // A heavy tip mass lowers the first root (alpha = 1: 1.2479, Blevins).
        let heavy = tip_mass_roots(1.0, 0.0, 1)[0];
        assert!((heavy - 1.24792).abs() < 1e-4, "{heavy}");
    }
}
