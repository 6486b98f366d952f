//! One key table: it maps keys to actions, and the footer and the help
//! overlay are generated from it, so they never disagree with the keys.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

/// Everything the user can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    ToggleJoint(usize),
    NextJoint,
    PrevJoint,
    TogglePayload,
    PayloadMore,
    PayloadLess,
    ToggleDamping,
    DampingMore,
    DampingLess,
    CycleQuantity,
    TogglePause,
    Restart,
    Kick,
    Slower,
    Faster,
    CycleTheme,
    Export,
    ToggleModes,
    /// One y-scale for both columns, or each its own.
    ToggleSharedScale,
    /// The next set of columns (pinned-free, servo, clamped-free).
    CycleColumns,
    /// Servo gain up / down (log steps).
    GainUp,
    GainDown,
    /// Root locus in the servo column, in place of its spectrum.
    ToggleLocus,
    /// The controller in the loop of every column: none, PD, LQR, none
    /// (`control.kind`, rebuilt from `t = 0`).
    CycleController,
    /// Start / stop recording every sample of every column to CSV.
    ToggleRecord,
    /// The displacement chart's time window halved / doubled.
    WindowShorter,
    WindowLonger,
    /// The spectrum's band halved / doubled (zoom on the low frequencies).
    SpectrumZoomIn,
    SpectrumZoomOut,
    /// The spectrum's amplitude in dB / linear.
    ToggleLogAmplitude,
    /// The displacement charts' y-scale locked where it is / following.
    ToggleLockScale,
    /// The time cursor earlier / later (pauses).
    CursorLeft,
    CursorRight,
    ToggleHelp,
    /// The parameter panel: every scenario key, and any set as `--set`
    /// does (checked, rebuilt in the background).
    Params,
    /// Ctrl-Z: the terminal restored, the process stopped (job control);
    /// `fg` brings the dashboard back.
    Suspend,
    /// Esc: closes the help overlay first, then quits.
    Back,
    Quit,
}

/// A key as written in the settings file: `q`, `space`, `tab`, `esc`,
/// `ctrl-c`, `+`, `[`, `shift-tab`, `f1` ...
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Key {
    pub code: KeyCode,
    pub ctrl: bool,
}

impl Key {
    pub fn parse(text: &str) -> Result<Key, String> {
        let t = text.trim();
        let (ctrl, rest) = match t.strip_prefix("ctrl-") {
            Some(r) => (true, r),
            None => (false, t),
        };
        let code = match rest.to_ascii_lowercase().as_str() {
            "space" => KeyCode::Char(' '),
            "tab" => KeyCode::Tab,
            "shift-tab" | "backtab" => KeyCode::BackTab,
            "esc" | "escape" => KeyCode::Esc,
            "enter" => KeyCode::Enter,
            "left" => KeyCode::Left,
            "right" => KeyCode::Right,
            "up" => KeyCode::Up,
            "down" => KeyCode::Down,
            f if f.starts_with('f') && f.len() > 1 && f[1..].parse::<u8>().is_ok() => {
                KeyCode::F(f[1..].parse().expect("checked"))
            }
            _ => {
                let mut chars = rest.chars();
                match (chars.next(), chars.next()) {
                    (Some(c), None) => KeyCode::Char(c),
                    _ => {
                        return Err(format!(
                            "\"{text}\" is not a key (e.g. \"q\", \"space\", \"tab\", \"ctrl-c\", \"+\")"
                        ))
                    }
                }
            }
        };
        Ok(Key { code, ctrl })
    }

    pub fn matches(&self, ev: &KeyEvent) -> bool {
        let ctrl = ev.modifiers.contains(KeyModifiers::CONTROL);
        match (&self.code, &ev.code) {
            (KeyCode::Char(a), KeyCode::Char(b)) => a == b && self.ctrl == ctrl,
            (a, b) => a == b && self.ctrl == ctrl,
        }
    }

    pub fn label(&self) -> String {
        let base = match self.code {
            KeyCode::Char(' ') => "space".to_string(),
            KeyCode::Char(c) => c.to_string(),
            KeyCode::Tab => "Tab".into(),
            KeyCode::BackTab => "S-Tab".into(),
            KeyCode::Esc => "Esc".into(),
            KeyCode::Enter => "Enter".into(),
            KeyCode::F(n) => format!("F{n}"),
            ref other => format!("{other:?}"),
        };
        if self.ctrl {
            format!("Ctrl-{base}")
        } else {
            base
        }
    }
}

/// One row of the key table.
#[derive(Debug, Clone)]
pub struct Binding {
    /// Name in the settings file's `[keys]` table.
    pub name: &'static str,
    pub action: Action,
    pub keys: Vec<Key>,
    /// Help overlay text.
    pub help: String,
    /// Short footer text, if the binding is shown in the footer.
    pub footer: Option<&'static str>,
}

fn k(s: &str) -> Key {
    Key::parse(s).expect("default key")
}

/// The default key table, in help order.
pub fn default_table() -> Vec<Binding> {
    use super::app::steps::{DAMPING_FACTOR, PAYLOAD_FACTOR};
    let b = |name, action, keys: &[&str], help: &str, footer| Binding {
        name,
        action,
        keys: keys.iter().map(|s| k(s)).collect(),
        help: help.to_string(),
        footer,
    };
    let payload_more = format!("payload mass x{PAYLOAD_FACTOR}");
    let payload_less = format!("payload mass /{PAYLOAD_FACTOR}");
    let damping_more = format!("damping ratio x{DAMPING_FACTOR}");
    let damping_less = format!("damping ratio /{DAMPING_FACTOR}");
    let gain_up = "servo gain kp up (4/decade)".to_string();
    let gain_down = "servo gain kp down (to 0)".to_string();
    vec![
        b(
            "joint1",
            Action::ToggleJoint(0),
            &["1"],
            "show/hide joint 1",
            None,
        ),
        b(
            "joint2",
            Action::ToggleJoint(1),
            &["2"],
            "show/hide joint 2",
            None,
        ),
        b(
            "joint3",
            Action::ToggleJoint(2),
            &["3"],
            "show/hide joint 3",
            None,
        ),
        b(
            "next_joint",
            Action::NextJoint,
            &["tab", "j"],
            "next joint (phase, spectrum)",
            Some("joint"),
        ),
        b(
            "prev_joint",
            Action::PrevJoint,
            &["shift-tab", "k"],
            "select previous joint",
            None,
        ),
        b(
            "payload",
            Action::TogglePayload,
            &["p"],
            "payload on/off",
            Some("payload"),
        ),
        b(
            "payload_more",
            Action::PayloadMore,
            &["+", "="],
            &payload_more,
            None,
        ),
        b("payload_less", Action::PayloadLess, &["-"], &payload_less, None),
        b(
            "damping",
            Action::ToggleDamping,
            &["d"],
            "damping on/off: struct., hub",
            Some("damping"),
        ),
        b("damping_more", Action::DampingMore, &["]"], &damping_more, None),
        b("damping_less", Action::DampingLess, &["["], &damping_less, None),
        b(
            "quantity",
            Action::CycleQuantity,
            &["v"],
            "quantity: y, w or theta",
            Some("quantity"),
        ),
        b(
            "pause",
            Action::TogglePause,
            &["space"],
            "pause/resume",
            Some("pause"),
        ),
        b("restart", Action::Restart, &["r"], "restart from t = 0", None),
        b("kick", Action::Kick, &["x"], "kick: the disturbance again", None),
        b("slower", Action::Slower, &["<", ","], "slower simulation", None),
        b(
            "faster",
            Action::Faster,
            &[">", "."],
            "faster simulation",
            Some("speed"),
        ),
        b("theme", Action::CycleTheme, &["t"], "cycle theme", None),
        b(
            "export",
            Action::Export,
            &["e"],
            "export: CSV, screen txt+ANSI",
            Some("export"),
        ),
        b("record", Action::ToggleRecord, &["w"], "record CSV on/off", None),
        b(
            "modes",
            Action::ToggleModes,
            &["m"],
            "mode shapes / live charts",
            Some("modes"),
        ),
        b(
            "scale",
            Action::ToggleSharedScale,
            &["s"],
            "one y-scale / one per column",
            None,
        ),
        b(
            "window_shorter",
            Action::WindowShorter,
            &["("],
            "time window /2",
            None,
        ),
        b(
            "window_longer",
            Action::WindowLonger,
            &[")"],
            "time window x2",
            None,
        ),
        b(
            "spectrum_zoom_in",
            Action::SpectrumZoomIn,
            &["z"],
            "spectrum band /2",
            None,
        ),
        b(
            "spectrum_zoom_out",
            Action::SpectrumZoomOut,
            &["Z"],
            "spectrum band x2",
            None,
        ),
        b(
            "log_amplitude",
            Action::ToggleLogAmplitude,
            &["L"],
            "spectrum in dB / linear",
            None,
        ),
        b(
            "lock_scale",
            Action::ToggleLockScale,
            &["Y"],
            "lock the y-scale / follow",
            None,
        ),
        b(
            "columns",
            Action::CycleColumns,
            &["c"],
            "cycle columns (servo, all 3)",
            None,
        ),
        b("gain_up", Action::GainUp, &["g"], &gain_up, None),
        b("gain_down", Action::GainDown, &["G"], &gain_down, None),
        b(
            "locus",
            Action::ToggleLocus,
            &["l"],
            "root locus / servo spectrum",
            None,
        ),
        b(
            "controller",
            Action::CycleController,
            &["u"],
            "controller: none/pd/lqr",
            None,
        ),
        b(
            "cursor_left",
            Action::CursorLeft,
            &["left"],
            "time cursor earlier (pauses)",
            None,
        ),
        b(
            "cursor_right",
            Action::CursorRight,
            &["right"],
            "time cursor later",
            None,
        ),
        b("help", Action::ToggleHelp, &["?"], "this help", Some("help")),
        b("params", Action::Params, &[":"], "set any scenario key", None),
        b("back", Action::Back, &["esc"], "close help / cursor", None),
        b(
            "suspend",
            Action::Suspend,
            &["ctrl-z"],
            "suspend (fg resumes)",
            None,
        ),
        b("quit", Action::Quit, &["q", "ctrl-c"], "quit", Some("quit")),
    ]
}

/// The key table with `[keys]` overrides from the settings file applied.
pub fn table_with(overrides: &[(String, String)]) -> Result<Vec<Binding>, String> {
    let mut table = default_table();
    for (name, keys) in overrides {
        let row = table.iter_mut().find(|b| b.name == name).ok_or_else(|| {
            let names: Vec<&str> = default_table().iter().map(|b| b.name).collect();
            format!("[keys] {name}: no such action (one of {})", names.join(", "))
        })?;
        row.keys = keys
            .split_whitespace()
            .map(Key::parse)
            .collect::<Result<_, _>>()
            .map_err(|e| format!("[keys] {name}: {e}"))?;
    }
    // Ctrl-C always quits, whatever the bindings.
    if let Some(q) = table.iter_mut().find(|b| b.action == Action::Quit) {
        if !q.keys.iter().any(|k| k.ctrl && k.code == KeyCode::Char('c')) {
            q.keys.push(k("ctrl-c"));
        }
    }
    // One key, one action: a key bound twice would leave one action dead.
    for (i, a) in table.iter().enumerate() {
        for b in &table[i + 1..] {
            if let Some(key) = a.keys.iter().find(|k| b.keys.contains(k)) {
                return Err(format!(
                    "[keys] \"{}\" is bound to both {} and {}: give each action its own keys",
                    key.label(),
                    a.name,
                    b.name
                ));
            }
        }
    }
    Ok(table)
}

/// The action bound to a key event.
pub fn action_for(table: &[Binding], ev: &KeyEvent) -> Option<Action> {
    table
        .iter()
        .find(|b| b.keys.iter().any(|k| k.matches(ev)))
        .map(|b| b.action)
}

/// `"1/2/3"`-style key label of a binding.
pub fn keys_label(b: &Binding) -> String {
    b.keys.iter().map(Key::label).collect::<Vec<_>>().join("/")
}

#[cfg(test)]
mod tests {
    /// Two actions on one key: the second would be dead, so it is refused.
    #[test]
    fn a_key_bound_twice_is_refused() {
        let e = table_with(&[("quit".into(), "p".into())]).unwrap_err();
        assert!(
            e.contains("\"p\"") && e.contains("payload") && e.contains("quit"),
            "{e}"
        );
        assert!(table_with(&[("quit".into(), "Q".into())]).is_ok());
        assert!(table_with(&[]).is_ok(), "the default table has no key twice");
    }

    use super::*;

    fn ev(c: char) -> KeyEvent {
        KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE)
    }

    #[test]
    fn every_documented_key_maps() {
        let t = default_table();
        for (c, a) in [
            ('1', Action::ToggleJoint(0)),
            ('2', Action::ToggleJoint(1)),
            ('3', Action::ToggleJoint(2)),
            ('j', Action::NextJoint),
            ('k', Action::PrevJoint),
            ('p', Action::TogglePayload),
            ('+', Action::PayloadMore),
            ('-', Action::PayloadLess),
            ('d', Action::ToggleDamping),
            ('[', Action::DampingLess),
            (']', Action::DampingMore),
            ('v', Action::CycleQuantity),
            (' ', Action::TogglePause),
            ('r', Action::Restart),
            ('x', Action::Kick),
            ('<', Action::Slower),
            ('>', Action::Faster),
            ('t', Action::CycleTheme),
            ('e', Action::Export),
            ('m', Action::ToggleModes),
            ('c', Action::CycleColumns),
            ('g', Action::GainUp),
            ('G', Action::GainDown),
            ('l', Action::ToggleLocus),
            ('u', Action::CycleController),
            ('(', Action::WindowShorter),
            (')', Action::WindowLonger),
            ('z', Action::SpectrumZoomIn),
            ('Z', Action::SpectrumZoomOut),
            ('L', Action::ToggleLogAmplitude),
            ('Y', Action::ToggleLockScale),
            ('?', Action::ToggleHelp),
            ('q', Action::Quit),
        ] {
            assert_eq!(action_for(&t, &ev(c)), Some(a), "{c}");
        }
        assert_eq!(
            action_for(&t, &KeyEvent::new(KeyCode::Tab, KeyModifiers::NONE)),
            Some(Action::NextJoint)
        );
        assert_eq!(
            action_for(&t, &KeyEvent::new(KeyCode::Esc, KeyModifiers::NONE)),
            Some(Action::Back)
        );
        assert_eq!(
            action_for(&t, &KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)),
            Some(Action::Quit)
        );
        assert_eq!(
            action_for(&t, &ev('c')),
            Some(Action::CycleColumns),
            "plain c is not ctrl-c"
        );
    }

    #[test]
    fn overrides_rebind_and_keep_ctrl_c() {
        let t = table_with(&[("quit".into(), "Q".into()), ("pause".into(), "y space".into())]).unwrap();
        assert_eq!(action_for(&t, &ev('Q')), Some(Action::Quit));
        assert_eq!(action_for(&t, &ev('q')), None);
        assert_eq!(action_for(&t, &ev('y')), Some(Action::TogglePause));
        assert_eq!(
            action_for(&t, &KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)),
            Some(Action::Quit)
        );
        let e = table_with(&[("fly".into(), "f".into())]).unwrap_err();
        assert!(e.contains("fly") && e.contains("quit"), "{e}");
        let e = table_with(&[("quit".into(), "qq".into())]).unwrap_err();
        assert!(e.contains("qq"), "{e}");
    }
}
