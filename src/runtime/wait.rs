//! How a released worker waits for its release instant (`--wait spin|sleep|hybrid`):
//!
//! * `spin`: read the clock until the instant (no system call; the core stays busy, the lowest lateness);
//! * `sleep`: one absolute `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to the instant (the core is
//!   free meanwhile; the wake-up is late by the kernel's timer and scheduling latency), then a spin for the
//!   few ns the clock conversion can leave;
//! * `hybrid`: sleep to `margin` before the instant, spin the rest; with the margin above the wake-up
//!   latency the release is as punctual as a spin, and the core is free for all but the margin. When the
//!   margin is not below the time left the wait only spins (at 50 us periods on a VM whose sleeps are late
//!   by more than 50 us at p99, hybrid mostly spins).
//!
//! The system call is the wait itself, outside the period's work; nothing here allocates.

use std::fmt;
use std::str::FromStr;

use super::clock::Clock;

/// How to wait for a release.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Spin on the clock.
    Spin,
    /// Absolute `clock_nanosleep` to the instant.
    Sleep,
    /// Sleep to `margin_ns` before the instant, spin the rest.
    Hybrid {
        /// How long before the instant the sleep ends, ns.
        margin_ns: u64,
    },
}

/// The wait mode as the command line names it (the hybrid margin is chosen apart).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitMode {
    /// Spin (the default).
    #[default]
    Spin,
    /// Sleep.
    Sleep,
    /// Sleep, then spin the margin.
    Hybrid,
}

impl fmt::Display for WaitMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            WaitMode::Spin => "spin",
            WaitMode::Sleep => "sleep",
            WaitMode::Hybrid => "hybrid",
        })
    }
}

impl FromStr for WaitMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "spin" => Ok(WaitMode::Spin),
            "sleep" => Ok(WaitMode::Sleep),
            "hybrid" => Ok(WaitMode::Hybrid),
            other => Err(format!("wait '{other}' is not one of: spin sleep hybrid")),
        }
    }
}

impl fmt::Display for Wait {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Wait::Spin => f.write_str("spin"),
            Wait::Sleep => f.write_str("sleep"),
            Wait::Hybrid { margin_ns } => {
                write!(f, "hybrid (margin {:.1} us)", *margin_ns as f64 * 1e-3)
            }
        }
    }
}

impl Wait {
    /// The mode's name.
    pub fn mode(&self) -> WaitMode {
        match self {
            Wait::Spin => WaitMode::Spin,
            Wait::Sleep => WaitMode::Sleep,
            Wait::Hybrid { .. } => WaitMode::Hybrid,
        }
    }

    /// Waits until `t_ns` of `clock`; returns the instant it saw.
    #[inline]
    pub fn until(&self, clock: &Clock, t_ns: u64) -> u64 {
        match *self {
            Wait::Spin => clock.spin_until(t_ns),
            Wait::Sleep => {
                sleep_until(clock, t_ns);
                clock.spin_until(t_ns)
            }
            Wait::Hybrid { margin_ns } => {
                if let Some(wake) = t_ns.checked_sub(margin_ns) {
                    if clock.now_ns() < wake {
                        sleep_until(clock, wake);
                    }
                }
                clock.spin_until(t_ns)
            }
        }
    }
}

/// One absolute `clock_nanosleep(CLOCK_MONOTONIC)` to `t_ns` of `clock` (retried on EINTR).
#[inline]
pub fn sleep_until(clock: &Clock, t_ns: u64) {
    let abs = clock.monotonic_ns(t_ns);
    let ts = libc::timespec {
        tv_sec: (abs / 1_000_000_000) as libc::time_t,
        tv_nsec: (abs % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec that outlives the call; the remaining-time pointer may be null
        // with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// The hybrid margin measured on this thread: the wake-up lateness of `samples` absolute sleeps of
/// `period_ns` each, at quantile `q` (e.g. 0.99), plus 5 us; at least 10 us. Takes `samples * period_ns`.
pub fn measure_margin_ns(samples: usize, period_ns: u64, q: f64) -> u64 {
    let lat = wakeup_latencies(Wait::Sleep, samples, period_ns);
    quantile(&lat, q).saturating_add(5_000).max(10_000)
}

/// Wake-up lateness of `samples` waits of mode `wait` to absolute instants on a `period_ns` grid, ns
/// (cyclictest style: the lateness of each wake-up against its instant; after a wake-up later than the
/// next instant, the instants already past are skipped, so one stall is counted once).
pub fn wakeup_latencies(wait: Wait, samples: usize, period_ns: u64) -> Vec<u64> {
    let clock = Clock::start();
    let period_ns = period_ns.max(1);
    let mut out = Vec::with_capacity(samples);
    let mut t = clock.now_ns() + period_ns;
    for _ in 0..samples {
        let seen = wait.until_no_spin(&clock, t);
        out.push(seen.saturating_sub(t));
        t += period_ns;
        let now = clock.now_ns();
        if now >= t {
            t += (now - t) / period_ns * period_ns + period_ns;
        }
    }
    out
}

impl Wait {
    /// As [`Wait::until`], but `sleep` returns the instant it woke at, without spinning the conversion's
    /// few ns (for the wake-up histogram: the latency of the sleep itself).
    fn until_no_spin(&self, clock: &Clock, t_ns: u64) -> u64 {
        match self {
            Wait::Sleep => {
                sleep_until(clock, t_ns);
                clock.now_ns()
            }
            _ => self.until(clock, t_ns),
        }
    }
}

/// The value at quantile `q` of `v` (sorted copy), 0 for none.
pub fn quantile(v: &[u64], q: f64) -> u64 {
    if v.is_empty() {
        return 0;
    }
    let mut s = v.to_vec();
    s.sort_unstable();
    let i = ((s.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    s[i]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every mode returns at or after its instant (never early), and the sleep's conversion to
    /// CLOCK_MONOTONIC lands it within the clock's reach of the instant.
    #[test]
    fn every_mode_wakes_at_or_after_its_instant() {
        let clock = Clock::start();
        for w in [Wait::Spin, Wait::Sleep, Wait::Hybrid { margin_ns: 200_000 }] {
            for i in 1..=5u64 {
                let t = clock.now_ns() + i * 300_000;
                let seen = w.until(&clock, t);
                assert!(seen >= t, "{w}: woke at {seen} before {t}");
            }
        }
        // a sleep to an instant already past returns at once
        let now = clock.now_ns();
        assert!(Wait::Sleep.until(&clock, now) >= now);
    }

    #[test]
    fn names_parse_and_refuse() {
        assert_eq!("hybrid".parse::<WaitMode>().unwrap(), WaitMode::Hybrid);
        let e = "nap".parse::<WaitMode>().unwrap_err();
        assert!(
            e.contains("'nap'") && e.contains("spin sleep hybrid"),
            "{e}"
        );
    }

    #[test]
    fn quantile_of_known_values() {
        let v: Vec<u64> = (1..=101).collect();
        assert_eq!(quantile(&v, 0.5), 51);
        assert_eq!(quantile(&v, 1.0), 101);
        assert_eq!(quantile(&[], 0.5), 0);
    }
}
