//! A worker: one thread, pinned to one core, stepping its stages cooperatively in data-flow order (the
//! order [`Stages::lend`](crate::runtime::stage::ring::Stages::lend) hands them in), period after period, waiting for each
//! release as its [`Wait`](crate::runtime::time::wait::Wait) says (spinning by default).

use std::sync::atomic::{AtomicU64, Ordering};

use crate::runtime::account::causes::{GapLog, PeriodTimes};
use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::account::own_work::WorkLog;
use crate::runtime::account::seconds;
use crate::runtime::host::harden::RtThread;
use crate::runtime::host::procstat::Rusage;
use crate::runtime::host::procstat::{SchedStat, ThreadCounters};
use crate::runtime::placement::NodeId;
use crate::runtime::stage::ring::Lent;
use crate::runtime::stage::shared::{SharedCell, StageStop};
use crate::runtime::stage::stamps::{Period, WorkerStamps};
use crate::runtime::time::timing::Timing;
use crate::runtime::time::wait::fifo_would_be_throttled;
use crate::runtime::{Mode, Overrun};

/// State shared by the workers of one run (all atomics; read with relaxed loads once per period).
///
/// # Why relaxed orderings suffice
///
/// No data is published through these atomics: each is a number whose only effect is *when* a thread
/// stops or what it shows, never what another thread reads from memory. Everything a worker computes
/// (its stages, their counters and histograms, the links' counters, the trace) reaches the thread that
/// reports it through the join of the worker's thread (`std::thread::scope`), which is a
/// happens-before edge: the report reads none of it while a worker runs. The frames between workers
/// are synchronized by the link itself (`rtrb`'s acquire/release indices), not by anything here. So:
/// - `progress`: one writer (the plant's worker, a plain store after each period); the main thread reads
///   it to show progress and to place a stop; the stop is placed from a reading taken right before it
///   (an older one, taken before a redraw of the live view, fell thousands of lockstep periods behind
///   the plant). It is never used as an index into anything.
/// - `last_cycle`: lowered only, by `fetch_min` (the main thread on Ctrl-C, a worker that caught a
///   panic). Read-modify-writes of one atomic are totally ordered, so the final value is the least ever
///   asked for, whatever the interleaving; and a thread's loads of one atomic never go back in its
///   modification order (coherence), so a worker that saw a stop never sees it raised again. The stop is
///   placed [`run`](crate::runtime::run)'s `stop_margin` periods past the plant's progress and the release
///   clock, beyond where any worker is when it is stored. What the memory model leaves open is only how
///   soon a store becomes visible to another core's loads (it must, "within a reasonable amount of
///   time"; on x86, a store leaves the store buffer in nanoseconds): an acquire load would not make it
///   sooner, and there is nothing it would have to order after it.
/// - `abort`: set once (a worker caught a panic), never cleared; it only ends the lockstep waits early
///   ([`spin_recv_lockstep`](crate::runtime::stage::shared::spin_recv_lockstep) polls it), and the
///   waiting worker then stops (`StageStop::PeerGone`) without reading anything the panicking one wrote.
/// - The recorder taps' shared `lost` counter is a `fetch_add` (no increment is lost, whatever the
///   ordering) read after the workers are joined.
/// - `interrupt` (the run's caller owns it: the CLI's Ctrl-C handler sets it once, never clears it) is
///   read by the main thread only, on its progress poll; it publishes nothing either, and its only
///   effect is the `last_cycle` stop above, whose argument covers it.
/// - The link counters (`TxStats`, `RxStats`: sent, received, drained, refused, the hop histogram) are
///   plain fields of each half, written by the one thread that holds that half: they are shared with no
///   one while the run goes on, and are read after the join, like the stages' counters. The ledger's drain
///   of what is left in flight runs after the join too, so it races with no send.
/// - The live view's snapshot ([`crate::runtime::account::live`]) is relaxed stores of numbers the view
///   only shows; a reading may mix two periods' values, and nothing is computed from it.
#[derive(Debug)]
pub struct Shared {
    /// Periods run by the plant so far (progress). On cache lines of its own: the plant's worker writes it
    /// every period, and every worker reads `last_cycle` every period (sharing a line, each write would
    /// invalidate the other core's copy and each read miss).
    pub progress: SharedCell<crossbeam::utils::CachePadded<AtomicU64>>,
    /// The run ends before this period. A stop (Ctrl-C) lowers it to a period a little ahead of the plant's
    /// progress, so that every worker, ahead or behind, ends at the same period.
    pub last_cycle: SharedCell<AtomicU64>,
    /// Set when a worker's step panicked: the lockstep waits end, and every worker stops.
    pub abort: crate::runtime::stage::shared::Abort,
    /// This worker's own progress, in a worker process (`None` for threads): the periods it has stepped,
    /// a relaxed store after each period (one writer, no system call), read by the parent process to see
    /// a hung worker (`crate::runtime::process`).
    pub beat: Option<&'static AtomicU64>,
}

/// A step that panicked, as the worker caught it.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct CaughtPanic {
    /// The node whose step panicked.
    pub node: NodeId,
    /// The period.
    pub period: u64,
    /// The panic's message.
    pub message: String,
    /// The clock reading when it was caught, ns.
    pub caught_ns: u64,
}

/// What a worker reports after its run: plain data, serializable, so that a worker in another process
/// hands back the same record a thread does.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct WorkerOutcome {
    /// The nodes it stepped, in stepping order.
    pub nodes: Vec<NodeId>,
    /// The core it was pinned to, if pinning worked.
    pub core: Option<usize>,
    /// What the real-time scheduling request did, if one was made.
    pub rt: Option<RtThread>,
    /// How many periods it ran and skipped, over which span, how late they started and how long they took.
    pub periods: PeriodLog,
    /// The gaps it saw and each period's tag (real time only).
    pub gaps: Option<GapLog>,
    /// What the kernel counted for its thread from before period 0 to after the last (usage and scheduler
    /// statistics).
    pub thread: ThreadCounters,
    /// Why it stopped early, if it did.
    pub stopped: Option<StageStop>,
    /// The step that panicked, if one did (the worker caught it and stopped).
    pub panic: Option<CaughtPanic>,
    /// The process it ran in.
    pub pid: u32,
}

/// A worker's periods: their count, their span, and their timing.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct PeriodLog {
    /// Periods it ran (the last one it reached: skipped periods included).
    pub ran: u64,
    /// Periods it skipped after stalls (`Overrun::Skip`).
    pub skipped: u64,
    /// Clock readings at its first period's start and its last period's end, ns.
    pub span_ns: (u64, u64),
    /// Lateness of each period's start against its release, ns (real time only).
    pub release_jitter: LatencyHist,
    /// Busy time of each period: from its start (after the release, for released workers; when its first
    /// stage's input came, for workers timed by their input) to the end of its last stage, plus the work it
    /// did while waiting for the next release (the plant integrating ahead), ns. For a pipelined worker this
    /// is its share of the work-bound period.
    pub busy: LatencyHist,
    /// The same busy time of each period, when kept (the benchmarks' gap-free bounds).
    pub work: Option<WorkLog>,
}

/// Runs `stages` (in data-flow order) from period 0 until `shared.last_cycle`; keeps each period's busy
/// time if `keep_work`, and each period's stamps in `stamps` if given (`--timeline`, `--break-*`).
pub fn run(
    mut stages: Vec<Lent<'_>>,
    core: usize,
    t: Timing,
    shared: &Shared,
    rt_priority: Option<i32>,
    keep_work: bool,
    mut stamps: Option<&mut WorkerStamps>,
) -> WorkerOutcome {
    let pinned = core_affinity::set_for_current(core_affinity::CoreId { id: core });
    // SCHED_FIFO only where its wait sleeps: a FIFO worker that spins through every period is paused by
    // the kernel's RT throttling (the run printed why before it started: `fifo_fallback_warning`)
    let rt = rt_priority.map(|p| {
        let (share, period_us) = crate::runtime::host::facts::rt_throttling();
        let spins = t.mode == Mode::Realtime
            && fifo_would_be_throttled(&t.wait, t.ts_ns, share, period_us).is_some();
        match spins {
            true => RtThread::not_asked(
                p,
                "its wait would seldom sleep at this Ts, and the RT throttling would pause it"
                    .into(),
            ),
            false => crate::runtime::host::harden::set_fifo_current(p),
        }
    });
    let released = t.mode == Mode::Realtime && stages.iter().any(|s| s.released(t.policy));
    let has_plant = stages.iter().any(|s| s.id() == NodeId::Plant);
    let mut jitter = LatencyHist::new();
    // the worker's slot in the per-second histograms of `--hlog`: its first node in data-flow order
    let first = stages.iter().map(|s| s.id()).min_by_key(|n| n.index());
    if let (Some(_), Some(n)) = (t.clock.script(), first) {
        // a test's script may take this worker's core away (a stall of one worker)
        crate::runtime::time::clock::set_worker(n.index());
    }
    let mut busy = LatencyHist::new();
    let mut skipped: u64 = 0;
    let mut stopped = None;
    let mut panic = None;
    // a real-time plant worker works while it waits (it integrates ahead as D/A values come): it latches
    // what has come, then waits as --wait says, then latches what came meanwhile (see `wait_idling`)
    let idles = t.mode == Mode::Realtime && has_plant;
    let mut gaps = (t.mode == Mode::Realtime)
        .then(|| GapLog::new(shared.last_cycle.load(Ordering::Relaxed), t.ts_ns));
    let mut work = keep_work.then(|| WorkLog::new(shared.last_cycle.load(Ordering::Relaxed)));
    // the period whose busy time `last_busy` holds (the one before this)
    let mut prev_k: u64 = 0;
    let rusage_start = Rusage::thread();
    let sched_start = SchedStat::thread();
    let first_ns = t.clock.now_ns().max(t.t0_ns);
    let mut k: u64 = 0;
    // Busy time of the period before, waiting for the work done between its end and this release.
    let mut last_busy: Option<u64> = None;
    // That busy time once its idle work is in, recorded after this period's work (nothing but the step
    // comes between the release reading and the plant's step, which starts at it).
    let mut complete_busy: Option<u64> = None;
    'periods: while k < shared.last_cycle.load(Ordering::Relaxed) {
        let begin = if released {
            let release = t.release_ns(k);
            let mut now = if idles {
                let (now, idle_work) = wait_idling(&mut stages, &t, release);
                if let Some(b) = last_busy.as_mut() {
                    *b += idle_work;
                }
                now
            } else {
                t.wait.until(&t.clock, release)
            };
            complete_busy = last_busy.take();
            if t.overrun == Overrun::Skip && now >= t.release_ns(k + 1) {
                // Woken after the next release already passed: go to the period released last.
                // Past the end, the run still ends with its last period, so that it reaches it.
                let last = shared.last_cycle.load(Ordering::Relaxed);
                let current = ((now - t.t0_ns) / t.ts_ns)
                    .min(last.saturating_sub(1))
                    .max(k);
                skipped += current - k;
                if let Some(g) = gaps.as_mut() {
                    g.skipped(k, current);
                }
                k = current;
                now = t.clock.now_ns();
            }
            now
        } else {
            t.clock.now_ns()
        };
        // (the release jitter and the period before's busy time are recorded after the work: `begin` is the
        // plant's step start too)
        let full_before: u64 = stages.iter().map(|s| s.full_sends()).sum();
        for stage in stages.iter_mut() {
            // No panic escapes the worker: a step that panics stops the run (the unwinding costs
            // nothing on the path that does not panic).
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                stage.period(k, &t, begin)
            })) {
                Ok(Ok(())) => {}
                Ok(Err(e)) => {
                    stopped = Some(e);
                    break 'periods;
                }
                Err(payload) => {
                    let caught_ns = t.clock.now_ns();
                    let message = payload
                        .downcast_ref::<&str>()
                        .map(|m| m.to_string())
                        .or_else(|| payload.downcast_ref::<String>().cloned())
                        .unwrap_or_else(|| "a panic with no message".into());
                    panic = Some(CaughtPanic {
                        node: stage.id(),
                        period: k,
                        message,
                        caught_ns,
                    });
                    // every other worker ends within one period: the released ones at the next period of
                    // the clock, the lockstep ones as their waits see the abort
                    let by_clock = match t.mode {
                        Mode::Realtime => t.now_run_ns() / t.ts_ns + 1,
                        Mode::Lockstep => 0,
                    };
                    shared
                        .last_cycle
                        .fetch_min(by_clock.max(k) + 1, Ordering::Relaxed);
                    shared.abort.store(true, Ordering::Relaxed);
                    break 'periods;
                }
            }
        }
        let end = t.clock.now_ns();
        if released {
            // `begin` is this worker's reading, the release is of the main thread's `t0_ns`: on one
            // clock a released period never begins before its release, so a negative lateness is 0
            jitter.record(begin.saturating_sub(t.release_ns(k)));
            if let Some(n) = first {
                seconds::jitter(n, begin.saturating_sub(t.release_ns(k)));
            }
        }
        if let Some(b) = complete_busy.take() {
            busy.record(b);
            if let Some(w) = work.as_mut() {
                w.set(prev_k, b);
            }
        }
        // A worker timed by its input (not released) is busy from when its first stage's input came (or
        // its wait gave up), not while it waited for it.
        let busy_from = match released {
            true => begin,
            false => stages
                .first()
                .and_then(|s| s.last_start_ns())
                .map_or(begin, |s| s.clamp(begin, end)),
        };
        let took = end - busy_from;
        if idles {
            last_busy = Some(took);
        } else {
            busy.record(took);
            if let Some(w) = work.as_mut() {
                w.set(k, took);
            }
        }
        if let Some(g) = gaps.as_mut() {
            // after the period's work: a gap costs a getrusage here, an on-time period nothing
            let work_ns = stages.iter().map(|s| s.last_compute_ns()).sum();
            let first_input = stages.first().and_then(|s| s.first_input_ns());
            // logged by the period of the data its last stage worked on, against that period's deadline: a
            // chained board that re-phased after a lost sample counts its own periods behind the samples
            // (by its own count every period after the loss would look late, and be charged elsewhere)
            let kd = stages.last().map_or(k, |s| s.data_period(k));
            let clock = &t.clock;
            g.observe_read(
                kd,
                PeriodTimes {
                    released,
                    release_ns: t.release_ns(k),
                    deadline_ns: t.release_ns(kd + 1),
                    // a worker timed by its input started when it took its first input, and was due
                    // when that was sent
                    start_ns: match (released, first_input) {
                        (true, _) => begin,
                        (false, Some((_, taken))) => taken,
                        (false, None) => busy_from,
                    },
                    end_ns: end,
                    work_ns,
                    full_link: stages.iter().map(|s| s.full_sends()).sum::<u64>() > full_before,
                    input_sent_ns: first_input.filter(|_| !released).map(|f| f.0),
                },
                // (on a test's script the reading takes no time: nothing to read the clock for)
                || clock.script().is_none().then(|| clock.now_ns()),
            );
        }
        if let Some(st) = stamps.as_deref_mut() {
            // the period's stamps, after its gap log's; a stop the flight recorder's last break asks for
            let kd = stages.last().map_or(k, |s| s.data_period(k));
            let gap = gaps.as_ref().map_or(0, |g| g.tag(kd) as u8);
            let (release_ns, begin_ns, end_ns) = (t.release_ns(k), begin, end);
            let p = Period {
                release_ns,
                begin_ns,
                end_ns,
                gap,
                data_period: kd,
            };
            if let Some(stop) = st.period(k, p) {
                shared.last_cycle.fetch_min(stop, Ordering::Relaxed);
            }
        }
        if has_plant {
            shared.progress.store(k + 1, Ordering::Relaxed);
        }
        if let Some(b) = shared.beat {
            b.store(k + 1, Ordering::Relaxed);
        }
        prev_k = k;
        k += 1;
    }
    for b in [complete_busy, last_busy].into_iter().flatten() {
        busy.record(b);
    }
    if let (Some(w), Some(b)) = (work.as_mut(), last_busy) {
        w.set(prev_k, b);
    }
    let last_ns = t.clock.now_ns();
    if let Some(script) = t.clock.script() {
        // its last reading in turn: the others read on without it
        crate::runtime::time::clock::end_worker(script);
    }
    WorkerOutcome {
        gaps,
        thread: ThreadCounters::between(
            (rusage_start, Rusage::thread()),
            (sched_start, SchedStat::thread()),
        ),
        periods: PeriodLog {
            ran: k,
            skipped,
            span_ns: (first_ns, last_ns),
            release_jitter: jitter,
            busy,
            work,
        },
        nodes: stages.iter().map(|s| s.id()).collect(),
        core: pinned.then_some(core),
        stopped,
        rt,
        panic,
        pid: std::process::id(),
    }
}

/// Waits until `release`, letting the stages work meanwhile (the plant integrating ahead as D/A values
/// come); returns the instant it saw and the time spent working, ns.
///
/// It spins, polling the stages. With a `sleep` or `hybrid` wait, the first turn that finds nothing to do
/// sleeps to the wait's wake point ([`Wait::wake_ns`](crate::runtime::time::wait::Wait::wake_ns)) once, then the
/// polling goes on to the release. A D/A value that comes while it sleeps is latched at the instant the
/// D/A board sent it, as any value is (the plant integrates again from there), so sleeping changes when
/// the plant's work is done, not what it computes.
#[inline]
fn wait_idling(stages: &mut [Lent<'_>], t: &Timing, release: u64) -> (u64, u64) {
    let mut work = 0;
    let mut slept = false;
    // one reading per turn: it ends the work of the turn before and starts this one's
    let mut now = t.clock.now_ns();
    loop {
        if now >= release {
            return (now, work);
        }
        let mut worked = false;
        for s in stages.iter_mut() {
            worked |= s.idle(t, now);
        }
        if !worked {
            if !slept && t.wait.sleep_before(&t.clock, release) {
                slept = true;
            } else {
                std::hint::spin_loop();
            }
        }
        let after = t.clock.now_ns();
        if worked {
            work += after - now;
        }
        now = after;
    }
}
