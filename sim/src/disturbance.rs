//! Disturbance torques on the motor shaft (paper section IV, Fig. 6).
//!
//! The paper adds torques to the single-joint drive "to simulate the effect of coupling arising from other
//! joints": a unitary step at 0.2 s (Fig. 6(a), (b)) and a 0.2 N·m sinusoid at 10 rad/s (Fig. 6(c), (d)).
//! The torque is the `d` of eq. (5): it enters the motor's equation of motion as a load torque,
//! `I q'' = tau_m - F q' - d`, so a positive `d` decelerates the motor.
//!
//! [`Disturbance::torque_nm`] is a pure function of time, evaluated by the drive at every Runge-Kutta
//! stage time; it never allocates and never panics.

use deltaloop_number::short;
use serde::{Deserialize, Serialize};

/// Which of the paper's disturbance torques acts on the shaft (N·m, motor side, time in s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Disturbance {
    /// No disturbance torque.
    #[default]
    None,
    /// `d(t) = amplitude_nm` for `t >= at_s`, 0 before (Fig. 6(a), (b): 1 N·m at 0.2 s).
    Step {
        /// Height of the step, N·m (paper: 1.0, half the motor's 2 N·m nominal torque).
        amplitude_nm: f64,
        /// Onset time, s (paper: 0.2).
        at_s: f64,
    },
    /// `d(t) = amplitude_nm * sin(frequency_rad_s * (t - from_s))` for `t >= from_s`, 0 before
    /// (Fig. 6(c), (d): 0.2 N·m at 10 rad/s; the paper does not state an onset, deltaloop uses 0 s).
    Sine {
        /// Amplitude, N·m (paper: 0.2).
        amplitude_nm: f64,
        /// Angular frequency, rad/s (paper: 10, "to fall in the bandwidth of interest").
        frequency_rad_s: f64,
        /// Onset time, s (default 0: the sinusoid acts from the start of the run, starting at zero).
        from_s: f64,
    },
}

impl Disturbance {
    /// The paper's step: 1 N·m applied at 0.2 s.
    pub const PAPER_STEP: Disturbance = Disturbance::Step {
        amplitude_nm: 1.0,
        at_s: 0.2,
    };

    /// The paper's sinusoid: 0.2 N·m at 10 rad/s, from t = 0.
    pub const PAPER_SINE: Disturbance = Disturbance::Sine {
        amplitude_nm: 0.2,
        frequency_rad_s: 10.0,
        from_s: 0.0,
    };

    /// Disturbance torque at time `t_s`, N·m. A non-finite `t_s` gives 0 (never a panic).
    #[inline]
    pub fn torque_nm(&self, t_s: f64) -> f64 {
        if !t_s.is_finite() {
            return 0.0;
        }
        match *self {
            Disturbance::None => 0.0,
            Disturbance::Step { amplitude_nm, at_s } => {
                if t_s >= at_s {
                    amplitude_nm
                } else {
                    0.0
                }
            }
            Disturbance::Sine {
                amplitude_nm,
                frequency_rad_s,
                from_s,
            } => {
                if t_s >= from_s {
                    amplitude_nm * (frequency_rad_s * (t_s - from_s)).sin()
                } else {
                    0.0
                }
            }
        }
    }

    /// The time from which the disturbance acts, s (`None` for no disturbance).
    pub fn onset_s(&self) -> Option<f64> {
        match *self {
            Disturbance::None => None,
            Disturbance::Step { at_s, .. } => Some(at_s),
            Disturbance::Sine { from_s, .. } => Some(from_s),
        }
    }

    /// Checks that every parameter is finite and the sine frequency is not negative.
    ///
    /// # Errors
    /// [`DisturbanceError::NotFinite`] naming the parameter, or [`DisturbanceError::NegativeFrequency`].
    pub fn validate(&self) -> Result<(), DisturbanceError> {
        let finite = |name: &'static str, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(DisturbanceError::NotFinite { name, value })
            }
        };
        match *self {
            Disturbance::None => Ok(()),
            Disturbance::Step { amplitude_nm, at_s } => {
                finite("amplitude_nm", amplitude_nm)?;
                finite("at_s", at_s)
            }
            Disturbance::Sine {
                amplitude_nm,
                frequency_rad_s,
                from_s,
            } => {
                finite("amplitude_nm", amplitude_nm)?;
                finite("frequency_rad_s", frequency_rad_s)?;
                finite("from_s", from_s)?;
                if frequency_rad_s < 0.0 {
                    return Err(DisturbanceError::NegativeFrequency { frequency_rad_s });
                }
                Ok(())
            }
        }
    }
}

/// A disturbance parameter that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DisturbanceError {
    /// A parameter is NaN or infinite.
    #[error("disturbance parameter {name} = {} is not finite", short(*value))]
    NotFinite {
        /// The parameter's name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The sinusoid's frequency is negative.
    #[error("disturbance frequency {} rad/s is negative (must be >= 0)", short(*frequency_rad_s))]
    NegativeFrequency {
        /// The frequency given, rad/s.
        frequency_rad_s: f64,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_switches_at_onset() {
        let d = Disturbance::PAPER_STEP;
        assert_eq!(d.torque_nm(0.199_999), 0.0);
        assert_eq!(d.torque_nm(0.2), 1.0);
        assert_eq!(d.torque_nm(0.4), 1.0);
        assert_eq!(d.onset_s(), Some(0.2));
    }

    #[test]
    fn sine_has_paper_amplitude_and_period() {
        let d = Disturbance::PAPER_SINE;
        // A quarter period of 10 rad/s is pi/20 s: the peak is 0.2 N·m.
        assert!((d.torque_nm(std::f64::consts::PI / 20.0) - 0.2).abs() < 1e-12);
        assert!(d.torque_nm(std::f64::consts::PI / 10.0).abs() < 1e-12);
        assert_eq!(d.torque_nm(-0.1), 0.0);
    }

    #[test]
    fn bad_parameters_are_named() {
        let d = Disturbance::Sine {
            amplitude_nm: f64::NAN,
            frequency_rad_s: 10.0,
            from_s: 0.0,
        };
        assert!(matches!(
            d.validate(),
            Err(DisturbanceError::NotFinite {
                name: "amplitude_nm",
                ..
            })
        ));
        assert_eq!(Disturbance::None.torque_nm(f64::NAN), 0.0);
        assert_eq!(Disturbance::PAPER_STEP.torque_nm(f64::INFINITY), 0.0);
    }
}
