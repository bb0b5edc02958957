//! `--compare BASE.json` of `bench min-ts` and `budget`: each figure of the configurations both runs share,
//! against a saved run of the same command on the same machine, with the change's interval and a verdict,
//! as criterion does against a baseline. Also what a run records so that it can be compared: the commit,
//! the build and the machine.
//!
//! The change of a figure is `new median / base median`; its interval is `[new low / base high, new high /
//! base low]` from the two runs' order-statistic intervals (each covers its median with at least 96.9 % for
//! 6 rounds, so the pair with at least 0.969^2 = 93.9 %: a conservative interval, stated as such). Every
//! figure compared is a time, a ratio of times or a miss ratio: lower is better. The verdict is `improved`
//! when the whole interval is below 1, `regressed` when it is above 1, `no change measurable` otherwise;
//! figures without an interval (the search answers: one search each) get a change and no verdict.
//!
//! Where both runs split a configuration's rounds by host state (`by_host_state`), each state of this run
//! is also compared with the baseline's state of the same floor (ping-pong middles within
//! [`super::rounds::STATE_JUMP`] of each other), figure by figure: the host's two states move a chained
//! critical path by 1.5-2x, so two runs that caught the states in other shares differ over all rounds
//! while each state agrees. Such a change carries `host_state` and its `coverage` (the product of the
//! two runs' coverages: a state holds fewer rounds), and a verdict only from [`STATE_MIN_COVERAGE`].

use serde::Serialize;
use serde_json::Value;
use thiserror::Error;

/// What a run was built from, as its JSON records it.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct BuildInfo {
    /// `git rev-parse HEAD` of the source tree the binary was built from (null when git or the tree is not
    /// there).
    pub commit: Option<String>,
    /// Whether that tree had changes not committed (null: unknown).
    pub dirty: Option<bool>,
    /// `release` or `debug` (debug assertions on).
    pub profile: &'static str,
    /// The target features the build enabled, of those the plant's speed depends on.
    pub target_features: Vec<&'static str>,
}

impl BuildInfo {
    /// This binary's.
    pub fn detect() -> BuildInfo {
        let dir = env!("CARGO_MANIFEST_DIR");
        let git = |args: &[&str]| {
            std::process::Command::new("git")
                .arg("-C")
                .arg(dir)
                .args(args)
                .output()
                .ok()
                .filter(|o| o.status.success())
                .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        };
        let mut features = Vec::new();
        if cfg!(target_feature = "avx2") {
            features.push("avx2");
        }
        if cfg!(target_feature = "fma") {
            features.push("fma");
        }
        if cfg!(target_feature = "avx512f") {
            features.push("avx512f");
        }
        BuildInfo {
            commit: git(&["rev-parse", "HEAD"]),
            dirty: git(&["status", "--porcelain", "--untracked-files=no"]).map(|s| !s.is_empty()),
            profile: if cfg!(debug_assertions) {
                "debug"
            } else {
                "release"
            },
            target_features: features,
        }
    }
}

/// Why a baseline cannot be compared.
#[derive(Debug, Error)]
pub enum CompareError {
    /// The file cannot be read.
    #[error("--compare {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not JSON.
    #[error("--compare {path}: not JSON ({source})")]
    Json {
        /// The file.
        path: String,
        /// Why.
        source: serde_json::Error,
    },
    /// The file is not a saved run of this command.
    #[error("--compare {path}: not a saved `{command} --json` run (no '{key}' list)")]
    NotThisCommand {
        /// The file.
        path: String,
        /// The command.
        command: &'static str,
        /// The key looked for.
        key: &'static str,
    },
    /// The baseline was measured on another machine.
    #[error("--compare {path}: the baseline was measured on another machine: {field} '{base}' there, '{here}' here")]
    OtherMachine {
        /// The file.
        path: String,
        /// The machine field that differs.
        field: &'static str,
        /// Its value in the baseline.
        base: String,
        /// Its value here.
        here: String,
    },
}

/// Which command's JSON: the list of configurations and the figures compared.
#[derive(Debug, Clone, Copy)]
pub struct Shape {
    /// The command, for messages.
    pub command: &'static str,
    /// The key of the list of configurations.
    pub list: &'static str,
    /// The figure keys compared (each with `<key>_ci95` where the rounds give one).
    pub figures: &'static [&'static str],
}

/// `bench min-ts`.
pub const MIN_TS: Shape = Shape {
    command: "deltaloop bench min-ts",
    list: "results",
    figures: &[
        "min_ts_s",
        "loop_bound_min_ts_s",
        "min_ts_over_floor_s",
        "work_bound_ts_s",
        "own_work_bound_ts_s",
        "critical_path_p50_ns",
        "critical_path_p99_ns",
        "busiest_worker_p50_ns",
        "cross_core_hop_p50_ns",
        "critical_path_over_floor_p50",
        "hop_over_same_size_pingpong",
        "work_bound_over_compute_probe",
        "critical_path_p50_over_compute_probe",
        "loop_bound_over_step_probe",
        "min_ts_over_floor_over_step_probe",
        "own_work_bound_over_step_probe",
        "critical_path_p50_over_step_probe",
        "busiest_worker_p50_over_step_probe",
    ],
};

/// `budget`.
pub const BUDGET: Shape = Shape {
    command: "deltaloop budget",
    list: "budgets",
    figures: &[
        "critical_path_p50_ns",
        "critical_path_p99_ns",
        "busiest_worker_p50_ns",
        "busiest_worker_p99_ns",
        "own_work_bound_ns",
        "miss_ratio",
        "critical_path_over_floor_p50",
        "critical_path_p50_over_compute_probe",
        "critical_path_p50_over_step_probe",
        "busiest_worker_p50_over_step_probe",
        "own_work_bound_over_step_probe",
    ],
};

/// The machine fields that must agree.
const MACHINE_FIELDS: [&str; 3] = ["cpu", "cores", "kernel"];

/// A saved baseline, read and checked against this machine before the run.
#[derive(Debug, Clone)]
pub struct Baseline {
    /// The file.
    pub path: String,
    /// Its JSON.
    pub json: Value,
}

/// Reads `path` as a saved run of `shape`'s command and checks it was measured on `machine` (this one).
///
/// # Errors
/// Unreadable, not JSON, not this command's, or another machine's (naming the field that differs).
pub fn load(
    path: &std::path::Path,
    shape: Shape,
    machine: &Value,
) -> Result<Baseline, CompareError> {
    let p = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| CompareError::Read {
        path: p.clone(),
        source,
    })?;
    let json: Value = serde_json::from_str(&text).map_err(|source| CompareError::Json {
        path: p.clone(),
        source,
    })?;
    if !json[shape.list].is_array() {
        return Err(CompareError::NotThisCommand {
            path: p,
            command: shape.command,
            key: shape.list,
        });
    }
    for f in MACHINE_FIELDS {
        let (b, h) = (&json["machine"][f], &machine[f]);
        if b != h {
            return Err(CompareError::OtherMachine {
                path: p,
                field: f,
                base: b.to_string().trim_matches('"').to_string(),
                here: h.to_string().trim_matches('"').to_string(),
            });
        }
    }
    Ok(Baseline { path: p, json })
}

/// One figure of one configuration against the baseline.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FigureChange {
    /// The configuration (`placement policy link`).
    pub configuration: String,
    /// The figure key.
    pub figure: String,
    /// Its value in the baseline.
    pub base: f64,
    /// Its value now.
    pub new: f64,
    /// `new / base`.
    pub change: f64,
    /// The change's conservative interval (null: a figure without an interval in either run).
    pub change_ci: Option<[f64; 2]>,
    /// `improved`, `regressed` or `no change measurable` (null without an interval, or, for a host
    /// state's figure, with too few rounds in that state for [`STATE_MIN_COVERAGE`]).
    pub verdict: Option<&'static str>,
    /// A host state's figure (absent: over all rounds): the state's ping-pong p50 range in the baseline
    /// and now, `35-41 ns / 34-40 ns`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub host_state: Option<String>,
    /// A host state's figure: the probability that both runs' intervals cover their medians (the product
    /// of the two coverages; over all rounds it is at least 93.9 % with 6 rounds each).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coverage: Option<f64>,
}

/// A host state's figure gets a verdict only where both runs' intervals together cover their medians
/// with at least this probability (4 rounds in the state in each run, or 3 and 6).
pub const STATE_MIN_COVERAGE: f64 = 0.75;

/// The verdict of a change whose conservative interval is `c`.
fn verdict(c: [f64; 2]) -> &'static str {
    if c[1] < 1.0 {
        "improved"
    } else if c[0] > 1.0 {
        "regressed"
    } else {
        "no change measurable"
    }
}

/// The geometric middle of a state's ping-pong p50 range, ns.
fn state_middle(st: &Value) -> Option<f64> {
    let r = st["pingpong_p50_ns"].as_array()?;
    let (lo, hi) = (r.first()?.as_f64()?, r.get(1)?.as_f64()?);
    (lo > 0.0 && hi > 0.0).then(|| (lo * hi).sqrt())
}

/// The same-state changes of one configuration (`base` and `new` its two results): each host state of
/// `new` whose ping-pong middle is within [`super::rounds::STATE_JUMP`] of a baseline state's is compared
/// with that one, figure by figure (`by_host_state`, absent in runs made before it: nothing compared).
fn state_changes(
    shape: Shape,
    configuration: &str,
    base: &Value,
    new: &Value,
) -> Vec<FigureChange> {
    let empty = Vec::new();
    let bs = base["by_host_state"].as_array().unwrap_or(&empty);
    let ns = new["by_host_state"].as_array().unwrap_or(&empty);
    let mut out = Vec::new();
    for n in ns {
        let Some(nm) = state_middle(n) else { continue };
        let Some(b) = bs.iter().find(|b| {
            state_middle(b).is_some_and(|bm| nm.max(bm) / nm.min(bm) < super::rounds::STATE_JUMP)
        }) else {
            continue;
        };
        let range = |v: &Value| {
            format!(
                "{:.0}-{:.0} ns",
                v["pingpong_p50_ns"][0].as_f64().unwrap_or(0.0),
                v["pingpong_p50_ns"][1].as_f64().unwrap_or(0.0)
            )
        };
        for f in shape.figures {
            let (bf, nf) = (&b["figures"][*f], &n["figures"][*f]);
            let (Some(bv), Some(nv)) = (bf["median"].as_f64(), nf["median"].as_f64()) else {
                continue;
            };
            let (Some(bc), Some(nc)) = (interval(bf, "ci95"), interval(nf, "ci95")) else {
                continue;
            };
            if bv <= 0.0 || nv <= 0.0 || bc[0] <= 0.0 {
                continue;
            }
            let coverage =
                bf["coverage"].as_f64().unwrap_or(0.0) * nf["coverage"].as_f64().unwrap_or(0.0);
            let c = [nc[0] / bc[1], nc[1] / bc[0]];
            out.push(FigureChange {
                configuration: configuration.to_string(),
                figure: f.to_string(),
                base: bv,
                new: nv,
                change: nv / bv,
                change_ci: Some(c),
                verdict: (coverage >= STATE_MIN_COVERAGE).then(|| verdict(c)),
                host_state: Some(format!("{} / {}", range(b), range(n))),
                coverage: Some(coverage),
            });
        }
    }
    out
}

/// The comparison with a baseline.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Comparison {
    /// The baseline file.
    pub baseline: String,
    /// Its commit, if recorded.
    pub baseline_commit: Option<String>,
    /// Warnings (differing host states, builds).
    pub warnings: Vec<String>,
    /// Every figure both runs have, of the configurations both ran.
    pub figures: Vec<FigureChange>,
    /// Configurations of only one of the two runs.
    pub not_shared: Vec<String>,
}

/// `placement policy link`, and ` process LINK` in process isolation: a baseline written before the
/// isolation axis has no `isolation` key, and its configurations are thread isolation's.
fn config_key(v: &Value) -> String {
    let mut k = ["placement", "policy", "link"]
        .iter()
        .map(|k| v[*k].as_str().unwrap_or("?"))
        .collect::<Vec<_>>()
        .join(" ");
    match v["isolation"].as_str() {
        None | Some("thread") => {}
        Some(i) => {
            k.push(' ');
            k.push_str(i);
            if let Some(l) = v["process_link"].as_str() {
                k.push(' ');
                k.push_str(l);
            }
        }
    }
    k
}

fn ci(v: &Value, key: &str) -> Option<[f64; 2]> {
    interval(v, &format!("{key}_ci95"))
}

/// The `[low, high]` pair at `v[key]`.
fn interval(v: &Value, key: &str) -> Option<[f64; 2]> {
    let a = v[key].as_array()?;
    Some([a.first()?.as_f64()?, a.get(1)?.as_f64()?])
}

/// The median of `KEY` over the objects of the array `items`, the finite positive ones (none: no array,
/// or none of them has one).
fn median_of(items: &Value, key: &str) -> Option<f64> {
    let r: Vec<f64> = items
        .as_array()?
        .iter()
        .filter_map(|x| x[key].as_f64())
        .filter(|x| x.is_finite() && *x > 0.0)
        .collect();
    super::stats::median(&r)
}

/// The median over a run's rounds of `host_states.rounds[].KEY` (`pingpong_p50_ns`: the floor;
/// `compute_probe_ns`: the clock), ns.
fn rounds_median(v: &Value, key: &str) -> Option<f64> {
    median_of(&v["host_states"]["rounds"], key)
}

/// Two runs' compute probes (medians over their rounds) this far apart or more mean the host ran its
/// cores at another speed: in ten default runs of 24-25 December 2026 the medians of the runs on the
/// slower host lay within 1.04x of each other, and a run on the faster host 1.15x under them
/// (docs/benchmarks.md, "Measured: the step probe beside each run").
pub const CLOCK_JUMP: f64 = 1.08;

/// Two runs' step probes beside their runs (the median over the configurations of each one's
/// `step_probe_ns`) this far apart or more mean the host ran the loop at another speed, whatever the
/// compute probe says: of six triples of back-to-back default runs of 24-25 December 2026, the steady
/// ones lay within 1.05x (E: 403-424 ns, G: 434-447 ns), those across a change 1.15-1.29x apart (D, F, H;
/// in H the compute probes were only 1.04x apart: 3611 against 3465 ns, step probes 454 against 351).
pub const STEP_JUMP: f64 = 1.10;

/// The median over a run's configurations (`list`) of their `step_probe_ns`, ns.
fn step_median(v: &Value, list: &str) -> Option<f64> {
    median_of(&v[list], "step_probe_ns")
}

/// How far apart two positive figures are: the larger over the smaller.
fn apart(x: f64, y: f64) -> f64 {
    if x > y {
        x / y
    } else {
        y / x
    }
}

/// Compares `new` (this run's JSON) with `base`.
pub fn compare(shape: Shape, base: &Baseline, new: &Value) -> Comparison {
    let b = &base.json;
    let mut warnings = Vec::new();
    // a figure of both runs: (baseline, now)
    let pair = |f: &dyn Fn(&Value) -> Option<f64>| Some((f(b)?, f(new)?));
    if let Some((x, y)) = pair(&|v| rounds_median(v, "pingpong_p50_ns")) {
        let r = apart(x, y);
        if r >= super::rounds::STATE_JUMP {
            warnings.push(format!(
                "differing host states: the rounds' ping-pong p50 was {x:.0} ns in the baseline and {y:.0} ns now ({r:.1}x): the raw figures moved with the host; read the floor-normalised ones (*_over_*) or the same-state ones (host state)"
            ));
        }
    }
    // the host's speed: the step probe beside the runs, and the rounds' compute probe
    let step = pair(&|v| step_median(v, shape.list));
    let compute = pair(&|v| rounds_median(v, "compute_probe_ns"));
    let step_jump = step.filter(|(x, y)| apart(*x, *y) >= STEP_JUMP);
    let compute_jump = compute.filter(|(x, y)| apart(*x, *y) >= CLOCK_JUMP);
    if step_jump.is_some() || compute_jump.is_some() {
        let said = |what: &str, p: Option<(f64, f64)>, jump: f64| {
            p.map(|(x, y)| {
                format!(
                    "{what} was {x:.0} ns in the baseline and {y:.0} ns now ({:.2}x{})",
                    apart(x, y),
                    if apart(x, y) >= jump {
                        format!(", {jump}x or more")
                    } else {
                        String::new()
                    }
                )
            })
        };
        let parts: Vec<String> = [
            said("the step probe beside the runs", step, STEP_JUMP),
            said("the rounds' compute probe", compute, CLOCK_JUMP),
        ]
        .into_iter()
        .flatten()
        .collect();
        warnings.push(format!(
            "the host ran at another speed: {}: every raw work figure and answer moved with it; read the *_over_step_probe ones",
            parts.join("; ")
        ));
    }
    if b["build"] != new["build"] && b["build"].is_object() {
        let f = |v: &Value, k: &str| v["build"][k].to_string();
        if f(b, "profile") != f(new, "profile")
            || f(b, "target_features") != f(new, "target_features")
        {
            warnings.push(format!(
                "the builds differ: baseline {} {}, now {} {}",
                f(b, "profile"),
                f(b, "target_features"),
                f(new, "profile"),
                f(new, "target_features")
            ));
        }
    }
    // bench min-ts: the rounds' Ts (null, or absent before --rounds-ts: each configuration's search
    // answer); figures at two Ts are not one figure's change. `budget` has no such key: both null
    let ts = |v: &Value| v["settings"]["rounds_ts_s"].as_f64();
    if shape.list == "results" && ts(b) != ts(new) {
        let show = |v: &Value| {
            ts(v).map_or("each configuration's search answer".to_string(), |t| {
                format!("{t} s")
            })
        };
        warnings.push(format!(
            "the rounds ran at another Ts: {} in the baseline, {} now: a critical path measured at two Ts differs with the Ts (docs/benchmarks.md, \"The rounds' Ts\")",
            show(b),
            show(new)
        ));
    }
    let empty = Vec::new();
    let bl = b[shape.list].as_array().unwrap_or(&empty);
    let nl = new[shape.list].as_array().unwrap_or(&empty);
    let mut figures = Vec::new();
    let mut not_shared = Vec::new();
    for n in nl {
        let k = config_key(n);
        let Some(o) = bl.iter().find(|x| config_key(x) == k) else {
            not_shared.push(format!("{k} (only now)"));
            continue;
        };
        for f in shape.figures {
            let (Some(bv), Some(nv)) = (o[*f].as_f64(), n[*f].as_f64()) else {
                continue;
            };
            if bv <= 0.0 || nv <= 0.0 {
                continue;
            }
            let change_ci = match (ci(o, f), ci(n, f)) {
                (Some(bc), Some(nc)) if bc[0] > 0.0 && bc[1] > 0.0 => {
                    Some([nc[0] / bc[1], nc[1] / bc[0]])
                }
                _ => None,
            };
            figures.push(FigureChange {
                configuration: k.clone(),
                figure: f.to_string(),
                base: bv,
                new: nv,
                change: nv / bv,
                change_ci,
                verdict: change_ci.map(verdict),
                host_state: None,
                coverage: None,
            });
        }
        figures.extend(state_changes(shape, &k, o, n));
    }
    for o in bl {
        let k = config_key(o);
        if !nl.iter().any(|x| config_key(x) == k) {
            not_shared.push(format!("{k} (only in the baseline)"));
        }
    }
    Comparison {
        baseline: base.path.clone(),
        baseline_commit: b["build"]["commit"].as_str().map(str::to_string),
        warnings,
        figures,
        not_shared,
    }
}

impl Comparison {
    /// The readable comparison.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "against {} (commit {}): change = now / baseline, lower is better; interval from both runs' intervals (>= 93.9 % with 6 rounds each)",
            self.baseline,
            self.baseline_commit.as_deref().unwrap_or("unknown")
        );
        for w in &self.warnings {
            let _ = writeln!(s, "  WARNING: {w}");
        }
        for f in &self.figures {
            let _ = writeln!(
                s,
                "  {:<36} {:<38} {:>12.4e} -> {:>12.4e}  x{:.3}{}",
                f.configuration,
                f.figure,
                f.base,
                f.new,
                f.change,
                match (f.change_ci, f.verdict, &f.host_state) {
                    (Some(c), Some(v), None) => format!(" [{:.3}, {:.3}] {v}", c[0], c[1]),
                    (Some(c), v, Some(h)) => format!(
                        " [{:.3}, {:.3}] {} (host state {h}, coverage {:.0} %)",
                        c[0],
                        c[1],
                        v.unwrap_or("too few rounds in this state for a verdict"),
                        f.coverage.unwrap_or(0.0) * 100.0
                    ),
                    _ => " (one search each: no interval)".into(),
                }
            );
        }
        for n in &self.not_shared {
            let _ = writeln!(s, "  not compared: {n}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn run(wb: f64, ci: [f64; 2], pp: f64) -> Value {
        json!({
            "machine": {"cpu": "X", "cores": 2, "kernel": "6"},
            "build": {"commit": "abc", "profile": "release", "target_features": []},
            "host_states": {"rounds": [{"pingpong_p50_ns": pp}, {"pingpong_p50_ns": pp}]},
            "results": [{"placement": "io-control", "policy": "chained", "link": "rtrb",
                         "work_bound_ts_s": wb, "work_bound_ts_s_ci95": ci, "min_ts_s": null}]
        })
    }

    #[test]
    fn verdicts_from_the_two_intervals() {
        let base = Baseline {
            path: "b.json".into(),
            json: run(2e-6, [1.8e-6, 2.2e-6], 200.0),
        };
        let c = compare(MIN_TS, &base, &run(1.0e-6, [0.9e-6, 1.1e-6], 210.0));
        assert_eq!(c.figures.len(), 1);
        assert_eq!(c.figures[0].verdict, Some("improved"));
        assert!((c.figures[0].change - 0.5).abs() < 1e-12);
        assert!(c.warnings.is_empty());
        let c = compare(MIN_TS, &base, &run(2.1e-6, [1.9e-6, 2.5e-6], 210.0));
        assert_eq!(c.figures[0].verdict, Some("no change measurable"));
        let c = compare(MIN_TS, &base, &run(3e-6, [2.9e-6, 3.2e-6], 500.0));
        assert_eq!(c.figures[0].verdict, Some("regressed"));
        assert!(c.warnings[0].contains("host states"), "{:?}", c.warnings);
    }

    /// C3 and C4 of 25 December 2026 in miniature: the host ran faster (compute probe 3781 ns against
    /// 3210), the raw answer fell by 40 % and reads "improved"; the warning names the speed, and the
    /// answer over the step probe beside each run is compared beside it.
    #[test]
    fn another_host_speed_is_warned_about_and_the_step_probe_figures_compared() {
        let with = |lb: f64, lb_ci: [f64; 2], n: f64, n_ci: [f64; 2], compute: f64| {
            let mut v = run(2e-6, [1.8e-6, 2.2e-6], 35.0);
            v["host_states"]["rounds"] = json!([
                {"pingpong_p50_ns": 35.0, "compute_probe_ns": compute},
                {"pingpong_p50_ns": 36.0, "compute_probe_ns": compute + 20.0}
            ]);
            let r = &mut v["results"][0];
            r["loop_bound_min_ts_s"] = json!(lb);
            r["loop_bound_min_ts_s_ci95"] = json!(lb_ci);
            r["loop_bound_over_step_probe"] = json!(n);
            r["loop_bound_over_step_probe_ci95"] = json!(n_ci);
            v
        };
        let base = Baseline {
            path: "b.json".into(),
            json: with(2.99e-6, [2.24e-6, 3.16e-6], 6.6, [5.6, 7.4], 3781.0),
        };
        let now = with(1.78e-6, [1.41e-6, 1.99e-6], 5.2, [4.4, 6.9], 3210.0);
        let c = compare(MIN_TS, &base, &now);
        assert_eq!(c.warnings.len(), 1, "{:?}", c.warnings);
        assert!(c.warnings[0].contains("another speed"), "{:?}", c.warnings);
        assert!(c.warnings[0].contains("1.18x"), "{:?}", c.warnings);
        let verdict = |f: &str| {
            c.figures
                .iter()
                .find(|x| x.figure == f)
                .and_then(|x| x.verdict)
        };
        assert_eq!(verdict("loop_bound_min_ts_s"), Some("improved"));
        assert_eq!(
            verdict("loop_bound_over_step_probe"),
            Some("no change measurable")
        );
        // the same speed: no warning (3781 against 3700: 1.02x)
        let c = compare(
            MIN_TS,
            &base,
            &with(2.8e-6, [2.2e-6, 3.2e-6], 6.4, [5.5, 7.0], 3700.0),
        );
        assert!(c.warnings.is_empty(), "{:?}", c.warnings);
        // H1 and H3 of 25 December 2026: the compute probes 1.04x apart (3611 against 3465 ns), the step
        // probes beside the runs 1.29x (454 against 351 ns): the step probe's speed is warned about
        let step = |mut v: Value, ns: f64| {
            v["results"][0]["step_probe_ns"] = json!(ns);
            v
        };
        let base = Baseline {
            path: "b.json".into(),
            json: step(
                with(2.24e-6, [1.99e-6, 2.51e-6], 5.1, [4.5, 6.1], 3611.0),
                454.0,
            ),
        };
        let now = step(
            with(1.99e-6, [1.78e-6, 2.24e-6], 5.6, [4.8, 6.1], 3465.0),
            351.0,
        );
        let c = compare(MIN_TS, &base, &now);
        assert_eq!(c.warnings.len(), 1, "{:?}", c.warnings);
        let w = &c.warnings[0];
        assert!(
            w.contains("another speed") && w.contains("step probe"),
            "{w}"
        );
        assert!(
            w.contains("1.29x, 1.1x or more") && w.contains("(1.04x)"),
            "{w}"
        );
        // step probes 1.05x apart and compute probes 1.04x: the same speed
        let c = compare(MIN_TS, &base, &step(now.clone(), 432.0));
        assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    }

    /// A baseline without the `isolation` key is thread isolation: its configuration meets this run's
    /// thread one, not the process one.
    #[test]
    fn a_baseline_without_isolation_is_thread() {
        let base = Baseline {
            path: "b.json".into(),
            json: run(2e-6, [1.8e-6, 2.2e-6], 200.0),
        };
        let mut new = run(1.0e-6, [0.9e-6, 1.1e-6], 210.0);
        new["results"][0]["isolation"] = json!("thread");
        new["results"][0]["process_link"] = Value::Null;
        let mut process = new["results"][0].clone();
        process["isolation"] = json!("process");
        process["process_link"] = json!("memfd");
        process["work_bound_ts_s"] = json!(5e-6);
        new["results"].as_array_mut().unwrap().push(process);
        let c = compare(MIN_TS, &base, &new);
        assert_eq!(c.figures.len(), 1, "{:?}", c.figures);
        assert_eq!(c.figures[0].verdict, Some("improved"));
        assert_eq!(
            c.not_shared,
            ["io-control chained rtrb process memfd (only now)"]
        );
    }

    /// One state's figures as a run's JSON holds them.
    fn state(pp: [f64; 2], median: f64, ci: [f64; 2], coverage: f64) -> Value {
        json!({"state": 0, "pingpong_p50_ns": pp, "rounds": [0],
               "figures": {"critical_path_p50_ns": {"median": median, "ci95": ci, "n": 5, "coverage": coverage}}})
    }

    /// A budget run whose rounds fell in two states: over all rounds a chained path moves with the share
    /// of rounds each state held, state by state it does not.
    fn budget(cp: f64, ci: [f64; 2], fast: Value, slow: Value) -> Value {
        json!({
            "machine": {"cpu": "X", "cores": 2, "kernel": "6"},
            "build": {"commit": "abc", "profile": "release", "target_features": []},
            "host_states": {"rounds": [{"pingpong_p50_ns": 40.0}, {"pingpong_p50_ns": 220.0}]},
            "budgets": [{"placement": "io-control", "policy": "chained", "link": "rtrb",
                         "critical_path_p50_ns": cp, "critical_path_p50_ns_ci95": ci,
                         "by_host_state": [fast, slow]}]
        })
    }

    #[test]
    fn the_same_host_state_is_compared_with_the_same_state() {
        // the baseline caught mostly the slow state, the new run mostly the fast one: over all rounds
        // an "improvement" (1000 -> 800, intervals apart), state by state the same path
        let base = Baseline {
            path: "b.json".into(),
            json: budget(
                1400.0,
                [1350.0, 1450.0],
                state([35.0, 41.0], 800.0, [780.0, 830.0], 0.9375),
                state([210.0, 230.0], 1400.0, [1350.0, 1450.0], 0.9375),
            ),
        };
        let new = budget(
            810.0,
            [790.0, 840.0],
            state([34.0, 40.0], 810.0, [790.0, 840.0], 0.9375),
            // one round in the slow state now: its interval covers nothing
            state([225.0, 225.0], 1380.0, [1380.0, 1380.0], 0.0),
        );
        let c = compare(BUDGET, &base, &new);
        let all: Vec<_> = c
            .figures
            .iter()
            .filter(|f| f.host_state.is_none())
            .collect();
        assert_eq!(all.len(), 1);
        assert_eq!(all[0].verdict, Some("improved"));
        let by: Vec<_> = c
            .figures
            .iter()
            .filter(|f| f.host_state.is_some())
            .collect();
        assert_eq!(by.len(), 2, "{by:?}");
        // fast state: 810 / 800, interval [790/830, 840/780] around 1
        assert_eq!(by[0].host_state.as_deref(), Some("35-41 ns / 34-40 ns"));
        assert_eq!(by[0].verdict, Some("no change measurable"));
        assert!((by[0].coverage.unwrap() - 0.9375 * 0.9375).abs() < 1e-12);
        // slow state: one round now, so no verdict however the numbers fall
        assert_eq!(by[1].host_state.as_deref(), Some("210-230 ns / 225-225 ns"));
        assert_eq!(by[1].verdict, None);
        assert!(c.table().contains("too few rounds in this state"));
        // a state with no counterpart (another floor entirely) is not compared
        let odd = budget(
            810.0,
            [790.0, 840.0],
            state([90.0, 100.0], 810.0, [790.0, 840.0], 0.9375),
            state([600.0, 700.0], 1380.0, [1300.0, 1400.0], 0.9375),
        );
        let c = compare(BUDGET, &base, &odd);
        assert!(c.figures.iter().all(|f| f.host_state.is_none()));
    }

    #[test]
    fn another_machine_is_refused_naming_the_field() {
        let dir = std::env::temp_dir().join(format!("deltaloop-compare-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("base.json");
        std::fs::write(&p, run(1e-6, [1e-6, 1e-6], 200.0).to_string()).unwrap();
        let here = json!({"cpu": "Y", "cores": 2, "kernel": "6"});
        let e = load(&p, MIN_TS, &here).unwrap_err().to_string();
        assert!(e.contains("cpu 'X' there, 'Y' here"), "{e}");
        let same = json!({"cpu": "X", "cores": 2, "kernel": "6"});
        assert!(load(&p, MIN_TS, &same).is_ok());
        assert!(load(&p, BUDGET, &same)
            .unwrap_err()
            .to_string()
            .contains("no 'budgets' list"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
