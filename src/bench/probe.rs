//! One measured run of a loop configuration at one sampling time: the partitioned runtime
//! ([`crate::runtime::run_loop`]) or the sequential real-time plain loop
//! ([`crate::bench::plain_rt::run_plain_realtime`]), both on the main-job scenario (whole DELTA robot,
//! P-P-PI XR 18 on all joints) with its sampling time, cycles, links and synthetic load replaced.

use std::collections::BTreeMap;
use std::fmt;
use std::sync::atomic::AtomicBool;

use deltaloop_channels::LinkKind;
use serde::Serialize;

use crate::bench::plain_rt::run_plain_realtime;
use crate::runtime::account::causes::MissesByCause;
use crate::runtime::account::run_report::{Percentiles, RunReport};
use crate::runtime::capture::counts_replay::Replay;
use crate::runtime::placement::NodeId;
use crate::runtime::time::wait::Wait;
use crate::runtime::{run_loop, Isolation, Mode, Placement, Policy};
use crate::scenario::{Scenario, ScenarioError};
use deltaloop_channels::ProcessLinkKind;

/// Why one measured run cannot be made ([`measure`]); `target` and `ts_ns` name the run.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    /// The target's placement does not parse.
    #[error(transparent)]
    Placement(#[from] crate::runtime::placement::PlacementError),
    /// The scenario cannot be built at this sampling time.
    #[error("building the scenario for {target} at Ts = {ts_ns} ns")]
    Build {
        /// The target, as it prints.
        target: String,
        /// The sampling time, ns.
        ts_ns: u64,
        /// Why.
        #[source]
        source: Box<ScenarioError>,
    },
    /// `--plant replay:` asked of the plain loop.
    #[error("the plain loop has no controller-only mode (--plant replay: runs the runtime only)")]
    PlainReplay,
    /// The recorded counts do not cover the run.
    #[error(transparent)]
    Replay(#[from] crate::runtime::capture::counts_replay::ReplayError),
    /// The runtime refuses the run.
    #[error("running {target} at Ts = {ts_ns} ns")]
    Run {
        /// The target, as it prints.
        target: String,
        /// The sampling time, ns.
        ts_ns: u64,
        /// Why (boxed: the error stays small).
        #[source]
        source: Box<crate::runtime::run::RunError>,
    },
    /// The process run refuses the run, or a worker process failed.
    #[error("running {target} at Ts = {ts_ns} ns")]
    Process {
        /// The target, as it prints.
        target: String,
        /// The sampling time, ns.
        ts_ns: u64,
        /// Why (boxed: the error stays small).
        #[source]
        source: Box<crate::runtime::process::ProcessError>,
    },
    /// The run's histograms cannot be added to the `--hlog` log.
    #[error(transparent)]
    Hlog(#[from] crate::export::hlog::HlogError),
}

/// What runs: the partitioned runtime under a placement, policy and link kind, or the plain loop.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// The runtime: workers pinned to cores, links between them.
    Runtime {
        /// Preset name or spec.
        placement: String,
        /// Chained or pipelined.
        policy: Policy,
        /// Link kind of all four links (in process isolation: of the links inside a worker process).
        link: LinkKind,
        /// Where the workers run: threads of this process, or each a process of its own.
        isolation: Isolation,
        /// The links between worker processes (`None` in thread isolation).
        process_link: Option<ProcessLinkKind>,
    },
    /// The sequential plain loop on one pinned core, no links (the baseline).
    Plain,
}

impl Target {
    /// The placement name for reports (`plain-sequential` for the plain loop).
    pub fn placement(&self) -> String {
        match self {
            Target::Runtime { placement, .. } => placement.clone(),
            Target::Plain => "plain-sequential".into(),
        }
    }

    /// The policy name for reports (the plain loop is chained by construction).
    pub fn policy(&self) -> Policy {
        match self {
            Target::Runtime { policy, .. } => *policy,
            Target::Plain => Policy::Chained,
        }
    }

    /// The links it runs over ([`Links::None`] for the plain loop).
    pub fn link(&self) -> Links {
        match self {
            Target::Runtime { link, .. } => Links::Kind(*link),
            Target::Plain => Links::None,
        }
    }

    /// Where its workers run (the plain loop: a thread of this process).
    pub fn isolation(&self) -> Isolation {
        match self {
            Target::Runtime { isolation, .. } => *isolation,
            Target::Plain => Isolation::Thread,
        }
    }

    /// The links between its worker processes (`None` in thread isolation and for the plain loop).
    pub fn process_link(&self) -> Option<ProcessLinkKind> {
        match self {
            Target::Runtime { process_link, .. } => *process_link,
            Target::Plain => None,
        }
    }

    /// A runtime target in thread isolation (today's configurations).
    pub fn threaded(placement: &str, policy: Policy, link: LinkKind) -> Target {
        Target::Runtime {
            placement: placement.into(),
            policy,
            link,
            isolation: Isolation::Thread,
            process_link: None,
        }
    }
}

/// The isolation suffix of a configuration's label: empty in thread isolation, ` process memfd` in
/// process isolation (so thread labels read as before the isolation axis).
pub fn isolation_suffix(isolation: Isolation, process_link: Option<ProcessLinkKind>) -> String {
    match isolation {
        Isolation::Thread => String::new(),
        Isolation::Process => format!(
            " process {}",
            process_link.unwrap_or(ProcessLinkKind::Memfd)
        ),
    }
}

/// The links a measured configuration ran over: a link kind, or none (the plain loop). Written `rtrb`,
/// `mpsc`... or `none` in reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Links {
    /// All four links of this kind.
    Kind(LinkKind),
    /// No links: the plain loop.
    None,
}

impl Links {
    /// The configurations the noise model is drawn for: the rtrb links and the plain loop.
    pub fn is_baseline(self) -> bool {
        matches!(self, Links::Kind(LinkKind::Rtrb) | Links::None)
    }

    /// The name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Links::Kind(k) => k.name(),
            Links::None => "none",
        }
    }
}

impl fmt::Display for Links {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.name())
    }
}

impl Serialize for Links {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl fmt::Display for Target {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {} {}{}",
            self.placement(),
            self.policy(),
            self.link(),
            isolation_suffix(self.isolation(), self.process_link())
        )
    }
}

/// Which bound is the work bound: a period's critical path (sample to D/A latch) or the busiest worker's
/// busy time per period (a core cannot take more work per period than one period, even off the path).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Binds {
    /// The critical path is the longer (ties go to it).
    CriticalPath,
    /// The busiest worker is the longer.
    BusiestWorker,
}

impl fmt::Display for Binds {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Binds::CriticalPath => "critical path",
            Binds::BusiestWorker => "busiest worker",
        })
    }
}

/// The work bound of one run: the critical path of a period and the busiest worker's busy time per
/// period (p50 and p99 each), the larger of the two at each percentile, and which one binds at p99 (see
/// [`work_bound`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct WorkBound {
    /// The critical path of one period at p50, ns (chained: sample to latch; pipelined: the busiest
    /// worker).
    pub critical_path_p50_ns: u64,
    /// The critical path at p99, ns.
    pub critical_path_p99_ns: u64,
    /// The busiest worker's busy time per period (its stages plus the plant's integration ahead), p50, ns.
    pub busiest_worker_p50_ns: u64,
    /// The busiest worker's busy time per period, p99, ns.
    pub busiest_worker_p99_ns: u64,
    /// The work bound at p50: the larger of the critical path and the busiest worker, ns.
    pub work_bound_p50_ns: u64,
    /// The work bound at p99 (the work-bound sampling time), ns.
    pub work_bound_p99_ns: u64,
    /// Which of the two binds at p99.
    pub binds: Binds,
}

impl WorkBound {
    /// The work bound from the critical path and the busiest worker, `(p50, p99)` each, ns.
    pub fn new(critical: (u64, u64), busiest: (u64, u64)) -> WorkBound {
        let binds = if busiest.1 > critical.1 {
            Binds::BusiestWorker
        } else {
            Binds::CriticalPath
        };
        WorkBound {
            critical_path_p50_ns: critical.0,
            critical_path_p99_ns: critical.1,
            busiest_worker_p50_ns: busiest.0,
            busiest_worker_p99_ns: busiest.1,
            work_bound_p50_ns: critical.0.max(busiest.0),
            work_bound_p99_ns: critical.1.max(busiest.1),
            binds,
        }
    }
}

/// Where one run's time went, per node, link and worker.
#[derive(Debug, Clone, Serialize)]
pub struct Breakdown {
    /// Compute time of each node's step (including its synthetic load), ns.
    pub nodes: BTreeMap<&'static str, Percentiles>,
    /// Hop latency of each link, ns (empty for the plain loop; chained: send to receive; pipelined:
    /// includes the wait for the next period by design).
    pub links: BTreeMap<&'static str, Percentiles>,
    /// Links whose two ends ran on different workers.
    pub cross_core_links: Vec<&'static str>,
    /// Busy time of each worker per period, ns, with its nodes.
    pub workers: Vec<(String, Percentiles)>,
}

/// What one run measured, in the terms the benchmark and the budget use.
#[derive(Debug, Clone, Serialize)]
pub struct Measured {
    /// Sampling time, ns.
    pub ts_ns: u64,
    /// Periods run.
    pub cycles: u64,
    /// Deadline-miss ratio (D/A values not latched before their deadline).
    pub miss_ratio: f64,
    /// The misses by cause.
    pub misses_by_cause: MissesByCause,
    /// Own-caused misses over the periods checked: what the loop's own work misses, the host and the OS
    /// left out.
    pub own_miss_ratio: f64,
    /// Sample (release) instant to D/A latch, ns.
    pub e2e_latency_ns: Percentiles,
    /// The critical path, the busiest worker and the work bound.
    pub work: WorkBound,
    /// Release lateness of the released worker with the largest p99, ns.
    pub release_jitter_ns: Percentiles,
    /// Per node, link and worker.
    pub breakdown: Breakdown,
    /// Largest tracking error of each joint, counts.
    pub max_abs_error_counts: [f64; 3],
    /// Plant fault at the end, if any.
    pub plant_fault: Option<String>,
    /// The control board's trip to its safe state (following error, counter jump), if it tripped: the
    /// loop stopped driving the robot (`bench min-ts --sustain` fails such a run).
    pub trip: Option<String>,
    /// The own work bound: the p99 of the per-period work (the critical path's and the busiest worker's,
    /// the larger) over the periods no detected gap touched, ns, and the share of the periods left out
    /// (see [`own_work_bound`]).
    pub own_work: Option<(u64, f64)>,
    /// The cores the run's threads were pinned to.
    pub cores: Vec<usize>,
    /// The core each node ran on (nodes whose pinning failed are left out).
    pub node_cores: BTreeMap<&'static str, usize>,
}

/// The work-bound sampling time of a run, and its definition (checked against the runtime's code):
///
/// * chained: the whole chain plant -> encoder -> control -> D/A must finish inside the period, so the
///   critical path of one period is the sample-to-latch latency (the plant stage records it as
///   `applied - sample`, the D/A board's send instant minus the release instant): its p50 and p99;
/// * pipelined: each worker must finish its own stages within each period (its inputs were sent in the
///   previous period), so the critical path is the busiest worker: the largest p50 and p99 over workers of
///   `WorkerReport::busy_ns` (from the worker's release to the end of its last stage);
/// * the plain loop: its time from period start to D/A latch, not its release-to-latch latency: that one also holds the lateness of the periods that follow a stall (the runtime's chained
///   latency does not, as those periods' D/A values are never latched).
pub fn work_bound(report: &RunReport) -> (u64, u64) {
    match report.policy {
        Policy::Pipelined => busiest_worker(report),
        Policy::Chained => (report.e2e_latency_ns.p50, report.e2e_latency_ns.p99),
    }
}

/// The busiest worker's busy time per period at p50 and p99 (the largest over workers of
/// `WorkerReport::busy_ns`, which holds the plant's integration ahead too), ns.
pub fn busiest_worker(report: &RunReport) -> (u64, u64) {
    let busiest = |q: fn(&Percentiles) -> u64| {
        report
            .workers
            .iter()
            .map(|w| q(&w.busy_ns))
            .max()
            .unwrap_or(0)
    };
    (busiest(|p| p.p50), busiest(|p| p.p99))
}

/// The own work bound of a runtime run (its report's `own_work`, kept when the run was asked to keep each
/// period's work): as [`work_bound`] at p99, over the periods no detected gap overlapped (chained: the
/// sample-to-latch latency, pipelined: the busiest worker; then the larger of that and the busiest
/// worker), ns, with the share of the periods left out. `None` when nothing was kept, nothing latched,
/// or a gap overlapped every period (no worker has a gap-free period to take a p99 of: not a 0 ns bound).
pub fn own_work_bound(report: &RunReport) -> Option<(u64, f64)> {
    own_bound(report.own_work.as_ref()?, report.policy)
}

/// [`own_work_bound`] of a run's `own_work` under `policy`.
fn own_bound(o: &crate::runtime::account::own_work::OwnWork, policy: Policy) -> Option<(u64, f64)> {
    if o.workers.iter().all(|w| w.count == 0) {
        return None;
    }
    let busiest = o.busiest_worker().1;
    let path = match policy {
        Policy::Pipelined => busiest,
        Policy::Chained => (o.latency.count > 0).then_some(o.latency.p99_ns)?,
    };
    Some((path.max(busiest), o.left_out_share()))
}

/// The median hop of the cross-core links on a chained run's path, at p50 and at p99 (the medians over
/// those links of each link's p50 and p99), ns; `None` for a pipelined run (its hops wait a period by
/// design) or when no link crosses cores. `dac->plant` is left out: the plant takes the D/A codes at its
/// next release by design, so that hop waits a period.
pub fn cross_core_hop(policy: Policy, b: &Breakdown) -> Option<(u64, u64)> {
    if policy != Policy::Chained {
        return None;
    }
    let on_path: Vec<Percentiles> = b
        .cross_core_links
        .iter()
        .filter(|l| **l != "dac->plant")
        .filter_map(|l| b.links.get(l).copied())
        .collect();
    let med = |mut v: Vec<u64>| {
        v.sort_unstable();
        v.get(v.len() / 2).copied()
    };
    Some((
        med(on_path.iter().map(|p| p.p50).collect())?,
        med(on_path.iter().map(|p| p.p99).collect())?,
    ))
}

/// The four links in data-flow order, with their endpoints.
pub const LINKS: [(&str, NodeId, NodeId); 4] = [
    ("plant->encoder", NodeId::Plant, NodeId::Encoder),
    ("encoder->control", NodeId::Encoder, NodeId::Control),
    ("control->dac", NodeId::Control, NodeId::Dac),
    ("dac->plant", NodeId::Dac, NodeId::Plant),
];

/// The main-job scenario with `ts_ns`, `cycles` and `load_ns` (plant, encoder, control, dac) set, real time.
///
/// # Errors
/// The target's placement does not parse.
pub fn scenario(
    target: &Target,
    ts_ns: u64,
    cycles: u64,
    load_ns: [u64; 4],
) -> Result<Scenario, crate::runtime::placement::PlacementError> {
    let mut s = Scenario::default();
    s.timing.mode = Mode::Realtime;
    s.timing.ts_s = ts_ns as f64 * 1e-9;
    s.timing.cycles = cycles;
    if let Target::Runtime {
        placement,
        policy,
        link,
        isolation,
        process_link,
    } = target
    {
        s.timing.placement = placement.parse()?;
        s.timing.policy = *policy;
        s.timing.link = *link;
        s.timing.isolation = *isolation;
        if let Some(k) = process_link {
            s.timing.process_link = *k;
        }
    }
    s.load_ns.plant = load_ns[0];
    s.load_ns.encoder = load_ns[1];
    s.load_ns.control = load_ns[2];
    s.load_ns.dac = load_ns[3];
    Ok(s)
}

/// How the measured loops run, the same for every probe of a benchmark (`cli::flags::LoopArgs` checked).
#[derive(Debug, Clone)]
pub struct RunSetup {
    /// Synthetic load per node (plant, encoder, control, dac), ns per step (0: none).
    pub load_ns: [u64; 4],
    /// `SCHED_FIFO` priority (and `mlockall`) for the workers (or the plain loop's thread), if asked for.
    pub harden: Option<i32>,
    /// How released threads wait for their releases.
    pub wait: Wait,
    /// Controller-only: the counts of a recorded run instead of the plant (the runtime only).
    pub replay: Option<Replay>,
    /// The deltaloop binary worker processes are started from in process isolation (`None`:
    /// `/proc/self/exe`, this executable; a library's tests give `CARGO_BIN_EXE_deltaloop`).
    pub worker_exe: Option<std::path::PathBuf>,
}

/// Runs `target` once at `ts_ns` for `cycles` periods as `setup` says.
///
/// # Errors
/// The scenario cannot be built at this `Ts`, or the runtime refuses the placement.
pub fn measure(
    target: &Target,
    ts_ns: u64,
    cycles: u64,
    setup: &RunSetup,
) -> Result<Measured, ProbeError> {
    measure_logged(target, ts_ns, cycles, setup, None)
}

/// [`measure`], the run's latency histograms added to `hlog` if given (`--hlog`).
///
/// # Errors
/// As [`measure`].
pub fn measure_logged(
    target: &Target,
    ts_ns: u64,
    cycles: u64,
    setup: &RunSetup,
    hlog: Option<&mut crate::export::hlog::Rounds>,
) -> Result<Measured, ProbeError> {
    let began = std::time::Instant::now();
    let RunSetup {
        load_ns,
        harden,
        wait,
        ref replay,
        ref worker_exe,
    } = *setup;
    let mut s = scenario(target, ts_ns, cycles, load_ns)?;
    let process = target.isolation() == Isolation::Process;
    if process {
        // the worker processes build their nodes and their wait from the scenario: the wait set there
        let (mode, margin_us) = match wait {
            Wait::Spin => (crate::runtime::time::wait::WaitMode::Spin, None),
            Wait::Sleep => (crate::runtime::time::wait::WaitMode::Sleep, None),
            Wait::Hybrid { margin_ns } => (
                crate::runtime::time::wait::WaitMode::Hybrid,
                Some(margin_ns as f64 / 1e3),
            ),
        };
        s.timing.wait = mode;
        s.timing.wait_margin_us = margin_us;
    }
    let mut built = s.build(false, harden).map_err(|e| ProbeError::Build {
        target: target.to_string(),
        ts_ns,
        source: Box::new(e),
    })?;
    built.spec.wait = wait;
    built.spec.keep_period_work = true;
    if let Some(r) = replay {
        if *target == Target::Plain {
            return Err(ProbeError::PlainReplay);
        }
        r.check_covers(built.spec.cycles)?;
        built.spec.replay = Some(r.counts.clone());
    }
    match target {
        Target::Runtime { .. } if process => {
            let never = AtomicBool::new(false);
            let exe = worker_exe
                .as_deref()
                .unwrap_or(std::path::Path::new("/proc/self/exe"));
            let failed = |source: crate::runtime::process::ProcessError| ProbeError::Process {
                target: target.to_string(),
                ts_ns,
                source: Box::new(source),
            };
            // `--hlog`: the workers count into this process's mirror, one mapping they all map (made
            // once, before the mirror starts; the `--plant replay:` counts go in the plant worker's job)
            if hlog.is_some() {
                crate::runtime::process::seconds_map::share().map_err(|e| failed(e.into()))?;
            }
            let mut secs = hlog.is_some().then(crate::export::hlog::Seconds::start);
            let tick = |_| secs.iter_mut().for_each(crate::export::hlog::Seconds::tick);
            let r = crate::runtime::process::run_processes_with(exe, &s, &built.spec, tick, &never)
                .map_err(failed)?;
            if let (Some(h), Some(s)) = (hlog, secs) {
                h.add_run(s, &r)?;
            }
            Ok(from_report(&r, &built.spec.placement))
        }
        Target::Runtime { .. } => {
            let never = AtomicBool::new(false);
            let mut secs = hlog.is_some().then(crate::export::hlog::Seconds::start);
            let tick = |_| secs.iter_mut().for_each(crate::export::hlog::Seconds::tick);
            let r = run_loop(&built.spec, built.nodes, tick, &never).map_err(|source| {
                ProbeError::Run {
                    target: target.to_string(),
                    ts_ns,
                    source: Box::new(source),
                }
            })?;
            if let (Some(h), Some(s)) = (hlog, secs) {
                h.add_run(s, &r)?;
            }
            Ok(from_report(&r, &built.spec.placement))
        }
        Target::Plain => {
            let core = crate::runtime::host::cores::allowed_cores()
                .first()
                .copied();
            let r = run_plain_realtime(built.nodes, ts_ns, cycles, core, load_ns, harden, wait);
            if let Some(h) = hlog {
                let c = |i: usize| r.compute[i].histogram();
                h.add_whole(
                    began,
                    &[
                        ("e2e", r.e2e.histogram()),
                        ("node_plant", c(0)),
                        ("node_encoder", c(1)),
                        ("node_control", c(2)),
                        ("node_dac", c(3)),
                        ("release_jitter_w0", r.release_jitter.histogram()),
                    ],
                )?;
            }
            let e2e: Percentiles = r.e2e.summary().into();
            let busy: Percentiles = r.busy.summary().into();
            let path: Percentiles = r.path.summary().into();
            let untouched: Percentiles = r.busy_untouched.summary().into();
            let own_work = (untouched.count > 0).then(|| {
                (
                    untouched.p99,
                    1.0 - untouched.count as f64 / r.cycles.max(1) as f64,
                )
            });
            let mut nodes = BTreeMap::new();
            for (i, n) in NodeId::ALL.iter().enumerate() {
                nodes.insert(n.name(), r.compute[i].summary().into());
            }
            Ok(Measured {
                ts_ns,
                cycles: r.cycles,
                miss_ratio: r.miss_ratio,
                misses_by_cause: r.misses_by_cause,
                own_miss_ratio: r.misses_by_cause.own as f64 / r.cycles.max(1) as f64,
                e2e_latency_ns: e2e,
                work: WorkBound::new((path.p50, path.p99), (busy.p50, busy.p99)),
                release_jitter_ns: r.release_jitter.summary().into(),
                breakdown: Breakdown {
                    nodes,
                    links: BTreeMap::new(),
                    cross_core_links: Vec::new(),
                    workers: vec![("plant+encoder+control+dac".into(), busy)],
                },
                own_work,
                cores: r.core.into_iter().collect(),
                node_cores: r
                    .core
                    .map(|c| NodeId::ALL.iter().map(|n| (n.name(), c)).collect())
                    .unwrap_or_default(),
                max_abs_error_counts: r.max_abs_error_counts,
                plant_fault: r.plant_fault,
                trip: r.trip,
            })
        }
    }
}

/// The benchmark's view of a runtime report.
pub fn from_report(r: &RunReport, placement: &Placement) -> Measured {
    let cross = LINKS
        .iter()
        .filter(|(_, a, b)| placement.worker_of(*a) != placement.worker_of(*b))
        .map(|(n, _, _)| *n)
        .collect();
    let jitter = r
        .workers
        .iter()
        .map(|w| w.release_jitter_ns)
        .max_by_key(|p| p.p99)
        .unwrap_or_default();
    Measured {
        ts_ns: deltaloop_number::seconds_to_ns(r.ts_s),
        cycles: r.cycles,
        miss_ratio: r.miss_ratio,
        misses_by_cause: r.misses_by_cause,
        own_miss_ratio: if r.miss_ratio > 0.0 {
            r.miss_ratio * r.misses_by_cause.own as f64 / r.deadline_misses as f64
        } else {
            0.0
        },
        e2e_latency_ns: r.e2e_latency_ns,
        work: WorkBound::new(work_bound(r), busiest_worker(r)),
        release_jitter_ns: jitter,
        breakdown: Breakdown {
            nodes: r.nodes.clone(),
            links: r.links.clone(),
            cross_core_links: cross,
            workers: r
                .workers
                .iter()
                .map(|w| (w.nodes.join("+"), w.busy_ns))
                .collect(),
        },
        // (a lost control board's errors are not numbers: never a bound)
        max_abs_error_counts: r
            .tracking()
            .map_or([f64::NAN; 3], |t| t.max_abs_error_counts),
        plant_fault: r.plant_fault.clone(),
        trip: r
            .trip()
            .map(|t| format!("{} on joint {} at {:.3} s", t.cause, t.joint, t.t_s)),
        own_work: own_work_bound(r),
        cores: r.workers.iter().filter_map(|w| w.core).collect(),
        node_cores: r
            .cores
            .iter()
            .filter_map(|(n, c)| c.map(|c| (*n, c)))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::account::own_work::{OwnWork, Spread};

    fn spread(count: u64, p99_ns: u64) -> Spread {
        Spread {
            count,
            p50_ns: p99_ns / 2,
            p99_ns,
        }
    }

    #[test]
    fn the_own_work_bound_is_the_larger_of_path_and_busiest_and_none_when_every_period_is_left_out()
    {
        let o = OwnWork {
            latency: spread(900, 7_000),
            workers: vec![spread(900, 3_000), spread(900, 5_000)],
            periods: 1_000,
            left_out: 100,
        };
        // chained: the sample-to-latch p99 against the busiest worker's
        assert_eq!(own_bound(&o, Policy::Chained), Some((7_000, 0.1)));
        // pipelined: the busiest worker's
        assert_eq!(own_bound(&o, Policy::Pipelined), Some((5_000, 0.1)));
        // nothing latched on a gap-free period: no chained path to bound
        let none_latched = OwnWork {
            latency: spread(0, 0),
            ..o.clone()
        };
        assert_eq!(own_bound(&none_latched, Policy::Chained), None);
        // a gap overlapped every period: no p99 of anything, and not a bound of 0 ns
        let all_out = OwnWork {
            latency: spread(0, 0),
            workers: vec![spread(0, 0), spread(0, 0)],
            periods: 1_000,
            left_out: 1_000,
        };
        assert_eq!(own_bound(&all_out, Policy::Pipelined), None);
        assert_eq!(own_bound(&all_out, Policy::Chained), None);
    }
}
