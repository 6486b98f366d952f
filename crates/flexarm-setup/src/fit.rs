//! Estimating scenario keys from measured data (`flexarm fit`,
//! `flexarm.fit`): nonlinear least squares of the simulated response to the
//! measured one, by the Levenberg-Marquardt method of MINPACK (the `rmpfit`
//! crate, a port of CMPFIT), within the bounds the config checks.
//!
//! **Time domain.** The measured input (columns `input_torque1..N`, joint
//! torques, or `command_angle1..N`, the servos' commanded angles) drives
//! the simulation as a CSV input does; the scenario's own excitation (a
//! tip release, say) acts as well. Each measured signal `k` (a column
//! named as the run's output, `y3`, `theta1`, ...) is compared at its own
//! times `t_i` with the simulated one, interpolated linearly at `t_i - δ`
//! (`δ` a time offset, given or estimated):
//!
//! ```text
//! r_ki = (y_sim,k(t_i - δ) - y_meas,k(t_i)) / rms(y_meas,k)
//! ```
//!
//! so that signals of different units weigh alike.
//!
//! **Frequency domain.** The residuals are `(f_j - f_meas,j) / f_meas,j`
//! of the lowest flexible modes (and `(ζ_j - ζ_meas,j) / ζ_meas,j` where
//! damping ratios are given).
//!
//! **Uncertainty.** At the optimum, with `J` the residuals' Jacobian (by
//! forward differences, the columns computed in parallel) and `s² =
//! RSS / (m - p)`, the covariance is `s² (JᵀJ)⁻¹`, the standard errors its
//! diagonal's roots and the 95 % intervals `±t(0.975, m - p)` of them. A
//! parameter whose column of the column-scaled `J` lies (within 1e-7) in
//! the span of the others, or is zero, cannot be identified from the data:
//! it is reported as such, kept at its start value, and given no interval
//! (docs/physics.md §13).

use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use flexarm_core::error::ModelError;
use flexarm_core::model::BoundaryCondition;
use flexarm_core::scenario::Scenario;
use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::Serialize;

use crate::config::{self, ConfigError, Signal};
use crate::tunable::{tunables, Tunable};

/// Largest number of free parameters.
pub const MAX_FREE: usize = 16;

/// Relative singular value of the column-scaled Jacobian below which a
/// direction of the parameters is not identified by the data: 1e-7, the
/// square root of the forward differences' relative error (about 1e-14,
/// the response's round-off over a step of 1e-7 of the parameter).
pub const IDENTIFIABLE: f64 = 1e-7;

/// Relative step of the forward differences.
const STEP: f64 = 1e-7;

/// Why a fit cannot run.
#[derive(Debug)]
pub enum FitError {
    /// The scenario, or a value the fit tried, is refused by the config.
    Config(ConfigError),
    /// The measured data: the file, the row (1-based, the header is row 1)
    /// and the column where that applies, and why.
    Data {
        /// The file (or `<table>`).
        file: String,
        /// The row.
        row: Option<usize>,
        /// The column's name.
        column: Option<String>,
        /// Why, in words.
        why: String,
    },
    /// The fit's own options (`--free`, `--signals`, ...).
    Usage(String),
    /// The model cannot be built or run.
    Model(ModelError),
}

impl std::fmt::Display for FitError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FitError::Config(e) => write!(f, "{e}"),
            FitError::Data {
                file,
                row,
                column,
                why,
            } => {
                write!(f, "{file}")?;
                if let Some(r) = row {
                    write!(f, ", row {r}")?;
                }
                if let Some(c) = column {
                    write!(f, ", column {c:?}")?;
                }
                write!(f, ": {why}")
            }
            FitError::Usage(why) => f.write_str(why),
            FitError::Model(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for FitError {}

impl From<ConfigError> for FitError {
    fn from(e: ConfigError) -> Self {
        FitError::Config(e)
    }
}

impl From<ModelError> for FitError {
    fn from(e: ModelError) -> Self {
        FitError::Model(e)
    }
}

/// Measured data: sample times and named columns.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// Where it came from (a file name, or `<table>`).
    pub source: String,
    /// Sample times, s, strictly increasing.
    pub times: Vec<f64>,
    /// The columns' names, after the time's.
    pub names: Vec<String>,
    /// The columns, each as long as `times`.
    pub columns: Vec<Vec<f64>>,
}

impl Measured {
    /// Reads a CSV file: a header row whose first column is the time (`t`
    /// or `time`, s), then rows of numbers. Every fault names the file, the
    /// row and the column.
    pub fn read_csv(path: &Path) -> Result<Measured, FitError> {
        let file = path.display().to_string();
        let err = |row, column: Option<String>, why: String| FitError::Data {
            file: file.clone(),
            row,
            column,
            why,
        };
        let text = config::read_text(path).map_err(|why| err(None, None, why))?;
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let header: Vec<String> = reader
            .headers()
            .map_err(|e| err(Some(1), None, format!("not a CSV file ({e})")))?
            .iter()
            .map(str::to_string)
            .collect();
        let mut times = Vec::new();
        let mut columns = vec![Vec::new(); header.len().saturating_sub(1)];
        for (r, record) in reader.records().enumerate() {
            let row = r + 2;
            let record = record.map_err(|e| err(Some(row), None, format!("not a CSV row ({e})")))?;
            for (c, cell) in record.iter().enumerate() {
                let x: f64 = cell.parse().map_err(|_| {
                    err(
                        Some(row),
                        Some(header[c].clone()),
                        format!("{cell:?} is not a number"),
                    )
                })?;
                if c == 0 {
                    times.push(x);
                } else {
                    columns[c - 1].push(x);
                }
            }
        }
        Measured::new(file, &header, times, columns)
    }

    /// Data from a table held already (`header[0]` the time's name), checked
    /// as a file is.
    pub fn new(
        source: String,
        header: &[String],
        times: Vec<f64>,
        columns: Vec<Vec<f64>>,
    ) -> Result<Measured, FitError> {
        let err = |row, column: Option<&str>, why: String| FitError::Data {
            file: source.clone(),
            row,
            column: column.map(str::to_string),
            why,
        };
        match header.first().map(String::as_str) {
            Some("t" | "time") => {}
            Some(other) => {
                return Err(err(
                    Some(1),
                    Some(other),
                    "the first column must be the time, named \"t\" or \"time\" (s)".into(),
                ))
            }
            None => return Err(err(Some(1), None, "no header row".into())),
        }
        if header.len() < 2 {
            return Err(err(Some(1), None, "a time column and at least one signal".into()));
        }
        if columns.len() != header.len() - 1 || columns.iter().any(|c| c.len() != times.len()) {
            return Err(err(None, None, "every column as long as the time column".into()));
        }
        if times.len() < 3 {
            return Err(err(
                None,
                None,
                format!("at least three rows of data (has {})", times.len()),
            ));
        }
        for (i, &t) in times.iter().enumerate() {
            if !t.is_finite() {
                return Err(err(
                    Some(i + 2),
                    Some(&header[0]),
                    format!("the time {t} is not finite"),
                ));
            }
            if t < 0.0 {
                return Err(err(
                    Some(i + 2),
                    Some(&header[0]),
                    format!("the time {t} s is before 0"),
                ));
            }
            if i > 0 && t <= times[i - 1] {
                return Err(err(
                    Some(i + 2),
                    Some(&header[0]),
                    format!(
                        "times must increase: {t} s is not after {} s (row {})",
                        times[i - 1],
                        i + 1
                    ),
                ));
            }
        }
        for (c, column) in columns.iter().enumerate() {
            if let Some(i) = column.iter().position(|x| !x.is_finite()) {
                return Err(err(
                    Some(i + 2),
                    Some(&header[c + 1]),
                    format!("{} is not a finite number", column[i]),
                ));
            }
        }
        Ok(Measured {
            source,
            times,
            names: header[1..].to_vec(),
            columns,
        })
    }

    fn column(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.columns[i].as_slice())
    }
}

/// The `count` lowest spectral peaks of the measured `signal` (Hz), for
/// a frequency-domain fit: the amplitude spectrum's local maxima of at
/// least 5 % of the largest, their frequencies interpolated between bins
/// (a Gaussian fit of the three bins about each), lowest first. The data
/// must be sampled uniformly.
pub fn spectral_peaks(data: &Measured, signal: &str, count: usize) -> Result<Vec<f64>, FitError> {
    let err = |column: Option<String>, why: String| FitError::Data {
        file: data.source.clone(),
        row: None,
        column,
        why,
    };
    let Some(x) = data.column(signal) else {
        return Err(err(
            Some(signal.to_string()),
            format!("no such column (the file has {})", data.names.join(", ")),
        ));
    };
    let n = data.times.len();
    let dt = (data.times[n - 1] - data.times[0]) / (n - 1) as f64;
    if let Some(i) = data
        .times
        .windows(2)
        .position(|w| ((w[1] - w[0]) - dt).abs() > 1e-6 * dt)
    {
        return Err(FitError::Data {
            file: data.source.clone(),
            row: Some(i + 3),
            column: Some("t".into()),
            why: format!("a spectrum needs uniform samples; this interval differs from the mean {dt} s"),
        });
    }
    let spectrum = flexarm_core::signal::amplitude_spectrum(x, dt)?;
    let mut peaks: Vec<f64> = spectrum
        .peaks(usize::MAX, 0.05)
        .into_iter()
        .map(|p| p.frequency_hz)
        .collect();
    peaks.sort_by(f64::total_cmp);
    if peaks.len() < count {
        return Err(err(
            Some(signal.to_string()),
            format!(
                "{count} spectral peaks asked for, the signal shows {}",
                peaks.len()
            ),
        ));
    }
    peaks.truncate(count);
    Ok(peaks)
}

/// The time offset `δ` between measured and simulated signals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Offset {
    /// Given, s.
    Given(f64),
    /// Estimated with the other parameters, within a tenth of the data's
    /// span either way.
    Estimate,
}

/// What the fit compares.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// Measured signals over time.
    Time {
        /// The data.
        data: Measured,
        /// The columns compared (output names of the run; none: every
        /// column of the data that is one and is not zero throughout).
        signals: Vec<String>,
        /// The time offset.
        offset: Offset,
    },
    /// Measured natural frequencies of the lowest flexible modes, Hz, and
    /// optionally their damping ratios.
    Frequencies {
        /// Frequencies, Hz, lowest first.
        hz: Vec<f64>,
        /// Damping ratios of the same modes.
        damping: Option<Vec<f64>>,
    },
}

/// A fit: the scenario, its condition, the free keys and the target.
pub struct Problem {
    text: String,
    source: String,
    overrides: Vec<String>,
    bc: BoundaryCondition,
    free: Vec<Tunable>,
    /// Whether the last parameter is the time offset.
    offset_free: bool,
    offset_bound: f64,
    target: Prepared,
}

enum Prepared {
    Time {
        data: Measured,
        signals: Vec<(String, usize)>,
        weights: Vec<f64>,
        offset: f64,
        /// Torque or command tables from the data (times, columns), and
        /// which they are.
        inputs: Vec<(Signal, Vec<Vec<f64>>)>,
        duration: f64,
    },
    Frequencies {
        hz: Vec<f64>,
        damping: Option<Vec<f64>>,
    },
}

/// One estimated parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Estimate {
    /// The scenario key (or `offset`).
    pub key: String,
    /// Its unit.
    pub unit: String,
    /// The scenario's value, where the fit started.
    pub start: f64,
    /// The estimate (the start value where not identifiable).
    pub value: f64,
    /// Its standard error (`None`: not identifiable, or interrupted).
    pub std_error: Option<f64>,
    /// The 95 % interval.
    pub interval_95: Option<(f64, f64)>,
    /// Whether the data identify it.
    pub identifiable: bool,
}

/// A fit's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The condition fitted.
    pub bc: String,
    /// Per free key, in the order given (the offset last, if estimated).
    pub estimates: Vec<Estimate>,
    /// Correlation of the identifiable estimates, in their order (`None`
    /// for the others).
    pub correlation: Vec<Vec<Option<f64>>>,
    /// Per signal (or `frequencies`): the residual's RMS in its own unit
    /// (Hz, relative, for the frequency fit).
    pub residual_rms: Vec<(String, f64)>,
    /// The number of residuals.
    pub residuals: usize,
    /// Simulations run.
    pub evaluations: usize,
    /// Levenberg-Marquardt iterations.
    pub iterations: usize,
    /// Sum of squared (weighted) residuals at the start and at the end.
    pub cost_start: f64,
    /// See `cost_start`.
    pub cost: f64,
    /// Whether it was stopped (Ctrl-C) before converging: the estimates
    /// are then the best seen, without intervals.
    pub interrupted: bool,
    /// How it ended, in words.
    pub message: String,
    /// Parameters the data cannot identify, and the like.
    pub warnings: Vec<String>,
}

/// Progress of a fit: simulations run and the best cost so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Simulations run.
    pub evaluations: usize,
    /// Best weighted sum of squares.
    pub cost: f64,
}

impl Problem {
    /// The fit of `free` keys of condition `bc` of the scenario `text`
    /// (from `source`, with `overrides`) to `target`.
    pub fn new(
        text: &str,
        source: &str,
        overrides: &[String],
        bc: BoundaryCondition,
        free: &[String],
        target: Target,
    ) -> Result<Problem, FitError> {
        let base = config::parse(text, source, overrides)?;
        if free.is_empty() {
            return Err(FitError::Usage(
                "--free: name at least one scenario key to estimate".into(),
            ));
        }
        if free.len() > MAX_FREE {
            return Err(FitError::Usage(format!(
                "--free: at most {MAX_FREE} keys (has {})",
                free.len()
            )));
        }
        let all = tunables(&base, bc);
        let mut chosen: Vec<Tunable> = Vec::new();
        for key in free {
            let dotted = config::bracketed_to_dotted(key.trim());
            let Some(t) = all.iter().find(|t| t.key == dotted) else {
                let names: Vec<&str> = all.iter().map(|t| t.key.as_str()).collect();
                return Err(FitError::Usage(format!(
                    "--free {key}: not a key the fit can estimate on {bc}; one of {}",
                    names.join(", ")
                )));
            };
            if chosen.iter().any(|c| c.key == t.key) {
                return Err(FitError::Usage(format!("--free {key}: named twice")));
            }
            chosen.push(t.clone());
        }
        let (target, offset_free, offset_bound) = match target {
            Target::Frequencies { hz, damping } => {
                if hz.is_empty() || hz.iter().any(|f| !f.is_finite() || *f <= 0.0) {
                    return Err(FitError::Usage(
                        "--frequencies: one or more finite frequencies > 0 (Hz), lowest first".into(),
                    ));
                }
                if let Some(z) = &damping {
                    if z.len() != hz.len() || z.iter().any(|z| !z.is_finite() || *z <= 0.0 || *z >= 1.0) {
                        return Err(FitError::Usage(format!(
                            "--damping-ratios: one ratio in (0, 1) per frequency ({})",
                            hz.len()
                        )));
                    }
                }
                (Prepared::Frequencies { hz, damping }, false, 0.0)
            }
            Target::Time {
                data,
                signals,
                offset,
            } => {
                let (prepared, bound) = prepare_time(&base, bc, data, signals, offset)?;
                (prepared, offset == Offset::Estimate, bound)
            }
        };
        Ok(Problem {
            text: text.to_string(),
            source: source.to_string(),
            overrides: overrides.to_vec(),
            bc,
            free: chosen,
            offset_free,
            offset_bound,
            target,
        })
    }

    /// The number of residuals.
    pub fn residual_count(&self) -> usize {
        match &self.target {
            Prepared::Time { data, signals, .. } => data.times.len() * signals.len(),
            Prepared::Frequencies { hz, damping } => hz.len() * if damping.is_some() { 2 } else { 1 },
        }
    }

    /// The parameters' start values (the offset last, if estimated).
    fn start(&self) -> Vec<f64> {
        let mut x: Vec<f64> = self.free.iter().map(|t| t.value).collect();
        if self.offset_free {
            x.push(0.0);
        }
        x
    }

    /// Each parameter's bounds.
    fn bounds(&self) -> Vec<(f64, f64)> {
        let mut b: Vec<(f64, f64)> = self.free.iter().map(Tunable::range).collect();
        if self.offset_free {
            b.push((-self.offset_bound, self.offset_bound));
        }
        b
    }

    /// The scenario at parameters `x`.
    pub fn scenario(&self, x: &[f64]) -> Result<Scenario, FitError> {
        let mut overrides = self.overrides.clone();
        if let Prepared::Time { duration, .. } = &self.target {
            overrides.push(format!("simulation.duration={duration:?}"));
        }
        for (t, v) in self.free.iter().zip(x) {
            overrides.push(format!("{}={v:?}", t.key));
        }
        Ok(config::parse(&self.text, &self.source, &overrides)?)
    }

    /// The weighted residuals at parameters `x`.
    pub fn residuals(&self, x: &[f64]) -> Result<Vec<f64>, FitError> {
        let mut s = self.scenario(x)?;
        match &self.target {
            Prepared::Frequencies { hz, damping } => {
                let e = flexarm_core::engine::build(&s, self.bc)?;
                let flexible: Vec<_> = e.modes().iter().filter(|m| !m.rigid).collect();
                if flexible.len() < hz.len() {
                    return Err(FitError::Usage(format!(
                        "--frequencies: {} given, the model has {} flexible modes",
                        hz.len(),
                        flexible.len()
                    )));
                }
                let mut r: Vec<f64> = hz
                    .iter()
                    .zip(&flexible)
                    .map(|(f, m)| (m.frequency_hz - f) / f)
                    .collect();
                if let Some(z) = damping {
                    r.extend(z.iter().zip(&flexible).map(|(z, m)| (m.damping_ratio - z) / z));
                }
                Ok(r)
            }
            Prepared::Time {
                data,
                signals,
                weights,
                offset,
                inputs,
                ..
            } => {
                let offset = if self.offset_free { x[x.len() - 1] } else { *offset };
                // The measured inputs, checked as a table reaching the data's end.
                let mut reach = s.clone();
                reach.duration = data.times[data.times.len() - 1];
                for (signal, columns) in inputs {
                    let table = config::table_inputs(&reach, data.times.clone(), columns.clone(), *signal)
                        .map_err(|why| FitError::Data {
                            file: data.source.clone(),
                            row: None,
                            column: None,
                            why: format!("the {} input: {why}", signal.name()),
                        })?;
                    s.inputs.extend(table);
                }
                let r = flexarm_core::engine::build(&s, self.bc)?.run(s.samples())?;
                let dt = s.sample_interval;
                let mut out = Vec::with_capacity(self.residual_count());
                for ((name, column), w) in signals.iter().zip(weights) {
                    let sim = &r.columns[*column];
                    let meas = data.column(name).expect("checked");
                    for (t, y) in data.times.iter().zip(meas) {
                        out.push((interpolate(sim, (t - offset) / dt) - y) * w);
                    }
                }
                Ok(out)
            }
        }
    }

    /// Residual RMS per signal in its own unit, at residuals `r`.
    fn rms(&self, r: &[f64]) -> Vec<(String, f64)> {
        match &self.target {
            Prepared::Frequencies { .. } => {
                let n = r.len() as f64;
                vec![(
                    "frequencies (relative)".into(),
                    (r.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
                )]
            }
            Prepared::Time {
                data,
                signals,
                weights,
                ..
            } => {
                let n = data.times.len();
                signals
                    .iter()
                    .zip(weights)
                    .enumerate()
                    .map(|(k, ((name, _), w))| {
                        let part = &r[k * n..(k + 1) * n];
                        let ms = part.iter().map(|x| (x / w).powi(2)).sum::<f64>() / n as f64;
                        (name.clone(), ms.sqrt())
                    })
                    .collect()
            }
        }
    }

    fn keys(&self) -> Vec<(String, String)> {
        let mut k: Vec<(String, String)> = self
            .free
            .iter()
            .map(|t| (t.key.clone(), t.unit.to_string()))
            .collect();
        if self.offset_free {
            k.push(("offset".into(), "s".into()));
        }
        k
    }

    /// The `--set` overrides of the fitted scenario: the identified keys at
    /// their estimates.
    pub fn fitted_overrides(&self, report: &Report) -> Vec<String> {
        let mut out = self.overrides.clone();
        for e in &report.estimates {
            if e.identifiable && e.key != "offset" {
                out.push(format!("{}={:?}", e.key, e.value));
            }
        }
        out
    }

    /// The fitted scenario as a TOML file: the scenario with the estimates
    /// in place, headed by comments of the estimates and their intervals.
    pub fn fitted_file(&self, report: &Report) -> Result<String, FitError> {
        let body = config::scenario_file(&self.text, &self.source, &self.fitted_overrides(report))?;
        let mut head = format!(
            "# Fitted by flexarm fit on {} ({} residuals, {} simulations): estimate, standard error, 95 % interval\n",
            report.bc, report.residuals, report.evaluations
        );
        // (Writing to a String cannot fail.)
        for e in &report.estimates {
            let _ = match (e.std_error, e.interval_95) {
                (Some(se), Some((lo, hi))) => writeln!(
                    head,
                    "#   {} = {:?} {}  (se {se:.3e}; 95 % {lo:?} to {hi:?}; started at {:?})",
                    e.key, e.value, e.unit, e.start
                ),
                _ if !e.identifiable => writeln!(
                    head,
                    "#   {}: not identifiable from the data; left at {:?} {}",
                    e.key, e.start, e.unit
                ),
                _ => writeln!(
                    head,
                    "#   {} = {:?} {}  (no interval: the fit was interrupted)",
                    e.key, e.value, e.unit
                ),
            };
        }
        for (name, rms) in &report.residual_rms {
            let _ = writeln!(head, "#   residual RMS of {name}: {rms:.6e}");
        }
        Ok(head + &body)
    }
}

/// Checks the time-domain target against the scenario: the signals are
/// columns of the data and outputs of the run, the data's interval is one
/// the model follows; the inputs found in the data; the offset's bound.
fn prepare_time(
    base: &Scenario,
    bc: BoundaryCondition,
    data: Measured,
    signals: Vec<String>,
    offset: Offset,
) -> Result<(Prepared, f64), FitError> {
    let err = |row, column: Option<String>, why: String| FitError::Data {
        file: data.source.clone(),
        row,
        column,
        why,
    };
    let names = {
        let mut probe = base.clone();
        probe.duration = probe.sample_interval;
        flexarm_core::engine::build(&probe, bc)?.run(1)?.names
    };
    // No signals named: every column of the data that is an output and
    // not zero throughout (a held joint's angle, say).
    let signals = if signals.is_empty() {
        let found: Vec<String> = data
            .names
            .iter()
            .zip(&data.columns)
            .filter(|(n, c)| names.contains(n) && c.iter().any(|x| *x != 0.0))
            .map(|(n, _)| n.clone())
            .collect();
        if found.is_empty() {
            return Err(err(
                Some(1),
                None,
                format!(
                    "no column is an output of the run on {bc} (its columns: {}; the outputs: {})",
                    data.names.join(", "),
                    names.join(", ")
                ),
            ));
        }
        found
    } else {
        signals
    };
    let mut picked = Vec::new();
    let mut weights = Vec::new();
    for name in &signals {
        let Some(column) = data.column(name) else {
            return Err(err(
                Some(1),
                Some(name.clone()),
                format!(
                    "--signals names a column the file does not have (it has {})",
                    data.names.join(", ")
                ),
            ));
        };
        let Some(index) = names.iter().position(|n| n == name) else {
            return Err(FitError::Usage(format!(
                "--signals {name}: not an output of the run on {bc}; one of {}",
                names.join(", ")
            )));
        };
        let rms = (column.iter().map(|x| x * x).sum::<f64>() / column.len() as f64).sqrt();
        if rms == 0.0 {
            return Err(err(
                None,
                Some(name.clone()),
                "the signal is zero throughout: nothing to fit".into(),
            ));
        }
        picked.push((name.clone(), index));
        weights.push(1.0 / rms);
    }
    let dt = base.sample_interval;
    if let Some(i) = data
        .times
        .windows(2)
        .position(|w| w[1] - w[0] < dt * (1.0 - 1e-9))
    {
        return Err(err(
            Some(i + 3),
            Some("t".into()),
            format!(
                "samples {} s apart, closer than the model's simulation.sample_interval = {dt} s: the model \
                 cannot follow them (set simulation.sample_interval to at most the data's interval)",
                data.times[i + 1] - data.times[i]
            ),
        ));
    }
    let joints = base.arm.joint_count();
    let mut inputs = Vec::new();
    for (signal, prefix) in [
        (Signal::Torque, "input_torque"),
        (Signal::Command, "command_angle"),
    ] {
        let found: Vec<Option<&[f64]>> = (1..=joints)
            .map(|j| data.column(&format!("{prefix}{j}")))
            .collect();
        if found.iter().any(Option::is_some) {
            let columns = found
                .into_iter()
                .map(|c| c.map_or_else(|| vec![0.0; data.times.len()], <[f64]>::to_vec))
                .collect();
            inputs.push((signal, columns));
        }
    }
    let last = data.times[data.times.len() - 1];
    let span = last - data.times[0];
    let (fixed, bound) = match offset {
        Offset::Given(d) if d.is_finite() && d.abs() <= span => (d, d.abs()),
        Offset::Given(d) => {
            return Err(FitError::Usage(format!(
                "--offset {d}: a finite time within the data's span ({span} s) either way"
            )))
        }
        Offset::Estimate => (0.0, 0.1 * span),
    };
    // The run covers every compared time, `t - δ` up to `last + bound`.
    let duration = ((last + bound) / dt).ceil() * dt;
    Ok((
        Prepared::Time {
            data,
            signals: picked,
            weights,
            offset: fixed,
            inputs,
            duration,
        },
        bound,
    ))
}

/// `x` at fractional sample `u` (linear; held at the ends).
fn interpolate(x: &[f64], u: f64) -> f64 {
    if u <= 0.0 {
        return x[0];
    }
    let i = u.floor() as usize;
    if i + 1 >= x.len() {
        return x[x.len() - 1];
    }
    let f = u - i as f64;
    x[i] + f * (x[i + 1] - x[i])
}

/// The `rmpfit` problem: residuals and their Jacobian, the best point
/// seen, the stop flag.
struct Fitter<'a> {
    problem: &'a Problem,
    pars: Vec<rmpfit::MPPar>,
    config: rmpfit::MPConfig,
    stop: &'a AtomicBool,
    progress: &'a mut dyn FnMut(Progress),
    evaluations: usize,
    best: Option<(f64, Vec<f64>)>,
    error: Option<FitError>,
    interrupted: bool,
}

impl Fitter<'_> {
    fn note(&mut self, x: &[f64], r: &[f64]) {
        let cost: f64 = r.iter().map(|v| v * v).sum();
        if self.best.as_ref().is_none_or(|(c, _)| cost < *c) {
            self.best = Some((cost, x.to_vec()));
        }
        (self.progress)(Progress {
            evaluations: self.evaluations,
            cost: self.best.as_ref().map_or(cost, |b| b.0),
        });
    }

    fn fail(&mut self, e: FitError) -> rmpfit::MPError {
        self.error = Some(e);
        rmpfit::MPError::Eval
    }
}

impl rmpfit::MPFitter for Fitter<'_> {
    fn eval(&mut self, params: &[f64], deviates: &mut [f64]) -> rmpfit::MPResult<()> {
        if self.stop.load(Ordering::Relaxed) {
            self.interrupted = true;
            return Err(rmpfit::MPError::Eval);
        }
        self.evaluations += 1;
        match self.problem.residuals(params) {
            Ok(r) => {
                deviates.copy_from_slice(&r);
                self.note(params, &r);
                Ok(())
            }
            Err(e) => Err(self.fail(e)),
        }
    }

    fn number_of_points(&self) -> usize {
        self.problem.residual_count()
    }

    fn config(&self) -> &rmpfit::MPConfig {
        &self.config
    }

    fn parameters(&self) -> &[rmpfit::MPPar] {
        &self.pars
    }

    fn jacobian(
        &mut self,
        params: &[f64],
        deviates: &mut [f64],
        derivs: &mut [Option<Vec<f64>>],
    ) -> rmpfit::MPResult<()> {
        if self.stop.load(Ordering::Relaxed) {
            self.interrupted = true;
            return Err(rmpfit::MPError::Eval);
        }
        let bounds = self.problem.bounds();
        match jacobian(self.problem, params, &bounds) {
            Ok((r, columns)) => {
                self.evaluations += params.len() + 1;
                deviates.copy_from_slice(&r);
                for (slot, column) in derivs.iter_mut().zip(columns) {
                    if let Some(d) = slot {
                        d.copy_from_slice(&column);
                    }
                }
                self.note(params, &r);
                Ok(())
            }
            Err(e) => Err(self.fail(e)),
        }
    }
}

/// The residuals at `x` and their derivatives by forward differences (a
/// backward one at an upper bound), the `p + 1` simulations in parallel.
fn jacobian(
    problem: &Problem,
    x: &[f64],
    bounds: &[(f64, f64)],
) -> Result<(Vec<f64>, Vec<Vec<f64>>), FitError> {
    let steps: Vec<f64> = x
        .iter()
        .zip(bounds)
        .map(|(&v, &(lo, hi))| {
            let scale = if v != 0.0 {
                v.abs()
            } else if hi.is_finite() && hi > lo {
                // A parameter at 0: a step of its range's scale, small.
                (hi - lo).min(1.0) * 1e-3
            } else {
                1e-3
            };
            let h = STEP * scale;
            if v + h > hi {
                -h
            } else {
                h
            }
        })
        .collect();
    let runs: Vec<Result<Vec<f64>, FitError>> = (0..=x.len())
        .into_par_iter()
        .map(|j| {
            let mut y = x.to_vec();
            if j > 0 {
                y[j - 1] += steps[j - 1];
            }
            problem.residuals(&y)
        })
        .collect();
    let mut runs = runs.into_iter();
    let base = runs.next().expect("the base run")?;
    let mut columns = Vec::with_capacity(x.len());
    for (j, run) in runs.enumerate() {
        let r = run?;
        let h = steps[j];
        columns.push(r.iter().zip(&base).map(|(a, b)| (a - b) / h).collect());
    }
    Ok((base, columns))
}

/// Runs the fit. `stop` ends it early (the best point seen is reported,
/// without intervals); `progress` hears of every simulation.
pub fn fit(
    problem: &Problem,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(Progress),
) -> Result<Report, FitError> {
    let bounds = problem.bounds();
    let start = problem.start();
    let pars = bounds
        .iter()
        .map(|&(lo, hi)| rmpfit::MPPar {
            limited_low: lo.is_finite(),
            limited_up: hi.is_finite(),
            limit_low: lo,
            limit_up: hi,
            side: rmpfit::MPSide::User,
            ..rmpfit::MPPar::new()
        })
        .collect();
    let mut config = rmpfit::MPConfig::new();
    config.max_iter = 100;
    let m = problem.residual_count();
    let p = start.len();
    if m <= p {
        return Err(FitError::Usage(format!(
            "{m} residuals for {p} parameters: the fit needs more data than unknowns"
        )));
    }
    let mut fitter = Fitter {
        problem,
        pars,
        config,
        stop,
        progress,
        evaluations: 0,
        best: None,
        error: None,
        interrupted: false,
    };
    let cost_start = {
        let r = problem.residuals(&start)?;
        fitter.evaluations += 1;
        r.iter().map(|v| v * v).sum::<f64>()
    };
    let mut x = start.clone();
    let outcome = rmpfit::MPFitter::mpfit(&mut fitter, &mut x);
    let (iterations, message) = match outcome {
        Ok(status) => (status.n_iter, success_message(&status.success).to_string()),
        Err(_) if fitter.interrupted => {
            let best = fitter.best.clone().map_or(start.clone(), |b| b.1);
            let r = problem.residuals(&best).unwrap_or_default();
            return Ok(report(
                problem,
                &start,
                &best,
                None,
                &r,
                fitter.evaluations,
                0,
                cost_start,
                true,
            ));
        }
        Err(_) => {
            return Err(fitter
                .error
                .take()
                .unwrap_or_else(|| FitError::Usage("the least-squares solver refused the problem".into())))
        }
    };
    let evaluations = fitter.evaluations;
    // The statistics at the optimum, from its own Jacobian.
    let (r, columns) = jacobian(problem, &x, &bounds)?;
    let j = DMatrix::from_fn(m, p, |i, k| columns[k][i]);
    let mut out = report(
        problem,
        &start,
        &x,
        Some(&j),
        &r,
        evaluations + p + 1,
        iterations,
        cost_start,
        false,
    );
    out.message = message;
    Ok(out)
}

fn success_message(s: &rmpfit::MPSuccess) -> &'static str {
    use rmpfit::MPSuccess;
    match s {
        MPSuccess::Chi => "converged: the cost changes by less than 1e-10 relative",
        MPSuccess::Par => "converged: the parameters change by less than 1e-10 relative",
        MPSuccess::Both => "converged: cost and parameters both within 1e-10 relative",
        MPSuccess::Dir => "converged: the residuals are orthogonal to the Jacobian's columns",
        MPSuccess::MaxIter => "stopped at the iteration limit (100) before converging",
        MPSuccess::Ftol | MPSuccess::Xtol | MPSuccess::Gtol => {
            "converged to the solver's tolerance (no further improvement possible)"
        }
        MPSuccess::NotDone => "not finished",
    }
}

/// The report at `x`, with the statistics of Jacobian `j` (none when
/// interrupted).
#[allow(clippy::too_many_arguments)]
fn report(
    problem: &Problem,
    start: &[f64],
    x: &[f64],
    j: Option<&DMatrix<f64>>,
    r: &[f64],
    evaluations: usize,
    iterations: usize,
    cost_start: f64,
    interrupted: bool,
) -> Report {
    let keys = problem.keys();
    let p = x.len();
    let m = r.len();
    let cost: f64 = r.iter().map(|v| v * v).sum();
    let mut identifiable = vec![true; p];
    let mut se: Vec<Option<f64>> = vec![None; p];
    let mut correlation = vec![vec![None; p]; p];
    let mut warnings = Vec::new();
    if let Some(j) = j {
        // Column scaling: each column to unit norm; a zero column is a
        // parameter the signals do not see at all.
        let norms: Vec<f64> = (0..p).map(|k| j.column(k).norm()).collect();
        let top = norms.iter().copied().fold(0.0, f64::max);
        for k in 0..p {
            if norms[k] <= IDENTIFIABLE * top || norms[k] == 0.0 {
                identifiable[k] = false;
            }
        }
        let keep: Vec<usize> = (0..p).filter(|&k| identifiable[k]).collect();
        if !keep.is_empty() {
            let scaled = DMatrix::from_fn(m, keep.len(), |i, c| j[(i, keep[c])] / norms[keep[c]]);
            let svd = scaled.clone().svd(false, true);
            let smax = svd.singular_values.max();
            let v_t = svd.v_t.as_ref().expect("asked for V");
            for (c, &s) in svd.singular_values.iter().enumerate() {
                if s < IDENTIFIABLE * smax {
                    // The parameters this near-null direction moves.
                    for (i, &k) in keep.iter().enumerate() {
                        if v_t[(c, i)].abs() > 0.3 {
                            identifiable[k] = false;
                        }
                    }
                }
            }
            let keep: Vec<usize> = (0..p).filter(|&k| identifiable[k]).collect();
            if !keep.is_empty() {
                let js = DMatrix::from_fn(m, keep.len(), |i, c| j[(i, keep[c])]);
                let dof = (m - keep.len()) as f64;
                let s2 = cost / dof;
                let jtj = js.transpose() * &js;
                if let Some(inv) = jtj.clone().try_inverse() {
                    let cov = inv * s2;
                    for (a, &ka) in keep.iter().enumerate() {
                        se[ka] = Some(cov[(a, a)].max(0.0).sqrt());
                    }
                    for (a, &ka) in keep.iter().enumerate() {
                        for (b, &kb) in keep.iter().enumerate() {
                            let d = (cov[(a, a)] * cov[(b, b)]).sqrt();
                            correlation[ka][kb] = Some(if d > 0.0 { cov[(a, b)] / d } else { 0.0 });
                        }
                    }
                } else {
                    for &k in &keep {
                        identifiable[k] = false;
                    }
                }
            }
        }
    }
    let t = if m > p {
        t_quantile_975((m - p) as f64)
    } else {
        f64::NAN
    };
    let estimates = keys
        .into_iter()
        .enumerate()
        .map(|(k, (key, unit))| {
            let ok = identifiable[k] || interrupted;
            if !identifiable[k] && !interrupted {
                warnings.push(format!(
                    "{key}: the data cannot identify it (its effect on the compared signals is nil, or \
                     within {IDENTIFIABLE:e} of a combination of the other keys'): left at its start value \
                     {:?} {unit}, with no interval",
                    start[k]
                ));
            }
            Estimate {
                key,
                unit,
                start: start[k],
                value: if ok { x[k] } else { start[k] },
                std_error: if ok { se[k] } else { None },
                interval_95: if ok {
                    se[k].map(|s| (x[k] - t * s, x[k] + t * s))
                } else {
                    None
                },
                identifiable: ok,
            }
        })
        .collect();
    Report {
        bc: problem.bc.name().to_string(),
        estimates,
        correlation,
        residual_rms: problem.rms(r),
        residuals: m,
        evaluations,
        iterations,
        cost_start,
        cost,
        interrupted,
        message: if interrupted {
            "interrupted: the best estimate so far, without intervals".into()
        } else {
            String::new()
        },
        warnings,
    }
}

/// The 0.975 quantile of Student's t with `nu` degrees of freedom: the
/// normal's 1.959964 with the Cornish-Fisher corrections in `1/nu` to
/// `1/nu^4` (within 2e-4 of the tables from `nu = 5` on, 4e-6 from 10;
/// exact in the limit). The fits here have thousands of degrees of
/// freedom.
pub fn t_quantile_975(nu: f64) -> f64 {
    let z: f64 = 1.959_963_984_540_054;
    let p = |k: i32| z.powi(k);
    let g1 = (p(3) + z) / 4.0;
    let g2 = (5.0 * p(5) + 16.0 * p(3) + 3.0 * z) / 96.0;
    let g3 = (3.0 * p(7) + 19.0 * p(5) + 17.0 * p(3) - 15.0 * z) / 384.0;
    let g4 = (79.0 * p(9) + 776.0 * p(7) + 1482.0 * p(5) - 1920.0 * p(3) - 945.0 * z) / 92160.0;
    z + g1 / nu + g2 / nu.powi(2) + g3 / nu.powi(3) + g4 / nu.powi(4)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_t_quantile_meets_the_tables() {
        // Student's t, 0.975: 2.570582 (5), 2.228139 (10), 2.042272 (30),
        // 1.983972 (100); the normal's 1.959964 in the limit.
        for (nu, t) in [
            (5.0, 2.570582),
            (10.0, 2.228139),
            (30.0, 2.042272),
            (100.0, 1.983972),
        ] {
            assert!(
                (t_quantile_975(nu) - t).abs() < 1e-3 * t,
                "{nu}: {}",
                t_quantile_975(nu)
            );
        }
        assert!((t_quantile_975(1e12) - 1.959964).abs() < 1e-6);
    }

    #[test]
    fn interpolation_is_linear_and_held_at_the_ends() {
        let x = [0.0, 1.0, 4.0];
        assert_eq!(interpolate(&x, -1.0), 0.0);
        assert_eq!(interpolate(&x, 0.5), 0.5);
        assert_eq!(interpolate(&x, 1.25), 1.75);
        assert_eq!(interpolate(&x, 7.0), 4.0);
    }
}
