//! The runtime's monotonic clock and spinning waits. Only the runtime reads clocks; nodes and links get
//! instants passed in.

use std::time::Instant;

/// A monotonic clock in integer nanoseconds since its origin (`std::time::Instant`, i.e.
/// `CLOCK_MONOTONIC`, read through the vDSO on Linux: no system call).
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    origin: Instant,
}

impl Clock {
    /// A clock whose zero is now.
    pub fn start() -> Clock {
        Clock {
            origin: Instant::now(),
        }
    }

    /// Nanoseconds since the origin.
    #[inline]
    pub fn now_ns(&self) -> u64 {
        self.origin.elapsed().as_nanos() as u64
    }

    /// Spins (no sleep, no system call) until `t_ns`; returns the instant it saw.
    #[inline]
    pub fn spin_until(&self, t_ns: u64) -> u64 {
        loop {
            let now = self.now_ns();
            if now >= t_ns {
                return now;
            }
            std::hint::spin_loop();
        }
    }
}
