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

use crate::runtime::time::clock::Clock;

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

/// A wait mode's name that is none of them.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("wait '{}' is not one of: spin sleep hybrid", deltaloop_number::cut(.name))]
pub struct ParseWaitModeError {
    /// The name given.
    pub name: String,
}

impl FromStr for WaitMode {
    type Err = ParseWaitModeError;
    fn from_str(s: &str) -> Result<Self, ParseWaitModeError> {
        match s {
            "spin" => Ok(WaitMode::Spin),
            "sleep" => Ok(WaitMode::Sleep),
            "hybrid" => Ok(WaitMode::Hybrid),
            other => Err(ParseWaitModeError {
                name: other.to_string(),
            }),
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

    /// The instant a wait for `t_ns` sleeps to before it spins the rest: `t_ns` itself for `sleep`,
    /// `margin` before it for `hybrid`, none for `spin` (and none for a hybrid margin longer than the
    /// clock's reading of `t_ns`). Workers that have work to do while they wait (the plant, latching the
    /// D/A values as they come) and chained boards waiting for their input sleep to it too.
    #[inline]
    pub fn wake_ns(&self, t_ns: u64) -> Option<u64> {
        match *self {
            Wait::Spin => None,
            Wait::Sleep => Some(t_ns),
            Wait::Hybrid { margin_ns } => t_ns.checked_sub(margin_ns),
        }
    }

    /// Sleeps to [`Wait::wake_ns`]`(t_ns)` if that is still ahead; returns whether it slept. For `spin`
    /// it reads no clock and makes no system call.
    #[inline]
    pub fn sleep_before(&self, clock: &Clock, t_ns: u64) -> bool {
        match self.wake_ns(t_ns) {
            Some(wake) if clock.now_ns() < wake => {
                sleep_until(clock, wake);
                true
            }
            _ => false,
        }
    }

    /// Waits until `t_ns` of `clock`; returns the instant it saw.
    #[inline]
    pub fn until(&self, clock: &Clock, t_ns: u64) -> u64 {
        self.sleep_before(clock, t_ns);
        clock.spin_until(t_ns)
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

/// The hybrid margin for a loop of period `period_ns` whose workers run at SCHED_FIFO `fifo` (or under the
/// normal scheduler): [`measure_margin_ns`] at p99 on a probe thread scheduled as the workers will be
/// (a SCHED_FIFO thread wakes from a sleep several times sooner than a normal one; a margin measured on
/// the wrong policy would be wrong by as much), with sleeps one period apart, as the workers' are, for
/// about 50 ms (100 to 2000 sleeps). Where the probe thread's SCHED_FIFO is refused, the workers' will be
/// too, and the probe measures the normal scheduler, as they will run.
pub fn measure_margin_for_ns(period_ns: u64, fifo: Option<i32>) -> u64 {
    let period_ns = period_ns.max(1);
    let samples = (50_000_000 / period_ns).clamp(100, 2_000) as usize;
    std::thread::scope(|s| {
        s.spawn(|| {
            if let Some(p) = fifo {
                // refused: the workers' request will be refused as well, and this measures their policy
                let _ = crate::runtime::host::harden::set_fifo_current(p);
            }
            measure_margin_ns(samples, period_ns, 0.99)
        })
        .join()
        .unwrap_or(u64::MAX / 2)
    })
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

impl Wait {
    /// Whether a worker waiting so at period `ts_ns` cannot be counted on to sleep in most periods:
    /// `spin`, or `hybrid` whose margin is more than half the period. A hybrid wait sleeps only when the
    /// time left before the release is more than its margin, so with a margin of 16.3 us at 20 us a
    /// worker busy more than 3.7 us a period never sleeps (measured: the soak's workers slept in 16-20 %
    /// of the periods, and the RT throttling paused them for 51 ms); under half the period, a worker
    /// whose work is under half its period (what the recovery bound assumes) sleeps every period.
    pub fn never_sleeps(&self, ts_ns: u64) -> bool {
        match *self {
            Wait::Spin => true,
            Wait::Sleep => false,
            Wait::Hybrid { margin_ns } => margin_ns > ts_ns / 2,
        }
    }
}

/// Why a worker that waits as `wait` at period `ts_ns` must not ask for SCHED_FIFO under a starvation
/// guard that leaves SCHED_FIFO threads `rt_share` of each `rt_period_us` (the kernel's RT throttling,
/// `host::facts::rt_throttling`), if it must not: a SCHED_FIFO worker that never sleeps
/// holds its core for the whole share and is then paused for the rest of the throttling period (50 ms
/// of each second here: a 50 ms stall, which trips the following error of the main job at 20 us). The
/// worker then runs under the normal scheduler (SCHED_OTHER); the reason returned says why
/// ([`fifo_fallback_warning`] words it for the run). `None` when the wait sleeps every period, or when
/// nothing throttles (`rt_share` 1, or unknown: nothing to avoid).
pub fn fifo_would_be_throttled(
    wait: &Wait,
    ts_ns: u64,
    rt_share: Option<f64>,
    rt_period_us: u64,
) -> Option<String> {
    let share = rt_share.filter(|&s| s < 1.0)?;
    if !wait.never_sleeps(ts_ns) {
        return None;
    }
    let why = match *wait {
        Wait::Hybrid { margin_ns } => format!(
            "the hybrid wait's margin ({:.1} us) is more than half of Ts ({:.1} us): a worker sleeps only in \
             the periods whose work is shorter than Ts less the margin",
            margin_ns as f64 * 1e-3,
            ts_s_us(ts_ns)
        ),
        _ => format!(
            "the {wait} wait never sleeps (Ts {:.1} us)",
            ts_s_us(ts_ns)
        ),
    };
    let period_ms = rt_period_us as f64 * 1e-3;
    Some(format!(
        "{why}, and the kernel's RT throttling (SCHED_FIFO threads get {:.0} % of each {period_ms:.0} ms) \
         would pause a worker spinning at SCHED_FIFO for {:.0} ms of every {period_ms:.0} ms",
        share * 100.0,
        (1.0 - share) * period_ms
    ))
}

/// The warning a run prints before it starts when its workers' SCHED_FIFO `priority` is not asked
/// ([`fifo_would_be_throttled`] gave `why`).
pub fn fifo_fallback_warning(priority: i32, why: &str) -> String {
    format!(
        "SCHED_FIFO {priority} not asked, the workers run under SCHED_OTHER: {why} (a --wait-margin-us \
         of at most half of Ts, or a longer --ts, keeps SCHED_FIFO)"
    )
}

fn ts_s_us(ts_ns: u64) -> f64 {
    ts_ns as f64 * 1e-3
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

    /// Where each mode sleeps to before it spins: nowhere (spin), the instant (sleep), the margin before it
    /// (hybrid), nowhere when the margin reaches back past the clock's zero.
    #[test]
    fn each_mode_sleeps_to_its_own_wake_point() {
        assert_eq!(Wait::Spin.wake_ns(1_000_000), None);
        assert_eq!(Wait::Sleep.wake_ns(1_000_000), Some(1_000_000));
        let h = Wait::Hybrid { margin_ns: 30_000 };
        assert_eq!(h.wake_ns(1_000_000), Some(970_000));
        assert_eq!(h.wake_ns(20_000), None);
        // an instant already past: no sleep, and spin never sleeps
        let clock = Clock::start();
        assert!(!Wait::Sleep.sleep_before(&clock, 0));
        assert!(!Wait::Spin.sleep_before(&clock, clock.now_ns() + 1_000_000));
        assert!(Wait::Sleep.sleep_before(&clock, clock.now_ns() + 200_000));
    }

    /// SCHED_FIFO is not asked for a worker that cannot be counted on to sleep under a throttling guard: a
    /// spin, a hybrid margin over half the period (the 36.7 us and today's 16.3 us at Ts = 20 us);
    /// it is asked when the wait sleeps every period, or when nothing throttles.
    #[test]
    fn fifo_is_not_asked_where_the_wait_never_sleeps_under_the_throttle() {
        let h = |m| Wait::Hybrid { margin_ns: m };
        let why = fifo_would_be_throttled(&h(36_700), 20_000, Some(0.95), 1_000_000).unwrap();
        assert!(
            why.contains("margin (36.7 us) is more than half of Ts (20.0 us)")
                && why.contains("50 ms of every 1000 ms"),
            "{why}"
        );
        let w = fifo_fallback_warning(50, &why);
        assert!(
            w.starts_with("SCHED_FIFO 50 not asked") && w.contains("SCHED_OTHER"),
            "{w}"
        );
        assert!(
            fifo_would_be_throttled(&Wait::Spin, 50_000, Some(0.95), 1_000_000)
                .unwrap()
                .contains("spin wait never sleeps")
        );
        // the soak's 16.3 us at 20 us: its workers slept in 16-20 % of the periods and were throttled
        assert!(fifo_would_be_throttled(&h(16_300), 20_000, Some(0.95), 1_000_000).is_some());
        assert_eq!(
            fifo_would_be_throttled(&h(13_900), 50_000, Some(0.95), 1_000_000),
            None
        );
        assert_eq!(
            fifo_would_be_throttled(&Wait::Sleep, 20_000, Some(0.95), 1_000_000),
            None
        );
        assert_eq!(
            fifo_would_be_throttled(&Wait::Spin, 20_000, Some(1.0), 1_000_000),
            None
        );
        assert_eq!(
            fifo_would_be_throttled(&Wait::Spin, 20_000, None, 1_000_000),
            None
        );
        assert!(h(10_001).never_sleeps(20_000) && !h(10_000).never_sleeps(20_000));
    }

    #[test]
    fn names_parse_and_refuse() {
        assert_eq!("hybrid".parse::<WaitMode>().unwrap(), WaitMode::Hybrid);
        let e = "nap".parse::<WaitMode>().unwrap_err().to_string();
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
