//! A sampling interval on the loop's time base and a D/A latch inside it: what the plant's schedule of
//! integration pieces ([`super::schedule`]) and the plant itself ([`super::plant`]) both speak of.

/// One sampling interval: `periods` periods of `period_ns` from `start_ns` (ns, in the loop's time base).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Interval {
    /// Its start (the sampling instant it follows), ns.
    pub start_ns: u64,
    /// How many sampling periods it spans (1, or more after skipped periods).
    pub periods: u64,
    /// The sampling period, ns.
    pub period_ns: u64,
}

impl Interval {
    /// The interval of one period `period_ns` from `start_ns`.
    pub fn one(start_ns: u64, period_ns: u64) -> Interval {
        Interval {
            start_ns,
            periods: 1,
            period_ns,
        }
    }

    /// Its length, ns.
    pub fn span_ns(&self) -> u64 {
        self.periods.saturating_mul(self.period_ns)
    }

    /// Its end (the next sampling instant), ns.
    pub fn end_ns(&self) -> u64 {
        self.start_ns.saturating_add(self.span_ns())
    }
}

/// A D/A value reaching the amplifiers: its codes and the instant they are latched (ns, same time base as
/// the [`Interval`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Latch {
    /// The instant of the latch, ns.
    pub at_ns: u64,
    /// The D/A codes (saturated by the D/A model when applied).
    pub codes: [i32; 3],
}
