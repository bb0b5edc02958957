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

impl Tick {
    /// The tick of period `period`, on the data of sample instant `sample_ns` (ns).
    pub fn new(period: u64, sample_ns: u64) -> Tick {
        Tick { period, sample_ns }
    }
}

/// A board of the loop: a plain value with an explicit lifecycle, as copper-rs's tasks have.
///
/// * [`start`](Node::start) once, with the first input the board receives, before it steps on it: the
///   moment its data starts flowing (the encoder board takes its counters' first reading as the origin of
///   its unwrapping there);
/// * [`step`](Node::step) once per period from then on;
/// * [`stop`](Node::stop) once after the last period: the output the board leaves behind (the D/A board
///   writes zero volts).
///
/// The runtime calls them in this order; `start` is never called twice, and `step` is called before `start`
/// only with no input (a board whose input has not come yet). `input` is `None` when no fresh message came
/// this period (the runtime's deadline passed); the node then decides what holding means for it (the D/A
/// board holds its output and counts towards its watchdog). `start` and `step` must not allocate, lock, make
/// system calls, log or panic on bad data: faults are counted in the node and read after the run.
pub trait Node {
    /// The message it consumes each period.
    type In: Copy;
    /// The message it produces each period.
    type Out: Copy + Default;
    /// Called once with the first input the board receives, before it is stepped on it. The default
    /// does nothing.
    fn start(&mut self, _first: &Self::In) {}
    /// One period: consume `input` (if any) and write the output. Returns `true` when `out` holds a fresh
    /// output to send, `false` when the node has nothing new to say this period.
    fn step(&mut self, tick: Tick, input: Option<&Self::In>, out: &mut Self::Out) -> bool;
    /// Called once after the last period: writes the output the board leaves behind into `out` and returns
    /// `true`, or returns `false` when it leaves nothing new (the default).
    fn stop(&mut self, _out: &mut Self::Out) -> bool {
        false
    }
}
