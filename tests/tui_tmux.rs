//! End to end: the real `flexarm` binary in a tmux pane, driven with
//! send-keys and read with capture-pane, as a person would use it.
//! `.ci/run` installs tmux and sets `FLEXARM_REQUIRE_TMUX=1`, so there a
//! missing tmux fails; on a machine with only the Rust toolchain these
//! tests say so and are skipped.

use std::process::Command;
use std::time::{Duration, Instant};

struct Tmux {
    socket: String,
}

/// Whether tmux runs here; without it the tests skip, unless
/// `FLEXARM_REQUIRE_TMUX=1` (CI) makes that a failure.
fn tmux_available() -> bool {
    let ok = Command::new("tmux")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("FLEXARM_REQUIRE_TMUX").as_deref() != Ok("1"),
            "FLEXARM_REQUIRE_TMUX=1 but tmux is not installed"
        );
        // Written past the test harness's capture, so that the skip shows.
        let _ = std::io::Write::write_all(
            &mut std::io::stderr(),
            b"skipped: tmux is not installed (set FLEXARM_REQUIRE_TMUX=1 to fail instead)\n",
        );
    }
    ok
}

impl Tmux {
    /// A tmux server with one 120x40 pane, or `None` where tmux is missing.
    fn start(name: &str, dir: &std::path::Path) -> Option<Tmux> {
        if !tmux_available() {
            return None;
        }
        let socket = format!("flexarm-test-{name}-{}", std::process::id());
        let t = Tmux { socket };
        let ok = t
            .cmd(&[
                "new-session",
                "-d",
                "-x",
                "120",
                "-y",
                "40",
                "-s",
                "main",
                "-c",
                dir.to_str().unwrap(),
                // A UTF-8 locale whatever the machine's (the dashboard draws
                // ASCII under a non-UTF-8 one; the tests of that set it).
                "env PS1='READY$ ' LC_ALL=C.UTF-8 bash --norc --noprofile",
            ])
            .status
            .success();
        assert!(ok, "tmux new-session failed");
        t.wait_for("shell prompt", |s| s.contains("READY$"));
        Some(t)
    }

    fn cmd(&self, args: &[&str]) -> std::process::Output {
        Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(args)
            .output()
            .expect("tmux")
    }

    /// Resizes the window (as a person's terminal does, or an SSH client's).
    fn resize(&self, w: impl std::fmt::Display, h: impl std::fmt::Display) {
        let (w, h) = (w.to_string(), h.to_string());
        assert!(self
            .cmd(&["resize-window", "-t", "main", "-x", &w, "-y", &h])
            .status
            .success());
    }

    fn keys(&self, keys: &[&str]) {
        let mut args = vec!["send-keys", "-t", "main"];
        args.extend_from_slice(keys);
        assert!(self.cmd(&args).status.success());
    }

    fn screen(&self) -> String {
        String::from_utf8_lossy(&self.cmd(&["capture-pane", "-p", "-t", "main"]).stdout).into_owned()
    }

    fn format(&self, f: &str) -> String {
        String::from_utf8_lossy(&self.cmd(&["display-message", "-p", "-t", "main", f]).stdout)
            .trim()
            .to_string()
    }

    fn wait_for(&self, what: &str, pred: impl Fn(&str) -> bool) -> String {
        let start = Instant::now();
        loop {
            let s = self.screen();
            if pred(&s) {
                return s;
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "timed out waiting for {what}; screen:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The terminal is back in normal mode: main screen, cursor shown,
    /// canonical input with echo.
    fn assert_restored(&self) {
        self.wait_for("prompt after exit", exited);
        assert_eq!(self.format("#{alternate_on}"), "0", "left the alternate screen");
        assert_eq!(self.format("#{cursor_flag}"), "1", "cursor visible");
        assert_eq!(self.format("#{mouse_any_flag}"), "0", "mouse reporting off");
        self.keys(&["clear; stty -a | tr ' ;' '\\n\\n' | grep -x -e icanon -e -icanon -e echo -e -echo | sort | tr '\\n' ,; echo", "Enter"]);
        let is_modes = |l: &str| l.ends_with(',') && !l.contains("stty");
        let s = self.wait_for("stty output", |s| s.lines().any(is_modes));
        let modes = s.lines().find(|l| is_modes(l)).unwrap();
        assert_eq!(modes, "echo,icanon,", "terminal modes after exit:\n{s}");
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.cmd(&["kill-server"]);
    }
}

/// The shell printed the dashboard's exit status (not just the typed
/// command line, which contains `EXIT=$?`).
fn exited(screen: &str) -> bool {
    screen.lines().any(|l| l.starts_with("EXIT="))
}

fn legend(screen: &str, joint: usize) -> usize {
    screen.matches(&format!("│joint {joint}│")).count()
}

#[test]
fn dashboard_keys_and_quit() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("keys", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    let s = t.wait_for("both columns", |s| {
        s.contains("pinned-free") && s.contains("clamped-free") && legend(s, 2) == 2
    });
    assert!(
        s.chars().any(|c| ('\u{2801}'..='\u{28ff}').contains(&c)),
        "braille charts:\n{s}"
    );
    assert!(s.contains("payload on"));
    assert_eq!(t.format("#{alternate_on}"), "1");

    t.keys(&["2"]);
    t.wait_for("joint 2 to leave the legend", |s| {
        legend(s, 2) == 0 && legend(s, 1) == 2
    });
    t.keys(&["p"]);
    t.wait_for("payload off", |s| {
        s.lines().next().is_some_and(|l| l.contains("payload off"))
    });
    t.keys(&["e"]);
    let s = t.wait_for("export message", |s| s.contains("exported flexarm-"));
    let files: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(files.len(), 4, "{files:?}\n{s}");
    assert!(
        files.iter().any(|f| f.ends_with("-pinned-free.csv"))
            && files.iter().any(|f| f.ends_with("-screen.txt"))
    );
    // The coloured screenshot: the screen with its SGR colours.
    let ans = files.iter().find(|f| f.ends_with("-screen.ans")).unwrap();
    let ans = std::fs::read_to_string(dir.path().join(ans)).unwrap();
    assert!(
        ans.contains("clamped-free") && ans.contains("\x1b[0;3"),
        "{ans:.200}"
    );
    let snap = files.iter().find(|f| f.ends_with("-screen.txt")).unwrap();
    assert!(std::fs::read_to_string(dir.path().join(snap))
        .unwrap()
        .contains("clamped-free"));

    t.keys(&["q"]);
    let s = t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
    assert!(s.contains("READY$"));
    t.assert_restored();
}

fn signal_restores(sig: &str, status: i32) {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start(sig, dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin} --fps 10; echo EXIT=$?"), "Enter"]);
    t.wait_for("dashboard", |s| s.contains("clamped-free"));
    let shell = t.format("#{pane_pid}");
    let child = String::from_utf8_lossy(
        &Command::new("pgrep")
            .args(["-P", &shell])
            .output()
            .unwrap()
            .stdout,
    )
    .trim()
    .to_string();
    assert!(!child.is_empty(), "flexarm process");
    assert!(Command::new("kill")
        .args([&format!("-{sig}"), &child])
        .status()
        .unwrap()
        .success());
    let s = t.wait_for("exit status", exited);
    assert!(
        s.contains(&format!("EXIT={status}")),
        "exit status 128 + SIG{sig}:\n{s}"
    );
    t.assert_restored();
}

/// A real hangup: the tmux server (the terminal) goes away under the
/// dashboard, whose stdin then returns end-of-file. The process must exit,
/// not spin, and within 100 ms.
#[test]
fn hangup_of_the_terminal_ends_the_process() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("hangup", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("exec {bin}"), "Enter"]);
    t.wait_for("dashboard", |s| s.contains("clamped-free"));
    let pid = t.format("#{pane_pid}");
    assert!(std::path::Path::new(&format!("/proc/{pid}")).exists());
    let _ = t.cmd(&["kill-server"]);
    let start = std::time::Instant::now();
    while std::path::Path::new(&format!("/proc/{pid}")).exists() {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        if stat.split_whitespace().nth(2) == Some("Z") {
            break; // exited, waiting to be reaped
        }
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "flexarm {pid} still running after the terminal hung up"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    // The target is 100 ms (seen: 7 ms); before the loop waited for input
    // itself it took the watchdog's 500 ms, as crossterm never returned.
    // The margin is for a loaded machine running the tests in parallel.
    let took = start.elapsed();
    assert!(took < Duration::from_millis(250), "{took:?} from hang-up to exit");
}

#[test]
fn sigterm_restores_the_terminal() {
    signal_restores("TERM", 143);
}

#[test]
fn sighup_restores_the_terminal() {
    signal_restores("HUP", 129);
}

/// The simulated time in the header, s.
fn header_time(screen: &str) -> f64 {
    let header = screen.lines().find(|l| l.contains("flexarm")).unwrap_or("");
    // `... │ t 2.98 s │ ...`, or `flexarm t 2.98 s │ ...` when the name
    // gave way to a narrow terminal.
    header
        .split(" t ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Models of a fine mesh are built in the background: the first frame
/// comes at once (saying so), the dashboard keeps drawing and running
/// while `p` rebuilds (three quick `p`s coalesce), and `q` quits at once
/// in the middle of a rebuild.
#[test]
fn rebuilds_do_not_freeze_the_dashboard() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("rebuild", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    // Every mode kept (the dense solver): a build of about 2 s, the slow
    // work this test needs (with the default truncation a 64-element build
    // takes 0.1 s and shows no "building" frame at all).
    let fine = "--set link.1.elements=64 --set link.2.elements=64 --set link.3.elements=64 \
                --set solver.max_frequency_hz=inf";
    t.keys(&[&format!("{bin} {fine}; echo EXIT=$?"), "Enter"]);
    let started = Instant::now();
    t.wait_for("the first frame", |s| s.contains("building"));
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "first frame after {:?}",
        started.elapsed()
    );
    let s = t.wait_for("the models", |s| {
        s.contains("running") && s.contains("clamped-free")
    });
    assert!(s.contains("payload on"), "{s}");
    t.keys(&["p"]);
    let s = t.wait_for("the rebuild", |s| s.contains("rebuilding"));
    let before = header_time(&s);
    std::thread::sleep(Duration::from_millis(400));
    let s = t.screen();
    let after = header_time(&s);
    if s.contains("rebuilding") {
        assert!(
            after > before,
            "time stands during the rebuild: {before} -> {after}\n{s}"
        );
    }
    // The header says `pay` for `payload` when the line is full (as when
    // it says the rate achieved).
    t.wait_for("payload off", |s| {
        (s.contains("payload off") || s.contains("pay off")) && s.contains("running")
    });
    // Three toggles at once: two builds at most (the second keeps only the
    // latest request), ending with the payload on again (odd count).
    t.keys(&["p", "p", "p"]);
    t.wait_for("payload on again", |s| {
        (s.contains("payload on") || s.contains("pay on")) && s.contains("running")
    });
    t.keys(&["p"]);
    t.wait_for("another rebuild", |s| s.contains("rebuilding"));
    let asked = Instant::now();
    t.keys(&["q"]);
    t.wait_for("exit", |s| s.contains("EXIT=0"));
    assert!(
        asked.elapsed() < Duration::from_secs(1),
        "quit took {:?}",
        asked.elapsed()
    );
    t.assert_restored();
}

/// The servo column as a person uses it: `c` brings it in beside
/// pinned-free, `g` raises its gain (shown in its title, the time running
/// on), `l` draws its root locus, `G` back to no gain; an export writes a
/// CSV of the servo column too.
#[test]
fn servo_gain_keys_and_root_locus() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("servo", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("both columns", |s| {
        s.contains("pinned-free") && s.contains("clamped-free")
    });
    t.keys(&["c"]);
    t.wait_for("the servo column", |s| {
        s.contains("┌ servo kp 0 ") && !s.contains("clamped-free ─")
    });
    for _ in 0..12 {
        t.keys(&["g"]);
    }
    // GAIN_FIRST J1 w1^2 times 10^(11/4): a three-digit gain in the title.
    let s = t.wait_for("a servo gain", |s| {
        s.lines()
            .nth(1)
            .is_some_and(|l| l.contains("servo kp ") && !l.contains("servo kp 0 "))
    });
    let t0 = header_time(&s);
    t.keys(&["l"]);
    // The locus (its current poles drawn as blocks) in place of the spectrum.
    let s = t.wait_for("the root locus", |s| s.contains("locus [Hz]") && s.contains('█'));
    assert!(
        s.matches("spectrum j1").count() == 1,
        "only pinned-free keeps its spectrum:\n{s}"
    );
    let s = t.wait_for("time to run on", |s| header_time(s) > t0 + 0.5);
    assert!(!s.contains("stopped:"), "{s}");
    t.keys(&["e"]);
    t.wait_for("export message", |s| s.contains("exported flexarm-"));
    let files: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert!(files.iter().any(|f| f.ends_with("-servo.csv")), "{files:?}");
    for _ in 0..40 {
        t.keys(&["G"]);
    }
    t.wait_for("no gain", |s| s.contains("┌ servo kp 0 "));
    t.keys(&["q"]);
    t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
    t.assert_restored();
}

/// Terminal capabilities: a VT100 gets no colour and only ASCII, a `C`
/// locale only ASCII, both said in the status line; `--marker ascii` asks
/// for ASCII anywhere; `TERM=dumb` is refused with a message and status 2.
#[test]
fn terminals_without_unicode_or_colour_get_ascii() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("caps", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    let ascii_screen = |s: &str| s.contains("pinned-free") && s.contains("clamped-free") && s.is_ascii();
    for (env, said) in [
        ("TERM=vt100", Some("TERM=vt100: no colour, ASCII")),
        ("LC_ALL=C", Some("locale C is not UTF-8")),
        ("LC_ALL=C.UTF-8", None),
    ] {
        let extra = if said.is_none() { " --marker ascii" } else { "" };
        t.keys(&[&format!("clear; env {env} {bin}{extra}; echo EXIT=$?"), "Enter"]);
        let s = t.wait_for(&format!("an ASCII dashboard under {env}"), |s| {
            ascii_screen(s) && s.contains("+-")
        });
        if let Some(said) = said {
            assert!(s.contains(said), "{env}: the status line says why:\n{s}");
        }
        // The charts still draw (as * and . and :).
        assert!(s.contains('*') || s.contains(':'), "{s}");
        t.keys(&["q"]);
        t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
    }
    t.keys(&[&format!("clear; env TERM=dumb {bin}; echo EXIT=$?"), "Enter"]);
    let s = t.wait_for("the refusal", |s| s.contains("EXIT=2"));
    assert!(s.contains("cursor addressing") && s.contains("TERM=dumb"), "{s}");
}

/// Ctrl-Z hands the terminal back to the shell with the job stopped; `fg`
/// brings the dashboard back, redrawn, and it still quits cleanly.
#[test]
fn ctrl_z_suspends_and_fg_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("suspend", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[bin, "Enter"]);
    t.wait_for("the dashboard", |s| {
        s.contains("pinned-free") && s.contains("clamped-free")
    });
    t.keys(&["C-z"]);
    let s = t.wait_for("the stopped job", |s| s.contains("Stopped"));
    assert_eq!(
        t.format("#{alternate_on}"),
        "0",
        "left the alternate screen:\n{s}"
    );
    // A line of its own form (`icanon,STOPPED`), not the `modes,` line
    // that `assert_restored` reads at the end.
    t.keys(&[
        "clear; stty -a | tr ' ;' '\\n\\n' | grep -x -e icanon -e -icanon | tr '\\n' ,; echo STOPPED",
        "Enter",
    ]);
    t.wait_for("canonical mode while stopped", |s| {
        s.lines().any(|l| l == "icanon,STOPPED")
    });
    t.keys(&["fg", "Enter"]);
    t.wait_for("the dashboard again", |s| {
        s.contains("pinned-free") && s.contains("running")
    });
    assert_eq!(t.format("#{alternate_on}"), "1");
    t.keys(&["q"]);
    // The exit status is asked for once the dashboard has left the screen
    // (typed earlier, the command would reach the dashboard).
    let start = Instant::now();
    while t.format("#{alternate_on}") != "0" {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the dashboard did not quit"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    t.keys(&["clear; echo EXIT=$?", "Enter"]);
    t.wait_for("a clean exit", |s| s.lines().any(|l| l == "EXIT=0"));
    t.assert_restored();
}

/// Pause and scrub: Left pauses with the cursor on the newest sample and
/// steps it back; the readout gives t and every joint at the cursor in both
/// columns; Esc lifts the cursor, space resumes.
#[test]
fn left_and_right_scrub_the_history() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("scrub", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    let s = t.wait_for("two seconds of history", |s| header_time(s) > 2.0);
    assert!(s.contains("running"));
    t.keys(&["Left"]);
    for _ in 0..20 {
        t.keys(&["Left"]);
    }
    let readout = |s: &str| -> Vec<f64> {
        s.lines()
            .flat_map(|l| {
                l.match_indices("│t ")
                    .filter_map(|(at, m)| l[at + m.len()..].split_whitespace().next()?.parse().ok())
                    .collect::<Vec<f64>>()
            })
            .collect()
    };
    // Twenty steps of 1/200 of the 10 s window: 1 s back from the newest sample.
    let s = t.wait_for("the cursor readout in both columns, 1 s back", |s| {
        let at = readout(s);
        at.len() == 2 && (header_time(s) - at[0] - 1.0).abs() < 0.01
    });
    assert!(s.lines().next().unwrap().contains("paused"), "{s}");
    let at = readout(&s);
    assert!((at[0] - at[1]).abs() < 1e-9, "both columns at one time: {at:?}");
    assert!(s.contains(" j1 ") && s.contains(" j3 "), "{s}");
    t.keys(&["Right", "Right"]);
    t.wait_for("the cursor later", |s| {
        readout(s).first().is_some_and(|c| *c > at[0] + 0.05)
    });
    t.keys(&["Escape"]);
    t.wait_for("no cursor", |s| readout(s).is_empty());
    t.keys(&["Space"]);
    t.wait_for("running again", |s| {
        s.lines().next().is_some_and(|l| l.contains("running"))
    });
    t.keys(&["q"]);
    t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
}

/// Recording: `w` starts it (REC in the header), the run goes on, `w`
/// stops it; each condition's CSV has every sample in between, one sample
/// interval apart, and nothing is left under a temporary name. Quitting
/// while recording saves the files too.
#[test]
fn w_records_every_sample_to_csv() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("record", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("the dashboard", |s| {
        s.contains("pinned-free") && header_time(s) > 0.5
    });
    t.keys(&["w"]);
    let s = t.wait_for("REC in the header", |s| {
        s.lines().next().is_some_and(|l| l.contains("REC"))
    });
    let t0 = header_time(&s);
    t.wait_for("two seconds recorded", |s| header_time(s) > t0 + 2.0);
    t.keys(&["w"]);
    t.wait_for("the files named", |s| s.contains("recorded flexarm-"));
    let names = || -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        v.sort();
        v
    };
    let files = names();
    assert_eq!(files.len(), 2, "{files:?}");
    for f in &files {
        assert!(
            f.contains("-record-")
                && std::path::Path::new(f).extension().is_some_and(|e| e == "csv")
                && !f.starts_with('.'),
            "{f}"
        );
        let mut r = csv::Reader::from_path(dir.path().join(f)).unwrap();
        let times: Vec<f64> = r.records().map(|x| x.unwrap()[0].parse().unwrap()).collect();
        assert!(times.len() > 1500, "{f}: {} samples", times.len());
        for w in times.windows(2) {
            assert!((w[1] - w[0] - 1e-3).abs() < 1e-9, "{f}: a gap at {}", w[0]);
        }
    }
    // Quitting while recording saves what was recorded.
    t.keys(&["w"]);
    t.wait_for("recording again", |s| s.contains("recording every sample"));
    t.keys(&["q"]);
    t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
    assert_eq!(names().len(), 4, "{:?}", names());
}

/// A recording never replaces a file of the same name (another
/// recording started in the same second, or any file): it takes the next
/// free name. The names of the next 30 seconds are taken by decoys here,
/// so the collision is certain. Issue 31, item 5.
#[test]
fn a_recording_never_replaces_a_file_of_its_name() {
    let dir = tempfile::tempdir().unwrap();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs();
    let mut decoys = Vec::new();
    for s in now..now + 30 {
        for bc in ["pinned-free", "clamped-free"] {
            let p = dir
                .path()
                .join(format!("flexarm-{}-record-{bc}.csv", flexarm::tui::timestamp(s)));
            std::fs::write(&p, "decoy\n").unwrap();
            decoys.push(p);
        }
    }
    let Some(t) = Tmux::start("record-names", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("the dashboard", |s| {
        s.contains("pinned-free") && header_time(s) > 0.3
    });
    for _ in 0..2 {
        t.keys(&["w"]);
        t.wait_for("recording", |s| s.contains("recording every sample"));
        t.keys(&["w"]);
        t.wait_for("recorded", |s| s.contains("recorded flexarm-"));
        // The next press must find the status line anew.
        t.keys(&["v"]);
        t.wait_for("the quantity changed", |s| !s.contains("recorded flexarm-"));
    }
    t.keys(&["q"]);
    t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
    for d in &decoys {
        assert_eq!(
            std::fs::read_to_string(d).unwrap(),
            "decoy\n",
            "{} replaced",
            d.display()
        );
    }
    let recorded: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| std::fs::read_to_string(dir.path().join(n)).unwrap() != "decoy\n")
        .collect();
    assert_eq!(recorded.len(), 4, "{recorded:?}");
}

/// Axis control as a person uses it: `(` halves the time window (the
/// footer says so), `z` zooms the spectrum on its low half, `L` puts it in
/// dB, `Z` and `L` give the linear full band back, `Y` locks the y-scale
/// of both columns and frees it again.
#[test]
fn axis_keys_zoom_the_window_and_the_spectrum() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("axes", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("the spectrum", |s| s.contains("spectrum j1 w [mm] 0-45 Hz"));
    t.keys(&["("]);
    t.wait_for("a 5 s window", |s| s.contains("time window 5 s"));
    t.keys(&["z"]);
    t.wait_for("half the band", |s| {
        s.matches("spectrum j1 w [mm] 0-22 Hz").count() == 2
    });
    t.keys(&["L"]);
    let s = t.wait_for("the spectrum in dB", |s| {
        s.matches("spectrum j1 w [dB] 0-22 Hz").count() == 2
    });
    assert!(s.contains("0 dB="), "{s}");
    t.keys(&["Z", "L"]);
    t.wait_for("linear, full band", |s| {
        s.matches("spectrum j1 w [mm] 0-45 Hz").count() == 2
    });
    t.keys(&["Y"]);
    t.wait_for("the y-scale locked in both columns", |s| {
        s.matches("(y locked)").count() == 2
    });
    t.keys(&["Y"]);
    t.wait_for("the y-scale following again", |s| !s.contains("(y locked)"));
    t.keys(&["q"]);
    t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
}

/// The mouse as a person uses it (SGR reports, as a terminal sends them):
/// the wheel zooms the time window, a click on a displacement chart puts
/// the time cursor there (pausing), the readout shows that time; quitting
/// turns mouse reporting off. `--no-mouse` never turns it on.
#[test]
fn mouse_wheel_zooms_and_a_click_places_the_cursor() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("mouse", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("three seconds of history", |s| header_time(s) > 3.0);
    assert_eq!(t.format("#{mouse_any_flag}"), "1", "mouse reporting on");
    // Wheel up over the left column: the window halves.
    t.keys(&["-l", "\x1b[<64;30;15M"]);
    t.wait_for("a 5 s window", |s| s.contains("time window 5 s"));
    // A click in the middle of the left displacement chart's plot.
    t.keys(&["-l", "\x1b[<0;34;18M\x1b[<0;34;18m"]);
    let s = t.wait_for("paused with the cursor readout", |s| {
        s.lines().next().is_some_and(|l| l.contains("paused")) && s.contains("│t ")
    });
    let at: f64 = s
        .lines()
        .find_map(|l| l.split("│t ").nth(1)?.split_whitespace().next()?.parse().ok())
        .unwrap();
    let now = header_time(&s);
    assert!(
        at > now - 5.0 && at < now,
        "cursor at {at} s, clock {now} s:\n{s}"
    );
    // A click on the label J2 of the right column's arm selects joint 2:
    // both columns' phase portraits and spectra follow it.
    let (col, row) = s
        .lines()
        .enumerate()
        .find_map(|(r, l)| {
            let half: String = l.chars().skip(l.chars().count() / 2).collect();
            half.find("J2")
                .map(|b| (l.chars().count() / 2 + half[..b].chars().count(), r))
        })
        .expect("J2 in the right column");
    let click = format!("\x1b[<0;{};{}M\x1b[<0;{};{}m", col + 1, row + 1, col + 1, row + 1);
    t.keys(&["-l", &click]);
    t.wait_for("joint 2 selected", |s| {
        s.matches("phase j2").count() == 2 && s.contains("joint 2 selected")
    });
    t.keys(&["q"]);
    t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
    t.assert_restored();

    t.keys(&["clear", "Enter"]);
    t.keys(&[&format!("{bin} --no-mouse; echo EXIT=$?"), "Enter"]);
    t.wait_for("the dashboard", |s| {
        s.contains("pinned-free") && s.contains("clamped-free")
    });
    assert_eq!(t.format("#{mouse_any_flag}"), "0", "--no-mouse");
    t.keys(&["q"]);
    t.wait_for("shell prompt", |s| s.matches("EXIT=0").count() >= 1);
}

/// The parameter panel as a person uses it: `:` opens it on the scenario's
/// keys, a refused value shows the config's message and changes nothing, an
/// accepted one is rebuilt in the background and runs (the header shows
/// the new damping ratio), Esc closes it, and the dashboard quits cleanly.
#[test]
fn the_parameter_panel_sets_a_scenario_key() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("params", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("the dashboard", |s| s.contains("ζ 0.010"));
    t.keys(&[":"]);
    t.wait_for("the panel", |s| {
        s.contains("parameters") && s.contains("damping.ratio")
    });
    t.keys(&["-l", "damping.ratio=7"]);
    t.keys(&["Enter"]);
    t.wait_for("the config's refusal", |s| {
        s.contains("damping.ratio = 7 is not allowed")
    });
    t.keys(&["-l", "damping.ratio=0.05"]);
    t.keys(&["Enter"]);
    // The damping ratio is the arm's: rebuilt in place, the run goes on.
    t.wait_for("the new scenario running", |s| {
        s.contains("set damping.ratio=0.05: running on")
    });
    t.keys(&["Escape"]);
    t.wait_for("the header with the new ratio", |s| {
        s.contains("ζ 0.050") && !s.contains("parameters")
    });
    t.keys(&["q"]);
    t.wait_for("shell prompt", |s| s.contains("EXIT=0"));
    t.assert_restored();
}

/// The process's pid in the pane (the shell's child), for signals and CPU.
fn dashboard_pid(t: &Tmux) -> String {
    let shell = t.format("#{pane_pid}");
    let out = Command::new("pgrep").args(["-P", &shell]).output().unwrap();
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// User plus system CPU time of a process so far, in clock ticks.
fn cpu_ticks(pid: &str) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name (which is in parentheses).
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    f.get(11).and_then(|u| u.parse::<u64>().ok()).unwrap_or(0)
        + f.get(12).and_then(|s| s.parse::<u64>().ok()).unwrap_or(0)
}

/// A key typed right after a resize is taken at once (defect: the first
/// input after a resize was held until the next key, and the loop spun
/// meanwhile), a resize while paused is redrawn, and a paused dashboard
/// uses no CPU.
#[test]
fn a_key_after_a_resize_is_not_held_back() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("resize", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.resize(160, 48);
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("dashboard", |s| s.contains("clamped-free") && legend(s, 2) == 2);
    t.keys(&["2"]);
    t.wait_for("joint 2 off", |s| legend(s, 2) == 0);
    t.keys(&["space"]);
    t.wait_for("paused", |s| {
        s.lines().next().is_some_and(|l| l.contains("paused"))
    });
    // Resizes while paused are drawn, with no key after them.
    for (w, h) in [(150, 45), (100, 30), (160, 48)] {
        t.resize(w, h);
        t.wait_for(&format!("the frame at {w}x{h}"), |s| {
            s.lines().next().is_some_and(|l| l.contains("paused"))
                && s.lines().map(|l| l.chars().count()).max() == Some(w)
                && s.lines().count() >= h - 1
        });
    }
    // Paused and idle: no CPU (the loop used to spin at a third of a core).
    let pid = dashboard_pid(&t);
    let before = cpu_ticks(&pid);
    std::thread::sleep(Duration::from_secs(2));
    let used = cpu_ticks(&pid) - before;
    assert!(used <= 2, "{used} ticks of CPU in 2 s while paused (at most 1 %)");
    // A key right after a resize.
    t.resize(150, 45);
    t.keys(&["q"]);
    let start = Instant::now();
    t.wait_for("exit after q", |s| s.contains("EXIT=0"));
    assert!(
        start.elapsed() < Duration::from_secs(1),
        "q took {:?}",
        start.elapsed()
    );
}

/// Alt-[ and Alt-O (the first bytes of an escape sequence) freeze nothing:
/// the clock runs on, and the next key still quits.
#[test]
fn alt_bracket_does_not_freeze_the_dashboard() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("altkeys", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("dashboard", |s| {
        s.contains("clamped-free") && header_time(s) > 0.5
    });
    for alt in ["M-[", "M-O"] {
        t.keys(&[alt]);
        let t0 = header_time(&t.screen());
        std::thread::sleep(Duration::from_millis(800));
        let t1 = header_time(&t.screen());
        assert!(t1 > t0 + 0.3, "after {alt} the clock went {t0} -> {t1}");
        // The next key is itself, not the end of a sequence: `p` answers.
        let before = t.screen().lines().next().unwrap_or("").contains("payload on");
        t.keys(&[alt]);
        std::thread::sleep(Duration::from_millis(100));
        t.keys(&["p"]);
        t.wait_for(&format!("p after {alt}"), |s| {
            s.lines()
                .next()
                .is_some_and(|l| l.contains("payload on") != before)
        });
    }
    // A resize between Alt-[ and the next key does not extend the wait
    // (it once restarted it, and the `q` 30 ms after joined the sequence).
    t.keys(&["M-["]);
    t.resize(110, 36);
    std::thread::sleep(Duration::from_millis(30));
    t.keys(&["q"]);
    let start = Instant::now();
    t.wait_for("exit after q", |s| s.contains("EXIT=0"));
    assert!(
        start.elapsed() < Duration::from_secs(1),
        "q took {:?}",
        start.elapsed()
    );
}

/// A recording survives the end of the dashboard by a signal or a closed
/// terminal: its files are completed and renamed into place, never deleted;
/// and a recording a killed dashboard left behind (a hidden temporary of a
/// dead process) is removed by the next dashboard.
fn recording_survives(how: &str) {
    let dir = tempfile::tempdir().unwrap();
    // A dead process's leftover: pid 4194304 is above any pid_max Linux allows.
    let stale = dir.path().join(format!(
        ".flexarm-4194304-{}-AbCdEf.csv",
        flexarm::export::identity().tag()
    ));
    std::fs::write(&stale, "time\n0\n").unwrap();
    let Some(t) = Tmux::start(&format!("rec-{how}"), dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("the dashboard", |s| {
        s.contains("pinned-free") && header_time(s) > 0.3
    });
    assert!(!stale.exists(), "the dead dashboard's temporary file is removed");
    t.keys(&["w"]);
    let s = t.wait_for("REC", |s| s.lines().next().is_some_and(|l| l.contains("REC")));
    let t0 = header_time(&s);
    t.wait_for("a second recorded", |s| header_time(s) > t0 + 1.0);
    let pid = dashboard_pid(&t);
    if how == "kill-session" {
        let _ = t.cmd(&["kill-server"]);
    } else {
        assert!(Command::new("kill")
            .args([&format!("-{how}"), &pid])
            .status()
            .unwrap()
            .success());
    }
    let start = Instant::now();
    while std::path::Path::new(&format!("/proc/{pid}")).exists()
        && std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .unwrap_or_default()
            .split_whitespace()
            .nth(2)
            != Some("Z")
    {
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "still running after {how}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let files: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(files.len(), 2, "after {how}: {files:?}");
    for f in &files {
        assert!(f.contains("-record-") && !f.starts_with('.'), "{f}");
        let rows = std::fs::read_to_string(dir.path().join(f))
            .unwrap()
            .lines()
            .count();
        assert!(rows > 900, "{f}: {rows} rows after {how}");
    }
}

#[test]
fn a_recording_survives_sighup() {
    recording_survives("HUP");
}

#[test]
fn a_recording_survives_sigterm() {
    recording_survives("TERM");
}

#[test]
fn a_recording_survives_a_closed_terminal() {
    recording_survives("kill-session");
}

/// Polls the screen every 5 ms until `pred` holds: the time it took.
fn time_until(t: &Tmux, what: &str, pred: impl Fn(&str) -> bool) -> Duration {
    let start = Instant::now();
    loop {
        let s = t.screen();
        if pred(&s) {
            return start.elapsed();
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "timed out waiting for {what}:\n{s}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A model slower than the speed asked for slows the simulation, not the
/// dashboard: at 25x on the large-deflection scenario keys still answer
/// within a frame or two, and the header says the rate achieved. Before,
/// frames came 3-10 s apart and `q` took 5 s.
#[test]
fn a_heavy_model_at_high_speed_keeps_answering() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("heavy", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/large-deflection.toml");
    t.keys(&[&format!("{bin} tui --config {config}; echo EXIT=$?"), "Enter"]);
    t.wait_for("dashboard", |s| {
        s.contains("clamped-free") && header_time(s) > 0.2
    });
    for _ in 0..4 {
        t.keys(&[">"]);
    }
    let header = |s: &str| s.lines().next().unwrap_or("").to_string();
    let s = t.wait_for("the achieved rate", |s| header(s).contains("x of 25x"));
    let rate: f64 = header(&s)
        .split("x of 25x")
        .next()
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|r| r.parse().ok())
        .unwrap();
    assert!(rate > 0.0 && rate < 22.5, "{rate}x said, of 25x");
    // The clock moves at about the rate said (over 2 s of wall time).
    let t0 = header_time(&t.screen());
    std::thread::sleep(Duration::from_secs(2));
    let moved = header_time(&t.screen()) - t0;
    assert!(
        (moved / 2.0 - rate).abs() < 0.5 * rate,
        "the clock moved {moved} s in 2 s; the header says {rate}x"
    );
    let mut latencies = Vec::new();
    for _ in 0..3 {
        t.keys(&["space"]);
        latencies.push(time_until(&t, "paused", |s| header(s).contains("paused")));
        t.keys(&["space"]);
        latencies.push(time_until(&t, "running", |s| header(s).contains("running")));
    }
    let worst = latencies.iter().max().unwrap();
    // The target is 100 ms; the margin is for tmux and a loaded machine.
    assert!(*worst < Duration::from_millis(300), "key to frame: {latencies:?}");
    t.keys(&["q"]);
    let took = time_until(&t, "exit", |s| s.contains("EXIT=0"));
    assert!(took < Duration::from_millis(500), "q took {took:?}");
}

/// With the parameter panel open, the mouse is the panel's: the wheel
/// scrolls its list (not the time window), a click on it does not put the
/// time cursor on the chart behind (which would pause).
#[test]
fn the_mouse_does_not_pass_through_the_parameter_panel() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("panel-mouse", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("the dashboard", |s| header_time(s) > 1.0);
    t.keys(&[":"]);
    let s = t.wait_for("the panel", |s| s.contains("parameters") && s.contains(" of "));
    let counter = |s: &str| -> String {
        s.lines()
            .find(|l| l.contains("parameters"))
            .and_then(|l| l.split(" of ").next())
            .and_then(|l| l.rsplit(' ').next())
            .unwrap_or("")
            .to_string()
    };
    let first = counter(&s);
    // A click in the middle of the screen (over a chart behind the panel).
    t.keys(&["-l", "\x1b[<0;40;18M\x1b[<0;40;18m"]);
    for _ in 0..45 {
        t.keys(&["-l", "\x1b[<65;40;18M"]);
    }
    let s = t.wait_for("the list scrolled", |s| {
        counter(s) != first && !counter(s).is_empty()
    });
    let header = s.lines().next().unwrap();
    assert!(header.contains("running"), "the click paused the clock: {header}");
    assert!(!s.contains("time window"), "the wheel zoomed the chart:\n{s}");
    t.keys(&["Escape"]);
    // Esc and a key sent at once are Alt and the key, as in any terminal.
    t.wait_for("the panel closed", |s| !s.contains("parameters"));
    t.keys(&["q"]);
    t.wait_for("exit", |s| s.contains("EXIT=0"));
}

/// Rounds of the random test; `FLEXARM_TMUX_ROUNDS` changes it (200 by
/// default, the issue's count).
fn rounds() -> usize {
    std::env::var("FLEXARM_TMUX_ROUNDS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(200)
}

/// 200 rounds of: start the dashboard, a random key, a random resize
/// (below the smallest size too), `q`. Every round must exit with status 0
/// within 1 s of the `q`: no key lost or held back, no crash, and the
/// terminal given back (the next round's prompt).
#[test]
fn random_key_resize_and_quit_rounds() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("random", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    let keys = [
        "1", "2", "3", "Tab", "BTab", "p", "+", "-", "d", "]", "[", "v", "space", "r", "x", "<", ">", "t",
        "e", "w", "m", "s", "(", ")", "z", "Z", "L", "Y", "c", "g", "G", "l", "Left", "Right", "?", "Escape",
        "M-[", "M-O", "F5", "Up", "PPage", "M-x",
    ];
    // A small deterministic generator (xorshift): the same rounds every run.
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n as u64) as usize
    };
    let mut slowest = Duration::ZERO;
    for round in 0..rounds() {
        let (w, h) = (60 + next(141), 16 + next(45));
        let key = keys[next(keys.len())];
        t.keys(&[&format!("clear; {bin}; echo EXIT{round}=$?"), "Enter"]);
        t.wait_for("the first frame", |s| {
            s.contains("flexarm ") || s.contains("enlarge")
        });
        t.keys(&[key]);
        t.resize(w, h);
        // Esc (or an Alt key) and q sent at once are Alt-q, as in any
        // terminal: the q goes after the escape wait (25 ms from when the
        // reader saw the escape, which on a loaded machine, the other
        // tmux tests running, can be well after tmux sent it: 30 ms was
        // once too little for M-[).
        let escape = key == "Escape" || key.starts_with("M-");
        std::thread::sleep(Duration::from_millis(if escape { 200 } else { 30 }));
        t.keys(&["q"]);
        let sent = Instant::now();
        let done = format!("EXIT{round}=");
        let s = t.wait_for(&format!("round {round} ({key}, {w}x{h}) to exit"), |s| {
            s.contains(&done)
        });
        let took = sent.elapsed();
        slowest = slowest.max(took);
        assert!(
            s.contains(&format!("EXIT{round}=0")),
            "round {round} ({key}, {w}x{h}) exit status:\n{s}"
        );
        assert!(
            took < Duration::from_secs(1),
            "round {round} ({key}, {w}x{h}): q took {took:?}"
        );
    }
    assert_eq!(t.format("#{alternate_on}"), "0");
    let _ = std::io::Write::write_all(
        &mut std::io::stderr(),
        format!("{} rounds, slowest exit {slowest:?} after q\n", rounds()).as_bytes(),
    );
}

/// What a user tuned is kept: `+` and a panel edit, then Ctrl-S in the
/// panel writes a scenario file that `flexarm run` takes as it is.
#[test]
fn ctrl_s_saves_the_tuned_scenario_for_a_headless_run() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("save", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    t.keys(&[&format!("{bin}; echo EXIT=$?"), "Enter"]);
    t.wait_for("the dashboard", |s| s.contains("payload on 0.050 kg"));
    t.keys(&["+"]);
    t.wait_for("the heavier payload", |s| s.contains("payload on 0.062 kg"));
    t.keys(&[":"]);
    t.wait_for("the panel", |s| s.contains("parameters"));
    t.keys(&["-l", "simulation.duration=0.5"]);
    t.keys(&["Enter"]);
    t.wait_for("the new duration running", |s| s.contains("running from t = 0"));
    t.keys(&["C-s"]);
    let s = t.wait_for("the file named", |s| s.contains("-scenario.toml"));
    t.keys(&["Escape"]);
    t.wait_for("the panel closed", |s| !s.contains("parameters"));
    t.keys(&["q"]);
    t.wait_for("exit", |s| s.contains("EXIT=0"));
    let saved: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with("-scenario.toml"))
        .collect();
    assert_eq!(saved.len(), 1, "{saved:?}\n{s}");
    let text = std::fs::read_to_string(&saved[0]).unwrap();
    assert!(text.contains("--set payload.mass=0.0625"), "{text}");
    let out = dir.path().join("run");
    let run = Command::new(bin)
        .args([
            "run",
            "--config",
            saved[0].to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let csv = std::fs::read_to_string(out.join("pinned-free.csv")).unwrap();
    // 0.5 s at 1 ms: 501 samples and the header.
    assert_eq!(csv.lines().count(), 502);
}

/// The clamped-free response of the default arm over `duration` s as a
/// rig's CSV: `t`, `y3` and, with `torque`, an `input_torque1` column.
fn rig_csv(duration: f64) -> Vec<String> {
    let o = Command::new(env!("CARGO_BIN_EXE_flexarm"))
        .args([
            "run",
            "--bc",
            "clamped-free",
            "--out",
            "-",
            "--set",
            &format!("simulation.duration={duration}"),
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let mut r = csv::Reader::from_reader(o.stdout.as_slice());
    let y3 = r.headers().unwrap().iter().position(|h| h == "y3").unwrap();
    let mut lines = vec!["t,y3".to_string()];
    for rec in r.records() {
        let rec = rec.unwrap();
        lines.push(format!("{},{}", &rec[0], &rec[y3]));
    }
    lines
}

/// Issue 30: `--measured` draws the rig's trace in each column's chart
/// (its legend entry) and the readout gives the residual of the selected
/// joint: 0.000 mm in the clamped-free column, whose model made the data,
/// and more in pinned-free. `--follow` keeps the simulations to the newest
/// row of a file that grows while the dashboard runs: the clock waits at
/// the data's end, then follows the rows the test appends.
#[test]
fn a_measured_trace_is_drawn_and_followed() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("measured", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    let rows = rig_csv(4.0);
    std::fs::write(dir.path().join("rig.csv"), rows.join("\n") + "\n").unwrap();
    t.keys(&[&format!("{bin} tui --measured rig.csv; echo EXIT=$?"), "Enter"]);
    let s = t.wait_for("the rig's legend entries", |s| {
        s.matches("│rig 3").count() == 2 && header_time(s) > 0.5
    });
    assert_eq!(legend(&s, 3), 2, "{s}");
    // Joint 3 selected: its residual in each column's readout.
    t.keys(&["Tab", "Tab"]);
    let s = t.wait_for("the residuals", |s| s.matches("rig Δy3").count() == 2);
    let readout: Vec<&str> = s.lines().filter(|l| l.contains("rig Δy3")).collect();
    assert!(readout[0].contains("rig Δy3 0.000 mm"), "{s}");
    t.keys(&["q"]);
    t.wait_for("exit", |s| s.contains("EXIT=0"));

    // Following: 0.5 s of data at first, then the rest in pieces.
    let path = dir.path().join("grow.csv");
    let first = 1 + 500; // the header and 0 .. 0.499 s
    std::fs::write(&path, rows[..first].join("\n") + "\n").unwrap();
    t.keys(&["clear", "Enter"]);
    t.keys(&[
        &format!("{bin} tui --measured grow.csv --follow; echo EXIT=$?"),
        "Enter",
    ]);
    let s = t.wait_for("the dashboard following", |s| s.contains("following"));
    std::thread::sleep(Duration::from_millis(1500));
    let s2 = t.screen();
    let held = header_time(&s2);
    assert!(held <= 0.5 + 1e-9, "ran past the data: t = {held}\n{s}\n{s2}");
    assert!(held >= 0.4, "did not follow the first rows: t = {held}\n{s2}");
    let mut file = std::fs::OpenOptions::new().append(true).open(&path).unwrap();
    for chunk in rows[first..2001].chunks(250) {
        std::io::Write::write_all(&mut file, (chunk.join("\n") + "\n").as_bytes()).unwrap();
        std::thread::sleep(Duration::from_millis(200));
    }
    let s = t.wait_for("the clock at the new rows' end", |s| header_time(s) >= 1.95);
    assert!(header_time(&s) <= 2.0 + 1e-9, "{s}");
    std::thread::sleep(Duration::from_millis(700));
    assert!(header_time(&t.screen()) <= 2.0 + 1e-9, "ran past the data");
    // A bad row is said and skipped; following goes on.
    std::io::Write::write_all(&mut file, b"2.0005,oops\n").unwrap();
    t.wait_for("the bad row reported", |s| s.contains("oops"));
    std::io::Write::write_all(&mut file, (rows[2001..2501].join("\n") + "\n").as_bytes()).unwrap();
    t.wait_for("following after the bad row", |s| header_time(s) >= 2.45);
    t.keys(&["q"]);
    t.wait_for("exit", |s| s.contains("EXIT=0"));
}

/// Issue 31: a command that runs long shows its progress on a terminal
/// and ends soon after Ctrl-C, writing nothing: `run` of 2e6 samples of
/// both conditions (a bar with the time left), and `modes` solving every
/// mode of 3 x 200 elements (about 2 minutes: a note of that cost before
/// it starts, then a spinner). The time from the key to the shell's exit
/// status includes this test's polling (every 100 ms): asserted under 2 s;
/// by hand, 60 ms for `modes`.
#[test]
fn long_commands_show_progress_and_stop_on_ctrl_c() {
    let dir = tempfile::tempdir().unwrap();
    let Some(t) = Tmux::start("progress", dir.path()) else {
        return;
    };
    let bin = env!("CARGO_BIN_EXE_flexarm");
    let fine = "--set link.1.elements=200 --set link.2.elements=200 --set link.3.elements=200";
    let commands = [
        (
            format!("{bin} run --out out --set simulation.duration=2000"),
            "run ",
        ),
        (
            format!("{bin} modes {fine} --set solver.max_frequency_hz=inf"),
            "modes ",
        ),
    ];
    for (command, shown) in &commands {
        t.keys(&["clear", "Enter"]);
        t.wait_for("a clear screen", |s| !exited(s));
        t.keys(&[&format!("{command}; echo EXIT=$?"), "Enter"]);
        let s = t.wait_for("its progress", |s| {
            s.lines()
                .any(|l| l.starts_with(shown) && l.contains("(Ctrl-C stops)"))
        });
        if command.contains("inf") {
            assert!(
                s.contains("note: solver.max_frequency_hz = inf solves every mode of 1203"),
                "{s}"
            );
        }
        let sent = Instant::now();
        t.keys(&["C-c"]);
        let s = t.wait_for("exit status", exited);
        let took = sent.elapsed();
        assert!(s.contains("EXIT=130"), "{command}: exit 130 after Ctrl-C:\n{s}");
        assert!(took < Duration::from_secs(2), "{command}: {took:?} after Ctrl-C");
        eprintln!("{command}: exit status shown {took:?} after Ctrl-C");
    }
    // Nothing of the interrupted run is left: no data, lock or temporary file.
    let left: Vec<_> = std::fs::read_dir(dir.path().join("out"))
        .map(|d| d.map(|e| e.unwrap().file_name()).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "left behind: {left:?}");
}
