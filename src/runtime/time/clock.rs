//! The runtime's monotonic clock and spinning waits. Only the runtime reads clocks; nodes and links get
//! instants passed in.
//!
//! One timebase per process, chosen once ([`select`], the `--clock` flag): the TSC where it is sound (see
//! `crate::runtime::time::tsc`), else `Instant` (`CLOCK_MONOTONIC` through the vDSO). Every clock of the process then
//! releases, stamps and (through [`Clock::monotonic_ns`]) sleeps on it.

use std::fmt;
use std::sync::OnceLock;
use std::time::Instant;

use crate::runtime::time::tsc;

/// Which clock the user asks for (`--clock`).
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
pub enum ClockSource {
    /// The TSC if it is sound on this machine's cores, else `Instant`.
    #[default]
    Auto,
    /// The TSC; refused where it is not sound.
    Tsc,
    /// `Instant` (`clock_gettime(CLOCK_MONOTONIC)` through the vDSO).
    Instant,
}

/// The timebase in use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Timebase {
    /// `lfence; rdtsc`, scaled to ns.
    Tsc,
    /// `Instant::now()`.
    Instant,
}

impl fmt::Display for Timebase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            Timebase::Tsc => "tsc",
            Timebase::Instant => "instant",
        })
    }
}

/// `--clock tsc` where the TSC is not sound.
#[derive(Debug, thiserror::Error)]
#[error(
    "--clock tsc: the TSC cannot be the loop's clock here: {why} (use --clock auto or instant)"
)]
pub struct ClockError {
    /// What the check found.
    pub why: String,
}

static TIMEBASE: OnceLock<Timebase> = OnceLock::new();

/// Chooses the process's timebase; the first choice stands (a later call returns it). With `auto` and on the
/// first [`Clock::start`] without a choice, the TSC is checked (once per process: some 10-40 ms).
///
/// # Errors
/// `tsc` asked for where it is not sound.
pub fn select(source: ClockSource) -> Result<Timebase, ClockError> {
    let chosen = match source {
        ClockSource::Instant => Timebase::Instant,
        ClockSource::Auto => auto(),
        ClockSource::Tsc => {
            let c = tsc::check();
            if !c.sound {
                return Err(ClockError { why: c.why.clone() });
            }
            Timebase::Tsc
        }
    };
    Ok(*TIMEBASE.get_or_init(|| chosen))
}

/// The timebase chosen so far, if any (no check is run).
pub fn chosen() -> Option<Timebase> {
    TIMEBASE.get().copied()
}

/// The process's timebase (the automatic choice if none was made).
pub fn timebase() -> Timebase {
    *TIMEBASE.get_or_init(auto)
}

fn auto() -> Timebase {
    if tsc::check().sound {
        Timebase::Tsc
    } else {
        Timebase::Instant
    }
}

/// TSC ticks to ns: `ns = (ticks - origin) * mult / 2^32`.
#[derive(Debug, Clone, Copy)]
struct TscScale {
    origin: u64,
    mult: u64,
}

impl TscScale {
    #[inline]
    fn ns(&self, ticks: u64) -> u64 {
        ((u128::from(ticks.wrapping_sub(self.origin)) * u128::from(self.mult)) >> 32) as u64
    }
}

/// A monotonic clock in integer nanoseconds since its origin, on the process's timebase.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    origin: Instant,
    /// `CLOCK_MONOTONIC` at the origin, ns (read right after it: off by the tens of ns between the two
    /// reads, which only the sleeping waits use, and they spin the rest).
    origin_mono_ns: u64,
    /// The TSC's scale, when it is the timebase.
    tsc: Option<TscScale>,
}

fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec the call fills.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Clock {
    /// A clock whose zero is now, on the process's timebase ([`timebase`]).
    pub fn start() -> Clock {
        Clock::on(timebase())
    }

    /// A clock whose zero is now, on `timebase`. The TSC's scale is the process's calibration; where the
    /// TSC is not sound (or has no rate) the clock is on `Instant` instead (see [`Clock::timebase`]).
    pub fn on(timebase: Timebase) -> Clock {
        let tsc = (timebase == Timebase::Tsc && tsc::check().sound).then(|| TscScale {
            origin: tsc::read(),
            mult: (4_294_967_296.0 / tsc::check().ticks_per_ns).round() as u64,
        });
        Clock {
            origin: Instant::now(),
            origin_mono_ns: monotonic_now_ns(),
            tsc,
        }
    }

    /// Its timebase.
    pub fn timebase(&self) -> Timebase {
        match self.tsc {
            Some(_) => Timebase::Tsc,
            None => Timebase::Instant,
        }
    }

    /// The `CLOCK_MONOTONIC` reading (ns) of this clock's instant `t_ns`, for absolute sleeps. On the TSC it
    /// is mapped from a fresh reading of both clocks, so that a calibration off by some parts per million
    /// does not add up over a long run (a sleep spins the rest anyway).
    #[inline]
    pub fn monotonic_ns(&self, t_ns: u64) -> u64 {
        match self.tsc {
            None => self.origin_mono_ns + t_ns,
            Some(_) => {
                let mono = monotonic_now_ns();
                let now = self.now_ns();
                if t_ns >= now {
                    mono + (t_ns - now)
                } else {
                    mono.saturating_sub(now - t_ns)
                }
            }
        }
    }

    /// Nanoseconds since the origin.
    #[inline]
    pub fn now_ns(&self) -> u64 {
        match self.tsc {
            Some(s) => s.ns(tsc::read()),
            None => self.origin.elapsed().as_nanos() as u64,
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The TSC clock (where sound) and the `Instant` clock, started together and read together, agree on
    /// the time elapsed over 30 ms within 0.1 % (the calibration's error is parts per million): the scale
    /// is right, and both count from their start.
    #[test]
    fn the_tsc_clock_and_the_instant_clock_agree() {
        if !tsc::check().sound {
            eprintln!("TSC not sound here: {}", tsc::check().why);
            return;
        }
        let (a, b) = (Clock::on(Timebase::Tsc), Clock::on(Timebase::Instant));
        assert_eq!(
            (a.timebase(), b.timebase()),
            (Timebase::Tsc, Timebase::Instant)
        );
        let (a0, b0) = (a.now_ns(), b.now_ns());
        assert!(a0 < 10_000_000 && b0 < 10_000_000, "{a0} {b0}");
        std::thread::sleep(std::time::Duration::from_millis(30));
        let (a1, b1) = (a.now_ns(), b.now_ns());
        let (da, db) = ((a1 - a0) as f64, (b1 - b0) as f64);
        assert!(db >= 30e6, "{db}");
        assert!((da / db - 1.0).abs() < 1e-3, "tsc {da} ns, instant {db} ns");
    }

    /// On either timebase, the monotonic instant of `now + d` is `CLOCK_MONOTONIC` now plus `d` (within
    /// the reads between), so that an absolute sleep to it ends at `now + d` of the clock.
    #[test]
    fn monotonic_instants_map_on_both_timebases() {
        for tb in [Timebase::Instant, Timebase::Tsc] {
            if tb == Timebase::Tsc && !tsc::check().sound {
                continue;
            }
            let c = Clock::on(tb);
            std::thread::sleep(std::time::Duration::from_millis(2));
            let t = c.now_ns() + 5_000_000;
            let mapped = c.monotonic_ns(t);
            let expect = monotonic_now_ns() + 5_000_000;
            let off = mapped as i64 - expect as i64;
            assert!(off.abs() < 1_000_000, "{tb}: {off} ns");
            // an instant already past maps into the past
            assert!(c.monotonic_ns(0) < monotonic_now_ns(), "{tb}");
        }
    }

    /// The scale is exact for whole ticks: 2^32 / rate ns per tick.
    #[test]
    fn the_tsc_scale_converts_ticks_to_ns() {
        let s = TscScale {
            origin: 1_000,
            mult: (4_294_967_296.0f64 / 2.5).round() as u64,
        };
        assert_eq!(s.ns(1_000), 0);
        assert_eq!(s.ns(1_000 + 2_500_000_000), 999_999_999);
        // wrapping past u64::MAX keeps counting forward
        let w = TscScale {
            origin: u64::MAX - 9,
            mult: 1 << 32,
        };
        assert_eq!(w.ns(10), 20);
    }
}
