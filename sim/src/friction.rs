//! Static (stiction) and sliding friction on a shaft, as a switched stick/slip model that a fixed-step
//! integrator can use without chattering or creep.
//!
//! Each shaft is either [`SlipState::Stuck`] (velocity exactly 0, position exactly constant) or
//! `SlipState::Slipping` in a fixed direction. The integrator decides the state at the start of each
//! substep and holds it through the substep:
//!
//! * a stuck shaft stays stuck while the torque needed to hold it is at most the static level
//!   ([`Stiction::holds`]); above it, it breaks away in the direction of that torque;
//! * a slipping shaft feels the sliding (Coulomb) torque `-coulomb_nm * direction`; when its velocity
//!   reaches zero or changes sign within a substep it is set to exactly zero and becomes stuck
//!   ([`Stiction::after_substep`]).
//!
//! Viscous friction is separate (it is part of the linear motor model of eq. 3).

/// Stick or slip, per shaft.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlipState {
    /// At rest, held by static friction.
    Stuck,
    /// Moving in the positive direction.
    Forward,
    /// Moving in the negative direction.
    Backward,
}

impl SlipState {
    /// The direction of motion: +1, -1, or 0 when stuck.
    #[inline]
    pub fn direction(self) -> f64 {
        match self {
            SlipState::Stuck => 0.0,
            SlipState::Forward => 1.0,
            SlipState::Backward => -1.0,
        }
    }

    /// The state for a shaft moving at `velocity` (0 gives Stuck).
    #[inline]
    pub fn from_velocity(velocity: f64) -> SlipState {
        if velocity > 0.0 {
            SlipState::Forward
        } else if velocity < 0.0 {
            SlipState::Backward
        } else {
            SlipState::Stuck
        }
    }
}

/// Friction levels of one shaft, N m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stiction {
    /// Breakaway (static) torque, N m (paper, section V: 0.05 on the DELTA motors).
    pub static_nm: f64,
    /// Sliding (Coulomb) torque while moving, N m (at most `static_nm`).
    pub coulomb_nm: f64,
}

impl Stiction {
    /// No dry friction at all.
    pub const NONE: Stiction = Stiction {
        static_nm: 0.0,
        coulomb_nm: 0.0,
    };

    /// Whether static friction can hold a stuck shaft that needs `holding_nm` to stay at rest.
    /// The boundary case (equal) holds. Non-finite torques do not hold.
    #[inline]
    pub fn holds(&self, holding_nm: f64) -> bool {
        holding_nm.abs() <= self.static_nm
    }

    /// The state a stuck shaft takes when it needs `holding_nm` to stay at rest.
    #[inline]
    pub fn stuck_next(&self, holding_nm: f64) -> SlipState {
        if self.holds(holding_nm) {
            SlipState::Stuck
        } else if holding_nm > 0.0 {
            SlipState::Forward
        } else {
            SlipState::Backward
        }
    }

    /// The friction torque on a slipping shaft (opposes the motion), N m; 0 when stuck (the holding torque
    /// is then whatever keeps it at rest, computed by the caller).
    #[inline]
    pub fn sliding_torque(&self, state: SlipState) -> f64 {
        -self.coulomb_nm * state.direction()
    }

    /// After a substep taken in `state`: a shaft whose velocity reached zero or reversed against its
    /// direction is stopped (velocity set to exactly 0) and stuck; returns the new state. A shaft that was
    /// stuck stays stuck here (breakaway is decided by [`Stiction::stuck_next`] before the next substep).
    ///
    /// With no dry friction at all (`static_nm == 0`) the shaft never sticks.
    #[inline]
    pub fn after_substep(&self, state: SlipState, velocity: &mut f64) -> SlipState {
        if self.static_nm == 0.0 && self.coulomb_nm == 0.0 {
            return SlipState::from_velocity(*velocity);
        }
        match state {
            SlipState::Stuck => {
                *velocity = 0.0;
                SlipState::Stuck
            }
            _ => {
                if *velocity * state.direction() <= 0.0 {
                    *velocity = 0.0;
                    SlipState::Stuck
                } else {
                    state
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Stiction = Stiction {
        static_nm: 0.05,
        coulomb_nm: 0.05,
    };

    #[test]
    fn holds_up_to_the_static_level_and_breaks_away_in_the_torque_direction() {
        assert!(S.holds(0.049_999));
        assert!(S.holds(-0.05));
        assert!(!S.holds(0.050_001));
        assert!(!S.holds(f64::NAN));
        assert_eq!(S.stuck_next(0.04), SlipState::Stuck);
        assert_eq!(S.stuck_next(0.06), SlipState::Forward);
        assert_eq!(S.stuck_next(-0.06), SlipState::Backward);
        assert_eq!(S.sliding_torque(SlipState::Forward), -0.05);
        assert_eq!(S.sliding_torque(SlipState::Backward), 0.05);
        assert_eq!(S.sliding_torque(SlipState::Stuck), 0.0);
    }

    #[test]
    fn a_reversal_within_a_substep_stops_the_shaft_exactly() {
        let mut v = -1e-9;
        assert_eq!(
            S.after_substep(SlipState::Forward, &mut v),
            SlipState::Stuck
        );
        assert_eq!(v, 0.0);
        let mut v = 0.3;
        assert_eq!(
            S.after_substep(SlipState::Forward, &mut v),
            SlipState::Forward
        );
        assert_eq!(v, 0.3);
        let mut v = 0.3;
        assert_eq!(
            Stiction::NONE.after_substep(SlipState::Backward, &mut v),
            SlipState::Forward
        );
    }
}
