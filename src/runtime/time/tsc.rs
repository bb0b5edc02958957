//! The time-stamp counter: reading it, and deciding once per process whether it can be the loop's clock.
//!
//! The TSC is sound as a timebase only when it is invariant (it ticks at one rate whatever the core's
//! frequency or sleep state: `constant_tsc` and `nonstop_tsc` in `/proc/cpuinfo`) and the counters of the
//! cores in use agree, because the loop compares a stamp taken on one core with one taken on another at
//! every hop. The agreement is checked by a ping-pong: core A reads its TSC before sending (`a0`) and after
//! the answer (`a1`), core B reads its own in between (`b`). With synchronised counters `a0 <= b <= a1`, so
//! the offset of B against A lies in `[b - a1, b - a0]` in every round, and the intersection over the rounds
//! bounds it; a round with `b` outside `[a0, a1]` is a causality violation, impossible with synchronised
//! counters.
//!
//! The rate is calibrated against `CLOCK_MONOTONIC` (through `Instant`) over [`CALIBRATION_MS`].

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Barrier, OnceLock};
use std::time::{Duration, Instant};

/// How long the rate is calibrated against `CLOCK_MONOTONIC`, ms. The rate's error is the two ends'
/// pairing errors over this: with [`paired`] ends, within +-1.1 ppm in 400 calibrations against a 2 s
/// one; with one unbracketed read of each clock at each end it was -6 ppm at the median (the `Instant`
/// was read before the counter at the start and after it at the end, so the counter's span was two
/// reads, some 60 ns, short) and down to -37 ppm where the host took time between the reads
/// (24 December 2026, the quiet machine: 200 calibrations of each way side by side, twice; docs/runtime.md,
/// "The calibration, mended").
pub const CALIBRATION_MS: u64 = 10;

/// Round trips of the synchronisation check per pair of cores (at most: see [`CHECK_BUDGET`]).
pub const CHECK_ROUNDS: u64 = 10_000;

/// The fewest round trips the check needs before it may call a pair synchronised.
pub const CHECK_MIN_ROUNDS: u64 = 1_000;

/// The most time the synchronisation check may take per pair (a busy core makes each round trip a
/// scheduler slice long; the check then stops early, and with too few rounds it says so).
pub const CHECK_BUDGET: Duration = Duration::from_millis(30);

/// One `lfence; rdtsc`: the counter, read after every load before it has completed (so that a stamp taken
/// after a frame was received is not read before the frame), in ticks. 0 off x86_64.
#[inline]
pub fn read() -> u64 {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `lfence` and `rdtsc` only order loads and read the time-stamp counter; SSE2 (`lfence`) is
    // baseline on x86_64 and every x86_64 CPU has `rdtsc`.
    unsafe {
        core::arch::x86_64::_mm_lfence();
        core::arch::x86_64::_rdtsc()
    }
    #[cfg(not(target_arch = "x86_64"))]
    0
}

/// One bare `rdtsc` (may be executed before the instructions before it), ticks. 0 off x86_64.
#[inline]
pub fn read_unordered() -> u64 {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `rdtsc` only reads the time-stamp counter; every x86_64 CPU has it.
    unsafe {
        core::arch::x86_64::_rdtsc()
    }
    #[cfg(not(target_arch = "x86_64"))]
    0
}

/// Whether the CPU says the TSC is invariant: `constant_tsc` and `nonstop_tsc` in `/proc/cpuinfo` (false
/// off x86_64).
pub fn invariant() -> bool {
    if !cfg!(target_arch = "x86_64") {
        return false;
    }
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    info.lines()
        .find(|l| l.starts_with("flags"))
        .is_some_and(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            f.contains(&"constant_tsc") && f.contains(&"nonstop_tsc")
        })
}

/// Tries of [`paired`] at each end of a calibration.
pub const PAIRING_TRIES: usize = 16;

/// `CLOCK_MONOTONIC` (an `Instant`) and the counter at the same moment: the `Instant` read between two
/// counter reads, the counter taken at their middle, in the try of [`PAIRING_TRIES`] whose two reads lie
/// closest (a preemption or a slow vDSO read between them widens that try only). The pairing's error is
/// half that try's width, some 20 ns, instead of whatever the host took between two unbracketed reads.
/// Returns the `Instant`, the counter and the width, ticks.
fn paired() -> (Instant, u64, u64) {
    let mut best = (Instant::now(), read(), u64::MAX);
    for _ in 0..PAIRING_TRIES {
        let c0 = read();
        let i = Instant::now();
        let width = read().wrapping_sub(c0);
        if width < best.2 {
            best = (i, c0.wrapping_add(width / 2), width);
        }
    }
    best
}

/// The rate between two pairings `(ns since the first, counter, width in ticks)` of the clocks: ticks per
/// ns, and the bound of its error, ppm: each end's counter is within half its width of the `Instant`'s
/// moment, and each `Instant` within 1 ns of its own.
fn rate_between(start: (u64, u64, u64), end: (u64, u64, u64)) -> (f64, f64) {
    let ticks = end.1.wrapping_sub(start.1).max(1) as f64;
    let ns = end.0.saturating_sub(start.0).max(1) as f64;
    let half_widths = (start.2.saturating_add(end.2)) as f64 / 2.0;
    (ticks / ns, (half_widths / ticks + 2.0 / ns) * 1e6)
}

/// TSC ticks per ns against `CLOCK_MONOTONIC`, over `ms` milliseconds of spinning between two
/// [`paired`] readings of both clocks, and the bound of its error, ppm ([`rate_between`]).
pub fn ticks_per_ns_bounded(ms: u64) -> (f64, f64) {
    let (i0, c0, w0) = paired();
    while i0.elapsed() < Duration::from_millis(ms) {
        std::hint::spin_loop();
    }
    let (i1, c1, w1) = paired();
    let ns = u64::try_from((i1 - i0).as_nanos()).unwrap_or(u64::MAX);
    rate_between((0, c0, w0), (ns, c1, w1))
}

/// What a synchronisation check of core `b` against core `a` found, in ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Offset {
    /// The largest lower bound of B's counter minus A's, ticks.
    pub lo: i64,
    /// The smallest upper bound, ticks.
    pub hi: i64,
    /// Rounds in which B's reading fell outside A's send and receipt.
    pub violations: u64,
    /// Round trips done.
    pub rounds: u64,
}

impl Offset {
    /// Whether the counters agree: enough rounds, none violating causality, and 0 inside the bounds.
    pub fn synchronised(&self) -> bool {
        self.rounds >= CHECK_MIN_ROUNDS && self.violations == 0 && self.lo <= 0 && 0 <= self.hi
    }
}

fn pin_to(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

/// The synchronisation check of core `b` against core `a`: up to `rounds` ping-pongs, for at most `budget`.
pub fn offset(a: usize, b: usize, rounds: u64, budget: Duration) -> Offset {
    // A's round counter: 2k + 1 asks for round k, 2k + 2 answers it, u64::MAX stops B.
    let cell = AtomicU64::new(0);
    let stamp = AtomicU64::new(0);
    let ready = Barrier::new(2);
    std::thread::scope(|s| {
        s.spawn(|| {
            pin_to(b);
            ready.wait();
            let mut k = 0;
            loop {
                let c = cell.load(Ordering::Acquire);
                if c == u64::MAX {
                    return;
                }
                if c == 2 * k + 1 {
                    stamp.store(read(), Ordering::Relaxed);
                    cell.store(2 * k + 2, Ordering::Release);
                    k += 1;
                } else {
                    std::hint::spin_loop();
                }
            }
        });
        s.spawn(|| {
            pin_to(a);
            ready.wait();
            let began = Instant::now();
            let mut o = Offset {
                lo: i64::MIN,
                hi: i64::MAX,
                violations: 0,
                rounds: 0,
            };
            for k in 0..rounds {
                if k % 64 == 0 && began.elapsed() > budget {
                    break;
                }
                let a0 = read();
                cell.store(2 * k + 1, Ordering::Release);
                while cell.load(Ordering::Acquire) != 2 * k + 2 {
                    std::hint::spin_loop();
                }
                let a1 = read();
                let tb = stamp.load(Ordering::Relaxed);
                if tb < a0 || tb > a1 {
                    o.violations += 1;
                }
                o.lo = o.lo.max(tb.wrapping_sub(a1) as i64);
                o.hi = o.hi.min(tb.wrapping_sub(a0) as i64);
                o.rounds = k + 1;
            }
            cell.store(u64::MAX, Ordering::Release);
            o
        })
        .join()
        .expect("TSC check thread panicked")
    })
}

/// The process's verdict on the TSC (see [`check`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TscCheck {
    /// Ticks per ns against `CLOCK_MONOTONIC` (NaN off x86_64).
    pub ticks_per_ns: f64,
    /// The bound of the rate's error, ppm ([`ticks_per_ns_bounded`]; NaN off x86_64): what a clock
    /// scaled by this rate can drift against `CLOCK_MONOTONIC`, such as a remote worker's.
    pub rate_error_bound_ppm: f64,
    /// `constant_tsc` and `nonstop_tsc` both in `/proc/cpuinfo`.
    pub invariant: bool,
    /// The cores checked (each against the first).
    pub cores: Vec<usize>,
    /// Bounds on the other cores' counters minus the first's, ns (intersected over the pairs; none with one
    /// core or when not checked).
    pub offset_bounds_ns: Option<(f64, f64)>,
    /// Round trips of the check, over all pairs.
    pub rounds: u64,
    /// Rounds that violated causality.
    pub causality_violations: u64,
    /// Whether the TSC can be the loop's clock.
    pub sound: bool,
    /// Why (or why not), in words.
    pub why: String,
}

/// Whether the TSC is sound on the cores this process may use: invariant, and every allowed core's counter
/// agreeing with the first's. Measured once per process (about [`CALIBRATION_MS`] plus up to
/// [`CHECK_BUDGET`] a pair), then remembered.
pub fn check() -> &'static TscCheck {
    static CHECK: OnceLock<TscCheck> = OnceLock::new();
    CHECK.get_or_init(|| {
        let cores = crate::runtime::host::cores::allowed_cores();
        let mut c = TscCheck {
            ticks_per_ns: f64::NAN,
            rate_error_bound_ppm: f64::NAN,
            invariant: invariant(),
            cores: cores.clone(),
            offset_bounds_ns: None,
            rounds: 0,
            causality_violations: 0,
            sound: false,
            why: String::new(),
        };
        if !cfg!(target_arch = "x86_64") {
            c.why = "no TSC on this architecture".into();
            return c;
        }
        (c.ticks_per_ns, c.rate_error_bound_ppm) = ticks_per_ns_bounded(CALIBRATION_MS);
        if !c.invariant {
            c.why =
                "not invariant (constant_tsc and nonstop_tsc not both in /proc/cpuinfo)".into();
            return c;
        }
        if !(c.ticks_per_ns.is_finite() && c.ticks_per_ns > 0.01) {
            c.why = format!("its rate came out as {} ticks/ns", c.ticks_per_ns);
            return c;
        }
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for &b in &cores[1..] {
            let o = offset(cores[0], b, CHECK_ROUNDS, CHECK_BUDGET);
            c.rounds += o.rounds;
            c.causality_violations += o.violations;
            lo = lo.max(o.lo as f64 / c.ticks_per_ns);
            hi = hi.min(o.hi as f64 / c.ticks_per_ns);
            c.offset_bounds_ns = Some((lo, hi));
            if !o.synchronised() {
                c.why = format!(
                    "core {b}'s counter against core {}'s: offset bounds [{lo:.0}, {hi:.0}] ns, {} causality \
                     violations in {} round trips (needs 0 inside, none, and at least {CHECK_MIN_ROUNDS} rounds)",
                    cores[0], o.violations, o.rounds
                );
                return c;
            }
        }
        let span = match c.offset_bounds_ns {
            Some((lo, hi)) => format!(
                "cores {cores:?} agree within [{lo:.0}, {hi:.0}] ns over {} round trips",
                c.rounds
            ),
            None => "one core".to_string(),
        };
        c.sound = true;
        c.why = format!("invariant, {:.4} GHz, {span}: sound", c.ticks_per_ns);
        c
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The TSC counts forward at a rate near the CPU's, and a core is synchronised with itself (the
    /// interval holds 0, nothing violates causality).
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_tsc_counts_forward_and_one_core_agrees_with_itself() {
        let a = read();
        let b = read();
        assert!(b > a);
        let (rate, _) = ticks_per_ns_bounded(5);
        assert!((0.1..10.0).contains(&rate), "{rate} ticks/ns");
        let last = *crate::runtime::host::cores::allowed_cores().last().unwrap();
        let o = offset(last, last, 50, Duration::from_secs(5));
        assert!(o.lo <= 0 && 0 <= o.hi, "{o:?}");
        assert_eq!((o.violations, o.rounds), (0, 50));
    }

    /// The rate's bound: the ends' half widths over the span, and 1 ns of each `Instant` over its span.
    #[test]
    fn a_rates_bound_is_its_ends_half_widths_over_its_span() {
        // 30 000 000 ticks over 10 ms: 3 ticks/ns; (40 + 60) / 2 ticks over 3e7, 2 ns over 1e7
        let (rate, bound) = rate_between((0, 1_000, 40), (10_000_000, 30_001_000, 60));
        assert!((rate - 3.0).abs() < 1e-12, "{rate}");
        assert!(
            (bound - (50.0 / 3e7 + 2.0 / 1e7) * 1e6).abs() < 1e-9,
            "{bound}"
        );
        assert!((bound - 1.8667).abs() < 1e-3, "{bound}");
        // a real calibration's bound is a small positive number
        if cfg!(target_arch = "x86_64") {
            let (rate, bound) = ticks_per_ns_bounded(2);
            assert!(
                rate > 0.0 && bound > 0.0 && bound.is_finite(),
                "{rate} {bound}"
            );
        }
    }

    /// Too few rounds, a violation or bounds that exclude 0 are each enough to refuse.
    #[test]
    fn a_check_refuses_short_violated_or_offset_bounds() {
        let good = Offset {
            lo: -100,
            hi: 80,
            violations: 0,
            rounds: CHECK_MIN_ROUNDS,
        };
        assert!(good.synchronised());
        for bad in [
            Offset {
                rounds: CHECK_MIN_ROUNDS - 1,
                ..good
            },
            Offset {
                violations: 1,
                ..good
            },
            Offset { lo: 5, ..good },
            Offset { hi: -5, ..good },
        ] {
            assert!(!bad.synchronised(), "{bad:?}");
        }
    }
}
