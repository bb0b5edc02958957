//! Board 1 of the paper: the reference trajectory, the feedforward and the control law of each joint.

use crate::messages::{Commands, JointStates, JOINTS};
use crate::node::{Node, Tick};
use crate::regulator::JointController;
use crate::signals::JointMeasurement;
use crate::trajectory::QuinticCycle;

/// Errors in the control board's configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlBoardError {
    /// Counts per revolution must be at least 1.
    #[error("counts per revolution {counts_per_rev} is out of range: it must be >= 1")]
    CountsPerRev {
        /// The value given.
        counts_per_rev: u32,
    },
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
        if counts_per_rev == 0 {
            return Err(ControlBoardError::CountsPerRev { counts_per_rev });
        }
        Ok(Self {
            joints,
            counts_per_rad: f64::from(counts_per_rev) / std::f64::consts::TAU,
            max_abs_error_counts: [0.0; JOINTS],
            last_angles: ([0.0; JOINTS], [0.0; JOINTS]),
        })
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
        for j in 0..JOINTS {
            let setup = &mut self.joints[j];
            let r = setup.trajectory.sample(t_s);
            let y = JointMeasurement {
                q: states.q[j],
                dq: states.dq[j],
                ddq: states.ddq[j],
            };
            out.u_v[j] = setup.controller.step(&r, &y);
            self.last_angles.0[j] = r.q;
            self.last_angles.1[j] = y.q;
            let e = ((r.q - y.q) * self.counts_per_rad).abs();
            // `max` ignores a NaN error (a fault the controller already counted).
            self.max_abs_error_counts[j] = self.max_abs_error_counts[j].max(e);
        }
        true
    }
}
