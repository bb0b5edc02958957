//! The plant stage: the simulated robot with its links. Each period it integrates the interval that ended
//! at the release with the D/A values latched in it, then samples the encoders (the rules are in
//! [`super::timing`]).

use deltaloop_channels::{Rx, SendError, Tx};
use deltaloop_nodes::messages::{CountsSample, DacCodes};
use deltaloop_sim::delta::DeltaPlant;
use deltaloop_sim::drive_watchdog::DriveWatchdog;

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
    /// Compute time of the last period, ns.
    pub last_compute_ns: u64,
    /// Which samples latched by their deadline (a bit per sample, see [`PlantStage::with_sample_log`]).
    pub on_time_samples: Vec<u64>,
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
    /// The drive's own watchdog (none: the amplifier holds its input for ever).
    pub drive_watchdog: Option<DriveWatchdog>,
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
            last_compute_ns: 0,
            on_time_samples: Vec::new(),
            e2e: LatencyHist::new(),
            counters: StageCounters::default(),
            latches: LatchCounters::default(),
            load_ns,
            applied: DacCodes::default(),
            last_period: None,
            drive_watchdog: None,
        }
    }

    /// The same stage keeping a bit per sample for `samples` samples (allocated here, before the run): which
    /// ones latched by their deadline, for the attribution of the others ([`super::causes`]).
    pub fn with_sample_log(mut self, samples: u64) -> Self {
        self.on_time_samples = vec![0; samples.div_ceil(64) as usize];
        self
    }

    /// Whether sample `s` latched by its deadline (false beyond the sample log).
    pub fn sample_on_time(&self, s: u64) -> bool {
        usize::try_from(s / 64)
            .ok()
            .and_then(|i| self.on_time_samples.get(i))
            .is_some_and(|w| w >> (s % 64) & 1 == 1)
    }

    /// The same stage with the drive's watchdog (see [`DriveWatchdog`]).
    pub fn with_drive_watchdog(mut self, watchdog: DriveWatchdog) -> Self {
        self.drive_watchdog = Some(watchdog);
        self
    }

    /// Integrates from `cur` to `to` (run time base, ns): where the drive's watchdog disables the output
    /// inside the stretch, up to that instant, then on with zero volts on the amplifiers.
    fn advance_to(&mut self, cur: u64, to: u64) {
        let mut cur = cur;
        if let Some(w) = self.drive_watchdog.as_mut() {
            if let Some(at) = w.expiry_in(cur, to) {
                if at > cur {
                    self.plant.advance((at - cur) as f64 * 1e-9);
                    cur = at;
                }
                w.trip();
                self.plant.latch_dac_codes([0; 3]);
            }
        }
        if to > cur {
            self.plant.advance((to - cur) as f64 * 1e-9);
        }
    }

    fn latch(&mut self, codes: DacCodes, sample_ns: u64, applied_ns: u64, t: &Timing) {
        if let Some(w) = self.drive_watchdog.as_mut() {
            w.fed(applied_ns);
        }
        self.plant.latch_dac_codes(codes.codes);
        self.applied = codes;
        if codes.watchdog_zero {
            // The D/A board's watchdog zero: no sample's command, so no deadline met and no latency.
            return;
        }
        let deadline = sample_ns + (t.depth(NodeId::Dac) + 1) * t.ts_ns;
        if applied_ns > deadline {
            self.latches.late += 1;
        } else {
            self.latches.on_time += 1;
            let s = sample_ns / t.ts_ns;
            if let Some(w) = usize::try_from(s / 64)
                .ok()
                .and_then(|i| self.on_time_samples.get_mut(i))
            {
                *w |= 1 << (s % 64);
            }
        }
        self.e2e.record(applied_ns - sample_ns);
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
                    self.advance_to(from, to);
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
                                self.advance_to(cur, at);
                                cur = at;
                            }
                            self.latch(codes, sample_ns, at, t);
                        } else {
                            self.pending[kept] = self.pending[i];
                            kept += 1;
                        }
                    }
                    self.pending_len = kept;
                    self.advance_to(cur, to);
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
        self.last_compute_ns = end - start;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::board_stage::BoardStage;
    use crate::runtime::clock::Clock;
    use crate::runtime::{Overrun, Policy};
    use deltaloop_channels::{link, LinkKind};
    use deltaloop_nodes::boards::DacBoard;
    use deltaloop_nodes::messages::Commands;
    use deltaloop_sim::delta::{Configuration, DeltaParams};

    fn plant_stage(codes_rx: Rx<DacCodes>) -> PlantStage {
        let plant = DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 1).unwrap();
        let (counts_tx, _counts_rx) = link::<CountsSample>(LinkKind::Rtrb, 8, "plant->encoder");
        // the receiver is dropped: the plant's sends are counted as disconnected, which this test ignores
        PlantStage::new(plant, codes_rx, counts_tx, 0)
    }

    /// The bug: after a watchdog trip the D/A board's zero output was labelled with the sample whose
    /// command never came, and the plant counted it as a deadline met (one miss too few per trip) and took
    /// a false end-to-end latency from it. A pipelined D/A board (depth 3, deadline 4 Ts) with a
    /// one-period watchdog: sample 0's command comes, sample 1's does not; both outputs latch well before
    /// their deadlines, and only the command counts.
    #[test]
    fn watchdog_zero_after_a_trip_is_not_a_deadline_met_nor_a_latency() {
        let (mut cmd_tx, cmd_rx) = link::<Commands>(LinkKind::Rtrb, 8, "control->dac");
        let (codes_tx, codes_rx) = link::<DacCodes>(LinkKind::Rtrb, 8, "dac->plant");
        let dac = DacBoard::new(12, 10.0, 1).unwrap();
        let mut dac = BoardStage::new(NodeId::Dac, dac, cmd_rx, codes_tx, 0);
        let mut plant = plant_stage(codes_rx);
        let clock = Clock::start();
        let ts_ns = 100_000_000; // 100 ms periods: every latch here comes long before its deadline
        let t = Timing {
            mode: Mode::Realtime,
            policy: Policy::Pipelined,
            ts_ns,
            clock,
            t0_ns: clock.now_ns(),
            overrun: Overrun::CatchUp,
        };
        plant.period(0, &t).unwrap();
        cmd_tx
            .send_payload(
                Commands {
                    u_v: [1.0; 3],
                    ..Commands::default()
                },
                0,
                clock.now_ns(),
            )
            .unwrap();
        assert_eq!(dac.period(3, &t).unwrap(), Some(0), "sample 0's command");
        // period 4 wants sample 1: it never came, the watchdog trips and writes zero
        assert_eq!(dac.period(4, &t).unwrap(), Some(ts_ns));
        assert_eq!(dac.node.stats().watchdog_trips, 1);
        plant.period(1, &t).unwrap();
        assert_eq!(plant.applied.codes, [0; 3], "the zero was applied");
        assert_eq!(
            (plant.latches.on_time, plant.latches.late),
            (1, 0),
            "only the command met a deadline"
        );
        assert_eq!(plant.e2e.len(), 1, "no latency from the watchdog's zero");
    }

    /// The drive's watchdog disables the amplifier exactly one timeout after the last new D/A value, inside
    /// the interval being integrated: the plant integrated with the command up to that instant and with zero
    /// volts after it, which is what two plants integrating the pieces by hand give, bit for bit.
    #[test]
    fn drive_watchdog_disables_the_output_at_its_instant_inside_the_interval() {
        let (mut codes_tx, codes_rx) = link::<DacCodes>(LinkKind::Rtrb, 8, "dac->plant");
        let timeout_ns = 3_500_000; // 3.5 ms after the latch at ~0
        let mut plant =
            plant_stage(codes_rx).with_drive_watchdog(DriveWatchdog::new(timeout_ns).unwrap());
        let clock = Clock::start();
        let ts_ns = 10_000_000;
        // period 0's release long before now: the latch below lands at a known instant of run time
        let t = Timing {
            mode: Mode::Realtime,
            policy: Policy::Chained,
            ts_ns,
            clock,
            t0_ns: 0,
            overrun: Overrun::CatchUp,
        };
        let codes = DacCodes {
            codes: [400, -300, 200],
            watchdog_zero: false,
        };
        plant.period(0, &t).unwrap();
        let latch_ns = 1_000_000;
        codes_tx.send_payload(codes, 0, latch_ns).unwrap();
        plant.period(1, &t).unwrap();
        let w = plant.drive_watchdog.unwrap();
        assert_eq!((w.trips(), w.enabled()), (1, false));
        // by hand: hold zero to the latch, the codes for the timeout, zero to the end of the interval
        let mut by_hand =
            DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 1).unwrap();
        by_hand.advance(latch_ns as f64 * 1e-9);
        by_hand.latch_dac_codes(codes.codes);
        by_hand.advance(timeout_ns as f64 * 1e-9);
        by_hand.latch_dac_codes([0; 3]);
        by_hand.advance((ts_ns - latch_ns - timeout_ns) as f64 * 1e-9);
        assert_eq!(plant.plant.joint_angles(), by_hand.joint_angles());
        assert_eq!(plant.plant.command_volts(), [0.0; 3]);
        assert_eq!(plant.latches.on_time, 1);
    }
}
