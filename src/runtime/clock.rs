//! The runtime's monotonic clock and spinning waits. Only the runtime reads clocks; nodes and links get
//! instants passed in.

use std::time::Instant;

/// A monotonic clock in integer nanoseconds since its origin (`std::time::Instant`, i.e.
/// `CLOCK_MONOTONIC`, read through the vDSO on Linux: no system call).
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    origin: Instant,
    /// `CLOCK_MONOTONIC` at the origin, ns (read right after it: off by the tens of ns between the two
    /// reads, which only the sleeping waits use, and they spin the rest).
    origin_mono_ns: u64,
}

impl Clock {
    /// A clock whose zero is now.
    pub fn start() -> Clock {
        let origin = Instant::now();
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid timespec the call fills.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        Clock {
            origin,
            origin_mono_ns: ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64,
        }
    }

    /// The `CLOCK_MONOTONIC` reading (ns) of this clock's instant `t_ns`, for absolute sleeps.
    #[inline]
    pub fn monotonic_ns(&self, t_ns: u64) -> u64 {
        self.origin_mono_ns + t_ns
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
