//! `deltaloop study ts-curve`: tracking error against the sampling time. For each sampling time (1 ms down
//! to the shortest this machine sustains) and policy: the whole robot's largest stable XR in the time
//! domain (as `xr-max`), the tracking error of the section V move (joint 1, every feedforward term) at
//! [`XR_USED_FRACTION`] of it, with the state-variable filter at the paper's 200 pi rad/s and swept
//! upward (keeping the best), and the longest burst of consecutive missed samples the loop stands there.

use deltaloop_number::{cut, short, Bound, OutOfRange};
use deltaloop_sim::delta::Configuration;
use rayon::prelude::*;
use serde::Serialize;
use serde_json::Value;

use super::instability::Criterion;
use super::lockstep::Misses;
use super::xr_max::{search_point, Point, Search};
use super::{run_case, Case, CaseError, PAPER_SVF_WN_RAD_S};

type Result<T> = std::result::Result<T, CaseError>;

/// Why a `--from-bench` or `--from-run` file gives no sources ([`bench_sources`], [`run_sources`]);
/// `file` is the file's name as given.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// A value outside its range, named with its file and key.
    #[error(transparent)]
    Range(#[from] OutOfRange),
    /// A key the file must have.
    #[error("{file}: key {path} missing")]
    Missing {
        /// The file.
        file: String,
        /// The key (`e2e_latency_ns.p50`).
        path: String,
    },
    /// A key whose value is not a number (`shown`, cut).
    #[error("{file}: key {path} = {shown} is not a number")]
    NotNumber {
        /// The file.
        file: String,
        /// The key.
        path: String,
        /// Its value, as JSON.
        shown: String,
    },
    /// No `results` array: not `bench min-ts --json` output.
    #[error("{file}: no \"results\" array (is it `bench min-ts --json` output?)")]
    NoResults {
        /// The file.
        file: String,
    },
    /// A result's policy is neither chained nor pipelined (`shown`: quoted, or `null`).
    #[error("{file}: results[{index}].policy = {shown} is not one of: chained pipelined")]
    Policy {
        /// The file.
        file: String,
        /// The result's index.
        index: usize,
        /// The policy given.
        shown: String,
    },
    /// An empty `results` array.
    #[error("{file}: \"results\" is empty")]
    EmptyResults {
        /// The file.
        file: String,
    },
    /// A run that missed more than half its samples.
    #[error("{file}: miss_ratio = {}: more than half the samples missed, nothing to study", short(*miss))]
    MostMissed {
        /// The file.
        file: String,
        /// Its miss ratio.
        miss: f64,
    },
    /// A run report with no latency measured.
    #[error("{file}: e2e_latency_ns.count = 0: no D/A value reached the plant in that run, so it measured no loop delay to study")]
    NoLatency {
        /// The file.
        file: String,
    },
    /// A p99 below its p50.
    #[error("{file}: e2e_latency_ns.p99 = {} ns is below its p50 of {} ns: not a run report's percentiles", short(*p99_ns), short(*p50_ns))]
    Percentiles {
        /// The file.
        file: String,
        /// The p99, ns.
        p99_ns: f64,
        /// The p50, ns.
        p50_ns: f64,
    },
}

/// The default grid of sampling times, s: 1 ms down to this machine's shortest sustained one, with the
/// paper's 0.3, 0.2 and 0.16 ms.
pub const DEFAULT_GRID: [f64; 11] = [
    1e-3, 5e-4, 3e-4, 2e-4, 1.6e-4, 1e-4, 5e-5, 2e-5, 1e-5, 5e-6, 2.5e-6,
];

/// The shortest sampling time this machine sustains without `--from-bench`, s: the work bound of the
/// io-control placement, chained (`bench min-ts`, docs/benchmarks.md: 2.48 us).
pub const SUSTAINED_TS_S: f64 = 2.5e-6;

/// The fraction of the largest stable XR the tracking runs use (a margin, as the paper's boards ran below
/// their limit), but never below XR 5, where every search starts.
pub const XR_USED_FRACTION: f64 = 0.8;

/// The filter frequencies tried, as multiples of the paper's 200 pi rad/s (each kept only where the filter
/// is sampled at least 10 times its natural frequency, `wn Ts <= 2 pi / 10`).
pub const SVF_MULTIPLES: [f64; 5] = [1.0, 2.0, 4.0, 8.0, 16.0];

/// Longest burst of missed samples tried, s of loop time.
pub const MAX_BURST_S: f64 = 0.03;

/// Start of the burst of missed samples: the middle of the move, where the command is largest, s.
pub const BURST_START_S: f64 = 0.0475;

/// One sampling time and delay to study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Source {
    /// Sampling period, s.
    pub ts_s: f64,
    /// `chained`, `pipelined`, or what a run report implies.
    pub policy: &'static str,
    /// Command delay, periods.
    pub delay_periods: f64,
    /// Where it comes from (`grid`, `bench <placement>/<link>`, `run p50`...).
    pub source: String,
    /// Drop every n-th D/A value (0: none), for a run report's miss ratio.
    pub miss_every: u64,
}

impl Source {
    /// The whole-robot sweep point of this sampling time and delay.
    pub fn point(&self) -> Point {
        Point {
            ts_s: self.ts_s,
            policy: self.policy,
            delay_periods: self.delay_periods,
            arm: Configuration::WholeRobot,
        }
    }
}

/// One row of the JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TsPoint {
    /// The sampling time, delay and origin studied (`ts_s`, `policy`, `delay_periods`, `source`,
    /// `miss_every` in the JSON).
    #[serde(flatten)]
    pub case: Source,
    /// Filter natural frequency, rad/s.
    pub svf_wn_rad_s: f64,
    /// Largest stable XR (whole robot; null: unstable or faulted at XR 5).
    pub xr_max_time_domain: Option<f64>,
    /// The XR of the tracking run.
    pub xr_used: Option<f64>,
    /// Largest |error| of joint 1 in the tracking run, counts (null: faulted or no stable XR).
    pub max_abs_error_counts: Option<f64>,
    /// The best filter of its sampling time and policy (lowest error).
    pub best: bool,
    /// On the best filter: the longest burst of consecutive missed samples the loop stands at `xr_used`
    /// (stable, and at most twice the error without misses).
    pub max_consecutive_misses: Option<u32>,
}

fn search_for(svf: f64, miss_every: u64) -> Search {
    Search {
        svf_wn_rad_s: svf,
        miss_every,
        ..Search::default()
    }
}

/// The filter frequencies tried at `ts_s`.
pub fn svf_candidates(ts_s: f64, sweep: bool) -> Vec<f64> {
    if !sweep {
        return vec![PAPER_SVF_WN_RAD_S];
    }
    SVF_MULTIPLES
        .iter()
        .map(|m| m * PAPER_SVF_WN_RAD_S)
        .filter(|&w| w == PAPER_SVF_WN_RAD_S || w * ts_s <= std::f64::consts::TAU / 10.0)
        .collect()
}

/// The tracking run at `xr`: the largest error of joint 1 (None: faulted or unstable).
fn tracking(point: &Point, xr: f64, search: &Search, misses: &Misses) -> Result<Option<f64>> {
    let mut case = Case::section_v(xr, point.ts_s, point.arm);
    case.delay_periods = point.delay_periods;
    case.duration_s = search.run_s;
    case.svf_wn_rad_s = search.svf_wn_rad_s;
    let mut m = search.misses(case.cycles());
    m.periods.extend(&misses.periods);
    m.periods.sort_unstable();
    let r = run_case(&case, &m)?;
    let v = Criterion::default().judge(&r, case.move_end_s());
    Ok(v.stable.then_some(r.max_abs_error_counts[0]))
}

/// How much a burst of missed samples may grow the tracking error and still count as stood.
pub const BURST_ERROR_FACTOR: f64 = 2.0;

/// The longest burst of consecutive missed samples from [`BURST_START_S`] (the D/A holds its last value)
/// that the loop stands at `xr`: stable by the criterion, and a tracking error at most
/// [`BURST_ERROR_FACTOR`] times the run without misses (`base_error`); up to [`MAX_BURST_S`].
fn max_burst(point: &Point, xr: f64, search: &Search, base_error: f64) -> Result<u32> {
    let k0 = (BURST_START_S / point.ts_s).round() as u64;
    let cap = ((MAX_BURST_S / point.ts_s).floor() as u32).max(1);
    let stands = |m: u32| -> Result<bool> {
        let misses = Misses {
            periods: (k0..k0 + u64::from(m)).collect(),
        };
        Ok(tracking(point, xr, search, &misses)?
            .is_some_and(|e| e <= BURST_ERROR_FACTOR * base_error))
    };
    let longest = crate::analysis::sampled::largest_passing_by(
        1u32,
        cap,
        |m| (m * 2).min(cap),
        |lo, hi| (hi - lo > 1).then(|| lo + (hi - lo) / 2),
        stands,
    )?;
    Ok(longest.unwrap_or(0))
}

/// Runs the curve over `sources` (each with every filter of [`svf_candidates`]); `on_run` after each
/// search or tracking run.
///
/// # Errors
/// A case cannot be built.
pub fn run(
    sources: &[Source],
    sweep_svf: bool,
    on_step: &(dyn Fn() + Sync),
) -> Result<Vec<TsPoint>> {
    let jobs: Vec<(usize, &Source, f64)> = sources
        .iter()
        .enumerate()
        .flat_map(|(i, s)| {
            svf_candidates(s.ts_s, sweep_svf)
                .into_iter()
                .map(move |w| (i, s, w))
        })
        .collect();
    let mut points: Vec<(usize, TsPoint)> = jobs
        .par_iter()
        .map(|&(i, s, w)| -> Result<(usize, TsPoint)> {
            let point = s.point();
            let search = search_for(w, s.miss_every);
            let found = search_point(&point, &search, &|| {})?;
            on_step();
            // never below the search's start, which the search found stable
            let xr_used = found
                .xr_max
                .map(|x| (x * XR_USED_FRACTION).max(super::xr_max::XR_START));
            let err = match xr_used {
                Some(x) => tracking(&point, x, &search, &Misses::default())?,
                None => None,
            };
            Ok((
                i,
                TsPoint {
                    case: s.clone(),
                    svf_wn_rad_s: w,
                    xr_max_time_domain: found.xr_max,
                    xr_used,
                    max_abs_error_counts: err,
                    best: false,
                    max_consecutive_misses: None,
                },
            ))
        })
        .collect::<Result<_>>()?;
    // the best filter of each source
    for i in 0..sources.len() {
        let best = points
            .iter()
            .enumerate()
            .filter(|(_, (j, p))| *j == i && p.max_abs_error_counts.is_some())
            .min_by(|a, b| {
                a.1 .1
                    .max_abs_error_counts
                    .partial_cmp(&b.1 .1.max_abs_error_counts)
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .map(|(k, _)| k);
        if let Some(k) = best {
            points[k].1.best = true;
        }
    }
    let bursts: Vec<(usize, u32)> = points
        .par_iter()
        .enumerate()
        .filter(|(_, (_, p))| p.best)
        .map(|(k, (_, p))| -> Result<(usize, u32)> {
            let point = p.case.point();
            let m = max_burst(
                &point,
                p.xr_used.unwrap_or(0.0),
                &search_for(p.svf_wn_rad_s, p.case.miss_every),
                p.max_abs_error_counts.unwrap_or(0.0),
            )?;
            on_step();
            Ok((k, m))
        })
        .collect::<Result<_>>()?;
    for (k, m) in bursts {
        points[k].1.max_consecutive_misses = Some(m);
    }
    Ok(points.into_iter().map(|(_, p)| p).collect())
}

/// The grid's sources: every Ts of `ts` under both policies.
pub fn grid_sources(ts: &[f64]) -> Vec<Source> {
    ts.iter()
        .flat_map(|&t| {
            [("chained", 0.0), ("pipelined", 3.0)].map(|(p, d)| Source {
                ts_s: t,
                policy: p,
                delay_periods: d,
                source: "grid".into(),
                miss_every: 0,
            })
        })
        .collect()
}

fn num(v: &Value, path: &str, file: &str) -> std::result::Result<f64, SourceError> {
    let mut x = v;
    for k in path.split('.') {
        x = x.get(k).ok_or_else(|| SourceError::Missing {
            file: file.to_string(),
            path: path.to_string(),
        })?;
    }
    x.as_f64().ok_or_else(|| SourceError::NotNumber {
        file: file.to_string(),
        path: path.to_string(),
        shown: cut(&x.to_string()),
    })
}

fn check_ts(
    file: &str,
    key: &str,
    t: f64,
    lo: f64,
    hi: f64,
) -> std::result::Result<(), OutOfRange> {
    OutOfRange::test(
        format!("{file}: {key} = "),
        t,
        " s",
        Bound::Within(lo.into(), hi.into()),
        " s",
    )
}

/// The sources of a `bench min-ts --json` file: the work-bound sampling time of each placement, policy and
/// link (duplicates within 1 % dropped), under its policy's delay.
///
/// # Errors
/// Not that file's shape, or a sampling time outside `[lo, hi]`; the key is named.
pub fn bench_sources(
    doc: &Value,
    file: &str,
    lo: f64,
    hi: f64,
) -> std::result::Result<Vec<Source>, SourceError> {
    let results = doc
        .get("results")
        .and_then(Value::as_array)
        .ok_or_else(|| SourceError::NoResults {
            file: file.to_string(),
        })?;
    let mut out: Vec<Source> = Vec::new();
    for (i, r) in results.iter().enumerate() {
        let key = format!("results[{i}].work_bound_ts_s");
        let t = num(r, "work_bound_ts_s", file)?;
        check_ts(file, &key, t, lo, hi)?;
        let policy = match r.get("policy").and_then(Value::as_str) {
            Some("chained") => "chained",
            Some("pipelined") => "pipelined",
            other => {
                return Err(SourceError::Policy {
                    file: file.to_string(),
                    index: i,
                    shown: other.map_or("null".into(), |p| format!("{:?}", cut(p))),
                })
            }
        };
        let name = format!(
            "bench {}/{}",
            r.get("placement").and_then(Value::as_str).unwrap_or("?"),
            r.get("link").and_then(Value::as_str).unwrap_or("?")
        );
        if out
            .iter()
            .any(|s| s.policy == policy && (s.ts_s / t - 1.0).abs() < 0.01)
        {
            continue;
        }
        out.push(Source {
            ts_s: t,
            policy,
            delay_periods: super::policy_delay_periods(if policy == "chained" {
                crate::runtime::Policy::Chained
            } else {
                crate::runtime::Policy::Pipelined
            }),
            source: name,
            miss_every: 0,
        });
    }
    if out.is_empty() {
        return Err(SourceError::EmptyResults {
            file: file.to_string(),
        });
    }
    Ok(out)
}

/// The sources of a `deltaloop run --json` report. No recorded run exists (record and replay is another
/// issue), so the report's measured sample-to-latch latency percentiles stand for the loop delay (p50
/// and p99, in periods of its Ts), and its miss ratio for evenly spaced missed samples.
///
/// # Errors
/// Not that report's shape, or values out of range; the key is named.
pub fn run_sources(
    doc: &Value,
    file: &str,
    lo: f64,
    hi: f64,
) -> std::result::Result<Vec<Source>, SourceError> {
    let ts = num(doc, "ts_s", file)?;
    check_ts(file, "ts_s", ts, lo, hi)?;
    let miss = num(doc, "miss_ratio", file)?;
    OutOfRange::test(
        format!("{file}: miss_ratio = "),
        miss,
        "",
        Bound::Within(0.0.into(), 1.0.into()),
        "",
    )?;
    if miss > 0.5 {
        return Err(SourceError::MostMissed {
            file: file.to_string(),
            miss,
        });
    }
    let miss_every = if miss > 0.0 {
        (1.0 / miss).round() as u64
    } else {
        0
    };
    // a report that says how many latencies it holds (since `count`) and holds none measured no delay:
    // its zeros are not a delay of 0 periods
    if let Some(c) = doc.pointer("/e2e_latency_ns/count") {
        if c.as_u64() == Some(0) {
            return Err(SourceError::NoLatency {
                file: file.to_string(),
            });
        }
    }
    let mut out = Vec::new();
    let mut p50 = 0.0;
    for q in ["p50", "p99"] {
        let key = format!("e2e_latency_ns.{q}");
        let ns = num(doc, &key, file)?;
        if q == "p50" {
            p50 = ns;
        } else if ns < p50 {
            return Err(SourceError::Percentiles {
                file: file.to_string(),
                p99_ns: ns,
                p50_ns: p50,
            });
        }
        let d = ns * 1e-9 / ts;
        OutOfRange::test(
            format!("{file}: {key} = {} ns is ", short(ns)),
            d,
            " periods",
            Bound::Within(0.0.into(), super::lockstep::MAX_DELAY_PERIODS.into()),
            format!(" periods (of Ts = {} s)", short(ts)),
        )?;
        out.push(Source {
            ts_s: ts,
            policy: "run",
            delay_periods: d,
            source: format!("run e2e {q} (no recorded run: latency percentile as the delay)"),
            miss_every,
        });
    }
    Ok(out)
}

/// The readable table, and the headline at the shortest sampling time of the grid.
pub fn table(points: &[TsPoint], paper_error_counts: f64) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "tracking error against Ts (whole robot, joint 1's section V move with feedforward, at {:.0} % of the largest stable XR)",
        XR_USED_FRACTION * 100.0
    );
    let _ = writeln!(
        s,
        "  Ts (us)   policy     delay  svf wn (rad/s)  XR max   XR used  error (counts)  max misses  source"
    );
    let f = |x: Option<f64>, p: usize| x.map_or("-".to_string(), |v| format!("{v:.p$}"));
    for p in points {
        let _ = writeln!(
            s,
            "  {:8.2}  {:9}  {:5.2}  {:14.0}{} {:>7}  {:>7}  {:>14}  {:>10}  {}",
            p.case.ts_s * 1e6,
            p.case.policy,
            p.case.delay_periods,
            p.svf_wn_rad_s,
            if p.best { "*" } else { " " },
            f(p.xr_max_time_domain, 1),
            f(p.xr_used, 1),
            f(p.max_abs_error_counts, 0),
            p.max_consecutive_misses
                .map_or("-".to_string(), |m| m.to_string()),
            p.case.source
        );
    }
    let _ = writeln!(s, "  * the best filter of its Ts and policy");
    if let Some(h) = headline(points, paper_error_counts) {
        let _ = writeln!(s, "{h}");
    }
    s
}

/// The headline: at the shortest sampling time studied, the best point.
pub fn headline(points: &[TsPoint], paper_error_counts: f64) -> Option<String> {
    let ts = points
        .iter()
        .map(|p| p.case.ts_s)
        .fold(f64::INFINITY, f64::min);
    let best = points
        .iter()
        .filter(|p| p.case.ts_s == ts && p.best && p.max_abs_error_counts.is_some())
        .min_by(|a, b| {
            a.max_abs_error_counts
                .partial_cmp(&b.max_abs_error_counts)
                .unwrap_or(std::cmp::Ordering::Equal)
        })?;
    Some(format!(
        "at Ts = {:.2} us ({}, {} delay {:.2} periods, filter {:.0} rad/s), P-P-PI reaches XR = {:.0} and {:.0} counts of tracking error, against the paper's boards at 0.16 ms: XR 18, {:.0} counts (deltaloop's section V run of the paper's one-motor move)",
        ts * 1e6,
        best.case.source,
        best.case.policy,
        best.case.delay_periods,
        best.svf_wn_rad_s,
        best.xr_used.unwrap_or(f64::NAN),
        best.max_abs_error_counts.unwrap_or(f64::NAN),
        paper_error_counts
    ))
}

#[cfg(test)]
mod tests {
    use super::run_sources;
    use serde_json::json;

    /// A run report with no latencies (`count` 0: no D/A value reached the plant) or with percentiles out
    /// of order measured no loop delay: refused, not studied as a delay of 0 periods.
    #[test]
    fn a_run_report_that_measured_no_delay_is_refused() {
        let report = |count: u64, p50: u64, p99: u64| {
            json!({"ts_s": 3e-4, "miss_ratio": 0.0,
                   "e2e_latency_ns": {"count": count, "p50": p50, "p99": p99, "p999": p99, "max": p99}})
        };
        let e = run_sources(&report(0, 0, 0), "r.json", 1e-6, 1e-2).unwrap_err();
        assert!(e.to_string().contains("e2e_latency_ns.count = 0"), "{e}");
        let e = run_sources(&report(10, 600_000, 150_000), "r.json", 1e-6, 1e-2).unwrap_err();
        assert!(e.to_string().contains("below its p50"), "{e}");
        let ok = run_sources(&report(10, 150_000, 600_000), "r.json", 1e-6, 1e-2).unwrap();
        assert_eq!(ok.len(), 2);
        assert!(
            (ok[0].delay_periods - 0.5).abs() < 1e-12 && (ok[1].delay_periods - 2.0).abs() < 1e-12
        );
    }
}
