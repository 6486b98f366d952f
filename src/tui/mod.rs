//! The live dashboard: pinned-free and clamped-free side by side.
//!
//! Simulation clock and frame clock are separate: the models step at the
//! scenario's sample interval, as many samples as wall time times speed
//! asks for; the screen redraws at most `fps` times a second, only when
//! something changed (never while paused and idle). Frames go through a
//! buffered writer, bracketed in synchronized-update escapes, and ratatui
//! sends only the cells that changed.
//!
//! The terminal is restored on quit, on error (the guard's `Drop`), on panic
//! (a panic hook) and on SIGTERM/SIGHUP: a watchdog thread receives the
//! signal and asks the loop to stop; if the loop has not finished within
//! [`SIGNAL_GRACE`], the watchdog restores what it can and exits the
//! process itself. Either way the exit status is 128 + the signal number.
//! One input path: a reader thread ([`input`]) waits on the terminal,
//! decodes its keys, mouse events and resizes and sends them into one
//! channel, with its word that the terminal is gone, the signal thread's
//! signals and the background builds' completions; the loop waits on that channel or the frame tick, maps
//! keys to actions and actions to effects ([`app::Effect`]) that it
//! carries out. The models are stepped within a share of each frame
//! (half of it): a model too slow for the speed asked for slows the
//! simulation (the header then says the rate achieved), never the input.

pub mod app;
pub mod caps;
pub mod input;
pub mod keys;
pub mod measured;
pub mod params;
pub mod record;
pub mod settings;
pub mod theme;
pub mod ui;

use std::io::{BufWriter, IsTerminal, Stdout, Write};
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use crossterm::event::{self, Event, KeyEventKind};
use crossterm::terminal::{BeginSynchronizedUpdate, EndSynchronizedUpdate};
use crossterm::{cursor, execute, queue, terminal};
use ratatui::backend::CrosstermBackend;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::symbols::Marker;
use ratatui::Terminal;

use crate::export::{self, Batch};
use app::{App, Effect};
use theme::{ColorDepth, Theme};

/// Options from the command line (each beats the settings file).
#[derive(Debug, Default, Clone)]
pub struct Options {
    pub theme: Option<String>,
    pub fps: Option<u32>,
    pub marker: Option<String>,
    pub window: Option<f64>,
    /// Mouse reporting (off: `--no-mouse`).
    pub mouse: bool,
    /// A measured trace to draw over the simulations (`--measured`).
    pub measured: Option<std::path::PathBuf>,
    /// Follow the measured file as it grows (`--follow`).
    pub follow: bool,
}

/// A chart marker by name, and whether it asks for ASCII (`ascii`: dots,
/// then every symbol of the frame mapped to ASCII, see [`caps`]).
pub fn parse_marker(s: &str) -> Result<(Marker, bool), String> {
    match s {
        "braille" => Ok((Marker::Braille, false)),
        "dot" => Ok((Marker::Dot, false)),
        "halfblock" => Ok((Marker::HalfBlock, false)),
        "ascii" => Ok((Marker::Dot, true)),
        other => Err(format!(
            "marker \"{other}\" is not one of braille, dot, halfblock, ascii"
        )),
    }
}

/// Everything the dashboard needs, resolved from flags, settings and the
/// environment; errors are usage errors.
pub fn build_app(source: params::Source, opts: &Options) -> Result<(App, u32), String> {
    let settings = settings::load()?;
    let caps = caps::from_env()?;
    let depth = ColorDepth::detect();
    let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty())
        || (caps.monochrome && opts.theme.is_none());
    let mut themes: Vec<Theme> = theme::BUILTIN
        .iter()
        .map(|(n, _)| Theme::builtin(n, depth).expect("built-in theme"))
        .collect();
    let wanted = if no_color {
        "mono".to_string()
    } else {
        opts.theme
            .clone()
            .or(settings.theme.clone())
            .unwrap_or_else(|| "dark".into())
    };
    let theme_index = if let Some(i) = themes.iter().position(|t| t.name == wanted) {
        i
    } else {
        themes.push(Theme::load(&wanted, depth)?);
        themes.len() - 1
    };
    let fps = opts.fps.or(settings.fps).unwrap_or(30);
    if !(1..=120).contains(&fps) {
        return Err(format!("--fps {fps}: allowed 1 to 120"));
    }
    // A marker asked for by name beats what the terminal suggests.
    let asked = opts.marker.as_deref().or(settings.marker.as_deref());
    let (marker, ascii) = match asked {
        Some(m) => parse_marker(m)?,
        None if caps.ascii => parse_marker("ascii")?,
        None => parse_marker("braille")?,
    };
    let window = opts.window.or(settings.window).unwrap_or(10.0);
    if !(window.is_finite() && (0.5..=120.0).contains(&window)) {
        return Err(format!("--window {window}: allowed 0.5 to 120 s"));
    }
    let overrides: Vec<(String, String)> = settings.keys.into_iter().collect();
    let keys = keys::table_with(&overrides)?;
    let settings = app::Settings {
        themes,
        keys,
        marker,
        ascii,
        window_s: window,
        mouse: opts.mouse,
    };
    let joints = source.scenario()?.arm.joint_count();
    let measured = match &opts.measured {
        Some(path) => Some(measured::Trace::load(path, joints, opts.follow)?),
        None if opts.follow => return Err("--follow needs --measured FILE.csv (the file to follow)".into()),
        None => None,
    };
    let mut app = App::new(source, settings, theme_index)?;
    if !caps.reason.is_empty() {
        app.view.status = format!("{} (--marker and --theme override)", caps.reason);
    }
    if let Some((trace, offset)) = measured {
        app.follow_from = offset;
        app.lab.driven = trace.drives();
        app.measured = Some(trace);
    }
    Ok((app, fps))
}

/// Restores the terminal when dropped.
struct Guard;

fn restore() {
    let mut out = std::io::stdout();
    let _ = execute!(
        out,
        EndSynchronizedUpdate,
        event::DisableMouseCapture,
        terminal::LeaveAlternateScreen,
        cursor::Show
    );
    let _ = terminal::disable_raw_mode();
}

impl Guard {
    fn enter(mouse: bool) -> std::io::Result<Guard> {
        terminal::enable_raw_mode()?;
        let guard = Guard;
        execute!(std::io::stdout(), terminal::EnterAlternateScreen, cursor::Hide)?;
        if mouse {
            execute!(std::io::stdout(), event::EnableMouseCapture)?;
        }
        Ok(guard)
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        restore();
    }
}

/// How long the loop may take to stop after SIGTERM/SIGHUP before the
/// watchdog exits the process.
pub const SIGNAL_GRACE: Duration = Duration::from_millis(500);

/// How long a paused, idle dashboard sleeps between looks at its clock
/// (input, resizes, finished builds and signals wake it at once).
const IDLE_WAIT: Duration = Duration::from_secs(1);

/// What reaches the event loop, from every source, through one channel.
enum Msg {
    /// A key, a mouse event or a resize (the reader thread).
    Input(Event),
    /// A background build or root locus finished.
    Built,
    /// SIGTERM or SIGHUP (the signal thread; the number is kept for the
    /// exit status there).
    Signal,
    /// The terminal is gone, or reading it failed.
    Gone(String),
    /// Rows of the followed measured file, or its error.
    Measured(measured::Follow),
}

/// Runs the dashboard until the user quits. `Err` is a message for stderr.
/// After SIGTERM or SIGHUP the process exits with 128 + the signal number.
pub fn run(app: App, fps: u32) -> Result<(), String> {
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        return Err("not a terminal".into());
    }
    let (tx, rx) = mpsc::channel::<Msg>();
    // The signal received (0: none), and whether the loop has finished.
    let signal = Arc::new(AtomicI32::new(0));
    let finished = Arc::new(AtomicBool::new(false));
    let mut signals =
        signal_hook::iterator::Signals::new([signal_hook::consts::SIGTERM, signal_hook::consts::SIGHUP])
            .map_err(|e| format!("signal handler: {e}"))?;
    let signals_handle = signals.handle();
    let watchdog = {
        let (signal, finished, tx) = (Arc::clone(&signal), Arc::clone(&finished), tx.clone());
        std::thread::spawn(move || {
            if let Some(sig) = signals.forever().next() {
                signal.store(sig, Ordering::SeqCst);
                let _ = tx.send(Msg::Signal);
                std::thread::sleep(SIGNAL_GRACE);
                if !finished.load(Ordering::SeqCst) {
                    restore();
                    std::process::exit(128 + sig);
                }
            }
        })
    };
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        restore();
        default_hook(info);
    }));
    // Stale recordings of dead dashboards in the working directory.
    export::remove_stale_temporaries(std::path::Path::new("."));
    let guard = Guard::enter(app.settings.mouse).map_err(|e| format!("cannot set up the terminal: {e}"))?;
    {
        let tx = tx.clone();
        input::spawn_reader(move |i| {
            tx.send(match i {
                input::Input::Event(e) => Msg::Input(e),
                input::Input::Gone(why) => Msg::Gone(why),
            })
            .is_ok()
        })
        .map_err(|e| format!("cannot read the terminal: {e}"))?;
    }
    if let Some(trace) = app.measured.as_ref().filter(|m| m.following) {
        let tx = tx.clone();
        measured::spawn_follower(trace.path.clone(), app.follow_from, trace.rows + 1, move |f| {
            tx.send(Msg::Measured(f)).is_ok()
        });
    }
    app.lab.set_waker(Arc::new(move || {
        let _ = tx.send(Msg::Built);
    }));
    let backend = CrosstermBackend::new(BufWriter::with_capacity(1 << 16, std::io::stdout()));
    let mut term = Terminal::new(backend).map_err(|e| e.to_string())?;
    let result = event_loop(&mut term, app, fps, &rx);
    drop(term);
    drop(guard);
    finished.store(true, Ordering::SeqCst);
    let sig = signal.load(Ordering::SeqCst);
    if sig != 0 {
        std::process::exit(128 + sig);
    }
    signals_handle.close();
    let _ = watchdog.join();
    result
}

fn draw(term: &mut Terminal<CrosstermBackend<BufWriter<Stdout>>>, app: &App) -> std::io::Result<()> {
    queue!(term.backend_mut(), BeginSynchronizedUpdate)?;
    term.draw(|f| {
        f.render_widget(app, f.area());
        if app.settings.ascii {
            caps::asciify(f.buffer_mut());
        }
    })?;
    queue!(term.backend_mut(), EndSynchronizedUpdate)?;
    term.backend_mut().flush()
}

/// Ctrl-Z: the terminal as the shell had it, the process stopped by
/// SIGTSTP (as a shell's job control does); on SIGCONT (`fg`) the
/// dashboard's terminal modes come back and the whole screen is redrawn.
fn suspend(term: &mut Terminal<CrosstermBackend<BufWriter<Stdout>>>, mouse: bool) -> std::io::Result<()> {
    restore();
    #[cfg(unix)]
    {
        let _ = signal_hook::low_level::raise(signal_hook::consts::SIGTSTP);
    }
    terminal::enable_raw_mode()?;
    execute!(std::io::stdout(), terminal::EnterAlternateScreen, cursor::Hide)?;
    if mouse {
        execute!(std::io::stdout(), event::EnableMouseCapture)?;
    }
    // Cleared and drawn whole at the next frame. Not `Terminal::clear`: it
    // asks the terminal for the cursor position, whose answer the reader
    // thread would take as input.
    let area = screen_area(term)?;
    term.resize(area)
}

/// The screen's area now.
fn screen_area(term: &Terminal<CrosstermBackend<BufWriter<Stdout>>>) -> std::io::Result<Rect> {
    let size = term.size()?;
    Ok(Rect::new(0, 0, size.width, size.height))
}

/// What one input event does: the state it changes (through the key table,
/// the parameter panel or the mouse) and the effect it asks for.
fn on_input(app: &mut App, area: Rect, ev: &Event) -> Option<Effect> {
    use event::{MouseButton, MouseEventKind};
    match ev {
        Event::Key(k) if k.kind == KeyEventKind::Release => None,
        Event::Key(k) if app.view.params.is_some() => app.param_key(k),
        Event::Key(k) => {
            let a = keys::action_for(&app.settings.keys, k)?;
            app.view.status.clear();
            app.apply(a)
        }
        // The open parameter panel takes the wheel; nothing behind it
        // sees the mouse.
        Event::Mouse(m) if app.view.params.is_some() => {
            if let Some(p) = &mut app.view.params {
                match m.kind {
                    MouseEventKind::ScrollUp => p.scroll(true),
                    MouseEventKind::ScrollDown => p.scroll(false),
                    _ => {}
                }
            }
            None
        }
        Event::Mouse(m) => match m.kind {
            MouseEventKind::ScrollUp => app.apply(keys::Action::WindowShorter),
            MouseEventKind::ScrollDown => app.apply(keys::Action::WindowLonger),
            MouseEventKind::Down(MouseButton::Left) => {
                if let Some(j) = ui::joint_at(app, area, m.column, m.row) {
                    app.select_joint(j);
                } else if let Some(t) = ui::time_at(app, area, m.column, m.row) {
                    app.view.status.clear();
                    app.cursor_at(t);
                }
                None
            }
            _ => None,
        },
        _ => None,
    }
}

/// The shortest time between a frame and one drawn at once for a key.
const KEY_FRAME_GAP: Duration = Duration::from_millis(4);

/// The share of a frame the models may take; the rest is drawing and input.
const STEP_BUDGET: f64 = 0.5;

/// How long the achieved rate is averaged over, s of wall time.
const RATE_WINDOW_S: f64 = 1.0;

/// The simulation clock: samples owed to wall time times the speed,
/// simulated within a budget of each frame, so that a model slower than
/// the speed asks for slows the simulation, never the input or the frames.
/// What could not be simulated in time is dropped, not owed, and the rate
/// achieved is measured for the header.
struct Clock {
    last: Instant,
    owed: f64,
    /// Wall seconds per sample, as last measured (0 before).
    cost: f64,
    /// `(wall time, samples simulated)` of the recent steps.
    recent: std::collections::VecDeque<(Instant, usize)>,
    /// Since when the clock runs without a pause or a change of speed.
    since: Instant,
}

impl Clock {
    fn new() -> Clock {
        let now = Instant::now();
        Clock {
            last: now,
            owed: 0.0,
            cost: 0.0,
            recent: std::collections::VecDeque::new(),
            since: now,
        }
    }

    /// The time that passed is not simulated (a pause, a suspension, a
    /// change of speed).
    fn reset(&mut self) {
        *self = Clock {
            cost: self.cost,
            ..Clock::new()
        };
    }

    /// Simulates what the wall time since the last call is worth, within
    /// `budget`; whether anything was simulated.
    fn tick(&mut self, app: &mut App, budget: Duration) -> bool {
        let now = Instant::now();
        let real = now - self.last;
        self.last = now;
        // Nothing to run (paused, the first build not done, every model
        // stopped): nothing owed, and no rate to say.
        if app.view.paused || app.lab.panels.iter().all(|p| p.diverged.is_some()) {
            self.reset();
            app.view.achieved = None;
            return false;
        }
        self.owed += app.samples_for(real.as_secs_f64());
        let mut left = self.owed.floor() as usize;
        self.owed -= left as f64;
        let start = Instant::now();
        let mut done = 0;
        while left > 0 {
            let spent = start.elapsed();
            if spent >= budget {
                break;
            }
            let room = budget.saturating_sub(spent).as_secs_f64();
            let piece = if self.cost > 0.0 {
                ((room / self.cost) as usize).clamp(1, left)
            } else {
                left.min(64)
            };
            let t = Instant::now();
            app.step_samples(piece);
            self.cost = t.elapsed().as_secs_f64() / piece as f64;
            left -= piece;
            done += piece;
        }
        // The rest is dropped: a clock that falls behind does not owe it.
        self.recent.push_back((now, done));
        while self
            .recent
            .front()
            .is_some_and(|(t, _)| now.duration_since(*t).as_secs_f64() > RATE_WINDOW_S)
        {
            self.recent.pop_front();
        }
        let span = now.duration_since(self.since).as_secs_f64().min(RATE_WINDOW_S);
        if span >= 0.5 * RATE_WINDOW_S {
            let samples: usize = self.recent.iter().map(|(_, n)| n).sum();
            let rate = samples as f64 * app.dt() / span;
            // Said only when it falls short of the speed asked for.
            app.view.achieved = (rate < 0.9 * app.speed()).then_some(rate);
        }
        done > 0
    }
}

fn event_loop(
    term: &mut Terminal<CrosstermBackend<BufWriter<Stdout>>>,
    mut app: App,
    fps: u32,
    rx: &mpsc::Receiver<Msg>,
) -> Result<(), String> {
    let mut recorder: Option<record::Recorder> = None;
    let end = drive(term, &mut app, fps, rx, &mut recorder);
    // However the dashboard ends (quit, a signal, a hang-up, a terminal
    // that went away mid-draw), a recording in progress is completed and
    // kept.
    let kept = recorder.map_or(Ok(()), |r| finish_recording(r, &app));
    end.and(kept)
}

/// The event loop proper; `recorder` outlives it so that any way out of
/// it leaves the recording to be completed.
fn drive(
    term: &mut Terminal<CrosstermBackend<BufWriter<Stdout>>>,
    app: &mut App,
    fps: u32,
    rx: &mpsc::Receiver<Msg>,
    recorder: &mut Option<record::Recorder>,
) -> Result<(), String> {
    let frame = Duration::from_secs_f64(1.0 / fps as f64);
    let budget = frame.mul_f64(STEP_BUDGET);
    let mut last_draw = Instant::now().checked_sub(frame).unwrap();
    let mut clock = Clock::new();
    let mut speed = app.speed();
    let mut dirty = true;
    let io = |e: std::io::Error| format!("terminal: {e}");
    loop {
        if dirty && last_draw.elapsed() >= frame {
            draw(term, app).map_err(io)?;
            last_draw = Instant::now();
            dirty = false;
        }
        let timeout = if !app.view.paused || dirty {
            frame.saturating_sub(last_draw.elapsed())
        } else {
            IDLE_WAIT
        };
        // The first message or the frame tick, then whatever else waits.
        let first = match rx.recv_timeout(timeout) {
            Ok(m) => Some(m),
            Err(mpsc::RecvTimeoutError::Timeout) => None,
            Err(mpsc::RecvTimeoutError::Disconnected) => return Err("the terminal's input ended".into()),
        };
        let mut effects = Vec::new();
        let mut stop: Option<Result<(), String>> = None;
        let mut input = false;
        for msg in first.into_iter().chain(std::iter::from_fn(|| rx.try_recv().ok())) {
            match msg {
                Msg::Input(ev) => {
                    if let Event::Resize(..) = ev {
                        term.autoresize().map_err(io)?;
                    }
                    let area = screen_area(term).map_err(io)?;
                    effects.extend(on_input(app, area, &ev));
                    dirty = true;
                    input = true;
                }
                Msg::Built => {}
                Msg::Measured(f) => {
                    app.take_measured(f);
                    dirty = true;
                }
                Msg::Signal => stop = Some(Ok(())),
                Msg::Gone(why) => stop = Some(Err(why)),
            }
            if stop.is_some() || effects.contains(&Effect::Quit) {
                break;
            }
        }
        if let Some(end) = stop {
            // A signal or a hang-up (the caller completes the recording).
            return end;
        }
        for effect in effects {
            match effect {
                Effect::Quit => return Ok(()),
                Effect::Suspend => {
                    suspend(term, app.settings.mouse).map_err(io)?;
                    // The time the process stood still is not simulated.
                    clock.reset();
                }
                Effect::ToggleRecord => {
                    app.view.status = match recorder.take() {
                        Some(r) => match r.finish() {
                            Ok(names) => format!("recorded {}", names.join(", ")),
                            Err(e) => format!("recording failed: {e}"),
                        },
                        None => match record::Recorder::start(app, &export_base()) {
                            Ok(r) => {
                                *recorder = Some(r);
                                "recording every sample (w stops)".to_string()
                            }
                            Err(e) => format!("cannot record: {e}"),
                        },
                    };
                }
                Effect::SaveScenario => {
                    let message = save_scenario(app);
                    if let Some(p) = &mut app.view.params {
                        p.message = Some(message.clone());
                    }
                    app.view.status = message.1;
                }
                Effect::Export => {
                    let area = screen_area(term).map_err(io)?;
                    app.view.status = match export_window(app, area) {
                        Ok(names) => format!("exported {}", names.join(", ")),
                        Err(e) => format!("export failed: {e}"),
                    };
                }
            }
            dirty = true;
        }
        if app.poll() {
            dirty = true;
            // A finished build is drawn at once, not at the next frame
            // (it is the frame a key like `p` waited for).
            last_draw = Instant::now().checked_sub(frame).unwrap_or(last_draw);
            if app.lab.panels.is_empty() {
                // The first build failed: there is nothing to show.
                return Err(app.view.status.clone());
            }
        }
        if let Some(r) = recorder {
            let result = if r.matches(app) {
                r.append(app)
            } else {
                Err("the clock started over".to_string())
            };
            if let Err(why) = result {
                let r = recorder.take().expect("a recorder");
                app.view.status = match r.finish() {
                    Ok(names) => format!("recording stopped ({why}): {}", names.join(", ")),
                    Err(e) => format!("recording failed: {e}"),
                };
                dirty = true;
            }
        }
        let seconds = recorder.as_ref().map(|r| r.seconds(app.dt()));
        if seconds != app.view.recording {
            app.view.recording = seconds;
        }
        if app.speed() != speed {
            speed = app.speed();
            clock.reset();
        }
        // What a key changed is drawn now, before the models' share of the
        // frame (at most one frame every KEY_FRAME_GAP: a burst of keys
        // does not draw a frame each).
        if input && dirty && last_draw.elapsed() >= KEY_FRAME_GAP {
            draw(term, app).map_err(io)?;
            last_draw = Instant::now();
            dirty = false;
        }
        let achieved = app.view.achieved;
        dirty |= clock.tick(app, budget) || achieved != app.view.achieved;
    }
}

/// Writes the scenario as edited (the running one's source with every
/// edit) to `flexarm-YYYYMMDD-HHMMSS-scenario.toml` in the working
/// directory, whole or not at all: `(is_error, message)`.
fn save_scenario(app: &App) -> (bool, String) {
    let text = match app.scenario_source().file_text() {
        Ok(t) => t,
        Err(e) => return (true, format!("cannot save the scenario: {e}")),
    };
    let stamp = export_base();
    let mut name = format!("{stamp}-scenario.toml");
    let mut n = 1;
    while std::path::Path::new(&name).exists() {
        n += 1;
        name = format!("{stamp}-{n}-scenario.toml");
    }
    let mut batch = Batch::new();
    let written = batch
        .stage(std::path::Path::new(&name), |w| w.write_all(text.as_bytes()))
        .and_then(|()| batch.commit().map(|_| ()));
    match written {
        Ok(()) => (
            false,
            format!("saved {name} (flexarm run --config {name} reruns it)"),
        ),
        Err(e) => (true, format!("cannot save the scenario: {e}")),
    }
}

/// Completes a recording as the dashboard ends (quit, signal, hang-up).
fn finish_recording(mut r: record::Recorder, app: &App) -> Result<(), String> {
    if r.matches(app) {
        r.append(app)?;
    }
    r.finish().map(|_| ())
}

/// `20261216-022530`: a UTC time as export names carry it.
pub fn timestamp(unix: u64) -> String {
    let (days, secs) = (unix / 86_400, unix % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}-{:02}{:02}{:02}",
        secs / 3600,
        secs % 3600 / 60,
        secs % 60
    )
}

/// `flexarm-YYYYMMDD-HHMMSS`, the stem of the files an export or a
/// recording writes now.
fn export_base() -> String {
    let stamp = timestamp(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    );
    format!("flexarm-{stamp}")
}

/// Writes the displayed window (a CSV per boundary condition: the rows the
/// displacement charts show) and a snapshot of the screen, as plain text
/// and in colour (ANSI), into the working directory; returns the names.
pub fn export_window(app: &App, area: Rect) -> Result<Vec<String>, String> {
    let stamp = export_base();
    let mut base = stamp.clone();
    let mut n = 1;
    while std::path::Path::new(&format!("{base}-screen.txt")).exists() {
        n += 1;
        base = format!("{stamp}-{n}");
    }
    let mut batch = Batch::new();
    let mut names = Vec::new();
    for p in &app.lab.panels {
        let name = format!("{base}-{}.csv", p.bc());
        let shown = app.displayed_window(p);
        batch
            .stage(std::path::Path::new(&name), |w| export::write_csv(&shown, w))
            .map_err(|e| e.to_string())?;
        names.push(name);
    }
    let mut buf = Buffer::empty(area);
    ui::render_app(app, area, &mut buf);
    if app.settings.ascii {
        caps::asciify(&mut buf);
    }
    // The screen as text, and the same screen in colour (`cat` or `less -R` it).
    for (ext, screen) in [("txt", ui::buffer_text(&buf)), ("ans", ui::buffer_ansi(&buf))] {
        let name = format!("{base}-screen.{ext}");
        batch
            .stage(std::path::Path::new(&name), |w| w.write_all(screen.as_bytes()))
            .map_err(|e| e.to_string())?;
        names.push(name);
    }
    batch.commit().map_err(|e| e.to_string())?;
    Ok(names)
}

#[cfg(test)]
mod tests {
    /// Export names carry a readable UTC time.
    #[test]
    fn timestamps_are_readable() {
        assert_eq!(super::timestamp(0), "19700101-000000");
        assert_eq!(super::timestamp(1_797_387_930), "20261216-022530");
        assert_eq!(super::timestamp(951_782_400), "20000229-000000");
    }
}
