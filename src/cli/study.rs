//! The study: solving a scenario (finite element or the paper's modal
//! model), the paper's figure set, convergence, and the comparison report.

use crate::config::{ModelKind, Scenario};
use crate::error::ModelError;
use crate::export::plots::{Figure, Series};
use crate::modal::{modal_basis, Mode};
use crate::model::{second_order, Arm, BoundaryCondition, Link};
use crate::nonlinear::NonlinearSim;
use crate::sim::{Derivative, Quantity, Response, Simulator};
use crate::{paper_modal, signal};

/// One boundary condition solved.
pub struct Solved {
    pub bc: BoundaryCondition,
    pub modes: Vec<Mode>,
    pub response: Response,
    /// First flexible mode shapes `(Hz, [(x m, normalised y)])` (FEM only).
    pub shapes: Vec<(f64, Vec<(f64, f64)>)>,
}

/// Runs `bcs` of `s` (in parallel for the finite element model).
pub fn solve(s: &Scenario, bcs: &[BoundaryCondition]) -> Result<Vec<Solved>, ModelError> {
    solve_with(s, bcs, true)
}

/// The nonlinear simulation of `bc` for a `model = "nonlinear"` scenario.
pub fn nonlinear_sim(s: &Scenario, bc: BoundaryCondition) -> Option<Result<NonlinearSim, ModelError>> {
    match &s.model {
        ModelKind::Nonlinear { options, moves } => Some(NonlinearSim::new(
            &s.arm,
            bc,
            options,
            moves,
            s.excitation,
            s.sample_interval,
        )),
        _ => None,
    }
}

fn solve_one(s: &Scenario, bc: BoundaryCondition) -> Result<Solved, ModelError> {
    if let Some(sim) = nonlinear_sim(s, bc) {
        let sim = sim?;
        return Ok(Solved {
            bc,
            modes: sim.modes()?,
            response: sim.run(s.samples())?,
            shapes: Vec::new(),
        });
    }
    let sim = Simulator::new(&s.arm, bc, s.sample_interval)?;
    let response = sim.run(&s.excitation, s.samples())?;
    Ok(Solved {
        bc,
        modes: sim.modes(),
        response,
        shapes: crate::tui::app::mode_shapes(&sim, 3),
    })
}

/// As [`solve`]; `parallel` runs the conditions on two threads (off when
/// the caller already runs cases in parallel).
pub fn solve_with(
    s: &Scenario,
    bcs: &[BoundaryCondition],
    parallel: bool,
) -> Result<Vec<Solved>, ModelError> {
    let samples = s.samples();
    if !parallel && matches!(s.model, ModelKind::Linear | ModelKind::Nonlinear { .. }) {
        return bcs.iter().map(|&bc| solve_one(s, bc)).collect();
    }
    match &s.model {
        ModelKind::Modal {
            pinned_free,
            clamped_free,
        } => Ok(bcs
            .iter()
            .map(|&bc| {
                let terms = match bc {
                    BoundaryCondition::PinnedFree => pinned_free,
                    BoundaryCondition::ClampedFree => clamped_free,
                };
                Solved {
                    bc,
                    modes: terms.iter().map(|t| t.mode()).collect(),
                    response: paper_modal::response(bc, terms, s.sample_interval, samples),
                    shapes: Vec::new(),
                }
            })
            .collect()),
        ModelKind::Linear | ModelKind::Nonlinear { .. } => std::thread::scope(|scope| {
            let handles: Vec<_> = bcs
                .iter()
                .map(|&bc| scope.spawn(move || solve_one(s, bc)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("solver thread"))
                .collect()
        }),
    }
}

/// Display unit of a displacement: (label, scale from the model's unit).
fn unit(s: &Scenario) -> (&'static str, f64) {
    match s.model {
        ModelKind::Linear | ModelKind::Nonlinear { .. } => ("mm", 1e3),
        ModelKind::Modal { .. } => ("paper units", 1.0),
    }
}

fn series(r: &Response, joint: usize, d: Derivative, scale: f64, stride: usize) -> Vec<(f64, f64)> {
    let x = r.signal(joint, Quantity::AbsoluteDisplacement, d);
    r.time
        .iter()
        .zip(x)
        .step_by(stride)
        .map(|(t, v)| (*t, v * scale))
        .collect()
}

fn dashed(bc: BoundaryCondition) -> bool {
    bc == BoundaryCondition::ClampedFree
}

/// The paper's Figs. 4-8 for the solved conditions, plus mode shapes and
/// convergence for the finite element model: `(file stem, figure)`.
pub fn figures(s: &Scenario, solved: &[Solved]) -> Vec<(String, Figure)> {
    let (u, scale) = unit(s);
    let n = solved.first().map_or(0, |x| x.response.len());
    let stride = (n / 4000).max(1);
    let mut out = Vec::new();

    let mut f4 = Figure::new(
        "Displacement of every joint (paper Fig. 4)",
        "t [s]",
        &format!("tip displacement y [{u}]"),
    );
    for sv in solved {
        for j in 0..sv.response.joints() {
            f4.series.push(Series {
                label: format!("joint {} {}", j + 1, sv.bc),
                points: series(&sv.response, j, Derivative::Position, scale, stride),
                color: j,
                dashed: dashed(sv.bc),
            });
        }
    }
    out.push(("fig4-displacement".to_string(), f4));

    for (stem, title, d, label) in [
        (
            "fig5-velocity-joint1",
            "Velocity of joint 1 (paper Fig. 5)",
            Derivative::Velocity,
            format!("dy1/dt [{u}/s]"),
        ),
        (
            "fig6-acceleration-joint1",
            "Acceleration of joint 1 (paper Fig. 6)",
            Derivative::Acceleration,
            format!("d2y1/dt2 [{u}/s^2]"),
        ),
    ] {
        let mut f = Figure::new(title, "t [s]", &label);
        for sv in solved {
            f.series.push(Series {
                label: sv.bc.to_string(),
                points: series(&sv.response, 0, d, scale, stride),
                color: if dashed(sv.bc) { 1 } else { 0 },
                dashed: dashed(sv.bc),
            });
        }
        out.push((stem.to_string(), f));
    }

    let mut f7 = Figure::new(
        "Phase portrait of joint 1 (paper Fig. 7)",
        &format!("y1 [{u}]"),
        &format!("dy1/dt [{u}/s]"),
    );
    for sv in solved {
        let x = sv
            .response
            .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
        let v = sv
            .response
            .signal(0, Quantity::AbsoluteDisplacement, Derivative::Velocity);
        f7.series.push(Series {
            label: sv.bc.to_string(),
            points: x
                .iter()
                .zip(v)
                .step_by(stride)
                .map(|(a, b)| (a * scale, b * scale))
                .collect(),
            color: if dashed(sv.bc) { 1 } else { 0 },
            dashed: dashed(sv.bc),
        });
    }
    out.push(("fig7-phase-joint1".to_string(), f7));

    let mut f8 = Figure::new(
        "Amplitude spectrum of joint 1 (paper Fig. 8)",
        "frequency [Hz]",
        &format!("amplitude of y1 [{u}]"),
    );
    let f_top = solved
        .iter()
        .flat_map(|sv| {
            sv.modes
                .iter()
                .filter(|m| !m.rigid)
                .take(3)
                .map(|m| m.frequency_hz)
        })
        .fold(0.0, f64::max)
        * 1.5;
    for sv in solved {
        let x = sv
            .response
            .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
        if let Ok(spec) = signal::amplitude_spectrum(x, s.sample_interval) {
            let f_max = f_top.max(5.0 * spec.resolution_hz);
            f8.series.push(Series {
                label: sv.bc.to_string(),
                points: spec
                    .frequency_hz
                    .iter()
                    .zip(&spec.amplitude)
                    .filter(|(f, _)| **f <= f_max)
                    .map(|(f, a)| (*f, a * scale))
                    .collect(),
                color: if dashed(sv.bc) { 1 } else { 0 },
                dashed: dashed(sv.bc),
            });
            for p in spec
                .peaks(3, 0.05)
                .into_iter()
                .filter(|p| p.frequency_hz <= f_max)
            {
                f8.labels.push((
                    p.frequency_hz,
                    p.amplitude * scale,
                    format!("{:.2} Hz", p.frequency_hz),
                ));
            }
        }
    }
    out.push(("fig8-spectrum-joint1".to_string(), f8));

    if matches!(s.model, ModelKind::Linear) {
        let mut fm = Figure::new(
            "First flexible mode shapes",
            "position along the arm x [m]",
            "normalised displacement",
        );
        for sv in solved {
            for (k, (hz, pts)) in sv.shapes.iter().enumerate() {
                fm.series.push(Series {
                    label: format!("{} mode {} ({hz:.2} Hz)", sv.bc, k + 1),
                    points: pts.clone(),
                    color: k,
                    dashed: dashed(sv.bc),
                });
            }
        }
        out.push(("mode-shapes".to_string(), fm));
        if let Ok(fc) = convergence_figure(&s.arm) {
            out.push(("convergence".to_string(), fc));
        }
    }
    out
}

/// Elements per link used for the convergence study; the reference is the
/// finest mesh of the list times two.
pub const CONVERGENCE_ELEMENTS: [usize; 7] = [1, 2, 3, 4, 6, 8, 16];

fn with_elements(arm: &Arm, n: usize) -> Result<Arm, ModelError> {
    let links: Vec<Link> = arm.links().iter().map(|l| Link { elements: n, ..*l }).collect();
    Arm::new(links, arm.joints().to_vec(), arm.payload, arm.damping)
}

/// First three flexible frequencies of `bc` at `n` elements per link.
fn flexible(arm: &Arm, n: usize, bc: BoundaryCondition) -> Result<Vec<f64>, ModelError> {
    let b = modal_basis(&second_order(&with_elements(arm, n)?, bc))?;
    Ok(b.omega[b.rigid..].iter().take(3).copied().collect())
}

/// Relative frequency error of the first three flexible modes against
/// elements per link, both conditions (log-log).
pub fn convergence_figure(arm: &Arm) -> Result<Figure, ModelError> {
    let reference = 2 * CONVERGENCE_ELEMENTS[CONVERGENCE_ELEMENTS.len() - 1];
    let mut f = Figure::new(
        &format!("Convergence: frequency error against elements per link (reference: {reference})"),
        "elements per link",
        "relative error of the natural frequency",
    );
    f.log_log = true;
    for bc in BoundaryCondition::BOTH {
        let exact = flexible(arm, reference, bc)?;
        let mut per_mode: Vec<Vec<(f64, f64)>> = vec![Vec::new(); exact.len()];
        for n in CONVERGENCE_ELEMENTS {
            let w = flexible(arm, n, bc)?;
            for (k, (a, e)) in w.iter().zip(&exact).enumerate() {
                per_mode[k].push((n as f64, (a / e - 1.0).abs()));
            }
        }
        for (k, pts) in per_mode.into_iter().enumerate() {
            f.series.push(Series {
                label: format!("{bc} mode {}", k + 1),
                points: pts,
                color: k,
                dashed: dashed(bc),
            });
        }
    }
    Ok(f)
}
