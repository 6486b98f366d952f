//! Dashboard state, in three parts: the [`Lab`] (the scenario, the arm as
//! the keys changed it, one [`Panel`] per boundary condition with its
//! engine and history; no terminal types), the [`ViewState`] (what is shown)
//! and the [`Settings`] (themes, keys, markers, window). Keys become
//! [`Action`]s, [`App::apply`] changes the state, [`App::advance`] moves the
//! simulation clock; rendering (`ui.rs`) only reads.

use crate::engine::{Engine, Shape};
use crate::locus::{self, Locus};
use crate::model::{Arm, BoundaryCondition, Structural};
use crate::scenario::Scenario;
use crate::signal::{self, Peak};
use crate::sim::{Derivative, Quantity, Response};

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
/// The arm's shape is recorded this often (simulated seconds) for the time
/// cursor.
pub const SHAPE_INTERVAL_S: f64 = 0.02;
/// Spectra and the arm magnification are refreshed this often (simulated
/// seconds) while running, and at once after any user action.
pub const DERIVED_REFRESH_S: f64 = 0.25;

/// The steps of the payload and damping keys (the help text says them too).
pub mod steps {
    /// `+` and `-` multiply and divide the payload mass by this.
    pub const PAYLOAD_FACTOR: f64 = 1.25;
    /// `+` from no payload mass starts here, kg.
    pub const PAYLOAD_FIRST: f64 = 0.01;
    /// `p` switching on a payload of no mass and no inertia gives it this mass, kg.
    pub const PAYLOAD_ON: f64 = 0.05;
    /// `+` stops here, kg.
    pub const PAYLOAD_MAX: f64 = 100.0;
    /// `]` and `[` multiply and divide the damping by this.
    pub const DAMPING_FACTOR: f64 = 1.5;
    /// `]` from a zero damping ratio starts here.
    pub const DAMPING_FIRST: f64 = 0.001;
    /// `]` stops at this damping ratio.
    pub const DAMPING_MAX: f64 = 0.5;
    /// The servo gain keys' steps: the core's rule ([`crate::locus::step_gains`]).
    pub use crate::locus::gain_steps::{FACTOR as GAIN_FACTOR, FIRST as GAIN_FIRST, MAX as GAIN_MAX};
    /// The column sets `c` cycles through.
    pub const COLUMNS: [&[super::BoundaryCondition]; 4] = [
        &[
            super::BoundaryCondition::PinnedFree,
            super::BoundaryCondition::ClampedFree,
        ],
        &[
            super::BoundaryCondition::PinnedFree,
            super::BoundaryCondition::Servo,
        ],
        &[
            super::BoundaryCondition::Servo,
            super::BoundaryCondition::ClampedFree,
        ],
        &[
            super::BoundaryCondition::PinnedFree,
            super::BoundaryCondition::Servo,
            super::BoundaryCondition::ClampedFree,
        ],
    ];
    /// Gains of the dashboard's root locus.
    pub const LOCUS_GAINS: usize = 120;
}

/// Live charts or mode shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Arm, displacement, phase portrait, spectrum.
    Live,
    /// The first mode shapes of each condition.
    ModeShapes,
}

/// One boundary condition's live simulation.
pub struct Panel {
    /// The model, running.
    pub engine: Box<dyn Engine>,
    /// The last `window` seconds of every output.
    pub history: Response,
    /// Set when the simulation produced a non-finite value; it then stops.
    pub diverged: Option<String>,
    /// The arm as drawn now.
    pub shape: Shape,
    /// Live spectrum of the selected joint's quantity: `(Hz, amplitude)`.
    pub spectrum: Vec<(f64, f64)>,
    /// Labelled peaks of `spectrum`.
    pub peaks: Vec<Peak>,
    /// The arm as drawn at past frames, `(time, shape)`, oldest first, over
    /// the history's window (for the time cursor).
    pub shapes: std::collections::VecDeque<(f64, Shape)>,
}

impl Panel {
    fn new(engine: Box<dyn Engine>, window: usize) -> Panel {
        let history = engine.new_response(window + window / 8);
        let mut p = Panel {
            shape: engine.shape(),
            engine,
            history,
            diverged: None,
            spectrum: Vec::new(),
            peaks: Vec::new(),
            shapes: std::collections::VecDeque::new(),
        };
        p.update_shape();
        p
    }

    /// The boundary condition.
    pub fn bc(&self) -> BoundaryCondition {
        self.engine.bc()
    }

    /// Index of the next sample to be produced.
    pub fn next_sample(&self) -> u64 {
        self.engine.next_sample()
    }

    /// Natural frequencies and damping ratios.
    pub fn modes(&self) -> &[crate::modal::Mode] {
        self.engine.modes()
    }

    fn update_shape(&mut self) {
        self.shape = self.engine.shape();
        // The shape belongs to the next sample; the newest emitted one is
        // one sample interval before it.
        let t = self.next_sample() as f64 * self.engine.dt();
        if let Some(t0) = self.history.time.first().copied() {
            while self.shapes.front().is_some_and(|(ts, _)| *ts < t0) {
                self.shapes.pop_front();
            }
        }
        if self.shapes.back().is_none_or(|(ts, _)| *ts < t) {
            self.shapes.push_back((t, self.shape.clone()));
        }
    }

    /// The arm as drawn nearest to time `t` (the shape now without a past).
    pub fn shape_at(&self, t: Option<f64>) -> &Shape {
        let Some(t) = t else { return &self.shape };
        self.shapes
            .iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .map_or(&self.shape, |(_, s)| s)
    }

    /// Simulates `count` more samples, keeping at most `window` of them.
    fn step(&mut self, count: usize, window: usize) {
        if self.diverged.is_some() || count == 0 {
            return;
        }
        // In pieces of SHAPE_INTERVAL_S, each ending with the arm's shape
        // recorded for the time cursor.
        let piece = ((SHAPE_INTERVAL_S / self.engine.dt()).round() as usize).max(1);
        let mut left = count;
        while left > 0 {
            let n = left.min(piece);
            if let Err(e) = self.engine.advance(n, &mut self.history) {
                self.diverged = Some(e.to_string());
                return;
            }
            left -= n;
            self.update_shape();
        }
        if self.history.len() > window + window / 8 {
            let excess = self.history.len() - window;
            self.history.drain_front(excess);
        }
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
                .peaks(signal::LABELLED_PEAKS, signal::LABEL_FLOOR)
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

/// Models being built on another thread for `arm`, one per condition.
struct Build {
    arm: Arm,
    conditions: Vec<BoundaryCondition>,
    /// A new scenario to install with the models (the parameter panel).
    scenario: Option<Scenario>,
    job: std::thread::JoinHandle<Result<Vec<Box<dyn Engine>>, crate::error::ModelError>>,
}

/// Called by a background job when it has finished (the event loop's
/// channel: a finished build reaches the loop like a key does).
pub type Waker = std::sync::Arc<dyn Fn() + Send + Sync>;

/// Where the jobs find the waker: set once the loop runs (the first build
/// starts before), read by each job as it finishes.
type WakerSlot = std::sync::Arc<std::sync::Mutex<Option<Waker>>>;

/// Runs `job` on another thread, calling the slot's waker (if any) once it
/// is done.
fn spawn_job<T: Send + 'static>(
    waker: &WakerSlot,
    job: impl FnOnce() -> T + Send + 'static,
) -> std::thread::JoinHandle<T> {
    let slot = std::sync::Arc::clone(waker);
    std::thread::spawn(move || {
        let out = job();
        let waker = slot.lock().ok().and_then(|w| w.clone());
        if let Some(w) = waker {
            // From a thread of its own, so that this one has ended (and
            // its handle reads finished) by the time the loop looks.
            std::thread::spawn(move || {
                std::thread::sleep(std::time::Duration::from_micros(200));
                w();
            });
        }
        out
    })
}

impl Build {
    fn start(scenario: &Scenario, arm: Arm, conditions: Vec<BoundaryCondition>, waker: &WakerSlot) -> Build {
        let s = scenario.with_arm(arm.clone());
        let bcs = conditions.clone();
        let job = spawn_job(waker, move || crate::study::ready_engines(&s, &bcs));
        Build {
            arm,
            conditions,
            scenario: None,
            job,
        }
    }

    /// The models of a new scenario (its own arm).
    fn start_scenario(scenario: Scenario, conditions: Vec<BoundaryCondition>, waker: &WakerSlot) -> Build {
        let mut b = Build::start(&scenario, scenario.arm.clone(), conditions, waker);
        b.scenario = Some(scenario);
        b
    }
}

/// A build asked for while another runs: the arm, the conditions, and a
/// new scenario when the parameter panel set one.
type Queued = (Arm, Vec<BoundaryCondition>, Option<Scenario>);

/// The root locus shown in the servo column: the locus of the arm over
/// [`steps::LOCUS_GAINS`] gains of the default range and the poles at the
/// current gain.
pub struct LocusView {
    /// The arm it was computed for (the current gain is its joint 1 `kp`).
    pub arm: Arm,
    /// The locus over the default range.
    pub locus: Locus,
    /// The poles at the current gain (Im >= 0).
    pub current: Vec<nalgebra::Complex<f64>>,
}

/// A root locus being computed on another thread.
struct LocusJob {
    arm: Arm,
    job: std::thread::JoinHandle<Result<LocusView, crate::error::ModelError>>,
}

impl LocusJob {
    fn start(arm: Arm, waker: &WakerSlot) -> LocusJob {
        let a = arm.clone();
        let job = spawn_job(waker, move || {
            let (locus, current) = locus::locus_and_poles(&a, steps::LOCUS_GAINS)?;
            Ok(LocusView {
                arm: a,
                locus,
                current,
            })
        });
        LocusJob { arm, job }
    }
}

/// The simulations: the scenario, the arm as the keys changed it, both
/// conditions, and what is derived from their histories. Models are built
/// on another thread ([`Lab::request`], [`Lab::poll`]): the dashboard keeps
/// drawing and running the models it has meanwhile.
pub struct Lab {
    /// The scenario as loaded.
    pub scenario: Scenario,
    /// The arm as currently modified by the payload and damping keys.
    pub arm: Arm,
    /// One per condition of [`Lab::conditions`], in order.
    pub panels: Vec<Panel>,
    /// Deflection magnification of the arm drawing, shared by both columns.
    pub magnification: f64,
    /// Highest frequency shown in the spectra, Hz.
    pub f_max: f64,
    /// Samples of history kept, and the seconds they span.
    window: usize,
    window_s: f64,
    /// A scenario from the parameter panel was installed (taken by the app).
    scenario_changed: bool,
    /// Simulated time of the last spectrum/magnification refresh.
    derived_at: f64,
    /// The build in progress.
    build: Option<Build>,
    /// The build asked for while another ran (only the latest).
    queued: Option<Queued>,
    /// The conditions shown, one column each ([`steps::COLUMNS`]).
    pub conditions: Vec<BoundaryCondition>,
    /// The servo column's root locus, once computed.
    pub locus: Option<LocusView>,
    locus_job: Option<LocusJob>,
    locus_queued: Option<Arm>,
    /// The arm whose locus could not be computed (not asked again).
    pub locus_failed: Option<Arm>,
    /// Told when a background job finishes.
    waker: WakerSlot,
}

impl Lab {
    /// Both conditions of `scenario`, keeping `window_s` seconds of
    /// history. The models are built on another thread: there are no
    /// panels until [`Lab::poll`] (or [`Lab::wait`]) installs them.
    pub fn new(scenario: Scenario, window_s: f64) -> Lab {
        let window = ((window_s / scenario.sample_interval).round() as usize).max(16);
        let waker = WakerSlot::default();
        Lab {
            arm: scenario.arm.clone(),
            panels: Vec::new(),
            magnification: 1.0,
            f_max: 50.0,
            window,
            window_s,
            scenario_changed: false,
            derived_at: f64::NEG_INFINITY,
            build: Some(Build::start(
                &scenario,
                scenario.arm.clone(),
                BoundaryCondition::BOTH.to_vec(),
                &waker,
            )),
            queued: None,
            conditions: BoundaryCondition::BOTH.to_vec(),
            locus: None,
            locus_job: None,
            locus_queued: None,
            locus_failed: None,
            waker,
            scenario,
        }
    }

    /// Has `waker` called whenever a background build or root locus
    /// finishes (the loop then calls [`Lab::poll`]).
    pub fn set_waker(&self, waker: Waker) {
        if let Ok(mut slot) = self.waker.lock() {
            *slot = Some(waker);
        }
    }

    /// Whether models are being built.
    pub fn building(&self) -> bool {
        self.build.is_some()
    }

    /// Whether the root locus is being computed.
    pub fn locus_pending(&self) -> bool {
        self.locus_job.is_some()
    }

    /// The arm the models will have once the builds asked for are done.
    pub fn target_arm(&self) -> &Arm {
        self.queued
            .as_ref()
            .map(|q| &q.0)
            .or(self.build.as_ref().map(|b| &b.arm))
            .unwrap_or(&self.arm)
    }

    /// The conditions the columns will show once the builds asked for are done.
    pub fn target_conditions(&self) -> &[BoundaryCondition] {
        self.queued
            .as_ref()
            .map(|q| &q.1[..])
            .or(self.build.as_ref().map(|b| &b.conditions[..]))
            .unwrap_or(&self.conditions)
    }

    /// Asks for the columns `conditions` (the models rebuilt, from t = 0
    /// when the set changes).
    pub fn request_conditions(&mut self, conditions: Vec<BoundaryCondition>) -> Result<(), String> {
        let arm = self.target_arm().clone();
        self.request_with(arm, conditions)
    }

    /// Asks for the servo column's root locus on `arm` (coalesced like the
    /// model builds).
    pub fn request_locus(&mut self, arm: Arm) {
        if self.locus.as_ref().is_some_and(|l| l.arm == arm) || self.locus_failed.as_ref() == Some(&arm) {
            return;
        }
        if self.locus_job.is_some() {
            self.locus_queued = Some(arm);
        } else {
            self.locus_job = Some(LocusJob::start(arm, &self.waker));
        }
    }

    /// Asks for the models on `arm`, continuing from the state they will
    /// have then. While a build runs, the request waits (a newer one
    /// replaces it: repeated keys cost one build).
    pub fn request(&mut self, arm: Arm) -> Result<(), String> {
        let conditions = self.target_conditions().to_vec();
        self.request_with(arm, conditions)
    }

    fn request_with(&mut self, arm: Arm, conditions: Vec<BoundaryCondition>) -> Result<(), String> {
        if !self.has_arm() {
            return Err(format!(
                "the {} has no payload, damping or servo to change",
                self.model_label()
            ));
        }
        if self.build.is_some() {
            self.queued = Some((arm, conditions, None));
        } else {
            self.build = Some(Build::start(&self.scenario, arm, conditions, &self.waker));
        }
        Ok(())
    }

    /// Asks for the models of `scenario` (from the parameter panel): built
    /// in the background, then run from `t = 0` in place of the old ones,
    /// which keep running meanwhile. The conditions shown stay, unless the
    /// new model has no servo condition.
    pub fn request_scenario(&mut self, scenario: Scenario) {
        let mut conditions = self.target_conditions().to_vec();
        if !matches!(scenario.model, crate::scenario::ModelKind::Linear) {
            conditions.retain(|c| *c != BoundaryCondition::Servo);
            if conditions.is_empty() {
                conditions = BoundaryCondition::BOTH.to_vec();
            }
        }
        let arm = scenario.arm.clone();
        if self.build.is_some() {
            self.queued = Some((arm, conditions, Some(scenario)));
        } else {
            self.build = Some(Build::start_scenario(scenario, conditions, &self.waker));
        }
    }

    /// Whether a scenario from the parameter panel was installed since the
    /// last call.
    pub fn take_scenario_change(&mut self) -> bool {
        std::mem::take(&mut self.scenario_changed)
    }

    fn start_queued(&mut self) {
        if let Some((arm, conditions, scenario)) = self.queued.take() {
            self.build = Some(match scenario {
                Some(s) => Build::start_scenario(s, conditions, &self.waker),
                None => Build::start(&self.scenario, arm, conditions, &self.waker),
            });
        }
    }

    /// Installs a finished build (and starts the queued one). `Some` when
    /// the models changed (`Err`: the build failed, the old models stay).
    /// Installs a finished root locus too (without `Some`: the caller
    /// redraws every frame the locus is shown).
    pub fn poll(&mut self) -> Option<Result<(), String>> {
        self.poll_locus();
        if !self.build.as_ref()?.job.is_finished() {
            return None;
        }
        let build = self.build.take()?;
        let result = match build.job.join() {
            Ok(Ok(engines)) => {
                if let Some(s) = build.scenario {
                    // A new scenario runs from t = 0 on its own sample grid.
                    self.window = ((self.window_s / s.sample_interval).round() as usize).max(16);
                    self.scenario = s;
                    self.panels.clear();
                    self.locus = None;
                    self.locus_failed = None;
                    self.scenario_changed = true;
                }
                self.install(build.arm, build.conditions, engines)
            }
            Ok(Err(e)) => Err(format!("cannot build the model: {e}")),
            Err(_) => Err("the model build panicked".to_string()),
        };
        self.start_queued();
        Some(result)
    }

    fn poll_locus(&mut self) {
        let Some(job) = &self.locus_job else { return };
        if !job.job.is_finished() {
            return;
        }
        let job = self.locus_job.take().expect("a locus job");
        let arm = job.arm.clone();
        // A failed locus leaves none: the chart says it could not be computed.
        self.locus = job.job.join().ok().and_then(Result::ok);
        if self.locus.is_none() {
            self.locus_failed = Some(arm);
        }
        if let Some(next) = self.locus_queued.take() {
            self.locus_job = Some(LocusJob::start(next, &self.waker));
        }
    }

    /// Waits for every build asked for (tests, benchmarks, the first frame
    /// of a non-interactive use).
    pub fn wait(&mut self) -> Result<(), String> {
        while let Some(build) = &self.build {
            while !build.job.is_finished() {
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            if let Some(Err(e)) = self.poll() {
                return Err(e);
            }
        }
        Ok(())
    }

    /// Waits for the root locus asked for (tests).
    pub fn wait_locus(&mut self) {
        while self.locus_job.is_some() {
            std::thread::sleep(std::time::Duration::from_millis(1));
            self.poll_locus();
        }
    }

    /// New engines in place of the panels' ones, from the running state
    /// (from t = 0 when the conditions changed).
    fn install(
        &mut self,
        arm: Arm,
        conditions: Vec<BoundaryCondition>,
        mut engines: Vec<Box<dyn Engine>>,
    ) -> Result<(), String> {
        if conditions != self.conditions {
            self.panels.clear();
            self.conditions = conditions;
        }
        if self.panels.is_empty() {
            self.panels = engines.into_iter().map(|e| Panel::new(e, self.window)).collect();
            self.arm = arm;
            self.after_model_change();
            self.show_first_sample();
            return Ok(());
        }
        for (new, p) in engines.iter_mut().zip(&self.panels) {
            new.continue_from(p.engine.as_ref())
                .map_err(|e| format!("cannot continue on the rebuilt model: {e}"))?;
        }
        for (p, new) in self.panels.iter_mut().zip(engines) {
            p.engine = new;
            p.update_shape();
        }
        self.arm = arm;
        self.after_model_change();
        Ok(())
    }

    /// Sample interval, s.
    pub fn dt(&self) -> f64 {
        self.scenario.sample_interval
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.arm.joint_count()
    }

    /// Whether the model describes an arm (payload, damping, drawing).
    pub fn has_arm(&self) -> bool {
        self.panels.iter().all(|p| p.engine.has_arm())
    }

    /// Whether lengths are in m.
    pub fn si_units(&self) -> bool {
        self.panels.iter().all(|p| p.engine.si_units())
    }

    /// A name of the model, for titles.
    pub fn model_label(&self) -> &'static str {
        self.panels.first().map_or("", |p| p.engine.label())
    }

    /// Simulated time of the newest sample, s.
    pub fn time(&self) -> f64 {
        self.panels
            .first()
            .and_then(|p| p.history.time.last().copied())
            .unwrap_or(0.0)
    }

    /// The sample at `t = 0`, at once.
    fn show_first_sample(&mut self) {
        for p in &mut self.panels {
            p.step(1, self.window);
        }
    }

    /// Back to `t = 0` with the models as they are.
    pub fn restart(&mut self) -> Result<(), String> {
        for p in &mut self.panels {
            p.engine.restart().map_err(|e| e.to_string())?;
            p.history = p.engine.new_response(self.window + self.window / 8);
            p.diverged = None;
            p.shapes.clear();
            p.update_shape();
        }
        self.show_first_sample();
        Ok(())
    }

    fn after_model_change(&mut self) {
        let resolution = 1.0 / (SPECTRUM_SAMPLES as f64 * self.dt());
        self.f_max = signal::display_band_hz(self.panels.iter().map(Panel::modes), resolution, self.dt());
    }

    /// Re-applies the scenario's disturbance to the running state.
    pub fn kick(&mut self) -> Result<(), String> {
        let mut result = Ok(());
        for p in &mut self.panels {
            if let Err(e) = p.engine.kick() {
                result = Err(format!("kick: {e}"));
            }
            p.update_shape();
            p.diverged = None;
        }
        result
    }

    /// Advances both conditions by `count` samples.
    pub fn step(&mut self, count: usize) {
        for p in &mut self.panels {
            p.step(count.min(MAX_SAMPLES_PER_FRAME), self.window);
        }
    }

    fn refresh_due(&self) -> bool {
        self.time() - self.derived_at >= DERIVED_REFRESH_S || self.time() < self.derived_at
    }

    /// Spectra, magnification: everything rendering needs that is derived
    /// from the histories.
    pub fn refresh_derived(&mut self, selected: usize, quantity: Quantity) {
        self.derived_at = self.time();
        let (dt, f_max) = (self.dt(), self.f_max);
        for p in &mut self.panels {
            p.update_spectrum(selected, quantity, dt, f_max);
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
        self.magnification = nice_magnification(0.2 * self.arm.length() / peak.max(1e-12));
    }

    /// Rows of the current window of one condition, for export.
    pub fn window_of(&self, bc: BoundaryCondition) -> Option<&Response> {
        self.panels.iter().find(|p| p.bc() == bc).map(|p| &p.history)
    }
}

/// What is shown, and the requests of the last keys.
#[derive(Debug, Clone)]
pub struct ViewState {
    /// Which joints the displacement chart shows.
    pub visible: [bool; 3],
    /// The joint of the phase portrait and the spectrum (0-based).
    pub selected: usize,
    /// The displayed quantity.
    pub quantity: Quantity,
    /// Whether the clock stands.
    pub paused: bool,
    /// Index into [`SPEEDS`].
    pub speed_index: usize,
    /// Live charts or mode shapes.
    pub view: View,
    /// Whether the help overlay is up.
    pub help: bool,
    /// Index into the settings' themes.
    pub theme_index: usize,
    /// Status line (export results, errors of a key action).
    pub status: String,
    /// Seconds recorded so far, while a recording runs (set by the loop).
    pub recording: Option<f64>,
    /// The rate the simulation achieves, multiple of real time, when it
    /// falls short of the speed asked for (set by the loop's clock).
    pub achieved: Option<f64>,
    /// One y-scale for both columns (side by side, the same quantity
    /// compares at a glance), or each column its own.
    pub shared_scale: bool,
    /// The servo column shows its root locus in place of its spectrum.
    pub locus: bool,
    /// The time cursor (paused only), s.
    pub cursor: Option<f64>,
    /// Seconds of history the displacement chart shows (at most the
    /// history the dashboard keeps, `Settings::window_s`).
    pub window_s: f64,
    /// The spectrum shows `0 .. f_max / spectrum_zoom` (1, 2, 4 ... 64).
    pub spectrum_zoom: u32,
    /// The spectrum's amplitude in dB of its largest value in the band,
    /// down to [`LOG_FLOOR_DB`], rather than linear.
    pub log_amplitude: bool,
    /// The displacement charts' y-scale locked at this excursion (SI
    /// units) of this quantity, in every column: it no longer follows the
    /// data, so a growing or decaying response reads against one scale.
    pub locked_y: Option<(Quantity, f64)>,
    /// The parameter panel, when open.
    pub params: Option<super::params::ParamPanel>,
}

/// The bottom of a spectrum in dB, dB.
pub const LOG_FLOOR_DB: f64 = -80.0;

/// The shortest time window, s.
pub const MIN_WINDOW_S: f64 = 0.5;

/// The largest spectrum zoom.
pub const MAX_SPECTRUM_ZOOM: u32 = 64;

impl ViewState {
    /// The locked excursion of `quantity` (SI units), when the scale is
    /// locked on it (a lock taken on another quantity does not apply).
    pub fn locked_scale(&self, quantity: Quantity) -> Option<f64> {
        self.locked_y
            .and_then(|(q, v)| (q == quantity && v > 0.0 && v.is_finite()).then_some(v))
    }

    /// What the phase portrait and the spectrum show: the elastic part `w`
    /// when the chart shows the absolute `y` (in pinned-free `y` carries the
    /// rigid drift of the free joints, which would squeeze the phase trail
    /// and put the tallest peak at the drift, not at a mode), else the
    /// chart's quantity.
    pub fn vibration(&self) -> Quantity {
        match self.quantity {
            Quantity::AbsoluteDisplacement => Quantity::ElasticDeflection,
            q => q,
        }
    }
}

/// What an action asks of the event loop beyond the state it changes: the
/// loop, which owns the terminal and the files, carries it out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// End the dashboard (a recording in progress is completed first).
    Quit,
    /// Write the displayed window and the screen to files.
    Export,
    /// Give the terminal back to the shell and stop (Ctrl-Z).
    Suspend,
    /// Start or stop a recording.
    ToggleRecord,
    /// Write the scenario as edited to a TOML file (the parameter panel's
    /// Ctrl-S), to rerun headless.
    SaveScenario,
}

/// Settings resolved from flags, the settings file and the defaults.
pub struct Settings {
    /// Themes to cycle through.
    pub themes: Vec<Theme>,
    /// The key table.
    pub keys: Vec<Binding>,
    /// Chart marker.
    pub marker: ratatui::symbols::Marker,
    /// Every symbol of a frame mapped to ASCII (a terminal or locale that
    /// shows no more, or `--marker ascii`).
    pub ascii: bool,
    /// Seconds of history shown in the displacement chart.
    pub window_s: f64,
    /// Mouse reporting on: the wheel zooms the time window, a click on a
    /// displacement chart puts the time cursor there.
    pub mouse: bool,
}

/// The whole dashboard state.
pub struct App {
    /// The simulations.
    pub lab: Lab,
    /// What is shown.
    pub view: ViewState,
    /// Themes, keys, marker, window.
    pub settings: Settings,
    /// Where the running scenario came from (the parameter panel edits it).
    pub source: super::params::Source,
    /// The source as edited, while its models are being built.
    pending_source: Option<super::params::Source>,
    /// The line the parameter panel set, until its build is done.
    panel_edit: Option<String>,
}

impl App {
    /// The dashboard on `scenario` with `settings`, starting with theme `theme_index`.
    /// The dashboard on the scenario `source` gives (a file's text, its
    /// name, the command line's `--set`s): every edit goes on top of it,
    /// so the running scenario is always the source's. `Err`: the config's
    /// message.
    pub fn new(source: super::params::Source, settings: Settings, theme_index: usize) -> Result<App, String> {
        let scenario = source.scenario()?;
        let lab = Lab::new(scenario, settings.window_s);
        let mut app = App {
            lab,
            view: ViewState {
                visible: [true; 3],
                selected: 0,
                quantity: Quantity::AbsoluteDisplacement,
                paused: false,
                speed_index: SPEEDS.iter().position(|s| *s == 1.0).expect("1x speed"),
                view: View::Live,
                help: false,
                theme_index,
                status: String::new(),
                recording: None,
                achieved: None,
                shared_scale: true,
                window_s: settings.window_s,
                spectrum_zoom: 1,
                log_amplitude: false,
                locked_y: None,
                locus: false,
                cursor: None,
                params: None,
            },
            settings,
            source,
            pending_source: None,
            panel_edit: None,
        };
        app.refresh_derived();
        Ok(app)
    }

    /// A key pressed while the parameter panel is open.
    pub fn param_key(&mut self, k: &crossterm::event::KeyEvent) -> Option<Effect> {
        use super::params::Edit;
        let panel = self.view.params.as_mut()?;
        match panel.key(k) {
            Edit::None => {}
            Edit::Close => self.view.params = None,
            Edit::Quit => return Some(Effect::Quit),
            Edit::Save => return Some(Effect::SaveScenario),
            Edit::Apply(line) => {
                let line = line.trim().to_string();
                let message = match self.edit(std::slice::from_ref(&line)) {
                    Ok(in_place) => {
                        self.panel_edit = Some(line.clone());
                        let how = if in_place {
                            "rebuilding in place"
                        } else {
                            "rebuilding, to run from t = 0"
                        };
                        (false, format!("{line} - {how}..."))
                    }
                    Err(e) => (true, e),
                };
                let entries = self.scenario_source().entries();
                if let Some(panel) = &mut self.view.params {
                    panel.entries = entries;
                    panel.message = Some(message);
                }
            }
        }
        None
    }

    /// The source of the scenario as the edits asked so far have it (the
    /// one being built, else the one running): what the panel lists and
    /// what the next edit builds on.
    pub fn scenario_source(&self) -> &super::params::Source {
        self.pending_source.as_ref().unwrap_or(&self.source)
    }

    /// The one way the scenario changes, from a key, the parameter panel
    /// or the mouse: `--set` settings on top of the scenario's source,
    /// checked by the config loader (its messages when refused). Settings
    /// that change only the payload, the damping or the servo gains (what
    /// the keys change) rebuild the models in place, the running state
    /// going on; any other rebuilds and runs from `t = 0`. Whether it is
    /// in place.
    pub fn edit(&mut self, settings: &[String]) -> Result<bool, String> {
        let base = self.scenario_source().clone();
        let (next, scenario) = base.with_all(settings)?;
        let current = base.scenario()?;
        // In place when nothing but the payload, the damping and the servo
        // gains changed (the source's name, which lists the overrides,
        // aside): the models keep their mesh and their state.
        let same = Scenario {
            arm: current.arm.clone(),
            source: current.source.clone(),
            ..scenario.clone()
        };
        let new = &scenario.arm;
        let arm_keys_only = current
            .arm
            .with_payload(new.payload)
            .and_then(|a| a.with_damping(new.damping))
            .and_then(|a| a.with_servo(|j| new.joints()[j].servo))
            .is_ok_and(|a| a == *new);
        let in_place = self.lab.has_arm() && same == current && arm_keys_only;
        if in_place {
            self.lab.request(scenario.arm)?;
        } else {
            self.lab.request_scenario(scenario);
        }
        self.pending_source = Some(next);
        Ok(in_place)
    }

    /// A build asked for by [`App::edit`] finished: the edited source is
    /// the running one once no other build is on its way (`Err`: the last
    /// build failed, the running source stays).
    fn after_build(&mut self, result: &Result<(), String>, restarted: bool) {
        if self.lab.building() {
            return;
        }
        let line = self.panel_edit.take();
        match result {
            Ok(()) => {
                if let Some(next) = self.pending_source.take() {
                    self.source = next;
                }
                if restarted {
                    self.view.cursor = None;
                    self.view.locked_y = None;
                    self.view.selected = self.view.selected.min(self.joints().saturating_sub(1));
                }
                let text = line.map(|l| {
                    if restarted {
                        format!("set {l}: running from t = 0")
                    } else {
                        format!("set {l}: running on")
                    }
                });
                let entries = self.source.entries();
                if let Some(p) = &mut self.view.params {
                    p.entries = entries;
                    if let Some(t) = &text {
                        p.message = Some((false, t.clone()));
                    }
                }
                if let Some(t) = text {
                    self.view.status = t;
                }
            }
            Err(e) => {
                self.pending_source = None;
                let entries = self.source.entries();
                if let Some(p) = &mut self.view.params {
                    p.entries = entries;
                    p.message = Some((true, e.clone()));
                }
            }
        }
    }

    /// The dashboard on `scenario` with the defaults of a fresh install:
    /// every built-in theme (dark first, 256 colours), the default keys,
    /// braille markers, a 10 s window. For tests, benchmarks and examples.
    pub fn with_defaults(source: super::params::Source) -> Result<App, String> {
        use super::theme::{ColorDepth, BUILTIN};
        let themes = BUILTIN
            .iter()
            .map(|(n, _)| Theme::builtin(n, ColorDepth::Indexed256).expect("built-in theme"))
            .collect();
        let settings = Settings {
            themes,
            keys: super::keys::default_table(),
            marker: ratatui::symbols::Marker::Braille,
            ascii: false,
            window_s: 10.0,
            mouse: true,
        };
        let mut app = App::new(source, settings, 0)?;
        app.settle()?;
        Ok(app)
    }

    /// The current theme.
    pub fn theme(&self) -> &Theme {
        &self.settings.themes[self.view.theme_index % self.settings.themes.len()]
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.lab.joints()
    }

    /// Simulation speed, multiple of real time.
    pub fn speed(&self) -> f64 {
        SPEEDS[self.view.speed_index]
    }

    /// Sample interval, s.
    pub fn dt(&self) -> f64 {
        self.lab.dt()
    }

    /// Simulated time of the newest sample, s.
    pub fn time(&self) -> f64 {
        self.lab.time()
    }

    fn refresh_derived(&mut self) {
        self.lab
            .refresh_derived(self.view.selected, self.view.vibration());
    }

    /// A key's new arm, as the settings that give it ([`App::edit`]).
    fn rebuild(&mut self, arm: Result<Arm, crate::error::ModelError>) {
        if !self.lab.has_arm() {
            self.view.status = format!(
                "the {} has no payload, damping or servo to change",
                self.lab.model_label()
            );
            return;
        }
        let result = arm.map_err(|e| e.to_string()).and_then(|arm| {
            let changes = crate::config::arm_changes(self.lab.target_arm(), &arm);
            if changes.is_empty() {
                return Ok(());
            }
            self.edit(&changes).map(|_| ())
        });
        if let Err(e) = result {
            self.view.status = e;
        }
    }

    /// Installs models and a root locus computed in the background;
    /// whether the screen changed.
    pub fn poll(&mut self) -> bool {
        let locus_pending = self.lab.locus_pending();
        let changed = match self.lab.poll() {
            None => false,
            Some(Ok(())) => {
                let restarted = self.lab.take_scenario_change();
                self.after_build(&Ok(()), restarted);
                self.refresh_derived();
                self.want_locus();
                true
            }
            Some(Err(e)) => {
                self.after_build(&Err(e.clone()), false);
                self.view.status = e;
                true
            }
        };
        changed || (locus_pending && !self.lab.locus_pending())
    }

    /// Asks for the root locus of the arm shown, when the servo column shows it.
    fn want_locus(&mut self) {
        if self.view.locus && self.lab.conditions.contains(&BoundaryCondition::Servo) && self.lab.has_arm() {
            self.lab.request_locus(self.lab.arm.clone());
        }
    }

    /// Waits for the models (and the root locus) being built and installs
    /// them (tests, benchmarks).
    pub fn settle(&mut self) -> Result<(), String> {
        let built = self.lab.wait();
        let restarted = self.lab.take_scenario_change();
        self.after_build(&built, restarted);
        built?;
        self.refresh_derived();
        self.want_locus();
        self.lab.wait_locus();
        Ok(())
    }

    /// The first flexible frequency of the columns (pinned-free's when
    /// shown), rad/s: the scale of the gain keys.
    fn first_flexible_omega(&self) -> f64 {
        self.lab
            .panels
            .iter()
            .min_by_key(|p| p.bc() != BoundaryCondition::PinnedFree)
            .and_then(|p| p.modes().iter().find(|m| !m.rigid))
            .map_or(1.0, |m| std::f64::consts::TAU * m.frequency_hz)
    }

    /// The servo gains one step up or down, by the core's rule
    /// ([`locus::step_gains`]), and what the step did, said in the status.
    fn gain_step(&mut self, up: bool) {
        use steps::GAIN_MAX;
        let arm = self.lab.target_arm().clone();
        let kp = arm.joints()[0].servo.kp;
        let servo = locus::step_gains(&arm, self.first_flexible_omega(), up);
        let next = servo[0].kp;
        let note = if next == 0.0 {
            "servo off (kp = 0: the servo condition is pinned-free)".to_string()
        } else if up && next >= GAIN_MAX * (1.0 - 1e-12) {
            format!("servo gain at its limit, kp = {GAIN_MAX:.0e} N m/rad")
        } else if kp <= 0.0 {
            let hint = if self.lab.target_conditions().contains(&BoundaryCondition::Servo) {
                ""
            } else {
                " (c shows the servo column)"
            };
            format!(
                "servo kp = {} N m/rad on every joint, kd for ζ 0.7{hint}",
                gain_text(next)
            )
        } else {
            format!(
                "servo kp x{:.3}: joint 1 kp = {} N m/rad",
                next / kp,
                gain_text(next)
            )
        };
        self.rebuild(arm.with_servo(|j| servo[j]));
        if self.view.status.is_empty() {
            self.view.status = note;
        }
    }

    /// Applies one user action to the state; what it asks of the loop
    /// beyond that (files, the terminal, the process) is the returned effect.
    pub fn apply(&mut self, action: Action) -> Option<Effect> {
        use steps::{
            DAMPING_FACTOR, DAMPING_FIRST, DAMPING_MAX, PAYLOAD_FACTOR, PAYLOAD_FIRST, PAYLOAD_MAX,
            PAYLOAD_ON,
        };
        let k = self.joints();
        let arm = self.lab.target_arm();
        match action {
            Action::ToggleJoint(j) if j < k => self.view.visible[j] = !self.view.visible[j],
            Action::ToggleJoint(_) => self.view.status = format!("the arm has {k} joint(s)"),
            Action::NextJoint | Action::PrevJoint => {
                // The next shown joint (any joint when every one is hidden).
                let step = if action == Action::NextJoint { 1 } else { k - 1 };
                let mut j = self.view.selected;
                for _ in 0..k {
                    j = (j + step) % k;
                    if self.view.visible[j] {
                        break;
                    }
                }
                self.view.selected = j;
                self.refresh_derived();
            }
            Action::TogglePayload => {
                let mut p = arm.payload;
                p.enabled = !p.enabled;
                if p.enabled && p.mass == 0.0 && p.inertia == 0.0 {
                    p.mass = PAYLOAD_ON;
                }
                self.rebuild(arm.with_payload(p));
            }
            Action::PayloadMore | Action::PayloadLess => {
                let mut p = arm.payload;
                let was_on = p.enabled;
                p.enabled = true;
                p.mass = if action == Action::PayloadMore {
                    if p.mass <= 0.0 {
                        PAYLOAD_FIRST
                    } else {
                        (p.mass * PAYLOAD_FACTOR).min(PAYLOAD_MAX)
                    }
                } else {
                    p.mass / PAYLOAD_FACTOR
                };
                let note = if !was_on {
                    format!("payload switched on: {} kg", mass_text(p.mass))
                } else if action == Action::PayloadMore && p.mass >= PAYLOAD_MAX {
                    format!("payload mass at its limit, {PAYLOAD_MAX} kg")
                } else {
                    String::new()
                };
                self.rebuild(arm.with_payload(p));
                if self.view.status.is_empty() {
                    self.view.status = note;
                }
            }
            Action::ToggleDamping => {
                let mut d = arm.damping;
                d.enabled = !d.enabled;
                self.rebuild(arm.with_damping(d));
            }
            Action::DampingMore | Action::DampingLess => {
                let f = if action == Action::DampingMore {
                    DAMPING_FACTOR
                } else {
                    1.0 / DAMPING_FACTOR
                };
                let mut d = arm.damping;
                let was_on = d.enabled;
                d.enabled = true;
                let mut note = (!was_on).then(|| "damping switched on".to_string());
                d.structural = match d.structural {
                    Structural::ModalRatio(z) => {
                        let z = if z <= 0.0 { DAMPING_FIRST } else { z * f };
                        if z > DAMPING_MAX {
                            note = Some(format!("damping ratio at its limit, {DAMPING_MAX}"));
                        }
                        Structural::ModalRatio(z.clamp(0.0, DAMPING_MAX))
                    }
                    Structural::Rayleigh { alpha, beta } => Structural::Rayleigh {
                        alpha: alpha * f,
                        beta: beta * f,
                    },
                };
                self.rebuild(arm.with_damping(d));
                if let (true, Some(n)) = (self.view.status.is_empty(), note) {
                    self.view.status = n;
                }
            }
            Action::CycleQuantity => {
                self.view.quantity = match self.view.quantity {
                    Quantity::AbsoluteDisplacement => Quantity::ElasticDeflection,
                    Quantity::ElasticDeflection => Quantity::JointAngle,
                    _ => Quantity::AbsoluteDisplacement,
                };
                self.refresh_derived();
            }
            Action::TogglePause => {
                self.view.paused = !self.view.paused;
                if !self.view.paused {
                    self.view.cursor = None;
                }
            }
            Action::CursorLeft | Action::CursorRight => self.move_cursor(action == Action::CursorRight),
            Action::Restart => match self.lab.restart() {
                Ok(()) => {
                    self.view.cursor = None;
                    self.refresh_derived();
                }
                Err(e) => self.view.status = e,
            },
            Action::Kick => {
                if let Err(e) = self.lab.kick() {
                    self.view.status = e;
                }
            }
            Action::Slower => self.view.speed_index = self.view.speed_index.saturating_sub(1),
            Action::Faster => self.view.speed_index = (self.view.speed_index + 1).min(SPEEDS.len() - 1),
            Action::CycleTheme => {
                self.view.theme_index = (self.view.theme_index + 1) % self.settings.themes.len();
                self.view.status = format!("theme: {}", self.theme().name);
            }
            Action::Export => return Some(Effect::Export),
            Action::ToggleSharedScale => {
                self.view.shared_scale = !self.view.shared_scale;
                self.view.status = if self.view.shared_scale {
                    "y-scale shared: one scale in every column (s: each its own)".into()
                } else {
                    "y-scale per column: each its own (s: one for all)".into()
                };
            }
            Action::WindowShorter => {
                self.view.window_s = (self.view.window_s / 2.0).max(MIN_WINDOW_S.min(self.settings.window_s));
                self.view.status = format!("time window {} s", crate::error::seconds(self.view.window_s));
            }
            Action::WindowLonger => {
                self.view.window_s = (self.view.window_s * 2.0).min(self.settings.window_s);
                self.view.status = if self.view.window_s >= self.settings.window_s {
                    format!(
                        "time window {} s (all the history kept; --window sets it)",
                        crate::error::seconds(self.view.window_s)
                    )
                } else {
                    format!("time window {} s", crate::error::seconds(self.view.window_s))
                };
            }
            Action::SpectrumZoomIn => {
                self.view.spectrum_zoom = (self.view.spectrum_zoom * 2).min(MAX_SPECTRUM_ZOOM);
            }
            Action::SpectrumZoomOut => self.view.spectrum_zoom = (self.view.spectrum_zoom / 2).max(1),
            Action::ToggleLogAmplitude => self.view.log_amplitude = !self.view.log_amplitude,
            Action::ToggleLockScale => {
                self.view.locked_y = match self.view.locked_y {
                    Some(_) => None,
                    None => Some((self.view.quantity, self.window_peak())),
                };
            }
            Action::CycleColumns if !self.lab.has_arm() => {
                self.view.status = format!("the {} has no servo condition", self.lab.model_label());
            }
            Action::CycleColumns => {
                let now = self.lab.target_conditions().to_vec();
                let i = steps::COLUMNS
                    .iter()
                    .position(|c| *c == now.as_slice())
                    .map_or(0, |i| (i + 1) % steps::COLUMNS.len());
                let next = steps::COLUMNS[i].to_vec();
                let names: Vec<&str> = next.iter().map(|b| b.name()).collect();
                match self.lab.request_conditions(next) {
                    Ok(()) => self.view.status = format!("columns: {} (from t = 0)", names.join(" | ")),
                    Err(e) => self.view.status = e,
                }
            }
            Action::GainUp | Action::GainDown => {
                if self.lab.has_arm() {
                    self.gain_step(action == Action::GainUp);
                } else {
                    self.view.status = format!("the {} has no servo to change", self.lab.model_label());
                }
            }
            Action::ToggleLocus if !self.lab.has_arm() => {
                self.view.status = format!(
                    "the {} has no servo condition, so no root locus",
                    self.lab.model_label()
                );
            }
            Action::ToggleLocus => {
                self.view.locus = !self.view.locus;
                if self.view.locus && !self.lab.target_conditions().contains(&BoundaryCondition::Servo) {
                    self.view.status =
                        "the root locus is drawn in the servo column: press c to show it".into();
                }
                self.want_locus();
            }
            Action::ToggleModes => {
                self.view.view = match self.view.view {
                    View::Live => View::ModeShapes,
                    View::ModeShapes => View::Live,
                }
            }
            Action::ToggleHelp => self.view.help = !self.view.help,
            Action::Params => {
                self.view.help = false;
                let mut panel = super::params::ParamPanel::new(self.source.entries());
                panel.message = Some((
                    false,
                    "Enter edits a row; or type KEY=VALUE for any key --set takes".to_string(),
                ));
                self.view.params = Some(panel);
            }
            Action::Suspend => return Some(Effect::Suspend),
            Action::ToggleRecord => return Some(Effect::ToggleRecord),
            // Esc closes the help, else lifts the time cursor; it never
            // quits (q does).
            Action::Back if self.view.help => self.view.help = false,
            Action::Back => self.view.cursor = None,
            Action::Quit => return Some(Effect::Quit),
        }
        None
    }

    /// The samples of `panel` the displacement charts show: the displayed
    /// time window of its history (what `e` exports).
    pub fn displayed_window(&self, panel: &Panel) -> crate::sim::Response {
        let t0 = (self.time() - self.view.window_s).max(0.0);
        let mut r = panel.history.clone();
        r.drain_front(r.time.partition_point(|t| *t < t0));
        r
    }

    /// The largest excursion of the shown quantity over the displayed window,
    /// every visible joint of every column (SI units).
    pub fn window_peak(&self) -> f64 {
        let t0 = (self.time() - self.view.window_s).max(0.0);
        self.lab
            .panels
            .iter()
            .flat_map(|p| {
                let h = &p.history;
                let from = h.time.partition_point(|t| *t < t0);
                (0..h.joints()).filter(|j| self.view.visible[*j]).map(move |j| {
                    crate::signal::peak_abs(&h.signal(j, self.view.quantity, Derivative::Position)[from..])
                })
            })
            .fold(0.0, f64::max)
    }

    /// Joint `j` (0-based) selected for the phase portrait and the
    /// spectrum, and shown (a click on its label in an arm drawing or in a
    /// legend).
    pub fn select_joint(&mut self, j: usize) {
        if j < self.joints() {
            self.view.selected = j;
            self.view.visible[j] = true;
            self.view.status = format!("joint {} selected (phase, spectrum)", j + 1);
            self.refresh_derived();
        }
    }

    /// The time cursor at `t` (pauses): a click on a displacement chart.
    pub fn cursor_at(&mut self, t: f64) {
        self.view.paused = true;
        self.view.cursor = Some(t);
    }

    /// The time cursor one step (a 200th of the window, at least one
    /// sample) earlier or later, within the history; the first press pauses
    /// and puts it on the newest sample.
    fn move_cursor(&mut self, later: bool) {
        let Some(h) = self.lab.panels.first().map(|p| &p.history) else {
            return;
        };
        let (Some(&t0), Some(&t1)) = (h.time.first(), h.time.last()) else {
            return;
        };
        let t0 = t0.max(t1 - self.view.window_s);
        let step = (self.view.window_s / 200.0).max(self.dt());
        self.view.cursor = Some(match (self.view.paused, self.view.cursor) {
            (true, Some(c)) => (if later { c + step } else { c - step }).clamp(t0, t1),
            _ => t1,
        });
        self.view.paused = true;
    }

    /// The sample of `panel`'s history nearest to the cursor.
    pub fn cursor_index(&self, panel: &Panel) -> Option<usize> {
        let c = self.view.cursor?;
        let t = &panel.history.time;
        if t.is_empty() {
            return None;
        }
        let i = t.partition_point(|x| *x < c).min(t.len() - 1);
        Some(if i > 0 && (t[i - 1] - c).abs() < (t[i] - c).abs() {
            i - 1
        } else {
            i
        })
    }

    /// Moves the simulation clock by `real_dt` seconds of wall time (times
    /// the speed). Returns whether anything changed.
    pub fn advance(&mut self, real_dt: f64) -> bool {
        if self.view.paused || self.lab.panels.iter().all(|p| p.diverged.is_some()) {
            return false;
        }
        let next = self.lab.panels[0].next_sample();
        let target = next as f64 + real_dt * self.speed() / self.dt();
        let count = (target.floor() as u64).saturating_sub(next) as usize;
        if count == 0 {
            return false;
        }
        self.step_samples(count);
        true
    }

    /// Fractional samples owed to the clock are carried by the caller; this
    /// is the number of samples `real_dt` is worth.
    pub fn samples_for(&self, real_dt: f64) -> f64 {
        real_dt * self.speed() / self.dt()
    }

    /// Advances by exactly `count` samples (tests, benchmarks, the clock).
    pub fn step_samples(&mut self, count: usize) {
        if self.view.paused {
            return;
        }
        self.lab.step(count);
        if self.lab.refresh_due() {
            self.refresh_derived();
        }
    }
}

/// A servo gain for titles and messages: three significant digits.
pub fn gain_text(kp: f64) -> String {
    match kp {
        0.0 => "0".into(),
        k if (100.0..1000.0).contains(&k) => format!("{k:.0}"),
        k if (10.0..100.0).contains(&k) => format!("{k:.1}"),
        k if (1.0..10.0).contains(&k) => format!("{k:.2}"),
        k if (0.1..1.0).contains(&k) => format!("{k:.3}"),
        k => format!("{k:.2e}"),
    }
}

/// A payload mass for the header and messages: three decimals, or three
/// significant digits below a gram (never `0.000` for a mass that is not 0).
pub fn mass_text(kg: f64) -> String {
    if kg == 0.0 || kg >= 1e-3 {
        format!("{kg:.3}")
    } else {
        format!("{kg:.2e}")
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
        App::with_defaults(super::super::params::Source::builtin()).unwrap()
    }

    #[test]
    fn payload_toggle_rebuilds_and_changes_frequencies_at_once() {
        let mut a = app();
        a.step_samples(500);
        let f_on = a.lab.panels[1].modes()[0].frequency_hz;
        let t = a.time();
        a.apply(Action::TogglePayload);
        a.settle().unwrap();
        assert!(!a.lab.arm.payload.enabled);
        assert!(
            a.lab.panels[1].modes()[0].frequency_hz > f_on,
            "lighter arm, higher frequency"
        );
        // The simulation continues from the same time and state.
        a.step_samples(10);
        assert!((a.time() - (t + 0.01)).abs() < 1e-9);
        a.apply(Action::PayloadMore);
        a.settle().unwrap();
        assert!(a.lab.arm.payload.enabled && a.lab.arm.payload.mass > 0.05);
    }

    #[test]
    fn damping_keys() {
        let mut a = app();
        a.apply(Action::ToggleDamping);
        a.settle().unwrap();
        assert!(!a.lab.arm.damping.enabled);
        assert!(a
            .lab
            .panels
            .iter()
            .all(|p| p.modes().iter().all(|m| m.damping_ratio == 0.0)));
        a.apply(Action::DampingMore);
        a.settle().unwrap();
        assert!(a.lab.arm.damping.enabled);
        assert_eq!(a.lab.arm.damping.structural, Structural::ModalRatio(0.015));
        a.apply(Action::DampingLess);
        a.settle().unwrap();
        match a.lab.arm.damping.structural {
            Structural::ModalRatio(z) => assert!((z - 0.01).abs() < 1e-15),
            Structural::Rayleigh { .. } => unreachable!(),
        }
    }

    #[test]
    fn joints_selection_quantity_speed_view_help_quit() {
        let mut a = app();
        a.apply(Action::ToggleJoint(1));
        assert_eq!(a.view.visible, [true, false, true]);
        // Joint 2 is hidden: Tab goes 1 -> 3 -> 1 -> 3.
        a.apply(Action::NextJoint);
        a.apply(Action::NextJoint);
        a.apply(Action::NextJoint);
        assert_eq!(a.view.selected, 2);
        a.apply(Action::PrevJoint);
        assert_eq!(a.view.selected, 0);
        a.apply(Action::CycleQuantity);
        assert_eq!(a.view.quantity, Quantity::ElasticDeflection);
        a.apply(Action::Faster);
        assert_eq!(a.speed(), 2.0);
        a.apply(Action::Slower);
        a.apply(Action::Slower);
        assert_eq!(a.speed(), 0.5);
        a.apply(Action::ToggleModes);
        assert_eq!(a.view.view, View::ModeShapes);
        assert_eq!(a.apply(Action::ToggleHelp), None);
        assert_eq!(a.apply(Action::Back), None, "Esc closes the overlay");
        assert!(!a.view.help);
        assert_eq!(
            a.apply(Action::Back),
            None,
            "Esc never quits: a stray Esc loses nothing"
        );
        assert_eq!(a.apply(Action::Quit), Some(Effect::Quit));
        assert_eq!(a.apply(Action::Export), Some(Effect::Export));
        assert_eq!(a.apply(Action::ToggleRecord), Some(Effect::ToggleRecord));
    }

    /// Types `line` into the open parameter panel and presses Enter.
    fn panel_set(a: &mut App, line: &str) {
        use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
        let press = |a: &mut App, code: KeyCode| a.param_key(&KeyEvent::new(code, KeyModifiers::NONE));
        press(a, KeyCode::Char('u'));
        a.param_key(&KeyEvent::new(KeyCode::Char('u'), KeyModifiers::CONTROL));
        for c in line.chars() {
            press(a, KeyCode::Char(c));
        }
        press(a, KeyCode::Enter);
    }

    fn panel_value(a: &App, key: &str) -> String {
        let p = a.view.params.as_ref().expect("the panel is open");
        p.entries
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.clone())
            .unwrap_or_default()
    }

    /// A dashboard started with `--set`s runs their scenario, and the keys
    /// edit on top of it: a payload press on a 12-element mesh rebuilds in
    /// place on that mesh (it once rebuilt the file's 8 elements and was
    /// refused: a running state continues only on the same mesh).
    #[test]
    fn keys_edit_the_command_lines_scenario() {
        let set: Vec<String> = (1..=3).map(|l| format!("link.{l}.elements=12")).collect();
        let mut a = App::with_defaults(super::super::params::Source::builtin_with(&set)).unwrap();
        a.step_samples(100);
        a.apply(Action::TogglePayload);
        a.settle().unwrap();
        assert!(a.view.status.is_empty(), "{}", a.view.status);
        assert!(!a.lab.arm.payload.enabled);
        assert!(a.lab.arm.links().iter().all(|l| l.elements == 12));
        assert!((a.time() - 0.1).abs() < 1e-9, "in place");
    }

    /// Keys, the parameter panel and `r` edit one scenario: the panel lists
    /// what the keys set, a panel edit keeps it, and the running model is
    /// the scenario the panel shows. Before, `+` changed the running arm
    /// only, the panel still said `payload.mass=0.05`, and setting
    /// `simulation.duration` there put the payload back.
    #[test]
    fn keys_and_the_panel_edit_one_scenario() {
        let mut a = app();
        a.step_samples(200);
        a.apply(Action::PayloadMore);
        a.apply(Action::PayloadMore);
        a.settle().unwrap();
        let mass = a.lab.arm.payload.mass;
        assert!((mass - 0.05 * 1.25 * 1.25).abs() < 1e-15, "{mass}");
        assert!((a.time() - 0.2).abs() < 1e-9, "a key rebuilds in place");
        a.apply(Action::Params);
        assert_eq!(
            panel_value(&a, "payload.mass"),
            format!("{mass:?}"),
            "the panel shows the keys' edit"
        );
        // A key that is not the arm's restarts, and keeps the keys' edits.
        panel_set(&mut a, "simulation.duration=5");
        a.settle().unwrap();
        assert_eq!(a.lab.scenario.duration, 5.0);
        assert_eq!(
            a.lab.arm.payload.mass, mass,
            "the payload stays as the keys set it"
        );
        assert_eq!(panel_value(&a, "payload.mass"), format!("{mass:?}"));
        assert!(a.view.status.contains("running from t = 0"), "{}", a.view.status);
        // An arm key from the panel rebuilds in place, as the keys do.
        a.step_samples(300);
        let t = a.time();
        panel_set(&mut a, "payload.mass=0.1");
        a.settle().unwrap();
        assert!((a.time() - t).abs() < 1e-9, "in place: {} vs {t}", a.time());
        assert_eq!(a.lab.arm.payload.mass, 0.1);
        assert!(a.view.status.contains("running on"), "{}", a.view.status);
        // Close the panel, restart, step with a key: all one scenario.
        a.apply(Action::Back);
        a.view.params = None;
        a.apply(Action::Restart);
        a.apply(Action::PayloadMore);
        a.apply(Action::ToggleDamping);
        a.settle().unwrap();
        assert_eq!(a.lab.arm.payload.mass, 0.1 * 1.25);
        assert!(!a.lab.arm.damping.enabled);
        a.apply(Action::Params);
        assert_eq!(panel_value(&a, "payload.mass"), format!("{:?}", 0.1 * 1.25));
        assert_eq!(panel_value(&a, "damping.enabled"), "false");
        assert_eq!(panel_value(&a, "simulation.duration"), "5");
        // The running model is the scenario the panel's source gives.
        let from_source = a.scenario_source().scenario().unwrap();
        assert_eq!(from_source.arm, a.lab.arm);
        assert_eq!(from_source.duration, a.lab.scenario.duration);
        // And it saves as a file that loads as that scenario.
        let text = a.scenario_source().file_text().unwrap();
        let again = crate::config::parse(&text, "saved.toml", &[]).unwrap();
        assert_eq!(again.arm, a.lab.arm);
        assert_eq!(again.duration, 5.0);
    }

    /// `e` exports what the charts show: the displayed window, not the
    /// whole history kept; `s` says which scale mode it turned on.
    #[test]
    fn export_takes_the_displayed_window_and_s_says_its_mode() {
        let mut a = app();
        a.step_samples(3000);
        for _ in 0..3 {
            a.apply(Action::WindowShorter);
        }
        assert_eq!(a.view.window_s, 1.25);
        for p in &a.lab.panels {
            let r = a.displayed_window(p);
            // [t - 1.25, t] at 1 ms, both ends included, as the chart draws it.
            assert_eq!(r.len(), 1251, "{}", p.bc());
            assert!(r.time[0] >= a.time() - 1.25 - 1e-9);
            assert_eq!(r.time.last(), p.history.time.last());
            assert!(p.history.len() > 2900);
        }
        a.apply(Action::ToggleSharedScale);
        assert!(a.view.status.contains("per column"), "{}", a.view.status);
        a.apply(Action::ToggleSharedScale);
        assert!(a.view.status.contains("shared"), "{}", a.view.status);
    }

    /// Tab skips hidden joints; the limits and the keys that switch payload
    /// or damping back on say so; tiny masses do not show as 0.000.
    #[test]
    fn selection_limits_and_switches_are_said() {
        let mut a = app();
        a.apply(Action::ToggleJoint(1));
        a.apply(Action::NextJoint);
        assert_eq!(a.view.selected, 2, "joint 2 is hidden");
        a.apply(Action::PrevJoint);
        assert_eq!(a.view.selected, 0);
        a.apply(Action::TogglePayload);
        a.settle().unwrap();
        a.apply(Action::PayloadMore);
        assert!(a.view.status.contains("payload switched on"), "{}", a.view.status);
        a.settle().unwrap();
        for _ in 0..40 {
            a.view.status.clear();
            a.apply(Action::PayloadMore);
        }
        assert!(a.view.status.contains("limit"), "{}", a.view.status);
        a.apply(Action::ToggleDamping);
        a.settle().unwrap();
        a.view.status.clear();
        a.apply(Action::DampingMore);
        assert!(a.view.status.contains("damping switched on"), "{}", a.view.status);
        assert_eq!(mass_text(0.05), "0.050");
        assert_eq!(mass_text(2.6e-5), "2.60e-5");
        assert_eq!(mass_text(0.0), "0.000");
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

    /// `r` restarts the models it has: no build.
    #[test]
    fn restart_does_not_rebuild() {
        let mut a = app();
        a.step_samples(700);
        a.apply(Action::Restart);
        assert!(!a.lab.building(), "a restart builds nothing");
        assert_eq!(a.time(), 0.0);
    }

    /// A rebuild in the background leaves the old models running until it
    /// is installed, then continues from their state at that moment.
    #[test]
    fn a_background_rebuild_continues_from_the_running_state() {
        let mut a = app();
        a.step_samples(400);
        a.apply(Action::TogglePayload);
        assert!(a.lab.building());
        a.step_samples(100);
        assert!((a.time() - 0.5).abs() < 1e-9, "the old models ran on");
        a.settle().unwrap();
        assert!(!a.lab.arm.payload.enabled);
        a.step_samples(10);
        assert!((a.time() - 0.51).abs() < 1e-9, "{}", a.time());
    }

    #[test]
    fn kick_adds_the_disturbance_to_the_running_state() {
        let mut a = app();
        a.step_samples(3000);
        let tip = |a: &App| match &a.lab.panels[1].shape {
            Shape::Straight(points) => points.last().unwrap().1,
            other => panic!("a straight arm, got {other:?}"),
        };
        let before = tip(&a);
        a.apply(Action::Kick);
        let after = tip(&a);
        assert!((after - before - 0.02).abs() < 1e-6, "{before} -> {after}");
    }

    #[test]
    fn history_is_bounded_by_the_window() {
        let mut a = app();
        for _ in 0..30 {
            a.step_samples(1000);
        }
        assert!(a.lab.panels[0].history.len() <= 10_000 + 10_000 / 8);
        assert!((a.time() - 30.0).abs() < 1e-9);
    }

    #[test]
    fn the_paper_modal_model_runs_in_the_dashboard() {
        let s = super::super::params::Source::file(std::path::Path::new("configs/paper-tables.toml"), &[]).unwrap();
        let mut a = App::with_defaults(s).unwrap();
        a.step_samples(250);
        let p = &a.lab.panels[0];
        assert!(!p.engine.has_arm());
        // y1 = 0.85 exp(-0.08 t) cos(1.4 t) at t = 2.5 s (sample 250 at 10 ms).
        let y = p
            .history
            .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
        let t: f64 = 2.5;
        assert!((y.last().unwrap() - 0.85 * (-0.08 * t).exp() * (1.4 * t).cos()).abs() < 1e-12);
        assert!((a.lab.panels[1].modes()[0].damped_frequency_hz - 3.2 / std::f64::consts::TAU).abs() < 1e-12);
        // Payload and damping keys explain instead of changing anything.
        a.apply(Action::TogglePayload);
        a.settle().unwrap();
        assert!(a.view.status.contains("modal model"));
        // A kick restarts the curves from their amplitude.
        a.apply(Action::Kick);
        a.step_samples(1);
        let y = a.lab.panels[0]
            .history
            .signal(0, Quantity::AbsoluteDisplacement, Derivative::Position);
        assert_eq!(*y.last().unwrap(), 0.85);
    }

    /// `c` cycles the column sets; a new set starts from t = 0 with one
    /// panel per condition in order.
    #[test]
    fn columns_cycle_through_the_sets() {
        let mut a = app();
        a.step_samples(300);
        for expect in &steps::COLUMNS[1..] {
            a.apply(Action::CycleColumns);
            a.settle().unwrap();
            let got: Vec<BoundaryCondition> = a.lab.panels.iter().map(Panel::bc).collect();
            assert_eq!(got, *expect);
            assert_eq!(a.time(), 0.0, "a new set of columns starts at t = 0");
        }
        a.apply(Action::CycleColumns);
        a.settle().unwrap();
        assert_eq!(a.lab.conditions, BoundaryCondition::BOTH);
    }

    /// `g` from no gain starts at GAIN_FIRST J1 w1^2, then steps by
    /// 10^(1/4); the servo column's frequencies rise with it and the run
    /// continues from the same time; `G` back below the floor is kp = 0.
    #[test]
    fn gain_keys_step_the_servo_and_rebuild_in_place() {
        let mut a = app();
        a.apply(Action::CycleColumns); // pinned-free | servo
        a.settle().unwrap();
        let f0 = a.lab.panels[1].modes()[3].frequency_hz;
        a.view.status.clear(); // as the key loop does before each key
        a.apply(Action::GainUp);
        a.settle().unwrap();
        let kp1 = a.lab.arm.joints()[0].servo.kp;
        assert!(kp1 > 0.0 && a.lab.arm.joints().iter().all(|j| j.servo.kp == kp1));
        assert!(a.view.status.contains("servo kp"), "{}", a.view.status);
        a.step_samples(200);
        let t = a.time();
        for _ in 0..8 {
            a.apply(Action::GainUp);
        }
        a.settle().unwrap();
        let kp9 = a.lab.arm.joints()[0].servo.kp;
        assert!(
            (kp9 / kp1 - 100.0).abs() < 1e-9,
            "eight steps are two decades: {kp9} / {kp1}"
        );
        // kd follows sqrt(kp): each rigid servo mode keeps its damping
        // ratio kd / (2 sqrt(kp J)), 0.7 from the first step on.
        let inertia = locus::joint_inertia(&a.lab.arm);
        for (j, joint) in a.lab.arm.joints().iter().enumerate() {
            let zeta = joint.servo.kd / (2.0 * (joint.servo.kp * inertia[j]).sqrt());
            assert!((zeta - 0.7).abs() < 1e-9, "joint {j}: zeta {zeta}");
        }
        assert!((a.time() - t).abs() < 1e-12, "the run continues");
        let f9 = a.lab.panels[1].modes()[3].frequency_hz;
        assert!(f9 > f0, "a stiffer servo raises the frequencies: {f0} -> {f9}");
        for _ in 0..40 {
            a.apply(Action::GainDown);
        }
        a.settle().unwrap();
        assert_eq!(a.lab.arm.joints()[0].servo.kp, 0.0);
        assert!(
            a.lab.panels[1].modes()[0].rigid,
            "no gain: pinned-free's rigid modes"
        );
    }

    /// `l` computes the servo column's root locus in the background; its
    /// current poles follow the gain.
    #[test]
    fn the_root_locus_follows_the_gain() {
        let mut a = app();
        a.apply(Action::CycleColumns);
        a.apply(Action::ToggleLocus);
        a.settle().unwrap();
        let before = a.lab.locus.as_ref().expect("a locus").current.clone();
        assert_eq!(
            a.lab.locus.as_ref().unwrap().locus.points.len(),
            steps::LOCUS_GAINS
        );
        a.apply(Action::GainUp);
        a.settle().unwrap();
        let view = a.lab.locus.as_ref().unwrap();
        assert_eq!(view.arm, a.lab.arm);
        assert_ne!(view.current, before);
    }

    /// Left pauses and puts the cursor on the newest sample, then steps it
    /// back; the readout's sample and the arm follow it; space resumes and
    /// lifts it, Esc lifts it too.
    #[test]
    fn the_time_cursor_scrubs_the_history() {
        let mut a = app();
        a.step_samples(3000);
        a.apply(Action::CursorLeft);
        assert!(a.view.paused);
        assert_eq!(a.view.cursor, Some(a.time()));
        for _ in 0..20 {
            a.apply(Action::CursorLeft);
        }
        let c = a.view.cursor.unwrap();
        assert!((c - (a.time() - 20.0 * 10.0 / 200.0)).abs() < 1e-9, "{c}");
        let p = &a.lab.panels[1];
        let i = a.cursor_index(p).unwrap();
        assert!((p.history.time[i] - c).abs() <= 0.5e-3 + 1e-12);
        // The arm drawn at the cursor is the one recorded nearest to it (every
        // SHAPE_INTERVAL_S), not the one now.
        let then = p.shape_at(Some(c));
        assert_ne!(then, &p.shape, "the arm moved in the last second");
        let nearest = p
            .shapes
            .iter()
            .map(|(t, _)| (t - c).abs())
            .fold(f64::INFINITY, f64::min);
        assert!(nearest <= 0.5 * SHAPE_INTERVAL_S + 1e-9, "{nearest}");
        for _ in 0..1000 {
            a.apply(Action::CursorLeft);
        }
        assert!(
            a.view.cursor.unwrap() >= a.time() - 10.0 - 1e-9,
            "stays in the window"
        );
        a.apply(Action::Back);
        assert_eq!(a.view.cursor, None);
        a.apply(Action::CursorRight);
        a.apply(Action::TogglePause);
        assert!(!a.view.paused && a.view.cursor.is_none());
    }

    #[test]
    fn gain_text_has_three_digits() {
        assert_eq!(gain_text(562.694), "563");
        assert_eq!(gain_text(56.2694), "56.3");
        assert_eq!(gain_text(0.0), "0");
        assert_eq!(gain_text(1.5e-3), "1.50e-3");
    }

    #[test]
    fn magnification_steps() {
        assert_eq!(nice_magnification(0.3), 1.0);
        assert_eq!(nice_magnification(37.0), 20.0);
        assert_eq!(nice_magnification(5.0), 5.0);
        assert_eq!(nice_magnification(1999.0), 1000.0);
    }
}
