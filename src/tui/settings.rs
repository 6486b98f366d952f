//! The dashboard settings file (`$XDG_CONFIG_HOME/flexarm/settings.toml` on
//! Linux, the platform's config directory elsewhere; `FLEXARM_SETTINGS`
//! names another file). Command-line flags beat it.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;

#[derive(Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    pub theme: Option<String>,
    pub fps: Option<u32>,
    pub marker: Option<String>,
    pub window: Option<f64>,
    #[serde(default)]
    pub keys: BTreeMap<String, String>,
}

/// A commented template of every setting (`flexarm tui --print-settings`).
pub const TEMPLATE: &str = r#"# flexarm dashboard settings.
# Location: $XDG_CONFIG_HOME/flexarm/settings.toml (usually ~/.config/flexarm/),
# or the file named by FLEXARM_SETTINGS. Every key is optional; command-line
# flags (--theme, --fps, --marker, --window) override this file.

# Theme: dark | light | high-contrast | mono, or a path to a theme file
# (see themes/*.toml in the source for the format). NO_COLOR selects mono.
# theme = "dark"

# Frame rate cap, frames per second (1 to 120).
# fps = 30

# Chart marker: braille | dot | halfblock (for fonts without braille) | ascii
# (every symbol ASCII; chosen by itself for TERM=vt100 and non-UTF-8 locales).
# marker = "braille"

# Seconds of history in the displacement charts (0.5 to 120).
# window = 10.0

# Key bindings: action = "key [key ...]". Keys: a character, or space, tab,
# shift-tab, esc, enter, left, right, up, down, f1..f12, ctrl-<key>.
# Ctrl-C always quits.
[keys]
# joint1 = "1"
# joint2 = "2"
# joint3 = "3"
# next_joint = "tab j"
# prev_joint = "shift-tab k"
# payload = "p"
# payload_more = "+ ="
# payload_less = "-"
# damping = "d"
# damping_more = "]"
# damping_less = "["
# quantity = "v"
# pause = "space"
# restart = "r"
# kick = "x"
# slower = "< ,"
# faster = "> ."
# theme = "t"
# export = "e"
# modes = "m"
# scale = "s"
# help = "?"
# back = "esc"
# quit = "q ctrl-c"
"#;

/// Where the settings file is looked for.
pub fn path() -> Option<PathBuf> {
    // An empty FLEXARM_SETTINGS is unset, not a file named "".
    if let Some(p) = std::env::var_os("FLEXARM_SETTINGS").filter(|p| !p.is_empty()) {
        return Some(PathBuf::from(p));
    }
    directories::ProjectDirs::from("", "", "flexarm").map(|d| d.config_dir().join("settings.toml"))
}

/// Loads the settings file. A missing file in the default place is the
/// defaults; a file named by `FLEXARM_SETTINGS` must exist.
pub fn load() -> Result<Settings, String> {
    load_from(
        path(),
        std::env::var_os("FLEXARM_SETTINGS").is_some_and(|p| !p.is_empty()),
    )
}

/// As [`load`] from `path`; `named`: the user named it (it must exist).
pub fn load_from(path: Option<PathBuf>, named: bool) -> Result<Settings, String> {
    let Some(p) = path else {
        return Ok(Settings::default());
    };
    if !named && !p.exists() {
        return Ok(Settings::default());
    }
    let shown = crate::config::printable(&p.display().to_string()).into_owned();
    match crate::config::read_text(&p) {
        Ok(text) => parse(&text, &shown),
        Err(e) if named && !p.exists() => Err(format!("{shown} (FLEXARM_SETTINGS): cannot read: {e}")),
        Err(e) => Err(format!("{shown}: cannot read: {e}")),
    }
}

pub fn parse(text: &str, source: &str) -> Result<Settings, String> {
    let s: Settings = toml::from_str(text).map_err(|e| format!("{source}: {}", e.to_string().trim_end()))?;
    if let Some(f) = s.fps {
        if !(1..=120).contains(&f) {
            return Err(format!("{source}: fps = {f} is not allowed: 1 to 120"));
        }
    }
    if let Some(w) = s.window {
        if !(w.is_finite() && (0.5..=120.0).contains(&w)) {
            return Err(format!("{source}: window = {w} is not allowed: 0.5 to 120 s"));
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn template_parses_to_defaults() {
        assert_eq!(parse(TEMPLATE, "template").unwrap(), Settings::default());
    }

    #[test]
    fn values_and_errors() {
        let s = parse("theme = \"light\"\nfps = 60\n[keys]\nquit = \"Q\"\n", "s.toml").unwrap();
        assert_eq!(s.theme.as_deref(), Some("light"));
        assert_eq!(s.fps, Some(60));
        assert_eq!(s.keys["quit"], "Q");
        let e = parse("fps = 0\n", "s.toml").unwrap_err();
        assert!(
            e.contains("s.toml") && e.contains("fps") && e.contains("1 to 120"),
            "{e}"
        );
        let e = parse("colour = 1\n", "s.toml").unwrap_err();
        assert!(e.contains("colour"), "{e}");
    }

    /// A settings file the user named (`FLEXARM_SETTINGS`) must exist; a
    /// missing one in the default place is the defaults.
    #[test]
    fn a_named_settings_file_must_exist() {
        let missing = PathBuf::from("/nonexistent/flexarm-settings.toml");
        let e = load_from(Some(missing.clone()), true).unwrap_err();
        assert!(
            e.contains("FLEXARM_SETTINGS") && e.contains("flexarm-settings.toml"),
            "{e}"
        );
        assert_eq!(load_from(Some(missing), false).unwrap(), Settings::default());
    }
}
