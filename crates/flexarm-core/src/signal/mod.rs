//! Signal analysis: amplitude spectrum, spectral peaks, decay rate, settling time.
//!
//! Spectrum conventions (documented for users in the README):
//! - the mean is removed, then a periodic Hann window `w_n = 0.5 (1 - cos(2 pi n / N))`
//!   is applied over the whole record (no zero padding, bin width `1/(N dt)`);
//! - one-sided amplitude scaling `A_k = 2 |X_k| / sum(w)` (DC and Nyquist not
//!   doubled), so a sinusoid of amplitude `a` centred on a bin reads `a`;
//! - peak frequencies are refined by a parabola through the log amplitudes
//!   of the three bins around the maximum (exact for a Gaussian lobe, within
//!   a few percent of a bin for the Hann lobe).

use rustfft::{num_complex::Complex, FftPlanner};

use crate::error::ModelError;

/// A one-sided amplitude spectrum.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Bin frequencies, Hz.
    pub frequency_hz: Vec<f64>,
    /// One-sided amplitude, in the signal's unit.
    pub amplitude: Vec<f64>,
    /// Bin width, Hz.
    pub resolution_hz: f64,
}

/// A spectral peak.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Peak {
    /// Interpolated frequency, Hz.
    pub frequency_hz: f64,
    /// Interpolated amplitude, in the signal's unit.
    pub amplitude: f64,
}

/// Peaks labelled on a spectrum (the dashboard and the figures).
pub const LABELLED_PEAKS: usize = 3;
/// Smallest labelled peak, relative to the largest: below 5 % a label is
/// mostly window leakage of a strong neighbour.
pub const LABEL_FLOOR: f64 = 0.05;
/// Flexible modes a shown spectrum band covers.
pub const BAND_MODES: usize = 3;
/// The band reaches this factor above the highest of those modes, so its
/// peak and the skirt of the window around it are in view.
pub const BAND_MARGIN: f64 = 1.5;
/// The band holds at least this many bins.
pub const BAND_MIN_BINS: f64 = 5.0;

/// Top of the frequency band a spectrum is shown over, Hz:
/// [`BAND_MARGIN`] times the highest of the first [`BAND_MODES`] flexible
/// natural frequencies of every model in `modes`, at least
/// [`BAND_MIN_BINS`] bins of `resolution_hz`, at most Nyquist (`0.5 / dt`).
pub fn display_band_hz<'a>(
    modes: impl IntoIterator<Item = &'a [crate::modal::Mode]>,
    resolution_hz: f64,
    dt: f64,
) -> f64 {
    let top = modes
        .into_iter()
        .flat_map(|m| {
            m.iter()
                .filter(|m| !m.rigid)
                .take(BAND_MODES)
                .map(|m| m.frequency_hz)
        })
        .fold(0.0, f64::max);
    (BAND_MARGIN * top)
        .max(BAND_MIN_BINS * resolution_hz)
        .min(0.5 / dt)
}

/// The FFT plans and the Hann window of the last length, shared by every
/// thread: a run takes several spectra of one length on each of its
/// threads, and planning one (its twiddle factors) costs several
/// transforms.
struct Plans {
    planner: FftPlanner<f64>,
    window: std::sync::Arc<[f64]>,
    window_sum: f64,
}

static PLANS: std::sync::LazyLock<std::sync::Mutex<Plans>> = std::sync::LazyLock::new(|| {
    std::sync::Mutex::new(Plans {
        planner: FftPlanner::new(),
        window: std::sync::Arc::from(Vec::new()),
        window_sum: 0.0,
    })
});

thread_local! {
    /// The FFT's scratch space, taken by a transform while it runs and put
    /// back after (rustfft's `process` would allocate and zero it on every
    /// call).
    static SCRATCH: std::cell::Cell<Vec<Complex<f64>>> = const { std::cell::Cell::new(Vec::new()) };
}

/// One-sided amplitude spectrum of `x` sampled every `dt` seconds.
pub fn amplitude_spectrum(x: &[f64], dt: f64) -> Result<Spectrum, ModelError> {
    let n = x.len();
    if n < 4 {
        return Err(ModelError::SignalTooShort(n));
    }
    let (window, wsum) = window(n);
    let mean = x.iter().sum::<f64>() / n as f64;
    let mut buf: Vec<Complex<f64>> = x
        .iter()
        .zip(window.iter())
        .map(|(v, w)| Complex::new((v - mean) * w, 0.0))
        .collect();
    transform(&mut buf);
    Ok(one_sided(n, dt, |k| buf[k].norm() / wsum))
}

/// The amplitude spectra of two signals of one length, as
/// [`amplitude_spectrum`] of each, from one complex transform of
/// `a + i s b`: the transform of a real signal is conjugate-symmetric, so
/// `A_k = (Z_k + conj Z_{N-k}) / 2` and `B_k = (Z_k - conj Z_{N-k}) / 2i s`.
/// `s` is the power of two nearest the ratio of the two signals' largest
/// excursions from their means (exact to apply and to remove), so that
/// neither signal's rounding is that of a much larger other; a constant
/// signal takes its own transform. The two agree with their separate spectra to rounding (tested:
/// within 1e-13 of each one's largest amplitude).
pub fn amplitude_spectra(a: &[f64], b: &[f64], dt: f64) -> Result<(Spectrum, Spectrum), ModelError> {
    let n = a.len();
    if b.len() != n {
        return Ok((amplitude_spectrum(a, dt)?, amplitude_spectrum(b, dt)?));
    }
    if n < 4 {
        return Err(ModelError::SignalTooShort(n));
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n as f64, b.iter().sum::<f64>() / n as f64);
    let excursion = |x: &[f64], m: f64| x.iter().fold(0.0, |e: f64, v| e.max((v - m).abs()));
    let (pa, pb) = (excursion(a, ma), excursion(b, mb));
    let ratio = pa / pb;
    if !(ratio.is_finite() && ratio > 0.0) {
        // A constant signal (or a non-finite one): its spectrum is exactly
        // zero alone, and would not be next to the other.
        return Ok((amplitude_spectrum(a, dt)?, amplitude_spectrum(b, dt)?));
    }
    let scale = ratio.log2().round().clamp(-1000.0, 1000.0).exp2();
    let (window, wsum) = window(n);
    let mut buf: Vec<Complex<f64>> = a
        .iter()
        .zip(b)
        .zip(window.iter())
        .map(|((x, y), w)| Complex::new((x - ma) * w, (y - mb) * w * scale))
        .collect();
    transform(&mut buf);
    let mirror = |k: usize| buf[(n - k) % n].conj();
    let first = one_sided(n, dt, |k| 0.5 * (buf[k] + mirror(k)).norm() / wsum);
    let second = one_sided(n, dt, |k| 0.5 * (buf[k] - mirror(k)).norm() / scale / wsum);
    Ok((first, second))
}

/// The periodic Hann window of length `n` and its sum.
fn window(n: usize) -> (std::sync::Arc<[f64]>, f64) {
    // A panic elsewhere cannot leave the plans half-made: a window is
    // replaced whole.
    let mut plans = PLANS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if plans.window.len() != n {
        plans.window = (0..n)
            .map(|i| 0.5 * (1.0 - (std::f64::consts::TAU * i as f64 / n as f64).cos()))
            .collect();
        plans.window_sum = plans.window.iter().sum();
    }
    (std::sync::Arc::clone(&plans.window), plans.window_sum)
}

/// The forward transform of `buf`, in place.
fn transform(buf: &mut [Complex<f64>]) {
    let fft = PLANS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .planner
        .plan_fft_forward(buf.len());
    let mut scratch = SCRATCH.take();
    scratch.resize(fft.get_inplace_scratch_len(), Complex::default());
    fft.process_with_scratch(buf, &mut scratch);
    SCRATCH.set(scratch);
}

/// The one-sided spectrum of a record of `n` samples whose bin `k` has the
/// two-sided magnitude `magnitude(k)` (normalised by the window's sum).
fn one_sided(n: usize, dt: f64, magnitude: impl Fn(usize) -> f64) -> Spectrum {
    let half = n / 2;
    let df = 1.0 / (n as f64 * dt);
    let amplitude = (0..=half)
        .map(|k| {
            let doubled = k != 0 && !(n % 2 == 0 && k == half);
            magnitude(k) * if doubled { 2.0 } else { 1.0 }
        })
        .collect();
    Spectrum {
        frequency_hz: (0..=half).map(|k| k as f64 * df).collect(),
        amplitude,
        resolution_hz: df,
    }
}

impl Spectrum {
    /// Local maxima at least `min_relative` of the largest, strongest first,
    /// at most `count`, with interpolated frequencies.
    pub fn peaks(&self, count: usize, min_relative: f64) -> Vec<Peak> {
        let a = &self.amplitude;
        let top = a.iter().copied().fold(0.0, f64::max);
        if top <= 0.0 || a.len() < 3 {
            return Vec::new();
        }
        let mut peaks: Vec<Peak> = (1..a.len() - 1)
            .filter(|&k| a[k] > a[k - 1] && a[k] >= a[k + 1] && a[k] >= min_relative * top)
            .map(|k| {
                let (l, c, r) = (a[k - 1].ln(), a[k].ln(), a[k + 1].ln());
                let denom = l - 2.0 * c + r;
                let delta = if denom.abs() > 0.0 && denom.is_finite() {
                    (0.5 * (l - r) / denom).clamp(-0.5, 0.5)
                } else {
                    0.0
                };
                Peak {
                    frequency_hz: (k as f64 + delta) * self.resolution_hz,
                    amplitude: (c - 0.25 * (l - r) * delta).exp(),
                }
            })
            .collect();
        peaks.sort_by(|p, q| q.amplitude.total_cmp(&p.amplitude));
        peaks.truncate(count);
        peaks
    }
}

/// Exponential decay of a free vibration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Decay {
    /// `sigma` in `exp(-sigma t)`, 1/s.
    pub rate_per_s: f64,
    /// Logarithmic decrement per period of the dominant frequency.
    pub log_decrement: f64,
    /// `delta / sqrt(4 pi^2 + delta^2)`.
    pub damping_ratio: f64,
    /// Dominant frequency used for the periods, Hz.
    pub frequency_hz: f64,
}

/// Offset the signal settles to: the mean of its last tenth, or, given the
/// dominant period in samples, of the whole periods within that tenth (a
/// partial period biases the mean by up to the oscillation amplitude / n).
fn final_value(x: &[f64], period: Option<usize>) -> f64 {
    let mut len = (x.len() / 10).max(1);
    if let Some(p) = period.filter(|p| *p > 0 && *p <= x.len()) {
        len = (len / p).max(1) * p;
    }
    let tail = &x[x.len() - len..];
    tail.iter().sum::<f64>() / tail.len() as f64
}

/// Decay rate from the envelope: the largest extremum of `|x - x_final|` in
/// each period of the dominant frequency, fitted as `ln(envelope) = c - sigma t` by least
/// squares (the log decrement generalised to many periods). Envelope points
/// below `1e-6` of the first are left out (round-off floor). `None` if fewer
/// than three periods are usable.
pub fn decay(x: &[f64], dt: f64) -> Option<Decay> {
    decay_with(x, dt, &amplitude_spectrum(x, dt).ok()?)
}

/// As [`decay`], given the [`amplitude_spectrum`] of `x` (when the caller
/// has it already).
pub fn decay_with(x: &[f64], dt: f64, spectrum: &Spectrum) -> Option<Decay> {
    let f0 = spectrum.peaks(1, 0.0).first()?.frequency_hz;
    if f0 <= 0.0 {
        return None;
    }
    let period = ((1.0 / f0) / dt).round().max(2.0) as usize;
    let offset = final_value(x, Some(period));
    // True extrema of x (the difference changes sign), then the largest of
    // them in each period window: the envelope, free of high-mode ripple.
    let mut best: Vec<Option<(usize, f64)>> = vec![None; x.len() / period + 1];
    for k in 1..x.len() - 1 {
        let (a, b) = (x[k] - x[k - 1], x[k + 1] - x[k]);
        if a * b < 0.0 || (a != 0.0 && b == 0.0) {
            let v = (x[k] - offset).abs();
            let slot = &mut best[k / period];
            if slot.is_none_or(|(_, w)| v > w) {
                *slot = Some((k, v));
            }
        }
    }
    let points: Vec<(f64, f64)> = best
        .into_iter()
        .flatten()
        .map(|(k, v)| (k as f64 * dt, v))
        .collect();
    let first = points.first()?.1;
    let points: Vec<(f64, f64)> = points
        .into_iter()
        .filter(|p| p.1 > 1e-6 * first && p.1 > 0.0)
        .map(|(t, v)| (t, v.ln()))
        .collect();
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let (st, sv) = points.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mt, mv) = (st / n, sv / n);
    let (mut num, mut den) = (0.0, 0.0);
    for (t, v) in &points {
        num += (t - mt) * (v - mv);
        den += (t - mt) * (t - mt);
    }
    let rate = -num / den;
    let delta = rate / f0;
    Some(Decay {
        rate_per_s: rate,
        log_decrement: delta,
        damping_ratio: delta / (4.0 * std::f64::consts::PI.powi(2) + delta * delta).sqrt(),
        frequency_hz: f0,
    })
}

/// Time after which `|x - x_final|` stays within `band` (e.g. 0.02) of its
/// largest value. `None` if the signal is still outside the band in the
/// last tenth of the record (it has not settled).
pub fn settling_time(x: &[f64], dt: f64, band: f64) -> Option<f64> {
    if x.len() < 10 {
        return None;
    }
    let offset = final_value(x, None);
    let peak = x.iter().map(|v| (v - offset).abs()).fold(0.0, f64::max);
    if peak == 0.0 {
        return Some(0.0);
    }
    let last = x.iter().rposition(|v| (v - offset).abs() > band * peak)?;
    if last >= x.len() - x.len() / 10 {
        return None;
    }
    Some((last + 1) as f64 * dt)
}

/// Largest absolute value.
pub fn peak_abs(x: &[f64]) -> f64 {
    x.iter().map(|v| v.abs()).fold(0.0, f64::max)
}

/// Whether every value of `xs` is finite (`0 x` is NaN exactly for NaN
/// and the infinities; four running sums, so the loop vectorises).
#[inline(always)]
pub(crate) fn all_finite(xs: &[f64]) -> bool {
    let chunks = xs.chunks_exact(4);
    let mut s = [0.0; 4];
    for tail in chunks.remainder() {
        s[0] += tail * 0.0;
    }
    for c in chunks {
        for k in 0..4 {
            s[k] += c[k] * 0.0;
        }
    }
    (s[0] + s[1]) + (s[2] + s[3]) == 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two spectra from one transform equal the separate ones: odd and
    /// even lengths, a pair whose amplitudes differ by 1e7 (either way
    /// round), offsets, a zero signal. Tolerance: 1e-13 of each spectrum's
    /// largest amplitude, about 100 ulps, the rounding of a transform of
    /// 10^4 points (the separate transforms are themselves only that
    /// accurate).
    #[test]
    fn two_spectra_from_one_transform_are_the_separate_ones() {
        let signal = |n: usize, f: f64, a: f64, offset: f64| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    let t = i as f64 * 1e-3;
                    offset
                        + a * ((-0.3 * t).exp() * (std::f64::consts::TAU * f * t).sin()
                            + 0.1 * (7.0 * t).cos())
                })
                .collect()
        };
        for n in [4, 5, 1000, 10_001] {
            let cases = [
                (signal(n, 3.1, 1.0, 0.2), signal(n, 40.0, 1e-7, -3e-7)),
                (signal(n, 40.0, 1e-7, 0.0), signal(n, 3.1, 1.0, 5.0)),
                (signal(n, 12.0, 2.0, 0.0), vec![0.0; n]),
                (signal(n, 12.0, 2.0, 0.0), signal(n, 12.0, 2.0, 0.0)),
            ];
            for (a, b) in &cases {
                let (sa, sb) = amplitude_spectra(a, b, 1e-3).unwrap();
                for (pair, x) in [(&sa, a), (&sb, b)] {
                    let alone = amplitude_spectrum(x, 1e-3).unwrap();
                    assert_eq!(pair.frequency_hz, alone.frequency_hz);
                    let top = alone.amplitude.iter().copied().fold(0.0, f64::max);
                    for (p, q) in pair.amplitude.iter().zip(&alone.amplitude) {
                        assert!(
                            (p - q).abs() <= 1e-13 * top,
                            "n = {n}: {p} against {q} (top {top})"
                        );
                    }
                }
            }
        }
        assert!(amplitude_spectra(&[1.0; 3], &[1.0; 3], 1e-3).is_err());
        // Different lengths: each spectrum alone.
        let (a, b) = (signal(100, 5.0, 1.0, 0.0), signal(101, 5.0, 1.0, 0.0));
        let (sa, sb) = amplitude_spectra(&a, &b, 1e-3).unwrap();
        assert_eq!(sa, amplitude_spectrum(&a, 1e-3).unwrap());
        assert_eq!(sb, amplitude_spectrum(&b, 1e-3).unwrap());
    }

    /// Every length (the remainder and the four lanes) and every kind of
    /// non-finite value, anywhere in the slice.
    #[test]
    fn all_finite_finds_any_non_finite_value() {
        for n in 0..11 {
            let xs: Vec<f64> = (0..n).map(|i| 1e300 * (i as f64 - 4.5)).collect();
            assert!(all_finite(&xs));
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                for k in 0..n {
                    let mut ys = xs.clone();
                    ys[k] = bad;
                    assert!(!all_finite(&ys), "{bad} at {k} of {n}");
                }
            }
        }
    }

    #[test]
    fn sinusoid_on_a_bin_reads_its_amplitude_and_frequency() {
        let dt = 1e-3;
        let n = 4000;
        let f = 12.5; // 50 bins of 0.25 Hz
        let x: Vec<f64> = (0..n)
            .map(|i| 0.3 * (std::f64::consts::TAU * f * i as f64 * dt).cos())
            .collect();
        let s = amplitude_spectrum(&x, dt).unwrap();
        let p = s.peaks(1, 0.0)[0];
        assert!((p.frequency_hz - f).abs() < 1e-9, "{p:?}");
        assert!((p.amplitude - 0.3).abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn off_bin_sinusoid_is_located_within_a_tenth_of_a_bin() {
        let dt = 1e-3;
        let n = 4000;
        let f = 12.6; // 50.4 bins
        let x: Vec<f64> = (0..n)
            .map(|i| (std::f64::consts::TAU * f * i as f64 * dt).sin())
            .collect();
        let s = amplitude_spectrum(&x, dt).unwrap();
        let p = s.peaks(1, 0.0)[0];
        assert!((p.frequency_hz - f).abs() < 0.1 * s.resolution_hz, "{p:?}");
    }

    #[test]
    fn decay_of_a_damped_sinusoid() {
        let dt = 1e-3;
        let (sigma, f) = (0.4, 3.0);
        let x: Vec<f64> = (0..20000)
            .map(|i| {
                let t = i as f64 * dt;
                (-sigma * t).exp() * (std::f64::consts::TAU * f * t).cos()
            })
            .collect();
        let d = decay(&x, dt).unwrap();
        assert!((d.rate_per_s - sigma).abs() < 2e-3 * sigma, "{d:?}");
        let ts = settling_time(&x, dt, 0.02).unwrap();
        // exp(-sigma t) = 0.02  ->  t = 9.78 s; within one period.
        assert!((ts - (50f64).ln() / sigma).abs() < 1.0 / f, "{ts}");
    }
}
