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
        let pid_namespace = std::fs::read_link("/proc/self/ns/pid").ok().map_or_else(
            || "unknown-ns".into(),
            |l| l.to_string_lossy().replace(char::is_whitespace, "_"),
        );
        Identity {
            host,
            boot,
            pid_namespace,
        }
    }

    /// Eight hex digits of a hash of the three (FNV-1a, its low 32 bits):
    /// short enough for a file name, and a clash of two machines' tags only
    /// makes their files be judged by pid, as before the tag.
    pub fn tag(&self) -> String {
        let text = format!("{}\n{}\n{}", self.host, self.boot, self.pid_namespace);
        let h = flexarm_setup::hash::fnv1a(flexarm_setup::hash::OFFSET, text.as_bytes());
        format!("{:08x}", h & 0xffff_ffff)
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
    clean_up_on(&[SIGINT, SIGTERM, SIGHUP])
}

/// As [`clean_up_on_signals`], for the signals `which`.
pub fn clean_up_on(which: &[i32]) -> Result<(), ExportError> {
    let mut signals = signal_hook::iterator::Signals::new(which).map_err(|e| ExportError {
        path: PathBuf::from("(signals)"),
        message: e.to_string(),
    })?;
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            crate::cli::progress::clear();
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
            match place_lock(&tmp, &path, &content) {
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

/// Puts the lock in place with its content: a hard link of the whole
/// temporary file (atomic). Where the file system has no hard links (FAT,
/// some network shares) it is created new and written: a reader may then
/// see it empty for an instant, which is judged by its age (fresh: alive),
/// never taken over.
fn place_lock(tmp: &Path, path: &Path, content: &str) -> std::io::Result<()> {
    match std::fs::hard_link(tmp, path) {
        Err(e) if e.kind() != std::io::ErrorKind::AlreadyExists => {
            let mut f = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(path)?;
            f.write_all(content.as_bytes()).inspect_err(|_| {
                let _ = std::fs::remove_file(path);
            })
        }
        other => other,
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

    /// Writes `path`'s future content into a temporary file beside it
    /// (beside what it names, if it is a symlink).
    pub fn stage(
        &mut self,
        path: &Path,
        write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<(), ExportError> {
        let tmp = Batch::temp_path(path, ".tmp")?;
        {
            let file = std::fs::OpenOptions::new()
                .write(true)
                .open(&tmp)
                .map_err(|e| err(path, e))?;
            let mut w = BufWriter::new(&file);
            write(&mut w).map_err(|e| err(path, e))?;
            w.flush().map_err(|e| err(path, e))?;
            drop(w);
            file.sync_all().map_err(|e| err(path, e))?;
        }
        self.staged.push((tmp, path.to_path_buf()));
        Ok(())
    }

    /// Adds an already written temporary file (see [`Batch::temp_path`]).
    pub fn stage_written(&mut self, tmp: tempfile::TempPath, path: &Path) {
        self.staged.push((tmp, path.to_path_buf()));
    }

    /// A fresh temporary path beside `path` (beside what it names, if it
    /// is a symlink: the rename then replaces the file, never the link),
    /// ending in `suffix` (for writers that open files by name).
    pub fn temp_path(path: &Path, suffix: &str) -> Result<tempfile::TempPath, ExportError> {
        let dir = match resolve(path)? {
            Target::File(real) => parent_dir(&real).to_path_buf(),
            // Copied into at commit: the temporary goes where this process
            // keeps its temporary files.
            Target::Special(_) | Target::Stdout => std::env::temp_dir(),
        };
        Ok(temp_in(&dir, suffix).map_err(|e| err(path, e))?.into_temp_path())
    }

    /// The target paths of the staged files.
    pub fn targets(&self) -> impl Iterator<Item = &Path> {
        self.staged.iter().map(|(_, p)| p.as_path())
    }

    /// Puts every staged file in place, as a unit: files whose targets
    /// are regular files (or symlinks to them, replaced where they point)
    /// are renamed over them, the old ones kept aside until every rename
    /// has succeeded; if one fails, those already renamed are put back and
    /// the error says so (or, if putting back fails too, what is where).
    /// A special file (`/dev/stdout`, a FIFO, a terminal) or `-` (standard
    /// output) is written into, after the renames. Unstaged (dropped)
    /// batches leave nothing behind.
    pub fn commit(self) -> Result<Vec<PathBuf>, ExportError> {
        // A signal's clean-up comes before every rename or after all.
        let live_guard = live();
        let mut renames = Vec::new();
        let mut copies = Vec::new();
        for (tmp, path) in self.staged {
            match resolve(&path)? {
                Target::File(real) => renames.push((tmp, path, real)),
                other => copies.push((tmp, path, other)),
            }
        }
        // The old files aside (hard links: nothing copied), to put back.
        let mut backups: Vec<Option<PathBuf>> = Vec::new();
        for (_, path, real) in &renames {
            if real.exists() {
                let b = temp_name_beside(real, ".old");
                match std::fs::hard_link(real, &b) {
                    Ok(()) => backups.push(Some(b)),
                    Err(e) => {
                        for b in backups.iter().flatten() {
                            let _ = std::fs::remove_file(b);
                        }
                        return Err(err(
                            path,
                            format!("nothing written: cannot keep the old file aside ({e})"),
                        ));
                    }
                }
            } else {
                backups.push(None);
            }
        }
        let mut done = Vec::new();
        let mut failure = None;
        for (i, (tmp, path, real)) in renames.into_iter().enumerate() {
            #[cfg(test)]
            if tests::FAIL_RENAME.load(std::sync::atomic::Ordering::SeqCst) == i + 1 {
                failure = Some((i, path, std::io::Error::other("injected rename failure")));
                drop(tmp);
                break;
            }
            match tmp.persist(&real) {
                Ok(()) => done.push((path, real)),
                Err(e) => {
                    failure = Some((i, path, e.error));
                    break;
                }
            }
        }
        if let Some((_, path, e)) = failure {
            // Put back what was renamed.
            let mut unrestored = Vec::new();
            for (k, (p, real)) in done.iter().enumerate() {
                let back = match &backups[k] {
                    Some(b) => std::fs::rename(b, real),
                    None => std::fs::remove_file(real),
                };
                if back.is_err() {
                    unrestored.push(p.display().to_string());
                }
            }
            for b in backups.iter().skip(done.len()).flatten() {
                let _ = std::fs::remove_file(b);
            }
            let what = if unrestored.is_empty() {
                "nothing was changed (the files renamed before it were put back)".to_string()
            } else {
                format!(
                    "the new {} could not be put back and are in place; the other files are as before",
                    unrestored.join(", ")
                )
            };
            return Err(err(&path, format!("{e}: {what}")));
        }
        for b in backups.into_iter().flatten() {
            let _ = std::fs::remove_file(b);
        }
        drop(live_guard);
        let mut out: Vec<PathBuf> = done.into_iter().map(|(p, _)| p).collect();
        for (tmp, path, target) in copies {
            let mut from = std::fs::File::open(&tmp).map_err(|e| err(&path, e))?;
            match target {
                Target::Stdout => {
                    let mut o = std::io::stdout().lock();
                    std::io::copy(&mut from, &mut o).map_err(|e| err(&path, e))?;
                    o.flush().map_err(|e| err(&path, e))?;
                }
                Target::Special(p) => {
                    let mut o = std::fs::OpenOptions::new()
                        .write(true)
                        .open(&p)
                        .map_err(|e| err(&path, e))?;
                    std::io::copy(&mut from, &mut o).map_err(|e| err(&path, e))?;
                    o.flush().map_err(|e| err(&path, e))?;
                }
                Target::File(_) => unreachable!("renamed above"),
            }
            out.push(path);
        }
        Ok(out)
    }
}

/// Where a write to a path goes.
#[derive(Debug, Clone, PartialEq)]
enum Target {
    /// A regular file (that may not exist yet): renamed over.
    File(PathBuf),
    /// A device, FIFO, socket or terminal: written into.
    Special(PathBuf),
    /// `-`: standard output.
    Stdout,
}

/// `path` with its symlinks followed: what is written where. A symlink to
/// nothing is an error (where the data would go is not a file).
fn resolve(path: &Path) -> Result<Target, ExportError> {
    if path.as_os_str() == "-" {
        return Ok(Target::Stdout);
    }
    let Ok(link) = std::fs::symlink_metadata(path) else {
        return Ok(Target::File(path.to_path_buf()));
    };
    let real = if link.file_type().is_symlink() {
        std::fs::canonicalize(path).map_err(|e| err(path, format!("a symlink to nothing writable ({e})")))?
    } else {
        path.to_path_buf()
    };
    let meta = std::fs::metadata(&real).map_err(|e| err(path, e))?;
    if meta.is_file() {
        Ok(Target::File(real))
    } else if meta.is_dir() {
        Err(err(path, "is a directory; name a file"))
    } else {
        Ok(Target::Special(real))
    }
}

/// A fresh name beside `path` for a temporary of this process.
fn temp_name_beside(path: &Path, suffix: &str) -> PathBuf {
    static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = format!(
        "{}{:x}{n}{suffix}",
        temp_prefix(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos())
    );
    parent_dir(path).join(name)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The rename (1-based) that `Batch::commit` fails, for the tests; 0:
    /// none.
    pub(super) static FAIL_RENAME: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

    fn listing(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        v.sort();
        v
    }

    /// Issue 31, items 3 and 4. A batch whose second rename fails leaves
    /// every file as it was (the first one put back) and says so; nothing
    /// temporary is left. A symlink target is written where it points,
    /// the link kept; a dangling one is refused before anything is
    /// written; a FIFO is written into and stays a FIFO.
    #[test]
    fn a_batch_is_committed_as_a_unit_and_links_are_written_through() {
        let d = tempfile::tempdir().unwrap();
        let (a, b) = (d.path().join("a.csv"), d.path().join("b.json"));
        std::fs::write(&a, "old a").unwrap();
        std::fs::write(&b, "old b").unwrap();
        let mut batch = Batch::new();
        batch.stage(&a, |w| w.write_all(b"new a")).unwrap();
        batch.stage(&b, |w| w.write_all(b"new b")).unwrap();
        FAIL_RENAME.store(2, std::sync::atomic::Ordering::SeqCst);
        let e = batch.commit().unwrap_err().to_string();
        FAIL_RENAME.store(0, std::sync::atomic::Ordering::SeqCst);
        assert!(e.contains("b.json") && e.contains("nothing was changed"), "{e}");
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "old a");
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "old b");
        assert_eq!(listing(d.path()), ["a.csv", "b.json"]);
        // The same batch without the fault: both new.
        let mut batch = Batch::new();
        batch.stage(&a, |w| w.write_all(b"new a")).unwrap();
        batch.stage(&b, |w| w.write_all(b"new b")).unwrap();
        batch.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "new b");
        assert_eq!(listing(d.path()), ["a.csv", "b.json"]);

        // Through a symlink: the file it names is replaced, not the link.
        let sub = d.path().join("real");
        std::fs::create_dir(&sub).unwrap();
        let real = sub.join("data.csv");
        std::fs::write(&real, "old").unwrap();
        let link = d.path().join("link.csv");
        std::os::unix::fs::symlink(&real, &link).unwrap();
        let mut batch = Batch::new();
        batch.stage(&link, |w| w.write_all(b"through")).unwrap();
        batch.commit().unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "through");
        assert_eq!(listing(&sub), ["data.csv"]);
        // A symlink to nothing: refused, nothing written.
        let dangling = d.path().join("dangling.csv");
        std::os::unix::fs::symlink(d.path().join("nowhere/x.csv"), &dangling).unwrap();
        let mut batch = Batch::new();
        let e = batch
            .stage(&dangling, |w| w.write_all(b"x"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("symlink to nothing"), "{e}");
        // A FIFO: written into, still a FIFO.
        let fifo = d.path().join("pipe");
        assert!(std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success());
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
        };
        let mut batch = Batch::new();
        batch.stage(&fifo, |w| w.write_all(b"into the pipe")).unwrap();
        batch.commit().unwrap();
        assert_eq!(reader.join().unwrap(), "into the pipe");
        assert!(std::os::unix::fs::FileTypeExt::is_fifo(
            &std::fs::metadata(&fifo).unwrap().file_type()
        ));
    }
}
