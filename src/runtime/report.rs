//! What a run reports: the readable table and the JSON object of `deltaloop run`.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use deltaloop_channels::LinkReport;
use deltaloop_nodes::boards::{DacBoard, DacBoardStats, EncoderBoardStats};
use deltaloop_nodes::messages::DacCodes;
use serde::Serialize;

use super::harden::MemLock;
use super::metrics::{LatencyHist, Quantiles};
use super::placement::NodeId;
use super::run::LoopSpec;
use super::stage::{LatchCounters, Stage, StageCounters, Trace};
use super::worker::WorkerOutcome;

/// p50, p99, p99.9 and max of a node's compute time or a link's hop latency, ns.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Eq, Default)]
pub struct Percentiles {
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
            p50: q.p50,
            p99: q.p99,
            p999: q.p999,
            max: q.max,
        }
    }
}

/// Tracking of the references.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Tracking {
    /// Largest |reference - measured| of each joint over the run, encoder counts.
    pub max_abs_error_counts: [f64; 3],
}

/// A link's counters.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames sent.
    pub sent: u64,
    /// Frames received.
    pub received: u64,
    /// Frames still in the link at the end.
    pub in_flight: u64,
    /// Sends refused because the link was full.
    pub full_events: u64,
    /// Sequence gaps seen by the receiver (frames lost).
    pub lost: u64,
    /// Sequence numbers seen twice.
    pub duplicated: u64,
}

/// A worker's placement and timing.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct WorkerReport {
    /// Its nodes in stepping order.
    pub nodes: Vec<&'static str>,
    /// The core it was pinned to (null when pinning failed).
    pub core: Option<usize>,
    /// Periods it ran.
    pub periods: u64,
    /// Lateness of its period starts against their release instants, ns (real time, released workers).
    pub release_jitter_ns: Percentiles,
    /// Busy time per period (start of its period to the end of its last stage), ns.
    pub busy_ns: Percentiles,
    /// Periods skipped after stalls (`--overrun skip`).
    pub skipped_periods: u64,
    /// What the SCHED_FIFO request did, if made.
    pub sched_fifo: Option<String>,
}

/// Everything a run reports. Serialized as the JSON object of `deltaloop run --json`.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// The placement as given (preset name or spec).
    pub placement: String,
    /// Its spec form.
    pub placement_spec: String,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// `chained` or `pipelined`.
    pub policy: String,
    /// `catch-up` or `skip`.
    pub overrun: String,
    /// Sampling period, s.
    pub ts_s: f64,
    /// Periods run (fewer than asked if interrupted).
    pub cycles: u64,
    /// Periods asked for.
    pub cycles_requested: u64,
    /// Whether the run was interrupted (Ctrl-C) and ended early.
    pub interrupted: bool,
    /// D/A values not latched by their deadline (late or never), over the periods that can be checked.
    pub deadline_misses: u64,
    /// `deadline_misses` over the periods checked.
    pub miss_ratio: f64,
    /// D/A values latched after their deadline.
    pub late_latches: u64,
    /// Sends refused by a full link, all links.
    pub full_links: u64,
    /// D/A watchdog trips.
    pub watchdog_trips: u64,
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
    /// Tracking errors.
    pub tracking: Tracking,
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
    /// Samples a board never got (lost upstream, e.g. refused by a full link) and skipped over, by node.
    pub skipped_samples: BTreeMap<&'static str, u64>,
    /// Joint-samples the D/A board clipped to its range.
    pub dac_saturated: u64,
    /// Non-finite controller inputs or commands.
    pub faults: u64,
    /// Plant fault at the end, if any (non-finite state, left the workspace...).
    pub plant_fault: Option<String>,
    /// D/A codes left on the outputs after shutdown (zero volts).
    pub final_dac_codes: [i32; 3],
    /// What mlockall did, if asked.
    pub mlockall: Option<String>,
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
}

impl RunReport {
    /// Gathers the report from the workers' outcomes, and writes zero volts to the D/A outputs.
    pub fn collect(
        spec: &LoopSpec,
        cores: &[usize],
        workers: Vec<WorkerOutcome>,
        memlock: Option<MemLock>,
        interrupted: bool,
    ) -> RunReport {
        let mut worker_reports = Vec::new();
        let mut node_core = BTreeMap::new();
        let mut stages: Vec<Stage> = Vec::new();
        for (i, w) in workers.into_iter().enumerate() {
            let names: Vec<&'static str> = w.stages.iter().map(|s| s.id().name()).collect();
            for n in &names {
                node_core.insert(*n, w.core);
            }
            let _ = cores.get(i);
            worker_reports.push(WorkerReport {
                nodes: names,
                core: w.core,
                periods: w.periods,
                release_jitter_ns: w.release_jitter.summary().into(),
                busy_ns: w.busy.summary().into(),
                skipped_periods: w.skipped,
                sched_fifo: w.rt.map(|r| r.to_string()),
            });
            stages.extend(w.stages);
        }
        stages.sort_by_key(|s| s.id());
        let mut nodes = BTreeMap::new();
        let mut missed = BTreeMap::new();
        let mut overruns = BTreeMap::new();
        let mut stale = BTreeMap::new();
        let mut skipped = BTreeMap::new();
        for s in &stages {
            let c: StageCounters = s.counters();
            nodes.insert(s.id().name(), Percentiles::from(s.compute().summary()));
            missed.insert(s.id().name(), c.missed_inputs);
            overruns.insert(s.id().name(), c.overruns);
            stale.insert(s.id().name(), c.stale);
            skipped.insert(s.id().name(), c.skipped_samples);
        }
        let mut it = stages.into_iter();
        let (
            Some(Stage::Plant(mut plant)),
            Some(Stage::Encoder(enc)),
            Some(Stage::Control(ctl, trace)),
            Some(Stage::Dac(mut dac)),
        ) = (it.next(), it.next(), it.next(), it.next())
        else {
            unreachable!("the four stages come back, sorted")
        };
        let reports = [
            LinkReport::new(&plant.tx.stats(), enc.rx.stats()),
            LinkReport::new(&enc.tx.stats(), ctl.rx.stats()),
            LinkReport::new(&ctl.tx.stats(), dac.rx.stats()),
            LinkReport::new(&dac.tx.stats(), plant.rx.stats()),
        ];
        let mut links = BTreeMap::new();
        let mut link_counters = BTreeMap::new();
        let mut full_links = 0;
        for r in &reports {
            links.insert(
                r.name,
                Percentiles {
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
                    received: r.received,
                    in_flight: r.in_flight,
                    full_events: r.full_events,
                    lost: r.lost,
                    duplicated: r.duplicated,
                },
            );
            full_links += r.full_events;
        }
        // Shutdown: the D/A board writes zero volts, and the hardware latch takes it.
        let zero: DacCodes = dac.node.shutdown();
        plant.plant.latch_dac_codes(zero.codes);
        debug_assert_eq!(zero, DacBoard::ZERO);

        // Periods the plant reached (skipped ones included); a skipped sample never gets a D/A value, so it
        // counts as a miss.
        let periods = plant.last_period.map_or(0, |p| p + 1);
        let depth_dac = match spec.policy {
            super::Policy::Chained => 0,
            super::Policy::Pipelined => 3,
        };
        let checkable = periods.saturating_sub(1 + depth_dac);
        let misses = checkable.saturating_sub(plant.latches.on_time);
        let (ctl_faults, _) = ctl.node.faults_and_saturations();
        let dac_stats = dac.node.stats();
        let e2e: &LatencyHist = &plant.e2e;
        RunReport {
            placement: spec.placement.name.clone(),
            placement_spec: spec.placement.spec(),
            mode: spec.mode.to_string(),
            policy: spec.policy.to_string(),
            overrun: spec.overrun.to_string(),
            ts_s: spec.ts_ns as f64 * 1e-9,
            cycles: periods,
            cycles_requested: spec.cycles,
            interrupted,
            deadline_misses: misses,
            miss_ratio: if checkable > 0 {
                misses as f64 / checkable as f64
            } else {
                0.0
            },
            late_latches: plant.latches.late,
            full_links,
            watchdog_trips: dac_stats.watchdog_trips,
            dropped_latches: plant.latches.pending_overflow,
            e2e_latency_ns: e2e.summary().into(),
            nodes,
            links,
            link_counters,
            tracking: Tracking {
                max_abs_error_counts: ctl.node.max_abs_error_counts(),
            },
            cores: node_core,
            workers: worker_reports,
            missed_inputs: missed,
            overruns,
            stale_frames: stale,
            skipped_samples: skipped,
            dac_saturated: dac_stats.saturated,
            faults: ctl_faults + dac_stats.non_finite,
            plant_fault: plant.plant.fault().map(|f| f.to_string()),
            final_dac_codes: zero.codes,
            mlockall: memlock.map(|m| match m.error {
                None => "locked".to_string(),
                Some(e) => format!("refused ({e})"),
            }),
            trace,
            encoder_stats: enc.node.stats(),
            dac_stats,
            latch_counters: plant.latches,
            final_joint_angles: plant.plant.joint_angles(),
        }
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
            if self.mode == "realtime" {
                self.policy.as_str()
            } else {
                ""
            },
            self.ts_s * 1e6,
            self.cycles,
            if self.interrupted {
                " (interrupted)"
            } else {
                ""
            }
        );
        let _ = writeln!(
            s,
            "tracking: max |error| = {:.1} / {:.1} / {:.1} counts (joints 1/2/3)",
            self.tracking.max_abs_error_counts[0],
            self.tracking.max_abs_error_counts[1],
            self.tracking.max_abs_error_counts[2]
        );
        let _ = writeln!(
            s,
            "deadlines: {} missed ({:.2e}), {} late latches, {} full-link events, {} watchdog trips, {} D/A clips, {} faults",
            self.deadline_misses, self.miss_ratio, self.late_latches, self.full_links, self.watchdog_trips, self.dac_saturated, self.faults
        );
        if let Some(f) = &self.plant_fault {
            let _ = writeln!(s, "plant fault: {f}");
        }
        let _ = writeln!(
            s,
            "{:<22} {:>9} {:>9} {:>9} {:>11}  (ns)",
            "latency", "p50", "p99", "p99.9", "max"
        );
        let row = |s: &mut String, name: &str, p: &Percentiles| {
            let _ = writeln!(
                s,
                "{:<22} {:>9} {:>9} {:>9} {:>11}",
                name, p.p50, p.p99, p.p999, p.max
            );
        };
        row(&mut s, "end-to-end", &self.e2e_latency_ns);
        for (n, p) in &self.nodes {
            row(&mut s, &format!("node {n}"), p);
        }
        for (n, p) in &self.links {
            row(&mut s, &format!("link {n}"), p);
        }
        for (i, w) in self.workers.iter().enumerate() {
            if w.release_jitter_ns.max > 0 {
                row(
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
                    "w{i} [{}] on core {}{}",
                    w.nodes.join("+"),
                    w.core
                        .map_or("? (pinning failed)".to_string(), |c| c.to_string()),
                    w.sched_fifo
                        .as_ref()
                        .map_or(String::new(), |r| format!(", {r}"))
                )
            })
            .collect();
        let _ = writeln!(s, "workers: {}", cores.join("; "));
        if let Some(m) = &self.mlockall {
            let _ = writeln!(s, "mlockall: {m}");
        }
        s
    }
}

/// `NodeId` names in report order.
pub fn node_names() -> [&'static str; 4] {
    NodeId::ALL.map(NodeId::name)
}
