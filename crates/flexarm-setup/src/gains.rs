//! The gain rules of the command line and of the Python package: the
//! root locus's `--kp START:STOP:COUNT` and its rate-gain rule (`--kd`,
//! `--kd-ratio`).

use crate::locus::{self, RateGain};

/// Most gains of one locus.
pub const MAX_GAINS: usize = 100_000;

/// `START:STOP:COUNT` of `--kp`: `COUNT` gains log-spaced from `START` to
/// `STOP` (N m/rad, `0 < START <= STOP <= 1e9`).
pub fn parse_gains(arg: &str) -> Result<Vec<f64>, String> {
    let bad = |why: &str| format!("--kp {arg}: {why} (expected START:STOP:COUNT, e.g. 0.01:1e4:200)");
    let parts: Vec<&str> = arg.split(':').collect();
    let [start, stop, count] = parts.as_slice() else {
        return Err(bad("three fields"));
    };
    let num = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite());
    let (Some(start), Some(stop)) = (num(start), num(stop)) else {
        return Err(bad("START and STOP must be finite numbers"));
    };
    let count: usize = count
        .trim()
        .parse()
        .map_err(|_| bad("COUNT must be a whole number"))?;
    let gain = crate::model::arm::bounds::GAIN;
    if !(start > 0.0 && gain.contains(start) && gain.contains(stop) && stop >= start) {
        return Err(bad("gains must satisfy 0 < START <= STOP <= 1e9 (N m/rad)"));
    }
    if count == 0 || count > MAX_GAINS {
        return Err(bad(&format!("COUNT must be 1 to {MAX_GAINS}")));
    }
    Ok(locus::log_spaced(start, stop, count))
}

/// The rate-gain rule of `--kd` / `--kd-ratio` (the default ratio when
/// neither is given).
pub fn rate_gain(kd: Option<f64>, ratio: Option<f64>) -> Result<RateGain, String> {
    match (kd, ratio) {
        (Some(_), Some(_)) => Err("give --kd or --kd-ratio, not both".into()),
        (Some(kd), None) if crate::model::arm::bounds::GAIN.contains(kd) => Ok(RateGain::Fixed(kd)),
        (Some(kd), None) => Err(format!(
            "--kd {kd}: a finite number >= 0, at most 1e9 (N m s/rad)"
        )),
        (None, Some(z)) if (0.0..=10.0).contains(&z) => Ok(RateGain::Ratio(z)),
        (None, Some(z)) => Err(format!("--kd-ratio {z}: a damping ratio from 0 to 10")),
        (None, None) => Ok(RateGain::DEFAULT),
    }
}
