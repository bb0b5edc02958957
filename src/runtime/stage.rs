//! Stages: a node with its links and metrics, and what one period of it does in each time mode and policy.
//!
//! Timing contract (see `docs/runtime.md`): period `k` is released at `t_k = k Ts`. A board at depth `d`
//! processes, in period `k`, the sample taken at `t_{k-d}`: in the *chained* policy every board has depth 0
//! (encoder -> control -> dac inside the period), in the *pipelined* policy the encoder has depth 1, the
//! control board 2 and the D/A board 3 (each works on what its upstream produced in the previous period).
//! The D/A value computed from sample `s` must be latched before `t_{s+D+1}` (`D` the D/A board's depth);
//! the plant integrates each interval `[t_{k-1}, t_k]` applying every latched value from its latch instant,
//! then samples the encoders at `t_k`.

use deltaloop_channels::{RecvError, Rx, SendError, Tx};
use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard};
use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::node::{Node, Tick};
use deltaloop_sim::delta::DeltaPlant;

use super::clock::Clock;
use super::metrics::LatencyHist;
use super::placement::NodeId;
use super::{Mode, Overrun, Policy};

/// Everything a stage needs to know about time, shared by all workers of a run.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// Lockstep (virtual time) or real time.
    pub mode: Mode,
    /// Chained or pipelined.
    pub policy: Policy,
    /// Sampling period, ns.
    pub ts_ns: u64,
    /// The monotonic clock (real time; also used to measure compute times in lockstep).
    pub clock: Clock,
    /// Clock reading of the release of period 0, ns.
    pub t0_ns: u64,
    /// What a released worker does when it wakes up periods late.
    pub overrun: Overrun,
}

impl Timing {
    /// Sample instant of period `k` in the run's time base (ns since the start of period 0).
    #[inline]
    pub fn sample_ns(&self, k: u64) -> u64 {
        k * self.ts_ns
    }

    /// Clock reading at which period `k` is released.
    #[inline]
    pub fn release_ns(&self, k: u64) -> u64 {
        self.t0_ns + k * self.ts_ns
    }

    /// Now, in the run's time base (ns since the release of period 0; saturates at 0 before it).
    #[inline]
    pub fn now_run_ns(&self) -> u64 {
        self.clock.now_ns().saturating_sub(self.t0_ns)
    }

    /// How many periods after its sample a node processes it.
    pub fn depth(&self, node: NodeId) -> u64 {
        match (self.policy, node) {
            (_, NodeId::Plant) => 0,
            (Policy::Chained, _) => 0,
            (Policy::Pipelined, n) => n.index() as u64,
        }
    }
}

/// Counters of one stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageCounters {
    /// Periods stepped.
    pub steps: u64,
    /// Periods whose input did not come by its deadline (the node stepped without it).
    pub missed_inputs: u64,
    /// Periods whose output was sent after the period's deadline.
    pub overruns: u64,
    /// Frames received for an older sample than expected, discarded.
    pub stale: u64,
    /// Samples a board never got (lost upstream) and skipped over to a newer one.
    pub skipped_samples: u64,
    /// Sends refused because the link was full.
    pub full: u64,
    /// The link's other end vanished.
    pub disconnected: u64,
}

/// Why a stage could not go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageStop {
    /// A peer stage is gone (its worker ended early); lockstep cannot go on without it.
    PeerGone,
}

/// A board with its input and output links.
pub struct BoardStage<N: Node> {
    /// Which node.
    pub id: NodeId,
    /// The board.
    pub node: N,
    /// Its input link.
    pub rx: Rx<N::In>,
    /// Its output link.
    pub tx: Tx<N::Out>,
    out: N::Out,
    /// Compute time of each step, ns.
    pub compute: LatencyHist,
    /// Counters.
    pub counters: StageCounters,
    /// Synthetic load added to each step, ns (0: none).
    pub load_ns: u64,
    /// How many periods the data this chained board processes is ahead of its own period count: samples it
    /// never got (lost upstream) are skipped over, and from then on it wants, and is timed by, the newer ones.
    ahead: u64,
    /// A pipelined board's frame of a later sample than the one it wanted, kept for its own period.
    held: Option<(u64, N::In)>,
}

impl<N: Node> BoardStage<N>
where
    N::In: Send + 'static,
    N::Out: Send + 'static,
{
    /// A stage around `node`.
    pub fn new(id: NodeId, node: N, rx: Rx<N::In>, tx: Tx<N::Out>, load_ns: u64) -> Self {
        Self {
            id,
            node,
            rx,
            tx,
            out: N::Out::default(),
            compute: LatencyHist::new(),
            counters: StageCounters::default(),
            load_ns,
            ahead: 0,
            held: None,
        }
    }

    /// Waits for the frame of sample instant `want_ns`, by the rules of the mode and policy. Older frames are
    /// stale (late arrivals of samples already given up on) and are discarded and counted.
    fn receive(
        &mut self,
        k: u64,
        want_ns: u64,
        t: &Timing,
    ) -> Result<Option<(u64, N::In)>, StageStop> {
        if let Some((held_ns, payload)) = self.held {
            if held_ns > want_ns {
                return Ok(None); // still early: the wanted sample never came
            }
            self.held = None;
            if held_ns == want_ns {
                return Ok(Some((held_ns, payload)));
            }
        }
        loop {
            let frame = match t.mode {
                Mode::Lockstep => match spin_recv_lockstep(&mut self.rx) {
                    Some(f) => f,
                    None => return Err(StageStop::PeerGone),
                },
                Mode::Realtime => {
                    let deadline = match t.policy {
                        // chained: the input may come any time before the next release
                        Policy::Chained => t.release_ns(k + 1),
                        // pipelined: it must already be there at this period's release
                        Policy::Pipelined => 0,
                    };
                    match self.rx.recv_spin_until(deadline, || t.clock.now_ns()) {
                        Ok(f) => f,
                        Err(RecvError::Timeout { .. }) => return Ok(None),
                        Err(RecvError::Disconnected) => {
                            self.counters.disconnected += 1;
                            return Ok(None);
                        }
                    }
                }
            };
            self.rx.record(&frame, t.clock.now_ns());
            if frame.sample_ns == want_ns {
                return Ok(Some((frame.sample_ns, frame.payload)));
            }
            if frame.sample_ns < want_ns {
                self.counters.stale += 1;
                continue;
            }
            // A frame of a later sample than wanted: ours was never sent (lost upstream). A chained board
            // processes the newer one rather than wait (it is the freshest data there is) and the caller
            // re-phases on it; a pipelined board keeps it for the period it belongs to.
            if t.policy == Policy::Pipelined && t.mode == Mode::Realtime {
                self.held = Some((frame.sample_ns, frame.payload));
                return Ok(None);
            }
            return Ok(Some((frame.sample_ns, frame.payload)));
        }
    }

    /// The last output it produced.
    pub fn last_out(&self) -> &N::Out {
        &self.out
    }

    /// One period `k`. Returns the sample instant of a fresh output it sent (or tried to send), if any.
    pub fn period(&mut self, k: u64, t: &Timing) -> Result<Option<u64>, StageStop> {
        let depth = t.depth(self.id);
        if k < depth {
            return Ok(None); // the pipeline is still filling: no sample has reached this board yet
        }
        // The board's effective period: its own count plus the samples it skipped over.
        let ke = k + self.ahead;
        let want_ns = t.sample_ns(ke - depth);
        let (sample_ns, input) = match self.receive(ke, want_ns, t)? {
            Some((got_ns, payload)) => {
                if got_ns > want_ns {
                    let skipped = (got_ns - want_ns) / t.ts_ns;
                    self.counters.skipped_samples += skipped;
                    // A chained board is timed by its data, so it re-phases on the newer sample; a
                    // pipelined one is released by the clock and keeps its period.
                    if t.policy == Policy::Chained {
                        self.ahead += skipped;
                    }
                }
                (got_ns, Some(payload))
            }
            None => {
                self.counters.missed_inputs += 1;
                (want_ns, None)
            }
        };
        let ke = k + self.ahead;
        let start = t.clock.now_ns();
        let fresh = self.node.step(
            Tick {
                period: ke,
                sample_ns,
            },
            input.as_ref(),
            &mut self.out,
        );
        if self.load_ns > 0 {
            t.clock.spin_until(start + self.load_ns);
        }
        let end = t.clock.now_ns();
        self.compute.record(end - start);
        self.counters.steps += 1;
        if fresh {
            match self.tx.send_payload(self.out, sample_ns, end) {
                Ok(_) => {}
                Err(SendError::Full(_)) => self.counters.full += 1,
                Err(SendError::Disconnected(_)) => self.counters.disconnected += 1,
            }
            if t.mode == Mode::Realtime && end > t.release_ns(ke + 1) {
                self.counters.overruns += 1;
            }
            return Ok(Some(sample_ns));
        }
        Ok(None)
    }
}

/// Spins until a frame comes; `None` once the sender is gone and the link is empty.
///
/// Lockstep has no deadlines, so after a while of spinning it yields the core (a system call, allowed here:
/// lockstep is virtual time): on a machine with more runnable threads than cores the peer it waits for may
/// be descheduled, and spinning would only hold it off.
fn spin_recv_lockstep<T: Copy + Send + 'static>(
    rx: &mut Rx<T>,
) -> Option<deltaloop_channels::Frame<T>> {
    let mut spins: u32 = 0;
    loop {
        if let Some(f) = rx.try_recv() {
            return Some(f);
        }
        spins = spins.saturating_add(1);
        if spins.is_multiple_of(1024) && rx.is_abandoned() {
            return rx.try_recv();
        }
        if spins > LOCKSTEP_SPINS_BEFORE_YIELD {
            std::thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Spins of a lockstep wait before it starts yielding the core.
const LOCKSTEP_SPINS_BEFORE_YIELD: u32 = 20_000;

/// How many latched values the plant can hold pending within one interval.
const PENDING: usize = 64;

/// What the plant stage measured about the D/A values it latched.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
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
}

/// The plant with its links: codes in, counts out.
pub struct PlantStage {
    /// The simulated robot.
    pub plant: DeltaPlant,
    /// D/A codes from the D/A board.
    pub rx: Rx<DacCodes>,
    /// Encoder counts to the encoder board.
    pub tx: Tx<CountsSample>,
    pending: [(u64, u64, DacCodes); PENDING],
    pending_len: usize,
    /// Compute time of each period (integration plus sampling), ns.
    pub compute: LatencyHist,
    /// End-to-end latency: sample instant to D/A latch, ns.
    pub e2e: LatencyHist,
    /// Counters of the stage.
    pub counters: StageCounters,
    /// Counters of the latches.
    pub latches: LatchCounters,
    /// Synthetic load added each period, ns.
    pub load_ns: u64,
    /// The codes applied last.
    pub applied: DacCodes,
    /// The last period it ran (the start of the next interval it integrates).
    pub last_period: Option<u64>,
}

impl PlantStage {
    /// A stage around `plant`.
    pub fn new(plant: DeltaPlant, rx: Rx<DacCodes>, tx: Tx<CountsSample>, load_ns: u64) -> Self {
        Self {
            plant,
            rx,
            tx,
            pending: [(0, 0, DacCodes::default()); PENDING],
            pending_len: 0,
            compute: LatencyHist::new(),
            e2e: LatencyHist::new(),
            counters: StageCounters::default(),
            latches: LatchCounters::default(),
            load_ns,
            applied: DacCodes::default(),
            last_period: None,
        }
    }

    fn latch(&mut self, codes: DacCodes, sample_ns: u64, applied_ns: u64, t: &Timing) {
        let deadline = sample_ns + (t.depth(NodeId::Dac) + 1) * t.ts_ns;
        if applied_ns > deadline {
            self.latches.late += 1;
        } else {
            self.latches.on_time += 1;
        }
        self.e2e.record(applied_ns - sample_ns);
        self.plant.latch_dac_codes(codes.codes);
        self.applied = codes;
    }

    /// One period `k`: integrate `[t_{k-1}, t_k]` with the D/A values latched in it, then sample the encoders.
    pub fn period(&mut self, k: u64, t: &Timing) -> Result<(), StageStop> {
        let start = t.clock.now_ns();
        if let Some(prev) = self.last_period.filter(|&p| p < k) {
            // `prev` is `k - 1` unless the worker skipped periods after a stall (`Overrun::Skip`).
            let from = t.sample_ns(prev);
            let to = t.sample_ns(k);
            match t.mode {
                Mode::Lockstep => {
                    let d = t.depth(NodeId::Dac);
                    if k > d {
                        let want = t.sample_ns(k - 1 - d);
                        let frame = loop {
                            let f = spin_recv_lockstep(&mut self.rx).ok_or(StageStop::PeerGone)?;
                            self.rx.record(&f, t.clock.now_ns());
                            if f.sample_ns >= want {
                                break f;
                            }
                            self.counters.stale += 1;
                        };
                        self.latch(frame.payload, frame.sample_ns, from, t);
                    }
                    self.plant.advance((to - from) as f64 * 1e-9);
                }
                Mode::Realtime => {
                    while let Some(f) = self.rx.try_recv() {
                        let now = t.clock.now_ns();
                        self.rx.record(&f, now);
                        let latch = f.sent_ns.saturating_sub(t.t0_ns);
                        if self.pending_len < PENDING {
                            self.pending[self.pending_len] = (latch, f.sample_ns, f.payload);
                            self.pending_len += 1;
                        } else {
                            // Full: the newest pending value is superseded by this later one before the
                            // plant reaches it (never applied before its latch instant); counted.
                            self.latches.pending_overflow += 1;
                            self.pending[PENDING - 1] = (latch, f.sample_ns, f.payload);
                        }
                    }
                    let mut cur = from;
                    let mut kept = 0;
                    for i in 0..self.pending_len {
                        let (latch, sample_ns, codes) = self.pending[i];
                        if latch < to {
                            let at = latch.max(cur);
                            if at > cur {
                                self.plant.advance((at - cur) as f64 * 1e-9);
                                cur = at;
                            }
                            self.latch(codes, sample_ns, at, t);
                        } else {
                            self.pending[kept] = self.pending[i];
                            kept += 1;
                        }
                    }
                    self.pending_len = kept;
                    if to > cur {
                        self.plant.advance((to - cur) as f64 * 1e-9);
                    }
                }
            }
            self.latches.intervals += 1;
        }
        self.last_period = Some(k);
        let counts = CountsSample {
            counts: self.plant.encoder_counts(),
        };
        if self.load_ns > 0 {
            t.clock.spin_until(start + self.load_ns);
        }
        let end = t.clock.now_ns();
        self.compute.record(end - start);
        self.counters.steps += 1;
        match self.tx.send_payload(counts, t.sample_ns(k), end) {
            Ok(_) => {}
            Err(SendError::Full(_)) => self.counters.full += 1,
            Err(SendError::Disconnected(_)) => self.counters.disconnected += 1,
        }
        if t.mode == Mode::Realtime && end > t.release_ns(k + 1) {
            self.counters.overruns += 1;
        }
        Ok(())
    }
}

/// Any stage of the loop.
pub enum Stage {
    /// The plant.
    Plant(Box<PlantStage>),
    /// The encoder board.
    Encoder(Box<BoardStage<EncoderBoard>>),
    /// The control board, and the trace it writes (if asked for).
    Control(Box<BoardStage<ControlBoard>>, Option<Box<Trace>>),
    /// The D/A board.
    Dac(Box<BoardStage<DacBoard>>),
}

impl Stage {
    /// Which node it is.
    pub fn id(&self) -> NodeId {
        match self {
            Stage::Plant(_) => NodeId::Plant,
            Stage::Encoder(_) => NodeId::Encoder,
            Stage::Control(..) => NodeId::Control,
            Stage::Dac(_) => NodeId::Dac,
        }
    }

    /// One period `k`.
    #[inline]
    pub fn period(&mut self, k: u64, t: &Timing) -> Result<(), StageStop> {
        match self {
            Stage::Plant(s) => s.period(k, t),
            Stage::Encoder(s) => s.period(k, t).map(drop),
            Stage::Control(s, trace) => {
                let fresh = s.period(k, t)?;
                if let (Some(sample_ns), Some(trace)) = (fresh, trace) {
                    trace.record(k, sample_ns, s.last_out());
                }
                Ok(())
            }
            Stage::Dac(s) => s.period(k, t).map(drop),
        }
    }

    /// Whether its worker must wait for the period's release before stepping it (the plant always; boards
    /// in the pipelined policy; chained boards instead wait for their input).
    pub fn released(&self, policy: Policy) -> bool {
        matches!(self, Stage::Plant(_)) || policy == Policy::Pipelined
    }

    /// Compute-time histogram.
    pub fn compute(&self) -> &LatencyHist {
        match self {
            Stage::Plant(s) => &s.compute,
            Stage::Encoder(s) => &s.compute,
            Stage::Control(s, _) => &s.compute,
            Stage::Dac(s) => &s.compute,
        }
    }

    /// Counters.
    pub fn counters(&self) -> StageCounters {
        match self {
            Stage::Plant(s) => s.counters,
            Stage::Encoder(s) => s.counters,
            Stage::Control(s, _) => s.counters,
            Stage::Dac(s) => s.counters,
        }
    }
}

/// One row of the per-period trace, written by the control stage.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TraceRow {
    /// Period the control board stepped in.
    pub period: u64,
    /// Sample instant the row's data belongs to, ns.
    pub sample_ns: u64,
    /// Reference motor angles, rad.
    pub q_ref: [f64; 3],
    /// Measured motor angles, rad.
    pub q_meas: [f64; 3],
    /// Commands, V.
    pub u_v: [f64; 3],
}

/// A preallocated trace: rows are written without allocation until it is full, then counted as dropped.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// The rows written.
    pub rows: Vec<TraceRow>,
    /// Rows that did not fit.
    pub dropped: u64,
}

impl Trace {
    /// A trace with room for `rows` rows.
    pub fn with_capacity(rows: usize) -> Trace {
        Trace {
            rows: Vec::with_capacity(rows),
            dropped: 0,
        }
    }

    #[inline]
    fn push(&mut self, row: TraceRow) {
        if self.rows.len() < self.rows.capacity() {
            self.rows.push(row);
        } else {
            self.dropped += 1;
        }
    }

    /// Records the commands the control board just produced.
    #[inline]
    pub fn record(&mut self, period: u64, sample_ns: u64, c: &Commands) {
        self.push(TraceRow {
            period,
            sample_ns,
            q_ref: c.q_ref,
            q_meas: c.q_meas,
            u_v: c.u_v,
        });
    }
}

/// The message types of the ring, for the runtime's builders.
pub type StatesMsg = JointStates;

#[cfg(test)]
mod tests {
    use super::*;
    use deltaloop_channels::{link, LinkKind};

    /// A board that never got the sample it wanted but a newer one labels its output with the newer sample's
    /// instant (it used to label it with the wanted, older one), and a chained board re-phases on it.
    #[test]
    fn newer_sample_is_labelled_as_itself_and_a_chained_board_rephases() {
        let (mut cmd_tx, cmd_rx) = link::<Commands>(LinkKind::Rtrb, 8, "control->dac");
        let (codes_tx, mut codes_rx) = link::<DacCodes>(LinkKind::Rtrb, 8, "dac->plant");
        let dac = DacBoard::new(12, 10.0, 10).unwrap();
        let mut stage = BoardStage::new(NodeId::Dac, dac, cmd_rx, codes_tx, 0);
        let clock = Clock::start();
        let ts_ns = 1_000_000_000; // 1 s periods: no deadline passes during the test
        let t = Timing {
            mode: Mode::Realtime,
            policy: Policy::Chained,
            ts_ns,
            clock,
            t0_ns: clock.now_ns(),
            overrun: Overrun::CatchUp,
        };
        // samples 0 and 1 were lost upstream; sample 2 and 3 come
        for s in [2u64, 3] {
            cmd_tx
                .send_payload(
                    Commands {
                        u_v: [1.0; 3],
                        ..Commands::default()
                    },
                    s * ts_ns,
                    clock.now_ns(),
                )
                .unwrap();
        }
        assert_eq!(stage.period(0, &t).unwrap(), Some(2 * ts_ns));
        assert_eq!(codes_rx.try_recv().unwrap().sample_ns, 2 * ts_ns);
        assert_eq!(stage.counters.skipped_samples, 2);
        // period 1 of its own count is now sample 3: it is taken at once, not discarded as stale
        assert_eq!(stage.period(1, &t).unwrap(), Some(3 * ts_ns));
        assert_eq!(codes_rx.try_recv().unwrap().sample_ns, 3 * ts_ns);
        assert_eq!((stage.counters.stale, stage.counters.missed_inputs), (0, 0));
    }

    /// A pipelined board given a later sample than the one it wants keeps it for the period it belongs to,
    /// instead of running ahead of its pipeline slot for the rest of the run.
    #[test]
    fn pipelined_board_holds_a_later_sample_for_its_own_period() {
        let (mut cmd_tx, cmd_rx) = link::<Commands>(LinkKind::Rtrb, 8, "control->dac");
        let (codes_tx, mut codes_rx) = link::<DacCodes>(LinkKind::Rtrb, 8, "dac->plant");
        let dac = DacBoard::new(12, 10.0, 10).unwrap();
        let mut stage = BoardStage::new(NodeId::Dac, dac, cmd_rx, codes_tx, 0);
        let clock = Clock::start();
        let ts_ns = 1_000_000_000;
        let t = Timing {
            mode: Mode::Realtime,
            policy: Policy::Pipelined,
            ts_ns,
            clock,
            t0_ns: clock.now_ns(),
            overrun: Overrun::CatchUp,
        };
        // the D/A board (depth 3) wants sample 0 in period 3, but only sample 1 ever came
        cmd_tx
            .send_payload(Commands::default(), ts_ns, clock.now_ns())
            .unwrap();
        assert_eq!(stage.period(3, &t).unwrap(), None);
        assert_eq!(stage.counters.missed_inputs, 1);
        assert!(codes_rx.try_recv().is_none());
        assert_eq!(
            stage.period(4, &t).unwrap(),
            Some(ts_ns),
            "sample 1 in its own period 4"
        );
        assert_eq!(codes_rx.try_recv().unwrap().sample_ns, ts_ns);
    }
}
