//! The charts of a column: displacement against time (an envelope of the
//! displayed window), the phase portrait, the spectrum with its labels
//! placed without collisions, the servo column's root locus; and the
//! number formats their axes share (shortened, never cut).

use super::{
    label_of, quantity_label, App, Axis, Block, Buffer, CLine, Canvas, Chart, Constraint, Dataset,
    Derivative, GraphType, LegendPosition, Line, Modifier, Panel, Paragraph, Rect, Span, Style, Widget, Wrap,
    PHASE_TRAIL_S,
};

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
pub(super) fn lock_tag(app: &App) -> &'static str {
    if app.view.locked_scale(app.view.quantity).is_some() {
        " (y locked)"
    } else if !app.view.shared_scale && app.lab.panels.len() > 1 {
        " (own y)"
    } else {
        ""
    }
}

pub(super) fn symmetric_bound(max: f64) -> f64 {
    if max.is_finite() && max > 0.0 {
        max * 1.1
    } else {
        1.0
    }
}

/// A tick label, right-aligned in a constant width so that the plot's
/// origin does not move as the values change.
pub(super) fn fmt_tick(v: f64) -> String {
    format!("{:>7}", tick_text(v))
}

/// The ticks `-b`, `0`, `b` of a chart `width` wide, in its label room.
pub(super) fn fmt_ticks_in(b: f64, width: u16) -> [String; 3] {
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
pub(super) fn fit_symmetric(b: f64, room: usize) -> [String; 2] {
    let neg = fit_number(-b, room);
    match neg.strip_prefix('-') {
        Some(pos) if b != 0.0 => [neg.clone(), pos.to_string()],
        _ => [String::new(), fit_number(b, room)],
    }
}

/// The room ratatui's `Chart` gives the y-axis labels of a chart `width`
/// wide (a third of it).
pub(super) fn y_label_room(width: u16) -> usize {
    usize::from(width / 3)
}

pub(super) fn tick_text(v: f64) -> String {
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

pub(super) fn render_displacement(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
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
    // The rig's trace of each shown joint (`--measured`), where the file
    // has the chart's column: its rows in the window, decimated alike.
    let rig: Vec<(usize, Vec<(f64, f64)>)> = series
        .iter()
        .filter_map(|(j, _)| {
            let (times, values) = measured_window(app, panel, *j, t0, t1)?;
            Some((*j, decimate(times, values, scale, buckets)))
        })
        .collect();
    let own = series
        .iter()
        .chain(&rig)
        .flat_map(|(_, s)| s.iter().map(|p| p.1.abs()))
        .fold(0.0, f64::max);
    let max = if let Some(locked) = app.view.locked_scale(app.view.quantity) {
        // Locked: the bound taken when `Y` was pressed, whatever comes.
        locked * scale
    } else if app.view.shared_scale {
        // Both columns on one scale: the largest visible excursion of the
        // window in either (the same number in every column).
        (app.window_peak() * scale).max(app.measured_peak() * scale)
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
        .chain(rig.iter().map(|(j, _)| format!("rig {}", j + 1).chars().count()))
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
    // The rig's points: dots over the joint's line, in its colour (in
    // monochrome a dot beside the joints' line, block and bar).
    let mut datasets = datasets;
    for (j, s) in &rig {
        datasets.push(
            Dataset::default()
                .name(format!("{:<name_width$}", format!("rig {}", j + 1)))
                .marker(ratatui::symbols::Marker::Dot)
                .graph_type(GraphType::Scatter)
                .style(t.joint(*j).add_modifier(Modifier::BOLD))
                .data(s),
        );
    }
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

/// The measured rows of joint `j`'s chart column (the chart's quantity)
/// with `t0 <= t <= t1`, if the measured file has that column.
pub(super) fn measured_window<'a>(
    app: &'a App,
    panel: &Panel,
    j: usize,
    t0: f64,
    t1: f64,
) -> Option<(&'a [f64], &'a [f64])> {
    let trace = app.measured.as_ref()?;
    let h = &panel.history;
    let column = h.layout().index(j, app.view.quantity, Derivative::Position)?;
    trace.window(&h.names[column], t0, t1)
}

pub(super) fn render_phase(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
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

pub(super) fn render_spectrum(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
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
        format!("root locus [Hz] kp {}", crate::tui::app::gain_text(kp))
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
