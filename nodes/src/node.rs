//! The one small interface every board implements.

/// The instant a node is stepped at, passed in by the runtime (nothing below the runtime reads a clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tick {
    /// Period index `k` (the sample this step belongs to).
    pub period: u64,
    /// Sample instant of the data being processed, ns since the start of the run (virtual time in
    /// lockstep, the monotonic clock's release instant in real time).
    pub sample_ns: u64,
}

/// A board of the loop: a plain value that steps once per period on its input message.
///
/// `input` is `None` when no fresh message came this period (the runtime's deadline passed); the node then
/// decides what holding means for it (the D/A board holds its output and counts towards its watchdog).
/// `step` must not allocate, lock, make system calls, log or panic on bad data: faults are counted in the
/// node and read after the run.
pub trait Node {
    /// The message it consumes each period.
    type In: Copy;
    /// The message it produces each period.
    type Out: Copy + Default;
    /// A short name for reports (`encoder`, `control`, `dac`).
    fn name(&self) -> &'static str;
    /// One period: consume `input` (if any) and write the output. Returns `true` when `out` holds a fresh
    /// output to send, `false` when the node has nothing new to say this period.
    fn step(&mut self, tick: Tick, input: Option<&Self::In>, out: &mut Self::Out) -> bool;
}
