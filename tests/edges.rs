//! Edges a new user and a hostile input find: a corpus of hostile
//! scenarios and `--set` strings, special files, signals, closed pipes, a
//! full stderr, locks, bounds.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{flexarm, stderr};

const BIN: &str = env!("CARGO_BIN_EXE_flexarm");

/// Runs `flexarm args` under a 4 GB address-space limit, killed after
/// `limit`; `(status, stdout, stderr)`.
fn bounded(args: &[&str], limit: Duration) -> (ExitStatus, String, String) {
    bounded_in(args, limit, 4_000_000)
}

/// As [`bounded`] with an address-space limit of `kb` kB.
fn bounded_in(args: &[&str], limit: Duration, kb: u64) -> (ExitStatus, String, String) {
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v {kb}; exec \"$0\" \"$@\""))
        .arg(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run flexarm");
    let (mut out, mut err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let reader = std::thread::spawn(move || {
        let (mut o, mut e) = (String::new(), String::new());
        let _ = out.read_to_string(&mut o);
        let _ = err.read_to_string(&mut e);
        (o, e)
    });
    let status = wait_until(&mut child, limit).unwrap_or_else(|| {
        let _ = child.kill();
        panic!("flexarm {args:?} took more than {limit:?}")
    });
    let (o, e) = reader.join().unwrap();
    (status, o, e)
}

fn wait_until(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

/// Every entry of `dir` (hidden ones too).
fn entries(dir: &Path) -> Vec<String> {
    match std::fs::read_dir(dir) {
        Ok(r) => r.map(|e| e.unwrap().file_name().into_string().unwrap()).collect(),
        Err(_) => Vec::new(),
    }
}

/// The hostile scenario files that are valid: what each shows is
/// documented here. Every other file of `tests/hostile` must be refused
/// with status 2.
const VALID_HOSTILE: [(&str, &str); 3] = [
    ("empty-link.toml", "one link of every default value"),
    ("escape-name.toml", "a name with escape sequences, shown escaped"),
    ("long-name.toml", "a 200 000-character name"),
];

#[test]
fn hostile_scenario_files() {
    let dir = Path::new("tests/hostile");
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 30, "the corpus is there: {}", files.len());
    let tmp = tempfile::tempdir().unwrap();
    for f in &files {
        let name = f.file_name().unwrap().to_str().unwrap();
        let valid = VALID_HOSTILE.iter().any(|(n, _)| *n == name);
        let path = f.to_str().unwrap();
        let (status, out, err) = bounded(&["check", path], Duration::from_secs(20));
        let code = status.code();
        assert_eq!(code, Some(if valid { 0 } else { 2 }), "check {name}: {err}");
        assert!(
            !out.contains('\x1b') && !err.contains('\x1b'),
            "{name}: raw escape shown"
        );
        if !valid {
            assert!(
                err.starts_with("flexarm: error: ") && err.contains(name),
                "{name}: {err}"
            );
        }
        let o = tmp.path().join(name);
        let (status, _, err) = bounded(
            &["run", "--config", path, "--out", o.to_str().unwrap()],
            Duration::from_secs(60),
        );
        assert_eq!(
            status.code(),
            Some(if valid { 0 } else { 2 }),
            "run {name}: {err}"
        );
        let left = entries(&o);
        if valid {
            assert!(
                left.iter().all(|e| !e.starts_with(".flexarm")),
                "{name}: {left:?}"
            );
        } else {
            assert!(left.is_empty(), "run {name} left {left:?}");
        }
    }
}

/// `--set` strings a user (or a script gone wrong) passes: each is refused
/// with status 2 and a message naming it, in bounded time.
#[test]
fn hostile_set_strings() {
    let cases = [
        "link.1.length=inf",
        "link.1.length=-nan",
        "link.1.length=1e-300",
        "link.1.length=\"x\"",
        "link.1.elements=99999999999999999999",
        "link.1.elements=1.5",
        "link.0.length=1",
        "link.99.length=1",
        "link=3",
        "link.1=3",
        "excitation.joint_velocities=[1,2",
        "excitation.kind=",
        "excitation.kind=\u{1b}[31m",
        "simulation.duration=1e308",
        "simulation.sample_interval=0",
        "damping.ratio=-0.5",
        "payload.mass=1e999",
        "=1",
        "no-equals-sign",
        "a..b=1",
        "model=\"nonlinear\u{7}\"",
        "name=[[[[[[[[[[]]]]]]]]]]",
    ];
    for set in cases {
        let (status, out, err) = bounded(&["check", "--set", set], Duration::from_secs(20));
        assert_eq!(status.code(), Some(2), "--set {set:?}: {out}{err}");
        assert!(err.starts_with("flexarm: error: "), "--set {set:?}: {err}");
        assert!(
            !err.contains('\x1b') && !err.contains('\u{7}'),
            "raw control characters: {err:?}"
        );
        assert!(
            !err.contains("expected a sequence") || set.starts_with("link"),
            "{err}"
        );
    }
    let (_, _, err) = bounded(
        &["check", "--set", "link.1.elements=99999999999999999999"],
        Duration::from_secs(20),
    );
    assert!(
        err.contains("is not a TOML value") && !err.contains("invalid type: string"),
        "{err}"
    );
    let (_, _, err) = bounded(
        &["check", "--set", "link.1.length=1e-300"],
        Duration::from_secs(20),
    );
    assert!(
        err.contains("link[1].length = 1e-300") && err.contains("1e-3 to 1e3"),
        "{err}"
    );
}

/// Special files: unbounded, empty, a directory.
#[test]
fn special_files_as_scenarios() {
    let t0 = Instant::now();
    let (status, _, err) = bounded(&["check", "--config", "/dev/zero"], Duration::from_secs(20));
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(err.contains("/dev/zero") && err.contains("16 MiB"), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(10));
    let (status, out, _) = bounded(&["check", "/dev/null"], Duration::from_secs(20));
    assert_eq!(status.code(), Some(0), "an empty file is every default: {out}");
    let (status, _, err) = bounded(&["check", "/"], Duration::from_secs(20));
    assert_eq!(status.code(), Some(2), "{err}");
}

fn spawn_run(dir: &Path, extra: &[&str]) -> Child {
    Command::new(BIN)
        .args(["run", "--out", dir.to_str().unwrap()])
        .args(extra)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Ctrl-C, SIGTERM or SIGHUP while a long run writes its files: the
/// status says which, and no temporary file is left. The signal comes just
/// after the first temporary file appears, while the other files are being
/// created on other threads: before the clean-up kept its lock until the
/// process ended, about one round in ten left a file.
#[test]
fn an_interrupted_run_leaves_nothing() {
    let signals = [("INT", 130), ("TERM", 143), ("HUP", 129)];
    for (sig, code) in signals.into_iter().cycle().take(30) {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("o");
        let mut child = spawn_run(
            &dir,
            &["--set", "simulation.duration=300", "--format", "csv,json,npy"],
        );
        // Wait until it is writing (a temporary file is there), at most 60 s.
        let t0 = Instant::now();
        while !entries(&dir)
            .iter()
            .any(|e| Path::new(e).extension().is_some_and(|x| x == "tmp"))
        {
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "no temporary file appeared"
            );
            assert!(child.try_wait().unwrap().is_none(), "finished before the signal");
            std::thread::sleep(Duration::from_millis(1));
        }
        let kill = Command::new("kill")
            .args([&format!("-{sig}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let status = wait_until(&mut child, Duration::from_secs(20)).expect("ends after the signal");
        assert_eq!(status.code(), Some(code), "SIG{sig}");
        assert_eq!(entries(&dir), Vec::<String>::new(), "SIG{sig} left files");
    }
}

/// A pid no process has (above any pid_max).
const DEAD_PID: u32 = 4_294_967;

/// A lock file's content: `pid host boot pid-namespace`.
fn lock_of(pid: u32, id: &flexarm::export::Identity) -> String {
    format!("{pid} {} {} {}\n", id.host, id.boot, id.pid_namespace)
}

/// Sets `path`'s modification time `ago` in the past.
fn age(path: &Path, ago: Duration) {
    let f = std::fs::File::options().append(true).open(path).unwrap();
    f.set_modified(std::time::SystemTime::now() - ago).unwrap();
}

/// Issue 31, item 2: a lock or temporary file of another host (a shared
/// folder on a cluster) or another container cannot be judged by its pid
/// here. While it is fresh the folder is refused, naming the host, and
/// nothing of it is deleted; once it has aged out (no heartbeat for 10
/// minutes) it is taken over and its leftovers removed. A lock of this
/// host from before its last boot is gone with that boot. An older
/// flexarm's lock (a bare pid) is judged by its age alone.
#[test]
fn another_hosts_lock_is_never_taken_while_it_lives() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let other = flexarm::export::Identity {
        host: "node17.cluster".into(),
        boot: "0b5c1f1e-aaaa-4bbb-8ccc-123456789abc".into(),
        pid_namespace: "pid:[4026531836]".into(),
    };
    let lock = dir.join(".flexarm.lock");
    // pid 1 exists here, but it is the other host's pid 1.
    std::fs::write(&lock, lock_of(DEAD_PID, &other)).unwrap();
    let theirs = dir.join(format!(".flexarm-{DEAD_PID}-{}-abcdef.csv", other.tag()));
    std::fs::write(&theirs, "being written on node17").unwrap();
    let run = || {
        flexarm(&[
            "run",
            "--out",
            dir.to_str().unwrap(),
            "--force",
            "--set",
            "simulation.duration=0.1",
        ])
    };
    let o = run();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("on node17.cluster"), "{}", stderr(&o));
    assert!(
        theirs.exists() && lock.exists(),
        "deleted a live remote writer's files"
    );
    // Aged out: taken over, the leftover removed.
    age(&lock, Duration::from_secs(3600));
    age(&theirs, Duration::from_secs(3600));
    let o = run();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!theirs.exists() && !lock.exists());
    // This host before a reboot: gone at once.
    let before = flexarm::export::Identity {
        boot: "00000000-0000-4000-8000-000000000000".into(),
        ..flexarm::export::identity().clone()
    };
    std::fs::write(&lock, lock_of(std::process::id(), &before)).unwrap();
    assert!(run().status.success());
    // A bare pid (an older flexarm), fresh: refused; aged: taken over.
    std::fs::write(&lock, std::process::id().to_string()).unwrap();
    assert_eq!(run().status.code(), Some(2));
    age(&lock, Duration::from_secs(3600));
    assert!(run().status.success());
}

/// Issue 31, item 1: six runs at once into one new folder, 25 rounds:
/// in every round exactly one writes and the others are refused (status
/// 2, naming the holder). The lock exists only with its content (written
/// whole, then linked into place), so a lock being written is never read
/// as empty and taken over (before: two winners in 10 of 150 rounds).
/// Each run is long enough (20 s simulated, about 0.3 s of work) that all
/// six overlap even on a loaded machine: with 2 s runs, a child started
/// late once found the folder free again and won after the first (every
/// refusal naming the first), which is not two writers at once.
#[test]
fn one_of_six_racing_writers_wins_every_round() {
    let tmp = tempfile::tempdir().unwrap();
    for round in 0..25 {
        let dir = tmp.path().join(format!("new{round}"));
        let args = ["--set", "simulation.duration=20", "--force"];
        let children: Vec<Child> = (0..6).map(|_| spawn_run(&dir, &args)).collect();
        let mut codes: Vec<Option<i32>> = Vec::new();
        let mut messages = Vec::new();
        for mut c in children {
            let status = wait_until(&mut c, Duration::from_secs(60)).unwrap();
            let mut e = String::new();
            std::io::Read::read_to_string(c.stderr.as_mut().unwrap(), &mut e).unwrap();
            codes.push(status.code());
            messages.push(e);
        }
        let winners = codes.iter().filter(|c| **c == Some(0)).count();
        assert_eq!(winners, 1, "round {round}: {codes:?}\n{messages:#?}");
        for (c, m) in codes.iter().zip(&messages) {
            if *c != Some(0) {
                assert_eq!(*c, Some(2), "round {round}: {m}");
                assert!(m.contains("another flexarm (pid "), "round {round}: {m}");
            }
        }
        let left: Vec<String> = entries(&dir).into_iter().filter(|n| n.starts_with('.')).collect();
        assert!(left.is_empty(), "round {round} left {left:?}");
    }
}

/// What a run killed outright (SIGKILL) leaves, the next run removes; a
/// lock of a dead process is taken over.
#[test]
fn stale_temporaries_and_locks_are_removed() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // Named as this machine's flexarm names them (the pid and the tag of
    // this host, boot and pid namespace), of a pid no process has.
    let tag = flexarm::export::identity().tag();
    std::fs::write(
        dir.join(format!(".flexarm-{DEAD_PID}-{tag}-abcdef.tmp")),
        "partial",
    )
    .unwrap();
    std::fs::write(
        dir.join(format!(".flexarm-{DEAD_PID}-{tag}-ghijkl.png")),
        "partial",
    )
    .unwrap();
    std::fs::write(
        dir.join(".flexarm.lock"),
        lock_of(DEAD_PID, flexarm::export::identity()),
    )
    .unwrap();
    std::fs::write(dir.join("mine.txt"), "not flexarm's").unwrap();
    let o = flexarm(&[
        "run",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "simulation.duration=0.1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut left = entries(dir);
    left.sort();
    assert_eq!(
        left,
        ["clamped-free.csv", "mine.txt", "pinned-free.csv", "summary.json"]
    );
}

/// Two runs into one folder at once: the second is refused with status 2
/// (the first holds the folder's lock), not silently replacing the first.
#[test]
fn a_folder_being_written_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // A live process holds the lock: this test.
    std::fs::write(
        dir.join(".flexarm.lock"),
        lock_of(std::process::id(), flexarm::export::identity()),
    )
    .unwrap();
    let o = flexarm(&[
        "run",
        "--out",
        dir.to_str().unwrap(),
        "--force",
        "--set",
        "simulation.duration=0.1",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("another flexarm") && e.contains(&std::process::id().to_string()),
        "{e}"
    );
    assert_eq!(entries(dir), [".flexarm.lock"]);
    // And for real: two at once, one wins.
    std::fs::remove_file(dir.join(".flexarm.lock")).unwrap();
    // Long enough (about 0.5 s) that the second starts while the first writes.
    let args = ["--set", "simulation.duration=200", "--format", "npy", "--force"];
    let (mut a, mut b) = (spawn_run(dir, &args), spawn_run(dir, &args));
    let sa = wait_until(&mut a, Duration::from_secs(60)).unwrap();
    let sb = wait_until(&mut b, Duration::from_secs(60)).unwrap();
    let mut codes = [sa.code(), sb.code()];
    codes.sort();
    assert_eq!(codes, [Some(0), Some(2)], "one writes, the other is refused");
}

/// `| head` closes stdout early: the command ends quietly with status 0.
#[test]
fn a_closed_stdout_ends_quietly() {
    for args in [
        vec!["run", "--out", "-", "--bc", "pinned-free"],
        vec!["statespace", "--bc", "clamped-free", "--json"],
    ] {
        let mut child = Command::new(BIN)
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut first = [0u8; 1];
        child.stdout.as_mut().unwrap().read_exact(&mut first).unwrap();
        drop(child.stdout.take());
        let status = wait_until(&mut child, Duration::from_secs(60)).unwrap();
        let mut err = String::new();
        child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
        assert_eq!(status.code(), Some(0), "{args:?}: {err}");
        assert_eq!(err, "", "{args:?}");
    }
}

/// A stderr that cannot be written is not a panic (status 101) or a failure.
#[test]
fn a_full_stderr_is_not_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let o = Command::new(BIN)
        .args(["run", "--force", "--set", "simulation.duration=0.1", "--out"])
        .arg(tmp.path())
        .stderr(full)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let o = Command::new(BIN)
        .args(["check", "--set", "link.1.length=-1"])
        .stderr(full)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "the error still sets the status");
}

/// A sweep too large to hold is a usage error, at once, naming the limit.
#[test]
fn huge_sweeps_are_refused_before_allocating() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("s.csv");
    for count in [
        "1000000000000",
        "18446744073709551615",
        "340282366920938463463374607431768211455",
    ] {
        let vary = format!("payload.mass=0:1:{count}");
        let (status, _, err) = bounded(
            &["sweep", "--vary", &vary, "--out", out.to_str().unwrap()],
            Duration::from_secs(10),
        );
        assert_eq!(status.code(), Some(2), "{err}");
        assert!(err.contains("1000000"), "{err}");
    }
    // Two moderate counts whose product is too large.
    let (status, _, err) = bounded(
        &[
            "sweep",
            "--vary",
            "payload.mass=0:1:1000",
            "--vary",
            "damping.ratio=0:0.1:10000",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(10),
    );
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(!out.exists());
}

/// `sweep --force` onto a directory fails before computing any case.
#[test]
fn a_sweep_onto_a_directory_fails_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    let (status, _, err) = bounded(
        &[
            "sweep",
            "--vary",
            "payload.mass=0:0.2:400",
            "--force",
            "--out",
            tmp.path().to_str().unwrap(),
        ],
        Duration::from_secs(30),
    );
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(err.contains("is a directory"), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
}

/// `--format csv,csv` writes each file once.
#[test]
fn a_repeated_format_writes_once() {
    let tmp = tempfile::tempdir().unwrap();
    let o = flexarm(&[
        "run",
        "--out",
        tmp.path().to_str().unwrap(),
        "--format",
        "csv,csv,json,csv",
        "--set",
        "simulation.duration=0.1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stderr(&o).lines().filter(|l| l.starts_with("wrote ")).count(), 5);
}

/// `check` takes the file as `FILE` or as `--config FILE`, not both.
#[test]
fn check_takes_config_like_every_command() {
    let a = flexarm(&["check", "configs/single-link.toml"]);
    let b = flexarm(&["check", "--config", "configs/single-link.toml"]);
    assert!(a.status.success() && b.status.success());
    assert_eq!(a.stdout, b.stdout);
    let both = flexarm(&[
        "check",
        "configs/default.toml",
        "--config",
        "configs/single-link.toml",
    ]);
    assert_eq!(both.status.code(), Some(2));
}

/// What users read is words, not Rust debug text.
#[test]
fn messages_are_in_words() {
    let o = flexarm(&["check"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("excitation: tip deflection 0.02 m"), "{out}");
    assert!(!out.contains("TipDeflection") && !out.contains('{'), "{out}");
    let o = flexarm(&["check", "configs/nonlinear-move.toml"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("(cycloidal)") && !out.contains("Cycloidal"), "{out}");
}

/// A long run's memory does not grow with its duration: 1e6 samples of
/// both conditions in a 700 MB address space, where the two responses
/// alone would take 510 MB, before any copy for writing. The files are
/// complete.
#[test]
fn a_long_run_streams_in_bounded_memory() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("long");
    let (status, _, err) = bounded_in(
        &[
            "run",
            "--set",
            "simulation.duration=1000",
            "--format",
            "npy",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(300),
        700_000,
    );
    assert_eq!(status.code(), Some(0), "{err}");
    for bc in ["pinned-free", "clamped-free"] {
        let npy = std::fs::metadata(out.join(format!("{bc}.npy"))).unwrap().len();
        assert!(npy >= 1_000_001 * 32 * 8, "{npy} bytes");
    }
}

/// Issue 31, item 4: `--out` naming a symlink (one this test makes, never
/// a system path) writes the file it names and keeps the link; `-` is
/// standard output; a FIFO is written into and stays one; an FMU through a
/// link replaces the linked file.
#[test]
fn output_through_a_link_or_a_special_file_writes_into_it() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let sweep = |extra: &[&str]| {
        let mut args = vec![
            "sweep",
            "--vary",
            "payload.mass=0,0.1",
            "--set",
            "simulation.duration=0.2",
            "-q",
        ];
        args.extend(extra);
        flexarm(&args)
    };
    for i in 1..=2 {
        let shard = format!("{i}/2");
        let out = d.join(format!("s{i}.csv"));
        assert!(sweep(&["--shard", &shard, "--out", out.to_str().unwrap()])
            .status
            .success());
    }
    let real = d.join("real.csv");
    std::fs::write(&real, "old").unwrap();
    let link = d.join("link.csv");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let (s1, s2) = (d.join("s1.csv"), d.join("s2.csv"));
    let merge = |out: &str| {
        flexarm(&[
            "sweep",
            "merge",
            s1.to_str().unwrap(),
            s2.to_str().unwrap(),
            "--out",
            out,
            "--force",
        ])
    };
    let o = merge(link.to_str().unwrap());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(),
        "the link was replaced"
    );
    let merged = std::fs::read_to_string(&real).unwrap();
    assert!(
        merged.starts_with("payload.mass,") && merged.lines().count() == 3,
        "{merged}"
    );
    let o = merge("-");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout), merged);
    // A FIFO (read by a thread of this test).
    let fifo = d.join("pipe");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
    };
    let o = merge(fifo.to_str().unwrap());
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(reader.join().unwrap(), merged);
    assert!(std::os::unix::fs::FileTypeExt::is_fifo(
        &std::fs::metadata(&fifo).unwrap().file_type()
    ));
    // An FMU through a link.
    let unit = d.join("unit.fmu");
    std::fs::write(&unit, "old").unwrap();
    let unit_link = d.join("arm.fmu");
    std::os::unix::fs::symlink(&unit, &unit_link).unwrap();
    let o = flexarm(&[
        "fmu",
        "--bc",
        "clamped-free",
        "--out",
        unit_link.to_str().unwrap(),
        "--force",
    ]);
    if o.status.success() {
        assert!(std::fs::symlink_metadata(&unit_link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert!(
            std::fs::read(&unit).unwrap().starts_with(b"PK"),
            "the unit is where the link points"
        );
    } else {
        // Without the FMU library built beside the binary: said so.
        assert!(stderr(&o).contains("libflexarm_fmi2"), "{}", stderr(&o));
    }
}

/// Issue 31, items 9 and 13: what a legal-looking input may cost is
/// bounded before anything is built from it. A 60 000-level `--set` key
/// (it overflowed the stack) and a 70 kB value are refused by their
/// sizes; a scenario of 8 million array elements within the 16 MiB limit
/// (25 s and 1.2 GB before it was refused) and 60 `--vary` of a million
/// values each (95 s, 470 MB) are refused at once. Item 8: an integer key
/// other than elements and joint can be swept (its values are written as
/// integers).
#[test]
fn the_cost_of_an_input_is_bounded_before_it_is_paid() {
    let deep = vec!["a"; 60_000].join(".");
    let o = flexarm(&["check", "--set", &format!("{deep}=1")]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("a key of at most 8 parts"), "{}", stderr(&o));
    let long = format!("payload.mass=\"{}\"", "x".repeat(70_000));
    let o = flexarm(&["check", "--set", &long]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("a value of at most 65536 bytes"),
        "{}",
        stderr(&o)
    );
    let tmp = tempfile::tempdir().unwrap();
    let big = tmp.path().join("big.toml");
    std::fs::write(&big, format!("[x]\nv = [{}]\n", vec!["0"; 8_000_000].join(","))).unwrap();
    let started = Instant::now();
    let o = flexarm(&["check", "--config", big.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("at most 100000"), "{}", stderr(&o));
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "{:?}",
        started.elapsed()
    );
    let mut args = vec!["sweep".to_string()];
    for _ in 0..60 {
        args.extend(["--vary".into(), "payload.mass=0:1:1000000".into()]);
    }
    args.extend(["--out".into(), tmp.path().join("x.csv").display().to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let started = Instant::now();
    let o = flexarm(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("more than 1000000 cases"), "{}", stderr(&o));
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "{:?}",
        started.elapsed()
    );
    // An integer key swept: control.seed of a noisy PD loop.
    let out = tmp.path().join("seed.csv");
    let o = flexarm(&[
        "sweep",
        "--vary",
        "control.seed=1:3:3",
        "--set",
        "control.kind=pd",
        "--set",
        "simulation.duration=0.2",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(!text.contains("expected i64"), "{text}");
    assert!(
        text.lines()
            .skip(1)
            .all(|l| l.ends_with(',') || l.ends_with(",\"\"")),
        "a case failed:\n{text}"
    );
}

/// Issue 31, items 15 and 16. A file-size limit (`ulimit -f`) is an
/// error with clean-up (status 1, "File too large", nothing left), not a
/// kill by SIGXFSZ with the lock and temporaries left. SIGTERM ends a
/// sweep with its lock removed. `--help` into a full device is a failure
/// (status 1), not a success with the help lost. More floating frames than
/// a link's elements is a configuration error (status 2), by key.
#[test]
fn limits_signals_and_small_exits_are_handled() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("limited");
    let o = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "ulimit -f 200; exec {BIN} run --out {} --set simulation.duration=30",
            out.display()
        ))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("File too large"), "{}", stderr(&o));
    assert!(
        !out.exists() || entries(&out).is_empty(),
        "left {:?}",
        entries(&out)
    );
    // A sweep ended by SIGTERM: no lock left.
    let csv = tmp.path().join("sweep.csv");
    let mut child = Command::new(BIN)
        .args([
            "sweep",
            "--vary",
            "payload.mass=0:1:400",
            "-q",
            "--out",
            csv.to_str().unwrap(),
        ])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lock = tmp.path().join(".flexarm.lock.sweep.csv");
    let start = Instant::now();
    while !lock.exists() {
        assert!(start.elapsed() < Duration::from_secs(20), "no lock appeared");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let status = wait_until(&mut child, Duration::from_secs(20)).expect("ends after SIGTERM");
    assert_eq!(status.code(), Some(143));
    assert!(!lock.exists() && !csv.exists(), "{:?}", entries(tmp.path()));
    let full = std::fs::File::options().write(true).open("/dev/full").unwrap();
    let o = Command::new(BIN).arg("--help").stdout(full).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("cannot write the help"), "{}", stderr(&o));
    let o = flexarm(&[
        "check",
        "--set",
        "model=\"nonlinear\"",
        "--set",
        "solver.frames_per_link=9",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("solver.frames_per_link") && stderr(&o).contains("link 1 has 8"));
}

/// Issue 31, item 8: with no excitation there is no decay to measure; the
/// report calls the decay claim undetermined, and the claim that contains
/// it says its decay half is undetermined too (it said "false").
#[test]
fn the_report_says_undetermined_alike() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rep");
    let o = flexarm(&[
        "report",
        "--set",
        "excitation.kind=none",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let decay = md
        .lines()
        .find(|l| l.contains("pinned-free decays more slowly"))
        .unwrap();
    assert!(decay.contains("undetermined"), "{decay}");
    let both = md.lines().find(|l| l.contains("with faster decay")).unwrap();
    assert!(both.contains("faster decay: undetermined"), "{both}");
}

/// Issue 31, item 16: a named pipe nothing writes to, given as
/// `--config`, is an error after 5 s (it blocked forever), while a pipe
/// with a writer reads as a file; a newline in an output path is shown
/// escaped, so a path cannot forge a line of the log.
#[test]
fn a_silent_pipe_and_a_newline_in_a_path() {
    let tmp = tempfile::tempdir().unwrap();
    let fifo = tmp.path().join("scenario.toml");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let (status, _, err) = bounded(
        &["check", "--config", fifo.to_str().unwrap()],
        Duration::from_secs(30),
    );
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(err.contains("named pipe that nothing wrote to"), "{err}");
    // A writer: the pipe reads as the file it carries.
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::write(fifo, "[payload]\nmass = 0.2\n").unwrap())
    };
    let (status, out, err) = bounded(
        &["check", "--config", fifo.to_str().unwrap()],
        Duration::from_secs(30),
    );
    writer.join().unwrap();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(out.contains("mass 0.2 kg"), "{out}");
    let odd = tmp.path().join("new\nline");
    let o = flexarm(&[
        "run",
        "--out",
        odd.to_str().unwrap(),
        "--set",
        "simulation.duration=0.1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("new\\nline/pinned-free.csv"), "{e}");
    assert!(!e.lines().any(|l| l.starts_with("line/")), "a forged line: {e}");
}

/// Issue 31, item 7: links of very different stiffness (EI 1e-6, 1e9,
/// 1e-6 N m^2, each within its range): the eigenvalues cannot be resolved
/// (a passive arm came out with a mode of damping ratio -0.24, and
/// frequencies clipped to 0 before), so the scenario is refused with what
/// to change, and a sweep's case says so in its error column with its
/// frequencies left empty: never a clipped, null or unphysical number.
#[test]
fn modes_that_cannot_be_resolved_are_refused_not_printed() {
    let set = [
        "--set",
        "link.1.flexural_rigidity=1e-6",
        "--set",
        "link.2.flexural_rigidity=1e9",
        "--set",
        "link.3.flexural_rigidity=1e-6",
    ];
    for args in [
        vec!["modes"],
        vec!["modes", "--json"],
        vec!["modes", "--bc", "all"],
    ] {
        let mut a = args.clone();
        a.extend(set);
        let o = flexarm(&a);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(
            o.stdout.is_empty(),
            "{args:?} printed {}",
            String::from_utf8_lossy(&o.stdout)
        );
        let e = stderr(&o);
        assert!(
            e.contains("cannot be computed accurately") && e.contains("span 1.0e15"),
            "{e}"
        );
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("s.csv");
    let o = flexarm(&[
        "sweep",
        "--vary",
        "link.2.flexural_rigidity=1e-6,1e9",
        "--set",
        "link.1.flexural_rigidity=1e-6",
        "--set",
        "link.3.flexural_rigidity=1e-6",
        "--set",
        "simulation.duration=0.2",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut r = csv::Reader::from_path(&out).unwrap();
    let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
    assert!(rows[0][1].parse::<f64>().unwrap() > 0.0);
    assert!(
        rows[1][1].is_empty(),
        "a frequency for the unresolvable case: {:?}",
        &rows[1]
    );
    assert!(rows[1][rows[1].len() - 1].contains("cannot be computed accurately"));
}

/// Issue 31, item 11: a long `sweep` case and a long `report` held every
/// sample of their runs (1.3 GB and 1.2 GB at 1e6 samples) and aborted
/// under an address-space limit. They now keep summaries, not samples:
/// at 1e6 samples 365 MB and 234 MB, and both finish under an 800 MB
/// limit (`ulimit -v`, which counts every thread's stack and reservation
/// too).
#[test]
fn a_long_sweep_and_report_fit_in_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_flexarm");
    for args in [
        "sweep --vary payload.mass=0.05,0.1 --out sweep.csv --quiet",
        "report --out report",
    ] {
        let out = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!(
                "ulimit -v 800000 && {bin} {args} --set simulation.duration=1000"
            ))
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args} under 800 MB: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let sweep = std::fs::read_to_string(dir.path().join("sweep.csv")).unwrap();
    assert_eq!(sweep.lines().count(), 3, "{sweep}");
    assert!(dir.path().join("report/report.md").exists());
}
