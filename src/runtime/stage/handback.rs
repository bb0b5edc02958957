//! What each stage hands back after a run, as plain data: its counters, its compute-time histogram, the
//! statistics of the link halves it holds (its input drained first), and what its node alone knows (the
//! plant's sample log and latches, the control board's trip and trace, the D/A board's last codes).
//!
//! A run's report is computed from these records only ([`Gathered`], read by the run's `collect`), whether
//! the stages ran as threads of this process or in worker processes that wrote their records back: the
//! records are serde-serializable (CBOR between processes: `f64`s and byte strings read back exactly), so a
//! threaded and a process run's reports come from one function.
//!
//! Each stage's injected faults come back as their log ([`StageBack::faults`]: the injections, when each
//! was applied, the events), which is what the fault reports read.

use deltaloop_channels::{LinkKind, RxStats, SeqTracker, TxStats};
use deltaloop_nodes::boards::{DacBoardStats, EncoderBoardStats, Trip, TripLimits};
use deltaloop_nodes::messages::DacCodes;
use serde::{Deserialize, Serialize};

use crate::runtime::account::metrics::{hist_bytes, LatencyHist};
use crate::runtime::account::own_work::WorkLog;
use crate::runtime::account::run_report::LatchCounters;
use crate::runtime::account::trace::Trace;
use crate::runtime::faults::inject::Alarms as _;
use crate::runtime::faults::inject::StageFaults;
use crate::runtime::placement::NodeId;
use crate::runtime::stage::contract::Stage;
use crate::runtime::stage::ring::Stages;
use crate::runtime::stage::shared::StageCounters;
use crate::runtime::stage::worker::WorkerOutcome;

/// The four links' names, link `i` from stage `i` to stage `i + 1` (data-flow order, the last one back to
/// the plant).
pub const LINK_NAMES: [&str; 4] = [
    "plant->encoder",
    "encoder->control",
    "control->dac",
    "dac->plant",
];

/// A sending half's counters ([`TxStats`] without its name, which is the link's: [`LINK_NAMES`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TxBack {
    /// Link kind.
    pub kind: LinkKind,
    /// Capacity, frames.
    pub capacity: usize,
    /// Frames accepted.
    pub sent: u64,
    /// Sends refused: the link was full.
    pub full_events: u64,
    /// Sends refused: the receiver was gone.
    pub disconnected_events: u64,
}

impl TxBack {
    fn of(s: &TxStats) -> TxBack {
        TxBack {
            kind: s.kind,
            capacity: s.capacity,
            sent: s.sent,
            full_events: s.full_events,
            disconnected_events: s.disconnected_events,
        }
    }

    /// The counters as the link reports read them, named `name`.
    pub fn stats(&self, name: &'static str) -> TxStats {
        TxStats {
            name,
            kind: self.kind,
            capacity: self.capacity,
            sent: self.sent,
            full_events: self.full_events,
            disconnected_events: self.disconnected_events,
        }
    }
}

/// A receiving half's statistics ([`RxStats`] without its name and hook), hop histogram included.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RxBack {
    /// Link kind.
    pub kind: LinkKind,
    /// Capacity, frames.
    pub capacity: usize,
    /// Frames received.
    pub received: u64,
    /// Frames drained after the run.
    pub drained: u64,
    /// Frames recorded.
    pub recorded: u64,
    /// The sequence checks: next expected, gaps, duplicates, reordered, stale.
    pub seq: [u64; 5],
    /// Timed-out waits.
    pub timeouts: u64,
    /// Hops above the histogram's bound.
    pub hop_saturated: u64,
    /// Frames sent "after" they were received (clocks disagree).
    pub clock_backwards: u64,
    /// The hop latencies, ns.
    #[serde(with = "hist_bytes")]
    pub hop_ns: hdrhistogram::Histogram<u64>,
    /// A UDP link's socket counters (`--process-link udp`), `None` for every other kind.
    #[serde(default)]
    pub udp: Option<crate::runtime::account::run_report::UdpBack>,
}

impl RxBack {
    fn of(s: &RxStats) -> RxBack {
        RxBack {
            kind: s.kind,
            capacity: s.capacity,
            received: s.received,
            drained: s.drained,
            recorded: s.recorded,
            seq: [
                s.seq.expected,
                s.seq.gaps,
                s.seq.duplicates,
                s.seq.reordered,
                s.seq.stale,
            ],
            timeouts: s.timeouts,
            hop_saturated: s.hop_saturated,
            clock_backwards: s.clock_backwards,
            hop_ns: s.hop_ns.clone(),
            udp: None,
        }
    }

    /// The statistics as the link reports read them, named `name`.
    pub fn stats(&self, name: &'static str) -> RxStats {
        let [expected, gaps, duplicates, reordered, stale] = self.seq;
        // (the window of recent sequence numbers is the live check's, not the report's)
        let mut seq = SeqTracker::default();
        seq.expected = expected;
        seq.gaps = gaps;
        seq.duplicates = duplicates;
        seq.reordered = reordered;
        seq.stale = stale;
        RxStats {
            name,
            kind: self.kind,
            capacity: self.capacity,
            received: self.received,
            drained: self.drained,
            recorded: self.recorded,
            seq,
            timeouts: self.timeouts,
            hop_saturated: self.hop_saturated,
            clock_backwards: self.clock_backwards,
            hop_ns: self.hop_ns.clone(),
            hop_hook: None,
        }
    }
}

/// What the plant stage alone knows after the run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PlantBack {
    /// End-to-end latency of each sample, ns.
    pub e2e: LatencyHist,
    /// Each sample's latency, when kept (the gap-free bounds).
    pub latency_log: Option<WorkLog>,
    /// The last period it ran.
    pub last_period: Option<u64>,
    /// One bit per sample: latched by its deadline.
    pub on_time_samples: Vec<u64>,
    /// Its latch counters (`pending_at_end` not yet set).
    pub latches: LatchCounters,
    /// D/A values still pending at the end.
    pub pending: u64,
    /// The drive watchdog's trips.
    pub drive_watchdog_trips: u64,
    /// The plant's fault, as text.
    pub fault: Option<String>,
    /// When it faulted, s (a bad step has no time).
    pub fault_t_s: Option<f64>,
    /// Joint angles at the end, rad.
    pub joint_angles: [f64; 3],
    /// The codes its D/A latch held at the end of the run (before the D/A board's last word).
    pub applied: DacCodes,
}

impl PlantBack {
    /// Whether sample `s` latched by its deadline (false beyond the sample log), as
    /// [`PlantStage::sample_on_time`](crate::runtime::stage::plant::PlantStage::sample_on_time).
    pub fn sample_on_time(&self, s: u64) -> bool {
        usize::try_from(s / 64)
            .ok()
            .and_then(|i| self.on_time_samples.get(i))
            .is_some_and(|w| w >> (s % 64) & 1 == 1)
    }
}

/// What the control board alone knows after the run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ControlBack {
    /// Its trip, if it tripped.
    pub trip: Option<Trip>,
    /// Its trip limits.
    pub limits: TripLimits,
    /// Non-finite states and saturations.
    pub faults_and_saturations: (u64, u64),
    /// The largest following error of each joint, counts.
    pub max_abs_error_counts: [f64; 3],
    /// The peak following error of each joint, as a fraction of its limit.
    pub peak_of_limit: [f64; 3],
    /// The per-period trace, if kept.
    pub trace: Option<Box<Trace>>,
}

/// What the D/A board alone knows after the run.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct DacBack {
    /// Its watchdog, periods.
    pub watchdog_periods: u32,
    /// Its counters.
    pub stats: DacBoardStats,
    /// The codes it left behind when it stopped (zero volts), for the plant's latch.
    pub stop_codes: Option<DacCodes>,
}

/// A node's own part of its stage's record.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Own {
    /// The plant's.
    Plant(Box<PlantBack>),
    /// The encoder board's counters.
    Encoder(EncoderBoardStats),
    /// The control board's.
    Control(Box<ControlBack>),
    /// The D/A board's.
    Dac(DacBack),
}

/// What one stage hands back after the run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageBack {
    /// Its node.
    pub node: NodeId,
    /// Its counters (after the boards' stop).
    pub counters: StageCounters,
    /// Its compute time of each period, ns.
    pub compute: LatencyHist,
    /// Its input link's receiving half, drained.
    pub input: RxBack,
    /// Its output link's sending half.
    pub output: TxBack,
    /// Its node's alarm names (the boards': what the fault reports name).
    pub alarm_names: [String; 2],
    /// The faults injected into it and their log (none: nothing injected).
    pub faults: Option<Box<StageFaults>>,
    /// What its node alone knows.
    pub own: Own,
}

/// Everything a run's workers and stages handed back: the four stages' records in data-flow order and
/// each worker's outcome, in placement order. The run's report is computed from it alone.
#[derive(Serialize, Deserialize)]
pub struct Gathered {
    /// The stages' records: plant, encoder, control, dac (none: a stage whose worker process was lost,
    /// whose figures are absent from the report; the plant's is always there).
    pub stages: [Option<StageBack>; 4],
    /// The workers' outcomes, in the placement's order.
    pub workers: Vec<WorkerOutcome>,
}

impl Gathered {
    /// The plant's stage record (always there: `assemble` refuses records without it).
    pub fn plant_stage(&self) -> &StageBack {
        self.stages[0]
            .as_ref()
            .expect("the plant's record (`assemble` checked it)")
    }

    /// The plant's own record.
    pub fn plant(&self) -> &PlantBack {
        match &self.plant_stage().own {
            Own::Plant(p) => p,
            _ => unreachable!("stage 0 is the plant's (built by `records`)"),
        }
    }

    /// The control board's own record (none: its worker was lost).
    pub fn control(&self) -> Option<&ControlBack> {
        match self.stages[2].as_ref().map(|s| &s.own) {
            Some(Own::Control(c)) => Some(c),
            _ => None,
        }
    }

    /// The control board's own record, to take its trace.
    pub fn control_mut(&mut self) -> Option<&mut ControlBack> {
        match self.stages[2].as_mut().map(|s| &mut s.own) {
            Some(Own::Control(c)) => Some(c),
            _ => None,
        }
    }

    /// The encoder board's counters (none: its worker was lost).
    pub fn encoder(&self) -> Option<EncoderBoardStats> {
        match self.stages[1].as_ref().map(|s| &s.own) {
            Some(Own::Encoder(e)) => Some(*e),
            _ => None,
        }
    }

    /// The D/A board's own record (none: its worker was lost).
    pub fn dac(&self) -> Option<DacBack> {
        match self.stages[3].as_ref().map(|s| &s.own) {
            Some(Own::Dac(d)) => Some(*d),
            _ => None,
        }
    }

    /// Assembles the stages' records, each held once by one of the records in `parts` (e.g. one part per
    /// worker process), into data-flow order; `None` if a node's record is given twice, or is missing and
    /// not among `absent` (the stages of lost worker processes), or the plant's is missing.
    pub fn assemble(
        parts: Vec<StageBack>,
        workers: Vec<WorkerOutcome>,
        absent: &[NodeId],
    ) -> Option<Gathered> {
        let mut slots: [Option<StageBack>; 4] = Default::default();
        for p in parts {
            let i = p.node.index();
            if slots[i].is_some() || absent.contains(&p.node) {
                return None;
            }
            slots[i] = Some(p);
        }
        let complete = NodeId::ALL
            .iter()
            .all(|n| slots[n.index()].is_some() || absent.contains(n));
        (complete && slots[0].is_some()).then_some(Gathered {
            stages: slots,
            workers,
        })
    }
}

/// Stops the boards of `stages` that `held` names after the last period, as a threaded run always did
/// (their [`Node::stop`](deltaloop_nodes::node::Node::stop)); the plant's D/A latch takes the D/A board's
/// last codes (zero volts) when both are held. Returns those codes, for the D/A board's record.
pub fn stop_held(stages: &mut Stages, held: &[NodeId]) -> Option<DacCodes> {
    let holds = |n: NodeId| held.contains(&n);
    let mut stop_codes = None;
    if holds(NodeId::Encoder) {
        let _ = stages.encoder.stop();
    }
    if holds(NodeId::Control) {
        let _ = stages.control.board.stop();
    }
    if holds(NodeId::Dac) {
        stop_codes = stages.dac.stop();
    }
    if let (true, Some(c)) = (holds(NodeId::Plant), stop_codes) {
        stages.plant.stop(c);
    }
    stop_codes
}

/// The records of the stages of `stages` that `held` names (all four in a threaded run, a worker's share
/// in a worker process), after every worker has ended and the held boards were stopped
/// ([`stop_held`], which gave `stop_codes`): each held stage's input link drained (what was in flight),
/// then read. The report takes the final codes from the D/A board's record, so a plant in another process
/// than its D/A board gives the same report.
pub fn records(
    stages: &mut Stages,
    held: &[NodeId],
    stop_codes: Option<DacCodes>,
) -> Vec<StageBack> {
    let holds = |n: NodeId| held.contains(&n);
    for s in stages.ring() {
        if holds(s.id()) {
            s.drain_input();
        }
    }
    let mut out = Vec::with_capacity(held.len());
    for id in NodeId::ALL {
        if !holds(id) {
            continue;
        }
        let own = match id {
            NodeId::Plant => {
                let p = &mut stages.plant;
                let fault = p.plant.fault();
                Own::Plant(Box::new(PlantBack {
                    e2e: p.e2e.clone(),
                    latency_log: p.latency_log.take(),
                    last_period: p.last_period,
                    on_time_samples: p.on_time_samples.clone(),
                    latches: p.latches,
                    pending: p.pending() as u64,
                    drive_watchdog_trips: p.drive_watchdog.map_or(0, |w| w.trips()),
                    fault: fault.map(|f| f.to_string()),
                    fault_t_s: fault.and_then(|f| {
                        use deltaloop_sim::delta::PlantFault as F;
                        match f {
                            F::NonFiniteState { time_s }
                            | F::LeftWorkspace { time_s, .. }
                            | F::JointOutOfRange { time_s, .. } => Some(time_s),
                            F::BadStep { .. } => None,
                        }
                    }),
                    joint_angles: p.plant.joint_angles(),
                    applied: p.applied,
                }))
            }
            NodeId::Encoder => Own::Encoder(stages.encoder.node.stats()),
            NodeId::Control => {
                let c = &mut stages.control;
                let n = &c.board.node;
                Own::Control(Box::new(ControlBack {
                    trip: n.trip(),
                    limits: n.limits(),
                    faults_and_saturations: n.faults_and_saturations(),
                    max_abs_error_counts: n.max_abs_error_counts(),
                    peak_of_limit: n.peak_of_limit(),
                    trace: c.trace.take(),
                }))
            }
            NodeId::Dac => Own::Dac(DacBack {
                watchdog_periods: stages.dac.node.watchdog_periods(),
                stats: stages.dac.node.stats(),
                stop_codes,
            }),
        };
        let alarm_names = match id {
            NodeId::Plant => ["", ""],
            NodeId::Encoder => stages.encoder.node.alarm_names(),
            NodeId::Control => stages.control.board.node.alarm_names(),
            NodeId::Dac => stages.dac.node.alarm_names(),
        }
        .map(String::from);
        let s: &dyn Stage = stages.ring_ref()[id.index()];
        out.push(StageBack {
            node: id,
            counters: s.counters(),
            compute: s.compute().clone(),
            input: RxBack {
                udp: s
                    .input_udp()
                    .as_ref()
                    .map(crate::runtime::account::run_report::UdpBack::of),
                ..RxBack::of(s.input_stats())
            },
            output: TxBack::of(&s.output_stats()),
            alarm_names,
            faults: s.faults().map(|f| Box::new(f.clone())),
            own,
        });
    }
    out
}
