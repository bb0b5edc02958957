//! The plant stage: the simulated robot with its links. Each period it integrates the interval that ended
//! at the release with the D/A values latched in it, then samples the encoders (the rules are in
//! [`crate::runtime::time::timing`]); the physics, the schedule of integration pieces included, is the sim's
//! ([`DeltaPlant::advance_with_latches`], [`IntegrateAhead`]).
//!
//! In real time the plant integrates ahead: once it has sent the sample of `t_k` it begins the interval
//! `[t_k, t_{k+1}]`, and as soon as a D/A value arrives (polled while its worker waits for the next
//! release) it integrates the rest of the interval with it; a later value in the same interval redoes the
//! rest from its latch. The release then only hands over the sample, already computed; with no value in
//! the interval it integrates with the held one at the release, as before.

use deltaloop_channels::{Rx, RxStats, Tx, TxStats};
use deltaloop_nodes::messages::{CountsSample, DacCodes};
use deltaloop_sim::delta::schedule::watched_latches;
use deltaloop_sim::delta::{DeltaPlant, IntegrateAhead, Interval, Latch};
use deltaloop_sim::drive_watchdog::DriveWatchdog;

use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::account::run_report::LatchCounters;
use crate::runtime::faults::inject::{Event, StageFaults};
use crate::runtime::placement::NodeId;
use crate::runtime::stage::contract::Stage;
use crate::runtime::stage::shared::{
    act_due, screen, send_counted, spin_recv_lockstep, Abort, Screened, StageCounters, StageStop,
};
use crate::runtime::stage::tap::{Ev, Sent, Tap};
use crate::runtime::time::timing::Timing;
use crate::runtime::{Mode, Policy};

/// How many latched values the plant can hold pending within one interval.
const PENDING: usize = 64;

/// The plant with its links: codes in, counts out.
pub struct PlantStage {
    /// The simulated robot.
    pub plant: DeltaPlant,
    /// D/A codes from the D/A board.
    pub rx: Rx<DacCodes>,
    /// Encoder counts to the encoder board.
    pub tx: Tx<CountsSample>,
    /// Latches received ahead of the interval the plant stands in, with their sample instants and whether
    /// they are the D/A watchdog's zero.
    pending: [(Latch, u64, bool); PENDING],
    pending_len: usize,
    /// Real time: the interval after the last sample, integrated ahead as values are latched.
    ahead: Option<IntegrateAhead>,
    /// Compute time of each period (integration plus sampling), ns.
    pub compute: LatencyHist,
    /// Compute time of the last period, ns.
    pub last_compute_ns: u64,
    /// Which samples latched by their deadline (a bit per sample, see [`PlantStage::with_sample_log`]).
    pub on_time_samples: Vec<u64>,
    /// End-to-end latency: sample instant to D/A latch, ns.
    pub e2e: LatencyHist,
    /// The same latency of each sample, when kept ([`PlantStage::with_latency_log`]).
    pub latency_log: Option<crate::runtime::account::own_work::WorkLog>,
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
    /// Set when a worker's step panicked: ends the lockstep waits.
    pub abort: Abort,
    /// The faults injected into it, and its log of what put the output at zero (none: nothing logged).
    pub faults: Option<Box<StageFaults>>,
    /// Drive watchdog trips already logged.
    drive_trips_seen: u64,
    /// Controller-only mode: the raw counts of each sample, replayed instead of the plant's (nothing is
    /// integrated; the D/A values are latched and counted as usual). See [`crate::runtime::capture::replay`].
    pub replay: Option<std::sync::Arc<[[u32; 3]]>>,
    /// Its tap of `run --record` (none: nothing recorded).
    pub rec: Option<Tap>,
    /// Its stamps of `--timeline` and `--break-*` (none: nothing stamped; real time only).
    pub stamps: Option<Box<crate::runtime::stage::stamps::PlantStamps>>,
}

/// Latches `latch` into the interval integrated ahead, behind the drive's watchdog (the composition is
/// the sim's: [`IntegrateAhead::latch_watched`]), and records what it did: the watchdog's zero first, if
/// it tripped before the value, then the value. Returns the instant the value was applied, or `None` when
/// it belongs to a later interval. `sample_ns` is the D/A frame's sample instant, for the record (`rec`).
fn latch_ahead(
    plant: &mut DeltaPlant,
    watchdog: &mut Option<DriveWatchdog>,
    ahead: &mut IntegrateAhead,
    latch: Latch,
    rec: &mut Option<Tap>,
    sample_ns: u64,
) -> Option<u64> {
    let done = ahead.latch_watched(plant, watchdog.as_mut(), latch);
    if let Some(at) = done.tripped_ns {
        record_latch(rec, at, [0; 3], None);
    }
    let at = done.latched_ns?;
    record_latch(rec, at, latch.codes, Some(sample_ns));
    Some(at)
}

/// Records a latch applied at `at_ns` (`sample_ns`: the D/A frame's; none: the drive watchdog's zero).
#[inline]
fn record_latch(rec: &mut Option<Tap>, at_ns: u64, codes: [i32; 3], sample_ns: Option<u64>) {
    if let Some(r) = rec.as_mut() {
        r.push(Ev::Latch {
            at_ns,
            codes,
            sample_ns,
        });
    }
}

/// Begins the interval integrated ahead, recorded.
fn begin_ahead(plant: &DeltaPlant, interval: Interval, rec: &mut Option<Tap>) -> IntegrateAhead {
    if let Some(r) = rec.as_mut() {
        r.push(Ev::Begin {
            start_ns: interval.start_ns,
            periods: interval.periods,
        });
    }
    IntegrateAhead::begin(plant, interval)
}

impl PlantStage {
    /// A stage around `plant`.
    pub fn new(plant: DeltaPlant, rx: Rx<DacCodes>, tx: Tx<CountsSample>, load_ns: u64) -> Self {
        Self {
            plant,
            rx,
            tx,
            pending: [(Latch::default(), 0, false); PENDING],
            pending_len: 0,
            ahead: None,
            compute: LatencyHist::new(),
            last_compute_ns: 0,
            on_time_samples: Vec::new(),
            e2e: LatencyHist::new(),
            latency_log: None,
            counters: StageCounters::default(),
            latches: LatchCounters::default(),
            load_ns,
            applied: DacCodes::default(),
            last_period: None,
            drive_watchdog: None,
            abort: Abort::default(),
            faults: None,
            drive_trips_seen: 0,
            replay: None,
            rec: None,
            stamps: None,
        }
    }

    /// The same stage replaying `counts` (one per sample) instead of sampling the plant.
    pub fn with_replay(mut self, counts: std::sync::Arc<[[u32; 3]]>) -> Self {
        self.replay = Some(counts);
        self
    }

    /// The same stage keeping a bit per sample for `samples` samples (allocated here, before the run): which
    /// ones latched by their deadline, for the attribution of the others ([`crate::runtime::account::causes`]).
    pub fn with_sample_log(mut self, samples: u64) -> Self {
        self.on_time_samples = vec![0; samples.div_ceil(64) as usize];
        crate::runtime::account::causes::touch_pages(&mut self.on_time_samples);
        self
    }

    /// The same stage keeping each sample's latency for `samples` samples (allocated here, before the run),
    /// for the gap-free bounds ([`crate::runtime::account::own_work`]).
    pub fn with_latency_log(mut self, samples: u64) -> Self {
        self.latency_log = Some(crate::runtime::account::own_work::WorkLog::new(samples));
        self
    }

    /// D/A values that came and wait for the plant to reach their interval.
    pub fn pending(&self) -> usize {
        self.pending_len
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

    /// Bookkeeping of a value the plant applied at `applied_ns` (the physics is the sim's).
    fn count_latch(&mut self, codes: DacCodes, sample_ns: u64, applied_ns: u64, t: &Timing) {
        if let Some(f) = self.faults.as_mut() {
            let k = applied_ns / t.ts_ns;
            if codes.watchdog_zero && !self.applied.watchdog_zero {
                f.push(k, Event::WatchdogZero, applied_ns);
            } else if !codes.watchdog_zero && codes.codes == [0; 3] && self.applied.codes != [0; 3]
            {
                f.push(k, Event::ZeroCodes, applied_ns);
            }
        }
        self.applied = codes;
        if codes.watchdog_zero {
            // The D/A board's watchdog zero: no sample's command, so no deadline met and no latency.
            self.latches.watchdog_zeros += 1;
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
        if let Some(s) = self.stamps.as_deref_mut() {
            s.latched(sample_ns, applied_ns, self.last_period.unwrap_or(0));
        }
        // `applied_ns` comes from the D/A worker's clock (the frame's send stamp), `sample_ns` from the
        // release schedule: a latch before its own sample means the clocks disagree; counted, recorded as 0
        match applied_ns.checked_sub(sample_ns) {
            Some(latency) => {
                self.e2e.record(latency);
                if let Some(l) = self.latency_log.as_mut() {
                    l.set(sample_ns / t.ts_ns, latency);
                }
            }
            None => {
                self.latches.clock_backwards += 1;
                self.e2e.record(0);
            }
        }
        crate::runtime::account::seconds::e2e(applied_ns.saturating_sub(sample_ns));
        crate::runtime::account::live::latched(&self.latches);
    }

    /// Real time: takes the D/A values that arrived and latches them into the interval integrated ahead
    /// (integrating the rest of it with each), or keeps them pending when they belong to a later interval.
    /// Called at each release and, between releases, by the worker while it waits: the plant integrates
    /// as soon as a value is latched, so that the release only hands over the sample.
    ///
    /// `now_ns` is a clock reading taken just before the call: the arrival instant of the first value it
    /// takes (the worker's wait reads the clock anyway; a value after it is stamped with a fresh reading,
    /// since the first one's integration came between).
    ///
    /// Returns whether a value came.
    pub fn poll(&mut self, t: &Timing, now_ns: u64) -> bool {
        let mut came = false;
        let mut reading = Some(now_ns);
        while let Some(f) = self.rx.try_recv() {
            came = true;
            let now = reading.take().unwrap_or_else(|| t.clock.now_ns());
            let k = self.last_period.unwrap_or(0);
            match screen(&mut self.faults, &mut self.counters, &f, k) {
                // lost on the wire: never recorded, never latched (real time sends no notices)
                Screened::Notice | Screened::Dropped => continue,
                Screened::Duplicate => {
                    let hop = self.rx.record(&f, now);
                    if let Some(r) = self.rec.as_mut() {
                        r.hop(f.seq, f.sample_ns, hop);
                    }
                    continue;
                }
                Screened::Take => {}
            }
            let hop = self.rx.record(&f, now);
            if let Some(r) = self.rec.as_mut() {
                r.hop(f.seq, f.sample_ns, hop);
            }
            if let Some(s) = self.stamps.as_deref_mut() {
                s.received(f.sample_ns, f.sent_ns, now);
            }
            let latch = Latch {
                at_ns: f.sent_ns.saturating_sub(t.t0_ns),
                codes: f.payload.codes,
            };
            let zero = f.payload.watchdog_zero;
            if self.replay.is_some() {
                // nothing to integrate: the value is latched at its instant
                self.count_latch(f.payload, f.sample_ns, latch.at_ns, t);
                continue;
            }
            if self.pending_len == 0 {
                if let Some(ahead) = self.ahead.as_mut() {
                    if let Some(at) = latch_ahead(
                        &mut self.plant,
                        &mut self.drive_watchdog,
                        ahead,
                        latch,
                        &mut self.rec,
                        f.sample_ns,
                    ) {
                        self.count_latch(f.payload, f.sample_ns, at, t);
                        continue;
                    }
                }
            }
            if self.pending_len < PENDING {
                self.pending[self.pending_len] = (latch, f.sample_ns, zero);
                self.pending_len += 1;
            } else {
                // Full: the newest pending value is superseded by this later one before the plant reaches
                // it (never applied before its latch instant); counted.
                self.latches.pending_overflow += 1;
                self.pending[PENDING - 1] = (latch, f.sample_ns, zero);
            }
        }
        came
    }

    /// Latches the pending values that fall in the interval integrated ahead, in order; keeps the rest.
    fn apply_pending(&mut self, t: &Timing) {
        // nothing pending in most periods: then not even a copy of the interval's state (a few lines)
        if self.pending_len == 0 {
            return;
        }
        let Some(mut ahead) = self.ahead else {
            return;
        };
        let mut used = 0;
        while used < self.pending_len {
            let (latch, sample_ns, watchdog_zero) = self.pending[used];
            match latch_ahead(
                &mut self.plant,
                &mut self.drive_watchdog,
                &mut ahead,
                latch,
                &mut self.rec,
                sample_ns,
            ) {
                Some(at) => self.count_latch(
                    DacCodes {
                        codes: latch.codes,
                        watchdog_zero,
                    },
                    sample_ns,
                    at,
                    t,
                ),
                None => break,
            }
            used += 1;
        }
        self.pending.copy_within(used..self.pending_len, 0);
        self.pending_len -= used;
        self.ahead = Some(ahead);
    }

    /// Brings the interval integrated ahead to its end (the drive's watchdog zero latched where it falls).
    fn finish_ahead(&mut self) {
        // in place, then cleared: the interval's state is not copied out
        if let Some(ahead) = self.ahead.as_mut() {
            if let Some(at) = ahead.finish_watched(&mut self.plant, self.drive_watchdog.as_mut()) {
                record_latch(&mut self.rec, at, [0; 3], None);
            }
            if let Some(r) = self.rec.as_mut() {
                r.push(Ev::End);
            }
            self.ahead = None;
        }
    }

    /// Lockstep: waits for the D/A value of the sample the interval `[t_prev, t_k]` belongs to (none in the
    /// pipeline's first periods, or when a fault left it without one) and integrates the interval with it
    /// latched at its start.
    fn close_lockstep(&mut self, k: u64, prev: u64, t: &Timing) -> Result<(), StageStop> {
        let from = t.sample_ns(prev);
        let d = t.depth(NodeId::Dac);
        let interval = Interval {
            start_ns: from,
            periods: k - prev,
            period_ns: t.ts_ns,
        };
        if k > d {
            let want = t.sample_ns(k - 1 - d);
            let frame = loop {
                let f = spin_recv_lockstep(&mut self.rx, &self.abort).ok_or(StageStop::PeerGone)?;
                match screen(&mut self.faults, &mut self.counters, &f, k) {
                    // the D/A board had nothing for this sample (see NOTICE_NS), or its
                    // value was lost on the wire: its coming stands for the deadline passing
                    Screened::Notice | Screened::Dropped => break None,
                    // a copy is counted by the screen (set aside, not stale), as in real time
                    Screened::Duplicate => {
                        let hop = self.rx.record(&f, t.clock.now_ns());
                        if let Some(r) = self.rec.as_mut() {
                            r.hop(f.seq, f.sample_ns, hop);
                        }
                        continue;
                    }
                    Screened::Take => {}
                }
                let hop = self.rx.record(&f, t.clock.now_ns());
                if let Some(r) = self.rec.as_mut() {
                    r.hop(f.seq, f.sample_ns, hop);
                }
                if f.sample_ns >= want {
                    break Some(f);
                }
                self.counters.stale += 1;
            };
            match frame {
                Some(frame) => {
                    self.count_latch(frame.payload, frame.sample_ns, from, t);
                    // (the value feeds the drive's watchdog at `from`: the sim's [`watched_latches`])
                    let latch = Latch {
                        at_ns: from,
                        codes: frame.payload.codes,
                    };
                    if self.replay.is_none() {
                        self.advance_lockstep(interval, Some((latch, frame.sample_ns)));
                    }
                }
                None => {
                    self.counters.missed_inputs += 1;
                    if self.replay.is_none() {
                        self.advance_lockstep(interval, None);
                    }
                }
            }
        } else if self.replay.is_none() {
            self.advance_lockstep(interval, None);
        }
        Ok(())
    }

    /// Real time: brings the interval after sample `prev`, integrated ahead with what came so far, to its
    /// end, then integrates the periods skipped after a stall, if any, with the values latched in them.
    fn close_realtime(&mut self, k: u64, prev: u64, t: &Timing, start: u64) {
        // The interval after sample `prev` was integrated ahead with what came so far.
        self.poll(t, start);
        self.finish_ahead();
        if k > prev + 1 && self.replay.is_none() {
            // Skipped periods: the rest of the gap, with N times the substeps, and the values
            // latched in it.
            self.ahead = Some(begin_ahead(
                &self.plant,
                Interval {
                    start_ns: t.sample_ns(prev + 1),
                    periods: k - prev - 1,
                    period_ns: t.ts_ns,
                },
                &mut self.rec,
            ));
            self.apply_pending(t);
            self.finish_ahead();
        }
    }

    /// One period `k`: integrate `[t_{k-1}, t_k]` with the D/A values latched in it, then sample the encoders,
    /// in the time mode of `t` ([`PlantStage::period_lockstep`], [`PlantStage::period_realtime`]).
    /// `start_ns` is the clock reading its worker took at the period's start (after the release): the
    /// plant is the first stage of its worker, so the reading serves as its step's start too.
    ///
    /// # Errors
    /// [`StageStop::PeerGone`] when lockstep waits for a D/A value that will never come.
    #[inline]
    pub fn period(&mut self, k: u64, t: &Timing, start_ns: u64) -> Result<(), StageStop> {
        match t.mode {
            Mode::Lockstep => self.period_lockstep(k, t, start_ns),
            Mode::Realtime => {
                self.period_realtime(k, t, start_ns);
                Ok(())
            }
        }
    }

    /// Lockstep: waits for the D/A value of the interval that ended at `t_k` and integrates it whole
    /// ([`PlantStage::close_lockstep`]), then samples and sends.
    ///
    /// # Errors
    /// [`StageStop::PeerGone`] when the D/A value will never come.
    pub fn period_lockstep(&mut self, k: u64, t: &Timing, start_ns: u64) -> Result<(), StageStop> {
        let twice = self.faults_due(k, t, start_ns);
        if let Some(prev) = self.previous(k) {
            self.close_lockstep(k, prev, t)?;
            self.latches.intervals += 1;
        }
        self.last_period = Some(k);
        self.sample_and_send(k, t, start_ns, twice);
        Ok(())
    }

    /// Real time: brings the interval integrated ahead to its end ([`PlantStage::close_realtime`]), samples
    /// and sends, then begins the next interval ahead, latching at once what is already pending, and counts
    /// an overrun if the send came after the next release.
    pub fn period_realtime(&mut self, k: u64, t: &Timing, start_ns: u64) {
        let twice = self.faults_due(k, t, start_ns);
        let prev = self.previous(k);
        if let Some(prev) = prev {
            self.close_realtime(k, prev, t, start_ns);
            self.latches.intervals += 1;
        }
        self.last_period = Some(k);
        let end = self.sample_and_send(k, t, start_ns, twice);
        if let Some(s) = self.stamps.as_deref_mut() {
            s.period(k, prev, start_ns, end, &self.on_time_samples);
        }
        if self.replay.is_none() {
            // The next interval starts now; values already here are latched into it at once.
            self.ahead = Some(begin_ahead(
                &self.plant,
                Interval::one(t.sample_ns(k), t.ts_ns),
                &mut self.rec,
            ));
            self.apply_pending(t);
        }
        if end > t.release_ns(k + 1) {
            self.counters.overruns += 1;
        }
    }

    /// The period the interval closed in period `k` starts at, if there is one: `k - 1` unless the worker
    /// skipped periods after a stall (`Overrun::Skip`); none in period 0.
    #[inline]
    fn previous(&self, k: u64) -> Option<u64> {
        self.last_period.filter(|&p| p < k)
    }

    /// Does what an injection makes due in period `k` from `start_ns` (a stall, a panic), and returns
    /// whether the period's sample is to be sent twice (an injected duplicate).
    #[inline]
    fn faults_due(&mut self, k: u64, t: &Timing, start_ns: u64) -> bool {
        let Some(f) = self.faults.as_mut() else {
            return false;
        };
        act_due(f.due(k), NodeId::Plant, k, &t.clock, start_ns);
        let mut c = CountsSample::default();
        f.on_send(&mut c, k)
    }

    /// Samples the encoders (or the replayed counts) at `t_k`, spins the synthetic load from `start`,
    /// times the step and sends the sample (`twice`: an injected duplicate), recorded; logs a drive trip
    /// that came before it. Returns the clock reading that ended the step (the send's stamp).
    #[inline]
    fn sample_and_send(&mut self, k: u64, t: &Timing, start: u64, twice: bool) -> u64 {
        let counts = CountsSample {
            counts: match &self.replay {
                // the file covers the run (checked before it starts); past its end, the last sample
                Some(r) => usize::try_from(k)
                    .ok()
                    .and_then(|i| r.get(i))
                    .or(r.last())
                    .copied()
                    .unwrap_or_default(),
                None => self.plant.encoder_counts(),
            },
        };
        if self.load_ns > 0 {
            t.clock.spin_until(start + self.load_ns);
        }
        let end = t.clock.now_ns();
        self.compute.record(end - start);
        crate::runtime::account::live::step(NodeId::Plant, end - start);
        self.last_compute_ns = end - start;
        self.counters.steps += 1;
        let sent = send_counted(
            &mut self.tx,
            &mut self.counters,
            counts,
            t.sample_ns(k),
            end,
            twice,
        );
        if let Some(r) = self.rec.as_mut() {
            r.push(Ev::Sample {
                k,
                sent: sent == Sent::Sent,
                step_ns: end - start,
            });
        }
        if let Some(f) = self.faults.as_mut() {
            let trips = self.drive_watchdog.as_ref().map_or(0, |w| w.trips());
            if trips > self.drive_trips_seen {
                // the drive tripped before this sample (inside the interval that ended here, or while
                // the worker idled before it)
                self.drive_trips_seen = trips;
                f.push(k, Event::DriveTrip, t.sample_ns(k));
            }
        }
        end
    }

    /// Lockstep: the interval with the value latched at its start, and the drive watchdog's zero where
    /// it falls (the sim composes them: [`watched_latches`]), recorded.
    fn advance_lockstep(&mut self, interval: Interval, latch: Option<(Latch, u64)>) {
        let (latches, n) = watched_latches(
            interval,
            latch.map(|(l, _)| l),
            self.drive_watchdog.as_mut(),
        );
        let samples = [latch.map(|(_, s)| s), None];
        if let Some(r) = self.rec.as_mut() {
            r.push(Ev::Begin {
                start_ns: interval.start_ns,
                periods: interval.periods,
            });
            for (l, s) in latches[..n].iter().zip(samples) {
                r.push(Ev::Latch {
                    at_ns: l.at_ns,
                    codes: l.codes,
                    sample_ns: s,
                });
            }
            r.push(Ev::End);
        }
        self.plant.advance_with_latches(interval, &latches[..n]);
    }

    /// After the last period: the D/A latch takes the codes the D/A board left behind (zero volts at
    /// shutdown); nothing is integrated any more.
    pub fn stop(&mut self, codes: DacCodes) {
        self.plant.latch_dac_codes(codes.codes);
        self.applied = codes;
    }
}

impl Stage for PlantStage {
    #[inline]
    fn id(&self) -> NodeId {
        NodeId::Plant
    }

    #[inline]
    fn period(&mut self, k: u64, t: &Timing, begin_ns: u64) -> Result<(), StageStop> {
        PlantStage::period(self, k, t, begin_ns)
    }

    #[inline]
    fn idle(&mut self, t: &Timing, now_ns: u64) -> bool {
        self.poll(t, now_ns)
    }

    #[inline]
    fn last_compute_ns(&self) -> u64 {
        self.last_compute_ns
    }

    #[inline]
    fn counters(&self) -> StageCounters {
        self.counters
    }

    #[inline]
    fn full_sends(&self) -> u64 {
        self.counters.full
    }

    fn compute(&self) -> &LatencyHist {
        &self.compute
    }

    fn arm(&mut self, abort: &Abort, faults: Option<Box<StageFaults>>) {
        self.abort = abort.clone();
        self.faults = faults;
    }

    fn faults(&self) -> Option<&StageFaults> {
        self.faults.as_deref()
    }

    #[inline]
    fn released(&self, _policy: Policy) -> bool {
        true
    }

    fn set_tap(&mut self, tap: Tap) {
        self.rec = Some(tap);
    }

    fn output_stats(&self) -> TxStats {
        self.tx.stats()
    }

    fn input_stats(&self) -> &RxStats {
        self.rx.stats()
    }

    fn input_udp(&self) -> Option<deltaloop_channels::UdpRxStats> {
        self.rx.udp_stats()
    }

    fn drain_input(&mut self) -> u64 {
        self.rx.drain()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::stage::board::BoardStage;
    use crate::runtime::time::clock::Clock;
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
            wait: crate::runtime::time::wait::Wait::Spin,
        };
        plant.period(0, &t, t.clock.now_ns()).unwrap();
        cmd_tx
            .send_payload(Commands { u_v: [1.0; 3] }, 0, clock.now_ns())
            .unwrap();
        assert_eq!(dac.period(3, &t).unwrap(), Some(0), "sample 0's command");
        // period 4 wants sample 1: it never came, the watchdog trips and writes zero
        assert_eq!(dac.period(4, &t).unwrap(), Some(ts_ns));
        assert_eq!(dac.node.stats().watchdog_trips, 1);
        plant.period(1, &t, t.clock.now_ns()).unwrap();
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
            wait: crate::runtime::time::wait::Wait::Spin,
        };
        let codes = DacCodes {
            codes: [400, -300, 200],
            watchdog_zero: false,
        };
        plant.period(0, &t, t.clock.now_ns()).unwrap();
        let latch_ns = 1_000_000;
        codes_tx.send_payload(codes, 0, latch_ns).unwrap();
        plant.period(1, &t, t.clock.now_ns()).unwrap();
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

#[cfg(test)]
mod integrate_ahead_tests {
    //! The real-time plant stage against the sim's schedule: what it integrates depends only on the frames'
    //! latch instants, never on when it polls, so it is checked bit for bit without timing anything.
    use deltaloop_channels::{link, LinkKind};
    use deltaloop_sim::delta::{Configuration, DeltaParams};

    use super::*;
    use crate::runtime::time::clock::Clock;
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
            wait: crate::runtime::time::wait::Wait::Spin,
        }
    }

    fn state(p: &DeltaPlant) -> Vec<u64> {
        p.state_bits().to_vec()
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
        stage.period(0, &t, t.clock.now_ns()).unwrap();
        let send = |tx: &mut Tx<DacCodes>, codes: [i32; 3], sample_ns: u64, at_ns: u64| {
            tx.send_payload(
                DacCodes {
                    codes,
                    watchdog_zero: false,
                },
                sample_ns,
                t.t0_ns + at_ns,
            )
            .unwrap();
        };
        send(&mut dac_tx, [-400, 300, 100], 0, 1_500);
        assert!(stage.poll(&t, t.clock.now_ns()));
        let ahead = stage.ahead.expect("an interval integrated ahead");
        assert!(
            ahead.is_integrated(),
            "integrated as soon as the value came"
        );
        let after_first = state(&stage.plant);
        send(&mut dac_tx, [-200, 100, 50], 0, 90_001);
        send(&mut dac_tx, [300, -300, 0], TS, TS + 2_000);
        assert!(stage.poll(&t, t.clock.now_ns()));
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
        stage.period(1, &t, t.clock.now_ns()).unwrap();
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
        stage.period(2, &t, t.clock.now_ns()).unwrap();
        reference.advance_with_latches(Interval::one(2 * TS, TS), &[]);
        stage.period(3, &t, t.clock.now_ns()).unwrap();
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
