//! Fig. 6 (a)-(d) as SVG plots (plotters, SVG backend).
//!
//! - (a) `fig6a_step_trajectories.svg`: joint trajectories under the step disturbance, with the reference;
//! - (b) `fig6b_step_errors.svg`: tracking errors under the step disturbance;
//! - (c) `fig6c_sine_trajectories.svg`, (d) `fig6d_sine_errors.svg`: the same under the sinusoid.
//!
//! Scheme 1 (P-PI) is red, scheme 2 (P-P-PI) blue; solid lines without feedforward, dashed with it; the
//! reference is a thin black dashed line, as in the paper.

use super::error::PlotError;
use crate::joint::output::OutputSet;
use crate::joint::{DisturbanceKind, RunResult};
use deltaloop_nodes::design::Scheme;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// What a figure shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Panel {
    /// Joint angle against time, rad.
    Trajectories,
    /// Tracking error against time, mrad.
    Errors,
}

/// File name of a Fig. 6 panel.
pub fn file_name(disturbance: DisturbanceKind, panel: Panel) -> &'static str {
    match (disturbance, panel) {
        (DisturbanceKind::Step, Panel::Trajectories) => "fig6a_step_trajectories.svg",
        (DisturbanceKind::Step, Panel::Errors) => "fig6b_step_errors.svg",
        (DisturbanceKind::Sine, Panel::Trajectories) => "fig6c_sine_trajectories.svg",
        (DisturbanceKind::Sine, Panel::Errors) => "fig6d_sine_errors.svg",
    }
}

fn caption(disturbance: DisturbanceKind, panel: Panel) -> &'static str {
    match (disturbance, panel) {
        (DisturbanceKind::Step, Panel::Trajectories) => {
            "Fig. 6(a) joint trajectories, step disturbance torque"
        }
        (DisturbanceKind::Step, Panel::Errors) => {
            "Fig. 6(b) tracking errors, step disturbance torque"
        }
        (DisturbanceKind::Sine, Panel::Trajectories) => {
            "Fig. 6(c) joint trajectories, sinusoidal disturbance torque"
        }
        (DisturbanceKind::Sine, Panel::Errors) => {
            "Fig. 6(d) tracking errors, sinusoidal disturbance torque"
        }
    }
}

/// Renders one panel from the runs of `disturbance` among `runs` to SVG text.
///
/// # Errors
/// If no run has that disturbance, or plotters fails.
pub fn render(
    runs: &[RunResult],
    disturbance: DisturbanceKind,
    panel: Panel,
) -> Result<String, PlotError> {
    let selected: Vec<&RunResult> = runs
        .iter()
        .filter(|r| r.spec.disturbance == disturbance)
        .collect();
    let first = selected
        .first()
        .ok_or(PlotError::NoRun(disturbance.key()))?;
    let scale = match panel {
        Panel::Trajectories => 1.0,
        Panel::Errors => 1e3,
    };
    let value = |r: &RunResult, k: usize| match panel {
        Panel::Trajectories => r.history.position_rad[k],
        Panel::Errors => r.history.error_rad[k] * scale,
    };
    let t_end = first.history.t_s.last().copied().unwrap_or(1.0).max(1e-6);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &selected {
        for k in 0..r.history.t_s.len() {
            let v = value(r, k);
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if panel == Panel::Trajectories {
            for &v in &r.history.reference_rad {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (-1.0, 1.0);
    }
    let pad = 0.08 * (hi - lo).max(1e-9);
    let (lo, hi) = (lo - pad, hi + pad);

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(PlotError::Panel)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(caption(disturbance, panel), ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(PlotError::Panel)?;
        chart
            .configure_mesh()
            .x_desc("time t (s)")
            .y_desc(match panel {
                Panel::Trajectories => "joint (motor) angle q (rad)",
                Panel::Errors => "tracking error q_d - q (mrad)",
            })
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .draw()
            .map_err(PlotError::Panel)?;
        if panel == Panel::Trajectories {
            let h = &first.history;
            chart
                .draw_series(DashedLineSeries::new(
                    h.t_s.iter().copied().zip(h.reference_rad.iter().copied()),
                    6,
                    4,
                    BLACK.stroke_width(1),
                ))
                .map_err(PlotError::Panel)?
                .label("reference q_d")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK));
        }
        for r in &selected {
            let color = match r.spec.scheme {
                Scheme::Ppi => RED,
                Scheme::Pppi => BLUE,
                Scheme::Pid => BLACK,
            };
            let style = color.stroke_width(2);
            let points: Vec<(f64, f64)> = (0..r.history.t_s.len())
                .map(|k| (r.history.t_s[k], value(r, k)))
                .filter(|p| p.1.is_finite())
                .collect();
            let label = format!(
                "{}{}",
                r.spec.scheme.label(),
                if r.spec.feedforward {
                    " + feedforward"
                } else {
                    ""
                }
            );
            let anno = if r.spec.feedforward {
                chart
                    .draw_series(DashedLineSeries::new(points, 10, 5, style))
                    .map_err(PlotError::Panel)?
            } else {
                chart
                    .draw_series(LineSeries::new(points, style))
                    .map_err(PlotError::Panel)?
            };
            let dashed = r.spec.feedforward;
            anno.label(label).legend(move |(x, y)| {
                if dashed {
                    PathElement::new(vec![(x, y), (x + 10, y)], style)
                } else {
                    PathElement::new(vec![(x, y), (x + 24, y)], style)
                }
            });
        }
        chart
            .configure_series_labels()
            .position(match panel {
                Panel::Trajectories => SeriesLabelPosition::LowerRight,
                Panel::Errors => SeriesLabelPosition::UpperRight,
            })
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(PlotError::Panel)?;
        root.present().map_err(PlotError::Panel)?;
    }
    Ok(svg)
}

/// Stages every Fig. 6 panel for which `runs` has data into `set` (written when the set is committed);
/// returns the paths.
///
/// # Errors
/// Rendering or I/O errors, with the file concerned.
pub fn write_figures(
    set: &mut OutputSet,
    dir: &Path,
    runs: &[RunResult],
) -> Result<Vec<PathBuf>, PlotError> {
    let mut paths = Vec::new();
    for disturbance in [DisturbanceKind::Step, DisturbanceKind::Sine] {
        if !runs.iter().any(|r| r.spec.disturbance == disturbance) {
            continue;
        }
        for panel in [Panel::Trajectories, Panel::Errors] {
            let path = dir.join(file_name(disturbance, panel));
            let svg = render(runs, disturbance, panel).map_err(|e| PlotError::Rendering {
                path: path.clone(),
                source: Box::new(e),
            })?;
            set.add(&path, svg.as_bytes())?;
            paths.push(path);
        }
    }
    Ok(paths)
}
