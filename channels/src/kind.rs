//! Which queue implementation carries a link.

use std::fmt;
use std::str::FromStr;

/// The queue implementation under a link. All kinds have the same interface ([`crate::Tx`],
/// [`crate::Rx`]), the same framing and the same statistics, so they can be compared with everything
/// else equal.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub enum LinkKind {
    /// `rtrb::RingBuffer`: wait-free SPSC ring with cached indices (the default, and what the loop uses).
    #[default]
    #[serde(rename = "rtrb")]
    Rtrb,
    /// `std::sync::mpsc::sync_channel(capacity)` with `try_send`/`try_recv` (a baseline).
    #[serde(rename = "mpsc")]
    Mpsc,
    /// `crossbeam::channel::bounded(capacity)` with `try_send`/`try_recv` (a baseline).
    #[serde(rename = "crossbeam", alias = "crossbeam-channel")]
    Crossbeam,
    /// `crossbeam::queue::ArrayQueue` shared through an `Arc` (a lock-free MPMC array queue; a baseline).
    #[serde(rename = "arrayqueue", alias = "crossbeam-queue")]
    ArrayQueue,
    /// deltaloop's own SPSC ring with rtrb's protocol in a `memfd_create` mapping ([`crate::MemfdLink`]):
    /// the process link, here between two threads of one process (the same cache traffic as between
    /// two processes, for side-by-side measurements).
    #[serde(rename = "memfd")]
    Memfd,
}

impl LinkKind {
    /// Every link kind, in a fixed order (rtrb first).
    pub const ALL: [LinkKind; 5] = [
        LinkKind::Rtrb,
        LinkKind::Mpsc,
        LinkKind::Crossbeam,
        LinkKind::ArrayQueue,
        LinkKind::Memfd,
    ];

    /// The name used by `Display`, `FromStr`, serde and the CLI: `rtrb`, `mpsc`, `crossbeam`,
    /// `arrayqueue`, `memfd`.
    pub const fn name(self) -> &'static str {
        match self {
            LinkKind::Rtrb => "rtrb",
            LinkKind::Mpsc => "mpsc",
            LinkKind::Crossbeam => "crossbeam",
            LinkKind::ArrayQueue => "arrayqueue",
            LinkKind::Memfd => "memfd",
        }
    }
}

impl fmt::Display for LinkKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A link kind name that is not one of `rtrb`, `mpsc`, `crossbeam`, `arrayqueue`, `memfd`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown link kind {given:?}: expected one of rtrb, mpsc, crossbeam, arrayqueue, memfd")]
pub struct ParseLinkKindError {
    /// The string that was given.
    pub given: String,
}

impl FromStr for LinkKind {
    type Err = ParseLinkKindError;

    /// Parses `rtrb`, `mpsc`, `crossbeam` (alias `crossbeam-channel`), `arrayqueue` (alias
    /// `crossbeam-queue`) or `memfd`, ignoring ASCII case and surrounding whitespace.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_lowercase();
        match t.as_str() {
            "rtrb" => Ok(LinkKind::Rtrb),
            "mpsc" => Ok(LinkKind::Mpsc),
            "crossbeam" | "crossbeam-channel" => Ok(LinkKind::Crossbeam),
            "arrayqueue" | "crossbeam-queue" => Ok(LinkKind::ArrayQueue),
            "memfd" => Ok(LinkKind::Memfd),
            _ => Err(ParseLinkKindError {
                given: s.to_string(),
            }),
        }
    }
}

/// The link between two processes (the future `--process-link`; `--link` names the kind inside a
/// process). Every kind carries the same frames with the same statistics as a [`LinkKind`] does.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub enum ProcessLinkKind {
    /// An SPSC ring with rtrb's protocol in a `memfd_create` mapping that the parent creates and the
    /// child inherits at exec ([`crate::MemfdLink`]).
    #[default]
    #[serde(rename = "memfd")]
    Memfd,
}

impl ProcessLinkKind {
    /// Every process link kind built into this version.
    pub const ALL: [ProcessLinkKind; 1] = [ProcessLinkKind::Memfd];

    /// The name used by `Display`, `FromStr` and serde: `memfd`.
    pub const fn name(self) -> &'static str {
        match self {
            ProcessLinkKind::Memfd => "memfd",
        }
    }

    /// The [`LinkKind`] its links report in their statistics.
    pub const fn link_kind(self) -> LinkKind {
        match self {
            ProcessLinkKind::Memfd => LinkKind::Memfd,
        }
    }
}

impl fmt::Display for ProcessLinkKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A process link name that is not one this version has.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ParseProcessLinkKindError {
    /// Not a process link kind at all.
    #[error("unknown process link {given:?}: expected memfd")]
    Unknown {
        /// The string that was given.
        given: String,
    },
    /// A kind the issue plans (`iceoryx2`) that is not built into this version.
    #[error("process link {given:?} is not built into this version: expected memfd")]
    NotBuilt {
        /// The string that was given.
        given: String,
    },
}

impl FromStr for ProcessLinkKind {
    type Err = ParseProcessLinkKindError;

    /// Parses `memfd`, ignoring ASCII case and surrounding whitespace.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "memfd" => Ok(ProcessLinkKind::Memfd),
            "iceoryx2" => Err(ParseProcessLinkKindError::NotBuilt {
                given: s.to_string(),
            }),
            _ => Err(ParseProcessLinkKindError::Unknown {
                given: s.to_string(),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_and_parse_round_trip() {
        for k in LinkKind::ALL {
            assert_eq!(k.to_string().parse::<LinkKind>().unwrap(), k);
        }
        assert_eq!(" RTRB ".parse::<LinkKind>().unwrap(), LinkKind::Rtrb);
        assert_eq!(
            "crossbeam-queue".parse::<LinkKind>().unwrap(),
            LinkKind::ArrayQueue
        );
    }

    #[test]
    fn unknown_kind_error_names_value_and_choices() {
        let e = "tcp".parse::<LinkKind>().unwrap_err();
        assert_eq!(e.given, "tcp");
        let msg = e.to_string();
        assert!(msg.contains("\"tcp\"") && msg.contains("rtrb") && msg.contains("arrayqueue"));
        assert!(msg.contains("memfd"));
    }

    #[test]
    fn process_link_kinds_parse_and_refuse_with_the_value() {
        for k in ProcessLinkKind::ALL {
            assert_eq!(k.to_string().parse::<ProcessLinkKind>().unwrap(), k);
            assert_eq!(k.link_kind().name(), k.name());
        }
        assert_eq!(
            " MemFD ".parse::<ProcessLinkKind>().unwrap(),
            ProcessLinkKind::Memfd
        );
        let e = "shm".parse::<ProcessLinkKind>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown process link \"shm\": expected memfd"
        );
        let e = "iceoryx2".parse::<ProcessLinkKind>().unwrap_err();
        assert!(
            matches!(e, ParseProcessLinkKindError::NotBuilt { .. }),
            "{e}"
        );
        assert!(e.to_string().contains("\"iceoryx2\" is not built"), "{e}");
        let json = serde_json::to_string(&ProcessLinkKind::Memfd).unwrap();
        assert_eq!(json, "\"memfd\"");
    }
}
