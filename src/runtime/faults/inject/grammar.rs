//! The grammar of an injection, `KIND:NODE@PERIOD[:ARG]`: its kinds, its bounds, its canonical text.

use std::fmt;

use deltaloop_number::{cut, Bound, OutOfRange};
use serde::Serialize;

use crate::runtime::placement::{NodeId, UnknownNode};

/// The longest stall one injection may ask for, ns (1 s: ten times the drive's watchdog).
pub const MAX_STALL_NS: u64 = 1_000_000_000;
/// The longest freeze one injection may ask for, ns (1 h).
pub const MAX_FREEZE_NS: u64 = 3_600_000_000_000;
/// The most injections one run may have.
pub const MAX_INJECTIONS: usize = 64;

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
    /// The worker process that runs the node is killed (SIGKILL) by the parent (`--isolation process`).
    Kill,
    /// The worker process that runs the node is stopped (SIGSTOP) by the parent: it hangs
    /// (`--isolation process`).
    Hang,
}

impl FaultKind {
    /// Every kind.
    pub const ALL: [FaultKind; 9] = [
        FaultKind::Stall,
        FaultKind::Panic,
        FaultKind::Nan,
        FaultKind::Drop,
        FaultKind::Duplicate,
        FaultKind::Freeze,
        FaultKind::Bitflip,
        FaultKind::Kill,
        FaultKind::Hang,
    ];

    /// Whether it acts on a whole worker process (sent by the parent), not inside a stage.
    pub fn is_process(self) -> bool {
        matches!(self, FaultKind::Kill | FaultKind::Hang)
    }

    /// The signal the parent sends for a process kind: SIGKILL for `kill`, SIGSTOP for `hang`.
    pub fn signal(self) -> Option<i32> {
        match self {
            FaultKind::Kill => Some(libc::SIGKILL),
            FaultKind::Hang => Some(libc::SIGSTOP),
            _ => None,
        }
    }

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
            FaultKind::Kill => "kill",
            FaultKind::Hang => "hang",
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

/// Why a run's injections do not fit the run ([`Injection::check_all`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunInjectionError {
    /// More than [`MAX_INJECTIONS`].
    #[error("{count} injections: at most {MAX_INJECTIONS} per run")]
    TooMany {
        /// How many were given.
        count: usize,
    },
    /// A period past the run's end, or a bit past the counter's width.
    #[error("'{injection}': {range}")]
    OutOfRange {
        /// The injection.
        injection: Injection,
        /// Its value and the bound it breaks (boxed: the error stays small).
        range: Box<OutOfRange>,
    },
    /// The same kind on the same node and period twice.
    #[error("'{0}' is given twice")]
    Twice(Injection),
    /// A `kill:` or `hang:` in a run where it cannot act or mean anything.
    #[error("'{injection}': {why}")]
    NotHere {
        /// The injection.
        injection: Injection,
        /// Why not, and what it needs.
        why: &'static str,
    },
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
        // The length of a stall or a freeze: a duration within (0, max_ns] (a whole number of s), in s
        // in the message, `note` after the bound.
        let length = |what: &str, a: &str, max_ns: u64, note: &'static str| {
            let ns = parse_duration_ns(a).ok_or_else(|| {
                err(format!(
                    "{what} length '{}' is not a duration such as 5ms, 200us, 1s",
                    cut(a)
                ))
            })?;
            if ns == 0 || ns > max_ns {
                let bound = Bound::AboveUpTo(0u32.into(), (max_ns / 1_000_000_000).into());
                let range = OutOfRange::new(format!("{what} length "), ns as f64 / 1e9, bound);
                return Err(err(range.unit(" s").note(note).to_string()));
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
                (FaultKind::Stall, Some(a)) => length("stall", a, MAX_STALL_NS, " s")?,
                (FaultKind::Freeze, None) => 0,
                (FaultKind::Freeze, Some(a)) => {
                    length("freeze", a, MAX_FREEZE_NS, " s (leave it out: to the end)")?
                }
                (FaultKind::Bitflip, None) => return Err(err(
                    "bitflip needs the bit: bitflip:encoder@PERIOD:BIT, BIT < the counter's width"
                        .into(),
                )),
                (FaultKind::Bitflip, Some(a)) => {
                    let bit: u64 = a
                        .trim()
                        .parse()
                        .map_err(|_| err(format!("bit '{}' is not a whole number", cut(a))))?;
                    OutOfRange::test(
                        "bit ",
                        bit,
                        "",
                        Bound::Below(32u32.into()),
                        " (and below the counter's width)",
                    )
                    .map_err(|e| err(e.to_string()))?;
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
    /// [`RunInjectionError`] naming the injection and the bound.
    pub fn check_all(
        list: &[Injection],
        cycles: u64,
        width_bits: u32,
    ) -> Result<(), RunInjectionError> {
        if list.len() > MAX_INJECTIONS {
            return Err(RunInjectionError::TooMany { count: list.len() });
        }
        let outside = |inj: &Injection, e: OutOfRange| RunInjectionError::OutOfRange {
            injection: *inj,
            range: Box::new(e),
        };
        for (i, inj) in list.iter().enumerate() {
            OutOfRange::test(
                "period ",
                inj.period,
                "",
                Bound::Below(cycles.into()),
                " (the run's periods)",
            )
            .map_err(|e| outside(inj, e))?;
            if inj.kind == FaultKind::Bitflip {
                OutOfRange::test(
                    "bit ",
                    inj.arg,
                    "",
                    Bound::Below(width_bits.into()),
                    " (the counter's width, encoder.width_bits)",
                )
                .map_err(|e| outside(inj, e))?;
            }
            if list[..i]
                .iter()
                .any(|o| o.node == inj.node && o.period == inj.period && o.kind == inj.kind)
            {
                return Err(RunInjectionError::Twice(*inj));
            }
        }
        Ok(())
    }
}

impl Injection {
    /// Checks that the process kinds (`kill:`, `hang:`) of `list` can act in this run: with worker
    /// processes (`process`) and in real time (`realtime`).
    ///
    /// Why: in thread isolation every worker is a thread of one process, and the signal would end (or
    /// stop) the whole run, the parent included; in lockstep no time passes while a peer is gone, so the
    /// other workers stop at once, waiting for its frames, and no watchdog can act: there is no safe state
    /// to show.
    ///
    /// # Errors
    /// [`RunInjectionError::NotHere`] naming the first such injection and what it needs.
    pub fn check_process_kinds(
        list: &[Injection],
        process: bool,
        realtime: bool,
    ) -> Result<(), RunInjectionError> {
        for inj in list.iter().filter(|i| i.kind.is_process()) {
            if !process {
                return Err(RunInjectionError::NotHere {
                    injection: *inj,
                    why: "kill and hang act on a worker process and need --isolation process: in thread \
                          isolation every worker is a thread of one process, and the signal would end or \
                          stop the whole run",
                });
            }
            if !realtime {
                return Err(RunInjectionError::NotHere {
                    injection: *inj,
                    why: "kill and hang need --mode realtime: in lockstep no time passes while a worker \
                          is gone, the others stop at once waiting for its frames, and no watchdog can act",
                });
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

#[cfg(test)]
mod tests {
    use super::{Injection, RunInjectionError};

    /// A run's injections are checked against the run with typed errors, whose messages name the
    /// injection, the value and the bound.
    #[test]
    fn a_run_refuses_injections_past_its_end_or_the_counter_with_the_bound() {
        let list = |texts: &[&str]| -> Vec<Injection> {
            texts.iter().map(|t| t.parse().unwrap()).collect()
        };
        let e = Injection::check_all(&list(&["panic:dac@5000"]), 1000, 16).unwrap_err();
        assert!(matches!(e, RunInjectionError::OutOfRange { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            "'panic:dac@5000': period 5000 is out of range: it must be < 1000 (the run's periods)"
        );
        let e = Injection::check_all(&list(&["bitflip:encoder@5:20"]), 1000, 16).unwrap_err();
        assert_eq!(
            e.to_string(),
            "'bitflip:encoder@5:20': bit 20 is out of range: it must be < 16 (the counter's width, encoder.width_bits)"
        );
        let e =
            Injection::check_all(&list(&["drop:plant@5", "drop:plant@5"]), 1000, 16).unwrap_err();
        assert_eq!(e, RunInjectionError::Twice("drop:plant@5".parse().unwrap()));
        let many = vec!["drop:plant@5".parse().unwrap(); super::MAX_INJECTIONS + 1];
        let e = Injection::check_all(&many, 1000, 16).unwrap_err();
        assert_eq!(e.to_string(), "65 injections: at most 64 per run");
        assert!(Injection::check_all(&list(&["bitflip:encoder@999:15"]), 1000, 16).is_ok());
        let e = "bitflip:encoder@5:40".parse::<Injection>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "'bitflip:encoder@5:40': bit 40 is out of range: it must be < 32 (and below the counter's width)"
        );
        // a stall's or a freeze's length: in s, within (0, max], as every range error says it
        for (text, want) in [
            (
                "stall:control@5:1500ms",
                "'stall:control@5:1500ms': stall length 1.5 s is out of range: it must be within (0, 1] s",
            ),
            (
                "stall:control@5:0ms",
                "'stall:control@5:0ms': stall length 0 s is out of range: it must be within (0, 1] s",
            ),
            (
                "freeze:encoder@5:3601s",
                "'freeze:encoder@5:3601s': freeze length 3601 s is out of range: it must be within (0, 3600] s (leave it out: to the end)",
            ),
        ] {
            assert_eq!(text.parse::<Injection>().unwrap_err().to_string(), want);
        }
        assert!("stall:control@5:1s".parse::<Injection>().is_ok());
    }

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
            "kill:control@20000",
            "hang:dac@3",
            " stall : control @ 9 : 1s",
        ] {
            let i: Injection = text.parse().unwrap();
            let back: Injection = i.to_string().parse().unwrap();
            assert_eq!(back, i, "{text} -> {i}");
        }
        assert!("stall:control@1".parse::<Injection>().is_err());
    }

    /// `kill:` and `hang:` take no argument, and act only with worker processes in real time: refused
    /// otherwise, naming the injection and why.
    #[test]
    fn kill_and_hang_need_worker_processes_in_real_time() {
        let e = "kill:control@5:9".parse::<Injection>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "'kill:control@5:9': kill takes no argument, got ':9'"
        );
        let list: Vec<Injection> = vec![
            "drop:plant@3".parse().unwrap(),
            "hang:control@20".parse().unwrap(),
        ];
        assert!(Injection::check_process_kinds(&list, true, true).is_ok());
        let e = Injection::check_process_kinds(&list, false, true).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("'hang:control@20': kill and hang act on a worker process and need --isolation process"),
            "{e}"
        );
        let e = Injection::check_process_kinds(&list, true, false).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("'hang:control@20': kill and hang need --mode realtime"),
            "{e}"
        );
        // the data faults are for any isolation and mode
        assert!(Injection::check_process_kinds(&list[..1], false, false).is_ok());
    }
}
