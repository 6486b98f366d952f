//! Rendering: `impl Widget for &App`. Reads state, never changes it.

use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CLine, Points, Rectangle};
use ratatui::widgets::{
    Axis, Block, Borders, Chart, Clear, Dataset, GraphType, LegendPosition, Paragraph, Widget, Wrap,
};

mod arm;
mod charts;
mod readout;

use arm::{render_arm, render_mode_shapes};
pub use charts::{decimate, fit_number, place_labels, render_locus, visible_series};
use charts::{render_displacement, render_phase, render_spectrum, tick_text};
use readout::render_readout;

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
        p.render(app, area, buf);
    }
}

/// The `w x h` rectangle in the middle of `area` (odd margins: the extra
/// cell after it), for the overlays.
pub(crate) fn centered(area: Rect, w: u16, h: u16) -> Rect {
    Rect {
        x: area.x + (area.width - w) / 2,
        y: area.y + (area.height - h) / 2,
        width: w,
        height: h,
    }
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
    let following = app.measured.as_ref().is_some_and(|m| m.following);
    let state = match (app.lab.building(), app.view.paused) {
        (true, _) if app.lab.panels.is_empty() => "building...",
        (true, _) => "rebuilding...",
        (false, true) => "paused",
        // Kept to the newest row of the followed file.
        (false, false) if following => "following",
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
        // In order of need; whole entries only, as many as fit.
        let keys = [
            ("Enter", "edit/apply"),
            ("Esc", "cancel/close"),
            ("^S", "save as file"),
            ("^C", "quit"),
            ("Up/Down", "row"),
            ("Left/Right", "cursor"),
        ];
        let mut spans = vec![Span::raw(" ")];
        let mut used = 1;
        for (k, what) in keys {
            let w = k.chars().count() + what.chars().count() + 3;
            if used + w > usize::from(area.width) + 2 {
                continue;
            }
            used += w;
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
    use super::charts::fit_symmetric;
    use super::readout::ratio_text;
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
