//! The clock against the TSC (issue 9, section 4), on the cores the loop uses: what one `Instant::now`
//! costs, what a TSC read costs (bare `rdtsc` and `lfence; rdtsc`), the TSC's rate calibrated against
//! `Instant`, whether the CPU says the TSC is invariant (`constant_tsc` and `nonstop_tsc` in
//! `/proc/cpuinfo`), and whether the TSCs of two cores agree: a ping-pong in which core A reads its TSC
//! before sending (`a0`) and after the answer (`a1`), and core B reads its own in between (`b`); with
//! synchronised counters `a0 <= b <= a1`, so the offset of B against A lies in `[b - a1, b - a0]` for every
//! round, and the intersection over the rounds bounds it.
//!
//! The verdict `tsc_sound` is true only when the TSC is invariant and the offset interval contains zero
//! (reported in the machine block of `bench min-ts` and `budget`). The loop itself keeps `Instant` (see
//! `docs/benchmarks.md`).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Barrier;
use std::time::Instant;

use serde::Serialize;

/// The calibration.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClockCalibration {
    /// One `Instant::now()` (`clock_gettime(CLOCK_MONOTONIC)` through the vDSO), mean of 10^6, ns.
    pub instant_read_ns: f64,
    /// One bare `rdtsc`, mean of 10^6, ns (NaN off x86_64).
    pub rdtsc_read_ns: f64,
    /// One `lfence; rdtsc` (ordered after the loads before it), mean of 10^6, ns.
    pub lfence_rdtsc_read_ns: f64,
    /// TSC ticks per ns, against `Instant` over about 20 ms.
    pub tsc_ticks_per_ns: f64,
    /// `constant_tsc` and `nonstop_tsc` both in `/proc/cpuinfo`.
    pub tsc_invariant: bool,
    /// The two cores checked.
    pub cores: Option<(usize, usize)>,
    /// Bounds on core B's TSC minus core A's, ns: (largest lower bound, smallest upper bound).
    pub offset_bounds_ns: Option<(f64, f64)>,
    /// Rounds in which B's reading came before A's send or after A's receipt (impossible with
    /// synchronised counters).
    pub causality_violations: u64,
    /// Whether the TSC could replace `Instant` in the loop: invariant, and the offset interval holds 0.
    pub tsc_sound: bool,
    /// Why (or why not).
    pub verdict: String,
}

#[cfg(target_arch = "x86_64")]
#[inline]
fn rdtsc() -> u64 {
    // SAFETY: `rdtsc` only reads the time-stamp counter; every x86_64 CPU has it.
    unsafe { core::arch::x86_64::_rdtsc() }
}

#[cfg(target_arch = "x86_64")]
#[inline]
fn lfence_rdtsc() -> u64 {
    // SAFETY: `lfence` and `rdtsc` only order loads and read the time-stamp counter (SSE2 is baseline on
    // x86_64).
    unsafe {
        core::arch::x86_64::_mm_lfence();
        core::arch::x86_64::_rdtsc()
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn rdtsc() -> u64 {
    0
}

#[cfg(not(target_arch = "x86_64"))]
fn lfence_rdtsc() -> u64 {
    0
}

fn invariant_flags() -> bool {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    info.lines()
        .find(|l| l.starts_with("flags"))
        .is_some_and(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            f.contains(&"constant_tsc") && f.contains(&"nonstop_tsc")
        })
}

fn pin_to(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

/// The offset bounds of core `b`'s TSC against core `a`'s over `rounds` ping-pongs, in ticks, and the rounds
/// that violate causality.
fn offset_ticks(a: usize, b: usize, rounds: u64) -> (i64, i64, u64) {
    let cell = AtomicU64::new(0);
    let stamp = AtomicU64::new(0);
    let ready = Barrier::new(2);
    std::thread::scope(|s| {
        s.spawn(|| {
            pin_to(b);
            ready.wait();
            for k in 0..rounds {
                while cell.load(Ordering::Acquire) != 2 * k + 1 {
                    std::hint::spin_loop();
                }
                stamp.store(lfence_rdtsc(), Ordering::Relaxed);
                cell.store(2 * k + 2, Ordering::Release);
            }
        });
        s.spawn(|| {
            pin_to(a);
            ready.wait();
            let (mut lo, mut hi, mut bad) = (i64::MIN, i64::MAX, 0u64);
            for k in 0..rounds {
                let a0 = lfence_rdtsc();
                cell.store(2 * k + 1, Ordering::Release);
                while cell.load(Ordering::Acquire) != 2 * k + 2 {
                    std::hint::spin_loop();
                }
                let a1 = lfence_rdtsc();
                let tb = stamp.load(Ordering::Relaxed);
                if tb < a0 || tb > a1 {
                    bad += 1;
                }
                lo = lo.max(tb as i64 - a1 as i64);
                hi = hi.min(tb as i64 - a0 as i64);
            }
            (lo, hi, bad)
        })
        .join()
        .expect("TSC ping-pong thread panicked")
    })
}

/// Measures the calibration on `cores` (the first two are checked against each other).
pub fn calibrate(cores: &[usize]) -> ClockCalibration {
    const N: u32 = 1_000_000;
    let t0 = Instant::now();
    let mut last = t0;
    for _ in 0..N {
        last = std::hint::black_box(Instant::now());
    }
    let instant_read_ns = (last - t0).as_nanos() as f64 / f64::from(N);
    // the TSC's rate against Instant
    let (i0, c0) = (Instant::now(), lfence_rdtsc());
    while i0.elapsed().as_millis() < 20 {
        std::hint::spin_loop();
    }
    let (c1, i1) = (lfence_rdtsc(), Instant::now());
    let ticks_per_ns = (c1.wrapping_sub(c0)) as f64 / (i1 - i0).as_nanos().max(1) as f64;
    let per_read = |f: fn() -> u64| {
        let s = f();
        let mut e = s;
        for _ in 0..N {
            e = std::hint::black_box(f());
        }
        e.wrapping_sub(s) as f64 / f64::from(N) / ticks_per_ns
    };
    let (rdtsc_read_ns, lfence_rdtsc_read_ns) = if cfg!(target_arch = "x86_64") {
        (per_read(rdtsc), per_read(lfence_rdtsc))
    } else {
        (f64::NAN, f64::NAN)
    };
    let tsc_invariant = cfg!(target_arch = "x86_64") && invariant_flags();
    let pair = (cores.len() >= 2).then(|| (cores[0], cores[1]));
    let (offset_bounds_ns, causality_violations) = match pair {
        Some((a, b)) if cfg!(target_arch = "x86_64") => {
            let (lo, hi, bad) = offset_ticks(a, b, 20_000);
            (
                Some((lo as f64 / ticks_per_ns, hi as f64 / ticks_per_ns)),
                bad,
            )
        }
        _ => (None, 0),
    };
    let holds_zero = offset_bounds_ns.is_some_and(|(lo, hi)| lo <= 0.0 && 0.0 <= hi);
    let tsc_sound = tsc_invariant && holds_zero && causality_violations == 0;
    let verdict = if !cfg!(target_arch = "x86_64") {
        "no TSC on this architecture".to_string()
    } else if !tsc_invariant {
        "the TSC is not invariant (constant_tsc and nonstop_tsc not both in /proc/cpuinfo)"
            .to_string()
    } else if pair.is_none() {
        "invariant, but one core only: synchronisation not checked".to_string()
    } else if !tsc_sound {
        format!(
            "invariant, but the cores' TSCs disagree: offset bounds {:?} ns, {causality_violations} causality violations",
            offset_bounds_ns
        )
    } else {
        format!(
            "invariant and synchronised within [{:.0}, {:.0}] ns over 20 000 round trips: sound",
            offset_bounds_ns.map_or(0.0, |b| b.0),
            offset_bounds_ns.map_or(0.0, |b| b.1)
        )
    };
    ClockCalibration {
        instant_read_ns,
        rdtsc_read_ns,
        lfence_rdtsc_read_ns,
        tsc_ticks_per_ns: ticks_per_ns,
        tsc_invariant,
        cores: pair,
        offset_bounds_ns,
        causality_violations,
        tsc_sound,
        verdict,
    }
}

impl ClockCalibration {
    /// One line for the machine block.
    pub fn line(&self) -> String {
        format!(
            "clock: Instant::now {:.1} ns, rdtsc {:.1} ns, lfence+rdtsc {:.1} ns, TSC {:.4} GHz; TSC {}",
            self.instant_read_ns,
            self.rdtsc_read_ns,
            self.lfence_rdtsc_read_ns,
            self.tsc_ticks_per_ns,
            self.verdict
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The TSC counts forward at a rate near the CPU's, and on one core the ping-pong's own reads are
    /// ordered (a core is synchronised with itself: the interval holds 0).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_tsc_counts_forward_and_one_core_agrees_with_itself() {
        let a = lfence_rdtsc();
        let b = lfence_rdtsc();
        assert!(b > a);
        let last = *crate::runtime::run::allowed_cores().last().unwrap();
        let (lo, hi, bad) = offset_ticks(last, last, 5);
        assert!(lo <= 0 && 0 <= hi, "{lo} {hi}");
        assert_eq!(bad, 0);
    }
}
