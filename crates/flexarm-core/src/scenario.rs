//! A validated scenario: which model, which arm, how it is set in motion,
//! how long and how finely it is sampled. The app builds one from a file
//! and flags; a program using the core alone builds one directly.

use crate::control::shaper::Kind as ShaperKind;
use crate::model::{Arm, Damping, Joint, Link, Payload, Section, Structural};
use crate::nonlinear::{Move, Options};
use crate::paper_modal::ModalTerm;
use crate::sim::Excitation;

/// Largest number of samples one run may produce (memory bound: about
/// 250 bytes per sample per boundary condition in the dashboard and the
/// exported columns).
pub const MAX_SAMPLES: f64 = 2e7;

/// Documented defaults of every scenario key (README "Scenario files").
pub mod defaults {
    /// Link length, m.
    pub const LENGTH: f64 = 0.5;
    /// Hermite elements per link.
    pub const ELEMENTS: usize = 8;
    /// Young's modulus, Pa (steel).
    pub const YOUNGS_MODULUS: f64 = 200e9;
    /// Density, kg/m^3 (steel).
    pub const DENSITY: f64 = 7850.0;
    /// Section width, m.
    pub const WIDTH: f64 = 0.02;
    /// Section thickness, m.
    pub const THICKNESS: f64 = 0.001;
    /// Modal damping ratio of every flexible mode.
    pub const DAMPING_RATIO: f64 = 0.01;
    /// Tip deflection of the `tip-deflection` excitation (and of a kick when
    /// the scenario's excitation has none), m.
    pub const AMPLITUDE: f64 = 0.01;
    /// Duration of a torque pulse, s.
    pub const PULSE_DURATION: f64 = 0.05;
    /// Simulated time, s.
    pub const DURATION: f64 = 10.0;
    /// Sample interval, s.
    pub const SAMPLE_INTERVAL: f64 = 0.001;
}

/// Which model a scenario runs, with what only that model needs.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelKind {
    /// The finite element arm, small motion about the straight pose (default).
    Linear,
    /// The paper's Tables 1-2 as `A exp(-eta t) cos(omega t)` per mode.
    Modal {
        /// Table rows of the pinned-free condition, mode `i` drawn as joint `i`.
        pinned_free: Vec<ModalTerm>,
        /// Table rows of the clamped-free condition.
        clamped_free: Vec<ModalTerm>,
    },
    /// The large-motion floating-frame model: joint servos and commanded
    /// moves ([`Scenario::moves`]).
    Nonlinear {
        /// Servo gains and model switches.
        options: Options,
    },
}

/// How the models are solved (`[solver]`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Solver {
    /// The linear model's time response keeps the natural modes up to this
    /// frequency, Hz, and the static correction of the others; `None`:
    /// [`crate::modal::default_cutoff_hz`] of the sample interval;
    /// infinity: every mode.
    pub max_frequency_hz: Option<f64>,
    /// The nonlinear model's step: spectral radius at infinity of the
    /// generalized-alpha method, `0..=1`; `None`:
    /// [`crate::nonlinear::DEFAULT_SPECTRAL_RADIUS`]. The linear model
    /// propagates exactly and has no use for it.
    pub spectral_radius: Option<f64>,
    /// The nonlinear model's floating frames per link,
    /// `1..=`[`crate::nonlinear::MAX_FRAMES_PER_LINK`]; `None`: 1.
    pub frames_per_link: Option<usize>,
}

impl Solver {
    /// The cutoff in effect at sample interval `dt`, Hz.
    pub fn cutoff_hz(&self, dt: f64) -> f64 {
        self.max_frequency_hz
            .unwrap_or_else(|| crate::modal::default_cutoff_hz(dt))
    }

    /// The frames per link in effect.
    pub fn frames_per_link(&self) -> usize {
        self.frames_per_link.unwrap_or(1)
    }

    /// The spectral radius in effect.
    pub fn spectral_radius(&self) -> f64 {
        self.spectral_radius
            .unwrap_or(crate::nonlinear::DEFAULT_SPECTRAL_RADIUS)
    }
}

/// Input shaping of the commanded moves: a shaper of `kind` for the
/// lowest `modes` oscillating modes of the condition's linear model
/// ([`crate::control::shaper::Shaper::for_modes`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shaping {
    /// ZV, ZVD or EI.
    pub kind: ShaperKind,
    /// How many of the lowest oscillating modes it shapes (convolved).
    pub modes: usize,
    /// The EI shaper's tolerated residual `V` at its design frequency.
    pub tolerance: f64,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Its title.
    pub name: String,
    /// Which model runs it.
    pub model: ModelKind,
    /// The arm.
    pub arm: Arm,
    /// How the arm is set in motion at `t = 0`.
    pub excitation: Excitation,
    /// Simulated time, s.
    pub duration: f64,
    /// Sample interval, s.
    pub sample_interval: f64,
    /// How the models are solved.
    pub solver: Solver,
    /// Commanded rest-to-rest moves of the joints' servos (`[[move]]`):
    /// the nonlinear model's pinned-free joints and the linear model's
    /// servo condition follow them.
    pub moves: Vec<Move>,
    /// Input shaping of the moves (`[shaper]`), designed per condition on
    /// its linear model's modes when the engine is built.
    pub shaping: Option<Shaping>,
    /// Input torques (`[[input]]`), added to the excitation's and a
    /// controller's.
    pub inputs: Vec<crate::input::Input>,
    /// A controller in the loop (`[control]`), if any.
    pub control: Option<crate::control::closed::Spec>,
    /// Where it came from (a file path, the built-in default, ...), for messages.
    pub source: String,
}

impl Scenario {
    /// Samples in a run, including `t = 0`: every `k dt` up to the
    /// duration, never past it (a sample interval that does not divide
    /// the duration ends at the last whole interval; 1e-9 of slack so that
    /// `0.3 / 0.1` counts three intervals).
    pub fn samples(&self) -> usize {
        let intervals = self.duration / self.sample_interval;
        (intervals * (1.0 + 1e-9)).floor() as usize + 1
    }

    /// The same scenario on another arm.
    #[must_use]
    pub fn with_arm(&self, arm: Arm) -> Scenario {
        Scenario { arm, ..self.clone() }
    }

    /// The three-link lab arm of the app's built-in default scenario
    /// (`configs/default.toml`, whose comments explain the numbers; a test
    /// of the app keeps the two equal), released from a 20 mm tip
    /// deflection and run for 10 s at 1 ms.
    pub fn lab() -> Scenario {
        let section = |e: f64, rho: f64, b: f64, t: f64| Section::rectangular(e, rho, b, t);
        let link = |length: f64, section: Section| Link {
            length,
            elements: defaults::ELEMENTS,
            section,
        };
        let joint = |mass: f64| Joint {
            gear_ratio: 70.0,
            motor_inertia: 3.9e-7,
            gear_inertia: 1e-5,
            hub_inertia: 2e-4,
            motor_damping: 1e-6,
            shaft_damping: 4e-3,
            mass,
            servo: crate::model::Servo::default(),
        };
        let arm = Arm::new(
            vec![
                link(0.40, section(69e9, 2700.0, 0.030, 0.004)),
                link(0.35, section(69e9, 2700.0, 0.025, 0.003)),
                link(0.30, section(200e9, 7850.0, 0.020, 0.0012)),
            ],
            vec![joint(0.0), joint(0.25), joint(0.12)],
            Payload {
                enabled: true,
                mass: 0.05,
                inertia: 1e-5,
            },
            Damping {
                enabled: true,
                structural: Structural::ModalRatio(0.01),
            },
        )
        .expect("the lab arm is valid");
        Scenario {
            name: "three-link lab arm".into(),
            model: ModelKind::Linear,
            arm,
            excitation: Excitation::TipDeflection { amplitude: 0.02 },
            duration: defaults::DURATION,
            sample_interval: defaults::SAMPLE_INTERVAL,
            solver: Solver::default(),
            moves: Vec::new(),
            shaping: None,
            inputs: Vec::new(),
            control: None,
            source: "<built-in default scenario>".into(),
        }
    }
}

#[cfg(test)]
#[test]
fn a_run_never_passes_its_duration() {
    let mut s = Scenario::lab();
    for (duration, dt, want) in [
        (1.0, 0.6, 2),
        (10.0, 1e-3, 10_001),
        (0.3, 0.1, 4),
        (1.0, 0.3, 4),
        (2.0, 2.0, 2),
    ] {
        s.duration = duration;
        s.sample_interval = dt;
        assert_eq!(s.samples(), want, "{duration} / {dt}");
        assert!((s.samples() - 1) as f64 * dt <= duration * (1.0 + 1e-9));
    }
}
