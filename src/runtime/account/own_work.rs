//! What the loop's work takes apart from what the host did: each period's work, kept for the run when asked
//! (`LoopSpec::keep_period_work`, the benchmarks), and after the run its p50 and p99 over the periods no
//! detected gap overlapped.
//!
//! Why after the run: a period is gap-free when no worker's gap log tagged it (see
//! [`crate::runtime::account::causes`]), and one worker does not see another's tags while they run (that
//! would take a shared write per period). So each worker keeps the work of each of its periods (4 bytes a
//! period, preallocated and touched before the run, one store a period), the plant keeps each sample's
//! latency, and the figures are drawn from them once every log is complete.
//!
//! The rule: period `k` is left out when any worker's log tags any of `k ..= k + depth + 1` (its own
//! period, the periods its sample is worked on, and the next one, whose wait holds the plant's
//! integration ahead of period `k`). A miss with no tag anywhere (unexplained) leaves nothing out.

use serde::Serialize;

use crate::runtime::account::causes::{GapLog, Tag};
use crate::runtime::account::metrics::LatencyHist;

/// How many periods a log keeps at most (64 MB a log): periods past it are not in the figures.
pub const MAX_KEPT_PERIODS: u64 = 1 << 24;

/// A value not recorded (a sample whose D/A value never latched, a period a worker skipped).
const NONE: u32 = u32::MAX;

/// One value per period, ns (saturating at `u32::MAX - 1`: 4.3 s), preallocated.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct WorkLog {
    ns: Vec<u32>,
}

impl WorkLog {
    /// A log for `periods` periods (capped at [`MAX_KEPT_PERIODS`]), allocated and touched here, before the
    /// run.
    pub fn new(periods: u64) -> WorkLog {
        // filled with a value that is not 0, so written in full: every page is resident before the run
        WorkLog {
            ns: vec![NONE; periods.min(MAX_KEPT_PERIODS) as usize],
        }
    }

    /// Period `k` took `ns` (past the log: not kept). No allocation, no branch but the bound.
    #[inline]
    pub fn set(&mut self, k: u64, ns: u64) {
        if let Some(v) = usize::try_from(k).ok().and_then(|i| self.ns.get_mut(i)) {
            *v = ns.min(u64::from(NONE - 1)) as u32;
        }
    }

    /// Period `k`'s value, if recorded.
    pub fn get(&self, k: u64) -> Option<u64> {
        usize::try_from(k)
            .ok()
            .and_then(|i| self.ns.get(i))
            .filter(|&&v| v != NONE)
            .map(|&v| u64::from(v))
    }
}

/// p50 and p99 of a set of per-period values, ns, and how many values.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Spread {
    /// How many values (0: the two figures mean nothing).
    pub count: u64,
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
}

impl Spread {
    fn of(h: &LatencyHist) -> Spread {
        let q = h.summary();
        Spread {
            count: q.count,
            p50_ns: q.p50,
            p99_ns: q.p99,
        }
    }
}

/// The loop's own work over the gap-free periods of one run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct OwnWork {
    /// Sample instant to D/A latch over the gap-free samples (the chained critical path), ns.
    pub latency: Spread,
    /// Each worker's busy time per period over the gap-free periods, ns, in the report's worker order.
    pub workers: Vec<Spread>,
    /// The periods looked at (those whose deadline was checked, up to [`MAX_KEPT_PERIODS`]).
    pub periods: u64,
    /// Of them, the periods left out because a detected gap overlapped them.
    pub left_out: u64,
}

impl OwnWork {
    /// The share of the periods left out (0 with none looked at).
    pub fn left_out_share(&self) -> f64 {
        if self.periods == 0 {
            0.0
        } else {
            self.left_out as f64 / self.periods as f64
        }
    }

    /// The largest p50 and p99 over the workers, ns (the busiest worker's).
    pub fn busiest_worker(&self) -> (u64, u64) {
        (
            self.workers.iter().map(|w| w.p50_ns).max().unwrap_or(0),
            self.workers.iter().map(|w| w.p99_ns).max().unwrap_or(0),
        )
    }

    /// From the plant's per-sample latencies, each worker's per-period busy times (report order) and every
    /// worker's gap log, over periods `0..periods`, `depth` the D/A board's.
    pub fn new(
        latency: &WorkLog,
        workers: &[&WorkLog],
        logs: &[&GapLog],
        periods: u64,
        depth: u64,
    ) -> OwnWork {
        let periods = periods.min(MAX_KEPT_PERIODS);
        let mut lat = LatencyHist::new();
        let mut busy: Vec<LatencyHist> = workers.iter().map(|_| LatencyHist::new()).collect();
        let mut left_out = 0;
        // the latest period a tag reaches back from: k is touched while k + depth + 1 >= that tag's period
        let mut touched_until: Option<u64> = None;
        // sweep the tags ahead of k: a tag at j touches periods j - depth - 1 ..= j
        let reach = depth + 1;
        let mut next_tag = 0;
        for k in 0..periods {
            while next_tag <= k + reach {
                if logs.iter().any(|l| l.tag(next_tag) != Tag::None) {
                    touched_until = Some(next_tag);
                }
                next_tag += 1;
            }
            if touched_until.is_some_and(|j| j >= k) {
                left_out += 1;
                continue;
            }
            if let Some(v) = latency.get(k) {
                lat.record(v);
            }
            for (h, w) in busy.iter_mut().zip(workers) {
                if let Some(v) = w.get(k) {
                    h.record(v);
                }
            }
        }
        OwnWork {
            latency: Spread::of(&lat),
            workers: busy.iter().map(Spread::of).collect(),
            periods,
            left_out,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::account::causes::PeriodTimes;

    /// A log of `n` periods of 10 us in which period `gap` started 5 us late (a gap: more than a quarter
    /// period) and ended on time, and the rest were on time.
    fn log_with_gap(n: u64, gap: u64) -> GapLog {
        let ts = 10_000;
        let mut log = GapLog::new(n, ts);
        for k in 0..n {
            let late = if k == gap { 5_000 } else { 100 };
            log.observe(
                k,
                PeriodTimes {
                    released: true,
                    release_ns: k * ts,
                    deadline_ns: (k + 1) * ts,
                    start_ns: k * ts + late,
                    end_ns: k * ts + late + 1_000,
                    work_ns: 1_000,
                    full_link: false,
                    input_sent_ns: None,
                },
            );
        }
        log
    }

    /// The periods a gap overlaps (its own, the depth's and the one before it) are left out and counted; the
    /// figures are over the rest, and a period past the log is not there.
    #[test]
    fn gap_overlapped_periods_are_left_out_and_counted() {
        let n = 100;
        let log = log_with_gap(n, 40);
        assert_ne!(log.tag(40), Tag::None);
        assert!((0..n).filter(|&k| k != 40).all(|k| log.tag(k) == Tag::None));
        let mut lat = WorkLog::new(n);
        let mut w = WorkLog::new(n);
        for k in 0..n {
            // the periods around the gap took long
            let v = if (39..=40).contains(&k) {
                90_000
            } else {
                1_000 + k
            };
            lat.set(k, v);
            w.set(k, v);
        }
        assert_eq!(w.get(n), None);
        let o = OwnWork::new(&lat, &[&w], &[&log], n, 0);
        assert_eq!((o.periods, o.left_out), (100, 2), "periods 39 and 40");
        assert_eq!(o.latency.count, 98);
        assert!(o.latency.p99_ns < 1_200, "{o:?}");
        assert_eq!(o.busiest_worker().1, o.workers[0].p99_ns);
        assert!((o.left_out_share() - 0.02).abs() < 1e-12);
        // with depth 2, the gap reaches back three periods
        let o = OwnWork::new(&lat, &[&w], &[&log], n, 2);
        assert_eq!(o.left_out, 4, "periods 37..=40");
    }

    /// Values saturate instead of wrapping, and an unrecorded one is none.
    #[test]
    fn a_log_saturates_and_knows_what_it_did_not_record() {
        let mut w = WorkLog::new(3);
        w.set(0, u64::MAX);
        w.set(1, 7);
        assert_eq!(w.get(0), Some(u64::from(u32::MAX - 1)));
        assert_eq!(w.get(1), Some(7));
        assert_eq!(w.get(2), None);
    }
}
