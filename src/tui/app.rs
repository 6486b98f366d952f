//! Dashboard state. Keys become [`Action`]s, [`App::apply`] changes the
//! state, [`App::advance`] moves the simulation clock; rendering
//! (`ui.rs`) only reads.

use nalgebra::DVector;

use crate::config::{ModelKind, Scenario};
use crate::modal::Mode;
use crate::model::{Arm, BoundaryCondition, Damping, Payload, Structural};
use crate::nonlinear::{NonlinearSim, State};
use crate::paper_modal::ModalTerm;
use crate::signal::{self, Peak};
use crate::sim::{Derivative, Excitation, Quantity, Response, Simulator, Stepper};

use super::keys::{Action, Binding};
use super::theme::Theme;

/// Simulation speeds (multiples of real time) for `<` and `>`.
pub const SPEEDS: [f64; 9] = [0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 10.0, 25.0];
/// Samples used for the live spectrum (at most).
pub const SPECTRUM_SAMPLES: usize = 4096;
/// Seconds of trail in the phase portrait.
pub const PHASE_TRAIL_S: f64 = 2.0;
/// Most simulated samples per frame (a stalled frame does not spiral).
pub const MAX_SAMPLES_PER_FRAME: usize = 50_000;
/// Spectra and the arm magnification are refreshed this often (simulated
/// seconds) while running, and at once after any user action.
pub const DERIVED_REFRESH_S: f64 = 0.25;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    Live,
    ModeShapes,
}

/// Where a panel's samples come from.
pub enum Source {
    /// The finite element model, stepped exactly.
    Fem { sim: Box<Simulator>, stepper: Stepper },
    /// The large-motion floating-frame model, stepped implicitly.
    Nonlinear {
        sim: Box<NonlinearSim>,
        state: Box<State>,
    },
    /// The paper's tables (physics.md §5): closed-form curves that restart
    /// at sample `origin` (a kick restarts them).
    Modal {
        bc: BoundaryCondition,
        terms: Vec<ModalTerm>,
        dt: f64,
        origin: u64,
        next: u64,
    },
}

/// One boundary condition's live simulation.
pub struct Panel {
    pub source: Source,
    /// The last `window` seconds of every output.
    pub history: Response,
    pub modes: Vec<Mode>,
    /// Set when the simulation produced a non-finite value; it then stops.
    pub diverged: Option<String>,
    /// Absolute displacement at the nodes now, `(x, y)` in m.
    pub shape: Vec<(f64, f64)>,
    /// Live spectrum of the selected joint's quantity: `(Hz, amplitude)`.
    pub spectrum: Vec<(f64, f64)>,
    pub peaks: Vec<Peak>,
    /// First flexible mode shapes, normalised to a peak of 1: `(x, y)`.
    pub mode_shapes: Vec<(f64, Vec<(f64, f64)>)>,
    /// Nonlinear model: `shape` holds the nodes in the plane `(x, z)` at
    /// true scale, and these are the joints among them.
    pub planar_joints: Option<Vec<usize>>,
}

impl Panel {
    fn new(arm: &Arm, bc: BoundaryCondition, s: &Scenario, window: usize) -> Result<Panel, String> {
        let (source, joints, modes, shapes) = match &s.model {
            ModelKind::Modal {
                pinned_free,
                clamped_free,
            } => {
                let terms = match bc {
                    BoundaryCondition::PinnedFree => pinned_free.clone(),
                    BoundaryCondition::ClampedFree => clamped_free.clone(),
                };
                let modes = terms.iter().map(|t| t.mode()).collect();
                let k = terms.len();
                (
                    Source::Modal {
                        bc,
                        terms,
                        dt: s.sample_interval,
                        origin: 0,
                        next: 0,
                    },
                    k,
                    modes,
                    Vec::new(),
                )
            }
            ModelKind::Nonlinear { options, moves } => {
                let sim = NonlinearSim::new(arm, bc, options, moves, s.excitation, s.sample_interval)
                    .map_err(|e| e.to_string())?;
                let state = sim.initial_state().map_err(|e| e.to_string())?;
                let modes = sim.modes().map_err(|e| e.to_string())?;
                let k = sim.joints();
                (
                    Source::Nonlinear {
                        sim: Box::new(sim),
                        state: Box::new(state),
                    },
                    k,
                    modes,
                    Vec::new(),
                )
            }
            ModelKind::Linear => {
                let sim = Simulator::new(arm, bc, s.sample_interval).map_err(|e| e.to_string())?;
                let stepper = sim.start(&s.excitation).map_err(|e| e.to_string())?;
                let (k, modes, shapes) = (sim.joints(), sim.modes(), mode_shapes(&sim, 3));
                (
                    Source::Fem {
                        sim: Box::new(sim),
                        stepper,
                    },
                    k,
                    modes,
                    shapes,
                )
            }
        };
        let mut history = Response::new(bc, joints, window + window / 8);
        if let Source::Nonlinear { sim, state } = &source {
            history = sim.response(window + window / 8);
            sim.record(state, &mut history);
        }
        let mut p = Panel {
            planar_joints: None,
            history,
            modes,
            mode_shapes: shapes,
            source,
            diverged: None,
            shape: Vec::new(),
            spectrum: Vec::new(),
            peaks: Vec::new(),
        };
        p.update_shape();
        Ok(p)
    }

    pub fn bc(&self) -> BoundaryCondition {
        match &self.source {
            Source::Fem { sim, .. } => sim.bc(),
            Source::Nonlinear { sim, .. } => sim.bc(),
            Source::Modal { bc, .. } => *bc,
        }
    }

    /// Index of the next sample to be produced.
    pub fn next_sample(&self) -> u64 {
        match &self.source {
            Source::Fem { stepper, .. } => stepper.next_sample(),
            Source::Nonlinear { state, .. } => state.sample + 1,
            Source::Modal { next, .. } => *next,
        }
    }

    /// Whether this panel shows the paper's modal model.
    pub fn is_modal(&self) -> bool {
        matches!(self.source, Source::Modal { .. })
    }

    fn update_shape(&mut self) {
        self.shape = match &self.source {
            Source::Fem { sim, stepper } => {
                let z = stepper.state(sim);
                let y = sim.node_displacement(&z);
                sim.system
                    .node_x
                    .iter()
                    .zip(y.iter())
                    .map(|(x, y)| (*x, *y))
                    .collect()
            }
            Source::Nonlinear { sim, state } => {
                let (pts, joints) = sim.model.node_positions(&state.q);
                self.planar_joints = Some(joints);
                pts
            }
            // The tables describe no arm.
            Source::Modal { .. } => Vec::new(),
        };
    }

    /// Simulates `count` more samples, keeping at most `window` of them.
    fn step(&mut self, count: usize, window: usize) {
        if self.diverged.is_some() || count == 0 {
            return;
        }
        match &mut self.source {
            Source::Fem { sim, stepper } => {
                if let Err(e) = stepper.advance(sim, count, &mut self.history) {
                    self.diverged = Some(e.to_string());
                    return;
                }
            }
            Source::Nonlinear { sim, state } => {
                if let Err(e) = sim.advance(state, count, &mut self.history) {
                    self.diverged = Some(e.to_string());
                    return;
                }
            }
            Source::Modal {
                bc,
                terms,
                dt,
                origin,
                next,
            } => {
                let chunk = crate::paper_modal::response_from(*bc, terms, *dt, *origin, *next, count);
                *next += count as u64;
                self.history.append(chunk);
            }
        }
        if self.history.len() > window + window / 8 {
            let excess = self.history.len() - window;
            self.history.drain_front(excess);
        }
        self.update_shape();
    }

    fn update_spectrum(&mut self, joint: usize, quantity: Quantity, dt: f64, f_max: f64) {
        let x = self.history.signal(joint, quantity, Derivative::Position);
        let n = x.len().min(SPECTRUM_SAMPLES);
        if n < 64 {
            self.spectrum.clear();
            self.peaks.clear();
            return;
        }
        if let Ok(s) = signal::amplitude_spectrum(&x[x.len() - n..], dt) {
            self.peaks = s
                .peaks(3, 0.02)
                .into_iter()
                .filter(|p| p.frequency_hz <= f_max)
                .collect();
            self.spectrum = s
                .frequency_hz
                .iter()
                .zip(&s.amplitude)
                .filter(|(f, _)| **f <= f_max)
                .map(|(f, a)| (*f, *a))
                .collect();
        }
    }
}

/// The first `count` flexible mode shapes of a model as absolute
/// displacement along the arm, normalised to a largest value of 1.
pub fn mode_shapes(sim: &Simulator, count: usize) -> Vec<(f64, Vec<(f64, f64)>)> {
    let sys = &sim.system;
    let b = &sim.basis;
    (b.rigid..b.len().min(b.rigid + count))
        .map(|k| {
            let mut q = DVector::zeros(sys.size());
            q.rows_mut(sys.prescribed, sys.free())
                .copy_from(&b.shapes.column(k));
            let y = &sys.node_field * q;
            let peak = y
                .iter()
                .fold(0.0f64, |m, v| if v.abs() > m.abs() { *v } else { m });
            let scale = if peak != 0.0 { 1.0 / peak } else { 1.0 };
            let pts = sys
                .node_x
                .iter()
                .zip(y.iter())
                .map(|(x, v)| (*x, v * scale))
                .collect();
            (b.omega[k] / std::f64::consts::TAU, pts)
        })
        .collect()
}

/// The whole dashboard state.
pub struct App {
    pub scenario: Scenario,
    /// The arm as currently modified by the payload and damping keys.
    pub arm: Arm,
    pub panels: Vec<Panel>,
    pub visible: [bool; 3],
    pub selected: usize,
    pub quantity: Quantity,
    pub paused: bool,
    pub speed_index: usize,
    pub view: View,
    pub help: bool,
    pub themes: Vec<Theme>,
    pub theme_index: usize,
    pub keys: Vec<Binding>,
    pub marker: ratatui::symbols::Marker,
    /// Seconds of history shown in the displacement chart.
    pub window_s: f64,
    /// Status line (export results, errors of a key action).
    pub status: String,
    pub quit: bool,
    pub export_requested: bool,
    /// Deflection magnification of the arm drawing, shared by both columns.
    pub magnification: f64,
    /// Highest frequency shown in the spectra, Hz.
    pub f_max: f64,
    /// Simulated time of the last spectrum/magnification refresh.
    derived_at: f64,
}

impl App {
    pub fn new(
        scenario: Scenario,
        themes: Vec<Theme>,
        theme_index: usize,
        keys: Vec<Binding>,
        marker: ratatui::symbols::Marker,
        window_s: f64,
    ) -> Result<App, String> {
        let arm = scenario.arm.clone();
        let mut app = App {
            panels: Vec::new(),
            visible: [true; 3],
            selected: 0,
            quantity: Quantity::AbsoluteDisplacement,
            paused: false,
            speed_index: SPEEDS.iter().position(|s| *s == 1.0).expect("1x speed"),
            view: View::Live,
            help: false,
            themes,
            theme_index,
            keys,
            marker,
            window_s,
            status: String::new(),
            quit: false,
            export_requested: false,
            magnification: 1.0,
            f_max: 50.0,
            derived_at: f64::NEG_INFINITY,
            arm,
            scenario,
        };
        app.rebuild_fresh()?;
        Ok(app)
    }

    /// The dashboard on `scenario` with the defaults of a fresh install:
    /// every built-in theme (dark first, 256 colours), the default keys,
    /// braille markers, a 10 s window. For tests, benchmarks and examples.
    pub fn with_defaults(scenario: Scenario) -> Result<App, String> {
        use super::theme::{ColorDepth, BUILTIN};
        let themes = BUILTIN
            .iter()
            .map(|(n, _)| Theme::builtin(n, ColorDepth::Indexed256).expect("built-in theme"))
            .collect();
        App::new(
            scenario,
            themes,
            0,
            super::keys::default_table(),
            ratatui::symbols::Marker::Braille,
            10.0,
        )
    }

    pub fn theme(&self) -> &Theme {
        &self.themes[self.theme_index % self.themes.len()]
    }

    pub fn joints(&self) -> usize {
        self.arm.joint_count()
    }

    pub fn speed(&self) -> f64 {
        SPEEDS[self.speed_index]
    }

    pub fn dt(&self) -> f64 {
        self.scenario.sample_interval
    }

    fn window_samples(&self) -> usize {
        ((self.window_s / self.dt()).round() as usize).max(16)
    }

    /// Simulated time of the newest sample, s.
    pub fn time(&self) -> f64 {
        self.panels
            .first()
            .and_then(|p| p.history.time.last().copied())
            .unwrap_or(0.0)
    }

    fn rebuild_fresh(&mut self) -> Result<(), String> {
        let window = self.window_samples();
        self.panels = BoundaryCondition::BOTH
            .iter()
            .map(|&bc| Panel::new(&self.arm, bc, &self.scenario, window))
            .collect::<Result<_, _>>()?;
        self.after_model_change();
        // Show t = 0 at once.
        for p in &mut self.panels {
            p.step(1, window);
        }
        self.refresh_derived();
        Ok(())
    }

    fn after_model_change(&mut self) {
        let second = |p: &Panel| {
            p.modes
                .iter()
                .filter(|m| !m.rigid)
                .nth(1)
                .map_or(10.0, |m| m.frequency_hz)
        };
        let top = self.panels.iter().map(second).fold(0.0, f64::max);
        let nyquist = 0.5 / self.dt();
        self.f_max = (1.5 * top).clamp(5.0, nyquist);
    }

    /// Whether the scenario is the paper's modal model.
    pub fn is_modal(&self) -> bool {
        matches!(self.scenario.model, ModelKind::Modal { .. })
    }

    /// Rebuilds both models for `arm`, continuing from the current state.
    fn rebuild_continuing(&mut self, arm: Arm) {
        if self.is_modal() {
            self.status =
                "the paper's modal model has no payload or damping to change (its tables are fixed)".into();
            return;
        }
        if let ModelKind::Nonlinear { options, moves } = &self.scenario.model {
            for p in &mut self.panels {
                if let Source::Nonlinear { sim, state } = &mut p.source {
                    let rebuilt =
                        NonlinearSim::new(&arm, sim.bc(), options, moves, self.scenario.excitation, sim.dt())
                            .and_then(|new| new.settle(state).map(|_| new))
                            .and_then(|new| new.modes().map(|m| (new, m)));
                    match rebuilt {
                        Ok((new, modes)) => {
                            **sim = new;
                            p.modes = modes;
                        }
                        Err(e) => {
                            self.status = format!("cannot rebuild the model: {e}");
                            return;
                        }
                    }
                }
                p.update_shape();
            }
            self.arm = arm;
            self.after_model_change();
            self.refresh_derived();
            return;
        }
        let mut panels = Vec::new();
        for p in &self.panels {
            match Simulator::new(&arm, p.bc(), self.dt()) {
                Ok(sim) => panels.push(sim),
                Err(e) => {
                    self.status = format!("cannot rebuild the model: {e}");
                    return;
                }
            }
        }
        for (p, new) in self.panels.iter_mut().zip(panels) {
            if let Source::Fem { sim, stepper } = &mut p.source {
                stepper.rebase(sim, &new);
                p.modes = new.modes();
                p.mode_shapes = mode_shapes(&new, 3);
                **sim = new;
            }
            p.update_shape();
        }
        self.arm = arm;
        self.after_model_change();
        self.refresh_derived();
    }

    fn with_payload(&self, payload: Payload) -> Option<Arm> {
        Arm::new(
            self.arm.links().to_vec(),
            self.arm.joints().to_vec(),
            payload,
            self.arm.damping,
        )
        .ok()
    }

    fn with_damping(&self, damping: Damping) -> Option<Arm> {
        Arm::new(
            self.arm.links().to_vec(),
            self.arm.joints().to_vec(),
            self.arm.payload,
            damping,
        )
        .ok()
    }

    /// Applies one user action.
    pub fn apply(&mut self, action: Action) {
        let k = self.joints();
        match action {
            Action::ToggleJoint(j) if j < k => self.visible[j] = !self.visible[j],
            Action::ToggleJoint(_) => self.status = format!("the arm has {k} joint(s)"),
            Action::NextJoint => {
                self.selected = (self.selected + 1) % k;
                self.refresh_derived();
            }
            Action::PrevJoint => {
                self.selected = (self.selected + k - 1) % k;
                self.refresh_derived();
            }
            Action::TogglePayload => {
                let mut p = self.arm.payload;
                p.enabled = !p.enabled;
                if p.enabled && p.mass == 0.0 && p.inertia == 0.0 {
                    p.mass = 0.05;
                }
                if let Some(arm) = self.with_payload(p) {
                    self.rebuild_continuing(arm);
                }
            }
            Action::PayloadMore | Action::PayloadLess => {
                let mut p = self.arm.payload;
                p.enabled = true;
                p.mass = if action == Action::PayloadMore {
                    if p.mass <= 0.0 {
                        0.01
                    } else {
                        (p.mass * 1.25).min(100.0)
                    }
                } else {
                    p.mass / 1.25
                };
                if let Some(arm) = self.with_payload(p) {
                    self.rebuild_continuing(arm);
                }
            }
            Action::ToggleDamping => {
                let mut d = self.arm.damping;
                d.enabled = !d.enabled;
                if let Some(arm) = self.with_damping(d) {
                    self.rebuild_continuing(arm);
                }
            }
            Action::DampingMore | Action::DampingLess => {
                let f = if action == Action::DampingMore {
                    1.5
                } else {
                    1.0 / 1.5
                };
                let mut d = self.arm.damping;
                d.enabled = true;
                d.structural = match d.structural {
                    Structural::ModalRatio(z) => {
                        let z = if z <= 0.0 { 0.001 } else { z * f };
                        Structural::ModalRatio(z.clamp(0.0, 0.5))
                    }
                    Structural::Rayleigh { alpha, beta } => Structural::Rayleigh {
                        alpha: alpha * f,
                        beta: beta * f,
                    },
                };
                if let Some(arm) = self.with_damping(d) {
                    self.rebuild_continuing(arm);
                }
            }
            Action::CycleQuantity => {
                self.quantity = match self.quantity {
                    Quantity::AbsoluteDisplacement => Quantity::ElasticDeflection,
                    Quantity::ElasticDeflection => Quantity::JointAngle,
                    Quantity::JointAngle => Quantity::AbsoluteDisplacement,
                };
                self.refresh_derived();
            }
            Action::TogglePause => self.paused = !self.paused,
            Action::Restart => {
                if let Err(e) = self.rebuild_fresh() {
                    self.status = e;
                }
            }
            Action::Kick => self.kick(),
            Action::Slower => self.speed_index = self.speed_index.saturating_sub(1),
            Action::Faster => self.speed_index = (self.speed_index + 1).min(SPEEDS.len() - 1),
            Action::CycleTheme => self.theme_index = (self.theme_index + 1) % self.themes.len(),
            Action::Export => self.export_requested = true,
            Action::ToggleModes => {
                self.view = match self.view {
                    View::Live => View::ModeShapes,
                    View::ModeShapes => View::Live,
                }
            }
            Action::ToggleHelp => self.help = !self.help,
            Action::Back => {
                if self.help {
                    self.help = false;
                } else {
                    self.quit = true;
                }
            }
            Action::Quit => self.quit = true,
        }
    }

    fn kick(&mut self) {
        let ex = self.scenario.excitation;
        for p in &mut self.panels {
            match &mut p.source {
                Source::Modal { origin, next, .. } => *origin = *next,
                Source::Nonlinear { sim, state } => {
                    let amplitude = match ex {
                        Excitation::TipDeflection { amplitude } => amplitude,
                        _ => crate::config::defaults::AMPLITUDE,
                    };
                    if let Err(e) = sim.perturb(state, amplitude) {
                        self.status = format!("kick: {e}");
                    }
                }
                Source::Fem { sim, stepper } => match ex {
                    Excitation::TorquePulse {
                        joint,
                        torque,
                        duration,
                    } => {
                        let mut u = DVector::zeros(sim.joints());
                        u[joint] = torque;
                        let samples = (duration / sim.dt()).round() as u64;
                        stepper.schedule_pulse(sim, u, samples);
                    }
                    _ => {
                        let amplitude = match ex {
                            Excitation::TipDeflection { amplitude } => amplitude,
                            _ => crate::config::defaults::AMPLITUDE,
                        };
                        if let Ok(dz) = sim.initial_state(&Excitation::TipDeflection { amplitude }) {
                            stepper.perturb(sim, &dz);
                        }
                    }
                },
            }
            p.update_shape();
            p.diverged = None;
        }
    }

    /// Moves the simulation clock by `real_dt` seconds of wall time (times
    /// the speed). Returns whether anything changed.
    pub fn advance(&mut self, real_dt: f64) -> bool {
        if self.paused || self.panels.iter().all(|p| p.diverged.is_some()) {
            return false;
        }
        let window = self.window_samples();
        let target = self.panels[0].next_sample() as f64 + real_dt * self.speed() / self.dt();
        let count = (target.floor() as u64).saturating_sub(self.panels[0].next_sample()) as usize;
        let count = count.min(MAX_SAMPLES_PER_FRAME);
        if count == 0 {
            return false;
        }
        for p in &mut self.panels {
            p.step(count, window);
        }
        self.refresh_derived_throttled();
        true
    }

    /// Fractional samples owed to the clock are carried by the caller; this
    /// is the number of samples `real_dt` is worth.
    pub fn samples_for(&self, real_dt: f64) -> f64 {
        real_dt * self.speed() / self.dt()
    }

    /// Advances by exactly `count` samples (tests, benchmarks, the clock).
    pub fn step_samples(&mut self, count: usize) {
        if self.paused {
            return;
        }
        let window = self.window_samples();
        for p in &mut self.panels {
            p.step(count.min(MAX_SAMPLES_PER_FRAME), window);
        }
        self.refresh_derived_throttled();
    }

    fn refresh_derived_throttled(&mut self) {
        if self.time() - self.derived_at >= DERIVED_REFRESH_S || self.time() < self.derived_at {
            self.refresh_derived();
        }
    }

    /// Spectra, magnification: everything rendering needs that is derived
    /// from the histories.
    pub fn refresh_derived(&mut self) {
        self.derived_at = self.time();
        let (sel, q, dt, f_max) = (self.selected, self.quantity, self.dt(), self.f_max);
        for p in &mut self.panels {
            p.update_spectrum(sel, q, dt, f_max);
        }
        let peak = self
            .panels
            .iter()
            .flat_map(|p| {
                (0..p.history.joints()).map(move |j| {
                    signal::peak_abs(p.history.signal(
                        j,
                        Quantity::AbsoluteDisplacement,
                        Derivative::Position,
                    ))
                })
            })
            .fold(0.0, f64::max);
        let length = self.arm.length();
        self.magnification = nice_magnification(0.2 * length / peak.max(1e-12));
    }

    /// Rows of the current window of both panels, for export.
    pub fn window_of(&self, bc: BoundaryCondition) -> Option<&Response> {
        self.panels.iter().find(|p| p.bc() == bc).map(|p| &p.history)
    }
}

/// The largest of 1, 2, 5 x 10^k not above `m` (at least 1): the arm
/// drawing's scale changes in steps, not every frame.
pub fn nice_magnification(m: f64) -> f64 {
    if !m.is_finite() || m <= 1.0 {
        return 1.0;
    }
    let e = m.log10().floor();
    let base = 10f64.powf(e);
    let f = m / base;
    let step = if f >= 5.0 {
        5.0
    } else if f >= 2.0 {
        2.0
    } else {
        1.0
    };
    step * base
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn app() -> App {
        App::with_defaults(Scenario::builtin()).unwrap()
    }

    #[test]
    fn payload_toggle_rebuilds_and_changes_frequencies_at_once() {
        let mut a = app();
        a.step_samples(500);
        let f_on = a.panels[1].modes[0].frequency_hz;
        let t = a.time();
        a.apply(Action::TogglePayload);
        assert!(!a.arm.payload.enabled);
        assert!(
            a.panels[1].modes[0].frequency_hz > f_on,
            "lighter arm, higher frequency"
        );
        // The simulation continues from the same time and state.
        a.step_samples(10);
        assert!((a.time() - (t + 0.01)).abs() < 1e-9);
        a.apply(Action::PayloadMore);
        assert!(a.arm.payload.enabled && a.arm.payload.mass > 0.05);
    }

    #[test]
    fn damping_keys() {
        let mut a = app();
        a.apply(Action::ToggleDamping);
        assert!(!a.arm.damping.enabled);
        assert!(a
            .panels
            .iter()
            .all(|p| p.modes.iter().all(|m| m.damping_ratio == 0.0)));
        a.apply(Action::DampingMore);
        assert!(a.arm.damping.enabled);
        assert_eq!(a.arm.damping.structural, Structural::ModalRatio(0.015));
        a.apply(Action::DampingLess);
        match a.arm.damping.structural {
            Structural::ModalRatio(z) => assert!((z - 0.01).abs() < 1e-15),
            _ => unreachable!(),
        }
    }

    #[test]
    fn joints_selection_quantity_speed_view_help_quit() {
        let mut a = app();
        a.apply(Action::ToggleJoint(1));
        assert_eq!(a.visible, [true, false, true]);
        a.apply(Action::NextJoint);
        a.apply(Action::NextJoint);
        a.apply(Action::NextJoint);
        assert_eq!(a.selected, 0);
        a.apply(Action::PrevJoint);
        assert_eq!(a.selected, 2);
        a.apply(Action::CycleQuantity);
        assert_eq!(a.quantity, Quantity::ElasticDeflection);
        a.apply(Action::Faster);
        assert_eq!(a.speed(), 2.0);
        a.apply(Action::Slower);
        a.apply(Action::Slower);
        assert_eq!(a.speed(), 0.5);
        a.apply(Action::ToggleModes);
        assert_eq!(a.view, View::ModeShapes);
        a.apply(Action::ToggleHelp);
        a.apply(Action::Back);
        assert!(!a.help && !a.quit, "Esc closes the overlay first");
        a.apply(Action::Back);
        assert!(a.quit);
    }

    #[test]
    fn pause_stops_the_clock_and_restart_rewinds() {
        let mut a = app();
        a.apply(Action::TogglePause);
        assert!(!a.advance(1.0));
        a.apply(Action::TogglePause);
        assert!(a.advance(0.5));
        assert!((a.time() - 0.5).abs() < 2e-3, "{}", a.time());
        a.apply(Action::Restart);
        assert_eq!(a.time(), 0.0);
    }

    #[test]
    fn kick_adds_the_disturbance_to_the_running_state() {
        let mut a = app();
        a.step_samples(3000);
        let before = a.panels[1].shape.last().unwrap().1;
        a.apply(Action::Kick);
        let after = a.panels[1].shape.last().unwrap().1;
        assert!((after - before - 0.02).abs() < 1e-6, "{before} -> {after}");
    }

    #[test]
    fn history_is_bounded_by_the_window() {
        let mut a = app();
        for _ in 0..30 {
            a.step_samples(1000);
        }
        assert!(a.panels[0].history.len() <= 10_000 + 10_000 / 8);
        assert!((a.time() - 30.0).abs() < 1e-9);
    }

    #[test]
    fn the_paper_modal_model_runs_in_the_dashboard() {
        let s = Scenario::load(Some(std::path::Path::new("configs/paper-tables.toml")), &[]).unwrap();
        let mut a = App::with_defaults(s).unwrap();
        a.step_samples(250);
        let p = &a.panels[0];
        assert!(p.is_modal());
        // y1 = 0.85 exp(-0.08 t) cos(1.4 t) at t = 2.5 s (sample 250 at 10 ms).
        let y = p
            .history
            .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
        let t: f64 = 2.5;
        assert!((y.last().unwrap() - 0.85 * (-0.08 * t).exp() * (1.4 * t).cos()).abs() < 1e-12);
        assert!((a.panels[1].modes[0].damped_frequency_hz - 3.2 / std::f64::consts::TAU).abs() < 1e-12);
        // Payload and damping keys explain instead of changing anything.
        a.apply(Action::TogglePayload);
        assert!(a.status.contains("modal model"));
        // A kick restarts the curves from their amplitude.
        a.apply(Action::Kick);
        a.step_samples(1);
        let y = a.panels[0]
            .history
            .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
        assert_eq!(*y.last().unwrap(), 0.85);
    }

    #[test]
    fn magnification_steps() {
        assert_eq!(nice_magnification(0.3), 1.0);
        assert_eq!(nice_magnification(37.0), 20.0);
        assert_eq!(nice_magnification(5.0), 5.0);
        assert_eq!(nice_magnification(1999.0), 1000.0);
    }
}
