//! `--timeline` and the flight recorder's `--break-*` flags (`run`, and what flattens `run`'s flags):
//! their checks before the run, and their files after it (docs/looking-at-a-run.md, "Timelines" and "The
//! flight recorder").

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{bail, Context, Result};
use clap::Args;
use deltaloop_number::{Bound, OutOfRange};

use crate::cli::output::{OutputPaths, OUT_FILES};
use crate::files::OutputSet;
use crate::runtime::stage::stamps::{
    BreakSpec, Cause, Recorded, StampSpec, TimelineWindow, MAX_BREAK_COUNT, MAX_BREAK_LATENCY_NS,
    MAX_BREAK_PERIODS, MAX_TIMELINE_PERIODS,
};
use crate::runtime::{LoopSpec, Mode};

/// The timeline's periods when `--timeline-periods` is not given.
pub const DEFAULT_TIMELINE_PERIODS: u64 = 2_000;

/// A break's periods when `--break-periods` is not given.
pub const DEFAULT_BREAK_PERIODS: u64 = 200;

/// The flags of timelines and breaks.
#[derive(Debug, Args, Default, Clone)]
pub struct TimelineArgs {
    /// Write a timeline of the run (Chrome trace JSON, which Perfetto and chrome://tracing open): a track
    /// per worker, a span per step, flows from each frame's send to its receipt, gaps and misses. Real
    /// time only.
    #[arg(long, value_name = "FILE.json")]
    pub timeline: Option<PathBuf>,
    /// Periods the timeline holds, in [1, 100000] (default 2000): the run's last ones, or from
    /// --timeline-from.
    #[arg(long, value_name = "N", requires = "timeline")]
    pub timeline_periods: Option<u64>,
    /// The timeline's first period (default: the run's last --timeline-periods).
    #[arg(long, value_name = "P", requires = "timeline")]
    pub timeline_from: Option<u64>,
    /// Flight recorder: break at a sample whose sample-to-latch latency exceeds NS (1 to 1e9), writing
    /// break-P.json (its timeline) and break-P.txt into --break-dir, --out or the current folder. Real
    /// time only.
    #[arg(long, value_name = "NS")]
    pub break_latency_ns: Option<u64>,
    /// Flight recorder: break at a missed deadline, of any cause or only of the causes listed (own, os,
    /// host, unexplained; own_full_link: only the own misses of a full link, which own includes), as the
    /// loop sees them.
    #[arg(long, value_name = "CAUSE,...", num_args = 0..=1, default_missing_value = "any")]
    pub break_on_miss: Option<String>,
    /// Periods each break keeps, in [1, 10000] (default 200): its timeline ends 8 periods after the
    /// sample that broke.
    #[arg(long, value_name = "N")]
    pub break_periods: Option<u64>,
    /// Breaks to keep, in [1, 16] (default 1): the run stops after the last, and exits 3.
    #[arg(long, value_name = "K")]
    pub break_count: Option<u64>,
    /// The folder the break files go into (created if missing; default: --out, or the current folder).
    #[arg(long, value_name = "DIR")]
    pub break_dir: Option<PathBuf>,
}

/// The causes `--break-on-miss` names (`any`, or empty: every cause).
///
/// # Errors
/// An unknown cause, naming it and the known ones.
pub(crate) fn parse_causes(text: &str) -> Result<Vec<Cause>> {
    if text.is_empty() || text == "any" {
        return Ok(Vec::new());
    }
    text.split(',')
        .map(|c| {
            Cause::parse(c.trim()).with_context(|| {
                format!(
                    "--break-on-miss {}: unknown cause `{}`: the causes are own, own_full_link, os, host \
                     and unexplained (or any)",
                    deltaloop_number::cut(text),
                    deltaloop_number::cut(c)
                )
            })
        })
        .collect()
}

impl TimelineArgs {
    /// Whether any flight recorder flag is given.
    fn breaks(&self) -> bool {
        self.break_latency_ns.is_some() || self.break_on_miss.is_some()
    }

    /// The stamps these flags ask of the run `spec` (none: no flag), checked before it: each count
    /// within its bound, a real-time run, and the timeline's path (`paths`: the run's other outputs and
    /// its inputs) a regular file or none yet, no other output's. (With `--record` too: the stamps are
    /// rings of their own, beside the taps the recorder drains.)
    ///
    /// # Errors
    /// The flag and the bound it breaks, or the path's error.
    pub(crate) fn check(
        &self,
        spec: &LoopSpec,
        paths: &OutputPaths,
        params_file: Option<&Path>,
    ) -> Result<Option<StampSpec>> {
        if !self.breaks() {
            if let Some((flag, _)) = [
                ("--break-periods", self.break_periods),
                ("--break-count", self.break_count),
            ]
            .into_iter()
            .find(|f| f.1.is_some())
            {
                bail!("{flag} needs --break-latency-ns or --break-on-miss: it says what each break keeps");
            }
            if self.break_dir.is_some() {
                bail!("--break-dir needs --break-latency-ns or --break-on-miss: it is where the breaks go");
            }
        }
        if self.timeline.is_none() && !self.breaks() {
            return Ok(None);
        }
        let what = if self.timeline.is_some() {
            "--timeline"
        } else {
            "the flight recorder (--break-*)"
        };
        if spec.mode == Mode::Lockstep {
            bail!(
                "{what} needs --mode realtime: a lockstep run keeps no stamps (its steps run in virtual \
                 time, with no release or deadline for a timeline to show)"
            );
        }
        let timeline = match &self.timeline {
            Some(_) => {
                let periods = self.timeline_periods.unwrap_or(DEFAULT_TIMELINE_PERIODS);
                OutOfRange::test(
                    "--timeline-periods ",
                    periods,
                    "",
                    Bound::Within(1u32.into(), MAX_TIMELINE_PERIODS.into()),
                    "",
                )?;
                if let Some(p) = self.timeline_from {
                    OutOfRange::test(
                        "--timeline-from ",
                        p,
                        "",
                        Bound::Below(spec.cycles.into()),
                        " (the run's periods)",
                    )?;
                    if self.breaks() {
                        bail!(
                            "--timeline-from with --break-*: not both (the flight recorder keeps the last \
                             periods, the timeline from {p} would need the first)"
                        );
                    }
                }
                Some(TimelineWindow {
                    periods,
                    from: self.timeline_from,
                })
            }
            None => None,
        };
        let breaks = match self.breaks() {
            true => {
                if let Some(ns) = self.break_latency_ns {
                    OutOfRange::test(
                        "--break-latency-ns ",
                        ns,
                        "",
                        Bound::Within(1u32.into(), MAX_BREAK_LATENCY_NS.into()),
                        " (ns of sample-to-latch latency)",
                    )?;
                }
                let periods = self.break_periods.unwrap_or(DEFAULT_BREAK_PERIODS);
                OutOfRange::test(
                    "--break-periods ",
                    periods,
                    "",
                    Bound::Within(1u32.into(), MAX_BREAK_PERIODS.into()),
                    "",
                )?;
                if let Some(ns) = self.break_latency_ns {
                    // The plant's worker sees a latency break, `seen` periods after its sample while it
                    // runs, and the rings keep that many periods more than the window
                    // (`StampSpec::ring_len`): a running plant's break keeps every worker's window. One
                    // the plant sees late, its own worker held (a stall, the host), keeps the other
                    // workers' periods only for a hold under about periods + seen + 18 periods: no ring
                    // length bounds a hold, so this says what a short window tolerates.
                    let seen = ns.div_ceil(spec.ts_ns.max(1));
                    if seen >= periods {
                        eprintln!(
                            "warning: --break-latency-ns {ns} is {seen} periods of Ts, --break-periods \
                             {periods} fewer: a break is seen by the plant's worker, and one it sees \
                             late (that worker held by a stall or the host) keeps the other workers' \
                             periods of its window only for a hold under about {} periods; give \
                             --break-periods above {seen} to keep them through longer holds",
                            periods + seen + 18
                        );
                    }
                }
                let count = self.break_count.unwrap_or(1);
                OutOfRange::test(
                    "--break-count ",
                    count,
                    "",
                    Bound::Within(1u32.into(), MAX_BREAK_COUNT.into()),
                    "",
                )?;
                Some(BreakSpec {
                    latency_ns: self.break_latency_ns,
                    on_miss: self
                        .break_on_miss
                        .as_deref()
                        .map(parse_causes)
                        .transpose()?,
                    periods,
                    count,
                })
            }
            false => None,
        };
        if let Some(path) = &self.timeline {
            let (mut outputs, inputs) = others(paths, params_file);
            outputs.push(("--timeline", path.clone()));
            crate::files::check_output_paths(&outputs, &inputs)?;
        }
        if let Some(dir) = &self.break_dir {
            if dir.exists() && !dir.is_dir() {
                bail!(
                    "--break-dir {}: not a folder (the break files go into it)",
                    dir.display()
                );
            }
            std::fs::create_dir_all(dir)
                .with_context(|| format!("--break-dir {}: creating the folder", dir.display()))?;
        }
        Ok(Some(StampSpec { timeline, breaks }))
    }
}

/// Paths, each with the flag that names it.
type Flagged = Vec<(&'static str, PathBuf)>;

/// The run's other outputs and its inputs, with their flags, for the path checks.
fn others(paths: &OutputPaths, params_file: Option<&Path>) -> (Flagged, Flagged) {
    let mut outputs = Vec::new();
    for (flag, p) in [
        ("--record", &paths.record),
        ("--trace", &paths.trace),
        ("--hlog", &paths.hlog),
    ] {
        if let Some(p) = p {
            outputs.push((flag, p.clone()));
        }
    }
    if let Some(dir) = &paths.out {
        for name in OUT_FILES {
            outputs.push(("--out", dir.join(name)));
        }
    }
    let mut inputs = Vec::new();
    for (flag, p) in [
        ("--scenario", paths.scenario.clone()),
        ("--config", paths.config.clone()),
        ("robot.params_file", params_file.map(Path::to_path_buf)),
        ("--plant replay:", paths.plant_replay.clone()),
    ] {
        if let Some(p) = p {
            inputs.push((flag, p));
        }
    }
    (outputs, inputs)
}

/// A run the flight recorder stopped at its last break: its outputs are written; deltaloop exits
/// [`Broke::EXIT_CODE`].
#[derive(Debug, Clone, thiserror::Error, serde::Serialize)]
#[error("the run stopped at its last break (sample {sample}): {} written", .files.join(", "))]
pub struct Broke {
    /// The last break's sample.
    pub sample: u64,
    /// The break files written.
    pub files: Vec<String>,
}

impl Broke {
    /// The exit code of a run a break stopped.
    pub const EXIT_CODE: u8 = 3;
}

/// The stop of the last run whose break files were written, for `run` to exit with.
static STOPPED: Mutex<Option<Broke>> = Mutex::new(None);

/// Takes the stop of the last run a break stopped, if one did.
pub fn take_stopped() -> Option<Broke> {
    STOPPED.lock().ok().and_then(|mut s| s.take())
}

/// What `stage` put into the outputs, to name once they are written.
#[derive(Debug, Default)]
pub struct Staged {
    breaks: Vec<(u64, PathBuf, PathBuf)>,
    stopped: bool,
}

impl Staged {
    /// Names the break files on standard error (after the outputs are committed), and keeps the stop
    /// for `run`'s exit code when the last break stopped the run.
    pub fn announce(self) {
        for (s, json, txt) in &self.breaks {
            eprintln!(
                "break at sample {s}: {} and {}",
                json.display(),
                txt.display()
            );
        }
        if self.stopped {
            if let (Some(last), Ok(mut slot)) = (self.breaks.last(), STOPPED.lock()) {
                *slot = Some(Broke {
                    sample: last.0,
                    files: self
                        .breaks
                        .iter()
                        .flat_map(|b| [b.1.display().to_string(), b.2.display().to_string()])
                        .collect(),
                });
            }
        }
    }
}

/// Stages the timeline and every break's two files into `outputs` (the breaks into `--break-dir`, else
/// `--out`, else the current folder), after the run `rec` of `spec`, whose title is `title`.
///
/// # Errors
/// A break file's path that is not a regular file or is another output's, or a file that cannot be
/// staged.
pub(crate) fn stage(
    args: &TimelineArgs,
    spec: &StampSpec,
    rec: &Recorded,
    title: &str,
    outputs: &mut OutputSet,
    paths: &OutputPaths,
    params_file: Option<&Path>,
) -> Result<Staged> {
    if let (Some(path), Some(w)) = (&args.timeline, &rec.timeline) {
        let v = crate::export::timeline::chrome_trace(rec, w, title);
        outputs
            .add(path, serde_json::to_string(&v)?.as_bytes())
            .context("--timeline")?;
    }
    let mut staged = Staged::default();
    if rec.breaks.is_empty() {
        return Ok(staged);
    }
    let dir = args
        .break_dir
        .clone()
        .or_else(|| paths.out.clone())
        .unwrap_or_else(|| PathBuf::from("."));
    let (mut others, inputs) = others(paths, params_file);
    if let Some(t) = &args.timeline {
        others.push(("--timeline", t.clone()));
    }
    for (b, w) in &rec.breaks {
        let json = dir.join(format!("break-{}.json", b.sample));
        let txt = dir.join(format!("break-{}.txt", b.sample));
        others.push(("a break's timeline", json.clone()));
        others.push(("a break's text", txt.clone()));
        let title = format!("{title}: break at sample {}", b.sample);
        let v = crate::export::timeline::chrome_trace(rec, w, &title);
        staged.breaks.push((b.sample, json, txt));
        let (_, json, txt) = staged.breaks.last().expect("pushed");
        crate::files::check_output_paths(&others, &inputs)?;
        outputs.add(json, serde_json::to_string(&v)?.as_bytes())?;
        outputs.add(
            txt,
            crate::export::timeline::break_text(rec, b, w).as_bytes(),
        )?;
    }
    staged.stopped = spec
        .breaks
        .as_ref()
        .is_some_and(|s| rec.breaks.len() as u64 >= s.count);
    Ok(staged)
}

/// `budget --timeline`: the timeline of one more run after the rounds (the breakdown's configurations are
/// many runs each; the timeline is of one).
#[derive(Debug, Args, Default, Clone)]
pub struct BudgetTimelineArgs {
    /// Write a timeline (Chrome trace JSON: Perfetto, chrome://tracing) of one more run after the rounds:
    /// the first configuration of the tables (the first of --placements with the first of --policies),
    /// at the breakdown's Ts and periods.
    #[arg(long, value_name = "FILE.json")]
    pub timeline: Option<PathBuf>,
    /// Periods the timeline holds, in [1, 100000] (default 2000): the run's last ones, or from
    /// --timeline-from.
    #[arg(long, value_name = "N", requires = "timeline")]
    pub timeline_periods: Option<u64>,
    /// The timeline's first period (default: the run's last --timeline-periods).
    #[arg(long, value_name = "P", requires = "timeline")]
    pub timeline_from: Option<u64>,
}

impl BudgetTimelineArgs {
    /// The run `budget --timeline` makes: the first runtime configuration of `targets`, and its stamps,
    /// checked before any run (none: no `--timeline`). `outputs` and `inputs` are the budget's other
    /// files, with their flags.
    ///
    /// # Errors
    /// No runtime configuration (the plain loop keeps no stamps), a count past its bound, or the path's
    /// error.
    pub(crate) fn check(
        &self,
        targets: &[crate::bench::probe::Target],
        cycles: u64,
        mut outputs: Vec<(&str, PathBuf)>,
        inputs: &[(&str, PathBuf)],
    ) -> Result<Option<(crate::bench::probe::Target, StampSpec)>> {
        let Some(path) = &self.timeline else {
            return Ok(None);
        };
        let Some(target) = targets
            .iter()
            .find(|t| matches!(t, crate::bench::probe::Target::Runtime { .. }))
        else {
            bail!(
                "--timeline {}: the plain loop keeps no stamps, and no runtime configuration is measured \
                 (give --placements)",
                path.display()
            );
        };
        let periods = self.timeline_periods.unwrap_or(DEFAULT_TIMELINE_PERIODS);
        OutOfRange::test(
            "--timeline-periods ",
            periods,
            "",
            Bound::Within(1u32.into(), MAX_TIMELINE_PERIODS.into()),
            "",
        )?;
        if let Some(p) = self.timeline_from {
            OutOfRange::test(
                "--timeline-from ",
                p,
                "",
                Bound::Below(cycles.into()),
                " (the run's periods, --cycles)",
            )?;
        }
        outputs.push(("--timeline", path.clone()));
        crate::files::check_output_paths(&outputs, inputs)?;
        let spec = StampSpec {
            timeline: Some(TimelineWindow {
                periods,
                from: self.timeline_from,
            }),
            breaks: None,
        };
        Ok(Some((target.clone(), spec)))
    }

    /// Runs `target` once at `ts_ns` for `cycles` periods as `setup` says, keeping `spec`'s stamps, and
    /// stages its timeline into `outputs`.
    ///
    /// # Errors
    /// The run's, or a file that cannot be staged.
    pub(crate) fn run_and_stage(
        &self,
        (target, spec): &(crate::bench::probe::Target, StampSpec),
        ts_ns: u64,
        cycles: u64,
        setup: &crate::bench::probe::RunSetup,
        outputs: &mut OutputSet,
    ) -> Result<()> {
        let Some(path) = &self.timeline else {
            return Ok(());
        };
        let s = crate::bench::probe::scenario(target, ts_ns, cycles, setup.load_ns)?;
        let mut built = s.build(false, setup.harden)?;
        built.spec.wait = setup.wait;
        if let Some(r) = &setup.replay {
            built.spec.replay = Some(r.counts.clone());
        }
        let never = std::sync::atomic::AtomicBool::new(false);
        let (_, rec) = crate::runtime::run::run_loop_stamped(
            &built.spec,
            built.nodes,
            |_| {},
            &never,
            crate::runtime::run::Taps::default(),
            Some(spec),
        )
        .with_context(|| format!("--timeline: running {target} at Ts = {ts_ns} ns"))?;
        let rec = rec.context("--timeline: the run kept no stamps")?;
        let w = rec.timeline.as_ref().context("--timeline: no window")?;
        let title = format!(
            "budget --timeline: {target}, Ts = {:.1} us",
            ts_ns as f64 * 1e-3
        );
        let v = crate::export::timeline::chrome_trace(&rec, w, &title);
        outputs
            .add(path, serde_json::to_string(&v)?.as_bytes())
            .context("--timeline")?;
        Ok(())
    }
}
