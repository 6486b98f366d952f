//! `flexarm fit`: scenario keys estimated from measured data (the library
//! layer's [`flexarm_setup::fit`]), reported as text or JSON, and the
//! calibrated scenario written with its estimates.
//!
//! Progress: a spinner on stderr when it is a terminal. SIGINT ends the fit
//! with the best estimate so far (reported as interrupted, exit status
//! 130; no `--out` file is written then).

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use flexarm_setup::fit::{self, FitError, Measured, Offset, Problem, Report, Target};

use super::{AppError, ScenarioArgs};
use crate::export::{self, Batch};
use crate::model::BoundaryCondition;

/// What `flexarm fit` was asked.
pub struct Options<'a> {
    pub scenario: &'a ScenarioArgs,
    pub bc: BoundaryCondition,
    pub data: Option<&'a Path>,
    pub free: &'a [String],
    pub signals: &'a [String],
    pub offset: Option<&'a str>,
    pub frequencies: &'a [f64],
    pub damping_ratios: &'a [f64],
    pub spectral_peaks: Option<usize>,
    pub json: bool,
    pub out: Option<&'a Path>,
    pub force: bool,
    pub quiet: bool,
}

impl From<FitError> for AppError {
    fn from(e: FitError) -> Self {
        match e {
            FitError::Config(c) => AppError::Config(c),
            FitError::Model(m) => AppError::Model(m),
            other => AppError::Usage(format!("fit: {other}")),
        }
    }
}

pub fn run(o: &Options) -> Result<(), AppError> {
    if let Some(out) = o.out {
        if out.is_dir() {
            return Err(AppError::Usage(format!(
                "--out {} is a directory; name the scenario file to write",
                out.display()
            )));
        }
        if out.exists() && !o.force {
            return Err(AppError::Usage(format!(
                "{} exists; use --force to overwrite",
                out.display()
            )));
        }
    }
    let (text, source) = crate::config::read_scenario(o.scenario.config.as_deref())?;
    let data = o.data.map(Measured::read_csv).transpose()?;
    let target =
        match (data, o.frequencies.is_empty(), o.spectral_peaks) {
            (Some(data), true, Some(n)) => {
                let signal = o.signals.first().ok_or_else(|| {
                    AppError::Usage("--spectral-peaks: name the measured signal with --signals".into())
                })?;
                let hz = fit::spectral_peaks(&data, signal, n)?;
                if !o.quiet {
                    super::say!(
                        "fit: spectral peaks of {signal}: {} Hz",
                        hz.iter()
                            .map(|f| format!("{f:.6}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                }
                Target::Frequencies { hz, damping: None }
            }
            (Some(data), true, None) => Target::Time {
                data,
                signals: o.signals.to_vec(),
                offset: match o.offset {
                    None => Offset::Given(0.0),
                    Some("estimate") => Offset::Estimate,
                    Some(v) => Offset::Given(v.parse().map_err(|_| {
                        AppError::Usage(format!("--offset {v:?}: a time in s, or \"estimate\""))
                    })?),
                },
            },
            (None, false, None) => Target::Frequencies {
                hz: o.frequencies.to_vec(),
                damping: (!o.damping_ratios.is_empty()).then(|| o.damping_ratios.to_vec()),
            },
            (None, true, _) => return Err(AppError::Usage(
                "fit: give --data FILE.csv (a measured response) or --frequencies HZ,... (measured natural \
                 frequencies)"
                    .into(),
            )),
            _ => {
                return Err(AppError::Usage(
                    "fit: --frequencies takes no --data (and --spectral-peaks needs --data)".into(),
                ))
            }
        };
    let problem = Problem::new(&text, &source, &o.scenario.set, o.bc, o.free, target)?;

    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&stop))
        .map_err(|e| AppError::Io(format!("signal handler: {e}")))?;
    let bar = (!o.quiet && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new_spinner();
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "fit {spinner} {msg}, {elapsed} elapsed (Ctrl-C: best so far)",
            )
            .expect("progress template"),
        );
        b.enable_steady_tick(std::time::Duration::from_millis(120));
        b
    });
    let report = fit::fit(&problem, &stop, &mut |p| {
        if let Some(b) = &bar {
            b.set_message(format!("{} simulations, cost {:.6e}", p.evaluations, p.cost));
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let report = report?;
    let interrupted = report.interrupted || stop.load(Ordering::Relaxed);
    // An interrupted fit reports its best estimate so far, but writes no
    // calibrated scenario (the exit status, 130, says it is incomplete).
    if let (Some(out), false) = (o.out, interrupted) {
        let file = problem.fitted_file(&report)?;
        let mut batch = Batch::new();
        batch.stage(out, |w| w.write_all(file.as_bytes()))?;
        batch.commit()?;
    }
    if o.json {
        super::stdout_write(|w| export::write_json(&report, w))?;
    } else {
        super::stdout_write(|w| write_text(w, &report))?;
    }
    for warning in &report.warnings {
        eprintln!("warning: {warning}");
    }
    if let (Some(out), false, false) = (o.out, o.quiet, interrupted) {
        super::say!("wrote {}", crate::config::shown_path(out));
    }
    if interrupted {
        return Err(AppError::Interrupted);
    }
    Ok(())
}

/// The report as text: a row per key, the correlations, the residuals.
fn write_text(w: &mut dyn Write, r: &Report) -> std::io::Result<()> {
    writeln!(
        w,
        "fit on {} of {} keys to {} residuals: {}",
        r.bc,
        r.estimates.iter().filter(|e| e.key != "offset").count(),
        r.residuals,
        r.message
    )?;
    let width = r.estimates.iter().map(|e| e.key.len()).max().unwrap_or(3).max(3);
    writeln!(
        w,
        "  {:<width$}  {:>14}  {:>14}  {:>10}  {:>31}  unit",
        "key", "start", "estimate", "std error", "95 % interval"
    )?;
    for e in &r.estimates {
        let (value, se, interval) = match (e.identifiable, e.std_error, e.interval_95) {
            (false, _, _) => ("not identifiable".to_string(), String::new(), String::new()),
            (true, Some(se), Some((lo, hi))) => (
                format!("{:.8e}", e.value),
                format!("{se:.3e}"),
                format!("{lo:.8e} to {hi:.8e}"),
            ),
            (true, _, _) => (format!("{:.8e}", e.value), "-".into(), "-".into()),
        };
        writeln!(
            w,
            "  {:<width$}  {:>14}  {:>14}  {:>10}  {:>31}  {}",
            e.key,
            format!("{:.6e}", e.start),
            value,
            se,
            interval,
            e.unit
        )?;
    }
    let ids: Vec<usize> = (0..r.estimates.len())
        .filter(|&k| r.correlation[k][k].is_some())
        .collect();
    if ids.len() > 1 {
        writeln!(w, "correlation:")?;
        for &a in &ids {
            let row: Vec<String> = ids
                .iter()
                .map(|&b| r.correlation[a][b].map_or_else(|| "-".into(), |c| format!("{c:+.3}")))
                .collect();
            writeln!(w, "  {:<width$}  {}", r.estimates[a].key, row.join("  "))?;
        }
    }
    for (name, rms) in &r.residual_rms {
        writeln!(w, "residual RMS of {name}: {rms:.6e}")?;
    }
    writeln!(
        w,
        "{} simulations, {} iterations; cost {:.6e} at the start, {:.6e} at the end",
        r.evaluations, r.iterations, r.cost_start, r.cost
    )
}
