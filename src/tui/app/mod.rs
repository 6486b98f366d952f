//! Dashboard state, in three parts: the [`Lab`] (the scenario, the arm as
//! the keys changed it, one [`Panel`] per boundary condition with its
//! engine and history; no terminal types), the [`ViewState`] (what is shown)
//! and the [`Settings`] (themes, keys, markers, window). Keys become
//! [`Action`]s, [`App::apply`] changes the state, [`App::advance`] moves the
//! simulation clock; rendering (`ui.rs`) only reads.

use crate::locus;
use crate::model::{Arm, BoundaryCondition, Structural};
use crate::scenario::Scenario;
use crate::sim::{Derivative, Quantity};

mod lab;

pub use lab::{Lab, LocusView, Panel, Waker};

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
    /// The measured trace drawn over the simulations (`--measured`).
    pub measured: Option<super::measured::Trace>,
    /// Where following the measured file goes on from (its byte offset).
    pub follow_from: u64,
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
            measured: None,
            follow_from: 0,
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
            Action::CycleController => {
                let current = self
                    .scenario_source()
                    .scenario()
                    .ok()
                    .and_then(|s| s.control.map(|c| c.law.name()));
                let next = match current {
                    None => "pd",
                    Some("pd") => "lqr",
                    Some(_) => "none",
                };
                let setting = format!("control.kind={next}");
                match self.edit(std::slice::from_ref(&setting)) {
                    Ok(_) => {
                        self.panel_edit = Some(setting);
                        self.view.status = format!("controller {next}: building");
                    }
                    Err(e) => self.view.status = e,
                }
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

    /// The largest measured excursion of the chart's quantity in the
    /// displayed window, over the shown joints (0 without a trace).
    pub fn measured_peak(&self) -> f64 {
        let (Some(trace), Some(p)) = (&self.measured, self.lab.panels.first()) else {
            return 0.0;
        };
        let t1 = self.time();
        let t0 = (t1 - self.view.window_s).max(0.0);
        let h = &p.history;
        (0..h.joints())
            .filter(|j| self.view.visible[*j])
            .filter_map(|j| h.layout().index(j, self.view.quantity, Derivative::Position))
            .filter_map(|c| trace.window(&h.names[c], t0, t1))
            .map(|(_, x)| crate::signal::peak_abs(x))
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

    /// Rows (or an error) of the followed measured file.
    pub fn take_measured(&mut self, f: super::measured::Follow) {
        let Some(trace) = &mut self.measured else { return };
        let result = match f {
            super::measured::Follow::Rows(rows) => trace.push(rows),
            super::measured::Follow::Error(e) => Err(e),
        };
        if let Err(e) = result {
            self.view.status = format!("measured: {e}");
        }
    }

    /// How many of `count` samples the simulations may take now: following
    /// a measured file, never past its newest row (the input and the
    /// comparison are not there yet).
    fn samples_allowed(&self, count: usize) -> usize {
        let Some(trace) = self.measured.as_ref().filter(|m| m.following) else {
            return count;
        };
        let Some(last) = trace.last_time() else { return 0 };
        let Some(next) = self.lab.panels.first().map(Panel::next_sample) else {
            return count;
        };
        // Samples `next .. =floor(last / dt)` are covered by the data.
        let covered = ((last / self.dt()) * (1.0 + 1e-12)).floor() as u64 + 1;
        count.min(covered.saturating_sub(next) as usize)
    }

    /// Advances by exactly `count` samples (tests, benchmarks, the clock);
    /// following a measured file, at most to its newest row.
    pub fn step_samples(&mut self, count: usize) {
        if self.view.paused {
            return;
        }
        let count = self.samples_allowed(count);
        if count == 0 {
            return;
        }
        match self.measured.as_ref().filter(|m| m.drives()) {
            Some(trace) => {
                if let Err(e) = self.lab.step_driven(count, &|t| trace.torques_at(t)) {
                    self.view.status = format!("measured input: {e}");
                }
            }
            None => self.lab.step(count),
        }
        // A nonlinear run whose deflection leaves what its frames hold says
        // so once, as `flexarm run` does on stderr.
        for p in &mut self.lab.panels {
            if !p.frames_warned {
                if let Some(w) =
                    flexarm_setup::summary::integration_warnings(p.bc(), p.engine.step_count().as_ref()).pop()
                {
                    p.frames_warned = true;
                    self.view.status = format!("warning: {w}");
                }
            }
        }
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
mod tests;
