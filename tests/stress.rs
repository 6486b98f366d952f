//! Output integrity under a crowd of writers (issue 31): 8 concurrent
//! writers of `flexarm run --out DIR --force` into one folder (each
//! retrying while another holds it), 50 rounds, half of them sent
//! SIGINT, SIGTERM or SIGKILL at a random moment. After every round the
//! folder holds one finished run's files, whole and consistent with each
//! other; nothing temporary is left but a killed run's (which the next
//! run removes); at the end, nothing.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const WRITERS: usize = 8;
const ROUNDS: usize = 50;
const DT: f64 = 1e-3;

/// A run's duration in whole milliseconds (its name in this test).
fn ms(seconds: f64) -> i64 {
    (seconds * 1e3).round() as i64
}

/// A reproducible pseudo-random sequence (the same rounds every run).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
}

/// The run of writer `w` in round `r`: its duration (s) tells its files
/// from every other run's.
fn duration(r: usize, w: usize) -> f64 {
    0.2 + 1e-3 * (r * WRITERS + w) as f64
}

fn spawn(dir: &Path, seconds: f64) -> Child {
    Command::new(env!("CARGO_BIN_EXE_flexarm"))
        .args(["run", "--bc", "pinned-free", "--force", "--out"])
        .arg(dir)
        .arg("--set")
        .arg(format!("simulation.duration={seconds:.3}"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn flexarm")
}

/// The folder's files are one run's: the CSV whole (its rows are the
/// summary's duration), its tip peak the summary's. Returns the duration.
fn one_runs_files(dir: &Path) -> f64 {
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary.json"))
            .expect("summary.json parses");
    let seconds = summary["duration_s"].as_f64().expect("duration_s");
    let peak = summary["pinned_free"]["joints"][0]["peak_y_m"]
        .as_f64()
        .expect("peak_y_m");
    let mut csv = csv::Reader::from_path(dir.join("pinned-free.csv")).expect("pinned-free.csv");
    let y1 = csv
        .headers()
        .expect("header")
        .iter()
        .position(|h| h == "y1")
        .expect("a y1 column");
    let (mut rows, mut csv_peak, mut last_t) = (0usize, 0.0f64, f64::NAN);
    for r in csv.records() {
        let r = r.expect("a whole record");
        last_t = r[0].parse().expect("t");
        csv_peak = csv_peak.max(r[y1].parse::<f64>().expect("y1").abs());
        rows += 1;
    }
    assert_eq!(
        rows,
        (seconds / DT).round() as usize + 1,
        "the CSV of the {seconds} s run is whole"
    );
    assert!(
        (last_t - seconds).abs() < 1e-9,
        "last t {last_t} of the {seconds} s run"
    );
    // (The duration tells the runs apart; the peak, which most runs reach
    // in their first 0.2 s, checks the CSV's numbers: the CSV prints 17
    // digits, summary.json the shortest that round-trip, an ulp apart.)
    assert!(
        (csv_peak - peak).abs() <= 1e-14 * peak,
        "the CSV and summary.json of one run ({seconds} s): {csv_peak} against {peak}"
    );
    seconds
}

/// Names in `dir` that are not the run's files.
fn others(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .expect("read dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n != "summary.json" && n != "pinned-free.csv")
        .collect()
}

/// How a writer's turn ended.
#[derive(Debug, Clone, Copy, PartialEq)]
enum End {
    Finished,
    Stopped,
    Killed,
}

/// Writer `w`'s turn in round `r`: `flexarm run` again while the folder
/// is another's (exit 2, naming it), as a cluster job retries; `signal`
/// sent at its time to the writer's process of the moment.
fn writer(dir: &Path, seconds: f64, signal: Option<(&'static str, Duration)>) -> (End, usize) {
    let start = Instant::now();
    let mut refused = 0;
    let mut sent = false;
    loop {
        let mut child = spawn(dir, seconds);
        let status = loop {
            if let Some(status) = child.try_wait().expect("try_wait") {
                break status;
            }
            if let Some((name, at)) = signal {
                if !sent && start.elapsed() >= at {
                    let _ = Command::new("kill")
                        .args([&format!("-{name}"), &child.id().to_string()])
                        .status();
                    sent = true;
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut err);
        }
        match status.code() {
            Some(0) => return (End::Finished, refused),
            Some(2) => {
                // The folder is another run's: named, and nothing written.
                assert!(
                    err.contains("is being written by another flexarm"),
                    "{seconds} s: {err}"
                );
                refused += 1;
                std::thread::sleep(Duration::from_millis(5));
            }
            Some(130 | 143) if sent => return (End::Stopped, refused),
            // SIGKILL, or SIGINT/SIGTERM before the handler was in place
            // (before anything was created).
            None if sent => return (End::Killed, refused),
            code => panic!("the {seconds} s run (signal {signal:?}) ended with {code:?}: {err}"),
        }
    }
}

#[test]
fn eight_writers_fifty_rounds_with_signals() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("out");
    let mut rng = Lcg(31);
    let mut ends: Vec<End> = Vec::new();
    let mut refused = 0;
    for round in 0..ROUNDS {
        let turns: Vec<(f64, Option<(&'static str, Duration)>)> = (0..WRITERS)
            .map(|w| {
                let signal = match rng.next() % 6 {
                    0 => Some("INT"),
                    1 => Some("TERM"),
                    2 => Some("KILL"),
                    _ => None,
                };
                let at = Duration::from_millis(rng.next() % 200);
                (duration(round, w), signal.map(|s| (s, at)))
            })
            .collect();
        let results: Vec<(End, usize)> = std::thread::scope(|scope| {
            let jobs: Vec<_> = turns
                .iter()
                .map(|&(seconds, signal)| {
                    let dir = &dir;
                    scope.spawn(move || writer(dir, seconds, signal))
                })
                .collect();
            jobs.into_iter().map(|j| j.join().expect("writer")).collect()
        });
        let finished: Vec<i64> = turns
            .iter()
            .zip(&results)
            .filter(|(_, (end, _))| *end == End::Finished)
            .map(|(t, _)| ms(t.0))
            .collect();
        if dir.join("summary.json").exists() {
            // One run's files, whole: this round's last to commit when one
            // finished (a run stopped by a signal just after its commit
            // counts: its files are whole), else an earlier round's.
            let seconds = one_runs_files(&dir);
            let this_round: Vec<i64> = turns.iter().map(|t| ms(t.0)).collect();
            assert!(
                if finished.is_empty() {
                    ms(seconds) < this_round[0] || this_round.contains(&ms(seconds))
                } else {
                    this_round.contains(&ms(seconds))
                },
                "round {round}: the folder holds the {seconds} s run's files; finished: {finished:?} ms"
            );
            // Only what a killed run left (its pid is in the name) besides.
            for n in others(&dir) {
                assert!(
                    n.starts_with(".flexarm"),
                    "round {round}: {n} is neither the run's nor a temporary file"
                );
            }
        }
        ends.extend(results.iter().map(|r| r.0));
        refused += results.iter().map(|r| r.1).sum::<usize>();
    }
    // The next run removes what killed runs left.
    let last = spawn(&dir, 0.2).wait_with_output().unwrap();
    assert!(last.status.success(), "{}", String::from_utf8_lossy(&last.stderr));
    assert_eq!(ms(one_runs_files(&dir)), 200);
    assert_eq!(others(&dir), Vec::<String>::new(), "nothing temporary is left");
    let count = |e: End| ends.iter().filter(|x| **x == e).count();
    let (finished, stopped, killed) = (count(End::Finished), count(End::Stopped), count(End::Killed));
    eprintln!(
        "{} turns: {finished} finished, {stopped} stopped by SIGINT or SIGTERM, {killed} killed; \
{refused} refusals (folder in use) on the way",
        WRITERS * ROUNDS
    );
    // The signals land on running writers, not only on finished ones (a
    // SIGINT or SIGTERM that comes while the process starts, before its
    // handler is in place and before it has created anything, kills it:
    // counted as killed). Three runs: 327-333 finished, 13-21 stopped,
    // 50-54 killed, about 2150 refusals (the counts vary with the timing).
    assert!(finished >= ROUNDS && stopped > 0 && stopped + killed >= 15 && refused > 0);
}
