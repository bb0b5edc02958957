//! What `run` and `run --replay` share: the Ctrl-C flag, and the checking and staging of `--record`,
//! `--trace` and `--out` (the trace as CSV, the tracking plot, the report).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

use anyhow::{Context, Result};

use crate::files::OutputSet;

/// The paths a run reads and writes, as far as its outputs are concerned: what [`check_trace_and_out`]
/// checks and [`stage_trace_and_out`] writes (from `run`'s flags, or `run --replay`'s).
#[derive(Debug, Clone, Default)]
pub(crate) struct OutputPaths {
    /// `--scenario FILE`.
    pub scenario: Option<PathBuf>,
    /// `--config FILE`.
    pub config: Option<PathBuf>,
    /// `--replay FILE`.
    pub replay: Option<PathBuf>,
    /// The file of `--plant replay:FILE`.
    pub plant_replay: Option<PathBuf>,
    /// `--record FILE`.
    pub record: Option<PathBuf>,
    /// `--trace FILE`.
    pub trace: Option<PathBuf>,
    /// `--trace-format` (none: by `--trace`'s extension).
    pub trace_format: Option<TraceFormat>,
    /// `--out DIR`.
    pub out: Option<PathBuf>,
    /// `--hlog FILE`.
    pub hlog: Option<PathBuf>,
}

/// The format of `--trace FILE`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TraceFormat {
    /// One CSV row per control period (what `--plant replay:FILE` reads back).
    Csv,
    /// MCAP (Foxglove, PlotJuggler): a channel per signal, JSON messages (`crate::export::mcap`).
    Mcap,
}

impl TraceFormat {
    /// The format of `--trace path`: `explicit` (`--trace-format`) if given, else by the extension
    /// (`.csv`, `.mcap`; none: CSV, as before there was a choice).
    ///
    /// # Errors
    /// Another extension without `--trace-format`, naming it and the two known.
    pub fn of(path: &Path, explicit: Option<TraceFormat>) -> Result<TraceFormat> {
        if let Some(f) = explicit {
            return Ok(f);
        }
        match path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()) {
            None => Ok(TraceFormat::Csv),
            Some(e) if e == "csv" => Ok(TraceFormat::Csv),
            Some(e) if e == "mcap" => Ok(TraceFormat::Mcap),
            Some(e) => anyhow::bail!(
                "--trace {}: unknown trace extension `.{e}`: it must be .csv or .mcap, or the format given \
                 by --trace-format csv|mcap",
                path.display()
            ),
        }
    }
}

static INTERRUPT: AtomicBool = AtomicBool::new(false);
static HANDLER: OnceLock<()> = OnceLock::new();

/// Installs the Ctrl-C handler once: it asks the running loop to stop cleanly.
pub fn interrupt_flag() -> &'static AtomicBool {
    HANDLER.get_or_init(|| {
        let _ = ctrlc::set_handler(|| INTERRUPT.store(true, Ordering::Relaxed));
    });
    &INTERRUPT
}

/// Checks the paths `--record FILE`, `--trace FILE` and `--out DIR` will write (creating the folder),
/// before the run: a bad one costs nothing, no two of them may be the same file (the later would
/// replace the earlier: a record lost under its own trace, say), and none may be a file the run reads
/// (`--scenario`, `--config` or the scenario's `robot.params_file` as `params_file`, `--replay`,
/// `--plant replay:FILE`). Returns the (empty) set the outputs go into, holding the `--out` folder's
/// lock ([`OutputSet::lock_folder`]) from now until it is committed or dropped.
///
/// # Errors
/// A path that cannot be written, a folder that cannot be created or is locked by another deltaloop,
/// or two outputs on one file or an output on an input, naming the flags.
pub(crate) fn check_trace_and_out(
    args: &OutputPaths,
    params_file: Option<&Path>,
) -> Result<OutputSet> {
    let mut inputs: Vec<(&str, PathBuf)> = Vec::new();
    let named = [
        ("--scenario", args.scenario.clone()),
        ("--config", args.config.clone()),
        ("robot.params_file", params_file.map(Path::to_path_buf)),
        ("--replay", args.replay.clone()),
        ("--plant replay:", args.plant_replay.clone()),
    ];
    for (flag, path) in named {
        if let Some(p) = path {
            inputs.push((flag, p));
        }
    }
    let mut outputs: Vec<(&str, PathBuf)> = Vec::new();
    if let Some(path) = &args.record {
        outputs.push(("--record", path.clone()));
    }
    if let Some(path) = &args.trace {
        outputs.push(("--trace", path.clone()));
    }
    if let Some(path) = &args.hlog {
        outputs.push(("--hlog", path.clone()));
    }
    let mut set = OutputSet::new();
    if let Some(dir) = &args.out {
        set.lock_folder("--out", dir)?;
        for name in OUT_FILES {
            outputs.push(("--out", dir.join(name)));
        }
    }
    crate::files::check_output_paths(&outputs, &inputs)?;
    if let Some(path) = &args.trace {
        TraceFormat::of(path, args.trace_format)?;
    }
    if let Some(p) = &args.plant_replay {
        if TraceFormat::of(p, None).ok() == Some(TraceFormat::Mcap) {
            anyhow::bail!(
                "--plant replay:{}: an MCAP trace; the counts are replayed from the CSV trace of a lockstep \
                 run (--trace FILE.csv)",
                p.display()
            );
        }
    }
    Ok(set)
}

/// Stages what `--trace FILE` and `--out DIR` ask for: the trace as CSV or MCAP, and in the folder the
/// CSV, the tracking plot and `report` as report.json. `plot` gives the trace's scale (counts per motor
/// radian, the D/A converter) and the plot's title; it is asked only for the folder or an MCAP trace.
///
/// # Errors
/// A trace that does not format, a plot that does not render, or a file that cannot be staged.
pub(crate) fn stage_trace_and_out(
    args: &OutputPaths,
    outputs: &mut OutputSet,
    trace: &crate::runtime::account::trace::Trace,
    report: &impl serde::Serialize,
    plot: impl FnOnce() -> Result<(crate::export::mcap::Scale, String)>,
) -> Result<()> {
    let csv = trace_csv(trace)?;
    let mut plot = Some(plot);
    let mut scale = None;
    let mut scale_of = || -> Result<(crate::export::mcap::Scale, String)> {
        if let Some(p) = plot.take() {
            scale = Some(p()?);
        }
        Ok(scale.clone().expect("set above"))
    };
    if let Some(path) = &args.trace {
        match TraceFormat::of(path, args.trace_format)? {
            TraceFormat::Csv => outputs.add(path, &csv).context("--trace")?,
            TraceFormat::Mcap => {
                let value = serde_json::to_value(report)?;
                let ts_ns = deltaloop_number::seconds_to_ns(value["ts_s"].as_f64().unwrap_or(0.0));
                let bytes = crate::export::mcap::write(trace, &scale_of()?.0, &value, ts_ns)?;
                outputs.add(path, &bytes).context("--trace")?;
            }
        }
    }
    if let Some(dir) = &args.out {
        outputs.add(&dir.join("trace.csv"), &csv)?;
        let (scale, title) = scale_of()?;
        let svg = crate::plot::trace::render(&trace.rows, scale.counts_per_rad, &title)?;
        outputs.add(&dir.join("tracking.svg"), svg.as_bytes())?;
        outputs.add(
            &dir.join("report.json"),
            serde_json::to_string_pretty(report)?.as_bytes(),
        )?;
    }
    Ok(())
}

/// The tracking plot's title: the scenario's `name`, then how it ran. `run` and `run --replay` give the
/// same (the replay's plot is the recorded run's).
pub(crate) fn plot_title(
    name: &str,
    placement: &str,
    mode: crate::runtime::Mode,
    policy: crate::runtime::Policy,
    ts_s: f64,
) -> String {
    format!(
        "{name}: {placement} {mode} {policy}, Ts = {:.1} us",
        ts_s * 1e6
    )
}

/// Stages `--hlog FILE`: the run's histograms ([`crate::runtime::RunReport::histograms`]) as
/// HdrHistogram's interval log from `start`: with `seconds` (the run's cuts), an interval per second of
/// each tag; without, one interval per tag, the run.
///
/// # Errors
/// A tag the format cannot hold (a bug), or a file that cannot be staged.
pub(crate) fn stage_hlog(
    path: &Path,
    outputs: &mut OutputSet,
    report: &crate::runtime::RunReport,
    start: std::time::SystemTime,
    what: &str,
    seconds: Option<crate::export::hlog::Seconds>,
) -> Result<()> {
    let comment = vec![format!(
        "deltaloop {} {what}: {} {} {}, Ts = {} ns, {} periods",
        env!("CARGO_PKG_VERSION"),
        report.placement,
        report.mode,
        report.policy,
        deltaloop_number::seconds_to_ns(report.ts_s),
        report.cycles
    )];
    let log = match seconds {
        Some(s) => {
            let (log, whole) = s.finish(report)?;
            if !whole.is_empty() {
                eprintln!(
                    "note: --hlog: {} have one interval, the run: their seconds did not add up to the \
                     run's histogram",
                    whole.join(", ")
                );
            }
            log.finish(
                start,
                &comment,
                "an interval per tag per second of the run (wall clock), the last one shorter",
            )?
        }
        None => {
            let run = std::time::Duration::from_secs_f64(report.cycles as f64 * report.ts_s);
            crate::export::hlog::write(&report.histograms, start, run, &comment)?
        }
    };
    outputs.add(path, &log).context("--hlog")?;
    Ok(())
}

/// Checks a benchmark's `--hlog FILE` before it runs: a regular file (or none yet) in a folder that
/// exists, not one of the benchmark's other outputs (`outputs`, with their flags) nor an input (`inputs`).
///
/// # Errors
/// The path's error, naming `--hlog` (and the other flag).
pub(crate) fn check_bench_hlog(
    path: &Path,
    mut outputs: Vec<(&str, PathBuf)>,
    inputs: &[(&str, PathBuf)],
) -> Result<()> {
    outputs.insert(0, ("--hlog", path.to_path_buf()));
    Ok(crate::files::check_output_paths(&outputs, inputs)?)
}

/// A benchmark's `--hlog` log, its comment naming `what` (the command and its rounds).
///
/// # Errors
/// Only on a bug (a tag the format cannot hold).
pub(crate) fn bench_hlog(rounds: &crate::export::hlog::Rounds, what: &str) -> Result<Vec<u8>> {
    let comment = vec![format!("deltaloop {} {what}", env!("CARGO_PKG_VERSION"))];
    Ok(rounds.finish(&comment)?)
}

/// What `--out DIR` writes into its folder.
pub(crate) const OUT_FILES: [&str; 3] = ["report.json", "trace.csv", "tracking.svg"];

/// The trace as CSV: one row per control period, motor side.
pub(crate) fn trace_csv(trace: &crate::runtime::account::trace::Trace) -> Result<Vec<u8>> {
    trace
        .to_csv()
        .map_err(|e| anyhow::anyhow!("trace CSV: {e}"))
}
