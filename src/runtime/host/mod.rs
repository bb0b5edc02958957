//! The host under the loop: the cores this process may use, what the kernel does to a real-time thread
//! (read, never changed), the optional hardening, and the kernel's per-CPU counters around a run.
//!
//! - [`cores`]: the allowed cores, read once per process;
//! - `facts`: the kernel's guards on real-time threads (throttling, timer slack...);
//! - `harden`: `mlockall` and `SCHED_FIFO`;
//! - `procstat`: `/proc/interrupts`, `/proc/softirqs`, `/proc/stat` and thread counters, before and after.

pub mod cores;
pub(crate) mod facts;
pub(crate) mod harden;
pub(crate) mod procstat;
