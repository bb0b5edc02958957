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

/// How long the rate is calibrated against `CLOCK_MONOTONIC`, ms (the error of the rate is about the two
/// end reads' uncertainty, some 50 ns, over this: a few parts per million).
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

/// TSC ticks per ns against `CLOCK_MONOTONIC`, over `ms` milliseconds of spinning.
pub fn ticks_per_ns(ms: u64) -> f64 {
    let (i0, c0) = (Instant::now(), read());
    while i0.elapsed() < Duration::from_millis(ms) {
        std::hint::spin_loop();
    }
    let (c1, i1) = (read(), Instant::now());
    c1.wrapping_sub(c0) as f64 / (i1 - i0).as_nanos().max(1) as f64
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
        c.ticks_per_ns = ticks_per_ns(CALIBRATION_MS);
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
        let rate = ticks_per_ns(5);
        assert!((0.1..10.0).contains(&rate), "{rate} ticks/ns");
        let last = *crate::runtime::host::cores::allowed_cores().last().unwrap();
        let o = offset(last, last, 50, Duration::from_secs(5));
        assert!(o.lo <= 0 && 0 <= o.hi, "{o:?}");
        assert_eq!((o.violations, o.rounds), (0, 50));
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
