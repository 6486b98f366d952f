//! A controller in another process, in any language: `[control] kind =
//! "process"`, `command = ["python3", "pd.py"]`.
//!
//! The line protocol (text, one line per message, numbers in shortest
//! round-trip form, fields separated by spaces):
//!
//! 1. flexarm starts the command (in the scenario file's folder) and
//!    writes one header line, a comment:
//!    `# flexarm-control 1 joints 3 rate_hz 1000 readings theta1 theta2 ...`
//! 2. at each controller tick it writes `t r1 r2 ... rn` (the tick's time,
//!    s, and the sensors' readings in the header's order);
//! 3. the controller answers with one line of one torque per joint
//!    (N m, link side), spaces or commas between them, and flushes;
//! 4. at the end flexarm closes the controller's input; a controller
//!    should then exit (it is killed after a second).
//!
//! Lines the controller receives that start with `#` are comments, to be
//! skipped. No answer within `timeout` seconds, an answer that is not
//! `joints` numbers, or the controller exiting is an error of the run,
//! quoting the last lines the controller wrote to its standard error.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::control::closed::{External, Interface, UserController};

/// The protocol's version, in the header line.
pub const PROTOCOL: u32 = 1;

/// Lines of the controller's standard error kept for messages.
const STDERR_LINES: usize = 8;

/// The law of a controller run as `argv` in `dir`, answering each tick
/// within `timeout`.
pub fn process_law(argv: Vec<String>, dir: PathBuf, timeout: Duration) -> External {
    let describe = format!("`{}`", argv.join(" "));
    External {
        kind: "process",
        describe,
        make: Arc::new(move |interface: &Interface| {
            Process::start(&argv, &dir, timeout, interface).map(|p| Box::new(p) as Box<dyn UserController>)
        }),
    }
}

/// A running controller process.
struct Process {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<std::io::Result<String>>,
    stderr: Arc<Mutex<VecDeque<String>>>,
    timeout: Duration,
    joints: usize,
    line: String,
}

impl Process {
    fn start(
        argv: &[String],
        dir: &std::path::Path,
        timeout: Duration,
        i: &Interface,
    ) -> Result<Process, String> {
        let (program, args) = argv.split_first().ok_or("an empty command")?;
        let mut command = Command::new(program);
        command
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if !dir.as_os_str().is_empty() {
            command.current_dir(dir);
        }
        let mut child = command.spawn().map_err(|e| format!("cannot start it: {e}"))?;
        let stdout = child.stdout.take().expect("piped");
        let stderr = child.stderr.take().expect("piped");
        let (send, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let end = line.is_err();
                if send.send(line).is_err() || end {
                    break;
                }
            }
        });
        let kept = Arc::new(Mutex::new(VecDeque::new()));
        let keep = Arc::clone(&kept);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut k = keep.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                if k.len() == STDERR_LINES {
                    k.pop_front();
                }
                k.push_back(line);
            }
        });
        let mut p = Process {
            stdin: child.stdin.take(),
            child,
            lines,
            stderr: kept,
            timeout,
            joints: i.joints,
            line: String::new(),
        };
        let header = format!(
            "# flexarm-control {PROTOCOL} joints {} rate_hz {} readings {}\n",
            i.joints,
            i.rate_hz,
            i.readings.join(" ")
        );
        p.send(&header)?;
        Ok(p)
    }

    fn send(&mut self, text: &str) -> Result<(), String> {
        let stdin = self.stdin.as_mut().ok_or("its input is closed")?;
        if let Err(e) = stdin.write_all(text.as_bytes()).and_then(|()| stdin.flush()) {
            return Err(self.gone(&format!("cannot write to it ({e})")));
        }
        Ok(())
    }

    /// Why it stopped answering, with its exit status and the end of its
    /// standard error.
    fn gone(&mut self, what: &str) -> String {
        use std::fmt::Write as _;
        // Give a dying process a moment, for its status and last words.
        let mut status = None;
        for _ in 0..50 {
            if let Ok(Some(s)) = self.child.try_wait() {
                status = Some(s);
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let mut why = what.to_string();
        if let Some(s) = status {
            let _ = write!(why, "; it exited ({s})");
        }
        let err = self
            .stderr
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if !err.is_empty() {
            why.push_str("; its standard error ended with:");
            for l in err.iter() {
                why.push_str("\n  ");
                why.push_str(&crate::config::printable(l));
            }
        }
        why
    }
}

impl UserController for Process {
    fn update(&mut self, t: f64, readings: &[f64]) -> Result<Vec<f64>, String> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = write!(self.line, "{t:?}");
        for r in readings {
            let _ = write!(self.line, " {r:?}");
        }
        self.line.push('\n');
        let line = std::mem::take(&mut self.line);
        let sent = self.send(&line);
        self.line = line;
        sent?;
        let answer = match self.lines.recv_timeout(self.timeout) {
            Ok(Ok(answer)) => answer,
            Ok(Err(e)) => return Err(self.gone(&format!("cannot read its answer at t = {t} s ({e})"))),
            Err(RecvTimeoutError::Timeout) => {
                return Err(self.gone(&format!(
                    "no answer at t = {t} s within {} s (control.timeout)",
                    self.timeout.as_secs_f64()
                )))
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(self.gone(&format!("it closed its output before answering at t = {t} s")))
            }
        };
        let fields: Vec<&str> = answer
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        let torques: Option<Vec<f64>> = fields.iter().map(|f| f.parse::<f64>().ok()).collect();
        match torques {
            Some(u) if u.len() == self.joints && u.iter().all(|x| x.is_finite()) => Ok(u),
            _ => Err(format!(
                "its answer at t = {t} s is {:?}, not {} finite torques (N m) on one line",
                crate::config::printable(&answer),
                self.joints
            )),
        }
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        // End of input: the controller's cue to exit.
        drop(self.stdin.take());
        for _ in 0..100 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
