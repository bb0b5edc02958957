//! The plant stage: the simulated robot with its links. Each period it integrates the interval that ended
//! at the release with the D/A values latched in it, then samples the encoders (the rules are in
//! [`super::timing`]).

use deltaloop_channels::{Rx, SendError, Tx};
use deltaloop_nodes::messages::{CountsSample, DacCodes};
use deltaloop_sim::delta::DeltaPlant;

use super::metrics::LatencyHist;
use super::placement::NodeId;
use super::stages::{spin_recv_lockstep, StageCounters, StageStop};
use super::timing::Timing;
use super::Mode;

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

    /// After the last period: the D/A latch takes the codes the D/A board left behind (zero volts at
    /// shutdown); nothing is integrated any more.
    pub fn stop(&mut self, codes: DacCodes) {
        self.plant.latch_dac_codes(codes.codes);
        self.applied = codes;
    }
}
