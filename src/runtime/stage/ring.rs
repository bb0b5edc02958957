//! The four stages of a run: owned, typed, by node ([`Stages`]), and lent to the workers, each its share in
//! data-flow order ([`Stage`]). What every stage shares (its counters, why it stops, the lockstep wait) is in
//! [`super::shared`].

use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard};
use deltaloop_nodes::messages::DacCodes;
use deltaloop_sim::delta::DeltaPlant;

use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::account::trace::Trace;
use crate::runtime::placement::{NodeId, Placement, PlacementError};
use crate::runtime::stage::board::BoardStage;
use crate::runtime::stage::plant::PlantStage;
use crate::runtime::stage::shared::{Abort, StageCounters, StageStop};
use crate::runtime::time::timing::Timing;
use crate::runtime::Policy;

/// The four nodes, built and ready.
#[derive(Debug, Clone)]
pub struct Nodes {
    /// The simulated robot.
    pub plant: DeltaPlant,
    /// Board 2.
    pub encoder: EncoderBoard,
    /// Board 1.
    pub control: ControlBoard,
    /// Board 3.
    pub dac: DacBoard,
}

/// The four stages of a run, by node. Each is boxed on its own and padded to whole cache-line pairs
/// (`CachePadded`: 128-byte aligned and sized on x86_64), so that stages stepped by different workers do
/// not share cache lines (boxes alone do not ensure it: the allocator packs them 16 bytes apart).
pub struct Stages {
    /// The plant.
    pub plant: Padded<PlantStage>,
    /// The encoder board.
    pub encoder: Padded<BoardStage<EncoderBoard>>,
    /// The control board.
    pub control: Padded<BoardStage<ControlBoard>>,
    /// The D/A board.
    pub dac: Padded<BoardStage<DacBoard>>,
    /// The trace the control stage writes, if asked for.
    pub trace: Option<Box<Trace>>,
}

/// A stage on the heap, on cache lines of its own.
pub type Padded<T> = Box<crossbeam::utils::CachePadded<T>>;

/// `stage` on the heap, on cache lines of its own.
pub fn padded<T>(stage: T) -> Padded<T> {
    Box::new(crossbeam::utils::CachePadded::new(stage))
}

impl Stages {
    /// Gives every stage the run's abort flag and its faults (none: nothing to do, nothing checked).
    pub fn arm(
        &mut self,
        abort: &Abort,
        faults: &[crate::runtime::faults::inject::Injection],
        t: &Timing,
    ) {
        use crate::runtime::faults::inject::StageFaults;
        let up = |n: NodeId| t.depth(NodeId::ALL[(n.index() + 3) % 4]);
        let f = |n: NodeId| StageFaults::for_node(n, faults, up(n), t.ts_ns);
        self.plant.abort = abort.clone();
        self.plant.faults = f(NodeId::Plant);
        self.encoder.abort = abort.clone();
        self.encoder.faults = f(NodeId::Encoder);
        self.control.abort = abort.clone();
        self.control.faults = f(NodeId::Control);
        self.dac.abort = abort.clone();
        self.dac.faults = f(NodeId::Dac);
    }

    /// Lends each worker of `placement` its stages, in data-flow order (plant, encoder, control, dac)
    /// whatever the order they are written in: a worker steps its nodes so, which is what lets one worker
    /// run a board and its upstream in lockstep without waiting on itself.
    ///
    /// # Errors
    /// [`PlacementError::Missing`] for a node no worker runs.
    pub fn lend<'a>(
        &'a mut self,
        placement: &Placement,
    ) -> Result<Vec<Vec<Stage<'a>>>, PlacementError> {
        let mut workers: Vec<Vec<Stage<'a>>> =
            placement.workers.iter().map(|_| Vec::new()).collect();
        let stages = [
            Stage::Plant(&mut self.plant),
            Stage::Encoder(&mut self.encoder),
            Stage::Control(&mut self.control, self.trace.as_deref_mut()),
            Stage::Dac(&mut self.dac),
        ];
        for stage in stages {
            let node = stage.id();
            let w = placement
                .worker_of(node)
                .ok_or_else(|| PlacementError::Missing {
                    spec: placement.name.clone(),
                    node,
                })?;
            workers[w].push(stage);
        }
        Ok(workers)
    }

    /// Stops the boards after the last period (their [`Node::stop`](deltaloop_nodes::node::Node::stop)),
    /// and lets the plant's D/A latch take what the D/A board leaves behind (zero volts). Returns the codes
    /// the latch holds then.
    pub fn stop(&mut self) -> DacCodes {
        // The encoder and control boards' last words have no one to go to: the loop has ended.
        let _ = self.encoder.stop();
        let _ = self.control.stop();
        if let Some(codes) = self.dac.stop() {
            self.plant.stop(codes);
        }
        self.plant.applied
    }

    /// Each stage's compute-time histogram and counters, in data-flow order.
    pub fn metrics(&self) -> [(NodeId, &LatencyHist, StageCounters); 4] {
        [
            (NodeId::Plant, &self.plant.compute, self.plant.counters),
            (
                NodeId::Encoder,
                &self.encoder.compute,
                self.encoder.counters,
            ),
            (
                NodeId::Control,
                &self.control.compute,
                self.control.counters,
            ),
            (NodeId::Dac, &self.dac.compute, self.dac.counters),
        ]
    }
}

/// A worker's handle on one stage of [`Stages`].
pub enum Stage<'a> {
    /// The plant.
    Plant(&'a mut PlantStage),
    /// The encoder board.
    Encoder(&'a mut BoardStage<EncoderBoard>),
    /// The control board, and the trace it writes (if asked for).
    Control(&'a mut BoardStage<ControlBoard>, Option<&'a mut Trace>),
    /// The D/A board.
    Dac(&'a mut BoardStage<DacBoard>),
}

impl Stage<'_> {
    /// Which node it is.
    pub fn id(&self) -> NodeId {
        match self {
            Stage::Plant(_) => NodeId::Plant,
            Stage::Encoder(_) => NodeId::Encoder,
            Stage::Control(..) => NodeId::Control,
            Stage::Dac(_) => NodeId::Dac,
        }
    }

    /// One period `k`; `begin_ns` is the worker's clock reading at the period's start (the plant's step
    /// starts there; a board's starts when its input comes).
    #[inline]
    pub fn period(&mut self, k: u64, t: &Timing, begin_ns: u64) -> Result<(), StageStop> {
        match self {
            Stage::Plant(s) => s.period(k, t, begin_ns),
            Stage::Encoder(s) => s.period(k, t).map(drop),
            Stage::Control(s, trace) => {
                let fresh = s.period(k, t)?;
                fresh.inspect(|_| crate::runtime::account::live::control(k, &s.node));
                if let (Some(sample_ns), Some(trace)) = (fresh, trace) {
                    trace.record(k, sample_ns, &s.node, s.last_out().u_v);
                }
                Ok(())
            }
            Stage::Dac(s) => s.period(k, t).map(drop),
        }
    }

    /// Work a stage does while its worker waits for the next release (real time): the plant latches the D/A
    /// values that arrived and integrates ahead. `now_ns` is the wait's clock reading just before. Returns
    /// whether it did any.
    #[inline]
    pub fn idle(&mut self, t: &Timing, now_ns: u64) -> bool {
        match self {
            Stage::Plant(s) => s.poll(t, now_ns),
            _ => false,
        }
    }

    /// Its compute time in the period it ran last, ns (its wait for input excluded).
    #[inline]
    pub fn last_compute_ns(&self) -> u64 {
        match self {
            Stage::Plant(s) => s.last_compute_ns,
            Stage::Encoder(s) => s.last_compute_ns,
            Stage::Control(s, _) => s.last_compute_ns,
            Stage::Dac(s) => s.last_compute_ns,
        }
    }

    /// When its step began in the period it ran last (its input taken, or its wait given up), clock ns;
    /// `None` when it did not step (the plant is always released: `None`).
    #[inline]
    pub fn last_start_ns(&self) -> Option<u64> {
        match self {
            Stage::Plant(_) => None,
            Stage::Encoder(s) => s.last_start_ns,
            Stage::Control(s, _) => s.last_start_ns,
            Stage::Dac(s) => s.last_start_ns,
        }
    }

    /// The period of the data it worked on in its own period `k` (see [`BoardStage::data_period`]; the
    /// plant's is `k`).
    #[inline]
    pub fn data_period(&self, k: u64) -> u64 {
        match self {
            Stage::Plant(_) => k,
            Stage::Encoder(s) => s.data_period(k),
            Stage::Control(s, _) => s.data_period(k),
            Stage::Dac(s) => s.data_period(k),
        }
    }

    /// Sends its links refused so far because they were full.
    #[inline]
    pub fn full_sends(&self) -> u64 {
        match self {
            Stage::Plant(s) => s.counters.full,
            Stage::Encoder(s) => s.counters.full,
            Stage::Control(s, _) => s.counters.full,
            Stage::Dac(s) => s.counters.full,
        }
    }

    /// Whether its worker must wait for the period's release before stepping it (the plant always; boards
    /// in the pipelined policy; chained boards instead wait for their input).
    pub fn released(&self, policy: Policy) -> bool {
        matches!(self, Stage::Plant(_)) || policy == Policy::Pipelined
    }
}
