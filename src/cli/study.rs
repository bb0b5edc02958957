//! `deltaloop study`: what the cycle time buys (section V's law in the nonlinear loop). See
//! `docs/sampling-study.md`.

use deltaloop_sim::delta::Configuration;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use deltaloop_number::{Bound, OutOfRange};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::Value;

use crate::files::{write_atomic, OutputSet};
use crate::runtime::Policy;
use crate::study::lockstep::MAX_DELAY_PERIODS;
use crate::study::shard::{self, Shard};
use crate::study::{counts_per_rad, policy_delay_periods, robustness, section_v, ts_curve, xr_max};

/// The most sampling times one `--ts` list takes.
pub const MAX_TS_VALUES: usize = 64;
/// The shortest sampling time a study takes, s (below it, one 0.3 s run is over 300 000 periods).
pub const MIN_TS_S: f64 = 1e-6;
/// The longest, s (10 ms: the section V loop at wn 62.8 rad/s is sampled far too slowly beyond).
pub const MAX_TS_S: f64 = 1e-2;

/// `deltaloop study`.
#[derive(Debug, Args)]
pub struct StudyArgs {
    /// The study.
    #[command(subcommand)]
    pub command: StudyCommand,
}

/// The studies.
#[derive(Debug, Subcommand)]
pub enum StudyCommand {
    /// The largest stable XR in the time domain, per sampling time, policy and configuration.
    XrMax(XrMaxArgs),
    /// Every case of the paper's Figs. 8, 9, 10 (four feedforward labels each): table, JSON, SVGs.
    SectionV(SectionVArgs),
    /// Tracking error against the sampling time, 1 ms down to this machine's shortest.
    TsCurve(TsCurveArgs),
    /// The paper's designs against a payload (0-1 kg) and the drive inertia (-50 % to +100 %).
    Robustness(RobustnessArgs),
    /// Joins the JSON of `--shard K/N` runs into the whole sweep's JSON.
    Merge(MergeArgs),
}

/// `deltaloop study robustness`.
#[derive(Debug, Args)]
pub struct RobustnessArgs {
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write `robustness.json`, `robustness.txt` and `robustness.svg` into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// `deltaloop study ts-curve`.
#[derive(Debug, Args)]
pub struct TsCurveArgs {
    /// Sampling times, s (comma-separated; default 1 ms down to 2.5 us with the paper's three).
    #[arg(
        long,
        value_name = "S,...",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    pub ts: Vec<f64>,
    /// Add the work-bound sampling time of each placement and policy of a `bench min-ts --json` file.
    #[arg(long, value_name = "BENCH.json")]
    pub from_bench: Option<PathBuf>,
    /// Add a real-time run's measured timing from its `deltaloop run --json` report.
    #[arg(long, value_name = "REPORT.json")]
    pub from_run: Option<PathBuf>,
    /// Keep the filter at the paper's 200 pi rad/s (no sweep).
    #[arg(long)]
    pub no_svf_sweep: bool,
    /// Run only shard K of N of the sources (`deltaloop study merge` joins them).
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write `ts-curve.json`, `ts-curve.txt` and `ts-curve.svg` into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// `deltaloop study section-v`.
#[derive(Debug, Args)]
pub struct SectionVArgs {
    /// Write `section-v.json`, `section-v.txt` and one SVG per figure panel into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `deltaloop study xr-max`.
#[derive(Debug, Args)]
pub struct XrMaxArgs {
    /// Sampling times, s (comma-separated).
    #[arg(long, value_name = "S,...", value_delimiter = ',', allow_negative_numbers = true,
          default_values_t = vec![0.3e-3, 0.2e-3, 0.16e-3])]
    pub ts: Vec<f64>,
    /// `chained`, `pipelined` (comma-separated for both).
    #[arg(
        long,
        value_name = "POLICY,...",
        value_delimiter = ',',
        default_value = "pipelined"
    )]
    pub policy: Vec<Policy>,
    /// A command delay other than the policy's, sampling periods (fractional allowed).
    #[arg(long, value_name = "D", allow_negative_numbers = true)]
    pub delay_periods: Option<f64>,
    /// `sole-arm`, `whole-robot` (comma-separated for both).
    #[arg(
        long,
        value_name = "CONFIG,...",
        value_delimiter = ',',
        default_value = "sole-arm"
    )]
    pub configuration: Vec<Configuration>,
    /// Run only shard K of N of the sweep (`deltaloop study merge` joins them).
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Skip the ablation runs where time domain and linear disagree by more than 15 %.
    #[arg(long)]
    pub no_ablations: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write the JSON here (all or nothing).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// `deltaloop study merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The shards' JSON files.
    #[arg(required = true, value_name = "SHARD.json")]
    pub files: Vec<PathBuf>,
    /// Write the merged JSON here instead of stdout (all or nothing).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Runs a study.
///
/// # Errors
/// Bad input (named), a run that cannot be built, a study whose every run faulted, an unwritable output.
pub fn run(a: &StudyArgs) -> Result<()> {
    match &a.command {
        StudyCommand::XrMax(x) => run_xr_max(x),
        StudyCommand::SectionV(x) => run_section_v(x),
        StudyCommand::TsCurve(x) => run_ts_curve(x),
        StudyCommand::Robustness(x) => run_robustness(x),
        StudyCommand::Merge(m) => run_merge(m),
    }
}

/// Checks a `--ts` list: at most [`MAX_TS_VALUES`] values, each finite within `[MIN_TS_S, MAX_TS_S]` and
/// short enough for the state-variable filter at `svf_wn_rad_s` ([`check_filter_sampling`]).
///
/// # Errors
/// The first bad value, with the flag and the bound.
pub fn check_ts(flag: &str, ts: &[f64], svf_wn_rad_s: f64) -> Result<()> {
    if ts.is_empty() {
        bail!("{flag}: no sampling time given");
    }
    OutOfRange::test(
        format!("{flag}: "),
        ts.len(),
        " values",
        Bound::AtMost(MAX_TS_VALUES.into()),
        "",
    )?;
    for &t in ts {
        OutOfRange::test(
            format!("{flag} "),
            t,
            " s",
            Bound::Within(MIN_TS_S.into(), MAX_TS_S.into()),
            " s",
        )?;
        check_filter_sampling(flag, t, svf_wn_rad_s)?;
    }
    Ok(())
}

/// Checks that the state-variable filter at `svf_wn_rad_s` can be sampled every `ts_s` (s) by the rule
/// [`Svf::new`](deltaloop_nodes::svf::Svf::new) applies when a study's first run is built (`wn_f ts < pi`,
/// `ts` below [`nyquist_ts_s`](deltaloop_nodes::svf::nyquist_ts_s)), so that a study refuses such a `ts`
/// before it starts instead of failing in the middle of its sweep. `what` names the value (`--ts`).
///
/// # Errors
/// `ts_s` at or beyond the filter's bound, with the bound.
pub fn check_filter_sampling(what: &str, ts_s: f64, svf_wn_rad_s: f64) -> Result<()> {
    use deltaloop_nodes::svf::{nyquist_ts_s, Svf};
    if Svf::check_nyquist(svf_wn_rad_s, ts_s).is_err() {
        let bound = Bound::Below(nyquist_ts_s(svf_wn_rad_s).into());
        let why = format!(
            " s (pi/wn_f, where the state-variable filter, wn_f = {svf_wn_rad_s:.1} rad/s, reaches the \
             Nyquist frequency pi/ts)"
        );
        return Err(OutOfRange::new(format!("{what} "), ts_s, bound)
            .unit(" s")
            .note(why)
            .into());
    }
    Ok(())
}

/// Checks `--delay-periods`.
///
/// # Errors
/// Not finite or outside `[0, MAX_DELAY_PERIODS]`.
pub fn check_delay(d: Option<f64>) -> Result<()> {
    if let Some(d) = d {
        OutOfRange::test(
            "--delay-periods ",
            d,
            "",
            Bound::Within(0.0.into(), MAX_DELAY_PERIODS.into()),
            " periods",
        )?;
    }
    Ok(())
}

/// A progress bar on a terminal (stderr), hidden otherwise.
pub fn progress(len: u64, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs {elapsed}") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
}

/// The policies of a sweep with their delays (`custom` with `--delay-periods`).
fn policies(p: &[Policy], delay: Option<f64>) -> Vec<(&'static str, f64)> {
    match delay {
        Some(d) => vec![("custom", d)],
        None => p
            .iter()
            .map(|&p| {
                (
                    match p {
                        Policy::Chained => "chained",
                        Policy::Pipelined => "pipelined",
                    },
                    policy_delay_periods(p),
                )
            })
            .collect(),
    }
}

fn run_xr_max(a: &XrMaxArgs) -> Result<()> {
    let search = xr_max::Search::default();
    check_ts("--ts", &a.ts, search.svf_wn_rad_s)?;
    check_delay(a.delay_periods)?;
    let shard = a.shard.as_deref().map(Shard::parse).transpose()?;
    if a.policy.is_empty() || a.configuration.is_empty() {
        bail!("--policy and --configuration need at least one value each");
    }
    let all = xr_max::points(
        &a.ts,
        &policies(&a.policy, a.delay_periods),
        &a.configuration,
    );
    let mine = match shard {
        Some(s) => s.select(&all),
        None => all.iter().copied().enumerate().collect(),
    };
    // every flag that shapes the rows (`study merge` refuses shards whose settings differ)
    let settings = serde_json::json!({
        "command": "study xr-max",
        "ts": a.ts,
        // the policies as the rows take them: `--delay-periods` replaces `--policy`, so two shards that
        // differ only in a `--policy` the delay overrides are of the same sweep
        "policies": policies(&a.policy, a.delay_periods)
            .iter()
            .map(|(policy, delay)| serde_json::json!({ "policy": policy, "delay_periods": delay }))
            .collect::<Vec<_>>(),
        "configuration": a.configuration.iter().map(|c| c.key()).collect::<Vec<_>>(),
        "no_ablations": a.no_ablations,
    });
    // about 12 runs per point; the bar's length grows if a search needs more
    let pb = progress(12 * mine.len() as u64, "xr-max");
    let tick = || pb.inc(1);
    let rows = xr_max::run(&mine, &search, !a.no_ablations, &tick)?;
    pb.finish_and_clear();
    let doc = shard::shard_json(
        "results",
        serde_json::to_value(&rows)?,
        settings,
        shard,
        all.len(),
    );
    let table = table_or_empty_note(shard, all.len(), "points", a.json, || xr_max::table(&rows));
    emit(&doc, a.json, &table, a.out.as_deref())?;
    if !rows.is_empty() && rows.iter().all(|r| r.status == "faulted") {
        bail!("every run of the study faulted: no result");
    }
    Ok(())
}

/// The table of a study's rows; for a shard past the sweep's `points` (named `what`), which has no rows,
/// the line that says so instead (on stderr too under `--json`, whose JSON then holds no rows).
fn table_or_empty_note(
    shard: Option<Shard>,
    points: usize,
    what: &str,
    json: bool,
    table: impl FnOnce() -> String,
) -> String {
    match shard.and_then(|s| s.empty_note(points, what)) {
        Some(note) => {
            if json {
                eprintln!("{note}");
            }
            format!("{note}\n")
        }
        None => table(),
    }
}

/// Prints the table or the JSON, and writes the JSON to `out` if given.
fn emit(doc: &Value, json: bool, table: &str, out: Option<&Path>) -> Result<()> {
    let text = serde_json::to_string_pretty(doc)?;
    if let Some(p) = out {
        write_atomic(p, format!("{text}\n").as_bytes())
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if json {
        outln!("{text}")?;
    } else {
        out!("{table}")?;
    }
    Ok(())
}

fn run_merge(m: &MergeArgs) -> Result<()> {
    let mut docs = Vec::new();
    for f in &m.files {
        let v = read_json(f, "study merge")?;
        docs.push((f.display().to_string(), v));
    }
    let merged = shard::merge(&docs)?;
    let text = serde_json::to_string_pretty(&merged)?;
    match &m.out {
        Some(p) => write_atomic(p, format!("{text}\n").as_bytes())
            .with_context(|| format!("writing {}", p.display()))?,
        None => outln!("{text}")?,
    }
    Ok(())
}

/// A study's `--out` folder, locked ([`OutputSet::lock_folder`]) from before the study's runs until
/// [`emit_folder`] has its files in: another deltaloop writing the same folder is refused before the
/// runs, not after them.
struct OutFolder<'a> {
    dir: &'a Path,
    set: OutputSet,
}

/// Locks `--out`, if given, before the study's runs ([`OutFolder`]).
fn lock_out(out: Option<&Path>) -> Result<Option<OutFolder<'_>>> {
    out.map(|dir| {
        let mut set = OutputSet::new();
        set.lock_folder("--out", dir)?;
        Ok(OutFolder { dir, set })
    })
    .transpose()
}

/// Writes `<stem>.json` (the document), `<stem>.txt` (the table) and the `figures` into `out`'s folder,
/// all or none (`report::OutputSet`), then prints the document (`json`) or the table. ([`emit`] is the
/// same for a command whose `--out` is one JSON file.)
fn emit_folder(
    out: Option<OutFolder<'_>>,
    json: bool,
    stem: &str,
    doc: &Value,
    table: &str,
    figures: Vec<(String, Vec<u8>)>,
) -> Result<()> {
    let text = serde_json::to_string_pretty(doc)?;
    if let Some(OutFolder { dir, mut set }) = out {
        set.add(
            &dir.join(format!("{stem}.json")),
            format!("{text}\n").as_bytes(),
        )?;
        set.add(&dir.join(format!("{stem}.txt")), table.as_bytes())?;
        for (name, bytes) in &figures {
            set.add(&dir.join(name), bytes)?;
        }
        set.commit().context("--out")?;
    }
    if json {
        outln!("{text}")?;
    } else {
        out!("{table}")?;
    }
    Ok(())
}

fn run_section_v(a: &SectionVArgs) -> Result<()> {
    let n = (section_v::PANELS.len() * 4) as u64;
    let out = lock_out(a.out.as_deref())?;
    let pb = progress(n, "section-v");
    let tick = || pb.inc(1);
    let (rows, runs) = section_v::run(&tick)?;
    pb.finish_and_clear();
    let doc = serde_json::json!({ "runs": rows });
    let table = section_v::table(&rows);
    let mut files = Vec::new();
    if a.out.is_some() {
        for (i, panel) in section_v::PANELS.iter().enumerate() {
            let labelled: Vec<(String, &crate::study::lockstep::LoopRun)> = (0..4)
                .map(|l| {
                    let r = &rows[4 * i + l];
                    let err = r
                        .outcome
                        .max_abs_error_counts
                        .map_or("faulted".to_string(), |e| format!("{e:.0} counts"));
                    (format!("{} ({err})", FF_NAMES[l]), &runs[4 * i + l])
                })
                .collect();
            let svg = crate::plot::study::panel_svg(panel.caption, &labelled, counts_per_rad())?;
            files.push((format!("{}.svg", panel.name), svg.into_bytes()));
        }
    }
    emit_folder(out, a.json, "section-v", &doc, &table, files)?;
    if rows
        .iter()
        .all(|r| r.outcome.max_abs_error_counts.is_none())
    {
        bail!("every run of the study faulted: no result");
    }
    Ok(())
}

/// The paper's feedforward labels 1-4, spelled out.
pub const FF_NAMES: [&str; 4] = [
    "1 none",
    "2 static friction",
    "3 velocity + acceleration",
    "4 both",
];

/// The longest JSON document `study ts-curve --from-run/--from-bench` and `study merge` read, bytes
/// (256 MiB: a study's report is a few MB). Larger files, and anything that is not a regular file, are
/// refused before they are parsed ([`crate::input`]).
pub const MAX_STUDY_JSON_BYTES: u64 = 256 << 20;

/// Reads the JSON document `path`, named by `flag` (see [`MAX_STUDY_JSON_BYTES`]).
fn read_json(path: &Path, flag: &str) -> Result<Value> {
    let text = crate::input::read_text(path, flag, MAX_STUDY_JSON_BYTES)?;
    serde_json::from_str(&text).with_context(|| format!("parsing {} as JSON", path.display()))
}

/// The paper's boards at 0.16 ms in deltaloop: the section V run of Fig. 10 (b), label 4, joint 1, counts.
fn paper_board_error_counts() -> Result<f64> {
    let panel = section_v::PANELS[5];
    let c = section_v::case(&panel, crate::study::Feedforward::Both);
    let r = crate::study::run_case(&c, &Default::default())?;
    Ok(r.max_abs_error_counts[0])
}

fn run_ts_curve(a: &TsCurveArgs) -> Result<()> {
    let ts = if a.ts.is_empty() {
        ts_curve::DEFAULT_GRID.to_vec()
    } else {
        a.ts.clone()
    };
    // every sampling time is studied with the paper's filter (the swept ones are faster only where they fit)
    let svf = crate::study::PAPER_SVF_WN_RAD_S;
    check_ts("--ts", &ts, svf)?;
    let shard = a.shard.as_deref().map(Shard::parse).transpose()?;
    let mut sources = ts_curve::grid_sources(&ts);
    // every flag that shapes the rows: the grid, the filter sweep, the sources each file gave
    let mut settings = serde_json::json!({
        "command": "study ts-curve",
        "ts": ts,
        "no_svf_sweep": a.no_svf_sweep,
        "from_bench": null,
        "from_run": null,
    });
    for (flag, file) in [("--from-bench", &a.from_bench), ("--from-run", &a.from_run)] {
        let Some(f) = file else { continue };
        let doc = read_json(f, flag)?;
        let name = f.display().to_string();
        let from = if flag == "--from-bench" {
            ts_curve::bench_sources(&doc, &name, MIN_TS_S, MAX_TS_S)?
        } else {
            ts_curve::run_sources(&doc, &name, MIN_TS_S, MAX_TS_S)?
        };
        for s in &from {
            check_filter_sampling(&format!("{name}: {}: ts_s", s.source), s.ts_s, svf)?;
        }
        settings[flag.trim_start_matches("--").replace('-', "_")] = serde_json::json!(from);
        sources.extend(from);
    }
    OutOfRange::test(
        "",
        sources.len(),
        " sampling times and delays",
        Bound::AtMost((4 * MAX_TS_VALUES).into()),
        "",
    )?;
    let mine: Vec<ts_curve::Source> = match shard {
        Some(s) => s.select(&sources).into_iter().map(|(_, x)| x).collect(),
        None => sources.clone(),
    };
    let steps: usize = mine
        .iter()
        .map(|s| ts_curve::svf_candidates(s.ts_s, !a.no_svf_sweep).len() + 1)
        .sum();
    let out = lock_out(a.out.as_deref())?;
    let pb = progress(steps as u64, "ts-curve");
    let tick = || pb.inc(1);
    let points = ts_curve::run(&mine, !a.no_svf_sweep, &tick)?;
    pb.finish_and_clear();
    let paper = paper_board_error_counts()?;
    // rows keep their place in the whole sweep (source, then filter), for merge
    let sweep = !a.no_svf_sweep;
    let counts: Vec<usize> = sources
        .iter()
        .map(|s| ts_curve::svf_candidates(s.ts_s, sweep).len())
        .collect();
    let offsets: Vec<usize> = counts
        .iter()
        .scan(0, |acc, c| {
            let o = *acc;
            *acc += c;
            Some(o)
        })
        .collect();
    let total: usize = counts.iter().sum();
    let mine_index: Vec<usize> = match shard {
        Some(s) => s.select(&sources).into_iter().map(|(i, _)| i).collect(),
        None => (0..sources.len()).collect(),
    };
    // `ts_curve::run` returns the points source by source, filter by filter, in `mine`'s order
    let indices: Vec<usize> = mine_index
        .iter()
        .flat_map(|&i| {
            let o = offsets[i];
            (0..counts[i]).map(move |n| o + n)
        })
        .collect();
    if indices.len() != points.len() {
        bail!(
            "internal: {} points for {} filters",
            points.len(),
            indices.len()
        );
    }
    let mut rows = Vec::new();
    for (p, i) in points.iter().zip(&indices) {
        let mut v = serde_json::to_value(p)?;
        v["index"] = serde_json::json!(i);
        rows.push(v);
    }
    let doc = shard::shard_json("points", Value::Array(rows), settings, shard, total);
    let table = table_or_empty_note(shard, sources.len(), "sources", a.json, || {
        ts_curve::table(&points, paper)
    });
    let figures = match &a.out {
        Some(_) => vec![("ts-curve.svg".into(), ts_curve_svg(&points)?.into_bytes())],
        None => Vec::new(),
    };
    emit_folder(out, a.json, "ts-curve", &doc, &table, figures)?;
    if !points.is_empty() && points.iter().all(|p| p.xr_max_time_domain.is_none()) {
        bail!("every search of the study failed at XR 5 (unstable or faulted): no result");
    }
    Ok(())
}

fn ts_curve_svg(points: &[ts_curve::TsPoint]) -> Result<String> {
    let mut upper = Vec::new();
    let mut lower = Vec::new();
    for policy in ["chained", "pipelined", "run"] {
        let mut pts: Vec<&ts_curve::TsPoint> = points
            .iter()
            .filter(|p| p.best && p.case.policy == policy && p.case.source == "grid")
            .collect();
        if policy == "run" {
            pts = points
                .iter()
                .filter(|p| p.best && p.case.policy == "run")
                .collect();
        }
        if pts.is_empty() {
            continue;
        }
        pts.sort_by(|a, b| a.case.ts_s.total_cmp(&b.case.ts_s));
        let ms = |p: &&ts_curve::TsPoint| p.case.ts_s * 1e3;
        upper.push((
            format!("{policy}, XR max (best filter)"),
            pts.iter().map(|p| (ms(p), p.xr_max_time_domain)).collect(),
        ));
        let paper_filter: Vec<(f64, Option<f64>)> = points
            .iter()
            .filter(|p| {
                p.case.policy == policy
                    && p.case.source == "grid"
                    && p.svf_wn_rad_s == crate::study::PAPER_SVF_WN_RAD_S
            })
            .map(|p| (p.case.ts_s * 1e3, p.xr_max_time_domain))
            .collect();
        if policy != "run" {
            upper.push((format!("{policy}, XR max (filter 200 pi)"), paper_filter));
        }
        lower.push((
            format!("{policy}, error at 0.8 XR max (counts)"),
            pts.iter()
                .map(|p| (ms(p), p.max_abs_error_counts))
                .collect(),
        ));
    }
    let marks = vec![(
        "paper (boards, lower bounds)".to_string(),
        crate::study::PAPER_XR_BY_TS
            .iter()
            .map(|&(t, x)| (t * 1e3, x))
            .collect(),
    )];
    crate::plot::study::log_x_svg(
        "What the cycle time buys: whole robot, P-P-PI, section V move",
        "sampling time Ts (ms)",
        "largest stable XR",
        &upper,
        &marks,
        "max |error| joint 1 (counts)",
        &lower,
        true,
    )
    .map_err(Into::into)
}

fn run_robustness(a: &RobustnessArgs) -> Result<()> {
    let n = robustness::DESIGNS.len()
        * (robustness::PAYLOADS_KG.len() + robustness::INERTIA_SCALES.len());
    let out = lock_out(a.out.as_deref())?;
    let pb = progress(n as u64, "robustness");
    let tick = || pb.inc(1);
    let rows = robustness::run(&tick)?;
    pb.finish_and_clear();
    let doc = serde_json::json!({ "runs": rows });
    let table = robustness::table(&rows);
    let mut figures = Vec::new();
    if a.out.is_some() {
        let mut curves = Vec::new();
        for d in robustness::DESIGNS {
            let pick =
                |varied: &str, x: fn(&robustness::RobustRow) -> f64| -> Vec<(f64, Option<f64>)> {
                    rows.iter()
                        .filter(|r| r.design == d.name && r.varied == varied)
                        .map(|r| (x(r), r.max_abs_error_counts.filter(|_| r.stable)))
                        .collect()
                };
            curves.push((
                format!("{}, payload (kg)", d.name),
                pick("payload", |r| r.payload_kg),
            ));
            curves.push((
                format!("{}, drive inertia (x identified)", d.name),
                pick("inertia", |r| r.inertia_scale),
            ));
        }
        let svg = crate::plot::study::lines_svg(
            "Robustness: the paper's designs against payload and drive inertia (unstable points left out)",
            "payload (kg) or drive inertia over the identified one",
            "max |error| joint 1 (counts)",
            &curves,
        )?;
        figures.push(("robustness.svg".into(), svg.into_bytes()));
    }
    emit_folder(out, a.json, "robustness", &doc, &table, figures)?;
    if rows.iter().all(|r| r.max_abs_error_counts.is_none()) {
        bail!("every run of the study faulted: no result");
    }
    Ok(())
}
