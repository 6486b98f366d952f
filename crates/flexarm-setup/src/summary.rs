//! A run's summary (`summary.json`): per condition its modes, the joints'
//! peaks, spectra and settling, the controller's metrics, the residual
//! vibration after the moves and the warnings the run found about its own
//! accuracy. The binary writes it beside the data files; the Python
//! extension gives it as a run's `summary`. Both build it here, so they
//! carry the same fields and the same warnings.

use flexarm_core::analysis::{JointSummary, Residual, Summarizer};
use flexarm_core::control::closed::Metrics;
use flexarm_core::modal::Mode;
use flexarm_core::model::BoundaryCondition;
use flexarm_core::nonlinear::{StepCount, FRAMES_BUDGET};
use flexarm_core::scenario::Scenario;
use flexarm_core::study::Solved;
use serde::Serialize;

/// The whole run's summary: the scenario and one entry per condition run.
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// The scenario's name.
    pub scenario: String,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Sample interval, s.
    pub sample_interval_s: f64,
    /// Each condition run (`None`: not run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pinned_free: Option<BcSummary>,
    /// See `pinned_free`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clamped_free: Option<BcSummary>,
    /// See `pinned_free`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub servo: Option<BcSummary>,
}

impl RunSummary {
    /// Of scenario `s`, no condition yet.
    pub fn new(s: &Scenario) -> RunSummary {
        RunSummary {
            scenario: s.name.clone(),
            duration_s: s.duration,
            sample_interval_s: s.sample_interval,
            pinned_free: None,
            clamped_free: None,
            servo: None,
        }
    }

    /// Sets condition `bc`'s entry.
    pub fn set(&mut self, bc: BoundaryCondition, summary: BcSummary) {
        let slot = match bc {
            BoundaryCondition::PinnedFree => &mut self.pinned_free,
            BoundaryCondition::ClampedFree => &mut self.clamped_free,
            BoundaryCondition::Servo => &mut self.servo,
        };
        *slot = Some(summary);
    }
}

/// One condition's summary.
#[derive(Debug, Clone, Serialize)]
pub struct BcSummary {
    /// The model's modes.
    pub modes: Vec<Mode>,
    /// Per joint: peaks, spectra, decay and settling.
    pub joints: Vec<JointSummary>,
    /// The steps of a model integrated step by step (the nonlinear one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub integration: Option<StepCount>,
    /// The controller in the loop: its stability and its torques.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control: Option<Metrics>,
    /// The vibration left after the commanded moves (shaped or not).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual: Option<Residual>,
    /// What the run found about its own accuracy and its loop (the binary
    /// also says them on stderr).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl BcSummary {
    /// Condition `bc`'s summary from what its run measured; the warnings
    /// are derived here.
    pub fn new(
        bc: BoundaryCondition,
        modes: Vec<Mode>,
        joints: Vec<JointSummary>,
        integration: Option<StepCount>,
        control: Option<Metrics>,
        residual: Option<Residual>,
    ) -> BcSummary {
        let mut warnings = integration_warnings(bc, integration.as_ref());
        warnings.extend(control.as_ref().and_then(|m| loop_warning(bc, m)));
        BcSummary {
            modes,
            joints,
            integration,
            control,
            residual,
            warnings,
        }
    }

    /// The summary of a whole run held in memory ([`flexarm_core::study::solve`]).
    pub fn of_solved(s: &Scenario, solved: &Solved) -> BcSummary {
        let joints = solved.response.joints();
        let mut summarizer = Summarizer::new(joints, solved.response.len(), s.sample_interval);
        summarizer.push(&solved.response);
        BcSummary::new(
            solved.bc,
            solved.modes.clone(),
            summarizer.finish(),
            solved.integration,
            solved.control.clone(),
            solved.residual.clone(),
        )
    }
}

/// The warning of a closed loop that is not stable: the run is what the
/// controller does, not a regulated arm.
fn loop_warning(bc: BoundaryCondition, m: &Metrics) -> Option<String> {
    let rho = m.spectral_radius?;
    (m.stability != "stable").then(|| {
        format!(
            "{}: the closed loop is {} (spectral radius {rho:.9} at {} Hz): the run is what the \
             controller does, not a regulated arm",
            bc.name(),
            m.stability,
            m.rate_hz
        )
    })
}

/// The warnings of a run's integration: frames too few for the
/// deflection reached (docs/physics.md §8).
pub fn integration_warnings(bc: BoundaryCondition, count: Option<&StepCount>) -> Vec<String> {
    let Some(c) = count else {
        return Vec::new();
    };
    let Some(frames) = c.frames_advice() else {
        return Vec::new();
    };
    let have = if c.frames_per_link == 1 {
        "one floating frame per link costs".to_string()
    } else {
        format!("{} floating frames per link cost", c.frames_per_link)
    };
    let advice = if frames > c.frames_per_link {
        format!(
            "set solver.frames_per_link = {frames} (at most each link's element count) to hold it within {} %",
            FRAMES_BUDGET * 100.0
        )
    } else {
        "no frame count holds it within 0.2 %".to_string()
    };
    vec![format!(
        "{}: the tip deflection reached {:.1} % of the link length, where {have} about {:.2} % of the peak \
         (docs/physics.md §8): {advice}",
        bc.name(),
        c.peak_deflection_ratio * 100.0,
        c.frames_error_estimate * 100.0,
    )]
}
