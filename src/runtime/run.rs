//! One run of the loop: build the links and stages, lend them to pinned workers, run, stop the boards,
//! take each stage's and worker's record (`stage::handback`), and compute the report from the records
//! alone (`collect`, which a process run, `crate::runtime::process`, shares).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::RecvTimeoutError;
use std::time::Duration;

use std::collections::BTreeMap;

use deltaloop_channels::{LinkError, LinkKind, LinkReport, ProcessLinkKind, Rx, Tx};
use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_sim::drive_watchdog::DriveWatchdog;

use super::placement::{NodeId, Placement, PlacementError};
use super::{Isolation, Mode, Overrun, Policy};
use crate::runtime::account::causes::{attribute_listing, GapLog};
use crate::runtime::account::own_work::{OwnWork, WorkLog};
use crate::runtime::account::run_report::LatchCounters;
use crate::runtime::account::run_report::FIRST_MISSES;
use crate::runtime::account::run_report::{
    ControlFigures, LinkCounters, Percentiles, RunReport, Tracking, TripReport, WorkerReport,
};
use crate::runtime::account::trace::Trace;
use crate::runtime::faults::inject::{Injection, Observed, PanicReport};
use crate::runtime::host::cores::allowed_cores;
use crate::runtime::host::facts::HostRt;
use crate::runtime::host::harden::{lock_memory, MemLock};
use crate::runtime::host::procstat::{user_hz, CoreCounters, CpuCounters, CpuNoise, GapsByCause};
use crate::runtime::stage::board::BoardStage;
use crate::runtime::stage::control::ControlStage;
use crate::runtime::stage::handback::{self, Gathered, LINK_NAMES};
use crate::runtime::stage::plant::PlantStage;
use crate::runtime::stage::ring::{padded, Nodes, Stages};
use crate::runtime::stage::shared::SharedCell;
use crate::runtime::stage::stamps::{Recorded, StampSet, StampSpec, WorkerStamps};
use crate::runtime::stage::worker::{self, Shared, WorkerOutcome};
use crate::runtime::time::clock::{self, Clock, Timebase};
use crate::runtime::time::timing::Timing;
use crate::runtime::time::wait::Wait;

/// How to run the loop.
#[derive(Debug, Clone)]
pub struct LoopSpec {
    /// Which worker runs which nodes.
    pub placement: Placement,
    /// Lockstep or real time.
    pub mode: Mode,
    /// Chained or pipelined.
    pub policy: Policy,
    /// What a worker does after a stall.
    pub overrun: Overrun,
    /// Sampling period, ns.
    pub ts_ns: u64,
    /// Periods to run.
    pub cycles: u64,
    /// Link kind for all four links.
    pub link: LinkKind,
    /// Capacity of each link, frames.
    pub link_capacity: usize,
    /// Synthetic load per node (plant, encoder, control, dac), ns per step.
    pub load_ns: [u64; 4],
    /// Keep the per-period trace (references, positions, commands).
    pub trace: bool,
    /// Try mlockall and SCHED_FIFO at this priority.
    pub harden: Option<i32>,
    /// The drive's own watchdog timeout, ns: the simulated amplifier disables its output when no new D/A
    /// value has come for this long (`None`: no drive watchdog).
    pub drive_watchdog_ns: Option<u64>,
    /// How released workers wait for their releases.
    pub wait: Wait,
    /// Faults to inject (none: the loop as it is, nothing checked per period).
    pub faults: Vec<Injection>,
    /// Controller-only mode: the raw counts of each sample to replay instead of the plant's (`None`: the
    /// simulated plant). See `crate::runtime::capture::replay`.
    pub replay: Option<std::sync::Arc<[[u32; 3]]>>,
    /// The clock a test gives the run instead of the process's (`None`: the process's timebase). See
    /// [`clock::Script`].
    pub scripted_clock: Option<&'static clock::Script>,
    /// Keep each period's work (every worker's busy time, each sample's latency: 4 bytes a period each,
    /// preallocated) for the gap-free figures of the report's `own_work` (the benchmarks ask for it).
    pub keep_period_work: bool,
    /// Threads of this process or worker processes (`--isolation`).
    pub isolation: Isolation,
    /// The links between worker processes (`--process-link`; with process isolation only).
    pub process_link: ProcessLinkKind,
}

/// The least link capacity, frames: the pipelined policy keeps up to 3 frames in flight on a link.
pub const MIN_LINK_CAPACITY: usize = 4;

/// Why a run could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The placement does not fit this machine.
    #[error(transparent)]
    Placement(#[from] PlacementError),
    /// A link could not be made.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A sampling period of 0 ns, no period to run, or links too small for the pipelined policy's frames
    /// in flight.
    #[error(transparent)]
    OutOfRange(#[from] deltaloop_number::OutOfRange),
    /// The drive's watchdog timeout is out of range (the message holds the error's, so it is not also
    /// given as the source, which the error chain would print a second time).
    #[error("loop.drive_watchdog_ms: {0}")]
    DriveWatchdog(deltaloop_sim::drive_watchdog::DriveWatchdogError),
    /// A worker thread panicked.
    #[error("worker {0} panicked")]
    WorkerPanicked(usize),
    /// An injection that cannot act in this run (`kill:` or `hang:` with threads, or in lockstep).
    #[error(transparent)]
    Injection(#[from] crate::runtime::faults::inject::RunInjectionError),
}

/// Runs the loop. `on_progress(periods_done)` is called from the calling thread a few times a second;
/// `interrupt` set (e.g. by Ctrl-C) ends the run early and cleanly: every worker stops at the same period,
/// is joined, and the metrics are still reported.
///
/// # Errors
/// [`RunError`] for a placement that does not fit, bad parameters, or a panicked worker.
pub fn run_loop(
    spec: &LoopSpec,
    nodes: Nodes,
    on_progress: impl FnMut(u64),
    interrupt: &AtomicBool,
) -> Result<RunReport, RunError> {
    run_loop_recording(spec, nodes, on_progress, interrupt, None)
}

/// [`run_loop`], each stage pushing what it decided into its tap of `taps` (plant, encoder, control, dac;
/// see [`crate::runtime::capture::record`]). The taps are dropped with the stages when the run ends, which tells the
/// recorder draining them that the record is complete.
///
/// # Errors
/// As [`run_loop`].
pub fn run_loop_recording(
    spec: &LoopSpec,
    nodes: Nodes,
    on_progress: impl FnMut(u64),
    interrupt: &AtomicBool,
    taps: Option<[crate::runtime::stage::tap::Tap; 4]>,
) -> Result<RunReport, RunError> {
    let taps = Taps {
        events: taps,
        rows: None,
    };
    run_loop_stamped(spec, nodes, on_progress, interrupt, taps, None).map(|r| r.0)
}

/// What a run's stages push into preallocated rings for a thread off the real-time ones to drain.
#[derive(Default)]
pub struct Taps {
    /// Each stage's decisions (plant, encoder, control, dac), as `--record` takes them.
    pub events: Option<[crate::runtime::stage::tap::Tap; 4]>,
    /// The control stage's trace rows, as a streamed trace takes them (`soak --trace`).
    pub rows: Option<crate::runtime::stage::tap::Tap<Row>>,
}

/// A row of the control stage's trace.
pub type Row = crate::runtime::account::trace::TraceRow;

/// [`run_loop`] with the stages' [`Taps`] (dropped with the stages when the run ends, which tells the
/// thread draining them that the run is over), keeping the stamps `stamps` asks for (`--timeline`,
/// `--break-*`; real time only: a lockstep run keeps none and gives none back), and giving back their
/// windows after the run.
///
/// # Errors
/// As [`run_loop`].
pub(crate) fn run_loop_stamped(
    spec: &LoopSpec,
    nodes: Nodes,
    mut on_progress: impl FnMut(u64),
    interrupt: &AtomicBool,
    taps: Taps,
    stamps: Option<&StampSpec>,
) -> Result<(RunReport, Option<Recorded>), RunError> {
    check_spec(spec)?;
    let allowed = allowed_cores();
    let cores = spec.placement.assign_cores(&allowed)?;
    let memlock: Option<MemLock> = spec.harden.map(|_| lock_memory());

    let cap = spec.link_capacity;
    let mut stages = stages_of(spec, nodes, local_links(spec)?)?;
    if let Some(taps) = taps.events {
        stages.tap(taps);
    }
    stages.control.rows = taps.rows;
    // Real time releases, stamps and sleeps on the process's timebase; lockstep only times its steps, on
    // the timebase already chosen or on `Instant` (a lockstep run does not pay for the TSC's check).
    let clock = match (spec.scripted_clock, spec.mode) {
        (Some(script), _) => Clock::scripted(script),
        (None, Mode::Realtime) => Clock::start(),
        (None, Mode::Lockstep) => Clock::on(clock::chosen().unwrap_or(Timebase::Instant)),
    };
    let timing = timing_from_now(spec, clock);
    if let Some(script) = spec.scripted_clock {
        script.set_periods(timing.t0_ns, spec.ts_ns);
    }
    let shared = Shared {
        progress: SharedCell::own(crossbeam::utils::CachePadded::new(AtomicU64::new(0))),
        last_cycle: SharedCell::own(AtomicU64::new(spec.cycles)),
        abort: Default::default(),
        beat: None,
    };
    stages.arm(&shared.abort, &spec.faults, &timing);
    // How far past the plant's progress a stop lands: more than any worker can be ahead of the plant (in
    // lockstep, the links bound it; in real time, the release clock does) and at least 1 ms of loop time.
    let stop_margin = (2 * cap as u64 + 4).max(1_000_000 / spec.ts_ns);
    // the stamps, in real time only: the stages' lent to them, each worker's to it
    let mut stamp_set = stamps.filter(|_| spec.mode == Mode::Realtime).map(|s| {
        StampSet::new(
            s,
            spec.placement.workers.len(),
            timing.depth(NodeId::Dac),
            spec.ts_ns,
            stop_margin,
        )
    });
    if let Some(set) = stamp_set.as_mut() {
        stages.swap_stamps(&mut set.plant, &mut set.boards);
    }
    let worker_stamps: Vec<Option<&mut WorkerStamps>> = match stamp_set.as_mut() {
        Some(set) => set.workers.iter_mut().map(Some).collect(),
        None => spec.placement.workers.iter().map(|_| None).collect(),
    };
    let worker_stages = stages.lend(&spec.placement)?;
    let mut interrupted = false;

    let counters_before = (spec.mode == Mode::Realtime).then(CpuCounters::read);
    let outcomes: Vec<std::thread::Result<WorkerOutcome>> = std::thread::scope(|scope| {
        // Each worker holds a sender and drops it when it ends (panicking or not): the channel is
        // disconnected the moment the last one ends, so the run ends with its workers, not on a poll.
        let (ended_tx, ended_rx) = std::sync::mpsc::channel::<()>();
        let handles: Vec<_> = worker_stages
            .into_iter()
            .zip(cores.iter().copied())
            .zip(worker_stamps)
            .enumerate()
            .map(|(i, ((stages, core), stamps))| {
                let shared = &shared;
                let rt = spec.harden;
                let keep_work = spec.keep_period_work && spec.mode == Mode::Realtime;
                std::thread::Builder::new()
                    .name(format!("deltaloop-worker-{i}"))
                    .spawn_scoped(scope, {
                        let ended = ended_tx.clone();
                        move || {
                            let _ended = ended;
                            worker::run(stages, core, timing, shared, rt, keep_work, stamps)
                        }
                    })
                    .expect("spawning a worker thread")
            })
            .collect();
        drop(ended_tx);
        while let Err(RecvTimeoutError::Timeout) = ended_rx.recv_timeout(Duration::from_millis(200))
        {
            let done = shared.progress.load(Ordering::Relaxed);
            on_progress(done);
            if !interrupted && interrupt.load(Ordering::Relaxed) {
                interrupted = true;
                // The plant's progress read again, now: `done` was read before `on_progress` redrew the
                // live view, milliseconds in which a lockstep plant runs thousands of periods, past a
                // stop placed from it by the margin (then the plant waits for a D/A frame of a period
                // the D/A never runs, and the run never ends: seen once in four `--monitor` runs).
                let done = shared.progress.load(Ordering::Relaxed);
                // No released worker runs ahead of the clock, and no other one ahead of the plant.
                let by_clock = match spec.mode {
                    Mode::Realtime => timing.now_run_ns() / spec.ts_ns + 1,
                    Mode::Lockstep => 0,
                };
                shared
                    .last_cycle
                    .fetch_min(done.max(by_clock) + stop_margin, Ordering::Relaxed);
            }
        }
        on_progress(shared.progress.load(Ordering::Relaxed));
        handles.into_iter().map(|h| h.join()).collect()
    });

    let mut workers = Vec::with_capacity(outcomes.len());
    for (i, o) in outcomes.into_iter().enumerate() {
        workers.push(o.map_err(|_| RunError::WorkerPanicked(i))?);
    }
    let counters = counters_before.map(|b| (b, CpuCounters::read()));
    let recorded = match (stamp_set, stamps) {
        (Some(mut set), Some(s)) => {
            stages.swap_stamps(&mut set.plant, &mut set.boards);
            Some(recorded(set, s, &stages, &workers, &timing))
        }
        _ => None,
    };
    // every stage's record, the boards stopped first (the D/A zero latched), then the report from the
    // records alone, as a process run's
    let stop_codes = handback::stop_held(&mut stages, &NodeId::ALL);
    let stopped_ns = clock.now_ns();
    let parts = handback::records(&mut stages, &NodeId::ALL, stop_codes);
    let gathered = Gathered::assemble(parts, workers, &[]).expect("the four stages, each once");
    let host = Host::read(spec, memlock);
    #[cfg(test)]
    let gathered = roundtrip::check(
        gathered,
        spec,
        &timing,
        stopped_ns,
        &host,
        interrupted,
        &counters,
    );
    let report = collect(
        &Ended::of(&gathered.workers, stopped_ns),
        spec,
        &timing,
        gathered,
        &host,
        interrupted,
        &counters,
    );
    Ok((report, recorded))
}

/// The run's timing on `clock`, period 0 released from now: in real time after a lead of 5 ms, which gives
/// every worker (thread or process) time to start and pin first; in lockstep at once.
pub(crate) fn timing_from_now(spec: &LoopSpec, clock: Clock) -> Timing {
    let lead_ns = match spec.mode {
        Mode::Realtime => 5_000_000,
        Mode::Lockstep => 0,
    };
    Timing {
        mode: spec.mode,
        policy: spec.policy,
        ts_ns: spec.ts_ns,
        clock,
        t0_ns: clock.now_ns() + lead_ns,
        overrun: spec.overrun,
        wait: spec.wait,
    }
}

/// The checks of `spec` every run makes before it starts: a sampling period above 0 ns, at least one
/// period, links large enough for the pipelined policy's frames in flight.
///
/// # Errors
/// [`RunError::OutOfRange`], naming the value and the bound.
pub(crate) fn check_spec(spec: &LoopSpec) -> Result<(), RunError> {
    use deltaloop_number::{Bound, OutOfRange};
    OutOfRange::test(
        "sampling period ",
        spec.ts_ns,
        " ns",
        Bound::Above(0u64.into()),
        " ns",
    )?;
    OutOfRange::test("cycles ", spec.cycles, "", Bound::AtLeast(1u64.into()), "")?;
    OutOfRange::test(
        "link capacity ",
        spec.link_capacity,
        "",
        Bound::AtLeast(MIN_LINK_CAPACITY.into()),
        " (the pipelined policy keeps up to 3 frames in flight)",
    )?;
    Injection::check_process_kinds(
        &spec.faults,
        spec.isolation == Isolation::Process,
        spec.mode == Mode::Realtime,
    )?;
    // workers on other hosts (`%host=`): a process run in real time, waits that sleep, no signals
    let signalled: Vec<NodeId> = spec
        .faults
        .iter()
        .filter(|i| i.kind.is_process())
        .map(|i| i.node)
        .collect();
    spec.placement.check_hosts(
        spec.isolation == Isolation::Process,
        spec.mode == Mode::Lockstep,
        spec.wait == crate::runtime::time::wait::Wait::Spin,
        &signalled,
    )?;
    Ok(())
}

/// The four links of a run as the stages take them: plant->encoder, encoder->control, control->dac,
/// dac->plant (inside one process each of the spec's `--link` kind; in a worker process a link to
/// another worker is a memfd half).
pub(crate) struct Links {
    /// The encoder's counts.
    pub counts: (Tx<CountsSample>, Rx<CountsSample>),
    /// The joint states.
    pub states: (Tx<JointStates>, Rx<JointStates>),
    /// The commands.
    pub commands: (Tx<Commands>, Rx<Commands>),
    /// The D/A codes.
    pub codes: (Tx<DacCodes>, Rx<DacCodes>),
}

/// One link of `kind` inside this process, its hops also counted second by second while `--hlog` asks
/// for it (slot `index`).
pub(crate) fn local_link<T: Copy + Send + 'static>(
    kind: LinkKind,
    cap: usize,
    name: &'static str,
    index: usize,
) -> Result<(Tx<T>, Rx<T>), RunError> {
    let (tx, mut rx) = deltaloop_channels::try_link(kind, cap, name)?;
    rx.on_hop(crate::runtime::account::seconds::hop, index);
    Ok((tx, rx))
}

/// The four links of `spec`, all inside this process.
fn local_links(spec: &LoopSpec) -> Result<Links, RunError> {
    let (kind, cap) = (spec.link, spec.link_capacity);
    Ok(Links {
        counts: local_link(kind, cap, LINK_NAMES[0], 0)?,
        states: local_link(kind, cap, LINK_NAMES[1], 1)?,
        commands: local_link(kind, cap, LINK_NAMES[2], 2)?,
        codes: local_link(kind, cap, LINK_NAMES[3], 3)?,
    })
}

/// The four stages of a run of `spec` over `nodes` and `links`, with their logs, loads and the drive's
/// watchdog as the spec asks.
///
/// # Errors
/// [`RunError::DriveWatchdog`].
pub(crate) fn stages_of(spec: &LoopSpec, nodes: Nodes, links: Links) -> Result<Stages, RunError> {
    let Links {
        counts: (counts_tx, counts_rx),
        states: (states_tx, states_rx),
        commands: (cmd_tx, cmd_rx),
        codes: (codes_tx, codes_rx),
    } = links;
    let [lp, le, lc, ld] = spec.load_ns;
    // at most `trace::MAX_ROWS` rows, touched here (`Trace::with_capacity`)
    let trace = spec.trace.then(|| {
        Box::new(Trace::with_capacity(
            usize::try_from(spec.cycles).unwrap_or(usize::MAX),
        ))
    });
    let mut plant_stage =
        PlantStage::new(nodes.plant, codes_rx, counts_tx, lp).with_sample_log(spec.cycles);
    if spec.keep_period_work {
        plant_stage = plant_stage.with_latency_log(spec.cycles);
    }
    if let Some(ns) = spec.drive_watchdog_ns {
        let w = DriveWatchdog::new(ns).map_err(RunError::DriveWatchdog)?;
        plant_stage = plant_stage.with_drive_watchdog(w);
    }
    if let Some(r) = &spec.replay {
        plant_stage = plant_stage.with_replay(r.clone());
    }
    Ok(Stages {
        plant: padded(plant_stage),
        encoder: padded(BoardStage::new(
            NodeId::Encoder,
            nodes.encoder,
            counts_rx,
            states_tx,
            le,
        )),
        control: padded(ControlStage::new(
            BoardStage::new(NodeId::Control, nodes.control, states_rx, cmd_tx, lc),
            trace,
        )),
        dac: padded(BoardStage::new(
            NodeId::Dac,
            nodes.dac,
            cmd_rx,
            codes_tx,
            ld,
        )),
    })
}

/// The windows of the run's stamps (`set`, taken back from the stages), with the misses in them charged to
/// their causes as the report charges them.
fn recorded(
    set: StampSet,
    spec: &StampSpec,
    stages: &Stages,
    workers: &[WorkerOutcome],
    timing: &Timing,
) -> Recorded {
    let (timeline, breaks) = set.into_windows(spec);
    recorded_of(
        timeline,
        breaks,
        stages.plant.last_period,
        &|s| stages.plant.sample_on_time(s),
        workers,
        timing,
    )
}

/// The windows `timeline` and `breaks` of a run whose plant reached `last_period`, its samples on time
/// as `on_time` says, with the misses in them charged to their causes as the report charges them (a
/// threaded run's from its stages, a process run's from its records).
pub(crate) fn recorded_of(
    timeline: Option<crate::runtime::stage::stamps::Window>,
    breaks: Vec<(
        crate::runtime::stage::stamps::Break,
        crate::runtime::stage::stamps::Window,
    )>,
    last_period: Option<u64>,
    on_time: &dyn Fn(u64) -> bool,
    workers: &[WorkerOutcome],
    timing: &Timing,
) -> Recorded {
    let spans: Vec<(u64, u64)> = timeline
        .iter()
        .chain(breaks.iter().map(|b| &b.1))
        .filter_map(|w| w.span())
        .collect();
    let depth = timing.depth(NodeId::Dac);
    let periods = last_period.map_or(0, |p| p + 1);
    let checkable = periods.saturating_sub(1 + depth);
    let hi = spans
        .iter()
        .map(|s| s.1 + 1)
        .max()
        .unwrap_or(0)
        .min(checkable);
    let mut logs: Vec<(usize, &GapLog)> = workers
        .iter()
        .filter_map(|w| {
            let first = w
                .nodes
                .iter()
                .map(|n| n.index())
                .min()
                .unwrap_or(usize::MAX);
            w.gaps.as_ref().map(|g| (first, g))
        })
        .collect();
    logs.sort_by_key(|l| l.0);
    let refs: Vec<&GapLog> = logs.iter().map(|l| l.1).collect();
    let (_, list) = attribute_listing(
        (0..hi).filter(|&s| !on_time(s)),
        depth,
        &refs,
        usize::MAX,
        None,
    );
    let misses = list
        .into_iter()
        .filter(|m| spans.iter().any(|s| m.sample >= s.0 && m.sample <= s.1))
        .map(|m| (m.sample, m.cause.name()))
        .collect();
    Recorded {
        t0_ns: timing.t0_ns,
        ts_ns: timing.ts_ns,
        depth: NodeId::ALL.map(|n| timing.depth(n)),
        workers: workers.iter().map(|w| (w.nodes.clone(), w.core)).collect(),
        timeline,
        breaks,
        misses,
        links: [
            "plant->encoder",
            "encoder->control",
            "control->dac",
            "dac->plant",
        ],
        pids: None,
    }
}

/// How the run ended: the panics its workers caught, when the D/A zero was latched after it, and the
/// period a worker process died or hung in, if one did (its misses after it are the peer's).
pub(crate) struct Ended {
    panics: Vec<PanicReport>,
    stopped_ns: u64,
    peer_from: Option<u64>,
}

impl Ended {
    /// The panics `workers` caught, the D/A zero latched at `stopped_ns`.
    pub(crate) fn of(workers: &[WorkerOutcome], stopped_ns: u64) -> Ended {
        let reached: Vec<u64> = workers.iter().map(|w| w.periods.ran).collect();
        let panics = workers
            .iter()
            .enumerate()
            .filter_map(|(i, w)| {
                w.panic.as_ref().map(|p| PanicReport {
                    worker: i,
                    node: p.node.name(),
                    period: p.period,
                    message: p.message.clone(),
                    caught_ns: p.caught_ns,
                    workers_stopped_at: reached.clone(),
                })
            })
            .collect();
        Ended {
            panics,
            stopped_ns,
            peer_from: None,
        }
    }

    /// The same, a worker process having died or hung in period `from` (`--isolation process`).
    pub(crate) fn with_peer_from(self, from: Option<u64>) -> Ended {
        Ended {
            peer_from: from,
            ..self
        }
    }
}

/// What the report says of the host around the run, read once after it.
pub(crate) struct Host {
    locked_kb: Option<u64>,
    host_rt: Option<HostRt>,
    mlockall: Option<String>,
}

impl Host {
    /// Read after a run of `spec` that asked `mlockall` for `memlock`.
    pub(crate) fn read(spec: &LoopSpec, memlock: Option<MemLock>) -> Host {
        Host {
            locked_kb: memlock.as_ref().and_then(|_| locked_kb()),
            host_rt: (spec.mode == Mode::Realtime).then(HostRt::read),
            mlockall: memlock.map(|m| match m.error {
                None => "locked".to_string(),
                Some(e) => format!("refused ({e})"),
            }),
        }
    }
}

/// Memory locked by this process now, kB (`VmLck` in /proc/self/status).
fn locked_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmLck:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The noise summary of each worker's CPU (real time), from its gap log and the counters around the run.
fn noise_summary(
    workers: &[WorkerOutcome],
    counters: &(CpuCounters, CpuCounters),
) -> Vec<CpuNoise> {
    let (before, after) = counters;
    let hz = user_hz();
    workers
        .iter()
        .enumerate()
        .filter_map(|(i, w)| {
            let g = w.gaps.as_ref()?.gaps;
            let (first_ns, last_ns) = w.periods.span_ns;
            let runtime_ns = last_ns.saturating_sub(first_ns);
            Some(CpuNoise {
                worker: i,
                core: w.core,
                runtime_ns,
                noise_ns: g.noise_ns,
                cpu_available_pct: if runtime_ns > 0 {
                    100.0 * (1.0 - g.noise_ns.min(runtime_ns) as f64 / runtime_ns as f64)
                } else {
                    100.0
                },
                longest_gap_ns: g.longest_ns,
                gaps: GapsByCause {
                    own: g.own,
                    os: g.os,
                    host: g.host,
                },
                thread: w.thread,
                cpu: CoreCounters::between(before, after, w.core, hz),
            })
        })
        .collect()
}

/// Computes the report from what the stages and workers handed back (`g`, the boards already stopped),
/// and nothing else: a threaded and a process run's reports come from here.
pub(crate) fn collect(
    ended: &Ended,
    spec: &LoopSpec,
    timing: &Timing,
    mut g: Gathered,
    host: &Host,
    interrupted: bool,
    counters: &Option<(CpuCounters, CpuCounters)>,
) -> RunReport {
    let workers = &g.workers;
    let mut worker_reports = Vec::with_capacity(workers.len());
    let mut jitter = Vec::with_capacity(workers.len());
    let mut node_core = BTreeMap::new();
    let noise = counters
        .as_ref()
        .map_or_else(Vec::new, |c| noise_summary(workers, c));
    // The gap logs, most upstream worker first (by the first node in data-flow order it runs).
    let mut logs: Vec<(usize, &GapLog)> = Vec::new();
    for w in workers {
        if let Some(g) = &w.gaps {
            let first = w
                .nodes
                .iter()
                .map(|n| n.index())
                .min()
                .unwrap_or(usize::MAX);
            logs.push((first, g));
        }
    }
    logs.sort_by_key(|l| l.0);
    let log_refs: Vec<&GapLog> = logs.iter().map(|l| l.1).collect();
    let plant = g.plant();
    let depth = timing.depth(NodeId::Dac);
    // Periods the plant reached (skipped ones included); a skipped sample never gets a D/A value, so it
    // counts as a miss.
    let periods = plant.last_period.map_or(0, |p| p + 1);
    let checkable = periods.saturating_sub(1 + depth);
    // each period's work over the periods no gap overlapped, once every log is complete
    let own_work = plant.latency_log.as_ref().and_then(|l| {
        let kept: Option<Vec<&WorkLog>> = workers.iter().map(|w| w.periods.work.as_ref()).collect();
        kept.map(|w| OwnWork::new(l, &w, &log_refs, checkable, depth))
    });
    for (i, w) in workers.iter().enumerate() {
        jitter.push((
            format!("release_jitter_w{i}"),
            w.periods.release_jitter.histogram().clone(),
        ));
    }
    for w in workers {
        for n in &w.nodes {
            node_core.insert(n.name(), w.core);
        }
        worker_reports.push(WorkerReport {
            nodes: w.nodes.iter().map(|n| n.name()).collect(),
            core: w.core,
            pid: w.pid,
            periods: w.periods.ran,
            release_jitter_ns: w.periods.release_jitter.summary().into(),
            busy_ns: w.periods.busy.summary().into(),
            skipped_periods: w.periods.skipped,
            sched_fifo: w.rt.as_ref().map(|r| r.to_string()),
            lost: false,
        });
    }
    let mut nodes = BTreeMap::new();
    let mut missed = BTreeMap::new();
    let mut overruns = BTreeMap::new();
    let mut stale = BTreeMap::new();
    let mut skipped = BTreeMap::new();
    let mut steps = BTreeMap::new();
    let mut histograms: Vec<(String, hdrhistogram::Histogram<u64>)> = Vec::new();
    for s in g.stages.iter().flatten() {
        let (id, c) = (s.node, s.counters);
        histograms.push((format!("node_{}", id.name()), s.compute.histogram().clone()));
        steps.insert(id.name(), c.steps);
        nodes.insert(id.name(), Percentiles::from(s.compute.summary()));
        missed.insert(id.name(), c.missed_inputs);
        overruns.insert(id.name(), c.overruns);
        stale.insert(id.name(), c.stale);
        skipped.insert(id.name(), c.skipped_samples);
    }
    // Each link's report (link `i` runs from stage `i` to the next one in the ring: its sender's counters
    // from stage `i`'s record, its receiver's, drained after every worker ended, from the next one's), and
    // what its receiver lost by design; none for a link with an end in a lost worker process.
    let ends = |i: usize| g.stages[i].as_ref().zip(g.stages[(i + 1) % 4].as_ref());
    let reports: [Option<LinkReport>; 4] = std::array::from_fn(|i| {
        ends(i).map(|(from, to)| {
            LinkReport::new(
                &from.output.stats(LINK_NAMES[i]),
                &to.input.stats(LINK_NAMES[i]),
            )
        })
    });
    // the hop histograms as the link reports above read them
    for (i, r) in reports.iter().enumerate() {
        if let (Some(r), Some((_, to))) = (r, ends(i)) {
            histograms.push((
                format!("link_{}", r.name.replace("->", "_")),
                to.input.hop_ns.clone(),
            ));
        }
    }
    histograms.insert(0, ("e2e".to_string(), plant.e2e.histogram().clone()));
    // the frames of each link that are no sample's: what its receiver (the next stage in the ring)
    // screened out, what its sender added
    let counters = g.stages.each_ref().map(|s| s.as_ref().map(|s| s.counters));
    // a UDP link's receiving socket's counters (what the network lost is lost by design)
    let udp: [Option<crate::runtime::account::run_report::UdpBack>; 4] =
        std::array::from_fn(|i| g.stages[(i + 1) % 4].as_ref().and_then(|s| s.input.udp));
    let mut links = BTreeMap::new();
    let mut link_counters = BTreeMap::new();
    // sends refused by a full link: the sender's count, so known for every link whose sending stage
    // reported, whatever became of its receiver (a lost sender's refusals are not known)
    let full_links = g
        .stages
        .iter()
        .enumerate()
        .filter_map(|(i, s)| {
            s.as_ref()
                .map(|s| s.output.stats(LINK_NAMES[i]).full_events)
        })
        .sum();
    for (i, r) in reports.iter().enumerate() {
        let (Some(r), Some(to), Some(from)) = (r, counters[(i + 1) % 4], counters[i]) else {
            continue;
        };
        let udp = udp[i];
        let (dropped, notices, copies) = (to.dropped, to.notices, to.copies);
        let lost_by_design = dropped + udp.map_or(0, |u| u.lost(r.sent));
        links.insert(
            r.name,
            Percentiles {
                count: r.received,
                p50: r.hop_p50_ns,
                p99: r.hop_p99_ns,
                p999: r.hop_p999_ns,
                max: r.hop_max_ns,
            },
        );
        link_counters.insert(
            r.name,
            LinkCounters {
                sent: r.sent,
                received: r.received.saturating_sub(dropped),
                in_flight: r.in_flight,
                lost_by_design,
                full_events: r.full_events,
                lost: r.lost,
                duplicated: r.duplicated,
                notices,
                copies,
                extras_offered: from.extras_out,
                udp,
            },
        );
    }

    let (misses_by_cause, first_misses) = attribute_listing(
        (0..checkable).filter(|&s| !plant.sample_on_time(s)),
        depth,
        &log_refs,
        FIRST_MISSES,
        ended.peer_from,
    );
    let misses = misses_by_cause.total();
    // a lost board's own figures are absent from the report (its tracking and trip, the D/A board's
    // counts; `process_fault.missing_stages` names the stages); what the injections' reports read of
    // it: its limits the defaults, its watchdog's period 0
    let ctl = g.control();
    let ctl_limits = ctl.map_or(deltaloop_nodes::boards::TripLimits::NONE, |c| c.limits);
    let dac = g.dac();
    let enc_stats = g.encoder().unwrap_or_default();
    let trip = ctl.and_then(|c| c.trip);
    let alarm = |i: usize| {
        g.stages[i].as_ref().map_or(["", ""], |s| {
            [s.alarm_names[0].as_str(), s.alarm_names[1].as_str()]
        })
    };
    let injected = Observed {
        list: &spec.faults,
        stages: g
            .stages
            .each_ref()
            .map(|s| s.as_ref().and_then(|s| s.faults.as_deref())),
        depth: NodeId::ALL.map(|n| timing.depth(n)),
        ts_ns: spec.ts_ns,
        lockstep: spec.mode == Mode::Lockstep,
        on_time: &|s| plant.sample_on_time(s),
        checkable,
        trip,
        panics: &ended.panics,
        stopped_ns: ended.stopped_ns,
        watchdog_periods: dac.map_or(0, |d| u64::from(d.watchdog_periods)),
        limits: ctl_limits,
        alarm_names: [alarm(1), alarm(2), alarm(3)],
    }
    .reports();
    let ctl_faults = ctl.map(|c| c.faults_and_saturations.0);
    let dac_counts = dac.map(|d| d.stats);
    let dac_stats = dac_counts.unwrap_or_default();
    let final_codes = dac.and_then(|d| d.stop_codes).unwrap_or(plant.applied);
    let control = ctl.map(|c| ControlFigures {
        tracking: Tracking {
            max_abs_error_counts: c.max_abs_error_counts,
            following_error_of_limit: c.peak_of_limit,
        },
        trip: c.trip.map(|t| TripReport::new(&t, spec.ts_ns)),
    });
    let plant_part = (
        plant.latches,
        plant.drive_watchdog_trips,
        plant.e2e.summary(),
        plant.fault.clone(),
        plant.fault_t_s,
        plant.pending,
        plant.joint_angles,
    );
    let (latches, drive_trips, e2e, plant_fault, plant_fault_t_s, pending, joint_angles) =
        plant_part;
    let trace = g.control_mut().and_then(|c| c.trace.take());
    RunReport {
        placement: spec.placement.name.clone(),
        placement_spec: spec.placement.spec(),
        isolation: spec.isolation,
        process_link: (spec.isolation == Isolation::Process).then(|| spec.process_link.to_string()),
        mode: spec.mode,
        policy: spec.policy,
        overrun: spec.overrun,
        wait: spec.wait.to_string(),
        wait_mode: spec.wait.mode(),
        wait_margin_ns: match spec.wait {
            Wait::Hybrid { margin_ns } => Some(margin_ns),
            _ => None,
        },
        clock: timing.clock.timebase(),
        ts_s: spec.ts_ns as f64 * 1e-9,
        cycles: periods,
        cycles_requested: spec.cycles,
        interrupted,
        deadlines_checked: checkable,
        deadline_misses: misses,
        misses_by_cause,
        first_misses,
        own_work,
        noise,
        miss_ratio: if checkable > 0 {
            misses as f64 / checkable as f64
        } else {
            0.0
        },
        late_latches: latches.late,
        full_links,
        watchdog_trips: dac_counts.map(|d| d.watchdog_trips),
        drive_watchdog_trips: drive_trips,
        dropped_latches: latches.pending_overflow,
        e2e_latency_ns: e2e.into(),
        nodes,
        links,
        link_counters,
        control,
        panics: ended.panics.clone(),
        injected,
        process_fault: None,
        remote_workers: Vec::new(),
        process_faults: Vec::new(),
        cores: node_core,
        workers: worker_reports,
        missed_inputs: missed,
        overruns,
        stale_frames: stale,
        skipped_samples: skipped,
        steps,
        dac_saturated: dac_counts.map(|d| d.saturated),
        faults: ctl_faults.zip(dac_counts).map(|(c, d)| c + d.non_finite),
        plant_fault,
        plant_fault_t_s,
        final_dac_codes: final_codes.codes,
        locked_kb: host.locked_kb,
        host_rt: host.host_rt.clone(),
        mlockall: host.mlockall.clone(),
        trace,
        encoder_stats: enc_stats,
        dac_stats,
        latch_counters: LatchCounters {
            pending_at_end: pending,
            ..latches
        },
        final_joint_angles: joint_angles,
        histograms: histograms.into_iter().chain(jitter).collect(),
    }
}

/// A test's check that a run's records read back from their serialized form give the same report
/// (`roundtrip::check`): every threaded unit-test run goes through it.
#[cfg(test)]
pub(crate) mod roundtrip {
    use super::*;

    thread_local! {
        /// The two reports of the last checked run, as JSON: from the records, and from the records
        /// serialized and read back.
        pub(crate) static LAST: std::cell::RefCell<Option<(String, String)>> =
            const { std::cell::RefCell::new(None) };
    }

    /// Serializes `g`, reads it back, computes the report of each, keeps both (`LAST`); gives back the
    /// records read back (the run's report is theirs).
    pub(crate) fn check(
        g: Gathered,
        spec: &LoopSpec,
        timing: &Timing,
        stopped_ns: u64,
        host: &Host,
        interrupted: bool,
        counters: &Option<(CpuCounters, CpuCounters)>,
    ) -> Gathered {
        let mut bytes = Vec::new();
        ciborium::into_writer(&g, &mut bytes).expect("records serialize");
        let read = || -> Gathered { ciborium::from_reader(&bytes[..]).expect("records read back") };
        let ended = Ended::of(&g.workers, stopped_ns);
        let before = collect(&ended, spec, timing, g, host, interrupted, counters);
        let back = read();
        let again = read();
        let mut after = collect(&ended, spec, timing, again, host, interrupted, counters);
        {
            let a = serde_json::to_string(&before).expect("json");
            let b = serde_json::to_string(&after).expect("json");
            // the trace is not in the report's JSON: compared bit for bit here
            let bits = |r: &RunReport| {
                r.trace
                    .as_ref()
                    .map(|t| t.rows.iter().map(|r| r.to_bits()).collect::<Vec<_>>())
            };
            assert_eq!(bits(&before), bits(&after), "trace read back differs");
            LAST.with(|l| *l.borrow_mut() = Some((a, b)));
        }
        after.trace = None;
        back
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// A run's records, serialized and read back, give the report the records gave before (every field of
    /// its JSON, and the trace bit for bit): checked by `roundtrip::check` on the run's own records.
    fn records_read_back_give_the_same_report(mode: Mode) {
        let mut s = Scenario::default();
        s.timing.mode = mode;
        s.timing.cycles = 2_000;
        s.timing.ts_s = 1e-3;
        let built = s.build(true, None).expect("the default scenario builds");
        roundtrip::LAST.with(|l| *l.borrow_mut() = None);
        let report =
            run_loop(&built.spec, built.nodes, |_| {}, &AtomicBool::new(false)).expect("the run");
        assert_eq!(report.cycles, 2_000);
        let (before, after) = roundtrip::LAST
            .with(|l| l.borrow_mut().take())
            .expect("the run's records were checked");
        let a: serde_json::Value = serde_json::from_str(&before).expect("json");
        let b: serde_json::Value = serde_json::from_str(&after).expect("json");
        let fields = a.as_object().expect("an object");
        assert!(fields.len() > 40, "{} fields", fields.len());
        for (k, v) in fields {
            assert_eq!(Some(v), b.get(k), "field {k} differs after the round trip");
        }
        assert_eq!(a, b);
    }

    #[test]
    fn lockstep_records_read_back_give_the_same_report() {
        records_read_back_give_the_same_report(Mode::Lockstep);
    }

    #[test]
    fn realtime_records_read_back_give_the_same_report() {
        records_read_back_give_the_same_report(Mode::Realtime);
    }
}
