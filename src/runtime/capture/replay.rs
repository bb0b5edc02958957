//! `run --replay FILE`: the recorded run again, in virtual time, from its decisions alone.
//!
//! The plant is a function of its integration intervals and the latches applied in each: it replays them
//! through the sim's canonical schedule ([`DeltaPlant::advance_with_latches`], bit for bit what
//! [`deltaloop_sim::delta::IntegrateAhead`] did in real time). Each board is a function of its steps: it
//! replays them in order, each with the tick it had and the input of the sample it had, taken from its
//! upstream's replayed output of that sample (pull-based: the D/A board asks the control board, which asks
//! the encoder board, which asks the plant for its counts at that sample). The D/A codes replayed are
//! checked against the codes the plant latched: a difference is an error naming the sample.

use std::collections::VecDeque;

use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard};
use deltaloop_nodes::messages::CountsSample;
use deltaloop_nodes::node::{Node, Tick};
use deltaloop_sim::delta::{DeltaPlant, Interval, Latch};
use serde::Serialize;

use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::account::run_report::TripReport;
use crate::runtime::account::trace::Trace;
use crate::runtime::capture::record::{Ev, Outcome, Reader, RecordError, Sent, Trailer};
use crate::runtime::stage::board::Phase;
use crate::runtime::Nodes;

/// Why a replay could not go on: the record could not be read, does not fit the nodes, or the replay
/// diverged from it (what, where).
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// Reading the record failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The record's events do not fit the replay, or the replay diverged from them.
    #[error("{0}")]
    Invalid(String),
}

/// A result of a replay.
type Result<T, E = ReplayError> = std::result::Result<T, E>;

/// Returns a [`ReplayError::Invalid`] with the formatted message.
macro_rules! bail {
    ($($t:tt)*) => {
        return Err(ReplayError::Invalid(format!($($t)*)))
    };
}

/// The most latches one interval may hold in a record (real time redoes an interval per latch).
pub const MAX_LATCHES_PER_INTERVAL: usize = 1 << 16;
/// The most frames a replayed stage keeps for its downstream.
const MAX_QUEUED: usize = 1 << 16;
/// The words of the on-time bitset a replay keeps whatever the record (1 Mi words, 8 MiB: 67 M periods);
/// past it, one word per sample event read (a record whose samples are sparser gives no deadlines).
const ON_TIME_WORDS: usize = 1 << 20;

/// The latches' instants against their deadlines, as the plant stage counted them in the run: the record
/// holds the instant each D/A value was applied at and the sample it carries.
#[derive(Debug, Clone, Default)]
pub struct Deadlines {
    /// D/A values latched after their deadline.
    pub late: u64,
    /// One bit per sample latched by its deadline.
    on_time: Vec<u64>,
    /// Sample instant to latch, ns.
    pub e2e: LatencyHist,
}

impl Deadlines {
    /// Whether sample `s` (a period index) latched by its deadline.
    pub fn sample_on_time(&self, s: u64) -> bool {
        usize::try_from(s / 64)
            .ok()
            .and_then(|i| self.on_time.get(i))
            .is_some_and(|w| w >> (s % 64) & 1 == 1)
    }
}

/// What a replay reproduced.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// Periods the plant reached.
    pub periods: u64,
    /// Peak tracking error per joint, counts.
    pub max_abs_error_counts: [f64; 3],
    /// Peak following error as a fraction of its trip limit, per joint.
    pub following_error_of_limit: [f64; 3],
    /// Joint angles at the end, rad.
    pub final_joint_angles: [f64; 3],
    /// The D/A codes held at the end.
    pub final_dac_codes: [i32; 3],
    /// Steps of each stage (plant: samples taken), in data-flow order.
    pub steps: [u64; 4],
    /// Steps each board took without its input (encoder, control, dac).
    pub missed_inputs: [u64; 3],
    /// Fresh outputs refused by a full link, per stage.
    pub full_sends: [u64; 4],
    /// Intervals the plant integrated.
    pub intervals: u64,
    /// D/A frames the plant latched.
    pub latches: u64,
    /// Zero volts latched by the drive's watchdog.
    pub drive_watchdog_zeros: u64,
    /// The D/A board's watchdog trips.
    pub watchdog_trips: u64,
    /// The control board's trip to its safe state, if any.
    pub trip: Option<String>,
    /// The same trip as the run reports it.
    #[serde(skip)]
    pub trip_report: Option<TripReport>,
    /// Joint-samples the D/A board clipped to its range.
    #[serde(skip)]
    pub dac_saturated: u64,
    /// Non-finite controller inputs or commands (control and D/A boards).
    #[serde(skip)]
    pub faults: u64,
    /// The plant's fault at the end, if any, and when it came, s of loop time.
    #[serde(skip)]
    pub plant_fault: Option<(String, Option<f64>)>,
    /// The latches against their deadlines (none: the record's samples too sparse to keep a bit each).
    #[serde(skip)]
    pub deadlines: Option<Deadlines>,
    /// What the recorded run reported.
    pub recorded: Outcome,
    /// Whether the replay reproduced it bit for bit (tracking error, final angles, final codes, periods,
    /// watchdog trips).
    pub matches_record: bool,
}

impl ReplayReport {
    /// What this replay gives, in the record's terms (floats as bits).
    pub fn outcome(&self) -> Outcome {
        Outcome {
            max_abs_error_counts: self.max_abs_error_counts.map(f64::to_bits),
            final_joint_angles: self.final_joint_angles.map(f64::to_bits),
            final_dac_codes: self.final_dac_codes,
            periods: self.periods,
            watchdog_trips: self.watchdog_trips,
        }
    }

    /// A short table.
    pub fn table(&self) -> String {
        let mut s = String::new();
        s += &format!("periods                 {}\n", self.periods);
        s += &format!(
            "max |error| (counts)    {:.3} {:.3} {:.3}\n",
            self.max_abs_error_counts[0],
            self.max_abs_error_counts[1],
            self.max_abs_error_counts[2]
        );
        s += &format!(
            "final joint angles (rad) {:.9} {:.9} {:.9}\n",
            self.final_joint_angles[0], self.final_joint_angles[1], self.final_joint_angles[2]
        );
        s += &format!("final D/A codes         {:?}\n", self.final_dac_codes);
        s += &format!(
            "steps plant/enc/ctl/dac {:?}, without input enc/ctl/dac {:?}\n",
            self.steps, self.missed_inputs
        );
        s += &format!(
            "intervals {}, latches {}, drive watchdog zeros {}, D/A watchdog trips {}\n",
            self.intervals, self.latches, self.drive_watchdog_zeros, self.watchdog_trips
        );
        if let Some(t) = &self.trip {
            s += &format!("trip                    {t}\n");
        }
        s += &format!(
            "matches the record      {}\n",
            if self.matches_record {
                "yes, bit for bit"
            } else {
                "NO"
            }
        );
        s
    }
}

/// A board replayed: its node, its last output, and its sent frames not yet taken downstream.
struct Board<N: Node> {
    node: N,
    out: N::Out,
    phase: Phase,
    sent: VecDeque<(u64, N::Out)>,
    steps: u64,
    missed: u64,
    full: u64,
    done: bool,
}

impl<N: Node> Board<N> {
    fn new(node: N) -> Self {
        Board {
            node,
            out: N::Out::default(),
            phase: Phase::Waiting,
            sent: VecDeque::new(),
            steps: 0,
            missed: 0,
            full: 0,
            done: false,
        }
    }

    /// One recorded step with its input; returns whether its output was fresh.
    fn step(&mut self, name: &str, ev: Ev, input: Option<N::In>) -> Result<bool> {
        let Ev::Step {
            k,
            ke,
            sample_ns,
            out,
            ..
        } = ev
        else {
            bail!("the record is corrupt: a {name} event {ev:?} is not a step");
        };
        let tick = Tick::new(ke, sample_ns);
        let fresh = self
            .phase
            .step(&mut self.node, tick, input.as_ref(), &mut self.out);
        self.steps += 1;
        if input.is_none() {
            self.missed += 1;
        }
        if fresh != (out != Sent::Held) {
            bail!(
                "replay diverged: the {name} board's step of period {k} (sample {sample_ns} ns) gave {} output, the record says {}",
                if fresh { "a fresh" } else { "no fresh" },
                if fresh { "none" } else { "one" }
            );
        }
        match out {
            Sent::Sent => {
                if self.sent.len() >= MAX_QUEUED {
                    bail!("replay: the {name} board's downstream fell more than {MAX_QUEUED} frames behind");
                }
                self.sent.push_back((sample_ns, self.out));
            }
            Sent::Full => self.full += 1,
            Sent::Held | Sent::Gone => {}
        }
        Ok(fresh)
    }
}

/// The replay's state.
struct Replay {
    rd: Reader,
    ts_ns: u64,
    plant: DeltaPlant,
    open: Option<Interval>,
    latches: Vec<Latch>,
    counts: VecDeque<(u64, CountsSample)>,
    plant_done: bool,
    samples: u64,
    periods: u64,
    /// The periods the recorded run was asked for (the header's): no sample or interval lies past them.
    cycles: u64,
    plant_full: u64,
    intervals: u64,
    latched: u64,
    drive_zeros: u64,
    applied: [i32; 3],
    /// Latches to check against the D/A board's frames: sample, codes, applied instant.
    to_check: VecDeque<(u64, [i32; 3], u64)>,
    /// The D/A board's depth behind the sample, periods (its deadline is `depth + 1` periods after it).
    dac_depth: u64,
    deadlines: Option<Deadlines>,
    enc: Board<EncoderBoard>,
    ctl: Board<ControlBoard>,
    dac: Board<DacBoard>,
    trace: Option<Trace>,
}

/// The oldest frame of sample `s` in `q` (older ones dropped).
fn take<T: Copy>(q: &mut VecDeque<(u64, T)>, s: u64) -> Option<T> {
    while q.front().is_some_and(|f| f.0 < s) {
        q.pop_front();
    }
    q.front().filter(|f| f.0 == s).map(|f| f.1)
}

/// Where a replayed board's input comes from: the frames its upstream sent and not yet taken, whether
/// the upstream's record ended, how to replay its next step, and the two names for the error.
struct Upstream<T> {
    queue: fn(&mut Replay) -> &mut VecDeque<(u64, T)>,
    done: fn(&Replay) -> bool,
    step: fn(&mut Replay) -> Result<bool>,
    board: &'static str,
    sender: &'static str,
}

impl Replay {
    /// The input of the board step `ev` (none when it had none): the upstream's frame of the sample it
    /// took, replaying the upstream until it sends it. Fails when the upstream ends without it.
    fn input_of<T: Copy>(&mut self, ev: Ev, up: Upstream<T>) -> Result<Option<T>> {
        let Ev::Step {
            input_ns: Some(s), ..
        } = ev
        else {
            return Ok(None);
        };
        loop {
            if let Some(c) = take((up.queue)(self), s) {
                return Ok(Some(c));
            }
            if (up.done)(self) || !(up.step)(self)? {
                bail!(
                    "replay: the {}'s input of sample {s} ns was never sent by the {}",
                    up.board,
                    up.sender
                );
            }
        }
    }

    /// The plant's next sample: its events up to and including it. False at its end.
    fn step_plant(&mut self) -> Result<bool> {
        loop {
            let Some(ev) = self.rd.next(0)? else {
                self.plant_done = true;
                return Ok(false);
            };
            match ev {
                Ev::Begin { start_ns, periods } => {
                    if self.open.is_some() {
                        bail!("the record is corrupt: the plant began an interval at {start_ns} ns inside another");
                    }
                    // no interval is longer than the run (integrating one would take its periods' time)
                    if periods > self.cycles.max(1) {
                        bail!(
                            "the record is corrupt: an interval of {periods} periods at {start_ns} ns, longer than the run's {} periods",
                            self.cycles
                        );
                    }
                    self.open = Some(Interval {
                        start_ns,
                        periods,
                        period_ns: self.ts_ns,
                    });
                }
                Ev::Latch {
                    at_ns,
                    codes,
                    sample_ns,
                } => {
                    if self.open.is_none() {
                        bail!("the record is corrupt: a latch at {at_ns} ns outside any interval");
                    }
                    if self.latches.len() >= MAX_LATCHES_PER_INTERVAL {
                        bail!("the record is corrupt: more than {MAX_LATCHES_PER_INTERVAL} latches in the interval before {at_ns} ns");
                    }
                    self.latches.push(Latch { at_ns, codes });
                    match sample_ns {
                        Some(s) => {
                            self.latched += 1;
                            self.applied = codes;
                            if self.to_check.len() >= MAX_QUEUED {
                                bail!("replay: more than {MAX_QUEUED} latches wait for the D/A board's replay");
                            }
                            self.to_check.push_back((s, codes, at_ns));
                        }
                        None => self.drive_zeros += 1,
                    }
                }
                Ev::End => {
                    let Some(iv) = self.open.take() else {
                        bail!("the record is corrupt: the plant ended an interval it never began");
                    };
                    self.plant.advance_with_latches(iv, &self.latches);
                    self.latches.clear();
                    self.intervals += 1;
                }
                Ev::Sample { k, sent, .. } => {
                    if k >= self.cycles {
                        bail!(
                            "the record is corrupt: a sample of period {k}, past the run's {} periods",
                            self.cycles
                        );
                    }
                    self.samples += 1;
                    self.periods = k + 1;
                    if sent {
                        if self.counts.len() >= MAX_QUEUED {
                            bail!("replay: the encoder fell more than {MAX_QUEUED} samples behind the plant");
                        }
                        self.counts.push_back((
                            k.saturating_mul(self.ts_ns),
                            CountsSample {
                                counts: self.plant.encoder_counts(),
                            },
                        ));
                    } else {
                        self.plant_full += 1;
                    }
                    return Ok(true);
                }
                Ev::Step { .. } => {
                    bail!("the record is corrupt: a board's step among the plant's events")
                }
                // never decoded from a record (its codec writes none)
                Ev::Hop { .. } => {
                    bail!("the record is corrupt: a frame's hop among the plant's events")
                }
            }
        }
    }

    fn step_encoder(&mut self) -> Result<bool> {
        let Some(ev) = self.rd.next(1)? else {
            self.enc.done = true;
            return Ok(false);
        };
        let input = self.input_of(
            ev,
            Upstream {
                queue: |r| &mut r.counts,
                done: |r| r.plant_done,
                step: Replay::step_plant,
                board: "encoder board",
                sender: "plant",
            },
        )?;
        self.enc.step("encoder", ev, input)?;
        Ok(true)
    }

    fn step_control(&mut self) -> Result<bool> {
        let Some(ev) = self.rd.next(2)? else {
            self.ctl.done = true;
            return Ok(false);
        };
        let input = self.input_of(
            ev,
            Upstream {
                queue: |r| &mut r.enc.sent,
                done: |r| r.enc.done,
                step: Replay::step_encoder,
                board: "control board",
                sender: "encoder board",
            },
        )?;
        let fresh = self.ctl.step("control", ev, input)?;
        if let (true, Some(t), Ev::Step { k, sample_ns, .. }) = (fresh, self.trace.as_mut(), ev) {
            t.record(k, sample_ns, &self.ctl.node, self.ctl.out.u_v);
        }
        Ok(true)
    }

    fn step_dac(&mut self) -> Result<bool> {
        let Some(ev) = self.rd.next(3)? else {
            self.dac.done = true;
            return Ok(false);
        };
        let input = self.input_of(
            ev,
            Upstream {
                queue: |r| &mut r.ctl.sent,
                done: |r| r.ctl.done,
                step: Replay::step_control,
                board: "D/A board",
                sender: "control board",
            },
        )?;
        self.dac.step("dac", ev, input)?;
        self.check(false)?;
        Ok(true)
    }

    /// Counts a D/A value of sample instant `s` applied at `at_ns` as the plant stage does: late past
    /// `depth + 1` periods after its sample, else its sample on time; its latency either way.
    fn count_deadline(&mut self, s: u64, at_ns: u64) {
        let Some(d) = self.deadlines.as_mut() else {
            return;
        };
        let deadline = s.saturating_add((self.dac_depth + 1).saturating_mul(self.ts_ns));
        if at_ns > deadline {
            d.late += 1;
        } else {
            let k = s / self.ts_ns;
            let word = usize::try_from(k / 64).unwrap_or(usize::MAX);
            let bound = ON_TIME_WORDS.max(usize::try_from(self.samples).unwrap_or(usize::MAX));
            if word >= bound {
                self.deadlines = None;
                return;
            }
            if word >= d.on_time.len() {
                d.on_time.resize(word + 1, 0);
            }
            d.on_time[word] |= 1 << (k % 64);
        }
        d.e2e.record(at_ns.saturating_sub(s));
    }

    /// Checks the codes the plant latched against the D/A board's replayed frames of the same samples.
    fn check(&mut self, at_end: bool) -> Result<()> {
        while let Some(&(s, codes, at_ns)) = self.to_check.front() {
            while self.dac.sent.front().is_some_and(|f| f.0 < s) {
                self.dac.sent.pop_front();
            }
            match self.dac.sent.front() {
                Some(&(ds, dc)) if ds == s => {
                    if dc.codes != codes {
                        bail!(
                            "replay diverged at sample {s} ns (period {}): the D/A board replays codes {:?}, the plant latched {codes:?}; the record or the boards are not deterministic",
                            s / self.ts_ns.max(1),
                            dc.codes
                        );
                    }
                    self.to_check.pop_front();
                    if !dc.watchdog_zero {
                        self.count_deadline(s, at_ns);
                    }
                }
                Some(_) => bail!(
                    "replay diverged at sample {s} ns: the plant latched a D/A frame the D/A board's replay never sent"
                ),
                None if at_end || self.dac.done => bail!(
                    "replay diverged at sample {s} ns: the plant latched a D/A frame the D/A board's replay never sent"
                ),
                None => break,
            }
        }
        Ok(())
    }
}

/// Replays a record (already validated: `trailer`) on `nodes`, built from its header's scenario; keeps the
/// control board's trace (`trace_rows` rows at most) when asked. `dac_depth` is the D/A board's depth
/// behind the sample under the recorded policy, periods (for the deadlines).
///
/// # Errors
/// The record is corrupt or does not fit the nodes (what, where), or the replay diverged from it (the
/// sample).
pub fn replay(
    rd: Reader,
    trailer: &Trailer,
    nodes: Nodes,
    trace_rows: Option<usize>,
    dac_depth: u64,
) -> Result<(ReplayReport, Option<Trace>)> {
    let ts_ns = rd.header.ts_ns;
    let cycles = rd.header.cycles;
    if ts_ns == 0 {
        bail!("the record's Ts is 0 ns");
    }
    let mut r = Replay {
        rd,
        ts_ns,
        plant: nodes.plant,
        open: None,
        latches: Vec::new(),
        counts: VecDeque::new(),
        plant_done: false,
        samples: 0,
        periods: 0,
        cycles,
        plant_full: 0,
        intervals: 0,
        latched: 0,
        drive_zeros: 0,
        applied: [0; 3],
        to_check: VecDeque::new(),
        dac_depth,
        deadlines: Some(Deadlines::default()),
        enc: Board::new(nodes.encoder),
        ctl: Board::new(nodes.control),
        dac: Board::new(nodes.dac),
        trace: trace_rows.map(Trace::with_capacity),
    };
    while r.step_dac()? {}
    while r.step_control()? {}
    while r.step_encoder()? {}
    while r.step_plant()? {}
    // Real time leaves the interval after the last sample integrated ahead with the values that came.
    if let Some(iv) = r.open.take() {
        if !r.latches.is_empty() {
            r.plant.advance_with_latches(iv, &r.latches);
        }
    }
    r.check(true)?;
    let mut out = deltaloop_nodes::messages::JointStates::default();
    let _ = r.enc.node.stop(&mut out);
    let mut cmd = deltaloop_nodes::messages::Commands::default();
    let _ = r.ctl.node.stop(&mut cmd);
    let mut codes = r.dac.out;
    let mut final_codes = r.applied;
    if r.dac.node.stop(&mut codes) {
        r.plant.latch_dac_codes(codes.codes);
        final_codes = codes.codes;
    }
    let mut report = ReplayReport {
        periods: r.periods,
        max_abs_error_counts: r.ctl.node.max_abs_error_counts(),
        following_error_of_limit: r.ctl.node.peak_of_limit(),
        final_joint_angles: r.plant.joint_angles(),
        final_dac_codes: final_codes,
        steps: [r.samples, r.enc.steps, r.ctl.steps, r.dac.steps],
        missed_inputs: [r.enc.missed, r.ctl.missed, r.dac.missed],
        full_sends: [r.plant_full, r.enc.full, r.ctl.full, r.dac.full],
        intervals: r.intervals,
        latches: r.latched,
        drive_watchdog_zeros: r.drive_zeros,
        watchdog_trips: r.dac.node.stats().watchdog_trips,
        trip: r.ctl.node.trip().map(|t| format!("{t:?}")),
        trip_report: r.ctl.node.trip().map(|t| TripReport::new(&t, ts_ns)),
        dac_saturated: r.dac.node.stats().saturated,
        faults: r.ctl.node.faults_and_saturations().0 + r.dac.node.stats().non_finite,
        plant_fault: r.plant.fault().map(|f| {
            use deltaloop_sim::delta::PlantFault as F;
            let t_s = match f {
                F::NonFiniteState { time_s }
                | F::LeftWorkspace { time_s, .. }
                | F::JointOutOfRange { time_s, .. } => Some(time_s),
                F::BadStep { .. } => None,
            };
            (f.to_string(), t_s)
        }),
        deadlines: r.deadlines.take(),
        recorded: trailer.outcome,
        matches_record: false,
    };
    report.matches_record = report.outcome() == trailer.outcome;
    Ok((report, r.trace))
}
