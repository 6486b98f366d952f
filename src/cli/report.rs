//! `flexarm report`: the paper's claims, what its tables say, what the
//! finite element model gives for the same arm, and a verdict per claim.
//! Every number is computed when the report is written.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::study;
use super::AppError;
use crate::export::plots::Format;
use crate::export::{self, Batch};
use crate::model::{BoundaryCondition, Damping, Payload};
use crate::scenario::Scenario;

/// The paper's Tables 1-2 (configs/paper-tables.toml, embedded).
pub const PAPER_TABLES: &str = include_str!("../../configs/paper-tables.toml");

/// What one condition of one variant shows.
#[derive(Debug, Clone, Copy)]
struct Facts {
    f1_hz: f64,
    rigid: usize,
    /// RMS of the last joint's tip displacement over the run, m.
    rms_tip: f64,
    /// Envelope decay rate of the last joint's tip displacement, 1/s.
    decay: Option<f64>,
}

fn facts(sv: &study::Summarised) -> Facts {
    let last = sv.summary.finish().pop();
    Facts {
        f1_hz: sv
            .modes
            .iter()
            .find(|m| !m.rigid)
            .map_or(f64::NAN, |m| m.frequency_hz),
        rigid: sv.modes.iter().filter(|m| m.rigid).count(),
        rms_tip: sv.rms_y.last().copied().unwrap_or(f64::NAN),
        decay: last.and_then(|j| j.y_decay).map(|d| d.rate_per_s),
    }
}

fn variant(s: &Scenario, payload: bool, damping: bool) -> Result<Scenario, AppError> {
    let a = &s.arm;
    let p = Payload {
        enabled: payload && a.payload.enabled,
        ..a.payload
    };
    let d = Damping {
        enabled: damping && a.damping.enabled,
        ..a.damping
    };
    Ok(s.with_arm(a.with_payload(p)?.with_damping(d)?))
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("n/a".into(), |v| format!("{v:.4}"))
}

fn verdict(holds: bool) -> &'static str {
    if holds {
        "**holds**"
    } else {
        "**does not hold**"
    }
}

/// The section on the servo condition: the paper's two conditions as the
/// limits of a position servo of finite gain (docs/physics.md §9), where
/// the first flexible mode stands between them, and where the servo damps
/// it most. Returns the locus figure (none for an arm with no flexible mode).
fn servo_section(w: &mut String, s: &Scenario) -> Result<Option<crate::export::plots::LocusPlot>, AppError> {
    use crate::locus::{self, RateGain};
    let gains = locus::default_gains(&s.arm)?;
    let rate = RateGain::DEFAULT;
    let l = locus::locus(
        &s.arm,
        &gains,
        rate,
        s.solver.cutoff_hz(s.sample_interval),
        &|| {},
    )?;
    let _ = writeln!(w, "## Between the two conditions: a servo of finite gain\n");
    let _ = writeln!(w, "The paper's two conditions are the two limits of a real joint, held by a position servo of finite gain: pinned-free is no servo (`kp = 0`), clamped-free an infinitely stiff one (`kp -> inf`). The `servo` condition puts a PD servo on every joint (`kp` N m/rad on the joint angle, `kd` N m s/rad on its rate; here every joint has the same `kp`, and `kd_j = 2 zeta sqrt(kp J_j)` with `zeta = 0.7` on each joint's rigid servo mode, `J_j` the inertia outboard of joint `j`). A spring only adds stiffness, so every natural frequency rises with `kp`, mode `i` going from pinned-free's mode `i` to clamped-free's mode `i` (`flexarm locus` writes the poles of every gain).\n");
    let Some(m) = l.milestones() else {
        let _ = writeln!(w, "The arm has no flexible mode to follow.\n");
        return Ok(None);
    };
    let (k0, k1) = (gains[0], gains[gains.len() - 1]);
    let _ = writeln!(w, "| quantity | value |");
    let _ = writeln!(w, "|---|---|");
    let _ = writeln!(
        w,
        "| gains | {} from {k0:.3e} to {k1:.3e} N m/rad (log-spaced) |",
        gains.len()
    );
    let _ = writeln!(
        w,
        "| first flexible mode of pinned-free | mode {}, {:.4} Hz |",
        m.mode + 1,
        m.pinned_hz
    );
    let _ = writeln!(w, "| the same mode in clamped-free | {:.4} Hz |", m.clamped_hz);
    let _ = writeln!(
        w,
        "| gain at which it is halfway between them ({:.4} Hz) | {} |",
        0.5 * (m.pinned_hz + m.clamped_hz),
        m.halfway_kp
            .map_or("not reached in the range".into(), |k| format!("{k:.4e} N m/rad"))
    );
    let _ = writeln!(
        w,
        "| gain at which the root-locus branch from its pinned-free pole is damped most | {:.4e} N m/rad (damping ratio {:.4}) |",
        m.best_kp, m.best_damping
    );
    let branch = l.first_flexible_branch().unwrap_or_default();
    let zeta = |z: &nalgebra::Complex<f64>| locus::damping_ratio(*z);
    let (b0, b1) = (branch[0], branch[branch.len() - 1]);
    let _ = writeln!(
        w,
        "| that branch at the ends of the range | {:.4} Hz, damping {:.4} (lowest gain); {:.4} Hz, damping {:.4} (highest) |\n",
        b0.norm() / std::f64::consts::TAU,
        zeta(&b0),
        b1.norm() / std::f64::consts::TAU,
        zeta(&b1)
    );
    let _ = writeln!(w, "A servo damps a flexible mode only through the joint's motion in that mode: with no gain the joint's rate damper is zero (`kd` follows `sqrt(kp)`), with an infinite one the joint does not move, so the damping peaks in between. Frequencies are followed by mode index (monotone in `kp`); the root locus's branches are followed by continuity of the poles, and a branch need not end at the same index{}. In the figure's damping panel the thick line is that branch; the coloured lines are the damping of each mode index, which jumps between branches where branches pass close to each other.\n", if (b1.norm() / std::f64::consts::TAU / m.clamped_hz - 1.0).abs() > 0.01 { " (here the branch from pinned-free's first flexible pole ends elsewhere than that index's clamped-free mode)" } else { "" });
    Ok(Some(super::locus::figure(s, &l, rate)))
}

pub fn write(s: &Scenario, dir: &Path, force: bool) -> Result<Vec<PathBuf>, AppError> {
    // From here a signal removes what this run has staged.
    export::clean_up_on_signals()?;
    export::prepare_dir(dir).map_err(|e| AppError::Usage(format!("--out {e}")))?;
    // One writer per folder.
    let _lock = export::DirLock::acquire(dir).map_err(AppError::Usage)?;
    let target = dir.join("report.md");
    if target.exists() && !force {
        return Err(AppError::Usage(format!(
            "{} exists; use --force to overwrite",
            target.display()
        )));
    }
    let paper = crate::config::parse(PAPER_TABLES, "configs/paper-tables.toml", &[])?;
    // Each condition streamed, and of it only the facts and the figures'
    // traces kept: not the run (a long one would take gigabytes), nor its
    // summary (a segment of every signal).
    let (paper_facts, paper_traces): (Vec<Facts>, Vec<study::Traces>) =
        study::Traces::summarise(&paper, &BoundaryCondition::BOTH)?
            .into_iter()
            .map(|(sv, t)| (facts(&sv), t))
            .unzip();
    let variants = [
        ("as configured", true, true),
        ("payload off", false, true),
        ("damping off", true, false),
        ("payload and damping off", false, false),
    ];
    let mut rows = Vec::new();
    let mut base_traces = None;
    for (name, p, d) in variants {
        let v = variant(s, p, d)?;
        let f: Vec<Facts> = if base_traces.is_none() {
            let (f, traces): (Vec<Facts>, Vec<study::Traces>) =
                study::Traces::summarise(&v, &BoundaryCondition::BOTH)?
                    .into_iter()
                    .map(|(sv, t)| (facts(&sv), t))
                    .unzip();
            base_traces = Some(traces);
            f
        } else {
            let never = std::sync::atomic::AtomicBool::new(false);
            crate::study::summarise_all(&v, &BoundaryCondition::BOTH, true, &never)?
                .iter()
                .map(facts)
                .collect()
        };
        rows.push((name, f[0], f[1]));
    }
    let base = base_traces.expect("first variant");
    let (_, bp, bc) = rows[0];

    let mut md = String::new();
    let w = &mut md;
    let _ = writeln!(w, "# flexarm study report: {}\n", s.name);
    let _ = writeln!(w, "Scenario: `{}` ({} link(s), {:.3} m, {} elements per link on link 1); excitation: {}; {} s at {} s.\n", s.source, s.arm.joint_count(), s.arm.length(), s.arm.links()[0].elements, s.excitation, s.duration, s.sample_interval);
    let _ = writeln!(
        w,
        "Generated by `flexarm report`; every number below is computed from the runs, none is typed in.\n"
    );

    let _ = writeln!(w, "## What the paper's tables say\n");
    let _ = writeln!(w, "The paper's section 3 uses no finite element model: its curves are `A exp(-eta t) cos(omega t)` from Tables 1-2 (mode i drawn as joint i).\n");
    let _ = writeln!(w, "| condition | mode | A | omega [rad/s] | f [Hz] | eta [1/s] |");
    let _ = writeln!(w, "|---|---|---|---|---|---|");
    {
        use crate::paper_modal::{TABLE_1, TABLE_2};
        for (bc, terms) in [("pinned-free", &TABLE_1), ("clamped-free", &TABLE_2)] {
            for (i, t) in terms.iter().enumerate() {
                let _ = writeln!(
                    w,
                    "| {bc} | {} | {} | {} | {:.4} | {} |",
                    i + 1,
                    t.amplitude,
                    t.omega,
                    t.omega / std::f64::consts::TAU,
                    t.eta
                );
            }
        }
    }
    let _ = writeln!(w, "\nNote that in the tables the \"higher\" modes have *lower* frequencies than mode 1, which no beam does.\n");

    let _ = writeln!(w, "## What the finite element model gives for the same arm\n");
    let _ = writeln!(w, "First flexible natural frequency, RMS of the last link's tip displacement over the run, envelope decay rate of that displacement:\n");
    let _ = writeln!(w, "| variant | pinned-free f1 [Hz] | clamped-free f1 [Hz] | pinned-free RMS tip [mm] | clamped-free RMS tip [mm] | pinned-free decay [1/s] | clamped-free decay [1/s] |");
    let _ = writeln!(w, "|---|---|---|---|---|---|---|");
    for (name, p, c) in &rows {
        let _ = writeln!(
            w,
            "| {name} | {:.4} | {:.4} | {:.3} | {:.3} | {} | {} |",
            p.f1_hz,
            c.f1_hz,
            p.rms_tip * 1e3,
            c.rms_tip * 1e3,
            fmt_opt(p.decay),
            fmt_opt(c.decay)
        );
    }
    let _ = writeln!(
        w,
        "\nPinned-free also has {} rigid (0 Hz) mode(s), one per free joint; clamped-free has {}.\n",
        bp.rigid, bc.rigid
    );

    let _ = writeln!(w, "## The paper's claims\n");
    let _ = writeln!(
        w,
        "| claim | paper (tables) | FEM (as configured) | verdict for the FEM model |"
    );
    let _ = writeln!(w, "|---|---|---|---|");
    let (pp, pc) = (paper_facts[0], paper_facts[1]);
    let larger = bp.rms_tip > bc.rms_tip;
    let _ = writeln!(
        w,
        "| pinned-free has larger displacement | RMS {:.3} vs {:.3} | RMS tip {:.3} mm vs {:.3} mm | {} |",
        pp.rms_tip,
        pc.rms_tip,
        bp.rms_tip * 1e3,
        bc.rms_tip * 1e3,
        verdict(larger)
    );
    let lower = bp.f1_hz < bc.f1_hz;
    let _ = writeln!(w, "| pinned-free has lower natural frequencies | f1 {:.4} Hz vs {:.4} Hz | first flexible f1 {:.4} Hz vs {:.4} Hz | {} (a free hub raises beta L between the clamped 1.875 and hinged 3.927 roots; pinned-free's only lower frequencies are its rigid modes at 0 Hz) |", pp.f1_hz, pc.f1_hz, bp.f1_hz, bc.f1_hz, verdict(lower));
    let slower = match (bp.decay, bc.decay) {
        (Some(a), Some(b)) => Some(a < b),
        _ => None,
    };
    let _ = writeln!(
        w,
        "| pinned-free decays more slowly | eta {:.3} vs {:.3} 1/s | decay {} vs {} 1/s | {} |",
        pp.decay.unwrap_or(f64::NAN),
        pc.decay.unwrap_or(f64::NAN),
        fmt_opt(bp.decay),
        fmt_opt(bc.decay),
        slower.map_or("**undetermined** (no decay measured)", verdict)
    );
    let stiffer = bc.f1_hz > bp.f1_hz;
    // Without a measured decay the decay half is undetermined, as the row
    // above says; the claim then fails only if its other half does.
    let faster = slower.map_or_else(|| "undetermined".to_string(), |f| f.to_string());
    let whole = match (stiffer, slower) {
        (false, _) => verdict(false),
        (true, Some(f)) => verdict(f),
        (true, None) => "**undetermined** (no decay measured)",
    };
    let _ = writeln!(w, "| clamped-free is stiffer, with faster decay | yes | stiffer (higher f1): {stiffer}; faster decay: {faster} | {whole} |");
    let _ = writeln!(w, "\nDisplacement is compared as the RMS over the run: both conditions start from the same deflected shape, so their peaks coincide at t = 0.\n");

    let mut batch = Batch::new();
    let locus_figure = servo_section(w, s)?;
    if let Some(fig) = &locus_figure {
        let path = dir.join("locus.png");
        let tmp = crate::export::plots::render_locus_staged(fig, &path, Format::Png).map_err(AppError::Io)?;
        batch.stage_written(tmp, &path);
        let _ = writeln!(w, "![root locus of the servo condition](locus.png)\n");
    }

    let _ = writeln!(w, "## Figures\n");
    let mut figs: Vec<(String, String)> = Vec::new();
    let traces = base;
    for (stem, fig) in study::figures(s, &traces) {
        figs.push((format!("{stem}.png"), fig.title.clone()));
        let path = dir.join(format!("{stem}.png"));
        let tmp = crate::export::plots::render_staged(&fig, &path, Format::Png).map_err(AppError::Io)?;
        batch.stage_written(tmp, &path);
    }
    let traces = paper_traces;
    for (stem, fig) in study::figures(&paper, &traces) {
        let name = format!("paper-{stem}.png");
        figs.push((name.clone(), format!("{} (the paper's tables)", fig.title)));
        let path = dir.join(&name);
        let tmp = crate::export::plots::render_staged(&fig, &path, Format::Png).map_err(AppError::Io)?;
        batch.stage_written(tmp, &path);
    }
    for (file, title) in &figs {
        let _ = writeln!(w, "### {title}\n\n![{title}]({file})\n");
    }
    batch.stage(&target, |out| out.write_all(md.as_bytes()))?;
    Ok(batch.commit()?)
}
