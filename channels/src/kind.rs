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
}

impl LinkKind {
    /// Every link kind, in a fixed order (rtrb first).
    pub const ALL: [LinkKind; 4] = [
        LinkKind::Rtrb,
        LinkKind::Mpsc,
        LinkKind::Crossbeam,
        LinkKind::ArrayQueue,
    ];

    /// The name used by `Display`, `FromStr`, serde and the CLI: `rtrb`, `mpsc`, `crossbeam`, `arrayqueue`.
    pub const fn name(self) -> &'static str {
        match self {
            LinkKind::Rtrb => "rtrb",
            LinkKind::Mpsc => "mpsc",
            LinkKind::Crossbeam => "crossbeam",
            LinkKind::ArrayQueue => "arrayqueue",
        }
    }
}

impl fmt::Display for LinkKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A link kind name that is not one of `rtrb`, `mpsc`, `crossbeam`, `arrayqueue`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown link kind {given:?}: expected one of rtrb, mpsc, crossbeam, arrayqueue")]
pub struct ParseLinkKindError {
    /// The string that was given.
    pub given: String,
}

impl FromStr for LinkKind {
    type Err = ParseLinkKindError;

    /// Parses `rtrb`, `mpsc`, `crossbeam` (alias `crossbeam-channel`) or `arrayqueue` (alias
    /// `crossbeam-queue`), ignoring ASCII case and surrounding whitespace.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_lowercase();
        match t.as_str() {
            "rtrb" => Ok(LinkKind::Rtrb),
            "mpsc" => Ok(LinkKind::Mpsc),
            "crossbeam" | "crossbeam-channel" => Ok(LinkKind::Crossbeam),
            "arrayqueue" | "crossbeam-queue" => Ok(LinkKind::ArrayQueue),
            _ => Err(ParseLinkKindError {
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
    }
}
