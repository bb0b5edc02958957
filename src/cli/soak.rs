//! `deltaloop soak`: a long real-time run (1e8 periods by default) that checks, at its end, that every
//! sample is accounted for ([`crate::runtime::account::ledger`]), that every miss has a cause, and that resident
//! memory stayed flat from the first periods to the last. `--trace FILE.mcap` streams the trace while it
//! runs ([`crate::export::mcap_stream`]), bounded by `--trace-max-mb`.

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use clap::Args;
use serde::Serialize;

use crate::cli::output::TraceFormat;
use crate::cli::run::{execute_streaming, failure, scenario_of, Interrupted, RunArgs};
use crate::cli::stream::{trace_line, StreamedTrace};
use crate::cli::timeline::Broke;
use crate::export::mcap_stream::{Streamed, DEFAULT_MAX_MB, MAX_MAX_MB, MIN_MAX_MB};
use crate::runtime::account::ledger::Ledger;
use crate::runtime::{Mode, RunReport};
use crate::scenario::Scenario;
use deltaloop_number::{short, Bound, OutOfRange};

/// Periods of a soak unless `--cycles` says otherwise.
pub const SOAK_PERIODS: u64 = 100_000_000;

/// Readings of resident memory a soak needs: the first one second into the loop (its buffers allocated
/// and touched), the next a second later, so that growth is measured over one second at least.
pub const SOAK_MIN_READINGS: u64 = 2;

/// The shortest soak, s of loop time (`cycles * ts`): the [`SOAK_MIN_READINGS`] readings come one second
/// into the loop and a second after that, each at the first progress report (every 200 ms) past its
/// time, i.e. by 2.6 s after the loop started at the latest; 3 s leaves 0.4 s for a late start or a slow
/// report. A shorter soak is refused before it runs.
pub const SOAK_MIN_LOOP_S: f64 = 3.0;

/// What `soak --help` says after the flags: the flight recorder's files and the exit codes, in order.
const SOAK_AFTER_HELP: &str = "\
Flight recorder: --break-latency-ns NS and --break-on-miss [CAUSE,...] (with --break-periods N,
--break-count K and --break-dir DIR) as in `run`: at the first sample that breaks the threshold the soak
writes break-P.json (a timeline of the periods before it) and break-P.txt into --break-dir (default: the
current folder; a soak has no --out), names them on standard error, and stops; with --break-count K it goes
on and stops at the K-th break. Every output (--trace, --hlog, the report) is written before it exits.
With the main job's --overrun skip a skipped period has no latch at all, so --break-latency-ns breaks at
the first one (a worker that starts late, say); --overrun catch-up, or --break-on-miss own, does not.

Exit codes, the first that applies: 130 if Ctrl-C stopped it; 2 if a check failed (a broken ledger, a
miss without a cause, memory growth, too few memory readings, a failed run), a break or not; 3 if a break
stopped it and every check passed; 0 if it ran to its end and passed.";

/// Flags of `deltaloop soak`: those of `run` (the main job's scenario and defaults, in real time; here
/// `--cycles` defaults to 1e8 and, as in the main job, SCHED_FIFO 50 + mlockall, `--overrun skip` and
/// `--wait hybrid`: [`RunArgs::with_main_job_setup`]; the flight recorder's `--break-*` too, checked as
/// `run` checks them),
/// and the memory bound.
#[derive(Debug, Args, Clone)]
#[command(after_help = SOAK_AFTER_HELP)]
pub struct SoakArgs {
    /// The flags of `run`.
    #[command(flatten)]
    pub run: RunArgs,
    /// Do not ask for SCHED_FIFO and mlockall (the soak asks for them by default, as the main job does).
    #[arg(long)]
    pub no_harden: bool,
    /// Largest growth of resident memory allowed from the first second of the loop to its end, kB.
    #[arg(long, value_name = "KB", default_value_t = 1024)]
    pub rss_growth_kb: u64,
    /// The bound of `--trace FILE.mcap`'s size, MB (10^6 bytes; 2 to 16384, default 1024): the trace is
    /// streamed while the soak runs, and rows past the bound are counted, not written.
    #[arg(long, value_name = "MB", requires = "trace")]
    pub trace_max_mb: Option<u64>,
}

/// The streamed trace `soak --trace` asks for, checked before the run: an MCAP file (the soak streams
/// no CSV), not with `--record` (one writer drains the stages), a size bound within
/// [[`MIN_MAX_MB`], [`MAX_MAX_MB`]] MB. The path itself is checked with the run's other outputs.
fn streamed_trace(args: &SoakArgs) -> Result<Option<StreamedTrace>> {
    let ra = &args.run;
    let Some(path) = &ra.trace else {
        return Ok(None);
    };
    if TraceFormat::of(path, ra.trace_format)? != TraceFormat::Mcap {
        bail!(
            "--trace {}: a soak streams its trace as MCAP only (--trace FILE.mcap, or --trace-format \
             mcap); a CSV trace is `run`'s",
            path.display()
        );
    }
    if ra.record.is_some() {
        bail!("--trace with --record: a soak streams one of them, not both");
    }
    let mb = args.trace_max_mb.unwrap_or(DEFAULT_MAX_MB);
    OutOfRange::test(
        "--trace-max-mb ",
        mb,
        " MB",
        Bound::Within(MIN_MAX_MB.into(), MAX_MAX_MB.into()),
        " MB",
    )?;
    Ok(Some(StreamedTrace::new(path.clone(), mb * 1_000_000, true)))
}

/// Resident memory of this process and of each worker process, read now and then by this process while
/// the loop runs (never from a worker).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Rss {
    /// `VmRSS` one second into the loop (its buffers allocated and touched), kB.
    pub start_kb: u64,
    /// `VmRSS` at the last reading while the loop ran (at most a second before its end), kB.
    pub end_kb: u64,
    /// The largest `VmRSS` read in between, kB.
    pub max_kb: u64,
    /// Readings taken.
    pub readings: u64,
    /// With `--isolation process`: each worker process's, read by this process from
    /// `/proc/PID/status` at the same instants (empty: the workers are threads of this process).
    pub workers: Vec<WorkerRss>,
}

/// A worker process's resident memory, read by the parent (never by the worker).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct WorkerRss {
    /// Its pid.
    pub pid: u32,
    /// `VmRSS` at its first reading, kB.
    pub start_kb: u64,
    /// At its last, kB.
    pub end_kb: u64,
    /// The largest, kB.
    pub max_kb: u64,
    /// Readings taken.
    pub readings: u64,
}

impl WorkerRss {
    fn read(&mut self, kb: u64) {
        if self.readings == 0 {
            self.start_kb = kb;
        }
        self.end_kb = kb;
        self.max_kb = self.max_kb.max(kb);
        self.readings += 1;
    }
}

/// What `deltaloop soak --json` prints.
#[derive(Debug, Serialize)]
pub struct SoakReport<'a> {
    /// The run's report.
    pub run: &'a RunReport,
    /// Its accounts.
    pub ledger: &'a Ledger,
    /// Resident memory.
    pub rss: Rss,
    /// Growth allowed, kB.
    pub rss_growth_limit_kb: u64,
    /// Wall time of the whole run, s.
    pub wall_s: f64,
    /// Why the soak failed (empty: it passed).
    pub failures: Vec<String>,
    /// The streamed trace (`--trace FILE.mcap`; null: none): what it wrote, what a full ring lost, what
    /// came past its size bound.
    pub trace: Option<Streamed>,
    /// The flight recorder's stop (null: no break stopped the soak): the sample of its last break and
    /// the files written.
    pub stopped_by_break: Option<Broke>,
}

/// `VmRSS` of /proc/self/status, kB.
fn vm_rss_kb() -> Option<u64> {
    vm_rss_kb_of("self")
}

/// `VmRSS` of /proc/`who`/status (`self` or a pid), kB.
fn vm_rss_kb_of(who: &str) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{who}/status")).ok()?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Refuses a soak whose loop time (`cycles * ts` of `s`, the effective scenario the run is then given)
/// is shorter than [`SOAK_MIN_LOOP_S`], naming both and the product, before anything runs. A
/// sampling time out of its range is left to the run's own check (which names it and its bounds).
fn check_long_enough(ra: &RunArgs, s: &Scenario) -> Result<()> {
    let ts = s.timing.ts_s;
    if !(ts.is_finite() && ts > 0.0)
        || (s.timing.cycles == 0 && !(s.timing.duration_s.is_finite() && s.timing.duration_s > 0.0))
    {
        return Ok(());
    }
    let cycles = s.cycles();
    #[allow(clippy::cast_precision_loss)]
    let loop_s = cycles as f64 * ts;
    if loop_s < SOAK_MIN_LOOP_S {
        let periods = match (ra.cycles, ra.duration) {
            (Some(c), _) => format!("--cycles {c}"),
            (None, Some(d)) => format!("--duration {} s ({cycles} periods)", short(d)),
            (None, None) => format!("loop.cycles = {cycles}"),
        };
        let ts_from = if ra.ts.is_some() {
            "--ts"
        } else {
            "loop.ts_s ="
        };
        bail!(
            "{periods} x {ts_from} {} s = {} s of loop time: a soak runs for {} s at least (it needs \
             {SOAK_MIN_READINGS} readings of resident memory, one second into the loop and one a second \
             later); give more --cycles or a longer --ts",
            short(ts),
            short(loop_s),
            short(SOAK_MIN_LOOP_S)
        );
    }
    Ok(())
}

/// Runs `deltaloop soak`.
pub fn run(args: &SoakArgs) -> Result<()> {
    let mut ra = args.run.clone();
    if ra.mode == Some(Mode::Lockstep) {
        bail!("--mode lockstep: a soak is a real-time run (lockstep has nothing to soak)");
    }
    ra.mode = Some(Mode::Realtime);
    if ra.cycles.is_none() && ra.duration.is_none() {
        ra.cycles = Some(SOAK_PERIODS);
    }
    if ra.out.is_some() {
        bail!("--out keeps a row per period: a soak runs without it (--trace FILE.mcap streams the trace)");
    }
    let mut stream = streamed_trace(args)?;
    let ra = ra.with_main_job_setup(!args.no_harden);
    let scenario = scenario_of(&ra)?;
    check_long_enough(&ra, &scenario)?;
    let began = Instant::now();
    let mut rss = Rss::default();
    let mut next_read = began;
    let mut loop_start: Option<Instant> = None;
    let (report, laws) = execute_streaming(
        &ra,
        scenario,
        |k| {
            let now = Instant::now();
            if k > 0 && loop_start.is_none() {
                loop_start = Some(now);
            }
            let Some(t0) = loop_start else { return };
            if now < next_read || now < t0 + Duration::from_secs(1) {
                return;
            }
            next_read = now + Duration::from_secs(1);
            if let Some(kb) = vm_rss_kb() {
                if rss.readings == 0 {
                    rss.start_kb = kb;
                }
                rss.end_kb = kb;
                rss.max_kb = rss.max_kb.max(kb);
                rss.readings += 1;
            }
            // each worker process's, read from here (a worker reads nothing)
            for pid in crate::runtime::process::pids::live_worker_pids() {
                if let Some(kb) = vm_rss_kb_of(&pid.to_string()) {
                    let i = match rss.workers.iter().position(|w| w.pid == pid) {
                        Some(i) => i,
                        None => {
                            rss.workers.push(WorkerRss {
                                pid,
                                ..WorkerRss::default()
                            });
                            rss.workers.len() - 1
                        }
                    };
                    rss.workers[i].read(kb);
                }
            }
        },
        stream.as_mut(),
    )?;
    let trace = stream.and_then(|s| s.done);
    // a worker process the CLI thread never got to read (a busy machine) is named with no readings;
    // they are listed in the report's order of workers
    for w in &report.workers {
        if !w.lost && w.pid != std::process::id() && !rss.workers.iter().any(|r| r.pid == w.pid) {
            rss.workers.push(WorkerRss {
                pid: w.pid,
                ..WorkerRss::default()
            });
        }
    }
    rss.workers
        .sort_by_key(|r| report.workers.iter().position(|w| w.pid == r.pid));
    // a break that stopped the soak (its files are written, named on standard error)
    let broke = crate::cli::timeline::take_stopped();
    let wall_s = began.elapsed().as_secs_f64();
    let ledger = Ledger::of(&report);
    let mut failures: Vec<String> = ledger.broken.clone();
    if let Some(why) = failure(&report) {
        failures.push(format!("the run failed: {why}"));
    }
    if report.misses_by_cause.total() != report.deadline_misses {
        failures.push(format!(
            "{} misses but {} by cause",
            report.deadline_misses,
            report.misses_by_cause.total()
        ));
    }
    let growth = rss.max_kb.saturating_sub(rss.start_kb);
    if rss.readings < SOAK_MIN_READINGS {
        failures.push(format!(
            "{} reading(s) of resident memory where a soak needs {SOAK_MIN_READINGS} (one second into the \
             loop, then one a second) to measure its growth",
            rss.readings
        ));
    } else if growth > args.rss_growth_kb {
        failures.push(format!(
            "resident memory grew by {growth} kB ({} -> max {} kB), more than --rss-growth-kb {}",
            rss.start_kb, rss.max_kb, args.rss_growth_kb
        ));
    }
    for w in &rss.workers {
        let growth = w.max_kb.saturating_sub(w.start_kb);
        if w.readings < SOAK_MIN_READINGS {
            failures.push(format!(
                "{} reading(s) of worker process {}'s resident memory where a soak needs \
                 {SOAK_MIN_READINGS}",
                w.readings, w.pid
            ));
        } else if growth > args.rss_growth_kb {
            failures.push(format!(
                "worker process {}'s resident memory grew by {growth} kB ({} -> max {} kB), more than \
                 --rss-growth-kb {}",
                w.pid, w.start_kb, w.max_kb, args.rss_growth_kb
            ));
        }
    }
    let checks_failed =
        (!failures.is_empty()).then(|| format!("the soak failed: {}", failures.join("; ")));
    let interrupted = Interrupted::of("the soak", &report, checks_failed);
    if let Some(i) = &interrupted {
        failures.push(format!(
            "interrupted after {} of {} periods",
            i.done, i.requested
        ));
    }
    if ra.json {
        let out = SoakReport {
            run: &report,
            ledger: &ledger,
            rss,
            rss_growth_limit_kb: args.rss_growth_kb,
            wall_s,
            failures: failures.clone(),
            trace: trace.clone(),
            stopped_by_break: broke.clone(),
        };
        outln!("{}", serde_json::to_string_pretty(&out)?)?;
    } else {
        for l in &laws {
            outln!("{l}")?;
        }
        out!("{}", report.table())?;
        out!("{}", ledger.table())?;
        if let Some(t) = &trace {
            outln!("{}", trace_line(t))?;
        }
        outln!(
            "resident memory: {} kB one second in, {} kB at the end, {} kB at most ({} readings; growth {} kB, limit {} kB)",
            rss.start_kb, rss.end_kb, rss.max_kb, rss.readings, growth, args.rss_growth_kb
        )?;
        for w in &rss.workers {
            outln!(
                "worker process {}: {} kB one second in, {} kB at the end, {} kB at most ({} readings; growth {} kB)",
                w.pid,
                w.start_kb,
                w.end_kb,
                w.max_kb,
                w.readings,
                w.max_kb.saturating_sub(w.start_kb)
            )?;
        }
        outln!(
            "soak: {} periods in {:.1} s of wall time: {}{}",
            report.cycles,
            wall_s,
            if failures.is_empty() {
                "passed"
            } else {
                "FAILED"
            },
            broke.as_ref().map_or(String::new(), |b| format!(
                " (stopped by the flight recorder's break at sample {})",
                b.sample
            ))
        )?;
    }
    // the exit, as `soak --help` says: interrupted 130 (as `run`), whatever else failed; a failed check
    // 2, a break or not; a break that stopped a soak that passed 3
    if let Some(interrupted) = interrupted {
        return Err(interrupted.into());
    }
    if !failures.is_empty() {
        bail!("the soak failed: {}", failures.join("; "));
    }
    if let Some(broke) = broke {
        return Err(broke.into());
    }
    Ok(())
}
