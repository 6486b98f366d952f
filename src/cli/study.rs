//! The paper's figure set (and the mesh convergence) of a solved scenario.

use crate::error::ModelError;
use crate::export::plots::{Figure, Series};
use crate::model::{Arm, BoundaryCondition};
use crate::scenario::Scenario;
use crate::sim::{Derivative, Quantity, Response};
pub use crate::study::{solve, solve_with, Solved};
use crate::{signal, study};

/// Display unit of a displacement: (label, scale from the model's unit).
fn unit(solved: &[Solved]) -> (&'static str, f64) {
    if solved.iter().all(|sv| sv.si_units) {
        ("mm", 1e3)
    } else {
        ("paper units", 1.0)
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
    let (u, scale) = unit(solved);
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
                color: usize::from(dashed(sv.bc)),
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
            color: usize::from(dashed(sv.bc)),
            dashed: dashed(sv.bc),
        });
    }
    out.push(("fig7-phase-joint1".to_string(), f7));

    let mut f8 = Figure::new(
        "Amplitude spectrum of joint 1 (paper Fig. 8)",
        "frequency [Hz]",
        &format!("amplitude of y1 [{u}]"),
    );
    for sv in solved {
        let x = sv
            .response
            .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
        if let Ok(spec) = signal::amplitude_spectrum(x, s.sample_interval) {
            let f_max = signal::display_band_hz(
                solved.iter().map(|sv| &sv.modes[..]),
                spec.resolution_hz,
                s.sample_interval,
            );
            f8.series.push(Series {
                label: sv.bc.to_string(),
                points: spec
                    .frequency_hz
                    .iter()
                    .zip(&spec.amplitude)
                    .filter(|(f, _)| **f <= f_max)
                    .map(|(f, a)| (*f, a * scale))
                    .collect(),
                color: usize::from(dashed(sv.bc)),
                dashed: dashed(sv.bc),
            });
            for p in spec
                .peaks(signal::LABELLED_PEAKS, signal::LABEL_FLOOR)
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

    // Models whose modes come from the mesh: their shapes and the mesh
    // convergence.
    if solved.iter().any(|sv| !sv.shapes.is_empty()) {
        let mut fm = Figure::new(
            "First flexible mode shapes",
            "position along the arm x [m]",
            "normalised displacement",
        );
        for sv in solved {
            for (k, shape) in sv.shapes.iter().enumerate() {
                fm.series.push(Series {
                    label: format!("{} mode {} ({:.2} Hz)", sv.bc, k + 1, shape.frequency_hz),
                    points: shape.points.clone(),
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

/// Relative frequency error of the first three flexible modes against
/// elements per link, both conditions (log-log).
pub fn convergence_figure(arm: &Arm) -> Result<Figure, ModelError> {
    let mut f = Figure::new(
        &format!(
            "Convergence: frequency error against elements per link (reference: {})",
            study::convergence_reference()
        ),
        "elements per link",
        "relative error of the natural frequency",
    );
    f.log_log = true;
    for c in study::convergence(arm)? {
        f.series.push(Series {
            label: format!("{} mode {}", c.bc, c.mode + 1),
            points: c.points,
            color: c.mode,
            dashed: dashed(c.bc),
        });
    }
    Ok(f)
}
