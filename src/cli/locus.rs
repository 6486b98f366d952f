//! `flexarm locus`: the root locus of the servo condition as CSV, with a
//! figure (s-plane; frequency and damping ratio of the first modes against
//! the gain).

use std::path::{Path, PathBuf};

use crate::config::Scenario;
use crate::export::plots::{Format, LocusPlot};
use crate::export::{self, Batch};
use crate::locus::{self, Locus, RateGain};
use crate::model::BoundaryCondition;

use super::AppError;
pub use flexarm_setup::gains::{parse_gains, rate_gain, MAX_GAINS};

/// Modes shown in the figure's frequency and damping panels, and the
/// modes whose poles bound its s-plane window.
pub const FIGURE_MODES: usize = 6;

/// The CSV header for `joints` joints.
fn header(joints: usize) -> Vec<String> {
    let mut h = vec!["condition".to_string(), "kp".to_string()];
    h.extend((1..=joints).map(|j| format!("kd{j}")));
    for c in ["pole", "re", "im", "frequency_hz", "damping_ratio"] {
        h.push(c.to_string());
    }
    h
}

/// `(natural frequency Hz, damping ratio)` of a pole `s`: `|s| / 2 pi`,
/// `-Re s / |s|` (0 at the origin).
fn natural(s: nalgebra::Complex<f64>) -> (f64, f64) {
    (s.norm() / std::f64::consts::TAU, locus::damping_ratio(s))
}

/// The rows: pinned-free (`kp = 0`), every gain, clamped-free (`kp = inf`).
fn rows(l: &Locus) -> Vec<Vec<String>> {
    let joints = l.inertia.len();
    let mut out = Vec::new();
    let mut push = |condition: &str, kp: f64, kd: &[f64], poles: &[nalgebra::Complex<f64>]| {
        for (i, s) in poles.iter().enumerate() {
            let (f, z) = natural(*s);
            let mut r = vec![condition.to_string(), format!("{kp:?}")];
            r.extend(kd.iter().map(|v| format!("{v:?}")));
            r.extend([
                (i + 1).to_string(),
                format!("{:?}", s.re),
                format!("{:?}", s.im),
                format!("{f:?}"),
                format!("{z:?}"),
            ]);
            out.push(r);
        }
    };
    let zero = vec![0.0; joints];
    push(BoundaryCondition::PinnedFree.name(), 0.0, &zero, &l.pinned_free);
    for p in &l.points {
        push(BoundaryCondition::Servo.name(), p.kp, &p.kd, &p.poles);
    }
    push(
        BoundaryCondition::ClampedFree.name(),
        f64::INFINITY,
        &zero,
        &l.clamped_free,
    );
    out
}

/// The figure of a locus.
pub fn figure(s: &Scenario, l: &Locus, rate: RateGain) -> LocusPlot {
    let tau = std::f64::consts::TAU;
    // The window: the first FIGURE_MODES modes of both limits, with room.
    let top = |modes: &[crate::modal::Mode]| {
        modes
            .iter()
            .take(FIGURE_MODES)
            .map(|m| m.frequency_hz)
            .fold(0.0, f64::max)
    };
    let im_max = 1.15 * tau * top(&l.pinned_modes).max(top(&l.clamped_modes)).max(1e-6);
    let within = |p: &&nalgebra::Complex<f64>| p.im <= im_max && p.re >= -im_max;
    let plane =
        |poles: &[nalgebra::Complex<f64>]| poles.iter().filter(within).map(|p| (p.re, p.im)).collect();
    let modes = FIGURE_MODES.min(l.pinned_modes.len());
    let curve = |f: &dyn Fn(&crate::modal::Mode) -> f64| -> Vec<Vec<(f64, f64)>> {
        (0..modes)
            .map(|i| l.points.iter().map(|p| (p.kp, f(&p.modes[i]))).collect())
            .collect()
    };
    let milestones = l.milestones();
    let rate_text = match rate {
        RateGain::Fixed(kd) => format!("kd = {kd} N m s/rad"),
        RateGain::Ratio(z) => format!("kd for zeta = {z} of the rigid servo modes"),
    };
    let branch = l.first_flexible_branch().unwrap_or_default();
    LocusPlot {
        branch: branch.iter().map(|z| (z.re, z.im)).collect(),
        branch_damping: branch
            .iter()
            .zip(&l.points)
            .map(|(z, p)| (p.kp, locus::damping_ratio(*z)))
            .collect(),
        title: format!("Root locus of the servo condition: {} ({rate_text})", s.name),
        gains: l.points.iter().map(|p| (p.kp, plane(&p.poles))).collect(),
        pinned: plane(&l.pinned_free),
        clamped: plane(&l.clamped_free),
        window: im_max,
        frequency: curve(&|m| m.frequency_hz),
        damping: curve(&|m| m.damping_ratio),
        marks: milestones
            .iter()
            .flat_map(|m| m.halfway_kp.into_iter().chain([m.best_kp]))
            .collect(),
    }
}

/// What the run says on stderr about the locus.
pub fn milestone_lines(l: &Locus) -> Vec<String> {
    let Some(m) = l.milestones() else {
        return vec!["the arm has no flexible mode to follow".into()];
    };
    let mut lines = vec![format!(
        "first flexible mode (mode {}): {:.4} Hz pinned-free -> {:.4} Hz clamped-free",
        m.mode + 1,
        m.pinned_hz,
        m.clamped_hz
    )];
    lines.push(match m.halfway_kp {
        Some(k) => format!("  halfway between them at kp = {k:.4e} N m/rad"),
        None => "  the gain range does not reach halfway between them".into(),
    });
    lines.push(format!(
        "  most damped (zeta = {:.4}) at kp = {:.4e} N m/rad",
        m.best_damping, m.best_kp
    ));
    lines
}

/// `flexarm locus`: writes `out` (CSV) and, per `plots`, the figure beside
/// it (`out` with the format's extension).
pub fn run(
    s: &Scenario,
    gains: Option<&str>,
    rate: RateGain,
    out: &Path,
    plots: &[Format],
    force: bool,
) -> Result<Vec<PathBuf>, AppError> {
    // The servo condition exists for the linear model only: asking the
    // model interface says so for the others.
    crate::engine::build(s, BoundaryCondition::Servo)?;
    let gains = match gains {
        Some(g) => parse_gains(g).map_err(AppError::Usage)?,
        None => locus::default_gains(&s.arm)?,
    };
    if out.is_dir() {
        return Err(AppError::Usage(format!(
            "--out {} is a directory; name the CSV file to write",
            out.display()
        )));
    }
    let mut targets = vec![out.to_path_buf()];
    targets.extend(plots.iter().map(|f| out.with_extension(f.ext())));
    export::prepare_dir(export::parent_dir(out)).map_err(|e| AppError::Usage(format!("--out {e}")))?;
    let _lock = export::DirLock::acquire_file(out).map_err(AppError::Usage)?;
    if let Some(t) = targets.iter().find(|t| t.exists() && !force) {
        return Err(AppError::Usage(format!(
            "{} exists; use --force to overwrite",
            t.display()
        )));
    }
    export::clean_up_on_signals()?;
    let l = {
        let progress = super::progress::Progress::counted("locus", gains.len() as u64, "gains");
        locus::locus(
            &s.arm,
            &gains,
            rate,
            s.solver.cutoff_hz(s.sample_interval),
            &|| {
                progress.inc(1);
            },
        )?
    };
    let mut batch = Batch::new();
    let (h, r) = (header(l.inertia.len()), rows(&l));
    batch.stage(out, |w| {
        let mut csv = csv::Writer::from_writer(w);
        csv.write_record(&h).map_err(export::csv_io)?;
        for row in &r {
            csv.write_record(row).map_err(export::csv_io)?;
        }
        csv.flush()
    })?;
    if !plots.is_empty() {
        let fig = figure(s, &l, rate);
        for (format, target) in plots.iter().zip(&targets[1..]) {
            let tmp =
                crate::export::plots::render_locus_staged(&fig, target, *format).map_err(AppError::Io)?;
            batch.stage_written(tmp, target);
        }
    }
    for line in milestone_lines(&l) {
        super::say!("{line}");
    }
    Ok(batch.commit()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_ranges() {
        let g = parse_gains("0.1:10:3").unwrap();
        assert!((g[1] - 1.0).abs() < 1e-12);
        for bad in [
            "1:2", "0:1:3", "-1:1:3", "2:1:3", "1:2:0", "1:nan:3", "1:2e9:3", "a:b:c",
        ] {
            let e = parse_gains(bad).unwrap_err();
            assert!(e.contains("--kp") && e.contains(bad), "{e}");
        }
        assert!(rate_gain(Some(1.0), Some(0.5)).is_err());
        assert_eq!(rate_gain(None, None).unwrap(), RateGain::DEFAULT);
        assert_eq!(rate_gain(Some(0.2), None).unwrap(), RateGain::Fixed(0.2));
        assert!(rate_gain(None, Some(-1.0)).is_err());
        assert!(rate_gain(Some(f64::NAN), None).is_err());
    }
}
