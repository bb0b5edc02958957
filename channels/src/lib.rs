//! deltaloop-channels: the links between deltaloop's boards.
//!
//! In the paper the three T800 transputer boards talked over serial links; here the boards are nodes
//! stepping once per sampling period on pinned worker threads, and a link is a typed, fixed-capacity,
//! lock-free single-producer single-consumer ring ([`rtrb`]). Data flows one way around the ring of
//! boards, one message per period per link (see `docs/design.md`):
//!
//! ```text
//! plant --counts--> encoder board --(q, q'f, q''f)--> control board --commands--> dac board --codes--> plant
//! ```
//!
//! * [`link`] is the one split constructor: `link::<T>(kind, capacity, name) -> (Tx<T>, Rx<T>)`. All
//!   memory (the ring and the hop-latency histogram) is allocated there; sending, receiving and
//!   recording statistics allocate nothing, take no lock and make no system call.
//! * Every message is a [`Frame`]: a sequence number, the sample instant, the send instant and a
//!   `Copy` payload.
//! * A full link never blocks and never drops silently: [`Tx::try_send`] hands the frame back in
//!   [`SendError::Full`] and counts the event. A vanished peer is visible through `is_abandoned`.
//! * The crate never reads a clock: every instant (`now_ns`, `sent_ns`, `sample_ns`, deadlines) is
//!   passed in by the caller, from the runtime's monotonic clock or from virtual (lockstep) time.
//! * The same interface runs over `std::sync::mpsc::sync_channel`, `crossbeam::channel::bounded` and
//!   `crossbeam::queue::ArrayQueue` ([`LinkKind`]) so benchmarks can compare link kinds with
//!   everything else equal.
//! * Between processes, a [`MemfdLink`] is an SPSC ring with rtrb's protocol in a `memfd_create`
//!   mapping: the parent creates it and hands its fd to a child, each side opens its half as a plain
//!   [`Tx`] or [`Rx`] ([`memfd_tx`], [`memfd_rx`]), for payloads that are [`Plain`] data
//!   ([`ProcessLinkKind`]; `docs/links.md`, "Between processes").
//! * The second process link is [iceoryx2](https://docs.rs/iceoryx2), behind the cargo feature
//!   `iceoryx2` (off by default: it allocates once per send, its hop costs about 4x the memfd ring's,
//!   and it brings about 50 crates; `docs/links.md`, "iceoryx2"): an `Iceoryx2Link` is a
//!   publish-subscribe service of a run (`Iceoryx2Run`) with safe overflow off, each side opens its
//!   half by name (`iceoryx2_tx`, `iceoryx2_rx`) as the same [`Tx`] and [`Rx`]; `remove_dead_runs`
//!   removes what a killed run left. Without the feature, [`LinkKind::Iceoryx2`] and
//!   [`ProcessLinkKind::Iceoryx2`] are still named (parsed, serialised), but [`try_link`] refuses to
//!   build one with [`LinkError::Iceoryx2NotBuilt`].
//!
//! ```
//! use deltaloop_channels::{link, LinkKind, LinkReport};
//!
//! let (mut tx, mut rx) = link::<[i64; 3]>(LinkKind::Rtrb, 4, "plant->encoder");
//! let seq = tx.send_payload([1, 2, 3], 1_000, 1_050).unwrap(); // sample at 1 us, sent at 1.05 us
//! assert_eq!(seq, 0);
//! let frame = rx.try_recv().unwrap();
//! rx.record(&frame, 1_300); // received at 1.3 us: hop latency 250 ns
//! let report = LinkReport::new(&tx.stats(), rx.stats());
//! assert_eq!((report.sent, report.received, report.lost), (1, 1, 0));
//! assert_eq!(report.hop_max_ns, 250);
//! ```
#![deny(missing_docs)]
#![warn(clippy::undocumented_unsafe_blocks)]

mod frame;
mod hosts;
#[cfg(feature = "iceoryx2")]
mod iceoryx;
mod kind;
mod link;
mod memfd;
pub mod netdelay;
pub mod offset;
pub mod pingpong;
mod plain;
mod process;
mod ring;
mod stats;
mod udp;
mod wire;

/// The `rtrb` crate itself, re-exported so benchmarks can compare a link with the bare ring at the
/// exact same version.
pub use rtrb;

pub use frame::Frame;
pub use hosts::{udp_rx, udp_rx_delayed, udp_tx};
#[cfg(feature = "iceoryx2")]
pub use iceoryx::{iceoryx2_base_dir, remove_dead_runs, Iceoryx2Error, Iceoryx2Link, Iceoryx2Run};
pub use kind::{LinkKind, ParseLinkKindError, ParseProcessLinkKindError, ProcessLinkKind};
pub use link::{link, try_link, LinkError, RecvError, Rx, SendError, Tx, MAX_CAPACITY};
pub use memfd::{
    inherit_fd, HalfState, MemfdError, MemfdLink, Side, MEMFD_LAYOUT_VERSION, MEMFD_MAGIC,
    MEMFD_MAX_ALIGN,
};
pub use pingpong::{pingpong_one_way_ns, PingPong, PingPongError};
pub use plain::Plain;
#[cfg(feature = "iceoryx2")]
pub use process::{iceoryx2_rx, iceoryx2_tx};
pub use process::{memfd_rx, memfd_tx};
pub use stats::{
    LinkReport, RxStats, SeqTracker, TxStats, HOP_HIST_HIGH_NS, HOP_HIST_LOW_NS, HOP_HIST_SIGFIG,
    SEQ_WINDOW,
};
pub use udp::{
    NetClock, UdpError, UdpRxStats, UdpTxStats, UDP_HEADER_BYTES, UDP_MAX_PAYLOAD_BYTES,
    UDP_RCVBUF_OVERHEAD_BYTES, UDP_WIRE_VERSION,
};
pub use wire::Wire;
