//! The offset between two hosts' clocks from round trips, as NTP computes it (RFC 5905, section 8).
//!
//! A round trip has four instants: `t0` the client sends (client's clock), `t1` the server receives
//! and `t2` it answers (server's clock), `t3` the client receives (client's clock). With the server's
//! clock `theta` ahead of the client's, a forward one-way delay `a` and a backward one `b`:
//!
//! ```text
//! offset = ((t1 - t0) + (t2 - t3)) / 2 = theta + (a - b) / 2
//! delay  =  (t3 - t0) - (t2 - t1)      = a + b
//! ```
//!
//! so the offset's error is half the asymmetry `(a - b) / 2`, never more than half the round trip's
//! delay: the estimate's uncertainty. Of several round trips the one with the least delay bounds the
//! offset best and is kept (NTP's clock filter, without its dispersion and ageing). Everything here is
//! an *estimate*: a one-way delay computed with it is estimated, never measured, and is to be reported
//! with its uncertainty.

/// One round trip's four instants, ns: `t0`, `t3` on the client's clock, `t1`, `t2` on the server's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RoundTrip {
    /// The client sent the request (client's clock), ns.
    pub t0_ns: u64,
    /// The server received it (server's clock), ns.
    pub t1_ns: u64,
    /// The server sent the answer (server's clock), ns.
    pub t2_ns: u64,
    /// The client received the answer (client's clock), ns.
    pub t3_ns: u64,
}

impl RoundTrip {
    /// The offset estimate, server's clock minus client's, ns: `((t1 - t0) + (t2 - t3)) / 2`, rounded
    /// toward zero (half a nanosecond at most).
    pub fn offset_ns(&self) -> i64 {
        let (t0, t1, t2, t3) = self.wide();
        clamp_i64(((t1 - t0) + (t2 - t3)) / 2)
    }

    /// The round trip's delay, ns: `(t3 - t0) - (t2 - t1)`, the time on the wire both ways; `None`
    /// when it is negative (the server's turnaround longer than the client's wait: instants that are
    /// not of one round trip) or above `u64::MAX`.
    pub fn delay_ns(&self) -> Option<u64> {
        let (t0, t1, t2, t3) = self.wide();
        u64::try_from((t3 - t0) - (t2 - t1)).ok()
    }

    fn wide(&self) -> (i128, i128, i128, i128) {
        (
            i128::from(self.t0_ns),
            i128::from(self.t1_ns),
            i128::from(self.t2_ns),
            i128::from(self.t3_ns),
        )
    }
}

fn clamp_i64(v: i128) -> i64 {
    i64::try_from(v).unwrap_or(if v < 0 { i64::MIN } else { i64::MAX })
}

/// The offset estimated from the round trip with the least delay.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct OffsetEstimate {
    /// Server's clock minus client's, ns (estimated).
    pub offset_ns: i64,
    /// Half the kept round trip's delay, rounded up, ns: the true offset lies within
    /// `offset_ns +- uncertainty_ns` whatever the asymmetry.
    pub uncertainty_ns: u64,
    /// The kept round trip's delay, ns.
    pub delay_ns: u64,
    /// Its index among the round trips given.
    pub kept: usize,
    /// How many round trips were given.
    pub samples: usize,
    /// How many of them had a negative delay and were left out.
    pub rejected: usize,
}

impl OffsetEstimate {
    /// A server-clock instant `server_ns` on the client's clock, ns, with the estimate's uncertainty.
    pub fn to_client_ns(&self, server_ns: u64) -> (i128, u64) {
        (
            i128::from(server_ns) - i128::from(self.offset_ns),
            self.uncertainty_ns,
        )
    }
}

/// No offset can be estimated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum OffsetError {
    /// No round trip was given.
    #[error("no round trip to estimate a clock offset from")]
    NoSamples,
    /// Every round trip had a negative delay.
    #[error(
        "all {samples} round trips had a negative delay (their instants are not of one round trip)"
    )]
    AllRejected {
        /// How many were given.
        samples: usize,
    },
}

/// The offset from the round trip with the least delay of `trips` (the first of equals).
///
/// # Errors
/// [`OffsetError::NoSamples`] for none; [`OffsetError::AllRejected`] when no round trip has a
/// delay of 0 or more.
pub fn estimate_offset(trips: &[RoundTrip]) -> Result<OffsetEstimate, OffsetError> {
    if trips.is_empty() {
        return Err(OffsetError::NoSamples);
    }
    let mut best: Option<(usize, u64)> = None;
    let mut rejected = 0;
    for (i, t) in trips.iter().enumerate() {
        match t.delay_ns() {
            Some(d) => {
                if best.is_none_or(|(_, b)| d < b) {
                    best = Some((i, d));
                }
            }
            None => rejected += 1,
        }
    }
    let (kept, delay_ns) = best.ok_or(OffsetError::AllRejected {
        samples: trips.len(),
    })?;
    Ok(OffsetEstimate {
        offset_ns: trips[kept].offset_ns(),
        uncertainty_ns: delay_ns.div_ceil(2),
        delay_ns,
        kept,
        samples: trips.len(),
        rejected,
    })
}

/// How many round trips a [`SampleRecord`] keeps at most (32 bytes each: 1 MiB, allocated once). At one
/// round trip every 50 ms (the control channel's state relay) it holds 27 minutes in full; after that
/// it is halved each time it fills, so a run of hours keeps one sample per 2, 4, ... round trips.
pub const RECORD_CAP: usize = 1 << 15;

/// A bounded record of the round trips of a run, preallocated: every round trip is kept until the
/// record holds its cap; then it is halved (of each two neighbours the one with the least delay is
/// kept, as NTP's clock filter keeps the least-delay sample) and from then on each kept sample is the
/// least-delay one of [`SampleRecord::window`] consecutive round trips (2, 4, 8, ...). It never grows
/// past its cap; a round trip with a negative delay is counted and not kept.
#[derive(Debug, Clone)]
pub struct SampleRecord {
    kept: Vec<RoundTrip>,
    cap: usize,
    window: u64,
    pending: Option<(RoundTrip, u64)>,
    pending_n: u64,
    seen: u64,
    rejected: u64,
}

impl SampleRecord {
    /// An empty record of at most `cap` samples (at least 2, rounded up to an even number), allocated
    /// here.
    pub fn with_capacity(cap: usize) -> SampleRecord {
        let cap = cap.max(2).next_multiple_of(2);
        SampleRecord {
            kept: Vec::with_capacity(cap),
            cap,
            window: 1,
            pending: None,
            pending_n: 0,
            seen: 0,
            rejected: 0,
        }
    }

    /// Adds one round trip (no allocation: the record halves itself when full).
    pub fn push(&mut self, trip: RoundTrip) {
        self.seen += 1;
        let Some(d) = trip.delay_ns() else {
            self.rejected += 1;
            return;
        };
        if self.pending.is_none_or(|(_, pd)| d < pd) {
            self.pending = Some((trip, d));
        }
        self.pending_n += 1;
        if self.pending_n >= self.window {
            self.close_window();
        }
    }

    /// Keeps the current window's least-delay round trip, even if the window is not full (at the run's
    /// end: the last partial window is not lost).
    pub fn finish(&mut self) {
        if let Some((trip, _)) = self.pending.take() {
            if self.kept.len() >= self.cap {
                self.halve();
            }
            self.kept.push(trip);
            self.pending_n = 0;
        }
    }

    fn close_window(&mut self) {
        if self.kept.len() >= self.cap {
            // full: the window doubles, and the one being closed goes on collecting into it
            self.halve();
            if self.pending_n < self.window {
                return;
            }
        }
        self.pending_n = 0;
        if let Some((trip, _)) = self.pending.take() {
            self.kept.push(trip);
        }
    }

    fn halve(&mut self) {
        let delay = |t: &RoundTrip| t.delay_ns().unwrap_or(u64::MAX);
        let n = self.kept.len() / 2;
        for i in 0..n {
            let (a, b) = (self.kept[2 * i], self.kept[2 * i + 1]);
            self.kept[i] = if delay(&b) < delay(&a) { b } else { a };
        }
        self.kept.truncate(n);
        self.window = self.window.saturating_mul(2);
    }

    /// The kept round trips, in order.
    pub fn samples(&self) -> &[RoundTrip] {
        &self.kept
    }

    /// How many consecutive round trips each kept sample now stands for (1 until the record first
    /// filled, then 2, 4, ...).
    pub fn window(&self) -> u64 {
        self.window
    }

    /// Round trips given ([`SampleRecord::push`]), kept or not.
    pub fn seen(&self) -> u64 {
        self.seen
    }

    /// Of them, those with a negative delay (not kept).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

/// Round trips per window of the fit's delay filter: of each window of this many consecutive round
/// trips the one with the least delay is kept (NTP's clock filter has 8 stages).
pub const FIT_WINDOW: u64 = 8;

/// The most points the fit takes (windows are widened past [`FIT_WINDOW`] to stay under it): the
/// Theil-Sen slope takes every pair, `n (n - 1) / 2` of them.
pub const MAX_FIT_POINTS: usize = 1024;

/// The fewest windows a drift can be fitted from.
pub const MIN_FIT_POINTS: usize = 3;

/// One point of the fit: a kept round trip's instant, offset and uncertainty.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FitPoint {
    /// Its index among the samples given to [`fit_drift`].
    pub index: usize,
    /// The round trip's middle on the client's clock, `(t0 + t3) / 2`, ns.
    pub t_ns: u64,
    /// Its offset estimate, server's clock minus client's, ns.
    pub offset_ns: i64,
    /// Half its delay, rounded up, ns: the true offset lies within `offset_ns +- uncertainty_ns`.
    pub uncertainty_ns: u64,
}

/// The offset of the server's clock followed over a run: a line fitted to the least-delay sample of
/// each window (NTP's clock filter), by Theil-Sen (the median of the slopes of every pair of points;
/// robust: a window whose best sample was still delayed moves it little, where least squares would
/// follow it). Every figure is an estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct DriftFit {
    /// The points fitted (one per window), in order.
    pub points: Vec<FitPoint>,
    /// Round trips (of the samples given) per window.
    pub window_samples: usize,
    /// The drift, ppm: how many ns the server's clock gains on the client's per second of the
    /// client's (the fitted slope, times 1e6).
    pub drift_ppm: f64,
    /// The drift's 95 % interval if the windows' errors were independent, ppm: Sen's order-statistic
    /// interval of the pairs' slopes (Kendall's tau, normal approximation). They are not (the delays'
    /// asymmetry wanders with the hosts' load): on one machine, where the drift is 0, it left 0 out in
    /// 3 of 10 runs of 10 s. [`DriftFit::drift_bound_ppm`] is the uncertainty to read.
    pub drift_ci95_independent_ppm: [f64; 2],
    /// The drifts of every straight line that passes within every point's uncertainty, ppm: a bound,
    /// not a statistic (a round trip's offset is never further than half its delay from the true one,
    /// so a constant drift lies within it whatever the delays); `None` when no line passes through all
    /// (the drift did not stay constant over the run, or the turnaround's own drift broke a bound).
    pub drift_bound_ppm: Option<[f64; 2]>,
    /// The median of the points' uncertainties, ns: it bounds the error the delays' asymmetry leaves
    /// in the fitted line's level (the median of errors each within its point's bound).
    pub median_uncertainty_ns: u64,
    t_ref: u64,
    y_ref: i64,
    /// Intercepts (at `t_ref`, relative to `y_ref`) for the slope and its interval's two ends, ns.
    level: [f64; 3],
    slopes: [f64; 3],
}

/// Why no drift could be fitted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FitError {
    /// Too few windows.
    #[error("{points} windows of round trips, a drift needs at least {MIN_FIT_POINTS}")]
    TooFew {
        /// How many there were.
        points: usize,
    },
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return 0.0;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// The fit's points: of each `window` consecutive samples (at least 1) the one with the least delay;
/// samples with a negative delay are left out.
pub fn fit_points(samples: &[RoundTrip], window: usize) -> Vec<FitPoint> {
    let window = window.max(1);
    let mut out = Vec::with_capacity(samples.len().div_ceil(window));
    for (w, chunk) in samples.chunks(window).enumerate() {
        let best = chunk
            .iter()
            .enumerate()
            .filter_map(|(i, t)| t.delay_ns().map(|d| (i, d)))
            .min_by_key(|&(i, d)| (d, i));
        if let Some((i, d)) = best {
            let t = &chunk[i];
            out.push(FitPoint {
                index: w * window + i,
                t_ns: t.t0_ns / 2 + t.t3_ns / 2 + (t.t0_ns % 2 + t.t3_ns % 2) / 2,
                offset_ns: t.offset_ns(),
                uncertainty_ns: d.div_ceil(2),
            });
        }
    }
    out
}

/// Fits the offset against time to `samples` (in order), each standing for `stands_for` round trips
/// ([`SampleRecord::window`]): windows of [`FIT_WINDOW`] round trips (more, to keep at most
/// [`MAX_FIT_POINTS`]), the least-delay sample of each ([`fit_points`]), then a Theil-Sen line.
///
/// # Errors
/// [`FitError::TooFew`] when fewer than [`MIN_FIT_POINTS`] windows hold a sample.
pub fn fit_drift(samples: &[RoundTrip], stands_for: u64) -> Result<DriftFit, FitError> {
    let per = (FIT_WINDOW.div_ceil(stands_for.max(1)) as usize).max(1);
    let window = per.max(samples.len().div_ceil(MAX_FIT_POINTS));
    let points = fit_points(samples, window);
    fit_line(points, window)
}

/// The Theil-Sen line through `points` (in time order), with Sen's 95 % interval and the bound.
fn fit_line(points: Vec<FitPoint>, window: usize) -> Result<DriftFit, FitError> {
    let m = points.len();
    if m < MIN_FIT_POINTS {
        return Err(FitError::TooFew { points: m });
    }
    // the earliest instant (a listener's state may echo one of this side's twice: round trips may
    // overlap, and their middles need not be in order)
    let t_ref = points.iter().map(|p| p.t_ns).min().unwrap_or(0);
    let y_ref = points[0].offset_ns;
    let x: Vec<f64> = points.iter().map(|p| (p.t_ns - t_ref) as f64).collect();
    let y: Vec<f64> = points
        .iter()
        .map(|p| (i128::from(p.offset_ns) - i128::from(y_ref)) as f64)
        .collect();
    let u: Vec<f64> = points.iter().map(|p| p.uncertainty_ns as f64).collect();
    let mut slopes = Vec::with_capacity(m * (m - 1) / 2);
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut feasible = true;
    for i0 in 0..m {
        for j0 in i0 + 1..m {
            let (i, j) = if x[j0] >= x[i0] { (i0, j0) } else { (j0, i0) };
            let dx = x[j] - x[i];
            if dx > 0.0 {
                slopes.push((y[j] - y[i]) / dx);
                lo = lo.max(((y[j] - u[j]) - (y[i] + u[i])) / dx);
                hi = hi.min(((y[j] + u[j]) - (y[i] - u[i])) / dx);
            } else if (y[j] - y[i]).abs() > u[i] + u[j] {
                feasible = false;
            }
        }
    }
    if slopes.len() < 2 {
        return Err(FitError::TooFew { points: m });
    }
    let n = slopes.len() as f64;
    let b = median(&mut slopes); // sorts them
    let mf = m as f64;
    let c = 1.959_964 * (mf * (mf - 1.0) * (2.0 * mf + 5.0) / 18.0).sqrt();
    let last = slopes.len() - 1;
    let lo_i = (((n - c) / 2.0).floor() as isize - 1).clamp(0, last as isize) as usize;
    let hi_i = (((n + c) / 2.0).ceil() as isize).clamp(0, last as isize) as usize;
    let (b_lo, b_hi) = (slopes[lo_i].min(b), slopes[hi_i].max(b));
    let level_of = |s: f64| {
        let mut r: Vec<f64> = x.iter().zip(&y).map(|(x, y)| y - s * x).collect();
        median(&mut r)
    };
    let mut us: Vec<f64> = u.clone();
    let median_u = median(&mut us);
    let bound = (feasible && lo <= hi).then_some([lo * 1e6, hi * 1e6]);
    Ok(DriftFit {
        window_samples: window,
        drift_ppm: b * 1e6,
        drift_ci95_independent_ppm: [b_lo * 1e6, b_hi * 1e6],
        drift_bound_ppm: bound,
        median_uncertainty_ns: median_u.ceil() as u64,
        t_ref,
        y_ref,
        level: [level_of(b), level_of(b_lo), level_of(b_hi)],
        slopes: [b, b_lo, b_hi],
        points,
    })
}

impl DriftFit {
    /// The fitted offset at the client's instant `t_ns` (server's clock minus client's, ns) and its
    /// uncertainty, ns: the median of the points' uncertainties (the asymmetry's share) plus the most
    /// the slope's 95 % interval moves the line at `t_ns`. An estimate.
    pub fn offset_at(&self, t_ns: u64) -> (i64, u64) {
        let dt = t_ns as f64 - self.t_ref as f64;
        let at = |k: usize| self.level[k] + self.slopes[k] * dt;
        let mid = at(0);
        let spread = (at(1) - mid).abs().max((at(2) - mid).abs());
        let off = i128::from(self.y_ref) + mid.round() as i128;
        (
            clamp_i64(off),
            (spread + self.median_uncertainty_ns as f64).ceil() as u64,
        )
    }

    /// The offsets at the client's instant `t_ns` of every straight line that passes within every
    /// point's uncertainty (as [`DriftFit::drift_bound_ppm`]), ns: a bound on the true offset there,
    /// if the drift was constant; `None` when no line passes through all.
    pub fn offset_bound_at(&self, t_ns: u64) -> Option<[i64; 2]> {
        let [b_lo, b_hi] = self.drift_bound_ppm.map(|b| [b[0] * 1e-6, b[1] * 1e-6])?;
        let xe = t_ns as f64 - self.t_ref as f64;
        let pts: Vec<(f64, f64, f64)> = self
            .points
            .iter()
            .map(|p| {
                (
                    p.t_ns as f64 - self.t_ref as f64 - xe,
                    (i128::from(p.offset_ns) - i128::from(self.y_ref)) as f64,
                    p.uncertainty_ns as f64,
                )
            })
            .collect();
        // for a slope b the lines through every interval reach [max(y - u - b x), min(y + u - b x)] at
        // the instant (x from it): the lower end is convex in b, the upper concave, so a ternary search
        // over the slopes' bound finds the extremes
        let lower = |b: f64| {
            pts.iter()
                .map(|&(x, y, u)| y - u - b * x)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let upper = |b: f64| {
            pts.iter()
                .map(|&(x, y, u)| y + u - b * x)
                .fold(f64::INFINITY, f64::min)
        };
        let least = |f: &dyn Fn(f64) -> f64| {
            let (mut a, mut b) = (b_lo, b_hi);
            for _ in 0..200 {
                let (m1, m2) = (a + (b - a) / 3.0, b - (b - a) / 3.0);
                if f(m1) <= f(m2) {
                    b = m2;
                } else {
                    a = m1;
                }
            }
            f((a + b) / 2.0).min(f(b_lo)).min(f(b_hi))
        };
        let lo = least(&lower);
        let hi = -least(&|b| -upper(b));
        let at = |v: f64| clamp_i64(i128::from(self.y_ref) + v as i128);
        Some([at(lo.floor()), at(hi.ceil())])
    }

    /// The point whose offset departs most from `start_ns` (the start's estimate): its offset minus
    /// `start_ns`, ns, and its uncertainty.
    pub fn largest_departure(&self, start_ns: i64) -> (i64, u64) {
        self.points
            .iter()
            .map(|p| {
                (
                    clamp_i64(i128::from(p.offset_ns) - i128::from(start_ns)),
                    p.uncertainty_ns,
                )
            })
            .max_by_key(|&(d, _)| d.unsigned_abs())
            .unwrap_or((0, 0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::netdelay::SplitMix64;

    /// A round trip from a client instant `t` with the server `theta` ahead, forward delay `a`,
    /// turnaround `p`, backward delay `b` (ns).
    fn trip(t: u64, theta: i64, a: u64, p: u64, b: u64) -> RoundTrip {
        let t1 = (i128::from(t + a) + i128::from(theta)) as u64;
        RoundTrip {
            t0_ns: t,
            t1_ns: t1,
            t2_ns: t1 + p,
            t3_ns: t + a + p + b,
        }
    }

    #[test]
    fn symmetric_delays_give_the_offset_exactly() {
        for theta in [-5_000_000_000i64, -1, 0, 7, 123_456_789] {
            let r = trip(10_000_000_000, theta, 40_000, 3_000, 40_000);
            assert_eq!(r.offset_ns(), theta);
            assert_eq!(r.delay_ns(), Some(80_000));
        }
    }

    #[test]
    fn the_error_is_half_the_asymmetry_within_half_the_delay() {
        let theta = 2_500_000i64;
        for (a, b) in [
            (10_000u64, 30_000u64),
            (50_000, 2_000),
            (0, 100_000),
            (1, 0),
        ] {
            let r = trip(1_000_000_000, theta, a, 777, b);
            let err = r.offset_ns() - theta;
            // (a - b) / 2, rounded toward zero as the estimate is.
            let half = (a as i64 - b as i64) / 2;
            assert!(
                (err - half).abs() <= 1,
                "a {a} b {b}: error {err}, half asymmetry {half}"
            );
            let d = r.delay_ns().unwrap();
            assert_eq!(d, a + b);
            assert!(err.unsigned_abs() <= d.div_ceil(2));
        }
    }

    #[test]
    fn the_least_delay_is_kept_and_bounds_the_true_offset() {
        let theta = -42_000i64;
        let trips = [
            trip(1_000_000, theta, 90_000, 1_000, 10_000),
            trip(2_000_000, theta, 12_000, 1_000, 8_000), // least delay: 20 us
            trip(3_000_000, theta, 5_000, 1_000, 60_000),
        ];
        let e = estimate_offset(&trips).unwrap();
        assert_eq!((e.kept, e.delay_ns, e.uncertainty_ns), (1, 20_000, 10_000));
        assert_eq!(e.offset_ns, theta + 2_000);
        assert!((e.offset_ns - theta).unsigned_abs() <= e.uncertainty_ns);
        assert_eq!((e.samples, e.rejected), (3, 0));
        let (c, u) = e.to_client_ns(1_000_000);
        assert_eq!((c, u), (1_000_000 - i128::from(theta + 2_000), 10_000));
    }

    #[test]
    fn negative_delays_are_rejected_and_none_is_an_error() {
        let bad = RoundTrip {
            t0_ns: 100,
            t1_ns: 0,
            t2_ns: 1_000,
            t3_ns: 200,
        };
        assert_eq!(bad.delay_ns(), None);
        assert_eq!(estimate_offset(&[]), Err(OffsetError::NoSamples));
        assert_eq!(
            estimate_offset(&[bad, bad]),
            Err(OffsetError::AllRejected { samples: 2 })
        );
        let good = trip(5_000, 10, 100, 0, 100);
        let e = estimate_offset(&[bad, good]).unwrap();
        assert_eq!((e.kept, e.rejected, e.offset_ns), (1, 1, 10));
        // Extreme instants do not overflow.
        let r = RoundTrip {
            t0_ns: 0,
            t1_ns: u64::MAX,
            t2_ns: u64::MAX,
            t3_ns: 0,
        };
        assert_eq!(r.offset_ns(), i64::MAX);
        assert_eq!(r.delay_ns(), Some(0));
    }

    /// Exponential with mean `mean`, from the delay stage's seeded generator.
    fn exp(r: &mut SplitMix64, mean: f64) -> f64 {
        -mean * (1.0 - r.unit()).ln()
    }

    /// A server `theta0_ns` ahead at client time 0, gaining `ppm` per second of the client's.
    fn theta(t: f64, theta0_ns: f64, ppm: f64) -> f64 {
        theta0_ns + ppm * 1e-6 * t
    }

    /// Round trips every 50 ms for `seconds`, as the state relay makes them: one-way delays 30 us plus
    /// an exponential of mean 40 us each way, the server's turnaround up to 50 ms (on its own clock,
    /// which drifts).
    fn relay_trips(seed: u64, seconds: f64, theta0_ns: f64, ppm: f64) -> Vec<RoundTrip> {
        let mut r = SplitMix64(seed);
        let mut out = Vec::new();
        let server = |t: u64| (t as f64 + theta(t as f64, theta0_ns, ppm)).round() as u64;
        let mut t = 1_000_000_000u64;
        let end = t + (seconds * 1e9) as u64;
        while t < end {
            let a = 30_000 + exp(&mut r, 40_000.0) as u64;
            let b = 30_000 + exp(&mut r, 40_000.0) as u64;
            let p = (r.unit() * 50e6) as u64;
            out.push(RoundTrip {
                t0_ns: t,
                t1_ns: server(t + a),
                t2_ns: server(t + a + p),
                t3_ns: t + a + p + b,
            });
            t += 50_000_000;
        }
        out
    }

    #[test]
    fn the_record_is_bounded_and_keeps_the_least_delay_of_each_window() {
        let mut rec = SampleRecord::with_capacity(8);
        let delays = [9u64, 3, 7, 1, 8, 8, 2, 6, 5, 4, 9, 9, 1, 7, 3, 3, 6, 2];
        for (i, &d) in delays.iter().enumerate() {
            rec.push(trip(1_000 * i as u64, 0, d, 0, 0));
            assert!(rec.samples().len() <= 8);
        }
        rec.push(RoundTrip {
            t0_ns: 100,
            t1_ns: 0,
            t2_ns: 1_000,
            t3_ns: 200,
        });
        rec.finish();
        assert_eq!((rec.seen(), rec.rejected()), (19, 1));
        // 8 kept, halved to 4 at the 9th (windows of 2 from then on), full again at the 16th, halved to
        // 4 at the 18th (windows of 4); the last partial window kept at the end
        assert_eq!(rec.window(), 4);
        let kept: Vec<u64> = rec
            .samples()
            .iter()
            .map(|t| t.delay_ns().unwrap())
            .collect();
        assert_eq!(kept, [1, 2, 4, 1, 2]);
    }

    #[test]
    fn the_fit_recovers_a_known_drift_and_offset_within_its_uncertainty() {
        let (theta0, ppm) = (5_000_000.0, 37.0);
        let trips = relay_trips(26, 600.0, theta0, ppm);
        let mut rec = SampleRecord::with_capacity(RECORD_CAP);
        for t in &trips {
            rec.push(*t);
        }
        rec.finish();
        let fit = fit_drift(rec.samples(), rec.window()).unwrap();
        let [lo, hi] = fit.drift_ci95_independent_ppm;
        assert!(lo <= ppm && ppm <= hi, "{ppm} ppm not in [{lo}, {hi}]");
        assert!((fit.drift_ppm - ppm).abs() < 1.0, "{}", fit.drift_ppm);
        let [blo, bhi] = fit.drift_bound_ppm.expect("a line through every point");
        assert!(
            blo <= ppm && ppm <= bhi,
            "{ppm} ppm not in the bound [{blo}, {bhi}]"
        );
        let end = trips.last().unwrap().t3_ns;
        let (off, unc) = fit.offset_at(end);
        let truth = theta(end as f64, theta0, ppm);
        let [olo, ohi] = fit
            .offset_bound_at(end)
            .expect("a line through every point");
        assert!(
            (olo as f64) <= truth && truth <= ohi as f64 && olo <= off && off <= ohi,
            "offset at the end {off}, bound [{olo}, {ohi}], truth {truth}"
        );
        assert!(
            (off as f64 - truth).abs() <= unc as f64,
            "offset at the end {off} +- {unc}, truth {truth}"
        );
        // the kept points are the windows' least delays: far below the mean delay of 140 us
        assert!(
            fit.median_uncertainty_ns < 50_000,
            "{}",
            fit.median_uncertainty_ns
        );
        let (dep, _) = fit.largest_departure(theta0 as i64);
        // 37 ppm over 601 s: 22 ms
        assert!((dep as f64 - 37e-6 * 601e9).abs() < 100_000.0, "{dep}");
    }

    #[test]
    fn one_long_delay_outlier_does_not_move_the_fit() {
        let trips = relay_trips(7, 60.0, -2_000_000.0, -12.0);
        let clean = fit_drift(&trips, 1).unwrap();
        let mut bad = trips.clone();
        // a round trip of the 13th window (not its least delay) held 40 ms on its way out: its offset is
        // 20 ms off
        let i = (96..104)
            .find(|i| !clean.points.iter().any(|p| p.index == *i))
            .unwrap();
        bad[i].t1_ns += 40_000_000;
        bad[i].t2_ns += 40_000_000;
        bad[i].t3_ns += 40_000_000;
        let dirty = fit_drift(&bad, 1).unwrap();
        assert!(!clean.points.iter().any(|p| p.index == i));
        assert_eq!(clean.drift_ppm, dirty.drift_ppm);
        assert_eq!(
            clean.drift_ci95_independent_ppm,
            dirty.drift_ci95_independent_ppm
        );
        assert_eq!(
            clean.offset_at(trips[1000].t3_ns),
            dirty.offset_at(trips[1000].t3_ns)
        );
        assert!(!dirty.points.iter().any(|p| p.index == i));
        // on one clock (no drift, no offset) the bound holds 0 and every point is within its bound of 0
        let one = fit_drift(&relay_trips(3, 5.0, 0.0, 0.0), 1).unwrap();
        let [lo, hi] = one.drift_bound_ppm.unwrap();
        assert!(lo <= 0.0 && 0.0 <= hi);
        assert!(one
            .points
            .iter()
            .all(|p| p.offset_ns.unsigned_abs() <= p.uncertainty_ns));
        let [olo, ohi] = one.offset_bound_at(7_000_000_000).unwrap();
        assert!(olo <= 0 && 0 <= ohi, "[{olo}, {ohi}]");
        assert_eq!(
            fit_drift(&trips[..8], 1).map(|_| ()),
            Err(FitError::TooFew { points: 1 })
        );
    }
}
