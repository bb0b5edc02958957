//! The message framing carried by every link.

/// One message on a link: a sequence number, two instants and a `Copy` payload.
///
/// Instants are integer nanoseconds of whatever clock the caller uses (the runtime's monotonic clock
/// in real-time mode, virtual time in lockstep mode); the crate never reads a clock itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Frame<T> {
    /// Sequence number, counting from 0 on each link; [`crate::Tx::send_payload`] assigns it.
    pub seq: u64,
    /// The sample instant this message belongs to (ns), e.g. when the encoder counts were latched.
    pub sample_ns: u64,
    /// The instant the frame was handed to the link (ns); hop latency is `now_ns - sent_ns`.
    pub sent_ns: u64,
    /// The payload (copied, never boxed).
    pub payload: T,
}

impl<T> Frame<T> {
    /// A frame with the given sequence number, sample instant (ns), send instant (ns) and payload.
    pub const fn new(seq: u64, sample_ns: u64, sent_ns: u64, payload: T) -> Self {
        Frame {
            seq,
            sample_ns,
            sent_ns,
            payload,
        }
    }
}
