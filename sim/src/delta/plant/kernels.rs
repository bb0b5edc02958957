//! The step kernels: the applied torques, the substeps (RK4 or the short-piece rule), the 3x3 step,
//! the breakaway decision.

// The per-joint loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use crate::delta::dynamics::{Accel, Configuration, StagePositions};
use crate::delta::kinematics::KinError;
use crate::delta::lanes::L4;
use crate::delta::trig::{sin_cos, sin_cos_near_lanes};
use crate::friction::SlipState;
use crate::integrate::{rk4_step_split, rkn2_step_split, RKN2_A, RKN2_C};

use super::error::PlantFault;
use super::DeltaPlant;

/// Where a shaft moving at `v0` at `q0` stops within a substep of `h` seconds that ends at (reversed or
/// zero) rate `v1`, the rate taken linear in time: at the fraction `v0 / (v0 - v1)` of the substep, having
/// covered `v0 / 2` times that time.
#[inline]
pub(super) fn stop_position(q0: f64, v0: f64, v1: f64, h: f64) -> f64 {
    let span = v0 - v1;
    let fraction = if span != 0.0 {
        (v0 / span).clamp(0.0, 1.0)
    } else {
        0.0
    };
    q0 + 0.5 * v0 * fraction * h
}

impl DeltaPlant {
    pub(super) fn active(&self) -> usize {
        match self.model.config {
            Configuration::SoleArm => 1,
            Configuration::WholeRobot => 3,
        }
    }

    /// Joint-side applied torques at state `x` in slip states `slip`: `N (tau_m + sliding) - N^2 F q'`.
    #[inline]
    pub(super) fn applied(&self, tm: &[f64; 3], slip: &[SlipState; 3], x: &[f64; 6]) -> [f64; 3] {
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
    pub(super) fn applied_split(
        &self,
        tm: &[f64; 3],
        slip: &[SlipState; 3],
        dq: &[f64; 3],
    ) -> [f64; 3] {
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
    pub(super) fn applied_lanes(&self, tm: &[f64; 3], slip: &[SlipState; 3]) -> (L4, f64) {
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
    /// ([`Model::forward_dynamics_reference`](crate::delta::dynamics::Model::forward_dynamics_reference)): the
    /// plant's step as it was before the 3x3 rewrite, kept so that tests compare the two trajectories and
    /// the benchmark times both. Slower; not for loops.
    pub fn advance_reference(&mut self, dt_s: f64) {
        self.advance_held::<true>(dt_s);
    }

    #[inline]
    pub(super) fn advance_held<const REFERENCE: bool>(&mut self, dt_s: f64) {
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
    pub(super) fn substep<const REFERENCE: bool, const SHORT: bool>(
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
    pub(super) fn step_general<const SHORT: bool>(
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
    pub(super) fn step_3x3<const SHORT: bool>(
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

    /// Breakaway decision for the stuck shafts: release any whose holding torque exceeds the static level,
    /// re-evaluating the others with it released (at most three rounds). Does not change `self`. Returns
    /// the slip states and, when the last evaluation was made in them (at the present state), that
    /// evaluation: the first RK4 stage's, which the 3x3 step then reuses.
    pub(super) fn breakaway<const REFERENCE: bool>(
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
}
