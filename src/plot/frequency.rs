//! The three panels of the paper's Fig. 5 as SVG: (a) Nichols plot of the open loop, (b) closed-loop Bode
//! magnitude, (c) closed-loop Bode phase, each with one curve per configuration (with and without the
//! filter). Files are written atomically (temporary file in the same folder, then rename).

use plotters::prelude::*;

use crate::plot::chart::{chart_on, curve, legend_box, svg_document, Chart, F64Axis, Frame, Pen};
use crate::plot::error::PlotError;

/// One curve: a label and its points.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend text.
    pub label: String,
    /// Abscissae.
    pub x: Vec<f64>,
    /// Ordinates.
    pub y: Vec<f64>,
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

fn range(curves: &[Curve], pick: impl Fn(&Curve) -> &Vec<f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in curves {
        for v in pick(c).iter().filter(|v| v.is_finite()) {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
    }
    if !lo.is_finite() || !hi.is_finite() || hi <= lo {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    (lo - pad * span, hi + pad * span)
}

/// The frame of a Fig. 5 panel: the title as its caption (18 px), 40 px for the x labels, 56 px for the
/// y labels.
fn frame(title: &str) -> Frame<'_> {
    Frame {
        caption: Some((title, 18)),
        x_label_px: 40,
        y_label_px: 56,
    }
}

/// Draws every curve, 2 px wide, in the colours in order.
fn curves_on<'a, 'b: 'a, X, Y>(
    chart: &mut Chart<'a, SVGBackend<'b>, X, Y>,
    curves: &[Curve],
) -> Result<(), PlotError>
where
    X: F64Axis,
    Y: F64Axis,
{
    for (i, c) in curves.iter().enumerate() {
        let pen = Pen {
            color: COLORS[i % COLORS.len()],
            width: 2,
            legend_px: 20,
            dot_px: 0,
        };
        curve(
            chart,
            c.x.iter().copied().zip(c.y.iter().copied()),
            pen,
            c.label.clone(),
        )?;
    }
    Ok(())
}

/// An SVG document of `size` drawn by `draw`; a failure says it was the drawing.
fn document(
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, plotters::coord::Shift>) -> Result<(), PlotError>,
) -> Result<String, PlotError> {
    svg_document(size, draw).map_err(|e| PlotError::Svg(Box::new(e)))
}

/// A Nichols plot (open-loop gain in dB against phase in degrees) as SVG text; the critical point
/// (-180°, 0 dB) is marked.
///
/// # Errors
/// When plotters fails to lay out the chart.
pub fn nichols_svg(title: &str, curves: &[Curve]) -> Result<String, PlotError> {
    document((720, 540), |root| {
        let (x0, x1) = range(curves, |c| &c.x, 0.03);
        let (y0, y1) = range(curves, |c| &c.y, 0.05);
        let (x0, x1) = (x0.min(-190.0), x1.max(-170.0));
        let descs = ("open-loop phase (deg)", "open-loop gain (dB)");
        let mut chart = chart_on(root, frame(title), (x0..x1, y0..y1), descs)?;
        curves_on(&mut chart, curves)?;
        chart
            .draw_series(std::iter::once(Cross::new(
                (-180.0, 0.0),
                6,
                BLACK.stroke_width(2),
            )))?
            .label("critical point (-180°, 0 dB)")
            .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK));
        legend_box(&mut chart, SeriesLabelPosition::MiddleRight)?;
        Ok(())
    })
}

/// A Bode panel (a quantity against frequency on a log axis, rad/s) as SVG text; every curve's `x` is
/// the frequency (rad/s, > 0).
///
/// # Errors
/// When plotters fails to lay out the chart.
pub fn bode_svg(title: &str, y_desc: &str, curves: &[Curve]) -> Result<String, PlotError> {
    document((720, 480), |root| {
        let (x0, x1) = range(curves, |c| &c.x, 0.0);
        let (y0, y1) = range(curves, |c| &c.y, 0.05);
        let axes = ((x0.max(1e-9)..x1).log_scale(), y0..y1);
        let mut chart = chart_on(root, frame(title), axes, ("frequency (rad/s)", y_desc))?;
        curves_on(&mut chart, curves)?;
        legend_box(&mut chart, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    })
}
