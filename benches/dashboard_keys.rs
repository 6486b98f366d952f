//! The dashboard as a person meets it, measured end to end in tmux: the
//! release binary in a 200x60 pane, keys sent with `send-keys`, the screen
//! read with `capture-pane` every 2 ms.
//!
//! - key to frame, `p`, `d`, `v` (20 presses each, at 8 and 200 elements
//!   per link): from the key sent to the header showing the new state with
//!   no "rebuilding" (`p` and `d` rebuild both models; `v` rebuilds
//!   nothing). Target < 100 ms.
//! - CPU while running and while paused, over 5 s each (from
//!   `/proc/PID/stat`). Paused target < 1 %.
//! - at 25x on configs/large-deflection.toml: the rate the header says it
//!   achieves, and key to frame for `space`.
//!
//! `cargo bench --bench dashboard_keys`
//! (`FLEXARM_BENCH_BIN=path/to/flexarm` measures another build); needs tmux (says so and stops
//! where it is missing). The figures include tmux's own latency and the
//! polling: they are what a user sees, not the dashboard alone.

use std::process::Command;
use std::time::{Duration, Instant};

struct Tmux(String);

impl Tmux {
    fn cmd(&self, args: &[&str]) -> String {
        let out = Command::new("tmux")
            .arg("-L")
            .arg(&self.0)
            .args(args)
            .output()
            .expect("tmux");
        String::from_utf8_lossy(&out.stdout).into_owned()
    }
    fn screen(&self) -> String {
        self.cmd(&["capture-pane", "-p", "-t", "m"])
    }
    fn header(&self) -> String {
        self.screen().lines().next().unwrap_or("").to_string()
    }
    fn until(&self, what: &str, pred: impl Fn(&str) -> bool) -> Duration {
        let start = Instant::now();
        loop {
            let s = self.screen();
            if pred(&s) {
                return start.elapsed();
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "timed out: {what}\n{s}"
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        self.cmd(&["kill-server"]);
    }
}

fn start(name: &str, args: &str) -> (Tmux, String) {
    let t = Tmux(format!("flexarm-bench-{name}-{}", std::process::id()));
    let dir = std::env::temp_dir();
    t.cmd(&[
        "new-session",
        "-d",
        "-x",
        "200",
        "-y",
        "60",
        "-s",
        "m",
        "-c",
        dir.to_str().unwrap(),
        "env LC_ALL=C.UTF-8 bash --norc --noprofile",
    ]);
    std::thread::sleep(Duration::from_millis(200));
    // Another build of flexarm to compare with, if asked.
    let bin =
        std::env::var("FLEXARM_BENCH_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_flexarm").to_string());
    t.cmd(&["send-keys", "-t", "m", &format!("exec {bin} {args}"), "Enter"]);
    t.until("the dashboard", |s| {
        s.lines().next().is_some_and(|l| l.contains("running")) && s.contains("clamped-free")
    });
    let pid = t
        .cmd(&["display-message", "-p", "-t", "m", "#{pane_pid}"])
        .trim()
        .to_string();
    (t, pid)
}

fn cpu_ticks(pid: &str) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let f: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    f[11].parse::<u64>().unwrap_or(0) + f[12].parse::<u64>().unwrap_or(0)
}

/// CPU share over `secs` seconds, percent of one core.
fn cpu(pid: &str, secs: u64) -> f64 {
    let before = cpu_ticks(pid);
    std::thread::sleep(Duration::from_secs(secs));
    // Clock ticks are 1/100 s on Linux.
    (cpu_ticks(pid) - before) as f64 / secs as f64
}

fn stats(mut v: Vec<Duration>) -> String {
    v.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    format!(
        "median {:.0} ms, worst {:.0} ms, best {:.0} ms ({} presses)",
        ms(v[v.len() / 2]),
        ms(v[v.len() - 1]),
        ms(v[0]),
        v.len()
    )
}

/// `key` pressed `n` times: from each press to the header that shows what
/// `state` reads changed, with no "rebuilding".
fn presses(t: &Tmux, key: &str, n: usize, state: impl Fn(&str) -> String) -> Vec<Duration> {
    (0..n)
        .map(|_| {
            let before = state(&t.header());
            t.cmd(&["send-keys", "-t", "m", key]);
            let took = t.until(key, |s| {
                let h = s.lines().next().unwrap_or("");
                state(h) != before && !h.contains("rebuilding")
            });
            std::thread::sleep(Duration::from_millis(50));
            took
        })
        .collect()
}

fn field(header: &str, what: &str) -> String {
    header
        .split('│')
        .find(|f| f.contains(what))
        .unwrap_or("")
        .trim()
        .to_string()
}

fn main() {
    if Command::new("tmux").arg("-V").output().is_err() {
        eprintln!("dashboard_keys: tmux is not installed; nothing measured");
        return;
    }
    // `cargo bench` passes --bench; a filter, if any, is ignored.
    for elements in [8, 200] {
        let set = format!(
            "--set link.1.elements={elements} --set link.2.elements={elements} --set link.3.elements={elements}"
        );
        let (t, pid) = start(&format!("e{elements}"), &set);
        println!("{elements} elements per link:");
        println!("  p: {}", stats(presses(&t, "p", 20, |h| field(h, "payload"))));
        println!("  d: {}", stats(presses(&t, "d", 20, |h| field(h, "damping"))));
        println!(
            "  v: {}",
            stats(presses(&t, "v", 20, |h| h
                .rsplit('│')
                .next()
                .unwrap_or("")
                .to_string()))
        );
        println!("  CPU running: {:.1} %", cpu(&pid, 5));
        t.cmd(&["send-keys", "-t", "m", "space"]);
        t.until("paused", |s| {
            s.lines().next().is_some_and(|l| l.contains("paused"))
        });
        println!("  CPU paused: {:.1} %", cpu(&pid, 5));
    }
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/large-deflection.toml");
    let (t, pid) = start("heavy", &format!("tui --config {config}"));
    for _ in 0..4 {
        t.cmd(&["send-keys", "-t", "m", ">"]);
    }
    t.until("25x", |s| s.lines().next().is_some_and(|l| l.contains("25x")));
    std::thread::sleep(Duration::from_secs(3));
    let header = t.header();
    println!("large-deflection at 25x: header says {:?}", field(&header, "25x"));
    let t0 = Instant::now();
    let s0 = simulated(&header);
    std::thread::sleep(Duration::from_secs(5));
    let rate = (simulated(&t.header()) - s0) / t0.elapsed().as_secs_f64();
    println!("  clock moved {rate:.2} s per wall second over 5 s");
    println!("  CPU running: {:.1} %", cpu(&pid, 3));
    let pauses = presses(&t, "space", 20, |h| {
        if h.contains("paused") {
            "paused".into()
        } else {
            "running".into()
        }
    });
    println!("  space: {}", stats(pauses));
}

/// The simulated time in a header, s.
fn simulated(header: &str) -> f64 {
    header
        .split(" t ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or(f64::NAN)
}
