//! Files out: CSV of responses, JSON documents, all written atomically
//! (to a temporary file in the target directory, renamed into place only
//! when every file of the batch is complete).

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;
use tempfile::NamedTempFile;

use crate::sim::Response;

#[derive(Debug)]
pub struct ExportError {
    pub path: PathBuf,
    pub message: String,
}

impl std::fmt::Display for ExportError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for ExportError {}

fn err(path: &Path, e: impl std::fmt::Display) -> ExportError {
    ExportError {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

pub mod plots;

/// A CSV error as the I/O error it wraps (so that a closed pipe stays a
/// `BrokenPipe`), or as an `Other` error.
pub fn csv_io(e: csv::Error) -> std::io::Error {
    if e.is_io_error() {
        if let csv::ErrorKind::Io(io) = e.into_kind() {
            return io;
        }
        unreachable!("is_io_error");
    }
    std::io::Error::other(e)
}

/// A JSON error as the I/O error it wraps, keeping its kind.
fn json_io(e: serde_json::Error) -> std::io::Error {
    match e.io_error_kind() {
        Some(kind) => std::io::Error::new(kind, e),
        None => std::io::Error::other(e),
    }
}

/// A batch of files that appear together or not at all.
#[derive(Default)]
pub struct Batch {
    staged: Vec<(tempfile::TempPath, PathBuf)>,
}

/// A temporary file in `dir` with ordinary (umask) permissions.
fn temp_in(dir: &Path, suffix: &str) -> std::io::Result<NamedTempFile> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(".flexarm-").suffix(suffix);
    // Exported data is ordinary user data: 0666 less the umask, not the
    // private 0600 of a temporary file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(dir)
}

impl Batch {
    pub fn new() -> Self {
        Batch::default()
    }

    /// Writes `path`'s future content into a temporary file beside it.
    pub fn stage(
        &mut self,
        path: &Path,
        write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<(), ExportError> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let mut builder = tempfile::Builder::new();
        builder.prefix(".flexarm-").suffix(".tmp");
        // Exported data is ordinary user data: 0666 less the umask, not the
        // private 0600 of a temporary file.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            builder.permissions(std::fs::Permissions::from_mode(0o666));
        }
        let tmp = builder.tempfile_in(dir).map_err(|e| err(path, e))?;
        {
            let mut w = BufWriter::new(tmp.as_file());
            write(&mut w).map_err(|e| err(path, e))?;
            w.flush().map_err(|e| err(path, e))?;
        }
        tmp.as_file().sync_all().map_err(|e| err(path, e))?;
        self.staged.push((tmp.into_temp_path(), path.to_path_buf()));
        Ok(())
    }

    /// Adds an already written temporary file (see [`Batch::temp_path`]).
    pub fn stage_written(&mut self, tmp: tempfile::TempPath, path: &Path) {
        self.staged.push((tmp, path.to_path_buf()));
    }

    /// A fresh temporary path beside `path`, ending in `suffix` (for
    /// writers that open files by name).
    pub fn temp_path(path: &Path, suffix: &str) -> Result<tempfile::TempPath, ExportError> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Ok(temp_in(dir, suffix).map_err(|e| err(path, e))?.into_temp_path())
    }

    /// The target paths of the staged files.
    pub fn targets(&self) -> impl Iterator<Item = &Path> {
        self.staged.iter().map(|(_, p)| p.as_path())
    }

    /// Renames every staged file into place. Unstaged (dropped) batches
    /// leave nothing behind.
    pub fn commit(self) -> Result<Vec<PathBuf>, ExportError> {
        let mut done = Vec::new();
        for (tmp, path) in self.staged {
            tmp.persist(&path).map_err(|e| err(&path, e.error))?;
            done.push(path);
        }
        Ok(done)
    }
}

/// CSV header of a response: `t`, the outputs, `energy`.
pub fn csv_header(r: &Response) -> Vec<String> {
    let mut h = vec!["t".to_string()];
    h.extend(r.names.iter().cloned());
    h.push("energy".into());
    h
}

/// Writes a response as CSV (shortest round-trip decimal floats).
pub fn write_csv(r: &Response, out: &mut dyn Write) -> std::io::Result<()> {
    write_csv_range(r, 0..r.len(), out)
}

/// Writes samples `range` of a response as CSV.
pub fn write_csv_range(
    r: &Response,
    range: std::ops::Range<usize>,
    out: &mut dyn Write,
) -> std::io::Result<()> {
    let mut w = csv::Writer::from_writer(out);
    w.write_record(csv_header(r)).map_err(csv_io)?;
    let mut row = Vec::with_capacity(r.columns.len() + 2);
    for k in range {
        row.clear();
        row.push(r.time[k]);
        row.extend(r.columns.iter().map(|c| c[k]));
        row.push(r.energy[k]);
        w.serialize(&row).map_err(csv_io)?;
    }
    w.flush()
}

/// Pretty JSON with a trailing newline.
pub fn write_json(value: &impl Serialize, out: &mut dyn Write) -> std::io::Result<()> {
    serde_json::to_writer_pretty(&mut *out, value).map_err(json_io)?;
    out.write_all(b"\n")
}

/// Writes a response as JSON: `{"t": [...], "theta1": [...], ..., "energy": [...]}`.
pub fn write_response_json(r: &Response, out: &mut dyn Write) -> std::io::Result<()> {
    let mut map = serde_json::Map::new();
    map.insert("t".into(), serde_json::json!(r.time));
    for (n, c) in r.names.iter().zip(&r.columns) {
        map.insert(n.clone(), serde_json::json!(c));
    }
    map.insert("energy".into(), serde_json::json!(r.energy));
    serde_json::to_writer(&mut *out, &serde_json::Value::Object(map)).map_err(json_io)?;
    out.write_all(b"\n")
}

/// Writes a response as NPY: one `float64` array of shape
/// `(samples, columns)`, columns in the CSV header order.
pub fn write_npy(r: &Response, out: &mut dyn Write) -> std::io::Result<()> {
    use npyz::WriterBuilder;
    let cols = r.columns.len() + 2;
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&[r.len() as u64, cols as u64])
        .writer(out)
        .begin_nd()?;
    for k in 0..r.len() {
        w.push(&r.time[k])?;
        for c in &r.columns {
            w.push(&c[k])?;
        }
        w.push(&r.energy[k])?;
    }
    w.finish()
}

/// Checks that `dir` exists (creating it) and that files can be created in it.
pub fn prepare_dir(dir: &Path) -> Result<(), ExportError> {
    std::fs::create_dir_all(dir).map_err(|e| err(dir, e))?;
    tempfile::Builder::new()
        .prefix(".flexarm-probe-")
        .tempfile_in(dir)
        .map(drop)
        .map_err(|e| err(dir, format!("not writable: {e}")))
}
