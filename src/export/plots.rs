//! Figures (plotters): PNG and SVG, 1000 x 600 px, text in the embedded
//! DejaVu Sans (assets/fonts, registered with plotters' ab_glyph backend), so
//! a PNG renders the same on a machine with no fonts installed.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1000, 600);

static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            // The embedded font is a valid TrueType file (checked by the
            // figure tests); a failure here would only leave text out.
            let _ = plotters::style::register_font("sans-serif", style, FONT);
        }
    });
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Png,
    Svg,
}

impl Format {
    pub fn ext(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
        }
    }
}

/// One curve.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Index into [`PALETTE`].
    pub color: usize,
    pub dashed: bool,
}

/// Colour-blind-safe palette (Okabe-Ito).
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
];

#[derive(Debug, Clone)]
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Text labels at data coordinates.
    pub labels: Vec<(f64, f64, String)>,
    /// Vertical reference lines at these x values.
    pub verticals: Vec<f64>,
    pub log_log: bool,
}

impl Figure {
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Figure {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            labels: Vec::new(),
            verticals: Vec::new(),
            log_log: false,
        }
    }

    fn bounds(&self) -> ((f64, f64), (f64, f64)) {
        let pts =
            self.series.iter().flat_map(|s| s.points.iter()).filter(|p| {
                p.0.is_finite() && p.1.is_finite() && (!self.log_log || (p.0 > 0.0 && p.1 > 0.0))
            });
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in pts {
            x0 = x0.min(p.0);
            x1 = x1.max(p.0);
            y0 = y0.min(p.1);
            y1 = y1.max(p.1);
        }
        if x0 > x1 {
            return ((0.0, 1.0), (0.0, 1.0));
        }
        if self.log_log {
            return ((x0 / 1.2, x1 * 1.2), (y0 / 2.0, y1 * 2.0));
        }
        let pad = |a: f64, b: f64| {
            let d = if b > a {
                0.05 * (b - a)
            } else {
                1.0f64.max(a.abs() * 0.1)
            };
            (a - d, b + d)
        };
        (pad(x0, x1), pad(y0, y1))
    }
}

type DrawResult<T> = Result<T, String>;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

fn style(s: &Series) -> ShapeStyle {
    PALETTE[s.color % PALETTE.len()].stroke_width(2)
}

/// The curves of `fig` (points failing `keep` left out), each with its
/// legend entry: a short sample for dashed series, a long one for solid.
fn draw_curves<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    fig: &Figure,
    keep: impl Fn(&(f64, f64)) -> bool,
    markers: bool,
) -> DrawResult<()>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    for s in &fig.series {
        let st = style(s);
        let pts: Vec<(f64, f64)> = s.points.iter().copied().filter(&keep).collect();
        let anno = if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(pts.clone(), 10, 6, st))
                .map_err(err)?
        } else {
            chart.draw_series(LineSeries::new(pts.clone(), st)).map_err(err)?
        };
        let dashed = s.dashed;
        anno.label(&s.label).legend(move |(x, y)| {
            let pts = if dashed {
                vec![(x, y), (x + 8, y)]
            } else {
                vec![(x, y), (x + 22, y)]
            };
            PathElement::new(pts, st)
        });
        if markers {
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 3, st.filled())))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// The legend box, then the finished image.
fn finish<'a, DB, X, Y>(
    mut chart: ChartContext<'a, DB, Cartesian2d<X, Y>>,
    root: &DrawingArea<DB, Shift>,
) -> DrawResult<()>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &Figure) -> DrawResult<()> {
    if fig.log_log {
        draw_log_log(root, fig)
    } else {
        draw_linear(root, fig)
    }
}

/// The mesh of `chart` with the axis titles of `fig` in the figures' fonts
/// (a macro: the mesh style's type differs between linear and log axes).
macro_rules! mesh {
    ($chart:expr, $fig:expr) => {
        $chart
            .configure_mesh()
            .x_desc(&$fig.x_label)
            .y_desc(&$fig.y_label)
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
    };
}

/// A white canvas with the title and room for the axis labels (`y_area`
/// pixels wide for the y labels).
fn builder<'a, 'b, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, Shift>,
    fig: &'b Figure,
    y_area: u32,
) -> DrawResult<ChartBuilder<'a, 'b, DB>> {
    root.fill(&WHITE).map_err(err)?;
    let mut b = ChartBuilder::on(root);
    b.caption(&fig.title, ("sans-serif", 26))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(y_area);
    Ok(b)
}

fn draw_linear<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &Figure) -> DrawResult<()> {
    let ((x0, x1), (y0, y1)) = fig.bounds();
    let mut chart = builder(root, fig, 80)?
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    mesh!(chart, fig)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for x in &fig.verticals {
        chart
            .draw_series(LineSeries::new(
                vec![(*x, y0), (*x, y1)],
                RGBColor(170, 170, 170).stroke_width(1),
            ))
            .map_err(err)?;
    }
    draw_curves(&mut chart, fig, |p| p.0.is_finite() && p.1.is_finite(), false)?;
    for (x, y, text) in &fig.labels {
        chart
            .draw_series(std::iter::once(Text::new(
                text.clone(),
                (*x, *y),
                ("sans-serif", 16).into_font(),
            )))
            .map_err(err)?;
    }
    finish(chart, root)
}

fn draw_log_log<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &Figure) -> DrawResult<()> {
    let ((x0, x1), (y0, y1)) = fig.bounds();
    let mut chart = builder(root, fig, 90)?
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
        .map_err(err)?;
    mesh!(chart, fig)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(err)?;
    draw_curves(&mut chart, fig, |p| p.0 > 0.0 && p.1 > 0.0, true)?;
    finish(chart, root)
}

/// Renders `fig` into `path` (format from `format`).
pub fn render(fig: &Figure, path: &Path, format: Format) -> DrawResult<()> {
    register_font();
    match format {
        Format::Png => draw(&BitMapBackend::new(path, SIZE).into_drawing_area(), fig),
        Format::Svg => draw(&SVGBackend::new(path, SIZE).into_drawing_area(), fig),
    }
}

/// Renders `fig` to a temporary file beside `target` and returns it; the
/// caller renames it into place with the rest of its batch.
pub fn render_staged(fig: &Figure, target: &Path, format: Format) -> DrawResult<tempfile::TempPath> {
    stage(target, format, |tmp| render(fig, tmp, format))
}

/// A temporary file beside `target` that `render` draws into.
fn stage(
    target: &Path,
    format: Format,
    render: impl FnOnce(&Path) -> DrawResult<()>,
) -> DrawResult<tempfile::TempPath> {
    let tmp = super::Batch::temp_path(target, &format!(".{}", format.ext())).map_err(|e| e.to_string())?;
    render(&tmp).map_err(|e| format!("{}: {e}", target.display()))?;
    Ok(tmp)
}

/// The root-locus figure: the s-plane on the left (the poles of every gain
/// coloured by gain, low to high on the viridis scale; pinned-free poles
/// as crosses, clamped-free poles as circles), the natural frequency
/// (log-log) and the damping ratio of the first modes against the gain on
/// the right, with the report's gains marked.
#[derive(Debug, Clone)]
pub struct LocusPlot {
    pub title: String,
    /// `(kp, poles (Re, Im) in the window)` per gain, ascending in kp.
    pub gains: Vec<(f64, Vec<(f64, f64)>)>,
    pub pinned: Vec<(f64, f64)>,
    pub clamped: Vec<(f64, f64)>,
    /// The s-plane shows `-window <= Re <= window / 20`, `0 <= Im <= window` (1/s).
    pub window: f64,
    /// Per mode, `(kp, Hz)`.
    pub frequency: Vec<Vec<(f64, f64)>>,
    /// Per mode, `(kp, damping ratio)`.
    pub damping: Vec<Vec<(f64, f64)>>,
    /// Gains marked by vertical lines.
    pub marks: Vec<f64>,
    /// The branch followed by the report (from the first flexible
    /// pinned-free pole): its poles `(Re, Im)` and `(kp, damping ratio)`.
    pub branch: Vec<(f64, f64)>,
    /// See `branch`.
    pub branch_damping: Vec<(f64, f64)>,
}

/// Size of the root-locus figure, pixels.
pub const LOCUS_SIZE: (u32, u32) = (1300, 650);

fn draw_locus<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &LocusPlot) -> DrawResult<()> {
    use plotters::style::colors::colormaps::ViridisRGB;
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(&p.title, ("sans-serif", 24)).map_err(err)?;
    let (left, right) = root.split_horizontally(700);
    let (top, bottom) = right.split_vertically(300);
    let w = p.window;
    let mut plane = ChartBuilder::on(&left)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .caption("s-plane (colour: gain, low -> high)", ("sans-serif", 18))
        .build_cartesian_2d(-w..w / 20.0, -w / 40.0..w)
        .map_err(err)?;
    plane
        .configure_mesh()
        .x_desc("Re s (1/s)")
        .y_desc("Im s (rad/s)")
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    plane
        .draw_series(LineSeries::new(
            vec![(0.0, -w / 40.0), (0.0, w)],
            RGBColor(150, 150, 150),
        ))
        .map_err(err)?;
    let (g0, g1) = (
        p.gains.first().map_or(1.0, |g| g.0.ln()),
        p.gains.last().map_or(1.0, |g| g.0.ln()),
    );
    for (kp, poles) in &p.gains {
        let h = if g1 > g0 { (kp.ln() - g0) / (g1 - g0) } else { 0.5 };
        let c = ViridisRGB::get_color(h);
        plane
            .draw_series(poles.iter().map(|s| Circle::new(*s, 2, c.filled())))
            .map_err(err)?;
    }
    if !p.branch.is_empty() {
        plane
            .draw_series(LineSeries::new(p.branch.iter().copied(), BLACK.stroke_width(1)))
            .map_err(err)?
            .label("branch of the first flexible mode")
            .legend(|(x, y)| PathElement::new(vec![(x - 4, y), (x + 12, y)], BLACK.stroke_width(1)));
    }
    plane
        .draw_series(p.pinned.iter().map(|s| Cross::new(*s, 6, BLACK.stroke_width(2))))
        .map_err(err)?
        .label("pinned-free (kp = 0)")
        .legend(|(x, y)| Cross::new((x + 4, y), 5, BLACK.stroke_width(2)));
    plane
        .draw_series(p.clamped.iter().map(|s| Circle::new(*s, 6, RED.stroke_width(2))))
        .map_err(err)?
        .label("clamped-free (kp -> inf)")
        .legend(|(x, y)| Circle::new((x + 4, y), 5, RED.stroke_width(2)));
    plane
        .configure_series_labels()
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(err)?;
    let (k0, k1) = (
        p.gains.first().map_or(1.0, |g| g.0),
        p.gains
            .last()
            .map_or(10.0, |g| g.0)
            .max(p.gains.first().map_or(1.0, |g| g.0) * 1.01),
    );
    let positive = p
        .frequency
        .iter()
        .flatten()
        .map(|q| q.1)
        .filter(|f| *f > 0.0 && f.is_finite());
    let (f0, f1) = positive.fold((f64::MAX, f64::MIN), |(a, b), f| (a.min(f), b.max(f)));
    let (f0, f1) = if f0 <= f1 {
        (f0 / 1.5, f1 * 1.5)
    } else {
        (0.1, 10.0)
    };
    let mut freq = ChartBuilder::on(&top)
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .caption("natural frequency of modes 1-6 (Hz)", ("sans-serif", 16))
        .build_cartesian_2d((k0..k1).log_scale(), (f0..f1).log_scale())
        .map_err(err)?;
    freq.configure_mesh()
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .y_label_formatter(&|v| format!("{v:.1e}"))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    let mut damp = ChartBuilder::on(&bottom)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .caption("damping ratio of modes 1-6", ("sans-serif", 16))
        .build_cartesian_2d((k0..k1).log_scale(), 0.0..1.2)
        .map_err(err)?;
    damp.configure_mesh()
        .x_desc("servo gain kp (N m/rad)")
        .x_label_formatter(&|v| format!("{v:.0e}"))
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .draw()
        .map_err(err)?;
    for (i, (f, z)) in p.frequency.iter().zip(&p.damping).enumerate() {
        let st = PALETTE[i % PALETTE.len()].stroke_width(2);
        freq.draw_series(LineSeries::new(
            f.iter().copied().filter(|q| q.1 > 0.0 && q.1.is_finite()),
            st,
        ))
        .map_err(err)?;
        damp.draw_series(LineSeries::new(
            z.iter()
                .map(|q| (q.0, q.1.clamp(0.0, 1.2)))
                .filter(|q| q.1.is_finite()),
            st,
        ))
        .map_err(err)?
        .label(format!("mode {}", i + 1))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], st));
    }
    if !p.branch_damping.is_empty() {
        damp.draw_series(LineSeries::new(
            p.branch_damping.iter().map(|q| (q.0, q.1.clamp(0.0, 1.2))),
            BLACK.stroke_width(3),
        ))
        .map_err(err)?
        .label("first flexible branch")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(3)));
    }
    for k in &p.marks {
        let grey = RGBColor(120, 120, 120).stroke_width(1);
        freq.draw_series(LineSeries::new(vec![(*k, f0), (*k, f1)], grey))
            .map_err(err)?;
        damp.draw_series(LineSeries::new(vec![(*k, 0.0), (*k, 1.2)], grey))
            .map_err(err)?;
    }
    damp.configure_series_labels()
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// Renders a root-locus figure into `path`.
pub fn render_locus(p: &LocusPlot, path: &Path, format: Format) -> DrawResult<()> {
    register_font();
    match format {
        Format::Png => draw_locus(&BitMapBackend::new(path, LOCUS_SIZE).into_drawing_area(), p),
        Format::Svg => draw_locus(&SVGBackend::new(path, LOCUS_SIZE).into_drawing_area(), p),
    }
}

/// [`render_locus`] to a temporary file beside `target` (see [`render_staged`]).
pub fn render_locus_staged(p: &LocusPlot, target: &Path, format: Format) -> DrawResult<tempfile::TempPath> {
    stage(target, format, |tmp| render_locus(p, tmp, format))
}
