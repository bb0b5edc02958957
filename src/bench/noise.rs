//! The machine's own noise floor, measured as rt-tests' `oslat` does: one thread pinned to each core spins
//! reading the monotonic clock and records every gap between two consecutive readings. On a quiet core
//! the gaps are the cost of one clock read; an interrupt, a hypervisor exit or another task shows up as a
//! gap of microseconds.
//!
//! **Model of the misses the noise alone would cause.** A period of length `Ts` whose work takes `w` has a
//! slack of `s = Ts - w`. It misses its deadline when a gap longer than the slack falls inside it. The
//! loop does not skip periods (neither the runtime nor the plain loop does): after a gap of length `G` it
//! is `G` behind, and catches up by `s` per period, so the periods released during the catch-up, which
//! takes `G w / s`, start after their own deadlines and miss too. A gap of length `G > s` starting at `t`
//! therefore makes every period that overlaps `[t, t + G Ts / s)` miss (`G / s` periods: for `w = 0`
//! just the periods the gap overlaps). The noise-alone miss ratio at `Ts` is the fraction of the
//! recording's periods `[k Ts, (k+1) Ts)` missed this way on any core (a loop on two cores misses when
//! either is hit). `w = 0` gives the floor of the machine itself; `w` = the loop's median work gives what
//! a loop with that work would see if the noise were the only cause of lateness. The model is optimistic
//! in two ways (two shorter gaps in one period can add up to more than the slack; a gap during a
//! catch-up lengthens it), so a loop measured within a small factor of it is as good as the machine
//! allows.

use std::sync::Barrier;

use serde::Serialize;

use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::account::run_report::Percentiles;
use crate::runtime::time::clock::Clock;

/// Gaps longer than this are kept individually (with their instant) for the miss model, ns.
pub const GAP_KEEP_NS: u64 = 300;

/// At most this many gaps are kept per core (more are counted in [`CoreNoise::dropped_gaps`]).
pub const GAP_KEEP_MAX: usize = 4_000_000;

/// One gap seen by a spinning core.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    /// When it started (clock reading before it), ns since the recording's start.
    pub at_ns: u64,
    /// How long it was, ns.
    pub len_ns: u64,
}

/// What one core saw.
#[derive(Debug, Clone)]
pub struct CoreNoise {
    /// The core spun on (`None` when pinning failed).
    pub core: Option<usize>,
    /// Clock readings made.
    pub reads: u64,
    /// Distribution of all gaps, ns.
    pub hist: LatencyHist,
    /// The gaps longer than [`GAP_KEEP_NS`], in time order.
    pub gaps: Vec<Gap>,
    /// Gaps longer than [`GAP_KEEP_NS`] that did not fit in the list.
    pub dropped_gaps: u64,
}

/// The noise floor of all cores, recorded at the same time.
#[derive(Debug, Clone)]
pub struct NoiseFloor {
    /// How long each core spun, ns.
    pub duration_ns: u64,
    /// One entry per core.
    pub cores: Vec<CoreNoise>,
}

/// A summary for reports and JSON.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct NoiseSummary {
    /// How long each core spun, s.
    pub duration_s: f64,
    /// Per core: gap distribution (p50 is the cost of one clock read plus the loop), and counts.
    pub cores: Vec<CoreNoiseSummary>,
    /// Shortest `Ts` at which the noise alone (no work) keeps the miss ratio at or below the threshold, s
    /// (null: not even at 10 ms).
    pub min_ts_no_work_s: Option<f64>,
    /// Fraction of the recording's time spent in gaps longer than 10 us, per core (time the loop did not
    /// have).
    pub lost_time_fraction: Vec<f64>,
    /// The threshold used, misses per period.
    pub miss_ratio_threshold: f64,
}

/// One core's summary.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CoreNoiseSummary {
    /// The core.
    pub core: Option<usize>,
    /// Gaps between consecutive clock readings, ns.
    pub gap_ns: Percentiles,
    /// Gaps longer than 1 us.
    pub gaps_over_1us: u64,
    /// Gaps longer than 10 us.
    pub gaps_over_10us: u64,
    /// Gaps longer than 100 us.
    pub gaps_over_100us: u64,
    /// Clock readings per second (the spin loop's rate).
    pub reads_per_s: f64,
}

fn spin_record(clock: Clock, start_ns: u64, end_ns: u64, core: Option<usize>) -> CoreNoise {
    let pinned = core.filter(|&c| core_affinity::set_for_current(core_affinity::CoreId { id: c }));
    let mut hist = LatencyHist::new();
    let mut gaps = Vec::with_capacity(GAP_KEEP_MAX.min(1 << 20));
    let mut dropped = 0u64;
    let mut reads = 0u64;
    let mut prev = clock.spin_until(start_ns);
    while prev < end_ns {
        let now = clock.now_ns();
        let gap = now - prev;
        hist.record(gap);
        if gap > GAP_KEEP_NS {
            if gaps.len() < GAP_KEEP_MAX {
                gaps.push(Gap {
                    at_ns: prev - start_ns,
                    len_ns: gap,
                });
            } else {
                dropped += 1;
            }
        }
        reads += 1;
        prev = now;
    }
    CoreNoise {
        core: pinned,
        reads,
        hist,
        gaps,
        dropped_gaps: dropped,
    }
}

impl NoiseFloor {
    /// Spins on each of `cores` at the same time for `duration_ns`, recording the gaps; at `SCHED_FIFO`
    /// priority `fifo` if given (as the loop's workers would be under `--harden`).
    pub fn measure(cores: &[usize], duration_ns: u64, fifo: Option<i32>) -> NoiseFloor {
        let clock = Clock::start();
        let barrier = Barrier::new(cores.len());
        let outs = std::thread::scope(|s| {
            let hs: Vec<_> = cores
                .iter()
                .map(|&c| {
                    let barrier = &barrier;
                    s.spawn(move || {
                        let _ = core_affinity::set_for_current(core_affinity::CoreId { id: c });
                        if let Some(p) = fifo {
                            let _ = crate::runtime::host::harden::set_fifo_current(p);
                        }
                        barrier.wait();
                        // both threads start spinning at the same instant, 2 ms after the barrier
                        let start = clock.now_ns() + 2_000_000;
                        let start = start - start % 1_000_000;
                        spin_record(
                            clock,
                            start + 1_000_000,
                            start + 1_000_000 + duration_ns,
                            Some(c),
                        )
                    })
                })
                .collect();
            hs.into_iter()
                .map(|h| h.join().expect("noise thread panicked"))
                .collect::<Vec<_>>()
        });
        NoiseFloor {
            duration_ns,
            cores: outs,
        }
    }

    /// The recording of `cores` only (a loop pinned to those cores sees only their noise); all cores when
    /// none of them was recorded.
    pub fn on_cores(&self, cores: &[usize]) -> NoiseFloor {
        let picked: Vec<CoreNoise> = self
            .cores
            .iter()
            .filter(|c| c.core.is_some_and(|id| cores.contains(&id)))
            .cloned()
            .collect();
        NoiseFloor {
            duration_ns: self.duration_ns,
            cores: if picked.is_empty() {
                self.cores.clone()
            } else {
                picked
            },
        }
    }

    /// The noise-alone miss ratio (module docs) for periods of `ts_ns` whose work takes `work_ns`: the
    /// fraction of the recording's periods that overlap, on any core, a gap `G` longer than the slack
    /// `s = ts_ns - work_ns` or the catch-up after it (each such gap reaches `G ts_ns / s` on).
    /// 1 when there is no slack; 0 for a recording shorter than one period.
    pub fn miss_ratio(&self, ts_ns: u64, work_ns: u64) -> f64 {
        if ts_ns == 0 {
            return 1.0;
        }
        let periods = self.duration_ns / ts_ns;
        if periods == 0 {
            return 0.0;
        }
        if work_ns >= ts_ns {
            return 1.0;
        }
        let slack = ts_ns - work_ns;
        // Hit periods of all cores, merged: each core's list is in time order, so its hit periods are
        // non-decreasing; collect intervals and count their union.
        let mut hits: Vec<(u64, u64)> = Vec::new();
        for c in &self.cores {
            for g in c.gaps.iter().filter(|g| g.len_ns > slack) {
                let first = g.at_ns / ts_ns;
                // the gap and the catch-up after it: G Ts / s
                let reach = (u128::from(g.len_ns) * u128::from(ts_ns) / u128::from(slack))
                    .min(u128::from(u64::MAX / 2)) as u64;
                let last = (g.at_ns.saturating_add(reach) / ts_ns).min(periods - 1);
                if first < periods {
                    hits.push((first, last));
                }
            }
        }
        hits.sort_unstable();
        let mut count = 0u64;
        let mut covered_to: Option<u64> = None; // last period counted
        for (a, b) in hits {
            let a = match covered_to {
                Some(c) if a <= c => c + 1,
                _ => a,
            };
            if a <= b {
                count += b - a + 1;
                covered_to = Some(b);
            }
        }
        count as f64 / periods as f64
    }

    /// The shortest `Ts` (ns, on a 1 % geometric grid from `work_ns + 10` ns to 10 ms) whose noise-alone
    /// miss ratio is at or below `threshold`, with every longer grid point also at or below it; `None` when
    /// even 10 ms does not pass (the noise alone forbids the threshold at every `Ts` considered).
    pub fn min_ts_ns(&self, work_ns: u64, threshold: f64) -> Option<u64> {
        let lo = (work_ns + 10) as f64;
        let hi = 10e6_f64;
        let mut grid = Vec::new();
        let mut t = lo;
        while t <= hi {
            grid.push(t.round() as u64);
            t *= 1.01;
        }
        let mut best = None;
        for &ts in grid.iter().rev() {
            if self.miss_ratio(ts, work_ns) <= threshold {
                best = Some(ts);
            } else {
                break;
            }
        }
        best
    }

    /// The summary, with the no-work minimum `Ts` at `threshold`.
    pub fn summary(&self, threshold: f64) -> NoiseSummary {
        let secs = self.duration_ns as f64 * 1e-9;
        NoiseSummary {
            duration_s: secs,
            cores: self
                .cores
                .iter()
                .map(|c| CoreNoiseSummary {
                    core: c.core,
                    gap_ns: c.hist.summary().into(),
                    gaps_over_1us: c.gaps.iter().filter(|g| g.len_ns > 1_000).count() as u64,
                    gaps_over_10us: c.gaps.iter().filter(|g| g.len_ns > 10_000).count() as u64,
                    gaps_over_100us: c.gaps.iter().filter(|g| g.len_ns > 100_000).count() as u64,
                    reads_per_s: c.reads as f64 / secs.max(1e-9),
                })
                .collect(),
            min_ts_no_work_s: self.min_ts_ns(0, threshold).map(|t| t as f64 * 1e-9),
            lost_time_fraction: self
                .cores
                .iter()
                .map(|c| {
                    c.gaps
                        .iter()
                        .filter(|g| g.len_ns > 10_000)
                        .map(|g| g.len_ns)
                        .sum::<u64>() as f64
                        / self.duration_ns.max(1) as f64
                })
                .collect(),
            miss_ratio_threshold: threshold,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn floor(duration_ns: u64, gaps: Vec<Vec<Gap>>) -> NoiseFloor {
        NoiseFloor {
            duration_ns,
            cores: gaps
                .into_iter()
                .map(|g| CoreNoise {
                    core: None,
                    reads: 1,
                    hist: LatencyHist::new(),
                    gaps: g,
                    dropped_gaps: 0,
                })
                .collect(),
        }
    }

    /// Counted by hand: 1 ms recording, 10 us periods (100 of them).
    #[test]
    fn miss_ratio_counts_periods_hit_by_long_gaps() {
        let g = |at_ns, len_ns| Gap { at_ns, len_ns };
        let f = floor(
            1_000_000,
            vec![
                // a 5 us gap in period 0, a 25 us gap spanning periods 10..=12, a 2 us gap in period 50
                vec![g(1_000, 5_000), g(101_000, 25_000), g(500_000, 2_000)],
                // on the other core: a 6 us gap also in period 0 (counted once), one in period 99
                vec![g(3_000, 6_000), g(995_000, 4_000)],
            ],
        );
        // no work: slack 10 us, only the 25 us gap counts: periods 10, 11, 12
        assert!((f.miss_ratio(10_000, 0) - 3.0 / 100.0).abs() < 1e-12);
        // work 7 us: slack 3 us; each gap G > 3 us reaches G 10/3 on (the catch-up): 5 us from 1 us to
        // 17.7 us (periods 0-1), 6 us from 3 us to 23 us (0-2), 25 us from 101 us to 184.3 us (10-18),
        // 4 us from 995 us (99); the 2 us gap does not count: 3 + 9 + 1 = 13 periods
        assert!((f.miss_ratio(10_000, 7_000) - 13.0 / 100.0).abs() < 1e-12);
        // work 9 us: slack 1 us, reach 10 G: periods 0-6, 10-35, 50-52 (the 2 us gap), 99: 37 periods
        assert!((f.miss_ratio(10_000, 9_000) - 37.0 / 100.0).abs() < 1e-12);
        // no slack at all
        assert_eq!(f.miss_ratio(10_000, 10_000), 1.0);
        // the minimum Ts with at most 1 % misses and no work: every Ts with a period hit is refused
        // until the 25 us gap fits in one period's slack
        let m = f.min_ts_ns(0, 0.0).unwrap();
        assert!((25_000..=25_300).contains(&m), "{m}");
    }

    #[test]
    fn a_real_recording_is_consistent() {
        let f = NoiseFloor::measure(
            &crate::runtime::host::cores::allowed_cores(),
            20_000_000,
            None,
        );
        // a loaded machine may give one core's probe no time at all in 20 ms; the probes together read
        // the clock many times
        let reads: u64 = f.cores.iter().map(|c| c.reads).sum();
        assert!(reads > 1000, "{:?}", f.cores);
        for c in &f.cores {
            // gaps are positive and in order
            assert!(c.gaps.windows(2).all(|w| w[0].at_ns <= w[1].at_ns));
        }
        // more work never lowers the miss ratio
        let a = f.miss_ratio(5_000, 0);
        let b = f.miss_ratio(5_000, 4_000);
        assert!(b >= a, "{a} {b}");
        assert!((0.0..=1.0).contains(&b));
    }
}
