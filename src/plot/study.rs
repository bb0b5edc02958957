//! The studies' SVGs: a section V panel (joint 1's reference and trajectory, the tracking error of each
//! feedforward label), XR_max and tracking error against the sampling time (log axis, the paper's points
//! marked), and the robustness curves.

use super::error::PlotError;

type Result<T> = std::result::Result<T, PlotError>;
use plotters::prelude::*;

use crate::plot::chart::{
    chart_on, curve, legend_box, padded_range, svg_document, time_panels, Chart, F64Axis, Line,
    Pen, TimePanel, PANEL,
};
use crate::study::lockstep::LoopRun;

const COLORS: [RGBColor; 6] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 60, 200),
    RGBColor(20, 140, 40),
    RGBColor(150, 60, 170),
    RGBColor(220, 130, 0),
    RGBColor(0, 150, 160),
];

fn color(i: usize) -> RGBColor {
    COLORS[i % COLORS.len()]
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    padded_range(vals, 1e-9)
}

/// A line of `width` px in `color`, with an 18 px legend line.
fn pen(color: RGBColor, width: u32) -> Pen {
    Pen {
        color,
        width,
        legend_px: 18,
        dot_px: 0,
    }
}

/// The studies' curve of a quantity against a parameter: 2 px, a 3 px dot at each point.
fn dotted(color: RGBColor) -> Pen {
    Pen {
        dot_px: 3,
        ..pen(color, 2)
    }
}

/// A section V panel: above, joint 1's reference and measured angle from home (counts), one measured line
/// per run; below, joint 1's tracking error (counts), one curve per run. `runs` are `(label, run)`.
///
/// # Errors
/// No run, an empty run, or a plotters failure.
pub fn panel_svg(title: &str, runs: &[(String, &LoopRun)], counts_per_rad: f64) -> Result<String> {
    if runs.is_empty() {
        return Err(PlotError::Nothing);
    }
    if runs.iter().any(|(_, r)| r.t_s.is_empty()) {
        return Err(PlotError::EmptyRun);
    }
    let stride = |r: &LoopRun| r.t_s.len().div_ceil(3000).max(1);
    let t1 = runs
        .iter()
        .map(|(_, r)| *r.t_s.last().unwrap_or(&0.0))
        .fold(1e-9, f64::max);
    let q0 = runs[0].1.q_ref[0][0];
    let pos = |v: f64| (v - q0) * counts_per_rad;
    let (plo, phi) = range(runs.iter().flat_map(|(_, r)| {
        r.q_ref
            .iter()
            .chain(&r.q_meas)
            .map(|q| pos(q[0]))
            .collect::<Vec<_>>()
    }));
    let (elo, ehi) = range(runs.iter().flat_map(|(_, r)| {
        r.q_ref
            .iter()
            .zip(&r.q_meas)
            .map(|(a, b)| (a[0] - b[0]) * counts_per_rad)
            .collect::<Vec<_>>()
    }));
    let r0 = runs[0].1;
    let reference = r0.t_s.iter().zip(&r0.q_ref).step_by(stride(r0));
    let reference = reference.map(|(t, q)| (*t, pos(q[0])));
    let mut angles = vec![Line::new(reference, pen(BLACK, 1), "reference")];
    let mut errors = Vec::new();
    for (i, (label, r)) in runs.iter().enumerate() {
        let measured = r.t_s.iter().zip(&r.q_meas).step_by(stride(r));
        let measured = measured.map(|(t, q)| (*t, pos(q[0])));
        angles.push(Line::new(measured, pen(color(i), 1), label.clone()));
        let rows = r.t_s.iter().zip(r.q_ref.iter().zip(&r.q_meas));
        let error = rows
            .step_by(stride(r))
            .map(|(t, (a, b))| (*t, (a[0] - b[0]) * counts_per_rad));
        errors.push(Line::new(error, pen(color(i), 2), label.clone()));
    }
    let upper = TimePanel {
        y_desc: "joint 1 from home (counts)",
        y: (plo, phi),
        lines: angles,
        legend: SeriesLabelPosition::LowerRight,
    };
    let lower = TimePanel {
        y_desc: "joint 1 tracking error (counts)",
        y: (elo, ehi),
        lines: errors,
        legend: SeriesLabelPosition::MiddleRight,
    };
    svg_document((1000, 700), |root| {
        let root = root.titled(title, ("sans-serif", 20))?;
        time_panels(&root, 300, (0.0, t1), upper, lower)
    })
}

/// One curve of a log-x plot: a label and its `(x, y)` points (None: no value there).
pub type Curve = (String, Vec<(f64, Option<f64>)>);

/// The points of `curve` that have a value and that `keep` accepts.
fn points(curve: &Curve, keep: impl Fn(f64) -> bool) -> Vec<(f64, f64)> {
    let (_, pts) = curve;
    pts.iter()
        .filter_map(|(x, y)| y.filter(|v| keep(*v)).map(|y| (*x, y)))
        .collect()
}

/// Draws each of `curves` as a dotted curve (the points `keep` accepts), in the colours in order, and
/// the legend box.
fn dotted_curves<'a, 'b: 'a, X, Y>(
    chart: &mut Chart<'a, SVGBackend<'b>, X, Y>,
    curves: &[Curve],
    keep: impl Fn(f64) -> bool,
) -> Result<()>
where
    X: F64Axis,
    Y: F64Axis,
{
    for (i, c) in curves.iter().enumerate() {
        curve(chart, points(c, &keep), dotted(color(i)), c.0.clone())?;
    }
    legend_box(chart, SeriesLabelPosition::MiddleRight)?;
    Ok(())
}

/// Two stacked log-x charts sharing the x axis: `upper` (with `marks` as big points, e.g. the paper's)
/// and `lower`. Points whose value is None are left out.
///
/// # Errors
/// Non-positive x values, nothing to plot, or a plotters failure.
#[allow(clippy::too_many_arguments)]
pub fn log_x_svg(
    title: &str,
    x_desc: &str,
    upper_desc: &str,
    upper: &[Curve],
    marks: &[(String, Vec<(f64, f64)>)],
    lower_desc: &str,
    lower: &[Curve],
    log_y_lower: bool,
) -> Result<String> {
    let xs: Vec<f64> = upper
        .iter()
        .chain(lower)
        .flat_map(|(_, p)| p.iter().map(|(x, _)| *x))
        .chain(marks.iter().flat_map(|(_, p)| p.iter().map(|(x, _)| *x)))
        .collect();
    if xs.is_empty() {
        return Err(PlotError::Nothing);
    }
    if !xs.iter().all(|x| *x > 0.0) {
        return Err(PlotError::LogAxis);
    }
    let (xlo, xhi) = xs
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    let (xlo, xhi) = (xlo / 1.3, xhi * 1.3);
    let vals = |cs: &[Curve]| -> Vec<f64> {
        cs.iter()
            .flat_map(|(_, p)| p.iter().filter_map(|(_, y)| *y))
            .collect()
    };
    let mut up = vals(upper);
    up.extend(marks.iter().flat_map(|(_, p)| p.iter().map(|(_, y)| *y)));
    let (ulo, uhi) = range(up.into_iter().chain([0.0]));
    let low = vals(lower);
    svg_document((1000, 760), |root| {
        let root = root.titled(title, ("sans-serif", 20))?;
        let (top, bottom) = root.split_vertically(370);
        let x_axis = || (xlo..xhi).log_scale();
        let mut c = chart_on(
            &top,
            PANEL,
            (x_axis(), ulo.max(0.0)..uhi),
            (x_desc, upper_desc),
        )?;
        for (i, c_i) in upper.iter().enumerate() {
            curve(
                &mut c,
                points(c_i, |_| true),
                dotted(color(i)),
                c_i.0.clone(),
            )?;
        }
        for (i, (label, pts)) in marks.iter().enumerate() {
            let col = if i == 0 { BLACK } else { color(i + 3) };
            c.draw_series(
                pts.iter()
                    .map(|&(x, y)| TriangleMarker::new((x, y), 8, col.filled())),
            )?
            .label(label.clone())
            .legend(move |(x, y)| TriangleMarker::new((x + 9, y), 6, col.filled()));
        }
        legend_box(&mut c, SeriesLabelPosition::MiddleRight)?;
        if low.is_empty() {
            return Ok(());
        }
        let descs = (x_desc, lower_desc);
        if log_y_lower {
            let lo = low
                .iter()
                .copied()
                .filter(|v| *v > 0.0)
                .fold(f64::INFINITY, f64::min);
            let hi = low.iter().copied().fold(0.0f64, f64::max);
            let lo = if lo.is_finite() { lo / 1.3 } else { 1.0 };
            let y_axis = (lo..(hi * 1.3).max(lo * 2.0)).log_scale();
            let mut ch = chart_on(&bottom, PANEL, (x_axis(), y_axis), descs)?;
            dotted_curves(&mut ch, lower, |v| v > 0.0)
        } else {
            let (llo, lhi) = range(low.iter().copied());
            let mut ch = chart_on(&bottom, PANEL, (x_axis(), llo..lhi), descs)?;
            dotted_curves(&mut ch, lower, |_| true)
        }
    })
}

/// A linear-x chart of curves (robustness: error against payload or inertia).
///
/// # Errors
/// Nothing to plot, or a plotters failure.
pub fn lines_svg(title: &str, x_desc: &str, y_desc: &str, curves: &[Curve]) -> Result<String> {
    let xs: Vec<f64> = curves
        .iter()
        .flat_map(|(_, p)| p.iter().map(|(x, _)| *x))
        .collect();
    if xs.is_empty() {
        return Err(PlotError::Nothing);
    }
    let (xlo, xhi) = range(xs.into_iter());
    let (ylo, yhi) = range(
        curves
            .iter()
            .flat_map(|(_, p)| p.iter().filter_map(|(_, y)| *y))
            .chain([0.0]),
    );
    svg_document((900, 520), |root| {
        let root = root.titled(title, ("sans-serif", 20))?;
        let axes = (xlo..xhi, ylo.max(0.0)..yhi);
        let mut c = chart_on(&root, PANEL, axes, (x_desc, y_desc))?;
        dotted_curves(&mut c, curves, |_| true)
    })
}
