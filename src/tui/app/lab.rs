//! The simulations behind the dashboard: one [`Panel`] per condition, each
//! over an [`Engine`], and the [`Lab`] that builds their models on other
//! threads and keeps what the charts derive from their histories.

use crate::engine::{Engine, Shape};
use crate::locus::{self, Locus};
use crate::model::{Arm, BoundaryCondition};
use crate::scenario::Scenario;
use crate::signal::{self, Peak};
use crate::sim::{Derivative, Quantity, Response};

use super::{
    nice_magnification, steps, DERIVED_REFRESH_S, MAX_SAMPLES_PER_FRAME, SHAPE_INTERVAL_S, SPECTRUM_SAMPLES,
};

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
    /// Whether this run has said that its floating frames are too few for
    /// the deflection reached (once a run: docs/physics.md §8).
    pub frames_warned: bool,
    /// The measured torques held on the engine (`--measured` with inputs).
    held: Option<Vec<f64>>,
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
            frames_warned: false,
            held: None,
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

    /// As [`Panel::step`], with the joint torques `torque(t)` held over
    /// each sample from `t` (a measured input): the samples go in runs of
    /// equal torques, each held once.
    fn step_driven(
        &mut self,
        count: usize,
        window: usize,
        torque: &dyn Fn(f64) -> Vec<f64>,
    ) -> Result<(), String> {
        let dt = self.engine.dt();
        let mut left = count;
        while left > 0 && self.diverged.is_none() {
            let k = self.engine.next_sample();
            let u = torque(k as f64 * dt);
            if self.held.as_ref() != Some(&u) {
                self.engine.hold_torques(&u).map_err(|e| e.to_string())?;
                self.held = Some(u.clone());
            }
            let mut n = 1;
            while n < left && torque((k + n as u64) as f64 * dt) == u {
                n += 1;
            }
            self.step(n, window);
            left -= n;
        }
        Ok(())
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
    fn start(arm: Arm, cutoff_hz: f64, waker: &WakerSlot) -> LocusJob {
        let a = arm.clone();
        let job = spawn_job(waker, move || {
            let (locus, current) = locus::locus_and_poles(&a, steps::LOCUS_GAINS, cutoff_hz)?;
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
    /// The models are driven by a measured input ([`Lab::step_driven`]):
    /// no sample is shown before the first driven step, whose torque it
    /// must carry.
    pub driven: bool,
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
            driven: false,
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

    /// The time response's modal cutoff, Hz (the locus is solved on the
    /// same modes).
    fn cutoff_hz(&self) -> f64 {
        self.scenario.solver.cutoff_hz(self.scenario.sample_interval)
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
            self.locus_job = Some(LocusJob::start(arm, self.cutoff_hz(), &self.waker));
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
            self.locus_job = Some(LocusJob::start(next, self.cutoff_hz(), &self.waker));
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
            let like = p.engine.new_response(0);
            if like.names != p.history.names {
                // Other columns (a controller's sensors listed anew): the
                // history starts again, its columns the new engine's.
                p.history = p.engine.new_response(self.window + self.window / 8);
            }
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
        if self.driven {
            return;
        }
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
            p.frames_warned = false;
            p.held = None;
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

    /// As [`Lab::step`], every condition driven by the joint torques
    /// `torque(t)` (a measured input).
    pub fn step_driven(&mut self, count: usize, torque: &dyn Fn(f64) -> Vec<f64>) -> Result<(), String> {
        let mut result = Ok(());
        for p in &mut self.panels {
            if let Err(e) = p.step_driven(count.min(MAX_SAMPLES_PER_FRAME), self.window, torque) {
                result = Err(format!("{}: {e}", p.bc()));
            }
        }
        result
    }

    pub(super) fn refresh_due(&self) -> bool {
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
