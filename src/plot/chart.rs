//! What every SVG chart of the commands draws the same way: the SVG document, a chart with its axis
//! descriptions on an area, a curve with its legend entry, the legend box. Used by the trace plot
//! ([`super::trace`]), the studies' plots ([`super::study`]) and Fig. 5 ([`super::frequency`]).

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::error::PlotError;

/// A chart on `DB` whose two axes carry `f64` values (linear or log scale).
pub type Chart<'a, DB, X, Y> = ChartContext<'a, DB, Cartesian2d<X, Y>>;

/// An axis whose values are `f64` (linear or log scale).
pub trait F64Axis: Ranged<ValueType = f64> {}

impl<R: Ranged<ValueType = f64>> F64Axis for R {}

/// What plotters reports when drawing on `DB` fails.
pub type DrawError<DB> = DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>;

/// How a chart sits on its area: an optional caption above it (text, font size in px) and the sizes of
/// the label areas below and left of it (px). Every chart has a 12 px margin.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'t> {
    /// Caption above the chart and its font size, px.
    pub caption: Option<(&'t str, u32)>,
    /// Height of the x-axis label area, px.
    pub x_label_px: u32,
    /// Width of the y-axis label area, px.
    pub y_label_px: u32,
}

/// The frame of the trace plot and the studies' panels: no caption (the document has the title),
/// 36 px for the x labels, 70 px for the y labels.
pub const PANEL: Frame<'static> = Frame {
    caption: None,
    x_label_px: 36,
    y_label_px: 70,
};

/// A white SVG document of `size` (px) as text, drawn by `draw` on its whole area.
///
/// # Errors
/// What `draw` returns, or a plotters failure.
pub fn svg_document(
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
    }
    Ok(svg)
}

/// A chart over the ranges `x` and `y` on `area`, placed by `frame`, with its mesh and axis descriptions
/// drawn.
///
/// # Errors
/// A plotters failure.
pub fn chart_on<'a, DB, X, Y>(
    area: &'a DrawingArea<DB, Shift>,
    frame: Frame<'_>,
    (x, y): (X, Y),
    (x_desc, y_desc): (&str, &str),
) -> Result<Chart<'a, DB, X::CoordDescType, Y::CoordDescType>, DrawError<DB>>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut builder = ChartBuilder::on(area);
    if let Some((caption, font_px)) = frame.caption {
        builder.caption(caption, ("sans-serif", font_px));
    }
    let mut chart = builder
        .margin(12)
        .x_label_area_size(frame.x_label_px)
        .y_label_area_size(frame.y_label_px)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()?;
    Ok(chart)
}

/// How a curve is drawn: its colour, its stroke width (px), the length of its legend line (px) and the
/// radius of a dot at each point (px; 0: no dots).
#[derive(Debug, Clone, Copy)]
pub struct Pen {
    /// Colour of the line and its legend entry.
    pub color: RGBColor,
    /// Stroke width, px.
    pub width: u32,
    /// Length of the line in the legend, px.
    pub legend_px: i32,
    /// Radius of the dot drawn at each point, px (0: none).
    pub dot_px: u32,
}

/// Draws `points` as a line with `pen` (and its dots), and its legend entry `label`.
///
/// # Errors
/// A plotters failure.
pub fn curve<DB, X, Y>(
    chart: &mut Chart<'_, DB, X, Y>,
    points: impl IntoIterator<Item = (f64, f64)>,
    pen: Pen,
    label: impl Into<String>,
) -> Result<(), DrawError<DB>>
where
    DB: DrawingBackend,
    X: F64Axis,
    Y: F64Axis,
{
    let Pen {
        color,
        width,
        legend_px,
        dot_px,
    } = pen;
    let points: Vec<(f64, f64)> = points.into_iter().collect();
    chart
        .draw_series(LineSeries::new(points.clone(), color.stroke_width(width)))?
        .label(label)
        .legend(move |(x, y)| PathElement::new([(x, y), (x + legend_px, y)], color));
    if dot_px > 0 {
        let dot = |q| Circle::new(q, dot_px as i32, color.filled());
        chart.draw_series(points.into_iter().map(dot))?;
    }
    Ok(())
}

/// One curve of a figure: its points, how it is drawn, its legend label.
#[derive(Debug, Clone)]
pub struct Line {
    /// The points, `(x, y)`.
    pub points: Vec<(f64, f64)>,
    /// How it is drawn.
    pub pen: Pen,
    /// Its legend entry.
    pub label: String,
}

impl Line {
    /// The line through `points`, drawn with `pen`, labelled `label`.
    pub fn new(
        points: impl IntoIterator<Item = (f64, f64)>,
        pen: Pen,
        label: impl Into<String>,
    ) -> Line {
        Line {
            points: points.into_iter().collect(),
            pen,
            label: label.into(),
        }
    }
}

/// One panel of a [`time_panels`] figure: what its y axis shows, its range, its lines, where the legend
/// goes.
#[derive(Debug, Clone)]
pub struct TimePanel<'t> {
    /// Description of the y axis.
    pub y_desc: &'t str,
    /// Range of the y axis.
    pub y: (f64, f64),
    /// The curves, drawn in order.
    pub lines: Vec<Line>,
    /// Where the legend box goes.
    pub legend: SeriesLabelPosition,
}

/// Two panels against time `t` (s) stacked on `area`: `upper` over its first `split_px` px, `lower`
/// below (a run's joint angle above its tracking error).
///
/// # Errors
/// A plotters failure.
pub fn time_panels(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    split_px: u32,
    t: (f64, f64),
    upper: TimePanel<'_>,
    lower: TimePanel<'_>,
) -> Result<(), PlotError> {
    let (top, bottom) = area.split_vertically(split_px);
    for (area, panel) in [(&top, upper), (&bottom, lower)] {
        let axes = (t.0..t.1, panel.y.0..panel.y.1);
        let mut c = chart_on(area, PANEL, axes, ("time (s)", panel.y_desc))?;
        for line in panel.lines {
            curve(&mut c, line.points, line.pen, line.label)?;
        }
        legend_box(&mut c, panel.legend)?;
    }
    Ok(())
}

/// Draws the legend box of `chart` at `position`: white, 80 % opaque, with a black border.
///
/// # Errors
/// A plotters failure.
pub fn legend_box<'a, DB, X, Y>(
    chart: &mut Chart<'a, DB, X, Y>,
    position: SeriesLabelPosition,
) -> Result<(), DrawError<DB>>
where
    DB: DrawingBackend + 'a,
    X: F64Axis,
    Y: F64Axis,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
}

/// The range of the finite values of `vals`, widened by 5 % of its span on each side and by at least
/// `min_pad`; (0, 1) when no value is finite.
pub fn padded_range(vals: impl IntoIterator<Item = f64>, min_pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.into_iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(min_pad);
    (lo - pad, hi + pad)
}
