//! Input shaping: a commanded move convolved with a few impulses timed so
//! that the vibration they excite in a mode cancels (Singer and Seering,
//! *J. Dyn. Sys. Meas. Control* 112, 1990; Singhose, Seering and Singer,
//! *J. Mech. Des.* 116, 1994). Designed for a mode of frequency `f` and
//! damping ratio `ζ`, with `K = exp(−ζπ/√(1−ζ²))` and the half damped
//! period `T = 1/(2 f √(1−ζ²))`:
//!
//! - ZV: amplitudes `[1, K] / (1 + K)` at `[0, T]`: no residual vibration
//!   at the design frequency;
//! - ZVD: `[1, 2K, K²] / (1 + K)²` at `[0, T, 2T]`: also zero slope there,
//!   so it tolerates an error in the frequency;
//! - EI (extra insensitive, tolerance `V`): `[(1+V')/4, K(1−V')/2,
//!   K²(1+V')/4]` normalised, at `[0, T, 2T]`, with `V'` chosen so that
//!   the residual at the design frequency is exactly `V`; undamped this is
//!   Singhose's EI shaper, whose residual stays below `V` over the widest
//!   band of the three. Damped, it is the same construction with each
//!   impulse weighted by the decay over its delay: its residual at the
//!   design frequency is still exactly `V`, but the hump moves off it and
//!   the band narrows with damping (at ζ = 0.02 it is narrower than
//!   ZVD's). It is not Singhose's optimised damped EI, which solves for
//!   the impulses numerically; [`Shaper::residual`] gives the exact curve
//!   of what was built, and `flexarm design shaper` prints it.
//!
//! Several modes are shaped by convolving their shapers.

/// The shaper kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Zero vibration.
    Zv,
    /// Zero vibration and derivative.
    Zvd,
    /// Extra insensitive.
    Ei,
}

impl Kind {
    /// Its name as written in scenarios and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Zv => "zv",
            Kind::Zvd => "zvd",
            Kind::Ei => "ei",
        }
    }
}

/// Residual vibration an EI shaper tolerates at its design frequency
/// unless told otherwise (5 %, Singhose's usual choice).
pub const DEFAULT_EI_TOLERANCE: f64 = 0.05;

/// A sequence of impulses `(time s, amplitude)`, amplitudes positive and
/// summing to 1, times ascending from 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Shaper {
    /// The impulses.
    pub impulses: Vec<(f64, f64)>,
}

impl Shaper {
    /// The identity (one unit impulse at 0): no shaping.
    pub fn identity() -> Shaper {
        Shaper {
            impulses: vec![(0.0, 1.0)],
        }
    }

    /// The shaper of `kind` for a mode at `frequency_hz` with damping ratio
    /// `zeta` (`0 <= zeta < 1`); `tolerance` is the EI's `V`.
    pub fn design(kind: Kind, frequency_hz: f64, zeta: f64, tolerance: f64) -> Option<Shaper> {
        if !(frequency_hz.is_finite() && frequency_hz > 0.0 && (0.0..1.0).contains(&zeta)) {
            return None;
        }
        let root = (1.0 - zeta * zeta).sqrt();
        let k = (-zeta * std::f64::consts::PI / root).exp();
        let half = 0.5 / (frequency_hz * root);
        let a: Vec<f64> = match kind {
            Kind::Zv => vec![1.0, k],
            Kind::Zvd => vec![1.0, 2.0 * k, k * k],
            Kind::Ei => {
                if !(tolerance > 0.0 && tolerance < 1.0) {
                    return None;
                }
                // Residual at design = K² V' / S(V'), S the amplitude sum.
                let v = tolerance;
                let vp = v * (1.0 + k).powi(2) / 4.0 / (k * k - v * (1.0 - k).powi(2) / 4.0);
                if !(vp > 0.0 && vp < 1.0) {
                    return None;
                }
                vec![(1.0 + vp) / 4.0, k * (1.0 - vp) / 2.0, k * k * (1.0 + vp) / 4.0]
            }
        };
        let sum: f64 = a.iter().sum();
        Some(Shaper {
            impulses: a
                .iter()
                .enumerate()
                .map(|(i, ai)| (i as f64 * half, ai / sum))
                .collect(),
        })
    }

    /// The shaper of `kind` for the lowest `count` oscillating modes of
    /// `modes` (each designed on its undamped frequency and damping
    /// ratio), convolved; `tolerance` is the EI's `V`. The error in words
    /// (too few oscillating modes, a tolerance or mode it cannot shape).
    pub fn for_modes(
        kind: Kind,
        modes: &[crate::modal::Mode],
        count: usize,
        tolerance: f64,
    ) -> Result<Shaper, String> {
        let oscillating: Vec<_> = modes
            .iter()
            .filter(|m| m.frequency_hz > 0.0 && m.damped_frequency_hz > 0.0)
            .take(count)
            .collect();
        if count == 0 || oscillating.len() < count {
            return Err(format!(
                "{count} modes to shape: the model has {} oscillating modes (at least 1)",
                oscillating.len()
            ));
        }
        if kind == Kind::Ei && !(tolerance > 0.0 && tolerance < 1.0) {
            return Err(format!("an EI tolerance of {tolerance}: allowed 0 < V < 1"));
        }
        let mut total = Shaper::identity();
        for m in oscillating {
            let one = Shaper::design(kind, m.frequency_hz, m.damping_ratio, tolerance).ok_or_else(|| {
                format!(
                    "no {} shaper for a mode at {} Hz with damping ratio {} (allowed 0 <= ζ < 1)",
                    kind.name(),
                    m.frequency_hz,
                    m.damping_ratio
                )
            })?;
            total = total.convolve(&one);
        }
        Ok(total)
    }

    /// The convolution of two shapers: shapes every mode either shapes.
    /// Impulses closer than 1 ns are merged.
    #[must_use]
    pub fn convolve(&self, other: &Shaper) -> Shaper {
        let mut all: Vec<(f64, f64)> = self
            .impulses
            .iter()
            .flat_map(|&(t1, a1)| other.impulses.iter().map(move |&(t2, a2)| (t1 + t2, a1 * a2)))
            .collect();
        all.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut merged: Vec<(f64, f64)> = Vec::with_capacity(all.len());
        for (t, a) in all {
            match merged.last_mut() {
                Some(last) if (t - last.0).abs() < 1e-9 => last.1 += a,
                _ => merged.push((t, a)),
            }
        }
        Shaper { impulses: merged }
    }

    /// The delay it adds to a move, s (its last impulse's time).
    pub fn duration(&self) -> f64 {
        self.impulses.last().map_or(0.0, |i| i.0)
    }

    /// Residual vibration after the last impulse in a mode at
    /// `frequency_hz`, damping `zeta`, relative to a single unit impulse
    /// (Singer and Seering's `V`): `e^{−ζω t_n} √(C² + S²)` with
    /// `C = Σ A_i e^{ζω t_i} cos(ω_d t_i)` and `S` the same with sine.
    pub fn residual(&self, frequency_hz: f64, zeta: f64) -> f64 {
        let w = std::f64::consts::TAU * frequency_hz;
        let wd = w * (1.0 - zeta * zeta).max(0.0).sqrt();
        let tn = self.duration();
        let (mut c, mut s) = (0.0, 0.0);
        for &(t, a) in &self.impulses {
            // e^{-ζω (t_n - t_i)} folded in, so nothing overflows.
            let decay = (-zeta * w * (tn - t)).exp();
            c += a * decay * (wd * t).cos();
            s += a * decay * (wd * t).sin();
        }
        c.hypot(s)
    }

    /// The band of frequency ratios `f / f_design` around 1 over which the
    /// residual stays at or below `tolerance` (`(low, high)`), found on a
    /// grid of 0.1 % steps between ratios 0.2 and 2 (the tolerance read
    /// with a relative slack of 1e-9, so that an EI shaper's own design
    /// point counts).
    pub fn insensitivity(&self, design_hz: f64, zeta: f64, tolerance: f64) -> Option<(f64, f64)> {
        let ok = |r: f64| self.residual(r * design_hz, zeta) <= tolerance * (1.0 + 1e-9);
        if !ok(1.0) {
            return None;
        }
        let step = 1e-3;
        let mut lo = 1.0;
        while lo - step >= 0.2 && ok(lo - step) {
            lo -= step;
        }
        let mut hi = 1.0;
        while hi + step <= 2.0 && ok(hi + step) {
            hi += step;
        }
        Some((lo, hi))
    }

    /// Shaped value at time `t` of a command `r(t)`: `Σ A_i r(t − t_i)`,
    /// with `r` zero before 0.
    pub fn apply(&self, t: f64, r: impl Fn(f64) -> f64) -> f64 {
        self.impulses
            .iter()
            .filter(|(ti, _)| t >= *ti)
            .map(|(ti, a)| a * r(t - ti))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zv_and_zvd_cancel_their_mode_and_zvd_is_flat_there() {
        for zeta in [0.0, 0.01, 0.1, 0.3] {
            for kind in [Kind::Zv, Kind::Zvd] {
                let s = Shaper::design(kind, 2.5, zeta, 0.0).unwrap();
                let sum: f64 = s.impulses.iter().map(|i| i.1).sum();
                assert!((sum - 1.0).abs() < 1e-15);
                assert!(s.residual(2.5, zeta) < 1e-14, "{kind:?} ζ {zeta}");
                // Unshaped, the same mode keeps all of its vibration.
                assert!((Shaper::identity().residual(2.5, zeta) - 1.0).abs() < 1e-15);
            }
            // ZVD's slope at the design frequency is zero: the residual
            // grows quadratically, ZV's linearly.
            let zvd = Shaper::design(Kind::Zvd, 2.5, zeta, 0.0).unwrap();
            let zv = Shaper::design(Kind::Zv, 2.5, zeta, 0.0).unwrap();
            let (a, b) = (zvd.residual(2.5 * 1.01, zeta), zvd.residual(2.5 * 1.02, zeta));
            assert!((b / a - 4.0).abs() < 0.1, "ZVD ratio {}", b / a);
            let (a, b) = (zv.residual(2.5 * 1.01, zeta), zv.residual(2.5 * 1.02, zeta));
            assert!((b / a - 2.0).abs() < 0.05, "ZV ratio {}", b / a);
        }
    }

    #[test]
    fn ei_leaves_its_tolerance_at_the_design_frequency() {
        for zeta in [0.0, 0.02, 0.1] {
            let v = 0.05;
            let ei = Shaper::design(Kind::Ei, 3.0, zeta, v).unwrap();
            assert!((ei.residual(3.0, zeta) - v).abs() < 1e-12, "ζ {zeta}");
            let band = |s: &Shaper| {
                let (lo, hi) = s.insensitivity(3.0, zeta, v).unwrap();
                hi - lo
            };
            let zv = Shaper::design(Kind::Zv, 3.0, zeta, 0.0).unwrap();
            let zvd = Shaper::design(Kind::Zvd, 3.0, zeta, 0.0).unwrap();
            assert!(band(&zvd) > band(&zv), "ζ {zeta}");
            // Undamped, EI is the widest of the three (0.398 against ZVD's
            // 0.286 and ZV's 0.062). Damped, the weighted construction
            // moves its hump off the design frequency and its band
            // narrows (0.206 at ζ = 0.02, below ZVD's 0.295): the
            // limitation the module documents.
            if zeta == 0.0 {
                assert!(band(&ei) > band(&zvd), "{} {}", band(&ei), band(&zvd));
            }
        }
        // Undamped: Singhose's EI, [(1+V)/4, (1-V)/2, (1+V)/4] at [0, T/2, T].
        let ei = Shaper::design(Kind::Ei, 1.0, 0.0, 0.05).unwrap();
        let want = [(0.0, 0.2625), (0.5, 0.475), (1.0, 0.2625)];
        for (got, want) in ei.impulses.iter().zip(want) {
            assert!(
                (got.0 - want.0).abs() < 1e-15 && (got.1 - want.1).abs() < 1e-15,
                "{got:?}"
            );
        }
        // ZV's band at 5 %: |cos(π r / 2)| <= 0.05, r in 1 ± 0.0318.
        let zv = Shaper::design(Kind::Zv, 1.0, 0.0, 0.0).unwrap();
        let (lo, hi) = zv.insensitivity(1.0, 0.0, 0.05).unwrap();
        let exact = 1.0 - 2.0 * (0.05f64).acos() / std::f64::consts::PI;
        assert!(
            (1.0 - lo - exact).abs() < 1e-3 && (hi - 1.0 - exact).abs() < 1e-3,
            "{lo} {hi} {exact}"
        );
    }

    #[test]
    fn convolved_shapers_cancel_every_mode() {
        let modes = [(1.9, 0.01), (8.3, 0.02), (21.0, 0.01)];
        let s = modes.iter().fold(Shaper::identity(), |s, &(f, z)| {
            s.convolve(&Shaper::design(Kind::Zv, f, z, 0.0).unwrap())
        });
        assert_eq!(s.impulses.len(), 8);
        for (f, z) in modes {
            assert!(s.residual(f, z) < 1e-13, "{f}");
        }
        let sum: f64 = s.impulses.iter().map(|i| i.1).sum();
        assert!((sum - 1.0).abs() < 1e-14);
    }

    #[test]
    fn nonsense_designs_are_refused() {
        assert!(Shaper::design(Kind::Zv, 0.0, 0.01, 0.0).is_none());
        assert!(Shaper::design(Kind::Zv, 1.0, 1.0, 0.0).is_none());
        assert!(Shaper::design(Kind::Ei, 1.0, 0.01, 0.0).is_none());
        assert!(Shaper::design(Kind::Zvd, f64::NAN, 0.01, 0.0).is_none());
    }
}
