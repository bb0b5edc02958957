//! What a run reports: the readable table and the JSON object of `deltaloop run` (gathered by
//! [`crate::runtime::run`] from the stages it ran).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use deltaloop_nodes::boards::{DacBoardStats, EncoderBoardStats};
use serde::Serialize;

use crate::runtime::account::causes::MissesByCause;
use crate::runtime::account::metrics::Quantiles;
use crate::runtime::account::trace::Trace;
use crate::runtime::host::facts::HostRt;
use crate::runtime::host::procstat::CpuNoise;
use crate::runtime::time::wait::WaitMode;
use crate::runtime::{Mode, Overrun, Policy};

/// p50, p99, p99.9 and max of a node's compute time or a link's hop latency, ns, and how many values they
/// are of. With no values (`count` 0) the four are 0 and mean nothing: tables print `-` for them.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq, Default)]
pub struct Percentiles {
    /// How many values, 0 when there were none.
    pub count: u64,
    /// Median, ns.
    pub p50: u64,
    /// 99th percentile, ns.
    pub p99: u64,
    /// 99.9th percentile, ns.
    pub p999: u64,
    /// Largest, ns.
    pub max: u64,
}

impl From<Quantiles> for Percentiles {
    fn from(q: Quantiles) -> Self {
        Percentiles {
            count: q.count,
            p50: q.p50,
            p99: q.p99,
            p999: q.p999,
            max: q.max,
        }
    }
}

/// The readable table of [`Percentiles`] rows the run and budget reports print: a first column `name`
/// wide, three 9-wide columns and a last one `max` wide, in ns.
#[derive(Debug, Clone, Copy)]
pub struct PercentileTable {
    /// Width of the row names' column.
    pub name: usize,
    /// Width of the max column.
    pub max: usize,
}

impl PercentileTable {
    /// The header line: `first` over the names, then the column names and `(ns)`.
    pub fn header(self, s: &mut String, first: &str) {
        let (w, m) = (self.name, self.max);
        let _ = writeln!(
            s,
            "{first:<w$} {:>9} {:>9} {:>9} {:>m$}  (ns)",
            "p50", "p99", "p99.9", "max"
        );
    }

    /// One row; `-` in every column when there were no values (an empty histogram is not a latency of 0).
    pub fn row(self, s: &mut String, name: &str, p: &Percentiles) {
        let (w, m) = (self.name, self.max);
        if p.count == 0 {
            let _ = writeln!(s, "{name:<w$} {:>9} {:>9} {:>9} {:>m$}", "-", "-", "-", "-");
            return;
        }
        let _ = writeln!(
            s,
            "{name:<w$} {:>9} {:>9} {:>9} {:>m$}",
            p.p50, p.p99, p.p999, p.max
        );
    }
}

/// Tracking of the references.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Tracking {
    /// Largest |reference - measured| of each joint over the run, encoder counts.
    pub max_abs_error_counts: [f64; 3],
    /// Largest following error of each joint as a fraction of its limit at that sample (1 trips).
    pub following_error_of_limit: [f64; 3],
}

/// What the control board reported: its tracking errors and its trip. In the report's JSON its two keys
/// `tracking` and `trip` stand at the report's own level (flattened), and both are absent when the
/// control board's worker process was lost (`process_fault.missing_stages` names it): a lost board's
/// figures are not reported, never 0 (`trip: null` says the board reported and did not trip).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ControlFigures {
    /// Tracking errors.
    pub tracking: Tracking,
    /// The control board's trip to its safe state (following error or counter jump), if it tripped.
    pub trip: Option<TripReport>,
}

/// The control board's trip to its safe state (`docs/faults.md`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TripReport {
    /// `following error` or `counter jump`.
    pub cause: &'static str,
    /// Joint 1, 2 or 3.
    pub joint: usize,
    /// The period the control board tripped in.
    pub period: u64,
    /// The sample it tripped on, s of loop time.
    pub t_s: f64,
    /// The following error or the jump, counts (a stuck counter: how long it stood still, ms).
    pub value_counts: f64,
    /// The limit it passed, counts (a stuck counter: ms).
    pub limit_counts: f64,
}

impl TripReport {
    /// The report of a trip, with sample instants in periods of `ts_ns`.
    pub fn new(t: &deltaloop_nodes::boards::Trip, _ts_ns: u64) -> Self {
        TripReport {
            cause: t.cause.name(),
            joint: t.joint + 1,
            period: t.period,
            t_s: t.sample_ns as f64 * 1e-9,
            value_counts: t.value_counts,
            limit_counts: t.limit_counts,
        }
    }

    /// One line for the table.
    pub fn line(&self) -> String {
        let unit = if self.cause.contains("stuck") {
            "ms"
        } else {
            "counts"
        };
        format!(
            "{} on joint {} at period {} (t = {:.6} s): {:.1} {unit} > limit {:.1} {unit}: D/A zero on every joint from then on",
            self.cause, self.joint, self.period, self.t_s, self.value_counts, self.limit_counts
        )
    }
}

/// A link's counters, read after the run (see [`crate::runtime::account::ledger`] for what they must add
/// up to: `sent == received + in_flight + lost_by_design`).
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames the link accepted from its sender.
    pub sent: u64,
    /// Frames its receiver took off it during the run and kept (the ones lost by design excluded).
    pub received: u64,
    /// Frames still in the link at the end: counted by draining it after the workers stopped (not
    /// computed from the other counters, so that a frame lost in the link shows).
    pub in_flight: u64,
    /// Frames the link lost by design: for the in-process links, the frames an injected `drop:` took off
    /// the ring and discarded, standing for a wire that loses them; for a UDP link, those and what the
    /// network lost, from the sequence numbers (`UdpBack::lost`).
    pub lost_by_design: u64,
    /// Sends refused because the link was full.
    pub full_events: u64,
    /// Sequence gaps seen by the receiver (frames lost).
    pub lost: u64,
    /// Sequence numbers seen twice.
    pub duplicated: u64,
    /// Lockstep notices its receiver took off it (frames that carry no sample; among `received`).
    pub notices: u64,
    /// Injected duplicate copies its receiver took off it (among `received`; each is also one of
    /// `duplicated`).
    pub copies: u64,
    /// Frames its sender offered that are no step's output: notices and injected copies, sent or refused
    /// (among `sent + full_events`).
    pub extras_offered: u64,
    /// A UDP link's receiving socket's counters (`--process-link udp`; absent for every other kind):
    /// what the network lost (`gaps`, the delay stage's `delay_lost`), reordered, duplicated, and the
    /// foreign and malformed datagrams dropped. Its losses are in `lost_by_design`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub udp: Option<UdpBack>,
}

/// A UDP link's receiving socket's counters, as handed back (`deltaloop_channels::UdpRxStats`): what
/// the network and the receiver dropped before delivery.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct UdpBack {
    /// Datagrams read.
    pub datagrams: u64,
    /// Frames delivered (during the run and by the drain).
    pub delivered: u64,
    /// Datagrams of another run, version or kind: dropped.
    pub foreign: u64,
    /// Datagrams of this run that were not a frame: dropped.
    pub malformed: u64,
    /// The next sequence number expected after the drain (the newest seen + 1).
    pub expected: u64,
    /// Sequence numbers never seen below it (lost by the network or the kernel).
    pub gaps: u64,
    /// Frames seen twice: dropped.
    pub duplicates: u64,
    /// Frames that came after a newer one: dropped (a missed sample).
    pub reordered: u64,
    /// Frames older than the sequence window: dropped.
    pub stale: u64,
    /// Frames the delay stage lost on purpose (`--loss`), among `gaps`.
    pub delay_lost: u64,
    /// Frames the delay stage's full queue dropped, among `gaps`.
    pub delay_full_drops: u64,
}

impl UdpBack {
    /// The counters of `u`.
    pub fn of(u: &deltaloop_channels::UdpRxStats) -> UdpBack {
        UdpBack {
            datagrams: u.datagrams,
            delivered: u.delivered,
            foreign: u.foreign,
            malformed: u.malformed,
            expected: u.seq.expected,
            gaps: u.seq.gaps,
            duplicates: u.seq.duplicates,
            reordered: u.seq.reordered,
            stale: u.seq.stale,
            delay_lost: u.delay.map_or(0, |d| d.lost),
            delay_full_drops: u.delay.map_or(0, |d| d.full_drops),
        }
    }

    /// The frames the transport lost, counted from the sequence numbers: never seen, or dropped for
    /// coming late (reordered, stale), and the tail between the newest seen and the sender's last
    /// (`sent`: its frames are numbered 0, 1, ..., a refused send takes no number).
    pub fn lost(&self, sent: u64) -> u64 {
        self.gaps
            .saturating_add(self.reordered)
            .saturating_add(self.stale)
            .saturating_add(sent.saturating_sub(self.expected))
    }
}

/// A worker's placement and timing.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct WorkerReport {
    /// Its nodes in stepping order.
    pub nodes: Vec<&'static str>,
    /// The core it was pinned to (null when pinning failed).
    pub core: Option<usize>,
    /// The process it ran in (the run's own with thread isolation, its worker process's with process
    /// isolation).
    pub pid: u32,
    /// Periods it ran.
    pub periods: u64,
    /// Lateness of its period starts against their release instants, ns (real time, released workers).
    pub release_jitter_ns: Percentiles,
    /// Busy time per period (start of its period, or of its first stage's input for a worker timed by its
    /// input, to the end of its last stage, plus work done while waiting), ns.
    pub busy_ns: Percentiles,
    /// Periods skipped after stalls (`--overrun skip`).
    pub skipped_periods: u64,
    /// What the SCHED_FIFO request did, if made.
    pub sched_fifo: Option<String>,
    /// Its worker process died or hung during the run (`--isolation process`; see the report's
    /// `process_faults`): it handed nothing back, so its periods are those it had stepped when it was
    /// lost and its jitter and busy time have no values (count 0). Absent (false) for every other worker.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub lost: bool,
}

/// How many missed samples a report lists with their causes ([`RunReport::first_misses`]).
pub const FIRST_MISSES: usize = 4_096;

/// Everything a run reports. Serialized as the JSON object of `deltaloop run --json`.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// The placement as given (preset name or spec).
    pub placement: String,
    /// Its spec form.
    pub placement_spec: String,
    /// `thread` (every worker a thread of this process) or `process` (every worker a process).
    pub isolation: crate::runtime::Isolation,
    /// The links between worker processes (`memfd`), with process isolation only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub process_link: Option<String>,
    /// `lockstep` or `realtime`.
    pub mode: Mode,
    /// `chained` or `pipelined`.
    pub policy: Policy,
    /// `catch-up` or `skip`.
    pub overrun: Overrun,
    /// How the workers waited (`spin`, `sleep`, `hybrid (margin ... us)`).
    pub wait: String,
    /// The wait's mode alone (`spin`, `sleep`, `hybrid`).
    pub wait_mode: WaitMode,
    /// The hybrid wait's margin, ns (null for spin and sleep).
    pub wait_margin_ns: Option<u64>,
    /// The timebase the run released, stamped and slept on (`tsc` or `instant`, `--clock`).
    pub clock: crate::runtime::time::clock::Timebase,
    /// Sampling period, s.
    pub ts_s: f64,
    /// Periods run (fewer than asked if interrupted).
    pub cycles: u64,
    /// Periods asked for.
    pub cycles_requested: u64,
    /// Whether the run was interrupted (Ctrl-C) and ended early.
    pub interrupted: bool,
    /// Periods whose deadline was checked: every period the plant reached but the last `1 + depth` of
    /// the D/A board (whose values could still be on their way when the run ended).
    pub deadlines_checked: u64,
    /// D/A values not latched by their deadline (late or never), over the `deadlines_checked` periods.
    pub deadline_misses: u64,
    /// The misses by cause (`host`, `os`, `own`, `unexplained`), summing to `deadline_misses`.
    pub misses_by_cause: MissesByCause,
    /// The first [`FIRST_MISSES`] missed samples, in order, each with the cause it was charged to (not in
    /// the JSON: for tests and for a look at where a run missed).
    #[serde(skip)]
    pub first_misses: Vec<crate::runtime::account::causes::Miss>,
    /// The loop's own work over the periods no detected gap overlapped (`LoopSpec::keep_period_work`, real
    /// time; absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub own_work: Option<crate::runtime::account::own_work::OwnWork>,
    /// The noise each worker's CPU saw (real time), in the spirit of `rtla osnoise`.
    pub noise: Vec<CpuNoise>,
    /// `deadline_misses` over the periods checked.
    pub miss_ratio: f64,
    /// D/A values latched after their deadline.
    pub late_latches: u64,
    /// Sends refused by a full link, counted by each link's sender: the link a lost board sends on is
    /// left out, the one it receives on counted.
    pub full_links: u64,
    /// D/A watchdog trips (the controller-side watchdog on the D/A board); absent when the D/A board's
    /// worker process was lost (`process_fault.missing_stages` names it): not reported, never 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub watchdog_trips: Option<u64>,
    /// Drive watchdog trips: the simulated amplifier disabled its output because no new D/A value came for
    /// its timeout.
    pub drive_watchdog_trips: u64,
    /// D/A values superseded before the plant reached them (more than 64 pending while it caught up).
    pub dropped_latches: u64,
    /// Sample instant to D/A latch, ns.
    pub e2e_latency_ns: Percentiles,
    /// Compute time of each node's step, ns.
    pub nodes: BTreeMap<&'static str, Percentiles>,
    /// Hop latency of each link (send to receive), ns.
    pub links: BTreeMap<&'static str, Percentiles>,
    /// Counters of each link.
    pub link_counters: BTreeMap<&'static str, LinkCounters>,
    /// The control board's tracking errors and trip (the JSON's `tracking` and `trip`); none when its
    /// worker process was lost, and then both keys are absent ([`ControlFigures`]).
    #[serde(flatten)]
    pub control: Option<ControlFigures>,
    /// Steps that panicked, caught by their workers (the run stopped).
    pub panics: Vec<crate::runtime::faults::inject::PanicReport>,
    /// The faults injected (`--inject`), and what the loop made of each.
    pub injected: Vec<crate::runtime::faults::inject::InjectedReport>,
    /// A worker process that died or hung during the run (`--isolation process`), the first one seen
    /// when several were; absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub process_fault: Option<crate::runtime::account::process_fault::ProcessFault>,
    /// The workers that ran on other hosts (`%host=`), with their clocks' offsets (estimated); absent
    /// when none did.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub remote_workers: Vec<crate::runtime::account::remote::RemoteWorkerReport>,
    /// Every worker process that died or hung, in the order they were seen (the first is
    /// `process_fault`); absent when none did.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub process_faults: Vec<crate::runtime::account::process_fault::ProcessFault>,
    /// The core each node ran on (null when pinning failed).
    pub cores: BTreeMap<&'static str, Option<usize>>,
    /// The workers.
    pub workers: Vec<WorkerReport>,
    /// Periods each node stepped without its input (deadline passed), by node.
    pub missed_inputs: BTreeMap<&'static str, u64>,
    /// Periods each node finished after the next release, by node.
    pub overruns: BTreeMap<&'static str, u64>,
    /// Stale frames discarded, by node.
    pub stale_frames: BTreeMap<&'static str, u64>,
    /// Periods each node stepped, by node.
    pub steps: BTreeMap<&'static str, u64>,
    /// Samples a board never got (lost upstream, e.g. refused by a full link) and skipped over, by node.
    pub skipped_samples: BTreeMap<&'static str, u64>,
    /// Joint-samples the D/A board clipped to its range; absent when the D/A board's worker process was
    /// lost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dac_saturated: Option<u64>,
    /// Non-finite controller inputs or commands (the control board's and the D/A board's); absent when
    /// either board's worker process was lost (a count of one board alone would read as the run's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faults: Option<u64>,
    /// Plant fault at the end, if any (non-finite state, left the workspace...).
    pub plant_fault: Option<String>,
    /// When the plant faulted, s of loop time (which came first, the fault or a trip).
    pub plant_fault_t_s: Option<f64>,
    /// D/A codes left on the outputs after shutdown (zero volts).
    pub final_dac_codes: [i32; 3],
    /// What mlockall did, if asked.
    pub mlockall: Option<String>,
    /// Memory locked by the process after the run (`VmLck` of /proc/self/status), kB, if asked.
    pub locked_kb: Option<u64>,
    /// The host's starvation guard, isolated and nohz_full cores and governors (real time; read, never
    /// changed).
    pub host_rt: Option<HostRt>,
    /// The trace, if asked for (not serialized; written as CSV by `--trace`).
    #[serde(skip)]
    pub trace: Option<Box<Trace>>,
    /// Encoder board counters.
    #[serde(skip)]
    pub encoder_stats: EncoderBoardStats,
    /// D/A board counters.
    #[serde(skip)]
    pub dac_stats: DacBoardStats,
    /// Plant latch counters.
    #[serde(skip)]
    pub latch_counters: LatchCounters,
    /// The final joint angles of the plant, rad (for determinism checks).
    #[serde(skip)]
    pub final_joint_angles: [f64; 3],
    /// The histograms the percentiles above summarise, by tag (`e2e`, `node_NAME`, `link_FROM_TO`,
    /// `release_jitter_wN`), ns: what `--hlog` writes.
    #[serde(skip)]
    pub histograms: Vec<(String, hdrhistogram::Histogram<u64>)>,
}

/// What the readable table prints for a figure of a board whose worker process was lost.
pub const NOT_REPORTED: &str = "not reported: board lost";

impl RunReport {
    /// The control board's tracking errors (none: its worker process was lost).
    pub fn tracking(&self) -> Option<&Tracking> {
        self.control.as_ref().map(|c| &c.tracking)
    }

    /// The control board's trip, if it reported one (none also when its worker process was lost: then
    /// [`RunReport::control`] is none).
    pub fn trip(&self) -> Option<&TripReport> {
        self.control.as_ref().and_then(|c| c.trip.as_ref())
    }

    /// The readable table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "run: {} ({}), {} {}, Ts = {:.3} us, {} periods{}",
            self.placement,
            self.placement_spec,
            self.mode,
            if self.mode == Mode::Realtime {
                format!("{}, wait {}, clock {}", self.policy, self.wait, self.clock)
            } else {
                String::new()
            },
            self.ts_s * 1e6,
            self.cycles,
            if self.interrupted {
                " (interrupted)"
            } else {
                ""
            }
        );
        if let Some(link) = &self.process_link {
            let _ = writeln!(
                s,
                "isolation: {}, every worker a process of its own, {link} links between them",
                self.isolation
            );
        }
        match self.tracking() {
            Some(t) => {
                let _ = writeln!(
                    s,
                    "tracking: max |error| = {:.1} / {:.1} / {:.1} counts (joints 1/2/3)",
                    t.max_abs_error_counts[0], t.max_abs_error_counts[1], t.max_abs_error_counts[2]
                );
            }
            None => {
                let _ = writeln!(s, "tracking: {NOT_REPORTED} (control)");
            }
        }
        // a lost board's counts say so (a whole run's line is as it always was)
        let count = |v: Option<u64>, what: &str| {
            v.map_or(format!("{what} {NOT_REPORTED}"), |n| format!("{n} {what}"))
        };
        let trips = match self.watchdog_trips {
            Some(n) => format!(
                "{n} watchdog trips (D/A board) + {} (drive)",
                self.drive_watchdog_trips
            ),
            None => format!(
                "{} watchdog trips (drive), the D/A board's {NOT_REPORTED}",
                self.drive_watchdog_trips
            ),
        };
        let _ = writeln!(
            s,
            "deadlines: {} missed ({:.2e}), {} late latches, {} full-link events, {trips}, {}, {}",
            self.deadline_misses,
            self.miss_ratio,
            self.late_latches,
            self.full_links,
            count(self.dac_saturated, "D/A clips"),
            count(self.faults, "faults")
        );
        if let Some(m) = self.wait_margin_ns.filter(|&m| m as f64 >= self.ts_s * 1e9) {
            let _ = writeln!(
                s,
                "wait: the hybrid margin ({:.1} us) is not below Ts ({:.1} us): every wait only spins",
                m as f64 * 1e-3,
                self.ts_s * 1e6
            );
        }
        if self.deadline_misses > 0 {
            let _ = writeln!(s, "misses by cause: {}", self.misses_by_cause.line());
        }
        if !self.noise.is_empty() {
            let _ = writeln!(
                s,
                "{:<10} {:>9} {:>9} {:>7} {:>10} {:>5} {:>5} {:>5} {:>6} {:>6} {:>10} {:>6} {:>8} {:>9} {:>9}",
                "noise",
                "run ms",
                "noise us",
                "avail%",
                "longest us",
                "own",
                "os",
                "host",
                "invcsw",
                "vcsw",
                "rq wait us",
                "faults",
                "irqs",
                "softirqs",
                "steal us"
            );
            for n in &self.noise {
                let opt = |v: Option<u64>| v.map_or("-".to_string(), |v| v.to_string());
                let _ = writeln!(
                    s,
                    "{:<10} {:>9.1} {:>9.1} {:>7.3} {:>10.1} {:>5} {:>5} {:>5} {:>6} {:>6} {:>10} {:>6} {:>8} {:>9} {:>9}",
                    format!(
                        "w{} cpu{}",
                        n.worker,
                        n.core.map_or("?".to_string(), |c| c.to_string())
                    ),
                    n.runtime_ns as f64 * 1e-6,
                    n.noise_ns as f64 * 1e-3,
                    n.cpu_available_pct,
                    n.longest_gap_ns as f64 * 1e-3,
                    n.gaps.own,
                    n.gaps.os,
                    n.gaps.host,
                    n.thread.involuntary_switches,
                    n.thread.voluntary_switches,
                    opt(n.thread.runqueue_wait_ns.map(|v| v / 1000)),
                    n.thread.page_faults,
                    opt(n.cpu.interrupts),
                    opt(n.cpu.softirqs),
                    opt(n.cpu.steal_ns.map(|v| v / 1000)),
                );
            }
        }
        if let Some(t) = self.trip() {
            let _ = writeln!(s, "TRIP: {}", t.line());
        }
        for f in &self.process_faults {
            let _ = writeln!(s, "PROCESS FAULT: {}", f.line());
        }
        for r in &self.remote_workers {
            let _ = writeln!(
                s,
                "remote worker {} at {}: its clock's offset {:.1} +- {:.1} us (estimated from {} round \
                 trips, the least {:.1} us)",
                r.worker,
                r.address,
                r.clock_offset_estimate_ns as f64 * 1e-3,
                r.clock_offset_uncertainty_ns as f64 * 1e-3,
                r.round_trips,
                r.round_trip_ns as f64 * 1e-3
            );
            if !r.links_across_hosts.is_empty() {
                let _ = writeln!(
                    s,
                    "  the hops of {} are on two hosts' clocks: estimates, within that uncertainty",
                    r.links_across_hosts.join(", ")
                );
            }
            match (&r.clock_drift_estimate, &r.clock_drift_estimate_none) {
                (Some(d), _) => {
                    let bound = |b: Option<[f64; 2]>| {
                        b.map_or("no bound (the drift was not constant)".into(), |b| {
                            format!("within [{:.2}, {:.2}] ppm", b[0], b[1])
                        })
                    };
                    let _ = writeln!(
                        s,
                        "  its clock drifted {:.2} ppm ({}; {} round trips); the phase of its releases at the end {:.1} us ({:.3} periods, +- {:.1} us): estimates",
                        d.drift_ppm,
                        bound(d.drift_bound_ppm),
                        d.round_trips,
                        d.release_phase_at_end_ns as f64 * 1e-3,
                        d.release_phase_at_end_periods,
                        d.release_phase_uncertainty_ns as f64 * 1e-3
                    );
                }
                (None, Some(why)) => {
                    let _ = writeln!(s, "  its clock's drift: not estimated: {why}");
                }
                (None, None) => {}
            }
        }
        for p in &self.panics {
            let _ = writeln!(
                s,
                "PANIC: worker {} ({} at period {}): {}; every worker stopped (periods {:?})",
                p.worker, p.node, p.period, p.message, p.workers_stopped_at
            );
        }
        if !self.injected.is_empty() {
            let _ = writeln!(
                s,
                "{:<28} {:>8} {:>9} {:>9} {:>11}  detected by / reaction",
                "injected", "period", "applied", "detected", "safe in ms"
            );
            let opt = |v: Option<u64>| v.map_or("-".to_string(), |v| v.to_string());
            for i in &self.injected {
                let _ = writeln!(
                    s,
                    "{:<28} {:>8} {:>9} {:>9} {:>11}  {} / {}",
                    i.spec,
                    i.period,
                    opt(i.applied_at_period),
                    opt(i.detected_at_period),
                    i.time_to_safe_state_ms
                        .map_or("-".to_string(), |v| format!("{v:.3}")),
                    i.detected_by,
                    i.reaction
                );
            }
        }
        if let Some(f) = &self.plant_fault {
            let _ = writeln!(s, "plant fault: {f}");
        }
        let table = PercentileTable { name: 22, max: 11 };
        table.header(&mut s, "latency");
        table.row(&mut s, "end-to-end", &self.e2e_latency_ns);
        for (n, p) in &self.nodes {
            table.row(&mut s, &format!("node {n}"), p);
        }
        for (n, p) in &self.links {
            table.row(&mut s, &format!("link {n}"), p);
        }
        for (i, w) in self.workers.iter().enumerate() {
            if w.release_jitter_ns.max > 0 {
                table.row(
                    &mut s,
                    &format!("release jitter w{i}"),
                    &w.release_jitter_ns,
                );
            }
        }
        let cores: Vec<String> = self
            .workers
            .iter()
            .enumerate()
            .map(|(i, w)| {
                format!(
                    "w{i} [{}] on core {}{}{}",
                    w.nodes.join("+"),
                    w.core
                        .map_or("? (pinning failed)".to_string(), |c| c.to_string()),
                    match self.isolation {
                        crate::runtime::Isolation::Process => format!(", pid {}", w.pid),
                        crate::runtime::Isolation::Thread => String::new(),
                    },
                    w.sched_fifo
                        .as_ref()
                        .map_or(String::new(), |r| format!(", {r}"))
                )
            })
            .collect();
        let _ = writeln!(s, "workers: {}", cores.join("; "));
        if let Some(m) = &self.mlockall {
            let _ = writeln!(
                s,
                "mlockall: {m}{}",
                self.locked_kb.map_or(String::new(), |kb| format!(
                    " ({:.1} MB locked: the cost in memory)",
                    kb as f64 / 1024.0
                ))
            );
        }
        if let Some(h) = &self.host_rt {
            let fifo = self.workers.iter().any(|w| {
                w.sched_fifo
                    .as_deref()
                    .is_some_and(|f| f.starts_with("SCHED_FIFO") && !f.contains("refused"))
            });
            let _ = writeln!(s, "host: {}", h.line());
            if fifo {
                if let Some(share) = h.rt_share().filter(|&x| x < 1.0) {
                    let period_ms = h.sched_rt_period_us.unwrap_or(1_000_000) as f64 * 1e-3;
                    let _ = writeln!(
                        s,
                        "{}",
                        fifo_cost(
                            &self.wait,
                            self.wait_mode,
                            self.wait_margin_ns,
                            self.ts_s,
                            share,
                            period_ms
                        )
                    );
                }
            }
        }
        s
    }
}

/// What SCHED_FIFO costs under the kernel's RT throttling (`share` of each `period_ms` for RT tasks), for
/// a run whose workers wait in `mode` (`wait` its report name, `margin_ns` the hybrid margin) at period
/// `ts_s`: a wait that sleeps every period (sleep, or hybrid with its margin below the period) keeps each
/// worker under the share; a spinning one is paused for the rest of each throttling period.
fn fifo_cost(
    wait: &str,
    mode: WaitMode,
    margin_ns: Option<u64>,
    ts_s: f64,
    share: f64,
    period_ms: f64,
) -> String {
    let sleeps = match mode {
        WaitMode::Spin => false,
        WaitMode::Sleep => true,
        WaitMode::Hybrid => margin_ns.is_some_and(|m| (m as f64) < ts_s * 1e9),
    };
    if sleeps {
        format!(
            "cost of SCHED_FIFO: the workers sleep before each period (wait {wait}), so none holds its core for the guard's {:.0} of each {period_ms:.0} ms and the guard need not pause it (rq wait us shows whether it did); normal tasks on their cores run while they sleep",
            share * period_ms
        )
    } else {
        format!(
            "cost of SCHED_FIFO: a worker spinning at FIFO priority is paused by the guard for {:.0} ms of each {period_ms:.0} ms (or the fair server's share), and normal tasks on its core run only then",
            (1.0 - share) * period_ms
        )
    }
}

/// What the plant stage measured about the D/A values it latched.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LatchCounters {
    /// D/A values latched by their deadline.
    pub on_time: u64,
    /// D/A values latched after their deadline (the previous output stayed in place until then).
    pub late: u64,
    /// Values dropped because 64 were already pending (latched ahead of the plant, which was catching up
    /// after a stall): the newest pending one was superseded before it was applied.
    pub pending_overflow: u64,
    /// Intervals the plant integrated.
    pub intervals: u64,
    /// The D/A board's watchdog zeros applied (no sample's value: neither on time nor late).
    pub watchdog_zeros: u64,
    /// Values still pending at the end of the run (come, not yet reached by the plant).
    pub pending_at_end: u64,
    /// Values latched before their own sample instant (the D/A worker's clock behind the release
    /// schedule's: never on one clock); their latency is recorded as 0.
    pub clock_backwards: u64,
}

#[cfg(test)]
mod tests {
    use super::{fifo_cost, PercentileTable, Percentiles, WaitMode};

    #[test]
    fn an_empty_statistic_prints_as_dashes_not_as_a_latency_of_zero() {
        let table = PercentileTable { name: 10, max: 9 };
        let mut s = String::new();
        table.row(&mut s, "empty", &Percentiles::default());
        let one = Percentiles {
            count: 1,
            ..Percentiles::default()
        };
        table.row(&mut s, "zero", &one);
        let rows: Vec<Vec<&str>> = s.lines().map(|l| l.split_whitespace().collect()).collect();
        assert_eq!(rows[0], ["empty", "-", "-", "-", "-"], "{s}");
        // one value of 0 ns is a measurement: printed as 0
        assert_eq!(rows[1], ["zero", "0", "0", "0", "0"], "{s}");
    }

    /// A sleeping wait keeps the workers under the throttling; spinning, or a hybrid margin not below
    /// the period (which only spins), is paused by it.
    #[test]
    fn the_cost_of_sched_fifo_depends_on_whether_the_wait_sleeps() {
        let under =
            |w: &str, mode: WaitMode, m: Option<u64>| fifo_cost(w, mode, m, 50e-6, 0.95, 1000.0);
        let paused = "paused by the guard for 50 ms of each 1000 ms";
        assert!(under("spin", WaitMode::Spin, None).contains(paused));
        assert!(under("hybrid (margin 60.0 us)", WaitMode::Hybrid, Some(60_000)).contains(paused));
        for (w, mode, m) in [
            ("hybrid (margin 22.4 us)", WaitMode::Hybrid, Some(22_400)),
            ("sleep", WaitMode::Sleep, None),
        ] {
            let line = under(w, mode, m);
            assert!(
                line.contains("sleep before each period") && line.contains("950 of each 1000 ms"),
                "{line}"
            );
        }
    }
}
