//! Board 1 of the paper: the reference trajectory, the feedforward and the control law of each joint.

use crate::messages::{Commands, JointStates, JOINTS};
use crate::node::{Node, Tick};
use crate::regulator::JointController;
use crate::signals::JointMeasurement;
use crate::trajectory::QuinticCycle;
use deltaloop_number::{Bound, OutOfRange};

/// Errors in the control board's configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlBoardError {
    /// Counts per revolution must be at least 1 (`counts per revolution 0 is out of range: ...`).
    #[error(transparent)]
    CountsPerRev(OutOfRange),
    /// A following-error or counter-jump limit out of its bounds, named by its scenario key.
    #[error(transparent)]
    Limit(OutOfRange),
}

/// The trip limits of the control board, per joint (the same for every joint), in encoder counts.
///
/// * **Following error**, as LinuxCNC's `FERROR`/`MIN_FERROR`: the distance between the reference and the
///   measured position beyond which the loop trips grows with the reference velocity,
///   `limit = clamp(ferror_s * v_hold, min_ferror_counts, max_ferror_counts)`, so that the lag a type-1
///   loop has while it moves (about `v_ref / Kp`) is allowed and a joint standing still is held tight.
///   (LinuxCNC scales its `FERROR` by `|v| / v_max`; `ferror_s` is that ratio, `FERROR / v_max`, a time.)
///   `v_hold` is the reference speed `|v_ref|` (counts/s) held at its peak and decaying with the time
///   constant `velocity_hold_s`: LinuxCNC's instantaneous `|v|` falls to zero at the end of a move while
///   the loop's lag decays only with its own time constant (`1/Kp`, 22 ms here), so the plain form trips
///   a healthy loop that merely lags (the no-feedforward scenario did, at the end of its first move); a
///   hold at least as slow as the loop bounds that lag.
/// * **Counter jump**: the measured position cannot move more in one period than the motor's top speed
///   allows: `|delta counts| > ceil(2 * max_speed_counts_per_s * dt) + 2` is a fault (`dt` the time between
///   the two samples; the factor 2 and the 2 counts are the margin for the speed bound and the encoder's
///   quantization).
///
/// * **Stuck counter**: a joint whose command is saturated (the law asks for more than the D/A range)
///   while its counter has not moved for `stuck_s` cannot be healthy: at full command the motor
///   accelerates at thousands of rad/s^2 and moves a count in well under a millisecond (the default is
///   5 ms). This catches a counter that froze while the joint was driven, long before the following
///   error, whose limit grows with the reference speed, would.
///
/// A trip is latched: from that sample on the board commands zero volts on every joint (the D/A writes
/// zero, the safe state) until the run ends.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TripLimits {
    /// Following error allowed per unit of reference velocity, s (LinuxCNC's `FERROR / v_max`).
    pub ferror_s: f64,
    /// The least following error limit (at standstill), counts (LinuxCNC's `MIN_FERROR`).
    pub min_ferror_counts: f64,
    /// The largest following error limit, counts.
    pub max_ferror_counts: f64,
    /// The motor's top speed, counts/s (the counter-jump bound).
    pub max_speed_counts_per_s: f64,
    /// The time constant the held reference speed decays with, s.
    pub velocity_hold_s: f64,
    /// How long a saturated joint's counter may stand still before it is a fault, s.
    pub stuck_s: f64,
}

impl TripLimits {
    /// No trip at all (every limit infinite): the board as it was before limits existed.
    pub const NONE: TripLimits = TripLimits {
        ferror_s: f64::INFINITY,
        min_ferror_counts: f64::INFINITY,
        max_ferror_counts: f64::INFINITY,
        max_speed_counts_per_s: f64::INFINITY,
        velocity_hold_s: 0.0,
        stuck_s: f64::INFINITY,
    };

    /// Checks every limit: finite (or infinite, meaning none) and not negative, `min <= max`.
    ///
    /// # Errors
    /// [`ControlBoardError::Limit`] naming the limit and its bounds.
    pub fn check(&self) -> Result<(), ControlBoardError> {
        let bad = |key, value: f64, min: f64, max: f64| {
            if value.is_nan() || value < min || value > max {
                Err(ControlBoardError::Limit(OutOfRange::key(
                    key,
                    value,
                    Bound::Within(min.into(), max.into()),
                )))
            } else {
                Ok(())
            }
        };
        bad("faults.ferror_s", self.ferror_s, 0.0, f64::INFINITY)?;
        bad(
            "faults.min_ferror_counts",
            self.min_ferror_counts,
            1.0,
            f64::INFINITY,
        )?;
        bad(
            "faults.max_ferror_counts",
            self.max_ferror_counts,
            self.min_ferror_counts,
            f64::INFINITY,
        )?;
        bad(
            "faults.max_motor_speed",
            self.max_speed_counts_per_s,
            1.0,
            f64::INFINITY,
        )?;
        bad("faults.velocity_hold_s", self.velocity_hold_s, 0.0, 3600.0)?;
        bad("faults.stuck_s", self.stuck_s, 0.0, f64::INFINITY)
    }

    /// The following-error limit at a held reference speed `v_counts_s`, counts.
    #[inline]
    pub fn ferror_limit(&self, v_counts_s: f64) -> f64 {
        let v = (self.ferror_s * v_counts_s.abs()).min(self.max_ferror_counts);
        if v > self.min_ferror_counts {
            v
        } else {
            self.min_ferror_counts
        }
    }

    /// The largest plausible counter change over `dt_ns`, counts.
    #[inline]
    pub fn jump_limit(&self, dt_ns: u64) -> f64 {
        (2.0 * self.max_speed_counts_per_s * dt_ns as f64 * 1e-9).ceil() + 2.0
    }
}

/// Why the control board tripped to its safe state.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum TripCause {
    /// The following error went past its limit.
    FollowingError,
    /// The measured position jumped further in one period than the motor can move.
    CounterJump,
    /// The counter stood still while the joint's command was saturated.
    CounterStuck,
}

impl TripCause {
    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            TripCause::FollowingError => "following error",
            TripCause::CounterJump => "counter jump",
            TripCause::CounterStuck => "counter stuck while saturated",
        }
    }
}

/// The control board's trip: when, on which joint, why, by how much.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Trip {
    /// The period the board was stepped in.
    pub period: u64,
    /// The sample instant of the states it tripped on, ns.
    pub sample_ns: u64,
    /// Joint index (0, 1, 2).
    pub joint: usize,
    /// Why.
    pub cause: TripCause,
    /// The following error or the jump, counts (a stuck counter: the time it stood still, ms).
    pub value_counts: f64,
    /// The limit it passed, counts (a stuck counter: ms).
    pub limit_counts: f64,
}

impl Trip {
    /// A trip of `joint` at the sample of `tick`: `value` passed `limit` (counts; a stuck counter: ms).
    fn at(tick: Tick, joint: usize, cause: TripCause, value: f64, limit: f64) -> Trip {
        Trip {
            period: tick.period,
            sample_ns: tick.sample_ns,
            joint,
            cause,
            value_counts: value,
            limit_counts: limit,
        }
    }
}

/// One joint's independent controller and its reference.
#[derive(Debug, Clone)]
pub struct JointSetup {
    /// The control law with its own gains (P-PI, P-P-PI or PID), command in V.
    pub controller: JointController,
    /// The reference: repeated quintic moves of the motor angle, rad, from the joint's home angle.
    pub trajectory: QuinticCycle,
}

/// The control board: one independent controller per joint (the paper's decentralized structure).
///
/// Each period it samples each joint's reference at the sample instant of the states it received, runs the
/// joint's control law on the measured angle and the filtered velocity and acceleration, and sends the
/// commands. It also keeps the largest tracking error seen, in encoder counts.
#[derive(Debug, Clone)]
pub struct ControlBoard {
    joints: [JointSetup; JOINTS],
    counts_per_rad: f64,
    max_abs_error_counts: [f64; JOINTS],
    limits: TripLimits,
    /// The largest following error over its limit, per joint.
    peak_of_limit: [f64; JOINTS],
    /// The previous fresh states' counts and sample instant (for the counter-jump check).
    previous: Option<([i64; JOINTS], u64)>,
    trip: Option<Trip>,
    /// Samples with non-finite states (each joint counted by its controller too).
    non_finite_inputs: u64,
    /// The held reference speed of each joint, counts/s.
    v_hold: [f64; JOINTS],
    /// The hold's decay over the last interval between samples: (interval ns, factor).
    decay: (u64, f64),
    /// Since when (sample instant, ns) each joint has been saturated with its counter standing still.
    stuck_since: [Option<u64>; JOINTS],
    /// The reference and the measured angle of each joint at the last step, rad (for traces).
    last_angles: ([f64; JOINTS], [f64; JOINTS]),
}

impl ControlBoard {
    /// A board for three joints; `counts_per_rev` converts errors to encoder counts for the statistics.
    ///
    /// # Errors
    /// [`ControlBoardError::CountsPerRev`] when it is zero.
    pub fn new(
        joints: [JointSetup; JOINTS],
        counts_per_rev: u32,
    ) -> Result<Self, ControlBoardError> {
        OutOfRange::test(
            "counts per revolution ",
            counts_per_rev,
            "",
            Bound::AtLeast(1u32.into()),
            "",
        )
        .map_err(ControlBoardError::CountsPerRev)?;
        Ok(Self {
            joints,
            counts_per_rad: f64::from(counts_per_rev) / std::f64::consts::TAU,
            max_abs_error_counts: [0.0; JOINTS],
            limits: TripLimits::NONE,
            peak_of_limit: [0.0; JOINTS],
            previous: None,
            trip: None,
            non_finite_inputs: 0,
            v_hold: [0.0; JOINTS],
            decay: (0, 0.0),
            stuck_since: [None; JOINTS],
            last_angles: ([0.0; JOINTS], [0.0; JOINTS]),
        })
    }

    /// The same board with trip limits (following error and counter jump, see [`TripLimits`]).
    ///
    /// # Errors
    /// [`ControlBoardError::Limit`] for a limit out of its bounds.
    pub fn with_limits(mut self, limits: TripLimits) -> Result<Self, ControlBoardError> {
        limits.check()?;
        self.limits = limits;
        Ok(self)
    }

    /// Its trip limits.
    pub fn limits(&self) -> TripLimits {
        self.limits
    }

    /// The trip, if the board tripped (latched: the first one).
    pub fn trip(&self) -> Option<Trip> {
        self.trip
    }

    /// The largest following error of each joint as a fraction of its limit at that sample (below 1: never
    /// tripped; 0 without limits).
    pub fn peak_of_limit(&self) -> [f64; JOINTS] {
        self.peak_of_limit
    }

    /// Samples whose states held a non-finite value.
    pub fn non_finite_inputs(&self) -> u64 {
        self.non_finite_inputs
    }

    /// The reference motor angle and the measured one of each joint that the last command was computed
    /// from, rad: what a trace records beside the commands (they do not travel to the D/A board).
    pub fn last_angles(&self) -> ([f64; JOINTS], [f64; JOINTS]) {
        self.last_angles
    }

    /// Largest |reference - measured angle| of each joint so far, encoder counts.
    pub fn max_abs_error_counts(&self) -> [f64; JOINTS] {
        self.max_abs_error_counts
    }

    /// Non-finite inputs and saturated samples summed over the joints' controllers.
    pub fn faults_and_saturations(&self) -> (u64, u64) {
        self.joints.iter().fold((0, 0), |(f, s), j| {
            (
                f + j.controller.core().faults(),
                s + j.controller.core().saturated_samples(),
            )
        })
    }

    /// The joints' setups.
    pub fn joints(&self) -> &[JointSetup; JOINTS] {
        &self.joints
    }
}

impl Node for ControlBoard {
    type In = JointStates;
    type Out = Commands;

    fn step(&mut self, tick: Tick, input: Option<&JointStates>, out: &mut Commands) -> bool {
        let Some(states) = input else {
            return false;
        };
        let t_s = tick.sample_ns as f64 * 1e-9;
        let mut finite = true;
        // The counts the angles came from: the encoder board's angle is its unwrapped count times the
        // angle of one count, so rounding back is exact (to 2^50 counts); a joint whose angle is not finite
        // keeps its previous count (the non-finite input is counted as a fault below).
        let mut now_counts = [0i64; JOINTS];
        for (j, c) in now_counts.iter_mut().enumerate() {
            let q = states.q[j] * self.counts_per_rad;
            *c = if q.is_finite() {
                q.round() as i64
            } else {
                self.previous.map_or(0, |p| p.0[j])
            };
        }
        // The counter-jump check, against the previous fresh sample (before the law runs on it).
        let mut decay = 0.0;
        if let Some((counts, at_ns)) = self.previous {
            let dt = tick.sample_ns.saturating_sub(at_ns).max(1);
            if self.decay.0 != dt {
                // computed again only when the interval changes (once per run, or after a missed sample)
                let f = if self.limits.velocity_hold_s > 0.0 {
                    (-(dt as f64) * 1e-9 / self.limits.velocity_hold_s).exp()
                } else {
                    0.0
                };
                self.decay = (dt, f);
            }
            decay = self.decay.1;
            let limit = self.limits.jump_limit(dt);
            for (j, (&now, &before)) in now_counts.iter().zip(&counts).enumerate() {
                // `abs_diff`: an absurd but finite angle saturates to i64::MIN or MAX above, and the
                // difference of two such counts does not fit an i64 (`now - before` would overflow)
                let jump = now.abs_diff(before) as f64;
                if jump > limit {
                    // the first trip is the cause: a later one is not recorded
                    self.trip
                        .get_or_insert(Trip::at(tick, j, TripCause::CounterJump, jump, limit));
                }
            }
        }
        let previous = self.previous;
        self.previous = Some((now_counts, tick.sample_ns));
        for j in 0..JOINTS {
            let setup = &mut self.joints[j];
            let r = setup.trajectory.sample(t_s);
            let y = JointMeasurement {
                q: states.q[j],
                dq: states.dq[j],
                ddq: states.ddq[j],
            };
            finite &= y.q.is_finite() && y.dq.is_finite() && y.ddq.is_finite();
            let saturated_before = setup.controller.core().saturated_samples();
            out.u_v[j] = setup.controller.step(&r, &y);
            let saturated = setup.controller.core().saturated_samples() > saturated_before;
            match previous {
                Some((counts, at_ns)) if saturated && counts[j] == now_counts[j] => {
                    let since = *self.stuck_since[j].get_or_insert(at_ns);
                    let still_ms = tick.sample_ns.saturating_sub(since) as f64 * 1e-6;
                    let limit_ms = self.limits.stuck_s * 1e3;
                    if still_ms >= limit_ms {
                        self.trip.get_or_insert(Trip::at(
                            tick,
                            j,
                            TripCause::CounterStuck,
                            still_ms,
                            limit_ms,
                        ));
                    }
                }
                _ => self.stuck_since[j] = None,
            }
            self.last_angles.0[j] = r.q;
            self.last_angles.1[j] = y.q;
            let e = ((r.q - y.q) * self.counts_per_rad).abs();
            // `max` ignores a NaN error (a fault the controller already counted).
            self.max_abs_error_counts[j] = self.max_abs_error_counts[j].max(e);
            let v = (r.dq * self.counts_per_rad).abs();
            let held = self.v_hold[j] * decay;
            self.v_hold[j] = if v > held { v } else { held };
            let limit = self.limits.ferror_limit(self.v_hold[j]);
            self.peak_of_limit[j] = self.peak_of_limit[j].max(e / limit);
            if e > limit {
                self.trip
                    .get_or_insert(Trip::at(tick, j, TripCause::FollowingError, e, limit));
            }
        }
        self.non_finite_inputs += u64::from(!finite);
        if self.trip.is_some() {
            // The safe state, latched: zero volts on every joint from the tripping sample on.
            out.u_v = [0.0; JOINTS];
        }
        true
    }
}
