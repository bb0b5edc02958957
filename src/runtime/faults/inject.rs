//! Faults injected on purpose (`--inject KIND:NODE@PERIOD[:ARG]`, scenario key `faults.inject`), and what
//! the run saw of them (`docs/faults.md`).
//!
//! Each stage that has something to do with an injection gets a [`StageFaults`], built before the run:
//! its own injections sorted by period (a cursor walks them against the period counter), the frames to
//! drop on its input link, the state of a frozen or bit-flipped counter, and a small log of what it
//! detected. A stage with no fault configured has none (`Option::None`: one branch a period, no
//! allocation, no system call), and nothing of this touches the lockstep contract then.
//!
//! Where each kind acts (a node's *output link* is the one it sends on; its frame of period `P` is the
//! sample `P - depth`):
//!
//! | kind | on | what |
//! |---|---|---|
//! | `stall:NODE@P:DUR` | any node | the node's worker spins `DUR` (at most 1 s) before the node's step in period `P` |
//! | `panic:NODE@P` | any node | the node's step panics in period `P`, inside its worker |
//! | `nan:NODE@P` | encoder, control | the message it sends in `P` carries a NaN (joint 1's angle, joint 1's command) |
//! | `drop:NODE@P` | any node | its frame of period `P` is lost on its output link (the receiver never sees it) |
//! | `duplicate:NODE@P` | any node | its frame of period `P` is sent twice, with the same sequence number |
//! | `freeze:encoder@P[:DUR]` | encoder | joint 1's counter stops counting from the sample of `P` (for `DUR`, else to the end); counts lost meanwhile stay lost |
//! | `bitflip:encoder@P:BIT` | encoder | bit `BIT` of joint 1's counter flips at the sample of `P` (the register keeps counting from the flipped value) |

use std::fmt;

use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard};
use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::number::cut;
use serde::Serialize;

use crate::runtime::placement::{NodeId, UnknownNode};

/// The longest stall one injection may ask for, ns (1 s: ten times the drive's watchdog).
pub const MAX_STALL_NS: u64 = 1_000_000_000;
/// The longest freeze one injection may ask for, ns (1 h).
pub const MAX_FREEZE_NS: u64 = 3_600_000_000_000;
/// The most injections one run may have.
pub const MAX_INJECTIONS: usize = 64;
/// The send instant that marks a lockstep *notice*: a frame that stands for "nothing came by the
/// deadline". In real time a board that has nothing to send sends nothing, and its receiver's deadline
/// passes; in lockstep there is no deadline, so, once faults are set, a board with nothing fresh for its
/// sample sends this notice instead (numbered as the frame before it, so the link's sequence checks never
/// see it, and never recorded), and its receiver steps without input, as it would in real time. A run
/// with no fault never sends one (every lockstep step is then fresh).
pub const NOTICE_NS: u64 = u64::MAX;
/// The most events a stage logs (later ones are counted, not kept).
const LOG: usize = 64;

/// What is injected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FaultKind {
    /// The node stops for a while.
    Stall,
    /// The node's step panics.
    Panic,
    /// A non-finite value in the node's output message.
    Nan,
    /// A frame lost on the node's output link.
    Drop,
    /// A frame sent twice on the node's output link.
    Duplicate,
    /// The encoder counter stops counting.
    Freeze,
    /// One bit of the encoder counter flips.
    Bitflip,
}

impl FaultKind {
    /// Every kind.
    pub const ALL: [FaultKind; 7] = [
        FaultKind::Stall,
        FaultKind::Panic,
        FaultKind::Nan,
        FaultKind::Drop,
        FaultKind::Duplicate,
        FaultKind::Freeze,
        FaultKind::Bitflip,
    ];

    /// Its name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Stall => "stall",
            FaultKind::Panic => "panic",
            FaultKind::Nan => "nan",
            FaultKind::Drop => "drop",
            FaultKind::Duplicate => "duplicate",
            FaultKind::Freeze => "freeze",
            FaultKind::Bitflip => "bitflip",
        }
    }

    /// The nodes it can be injected into.
    pub fn nodes(self) -> &'static [NodeId] {
        match self {
            FaultKind::Nan => &[NodeId::Encoder, NodeId::Control],
            FaultKind::Freeze | FaultKind::Bitflip => &[NodeId::Encoder],
            _ => &NodeId::ALL,
        }
    }

    /// Why it applies only to those nodes (for the error).
    fn why_nodes(self) -> &'static str {
        match self {
            FaultKind::Nan => {
                "the encoder's states and the control board's commands are floats; the plant's counts and the D/A's codes are integers"
            }
            FaultKind::Freeze | FaultKind::Bitflip => "the counter is what the encoder board reads",
            _ => "",
        }
    }
}

/// A name that is not a fault kind's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown kind '{}': kinds are {}", cut(.0), FaultKind::names())]
pub struct UnknownKind(pub String);

impl FaultKind {
    /// Every kind's name, `stall, panic, ...`, for the errors.
    fn names() -> String {
        FaultKind::ALL.map(FaultKind::name).join(", ")
    }
}

impl std::str::FromStr for FaultKind {
    type Err = UnknownKind;
    /// A kind by its name ([`FaultKind::name`]).
    fn from_str(s: &str) -> Result<FaultKind, UnknownKind> {
        FaultKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownKind(s.to_string()))
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One fault to inject. Read from its text ([`Injection::parse`], [`std::str::FromStr`], serde: a
/// scenario's `faults.inject` is parsed once, when the file is read) and written as its canonical text
/// (`Display`, which parses back to the same injection).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Injection {
    /// The period it acts in (the node's period count).
    pub period: u64,
    /// What.
    pub kind: FaultKind,
    /// Into which node.
    pub node: NodeId,
    /// Stall: its length, ns; freeze: its length, ns (0: to the end of the run); bitflip: the bit.
    pub arg: u64,
}

/// Why an injection's text is not valid: the text and what is wrong, with the bound.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{}': {why}", cut(.text))]
pub struct InjectError {
    /// The text given.
    pub text: String,
    /// What is wrong.
    pub why: String,
}

/// A duration such as `5ms`, `200us`, `1s`, `750ns` (a number and a unit), ns.
fn parse_duration_ns(s: &str) -> Option<u64> {
    let s = s.trim();
    let split = s.find(|c: char| c.is_ascii_alphabetic())?;
    let (num, unit) = s.split_at(split);
    let v: f64 = num.trim().parse().ok()?;
    let scale = match unit {
        "ns" => 1.0,
        "us" => 1e3,
        "ms" => 1e6,
        "s" => 1e9,
        _ => return None,
    };
    let ns = v * scale;
    (0.0..1.8e19).contains(&ns).then(|| ns.round() as u64)
}

fn duration_text(ns: u64) -> String {
    if ns.is_multiple_of(1_000_000) {
        format!("{}ms", ns / 1_000_000)
    } else if ns.is_multiple_of(1_000) {
        format!("{}us", ns / 1_000)
    } else {
        format!("{ns}ns")
    }
}

impl Injection {
    /// Parses `KIND:NODE@PERIOD[:ARG]` (`stall:control@1000:5ms`, `bitflip:encoder@200:12`).
    ///
    /// # Errors
    /// [`InjectError`] naming the text and the bound: an unknown kind or node, a kind that does not apply
    /// to the node, a missing or extra ARG, a stall longer than 1 s, a bit past 31.
    pub fn parse(text: &str) -> Result<Injection, InjectError> {
        let err = |why: String| InjectError {
            text: text.to_string(),
            why,
        };
        let (kind_text, rest) = text.split_once(':').ok_or_else(|| {
            err(format!(
                "expected KIND:NODE@PERIOD[:ARG], kinds {}",
                FaultKind::names()
            ))
        })?;
        // the errors echo the text as given, untrimmed
        let kind = kind_text
            .trim()
            .parse::<FaultKind>()
            .map_err(|_| err(UnknownKind(kind_text.into()).to_string()))?;
        let (node_text, rest) = rest
            .split_once('@')
            .ok_or_else(|| err("expected NODE@PERIOD after the kind".into()))?;
        let node = node_text
            .trim()
            .parse::<NodeId>()
            .map_err(|_| err(UnknownNode(node_text.into()).to_string()))?;
        if !kind.nodes().contains(&node) {
            let names: Vec<_> = kind.nodes().iter().map(|n| n.name()).collect();
            return Err(err(format!(
                "{kind} does not apply to {node}: only to {} ({})",
                names.join(", "),
                kind.why_nodes()
            )));
        }
        let (period_text, arg_text) = match rest.split_once(':') {
            Some((p, a)) => (p, Some(a)),
            None => (rest, None),
        };
        let period: u64 = period_text.trim().parse().map_err(|_| {
            err(format!(
                "period '{}' is not a whole number of periods (0, 1, 2 ...)",
                cut(period_text)
            ))
        })?;
        // The length of a stall or a freeze: a duration within (0, max_ns], `range` written out.
        let length = |what: &str, a: &str, max_ns: u64, range: &str| {
            let ns = parse_duration_ns(a).ok_or_else(|| {
                err(format!(
                    "{what} length '{}' is not a duration such as 5ms, 200us, 1s",
                    cut(a)
                ))
            })?;
            if ns == 0 || ns > max_ns {
                return Err(err(format!(
                    "{what} length {} is out of range: it must be within {range}",
                    cut(a)
                )));
            }
            Ok(ns)
        };
        let arg =
            match (kind, arg_text) {
                (FaultKind::Stall, None) => {
                    return Err(err(
                        "stall needs its length: stall:NODE@PERIOD:DURATION, e.g. 5ms".into(),
                    ))
                }
                (FaultKind::Stall, Some(a)) => length("stall", a, MAX_STALL_NS, "(0, 1s]")?,
                (FaultKind::Freeze, None) => 0,
                (FaultKind::Freeze, Some(a)) => length(
                    "freeze",
                    a,
                    MAX_FREEZE_NS,
                    "(0, 3600s] (leave it out: to the end)",
                )?,
                (FaultKind::Bitflip, None) => return Err(err(
                    "bitflip needs the bit: bitflip:encoder@PERIOD:BIT, BIT < the counter's width"
                        .into(),
                )),
                (FaultKind::Bitflip, Some(a)) => {
                    let bit: u64 = a
                        .trim()
                        .parse()
                        .map_err(|_| err(format!("bit '{}' is not a whole number", cut(a))))?;
                    if bit >= 32 {
                        return Err(err(format!(
                        "bit {bit} is out of range: it must be < 32 (and below the counter's width)"
                    )));
                    }
                    bit
                }
                (_, Some(a)) => {
                    return Err(err(format!("{kind} takes no argument, got ':{}'", cut(a))));
                }
                (_, None) => 0,
            };
        Ok(Injection {
            period,
            kind,
            node,
            arg,
        })
    }

    /// Checks the injections of a run against it: at most [`MAX_INJECTIONS`], each period below `cycles`,
    /// each bit below the counter's width, no two on the same node, period and kind.
    ///
    /// # Errors
    /// A message naming the injection and the bound.
    pub fn check_all(list: &[Injection], cycles: u64, width_bits: u32) -> Result<(), String> {
        if list.len() > MAX_INJECTIONS {
            return Err(format!(
                "{} injections: at most {MAX_INJECTIONS} per run",
                list.len()
            ));
        }
        for (i, inj) in list.iter().enumerate() {
            if inj.period >= cycles {
                return Err(format!(
                    "'{inj}': period {} is out of range: it must be < {cycles} (the run's periods)",
                    inj.period
                ));
            }
            if inj.kind == FaultKind::Bitflip && inj.arg >= u64::from(width_bits) {
                return Err(format!(
                    "'{inj}': bit {} is out of range: it must be < {width_bits} (the counter's width, encoder.width_bits)",
                    inj.arg
                ));
            }
            if list[..i]
                .iter()
                .any(|o| o.node == inj.node && o.period == inj.period && o.kind == inj.kind)
            {
                return Err(format!("'{inj}' is given twice"));
            }
        }
        Ok(())
    }
}

impl std::str::FromStr for Injection {
    type Err = InjectError;
    /// [`Injection::parse`].
    fn from_str(s: &str) -> Result<Injection, InjectError> {
        Injection::parse(s)
    }
}

impl TryFrom<String> for Injection {
    type Error = InjectError;
    fn try_from(s: String) -> Result<Injection, InjectError> {
        Injection::parse(&s)
    }
}

impl From<Injection> for String {
    /// Its canonical text.
    fn from(i: Injection) -> String {
        i.to_string()
    }
}

impl fmt::Display for Injection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}@{}", self.kind, self.node, self.period)?;
        match self.kind {
            FaultKind::Stall => write!(f, ":{}", duration_text(self.arg)),
            FaultKind::Freeze if self.arg > 0 => write!(f, ":{}", duration_text(self.arg)),
            FaultKind::Bitflip => write!(f, ":{}", self.arg),
            _ => Ok(()),
        }
    }
}

/// A message an injection can corrupt.
pub trait Message: Copy {
    /// Writes a non-finite value into it; `false` when it carries no float.
    fn poison(&mut self) -> bool {
        false
    }
    /// Joint 1's raw counter, if it is a counter sample.
    fn counter(&mut self) -> Option<&mut u32> {
        None
    }
}

impl Message for CountsSample {
    fn counter(&mut self) -> Option<&mut u32> {
        Some(&mut self.counts[0])
    }
}

impl Message for JointStates {
    fn poison(&mut self) -> bool {
        self.q[0] = f64::NAN;
        true
    }
}

impl Message for Commands {
    fn poison(&mut self) -> bool {
        self.u_v[0] = f64::NAN;
        true
    }
}

impl Message for DacCodes {}

impl Message for u64 {}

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
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Logged {
    /// The stage's period.
    pub period: u64,
    /// What.
    pub event: Event,
    /// The instant it took effect, ns since the release of period 0 (latches), else the period's sample.
    pub at_ns: u64,
}

/// An injection armed on a stage, and when it was applied.
#[derive(Debug, Clone, Copy)]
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
            .filter(|i| i.node == node)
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
    pub alarm_names: [[&'static str; 2]; 3],
}

impl Observed<'_> {
    fn events(&self, node: NodeId) -> &[Logged] {
        self.stages[node.index()].map_or(&[], StageFaults::events)
    }

    /// The first event of the plant that puts the output at zero volts at or after `from_ns`.
    fn safe_after(&self, from_ns: u64) -> Option<Logged> {
        self.events(NodeId::Plant)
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

    fn applied(&self, inj: &Injection) -> Option<u64> {
        self.stages[inj.node.index()].and_then(|f| {
            f.own
                .iter()
                .find(|a| a.inj == *inj)
                .and_then(|a| a.applied_at)
        })
    }

    /// What became of each injection, in the order given.
    pub fn reports(&self) -> Vec<InjectedReport> {
        self.list.iter().map(|inj| self.report(inj)).collect()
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

#[cfg(test)]
mod tests {
    use super::Injection;

    /// A scenario writes its injections as their canonical text (a record's header, `--record`): each
    /// reads back to the same injection.
    #[test]
    fn the_canonical_text_reads_back_to_the_same_injection() {
        for text in [
            "stall:control@2000:5ms",
            "stall:plant@0:1500us",
            "stall:dac@3:0.25s",
            "panic:encoder@7",
            "nan:control@1",
            "drop:plant@10",
            "duplicate:dac@11",
            "freeze:encoder@5",
            "freeze:encoder@5:3600s",
            "freeze:encoder@5:750ns",
            "bitflip:encoder@200:12",
            " stall : control @ 9 : 1s",
        ] {
            let i: Injection = text.parse().unwrap();
            let back: Injection = i.to_string().parse().unwrap();
            assert_eq!(back, i, "{text} -> {i}");
        }
        assert!("stall:control@1".parse::<Injection>().is_err());
    }
}
