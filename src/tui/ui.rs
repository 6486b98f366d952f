//! Rendering: `impl Widget for &App`. Reads state, never changes it.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CLine, Points, Rectangle};
use ratatui::widgets::{
    Axis, Block, Borders, Chart, Clear, Dataset, GraphType, LegendPosition, Paragraph, Scrollbar,
    ScrollbarOrientation, ScrollbarState, StatefulWidget, Widget, Wrap,
};

use super::app::{App, Panel, View, PHASE_TRAIL_S};
use super::keys::{keys_label, Action};
use super::theme::Theme;
use crate::engine::Shape;
use crate::model::BoundaryCondition;
use crate::sim::{Derivative, Quantity};

/// Smallest terminal the dashboard draws into.
pub const MIN_WIDTH: u16 = 80;
pub const MIN_HEIGHT: u16 = 24;

impl Widget for &App {
    fn render(self, area: Rect, buf: &mut Buffer) {
        render_app(self, area, buf);
    }
}

pub fn render_app(app: &App, area: Rect, buf: &mut Buffer) {
    let theme = app.theme();
    buf.set_style(area, theme.base());
    if area.width < MIN_WIDTH || area.height < MIN_HEIGHT {
        too_small(area, buf, theme);
        return;
    }
    let [header, body, footer] =
        Layout::vertical([Constraint::Length(1), Constraint::Min(0), Constraint::Length(1)]).areas(area);
    render_header(app, header, buf);
    if app.lab.panels.is_empty() {
        render_building(app, body, buf);
    }
    for (panel, col) in app.lab.panels.iter().zip(columns(app, area).iter()) {
        render_panel(app, panel, *col, buf);
    }
    render_footer(app, footer, buf);
    render_status_overflow(app, footer, buf);
    if app.view.help {
        render_help(app, area, buf);
    }
    if let Some(p) = &app.view.params {
        render_params(app, p, area, buf);
    }
}

/// The `w x h` rectangle in the middle of `area` (odd margins: the extra
/// cell after it), for the overlays.
fn centered(area: Rect, w: u16, h: u16) -> Rect {
    Rect {
        x: area.x + (area.width - w) / 2,
        y: area.y + (area.height - h) / 2,
        width: w,
        height: h,
    }
}

/// The parameter panel: the scenario's keys and values (the selected row
/// highlighted, scrolled into view), the line being typed, and the last
/// outcome (the config's own message when a value was refused).
fn render_params(app: &App, p: &super::params::ParamPanel, area: Rect, buf: &mut Buffer) {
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

/// The first frame of a model still being built.
fn render_building(app: &App, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let elements: usize = app.lab.scenario.arm.links().iter().map(|l| l.elements).sum();
    let text = vec![
        Line::from(""),
        Line::styled(
            format!(
                "building the models: {} link(s), {elements} elements in all ...",
                app.lab.scenario.arm.joint_count()
            ),
            t.fg(t.title),
        ),
        Line::styled("q quits at once", t.fg(t.dim)),
    ];
    Paragraph::new(text)
        .alignment(ratatui::layout::Alignment::Center)
        .render(area, buf);
}

fn too_small(area: Rect, buf: &mut Buffer, theme: &Theme) {
    let text = vec![
        Line::from("flexarm: terminal too small"),
        Line::from(format!(
            "need at least {MIN_WIDTH}x{MIN_HEIGHT}, have {}x{}",
            area.width, area.height
        )),
        Line::from("enlarge the window, or press q to quit"),
    ];
    Paragraph::new(text)
        .style(theme.fg(theme.warning))
        .wrap(Wrap { trim: true })
        .render(area, buf);
}

/// `(name, unit, scale from the model's unit)` of the displayed quantity.
fn quantity_label(app: &App) -> (&'static str, &'static str, f64) {
    label_of(app, app.view.quantity)
}

/// As [`quantity_label`] for `quantity`.
fn label_of(app: &App, quantity: Quantity) -> (&'static str, &'static str, f64) {
    let (name, unit, scale) = match quantity {
        Quantity::AbsoluteDisplacement => ("y absolute", "mm", 1e3),
        Quantity::ElasticDeflection => ("w elastic", "mm", 1e3),
        Quantity::JointAngle => ("theta joint", "mrad", 1e3),
        Quantity::Torque => ("torque", "N m", 1.0),
        Quantity::TipX => ("x tip", "mm", 1e3),
        Quantity::TipZ => ("z tip", "mm", 1e3),
    };
    if app.lab.si_units() {
        (name, unit, scale)
    } else {
        // The paper's tables give no unit.
        (name, "paper units", 1.0)
    }
}

fn render_header(app: &App, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let p = app.lab.arm.payload;
    let d = app.lab.arm.damping;
    let damping = match (d.enabled, d.structural) {
        (false, _) => "damping off".to_string(),
        (true, crate::model::Structural::ModalRatio(z)) => format!("damping on (ζ {z:.3})"),
        (true, crate::model::Structural::Rayleigh { .. }) => "damping on (Rayleigh)".to_string(),
    };
    let payload = if p.enabled {
        format!("payload on {} kg", super::app::mass_text(p.mass))
    } else {
        "payload off".to_string()
    };
    let (payload, damping) = if app.lab.has_arm() {
        (payload, damping)
    } else {
        (app.lab.model_label().to_string(), "fixed damping".to_string())
    };
    let state = match (app.lab.building(), app.view.paused) {
        (true, _) if app.lab.panels.is_empty() => "building...",
        (true, _) => "rebuilding...",
        (false, true) => "paused",
        (false, false) => "running",
    };
    let (q, _, _) = quantity_label(app);
    let rec = app.view.recording.map(|s| format!(" │ REC {s:.1} s"));
    let line = |name: &str, payload: &str, damping: &str, q: &str| {
        let mut spans = vec![
            Span::styled(" flexarm ", t.fg(t.title).add_modifier(Modifier::BOLD)),
            Span::raw(format!("{name}t {:.2} s │ {} │ ", app.time(), speed_text(app))),
            Span::styled(state, t.fg(t.highlight)),
        ];
        if let Some(r) = &rec {
            spans.push(Span::styled(
                r.clone(),
                t.fg(t.warning).add_modifier(Modifier::BOLD),
            ));
        }
        spans.push(Span::raw(format!(" │ {payload} │ {damping} │ {q}")));
        Line::from(spans)
    };
    let full = line(&format!("{} │ ", app.lab.scenario.name), &payload, &damping, q);
    // Narrow terminals: the scenario name goes, then the words shorten;
    // the state of payload, damping and quantity always shows.
    let header = if full.width() <= usize::from(area.width) {
        full
    } else {
        let short = |s: &str| {
            s.replace("payload ", "pay ")
                .replace("damping on (ζ ", "ζ ")
                .replace("damping on (Rayleigh)", "Rayleigh")
                .replace("damping off", "ζ off")
        };
        let (payload, damping) = if app.lab.has_arm() {
            (short(&payload), short(&damping).trim_end_matches(')').to_string())
        } else {
            // A model without an arm: its name, shortened by words only.
            (payload.replace(" (Tables 1-2)", ""), damping)
        };
        let q_short = q.split(' ').next().unwrap_or(q);
        line("", &payload, &damping, q_short)
    };
    Paragraph::new(header).render(area, buf);
}

/// `text` in lines of at most `width` characters, broken at spaces (a word
/// longer than a line, such as a long file name, at the line's end), each
/// line of the text on its own.
pub fn wrap_words(text: &str, width: usize) -> Vec<String> {
    let width = width.max(1);
    let mut out = Vec::new();
    for para in text.lines() {
        let mut line = String::new();
        for word in para.split(' ') {
            let mut word: Vec<char> = word.chars().collect();
            let used = line.chars().count();
            if used > 0 && used + 1 + word.len() > width {
                out.push(std::mem::take(&mut line));
            }
            if !line.is_empty() {
                line.push(' ');
            }
            while line.chars().count() + word.len() > width {
                let room = width - line.chars().count();
                line.extend(word.drain(..room));
                out.push(std::mem::take(&mut line));
            }
            line.extend(word);
        }
        out.push(line);
    }
    out
}

/// The status line's text, with its leading space, wrapped to the footer.
fn status_lines(app: &App, width: u16) -> Vec<String> {
    wrap_words(&app.view.status, usize::from(width).saturating_sub(1).max(1))
        .into_iter()
        .map(|l| format!(" {l}"))
        .collect()
}

/// A status message longer than the footer goes on over the rows above it
/// (at most a third of the screen), so that all of it can be read; the
/// next key clears it.
fn render_status_overflow(app: &App, footer: Rect, buf: &mut Buffer) {
    if app.view.status.is_empty() || app.view.params.is_some() {
        return;
    }
    let lines = status_lines(app, footer.width);
    let extra = (lines.len().saturating_sub(1) as u16).min(footer.y / 3);
    if extra == 0 {
        return;
    }
    let t = app.theme();
    let area = Rect {
        y: footer.y - extra,
        height: extra + 1,
        ..footer
    };
    Clear.render(area, buf);
    let text: Vec<Line> = lines
        .into_iter()
        .take(usize::from(extra) + 1)
        .map(|l| Line::styled(l, t.fg(t.highlight)))
        .collect();
    Paragraph::new(text).style(t.base()).render(area, buf);
}

fn render_footer(app: &App, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    if app.view.params.is_some() {
        // The panel has the keys: letters type into its line.
        let keys = [
            ("Enter", "edit/apply"),
            ("Esc", "cancel/close"),
            ("Up/Down", "row"),
            ("Left/Right", "cursor"),
            ("^S", "save as file"),
            ("^C", "quit"),
        ];
        let mut spans = vec![Span::raw(" ")];
        for (k, what) in keys {
            spans.push(Span::styled(k, t.fg(t.highlight)));
            spans.push(Span::raw(format!(" {what}  ")));
        }
        Paragraph::new(Line::from(spans))
            .style(t.fg(t.dim))
            .render(area, buf);
        return;
    }
    if !app.view.status.is_empty() {
        Paragraph::new(Line::styled(format!(" {}", app.view.status), t.fg(t.highlight))).render(area, buf);
        return;
    }
    // Help and quit first: a narrow terminal cuts the end of the line.
    let mut shown: Vec<(&super::keys::Binding, &str)> = app
        .settings
        .keys
        .iter()
        .filter_map(|b| b.footer.map(|f| (b, f)))
        .collect();
    shown.sort_by_key(|(b, _)| !matches!(b.action, Action::ToggleHelp | Action::Quit));
    // Every footer key, words shortened when the full line does not fit.
    let line = |short: bool| {
        let word = |w: &str| -> String {
            if !short {
                return w.to_string();
            }
            match w {
                "joint" => "sel".into(),
                "payload" => "pay".into(),
                "damping" => "damp".into(),
                "quantity" => "qty".into(),
                "pause" => "pause".into(),
                "export" => "exp".into(),
                other => other.to_string(),
            }
        };
        let gap = if short { "" } else { " " };
        let mut spans = vec![Span::raw(" ")];
        for (i, (b, label)) in shown.iter().enumerate() {
            if i == 2 {
                spans.push(Span::styled(
                    if short { "1-3" } else { "1/2/3" },
                    t.fg(t.highlight),
                ));
                if short {
                    spans.push(Span::raw(" "));
                } else {
                    spans.push(Span::raw(" joints  "));
                }
            }
            let mut key = b.keys.first().map(super::keys::Key::label).unwrap_or_default();
            if short && key == "space" {
                key = "spc".into();
            }
            spans.push(Span::styled(key, t.fg(t.highlight)));
            spans.push(Span::raw(format!(" {}{gap} ", word(label))));
        }
        Line::from(spans)
    };
    let full = line(false);
    let footer = if full.width() <= usize::from(area.width) {
        full
    } else {
        line(true)
    };
    Paragraph::new(footer).style(t.fg(t.dim)).render(area, buf);
}

fn render_help(app: &App, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let keys = &app.settings.keys;
    // One column when it fits; on a short terminal (80x24) two columns,
    // long lines wrapped under their text, split where the lines balance.
    let two = keys.len() as u16 + 5 > area.height;
    let w = if two { area.width } else { 96.min(area.width) };
    let column_width = usize::from(if two { (w - 2) / 2 } else { w - 2 });
    let label_width = if two { 8 } else { 14 };
    let entry = |b: &super::keys::Binding| -> Vec<Line<'static>> {
        let room = column_width.saturating_sub(label_width + 3).max(8);
        let mut lines: Vec<String> = vec![String::new()];
        for word in b.help.split(' ') {
            let last = lines.last_mut().expect("a line");
            if !last.is_empty() && last.chars().count() + 1 + word.chars().count() > room {
                lines.push(word.to_string());
            } else {
                if !last.is_empty() {
                    last.push(' ');
                }
                last.push_str(word);
            }
        }
        lines
            .into_iter()
            .enumerate()
            .map(|(k, text)| {
                let label = if k == 0 { keys_label(b) } else { String::new() };
                Line::from(vec![
                    Span::styled(format!(" {label:>label_width$} "), t.fg(t.highlight)),
                    Span::raw(text),
                ])
            })
            .collect()
    };
    let entries: Vec<Vec<Line>> = keys.iter().map(entry).collect();
    let total: usize = entries.iter().map(Vec::len).sum();
    let columns: Vec<Vec<Line>> = if two {
        let mut left = Vec::new();
        let mut right = Vec::new();
        for e in entries {
            if left.len() + e.len() <= total.div_ceil(2) && right.is_empty() {
                left.extend(e);
            } else {
                right.extend(e);
            }
        }
        vec![left, right]
    } else {
        vec![entries.into_iter().flatten().collect()]
    };
    let rows = columns.iter().map(Vec::len).max().unwrap_or(0) as u16 + 5;
    let h = rows.min(area.height);
    let popup = centered(area, w, h);
    Clear.render(popup, buf);
    let block = Block::bordered()
        .title(" keys ")
        .border_style(t.fg(t.border))
        .style(t.base());
    let inner = block.inner(popup);
    block.render(popup, buf);
    for (c, lines) in columns.into_iter().enumerate() {
        let area = Rect {
            x: inner.x + (c * column_width) as u16,
            y: inner.y,
            width: column_width as u16,
            height: inner.height.saturating_sub(2),
        };
        Paragraph::new(lines).render(area, buf);
    }
    let last = Rect {
        y: inner.y + inner.height.saturating_sub(1),
        height: 1,
        ..inner
    };
    let legend = Rect {
        y: last.y.saturating_sub(1),
        ..last
    };
    Paragraph::new(Line::styled(
        " pinned-free: joints free · servo: PD servos, gain kp · clamped-free: held",
        t.fg(t.dim),
    ))
    .render(legend, buf);
    Paragraph::new(Line::styled(
        " rigid N: N modes at 0 Hz · Esc or ? closes this help",
        t.fg(t.dim),
    ))
    .render(last, buf);
}

fn bc_color(t: &Theme, bc: BoundaryCondition) -> ratatui::style::Color {
    match bc {
        BoundaryCondition::PinnedFree => t.pinned,
        BoundaryCondition::ClampedFree => t.clamped,
        BoundaryCondition::Servo => t.servo,
    }
}

/// A panel's rows inside its border: the arm, the charts, the readout.
fn panel_rows(panel: &Panel, inner: Rect) -> [Rect; 3] {
    let readout_h = 3;
    // A model that describes no arm (the paper's tables) gets two rows for
    // the note, not a fifth of the column.
    let arm_rows = if matches!(panel.shape, Shape::None) {
        Constraint::Length(2)
    } else {
        Constraint::Percentage(22)
    };
    Layout::vertical([arm_rows, Constraint::Min(0), Constraint::Length(readout_h)]).areas(inner)
}

/// The live charts' areas: displacement, phase portrait, spectrum.
fn live_charts(charts: Rect) -> [Rect; 3] {
    let [disp, lower] =
        Layout::vertical([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(charts);
    // A column between them: the phase portrait's last x label and the
    // spectrum's first cell never touch.
    let [phase, spec] = Layout::horizontal([Constraint::Percentage(45), Constraint::Percentage(55)])
        .spacing(1)
        .areas(lower);
    [disp, phase, spec]
}

/// The body's columns of a screen of `area`, one per panel, as
/// [`render_app`] lays them out.
fn columns(app: &App, area: Rect) -> std::rc::Rc<[Rect]> {
    let [_, body, _] =
        Layout::vertical([Constraint::Length(1), Constraint::Min(0), Constraint::Length(1)]).areas(area);
    let n = app.lab.panels.len().max(1) as u32;
    Layout::horizontal(vec![Constraint::Ratio(1, n); n as usize]).split(body)
}

/// The panel whose column holds the cell `(x, y)` of the live view, with
/// its arm drawing's and its displacement chart's areas (what the pointer
/// can act on).
fn panel_at(app: &App, area: Rect, x: u16, y: u16) -> Option<(&Panel, Rect, Rect)> {
    if app.view.view != View::Live || app.view.help || area.width < MIN_WIDTH || area.height < MIN_HEIGHT {
        return None;
    }
    let columns = columns(app, area);
    let (panel, col) = app
        .lab
        .panels
        .iter()
        .zip(columns.iter())
        .find(|(_, c)| c.contains(ratatui::layout::Position { x, y }))?;
    let inner = Block::default().borders(Borders::ALL).inner(*col);
    let [arm, charts, _] = panel_rows(panel, inner);
    let [disp, _, _] = live_charts(charts);
    Some((panel, arm, disp))
}

/// The time at column `x`, row `y` of a screen of `area`, when that point
/// is over the plot of a displacement chart (the live view): the chart's
/// axis as drawn, from its corner to the end of its line, spans the window.
pub fn time_at(app: &App, area: Rect, x: u16, y: u16) -> Option<f64> {
    let (panel, _, disp) = panel_at(app, area, x, y)?;
    if !disp.contains(ratatui::layout::Position { x, y }) {
        return None;
    }
    // The axis line: render the chart and find its corner below the point.
    let mut buf = Buffer::empty(disp);
    render_displacement(app, panel, disp, &mut buf);
    let (corner, axis_row) = (disp.top()..disp.bottom()).rev().find_map(|r| {
        (disp.left()..disp.right())
            .find(|&c| buf[(c, r)].symbol() == "└")
            .map(|c| (c, r))
    })?;
    let end = (corner + 1..disp.right())
        .take_while(|&c| buf[(c, axis_row)].symbol() == "─")
        .last()?;
    if x <= corner || x > end || y >= axis_row {
        return None;
    }
    let t1 = app.time();
    let t0 = (t1 - app.view.window_s).max(0.0).min(t1);
    let x1 = if t1 > t0 { t1 } else { t0 + 1.0 };
    let fraction = (f64::from(x - corner) - 0.5) / f64::from(end - corner);
    Some((t0 + fraction * (x1 - t0)).clamp(t0, t1))
}

/// The joint (0-based) whose label is under the screen cell `(x, y)`: its
/// `J1`.. label in a column's arm drawing, or its `joint 1`.. entry in a
/// displacement chart's legend (a click selects it). Found on the columns
/// as they are drawn, like [`time_at`].
pub fn joint_at(app: &App, area: Rect, x: u16, y: u16) -> Option<usize> {
    let (panel, arm, disp) = panel_at(app, area, x, y)?;
    let at = ratatui::layout::Position { x, y };
    let (region, labels): (Rect, Vec<String>) = if arm.contains(at) {
        (arm, (1..=app.joints()).map(|j| format!("J{j}")).collect())
    } else if disp.contains(at) {
        (disp, (1..=app.joints()).map(|j| format!("joint {j}")).collect())
    } else {
        return None;
    };
    let mut scratch = Buffer::empty(region);
    if region == arm {
        render_arm(app, panel, arm, &mut scratch);
    } else {
        render_displacement(app, panel, disp, &mut scratch);
    }
    let row: String = (region.left()..region.right())
        .map(|c| scratch[(c, y)].symbol().to_string())
        .collect();
    let chars: Vec<char> = row.chars().collect();
    labels.iter().enumerate().find_map(|(j, label)| {
        // A label's cells, one either side (labels are short).
        let width = label.chars().count();
        (0..chars.len().saturating_sub(width - 1)).find_map(|start| {
            let here: String = chars[start..start + width].iter().collect();
            let (first, last) = (
                region.left() + start as u16,
                region.left() + (start + width) as u16,
            );
            (here == *label && x + 1 >= first && x <= last).then_some(j)
        })
    })
}

fn render_panel(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let mut title = vec![Span::styled(
        format!(" {} ", panel.bc()),
        t.fg(bc_color(t, panel.bc())).add_modifier(Modifier::BOLD),
    )];
    if panel.bc() == BoundaryCondition::Servo {
        let kp = app.lab.arm.joints()[0].servo.kp;
        title.push(Span::styled(
            format!("kp {} ", super::app::gain_text(kp)),
            t.fg(t.highlight),
        ));
    }
    let title = Line::from(title);
    let block = Block::default()
        .borders(Borders::ALL)
        .border_style(t.fg(t.border))
        .title(title);
    let inner = block.inner(area);
    block.render(area, buf);
    if inner.height < 4 || inner.width < 10 {
        return;
    }
    let [arm, charts, readout] = panel_rows(panel, inner);
    render_arm(app, panel, arm, buf);
    match app.view.view {
        View::Live => {
            let [disp, phase, spec] = live_charts(charts);
            render_displacement(app, panel, disp, buf);
            render_phase(app, panel, phase, buf);
            if app.view.locus && panel.bc() == BoundaryCondition::Servo {
                render_locus(app, spec, buf);
            } else {
                render_spectrum(app, panel, spec, buf);
            }
        }
        View::ModeShapes => render_mode_shapes(app, panel, charts, buf),
    }
    render_readout(app, panel, readout, buf);
    if let Some(msg) = &panel.diverged {
        let w = inner.width.min(60);
        let r = Rect {
            x: inner.x + (inner.width - w) / 2,
            y: inner.y + inner.height / 2,
            width: w,
            height: 3.min(inner.height),
        };
        Clear.render(r, buf);
        Paragraph::new(format!("stopped: {msg}"))
            .wrap(Wrap { trim: true })
            .style(t.fg(t.warning).add_modifier(Modifier::BOLD))
            .block(Block::bordered().border_style(t.fg(t.warning)))
            .render(r, buf);
    }
}

/// Min/max decimation: at most two points per bucket, in time order, so
/// peaks survive. Non-finite points are dropped.
pub fn decimate(t: &[f64], x: &[f64], scale: f64, buckets: usize) -> Vec<(f64, f64)> {
    let n = t.len().min(x.len());
    if n == 0 || buckets == 0 {
        return Vec::new();
    }
    let per = n.div_ceil(buckets).max(1);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    for start in (0..n).step_by(per) {
        let end = (start + per).min(n);
        let (mut lo, mut hi) = (start, start);
        for i in start..end {
            if x[i] < x[lo] {
                lo = i;
            }
            if x[i] > x[hi] {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        for i in [a, b] {
            let p = (t[i], x[i] * scale);
            if p.0.is_finite() && p.1.is_finite() && out.last() != Some(&p) {
                out.push(p);
            }
        }
    }
    out
}

/// What the displacement chart draws of joint `j`: the displayed window
/// only, in `buckets` buckets (one per horizontal dot of the plot), each
/// kept as its min and max, in display units. An envelope, as an
/// oscilloscope draws one: a fast oscillation neither aliases nor loses
/// its peaks, and nothing off screen enters the scale.
pub fn visible_series(app: &App, panel: &Panel, j: usize, buckets: usize) -> Vec<(f64, f64)> {
    let (_, _, scale) = quantity_label(app);
    let h = &panel.history;
    let t1 = app.time();
    let t0 = (t1 - app.view.window_s).max(0.0).min(t1);
    let from = h.time.partition_point(|t| *t < t0);
    let x = h.signal(j, app.view.quantity, Derivative::Position);
    decimate(&h.time[from..], &x[from..], scale, buckets)
}

/// ` (y locked)` when the displacement charts' scale is locked, ` (own y)`
/// when each column has its own scale (`s`; shared is the default).
fn lock_tag(app: &App) -> &'static str {
    if app.view.locked_scale(app.view.quantity).is_some() {
        " (y locked)"
    } else if !app.view.shared_scale && app.lab.panels.len() > 1 {
        " (own y)"
    } else {
        ""
    }
}

fn symmetric_bound(max: f64) -> f64 {
    if max.is_finite() && max > 0.0 {
        max * 1.1
    } else {
        1.0
    }
}

/// A tick label, right-aligned in a constant width so that the plot's
/// origin does not move as the values change.
fn fmt_tick(v: f64) -> String {
    format!("{:>7}", tick_text(v))
}

/// The ticks `-b`, `0`, `b` of a chart `width` wide, in its label room.
fn fmt_ticks_in(b: f64, width: u16) -> [String; 3] {
    let room = y_label_room(width);
    let [lo, hi] = fit_symmetric(b, room);
    let w = room.min(7);
    [format!("{lo:>w$}"), "0".to_string(), format!("{hi:>w$}")]
}

/// `v` in at most `room` characters: the tick's own form, then fewer
/// digits, then a power of ten; empty when nothing fits. Never a number
/// with its digits cut off (`-122` in three characters is dropped, not
/// shown as `-12`).
pub fn fit_number(v: f64, room: usize) -> String {
    let fits = |s: &String| s.chars().count() <= room;
    let first = tick_text(v);
    if fits(&first) {
        return first;
    }
    let a = v.abs();
    let mut candidates = Vec::new();
    if a >= 1.0 {
        candidates.push(format!("{v:.0}"));
    } else if a > 0.0 {
        for d in (1..3).rev() {
            candidates.push(format!("{v:.d$}"));
        }
    }
    // `3e-5`, `-1e3`: the mantissa rounded to what fits.
    candidates.push(format!("{v:.1e}"));
    candidates.push(format!("{v:.0e}"));
    candidates
        .into_iter()
        .find(|s| fits(s) && s.parse::<f64>().is_ok_and(|x| x != 0.0 || v == 0.0))
        .unwrap_or_default()
}

/// The labels `-b` and `b` of a symmetric axis in `room` characters, with
/// the same digits (`-51.2`/`51.2`, or `-51`/`51`, never `-51`/`51.2`); the
/// negative one is dropped where only the positive fits.
fn fit_symmetric(b: f64, room: usize) -> [String; 2] {
    let neg = fit_number(-b, room);
    match neg.strip_prefix('-') {
        Some(pos) if b != 0.0 => [neg.clone(), pos.to_string()],
        _ => [String::new(), fit_number(b, room)],
    }
}

/// The room ratatui's `Chart` gives the y-axis labels of a chart `width`
/// wide (a third of it).
fn y_label_room(width: u16) -> usize {
    usize::from(width / 3)
}

fn tick_text(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else if a >= 0.01 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}

fn render_displacement(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let (name, unit, scale) = quantity_label(app);
    let h = &panel.history;
    let t1 = app.time();
    let t0 = (t1 - app.view.window_s).max(0.0).min(t1);
    let buckets = (area.width as usize).saturating_mul(2).max(1);
    let series: Vec<(usize, Vec<(f64, f64)>)> = (0..h.joints())
        .filter(|j| app.view.visible[*j])
        .map(|j| (j, visible_series(app, panel, j, buckets)))
        .collect();
    let own = series
        .iter()
        .flat_map(|(_, s)| s.iter().map(|p| p.1.abs()))
        .fold(0.0, f64::max);
    let max = if let Some(locked) = app.view.locked_scale(app.view.quantity) {
        // Locked: the bound taken when `Y` was pressed, whatever comes.
        locked * scale
    } else if app.view.shared_scale {
        // Both columns on one scale: the largest visible excursion of the
        // window in either (the same number in every column).
        app.window_peak() * scale
    } else {
        own
    };
    let yb = symmetric_bound(max);
    // In monochrome the joints differ by marker too (the legend says which).
    let mono = |j: usize| -> (ratatui::symbols::Marker, &'static str) {
        use ratatui::symbols::Marker;
        match j {
            0 => (app.settings.marker, ""),
            1 => (Marker::Block, " █"),
            _ => (Marker::Bar, " ▄"),
        }
    };
    // Every legend entry as wide as the widest: the legend writes its
    // names' cells only, and a shorter name would leave the chart's cells
    // behind it showing (`joint 1▄▄` in monochrome).
    let tag_of = |j: usize| if t.monochrome { mono(j).1 } else { "" };
    let name_width = series
        .iter()
        .map(|(j, _)| format!("joint {}{}", j + 1, tag_of(*j)).chars().count())
        .max()
        .unwrap_or(0);
    let datasets: Vec<Dataset> = series
        .iter()
        .map(|(j, s)| {
            let (marker, tag) = if t.monochrome {
                mono(*j)
            } else {
                (app.settings.marker, "")
            };
            Dataset::default()
                .name(format!("{:<name_width$}", format!("joint {}{tag}", j + 1)))
                .marker(marker)
                .graph_type(GraphType::Line)
                .style(t.joint(*j))
                .data(s)
        })
        .collect();
    let x1 = if t1 > t0 { t1 } else { t0 + 1.0 };
    let cursor_line: Vec<(f64, f64)> = app
        .view
        .cursor
        .map(|c| {
            let n = usize::from(area.height.max(2)) * 4;
            (0..=n)
                .map(|k| (c, -yb + 2.0 * yb * k as f64 / n as f64))
                .collect()
        })
        .unwrap_or_default();
    let mut datasets = datasets;
    if !cursor_line.is_empty() {
        datasets.push(
            Dataset::default()
                .marker(app.settings.marker)
                .graph_type(GraphType::Scatter)
                .style(t.fg(t.highlight))
                .data(&cursor_line),
        );
    }
    if series.is_empty() {
        Paragraph::new(vec![
            Line::styled(
                format!("{name} [{unit}] vs t [s]{}", lock_tag(app)),
                t.fg(t.title),
            ),
            Line::styled("every joint is hidden: press 1, 2 or 3 to show one", t.fg(t.dim)),
        ])
        .render(area, buf);
        return;
    }
    Chart::new(datasets)
        .style(t.base())
        .block(Block::default().title(Line::styled(
            format!("{name} [{unit}] vs t [s]{}", lock_tag(app)),
            t.fg(t.title),
        )))
        .x_axis(
            Axis::default()
                .bounds([t0, x1])
                .labels([tick_text(t0), tick_text(x1)])
                .style(t.fg(t.axis)),
        )
        .y_axis(
            Axis::default()
                .bounds([-yb, yb])
                .labels(fmt_ticks_in(yb, area.width))
                .style(t.fg(t.axis)),
        )
        // The newest data scrolls in on the right: the legend goes left.
        .legend_position(Some(LegendPosition::TopLeft))
        .hidden_legend_constraints((Constraint::Ratio(1, 1), Constraint::Ratio(1, 1)))
        .render(area, buf);
}

fn render_phase(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let quantity = app.view.vibration();
    let (name, unit, scale) = label_of(app, quantity);
    let j = app.view.selected.min(panel.history.joints().saturating_sub(1));
    let h = &panel.history;
    let n = h.len();
    let trail = ((PHASE_TRAIL_S / app.dt()) as usize).min(n);
    let x = h.signal(j, quantity, Derivative::Position);
    let v = h.signal(j, quantity, Derivative::Velocity);
    let start = n - trail;
    let stride = (trail / (area.width as usize * 4).max(1)).max(1);
    let pts: Vec<(f64, f64)> = (start..n)
        .step_by(stride)
        .map(|i| (x[i] * scale, v[i] * scale))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    let xb = symmetric_bound(pts.iter().map(|p| p.0.abs()).fold(0.0, f64::max));
    let vb = symmetric_bound(pts.iter().map(|p| p.1.abs()).fold(0.0, f64::max));
    // Fading trail: oldest third dim, newest third bold.
    let third = pts.len().div_ceil(3).max(1);
    let styles = [t.fg(t.dim), t.joint(j), t.joint(j).add_modifier(Modifier::BOLD)];
    let datasets: Vec<Dataset> = pts
        .chunks(third)
        .zip(styles)
        .map(|(c, s)| {
            Dataset::default()
                .marker(app.settings.marker)
                .graph_type(GraphType::Line)
                .style(s)
                .data(c)
        })
        .collect();
    Chart::new(datasets)
        .style(t.base())
        .block(Block::default().title(Line::styled(
            format!("phase j{} {}", j + 1, name.split(' ').next().unwrap_or(name)),
            t.fg(t.title),
        )))
        .x_axis(
            Axis::default()
                .bounds([-xb, xb])
                .labels([tick_text(-xb), tick_text(xb)])
                .title(unit)
                .style(t.fg(t.axis)),
        )
        .y_axis(
            Axis::default()
                .bounds([-vb, vb])
                .labels(fit_symmetric(vb, y_label_room(area.width)))
                .title(format!("{unit}/s"))
                .style(t.fg(t.axis)),
        )
        .render(area, buf);
}

fn render_spectrum(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let (name, unit, scale) = label_of(app, app.view.vibration());
    let short = name.split(' ').next().unwrap_or(name);
    let j = app.view.selected.min(panel.history.joints().saturating_sub(1));
    // The band shown (zoomed on the low end) and the amplitude's scale:
    // linear from 0, or dB of the band's largest value down to the floor.
    let f_max = app.lab.f_max / f64::from(app.view.spectrum_zoom.max(1));
    let in_band = |f: f64| f <= f_max * (1.0 + 1e-9);
    let a_max = panel
        .spectrum
        .iter()
        .filter(|p| in_band(p.0))
        .map(|p| p.1 * scale)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    let log = app.view.log_amplitude;
    let floor = crate::tui::app::LOG_FLOOR_DB;
    let y_of = move |a: f64| {
        if log {
            if a_max > 0.0 && a > 0.0 {
                (20.0 * (a / a_max).log10()).max(floor)
            } else {
                floor
            }
        } else {
            a
        }
    };
    let (a_bottom, a_top) = if log {
        // Headroom above 0 dB, as the linear scale keeps 25 %: the peak
        // labels stay clear of the scale label on the top row.
        (floor, -0.2 * floor)
    } else if a_max > 0.0 {
        (0.0, a_max * 1.25)
    } else {
        (0.0, 1.0)
    };
    let joint_style = t.joint(j);
    let modal_color = t.modal;
    // The model's flexible frequencies in the band, numbered from the first
    // flexible mode (f1 f2 ... at the top of their lines).
    let modal: Vec<f64> = panel
        .modes()
        .iter()
        .filter(|m| !m.rigid)
        .map(|m| m.frequency_hz)
        .take_while(|f| *f <= f_max)
        .collect();
    let marker = app.settings.marker;
    let spectrum = &panel.spectrum;
    let peak_style = t.fg(t.peak);
    let axis_color = t.axis;
    let tall = area.height >= 8;
    // The title names the band; it is shortened, never cut.
    let band = format!("0-{f_max:.0} Hz");
    let what = if log { "dB".to_string() } else { unit.to_string() };
    let title = [
        format!("spectrum j{} {short} [{what}] {band}", j + 1),
        format!("spectrum j{} {short} {band}", j + 1),
        format!("j{} {short} {band}", j + 1),
        band.clone(),
    ]
    .into_iter()
    .find(|s| s.chars().count() <= usize::from(area.width))
    .unwrap_or_default();
    // The labels, placed in the canvas's cells with a collision check (in
    // order of importance: the scale, the peaks, the modes' numbers); one
    // that finds no free place near its own is left out.
    let plot = Rect {
        y: area.y + 1,
        height: area.height.saturating_sub(1),
        ..area
    };
    let (cols, rows) = (plot.width.max(1), plot.height.max(1));
    let col_of = |x: f64| {
        (x / f_max * f64::from(cols - 1))
            .floor()
            .clamp(0.0, f64::from(cols - 1)) as u16
    };
    let row_of = |y: f64| {
        ((a_top - y) / (a_top - a_bottom) * f64::from(rows - 1))
            .floor()
            .clamp(0.0, f64::from(rows - 1)) as u16
    };
    let mut wanted: Vec<(u16, u16, String, Style)> = Vec::new();
    if tall {
        let top = if log {
            format!("0 dB={} {unit}", tick_text(a_max))
        } else {
            format!("{} {unit}", tick_text(a_top))
        };
        wanted.push((0, 0, top, Style::default().fg(axis_color)));
        for p in panel.peaks.iter().filter(|p| in_band(p.frequency_hz)) {
            let y = y_of(p.amplitude * scale).min(a_top);
            if y.is_finite() {
                let text = format!("{:.2}", p.frequency_hz);
                wanted.push((col_of(p.frequency_hz), row_of(y), text, peak_style));
            }
        }
        for (k, f) in modal.iter().enumerate() {
            let y = a_bottom + 0.86 * (a_top - a_bottom);
            wanted.push((
                col_of(*f),
                row_of(y),
                format!("f{}", k + 1),
                Style::default().fg(modal_color),
            ));
        }
    }
    let spots = place_labels(
        cols,
        rows,
        &wanted
            .iter()
            .map(|(c, r, text, _)| (*c, *r, text.chars().count() as u16))
            .collect::<Vec<_>>(),
    );
    // A cell's canvas coordinates (its middle: the canvas rounds down).
    let x_of = move |c: u16| (f64::from(c) + 0.5) * f_max / f64::from(cols - 1).max(1.0);
    let y_of_row =
        move |r: u16| a_top - (f64::from(r) + 0.5) * (a_top - a_bottom) / f64::from(rows - 1).max(1.0);
    let labels: Vec<(f64, f64, String, Style)> = wanted
        .into_iter()
        .zip(spots)
        .filter_map(|((_, _, text, style), spot)| {
            spot.map(|(c, r)| {
                (
                    (x_of(c)).min(f_max),
                    y_of_row(r).clamp(a_bottom, a_top),
                    text,
                    style,
                )
            })
        })
        .collect();
    Canvas::default()
        .background_color(t.background)
        .block(Block::default().title(Line::styled(title, t.fg(t.title))))
        .marker(marker)
        .x_bounds([0.0, f_max])
        .y_bounds([a_bottom, a_top])
        .paint(move |ctx| {
            for f in &modal {
                ctx.draw(&CLine {
                    x1: *f,
                    y1: a_bottom,
                    x2: *f,
                    y2: a_top,
                    color: modal_color,
                });
            }
            ctx.layer();
            let color = joint_style.fg.unwrap_or_default();
            for w in spectrum.windows(2) {
                let (a, b) = (w[0], w[1]);
                if !in_band(a.0) {
                    break;
                }
                let (ya, yb) = (y_of(a.1 * scale), y_of(b.1 * scale));
                if ya.is_finite() && yb.is_finite() {
                    ctx.draw(&CLine {
                        x1: a.0,
                        y1: ya,
                        x2: b.0,
                        y2: yb,
                        color,
                    });
                }
            }
            for (x, y, text, style) in &labels {
                ctx.print(*x, *y, Span::styled(text.clone(), *style));
            }
        })
        .render(area, buf);
}

/// Where each label goes in a `cols x rows` grid of cells: `wanted` is
/// `(column, row, width)` in order of importance; each is moved left to
/// fit the grid, then tried at its row and the rows next to it, and takes
/// the first place that leaves a cell between it and every label placed
/// before it (`None`: nowhere near, left out).
pub fn place_labels(cols: u16, rows: u16, wanted: &[(u16, u16, u16)]) -> Vec<Option<(u16, u16)>> {
    let mut taken: Vec<(u16, u16, u16)> = Vec::new();
    wanted
        .iter()
        .map(|&(c, r, w)| {
            if w == 0 || w > cols {
                return None;
            }
            let c = c.min(cols - w);
            let tries = [Some(r), r.checked_add(1), r.checked_sub(1)];
            let spot = tries.into_iter().flatten().filter(|r| *r < rows).find(|&r| {
                taken
                    .iter()
                    .all(|&(tc, tr, tw)| tr != r || c + w < tc || tc + tw < c)
            })?;
            taken.push((c, spot, w));
            Some((c, spot))
        })
        .collect()
}

/// The servo column's root locus: the poles of every gain of the range
/// (dim), pinned-free's (x) and clamped-free's (o) as the two ends, and
/// the poles at the current gain (bright). The window holds the first
/// flexible modes of both limits.
pub fn render_locus(app: &App, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let title = |text: String| Block::default().title(Line::styled(text, t.fg(t.title)));
    let Some(view) = &app.lab.locus else {
        let text = if app.lab.locus_pending() {
            "computing the root locus ..."
        } else if app.lab.locus_failed.is_some() {
            "the root locus could not be computed for this arm"
        } else {
            "root locus: not computed"
        };
        Paragraph::new(Line::styled(text, t.fg(t.dim)))
            .block(title("root locus".into()))
            .wrap(Wrap { trim: true })
            .render(area, buf);
        return;
    };
    let l = &view.locus;
    let tau = std::f64::consts::TAU;
    let top = |modes: &[crate::modal::Mode]| {
        modes
            .iter()
            .filter(|m| !m.rigid)
            .take(3)
            .map(|m| m.frequency_hz)
            .fold(0.0, f64::max)
    };
    // Hz on both axes: Im s / 2 pi is the damped frequency.
    let im_max = 1.15 * top(&l.pinned_modes).max(top(&l.clamped_modes)).max(1e-6);
    let re_min = -im_max;
    let keep = |z: &&nalgebra::Complex<f64>| {
        let (x, y) = (z.re / tau, z.im / tau);
        x.is_finite() && y.is_finite() && x >= re_min && y <= im_max
    };
    let hz = |z: &nalgebra::Complex<f64>| (z.re / tau, z.im / tau);
    let branches: Vec<(f64, f64)> = l
        .points
        .iter()
        .flat_map(|p| p.poles.iter().filter(keep).map(hz))
        .collect();
    let pinned: Vec<(f64, f64)> = l.pinned_free.iter().filter(keep).map(hz).collect();
    let clamped: Vec<(f64, f64)> = l.clamped_free.iter().filter(keep).map(hz).collect();
    let current: Vec<(f64, f64)> = view.current.iter().filter(keep).map(hz).collect();
    let datasets = vec![
        Dataset::default()
            .marker(app.settings.marker)
            .graph_type(GraphType::Scatter)
            .style(t.fg(t.dim))
            .data(&branches),
        Dataset::default()
            .name("pinned")
            .marker(ratatui::symbols::Marker::Dot)
            .graph_type(GraphType::Scatter)
            .style(t.fg(t.pinned).add_modifier(Modifier::BOLD))
            .data(&pinned),
        Dataset::default()
            .name("clamped")
            .marker(ratatui::symbols::Marker::Dot)
            .graph_type(GraphType::Scatter)
            .style(t.fg(t.clamped).add_modifier(Modifier::BOLD))
            .data(&clamped),
        Dataset::default()
            .name("now")
            .marker(ratatui::symbols::Marker::Block)
            .graph_type(GraphType::Scatter)
            .style(t.fg(t.highlight).add_modifier(Modifier::BOLD))
            .data(&current),
    ];
    let kp = view.arm.joints()[0].servo.kp;
    let name = if area.width >= 34 {
        format!("root locus [Hz] kp {}", super::app::gain_text(kp))
    } else {
        "locus [Hz]".to_string()
    };
    // The legend only where it leaves the loci room.
    let legend = if area.width >= 40 && area.height >= 10 {
        (Constraint::Ratio(1, 1), Constraint::Ratio(1, 1))
    } else {
        (Constraint::Length(0), Constraint::Length(0))
    };
    Chart::new(datasets)
        .style(t.base())
        .block(title(name))
        .x_axis(
            Axis::default()
                .bounds([re_min, 0.05 * im_max])
                .labels([tick_text(re_min), "0".to_string()])
                .style(t.fg(t.axis)),
        )
        .y_axis(
            Axis::default()
                .bounds([0.0, im_max])
                .labels([fmt_tick(0.0), fmt_tick(im_max)])
                .style(t.fg(t.axis)),
        )
        .legend_position(Some(LegendPosition::TopLeft))
        .hidden_legend_constraints(legend)
        .render(area, buf);
}

fn render_arm(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    // At the time cursor, the arm as it was then.
    let points = match panel.shape_at(app.view.cursor) {
        Shape::Straight(points) => points,
        Shape::Planar { points, joints } => {
            render_arm_planar(app, panel, points, joints, area, buf);
            return;
        }
        Shape::None => {
            // The note in the row it has, in the longest form that fits.
            let width = usize::from(area.width);
            let note = [
                "arm: the paper's tables describe none (mode i is drawn as joint i)",
                "arm: none in the paper's tables (mode i is joint i)",
                "no arm in the tables: mode i is joint i",
                "no arm: mode i is joint i",
            ]
            .into_iter()
            .find(|n| n.chars().count() <= width)
            .unwrap_or("");
            Paragraph::new(Line::styled(note, t.fg(t.dim))).render(area, buf);
            return;
        }
    };
    let length = app.lab.arm.length();
    let mag = app.lab.magnification;
    let pts: Vec<(f64, f64)> = points
        .iter()
        .map(|(x, y)| (*x, y * mag))
        .filter(|p| p.1.is_finite())
        .collect();
    let joints: Vec<(f64, f64)> = (0..app.joints())
        .map(|i| {
            let x = app.lab.arm.joint_position(i);
            let y = pts.iter().find(|p| (p.0 - x).abs() < 1e-12).map_or(0.0, |p| p.1);
            (x, y)
        })
        .collect();
    let payload = app.lab.arm.payload.enabled;
    let line_color = bc_color(t, panel.bc());
    let joint_color = t.highlight;
    let dim = t.dim;
    let text = t.text;
    let half = 0.25 * length;
    // Labels below the arm need rows of their own; in a short drawing
    // (80x24) they would sit on the arm, so the joints are only marked.
    let labels = area.height >= 6;
    Canvas::default()
        .background_color(t.background)
        .block(Block::default().title(Line::styled(format!("arm, deflection x{mag:.0}"), t.fg(t.title))))
        .marker(app.settings.marker)
        .x_bounds([-0.04 * length, 1.08 * length])
        .y_bounds([-half, half])
        .paint(move |ctx| {
            ctx.draw(&CLine {
                x1: 0.0,
                y1: 0.0,
                x2: length,
                y2: 0.0,
                color: dim,
            });
            paint_arm(
                ctx,
                &pts,
                &joints,
                payload.then_some(0.02 * length),
                line_color,
                joint_color,
            );
            ctx.layer();
            for (i, (x, _)) in joints.iter().enumerate().filter(|_| labels) {
                ctx.print(
                    *x,
                    -0.9 * half,
                    Span::styled(format!("J{}", i + 1), Style::default().fg(text)),
                );
            }
        })
        .render(area, buf);
}

/// The deformed arm through `pts`, its joints as points and, with `payload`
/// (half-size), the payload as a square at the last point.
fn paint_arm(
    ctx: &mut ratatui::widgets::canvas::Context<'_>,
    pts: &[(f64, f64)],
    joints: &[(f64, f64)],
    payload: Option<f64>,
    line_color: Color,
    joint_color: Color,
) {
    for w in pts.windows(2) {
        ctx.draw(&CLine {
            x1: w[0].0,
            y1: w[0].1,
            x2: w[1].0,
            y2: w[1].1,
            color: line_color,
        });
    }
    ctx.draw(&Points {
        coords: joints,
        color: joint_color,
    });
    if let (Some(s), Some(tip)) = (payload, pts.last()) {
        ctx.draw(&Rectangle {
            x: tip.0 - s,
            y: tip.1 - s,
            width: 2.0 * s,
            height: 2.0 * s,
            color: joint_color,
        });
    }
}

/// The nonlinear model's arm: every node in the plane, true scale, joint 1
/// at the origin.
fn render_arm_planar(
    app: &App,
    panel: &Panel,
    points: &[(f64, f64)],
    joints: &[usize],
    area: Rect,
    buf: &mut Buffer,
) {
    let t = app.theme();
    let reach = 1.05 * app.lab.arm.length();
    let pts: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    let marks: Vec<(f64, f64)> = joints.iter().filter_map(|&i| pts.get(i).copied()).collect();
    let (line_color, joint_color, dim, text) = (bc_color(t, panel.bc()), t.highlight, t.dim, t.text);
    let payload = app.lab.arm.payload.enabled;
    Canvas::default()
        .background_color(t.background)
        .block(Block::default().title(Line::styled("arm in the plane, true scale", t.fg(t.title))))
        .marker(app.settings.marker)
        .x_bounds([-reach, reach])
        .y_bounds([-reach, reach])
        .paint(move |ctx| {
            ctx.draw(&CLine {
                x1: -reach,
                y1: 0.0,
                x2: reach,
                y2: 0.0,
                color: dim,
            });
            paint_arm(
                ctx,
                &pts,
                &marks,
                payload.then_some(0.02 * reach),
                line_color,
                joint_color,
            );
            ctx.layer();
            for (i, (x, y)) in marks.iter().enumerate() {
                ctx.print(
                    *x,
                    *y - 0.08 * reach,
                    Span::styled(format!("J{}", i + 1), Style::default().fg(text)),
                );
            }
        })
        .render(area, buf);
}

fn render_mode_shapes(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let shapes = panel.engine.mode_shapes();
    if shapes.is_empty() {
        Paragraph::new(Line::styled(
            format!(
                "no mode shapes drawn for the {}: `flexarm modes` lists its modes",
                panel.engine.label()
            ),
            t.fg(t.dim),
        ))
        .wrap(Wrap { trim: true })
        .render(area, buf);
        return;
    }
    let length = app.lab.arm.length();
    let datasets: Vec<Dataset> = shapes
        .iter()
        .enumerate()
        .map(|(k, shape)| {
            Dataset::default()
                .name(format!("mode {} {:.2} Hz", k + 1, shape.frequency_hz))
                .marker(app.settings.marker)
                .graph_type(GraphType::Line)
                .style(t.joint(k))
                .data(&shape.points)
        })
        .collect();
    Chart::new(datasets)
        .style(t.base())
        .block(Block::default().title(Line::styled(
            "first flexible mode shapes (normalised)",
            t.fg(t.title),
        )))
        .x_axis(
            Axis::default()
                .bounds([0.0, length])
                .labels(["0".to_string(), format!("{length:.2} m")])
                .style(t.fg(t.axis)),
        )
        .y_axis(
            Axis::default()
                .bounds([-1.1, 1.1])
                .labels(["-1", "0", "1"])
                .style(t.fg(t.axis)),
        )
        .legend_position(Some(LegendPosition::BottomLeft))
        .hidden_legend_constraints((Constraint::Ratio(1, 1), Constraint::Ratio(1, 1)))
        .render(area, buf);
}

fn render_readout(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let flex: Vec<String> = panel
        .modes()
        .iter()
        .filter(|m| !m.rigid)
        .take(3)
        .map(|m| format!("{:.2} Hz ζ{}", m.frequency_hz, ratio_text(m.damping_ratio)))
        .collect();
    let rigid = panel.modes().iter().filter(|m| m.rigid).count();
    let (name, unit, scale) = quantity_label(app);
    let j = app.view.selected.min(panel.history.joints().saturating_sub(1));
    let peak =
        crate::signal::peak_abs(panel.history.signal(j, app.view.quantity, Derivative::Position)) * scale;
    let energy = panel.history.energy.last().copied().unwrap_or(0.0);
    let width = usize::from(area.width);
    // As many whole modes as fit: a number is never cut.
    let mut shown = flex.len();
    while shown > 0 && 6 + flex[..shown].join(" | ").chars().count() > width {
        shown -= 1;
    }
    let modes = Line::from(vec![
        Span::styled("modes ", t.fg(t.dim)),
        Span::raw(flex[..shown.min(flex.len())].join(" | ")),
    ]);
    // Whole facts only, in order, as many as fit: a number and its unit
    // are never cut (`3.013 m` for 3.013 mm).
    let facts = |peak_label: String, energy_label: &str, energy: String| {
        fit_groups(
            t,
            &[
                ("rigid ".to_string(), rigid.to_string()),
                (peak_label, format!("{peak:.3} {unit}")),
                (energy_label.to_string(), energy),
            ],
            width,
        )
    };
    let long = facts(
        format!("peak {name} j{} ", j + 1),
        "energy ",
        format!("{energy:.3e} J"),
    );
    let short = facts(format!("peak j{} ", j + 1), "E ", format!("{energy:.1e} J"));
    let second = if long.spans.len() >= short.spans.len() {
        long
    } else {
        short
    };
    let mut lines = vec![modes, second];
    if let Some(i) = app.cursor_index(panel) {
        let h = &panel.history;
        let mut spans = vec![Span::styled(
            format!("t {:.3} s ", h.time[i]),
            t.fg(t.highlight).add_modifier(Modifier::BOLD),
        )];
        let mut used = spans[0].width();
        // Each joint's value with the unit, whole or not at all.
        for k in (0..h.joints()).filter(|k| app.view.visible[*k]) {
            let v = h.signal(k, app.view.quantity, Derivative::Position)[i] * scale;
            let (label, value) = (format!("j{} ", k + 1), format!("{} {unit} ", tick_text(v)));
            let w = label.chars().count() + value.chars().count();
            if used + w > width + 1 {
                break;
            }
            used += w;
            spans.push(Span::styled(label, t.joint(k)));
            spans.push(Span::raw(value));
        }
        lines.push(Line::from(spans));
    }
    Paragraph::new(lines).render(area, buf);
}

/// A damping ratio to three decimals; one that rounds to zero is `0.000`
/// whatever its sign (`-0.000` is round-off of an undamped mode, not a
/// negative ratio), and a negative one that does not round to zero keeps
/// its sign: it is an unstable mode.
fn ratio_text(z: f64) -> String {
    if z.abs() < 5e-4 {
        "0.000".into()
    } else {
        format!("{z:.3}")
    }
}

/// `label value` groups, two spaces apart, as many whole groups as fit in
/// `width`, in order (one that does not fit is left out, never cut).
fn fit_groups(t: &Theme, groups: &[(String, String)], width: usize) -> Line<'static> {
    let mut spans = Vec::new();
    let mut used = 0;
    for (label, value) in groups {
        let sep = if spans.is_empty() { 0 } else { 2 };
        let w = sep + label.chars().count() + value.chars().count();
        if used + w > width {
            continue;
        }
        if sep > 0 {
            spans.push(Span::raw("  "));
        }
        spans.push(Span::styled(label.clone(), t.fg(t.dim)));
        spans.push(Span::raw(value.clone()));
        used += w;
    }
    Line::from(spans)
}

/// The buffer with its colours and weights as ANSI escape sequences (SGR),
/// one line per row, the attributes reset at each line's end: `cat` or
/// `less -R` shows the screen as it was. Colours keep their kind: the 16
/// named colours as `30-37`/`90-97`, indexed ones as `38;5;n`, RGB as
/// `38;2;r;g;b` (so a 16-colour theme stays 16 colours).
pub fn buffer_ansi(buf: &Buffer) -> String {
    use ratatui::style::{Color, Modifier};
    fn sgr(c: Color, background: bool) -> String {
        let base = if background { 40 } else { 30 };
        let named = |n: u8| format!("{}", base + n);
        let bright = |n: u8| format!("{}", base + 60 + n);
        match c {
            Color::Reset => format!("{}", base + 9),
            Color::Black => named(0),
            Color::Red => named(1),
            Color::Green => named(2),
            Color::Yellow => named(3),
            Color::Blue => named(4),
            Color::Magenta => named(5),
            Color::Cyan => named(6),
            Color::Gray => named(7),
            Color::DarkGray => bright(0),
            Color::LightRed => bright(1),
            Color::LightGreen => bright(2),
            Color::LightYellow => bright(3),
            Color::LightBlue => bright(4),
            Color::LightMagenta => bright(5),
            Color::LightCyan => bright(6),
            Color::White => bright(7),
            Color::Indexed(i) => format!("{};5;{i}", base + 8),
            Color::Rgb(r, g, b) => format!("{};2;{r};{g};{b}", base + 8),
        }
    }
    let area = buf.area;
    let mut out = String::new();
    for y in area.top()..area.bottom() {
        let mut last: Option<(Color, Color, Modifier)> = None;
        let mut line = String::new();
        for x in area.left()..area.right() {
            let cell = &buf[(x, y)];
            let style = (cell.fg, cell.bg, cell.modifier);
            if last != Some(style) {
                let mut codes = vec!["0".to_string(), sgr(cell.fg, false), sgr(cell.bg, true)];
                for (m, code) in [
                    (Modifier::BOLD, "1"),
                    (Modifier::DIM, "2"),
                    (Modifier::ITALIC, "3"),
                    (Modifier::UNDERLINED, "4"),
                    (Modifier::REVERSED, "7"),
                ] {
                    if cell.modifier.contains(m) {
                        codes.push(code.into());
                    }
                }
                line.push_str("\x1b[");
                line.push_str(&codes.join(";"));
                line.push('m');
                last = Some(style);
            }
            line.push_str(cell.symbol());
        }
        out.push_str(&line);
        out.push_str("\x1b[0m\n");
    }
    out
}

/// The buffer as plain text, one line per row (the screen snapshot).
pub fn buffer_text(buf: &Buffer) -> String {
    let area = buf.area;
    let mut out = String::new();
    for y in area.top()..area.bottom() {
        let mut line = String::new();
        for x in area.left()..area.right() {
            line.push_str(buf[(x, y)].symbol());
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

/// The speed asked for, and the rate achieved when it falls short
/// (`3.8x of 25x`).
pub fn speed_text(app: &App) -> String {
    match app.view.achieved {
        // Two significant digits: 3.8x, 0.41x, 12x.
        Some(r) => {
            let digits = (1 - r.max(1e-3).log10().floor() as i32).max(0) as usize;
            format!("{r:.digits$}x of {}x", app.speed())
        }
        None => format!("{}x", app.speed()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Damping ratios that round to zero read `0.000`, never `-0.000`.
    #[test]
    fn damping_ratios_have_no_negative_zero() {
        assert_eq!(ratio_text(-1e-9), "0.000");
        assert_eq!(ratio_text(-4.9e-4), "0.000");
        assert_eq!(ratio_text(0.0104), "0.010");
        assert_eq!(ratio_text(-0.02), "-0.020");
    }

    /// A number shortened to its room keeps its value's digits, or goes.
    #[test]
    fn fitted_numbers_are_never_cut() {
        assert_eq!(fit_number(-0.337, 6), "-0.337");
        assert_eq!(fit_number(-0.337, 5), "-0.34");
        assert_eq!(fit_number(-0.337, 4), "-0.3");
        assert_eq!(fit_number(-122.4, 3), "");
        assert_eq!(fit_number(8.2e-5, 6), "8.2e-5");
        assert_eq!(fit_number(8.2e-5, 4), "8e-5");
        assert_eq!(fit_number(8.2e-5, 3), "");
        assert_eq!(fit_symmetric(51.23, 4), ["-51".to_string(), "51".to_string()]);
        assert_eq!(fit_symmetric(51.23, 5), ["-51.2".to_string(), "51.2".to_string()]);
        assert_eq!(fit_symmetric(122.4, 3), [String::new(), "122".to_string()]);
    }

    /// The coloured screenshot is the plain one with SGR sequences: the
    /// same text once they are stripped (trailing blanks aside), the
    /// theme's colours in it, and every line ending reset.
    #[test]
    fn ansi_screenshot_is_the_screen_in_colour() {
        let mut app = App::with_defaults(crate::tui::params::Source::builtin()).unwrap();
        app.step_samples(500);
        let area = Rect::new(0, 0, 120, 40);
        let mut buf = Buffer::empty(area);
        render_app(&app, area, &mut buf);
        let ansi = buffer_ansi(&buf);
        let mut plain = String::new();
        let mut chars = ansi.chars();
        while let Some(c) = chars.next() {
            if c == '\x1b' {
                for d in chars.by_ref() {
                    if d == 'm' {
                        break;
                    }
                }
            } else {
                plain.push(c);
            }
        }
        let trimmed: String = plain.lines().flat_map(|l| [l.trim_end(), "\n"]).collect();
        assert_eq!(trimmed, buffer_text(&buf));
        assert_eq!(ansi.lines().count(), 40);
        assert!(ansi.lines().all(|l| l.ends_with("\x1b[0m")));
        // The dark theme's 16 colours: some named foreground besides the default.
        assert!(
            [
                "\x1b[0;31",
                "\x1b[0;32",
                "\x1b[0;33",
                "\x1b[0;34",
                "\x1b[0;35",
                "\x1b[0;36",
                "\x1b[0;9"
            ]
            .iter()
            .any(|c| ansi.contains(c)),
            "no colour in the screenshot"
        );
    }

    /// Every widget of the dashboard, called directly (not through the
    /// minimum-size guard of `render_app`), into degenerate areas.
    #[test]
    fn every_widget_renders_into_0x0_and_1x1() {
        let mut app = App::with_defaults(crate::tui::params::Source::builtin()).unwrap();
        app.step_samples(200);
        let p = &app.lab.panels[0];
        for (w, h) in [(0, 0), (1, 1), (1, 0), (0, 1), (3, 2)] {
            let area = Rect::new(0, 0, w, h);
            let mut buf = Buffer::empty(area);
            render_header(&app, area, &mut buf);
            render_footer(&app, area, &mut buf);
            render_help(&app, area, &mut buf);
            render_panel(&app, p, area, &mut buf);
            render_arm(&app, p, area, &mut buf);
            render_displacement(&app, p, area, &mut buf);
            render_phase(&app, p, area, &mut buf);
            render_spectrum(&app, p, area, &mut buf);
            render_mode_shapes(&app, p, area, &mut buf);
            render_readout(&app, p, area, &mut buf);
            too_small(area, &mut buf, app.theme());
        }
    }
}
