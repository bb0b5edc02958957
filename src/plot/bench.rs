//! Files of `bench min-ts --out DIR`: the probes and noise curves as CSV, and one SVG per policy of the
//! miss ratio against the sampling time, one panel per configuration, split by cause. Files are written
//! atomically (temporary file, then rename).

use std::path::Path;

use plotters::prelude::*;

use super::error::{csv_text, PlotError, SvgDrawError};

use crate::bench::min_ts::MinTsReport;
use crate::runtime::Policy;

/// Miss ratios of 0 are drawn at this floor of the log axis.
pub const RATIO_FLOOR: f64 = 1e-7;

type Result<T> = std::result::Result<T, PlotError>;

fn err(e: SvgDrawError) -> PlotError {
    PlotError::Svg(Box::new(PlotError::Draw(e)))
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
        "own",
        "os",
        "host",
        "unexplained",
        "isolation",
    ])?;
    for x in &r.results {
        for (p, c) in x.probes.iter().zip(&x.probe_causes) {
            w.write_record([
                x.placement.clone(),
                x.policy.to_string(),
                x.link.to_string(),
                format!("{:.4e}", p.ts_ns as f64 * 1e-9),
                p.cycles.to_string(),
                p.full.to_string(),
                format!("{:.4e}", p.miss_ratio),
                p.pass.to_string(),
                c.own.to_string(),
                c.os.to_string(),
                c.host.to_string(),
                c.unexplained.to_string(),
                x.isolation.to_string(),
            ])?;
        }
    }
    csv_text(w)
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
    csv_text(w)
}

/// The recorded gaps longer than [`crate::bench::noise::GAP_KEEP_NS`] as CSV text: core, start (ns since the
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
    csv_text(w)
}

/// One configuration's points: (Ts s, miss ratio of all causes, own, os, host + unexplained), from the
/// probes of both searches, sorted by Ts (a Ts probed twice keeps the longer run).
fn cause_points(x: &crate::bench::min_ts::MinTsResult) -> Vec<(f64, [f64; 4])> {
    let mut pts: Vec<(f64, u64, [f64; 4])> = Vec::new();
    let split = |ratio: f64, c: &crate::runtime::account::causes::MissesByCause| {
        let total = c.total();
        let part = |n: u64| {
            if total > 0 {
                ratio * n as f64 / total as f64
            } else {
                0.0
            }
        };
        [ratio, part(c.own), part(c.os), part(c.host + c.unexplained)]
    };
    for (p, c) in x.probes.iter().zip(&x.probe_causes) {
        pts.push((p.ts_ns as f64 * 1e-9, p.cycles, split(p.miss_ratio, c)));
    }
    for (p, (ratio, c)) in x.loop_bound_probes.iter().zip(&x.loop_bound_probe_causes) {
        pts.push((p.ts_ns as f64 * 1e-9, p.cycles, split(*ratio, c)));
    }
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
    pts.dedup_by(|a, b| a.0 == b.0);
    pts.into_iter().map(|(t, _, v)| (t, v)).collect()
}

/// What each line of a panel shows.
const SERIES: [(&str, RGBColor); 4] = [
    ("all causes", RGBColor(0, 0, 0)),
    ("own (the loop)", RGBColor(214, 39, 40)),
    ("os (switch, fault)", RGBColor(31, 119, 180)),
    ("host / unexplained", RGBColor(255, 127, 14)),
];

/// The SVG of one policy: one panel per configuration, its miss ratio against `Ts` split by cause (all
/// causes, own, os, host), the threshold as a dashed line, the raw answer (`min_ts_s`) and the loop-bound
/// answer (`loop_bound_min_ts_s`) as vertical lines; the axes span the data (ratios of 0 sit on the
/// bottom edge, marked), and the legend sits beside the panels, never over the data.
pub fn policy_svg(r: &MinTsReport, policy: Policy) -> Result<String> {
    let results: Vec<_> = r.results.iter().filter(|x| x.policy == policy).collect();
    let n = results.len().max(1);
    let cols = n.min(2);
    let rows = n.div_ceil(cols);
    let (w, h) = (1000u32, (300 * rows as u32).max(320) + 40);
    let thr = r.settings.miss_ratio;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root
            .titled(
                &format!("deadline-miss ratio against sampling time by cause ({policy})"),
                ("sans-serif", 18),
            )
            .map_err(err)?;
        let (plots, legend) = root.split_horizontally(w - 210);
        let panels = plots.split_evenly((rows, cols));
        for (x, area) in results.iter().zip(panels.iter()) {
            let pts = cause_points(x);
            let ts: Vec<f64> = pts.iter().map(|p| p.0).collect();
            let lo_t = ts.iter().copied().fold(f64::INFINITY, f64::min);
            let hi_t = ts.iter().copied().fold(0.0f64, f64::max);
            let (lo_t, hi_t) = if lo_t.is_finite() {
                (lo_t, hi_t)
            } else {
                (1e-6, 1e-4)
            };
            let (x0, x1) = (lo_t / 1.3, hi_t * 1.3);
            let lowest = pts
                .iter()
                .flat_map(|p| p.1)
                .chain(std::iter::once(thr))
                .filter(|v| *v > 0.0)
                .fold(1.0f64, f64::min);
            let highest = pts
                .iter()
                .map(|p| p.1[0])
                .chain(std::iter::once(thr))
                .fold(0.0f64, f64::max);
            let y0 = (lowest / 3.0).max(RATIO_FLOOR);
            let y1 = (highest * 2.0).min(1.5).max(y0 * 10.0);
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!(
                        "{} {}{}: raw {}, loop-bound {}",
                        x.placement,
                        x.link,
                        match x.isolation {
                            crate::runtime::Isolation::Process => " process",
                            crate::runtime::Isolation::Thread => "",
                        },
                        x.min_ts_s
                            .map_or("none".into(), |t| format!("{:.2} us", t * 1e6)),
                        x.loop_bound_min_ts_s
                            .map_or("none".into(), |t| format!("{:.2} us", t * 1e6))
                    ),
                    ("sans-serif", 13),
                )
                .margin(8)
                .x_label_area_size(34)
                .y_label_area_size(52)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("Ts (s)")
                .y_desc("miss ratio")
                .x_labels(5)
                .y_labels(6)
                .light_line_style(RGBColor(235, 235, 235))
                .x_label_formatter(&|v| format!("{:.0e}", v))
                .y_label_formatter(&|v| format!("{:.0e}", v))
                .label_style(("sans-serif", 10))
                .draw()
                .map_err(err)?;
            // threshold: dashed
            let mut t = x0;
            while t < x1 {
                let t2 = (t * 1.08).min(x1);
                chart
                    .draw_series(LineSeries::new([(t, thr), (t2, thr)], BLACK.mix(0.6)))
                    .map_err(err)?;
                t = t2 * 1.08;
            }
            // answers: vertical lines
            for (ans, color) in [
                (x.min_ts_s, RGBColor(0, 0, 0)),
                (x.loop_bound_min_ts_s, SERIES[1].1),
            ] {
                if let Some(a) = ans.filter(|a| *a >= x0 && *a <= x1) {
                    chart
                        .draw_series(LineSeries::new(
                            [(a, y0), (a, y1)],
                            color.mix(0.5).stroke_width(2),
                        ))
                        .map_err(err)?;
                }
            }
            for (i, (_, color)) in SERIES.iter().enumerate() {
                let line: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1[i].max(y0))).collect();
                let width = if i == 0 { 2 } else { 1 };
                chart
                    .draw_series(LineSeries::new(line.clone(), color.stroke_width(width)))
                    .map_err(err)?;
                chart
                    .draw_series(line.iter().zip(&pts).map(|(&p, q)| {
                        // hollow marker: a ratio of 0, drawn on the bottom edge
                        let zero = q.1[i] <= 0.0;
                        Circle::new(
                            p,
                            if i == 0 { 3 } else { 2 },
                            if zero {
                                color.stroke_width(1)
                            } else {
                                color.filled()
                            },
                        )
                    }))
                    .map_err(err)?;
            }
        }
        // the legend, beside the panels
        let items: Vec<(String, RGBColor, u32)> = SERIES
            .iter()
            .map(|(l, c)| (l.to_string(), *c, 2))
            .chain([
                (
                    format!("threshold {thr:.0e} (dashed)"),
                    RGBColor(90, 90, 90),
                    1,
                ),
                ("raw min Ts (vertical)".to_string(), RGBColor(0, 0, 0), 2),
                ("loop-bound min Ts (vertical)".to_string(), SERIES[1].1, 2),
                (
                    "hollow marker: ratio 0".to_string(),
                    RGBColor(90, 90, 90),
                    1,
                ),
            ])
            .collect();
        for (i, (label, color, width)) in items.iter().enumerate() {
            let y = 30 + 20 * i as i32;
            legend
                .draw(&PathElement::new(
                    [(8, y), (30, y)],
                    color.stroke_width(*width),
                ))
                .map_err(err)?;
            legend
                .draw(&Text::new(label.clone(), (36, y - 6), ("sans-serif", 12)))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Colours of the host states (state 0 the fastest floor).
const STATE_COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// The rounds' figures: one panel per figure (work bound, critical path p50, busiest worker p50, and the
/// round answers: loop-bound and over-floor, in us; a round whose grid found none counts as above every
/// value, as in the JSON, and an interval reaching such rounds is drawn to the panel's top),
/// one column per configuration (labels shortened: `io` io-control, `ch` chained, `pipe` pipelined); each round's value a faint point coloured by the host state its round fell
/// in, the median a bar with its order-statistic interval.
pub fn rounds_svg(r: &MinTsReport) -> Result<String> {
    type Fig = fn(&crate::bench::min_ts::RoundFigures) -> Option<f64>;
    let figs: [(&str, Fig); 5] = [
        ("work bound (us)", |x| x.work_bound_ts_s.map(|v| v * 1e6)),
        ("critical path p50 (us)", |x| {
            x.critical_path_p50_ns.map(|v| v as f64 * 1e-3)
        }),
        ("busiest worker p50 (us)", |x| {
            x.busiest_worker_p50_ns.map(|v| v as f64 * 1e-3)
        }),
        ("loop-bound answer (us), each round's grid bisection", |x| {
            x.loop_bound_min_ts_s.map(|v| v * 1e6)
        }),
        ("over-floor answer (us), each round's grid bisection", |x| {
            x.min_ts_over_floor_s.map(|v| v * 1e6)
        }),
    ];
    // the answer panels' rounds that found none (above the grid) count as above every value, for the
    // configurations whose rounds searched at all
    let answered = |name: &str, x: &crate::bench::min_ts::MinTsResult| {
        if name.starts_with("loop-bound") {
            Some(matches!(x.round_loop_bound_min_ts, Some(Some(_))))
        } else if name.starts_with("over-floor") {
            Some(matches!(x.round_min_ts_over_floor, Some(Some(_))))
        } else {
            None
        }
    };
    let state_of = |round: usize| {
        r.host_states
            .states
            .iter()
            .position(|s| s.rounds.contains(&round))
            .unwrap_or(0)
    };
    let n = r.results.len().max(1);
    let (w, h) = (1000u32, 300 * figs.len() as u32 + 60);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let root = root
            .titled(
                &format!(
                    "{} rounds: median and interval ({:.1} % coverage), rounds faint, coloured by host state",
                    r.rounds.rounds,
                    r.rounds.coverage * 100.0
                ),
                ("sans-serif", 16),
            )
            .map_err(err)?;
        let panels = root.split_evenly((figs.len(), 1));
        for ((name, f), area) in figs.iter().zip(panels.iter()) {
            let vals: Vec<f64> = r
                .results
                .iter()
                .flat_map(|x| x.rounds.iter().filter_map(f))
                .filter(|v| v.is_finite() && *v > 0.0)
                .collect();
            let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = vals.iter().copied().fold(0.0f64, f64::max);
            let (lo, hi) = if lo.is_finite() && hi > lo {
                (lo / 1.5, hi * 1.5)
            } else {
                (0.1, 100.0)
            };
            let mut chart = ChartBuilder::on(area)
                .caption(*name, ("sans-serif", 13))
                .margin(8)
                .x_label_area_size(40)
                .y_label_area_size(52)
                .build_cartesian_2d(-0.5f64..(n as f64 - 0.5), (lo..hi).log_scale())
                .map_err(err)?;
            let labels: Vec<String> = r
                .results
                .iter()
                .map(|x| {
                    // short enough for 13 columns side by side
                    let place = match x.placement.as_str() {
                        "io-control" => "io",
                        "plain-sequential" => "plain",
                        p => p,
                    };
                    let policy = match x.policy {
                        Policy::Chained => "ch",
                        Policy::Pipelined => "pipe",
                    };
                    let proc = match x.isolation {
                        crate::runtime::Isolation::Process => " proc",
                        crate::runtime::Isolation::Thread => "",
                    };
                    if x.link == crate::bench::probe::Links::None {
                        place.to_string()
                    } else {
                        format!("{place} {policy} {}{proc}", x.link)
                    }
                })
                .collect();
            chart
                .configure_mesh()
                .x_labels(n)
                .x_label_formatter(&|v| {
                    let i = v.round();
                    if (v - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
                        labels[i as usize].clone()
                    } else {
                        String::new()
                    }
                })
                .y_labels(6)
                .label_style(("sans-serif", 9))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(err)?;
            for (i, x) in r.results.iter().enumerate() {
                let c = i as f64;
                // faint per-round points, spread a little sideways so they do not hide each other
                for (j, y) in x.rounds.iter().enumerate() {
                    if let Some(v) = f(y).filter(|v| v.is_finite() && *v > 0.0) {
                        let dx = (j as f64 - x.rounds.len() as f64 / 2.0) * 0.03;
                        let col = STATE_COLORS[state_of(y.round) % STATE_COLORS.len()];
                        chart
                            .draw_series(std::iter::once(Circle::new(
                                (c + dx, v),
                                3,
                                col.mix(0.35).filled(),
                            )))
                            .map_err(err)?;
                    }
                }
                let v: Vec<f64> = match answered(name, x) {
                    Some(false) => Vec::new(),
                    Some(true) => x
                        .rounds
                        .iter()
                        .map(|y| f(y).unwrap_or(f64::INFINITY))
                        .collect(),
                    None => x.rounds.iter().filter_map(f).collect(),
                };
                if let Some(st) = crate::bench::stats::Stat::of(&v) {
                    if st.median.is_finite() && st.median > 0.0 && st.ci95[0] > 0.0 {
                        chart
                            .draw_series(LineSeries::new(
                                [(c + 0.2, st.ci95[0]), (c + 0.2, st.ci95[1].min(hi))],
                                BLACK.stroke_width(2),
                            ))
                            .map_err(err)?;
                        chart
                            .draw_series(LineSeries::new(
                                [(c + 0.1, st.median), (c + 0.3, st.median)],
                                BLACK.stroke_width(3),
                            ))
                            .map_err(err)?;
                    }
                }
            }
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// The rounds as CSV text: one row per configuration and round.
pub fn rounds_csv(r: &MinTsReport) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "placement",
        "policy",
        "link",
        "round",
        "position",
        "ts_s",
        "cycles",
        "miss_ratio",
        "own_miss_ratio",
        "floor_miss_ratio",
        "work_bound_ts_s",
        "critical_path_p50_ns",
        "critical_path_p99_ns",
        "busiest_worker_p50_ns",
        "cross_core_hop_p50_ns",
        "pingpong_state",
        "isolation",
        "loop_bound_min_ts_s",
        "min_ts_over_floor_s",
    ])?;
    let opt = |v: Option<u64>| v.map_or(String::new(), |v| v.to_string());
    for x in &r.results {
        for y in &x.rounds {
            let state = r
                .host_states
                .states
                .iter()
                .position(|s| s.rounds.contains(&y.round))
                .map_or(String::new(), |s| s.to_string());
            w.write_record([
                x.placement.clone(),
                x.policy.to_string(),
                x.link.to_string(),
                y.round.to_string(),
                y.position.to_string(),
                format!("{:.4e}", y.ts_ns as f64 * 1e-9),
                y.cycles.to_string(),
                format!("{:.4e}", y.miss_ratio),
                format!("{:.4e}", y.own_miss_ratio),
                format!("{:.4e}", y.floor_miss_ratio),
                y.work_bound_ts_s
                    .map_or(String::new(), |v| format!("{v:.4e}")),
                opt(y.critical_path_p50_ns),
                opt(y.critical_path_p99_ns),
                opt(y.busiest_worker_p50_ns),
                opt(y.cross_core_hop_p50_ns),
                state,
                x.isolation.to_string(),
                y.loop_bound_min_ts_s
                    .map_or(String::new(), |v| format!("{v:.4e}")),
                y.min_ts_over_floor_s
                    .map_or(String::new(), |v| format!("{v:.4e}")),
            ])?;
        }
    }
    csv_text(w)
}

/// Every file `bench min-ts --out DIR` may write into its folder (the policies' plots only for the policies
/// measured).
pub const OUT_FILES: [&str; 7] = [
    "probes.csv",
    "noise.csv",
    "noise-gaps.csv",
    "rounds.csv",
    "bench-min-ts-rounds.svg",
    "bench-min-ts-chained.svg",
    "bench-min-ts-pipelined.svg",
];

/// Writes `probes.csv`, `noise.csv`, `noise-gaps.csv`, `rounds.csv`, `bench-min-ts-rounds.svg` and `bench-min-ts-<policy>.svg` for each policy present into `dir`
/// (created if missing) through `set`, which may hold the folder's lock already (`bench min-ts` takes it
/// before its search, so that a second writer is refused before it works, not after). Returns the paths
/// written.
///
/// # Errors
/// The folder or a file cannot be written, or a chart cannot be laid out.
pub fn write_outputs(
    r: &MinTsReport,
    dir: &Path,
    mut set: crate::files::OutputSet,
) -> Result<Vec<std::path::PathBuf>> {
    // every file or none: a failure on one leaves the earlier files as they were
    set.lock_folder("--out", dir)?;
    let mut out = Vec::new();
    let mut add = |name: String, text: String| -> Result<()> {
        let p = dir.join(name);
        set.add(&p, text.as_bytes())?;
        out.push(p);
        Ok(())
    };
    add("probes.csv".into(), probes_csv(r)?)?;
    add("noise.csv".into(), noise_csv(r)?)?;
    add("noise-gaps.csv".into(), gaps_csv(r)?)?;
    add("rounds.csv".into(), rounds_csv(r)?)?;
    add("bench-min-ts-rounds.svg".into(), rounds_svg(r)?)?;
    for policy in [Policy::Chained, Policy::Pipelined] {
        if r.results.iter().any(|x| x.policy == policy) {
            add(format!("bench-min-ts-{policy}.svg"), policy_svg(r, policy)?)?;
        }
    }
    set.commit()?;
    Ok(out)
}
