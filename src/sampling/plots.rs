//! The studies' SVGs: a section V panel (joint 1's reference and trajectory, the tracking error of each
//! feedforward label), XR_max and tracking error against the sampling time (log axis, the paper's points
//! marked), and the robustness curves.

use anyhow::{ensure, Result};
use plotters::prelude::*;

use super::lockstep::LoopRun;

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
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// A section V panel: above, joint 1's reference and measured angle from home (counts), one measured line
/// per run; below, joint 1's tracking error (counts), one curve per run. `runs` are `(label, run)`.
///
/// # Errors
/// No run, an empty run, or a plotters failure.
pub fn panel_svg(title: &str, runs: &[(String, &LoopRun)], counts_per_rad: f64) -> Result<String> {
    ensure!(!runs.is_empty(), "nothing to plot");
    ensure!(
        runs.iter().all(|(_, r)| !r.t_s.is_empty()),
        "a run is empty"
    );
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
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 700)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 20))?;
        let (top, bottom) = root.split_vertically(300);
        let mut c = ChartBuilder::on(&top)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t1, plo..phi)?;
        c.configure_mesh()
            .x_desc("time (s)")
            .y_desc("joint 1 from home (counts)")
            .draw()?;
        let r0 = runs[0].1;
        c.draw_series(LineSeries::new(
            r0.t_s
                .iter()
                .zip(&r0.q_ref)
                .step_by(stride(r0))
                .map(|(t, q)| (*t, pos(q[0]))),
            BLACK.stroke_width(1),
        ))?
        .label("reference")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], BLACK));
        for (i, (label, r)) in runs.iter().enumerate() {
            let col = color(i);
            c.draw_series(LineSeries::new(
                r.t_s
                    .iter()
                    .zip(&r.q_meas)
                    .step_by(stride(r))
                    .map(|(t, q)| (*t, pos(q[0]))),
                col.stroke_width(1),
            ))?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col));
        }
        c.configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        let mut c = ChartBuilder::on(&bottom)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t1, elo..ehi)?;
        c.configure_mesh()
            .x_desc("time (s)")
            .y_desc("joint 1 tracking error (counts)")
            .draw()?;
        for (i, (label, r)) in runs.iter().enumerate() {
            let col = color(i);
            c.draw_series(LineSeries::new(
                r.t_s
                    .iter()
                    .zip(r.q_ref.iter().zip(&r.q_meas))
                    .step_by(stride(r))
                    .map(|(t, (a, b))| (*t, (a[0] - b[0]) * counts_per_rad)),
                col.stroke_width(2),
            ))?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col));
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
    }
    Ok(svg)
}

/// One curve of a log-x plot: a label and its `(x, y)` points (None: no value there).
pub type Curve = (String, Vec<(f64, Option<f64>)>);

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
    ensure!(!xs.is_empty(), "nothing to plot");
    ensure!(xs.iter().all(|x| *x > 0.0), "log axis: x must be > 0");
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
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 760)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 20))?;
        let (top, bottom) = root.split_vertically(370);
        let mut c = ChartBuilder::on(&top)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d((xlo..xhi).log_scale(), ulo.max(0.0)..uhi)?;
        c.configure_mesh()
            .x_desc(x_desc)
            .y_desc(upper_desc)
            .draw()?;
        for (i, (label, pts)) in upper.iter().enumerate() {
            let col = color(i);
            let p: Vec<(f64, f64)> = pts.iter().filter_map(|(x, y)| y.map(|y| (*x, y))).collect();
            c.draw_series(LineSeries::new(p.clone(), col.stroke_width(2)))?
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col));
            c.draw_series(p.into_iter().map(|q| Circle::new(q, 3, col.filled())))?;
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
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        if !low.is_empty() {
            let (llo, lhi) = range(low.iter().copied());
            let mut builder = ChartBuilder::on(&bottom);
            let c = builder
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(70);
            if log_y_lower {
                let lo = low
                    .iter()
                    .copied()
                    .filter(|v| *v > 0.0)
                    .fold(f64::INFINITY, f64::min);
                let hi = low.iter().copied().fold(0.0f64, f64::max);
                let lo = if lo.is_finite() { lo / 1.3 } else { 1.0 };
                let mut ch = c.build_cartesian_2d(
                    (xlo..xhi).log_scale(),
                    (lo..(hi * 1.3).max(lo * 2.0)).log_scale(),
                )?;
                ch.configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(lower_desc)
                    .draw()?;
                for (i, (label, pts)) in lower.iter().enumerate() {
                    let col = color(i);
                    let p: Vec<(f64, f64)> = pts
                        .iter()
                        .filter_map(|(x, y)| y.filter(|v| *v > 0.0).map(|y| (*x, y)))
                        .collect();
                    ch.draw_series(LineSeries::new(p.clone(), col.stroke_width(2)))?
                        .label(label.clone())
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col));
                    ch.draw_series(p.into_iter().map(|q| Circle::new(q, 3, col.filled())))?;
                }
                ch.configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()?;
            } else {
                let mut ch = c.build_cartesian_2d((xlo..xhi).log_scale(), llo..lhi)?;
                ch.configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(lower_desc)
                    .draw()?;
                for (i, (label, pts)) in lower.iter().enumerate() {
                    let col = color(i);
                    let p: Vec<(f64, f64)> =
                        pts.iter().filter_map(|(x, y)| y.map(|y| (*x, y))).collect();
                    ch.draw_series(LineSeries::new(p.clone(), col.stroke_width(2)))?
                        .label(label.clone())
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col));
                    ch.draw_series(p.into_iter().map(|q| Circle::new(q, 3, col.filled())))?;
                }
                ch.configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()?;
            }
        }
        root.present()?;
    }
    Ok(svg)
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
    ensure!(!xs.is_empty(), "nothing to plot");
    let (xlo, xhi) = range(xs.into_iter());
    let (ylo, yhi) = range(
        curves
            .iter()
            .flat_map(|(_, p)| p.iter().filter_map(|(_, y)| *y))
            .chain([0.0]),
    );
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 520)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 20))?;
        let mut c = ChartBuilder::on(&root)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(xlo..xhi, ylo.max(0.0)..yhi)?;
        c.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw()?;
        for (i, (label, pts)) in curves.iter().enumerate() {
            let col = color(i);
            let p: Vec<(f64, f64)> = pts.iter().filter_map(|(x, y)| y.map(|y| (*x, y))).collect();
            c.draw_series(LineSeries::new(p.clone(), col.stroke_width(2)))?
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col));
            c.draw_series(p.into_iter().map(|q| Circle::new(q, 3, col.filled())))?;
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
    }
    Ok(svg)
}
