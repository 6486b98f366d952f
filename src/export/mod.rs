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

/// Temporary files of this process are named
/// `.flexarm-<pid>-<machine>-XXXXXX<suffix>`: the pid and the machine tag
/// ([`Identity::tag`]) tell a later run whether their writer is provably
/// gone (the same machine, boot and pid namespace, and no such process).
fn temp_prefix() -> String {
    format!(".flexarm-{}-{}-", std::process::id(), identity().tag())
}

/// Where a process runs: the host, the kernel's boot and the pid
/// namespace. A pid means a process only within the same three: a lock or
/// temporary file of another host (a shared file system on a cluster) or
/// another container can never be judged by its pid here.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    pub host: String,
    pub boot: String,
    pub pid_namespace: String,
}

impl Identity {
    fn here() -> Identity {
        let read = |p: &str| {
            std::fs::read_to_string(p)
                .map(|s| s.trim().to_string())
                .ok()
                .filter(|s| !s.is_empty() && !s.contains(char::is_whitespace))
        };
        let host = read("/proc/sys/kernel/hostname")
            .or_else(|| read("/etc/hostname"))
            .unwrap_or_else(|| "unknown-host".into());
        let boot = read("/proc/sys/kernel/random/boot_id").unwrap_or_else(|| "unknown-boot".into());
        let pid_namespace = std::fs::read_link("/proc/self/ns/pid")
            .ok()
            .map(|l| l.to_string_lossy().replace(char::is_whitespace, "_"))
            .unwrap_or_else(|| "unknown-ns".into());
        Identity {
            host,
            boot,
            pid_namespace,
        }
    }

    /// Eight hex digits of a hash of the three (FNV-1a): short enough for
    /// a file name, and a clash of two machines' tags only makes their
    /// files be judged by pid, as before the tag.
    pub fn tag(&self) -> String {
        let mut h: u32 = 0x811c_9dc5;
        for b in format!("{}\n{}\n{}", self.host, self.boot, self.pid_namespace).bytes() {
            h ^= u32::from(b);
            h = h.wrapping_mul(0x0100_0193);
        }
        format!("{h:08x}")
    }

    /// Whether a process recorded with `other` can be judged by its pid here.
    fn local(&self, other: &Identity) -> bool {
        self == other
    }
}

/// This process's [`Identity`].
pub fn identity() -> &'static Identity {
    static ID: std::sync::OnceLock<Identity> = std::sync::OnceLock::new();
    ID.get_or_init(Identity::here)
}

/// A temporary file or lock of a writer that cannot be judged by its pid
/// (another host, boot or container; or written by an older flexarm) is
/// taken to be dead once it has not been touched for this long. A live
/// writer's lock is touched every [`LOCK_HEARTBEAT`].
pub const STALE_AFTER: std::time::Duration = std::time::Duration::from_secs(600);

/// How often a held lock's modification time is refreshed.
pub const LOCK_HEARTBEAT: std::time::Duration = std::time::Duration::from_secs(20);

/// Whether `path` was last modified longer than [`STALE_AFTER`] ago.
fn aged_out(path: &Path) -> bool {
    std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|age| age > STALE_AFTER)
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

/// The pid and machine tag in a temporary file's name
/// `.flexarm-<pid>-<tag>-...` (the tag `None` in an older flexarm's
/// `.flexarm-<pid>-XXXXXX`).
fn pid_of_temp(name: &str) -> Option<(u32, Option<&str>)> {
    let mut parts = name.strip_prefix(".flexarm-")?.split('-');
    let pid = parts.next()?.parse().ok()?;
    let tag = parts
        .next()
        .filter(|t| t.len() == 8 && t.bytes().all(|b| b.is_ascii_hexdigit()));
    Some((pid, tag))
}

/// Removes the temporary files left in `dir` by flexarm processes that are
/// provably gone (killed before they could clean up): of this machine,
/// boot and pid namespace, with no such process. Others' (another host on
/// a shared folder, another container) are removed only once they have
/// aged out ([`STALE_AFTER`] untouched).
pub fn remove_stale_temporaries(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let ours = identity().tag();
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some((pid, tag)) = pid_of_temp(name) else {
            continue;
        };
        let dead = match tag {
            Some(t) if t == ours => pid != std::process::id() && !alive(pid),
            _ => aged_out(&e.path()),
        };
        if dead {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// The output folder claimed by one flexarm process: `DIR/.flexarm.lock`
/// holds its pid and [`Identity`] (`pid host boot pid-namespace`). It is
/// written whole into a temporary file and hard-linked into place, so it
/// exists only with its content (a lock being written is never read as
/// empty and taken over) and exactly one of several writers racing for it
/// gets it. A held lock is touched every [`LOCK_HEARTBEAT`]. A lock is
/// taken over only when its writer is provably gone: this machine, boot and
/// pid namespace with no such process, or this host after a reboot; one of
/// another host or container only once it has aged out ([`STALE_AFTER`]
/// without a heartbeat). Removed on drop and on a signal.
#[derive(Debug)]
pub struct DirLock {
    path: PathBuf,
    /// Dropped to stop the heartbeat.
    _heartbeat: std::sync::mpsc::Sender<()>,
}

/// What a lock file says of its holder.
fn lock_holder(text: &str) -> Option<(u32, Identity)> {
    let mut f = text.split_whitespace();
    let pid = f.next()?.parse().ok()?;
    let id = Identity {
        host: f.next()?.to_string(),
        boot: f.next()?.to_string(),
        pid_namespace: f.next()?.to_string(),
    };
    Some((pid, id))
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
        let me = identity();
        let content = format!(
            "{} {} {} {}\n",
            std::process::id(),
            me.host,
            me.boot,
            me.pid_namespace
        );
        let cannot = |e: std::io::Error| format!("{}: cannot lock: {e}", dir.display());
        for _ in 0..3 {
            let mut live = live();
            // The whole content first, then linked into place: atomic.
            let tmp = {
                let mut t = tempfile::Builder::new()
                    .prefix(&temp_prefix())
                    .suffix(".lock")
                    .tempfile_in(parent_dir(&path))
                    .map_err(cannot)?;
                t.write_all(content.as_bytes()).map_err(cannot)?;
                t.into_temp_path()
            };
            match std::fs::hard_link(&tmp, &path) {
                Ok(()) => {
                    live.push(path.clone());
                    drop(live);
                    drop(tmp);
                    return Ok(DirLock {
                        _heartbeat: heartbeat(path.clone()),
                        path,
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    drop(tmp);
                    drop(live);
                    let Ok(text) = std::fs::read_to_string(&path) else {
                        continue; // gone meanwhile: try again
                    };
                    let gone = match lock_holder(&text) {
                        Some((pid, id)) if me.local(&id) => !alive(pid),
                        // This host, another boot: it died with the boot.
                        Some((_, id)) if id.host == me.host && id.boot != me.boot => true,
                        Some(_) | None => aged_out(&path),
                    };
                    if !gone {
                        let who = match lock_holder(&text) {
                            Some((pid, id)) if me.local(&id) => format!("pid {pid}"),
                            Some((pid, id)) => format!("pid {pid} on {}", config_printable(&id.host)),
                            None => "a process that is still writing its lock".into(),
                        };
                        return Err(format!(
                            "{} is being written by another flexarm ({who}); wait for it, or write elsewhere",
                            dir.display()
                        ));
                    }
                    // Taken over only if it is still the lock judged gone.
                    if std::fs::read_to_string(&path).ok().as_deref() == Some(text.as_str()) {
                        let _ = std::fs::remove_file(&path);
                    }
                }
                Err(e) => return Err(cannot(e)),
            }
        }
        Err(format!("{}: cannot lock (contended)", dir.display()))
    }
}

/// A host name as it may be shown (no control characters).
fn config_printable(s: &str) -> String {
    crate::config::printable(s).into_owned()
}

/// Touches `path` every [`LOCK_HEARTBEAT`] until the returned sender is
/// dropped.
fn heartbeat(path: PathBuf) -> std::sync::mpsc::Sender<()> {
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    std::thread::spawn(move || {
        while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(LOCK_HEARTBEAT) {
            if let Ok(f) = std::fs::File::options().append(true).open(&path) {
                let _ = f.set_modified(std::time::SystemTime::now());
            }
        }
    });
    tx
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
