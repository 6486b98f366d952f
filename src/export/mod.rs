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
pub mod stream;

pub use flexarm_setup::sweep::csv_io;

/// A JSON error as the I/O error it wraps, keeping its kind.
fn json_io(e: serde_json::Error) -> std::io::Error {
    match e.io_error_kind() {
        Some(kind) => std::io::Error::new(kind, e),
        None => std::io::Error::other(e),
    }
}

/// The folder a file is in (`.` for a bare name).
pub fn parent_dir(path: &Path) -> &Path {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// A batch of files that appear together or not at all.
#[derive(Default)]
pub struct Batch {
    staged: Vec<(tempfile::TempPath, PathBuf)>,
}

/// Temporary files of this process are named `.flexarm-<pid>-XXXXXX<suffix>`:
/// the pid tells a later run whether their writer is still alive.
fn temp_prefix() -> String {
    format!(".flexarm-{}-", std::process::id())
}

/// Every temporary file and lock this process has created (those already
/// renamed or removed are simply gone): what a signal must clean up.
///
/// Files are created, batches renamed into place and a signal's clean-up
/// done with this lock held, and the clean-up keeps it until the process
/// has ended. So a file is either recorded before the clean-up reads the
/// list or never created, and the clean-up comes before a batch's renames
/// or after all of them.
static LIVE: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

fn live() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    LIVE.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A temporary file in `dir` with ordinary (umask) permissions.
fn temp_in(dir: &Path, suffix: &str) -> std::io::Result<NamedTempFile> {
    let mut builder = tempfile::Builder::new();
    let prefix = temp_prefix();
    builder.prefix(&prefix).suffix(suffix);
    // Exported data is ordinary user data: 0666 less the umask, not the
    // private 0600 of a temporary file.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let mut live = live();
    let tmp = builder.tempfile_in(dir)?;
    live.push(tmp.path().to_path_buf());
    Ok(tmp)
}

/// Removes every temporary file and lock of this process (a signal is
/// ending it). The lock it returns must be held until the process exits,
/// so that no thread creates or renames a file after the clean-up.
fn remove_live() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    let live = live();
    for p in live.iter() {
        let _ = std::fs::remove_file(p);
    }
    live
}

/// From now on SIGINT, SIGTERM and SIGHUP remove this process's temporary
/// files and locks, then end it with status 128 + the signal (130 for
/// Ctrl-C). For commands that write files; the dashboard and the sweep
/// handle their signals themselves.
pub fn clean_up_on_signals() -> Result<(), ExportError> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let mut signals =
        signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGHUP]).map_err(|e| ExportError {
            path: PathBuf::from("(signals)"),
            message: e.to_string(),
        })?;
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            let _held = remove_live();
            std::process::exit(128 + sig);
        }
    });
    Ok(())
}

/// Whether process `pid` is alive (`/proc` where there is one; elsewhere
/// every process is taken to be alive, so nothing of it is removed).
fn alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

/// The pid in a name `.flexarm-<pid>-...` (temporary files) or the content
/// of a lock.
fn pid_of_temp(name: &str) -> Option<u32> {
    name.strip_prefix(".flexarm-")?.split('-').next()?.parse().ok()
}

/// Removes the temporary files left in `dir` by flexarm processes that are
/// no longer running (killed before they could clean up).
pub fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        if let Some(pid) = pid_of_temp(name) {
            if pid != std::process::id() && !alive(pid) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// The output folder claimed by one flexarm process: `DIR/.flexarm.lock`
/// holds its pid, made with `create_new` (atomic), removed on drop and on
/// a signal. A lock whose process is gone is taken over.
#[derive(Debug)]
pub struct DirLock {
    path: PathBuf,
}

impl DirLock {
    /// Claims `dir`; the error names the process that holds it.
    pub fn acquire(dir: &Path) -> Result<DirLock, String> {
        DirLock::claim(dir, &dir.join(".flexarm.lock"))
    }

    /// Claims the one file `target` (a sweep's CSV): `.flexarm.lock.NAME`
    /// beside it, so that shards of one sweep write into one folder at once.
    pub fn acquire_file(target: &Path) -> Result<DirLock, String> {
        let dir = parent_dir(target);
        let name = target
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        DirLock::claim(target, &dir.join(format!(".flexarm.lock.{name}")))
    }

    fn claim(dir: &Path, path: &Path) -> Result<DirLock, String> {
        let path = path.to_path_buf();
        for _ in 0..2 {
            let mut live = live();
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    live.push(path.clone());
                    drop(live);
                    let _ = write!(f, "{}", std::process::id());
                    return Ok(DirLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = std::fs::read_to_string(&path)
                        .ok()
                        .and_then(|t| t.trim().parse::<u32>().ok());
                    match holder {
                        Some(pid) if alive(pid) => {
                            return Err(format!(
                                "{} is being written by another flexarm (pid {pid}); wait for it, or write elsewhere",
                                dir.display()
                            ))
                        }
                        // Its writer is gone (or it is being written right
                        // now, within microseconds): take it over once.
                        _ => {
                            let _ = std::fs::remove_file(&path);
                        }
                    }
                }
                Err(e) => return Err(format!("{}: cannot lock: {e}", dir.display())),
            }
        }
        Err(format!("{}: cannot lock (contended)", dir.display()))
    }
}

impl Drop for DirLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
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
        let dir = parent_dir(path);
        let tmp = temp_in(dir, ".tmp").map_err(|e| err(path, e))?;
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
        let dir = parent_dir(path);
        Ok(temp_in(dir, suffix).map_err(|e| err(path, e))?.into_temp_path())
    }

    /// The target paths of the staged files.
    pub fn targets(&self) -> impl Iterator<Item = &Path> {
        self.staged.iter().map(|(_, p)| p.as_path())
    }

    /// Renames every staged file into place. Unstaged (dropped) batches
    /// leave nothing behind.
    pub fn commit(self) -> Result<Vec<PathBuf>, ExportError> {
        // A signal's clean-up comes before every rename or after all.
        let _live = live();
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

/// Writes a response as CSV (shortest round-trip decimal floats), as
/// [`stream::CsvStream`] does chunk by chunk.
pub fn write_csv(r: &Response, out: &mut dyn Write) -> std::io::Result<()> {
    let mut csv = stream::CsvStream::new(out, r)?;
    csv.push(r)?;
    csv.finish()?.flush()
}

/// Pretty JSON with a trailing newline.
pub fn write_json(value: &impl Serialize, out: &mut dyn Write) -> std::io::Result<()> {
    serde_json::to_writer_pretty(&mut *out, value).map_err(json_io)?;
    out.write_all(b"\n")
}

/// Checks that `dir` exists (creating it) and that files can be created in it.
pub fn prepare_dir(dir: &Path) -> Result<(), ExportError> {
    std::fs::create_dir_all(dir).map_err(|e| err(dir, e))?;
    remove_stale_temporaries(dir);
    temp_in(dir, ".probe")
        .map(drop)
        .map_err(|e| err(dir, format!("not writable: {e}")))
}
