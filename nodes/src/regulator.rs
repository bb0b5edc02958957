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
//! The three laws share one [`PiCore`] (sampling time, limits, this integrator, its anti-windup and the
//! health counters); each law only forms its error and its direct term.
//!
//! **Anti-windup**: conditional integration. The integrator update of sample `k` is skipped when the
//! unsaturated output computed with the *previous* integrator value is already at or above `u_max` (at or
//! below `u_min`) and the update would push it further (same sign). The integrator therefore stops at most one
//! update past the point where the command saturates, never grows while saturated in the same direction, and
//! unwinds as soon as the error changes sign.
//!
//! The command is computed at sample `k` from the measurement of sample `k` and is meant to be applied at
//! sample `k` (no delay inside the controller). `step` does not allocate and never panics: a non-finite input
//! (or a non-finite result) leaves the state untouched, returns the last finite command (0 after a reset) and
//! increments [`PiCore::faults`].

use crate::design::{
    non_negative, positive, DesignError, MotorModel, PidGains, PpiGains, PppiGains,
};
use crate::feedforward::{Feedforward, FeedforwardGains};
use crate::signals::{JointMeasurement, JointReference};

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

/// Tustin PI coefficients: for `C(z) = K (T + (Ts/2)(z+1)/(z-1))` (the PI `K (1 + s T)/s`), returns `(b0, b1)`
/// with `u[k] - u[k-1] = b0 e[k] + b1 e[k-1]`: `b0 = K (T + Ts/2)`, `b1 = K (Ts/2 - T)`.
/// `k` is the gain `K`, `t_s` the zero time constant `T` (s), `ts_s` the sampling time (s).
pub fn pi_tustin_coefficients(k: f64, t_s: f64, ts_s: f64) -> (f64, f64) {
    (k * (t_s + 0.5 * ts_s), k * (0.5 * ts_s - t_s))
}

/// What the three control laws share: the sampling time, the output limits, the Tustin integrator with
/// conditional integration (module docs), the last finite command, and the fault and saturation counters.
///
/// A law forms its error `e` and its direct term; [`PiCore::update`] integrates `e` and returns
/// `u = direct + gain I[k]`, saturated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiCore {
    ts_s: f64,
    limits: Limits,
    /// Integral of the error, error units times s.
    integral: f64,
    /// Previous error.
    e_prev: f64,
    last_u: f64,
    faults: u64,
    saturated: u64,
}

impl PiCore {
    /// A core at rest, sampling at `ts_s` (s), with output limits `limits`.
    ///
    /// # Errors
    /// [`DesignError::NotPositive`] for a non-positive or non-finite `ts_s`; [`DesignError::InvalidLimits`].
    pub fn new(ts_s: f64, limits: Limits) -> Result<Self, DesignError> {
        positive("ts", ts_s)?;
        Ok(Self {
            ts_s,
            limits: limits.validate()?,
            integral: 0.0,
            e_prev: 0.0,
            last_u: 0.0,
            faults: 0,
            saturated: 0,
        })
    }

    /// The core of a law driving a motor of gain `km`, sampled at `ts_s` (s), with output `limits` and
    /// feedforward `ff`.
    ///
    /// # Errors
    /// [`DesignError::NotPositive`] for a bad `km` or `ts_s`; [`DesignError::Negative`] for a negative
    /// static friction; [`DesignError::InvalidLimits`].
    pub fn for_law(
        km: f64,
        ts_s: f64,
        limits: Limits,
        ff: &Feedforward,
    ) -> Result<Self, DesignError> {
        positive("km", km)?;
        let core = Self::new(ts_s, limits)?;
        non_negative("static_friction", ff.static_friction)?;
        Ok(core)
    }

    /// One sample: integrates the error `e` (Tustin, conditional integration) and returns the saturated
    /// command `direct + gain I[k]`. A non-finite result leaves the state untouched, is counted as a fault
    /// and returns the last finite command.
    #[inline]
    pub fn update(&mut self, e: f64, direct: f64, gain: f64) -> f64 {
        let increment = 0.5 * self.ts_s * (e + self.e_prev);
        let u_held = direct + gain * self.integral;
        let push = gain * increment;
        let limits = &self.limits;
        let integral =
            if (u_held >= limits.u_max && push > 0.0) || (u_held <= limits.u_min && push < 0.0) {
                self.integral
            } else {
                self.integral + increment
            };
        let u = direct + gain * integral;
        let saturated = u > limits.u_max || u < limits.u_min;
        let u = u.clamp(limits.u_min, limits.u_max);
        if !(u.is_finite() && integral.is_finite()) {
            self.faults += 1;
            return self.last_u;
        }
        self.integral = integral;
        self.e_prev = e;
        if saturated {
            self.saturated += 1;
        }
        self.last_u = u;
        u
    }

    /// A sample with a non-finite input: counted as a fault; returns the last finite command.
    #[inline]
    pub fn fault(&mut self) -> f64 {
        self.faults += 1;
        self.last_u
    }

    /// Back to the initial state (integrator and previous error zero, last command 0); counters kept.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.e_prev = 0.0;
        self.last_u = 0.0;
    }

    /// The sampling time, s.
    pub fn ts_s(&self) -> f64 {
        self.ts_s
    }

    /// The integrator state `I` (the law's error units times s).
    pub fn integrator(&self) -> f64 {
        self.integral
    }

    /// Samples with a non-finite input or result.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// Samples whose unsaturated command was outside the limits.
    pub fn saturated_samples(&self) -> u64 {
        self.saturated
    }
}

/// Each `(name, value)` finite and > 0, checked in order.
fn positive_all(named: &[(&'static str, f64)]) -> Result<(), DesignError> {
    for &(name, value) in named {
        positive(name, value)?;
    }
    Ok(())
}

#[inline]
fn finite3(a: f64, b: f64, c: f64) -> bool {
    a.is_finite() && b.is_finite() && c.is_finite()
}

/// A cascade of proportional loops closed by one PI on the [`PiCore`]: its gains `G`, its feedforward
/// coefficients and the core. [`PpiController`] and [`PppiController`] are the two the paper compares.
#[derive(Debug, Clone, PartialEq)]
pub struct CascadeLaw<G> {
    gains: G,
    ff: FeedforwardGains,
    core: PiCore,
}

impl<G> CascadeLaw<G> {
    /// The gains.
    pub fn gains(&self) -> &G {
        &self.gains
    }

    /// The shared core (the integrator is in rad for the P-PI, the integral of the velocity error; in
    /// rad/s for the P-P-PI, the integral of the acceleration error).
    pub fn core(&self) -> &PiCore {
        &self.core
    }
}

/// Discrete P-PI controller (Fig. 2).
pub type PpiController = CascadeLaw<PpiGains>;

/// Discrete P-P-PI controller (Fig. 3).
pub type PppiController = CascadeLaw<PppiGains>;

impl CascadeLaw<PpiGains> {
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
        positive_all(&[("kp", gains.kp), ("kv", gains.kv), ("tv", gains.tv_s)])?;
        let core = PiCore::for_law(km, ts_s, limits, &ff)?;
        let ff = FeedforwardGains::ppi(km, gains.kv, &ff);
        Ok(Self { gains, ff, core })
    }

    /// One sample: command `u[k]` (output units), saturated. See the module docs.
    #[inline]
    pub fn step(&mut self, r: &JointReference, y: &JointMeasurement) -> f64 {
        if !(finite3(r.q, r.dq, r.ddq) && y.q.is_finite() && y.dq.is_finite()) {
            return self.core.fault();
        }
        let g = &self.gains;
        let v_ref = g.kp * (r.q - y.q) + self.ff.velocity * r.dq + self.ff.acceleration * r.ddq;
        let e = v_ref - y.dq;
        let direct = g.kv * g.tv_s * e + self.ff.friction_term(r);
        self.core.update(e, direct, g.kv)
    }
}

impl CascadeLaw<PppiGains> {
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
        let named = [
            ("kp", gains.kp),
            ("kv", gains.kv),
            ("ka", gains.ka),
            ("ta", gains.ta_s),
        ];
        positive_all(&named)?;
        let ff_gains = FeedforwardGains::pppi(km, gains.ka, &ff);
        Ok(Self {
            gains,
            core: PiCore::for_law(km, ts_s, limits, &ff)?,
            ff: ff_gains,
        })
    }

    /// One sample: command `u[k]` (output units), saturated. See the module docs.
    #[inline]
    pub fn step(&mut self, r: &JointReference, y: &JointMeasurement) -> f64 {
        if !(finite3(r.q, r.dq, r.ddq) && finite3(y.q, y.dq, y.ddq)) {
            return self.core.fault();
        }
        let g = &self.gains;
        let v_ref = g.kp * (r.q - y.q) + self.ff.velocity * r.dq;
        let a_ref = g.kv * (v_ref - y.dq) + self.ff.acceleration * r.ddq;
        let e = a_ref - y.ddq;
        let direct = g.ka * g.ta_s * e + self.ff.friction_term(r);
        self.core.update(e, direct, g.ka)
    }
}

/// Ratio `kd/kp` over the derivative filter time constant of the PID: `Tf = max(kd/(N kp), Ts)`, N = 10.
pub const PID_DERIVATIVE_FILTER_N: f64 = 10.0;

/// Discrete PID baseline: derivative on the measured position through a first-order filter
/// `s/(1 + s Tf)` (Tustin), `Tf = max(kd/(10 kp), Ts)`; integrator as for the PI (Tustin, conditional).
#[derive(Debug, Clone, PartialEq)]
pub struct PidController {
    gains: PidGains,
    tf_s: f64,
    ff: FeedforwardGains,
    core: PiCore,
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
            tf_s: (gains.kd / (PID_DERIVATIVE_FILTER_N * gains.kp)).max(ts_s),
            ff: FeedforwardGains::pid(model, &ff),
            core: PiCore::new(ts_s, limits)?,
            d: 0.0,
            q_prev: None,
        })
    }

    /// One sample: command `u[k]` (output units), saturated. See the module docs.
    #[inline]
    pub fn step(&mut self, r: &JointReference, y: &JointMeasurement) -> f64 {
        if !(finite3(r.q, r.dq, r.ddq) && y.q.is_finite()) {
            return self.core.fault();
        }
        let g = &self.gains;
        let e = r.q - y.q;
        let q_prev = self.q_prev.unwrap_or(y.q);
        let (tf, ts) = (self.tf_s, self.core.ts_s());
        let d = ((2.0 * tf - ts) * self.d + 2.0 * (y.q - q_prev)) / (2.0 * tf + ts);
        let direct = g.kp * e - g.kd * d
            + self.ff.velocity * r.dq
            + self.ff.acceleration * r.ddq
            + self.ff.friction_term(r);
        let faults = self.core.faults();
        let u = self.core.update(e, direct, g.ki);
        if self.core.faults() == faults && d.is_finite() {
            self.d = d;
            self.q_prev = Some(y.q);
        }
        u
    }

    /// Back to the initial state (the core's and the derivative filter's); counters kept.
    pub fn reset(&mut self) {
        self.core.reset();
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

    /// The shared core; its integrator is in rad s (the integral of the position error).
    pub fn core(&self) -> &PiCore {
        &self.core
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
    /// One sample: reference and measurement at instant k -> command `u[k]` (V or A), saturated. No allocation,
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
            Self::Ppi(c) => c.core.reset(),
            Self::Pppi(c) => c.core.reset(),
            Self::Pid(c) => c.reset(),
        }
    }

    /// The shared core: integrator state (units depend on the scheme), fault and saturation counters.
    pub fn core(&self) -> &PiCore {
        match self {
            Self::Ppi(c) => &c.core,
            Self::Pppi(c) => &c.core,
            Self::Pid(c) => &c.core,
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

/// Test helpers: the nominal plant `M(s)` driven through a zero-order hold, integrated in closed form.
#[cfg(test)]
pub(crate) mod testplant {
    use super::*;

    /// `M(s) = km/(s (1 + s Tm))` with state `(q, dq)`.
    pub struct Motor {
        pub km: f64,
        pub tm: f64,
        pub q: f64,
        pub dq: f64,
    }

    impl Motor {
        /// The motor of `model` at rest at 0.
        pub fn at_rest(model: &MotorModel) -> Self {
            Motor {
                km: model.km,
                tm: model.tm_s,
                q: 0.0,
                dq: 0.0,
            }
        }

        /// Exact response to the command `u` held for `ts` s.
        pub fn hold(&mut self, u: f64, ts: f64) {
            let e = (-ts / self.tm).exp();
            let v_inf = self.km * u;
            let dv = self.dq - v_inf;
            self.q += v_inf * ts + dv * self.tm * (1.0 - e);
            self.dq = v_inf + dv * e;
        }
    }

    /// One control sample with ideal measurements: `q`, `dq` exact; `ddq` the acceleration right after the
    /// new command is applied, `(km u[k] - dq)/Tm`: the algebraic loop of the continuous-time scheme, solved
    /// exactly using that the command is affine in the measured acceleration (probed on clones).
    pub fn step_ideal(c: &mut JointController, m: &Motor, r: &JointReference) -> f64 {
        let y0 = JointMeasurement {
            q: m.q,
            dq: m.dq,
            ddq: 0.0,
        };
        let ddq = match c {
            JointController::Pppi(_) => {
                let u0 = c.clone().step(r, &y0);
                let u1 = c.clone().step(r, &JointMeasurement { ddq: 1.0, ..y0 });
                (m.km * u0 - m.dq) / (m.tm - m.km * (u1 - u0))
            }
            _ => 0.0,
        };
        c.step(r, &JointMeasurement { ddq, ..y0 })
    }
}

#[cfg(test)]
mod tests {
    use super::testplant::*;
    use super::*;
    use crate::design::{design_ppi, design_pppi, DesignSpec};
    use crate::signals::{JointMeasurement, JointReference};

    const MODEL: MotorModel = MotorModel::SECTION_IV;
    const SPEC: DesignSpec = DesignSpec::SECTION_IV;

    /// The controller's increments equal the Tustin difference equation `b0 e[k] + b1 e[k-1]` (no saturation).
    #[test]
    fn pi_increments_match_tustin_coefficients() {
        let g = design_ppi(&MODEL, &SPEC).unwrap().gains;
        let ts = 1e-3;
        let mut c =
            PpiController::new(g, MODEL.km, ts, Limits::none(), Feedforward::none()).unwrap();
        let (b0, b1) = pi_tustin_coefficients(g.kv, g.tv_s, ts);
        let r = JointReference::default();
        let (mut u_prev, mut e_prev) = (0.0, 0.0);
        for k in 0..50 {
            // v_ref = 0 so the velocity error is e = -dq.
            let e = (k as f64 * 0.37).sin() + 0.2;
            let u = c.step(
                &r,
                &JointMeasurement {
                    q: 0.0,
                    dq: -e,
                    ddq: 0.0,
                },
            );
            assert!((u - u_prev - (b0 * e + b1 * e_prev)).abs() < 1e-12, "k{k}");
            u_prev = u;
            e_prev = e;
        }
    }

    /// The PI's response in closed form, from the integrator alone (not from the coefficients): to an
    /// alternating error `e[k] = (-1)^k` (Nyquist) the Tustin integrator only holds its first half step, so
    /// `u[k] = K T (-1)^k + K Ts/2` (`C(z = -1) = K T`); to a constant error `e` the command ramps by
    /// `K Ts e` per sample from `K (T + Ts/2) e`.
    #[test]
    fn pi_response_to_nyquist_and_constant_errors_is_the_closed_form() {
        let g = design_ppi(&MODEL, &SPEC).unwrap().gains;
        let ts = 1e-3;
        let mk =
            || PpiController::new(g, MODEL.km, ts, Limits::none(), Feedforward::none()).unwrap();
        // v_ref = 0, so the velocity error is e = -dq.
        let y = |e: f64| JointMeasurement {
            q: 0.0,
            dq: -e,
            ddq: 0.0,
        };
        let r = JointReference::default();
        let (k, t) = (g.kv, g.tv_s);
        let mut c = mk();
        for n in 0..200 {
            let e = if n % 2 == 0 { 1.0 } else { -1.0 };
            let want = k * t * e + k * ts / 2.0;
            let u = c.step(&r, &y(e));
            assert!((u - want).abs() < 1e-12 * k, "n{n}: {u} vs {want}");
        }
        let mut c = mk();
        let e = 0.3;
        for n in 0..200 {
            let want = k * (t * e + ts * e * (n as f64 + 0.5));
            let u = c.step(&r, &y(e));
            assert!(
                (u - want).abs() < 1e-12 * k * (1.0 + n as f64),
                "n{n}: {u} vs {want}"
            );
        }
    }

    /// Anti-windup: a long saturating error does not grow the integrator, and the command leaves saturation
    /// within a few samples once the error reverses; without it (infinite limits, same data), the
    /// integrator keeps growing.
    #[test]
    fn conditional_integration_bounds_the_integrator_and_recovers_fast() {
        let g = design_pppi(&MODEL, &SPEC, 1000.0, None).unwrap().gains;
        let ts = 1e-3;
        let mk = |l| PppiController::new(g, MODEL.km, ts, l, Feedforward::none()).unwrap();
        let (mut sat, mut free) = (mk(Limits::symmetric(10.0)), mk(Limits::none()));
        let r = JointReference::default();
        // Acceleration error +100 rad/s^2: u = KA (TA e + I) = 1.06 V + 0.617 I, I += 100 Ts: saturates after 0.145 s at I = 14.5.
        let y = JointMeasurement {
            q: 0.0,
            dq: 0.0,
            ddq: -100.0,
        };
        let mut i_at_sat = None;
        for _ in 0..2000 {
            let u = sat.step(&r, &y);
            free.step(&r, &y);
            if u >= 10.0 && i_at_sat.is_none() {
                i_at_sat = Some(sat.core().integrator());
            }
        }
        let i_at_sat = i_at_sat.expect("saturates");
        assert!(
            sat.core().integrator() <= i_at_sat + 1e-12,
            "{} > {}",
            sat.core().integrator(),
            i_at_sat
        );
        assert!(sat.core().integrator() < 15.0 && free.core().integrator() > 199.0);
        assert!(sat.core().saturated_samples() > 1500);
        assert_eq!(free.core().saturated_samples(), 0);
        // Reverse the error: out of saturation within 20 ms (the free integrator would need ~1.8 s to unwind).
        let y = JointMeasurement { ddq: 100.0, ..y };
        let mut k_out = None;
        for k in 0..100 {
            if sat.step(&r, &y) < 10.0 {
                k_out = Some(k);
                break;
            }
        }
        assert!(k_out.expect("recovers") < 20, "{k_out:?}");
    }

    #[test]
    fn non_finite_inputs_hold_the_output_and_count() {
        let g = design_pppi(&MODEL, &SPEC, 1000.0, None).unwrap().gains;
        let mk = || -> JointController {
            let limits = Limits::symmetric(100.0);
            let ff = Feedforward::none();
            PppiController::new(g, MODEL.km, 1e-3, limits, ff)
                .unwrap()
                .into()
        };
        let mut c = mk();
        let r = JointReference {
            q: 0.1,
            ..JointReference::default()
        };
        let y = JointMeasurement::default();
        let u1 = c.step(&r, &y);
        assert!(u1 != 0.0);
        for bad in [f64::NAN, f64::INFINITY] {
            assert_eq!(c.step(&r, &JointMeasurement { ddq: bad, ..y }), u1);
            assert_eq!(c.step(&JointReference { q: bad, ..r }, &y), u1);
        }
        assert_eq!(c.core().faults(), 4);
        // State untouched: the next good step continues as if the faults never happened.
        let mut fresh = mk();
        fresh.step(&r, &y);
        assert_eq!(c.step(&r, &y), fresh.step(&r, &y));
        // After reset a fault returns 0.
        c.reset();
        assert_eq!(c.step(&r, &JointMeasurement { q: f64::NAN, ..y }), 0.0);
        assert_eq!(c.core().faults(), 5);
    }

    #[test]
    fn bad_sampling_time_limits_gain_or_friction_are_refused_by_name() {
        let g = design_ppi(&MODEL, &SPEC).unwrap().gains;
        let ff = Feedforward::none();
        assert!(matches!(
            PpiController::new(g, MODEL.km, 0.0, Limits::none(), ff),
            Err(DesignError::NotPositive { name: "ts", .. })
        ));
        assert!(matches!(
            PpiController::new(
                g,
                MODEL.km,
                1e-3,
                Limits {
                    u_min: 1.0,
                    u_max: -1.0
                },
                ff
            ),
            Err(DesignError::InvalidLimits { .. })
        ));
        assert!(matches!(
            PpiController::new(
                PpiGains { kv: f64::NAN, ..g },
                MODEL.km,
                1e-3,
                Limits::none(),
                ff
            ),
            Err(DesignError::NotPositive { name: "kv", .. })
        ));
        let bad_ff = Feedforward {
            static_friction: -1.0,
            ..ff
        };
        assert!(matches!(
            PpiController::new(g, MODEL.km, 1e-3, Limits::none(), bad_ff),
            Err(DesignError::Negative {
                name: "static_friction",
                ..
            })
        ));
    }

    /// The discrete PID on the nominal model tracks a step with zero steady-state error, and its derivative
    /// filter constant is as documented.
    #[test]
    fn pid_closed_loop_settles() {
        let g = crate::design::design_pid(&MODEL, &SPEC, None).unwrap();
        let ts = 1e-4;
        let pid = PidController::new(g, ts, Limits::none(), Feedforward::none(), &MODEL).unwrap();
        assert!(
            (pid.derivative_filter_time_constant_s() - (g.kd / (10.0 * g.kp)).max(ts)).abs()
                < 1e-15
        );
        let mut c: JointController = pid.into();
        let mut m = Motor::at_rest(&MODEL);
        let r = JointReference {
            q: 1.0,
            ..JointReference::default()
        };
        let mut peak = 0.0f64;
        for _ in 0..10_000 {
            let u = step_ideal(&mut c, &m, &r);
            m.hold(u, ts);
            peak = peak.max(m.q);
        }
        assert!((m.q - 1.0).abs() < 1e-3, "q = {}", m.q);
        assert!(peak < 1.5, "peak {peak}");
    }

    /// Measured with a causal acceleration (the value at the end of the previous hold interval), the P-P-PI
    /// with XR = 1000 diverges whatever Ts: the acceleration loop's high-frequency gain `km KA TA/Tm = 2.5 > 1`
    /// meets a one-sample delay. (Why the paper needs the state-variable filter's roll-off, and why the
    /// closed-loop tests use the instantaneous acceleration.)
    #[test]
    fn pppi_with_one_sample_old_acceleration_diverges() {
        let g = design_pppi(&MODEL, &SPEC, 1000.0, None).unwrap().gains;
        assert!(MODEL.km * g.ka > 2.4);
        let ts = 1e-4;
        let mut c =
            PppiController::new(g, MODEL.km, ts, Limits::none(), Feedforward::none()).unwrap();
        let mut m = Motor::at_rest(&MODEL);
        let r = JointReference {
            q: 0.01,
            ..JointReference::default()
        };
        let mut u_prev = 0.0;
        let mut umax = 0.0f64;
        for _ in 0..200 {
            let ddq = (MODEL.km * u_prev - m.dq) / MODEL.tm_s;
            let u = c.step(
                &r,
                &JointMeasurement {
                    q: m.q,
                    dq: m.dq,
                    ddq,
                },
            );
            m.hold(u, ts);
            u_prev = u;
            umax = umax.max(u.abs());
        }
        assert!(umax > 1e6, "umax {umax}");
    }
}
