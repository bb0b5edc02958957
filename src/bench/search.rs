//! The search for the shortest sampling time a loop sustains: geometric bracketing, then bisection on a
//! logarithmic scale down to a relative resolution, then confirmation with the full run length.
//!
//! 1. From `start_ns`, halve `Ts` while probes pass, or double it while they fail, until one passing and
//!    one failing `Ts` bracket the answer (`min_ns`/`max_ns` bound the search).
//! 2. Bisect geometrically (`sqrt(lo hi)`) until `hi / lo <= 1 + resolution`.
//! 3. Run `hi` with the full `cycles`. If it fails there (a coarse probe can be lucky, and a run ten times
//!    longer meets more of the host's gaps), step up by `1 + resolution` and run again; after
//!    [`CONFIRM_TRIES`] such steps the step doubles at each failure (5 %, 10 %, 20 %, ... of `Ts`, at most
//!    100 %), so the walk reaches `max_ns` if it must; once a full run passes above a failed one by more
//!    than the resolution, the two are bisected with full runs down to the resolution. At most
//!    `max_full_runs` full runs ([`MAX_FULL_RUNS`] by default): a search that gives up says so
//!    (`found: None`) with every probe kept.
//!
//! Steps 1 and 2 use `coarse_cycles` per probe (by default a tenth of the full run, at least 20 000
//! cycles), capped at `coarse_max_ns` of loop time: they only steer the search. The reported point is
//! always one run with the full `cycles`.

use serde::Serialize;

/// Confirmation steps of `1 + resolution` tried before the step starts doubling.
pub const CONFIRM_TRIES: usize = 4;

/// Full-length runs one search makes at most by default (the confirmation's walk up and its bisection).
pub const MAX_FULL_RUNS: usize = 16;

/// How to search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchSpec {
    /// First `Ts` probed, ns.
    pub start_ns: u64,
    /// Shortest `Ts` considered, ns.
    pub min_ns: u64,
    /// Longest `Ts` considered, ns.
    pub max_ns: u64,
    /// Relative resolution of the answer (0.05: within 5 %).
    pub resolution: f64,
    /// A probe passes when its miss ratio is at or below this.
    pub miss_ratio: f64,
    /// Cycles of the final (reported) run.
    pub cycles: u64,
    /// Cycles of the steering probes.
    pub coarse_cycles: u64,
    /// Longest loop time of one steering probe, ns: at long `Ts` a steering probe runs
    /// `min(coarse_cycles, max(1000, coarse_max_ns / Ts))` cycles, so that a configuration failing
    /// everywhere cannot take minutes to bracket.
    pub coarse_max_ns: u64,
    /// Full-length runs the confirmation makes at most ([`MAX_FULL_RUNS`]; [`CONFIRM_TRIES`] where each
    /// full run is long, as `--sustain`'s are).
    pub max_full_runs: usize,
    /// Longest loop time of one full-length run, ns: at long `Ts` a full run runs
    /// `min(cycles, max(coarse_cycles, full_max_ns / Ts))` periods (`u64::MAX`: always `cycles`), so that
    /// the confirmation's walk up to long `Ts` costs seconds, not minutes.
    pub full_max_ns: u64,
}

impl SearchSpec {
    /// Cycles of a full-length run at `ts_ns`.
    pub fn full_at(&self, ts_ns: u64) -> u64 {
        self.cycles
            .min((self.full_max_ns / ts_ns.max(1)).max(self.coarse_cycles))
            .max(1)
    }

    /// Cycles of a steering probe at `ts_ns`.
    pub fn coarse_at(&self, ts_ns: u64) -> u64 {
        self.coarse_cycles
            .min((self.coarse_max_ns / ts_ns.max(1)).max(1000))
            .max(1)
    }
}

/// One probe of the search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProbePoint {
    /// Sampling time probed, ns.
    pub ts_ns: u64,
    /// Cycles run.
    pub cycles: u64,
    /// Deadline-miss ratio measured.
    pub miss_ratio: f64,
    /// Whether it passed.
    pub pass: bool,
    /// Whether it was a full-length (confirmation) run.
    pub full: bool,
}

/// What a search found.
#[derive(Debug, Clone)]
pub struct SearchOutcome<R> {
    /// The reported point: the shortest `Ts` that passed a full-length run, with its result.
    pub found: Option<(u64, R)>,
    /// Every probe in the order run.
    pub probes: Vec<(ProbePoint, R)>,
}

/// Runs the search. `probe(ts_ns, cycles)` runs the loop and returns its miss ratio and whatever else the
/// caller keeps; `on_probe` sees each probe as it is done (progress display).
///
/// # Errors
/// The first error of `probe`.
pub fn search<R: Clone, E>(
    spec: &SearchSpec,
    mut probe: impl FnMut(u64, u64) -> Result<(f64, R), E>,
    mut on_probe: impl FnMut(&ProbePoint, Option<u64>, Option<u64>),
) -> Result<SearchOutcome<R>, E> {
    let mut probes: Vec<(ProbePoint, R)> = Vec::new();
    let mut lo: Option<u64> = None; // largest failing
    let mut hi: Option<u64> = None; // smallest passing
    let mut run = |ts: u64,
                   cycles: u64,
                   full: bool,
                   probes: &mut Vec<(ProbePoint, R)>,
                   lo: Option<u64>,
                   hi: Option<u64>|
     -> Result<bool, E> {
        let (miss, r) = probe(ts, cycles)?;
        let p = ProbePoint {
            ts_ns: ts,
            cycles,
            miss_ratio: miss,
            pass: miss <= spec.miss_ratio,
            full,
        };
        on_probe(&p, lo, hi);
        probes.push((p, r));
        Ok(p.pass)
    };
    let min = spec.min_ns.max(1);
    let max = spec.max_ns.max(min);
    let mut ts = spec.start_ns.clamp(min, max);
    // 1. bracket
    loop {
        let pass = run(ts, spec.coarse_at(ts), false, &mut probes, lo, hi)?;
        if pass {
            hi = Some(ts);
            if lo.is_some() || ts == min {
                break;
            }
            ts = (ts / 2).max(min);
        } else {
            lo = Some(ts);
            if hi.is_some() {
                break;
            }
            if ts == max {
                return Ok(SearchOutcome {
                    found: None,
                    probes,
                });
            }
            ts = (ts * 2).min(max);
        }
    }
    // 2. bisect
    let mut hi_ns = hi.expect("bracketed");
    if let Some(mut lo_ns) = lo {
        while hi_ns as f64 / lo_ns as f64 > 1.0 + spec.resolution && hi_ns - lo_ns > 1 {
            let mid =
                ((lo_ns as f64 * hi_ns as f64).sqrt().round() as u64).clamp(lo_ns + 1, hi_ns - 1);
            if run(
                mid,
                spec.coarse_cycles,
                false,
                &mut probes,
                Some(lo_ns),
                Some(hi_ns),
            )? {
                hi_ns = mid;
            } else {
                lo_ns = mid;
            }
        }
        lo = Some(lo_ns);
    }
    // 3. confirm with the full run: walk up until a full run passes, then bisect back to the resolution
    let mut ts = hi_ns;
    let mut step = spec.resolution;
    let mut failed: Option<u64> = None; // the longest Ts whose full run failed
    let mut passed: Option<u64> = None; // the shortest Ts whose full run passed
    for full_runs in 1..=spec.max_full_runs.max(1) {
        if run(
            ts,
            spec.full_at(ts),
            true,
            &mut probes,
            failed.or(lo),
            Some(ts),
        )? {
            passed = Some(ts);
        } else {
            failed = Some(ts);
        }
        ts = match (failed, passed) {
            (Some(f), Some(p)) if p as f64 / f as f64 > 1.0 + spec.resolution && p - f > 1 => {
                ((f as f64 * p as f64).sqrt().round() as u64).clamp(f + 1, p - 1)
            }
            (_, Some(_)) => break,
            (Some(f), None) if f < max => {
                if full_runs >= CONFIRM_TRIES {
                    step = (step * 2.0).min(1.0);
                }
                ((f as f64 * (1.0 + step)).ceil() as u64)
                    .max(f + 1)
                    .min(max)
            }
            _ => break,
        };
    }
    let found = passed.map(|p| {
        let r = probes
            .iter()
            .rev()
            .find(|q| q.0.full && q.0.pass && q.0.ts_ns == p)
            .expect("the passing full run is kept")
            .1
            .clone();
        (p, r)
    });
    Ok(SearchOutcome { found, probes })
}

/// What a [`grid_bisect`] found: the shortest passing `Ts` of its probes (`None`: none passed), and
/// every probe.
#[derive(Debug, Clone)]
pub struct GridOutcome {
    /// The shortest `Ts` that passed, ns.
    pub found: Option<u64>,
    /// Every probe in the order run.
    pub probes: Vec<ProbePoint>,
}

/// Points per decade of the rounds' grid of sampling times: Renard's R20 series, each point 12.2 %
/// above the one before. Every run of `bench min-ts` probes the same points, so two runs' round answers
/// land on the same values, not on values that depend on where each run's search happened to stop.
pub const GRID_PER_DECADE: i32 = 20;

/// The grid's sampling times within `[lo_ns, hi_ns]`, ascending: `1 us x 10^(k / 20)` for whole `k`,
/// rounded to the nanosecond (so 1 000, 1 122, 1 259, ... 10 000, 11 220 ns). Empty when the range holds
/// no point (or `lo_ns > hi_ns`).
pub fn grid_points(lo_ns: u64, hi_ns: u64) -> Vec<u64> {
    if lo_ns == 0 || lo_ns > hi_ns {
        return Vec::new();
    }
    let at =
        |k: i32| (1_000.0 * 10f64.powf(f64::from(k) / f64::from(GRID_PER_DECADE))).round() as u64;
    let per = f64::from(GRID_PER_DECADE);
    // a small slack either side, then the exact test on the rounded values
    let k_lo = ((lo_ns as f64 / 1_000.0).log10() * per).floor() as i32 - 1;
    let k_hi = ((hi_ns as f64 / 1_000.0).log10() * per).ceil() as i32 + 1;
    (k_lo..=k_hi)
        .map(at)
        .filter(|&t| (lo_ns..=hi_ns).contains(&t))
        .collect()
}

/// A bisection over `points` (ascending sampling times, ns) for the shortest one that passes (`probe`'s
/// ratio at or below `miss_ratio`; each probe runs `cycles(ts_ns)` periods): as if a point below the first
/// failed and a point above the last passed, it probes the middle of what is left and keeps the half
/// that holds the change, `ceil(log2(points + 1))` probes in all. The answer is the lowest point seen to
/// pass above the highest seen to fail; `None` when every probe failed (the answer is above the last
/// point). It assumes the ratio falls with `Ts`; where it does not (a host's bursts), it lands on one of
/// the changes, which is why a round's value is one sample and the rounds' median the answer
/// (`bench min-ts`'s round answers).
///
/// # Errors
/// The first error of `probe`.
pub fn grid_bisect<E>(
    points: &[u64],
    miss_ratio: f64,
    cycles: impl Fn(u64) -> u64,
    mut probe: impl FnMut(u64, u64) -> Result<f64, E>,
) -> Result<GridOutcome, E> {
    let mut probes = Vec::new();
    // `fail` is the index of a point known (or taken) to fail, `pass` of one known (or taken) to pass
    let (mut fail, mut pass) = (-1i64, points.len() as i64);
    while pass - fail > 1 {
        let mid = fail + (pass - fail) / 2;
        let ts = points[mid as usize];
        let c = cycles(ts);
        let miss = probe(ts, c)?;
        let ok = miss <= miss_ratio;
        probes.push(ProbePoint {
            ts_ns: ts,
            cycles: c,
            miss_ratio: miss,
            pass: ok,
            full: false,
        });
        if ok {
            pass = mid;
        } else {
            fail = mid;
        }
    }
    Ok(GridOutcome {
        found: points.get(pass as usize).copied(),
        probes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SearchSpec {
        SearchSpec {
            start_ns: 20_000,
            min_ns: 500,
            max_ns: 10_000_000,
            resolution: 0.05,
            miss_ratio: 1e-3,
            cycles: 1_000_000,
            coarse_cycles: 100_000,
            coarse_max_ns: 1_000_000_000,
            max_full_runs: MAX_FULL_RUNS,
            full_max_ns: u64::MAX,
        }
    }

    /// A loop that misses every period below 3.7 us and none above: the answer is within 5 % above 3.7 us,
    /// and the reported point is a full-length run.
    #[test]
    fn finds_a_step_within_the_resolution() {
        let threshold = 3_700u64;
        let out = search(
            &spec(),
            |ts, _c| Ok::<_, ()>((if ts >= threshold { 0.0 } else { 1.0 }, ts)),
            |_, _, _| {},
        )
        .unwrap();
        let (ts, r) = out.found.unwrap();
        assert_eq!(ts, r);
        assert!(
            ts >= threshold && ts as f64 <= threshold as f64 * 1.05,
            "{ts}"
        );
        let last = out.probes.last().unwrap().0;
        assert!(last.full && last.pass && last.cycles == 1_000_000);
        // only the confirmation ran long
        assert_eq!(out.probes.iter().filter(|p| p.0.full).count(), 1);
        assert!(out.probes.len() < 20, "{}", out.probes.len());
    }

    /// Coarse probes that are luckier than the full run: the confirmation steps up until a full run passes.
    #[test]
    fn confirmation_steps_up_when_the_full_run_fails() {
        let out = search(
            &spec(),
            |ts, c| {
                let limit = if c == 1_000_000 { 5_000 } else { 4_600 };
                Ok::<_, ()>((if ts >= limit { 0.0 } else { 1.0 }, ()))
            },
            |_, _, _| {},
        )
        .unwrap();
        let (ts, _) = out.found.unwrap();
        assert!((5_000..=5_300).contains(&ts), "{ts}");
        assert!(out.probes.iter().filter(|p| p.0.full).count() >= 2);
    }

    /// Full runs that need twice the coarse probes' Ts (a long run meets the host's long gaps): the walk
    /// widens its steps past the first few, reaches the full-length limit, and bisects back to within the
    /// resolution above it, with a bounded number of full runs.
    #[test]
    fn confirmation_widens_then_bisects_when_the_full_runs_need_far_more() {
        let out = search(
            &spec(),
            |ts, c| {
                let limit = if c == 1_000_000 { 9_000 } else { 4_600 };
                Ok::<_, ()>((if ts >= limit { 0.0 } else { 1.0 }, ts))
            },
            |_, _, _| {},
        )
        .unwrap();
        let (ts, r) = out.found.unwrap();
        assert_eq!(ts, r, "the result kept is the passing full run's");
        assert!(ts >= 9_000 && ts as f64 <= 9_000.0 * 1.05, "{ts}");
        let full = out.probes.iter().filter(|p| p.0.full).count();
        assert!((5..=MAX_FULL_RUNS).contains(&full), "{full}");
        // every full run below the limit failed, every one at or above it passed
        for (p, _) in out.probes.iter().filter(|p| p.0.full) {
            assert_eq!(p.pass, p.ts_ns >= 9_000, "{p:?}");
        }
    }

    /// Full runs fail everywhere below max_ns: the walk goes no further than the bound, and gives up.
    #[test]
    fn confirmation_gives_up_at_the_bound() {
        let out = search(
            &spec(),
            |ts, c| {
                Ok::<_, ()>((
                    if c == 1_000_000 || ts < 4_600 {
                        1.0
                    } else {
                        0.0
                    },
                    (),
                ))
            },
            |_, _, _| {},
        )
        .unwrap();
        assert!(out.found.is_none());
        let full: Vec<u64> = out
            .probes
            .iter()
            .filter(|p| p.0.full)
            .map(|p| p.0.ts_ns)
            .collect();
        assert!(full.len() <= MAX_FULL_RUNS);
        assert!(full.windows(2).all(|w| w[1] > w[0]), "{full:?}");
        assert!(full.iter().all(|&t| t <= 10_000_000));
    }

    /// A full run's length: `cycles` while they fit `full_max_ns`, then that loop time, never fewer than a
    /// steering probe's cycles.
    #[test]
    fn full_runs_are_bounded_in_loop_time() {
        let s = SearchSpec {
            full_max_ns: 1_000_000_000,
            ..spec()
        };
        assert_eq!(s.full_at(500), 1_000_000); // 0.5 ms of loop time: all of cycles
        assert_eq!(s.full_at(5_000), 200_000); // 1 s at 5 us
        assert_eq!(s.full_at(20_000), 100_000); // 50 000 by time, but never below coarse_cycles
        assert_eq!(spec().full_at(100_000), 1_000_000); // u64::MAX: always cycles
    }

    /// Nothing passes up to max_ns: no answer, and the search stops at the bound.
    #[test]
    fn reports_nothing_when_even_the_longest_period_fails() {
        let out = search(&spec(), |_, _| Ok::<_, ()>((0.5, ())), |_, _, _| {}).unwrap();
        assert!(out.found.is_none());
        assert_eq!(out.probes.last().unwrap().0.ts_ns, 10_000_000);
    }

    /// A monotone ratio crossing the threshold: the answer is where the ratio crosses 1e-3.
    #[test]
    fn finds_the_threshold_crossing_of_a_smooth_ratio() {
        // miss ratio exp(-(ts - 2000)/200): crosses 1e-3 at 2000 + 200 ln 1000 = 3381.6 ns
        let f = |ts: u64| (-((ts as f64) - 2000.0) / 200.0).exp().min(1.0);
        let out = search(&spec(), |ts, _| Ok::<_, ()>((f(ts), ())), |_, _, _| {}).unwrap();
        let (ts, _) = out.found.unwrap();
        assert!(ts as f64 >= 3381.5 && (ts as f64) < 3381.6 * 1.05, "{ts}");
    }

    /// The grid is R20: 20 points a decade, 12.2 % apart, the decade's ends exact, nothing outside the range.
    #[test]
    fn the_grid_is_r20_within_the_range() {
        let g = grid_points(1_000, 10_000);
        assert_eq!(g.len(), 21, "{g:?}");
        assert_eq!((g[0], g[20]), (1_000, 10_000));
        assert_eq!(&g[1..4], &[1_122, 1_259, 1_413]);
        for w in g.windows(2) {
            let r = w[1] as f64 / w[0] as f64;
            assert!((r - 10f64.powf(0.05)).abs() < 1e-3, "{w:?}");
        }
        assert_eq!(grid_points(1_001, 1_121), Vec::<u64>::new());
        assert_eq!(grid_points(5_000, 4_000), Vec::<u64>::new());
        let g = grid_points(3_333, 25_000);
        assert!(g[0] >= 3_333 && *g.last().unwrap() <= 25_000, "{g:?}");
    }

    /// On a loop that passes from a threshold up, the bisection lands on the first grid point at or above
    /// it in ceil(log2(n + 1)) probes; all passing gives the lowest point, all failing none.
    #[test]
    fn the_bisection_finds_the_first_passing_point() {
        let g = grid_points(2_000, 20_000);
        let n = g.len();
        let want_probes = (n as f64 + 1.0).log2().ceil() as usize;
        for (i, &threshold) in g.iter().enumerate() {
            let out = grid_bisect(
                &g,
                1e-3,
                |_| 100,
                |ts, _| Ok::<_, ()>(if ts >= threshold { 0.0 } else { 1.0 }),
            )
            .unwrap();
            assert_eq!(out.found, Some(g[i]), "threshold {threshold}");
            assert!(out.probes.len() <= want_probes, "{:?}", out.probes);
            // every probe's verdict agrees with the threshold
            for p in &out.probes {
                assert_eq!(p.pass, p.ts_ns >= threshold);
            }
        }
        let all_fail = grid_bisect(&g, 1e-3, |_| 100, |_, _| Ok::<_, ()>(1.0)).unwrap();
        assert_eq!(all_fail.found, None);
        assert_eq!(all_fail.probes.len(), want_probes);
        let empty = grid_bisect(&[], 1e-3, |_| 100, |_, _| Ok::<_, ()>(0.0)).unwrap();
        assert_eq!((empty.found, empty.probes.len()), (None, 0));
    }
}
