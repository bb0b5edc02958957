//! Files of `bench min-ts --out DIR`: the probes and noise curves as CSV, and one SVG per policy of the
//! miss ratio against the sampling time, with the noise floor drawn beside the loops. Files are written
//! atomically (temporary file, then rename).

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

use super::min_ts::MinTsReport;
use crate::runtime::Policy;

/// Miss ratios of 0 are drawn at this floor of the log axis.
pub const RATIO_FLOOR: f64 = 1e-7;

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    Ok(crate::report::write_atomic(path, text.as_bytes())?)
}

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("drawing the SVG: {e}")
}

/// The probes as CSV text: one row per probe.
pub fn probes_csv(r: &MinTsReport) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "placement",
        "policy",
        "link",
        "ts_s",
        "cycles",
        "full_run",
        "miss_ratio",
        "pass",
    ])?;
    for x in &r.results {
        for p in &x.probes {
            w.write_record([
                x.placement.clone(),
                x.policy.to_string(),
                x.link.to_string(),
                format!("{:.4e}", p.ts_ns as f64 * 1e-9),
                p.cycles.to_string(),
                p.full.to_string(),
                format!("{:.4e}", p.miss_ratio),
                p.pass.to_string(),
            ])?;
        }
    }
    Ok(String::from_utf8(
        w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?,
    )?)
}

/// The noise-model curves as CSV text: `ts_s` then one column per curve.
pub fn noise_csv(r: &MinTsReport) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut head = vec!["ts_s".to_string()];
    head.extend(r.noise_curves.iter().map(|c| c.label.clone()));
    w.write_record(&head)?;
    if let Some(first) = r.noise_curves.first() {
        for (i, (ts, _)) in first.points.iter().enumerate() {
            let mut row = vec![format!("{ts:.4e}")];
            row.extend(
                r.noise_curves
                    .iter()
                    .map(|c| format!("{:.4e}", c.points[i].1)),
            );
            w.write_record(&row)?;
        }
    }
    Ok(String::from_utf8(
        w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?,
    )?)
}

/// The recorded gaps longer than [`super::noise::GAP_KEEP_NS`] as CSV text: core, start (ns since the
/// recording began), length (ns).
pub fn gaps_csv(r: &MinTsReport) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(["core", "at_ns", "len_ns"])?;
    for c in &r.noise.cores {
        let core = c.core.map_or("?".to_string(), |v| v.to_string());
        for g in &c.gaps {
            w.write_record([core.clone(), g.at_ns.to_string(), g.len_ns.to_string()])?;
        }
    }
    Ok(String::from_utf8(
        w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?,
    )?)
}

/// The points of a noise curve with `Ts` in `[x0, x1]`, miss ratios floored at [`RATIO_FLOOR`] (log axis).
fn floored_within(points: &[(f64, f64)], x0: f64, x1: f64) -> Vec<(f64, f64)> {
    points
        .iter()
        .filter(|p| p.0 >= x0 && p.0 <= x1)
        .map(|&(t, m)| (t, m.max(RATIO_FLOOR)))
        .collect()
}

/// The SVG of one policy: each configuration's probes (miss ratio against `Ts`, zero at the floor) as a
/// line with markers, and the noise-model curves as thin grey (no work) or coloured (each configuration's
/// work) lines without markers.
pub fn policy_svg(r: &MinTsReport, policy: Policy) -> Result<String> {
    let results: Vec<_> = r.results.iter().filter(|x| x.policy == policy).collect();
    let mut ts_lo = f64::INFINITY;
    let mut ts_hi: f64 = 0.0;
    for x in &results {
        for p in &x.probes {
            ts_lo = ts_lo.min(p.ts_ns as f64 * 1e-9);
            ts_hi = ts_hi.max(p.ts_ns as f64 * 1e-9);
        }
    }
    if !ts_lo.is_finite() {
        ts_lo = 1e-6;
        ts_hi = 1e-4;
    }
    let (x0, x1) = (ts_lo / 1.5, ts_hi * 1.5);
    // the lowest non-zero ratio drawn (probes, threshold), a decade below, but not under the floor
    let lowest = results
        .iter()
        .flat_map(|x| x.probes.iter().map(|p| p.miss_ratio))
        .chain(std::iter::once(r.settings.miss_ratio))
        .filter(|m| *m > 0.0)
        .fold(1.0f64, f64::min);
    let zero_seen = results
        .iter()
        .flat_map(|x| x.probes.iter())
        .any(|p| p.miss_ratio == 0.0);
    let y0 = if zero_seen {
        RATIO_FLOOR / 2.0
    } else {
        (lowest / 10.0).max(RATIO_FLOOR / 2.0)
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (860, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "deadline-miss ratio against sampling time ({policy}); threshold {:.0e}",
                    r.settings.miss_ratio
                ),
                ("sans-serif", 17),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..1.5f64).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("sampling time Ts (s)")
            .y_desc("miss ratio (0 drawn at 1e-7)")
            .x_label_formatter(&|v| format!("{:.1e}", v))
            .y_label_formatter(&|v| format!("{:.0e}", v))
            .draw()
            .map_err(err)?;
        let thr = r.settings.miss_ratio;
        chart
            .draw_series(LineSeries::new([(x0, thr), (x1, thr)], BLACK.mix(0.4)))
            .map_err(err)?
            .label("threshold")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.mix(0.4)));
        for (i, x) in results.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            let mut pts: Vec<(f64, f64)> = x
                .probes
                .iter()
                .map(|p| (p.ts_ns as f64 * 1e-9, p.miss_ratio.max(RATIO_FLOOR)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let label = format!(
                "{} {}: {}",
                x.placement,
                x.link,
                x.min_ts_s
                    .map_or("none".into(), |t| format!("{:.2} us", t * 1e6))
            );
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(err)?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(err)?;
            if let Some(curve) = r
                .noise_curves
                .iter()
                .find(|c| c.label == format!("noise model, {} {} work", x.placement, x.policy))
            {
                if x.link.is_baseline() {
                    let pts = floored_within(&curve.points, x0, x1);
                    chart
                        .draw_series(LineSeries::new(pts, color.mix(0.5).stroke_width(1)))
                        .map_err(err)?
                        .label(format!(
                            "noise alone, {} work {} ns",
                            x.placement, curve.work_ns
                        ))
                        .legend(move |(x, y)| {
                            PathElement::new([(x, y), (x + 16, y)], color.mix(0.5))
                        });
                }
            }
        }
        if let Some(c) = r.noise_curves.first() {
            let pts = floored_within(&c.points, x0, x1);
            chart
                .draw_series(LineSeries::new(
                    pts,
                    RGBColor(120, 120, 120).stroke_width(1),
                ))
                .map_err(err)?
                .label("noise floor alone, no work")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RGBColor(120, 120, 120)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 11))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Writes `probes.csv`, `noise.csv` and `bench-min-ts-<policy>.svg` for each policy present into `dir`
/// (created if missing). Returns the paths written.
///
/// # Errors
/// The folder or a file cannot be written, or a chart cannot be laid out.
pub fn write_outputs(r: &MinTsReport, dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut out = Vec::new();
    let p = dir.join("probes.csv");
    write_atomic(&p, &probes_csv(r)?)?;
    out.push(p);
    let p = dir.join("noise.csv");
    write_atomic(&p, &noise_csv(r)?)?;
    out.push(p);
    let p = dir.join("noise-gaps.csv");
    write_atomic(&p, &gaps_csv(r)?)?;
    out.push(p);
    for policy in [Policy::Chained, Policy::Pipelined] {
        if r.results.iter().any(|x| x.policy == policy) {
            let p = dir.join(format!("bench-min-ts-{policy}.svg"));
            write_atomic(&p, &policy_svg(r, policy)?)?;
            out.push(p);
        }
    }
    Ok(out)
}
