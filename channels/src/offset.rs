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

#[cfg(test)]
mod tests {
    use super::*;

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
}
