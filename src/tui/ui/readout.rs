//! The numbers under a column's charts: modes, peak, energy, the time
//! cursor's values; whole facts only.

use super::{
    quantity_label, tick_text, App, Buffer, Derivative, Line, Modifier, Panel, Paragraph, Rect, Span, Theme,
    Widget,
};

pub(super) fn render_readout(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
    let t = app.theme();
    let flex: Vec<String> = panel
        .modes()
        .iter()
        .filter(|m| !m.rigid)
        .take(3)
        .map(|m| {
            if m.time_constants_s.is_some() {
                format!("{:.2} Hz overdamped", m.frequency_hz)
            } else {
                format!("{:.2} Hz ζ{}", m.frequency_hz, ratio_text(m.damping_ratio))
            }
        })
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
    // A controller in the loop first: its kind and verdict, the selected
    // joint's peak torque so far and the limit.
    let mut control: Vec<(String, String)> = Vec::new();
    if let Some(m) = panel.engine.control_metrics() {
        control.push(("ctl ".to_string(), format!("{} {}", m.controller, m.stability)));
        if let Some(tau) = m.peak_torque.get(j) {
            control.push((format!("τ{} peak ", j + 1), format!("{tau:.3} N m")));
        }
        if let Some(limit) = m.torque_limit {
            control.push(("limit ".to_string(), format!("{limit} N m")));
        }
    }
    // The rig's residual on the selected joint over the window, first:
    // what a user following a rig watches.
    if let Some(trace) = &app.measured {
        let h = &panel.history;
        if let Some(c) = h.layout().index(j, app.view.quantity, Derivative::Position) {
            let t1 = app.time();
            let t0 = (t1 - app.view.window_s).max(0.0);
            if let Some((rms, _)) = trace.residual_rms(&h.names[c], h, c, t0, t1) {
                control.insert(
                    0,
                    (
                        format!("rig Δ{} ", h.names[c]),
                        format!("{:.3} {unit}", rms * scale),
                    ),
                );
            }
        }
    }
    let facts = |peak_label: String, energy_label: &str, energy: String| {
        let mut groups = control.clone();
        groups.extend([
            ("rigid ".to_string(), rigid.to_string()),
            (peak_label, format!("{peak:.3} {unit}")),
            (energy_label.to_string(), energy),
        ]);
        fit_groups(t, &groups, width)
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
pub(super) fn ratio_text(z: f64) -> String {
    if z.abs() < 5e-4 {
        "0.000".into()
    } else {
        format!("{z:.3}")
    }
}

/// `label value` groups, two spaces apart, as many whole groups as fit in
/// `width`, in order (one that does not fit is left out, never cut).
pub(super) fn fit_groups(t: &Theme, groups: &[(String, String)], width: usize) -> Line<'static> {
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
