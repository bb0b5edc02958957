//! The statistics of the benchmarks' rounds: medians, distribution-free confidence intervals of a median
//! from order statistics, the two-sided sign test, Holm's step-down correction over the comparisons made,
//! and the seeded shuffle that orders each round.
//!
//! A round is one run of every configuration (`docs/benchmarks.md`, "Method"): the figures of one round
//! are one sample each, and the rounds are the level where the host's variance lives (Kalibera and Jones),
//! so the intervals are over rounds, not periods. They assume nothing about the figures' distribution
//! (order statistics and the sign test only need the rounds to be independent draws of the same host), which
//! is also why they are wide: with `n` rounds the widest interval, `[min, max]`, covers the median with
//! `1 - 2^(1-n)` (96.9 % for 6 rounds).

use serde::Serialize;

/// The confidence asked of an interval and the family-wise error rate of the comparisons.
pub const CONFIDENCE: f64 = 0.95;

/// `P(X <= k)` for `X ~ Binomial(n, 1/2)`.
pub fn binomial_half_cdf(n: usize, k: usize) -> f64 {
    if k >= n {
        return 1.0;
    }
    // sum of C(n, i) / 2^n, built up term by term in f64 (n is a number of rounds: small)
    let mut term = 0.5f64.powi(n as i32); // C(n, 0) / 2^n
    let mut sum = term;
    for i in 0..k {
        term *= (n - i) as f64 / (i + 1) as f64;
        sum += term;
    }
    sum.min(1.0)
}

/// The median of `v` (the mean of the two middle values for an even count); `None` for no values.
pub fn median(v: &[f64]) -> Option<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    })
}

/// The order statistics `(k, coverage)` of the interval `[X_(k), X_(n+1-k)]` (1-based) for the median of
/// `n` samples: the largest `k` whose coverage `1 - 2 P(Bin(n, 1/2) <= k - 1)` is at least `confidence`,
/// or `k = 1` (`[min, max]`) with its smaller coverage when even that falls short. `None` for `n = 0`.
pub fn median_interval_rank(n: usize, confidence: f64) -> Option<(usize, f64)> {
    if n == 0 {
        return None;
    }
    let coverage = |k: usize| 1.0 - 2.0 * binomial_half_cdf(n, k - 1);
    let mut best = (1, coverage(1));
    let mut k = 2;
    while 2 * k <= n + 1 {
        let c = coverage(k);
        if c >= confidence {
            best = (k, c);
            k += 1;
        } else {
            break;
        }
    }
    Some(best)
}

/// A figure over rounds: its median, the order-statistic interval of the median, and its coverage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// The median over the rounds that measured it.
    pub median: f64,
    /// `[low, high]`: the interval of the median from order statistics.
    pub ci95: [f64; 2],
    /// How many rounds measured it.
    pub n: usize,
    /// The probability that the interval covers the true median (at least 0.95 from 6 rounds on; below
    /// that the interval is `[min, max]` and its coverage smaller).
    pub coverage: f64,
}

impl Stat {
    /// The statistic of `v` (NaNs left out); `None` when nothing is left.
    pub fn of(v: &[f64]) -> Option<Stat> {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
        s.sort_by(f64::total_cmp);
        let n = s.len();
        let (k, coverage) = median_interval_rank(n, CONFIDENCE)?;
        Some(Stat {
            median: median(&s)?,
            ci95: [s[k - 1], s[n - k]],
            n,
            coverage,
        })
    }

    /// The `(key, key_ci95)` pair a result carries of a statistic: its median and interval (both none
    /// when no round measured it).
    pub fn pair(s: Option<Stat>) -> (Option<f64>, Option<[f64; 2]>) {
        (s.map(|s| s.median), s.map(|s| s.ci95))
    }
}

/// `median [low, high]` to 2 decimals as a summary prints a figure over rounds (`median` alone
/// without an interval, `-` without a median).
pub fn median_in_interval(median: Option<f64>, ci95: Option<[f64; 2]>) -> String {
    match (median, ci95) {
        (Some(v), Some(c)) => format!("{v:.2} [{:.2}, {:.2}]", c[0], c[1]),
        (Some(v), None) => format!("{v:.2}"),
        _ => "-".into(),
    }
}

/// The two-sided sign test of "the median of `v` is `m0`": `2 P(Bin(n', 1/2) <= min(above, below))`
/// (capped at 1), over the `n'` values not equal to `m0`. 1 when no value differs.
pub fn sign_test_p(v: &[f64], m0: f64) -> f64 {
    let above = v.iter().filter(|x| **x > m0).count();
    let below = v.iter().filter(|x| **x < m0).count();
    let n = above + below;
    if n == 0 {
        return 1.0;
    }
    (2.0 * binomial_half_cdf(n, above.min(below))).min(1.0)
}

/// Holm's step-down adjusted p-values of `p` (same order): the `i`-th smallest becomes
/// `max over j <= i of min(1, (m - j + 1) p_(j))`. A hypothesis is rejected at family-wise level `alpha`
/// when its adjusted p-value is at most `alpha`.
pub fn holm_adjust(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut idx: Vec<usize> = (0..m).collect();
    idx.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let mut out = vec![1.0; m];
    let mut run = 0.0f64;
    for (j, &i) in idx.iter().enumerate() {
        let adj = ((m - j) as f64 * p[i]).min(1.0);
        run = run.max(adj);
        out[i] = run;
    }
    out
}

/// The fewest rounds with which one of `m` comparisons can come out significant at family-wise level
/// `alpha` under Holm with the sign test: the smallest `n` with `2^(1-n) <= alpha / m`.
pub fn rounds_needed(m: usize, alpha: f64) -> usize {
    let mut n = 1;
    while 2f64.powi(1 - n as i32) > alpha / m.max(1) as f64 && n < 64 {
        n += 1;
    }
    n
}

/// A small seeded generator (splitmix64): the order of each round, reproducible from the seed in the JSON.
#[derive(Debug, Clone)]
pub struct SplitMix(u64);

impl SplitMix {
    /// Seeded.
    pub fn new(seed: u64) -> SplitMix {
        SplitMix(seed)
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A permutation of `0..n` (Fisher-Yates).
    pub fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = (self.next_u64() % (i as u64 + 1)) as usize;
            v.swap(i, j);
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// C(n, k) exactly, for the binomial checks (independent of the running-product code above).
    fn choose(n: u64, k: u64) -> u64 {
        (1..=k).fold(1u64, |acc, i| acc * (n + 1 - i) / i)
    }

    #[test]
    fn medians_of_known_sets() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[7.0]), Some(7.0));
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[f64::NAN, 5.0, 1.0]), Some(3.0));
    }

    #[test]
    fn binomial_cdf_matches_counted_coefficients() {
        for n in 1..=20u64 {
            let mut sum = 0u64;
            for k in 0..=n {
                sum += choose(n, k);
                let want = sum as f64 / 2f64.powi(n as i32);
                let got = binomial_half_cdf(n as usize, k as usize);
                assert!((got - want).abs() < 1e-12, "n {n} k {k}: {got} vs {want}");
            }
        }
    }

    /// With 6 rounds [min, max] covers the median with 1 - 2/64 = 96.875 %; [X_(2), X_(5)] only with
    /// 1 - 2 * 7/64 = 78.1 %, so k = 1. With 5 rounds no interval reaches 95 %: [min, max], 93.75 %.
    /// With 10: k = 2, 1 - 2 * 11/1024 = 97.85 % (k = 3 gives 89.1 %).
    #[test]
    fn order_statistic_coverage_from_the_binomial() {
        let cov = |n: u64, k: u64| {
            let tail: u64 = (0..k).map(|i| choose(n, i)).sum();
            1.0 - 2.0 * tail as f64 / 2f64.powi(n as i32)
        };
        let (k, c) = median_interval_rank(6, 0.95).unwrap();
        assert_eq!(k, 1);
        assert!((c - 0.968_75).abs() < 1e-12 && (c - cov(6, 1)).abs() < 1e-12);
        let (k, c) = median_interval_rank(5, 0.95).unwrap();
        assert_eq!(k, 1);
        assert!((c - 0.9375).abs() < 1e-12);
        let (k, c) = median_interval_rank(10, 0.95).unwrap();
        assert_eq!(k, 2);
        assert!((c - cov(10, 2)).abs() < 1e-12 && c >= 0.95 && cov(10, 3) < 0.95);
        for n in 1..=30u64 {
            let (k, c) = median_interval_rank(n as usize, 0.95).unwrap();
            assert!((c - cov(n, k as u64)).abs() < 1e-12, "n {n}");
            // the largest k that reaches 95 % (or 1 when none does)
            if c >= 0.95 && 2 * (k as u64 + 1) <= n + 1 {
                assert!(cov(n, k as u64 + 1) < 0.95, "n {n}");
            }
        }
        assert!(median_interval_rank(0, 0.95).is_none());
    }

    #[test]
    fn stat_is_the_median_and_its_order_statistics() {
        let s = Stat::of(&[5.0, 1.0, 4.0, 2.0, 6.0, 3.0]).unwrap();
        assert_eq!(s.median, 3.5);
        assert_eq!(s.ci95, [1.0, 6.0]);
        assert_eq!(s.n, 6);
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        let s = Stat::of(&v).unwrap();
        assert_eq!(s.ci95, [2.0, 9.0]);
        assert!(Stat::of(&[]).is_none());
    }

    /// The sign test: 6 of 6 above gives 2/64; 5 of 6 gives 2 * 7/64.
    #[test]
    fn sign_test_by_hand() {
        assert!((sign_test_p(&[1.1, 1.2, 1.3, 1.4, 1.5, 1.6], 1.0) - 2.0 / 64.0).abs() < 1e-12);
        assert!((sign_test_p(&[0.9, 1.2, 1.3, 1.4, 1.5, 1.6], 1.0) - 14.0 / 64.0).abs() < 1e-12);
        assert_eq!(sign_test_p(&[1.0, 1.0], 1.0), 1.0);
    }

    /// Holm on the textbook example (Holm 1979, as in most texts): p = 0.01, 0.04, 0.03, 0.005 at
    /// alpha 0.05: 0.005 * 4 = 0.02 and 0.01 * 3 = 0.03 are rejected, 0.03 * 2 = 0.06 stops the procedure;
    /// the adjusted values are 0.03, 0.06, 0.06, 0.02.
    #[test]
    fn holm_textbook_example() {
        let adj = holm_adjust(&[0.01, 0.04, 0.03, 0.005]);
        let want = [0.03, 0.06, 0.06, 0.02];
        for (a, w) in adj.iter().zip(want) {
            assert!((a - w).abs() < 1e-12, "{adj:?}");
        }
        let rejected: Vec<bool> = adj.iter().map(|a| *a <= 0.05).collect();
        assert_eq!(rejected, [true, false, false, true]);
        assert!(holm_adjust(&[]).is_empty());
        assert_eq!(holm_adjust(&[0.7]), vec![0.7]);
    }

    #[test]
    fn rounds_needed_for_m_comparisons() {
        // one comparison: 2^(1-n) <= 0.05 from n = 6 (0.031)
        assert_eq!(rounds_needed(1, 0.05), 6);
        // eight: 2^(1-n) <= 0.00625 from n = 9 (0.0039)
        assert_eq!(rounds_needed(8, 0.05), 9);
    }

    #[test]
    fn the_shuffle_is_a_seeded_permutation() {
        let a = SplitMix::new(7).permutation(13);
        let b = SplitMix::new(7).permutation(13);
        assert_eq!(a, b);
        let mut s = a.clone();
        s.sort_unstable();
        assert_eq!(s, (0..13).collect::<Vec<_>>());
        let mut g = SplitMix::new(7);
        let rounds: Vec<Vec<usize>> = (0..6).map(|_| g.permutation(13)).collect();
        assert!(rounds.windows(2).any(|w| w[0] != w[1]));
    }
}
