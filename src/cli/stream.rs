//! A trace streamed while the loop runs (`soak --trace FILE.mcap`, and `run --trace FILE.mcap` without
//! `--record`): the control stage's rows and every stage's decisions go through their taps (preallocated
//! rings) to this thread, which writes them into the file ([`crate::export::mcap_stream`]) while the loop
//! runs on a thread of its own.

use std::path::PathBuf;

use anyhow::{anyhow, Context, Result};

use crate::cli::output::interrupt_flag;
use crate::export::mcap_stream::{StreamWriter, Streamed, RING_ROWS};
use crate::files::OutputSet;
use crate::runtime::account::trace::TraceRow;
use crate::runtime::run::{LoopSpec, Taps};
use crate::runtime::{Mode, Nodes, RunReport};

/// What a run with taps (`--record`, a streamed trace) keeps besides, and where its workers run.
#[derive(Clone, Copy, Default)]
pub struct RunWith<'a> {
    /// The stamps to keep (`--timeline`, `--break-*`).
    pub stamps: Option<&'a crate::runtime::stage::stamps::StampSpec>,
    /// With process isolation: the effective scenario the worker processes build their nodes from
    /// (none: the workers are threads).
    pub process: Option<&'a crate::scenario::Scenario>,
}

/// Runs the loop with its taps, in threads, or in worker processes when `process` holds the effective
/// scenario and the worker processes' taps: what `--record` and a streamed trace share.
///
/// # Errors
/// The run's error.
pub(crate) fn run_tapped(
    spec: &LoopSpec,
    nodes: Nodes,
    progress: impl FnMut(u64),
    taps: Taps,
    process: Option<(
        &crate::scenario::Scenario,
        crate::runtime::process::taps::ProcessTaps,
    )>,
    stamps: Option<&crate::runtime::stage::stamps::StampSpec>,
) -> Result<(RunReport, Option<crate::runtime::stage::stamps::Recorded>)> {
    match process {
        Some((scenario, p)) => crate::runtime::process::run_processes_tapped(
            std::path::Path::new("/proc/self/exe"),
            scenario,
            spec,
            progress,
            interrupt_flag(),
            p,
            stamps,
        )
        .map_err(Into::into),
        None => crate::runtime::run::run_loop_stamped(
            spec,
            nodes,
            progress,
            interrupt_flag(),
            taps,
            stamps,
        )
        .map_err(Into::into),
    }
}

/// Where a streamed trace goes, its bound, and (after the run) what it wrote.
#[derive(Debug)]
pub(crate) struct StreamedTrace {
    /// The file.
    pub path: PathBuf,
    /// Its bound, bytes.
    pub max_bytes: u64,
    /// Whether the stages' decisions go in too (per-period board steps and latches; not beside
    /// `--record`, which takes the stages' taps).
    pub events: bool,
    /// What it wrote (set when the run ended).
    pub done: Option<Streamed>,
}

impl StreamedTrace {
    /// A trace into `path` of at most `max_bytes`, with the stages' decisions if `events`.
    pub fn new(path: PathBuf, max_bytes: u64, events: bool) -> StreamedTrace {
        StreamedTrace {
            path,
            max_bytes,
            events,
            done: None,
        }
    }
}

/// Runs the loop of `spec` with its trace streamed into `st`'s file (staged in `outputs`, written with
/// the rest or not at all): the control stage pushes each row, and each stage its decisions, into
/// preallocated rings (their taps: in real time a full ring loses the value, counted; in lockstep the
/// stage waits for room), and this thread (normal priority, not pinned) drains them into the file while
/// the loop runs on its own thread.
///
/// # Errors
/// The run's error, or the trace's.
pub(crate) fn stream_run(
    st: &mut StreamedTrace,
    outputs: &mut OutputSet,
    spec: &LoopSpec,
    nodes: Nodes,
    scale: crate::export::mcap::Scale,
    progress: impl FnMut(u64) + Send,
    with: RunWith<'_>,
) -> Result<(RunReport, Option<crate::runtime::stage::stamps::Recorded>)> {
    let RunWith { stamps, process } = with;
    let lockstep = spec.mode == Mode::Lockstep;
    let mut rows_tap = None;
    let mut event_taps = None;
    let mut process_taps = None;
    let (rx, lost, drain) = match process {
        None => {
            let (tap, rx, lost) =
                crate::runtime::stage::tap::ring(RING_ROWS, TraceRow::default(), lockstep);
            rows_tap = Some(tap);
            let drain = if st.events {
                // the record's events and each frame's hop: the per-period steps, hops and latches
                let (t, d) = crate::runtime::stage::tap::timed_taps(lockstep);
                event_taps = Some(t);
                Some(d)
            } else {
                None
            };
            (rx, lost, drain)
        }
        Some(_) => {
            // a process run's taps are memfd rings its workers push into (`runtime::process::taps`)
            let made = if st.events {
                crate::runtime::process::taps::ProcessTaps::events(lockstep, true)
                    .map(|(p, d)| (p, Some(d)))
            } else {
                Ok((crate::runtime::process::taps::ProcessTaps::none(), None))
            };
            let (mut p, drain) = made.context("--trace: the taps of the worker processes")?;
            let (rx, lost) = p
                .with_rows(lockstep)
                .context("--trace: the rows' tap of the worker processes")?;
            process_taps = Some(p);
            (rx, lost, drain)
        }
    };
    let name = st.path.display().to_string();
    let max_bytes = st.max_bytes;
    let mut done = None;
    outputs
        .add_streamed(&st.path, |w| -> Result<()> {
            let mut sw = StreamWriter::new(w, scale, max_bytes, spec.ts_ns, rx, lost, drain)?;
            let report = std::thread::scope(|sc| {
                let taps = Taps {
                    events: event_taps,
                    rows: rows_tap,
                };
                let h = std::thread::Builder::new()
                    .name("deltaloop-run".into())
                    .spawn_scoped(sc, move || -> Result<(RunReport, Option<crate::runtime::stage::stamps::Recorded>)> {
                        run_tapped(spec, nodes, progress, taps, process.zip(process_taps), stamps)
                    })
                    .context("spawning the run's thread");
                sw.drain_until_done();
                h.and_then(|h| h.join().map_err(|_| anyhow!("the run's thread panicked")))
            })??;
            let (report, recorded) = report;
            let value = serde_json::to_value(&report)?;
            let streamed = sw.finish(&value, &name)?;
            done = Some((report, recorded, streamed));
            Ok(())
        })
        .context("--trace")?;
    let (report, recorded, streamed) = done.expect("set by the streamed run");
    st.done = Some(streamed);
    Ok((report, recorded))
}

/// A line on what a streamed trace wrote and what it could not.
pub(crate) fn trace_line(t: &Streamed) -> String {
    format!(
        "trace {}: {} rows written ({} messages, {} of at most {} bytes); {} rows and {} events lost to a \
         full ring{}; {} rows and {} events past the size bound, not written",
        t.path,
        t.rows_written,
        t.messages,
        t.bytes,
        t.max_bytes,
        t.rows_lost_ring_full,
        t.events_lost_ring_full,
        if t.ring_overflowed {
            " (a ring overflowed)"
        } else {
            ""
        },
        t.rows_past_size_bound,
        t.events_past_size_bound
    )
}
