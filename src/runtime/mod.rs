//! The runtime: places the nodes onto pinned workers, runs them in lockstep (virtual time) or real time
//! (chained or pipelined), and collects the metrics. See `docs/runtime.md`.
//!
//! Rooms, data flowing one way: each uses only the rooms after it in this list (and [`placement`], a leaf).
//! - at the top: [`process`] (a run whose workers are processes, `--isolation process`), [`run`] (one run
//!   of the loop), [`plain`] (the sequential reference loop), [`sequential`] (the one sequential loop: the
//!   plain loop, the studies' lockstep runs, the real-time baseline);
//! - [`capture`]: record, replay and recorded counts;
//! - `stage` (crate-private): the plant and board stages, their taps, the ring, the workers;
//! - [`account`]: histograms, causes, the ledger, the trace, the run's report;
//! - [`faults`]: injected faults;
//! - [`time`]: the clock, the TSC, waits, the rules of a period;
//! - [`host`]: the cores, the kernel's guards, hardening, per-CPU and per-thread counters.

pub mod account;
pub mod capture;
pub mod faults;
pub mod host;
pub mod placement;
pub mod plain;
pub mod process;
pub mod run;
pub mod sequential;
pub(crate) mod stage;
pub mod time;

use std::fmt;

pub use account::run_report::RunReport;
pub use placement::{NodeId, Placement, PlacementError};
pub use run::{run_loop, LoopSpec};
pub use stage::ring::Nodes;

/// How time passes.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Virtual time: each node waits for its input, whatever it takes; results are a pure function of the
    /// scenario, bit-identical under every placement.
    Lockstep,
    /// Wall-clock time: periods released at absolute instants of the monotonic clock; the workers wait for
    /// them as `--wait` says (spinning by default).
    Realtime,
}

/// Where the workers of a placement run: as threads of this process, or each in a process of its own.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Isolation {
    /// Every worker a thread of this process (one address space, one fate).
    #[default]
    Thread,
    /// Every worker a process of its own (this executable started again, `deltaloop __worker`), its links
    /// to the other workers shared-memory rings (`--process-link`); a sequential placement is one worker
    /// process.
    Process,
}

impl fmt::Display for Isolation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_name(self, f)
    }
}

/// How the boards share a period in real time.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Policy {
    /// Encoder -> control -> D/A inside one period; the D/A value must latch before the next sample.
    Chained,
    /// Each board works on what it received in the previous period (as the transputer boards did); each
    /// has a one-period deadline, and sample-to-latch latency is about three periods.
    Pipelined,
}

/// What a released worker does when it wakes up after the release of its next period has already passed
/// (the OS or the host took its core away).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Overrun {
    /// Run every late period, back to back, until it has caught up: nothing is skipped, and every period
    /// released during the stall misses its deadline.
    CatchUp,
    /// Skip to the period whose release passed last, as a hardware timer would: the plant integrates across
    /// the skipped periods in one interval, the skipped samples are counted as misses, and the loop is back
    /// on time at once.
    Skip,
}

/// The name each value has in files, reports and on the command line (`lockstep`, `catch-up`...), from
/// the one `clap::ValueEnum` derive (the serde names are the same).
fn write_name<T: clap::ValueEnum>(v: &T, f: &mut fmt::Formatter<'_>) -> fmt::Result {
    match v.to_possible_value() {
        Some(p) => f.pad(p.get_name()),
        None => Ok(()),
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_name(self, f)
    }
}

impl fmt::Display for Policy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_name(self, f)
    }
}

impl fmt::Display for Overrun {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_name(self, f)
    }
}
