//! The plant stage: the simulated robot with its links. Each period it integrates the interval that ended
//! at the release with the D/A values latched in it, then samples the encoders (the rules are in
//! [`super::timing`]); the physics, the schedule of integration pieces included, is the sim's
//! ([`DeltaPlant::advance_with_latches`], [`IntegrateAhead`]).
//!
//! In real time the plant integrates ahead: once it has sent the sample of `t_k` it begins the interval
//! `[t_k, t_{k+1}]`, and as soon as a D/A value arrives (polled while its worker waits for the next
//! release) it integrates the rest of the interval with it; a later value in the same interval redoes the
//! rest from its latch. The release then only hands over the sample, already computed; with no value in
//! the interval it integrates with the held one at the release, as before.

use deltaloop_channels::{Rx, SendError, Tx};
use deltaloop_nodes::messages::{CountsSample, DacCodes};
use deltaloop_sim::delta::{DeltaPlant, IntegrateAhead, Interval, Latch};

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
    /// Latches received ahead of the interval the plant stands in, with their sample instants.
    pending: [(Latch, u64); PENDING],
    pending_len: usize,
    /// Real time: the interval after the last sample, integrated ahead as values are latched.
    ahead: Option<IntegrateAhead>,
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
            pending: [(Latch::default(), 0); PENDING],
            pending_len: 0,
            ahead: None,
            compute: LatencyHist::new(),
            e2e: LatencyHist::new(),
            counters: StageCounters::default(),
            latches: LatchCounters::default(),
            load_ns,
            applied: DacCodes::default(),
            last_period: None,
        }
    }

    /// Bookkeeping of a value the plant applied at `applied_ns` (the physics is the sim's).
    fn count_latch(&mut self, codes: [i32; 3], sample_ns: u64, applied_ns: u64, t: &Timing) {
        let deadline = sample_ns + (t.depth(NodeId::Dac) + 1) * t.ts_ns;
        if applied_ns > deadline {
            self.latches.late += 1;
        } else {
            self.latches.on_time += 1;
        }
        self.e2e.record(applied_ns - sample_ns);
        self.applied = DacCodes { codes };
    }

    /// Real time: takes the D/A values that arrived and latches them into the interval integrated ahead
    /// (integrating the rest of it with each), or keeps them pending when they belong to a later interval.
    /// Called at each release and, between releases, by the worker while it waits: the plant integrates
    /// as soon as a value is latched, so that the release only hands over the sample.
    ///
    /// Returns whether a value came.
    pub fn poll(&mut self, t: &Timing) -> bool {
        let mut came = false;
        while let Some(f) = self.rx.try_recv() {
            came = true;
            self.rx.record(&f, t.clock.now_ns());
            let latch = Latch {
                at_ns: f.sent_ns.saturating_sub(t.t0_ns),
                codes: f.payload.codes,
            };
            if self.pending_len == 0 {
                if let Some(ahead) = self.ahead.as_mut() {
                    if let Some(at) = ahead.latch(&mut self.plant, latch) {
                        self.count_latch(latch.codes, f.sample_ns, at, t);
                        continue;
                    }
                }
            }
            if self.pending_len < PENDING {
                self.pending[self.pending_len] = (latch, f.sample_ns);
                self.pending_len += 1;
            } else {
                // Full: the newest pending value is superseded by this later one before the plant reaches
                // it (never applied before its latch instant); counted.
                self.latches.pending_overflow += 1;
                self.pending[PENDING - 1] = (latch, f.sample_ns);
            }
        }
        came
    }

    /// Latches the pending values that fall in the interval integrated ahead, in order; keeps the rest.
    fn apply_pending(&mut self, t: &Timing) {
        let Some(mut ahead) = self.ahead else {
            return;
        };
        let mut used = 0;
        while used < self.pending_len {
            let (latch, sample_ns) = self.pending[used];
            match ahead.latch(&mut self.plant, latch) {
                Some(at) => self.count_latch(latch.codes, sample_ns, at, t),
                None => break,
            }
            used += 1;
        }
        self.pending.copy_within(used..self.pending_len, 0);
        self.pending_len -= used;
        self.ahead = Some(ahead);
    }

    /// One period `k`: integrate `[t_{k-1}, t_k]` with the D/A values latched in it, then sample the encoders.
    pub fn period(&mut self, k: u64, t: &Timing) -> Result<(), StageStop> {
        let start = t.clock.now_ns();
        if let Some(prev) = self.last_period.filter(|&p| p < k) {
            // `prev` is `k - 1` unless the worker skipped periods after a stall (`Overrun::Skip`).
            let from = t.sample_ns(prev);
            match t.mode {
                Mode::Lockstep => {
                    let d = t.depth(NodeId::Dac);
                    let interval = Interval {
                        start_ns: from,
                        periods: k - prev,
                        period_ns: t.ts_ns,
                    };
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
                        let codes = frame.payload.codes;
                        self.count_latch(codes, frame.sample_ns, from, t);
                        let latch = Latch { at_ns: from, codes };
                        self.plant.advance_with_latches(interval, &[latch]);
                    } else {
                        self.plant.advance_with_latches(interval, &[]);
                    }
                }
                Mode::Realtime => {
                    // The interval after sample `prev` was integrated ahead with what came so far.
                    self.poll(t);
                    if let Some(mut ahead) = self.ahead.take() {
                        ahead.finish(&mut self.plant);
                    }
                    if k > prev + 1 {
                        // Skipped periods: the rest of the gap, with N times the substeps, and the values
                        // latched in it.
                        self.ahead = Some(IntegrateAhead::begin(
                            &self.plant,
                            Interval {
                                start_ns: t.sample_ns(prev + 1),
                                periods: k - prev - 1,
                                period_ns: t.ts_ns,
                            },
                        ));
                        self.apply_pending(t);
                        if let Some(mut ahead) = self.ahead.take() {
                            ahead.finish(&mut self.plant);
                        }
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
        if t.mode == Mode::Realtime {
            // The next interval starts now; values already here are latched into it at once.
            self.ahead = Some(IntegrateAhead::begin(
                &self.plant,
                Interval::one(t.sample_ns(k), t.ts_ns),
            ));
            self.apply_pending(t);
            if end > t.release_ns(k + 1) {
                self.counters.overruns += 1;
            }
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
    //! The real-time plant stage against the sim's schedule: what it integrates depends only on the frames'
    //! latch instants, never on when it polls, so it is checked bit for bit without timing anything.
    use deltaloop_channels::{link, LinkKind};
    use deltaloop_sim::delta::{Configuration, DeltaParams};

    use super::*;
    use crate::runtime::clock::Clock;
    use crate::runtime::{Overrun, Policy};

    const TS: u64 = 200_000;

    fn plant() -> DeltaPlant {
        DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 4).unwrap()
    }

    fn timing() -> Timing {
        Timing {
            mode: Mode::Realtime,
            policy: Policy::Chained,
            ts_ns: TS,
            clock: Clock::start(),
            // Far in the future: latch instants are then set by the test, not by the clock.
            t0_ns: 1_000_000_000,
            overrun: Overrun::CatchUp,
        }
    }

    fn state(p: &DeltaPlant) -> Vec<u64> {
        let mut v: Vec<u64> = p
            .joint_angles()
            .iter()
            .chain(&p.joint_rates())
            .map(|x| x.to_bits())
            .collect();
        v.push(p.time_s().to_bits());
        v
    }

    #[test]
    fn values_polled_between_releases_are_integrated_ahead_as_the_sim_schedules_them() {
        let t = timing();
        let (mut dac_tx, rx) = link::<DacCodes>(LinkKind::Rtrb, 64, "dac->plant");
        let (tx, mut enc_rx) = link::<CountsSample>(LinkKind::Rtrb, 64, "plant->encoder");
        let mut stage = PlantStage::new(plant(), rx, tx, 0);
        let mut reference = plant();
        // Period 0: the sample of t_0; then two D/A values inside [t_0, t_1] (the second redoes the rest),
        // one in [t_1, t_2] that arrives before the release of period 1 (kept pending), and none in
        // [t_2, t_3] (the held value, integrated at the release).
        stage.period(0, &t).unwrap();
        let send = |tx: &mut Tx<DacCodes>, codes: [i32; 3], sample_ns: u64, at_ns: u64| {
            tx.send_payload(DacCodes { codes }, sample_ns, t.t0_ns + at_ns)
                .unwrap();
        };
        send(&mut dac_tx, [-400, 300, 100], 0, 1_500);
        assert!(stage.poll(&t));
        let ahead = stage.ahead.expect("an interval integrated ahead");
        assert!(
            ahead.is_integrated(),
            "integrated as soon as the value came"
        );
        let after_first = state(&stage.plant);
        send(&mut dac_tx, [-200, 100, 50], 0, 90_001);
        send(&mut dac_tx, [300, -300, 0], TS, TS + 2_000);
        assert!(stage.poll(&t));
        assert_ne!(
            state(&stage.plant),
            after_first,
            "the later value redid the rest"
        );
        assert_eq!(stage.pending_len, 1, "the value of the next interval waits");
        // What the sim schedules for the same latches.
        let latches0 = [
            Latch {
                at_ns: 1_500,
                codes: [-400, 300, 100],
            },
            Latch {
                at_ns: 90_001,
                codes: [-200, 100, 50],
            },
        ];
        assert_eq!(
            reference.advance_with_latches(Interval::one(0, TS), &latches0),
            2
        );
        assert_eq!(
            state(&stage.plant),
            state(&reference),
            "at t_1 before the release"
        );
        let counts_t1 = reference.encoder_counts();
        stage.period(1, &t).unwrap();
        // The release handed over the sample of t_1 and, the pending value being there already, the plant
        // integrated [t_1, t_2] ahead with it at once.
        let latches1 = [Latch {
            at_ns: TS + 2_000,
            codes: [300, -300, 0],
        }];
        assert_eq!(
            reference.advance_with_latches(Interval::one(TS, TS), &latches1),
            1
        );
        assert_eq!(
            state(&stage.plant),
            state(&reference),
            "the pending value, latched ahead"
        );
        assert_eq!(stage.pending_len, 0);
        stage.period(2, &t).unwrap();
        reference.advance_with_latches(Interval::one(2 * TS, TS), &[]);
        stage.period(3, &t).unwrap();
        assert_eq!(
            state(&stage.plant),
            state(&reference),
            "no value: the held one"
        );
        // The samples handed over are those of the plant at each release.
        let counts: Vec<_> = std::iter::from_fn(|| enc_rx.try_recv()).collect();
        assert_eq!(counts.len(), 4);
        assert_eq!(counts[1].payload.counts, counts_t1);
        assert_eq!(counts[3].payload.counts, reference.encoder_counts());
        assert_eq!(counts[3].sample_ns, 3 * TS);
        assert_eq!(stage.latches.intervals, 3);
        assert_eq!((stage.latches.on_time, stage.latches.late), (3, 0));
        assert_ne!(reference.joint_angles(), plant().joint_angles());
    }
}
