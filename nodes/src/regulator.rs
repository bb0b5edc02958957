//! Discrete-time joint controllers at sampling time `Ts`: P-PI (Fig. 2), P-P-PI (Fig. 3) and a PID baseline.
//!
//! Structure (so that the nominal closed loops are (8) and (14)):
//! - P-PI: `v_ref = Kp (qd - q) [+ dqd + ddqd/(km Kv)]`, `u = PI_v(v_ref - dq)`, `PI_v = Kv (1 + s Tv)/s`.
//! - P-P-PI: `v_ref = Kp (qd - q) [+ dqd]`, `a_ref = Kv (v_ref - dq) [+ (1 + 1/(km KA)) ddqd]`,
//!   `u = PI_a(a_ref - ddq)`, `PI_a = KA (1 + s TA)/s`.
//! - PID: `u = kp e + ki integral(e) - kd D_f(q) [+ (dqd + Tm ddqd)/km]`, `e = qd - q`, derivative on the
//!   measurement through the filter `D_f(s) = s/(1 + s Tf)` with `Tf = max(kd/(10 kp), Ts)`.
//!
//! Every scheme may add the static-friction term `u_s sign(dqd)` to the command
//! ([`crate::feedforward::static_friction`]).
//!
//! **Discretization of the PI** `K (1 + s T)/s = K T + K/s`: Tustin (trapezoidal) integrator in positional form,
//! `I[k] = I[k-1] + Ts/2 (e[k] + e[k-1])`, `u[k] = K (T e[k] + I[k])`, i.e. `C(z) = K (T + (Ts/2)(z+1)/(z-1))`
//! (see [`pi_tustin_coefficients`]). Tustin keeps the PI zero at the right place to first order in `Ts` and maps
//! the integrator pole exactly to `z = 1`. After [`JointController::reset`] the state is `I = 0`, `e[-1] = 0`.
//!
//! **Anti-windup**: conditional integration. The integrator update of sample `k` is skipped when the
//! unsaturated output with the update would be above `u_max` (below `u_min`) and the update itself increases
//! (decreases) the output. The integrator therefore never grows while the command is saturated in the same
//! direction, and starts unwinding as soon as the error changes sign.
//!
//! The command is computed at sample `k` from the measurement of sample `k` and is meant to be applied at
//! sample `k` (no delay inside the controller). `step` does not allocate and never panics: a non-finite input
//! (or a non-finite result) leaves the state untouched, returns the last finite command (0 after a reset) and
//! increments [`JointController::faults`].

use crate::design::{
    non_negative, positive, DesignError, MotorModel, PidGains, PpiGains, PppiGains,
};
use crate::feedforward::FeedforwardGains;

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

/// Output saturation of the command, in output units (V for voltage control, A for current control).
/// Infinite bounds are allowed (no saturation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lower bound of the command.
    pub u_min: f64,
    /// Upper bound of the command.
    pub u_max: f64,
}

impl Limits {
    /// Symmetric limits `[-u, u]`.
    pub fn symmetric(u: f64) -> Self {
        Self {
            u_min: -u,
            u_max: u,
        }
    }

    /// No saturation.
    pub fn none() -> Self {
        Self::symmetric(f64::INFINITY)
    }

    fn validate(self) -> Result<Self, DesignError> {
        if self.u_min.is_nan() || self.u_max.is_nan() || self.u_min >= self.u_max {
            Err(DesignError::InvalidLimits {
                u_min: self.u_min,
                u_max: self.u_max,
            })
        } else {
            Ok(self)
        }
    }
}

/// Which feedforward actions a controller adds (formulas in [`crate::feedforward`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Feedforward {
    /// Add the velocity feedforward (the `dqd` terms).
    pub velocity: bool,
    /// Add the acceleration feedforward (the `ddqd` terms).
    pub acceleration: bool,
    /// Static-friction compensation `u_s` in output units (V or A), added as `u_s sign(dqd)`; 0 disables it.
    pub static_friction: f64,
}

impl Feedforward {
    /// No feedforward at all.
    pub fn none() -> Self {
        Self::default()
    }

    /// Velocity and acceleration feedforward, no static-friction compensation.
    pub fn velocity_acceleration() -> Self {
        Self {
            velocity: true,
            acceleration: true,
            static_friction: 0.0,
        }
    }
}

/// Tustin PI coefficients: for `C(z) = K (T + (Ts/2)(z+1)/(z-1))` (the PI `K (1 + s T)/s`), returns `(b0, b1)`
/// with `u[k] - u[k-1] = b0 e[k] + b1 e[k-1]`: `b0 = K (T + Ts/2)`, `b1 = K (Ts/2 - T)`.
/// `k` is the gain `K`, `t_s` the zero time constant `T` (s), `ts_s` the sampling time (s).
pub fn pi_tustin_coefficients(k: f64, t_s: f64, ts_s: f64) -> (f64, f64) {
    (k * (t_s + 0.5 * ts_s), k * (0.5 * ts_s - t_s))
}

/// Tustin integrator with conditional integration; shared by the three controllers.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Integrator {
    /// Integral of the error, error units times s.
    value: f64,
    /// Previous error.
    e_prev: f64,
}

/// The result of one candidate integrator step, committed only if finite.
struct Candidate {
    value: f64,
    u: f64,
    saturated: bool,
}

impl Integrator {
    const ZERO: Self = Self {
        value: 0.0,
        e_prev: 0.0,
    };

    /// Output `u = direct + gain * I[k]` with conditional integration; returns the candidate state.
    #[inline]
    fn candidate(&self, e: f64, direct: f64, gain: f64, ts_s: f64, limits: &Limits) -> Candidate {
        let increment = 0.5 * ts_s * (e + self.e_prev);
        let mut value = self.value + increment;
        let u_try = direct + gain * value;
        let push = gain * increment;
        if (u_try > limits.u_max && push > 0.0) || (u_try < limits.u_min && push < 0.0) {
            value = self.value;
        }
        let u = direct + gain * value;
        let saturated = u > limits.u_max || u < limits.u_min;
        Candidate {
            value,
            u: u.clamp(limits.u_min, limits.u_max),
            saturated,
        }
    }
}

/// Bookkeeping common to the three controllers.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Health {
    last_u: f64,
    faults: u64,
    saturated: u64,
}

impl Health {
    const ZERO: Self = Self {
        last_u: 0.0,
        faults: 0,
        saturated: 0,
    };

    /// Commits `c` into `integ` if finite; returns the command.
    #[inline]
    fn commit(&mut self, integ: &mut Integrator, e: f64, c: Candidate) -> f64 {
        if !(c.u.is_finite() && c.value.is_finite()) {
            self.faults += 1;
            return self.last_u;
        }
        integ.value = c.value;
        integ.e_prev = e;
        if c.saturated {
            self.saturated += 1;
        }
        self.last_u = c.u;
        c.u
    }

    #[inline]
    fn fault(&mut self) -> f64 {
        self.faults += 1;
        self.last_u
    }
}

#[inline]
fn finite3(a: f64, b: f64, c: f64) -> bool {
    a.is_finite() && b.is_finite() && c.is_finite()
}

/// Discrete P-PI controller (Fig. 2).
#[derive(Debug, Clone, PartialEq)]
pub struct PpiController {
    gains: PpiGains,
    ts_s: f64,
    limits: Limits,
    ff: FeedforwardGains,
    integ: Integrator,
    health: Health,
}

impl PpiController {
    /// A P-PI controller with gains `gains`, motor gain `km` (for the acceleration feedforward
    /// `ddqd/(km Kv)`), sampling time `ts_s` (s), output limits and feedforward.
    ///
    /// # Errors
    /// [`DesignError::NotPositive`] for a non-positive or non-finite gain, `km` or `ts_s`;
    /// [`DesignError::Negative`] for a negative static friction; [`DesignError::InvalidLimits`].
    pub fn new(
        gains: PpiGains,
        km: f64,
        ts_s: f64,
        limits: Limits,
        ff: Feedforward,
    ) -> Result<Self, DesignError> {
        positive("kp", gains.kp)?;
        positive("kv", gains.kv)?;
        positive("tv", gains.tv_s)?;
        positive("km", km)?;
        positive("ts", ts_s)?;
        non_negative("static_friction", ff.static_friction)?;
        Ok(Self {
            gains,
            ts_s,
            limits: limits.validate()?,
            ff: FeedforwardGains::ppi(km, gains.kv, &ff),
            integ: Integrator::ZERO,
            health: Health::ZERO,
        })
    }

    /// One sample: command `u[k]` (output units), saturated. See the module docs.
    #[inline]
    pub fn step(&mut self, r: &JointReference, y: &JointMeasurement) -> f64 {
        if !(finite3(r.q, r.dq, r.ddq) && y.q.is_finite() && y.dq.is_finite()) {
            return self.health.fault();
        }
        let g = &self.gains;
        let v_ref = g.kp * (r.q - y.q) + self.ff.velocity * r.dq + self.ff.acceleration * r.ddq;
        let e = v_ref - y.dq;
        let direct = g.kv * g.tv_s * e + self.ff.friction_term(r);
        let c = self
            .integ
            .candidate(e, direct, g.kv, self.ts_s, &self.limits);
        self.health.commit(&mut self.integ, e, c)
    }

    /// Back to the initial state (integrator and previous error zero, last command 0); counters kept.
    pub fn reset(&mut self) {
        self.integ = Integrator::ZERO;
        self.health.last_u = 0.0;
    }

    /// The gains.
    pub fn gains(&self) -> &PpiGains {
        &self.gains
    }

    /// The integrator state `I` (rad: integral of the velocity error).
    pub fn integrator(&self) -> f64 {
        self.integ.value
    }

    /// Samples with a non-finite input or result.
    pub fn faults(&self) -> u64 {
        self.health.faults
    }

    /// Samples whose unsaturated command was outside the limits.
    pub fn saturated_samples(&self) -> u64 {
        self.health.saturated
    }
}

/// Discrete P-P-PI controller (Fig. 3).
#[derive(Debug, Clone, PartialEq)]
pub struct PppiController {
    gains: PppiGains,
    ts_s: f64,
    limits: Limits,
    ff: FeedforwardGains,
    integ: Integrator,
    health: Health,
}

impl PppiController {
    /// A P-P-PI controller with gains `gains`, motor gain `km` (for the acceleration feedforward
    /// `(1 + 1/(km KA)) ddqd`), sampling time `ts_s` (s), output limits and feedforward.
    ///
    /// # Errors
    /// [`DesignError::NotPositive`] for a non-positive or non-finite gain, `km` or `ts_s`;
    /// [`DesignError::Negative`] for a negative static friction; [`DesignError::InvalidLimits`].
    pub fn new(
        gains: PppiGains,
        km: f64,
        ts_s: f64,
        limits: Limits,
        ff: Feedforward,
    ) -> Result<Self, DesignError> {
        positive("kp", gains.kp)?;
        positive("kv", gains.kv)?;
        positive("ka", gains.ka)?;
        positive("ta", gains.ta_s)?;
        positive("km", km)?;
        positive("ts", ts_s)?;
        non_negative("static_friction", ff.static_friction)?;
        Ok(Self {
            gains,
            ts_s,
            limits: limits.validate()?,
            ff: FeedforwardGains::pppi(km, gains.ka, &ff),
            integ: Integrator::ZERO,
            health: Health::ZERO,
        })
    }

    /// One sample: command `u[k]` (output units), saturated. See the module docs.
    #[inline]
    pub fn step(&mut self, r: &JointReference, y: &JointMeasurement) -> f64 {
        if !(finite3(r.q, r.dq, r.ddq) && finite3(y.q, y.dq, y.ddq)) {
            return self.health.fault();
        }
        let g = &self.gains;
        let v_ref = g.kp * (r.q - y.q) + self.ff.velocity * r.dq;
        let a_ref = g.kv * (v_ref - y.dq) + self.ff.acceleration * r.ddq;
        let e = a_ref - y.ddq;
        let direct = g.ka * g.ta_s * e + self.ff.friction_term(r);
        let c = self
            .integ
            .candidate(e, direct, g.ka, self.ts_s, &self.limits);
        self.health.commit(&mut self.integ, e, c)
    }

    /// Back to the initial state (integrator and previous error zero, last command 0); counters kept.
    pub fn reset(&mut self) {
        self.integ = Integrator::ZERO;
        self.health.last_u = 0.0;
    }

    /// The gains.
    pub fn gains(&self) -> &PppiGains {
        &self.gains
    }

    /// The integrator state `I` (rad/s: integral of the acceleration error).
    pub fn integrator(&self) -> f64 {
        self.integ.value
    }

    /// Samples with a non-finite input or result.
    pub fn faults(&self) -> u64 {
        self.health.faults
    }

    /// Samples whose unsaturated command was outside the limits.
    pub fn saturated_samples(&self) -> u64 {
        self.health.saturated
    }
}

/// Ratio `kd/kp` over the derivative filter time constant of the PID: `Tf = max(kd/(N kp), Ts)`, N = 10.
pub const PID_DERIVATIVE_FILTER_N: f64 = 10.0;

/// Discrete PID baseline: derivative on the measured position through a first-order filter
/// `s/(1 + s Tf)` (Tustin), `Tf = max(kd/(10 kp), Ts)`; integrator as for the PI (Tustin, conditional).
#[derive(Debug, Clone, PartialEq)]
pub struct PidController {
    gains: PidGains,
    ts_s: f64,
    tf_s: f64,
    limits: Limits,
    ff: FeedforwardGains,
    integ: Integrator,
    health: Health,
    /// Filtered derivative of `q`, rad/s.
    d: f64,
    /// Previous measured position; `None` right after a reset (no derivative kick on the first sample).
    q_prev: Option<f64>,
}

impl PidController {
    /// A PID controller with gains `gains`, sampling time `ts_s` (s), output limits, feedforward, and the
    /// motor model used by the feedforward `u += (dqd + Tm ddqd)/km`.
    ///
    /// # Errors
    /// [`DesignError::NotPositive`] for a bad `kp`, `ts_s`, `km`, `Tm`; [`DesignError::Negative`] for a
    /// negative `ki`, `kd` or static friction; [`DesignError::InvalidLimits`].
    pub fn new(
        gains: PidGains,
        ts_s: f64,
        limits: Limits,
        ff: Feedforward,
        model: &MotorModel,
    ) -> Result<Self, DesignError> {
        positive("kp", gains.kp)?;
        non_negative("ki", gains.ki)?;
        non_negative("kd", gains.kd)?;
        positive("ts", ts_s)?;
        positive("km", model.km)?;
        positive("tm", model.tm_s)?;
        non_negative("static_friction", ff.static_friction)?;
        Ok(Self {
            gains,
            ts_s,
            tf_s: (gains.kd / (PID_DERIVATIVE_FILTER_N * gains.kp)).max(ts_s),
            limits: limits.validate()?,
            ff: FeedforwardGains::pid(model, &ff),
            integ: Integrator::ZERO,
            health: Health::ZERO,
            d: 0.0,
            q_prev: None,
        })
    }

    /// One sample: command `u[k]` (output units), saturated. See the module docs.
    #[inline]
    pub fn step(&mut self, r: &JointReference, y: &JointMeasurement) -> f64 {
        if !(finite3(r.q, r.dq, r.ddq) && y.q.is_finite()) {
            return self.health.fault();
        }
        let g = &self.gains;
        let e = r.q - y.q;
        let q_prev = self.q_prev.unwrap_or(y.q);
        let (tf, ts) = (self.tf_s, self.ts_s);
        let d = ((2.0 * tf - ts) * self.d + 2.0 * (y.q - q_prev)) / (2.0 * tf + ts);
        let direct = g.kp * e - g.kd * d
            + self.ff.velocity * r.dq
            + self.ff.acceleration * r.ddq
            + self.ff.friction_term(r);
        let c = self.integ.candidate(e, direct, g.ki, ts, &self.limits);
        let faults = self.health.faults;
        let u = self.health.commit(&mut self.integ, e, c);
        if self.health.faults == faults && d.is_finite() {
            self.d = d;
            self.q_prev = Some(y.q);
        }
        u
    }

    /// Back to the initial state; counters kept.
    pub fn reset(&mut self) {
        self.integ = Integrator::ZERO;
        self.health.last_u = 0.0;
        self.d = 0.0;
        self.q_prev = None;
    }

    /// The gains.
    pub fn gains(&self) -> &PidGains {
        &self.gains
    }

    /// The derivative filter time constant `Tf`, s.
    pub fn derivative_filter_time_constant_s(&self) -> f64 {
        self.tf_s
    }

    /// The integrator state `I` (rad s: integral of the position error).
    pub fn integrator(&self) -> f64 {
        self.integ.value
    }

    /// Samples with a non-finite input or result.
    pub fn faults(&self) -> u64 {
        self.health.faults
    }

    /// Samples whose unsaturated command was outside the limits.
    pub fn saturated_samples(&self) -> u64 {
        self.health.saturated
    }
}

/// One of the three joint controllers, stepped through one interface.
#[derive(Debug, Clone, PartialEq)]
pub enum JointController {
    /// P-PI (Fig. 2).
    Ppi(PpiController),
    /// P-P-PI (Fig. 3).
    Pppi(PppiController),
    /// PID baseline.
    Pid(PidController),
}

impl JointController {
    /// One sample: reference and measurement at instant k -> command u[k] (V or A), saturated. No allocation,
    /// no panic: non-finite input -> output held at the last finite value (or 0) and the fault counter incremented.
    #[inline]
    pub fn step(&mut self, r: &JointReference, y: &JointMeasurement) -> f64 {
        match self {
            Self::Ppi(c) => c.step(r, y),
            Self::Pppi(c) => c.step(r, y),
            Self::Pid(c) => c.step(r, y),
        }
    }

    /// Back to the initial state (integrators zero, last command 0); the counters are kept.
    pub fn reset(&mut self) {
        match self {
            Self::Ppi(c) => c.reset(),
            Self::Pppi(c) => c.reset(),
            Self::Pid(c) => c.reset(),
        }
    }

    /// Samples with a non-finite input (or result) seen since construction.
    pub fn faults(&self) -> u64 {
        match self {
            Self::Ppi(c) => c.faults(),
            Self::Pppi(c) => c.faults(),
            Self::Pid(c) => c.faults(),
        }
    }

    /// Samples whose unsaturated command was outside the limits.
    pub fn saturated_samples(&self) -> u64 {
        match self {
            Self::Ppi(c) => c.saturated_samples(),
            Self::Pppi(c) => c.saturated_samples(),
            Self::Pid(c) => c.saturated_samples(),
        }
    }

    /// The integrator state of the controller's PI (units depend on the scheme).
    pub fn integrator(&self) -> f64 {
        match self {
            Self::Ppi(c) => c.integrator(),
            Self::Pppi(c) => c.integrator(),
            Self::Pid(c) => c.integrator(),
        }
    }
}

impl From<PpiController> for JointController {
    fn from(c: PpiController) -> Self {
        Self::Ppi(c)
    }
}

impl From<PppiController> for JointController {
    fn from(c: PppiController) -> Self {
        Self::Pppi(c)
    }
}

impl From<PidController> for JointController {
    fn from(c: PidController) -> Self {
        Self::Pid(c)
    }
}
