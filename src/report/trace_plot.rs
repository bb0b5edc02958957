//! The plot of a run's trace: tracking error of each joint against time, in encoder counts, above the
//! reference and measured motor angle of joint 1.

use plotters::prelude::*;

use crate::runtime::trace::TraceRow;

const COLORS: [RGBColor; 3] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 60, 200),
    RGBColor(20, 140, 40),
];

/// Renders the trace as SVG text. `counts_per_rad` turns motor radians into encoder counts.
///
/// # Errors
/// An empty trace, or a plotters failure.
pub fn render(rows: &[TraceRow], counts_per_rad: f64, title: &str) -> anyhow::Result<String> {
    anyhow::ensure!(!rows.is_empty(), "the trace is empty: nothing to plot");
    // At most ~4000 points per line: the SVG stays small whatever the run length.
    let stride = rows.len().div_ceil(4000).max(1);
    let pts: Vec<&TraceRow> = rows.iter().step_by(stride).collect();
    let t = |r: &TraceRow| r.sample_ns as f64 * 1e-9;
    let (t0, t1) = (t(pts[0]), t(pts[pts.len() - 1]).max(t(pts[0]) + 1e-9));
    let err = |r: &TraceRow, j: usize| (r.q_ref[j] - r.q_meas[j]) * counts_per_rad;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &pts {
        for j in 0..3 {
            let e = err(r, j);
            if e.is_finite() {
                lo = lo.min(e);
                hi = hi.max(e);
            }
        }
    }
    let pad = ((hi - lo) * 0.05).max(1.0);
    let q0 = pts[0].q_ref[0];
    let pos = |v: f64| (v - q0) * counts_per_rad;
    let (mut plo, mut phi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &pts {
        for v in [pos(r.q_ref[0]), pos(r.q_meas[0])] {
            if v.is_finite() {
                plo = plo.min(v);
                phi = phi.max(v);
            }
        }
    }
    let ppad = ((phi - plo) * 0.05).max(1.0);

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 700)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 22))?;
        let (top, bottom) = root.split_vertically(300);
        let mut c = ChartBuilder::on(&top)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, (plo - ppad)..(phi + ppad))?;
        c.configure_mesh()
            .x_desc("time (s)")
            .y_desc("joint 1 motor angle from home (counts)")
            .draw()?;
        c.draw_series(LineSeries::new(
            pts.iter().map(|r| (t(r), pos(r.q_ref[0]))),
            BLACK.stroke_width(1),
        ))?
        .label("reference")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], BLACK));
        c.draw_series(LineSeries::new(
            pts.iter().map(|r| (t(r), pos(r.q_meas[0]))),
            COLORS[0].stroke_width(2),
        ))?
        .label("measured")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], COLORS[0]));
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;

        let mut c = ChartBuilder::on(&bottom)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))?;
        c.configure_mesh()
            .x_desc("time (s)")
            .y_desc("tracking error (counts)")
            .draw()?;
        for (j, color) in COLORS.iter().enumerate() {
            c.draw_series(LineSeries::new(
                pts.iter().map(|r| (t(r), err(r, j))),
                color.stroke_width(1),
            ))?
            .label(format!("joint {}", j + 1))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], *color));
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_errors_of_three_joints_and_refuses_an_empty_trace() {
        let rows: Vec<TraceRow> = (0..100)
            .map(|k| TraceRow {
                period: k,
                sample_ns: k * 1000,
                q_ref: [k as f64 * 0.01; 3],
                q_meas: [k as f64 * 0.009; 3],
                u_v: [0.0; 3],
            })
            .collect();
        let svg = render(&rows, 1000.0, "test").unwrap();
        assert!(
            svg.contains("<svg")
                && svg.contains("joint 3")
                && svg.contains("tracking error (counts)")
        );
        assert!(render(&[], 1000.0, "empty").is_err());
    }
}
