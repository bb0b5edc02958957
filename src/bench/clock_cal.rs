//! The clock against the TSC (issue 9, section 4), for the machine block of `bench min-ts` and `budget`:
//! what one `Instant::now` costs, what a TSC read costs (bare `rdtsc` and `lfence; rdtsc`), the runtime's
//! verdict on the TSC (`crate::runtime::time::tsc::check`: invariant, the rate, the cores' agreement) and the
//! timebase the loops of this process use.

use std::time::Instant;

use serde::Serialize;

use crate::runtime::time::clock::Timebase;
use crate::runtime::time::tsc::{self, TscCheck};

/// The calibration.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClockCalibration {
    /// One `Instant::now()` (`clock_gettime(CLOCK_MONOTONIC)` through the vDSO), mean of 10^6, ns.
    pub instant_read_ns: f64,
    /// One bare `rdtsc`, mean of 10^6, ns (NaN off x86_64).
    pub rdtsc_read_ns: f64,
    /// One `lfence; rdtsc` (ordered after the loads before it: the loop's read), mean of 10^6, ns.
    pub lfence_rdtsc_read_ns: f64,
    /// Whether the TSC can be the loop's clock, and what the check found.
    pub tsc: TscCheck,
    /// The timebase the loops of this process release, stamp and sleep on (`--clock`).
    pub timebase: Timebase,
}

/// Measures the read costs (10^6 reads of each) and gives the process's TSC verdict and timebase.
pub fn calibrate() -> ClockCalibration {
    const N: u32 = 1_000_000;
    let t0 = Instant::now();
    let mut last = t0;
    for _ in 0..N {
        last = std::hint::black_box(Instant::now());
    }
    let instant_read_ns = (last - t0).as_nanos() as f64 / f64::from(N);
    let check = tsc::check().clone();
    let per_read = |f: fn() -> u64| {
        let s = f();
        let mut e = s;
        for _ in 0..N {
            e = std::hint::black_box(f());
        }
        e.wrapping_sub(s) as f64 / f64::from(N) / check.ticks_per_ns
    };
    let (rdtsc_read_ns, lfence_rdtsc_read_ns) = if cfg!(target_arch = "x86_64") {
        (per_read(tsc::read_unordered), per_read(tsc::read))
    } else {
        (f64::NAN, f64::NAN)
    };
    ClockCalibration {
        instant_read_ns,
        rdtsc_read_ns,
        lfence_rdtsc_read_ns,
        tsc: check,
        timebase: crate::runtime::time::clock::timebase(),
    }
}

impl ClockCalibration {
    /// One line for the machine block.
    pub fn line(&self) -> String {
        format!(
            "clock: Instant::now {:.1} ns, rdtsc {:.1} ns, lfence+rdtsc {:.1} ns; TSC {} ({:.4} ticks/ns within {:.2} ppm); the loops' timebase: {}",
            self.instant_read_ns,
            self.rdtsc_read_ns,
            self.lfence_rdtsc_read_ns,
            self.tsc.why,
            self.tsc.ticks_per_ns,
            self.tsc.rate_error_bound_ppm,
            self.timebase
        )
    }
}
