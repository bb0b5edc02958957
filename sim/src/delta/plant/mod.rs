//! The simulated DELTA as a sampled plant: D/A command in, encoder counts out, RK4 in between.

//!
//! By job: this file holds the plant's state (the [`DeltaPlant`] value, its construction, its inputs and
//! outputs, checkpoints); [`error`] its errors and faults; [`kernels`] the step kernels (the applied
//! torques, RK4 and the short-piece rule, the 3x3 step, breakaway); [`driver`] the driver of an interval's
//! schedule of pieces and latches.

// The per-joint loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

pub mod driver;
pub mod error;
pub mod kernels;

use nalgebra::Vector3;

use super::dynamics::{Configuration, Model};
use super::kinematics::KinError;
use super::params::{DeltaParams, DerivedDrive};
use crate::dac::Dac;
use crate::encoder::Encoder;
use crate::friction::{SlipState, Stiction};

pub use error::{PlantFault, SimError};

/// The most substeps per `advance` call.
pub const MAX_SUBSTEPS: u32 = 100_000;

/// Default RK4 substeps per sampling period (the `deltaloop plant` default). At the paper's sampling times
/// (0.16 to 0.3 ms) this is a step of 40 to 75 us, far below the fastest time constant of the model.
pub const DEFAULT_SUBSTEPS: u32 = 4;

/// A cut piece of a substep (see [`DeltaPlant::advance_within`]) at most `1 / SHORT_PIECE_DIVISOR` of a
/// full grid substep long is integrated by the two-stage Runge-Kutta-Nyström rule
/// ([`rkn2_step_split`](crate::integrate::rkn2_step_split): two evaluations) instead of RK4 (four). At 20 us substeps that is pieces up to
/// 625 ns, the pipelined loop's D/A latch 300-500 ns into the interval among them. Chosen from
/// measurement (`docs/delta-robot.md`, "Short pieces"): the rule's error grows as the piece's length
/// cubed, and at 1/32 it is an eighth of the rounding that an RK4 piece or a full RK4 substep shows
/// against a fine reference (at 1/16 it would equal it).
pub const SHORT_PIECE_DIVISOR: u32 = 32;

/// The integrated state of a plant (joint state, stick/slip states, held command, time, fault), to restore
/// it later. The plant's counters (saturations, non-finite commands) are not part of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checkpoint(pub(crate) StateParts);

/// What a [`Checkpoint`] saves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StateParts {
    x: [f64; 6],
    slip: [SlipState; 3],
    u_v: [f64; 3],
    time_s: f64,
    fault: Option<PlantFault>,
}

/// The simulated DELTA (or its sole arm): state, held inputs, devices. Every per-sample method is
/// allocation-free and panic-free.
#[derive(Debug, Clone)]
pub struct DeltaPlant {
    params: DeltaParams,
    model: Model,
    drive: DerivedDrive,
    stiction: Stiction,
    encoder: Encoder,
    dac: Dac,
    substeps: u32,
    home: [f64; 3],
    /// `[q1, q2, q3, dq1, dq2, dq3]`, joint side, rad and rad/s.
    x: [f64; 6],
    slip: [SlipState; 3],
    u_v: [f64; 3],
    time_s: f64,
    fault: Option<PlantFault>,
    nonfinite_commands: u64,
    dac_saturations: u64,
}

impl DeltaPlant {
    /// Builds a plant at its home pose, at rest, with zero command.
    ///
    /// # Errors
    /// [`SimError`] for invalid parameters, `substeps` outside `[1, MAX_SUBSTEPS]`, or a home pose with no
    /// valid kinematics.
    pub fn new(
        params: &DeltaParams,
        config: Configuration,
        substeps: u32,
    ) -> Result<DeltaPlant, SimError> {
        params.validate()?;
        deltaloop_number::OutOfRange::test(
            "substeps = ",
            substeps,
            "",
            deltaloop_number::Bound::Within(1u32.into(), MAX_SUBSTEPS.into()),
            "",
        )
        .map_err(SimError::Substeps)?;
        let model = Model::new(params, config);
        let home = params.pose.home_joint_rad;
        if config == Configuration::WholeRobot {
            model.jacobian(&home).map_err(|cause| SimError::HomePose {
                home_joint_rad: home,
                cause,
            })?;
        }
        let mut plant = DeltaPlant {
            params: params.clone(),
            model,
            drive: params.derived_drive(),
            stiction: Stiction {
                static_nm: params.drive.static_friction_nm,
                coulomb_nm: params.drive.coulomb_friction_nm,
            },
            encoder: Encoder::new(params.encoder)?,
            dac: Dac::new(params.dac)?,
            substeps,
            home,
            x: [0.0; 6],
            slip: [SlipState::Stuck; 3],
            u_v: [0.0; 3],
            time_s: 0.0,
            fault: None,
            nonfinite_commands: 0,
            dac_saturations: 0,
        };
        plant.reset();
        Ok(plant)
    }

    /// Back to the home pose, at rest, zero command, time 0, no fault, counters cleared.
    pub fn reset(&mut self) {
        self.x = [self.home[0], self.home[1], self.home[2], 0.0, 0.0, 0.0];
        self.slip = [SlipState::Stuck; 3];
        self.u_v = [0.0; 3];
        self.time_s = 0.0;
        self.fault = None;
        self.nonfinite_commands = 0;
        self.dac_saturations = 0;
    }

    /// The encoder counter values at the home pose (the counters read 0 at q = 0).
    pub fn home_counts(&self) -> [u32; 3] {
        let n = self.model.gear;
        self.home.map(|q| self.encoder.read(n * q))
    }

    /// The home joint angles, rad.
    pub fn home_joint_angles(&self) -> [f64; 3] {
        self.home
    }

    /// Sets the amplifier command voltages (what the D/A outputs), held until the next call. A non-finite
    /// value is replaced by 0 V and counted ([`DeltaPlant::nonfinite_commands`]).
    #[inline]
    pub fn set_command_volts(&mut self, u: [f64; 3]) {
        for (k, &v) in u.iter().enumerate() {
            if v.is_finite() {
                self.u_v[k] = v;
            } else {
                self.u_v[k] = 0.0;
                self.nonfinite_commands += 1;
            }
        }
    }

    /// Latches D/A codes: each goes through the D/A model (saturated, counted in
    /// [`DeltaPlant::dac_saturations`]) and the resulting volts are held as the command.
    #[inline]
    pub fn latch_dac_codes(&mut self, codes: [i32; 3]) {
        for (k, &c) in codes.iter().enumerate() {
            let (c, saturated) = self.dac.saturate(c);
            self.dac_saturations += u64::from(saturated);
            self.u_v[k] = self.dac.volts(c);
        }
    }

    /// The held command voltages, V.
    pub fn command_volts(&self) -> [f64; 3] {
        self.u_v
    }

    /// Motor torques produced by the amplifiers for the held command (current limit applied), N m.
    #[inline]
    pub fn motor_torques(&self) -> [f64; 3] {
        let imax = self.params.drive.current_limit_a;
        let kt = self.params.drive.torque_constant_nm_per_a;
        let ka = self.drive.amplifier_gain_a_per_v;
        let mut t = self.u_v.map(|u| kt * (ka * u).clamp(-imax, imax));
        if self.model.config == Configuration::SoleArm {
            t[1] = 0.0;
            t[2] = 0.0;
        }
        t
    }

    /// The integrated state, to [`DeltaPlant::restore`] later.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint(StateParts {
            x: self.x,
            slip: self.slip,
            u_v: self.u_v,
            time_s: self.time_s,
            fault: self.fault,
        })
    }

    /// Puts back a state saved by [`DeltaPlant::checkpoint`] (of this plant); the counters are kept.
    pub fn restore(&mut self, c: &Checkpoint) {
        let s = &c.0;
        self.x = s.x;
        self.slip = s.slip;
        self.u_v = s.u_v;
        self.time_s = s.time_s;
        self.fault = s.fault;
    }

    /// Raw hardware encoder counter values (motor side, wrapped at the counter width).
    #[inline]
    pub fn encoder_counts(&self) -> [u32; 3] {
        let n = self.model.gear;
        [
            self.encoder.read(n * self.x[0]),
            self.encoder.read(n * self.x[1]),
            self.encoder.read(n * self.x[2]),
        ]
    }

    /// Joint angles, rad (joint side).
    #[inline]
    pub fn joint_angles(&self) -> [f64; 3] {
        [self.x[0], self.x[1], self.x[2]]
    }

    /// Joint rates, rad/s (joint side).
    #[inline]
    pub fn joint_rates(&self) -> [f64; 3] {
        [self.x[3], self.x[4], self.x[5]]
    }

    /// Motor angles, rad (motor side, `N q`; 0 at q = 0, where the encoder counters read 0).
    #[inline]
    pub fn motor_angles(&self) -> [f64; 3] {
        let n = self.model.gear;
        [n * self.x[0], n * self.x[1], n * self.x[2]]
    }

    /// Motor rates, rad/s (motor side).
    #[inline]
    pub fn motor_rates(&self) -> [f64; 3] {
        let n = self.model.gear;
        [n * self.x[3], n * self.x[4], n * self.x[5]]
    }

    /// Whole robot: the plate position, m (`None` outside the workspace). Sole arm: the tip of upper arm 1
    /// (its elbow), m.
    pub fn tip_position(&self) -> Option<[f64; 3]> {
        match self.model.config {
            Configuration::SoleArm => {
                let e = self.model.kin.elbow(0, self.x[0], self.model.base_radius_m);
                Some([e.x, e.y, e.z])
            }
            Configuration::WholeRobot => self
                .model
                .kin
                .forward(&self.joint_angles())
                .ok()
                .map(|x| [x.x, x.y, x.z]),
        }
    }

    /// Joint accelerations at the present state and held command (breakaway decided as `advance` would),
    /// rad/s^2 (`None` if the kinematics fail).
    pub fn joint_accelerations(&self) -> Option<[f64; 3]> {
        let tm = self.motor_torques();
        let (slip, _) = self.breakaway::<false>(&tm, self.active()).ok()?;
        let held = slip.map(|s| s == SlipState::Stuck);
        let tau = self.applied(&tm, &slip, &self.x);
        let acc = self
            .model
            .forward_dynamics(&self.joint_angles(), &self.joint_rates(), &tau, held)
            .ok()?;
        Some([acc.ddq[0], acc.ddq[1], acc.ddq[2]])
    }

    /// The fault that stopped the integration, if any.
    #[inline]
    pub fn fault(&self) -> Option<PlantFault> {
        self.fault
    }

    /// Simulated time since the last reset, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The state as bit patterns, for checks that two runs agree bit for bit: the three joint angles, the
    /// three joint rates, then the time.
    pub fn state_bits(&self) -> [u64; 7] {
        let (q, dq) = (self.joint_angles(), self.joint_rates());
        [q[0], q[1], q[2], dq[0], dq[1], dq[2], self.time_s].map(f64::to_bits)
    }

    /// The parameters (`plant.params().dac`, `.encoder`, ...).
    pub fn params(&self) -> &DeltaParams {
        &self.params
    }

    /// The configuration.
    pub fn configuration(&self) -> Configuration {
        self.model.config
    }

    /// The reduced model (constants, kinematics, energies, inverse dynamics).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The drive constants derived from the identified M(s).
    pub fn drive(&self) -> &DerivedDrive {
        &self.drive
    }

    /// The encoder model.
    pub fn encoder(&self) -> &Encoder {
        &self.encoder
    }

    /// The D/A model.
    pub fn dac(&self) -> &Dac {
        &self.dac
    }

    /// RK4 substeps per `advance`.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// The stick/slip state of each shaft.
    pub fn slip_states(&self) -> [SlipState; 3] {
        self.slip
    }

    /// Non-finite command values replaced by 0 V since the last reset.
    pub fn nonfinite_commands(&self) -> u64 {
        self.nonfinite_commands
    }

    /// D/A codes that had to be saturated since the last reset.
    pub fn dac_saturations(&self) -> u64 {
        self.dac_saturations
    }

    /// Total mechanical energy `T + V`, J (`None` if the kinematics fail).
    pub fn energy(&self) -> Option<f64> {
        let q = self.joint_angles();
        Some(
            self.model.kinetic_energy(&q, &self.joint_rates()).ok()?
                + self.model.potential_energy(&q).ok()?,
        )
    }

    /// Places the plant at joint angles `q` (rad) and rates `dq` (rad/s) (for tests and scenarios); shafts
    /// with zero rate start stuck. Clears the fault. Absent joints of the sole arm stay at home.
    ///
    /// # Errors
    /// [`KinError`] when the pose has no valid kinematics (the state is then left unchanged).
    pub fn set_state(&mut self, q: [f64; 3], dq: [f64; 3]) -> Result<(), KinError> {
        let mut q = q;
        let mut dq = dq;
        if self.model.config == Configuration::SoleArm {
            q[1] = self.home[1];
            q[2] = self.home[2];
            dq[1] = 0.0;
            dq[2] = 0.0;
        } else {
            self.model.jacobian(&q)?;
        }
        self.x = [q[0], q[1], q[2], dq[0], dq[1], dq[2]];
        self.slip = dq.map(SlipState::from_velocity);
        self.fault = None;
        Ok(())
    }

    /// Replaces the friction of the drives (for model checks: energy conservation, comparison with a
    /// frictionless simulator): viscous friction in N m s/rad (motor side; the parameter set derives it as
    /// `J / Tm`) and the dry friction levels. The stick/slip states are re-derived from the rates.
    pub fn set_friction(&mut self, viscous_nm_s_per_rad: f64, stiction: Stiction) {
        self.drive.viscous_nm_s_per_rad = viscous_nm_s_per_rad;
        self.stiction = stiction;
        for i in 0..3 {
            self.slip[i] = SlipState::from_velocity(self.x[3 + i]);
        }
    }

    /// The dry friction levels in use.
    pub fn stiction(&self) -> Stiction {
        self.stiction
    }

    /// The joint-side torques needed to hold the present pose at rest against gravity, N m.
    ///
    /// # Errors
    /// [`KinError`] outside the workspace.
    pub fn gravity_torque(&self) -> Result<[f64; 3], KinError> {
        let g: Vector3<f64> = self.model.gravity_torque(&self.joint_angles())?;
        Ok([g[0], g[1], g[2]])
    }
}
