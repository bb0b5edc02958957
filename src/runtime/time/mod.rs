//! Time in a run: the clock and its timebase, the time-stamp counter, how a released worker waits, and what
//! every stage knows about time (mode, policy, period, clock).
//!
//! - [`clock`]: the monotonic clock the runtime reads (the TSC or `CLOCK_MONOTONIC`);
//! - `tsc`: reading the TSC and deciding once per process whether it can be the clock;
//! - [`wait`]: `--wait spin|sleep|hybrid`;
//! - `timing`: the rules of a period in each mode and policy.

pub mod clock;
pub(crate) mod timing;
pub(crate) mod tsc;
pub mod wait;
