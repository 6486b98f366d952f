//! Per-joint summary of a response: peak displacements, spectral peaks,
//! decay rates, settling time. Pure computation on a [`Response`].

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

fn peaks(x: &[f64], dt: f64) -> Vec<Peak> {
    signal::amplitude_spectrum(x, dt)
        .map(|s| s.peaks(PEAKS, PEAK_FLOOR))
        .unwrap_or_default()
}

/// Summary of every joint of `r` sampled every `dt` seconds.
pub fn summarize(r: &Response, dt: f64) -> Vec<JointSummary> {
    (0..r.joints())
        .map(|j| {
            let y = r.signal(j, Quantity::AbsoluteDisplacement, Derivative::Position);
            let w = r.signal(j, Quantity::ElasticDeflection, Derivative::Position);
            let th = r.signal(j, Quantity::JointAngle, Derivative::Position);
            JointSummary {
                joint: j + 1,
                peak_theta_rad: signal::peak_abs(th),
                peak_w_m: signal::peak_abs(w),
                peak_y_m: signal::peak_abs(y),
                peak_torque_nm: signal::peak_abs(r.torque(j)),
                y_peaks: peaks(y, dt),
                w_peaks: peaks(w, dt),
                y_decay: signal::decay(y, dt),
                w_decay: signal::decay(w, dt),
                y_settling_time_s: signal::settling_time(y, dt, SETTLING_BAND),
                w_settling_time_s: signal::settling_time(w, dt, SETTLING_BAND),
            }
        })
        .collect()
}
