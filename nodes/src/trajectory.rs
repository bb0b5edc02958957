//! Reference trajectories: the fifth-order polynomial of sections IV and V (zero velocity and acceleration at
//! both ends) and a repeating forth-and-back move with dwell.
//!
//! Quintic from `q0` to `q1 = q0 + D` in `T`: with `tau = (t - t0)/T`,
//! `q = q0 + D (10 tau^3 - 15 tau^4 + 6 tau^5)`, `dq = (D/T)(30 tau^2 - 60 tau^3 + 30 tau^4)`,
//! `ddq = (D/T^2)(60 tau - 180 tau^2 + 120 tau^3)`. Peak velocity `1.875 |D|/T` at `tau = 1/2`, peak acceleration
//! `(10/sqrt 3) |D|/T^2` at `tau = 1/2 -+ sqrt(3)/6`.

use crate::signals::JointReference;
use deltaloop_number::short;

/// Why a trajectory was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// A value that must be finite is not.
    #[error("{name} = {} is invalid: it must be finite", short(*value))]
    NotFinite {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A duration that must be finite and > 0 (or >= 0 for a dwell) is not.
    #[error("{name} = {} s is invalid: it must be finite and {bound}", short(*value))]
    BadDuration {
        /// Parameter name.
        name: &'static str,
        /// The value given, s.
        value: f64,
        /// The bound as text (`> 0` or `>= 0`).
        bound: &'static str,
    },
}

fn finite(name: &'static str, value: f64) -> Result<f64, TrajectoryError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(TrajectoryError::NotFinite { name, value })
    }
}

/// A rest-to-rest quintic move from `q0` at `t0_s` to `q1` at `t0_s + duration_s`, held at the ends outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quintic {
    q0: f64,
    d: f64,
    t0: f64,
    t: f64,
}

impl Quintic {
    /// A move from `q0` (rad) to `q1` (rad) starting at `t0_s` (s) and lasting `duration_s` (s).
    ///
    /// # Errors
    /// [`TrajectoryError::NotFinite`] for a non-finite `q0`, `q1`, `t0_s`;
    /// [`TrajectoryError::BadDuration`] unless `duration_s` is finite and > 0.
    pub fn new(q0: f64, q1: f64, t0_s: f64, duration_s: f64) -> Result<Self, TrajectoryError> {
        let q0 = finite("q0", q0)?;
        let q1 = finite("q1", q1)?;
        let t0 = finite("t0", t0_s)?;
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(TrajectoryError::BadDuration {
                name: "duration",
                value: duration_s,
                bound: "> 0",
            });
        }
        Ok(Self {
            q0,
            d: q1 - q0,
            t0,
            t: duration_s,
        })
    }

    /// The reference at time `t_s` (s). Before the start: `(q0, 0, 0)`; after the end: `(q1, 0, 0)`.
    /// A non-finite `t_s` gives `(q0, 0, 0)`.
    #[inline]
    pub fn sample(&self, t_s: f64) -> JointReference {
        let tau = (t_s - self.t0) / self.t;
        if tau >= 1.0 {
            return JointReference {
                q: self.q0 + self.d,
                dq: 0.0,
                ddq: 0.0,
            };
        }
        if tau.is_nan() || tau <= 0.0 {
            return JointReference {
                q: self.q0,
                dq: 0.0,
                ddq: 0.0,
            };
        }
        let t2 = tau * tau;
        let t3 = t2 * tau;
        JointReference {
            q: self.q0 + self.d * t3 * (10.0 + tau * (-15.0 + 6.0 * tau)),
            dq: self.d / self.t * 30.0 * t2 * (1.0 + tau * (-2.0 + tau)),
            ddq: self.d / (self.t * self.t) * 60.0 * tau * (1.0 + tau * (-3.0 + 2.0 * tau)),
        }
    }

    /// Start position, rad.
    pub fn q0(&self) -> f64 {
        self.q0
    }

    /// End position, rad.
    pub fn q1(&self) -> f64 {
        self.q0 + self.d
    }

    /// Start time, s.
    pub fn t0_s(&self) -> f64 {
        self.t0
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.t
    }

    /// Peak speed `1.875 |D|/T`, rad/s.
    pub fn peak_velocity(&self) -> f64 {
        1.875 * self.d.abs() / self.t
    }

    /// Peak acceleration magnitude `(10/sqrt 3) |D|/T^2`, rad/s^2.
    pub fn peak_acceleration(&self) -> f64 {
        10.0 / 3f64.sqrt() * self.d.abs() / (self.t * self.t)
    }
}

/// A repeating move: forth `q0 -> q1` in `T`, dwell, back `q1 -> q0` in `T`, dwell, and again, from `t0_s` on.
/// Period `2 (T + dwell)`. Before `t0_s` the reference rests at `q0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuinticCycle {
    forth: Quintic,
    back: Quintic,
    dwell: f64,
}

impl QuinticCycle {
    /// A cycle between `q0` and `q1` (rad), moves of `move_duration_s` (s) separated by dwells of `dwell_s` (s),
    /// starting at `t0_s` (s).
    ///
    /// # Errors
    /// As [`Quintic::new`], and [`TrajectoryError::BadDuration`] unless `dwell_s` is finite and >= 0.
    pub fn new(
        q0: f64,
        q1: f64,
        t0_s: f64,
        move_duration_s: f64,
        dwell_s: f64,
    ) -> Result<Self, TrajectoryError> {
        let forth = Quintic::new(q0, q1, 0.0, move_duration_s)?;
        let back = Quintic::new(q1, q0, 0.0, move_duration_s)?;
        let t0 = finite("t0", t0_s)?;
        if !(dwell_s.is_finite() && dwell_s >= 0.0) {
            return Err(TrajectoryError::BadDuration {
                name: "dwell",
                value: dwell_s,
                bound: ">= 0",
            });
        }
        Ok(Self {
            forth: Quintic { t0, ..forth },
            back,
            dwell: dwell_s,
        })
    }

    /// One full cycle (forth, dwell, back, dwell), s.
    pub fn period_s(&self) -> f64 {
        2.0 * (self.forth.t + self.dwell)
    }

    /// The single move (forth), with its peaks.
    pub fn forth(&self) -> &Quintic {
        &self.forth
    }

    /// The reference at time `t_s` (s).
    #[inline]
    pub fn sample(&self, t_s: f64) -> JointReference {
        let rel = t_s - self.forth.t0;
        if rel.is_nan() || rel <= 0.0 {
            return self.forth.sample(self.forth.t0);
        }
        let phase = rel.rem_euclid(self.period_s());
        let half = self.forth.t + self.dwell;
        if phase < half {
            self.forth.sample(self.forth.t0 + phase)
        } else {
            self.back.sample(phase - half)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_ends_peaks_and_finite_differences() {
        // Section IV: pi rad in 0.1 s.
        let qn = Quintic::new(0.5, 0.5 + std::f64::consts::PI, 0.02, 0.1).unwrap();
        let a = qn.sample(0.02);
        let b = qn.sample(0.12);
        assert_eq!((a.q, a.dq, a.ddq), (0.5, 0.0, 0.0));
        assert!(
            (b.q - (0.5 + std::f64::consts::PI)).abs() < 1e-14
                && b.dq.abs() < 1e-12
                && b.ddq.abs() < 1e-9
        );
        assert_eq!(qn.sample(-1.0).q, 0.5);
        assert_eq!(qn.sample(10.0).q, 0.5 + std::f64::consts::PI);
        // Peaks by dense sampling against the closed forms.
        let (mut vmax, mut amax) = (0.0f64, 0.0f64);
        for i in 0..=100_000 {
            let r = qn.sample(0.02 + 0.1 * i as f64 / 100_000.0);
            vmax = vmax.max(r.dq.abs());
            amax = amax.max(r.ddq.abs());
        }
        let d = std::f64::consts::PI;
        assert!((vmax - 1.875 * d / 0.1).abs() < 1e-6);
        assert!((amax - 5.773_502_691_896_258 * d / 0.01).abs() < 1e-3);
        assert!((qn.peak_velocity() - vmax).abs() < 1e-6);
        assert!((qn.peak_acceleration() - amax).abs() < 1e-3);
        // Central differences.
        let h = 1e-6;
        for i in 1..50 {
            let t = 0.02 + 0.1 * i as f64 / 50.0;
            let r = qn.sample(t);
            let dq = (qn.sample(t + h).q - qn.sample(t - h).q) / (2.0 * h);
            let ddq = (qn.sample(t + h).dq - qn.sample(t - h).dq) / (2.0 * h);
            assert!(
                (dq - r.dq).abs() < 1e-6 * (1.0 + r.dq.abs()),
                "t={t}: {dq} vs {}",
                r.dq
            );
            assert!(
                (ddq - r.ddq).abs() < 1e-5 * (1.0 + r.ddq.abs()),
                "t={t}: {ddq} vs {}",
                r.ddq
            );
        }
    }

    #[test]
    fn section_v_move_peaks() {
        // 5000 counts of 10 000/rev = pi rad motor side in 0.075 s; gear 10: the paper's ~8 rad/s joint peak.
        let qn = Quintic::new(0.0, std::f64::consts::PI, 0.0, 0.075).unwrap();
        assert!((qn.peak_velocity() / 10.0 - 7.85).abs() < 0.01);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(matches!(
            Quintic::new(0.0, 1.0, 0.0, 0.0),
            Err(TrajectoryError::BadDuration { .. })
        ));
        assert!(matches!(
            Quintic::new(f64::NAN, 1.0, 0.0, 1.0),
            Err(TrajectoryError::NotFinite { name: "q0", .. })
        ));
        assert!(QuinticCycle::new(0.0, 1.0, 0.0, 1.0, -1.0).is_err());
    }

    #[test]
    fn cycle_goes_forth_and_back_and_repeats() {
        let c = QuinticCycle::new(1.0, 3.0, 0.5, 0.2, 0.1).unwrap();
        assert!((c.period_s() - 0.6).abs() < 1e-15);
        assert_eq!(c.sample(0.0).q, 1.0);
        assert!((c.sample(0.5 + 0.25).q - 3.0).abs() < 1e-12); // dwell at q1
        assert!((c.sample(0.5 + 0.6).q - 1.0).abs() < 1e-12); // one period later back at q0
                                                              // Mid-moves: forth at +peak speed, back at -peak speed.
        let vf = c.sample(0.5 + 0.1).dq;
        let vb = c.sample(0.5 + 0.3 + 0.1).dq;
        assert!((vf - 1.875 * 2.0 / 0.2).abs() < 1e-9 && (vb + vf).abs() < 1e-9);
        // Periodic, and continuous at the switch instants.
        for &t in &[0.61, 0.77, 0.93] {
            assert!((c.sample(t).q - c.sample(t + 3.0 * 0.6).q).abs() < 1e-9);
        }
        for &t in &[0.5 + 0.2, 0.5 + 0.3, 0.5 + 0.5, 0.5 + 0.6] {
            assert!((c.sample(t - 1e-9).q - c.sample(t + 1e-9).q).abs() < 1e-6);
        }
    }
}
