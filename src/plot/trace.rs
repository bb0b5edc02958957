//! The plot of a run's trace: tracking error of each joint against time, in encoder counts, above the
//! reference and measured motor angle of joint 1.

use plotters::prelude::*;

use super::chart::{padded_range, svg_document, time_panels, Line, Pen, TimePanel};
use super::error::PlotError;
use crate::runtime::account::trace::TraceRow;

const COLORS: [RGBColor; 3] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 60, 200),
    RGBColor(20, 140, 40),
];

/// Renders the trace as SVG text. `counts_per_rad` turns motor radians into encoder counts. An empty
/// trace (a run stopped before its first period: Ctrl-C at the start) is a page that says so, so that the
/// run's other outputs are still written (all or none).
///
/// # Errors
/// A plotters failure.
pub fn render(rows: &[TraceRow], counts_per_rad: f64, title: &str) -> Result<String, PlotError> {
    if rows.is_empty() {
        return svg_document((900, 200), |root| {
            root.draw(&Text::new(
                format!("{title}: no period ran, nothing to plot"),
                (20, 90),
                ("sans-serif", 16),
            ))?;
            Ok(())
        });
    }
    // At most ~4000 points per line: the SVG stays small whatever the run length.
    let stride = rows.len().div_ceil(4000).max(1);
    let pts: Vec<&TraceRow> = rows.iter().step_by(stride).collect();
    let t = |r: &TraceRow| r.sample_ns as f64 * 1e-9;
    let (t0, t1) = (t(pts[0]), t(pts[pts.len() - 1]).max(t(pts[0]) + 1e-9));
    let err = |r: &TraceRow, j: usize| (r.q_ref[j] - r.q_meas[j]) * counts_per_rad;
    let (elo, ehi) = padded_range(pts.iter().flat_map(|r| (0..3).map(|j| err(r, j))), 1.0);
    let q0 = pts[0].q_ref[0];
    let pos = |v: f64| (v - q0) * counts_per_rad;
    let (plo, phi) = padded_range(
        pts.iter().flat_map(|r| [pos(r.q_ref[0]), pos(r.q_meas[0])]),
        1.0,
    );
    let pen = |color, width| Pen {
        color,
        width,
        legend_px: 18,
        dot_px: 0,
    };
    let upper = TimePanel {
        y_desc: "joint 1 motor angle from home (counts)",
        y: (plo, phi),
        lines: vec![
            Line::new(
                pts.iter().map(|r| (t(r), pos(r.q_ref[0]))),
                pen(BLACK, 1),
                "reference",
            ),
            Line::new(
                pts.iter().map(|r| (t(r), pos(r.q_meas[0]))),
                pen(COLORS[0], 2),
                "measured",
            ),
        ],
        legend: SeriesLabelPosition::MiddleRight,
    };
    let errors = COLORS.iter().enumerate().map(|(j, color)| {
        let points = pts.iter().map(|r| (t(r), err(r, j)));
        Line::new(points, pen(*color, 1), format!("joint {}", j + 1))
    });
    let lower = TimePanel {
        y_desc: "tracking error (counts)",
        y: (elo, ehi),
        lines: errors.collect(),
        legend: SeriesLabelPosition::MiddleRight,
    };
    svg_document((1000, 700), |root| {
        let root = root.titled(title, ("sans-serif", 22))?;
        time_panels(&root, 300, (t0, t1), upper, lower)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_errors_of_three_joints_and_says_when_the_trace_is_empty() {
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
        let empty = render(&[], 1000.0, "empty").unwrap();
        assert!(
            empty.contains("<svg") && empty.contains("no period ran"),
            "{empty}"
        );
        assert!(!empty.contains("joint 3"));
    }
}
