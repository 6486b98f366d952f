//! The paper's figure set (and the mesh convergence) of a solved scenario.

use crate::error::ModelError;
use crate::export::plots::{Figure, Series};
use crate::model::{Arm, BoundaryCondition};
use crate::scenario::Scenario;
use crate::sim::{Derivative, Quantity, Response};
pub use crate::study::{solve, solve_with, Solved, Summarised};
use crate::{signal, study};

/// Points kept per curve of a figure (at most, about).
pub const FIGURE_POINTS: usize = 4000;

/// What the figures need of one solved condition, gathered as the run is
/// computed: every `stride`-th sample of each joint's `y` (position,
/// velocity, acceleration) and the spectrum of joint 1's `y`.
pub struct Traces {
    /// The condition.
    pub bc: BoundaryCondition,
    /// Its modes.
    pub modes: Vec<crate::modal::Mode>,
    /// Its first flexible mode shapes (empty for a model without them).
    pub shapes: Vec<crate::engine::ModeShape>,
    /// Whether lengths are in m.
    pub si_units: bool,
    stride: usize,
    t: Vec<f64>,
    /// Per joint: `y`, `y'`, `y''` at the kept samples.
    y: Vec<[Vec<f64>; 3]>,
    spectrum: Option<signal::Spectrum>,
}

impl Traces {
    /// Empty traces of a run of `samples` samples of `engine`.
    pub fn new(engine: &dyn crate::engine::Engine, samples: usize) -> Traces {
        let (modes, shapes) = (engine.modes().to_vec(), engine.mode_shapes().to_vec());
        Traces::empty(
            engine.bc(),
            modes,
            shapes,
            engine.si_units(),
            engine.joints(),
            samples,
        )
    }

    fn empty(
        bc: BoundaryCondition,
        modes: Vec<crate::modal::Mode>,
        shapes: Vec<crate::engine::ModeShape>,
        si_units: bool,
        joints: usize,
        samples: usize,
    ) -> Traces {
        Traces {
            bc,
            modes,
            shapes,
            si_units,
            stride: (samples / FIGURE_POINTS).max(1),
            t: Vec::new(),
            y: (0..joints).map(|_| Default::default()).collect(),
            spectrum: None,
        }
    }

    /// Takes the samples of `r`, the first of which is sample `first` of the run.
    pub fn push(&mut self, r: &Response, first: usize) {
        let skip = (self.stride - first % self.stride) % self.stride;
        self.t.extend(r.time.iter().skip(skip).step_by(self.stride));
        for (j, y) in self.y.iter_mut().enumerate() {
            for (d, kept) in Derivative::ALL.iter().zip(y.iter_mut()) {
                let x = r.signal(j, Quantity::AbsoluteDisplacement, *d);
                kept.extend(x.iter().skip(skip).step_by(self.stride));
            }
        }
    }

    /// The spectrum of joint 1's `y` over the run.
    pub fn set_spectrum(&mut self, spectrum: Option<signal::Spectrum>) {
        self.spectrum = spectrum;
    }

    /// The conditions `bcs` of `s` run to the end on their own threads,
    /// each summarised and traced as its chunks come (memory that does not
    /// grow with the run: [`study::summarise`]).
    pub fn summarise(
        s: &Scenario,
        bcs: &[BoundaryCondition],
    ) -> Result<Vec<(study::Summarised, Traces)>, ModelError> {
        let never = std::sync::atomic::AtomicBool::new(false);
        let one = |bc: BoundaryCondition| {
            let total = s.samples();
            let mut traces: Option<Traces> = None;
            let sv = study::summarise(s, bc, &never, &mut |chunk, first| {
                traces
                    .get_or_insert_with(|| {
                        Traces::empty(bc, Vec::new(), Vec::new(), false, chunk.joints(), total)
                    })
                    .push(chunk, first);
            })?;
            let mut t = traces.unwrap_or_else(|| Traces::empty(bc, Vec::new(), Vec::new(), false, 0, total));
            t.modes.clone_from(&sv.modes);
            t.shapes.clone_from(&sv.shapes);
            t.si_units = sv.si_units;
            t.set_spectrum(sv.summary.y_spectrum(0));
            Ok((sv, t))
        };
        std::thread::scope(|scope| {
            let one = &one;
            let jobs: Vec<_> = bcs.iter().map(|&bc| scope.spawn(move || one(bc))).collect();
            jobs.into_iter()
                .map(|j| {
                    j.join()
                        .unwrap_or(Err(ModelError::Unsupported("a solver thread panicked")))
                })
                .collect()
        })
    }

    fn series(&self, joint: usize, d: Derivative, scale: f64) -> Vec<(f64, f64)> {
        self.t
            .iter()
            .zip(&self.y[joint][d as usize])
            .map(|(t, v)| (*t, v * scale))
            .collect()
    }
}

/// Display unit of a displacement: (label, scale from the model's unit).
fn unit(traces: &[Traces]) -> (&'static str, f64) {
    if traces.iter().all(|sv| sv.si_units) {
        ("mm", 1e3)
    } else {
        ("paper units", 1.0)
    }
}

fn dashed(bc: BoundaryCondition) -> bool {
    bc == BoundaryCondition::ClampedFree
}

/// The paper's Figs. 4-8 for the solved conditions, plus mode shapes and
/// convergence for the finite element model: `(file stem, figure)`.
pub fn figures(s: &Scenario, solved: &[Traces]) -> Vec<(String, Figure)> {
    let (u, scale) = unit(solved);
    let mut out = Vec::new();

    let mut f4 = Figure::new(
        "Displacement of every joint (paper Fig. 4)",
        "t [s]",
        &format!("tip displacement y [{u}]"),
    );
    for sv in solved {
        for j in 0..sv.y.len() {
            f4.series.push(Series {
                label: format!("joint {} {}", j + 1, sv.bc),
                points: sv.series(j, Derivative::Position, scale),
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
                points: sv.series(0, d, scale),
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
        let (x, v) = (&sv.y[0][0], &sv.y[0][1]);
        f7.series.push(Series {
            label: sv.bc.to_string(),
            points: x.iter().zip(v).map(|(a, b)| (a * scale, b * scale)).collect(),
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
        if let Some(spec) = &sv.spectrum {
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
