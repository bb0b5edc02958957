//! The faults of one stage, armed before the run and applied inside the loop: no allocation, no system
//! call, one branch a period when none is set.

use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard};

use crate::runtime::placement::NodeId;

use super::corruption::Message;
use super::grammar::*;

/// The send instant that marks a lockstep *notice*: a frame that stands for "nothing came by the
/// deadline". In real time a board that has nothing to send sends nothing, and its receiver's deadline
/// passes; in lockstep there is no deadline, so, once faults are set, a board with nothing fresh for its
/// sample sends this notice instead (numbered as the frame before it, so the link's sequence checks never
/// see it, and never recorded), and its receiver steps without input, as it would in real time. A run
/// with no fault never sends one (every lockstep step is then fresh).
pub const NOTICE_NS: u64 = u64::MAX;
/// The most events a stage logs (later ones are counted, not kept).
const LOG: usize = 64;

/// What a board detects, as counters that only grow (read after each step when faults are set).
pub trait Alarms {
    /// The counters.
    fn alarms(&self) -> [u64; 2];
    /// Their names.
    fn alarm_names(&self) -> [&'static str; 2];
}

impl Alarms for EncoderBoard {
    fn alarms(&self) -> [u64; 2] {
        [self.stats().ambiguous_jumps, 0]
    }
    fn alarm_names(&self) -> [&'static str; 2] {
        [
            "ambiguous counter jump (a quarter of the counter's range)",
            "",
        ]
    }
}

impl Alarms for ControlBoard {
    fn alarms(&self) -> [u64; 2] {
        [self.non_finite_inputs(), u64::from(self.trip().is_some())]
    }
    fn alarm_names(&self) -> [&'static str; 2] {
        ["non-finite states (the law held its last command)", "trip"]
    }
}

impl Alarms for DacBoard {
    fn alarms(&self) -> [u64; 2] {
        let s = self.stats();
        [s.non_finite, s.watchdog_trips]
    }
    fn alarm_names(&self) -> [&'static str; 2] {
        [
            "non-finite command (the previous code held)",
            "D/A watchdog trip (zero volts)",
        ]
    }
}

/// What a stage logged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Event {
    /// A board alarm counter grew (index into [`Alarms::alarm_names`]).
    Alarm(u8),
    /// A frame on the input link was dropped (an injection): the stage went on without it.
    Dropped,
    /// A frame with the sequence number of the one before came, and was discarded.
    Duplicate,
    /// The plant latched the D/A watchdog's zero volts.
    WatchdogZero,
    /// The plant latched zero codes that carry a sample's value (the control board's safe state).
    ZeroCodes,
    /// The drive's own watchdog disabled the amplifier.
    DriveTrip,
}

/// One logged event: the period, what, and (for the plant's latches) the instant, ns of run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Logged {
    /// The stage's period.
    pub period: u64,
    /// What.
    pub event: Event,
    /// The instant it took effect, ns since the release of period 0 (latches), else the period's sample.
    pub at_ns: u64,
}

/// An injection armed on a stage, and when it was applied.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Armed {
    /// The injection.
    pub inj: Injection,
    /// The period it was applied in (`None`: never, e.g. the run ended or the frame never came).
    pub applied_at: Option<u64>,
}

/// What is due on a stage in one period.
#[derive(Debug, Clone, Copy, Default)]
pub struct Due {
    /// Spin this long before the step, ns.
    pub stall_ns: u64,
    /// Panic in the step.
    pub panic: bool,
}

/// The faults of one stage (see the module docs).
#[derive(Debug, Clone)]
pub struct StageFaults {
    /// Its injections, sorted by period.
    pub own: Box<[Armed]>,
    next: usize,
    /// Frames to drop on its input link: the sample instant (ns), and the period it was dropped in once
    /// it was; sorted by instant.
    pub drops: Box<[(u64, Option<u64>)]>,
    next_drop: usize,
    /// The output of the next fresh message is poisoned / sent twice (index into `own`).
    pending_nan: Option<usize>,
    pending_duplicate: Option<usize>,
    /// Counter faults (encoder): a bit to flip on the next sample (index into `own`, bit).
    pending_flip: Option<(usize, u32)>,
    /// A freeze due from the next sample on: its index and length, ns (0: to the end).
    pending_freeze: Option<(usize, u64)>,
    /// The end of the freeze in effect (sample instant, ns) and the value the counter stopped at.
    freeze: Option<(u64, Option<u32>)>,
    /// Bits flipped and counts lost, added to joint 1's raw counter from then on.
    offset: u32,
    /// The last sequence number received, for the duplicate check.
    last_seq: Option<u64>,
    /// The alarm counters after the last step.
    alarms: [u64; 2],
    /// What it logged.
    pub log: [Logged; LOG],
    /// How many entries of `log` hold events.
    pub log_len: usize,
    /// Events past the log's capacity (counted only).
    pub log_overflow: u64,
}

/// What a stage's faults hand back after the run (its record crosses a process boundary with process
/// isolation): the injections with when each was applied, the drops, the events logged. Read back, it
/// is a [`StageFaults`] that reports as the one written did, and injects nothing more.
#[derive(serde::Serialize, serde::Deserialize)]
struct FaultRecord {
    own: Vec<Armed>,
    drops: Vec<(u64, Option<u64>)>,
    events: Vec<Logged>,
    log_overflow: u64,
}

impl serde::Serialize for StageFaults {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        FaultRecord {
            own: self.own.to_vec(),
            drops: self.drops.to_vec(),
            events: self.events().to_vec(),
            log_overflow: self.log_overflow,
        }
        .serialize(s)
    }
}

impl<'de> serde::Deserialize<'de> for StageFaults {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<StageFaults, D::Error> {
        let r = FaultRecord::deserialize(d)?;
        let mut log = [Logged {
            period: 0,
            event: Event::Dropped,
            at_ns: 0,
        }; LOG];
        let log_len = r.events.len().min(LOG);
        log[..log_len].copy_from_slice(&r.events[..log_len]);
        Ok(StageFaults {
            next: r.own.len(),
            own: r.own.into_boxed_slice(),
            next_drop: r.drops.len(),
            drops: r.drops.into_boxed_slice(),
            pending_nan: None,
            pending_duplicate: None,
            pending_flip: None,
            pending_freeze: None,
            freeze: None,
            offset: 0,
            last_seq: None,
            alarms: [0; 2],
            log,
            log_len,
            log_overflow: r.log_overflow,
        })
    }
}

impl StageFaults {
    /// The faults of `node` among `list`: its own injections, and the drops of its upstream's frames
    /// (`drop:UPSTREAM@P` drops the frame of sample `P - upstream_depth`, `ts_ns` apart). `None` when the
    /// run has no injection at all (the stage then costs nothing: a stage with none of its own still logs
    /// what it detects when any is set).
    pub fn for_node(
        node: NodeId,
        list: &[Injection],
        upstream_depth: u64,
        ts_ns: u64,
    ) -> Option<Box<StageFaults>> {
        if list.is_empty() {
            return None;
        }
        let upstream = NodeId::ALL[(node.index() + 3) % 4];
        let mut own: Vec<Armed> = list
            .iter()
            // a kill or a hang is the parent's to send, not a stage's
            .filter(|i| i.node == node && !i.kind.is_process())
            .map(|&inj| Armed {
                inj,
                applied_at: None,
            })
            .collect();
        own.sort_by_key(|a| a.inj);
        let mut drops: Vec<(u64, Option<u64>)> = list
            .iter()
            .filter(|i| i.node == upstream && i.kind == FaultKind::Drop)
            .filter(|i| i.period >= upstream_depth)
            .map(|i| ((i.period - upstream_depth) * ts_ns, None))
            .collect();
        drops.sort_by_key(|d| d.0);
        Some(Box::new(StageFaults {
            own: own.into_boxed_slice(),
            next: 0,
            drops: drops.into_boxed_slice(),
            next_drop: 0,
            pending_nan: None,
            pending_duplicate: None,
            pending_flip: None,
            pending_freeze: None,
            freeze: None,
            offset: 0,
            last_seq: None,
            alarms: [0; 2],
            log: [Logged {
                period: 0,
                event: Event::Dropped,
                at_ns: 0,
            }; LOG],
            log_len: 0,
            log_overflow: 0,
        }))
    }

    /// What is due in period `k`. Stalls and panics are applied at once (marked applied in `k`); a NaN,
    /// a duplicate, a freeze and a bit flip wait for the next message or sample they can act on.
    #[inline]
    pub fn due(&mut self, k: u64) -> Due {
        let mut due = Due::default();
        while let Some(a) = self.own.get_mut(self.next) {
            if a.inj.period > k {
                break;
            }
            let i = self.next;
            match a.inj.kind {
                FaultKind::Stall => {
                    due.stall_ns += a.inj.arg;
                    a.applied_at = Some(k);
                }
                FaultKind::Panic => {
                    due.panic = true;
                    a.applied_at = Some(k);
                }
                FaultKind::Nan => self.pending_nan = Some(i),
                FaultKind::Duplicate => self.pending_duplicate = Some(i),
                // the receiver drops it; the sender only marks the period
                FaultKind::Drop => a.applied_at = Some(k),
                FaultKind::Freeze => self.pending_freeze = Some((i, a.inj.arg)),
                FaultKind::Bitflip => self.pending_flip = Some((i, a.inj.arg as u32)),
                // never armed on a stage (`for_node`): the parent sends them
                FaultKind::Kill | FaultKind::Hang => {}
            }
            self.next += 1;
        }
        due
    }

    /// Applies a pending NaN to the message about to be sent in period `k`; returns whether a duplicate
    /// is due on it.
    #[inline]
    pub fn on_send<M: Message>(&mut self, msg: &mut M, k: u64) -> bool {
        if let Some(i) = self.pending_nan.take() {
            if msg.poison() {
                self.own[i].applied_at = Some(k);
            }
        }
        match self.pending_duplicate.take() {
            Some(i) => {
                self.own[i].applied_at = Some(k);
                true
            }
            None => false,
        }
    }

    /// Applies the counter faults to the sample the encoder board reads in period `k` (joint 1's
    /// counter; `sample_ns` its instant).
    #[inline]
    pub fn on_input<M: Message>(&mut self, msg: &mut M, k: u64, sample_ns: u64) {
        let Some(raw) = msg.counter() else {
            return;
        };
        let mut v = raw.wrapping_add(self.offset);
        if let Some((i, bit)) = self.pending_flip.take() {
            let flipped = v ^ (1u32 << bit);
            self.offset = self.offset.wrapping_add(flipped.wrapping_sub(v));
            v = flipped;
            self.own[i].applied_at = Some(k);
        }
        if let Some((i, len)) = self.pending_freeze.take() {
            let until = if len == 0 {
                u64::MAX
            } else {
                sample_ns.saturating_add(len)
            };
            self.freeze = Some((until, None));
            self.own[i].applied_at = Some(k);
        }
        if let Some((until, frozen)) = self.freeze.as_mut() {
            if sample_ns < *until {
                v = *frozen.get_or_insert(v);
            } else {
                // the counter counts again from where it stopped: the counts it missed stay missing
                if let Some(f) = *frozen {
                    self.offset = self.offset.wrapping_add(f.wrapping_sub(v));
                    v = f;
                }
                self.freeze = None;
            }
        }
        *raw = v;
    }

    /// Whether the frame of `sample_ns` arriving in period `k` is to be dropped (it is then logged).
    #[inline]
    pub fn drop_frame(&mut self, sample_ns: u64, k: u64) -> bool {
        while let Some(d) = self.drops.get_mut(self.next_drop) {
            if d.0 > sample_ns {
                return false;
            }
            self.next_drop += 1;
            if d.0 == sample_ns {
                d.1 = Some(k);
                self.push(k, Event::Dropped, sample_ns);
                return true;
            }
        }
        false
    }

    /// Whether a frame numbered `seq`, arriving in period `k`, repeats the one before (it is then logged).
    #[inline]
    pub fn duplicate(&mut self, seq: u64, k: u64, sample_ns: u64) -> bool {
        if self.last_seq == Some(seq) {
            self.push(k, Event::Duplicate, sample_ns);
            return true;
        }
        self.last_seq = Some(seq);
        false
    }

    /// Logs the board's alarms that grew in its step of period `k`.
    #[inline]
    pub fn after_step<N: Alarms>(&mut self, node: &N, k: u64, sample_ns: u64) {
        let a = node.alarms();
        for (i, &now) in a.iter().enumerate() {
            if now > self.alarms[i] {
                self.alarms[i] = now;
                self.push(k, Event::Alarm(i as u8), sample_ns);
            }
        }
    }

    /// Logs an event (counted only once the log is full).
    #[inline]
    pub fn push(&mut self, period: u64, event: Event, at_ns: u64) {
        match self.log.get_mut(self.log_len) {
            Some(slot) => {
                *slot = Logged {
                    period,
                    event,
                    at_ns,
                };
                self.log_len += 1;
            }
            None => self.log_overflow += 1,
        }
    }

    /// What it logged.
    pub fn events(&self) -> &[Logged] {
        &self.log[..self.log_len]
    }
}
