//! Recording: every sample of every column, appended to a CSV per
//! condition while the dashboard runs (`w` starts and stops it). Each file
//! grows under a temporary name beside its target and is renamed into place
//! when the recording stops (a key, quitting, the columns or the clock
//! starting over), so no half-written file ever carries the final name.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use super::app::App;
use crate::export::stream::CsvStream;
use crate::export::Batch;
use crate::model::BoundaryCondition;

struct Track {
    bc: BoundaryCondition,
    csv: CsvStream<BufWriter<File>>,
    tmp: tempfile::TempPath,
    target: PathBuf,
    /// Time of the last sample written, s.
    last: f64,
    rows: usize,
}

/// A recording in progress.
pub struct Recorder {
    tracks: Vec<Track>,
}

impl Recorder {
    /// Starts recording every panel of `app` into `BASE-record-<bc>.csv`
    /// in the working directory, from the newest sample on.
    pub fn start(app: &App, base: &str) -> Result<Recorder, String> {
        // Two recordings started in the same second get `-2`, `-3`, ...
        // (as exports do), not the same name.
        let name = |n: usize, bc: BoundaryCondition| {
            if n == 1 {
                PathBuf::from(format!("{base}-record-{bc}.csv"))
            } else {
                PathBuf::from(format!("{base}-{n}-record-{bc}.csv"))
            }
        };
        let mut n = 1;
        while app.lab.panels.iter().any(|p| name(n, p.bc()).exists()) {
            n += 1;
        }
        let mut tracks = Vec::new();
        for p in &app.lab.panels {
            let target = name(n, p.bc());
            let tmp = Batch::temp_path(&target, ".csv").map_err(|e| e.to_string())?;
            let file = File::create(&tmp).map_err(|e| format!("{}: {e}", target.display()))?;
            let csv = CsvStream::new(BufWriter::new(file), &p.history)
                .map_err(|e| format!("{}: {e}", target.display()))?;
            // From the newest sample on (it is written by the first append).
            let last = p
                .history
                .time
                .last()
                .map_or(f64::NEG_INFINITY, |t| t - 0.5 * app.dt());
            tracks.push(Track {
                bc: p.bc(),
                csv,
                tmp,
                target,
                last,
                rows: 0,
            });
        }
        Ok(Recorder { tracks })
    }

    /// Whether the panels are still the ones recorded, on the same clock.
    pub fn matches(&self, app: &App) -> bool {
        app.lab.panels.len() == self.tracks.len()
            && app
                .lab
                .panels
                .iter()
                .zip(&self.tracks)
                .all(|(p, t)| p.bc() == t.bc && p.history.time.last().is_none_or(|x| *x + 1e-9 >= t.last))
    }

    /// Appends the samples produced since the last call.
    pub fn append(&mut self, app: &App) -> Result<(), String> {
        for (p, t) in app.lab.panels.iter().zip(&mut self.tracks) {
            let h = &p.history;
            let from = h.time.partition_point(|x| *x <= t.last);
            if from < h.len() {
                t.csv
                    .push_from(h, from)
                    .map_err(|e| format!("{}: {e}", t.target.display()))?;
                t.rows += h.len() - from;
                t.last = h.time[h.len() - 1];
            }
        }
        Ok(())
    }

    /// Seconds recorded (of the first column).
    pub fn seconds(&self, dt: f64) -> f64 {
        self.tracks.first().map_or(0.0, |t| t.rows as f64 * dt)
    }

    /// Flushes every file and renames it into place; the names written.
    pub fn finish(self) -> Result<Vec<String>, String> {
        let mut names = Vec::new();
        for t in self.tracks {
            let mut w = t
                .csv
                .finish()
                .map_err(|e| format!("{}: {e}", t.target.display()))?;
            std::io::Write::flush(&mut w).map_err(|e| format!("{}: {e}", t.target.display()))?;
            drop(w);
            // Never over a file that appeared since the start (another
            // dashboard's recording of the same second): the next free
            // name instead.
            let mut target = t.target.clone();
            let mut tmp = t.tmp;
            let mut n = 2;
            loop {
                match tmp.persist_noclobber(&target) {
                    Ok(()) => break,
                    Err(e) if e.error.kind() == std::io::ErrorKind::AlreadyExists && n < 1000 => {
                        tmp = e.path;
                        let stem = t.target.file_stem().and_then(|s| s.to_str()).unwrap_or("record");
                        target = t.target.with_file_name(format!("{stem}-{n}.csv"));
                        n += 1;
                    }
                    Err(e) => return Err(format!("{}: {}", target.display(), e.error)),
                }
            }
            names.push(format!("{} ({} samples)", target.display(), t.rows));
        }
        Ok(names)
    }
}
