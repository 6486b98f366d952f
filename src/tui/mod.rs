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
//! The loop waits for input with poll(2) itself and asks crossterm only
//! when there is some: crossterm 0.29 never returns from a terminal that
//! has gone away (it rereads a descriptor that stays readable at end of
//! file), so a hang-up, with or without a signal, ends the loop at once
//! (7 ms from the terminal's end to the process's, measured in tmux).

pub mod app;
pub mod caps;
pub mod keys;
pub mod params;
pub mod record;
pub mod settings;
pub mod theme;
pub mod ui;

use std::io::{BufWriter, IsTerminal, Stdout, Write};
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::Arc;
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
use crate::scenario::Scenario;
use app::App;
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
pub fn build_app(scenario: Scenario, opts: &Options) -> Result<(App, u32), String> {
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
    let mut app = App::new(scenario, settings, theme_index);
    if !caps.reason.is_empty() {
        app.view.status = format!("{} (--marker and --theme override)", caps.reason);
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

/// How often a background build is looked for.
const BUILD_POLL: Duration = Duration::from_millis(3);

/// How long the loop may take to stop after SIGTERM/SIGHUP before the
/// watchdog exits the process.
pub const SIGNAL_GRACE: Duration = Duration::from_millis(500);

/// Runs the dashboard until the user quits. `Err` is a message for stderr.
/// After SIGTERM or SIGHUP the process exits with 128 + the signal number.
pub fn run(app: App, fps: u32) -> Result<(), String> {
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        return Err("not a terminal".into());
    }
    // The signal received (0: none), and whether the loop has finished.
    let signal = Arc::new(AtomicI32::new(0));
    let finished = Arc::new(AtomicBool::new(false));
    let mut signals =
        signal_hook::iterator::Signals::new([signal_hook::consts::SIGTERM, signal_hook::consts::SIGHUP])
            .map_err(|e| format!("signal handler: {e}"))?;
    let signals_handle = signals.handle();
    let watchdog = {
        let (signal, finished) = (Arc::clone(&signal), Arc::clone(&finished));
        std::thread::spawn(move || {
            if let Some(sig) = signals.forever().next() {
                signal.store(sig, Ordering::SeqCst);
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
    let guard = Guard::enter(app.settings.mouse).map_err(|e| format!("cannot set up the terminal: {e}"))?;
    let backend = CrosstermBackend::new(BufWriter::with_capacity(1 << 16, std::io::stdout()));
    let mut term = Terminal::new(backend).map_err(|e| e.to_string())?;
    let result = event_loop(&mut term, app, fps, &signal);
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

/// Waits up to `timeout` for input on the terminal (stdin): whether there
/// is some. A terminal that has hung up (or a closed descriptor) is an
/// error, so the dashboard ends at once; a signal ends the wait early
/// (`Ok(false)`), so the loop sees it.
fn wait_for_input(timeout: Duration) -> Result<bool, String> {
    let mut fd = libc::pollfd {
        fd: libc::STDIN_FILENO,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = i32::try_from(timeout.as_millis()).unwrap_or(i32::MAX);
    // SAFETY: one valid pollfd, for the duration of the call.
    let n = unsafe { libc::poll(&raw mut fd, 1, ms) };
    if n < 0 {
        let e = std::io::Error::last_os_error();
        return if e.kind() == std::io::ErrorKind::Interrupted {
            Ok(false)
        } else {
            Err(format!("terminal: {e}"))
        };
    }
    if fd.revents & (libc::POLLHUP | libc::POLLERR | libc::POLLNVAL) != 0 {
        return Err("the terminal is gone (hung up)".into());
    }
    Ok(n > 0 && fd.revents & libc::POLLIN != 0)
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
    term.clear()
}

fn event_loop(
    term: &mut Terminal<CrosstermBackend<BufWriter<Stdout>>>,
    mut app: App,
    fps: u32,
    signal: &AtomicI32,
) -> Result<(), String> {
    let frame = Duration::from_secs_f64(1.0 / fps as f64);
    let mut last_tick = Instant::now();
    let mut last_draw = Instant::now().checked_sub(frame).unwrap();
    let mut owed = 0.0;
    let mut dirty = true;
    let mut recorder: Option<record::Recorder> = None;
    let mut just_read = false;
    let io = |e: std::io::Error| format!("terminal: {e}");
    while signal.load(Ordering::Relaxed) == 0 {
        if dirty && last_draw.elapsed() >= frame {
            draw(term, &app).map_err(io)?;
            last_draw = Instant::now();
            dirty = false;
        }
        // A build in the background is polled at the frame rate.
        let running = !app.view.paused || app.lab.building();
        let timeout = if running || dirty {
            frame.saturating_sub(last_draw.elapsed())
        } else {
            Duration::from_millis(250)
        };
        // While a model is being built, its result is looked for every few
        // milliseconds, not once a frame: a rebuild shows up to a frame
        // sooner (the draw itself stays at the frame rate).
        let timeout = if app.lab.building() {
            timeout.min(BUILD_POLL)
        } else {
            timeout
        };
        // Waited for here, not in crossterm: its event source never returns
        // from a terminal that has gone away (it rereads a descriptor that
        // stays readable at end of file, crossterm-rs/crossterm#793), so
        // crossterm is only asked once the terminal has input, or right
        // after an event (it may hold more it has already read).
        let ready = wait_for_input(if just_read { Duration::ZERO } else { timeout })?;
        just_read = (ready || just_read) && event::poll(Duration::ZERO).map_err(io)?;
        if just_read {
            match event::read().map_err(io)? {
                Event::Key(k) if k.kind != KeyEventKind::Release && app.view.params.is_some() => {
                    app.param_key(&k);
                    dirty = true;
                }
                Event::Key(k) if k.kind != KeyEventKind::Release => {
                    if let Some(a) = keys::action_for(&app.settings.keys, &k) {
                        app.view.status.clear();
                        app.apply(a);
                    }
                    dirty = true;
                }
                Event::Resize(..) => {
                    term.autoresize().map_err(io)?;
                    dirty = true;
                }
                Event::Mouse(m) => {
                    use event::{MouseButton, MouseEventKind};
                    let size = term.size().map_err(io)?;
                    let area = Rect::new(0, 0, size.width, size.height);
                    match m.kind {
                        MouseEventKind::ScrollUp => app.apply(keys::Action::WindowShorter),
                        MouseEventKind::ScrollDown => app.apply(keys::Action::WindowLonger),
                        MouseEventKind::Down(MouseButton::Left) => {
                            if let Some(j) = ui::joint_at(&app, area, m.column, m.row) {
                                app.select_joint(j);
                            } else if let Some(t) = ui::time_at(&app, area, m.column, m.row) {
                                app.view.status.clear();
                                app.cursor_at(t);
                            }
                        }
                        _ => {}
                    }
                    dirty = true;
                }
                _ => {}
            }
        }
        if app.view.quit {
            if let Some(mut r) = recorder.take() {
                if r.matches(&app) {
                    r.append(&app)?;
                }
                r.finish()?;
            }
            break;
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
        if app.view.suspend_requested {
            app.view.suspend_requested = false;
            suspend(term, app.settings.mouse).map_err(io)?;
            // The time the process stood still is not simulated.
            last_tick = Instant::now();
            dirty = true;
        }
        if app.view.record_requested {
            app.view.record_requested = false;
            app.view.status = match recorder.take() {
                Some(r) => match r.finish() {
                    Ok(names) => format!("recorded {}", names.join(", ")),
                    Err(e) => format!("recording failed: {e}"),
                },
                None => match record::Recorder::start(&app, &export_base()) {
                    Ok(r) => {
                        recorder = Some(r);
                        "recording every sample (w stops)".to_string()
                    }
                    Err(e) => format!("cannot record: {e}"),
                },
            };
            dirty = true;
        }
        if app.view.export_requested {
            app.view.export_requested = false;
            let size = term.size().map_err(io)?;
            app.view.status = match export_window(&app, Rect::new(0, 0, size.width, size.height)) {
                Ok(names) => format!("exported {}", names.join(", ")),
                Err(e) => format!("export failed: {e}"),
            };
            dirty = true;
        }
        if let Some(r) = &mut recorder {
            let result = if r.matches(&app) {
                r.append(&app)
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
        let now = Instant::now();
        let real = now - last_tick;
        last_tick = now;
        if app.view.paused {
            owed = 0.0;
        } else {
            owed += app.samples_for(real.as_secs_f64());
            let n = owed.floor();
            if n >= 1.0 {
                owed -= n;
                app.step_samples(n as usize);
                dirty = true;
            }
        }
    }
    Ok(())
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

/// Writes the current window (CSV per boundary condition) and a snapshot
/// of the screen, as plain text and in colour (ANSI), into the working
/// directory; returns the names.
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
        batch
            .stage(std::path::Path::new(&name), |w| export::write_csv(&p.history, w))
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
