//! The `.fmu` archive: a zip of `modelDescription.xml`, the shared library
//! under `binaries/<platform>/flexarm.<ext>`, and the scenario and its
//! condition under `resources/`. Written to a temporary file beside the
//! target and renamed: no half-written unit under the final name.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use flexarm_core::model::BoundaryCondition;

use crate::describe::{self, CONDITION_FILE, MODEL_IDENTIFIER, SCENARIO_FILE};

/// The environment variable that names the unit's shared library, where
/// it is not beside the program (`libflexarm_fmi2.so` and the like).
pub const LIBRARY_ENV: &str = "FLEXARM_FMU_LIBRARY";

/// FMI 2.0's name of this platform's binaries folder.
pub fn platform() -> Result<&'static str, String> {
    match (std::env::consts::OS, std::env::consts::ARCH) {
        ("linux", "x86_64") => Ok("linux64"),
        ("linux", "x86") => Ok("linux32"),
        ("macos", _) => Ok("darwin64"),
        ("windows", "x86_64") => Ok("win64"),
        ("windows", "x86") => Ok("win32"),
        (os, arch) => Err(format!("FMI 2.0 names no binaries folder for {arch} {os}")),
    }
}

/// The file name cargo gives the unit's library on this platform.
pub fn library_file() -> String {
    format!(
        "{}flexarm_fmi2{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    )
}

/// Where the unit's shared library is: `$FLEXARM_FMU_LIBRARY`, else the
/// first of `dirs` that holds it, each dir's `deps` folder first: cargo
/// builds the library there with the binary that depends on it, while the
/// copy beside the binary is only as new as the last `cargo build` of the
/// whole workspace.
pub fn locate(dirs: &[PathBuf]) -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os(LIBRARY_ENV) {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(format!("{LIBRARY_ENV}={}: no such file", p.display()))
        };
    }
    let name = library_file();
    let tried: Vec<PathBuf> = dirs
        .iter()
        .flat_map(|d| [d.join("deps").join(&name), d.join(&name)])
        .collect();
    tried.iter().find(|p| p.is_file()).cloned().ok_or_else(|| {
        format!(
            "the FMU's library {name} is not beside flexarm (looked in {}); build it with `cargo build --release -p flexarm-fmi2`, or name it with {LIBRARY_ENV}",
            tried.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        )
    })
}

/// Writes the unit of scenario `text` (its `source` for messages) on `bc`
/// to `out`, with the shared library `library`. Returns its description.
pub fn write(
    text: &str,
    source: &str,
    bc: BoundaryCondition,
    library: &Path,
    out: &Path,
) -> Result<describe::Description, String> {
    let s = flexarm_setup::config::parse(text, source, &[]).map_err(|e| e.to_string())?;
    let d = describe::describe(&s, text, bc).map_err(|e| e.0)?;
    let lib = std::fs::read(library).map_err(|e| format!("{}: {e}", library.display()))?;
    let platform = platform()?;
    let ext = std::env::consts::DLL_SUFFIX;
    // Through a symlink, the file it names is replaced, never the link; a
    // unit is a zip archive, so anything but a regular file is refused.
    let resolved;
    let out = match std::fs::symlink_metadata(out) {
        Ok(m) if m.file_type().is_symlink() => {
            resolved = std::fs::canonicalize(out)
                .map_err(|e| format!("{}: a symlink to nothing writable ({e})", out.display()))?;
            resolved.as_path()
        }
        _ => out,
    };
    if std::fs::metadata(out).is_ok_and(|m| !m.is_file()) {
        return Err(format!(
            "{}: not a regular file (an .fmu is written as a file)",
            out.display()
        ));
    }
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut tmp = tempfile::Builder::new()
        .prefix(".flexarm-fmu-")
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    {
        let mut zip = zip::ZipWriter::new(tmp.as_file_mut());
        let opts =
            zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        let mut put = |name: &str, bytes: &[u8], mode: u32| -> Result<(), String> {
            zip.start_file(name, opts.unix_permissions(mode))
                .map_err(|e| e.to_string())?;
            zip.write_all(bytes).map_err(|e| e.to_string())
        };
        put(
            "modelDescription.xml",
            describe::model_description(&d).as_bytes(),
            0o644,
        )?;
        put(
            &format!("binaries/{platform}/{MODEL_IDENTIFIER}{ext}"),
            &lib,
            0o755,
        )?;
        put(&format!("resources/{SCENARIO_FILE}"), text.as_bytes(), 0o644)?;
        put(
            &format!("resources/{CONDITION_FILE}"),
            format!("{}\n", bc.name()).as_bytes(),
            0o644,
        )?;
        zip.finish().map_err(|e| e.to_string())?;
    }
    tmp.as_file().sync_all().map_err(|e| e.to_string())?;
    // A unit is a file to share: readable by all, as other files written here.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt as _;
        std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o644))
            .map_err(|e| e.to_string())?;
    }
    tmp.persist(out)
        .map_err(|e| format!("{}: {}", out.display(), e.error))?;
    Ok(d)
}
