//! Per-joint summary of a response: peak displacements, spectral peaks,
//! decay rates, settling time. Pure computation on a [`Response`], whole
//! ([`summarize`]) or streamed chunk by chunk ([`Summarizer`], whose memory
//! does not grow with the run).

use serde::Serialize;

use crate::signal::{self, Decay, Peak};
use crate::sim::{Derivative, Quantity, Response};

/// Spectral peaks reported per signal.
pub const PEAKS: usize = 5;
/// Peaks below this fraction of the largest are not reported.
pub const PEAK_FLOOR: f64 = 1e-3;
/// Settling band, fraction of the largest excursion.
pub const SETTLING_BAND: f64 = 0.02;

#[derive(Debug, Clone, Serialize)]
/// Peaks, spectra, decay and settling of one joint over a run (`summary.json`).
pub struct JointSummary {
    /// 1-based joint number.
    pub joint: usize,
    /// Largest |theta|, rad.
    pub peak_theta_rad: f64,
    /// Largest |w|, m.
    pub peak_w_m: f64,
    /// Largest |y|, m.
    pub peak_y_m: f64,
    /// Largest |torque|, N m.
    pub peak_torque_nm: f64,
    /// Strongest spectral peaks of `y`.
    pub y_peaks: Vec<Peak>,
    /// Strongest spectral peaks of `w`.
    pub w_peaks: Vec<Peak>,
    /// Envelope decay of `y` (None: no decay found).
    pub y_decay: Option<Decay>,
    /// Envelope decay of `w`.
    pub w_decay: Option<Decay>,
    /// Time after which `y` stays within 2 % of its largest excursion, s.
    pub y_settling_time_s: Option<f64>,
    /// The same for `w`, s.
    pub w_settling_time_s: Option<f64>,
}

/// The reported peaks of a spectrum (none without one).
fn peaks(spectrum: Option<&signal::Spectrum>) -> Vec<Peak> {
    spectrum.map(|s| s.peaks(PEAKS, PEAK_FLOOR)).unwrap_or_default()
}

/// Summary of every joint of `r` sampled every `dt` seconds.
pub fn summarize(r: &Response, dt: f64) -> Vec<JointSummary> {
    (0..r.joints())
        .map(|j| {
            let y = r.signal(j, Quantity::AbsoluteDisplacement, Derivative::Position);
            let w = r.signal(j, Quantity::ElasticDeflection, Derivative::Position);
            let th = r.signal(j, Quantity::JointAngle, Derivative::Position);
            let (ys, ws) =
                signal::amplitude_spectra(y, w, dt).map_or((None, None), |(a, b)| (Some(a), Some(b)));
            JointSummary {
                joint: j + 1,
                peak_theta_rad: signal::peak_abs(th),
                peak_w_m: signal::peak_abs(w),
                peak_y_m: signal::peak_abs(y),
                peak_torque_nm: signal::peak_abs(r.torque(j)),
                y_peaks: peaks(ys.as_ref()),
                w_peaks: peaks(ws.as_ref()),
                y_decay: ys.and_then(|s| signal::decay_with(y, dt, &s)),
                w_decay: ws.and_then(|s| signal::decay_with(w, dt, &s)),
                y_settling_time_s: signal::settling_time(y, dt, SETTLING_BAND),
                w_settling_time_s: signal::settling_time(w, dt, SETTLING_BAND),
            }
        })
        .collect()
}

/// The residual vibration after a commanded move (metrics of input
/// shaping): per joint the largest `|w|`, the elastic tip deflection of
/// its link, from the end of the (shaped) command on.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Residual {
    /// When the command ends (the last move's end plus the shaper's
    /// duration), s.
    pub from_s: f64,
    /// Per joint: the largest `|w|` from then on, m (0 when the run ends
    /// before).
    pub w_m: Vec<f64>,
}

impl Residual {
    /// Nothing seen yet, for `joints` joints, from `from_s`.
    pub fn new(joints: usize, from_s: f64) -> Residual {
        Residual {
            from_s,
            w_m: vec![0.0; joints],
        }
    }

    /// Takes in the samples of `r`.
    pub fn push(&mut self, r: &Response) {
        let first = r.time.partition_point(|&t| t < self.from_s - 1e-9);
        for (j, peak) in self.w_m.iter_mut().enumerate() {
            let w = r.signal(j, Quantity::ElasticDeflection, Derivative::Position);
            *peak = w[first..].iter().fold(*peak, |m, v| m.max(v.abs()));
        }
    }
}

/// Samples of a signal the [`Summarizer`] holds at once. A run of at most
/// this many samples is summarised exactly as [`summarize`] does; a longer
/// one by spectra averaged over consecutive segments of this length
/// (Welch, no overlap; a partial last segment is left out), its decay
/// fitted over the first segment, and its settling time to within
/// [`SETTLING_BLOCK`] samples.
pub const SEGMENT: usize = 1 << 19;
/// Resolution of the settling time of a run longer than [`SEGMENT`], samples.
pub const SETTLING_BLOCK: usize = 256;

/// One signal (`y` or `w` of a joint) streamed through the summary.
#[derive(Debug, Clone)]
struct Streamed {
    /// The current segment (the whole record while it fits).
    segment: Vec<f64>,
    /// The first segment, once a second has begun (long runs).
    first: Option<Vec<f64>>,
    /// Sum of the amplitude spectra of the complete segments.
    spectrum_sum: Option<signal::Spectrum>,
    segments: usize,
    /// `(min, max)` per block of [`SETTLING_BLOCK`] samples.
    blocks: Vec<(f64, f64)>,
    /// Sum over the last tenth of the record (the settled value).
    tail_sum: f64,
    /// Samples seen.
    count: usize,
    /// The spectrum of the whole record while it is held, made once for
    /// its peaks, its decay and the figures.
    held_spectrum: std::cell::OnceCell<Option<signal::Spectrum>>,
}

impl Streamed {
    /// For a run of `total` samples (the segment is allocated whole, not
    /// grown).
    fn new(total: usize) -> Self {
        Streamed {
            segment: Vec::with_capacity(total.min(SEGMENT)),
            first: None,
            spectrum_sum: None,
            segments: 0,
            blocks: Vec::new(),
            tail_sum: 0.0,
            count: 0,
            held_spectrum: std::cell::OnceCell::new(),
        }
    }

    fn push(&mut self, x: &[f64], total: usize, dt: f64) {
        self.held_spectrum.take();
        let tail_from = total - (total / 10).max(1);
        for &v in x {
            if self.count >= tail_from {
                self.tail_sum += v;
            }
            if self.count % SETTLING_BLOCK == 0 {
                self.blocks.push((v, v));
            } else if let Some(b) = self.blocks.last_mut() {
                *b = (b.0.min(v), b.1.max(v));
            }
            self.count += 1;
            self.segment.push(v);
            if self.segment.len() == SEGMENT && total > SEGMENT {
                self.close_segment(dt);
            }
        }
    }

    /// Adds the full segment to the averaged spectrum and starts the next.
    fn close_segment(&mut self, dt: f64) {
        if let Ok(s) = signal::amplitude_spectrum(&self.segment, dt) {
            match &mut self.spectrum_sum {
                None => self.spectrum_sum = Some(s),
                Some(sum) => {
                    for (a, b) in sum.amplitude.iter_mut().zip(&s.amplitude) {
                        *a += b;
                    }
                }
            }
            self.segments += 1;
        }
        if self.first.is_none() {
            self.first = Some(std::mem::take(&mut self.segment));
        } else {
            self.segment.clear();
        }
    }

    /// `(peaks, decay, settling time)`.
    fn finish(&self, total: usize, dt: f64) -> (Vec<Peak>, Option<Decay>, Option<f64>) {
        let Some(first) = &self.first else {
            // The whole record is held: exactly as `summarize`.
            let x = &self.segment;
            let spectrum = self.held_spectrum(dt);
            return (
                peaks(spectrum),
                spectrum.and_then(|s| signal::decay_with(x, dt, s)),
                signal::settling_time(x, dt, SETTLING_BAND),
            );
        };
        let peaks = self.spectrum_sum.as_ref().map_or_else(Vec::new, |sum| {
            let mut mean = sum.clone();
            for a in &mut mean.amplitude {
                *a /= self.segments as f64;
            }
            mean.peaks(PEAKS, PEAK_FLOOR)
        });
        (peaks, signal::decay(first, dt), self.settling(total, dt))
    }

    /// The spectrum of the held record (`None`: too short).
    fn held_spectrum(&self, dt: f64) -> Option<&signal::Spectrum> {
        self.held_spectrum
            .get_or_init(|| signal::amplitude_spectrum(&self.segment, dt).ok())
            .as_ref()
    }

    /// As [`signal::settling_time`], from the block extremes: the end of the
    /// last block that leaves the band.
    fn settling(&self, total: usize, dt: f64) -> Option<f64> {
        let offset = self.tail_sum / (total / 10).max(1) as f64;
        let excursion = |(lo, hi): &(f64, f64)| (lo - offset).abs().max((hi - offset).abs());
        let peak = self.blocks.iter().map(excursion).fold(0.0, f64::max);
        if peak == 0.0 {
            return Some(0.0);
        }
        let last = self
            .blocks
            .iter()
            .rposition(|b| excursion(b) > SETTLING_BAND * peak)?;
        let end = ((last + 1) * SETTLING_BLOCK).min(total);
        if end > total - total / 10 {
            return None;
        }
        Some(end as f64 * dt)
    }
}

/// The summary of a run fed chunk by chunk (in sample order), in memory
/// that does not grow with the run: at most [`SEGMENT`] samples of the
/// `y` and `w` of each joint.
#[derive(Debug, Clone)]
pub struct Summarizer {
    dt: f64,
    total: usize,
    /// Per joint: largest |theta|, |w|, |y|, |torque|.
    peak: Vec<[f64; 4]>,
    /// Per joint: `y`, `w`.
    signals: Vec<[Streamed; 2]>,
}

impl Summarizer {
    /// For a run of `total` samples of `joints` joints every `dt` seconds.
    pub fn new(joints: usize, total: usize, dt: f64) -> Self {
        Summarizer {
            dt,
            total: total.max(1),
            peak: vec![[0.0; 4]; joints],
            signals: (0..joints)
                .map(|_| [Streamed::new(total), Streamed::new(total)])
                .collect(),
        }
    }

    /// Takes the next samples.
    pub fn push(&mut self, r: &Response) {
        for (j, (peak, [y, w])) in self.peak.iter_mut().zip(&mut self.signals).enumerate() {
            let th = r.signal(j, Quantity::JointAngle, Derivative::Position);
            let ws = r.signal(j, Quantity::ElasticDeflection, Derivative::Position);
            let ys = r.signal(j, Quantity::AbsoluteDisplacement, Derivative::Position);
            for (p, x) in peak.iter_mut().zip([th, ws, ys, r.torque(j)]) {
                *p = p.max(signal::peak_abs(x));
            }
            y.push(ys, self.total, self.dt);
            w.push(ws, self.total, self.dt);
        }
    }

    /// Makes the spectra of joint `j`'s held `y` and `w` together (one
    /// transform for the two, [`signal::amplitude_spectra`]), unless made.
    fn hold_spectra(&self, j: usize) {
        let [y, w] = &self.signals[j];
        let held = y.first.is_none() && w.first.is_none();
        if held && y.held_spectrum.get().is_none() && w.held_spectrum.get().is_none() {
            let (ys, ws) = signal::amplitude_spectra(&y.segment, &w.segment, self.dt)
                .map_or((None, None), |(a, b)| (Some(a), Some(b)));
            // Both cells were just seen empty.
            let _ = (y.held_spectrum.set(ys), w.held_spectrum.set(ws));
        }
    }

    /// The amplitude spectrum of joint `j`'s `y` (the whole record's, or
    /// the segment average of a long run), for figures.
    pub fn y_spectrum(&self, j: usize) -> Option<signal::Spectrum> {
        self.signals.get(j)?;
        self.hold_spectra(j);
        let y = &self.signals[j][0];
        match &y.spectrum_sum {
            None => y.held_spectrum(self.dt).cloned(),
            Some(sum) => {
                let mut mean = sum.clone();
                for a in &mut mean.amplitude {
                    *a /= y.segments as f64;
                }
                Some(mean)
            }
        }
    }

    /// The summary of every joint.
    pub fn finish(&self) -> Vec<JointSummary> {
        self.peak
            .iter()
            .zip(&self.signals)
            .enumerate()
            .map(|(j, (p, [y, w]))| {
                self.hold_spectra(j);
                let (y_peaks, y_decay, y_settling_time_s) = y.finish(self.total, self.dt);
                let (w_peaks, w_decay, w_settling_time_s) = w.finish(self.total, self.dt);
                JointSummary {
                    joint: j + 1,
                    peak_theta_rad: p[0],
                    peak_w_m: p[1],
                    peak_y_m: p[2],
                    peak_torque_nm: p[3],
                    y_peaks,
                    w_peaks,
                    y_decay,
                    w_decay,
                    y_settling_time_s,
                    w_settling_time_s,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::BoundaryCondition;
    use crate::schema::Layout;

    /// A decaying two-joint response of `n` samples.
    fn response(n: usize, dt: f64) -> Response {
        let layout = Layout::joints(2);
        let mut r = Response::new(BoundaryCondition::ClampedFree, layout, n);
        for k in 0..n {
            let t = k as f64 * dt;
            r.time.push(t);
            r.energy.push(0.0);
            for ((j, c), col) in layout.columns().zip(r.columns.iter_mut()) {
                let f = 3.0 + j as f64;
                let v = (-0.2 * t).exp() * (std::f64::consts::TAU * f * t).cos();
                col.push(match c.quantity {
                    Quantity::Torque => 0.1 * v,
                    _ => (1.0 + c.derivative as usize as f64) * v,
                });
            }
        }
        r
    }

    fn chunks(r: &Response, size: usize) -> Vec<Response> {
        let mut out = Vec::new();
        let mut k = 0;
        while k < r.len() {
            let end = (k + size).min(r.len());
            let mut c = r.empty_like(end - k);
            c.time.extend_from_slice(&r.time[k..end]);
            c.energy.extend_from_slice(&r.energy[k..end]);
            for (a, b) in c.columns.iter_mut().zip(&r.columns) {
                a.extend_from_slice(&b[k..end]);
            }
            out.push(c);
            k = end;
        }
        out
    }

    /// Up to `SEGMENT` samples the streamed summary is the whole-record one,
    /// to the bit, whatever the chunking.
    #[test]
    fn a_run_that_fits_is_summarised_exactly() {
        let dt = 1e-3;
        let r = response(20_000, dt);
        let whole = format!("{:?}", summarize(&r, dt));
        for size in [1, 997, 20_000] {
            let mut s = Summarizer::new(2, r.len(), dt);
            for c in chunks(&r, size) {
                s.push(&c);
            }
            assert_eq!(format!("{:?}", s.finish()), whole, "chunks of {size}");
        }
    }

    /// A run longer than `SEGMENT`: the same peaks and decay within their
    /// resolution, the settling time within one block.
    #[test]
    fn a_long_run_is_summarised_within_its_resolution() {
        let dt = 1e-3;
        let n = 2 * SEGMENT + 12_345;
        let r = response(n, dt);
        let exact = summarize(&r, dt);
        let mut s = Summarizer::new(2, n, dt);
        for c in chunks(&r, 65_536) {
            s.push(&c);
        }
        let long = s.finish();
        for (a, b) in exact.iter().zip(&long) {
            assert_eq!(a.peak_y_m, b.peak_y_m);
            assert_eq!(a.peak_torque_nm, b.peak_torque_nm);
            let (fa, fb) = (a.y_peaks[0].frequency_hz, b.y_peaks[0].frequency_hz);
            assert!((fa - fb).abs() < 2.0 / (SEGMENT as f64 * dt), "{fa} {fb}");
            let (da, db) = (a.y_decay.unwrap().rate_per_s, b.y_decay.unwrap().rate_per_s);
            assert!((da - db).abs() < 0.01 * da, "{da} {db}");
            let (ta, tb) = (a.y_settling_time_s.unwrap(), b.y_settling_time_s.unwrap());
            assert!(tb >= ta && tb - ta <= SETTLING_BLOCK as f64 * dt, "{ta} {tb}");
        }
    }
}
