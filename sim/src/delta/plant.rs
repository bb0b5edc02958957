//! The simulated DELTA as a sampled plant: D/A command in, encoder counts out, RK4 in between.

// The per-joint loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use nalgebra::Vector3;

use super::dynamics::{Accel, Configuration, Model, StagePositions};
use super::interval::{Interval, Latch};
use super::kinematics::KinError;
use super::lanes::L4;
use super::params::{DeltaParams, DerivedDrive, ParamError};
use super::trig::{sin_cos, sin_cos_near_lanes};
use crate::dac::{Dac, DacError};
use crate::encoder::{Encoder, EncoderError};
use crate::friction::{SlipState, Stiction};
use crate::integrate::{rk4_step_split, rkn2_step_split, RKN2_A, RKN2_C};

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

/// The most substeps per `advance` call.
pub const MAX_SUBSTEPS: u32 = 100_000;

/// Default RK4 substeps per sampling period (the `deltaloop plant` default). At the paper's sampling times
/// (0.16 to 0.3 ms) this is a step of 40 to 75 us, far below the fastest time constant of the model.
pub const DEFAULT_SUBSTEPS: u32 = 4;

/// A cut piece of a substep (see [`DeltaPlant::advance_within`]) at most `1 / SHORT_PIECE_DIVISOR` of a
/// full grid substep long is integrated by the two-stage Runge-Kutta-Nyström rule
/// ([`rkn2_step_split`]: two evaluations) instead of RK4 (four). At 20 us substeps that is pieces up to
/// 625 ns, the pipelined loop's D/A latch 300-500 ns into the interval among them. Chosen from
/// measurement (`docs/delta-robot.md`, "Short pieces"): the rule's error grows as the piece's length
/// cubed, and at 1/32 it is an eighth of the rounding that an RK4 piece or a full RK4 substep shows
/// against a fine reference (at 1/16 it would equal it).
pub const SHORT_PIECE_DIVISOR: u32 = 32;

/// Where a shaft moving at `v0` at `q0` stops within a substep of `h` seconds that ends at (reversed or
/// zero) rate `v1`, the rate taken linear in time: at the fraction `v0 / (v0 - v1)` of the substep, having
/// covered `v0 / 2` times that time.
#[inline]
fn stop_position(q0: f64, v0: f64, v1: f64, h: f64) -> f64 {
    let span = v0 - v1;
    let fraction = if span != 0.0 {
        (v0 / span).clamp(0.0, 1.0)
    } else {
        0.0
    };
    q0 + 0.5 * v0 * fraction * h
}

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

    fn active(&self) -> usize {
        match self.model.config {
            Configuration::SoleArm => 1,
            Configuration::WholeRobot => 3,
        }
    }

    /// Joint-side applied torques at state `x` in slip states `slip`: `N (tau_m + sliding) - N^2 F q'`.
    #[inline]
    fn applied(&self, tm: &[f64; 3], slip: &[SlipState; 3], x: &[f64; 6]) -> [f64; 3] {
        let n = self.model.gear;
        let f = self.drive.viscous_nm_s_per_rad;
        let mut tau = [0.0; 3];
        for i in 0..3 {
            tau[i] = n * (tm[i] + self.stiction.sliding_torque(slip[i])) - n * n * f * x[3 + i];
        }
        tau
    }

    /// [`DeltaPlant::applied`] with the rates apart.
    #[inline(always)]
    fn applied_split(&self, tm: &[f64; 3], slip: &[SlipState; 3], dq: &[f64; 3]) -> [f64; 3] {
        let n = self.model.gear;
        let f = self.drive.viscous_nm_s_per_rad;
        let mut tau = [0.0; 3];
        for i in 0..3 {
            tau[i] = n * (tm[i] + self.stiction.sliding_torque(slip[i])) - n * n * f * dq[i];
        }
        tau
    }

    /// [`DeltaPlant::applied_split`] in lanes, in two parts: `N (tau_m + sliding)` (constant over a
    /// substep: the slip states are held) and `N^2 F`, so that a stage's torques are
    /// `tau0 - N^2 F q'`, one fused multiply-add ([`L4::neg_mul_add`]).
    #[inline(always)]
    fn applied_lanes(&self, tm: &[f64; 3], slip: &[SlipState; 3]) -> (L4, f64) {
        let n = self.model.gear;
        let f = self.drive.viscous_nm_s_per_rad;
        let tau0: [f64; 3] =
            std::array::from_fn(|i| n * (tm[i] + self.stiction.sliding_torque(slip[i])));
        (L4::from3(&tau0), n * n * f)
    }

    /// Integrates `dt_s` seconds with the inputs held: `substeps` RK4 steps. Stick/slip states are decided
    /// at the start of each substep (see [`crate::friction`]). Does nothing once faulted.
    ///
    /// A sampled loop integrates its intervals with [`DeltaPlant::advance_with_latches`] instead: the same
    /// arithmetic, with the D/A latches placed on the substep grid of the interval.
    #[inline]
    pub fn advance(&mut self, dt_s: f64) {
        self.advance_held::<false>(dt_s);
    }

    /// [`DeltaPlant::advance`] with the reference dynamics
    /// ([`Model::forward_dynamics_reference`](super::dynamics::Model::forward_dynamics_reference)): the
    /// plant's step as it was before the 3x3 rewrite, kept so that tests compare the two trajectories and
    /// the benchmark times both. Slower; not for loops.
    pub fn advance_reference(&mut self, dt_s: f64) {
        self.advance_held::<true>(dt_s);
    }

    #[inline]
    fn advance_held<const REFERENCE: bool>(&mut self, dt_s: f64) {
        if self.fault.is_some() {
            return;
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            self.fault = Some(PlantFault::BadStep { dt_s });
            return;
        }
        let h = dt_s / f64::from(self.substeps);
        let tm = self.motor_torques();
        let active = self.active();
        for _ in 0..self.substeps {
            if !self.substep::<REFERENCE, false>(h, &tm, active) {
                return;
            }
        }
    }

    /// One substep of `h` seconds with motor torques `tm` held, by RK4, or by the two-stage Nyström rule
    /// when `SHORT` (a short cut piece: [`SHORT_PIECE_DIVISOR`]; the reference dynamics always take
    /// RK4: `advance_reference` has no cut pieces); false (and the fault set) when it faulted. The breakaway decision before it and
    /// the stick/slip update, stop placement, checks and time after it are the same for both rules.
    #[inline]
    fn substep<const REFERENCE: bool, const SHORT: bool>(
        &mut self,
        h: f64,
        tm: &[f64; 3],
        active: usize,
    ) -> bool {
        let first = match self.breakaway::<REFERENCE>(tm, active) {
            Ok((slip, first)) => {
                self.slip = slip;
                first
            }
            Err(cause) => {
                self.fault = Some(PlantFault::LeftWorkspace {
                    time_s: self.time_s,
                    cause,
                });
                return false;
            }
        };
        let held = self.slip.map(|s| s == SlipState::Stuck);
        let slip = self.slip;
        let mut q = [self.x[0], self.x[1], self.x[2]];
        let mut dq = [self.x[3], self.x[4], self.x[5]];
        let moving: [bool; 3] = std::array::from_fn(|i| i < active && !held[i]);
        let failure = if REFERENCE {
            self.step_general::<false>(&mut q, &mut dq, h, tm, &slip, moving, |q, dq, tau| {
                self.model.forward_dynamics_reference(q, dq, tau, held)
            })
        } else {
            self.step_3x3::<SHORT>(&mut q, &mut dq, h, tm, &slip, held, moving, first)
        };
        let mut x = [q[0], q[1], q[2], dq[0], dq[1], dq[2]];
        if let Err(cause) = failure {
            self.fault = Some(PlantFault::LeftWorkspace {
                time_s: self.time_s,
                cause,
            });
            return false;
        }
        if !x.iter().all(|v| v.is_finite()) {
            self.fault = Some(PlantFault::NonFiniteState {
                time_s: self.time_s,
            });
            return false;
        }
        let end_rates = [x[3], x[4], x[5]];
        for i in 0..active {
            let was = self.slip[i];
            self.slip[i] = self.stiction.after_substep(was, &mut x[3 + i]);
            if was != SlipState::Stuck && self.slip[i] == SlipState::Stuck {
                // It stopped inside the substep: place it where the velocity, taken linear over the
                // substep, reached zero (RK4 alone would carry it on, backwards, to the substep's end).
                x[i] = stop_position(self.x[i], self.x[3 + i], end_rates[i], h);
            }
        }
        self.x = x;
        self.time_s += h;
        let lim = &self.params.limits;
        for i in 0..active {
            let q = self.x[i];
            if !(q >= lim.joint_min_rad && q <= lim.joint_max_rad) {
                self.fault = Some(PlantFault::JointOutOfRange {
                    joint: i + 1,
                    q_rad: q,
                    min_rad: lim.joint_min_rad,
                    max_rad: lim.joint_max_rad,
                    time_s: self.time_s,
                });
                return false;
            }
        }
        true
    }

    /// [`rk4_step_split`] (or [`rkn2_step_split`] when `SHORT`) over `dynamics(q, dq, tau)`, as
    /// the step was before the 3x3 rewrite (four evaluations, the first one again after the breakaway
    /// decision): the step of [`DeltaPlant::advance_reference`] (reference dynamics) and the sole arm's.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn step_general<const SHORT: bool>(
        &self,
        q: &mut [f64; 3],
        dq: &mut [f64; 3],
        h: f64,
        tm: &[f64; 3],
        slip: &[SlipState; 3],
        moving: [bool; 3],
        dynamics: impl Fn(&[f64; 3], &[f64; 3], &[f64; 3]) -> Result<Accel, KinError>,
    ) -> Result<(), KinError> {
        let mut failure: Option<KinError> = None;
        let derivative =
            |q: &[f64; 3], dq: &[f64; 3], dq_dt: &mut [f64; 3], ddq_dt: &mut [f64; 3]| {
                let tau = self.applied_split(tm, slip, dq);
                match dynamics(q, dq, &tau) {
                    Ok(acc) => {
                        for i in 0..3 {
                            dq_dt[i] = if moving[i] { dq[i] } else { 0.0 };
                            ddq_dt[i] = if moving[i] { acc.ddq[i] } else { 0.0 };
                        }
                    }
                    Err(e) => {
                        failure.get_or_insert(e);
                        *dq_dt = [0.0; 3];
                        *ddq_dt = [0.0; 3];
                    }
                }
            };
        if SHORT {
            rkn2_step_split(q, dq, h, derivative);
        } else {
            rk4_step_split(q, dq, h, derivative);
        }
        failure.map_or(Ok(()), Err)
    }

    /// One RK4 step of the 3x3 dynamics: the stage states and the final combination of
    /// [`rk4_step_split`], each `a + h b` one fused multiply-add ([`L4::mul_add`]: 4 cycles, not 6,
    /// on the chain of the four stages; results equal to rounding), with two savings for the whole robot
    /// (the sole arm takes [`DeltaPlant::step_general`] with its one-joint dynamics). The first stage reuses the
    /// breakaway decision's evaluation when there was one at this very state (`first`: a held shaft's
    /// substep costs four evaluations, not five). The whole robot's later stages take the sines and
    /// cosines of their joint angles from the first stage's by the angle sum ([`sin_cos_near`]: an RK4
    /// stage moves the joints by `h q'` at most, far below its span), not by a fresh range reduction.
    ///
    /// With `SHORT`, the two-stage Nyström step instead ([`rkn2_step_split`], operation for operation):
    /// two evaluations, the first one the breakaway decision's when there was one, the second one's sines
    /// and cosines by the angle sum as well.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn step_3x3<const SHORT: bool>(
        &self,
        q: &mut [f64; 3],
        v: &mut [f64; 3],
        h: f64,
        tm: &[f64; 3],
        slip: &[SlipState; 3],
        held: [bool; 3],
        moving: [bool; 3],
        first: Option<Accel>,
    ) -> Result<(), KinError> {
        let whole = self.model.config == Configuration::WholeRobot;
        if !whole {
            // The sole arm: its step as before (one joint, no kinematics; nothing to share).
            return self.step_general::<SHORT>(q, v, h, tm, slip, moving, |q, _, tau| {
                Ok(self.model.sole_arm_dynamics(q, tau, held))
            });
        }
        // The whole robot from here on (the sole arm returned above), its per-chain values in lanes.
        let model = &self.model;
        let zero = L4::splat(0.0);
        let rate = |v: L4| L4::select([moving[0], moving[1], moving[2], false], v, zero);
        let (tau0, visc) = self.applied_lanes(tm, slip);
        let positions = |sin: L4, cos: L4| model.stage_positions(sin, cos, held);
        let accel = |p: &StagePositions, v: L4| -> L4 {
            rate(
                model
                    .stage_rates(p, v, L4::splat(visc).neg_mul_add(v, tau0), held)
                    .0,
            )
        };
        let (q0, v0) = (L4::from3(q), L4::from3(v));
        let sc1 = [sin_cos(q[0]), sin_cos(q[1]), sin_cos(q[2])];
        let (s1, c1) = L4::sin_cos(&sc1);
        let near = |tq: L4| sin_cos_near_lanes(tq, q0, s1, c1);
        let reused = first.map(|acc| rate(L4::new([acc.ddq[0], acc.ddq[1], acc.ddq[2], 0.0])));
        // Stage 1's angle-only part (none when the breakaway decision's evaluation is reused).
        let p1 = match reused {
            Some(_) => None,
            None => Some(positions(s1, c1)?),
        };
        let k1q = rate(v0);
        if SHORT {
            // The two-stage Nyström rule of `rkn2_step_split`, operation for operation: its second
            // stage's angles take the first stage's accelerations, so nothing runs ahead.
            let k1v = match &p1 {
                Some(p) => accel(p, v0),
                None => reused.unwrap_or(zero),
            };
            let tq = q0 + L4::splat(RKN2_C * h) * k1q + L4::splat(RKN2_A * h * h) * k1v;
            let tv = v0 + L4::splat(RKN2_C * h) * k1v;
            let (s2, c2) = near(tq);
            let k2v = accel(&positions(s2, c2)?, tv);
            let qn = q0 + (L4::splat(h) * k1q + L4::splat(0.25 * h * h) * (k1v + k2v));
            let vn = v0 + L4::splat(0.25 * h) * (k1v + L4::splat(3.0) * k2v);
            *q = qn.to3();
            *v = vn.to3();
            return Ok(());
        }
        // RK4, with each stage's angle-only part computed as soon as its angles are known: a stage's
        // angles take the rates of the stage before, which take the accelerations of the stage before
        // that. So stage 2's part runs beside stage 1's rates and accelerations, and stages 3 and 4's
        // beside each other (the errors still come in stage order: 1, 2, 3, 4).
        let half = L4::splat(0.5 * h);
        let (s2, c2) = near(half.mul_add(k1q, q0));
        let p2 = positions(s2, c2)?;
        let k1v = match &p1 {
            Some(p) => accel(p, v0),
            None => reused.unwrap_or(zero),
        };
        let tv2 = half.mul_add(k1v, v0);
        let k2q = rate(tv2);
        let k2v = accel(&p2, tv2);
        let tq3 = half.mul_add(k2q, q0);
        let tv3 = half.mul_add(k2v, v0);
        let k3q = rate(tv3);
        let tq4 = L4::splat(h).mul_add(k3q, q0);
        let (s3, c3) = near(tq3);
        let p3 = positions(s3, c3)?;
        let (s4, c4) = near(tq4);
        let p4 = positions(s4, c4)?;
        let k3v = accel(&p3, tv3);
        let tv4 = L4::splat(h).mul_add(k3v, v0);
        let k4q = rate(tv4);
        let k4v = accel(&p4, tv4);
        let (sixth, two) = (L4::splat(h / 6.0), L4::splat(2.0));
        let qn = sixth.mul_add(two.mul_add(k2q + k3q, k1q + k4q), q0);
        let vn = sixth.mul_add(two.mul_add(k2v + k3v, k1v + k4v), v0);
        *q = qn.to3();
        *v = vn.to3();
        Ok(())
    }

    /// Integrates one sampling interval with the D/A values latched inside it: the canonical schedule of
    /// integration pieces (see [`super::schedule`]). `latches` are in time order; each is applied at
    /// `max(at_ns, interval start, previous latch)`; those at or after the interval's end belong to a
    /// later interval and are left alone. Returns how many were applied (a prefix of `latches`).
    /// Allocation-free; does nothing more once faulted.
    pub fn advance_with_latches(&mut self, interval: Interval, latches: &[Latch]) -> usize {
        self.advance_with_latches_by::<true>(interval, latches)
    }

    /// [`DeltaPlant::advance_with_latches`] with every piece integrated by RK4, short ones too (no
    /// [`SHORT_PIECE_DIVISOR`] rule): the schedule as it was before the short-piece rule, kept so that
    /// tests compare the two and the benchmark times both. Not what a loop runs.
    pub fn advance_with_latches_rk4(&mut self, interval: Interval, latches: &[Latch]) -> usize {
        self.advance_with_latches_by::<false>(interval, latches)
    }

    fn advance_with_latches_by<const SHORT_RULE: bool>(
        &mut self,
        interval: Interval,
        latches: &[Latch],
    ) -> usize {
        let end = interval.end_ns();
        let mut cur = interval.start_ns;
        let mut applied = 0;
        for l in latches {
            if l.at_ns >= end {
                break;
            }
            let at = l.at_ns.max(cur);
            self.advance_within_by::<SHORT_RULE>(&interval, cur, at);
            self.latch_dac_codes(l.codes);
            cur = at;
            applied += 1;
        }
        self.advance_within_by::<SHORT_RULE>(&interval, cur, end);
        applied
    }

    /// Integrates from `from_ns` to `to_ns` (clamped to the interval) with the held command, on the
    /// interval's substep grid (full substeps of `span / (periods * substeps)`, cut where `from_ns` or
    /// `to_ns` falls between two grid points). Nothing happens for an empty piece, an empty interval or a
    /// faulted plant.
    ///
    /// Each full substep and each cut piece longer than `1 / SHORT_PIECE_DIVISOR` of a full substep is one
    /// RK4 step; a cut piece at most that long is one step of the two-stage Nyström rule (two
    /// evaluations, not four: [`SHORT_PIECE_DIVISOR`]). Which rule a piece takes depends only on where it lies on the grid (an
    /// exact integer comparison), so integrate-ahead, the straight schedule and a replay agree bit for
    /// bit; an interval with no cut (a latch at its start, as in lockstep) is RK4 throughout.
    pub fn advance_within(&mut self, interval: &Interval, from_ns: u64, to_ns: u64) {
        self.advance_within_by::<true>(interval, from_ns, to_ns);
    }

    /// [`DeltaPlant::advance_within`], with the short-piece rule (`SHORT_RULE`) or RK4 for every piece
    /// (crate-visible for the tests that compare the two).
    pub(crate) fn advance_within_by<const SHORT_RULE: bool>(
        &mut self,
        interval: &Interval,
        from_ns: u64,
        to_ns: u64,
    ) {
        let (start, end) = (interval.start_ns, interval.end_ns());
        let from = from_ns.clamp(start, end) - start;
        let to = to_ns.clamp(start, end) - start;
        let m = u128::from(interval.periods) * u128::from(self.substeps);
        let span = u128::from(end - start);
        if self.fault.is_some() || to <= from || m == 0 || span == 0 {
            return;
        }
        // Positions in units of 1/m ns: grid point j is at j * span.
        let mut cur = u128::from(from) * m;
        let stop = u128::from(to) * m;
        let m_f = m as f64;
        let tm = self.motor_torques();
        let active = self.active();
        while cur < stop {
            let next = ((cur / span + 1) * span).min(stop);
            // A full substep gives `span * 1e-9 / m`, the very `dt / substeps` of `advance`.
            let len = next - cur;
            let h = len as f64 * 1e-9 / m_f;
            // `len <= span` and `span < 2^64`: no overflow.
            let ok = if SHORT_RULE && len * u128::from(SHORT_PIECE_DIVISOR) <= span {
                self.substep::<false, true>(h, &tm, active)
            } else {
                self.substep::<false, false>(h, &tm, active)
            };
            if !ok {
                return;
            }
            cur = next;
        }
    }

    /// One substep of `h` seconds by the short-piece rule whatever its length (for the tests that measure
    /// the rule's error beyond the threshold); false when it faulted.
    #[cfg(test)]
    pub(crate) fn short_substep(&mut self, h: f64) -> bool {
        let tm = self.motor_torques();
        let active = self.active();
        self.substep::<false, true>(h, &tm, active)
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

    /// Breakaway decision for the stuck shafts: release any whose holding torque exceeds the static level,
    /// re-evaluating the others with it released (at most three rounds). Does not change `self`. Returns
    /// the slip states and, when the last evaluation was made in them (at the present state), that
    /// evaluation: the first RK4 stage's, which the 3x3 step then reuses.
    fn breakaway<const REFERENCE: bool>(
        &self,
        tm: &[f64; 3],
        active: usize,
    ) -> Result<([SlipState; 3], Option<Accel>), KinError> {
        let mut slip = self.slip;
        // Nothing held, nothing to decide. Tested before the loop, not only inside it: the loop's
        // evaluation is the same at every round but for the torques, and LLVM hoists the rest (the sines
        // and cosines, the loop closure: about 400 instructions) out of the loop, above the test inside it,
        // so that a substep with every shaft sliding computed it for nothing.
        if !slip[..active].contains(&SlipState::Stuck) {
            return Ok((slip, None));
        }
        let mut last = None;
        for _ in 0..3 {
            let held = slip.map(|s| s == SlipState::Stuck);
            if !held[..active].iter().any(|&h| h) {
                break;
            }
            let q = [self.x[0], self.x[1], self.x[2]];
            let dq = [self.x[3], self.x[4], self.x[5]];
            let tau = self.applied(tm, &slip, &self.x);
            let acc = if REFERENCE {
                self.model.forward_dynamics_reference(&q, &dq, &tau, held)?
            } else {
                self.model.forward_dynamics(&q, &dq, &tau, held)?
            };
            let mut changed = false;
            for i in 0..active {
                if held[i] {
                    // Motor side: the friction on the motor shaft must cancel holding / N.
                    let next = self.stiction.stuck_next(acc.holding[i] / self.model.gear);
                    if next != SlipState::Stuck {
                        slip[i] = next;
                        changed = true;
                    }
                }
            }
            if !changed {
                last = Some(acc);
                break;
            }
        }
        Ok((slip, last))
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
