//! `run --record FILE`: what real time decided, taken at the stages' boundaries and streamed to disk.
//!
//! In the loop each stage pushes small [`Ev`] values into its own preallocated ring ([`Tap`]): no
//! allocation, no lock, no system call (a full ring in real time loses the event and counts it; in
//! lockstep, virtual time, the stage waits for room instead). A recorder thread (normal priority, not
//! pinned; [`Recorder`]) drains the rings, delta-encodes the events (LEB128 varints, zigzag for signed
//! differences), and writes them through gzip (`flate2`, pure Rust) to the file, so memory stays flat in
//! the run length.
//!
//! The file: `MAGIC`, the format version (u32 LE), the header's length (u32 LE) and the header as JSON
//! ([`Header`]: deltaloop version, the effective scenario as TOML, the `run` flags, Ts, cycles, policy,
//! placement, mode); then one gzip member holding blocks `[source u8][events varint][bytes varint][bytes]`
//! and, last, `[0xFF][bytes varint][trailer JSON]` ([`Trailer`]: events per source, events lost, the
//! CRC-32 of the block bytes, what the recorded run reported). [`Reader`] reads it back with every size
//! bounded, and refuses a file of another format or deltaloop version, a truncated or corrupt one, and an
//! incomplete record.

//!
//! By job: [`format`](mod@format) (the file's constants, header and trailer), `codec` (the varints and each source's
//! delta coding), [`recorder`] (the rings drained into the file), [`reader`] (the file read back, every
//! size bounded), [`error`] (what can go wrong, typed).

pub mod error;
pub mod format;
pub mod reader;
pub mod recorder;

mod codec;

pub use crate::runtime::stage::tap::{taps, Drain, Ev, Sent, Tap, RING_EVENTS, SOURCES};
pub use error::{RecordError, Result};
pub use format::{
    Header, Outcome, Trailer, FORMAT_VERSION, MAGIC, MAX_BLOCK_BYTES, MAX_BUFFERED_EVENTS,
    MAX_HEADER_BYTES,
};
pub use reader::Reader;
pub use recorder::Recorder;
