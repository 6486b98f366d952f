//! The arm drawings: straight or in the plane, deflection magnified, the
//! joints labelled; and the mode shapes view.

use super::{
    bc_color, App, Axis, Block, Buffer, CLine, Canvas, Chart, Color, Constraint, Dataset, GraphType,
    LegendPosition, Line, Panel, Paragraph, Points, Rect, Rectangle, Shape, Span, Style, Widget, Wrap,
};

pub(super) fn render_arm(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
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
pub(super) fn paint_arm(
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
pub(super) fn render_arm_planar(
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

pub(super) fn render_mode_shapes(app: &App, panel: &Panel, area: Rect, buf: &mut Buffer) {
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
