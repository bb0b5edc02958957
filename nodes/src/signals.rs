//! The signals a joint's control law reads each sample: the reference and the measurement, motor side.

/// The reference at one sample, motor side.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointReference {
    /// Desired position `qd`, rad.
    pub q: f64,
    /// Desired velocity `dqd`, rad/s.
    pub dq: f64,
    /// Desired acceleration `ddqd`, rad/s^2.
    pub ddq: f64,
}

/// The measurement at one sample, motor side: position and (filtered) velocity and acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointMeasurement {
    /// Measured position `q`, rad.
    pub q: f64,
    /// Measured or filtered velocity, rad/s (unused by the PID).
    pub dq: f64,
    /// Filtered acceleration, rad/s^2 (used only by the P-P-PI).
    pub ddq: f64,
}
