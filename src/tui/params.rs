//! The parameter panel: every scenario key the running scenario sets, with
//! its value, and a line to set any key as `--set` does (`KEY=VALUE`),
//! checked by the config loader itself before anything is rebuilt.
//!
//! A component: its state, its keys ([`ParamPanel::key`] maps a press to
//! an edit that the dashboard, [`super::app::App::param_key`], applies),
//! its mouse ([`ParamPanel::scroll`]) and its drawing
//! ([`ParamPanel::render`]).

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Modifier;
use ratatui::text::{Line, Span};
use ratatui::widgets::{
    Block, Clear, Paragraph, Scrollbar, ScrollbarOrientation, ScrollbarState, StatefulWidget, Widget,
};

use super::app::App;
use super::ui::{centered, wrap_words};

/// Where the running scenario came from, so that an edit is checked and
/// applied exactly as `--set` would be: the file's text, its name for
/// messages, and the overrides so far (the command line's, then the
/// panel's).
#[derive(Debug, Clone)]
pub struct Source {
    pub text: String,
    pub name: String,
    pub overrides: Vec<String>,
}

impl Source {
    /// The built-in default scenario, no overrides.
    pub fn builtin() -> Source {
        Source {
            text: crate::config::DEFAULT_SCENARIO.to_string(),
            name: crate::config::DEFAULT_SOURCE.to_string(),
            overrides: Vec::new(),
        }
    }

    /// The scenario file at `path` with the `--set` `overrides` (the
    /// config's message when it cannot be read).
    pub fn file(path: &std::path::Path, overrides: &[String]) -> Result<Source, String> {
        let (text, name) = crate::config::read_scenario(Some(path)).map_err(|e| e.to_string())?;
        Ok(Source {
            text,
            name,
            overrides: overrides.to_vec(),
        })
    }

    /// The built-in default scenario with the `--set` `overrides`.
    pub fn builtin_with(overrides: &[String]) -> Source {
        Source {
            overrides: overrides.to_vec(),
            ..Source::builtin()
        }
    }

    /// `(key, value)` of every value the scenario sets, by key (the keys
    /// of `--set`: `link.2.length`, `payload.mass`, ...), the overrides
    /// applied.
    pub fn entries(&self) -> Vec<(String, String)> {
        let Ok(mut table) = self.text.parse::<toml::Table>() else {
            return Vec::new();
        };
        for o in &self.overrides {
            let _ = crate::config::apply_override(&mut table, o);
        }
        let mut out = Vec::new();
        flatten("", &toml::Value::Table(table), &mut out);
        out
    }

    /// The scenario with `arg` (`KEY=VALUE`) set on top: the config's own
    /// message when it is refused.
    pub fn with(&self, arg: &str) -> Result<(Source, crate::scenario::Scenario), String> {
        self.with_all(&[arg.to_string()])
    }

    /// The scenario with every `KEY=VALUE` of `args` set on top, in order;
    /// a key set again replaces its earlier setting. The config's own
    /// message when one is refused (then nothing is set).
    pub fn with_all(&self, args: &[String]) -> Result<(Source, crate::scenario::Scenario), String> {
        let key = |o: &str| o.split_once('=').map(|(k, _)| k.trim().to_string());
        let mut overrides = self.overrides.clone();
        for arg in args {
            overrides.retain(|o| key(o).is_none() || key(o) != key(arg));
            overrides.push(arg.trim().to_string());
        }
        let scenario = crate::config::parse(&self.text, &self.name, &overrides).map_err(|e| e.to_string())?;
        Ok((
            Source {
                overrides,
                ..self.clone()
            },
            scenario,
        ))
    }

    /// The scenario this source gives.
    pub fn scenario(&self) -> Result<crate::scenario::Scenario, String> {
        crate::config::parse(&self.text, &self.name, &self.overrides).map_err(|e| e.to_string())
    }

    /// The scenario as a file to rerun headless (`flexarm run --config`).
    pub fn file_text(&self) -> Result<String, String> {
        crate::config::scenario_file(&self.text, &self.name, &self.overrides).map_err(|e| e.to_string())
    }
}

/// `prefix.key = value` for every leaf of `v`; arrays of tables by 1-based
/// index (`link.1.length`), as `--set` takes them.
fn flatten(prefix: &str, v: &toml::Value, out: &mut Vec<(String, String)>) {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                flatten(&join(k), v, out);
            }
        }
        toml::Value::Array(a) if !a.is_empty() && a.iter().all(toml::Value::is_table) => {
            for (i, v) in a.iter().enumerate() {
                flatten(&join(&(i + 1).to_string()), v, out);
            }
        }
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

/// The panel's state.
#[derive(Debug, Clone, Default)]
pub struct ParamPanel {
    /// The keys and values shown.
    pub entries: Vec<(String, String)>,
    /// The highlighted row.
    pub selected: usize,
    /// The line being typed (`KEY=VALUE`), when editing.
    pub input: Option<String>,
    /// The text cursor in `input`, in characters from its start.
    pub cursor: usize,
    /// The last outcome: `(is_error, text)`.
    pub message: Option<(bool, String)>,
}

/// What a key press in the panel asks the dashboard to do.
#[derive(Debug, Clone, PartialEq)]
pub enum Edit {
    /// Nothing beyond the panel's own state.
    None,
    /// Set `KEY=VALUE` (checked, then rebuilt in the background).
    Apply(String),
    /// Close the panel.
    Close,
    /// Quit the dashboard (Ctrl-C).
    Quit,
    /// Save the scenario as it runs to a file (Ctrl-S).
    Save,
}

impl ParamPanel {
    /// A panel on `entries`.
    pub fn new(entries: Vec<(String, String)>) -> ParamPanel {
        ParamPanel {
            entries,
            ..ParamPanel::default()
        }
    }

    /// The panel's answer to `k`. While a line is typed, Left/Right,
    /// Home/End and Delete work on the line; otherwise the arrows and
    /// pages move through the list.
    pub fn key(&mut self, k: &KeyEvent) -> Edit {
        let ctrl = k.modifiers.contains(KeyModifiers::CONTROL);
        let last = self.entries.len().saturating_sub(1);
        if let Some(line) = &mut self.input {
            let len = line.chars().count();
            let at = |s: &str, i: usize| s.char_indices().nth(i).map_or(s.len(), |(b, _)| b);
            match k.code {
                KeyCode::Left => {
                    self.cursor = self.cursor.saturating_sub(1);
                    return Edit::None;
                }
                KeyCode::Right => {
                    self.cursor = (self.cursor + 1).min(len);
                    return Edit::None;
                }
                KeyCode::Home => {
                    self.cursor = 0;
                    return Edit::None;
                }
                KeyCode::End => {
                    self.cursor = len;
                    return Edit::None;
                }
                KeyCode::Backspace => {
                    if self.cursor > 0 {
                        let b = at(line, self.cursor - 1);
                        line.remove(b);
                        self.cursor -= 1;
                    }
                    return Edit::None;
                }
                KeyCode::Delete => {
                    if self.cursor < len {
                        let b = at(line, self.cursor);
                        line.remove(b);
                    }
                    return Edit::None;
                }
                KeyCode::Char(c) if !ctrl => {
                    let b = at(line, self.cursor.min(len));
                    line.insert(b, c);
                    self.cursor = self.cursor.min(len) + 1;
                    return Edit::None;
                }
                _ => {}
            }
        }
        match k.code {
            KeyCode::Char('c') if ctrl => return Edit::Quit,
            KeyCode::Char('s') if ctrl => return Edit::Save,
            KeyCode::Char('u') if ctrl => self.set_input(String::new()),
            // Esc clears the line being typed (the guard takes it), or else closes.
            KeyCode::Esc if self.input.take().is_none() => return Edit::Close,
            KeyCode::Up => self.selected = self.selected.saturating_sub(1),
            KeyCode::Down => self.selected = (self.selected + 1).min(last),
            KeyCode::PageUp => self.selected = self.selected.saturating_sub(10),
            KeyCode::PageDown => self.selected = (self.selected + 10).min(last),
            KeyCode::Home => self.selected = 0,
            KeyCode::End => self.selected = last,
            KeyCode::Enter => match self.input.take() {
                Some(line) if !line.trim().is_empty() => return Edit::Apply(line),
                Some(_) => {}
                None => {
                    if let Some((key, value)) = self.entries.get(self.selected) {
                        let line = format!("{key}={value}");
                        self.set_input(line);
                    }
                }
            },
            KeyCode::Char(c) if !ctrl => self.set_input(c.to_string()),
            _ => {}
        }
        Edit::None
    }

    /// Starts typing `line`, the cursor at its end.
    fn set_input(&mut self, line: String) {
        self.cursor = line.chars().count();
        self.input = Some(line);
    }
}

impl ParamPanel {
    /// The mouse wheel over the open panel scrolls its list (`up`: towards
    /// the first row); nothing behind the panel sees it.
    pub fn scroll(&mut self, up: bool) {
        let last = self.entries.len().saturating_sub(1);
        self.selected = if up {
            self.selected.saturating_sub(1)
        } else {
            (self.selected + 1).min(last)
        };
    }
}

/// The panel drawn: the scenario's keys and values (the selected row
/// highlighted, scrolled into view, a scroll bar and a row counter when
/// the list does not fit), the line being typed with its cursor, and the
/// last outcome (the config's own message, its lines kept).
impl ParamPanel {
    /// The parameter panel: the scenario's keys and values (the selected row
    /// highlighted, scrolled into view), the line being typed, and the last
    /// outcome (the config's own message when a value was refused).
    pub fn render(&self, app: &App, area: Rect, buf: &mut Buffer) {
        let p = self;
        let t = app.theme();
        let w = 100.min(area.width);
        let h = area.height.saturating_sub(2).max(8).min(area.height);
        let popup = centered(area, w, h);
        Clear.render(popup, buf);
        let title = if app.lab.building() {
            " parameters (rebuilding...) "
        } else {
            " parameters "
        };
        let block = Block::bordered()
            .title(title)
            .title_bottom(" Enter edit/apply · Esc cancel/close · ^S save as file · ^C quit ")
            .border_style(t.fg(t.border))
            .style(t.base());
        let inner = block.inner(popup);
        block.render(popup, buf);
        let width = usize::from(inner.width);
        // The message, wrapped, then the input line, at the bottom.
        // The message's own lines, each wrapped at words.
        let message: Vec<String> = p
            .message
            .as_ref()
            .map(|(_, text)| wrap_words(text, width.saturating_sub(1)))
            .unwrap_or_default();
        let message_rows = message.len().min(usize::from(inner.height / 3).max(1));
        let list_rows = usize::from(inner.height).saturating_sub(message_rows + 1);
        let first = p.selected.saturating_sub(list_rows.saturating_sub(1));
        let key_width = p
            .entries
            .iter()
            .map(|(k, _)| k.chars().count())
            .max()
            .unwrap_or(0)
            .min(width / 2);
        let rows: Vec<Line> = p
            .entries
            .iter()
            .enumerate()
            .skip(first)
            .take(list_rows)
            .map(|(i, (k, v))| {
                let text = format!(" {k:<key_width$} = {v}");
                let text: String = text.chars().take(width).collect();
                if i == p.selected {
                    Line::styled(
                        format!("{text:<width$}"),
                        t.fg(t.highlight).add_modifier(Modifier::REVERSED),
                    )
                } else {
                    Line::raw(text)
                }
            })
            .collect();
        let list = Rect {
            height: list_rows as u16,
            ..inner
        };
        Paragraph::new(rows).render(list, buf);
        // Where the rows shown are in the list, when it does not fit.
        if p.entries.len() > list_rows && list_rows > 0 {
            let mut state = ScrollbarState::new(p.entries.len().saturating_sub(list_rows))
                .position(first)
                .viewport_content_length(list_rows);
            let bar = Rect {
                x: popup.x,
                width: popup.width,
                ..list
            };
            Scrollbar::new(ScrollbarOrientation::VerticalRight)
                .style(t.fg(t.dim))
                .render(bar, buf, &mut state);
            let counter = format!(" {}-{} of {} ", first + 1, first + list_rows, p.entries.len());
            let x = (popup.x + popup.width).saturating_sub(counter.chars().count() as u16 + 2);
            if x > popup.x + title.chars().count() as u16 + 2 {
                buf.set_string(x, popup.y, counter, t.fg(t.dim));
            }
        }
        let input_y = inner.y + list_rows as u16;
        let input = match &p.input {
            Some(s) => {
                // The text cursor stays in view on a long line; it is drawn
                // as the character under it reversed (a block past the end).
                let chars: Vec<char> = s.chars().collect();
                let cursor = p.cursor.min(chars.len());
                let room = width.saturating_sub(4).max(1);
                let start = (cursor + 1).saturating_sub(room);
                let end = (start + room).min(chars.len());
                let before: String = chars[start..cursor].iter().collect();
                let under: String = chars.get(cursor).map_or(" ".to_string(), char::to_string);
                let after: String = chars[(cursor + 1).min(end)..end].iter().collect();
                Line::from(vec![
                    Span::styled(" > ", t.fg(t.highlight)),
                    Span::raw(before),
                    Span::styled(under, t.fg(t.highlight).add_modifier(Modifier::REVERSED)),
                    Span::raw(after),
                ])
            }
            None => Line::styled(" > (type KEY=VALUE, or Enter to edit the row)", t.fg(t.dim)),
        };
        Paragraph::new(input).render(
            Rect {
                y: input_y,
                height: 1,
                ..inner
            },
            buf,
        );
        let style = match &p.message {
            Some((true, _)) => t.fg(t.warning),
            _ => t.fg(t.dim),
        };
        let lines: Vec<Line> = message
            .into_iter()
            .take(message_rows)
            .map(|m| Line::styled(format!(" {m}"), style))
            .collect();
        Paragraph::new(lines).render(
            Rect {
                y: input_y + 1,
                height: message_rows as u16,
                ..inner
            },
            buf,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn press(p: &mut ParamPanel, code: KeyCode) -> Edit {
        p.key(&KeyEvent::new(code, KeyModifiers::NONE))
    }

    /// The built-in scenario's keys are listed as `--set` spells them, and
    /// an override shows in its value.
    #[test]
    fn entries_are_the_set_keys_with_their_values() {
        let mut s = Source::builtin();
        let e = s.entries();
        assert!(e.iter().any(|(k, _)| k == "link.2.length"), "{e:?}");
        assert!(e.iter().any(|(k, _)| k == "payload.mass"), "{e:?}");
        s.overrides.push("link.2.length=0.42".into());
        let e = s.entries();
        assert_eq!(e.iter().find(|(k, _)| k == "link.2.length").unwrap().1, "0.42");
    }

    /// A good value gives the new scenario and keeps the override; a bad
    /// one gives the config's own message (file, key, allowed range).
    #[test]
    fn a_setting_is_checked_by_the_config() {
        let s = Source::builtin();
        let (next, scenario) = s.with("link.1.elements=12").unwrap();
        assert_eq!(scenario.arm.links()[0].elements, 12);
        assert_eq!(next.overrides, ["link.1.elements=12"]);
        let (again, _) = next.with("link.1.elements=10").unwrap();
        assert_eq!(
            again.overrides,
            ["link.1.elements=10"],
            "a key set again replaces itself"
        );
        let e = s.with("link.1.elements=0").unwrap_err();
        assert!(
            e.contains("link[1].elements") && e.contains("--set link.1.elements=0"),
            "{e}"
        );
        let e = s.with("nonsense").unwrap_err();
        assert!(e.contains("KEY=VALUE"), "{e}");
    }

    /// Left/Right move the text cursor, typing and Backspace/Delete work
    /// at it; Home/End move it to the ends.
    #[test]
    fn the_text_cursor_moves_and_edits_in_place() {
        let mut p = ParamPanel::new(vec![("payload.mass".into(), "0.05".into())]);
        press(&mut p, KeyCode::Enter);
        assert_eq!((p.input.as_deref(), p.cursor), (Some("payload.mass=0.05"), 17));
        for _ in 0..2 {
            press(&mut p, KeyCode::Left);
        }
        press(&mut p, KeyCode::Char('7'));
        assert_eq!(p.input.as_deref(), Some("payload.mass=0.705"));
        press(&mut p, KeyCode::Delete);
        assert_eq!(p.input.as_deref(), Some("payload.mass=0.75"));
        press(&mut p, KeyCode::Backspace);
        press(&mut p, KeyCode::Backspace);
        assert_eq!(p.input.as_deref(), Some("payload.mass=05"));
        press(&mut p, KeyCode::Home);
        press(&mut p, KeyCode::Right);
        press(&mut p, KeyCode::Char('µ'));
        assert_eq!(p.input.as_deref(), Some("pµayload.mass=05"));
        press(&mut p, KeyCode::End);
        press(&mut p, KeyCode::Char('1'));
        assert_eq!(p.input.as_deref(), Some("pµayload.mass=051"));
        assert_eq!(
            p.key(&KeyEvent::new(KeyCode::Char('s'), KeyModifiers::CONTROL)),
            Edit::Save
        );
    }

    /// Typing starts a line, Enter on a row edits it, Enter applies, Esc
    /// cancels the line and then closes.
    #[test]
    fn keys_edit_and_apply_a_line() {
        let mut p = ParamPanel::new(vec![("a.b".into(), "1".into()), ("c".into(), "2".into())]);
        assert_eq!(press(&mut p, KeyCode::Down), Edit::None);
        assert_eq!(p.selected, 1);
        assert_eq!(press(&mut p, KeyCode::Down), Edit::None);
        assert_eq!(p.selected, 1, "stops at the last row");
        press(&mut p, KeyCode::Enter);
        assert_eq!(p.input.as_deref(), Some("c=2"));
        press(&mut p, KeyCode::Backspace);
        press(&mut p, KeyCode::Char('5'));
        assert_eq!(press(&mut p, KeyCode::Enter), Edit::Apply("c=5".into()));
        press(&mut p, KeyCode::Char('x'));
        assert_eq!(press(&mut p, KeyCode::Esc), Edit::None);
        assert_eq!(p.input, None);
        assert_eq!(press(&mut p, KeyCode::Esc), Edit::Close);
        assert_eq!(
            p.key(&KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)),
            Edit::Quit
        );
    }
}
