//! Errors building a plant, and the faults that stop its integration.

use crate::dac::DacError;
use crate::delta::kinematics::KinError;
use crate::delta::params::ParamError;
use crate::encoder::EncoderError;

/// Errors building a plant.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A parameter is invalid.
    #[error(transparent)]
    Params(#[from] ParamError),
    /// The encoder parameters are invalid.
    #[error(transparent)]
    Encoder(#[from] EncoderError),
    /// The D/A parameters are invalid.
    #[error(transparent)]
    Dac(#[from] DacError),
    /// The number of RK4 substeps per period is out of range (`substeps = N is out of range: it must be
    /// within [1, MAX_SUBSTEPS]`).
    #[error(transparent)]
    Substeps(deltaloop_number::OutOfRange),
    /// The home pose has no valid kinematics with this geometry.
    #[error("home pose {home_joint_rad:?} rad: {cause}")]
    HomePose {
        /// The home joint angles, rad.
        home_joint_rad: [f64; 3],
        /// Why (shown in the message, so not given as the source: a chain would print it twice).
        cause: KinError,
    },
}

/// Why the plant stopped integrating (it keeps its last finite state and reports this).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlantFault {
    /// The state became non-finite (NaN or infinite).
    #[error("non-finite state at t = {time_s} s")]
    NonFiniteState {
        /// Simulated time, s.
        time_s: f64,
    },
    /// The plate left the workspace or reached a singular configuration.
    #[error("left the workspace at t = {time_s} s: {cause}")]
    LeftWorkspace {
        /// Simulated time, s.
        time_s: f64,
        /// Which kinematic failure (shown in the message, not given as the source).
        cause: KinError,
    },
    /// A joint went past its mechanical range.
    #[error(
        "joint {joint} at {q_rad} rad left its range [{min_rad}, {max_rad}] at t = {time_s} s"
    )]
    JointOutOfRange {
        /// Joint 1, 2 or 3.
        joint: usize,
        /// Its angle, rad (joint side).
        q_rad: f64,
        /// Lower bound, rad.
        min_rad: f64,
        /// Upper bound, rad.
        max_rad: f64,
        /// Simulated time, s.
        time_s: f64,
    },
    /// `advance` was asked for a non-positive or non-finite step.
    #[error("advance(dt = {dt_s} s): the step must be finite and > 0")]
    BadStep {
        /// The step asked for, s.
        dt_s: f64,
    },
}
