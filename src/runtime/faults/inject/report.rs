//! What became of each injection, matched after the run against what the stages logged.

use serde::Serialize;

use crate::runtime::placement::NodeId;

use super::grammar::*;
use super::in_loop::*;

/// A worker's step that panicked, caught by the worker.
#[derive(Debug, Clone, Serialize)]
pub struct PanicReport {
    /// The worker.
    pub worker: usize,
    /// The node whose step panicked.
    pub node: &'static str,
    /// The period.
    pub period: u64,
    /// The panic's message.
    pub message: String,
    /// The clock reading when it was caught, ns (not serialized).
    #[serde(skip)]
    pub caught_ns: u64,
    /// The periods every worker reached (the run stopped them all).
    pub workers_stopped_at: Vec<u64>,
}

/// What became of one injection (`injected` in the report).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct InjectedReport {
    /// The injection as text.
    pub spec: String,
    /// Its kind.
    pub kind: FaultKind,
    /// Its node.
    pub node: &'static str,
    /// The period it was asked for.
    pub period: u64,
    /// The period it took effect in (null: never, e.g. the frame was never sent).
    pub applied_at_period: Option<u64>,
    /// The period the loop detected it in (null: not detected).
    pub detected_at_period: Option<u64>,
    /// What detected it, or why nothing could.
    pub detected_by: String,
    /// What the loop did about it.
    pub reaction: String,
    /// The period from which the D/A output was at its safe state (zero volts) because of it, if it was.
    pub safe_state_at_period: Option<u64>,
    /// Time from the injection to the safe state, ms (loop time; for a panic, the wall-clock time from the
    /// catch to the zero latched after the workers were joined).
    pub time_to_safe_state_ms: Option<f64>,
}

/// What the run saw, for matching injections after it.
pub struct Observed<'a> {
    /// The injections, in the order given.
    pub list: &'a [Injection],
    /// Each node's faults (data-flow order).
    pub stages: [Option<&'a StageFaults>; 4],
    /// Each node's depth (data-flow order).
    pub depth: [u64; 4],
    /// Sampling period, ns.
    pub ts_ns: u64,
    /// Lockstep (a stall delays nothing) or real time.
    pub lockstep: bool,
    /// Whether sample `s` latched by its deadline; samples checked: `0..checkable`.
    pub on_time: &'a dyn Fn(u64) -> bool,
    /// Samples whose deadlines can be checked.
    pub checkable: u64,
    /// The control board's trip.
    pub trip: Option<deltaloop_nodes::boards::Trip>,
    /// The panics caught.
    pub panics: &'a [PanicReport],
    /// Clock reading once the D/A zero was latched after the run, ns.
    pub stopped_ns: u64,
    /// The D/A board's watchdog, periods.
    pub watchdog_periods: u64,
    /// The control board's limits, for the reasons of what it could not see.
    pub limits: deltaloop_nodes::boards::TripLimits,
    /// The alarm names of the boards (encoder, control, dac).
    pub alarm_names: [[&'a str; 2]; 3],
}

/// The first of the plant's logged `events` that put the output at zero volts (the D/A watchdog's zero,
/// zero codes, the drive's watchdog cutting the amplifier) at or after `from_ns` (ns of run time).
pub fn first_safe_state(events: &[Logged], from_ns: u64) -> Option<Logged> {
    events
        .iter()
        .copied()
        .filter(|e| {
            matches!(
                e.event,
                Event::WatchdogZero | Event::ZeroCodes | Event::DriveTrip
            ) && e.at_ns >= from_ns
        })
        .min_by_key(|e| e.at_ns)
}

impl Observed<'_> {
    fn events(&self, node: NodeId) -> &[Logged] {
        self.stages[node.index()].map_or(&[], StageFaults::events)
    }

    /// The first event of the plant that puts the output at zero volts at or after `from_ns`.
    fn safe_after(&self, from_ns: u64) -> Option<Logged> {
        first_safe_state(self.events(NodeId::Plant), from_ns)
    }

    fn applied(&self, inj: &Injection) -> Option<u64> {
        self.stages[inj.node.index()].and_then(|f| {
            f.own
                .iter()
                .find(|a| a.inj == *inj)
                .and_then(|a| a.applied_at)
        })
    }

    /// What became of each injection, in the order given; a `kill:` or a `hang:` is the process run's
    /// to report (its `process_fault`), not a stage's.
    pub fn reports(&self) -> Vec<InjectedReport> {
        self.list
            .iter()
            .filter(|inj| !inj.kind.is_process())
            .map(|inj| self.report(inj))
            .collect()
    }

    fn report(&self, inj: &Injection) -> InjectedReport {
        let ts = self.ts_ns;
        let p = inj.period;
        let mut r = InjectedReport {
            spec: inj.to_string(),
            kind: inj.kind,
            node: inj.node.name(),
            period: p,
            applied_at_period: self.applied(inj),
            detected_at_period: None,
            detected_by: String::new(),
            reaction: "none".into(),
            safe_state_at_period: None,
            time_to_safe_state_ms: None,
        };
        let safe = |r: &mut InjectedReport, e: Logged| {
            r.safe_state_at_period = Some(e.at_ns / ts);
            r.time_to_safe_state_ms = Some(e.at_ns.saturating_sub(p * ts) as f64 * 1e-6);
        };
        let downstream = NodeId::ALL[(inj.node.index() + 1) % 4];
        match inj.kind {
            FaultKind::Stall => {
                if self.lockstep {
                    r.detected_by = "not detectable in lockstep: virtual time, a stall delays nothing (the run is the same without it)".into();
                    return r;
                }
                let d_node = self.depth[inj.node.index()];
                let d = self.depth[NodeId::Dac.index()];
                let from = p.saturating_sub(d_node);
                let window = inj.arg.div_ceil(ts) + 2 * (d + 1) + 16 + self.watchdog_periods;
                let to = (from + window).min(self.checkable);
                let missed: Vec<u64> = (from..to).filter(|&s| !(self.on_time)(s)).collect();
                match missed.first() {
                    Some(&s) => {
                        r.detected_at_period = Some(s + d + 1);
                        r.detected_by = format!(
                            "deadline misses: {} samples from sample {s} had no D/A value latched by their deadline",
                            missed.len()
                        );
                        let from_ns = p * ts;
                        match self
                            .safe_after(from_ns)
                            .filter(|e| e.at_ns <= (p + window) * ts)
                        {
                            Some(e) => {
                                r.reaction = match e.event {
                                    Event::DriveTrip => "safe state: the drive's watchdog disabled the amplifier".into(),
                                    Event::WatchdogZero => "safe state: the D/A watchdog wrote zero volts".into(),
                                    _ => "safe state: zero volts".into(),
                                };
                                safe(&mut r, e);
                            }
                            None => {
                                r.reaction = "the latch held the previous output until the late values came (counted as misses and late latches)".into()
                            }
                        }
                    }
                    None => {
                        r.detected_by =
                            "not detected: every sample still latched by its deadline (the stall fit in the slack)".into()
                    }
                }
            }
            FaultKind::Panic => {
                if let Some(pr) = self
                    .panics
                    .iter()
                    .find(|x| x.node == inj.node.name() && x.period >= p)
                {
                    r.detected_at_period = Some(pr.period);
                    r.detected_by = format!("the worker caught the panic: {}", pr.message);
                    r.reaction = format!(
                        "run stopped: every worker ended (periods {:?}), the D/A board's stop wrote zero volts",
                        pr.workers_stopped_at
                    );
                    r.safe_state_at_period = pr.workers_stopped_at.iter().copied().max();
                    r.time_to_safe_state_ms =
                        Some(self.stopped_ns.saturating_sub(pr.caught_ns) as f64 * 1e-6);
                } else {
                    r.detected_by = "not applied: the run ended before it".into();
                }
            }
            FaultKind::Nan => {
                let names = self.alarm_names[downstream.index() - 1];
                match self
                    .events(downstream)
                    .iter()
                    .find(|e| e.period >= p && e.event == Event::Alarm(0))
                {
                    Some(e) => {
                        r.detected_at_period = Some(e.period);
                        r.detected_by = format!("{downstream} board: non-finite value");
                        r.reaction = names[0].to_string();
                    }
                    None => {
                        r.detected_by = if r.applied_at_period.is_none() {
                            "not applied: the node sent nothing after it".into()
                        } else {
                            format!("not detected by the {downstream} board")
                        }
                    }
                }
            }
            FaultKind::Drop => {
                let d = self.depth[inj.node.index()];
                let sample_ns = p.checked_sub(d).map(|s| s * ts);
                let got = self.stages[downstream.index()].and_then(|f| {
                    f.drops
                        .iter()
                        .find(|x| Some(x.0) == sample_ns)
                        .and_then(|x| x.1)
                });
                match got {
                    Some(k) => {
                        r.detected_at_period = Some(k);
                        r.detected_by = format!(
                            "{downstream}: no frame for its sample by the deadline (a missed input; the link counts a sequence gap)"
                        );
                        r.reaction = if downstream == NodeId::Plant {
                            "no D/A value for that interval: the latch held the previous output (a deadline miss)".into()
                        } else {
                            format!(
                                "{downstream} stepped without input: it held (one missed input)"
                            )
                        };
                    }
                    None => {
                        r.detected_by =
                            "not applied: the frame was never sent or never reached its receiver"
                                .into()
                    }
                }
            }
            FaultKind::Duplicate => {
                match self
                    .events(downstream)
                    .iter()
                    .find(|e| e.period >= p && e.event == Event::Duplicate)
                {
                    Some(e) => {
                        r.detected_at_period = Some(e.period);
                        r.detected_by = format!(
                            "{downstream}: a frame with the sequence number of the one before"
                        );
                        r.reaction = "discarded (the link counts it as duplicated)".into();
                    }
                    None => {
                        r.detected_by = if r.applied_at_period.is_none() {
                            "not applied: the node sent nothing after it".into()
                        } else {
                            "not seen: the run ended before the receiver read it".into()
                        }
                    }
                }
            }
            FaultKind::Kill | FaultKind::Hang => {
                r.detected_by = "a worker process's fault: see the report's process_fault".into();
            }
            FaultKind::Freeze | FaultKind::Bitflip => {
                let ambiguous = self
                    .events(NodeId::Encoder)
                    .iter()
                    .find(|e| e.period >= p && e.event == Event::Alarm(0))
                    .copied();
                match self.trip.filter(|t| t.period >= p) {
                    Some(t) => {
                        r.detected_at_period = Some(t.period);
                        let unit = match t.cause {
                            deltaloop_nodes::boards::TripCause::CounterStuck => "ms",
                            _ => "counts",
                        };
                        r.detected_by = format!(
                            "control board: {} on joint {}: {:.1} {unit} > limit {:.1} {unit}",
                            t.cause.name(),
                            t.joint + 1,
                            t.value_counts,
                            t.limit_counts
                        );
                        r.reaction =
                            "safe state: the control board commands zero volts on every joint (latched)".into();
                        if let Some(e) = self.safe_after(t.sample_ns) {
                            safe(&mut r, e);
                        }
                    }
                    None => match ambiguous {
                        Some(e) => {
                            r.detected_at_period = Some(e.period);
                            r.detected_by = self.alarm_names[0][0].into();
                            r.reaction = "counted (no trip)".into();
                        }
                        None => {
                            r.detected_by = if r.applied_at_period.is_none() {
                                "not applied: the encoder board read no sample after it".into()
                            } else if inj.kind == FaultKind::Bitflip {
                                format!(
                                    "not detectable: a jump of 2^{} = {} counts is within the counter-jump limit ({} counts a period) and the following-error limit (at least {} counts)",
                                    inj.arg,
                                    1u64 << inj.arg,
                                    self.limits.jump_limit(ts),
                                    self.limits.min_ferror_counts
                                )
                            } else {
                                format!(
                                    "not detected: the following error stayed within its limit (at least {} counts): the joint stood still, or the freeze was short",
                                    self.limits.min_ferror_counts
                                )
                            }
                        }
                    },
                }
            }
        }
        r
    }
}
