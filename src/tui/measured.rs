//! A measured trace over the dashboard's simulations (`flexarm tui
//! --measured FILE.csv`, and `--follow` for a file a rig is still
//! writing): the rig's signals drawn over the simulated ones, their
//! residual in the readout, and the rig's measured input driving the
//! simulations.
//!
//! The file is the one `flexarm fit` reads: a header whose first column is
//! the time (`t` or `time`, s), then signals named as the run's columns
//! (`y3`, `theta1`, ...) and optionally the applied joint torques
//! `input_torque1..N` (N m). Those torques, linearly interpolated at each
//! sample and held over it (as a CSV input plays, docs/physics.md §12),
//! drive every column's model; following a file, the simulations never run
//! past the newest row, so that they see the input before they use it.
//!
//! Following: a thread reads what the file has gained every
//! [`FOLLOW_POLL`], complete lines only, and sends the new rows into the
//! event loop's one channel; a row that is not numbers, not finite, of the
//! wrong width or not later than the last is reported (its row number)
//! and skipped.

use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::sim::Response;

/// How often a followed file is looked at.
pub const FOLLOW_POLL: Duration = Duration::from_millis(50);

/// Longest line of a followed file (a line longer is an error, not a
/// buffer that grows without end).
const MAX_LINE: usize = 1 << 16;

/// The measured data, as read so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// The file, as given.
    pub path: PathBuf,
    /// Sample times, s, increasing.
    pub times: Vec<f64>,
    /// Column names after the time's.
    pub names: Vec<String>,
    /// The columns.
    pub columns: Vec<Vec<f64>>,
    /// Whether the file is followed as it grows.
    pub following: bool,
    /// Per joint, the column of its measured torque (`input_torque<j>`).
    inputs: Vec<Option<usize>>,
    /// Rows read so far, the header being row 1 (for messages).
    pub rows: usize,
}

/// What the follower thread sends.
#[derive(Debug, Clone, PartialEq)]
pub enum Follow {
    /// New rows: each a time then the values, in the header's order.
    Rows(Vec<Vec<f64>>),
    /// A line that could not be read (it is skipped), or the file failed.
    Error(String),
}

impl Trace {
    /// Reads `path` for an arm of `joints` joints. A file to follow may
    /// have no rows yet (only its header); one not followed is checked as
    /// `flexarm fit` checks its data. Also the byte offset where reading
    /// stopped (after the last complete line).
    pub fn load(path: &Path, joints: usize, following: bool) -> Result<(Trace, u64), String> {
        let what = |e: String| format!("--measured {}: {e}", path.display());
        let text = crate::config::read_text(path).map_err(what)?;
        let complete = if following {
            text.rfind('\n').map_or(0, |i| i + 1)
        } else {
            text.len()
        };
        let mut lines = text[..complete].lines();
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| what("no header row (a time column, then the signals)".into()))?
            .split(',')
            .map(|c| c.trim().to_string())
            .collect();
        if !matches!(header.first().map(String::as_str), Some("t" | "time")) || header.len() < 2 {
            return Err(what(
                "row 1: the first column must be the time, named \"t\" or \"time\" (s), then the measured signals"
                    .into(),
            ));
        }
        let names = header[1..].to_vec();
        let inputs = (1..=joints)
            .map(|j| names.iter().position(|n| *n == format!("input_torque{j}")))
            .collect();
        let mut trace = Trace {
            path: path.to_path_buf(),
            times: Vec::new(),
            columns: vec![Vec::new(); names.len()],
            names,
            following,
            inputs,
            rows: 1,
        };
        if !following {
            // The fit's own checks, which name the row and the column.
            let data = flexarm_setup::fit::Measured::read_csv(path).map_err(|e| format!("--measured {e}"))?;
            trace.times = data.times;
            trace.columns = data.columns;
            trace.rows += trace.times.len();
            return Ok((trace, complete as u64));
        }
        let rows: Vec<Vec<f64>> = lines
            .filter(|l| !l.trim().is_empty())
            .map(parse_row)
            .collect::<Result<_, _>>()
            .map_err(&what)?;
        trace.push(rows).map_err(what)?;
        Ok((trace, complete as u64))
    }

    /// The column `name`.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.columns[i].as_slice())
    }

    /// Appends rows (a time, then one value per column); a row that is not
    /// later than the last, not finite or of the wrong width is refused,
    /// saying its time (the rows before it are kept, those after it not).
    pub fn push(&mut self, rows: Vec<Vec<f64>>) -> Result<(), String> {
        for row in rows {
            self.rows += 1;
            let at = row.first().map_or(String::new(), |t| format!(" at t = {t} s"));
            if row.len() != self.names.len() + 1 {
                return Err(format!(
                    "a row{at} of {} values; the header has {}",
                    row.len(),
                    self.names.len() + 1
                ));
            }
            if row.iter().any(|x| !x.is_finite()) {
                return Err(format!("a row{at} with a value that is not a finite number"));
            }
            if let Some(&last) = self.times.last() {
                if row[0] <= last {
                    return Err(format!("a row{at}, not after the last row's {last} s"));
                }
            }
            self.times.push(row[0]);
            for (c, v) in self.columns.iter_mut().zip(&row[1..]) {
                c.push(*v);
            }
        }
        Ok(())
    }

    /// The newest time read, s.
    pub fn last_time(&self) -> Option<f64> {
        self.times.last().copied()
    }

    /// Whether the data hold measured torques to drive the models with.
    pub fn drives(&self) -> bool {
        self.inputs.iter().any(Option::is_some)
    }

    /// The measured torques at `t` (linear between rows; zero before the
    /// first, the last row's after it); zero on a joint without a column.
    pub fn torques_at(&self, t: f64) -> Vec<f64> {
        let before = self.times.first().is_none_or(|first| t < *first);
        self.inputs
            .iter()
            .map(|c| match *c {
                Some(c) if !before => crate::input::linear(&self.times, &self.columns[c], t),
                _ => 0.0,
            })
            .collect()
    }

    /// The rows with `t0 <= t <= t1`: their times and column `name`.
    pub fn window(&self, name: &str, t0: f64, t1: f64) -> Option<(&[f64], &[f64])> {
        let x = self.column(name)?;
        let a = self.times.partition_point(|t| *t < t0);
        let b = self.times.partition_point(|t| *t <= t1);
        Some((&self.times[a..b], &x[a..b]))
    }

    /// The RMS of simulated minus measured `name` over the rows in
    /// `[t0, t1]` that the simulated `history` (its column `column`)
    /// covers, interpolated at the rows' times; and how many rows.
    pub fn residual_rms(
        &self,
        name: &str,
        history: &Response,
        column: usize,
        t0: f64,
        t1: f64,
    ) -> Option<(f64, usize)> {
        let (h0, h1) = (*history.time.first()?, *history.time.last()?);
        let (times, values) = self.window(name, t0.max(h0), t1.min(h1))?;
        let sim = &history.columns[column];
        let mut sum = 0.0;
        for (t, y) in times.iter().zip(values) {
            let s = crate::input::linear(&history.time, sim, *t);
            sum += (s - y) * (s - y);
        }
        (!times.is_empty()).then(|| ((sum / times.len() as f64).sqrt(), times.len()))
    }
}

/// A data line: numbers, comma separated.
fn parse_row(line: &str) -> Result<Vec<f64>, String> {
    line.split(',')
        .map(|c| {
            let c = c.trim();
            c.parse::<f64>().map_err(|_| format!("{c:?} is not a number"))
        })
        .collect()
}

/// Follows `path` from byte `offset`, whose next line is row `row` of the
/// file: every [`FOLLOW_POLL`] the lines completed since are parsed and
/// sent; `send` returning false (the dashboard has ended) ends the thread.
/// A file that shrinks (replaced or truncated) is an error, sent once; the
/// thread then ends.
pub fn spawn_follower(
    path: PathBuf,
    mut offset: u64,
    mut row: usize,
    send: impl Fn(Follow) -> bool + Send + 'static,
) {
    std::thread::spawn(move || {
        let mut pending: Vec<u8> = Vec::new();
        loop {
            std::thread::sleep(FOLLOW_POLL);
            let mut file = match std::fs::File::open(&path) {
                Ok(f) => f,
                Err(e) => {
                    let _ = send(Follow::Error(format!("{}: {e}", path.display())));
                    return;
                }
            };
            let len = file.metadata().map_or(0, |m| m.len());
            if len < offset {
                let _ = send(Follow::Error(format!(
                    "{}: the file shrank (truncated or replaced); no longer following",
                    path.display()
                )));
                return;
            }
            if len == offset {
                continue;
            }
            let mut bytes = Vec::new();
            if file.seek(SeekFrom::Start(offset)).is_err()
                || file.take(len - offset).read_to_end(&mut bytes).is_err()
            {
                continue;
            }
            offset += bytes.len() as u64;
            pending.extend(bytes);
            let Some(end) = pending.iter().rposition(|b| *b == b'\n') else {
                if pending.len() > MAX_LINE {
                    let _ = send(Follow::Error(format!(
                        "{}: a line longer than 64 KiB",
                        path.display()
                    )));
                    return;
                }
                continue;
            };
            let text = String::from_utf8_lossy(&pending[..=end]).into_owned();
            pending.drain(..=end);
            let mut rows = Vec::new();
            for line in text.lines() {
                if line.trim().is_empty() {
                    row += 1;
                    continue;
                }
                match parse_row(line) {
                    Ok(r) => rows.push(r),
                    Err(e) => {
                        if !send(Follow::Error(format!(
                            "{}: row {row}: {e} (skipped)",
                            path.display()
                        ))) {
                            return;
                        }
                    }
                }
                row += 1;
            }
            if !send(Follow::Rows(rows)) {
                return;
            }
        }
    });
}
