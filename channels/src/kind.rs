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
    /// An [iceoryx2](https://docs.rs/iceoryx2) publish-subscribe service (one publisher, one
    /// subscriber, a queue of the link's capacity, safe overflow off; `Iceoryx2Link`): the second
    /// process link, here between two threads of one process. Not in [`LinkKind::ALL`] (the kinds
    /// `--link` offers inside a process) and not parsed by `FromStr`: its links are files and
    /// shared-memory objects of a run, made for process isolation (`--process-link iceoryx2`).
    ///
    /// Built only with the cargo feature `iceoryx2` of deltaloop-channels (off by default;
    /// `docs/links.md`, "iceoryx2"): without it the variant is still named and (de)serialised, but
    /// [`crate::try_link`] refuses it with [`crate::LinkError::Iceoryx2NotBuilt`].
    #[serde(rename = "iceoryx2")]
    Iceoryx2,
    /// One frame per UDP datagram between hosts ([`crate::udp_tx`], [`crate::udp_rx`]): a link made on
    /// two sockets, not by [`crate::link`] (which refuses it with
    /// [`crate::LinkError::UdpNeedsSockets`]); not in [`LinkKind::ALL`] nor [`LinkKind::EVERY`], not
    /// parsed by `FromStr`: between hosts, the placement names the peer (`docs/links.md`, "Between
    /// hosts").
    #[serde(rename = "udp")]
    Udp,
}

impl LinkKind {
    /// Every link kind inside a process (`--link`), in a fixed order (rtrb first).
    pub const ALL: [LinkKind; 5] = [
        LinkKind::Rtrb,
        LinkKind::Mpsc,
        LinkKind::Crossbeam,
        LinkKind::ArrayQueue,
        LinkKind::Memfd,
    ];

    /// [`LinkKind::ALL`] and [`LinkKind::Iceoryx2`]: every kind [`crate::link`] builds, for the
    /// crate's own tests and benchmarks. Iceoryx2 only with the cargo feature `iceoryx2` (without it,
    /// `EVERY` is [`LinkKind::ALL`]).
    #[cfg(feature = "iceoryx2")]
    pub const EVERY: [LinkKind; 6] = [
        LinkKind::Rtrb,
        LinkKind::Mpsc,
        LinkKind::Crossbeam,
        LinkKind::ArrayQueue,
        LinkKind::Memfd,
        LinkKind::Iceoryx2,
    ];

    /// [`LinkKind::ALL`]: every kind [`crate::link`] builds in this build, for the crate's own tests
    /// and benchmarks. With the cargo feature `iceoryx2`, [`LinkKind::Iceoryx2`] as well.
    #[cfg(not(feature = "iceoryx2"))]
    pub const EVERY: [LinkKind; 5] = LinkKind::ALL;

    /// Whether this build can make a link of this kind ([`crate::try_link`]): every kind but
    /// [`LinkKind::Iceoryx2`] always, iceoryx2 with the cargo feature `iceoryx2` of deltaloop-channels.
    pub const fn is_built(self) -> bool {
        cfg!(feature = "iceoryx2") || !matches!(self, LinkKind::Iceoryx2)
    }

    /// The name used by `Display`, `FromStr`, serde and the CLI: `rtrb`, `mpsc`, `crossbeam`,
    /// `arrayqueue`, `memfd` (and `iceoryx2`, which `FromStr` does not take).
    pub const fn name(self) -> &'static str {
        match self {
            LinkKind::Rtrb => "rtrb",
            LinkKind::Mpsc => "mpsc",
            LinkKind::Crossbeam => "crossbeam",
            LinkKind::ArrayQueue => "arrayqueue",
            LinkKind::Memfd => "memfd",
            LinkKind::Iceoryx2 => "iceoryx2",
            LinkKind::Udp => "udp",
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
    /// An iceoryx2 publish-subscribe service per link, with safe overflow off (`Iceoryx2Link`; the
    /// halves are opened by name inside the run, `Iceoryx2Run`). For comparison: iceoryx2 0.10
    /// allocates once per send, and its hop costs about 4x the memfd ring's (`docs/links.md`,
    /// "iceoryx2"). Parsed and (de)serialised in every build, built only with the cargo feature
    /// `iceoryx2` of deltaloop-channels ([`ProcessLinkKind::is_built`]).
    #[serde(rename = "iceoryx2")]
    Iceoryx2,
    /// One frame per UDP datagram ([`LinkKind::Udp`], [`crate::udp_tx`], [`crate::udp_rx`]): between
    /// worker processes on one machine (127.0.0.1, the sockets bound by the parent and inherited) or in
    /// two network namespaces (`deltaloop bench network`). A datagram can be lost, so a run over it is
    /// real time only (lockstep needs every message).
    #[serde(rename = "udp")]
    Udp,
}

impl ProcessLinkKind {
    /// Every process link kind this version names (parses, serialises), built or not
    /// ([`ProcessLinkKind::is_built`]).
    pub const ALL: [ProcessLinkKind; 3] = [
        ProcessLinkKind::Memfd,
        ProcessLinkKind::Iceoryx2,
        ProcessLinkKind::Udp,
    ];

    /// The name used by `Display`, `FromStr` and serde: `memfd`, `iceoryx2`, `udp`.
    pub const fn name(self) -> &'static str {
        match self {
            ProcessLinkKind::Memfd => "memfd",
            ProcessLinkKind::Iceoryx2 => "iceoryx2",
            ProcessLinkKind::Udp => "udp",
        }
    }

    /// Whether this build can make links of this kind ([`LinkKind::is_built`] of its
    /// [`ProcessLinkKind::link_kind`]): memfd always, iceoryx2 with the cargo feature `iceoryx2`.
    pub const fn is_built(self) -> bool {
        self.link_kind().is_built()
    }

    /// The [`LinkKind`] its links report in their statistics.
    pub const fn link_kind(self) -> LinkKind {
        match self {
            ProcessLinkKind::Memfd => LinkKind::Memfd,
            ProcessLinkKind::Iceoryx2 => LinkKind::Iceoryx2,
            ProcessLinkKind::Udp => LinkKind::Udp,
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
    #[error("unknown process link {given:?}: expected one of memfd, iceoryx2, udp")]
    Unknown {
        /// The string that was given.
        given: String,
    },
}

impl FromStr for ProcessLinkKind {
    type Err = ParseProcessLinkKindError;

    /// Parses `memfd`, `iceoryx2` or `udp`, ignoring ASCII case and surrounding whitespace.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "memfd" => Ok(ProcessLinkKind::Memfd),
            "iceoryx2" => Ok(ProcessLinkKind::Iceoryx2),
            "udp" => Ok(ProcessLinkKind::Udp),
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
            "unknown process link \"shm\": expected one of memfd, iceoryx2, udp"
        );
        assert_eq!(
            "IceOryx2".parse::<ProcessLinkKind>().unwrap(),
            ProcessLinkKind::Iceoryx2
        );
        assert_eq!(
            "UDP".parse::<ProcessLinkKind>().unwrap(),
            ProcessLinkKind::Udp
        );
        assert_eq!(ProcessLinkKind::Udp.link_kind(), LinkKind::Udp);
        assert!(ProcessLinkKind::Udp.is_built());
        // udp is not a kind inside a process
        assert!("udp".parse::<LinkKind>().is_err());
        // iceoryx2 is a process link only: `--link` refuses it.
        assert!("iceoryx2".parse::<LinkKind>().is_err());
        assert_eq!(LinkKind::Iceoryx2.to_string(), "iceoryx2");
        let json = serde_json::to_string(&ProcessLinkKind::Memfd).unwrap();
        assert_eq!(json, "\"memfd\"");
    }

    #[test]
    fn iceoryx2_is_named_in_every_build_and_built_with_the_feature_only() {
        let built = cfg!(feature = "iceoryx2");
        assert_eq!(LinkKind::Iceoryx2.is_built(), built);
        assert_eq!(ProcessLinkKind::Iceoryx2.is_built(), built);
        assert!(LinkKind::ALL.iter().all(|k| k.is_built()));
        assert!(ProcessLinkKind::Memfd.is_built());
        assert_eq!(LinkKind::EVERY.contains(&LinkKind::Iceoryx2), built);
        assert!(LinkKind::EVERY.iter().all(|k| k.is_built()));
        let json = serde_json::to_string(&LinkKind::Iceoryx2).unwrap();
        assert_eq!(json, "\"iceoryx2\"");
        assert_eq!(
            serde_json::from_str::<LinkKind>(&json).unwrap(),
            LinkKind::Iceoryx2
        );
        let json = serde_json::to_string(&ProcessLinkKind::Iceoryx2).unwrap();
        assert_eq!(json, "\"iceoryx2\"");
        assert_eq!(
            serde_json::from_str::<ProcessLinkKind>(&json).unwrap(),
            ProcessLinkKind::Iceoryx2
        );
    }
}
