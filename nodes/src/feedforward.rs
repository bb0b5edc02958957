//! Velocity, acceleration and static-friction feedforward (Figs. 2 and 3) that invert the nominal closed
//! loops, so that `Q/Qd = 1` for the continuous model `M(s) = km/(s (1 + s Tm))`.
//!
//! Derivations (with the zero cancellation `Tv = Tm`, `TA = Tm`):
//! - P-PI (8): the velocity loop is `s Q = km Kv/(s + km Kv) V_ref`. With zero position error the velocity
//!   reference must be `V_ref = s Qd (s + km Kv)/(km Kv)`, i.e. add `dqd + ddqd/(km Kv)` to `v_ref`.
//! - P-P-PI (14): the acceleration loop is `s^2 Q = km KA/(1 + km KA) A_ref`. With zero position and
//!   velocity errors (`v_ref += dqd` makes `v_ref - dq = 0`), the acceleration reference must be
//!   `(1 + 1/(km KA)) ddqd`.
//! - PID: the model inverse `u = (dqd + Tm ddqd)/km` (since `M(s)^-1 = s (1 + s Tm)/km`).
//! - Static friction: `u += u_s sign(dqd)`, zero inside a dead band `|dqd| <= STATIC_FRICTION_DEADBAND_RAD_S`
//!   so that the term does not chatter at rest (the reference is exactly at rest at both ends of a quintic).
//!
//! The flag `velocity` of [`Feedforward`] enables the `dqd` terms, `acceleration` the `ddqd` terms.

use crate::design::MotorModel;
use crate::signals::JointReference;

/// Which feedforward actions a controller adds (the formulas below).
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

/// Dead band on the reference velocity for the static-friction feedforward, rad/s (motor side): 0.01 rad/s,
/// about 1/8000 of the section V peak motor velocity (80 rad/s).
pub const STATIC_FRICTION_DEADBAND_RAD_S: f64 = 0.01;

/// Static-friction feedforward `u_s sign(dqd)` with the dead band [`STATIC_FRICTION_DEADBAND_RAD_S`];
/// `u_s` in output units (V or A). Returns 0 for a non-finite `dqd`.
pub fn static_friction(u_s: f64, dqd_rad_s: f64) -> f64 {
    if dqd_rad_s > STATIC_FRICTION_DEADBAND_RAD_S {
        u_s
    } else if dqd_rad_s < -STATIC_FRICTION_DEADBAND_RAD_S {
        -u_s
    } else {
        0.0
    }
}

/// Acceleration-feedforward gain of the P-PI on the velocity reference: `1/(km Kv)`, s (from (8)).
pub fn ppi_acceleration_gain(km: f64, kv: f64) -> f64 {
    1.0 / (km * kv)
}

/// Acceleration-feedforward gain of the P-P-PI on the acceleration reference: `1 + 1/(km KA)` (from (14)).
pub fn pppi_acceleration_gain(km: f64, ka: f64) -> f64 {
    1.0 + 1.0 / (km * ka)
}

/// Precomputed feedforward coefficients for one controller: the feedforward term is
/// `velocity * dqd + acceleration * ddqd` added where the scheme adds it (velocity reference for P-PI;
/// velocity term to `v_ref` and acceleration term to `a_ref` for P-P-PI; the command for PID), plus
/// [`static_friction`] on the command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedforwardGains {
    /// Coefficient of `dqd`.
    pub velocity: f64,
    /// Coefficient of `ddqd`.
    pub acceleration: f64,
    /// Static-friction compensation `u_s`, output units (V or A).
    pub static_friction: f64,
}

impl FeedforwardGains {
    /// P-PI: `v_ref += dqd + ddqd/(km Kv)` (each term as enabled).
    pub fn ppi(km: f64, kv: f64, ff: &Feedforward) -> Self {
        Self::enabled(ff, 1.0, ppi_acceleration_gain(km, kv))
    }

    /// P-P-PI: `v_ref += dqd`, `a_ref += (1 + 1/(km KA)) ddqd` (each as enabled).
    pub fn pppi(km: f64, ka: f64, ff: &Feedforward) -> Self {
        Self::enabled(ff, 1.0, pppi_acceleration_gain(km, ka))
    }

    /// PID: `u += dqd/km + Tm ddqd/km` (model inverse, each as enabled).
    pub fn pid(model: &MotorModel, ff: &Feedforward) -> Self {
        Self::enabled(ff, 1.0 / model.km, model.tm_s / model.km)
    }

    /// The terms `ff` enables, with the scheme's coefficients of `dqd` (`velocity`) and `ddqd`
    /// (`acceleration`) and the static friction as given; a term not enabled is 0.
    fn enabled(ff: &Feedforward, velocity: f64, acceleration: f64) -> Self {
        Self {
            velocity: if ff.velocity { velocity } else { 0.0 },
            acceleration: if ff.acceleration { acceleration } else { 0.0 },
            static_friction: ff.static_friction,
        }
    }

    /// The static-friction term for the reference `r`, output units.
    #[inline]
    pub fn friction_term(&self, r: &JointReference) -> f64 {
        static_friction(self.static_friction, r.dq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_friction_sign_and_dead_band() {
        assert_eq!(static_friction(0.5, 1.0), 0.5);
        assert_eq!(static_friction(0.5, -1.0), -0.5);
        assert_eq!(static_friction(0.5, 0.0), 0.0);
        assert_eq!(
            static_friction(0.5, 0.5 * STATIC_FRICTION_DEADBAND_RAD_S),
            0.0
        );
        assert_eq!(static_friction(0.5, f64::NAN), 0.0);
    }

    /// The feedforward inverts the nominal loops: check the closed-loop algebra at a few frequencies
    /// with complex arithmetic done by hand (independent of the controller code).
    #[test]
    fn feedforward_makes_q_over_qd_one_in_continuous_time() {
        let (km, tm) = (4.03, 0.0172);
        let (kp, kv) = (24.29, 11.81);
        let (kp3, kv3, ka) = (24.29, 66.7, 0.617);
        for &w in &[1.0, 10.0, 34.0, 200.0] {
            // s = j w; complex as (re, im).
            let s = (0.0, w);
            let mul = |a: (f64, f64), b: (f64, f64)| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
            let div = |a: (f64, f64), b: (f64, f64)| {
                let d = b.0 * b.0 + b.1 * b.1;
                ((a.0 * b.0 + a.1 * b.1) / d, (a.1 * b.0 - a.0 * b.1) / d)
            };
            let add = |a: (f64, f64), b: (f64, f64)| (a.0 + b.0, a.1 + b.1);
            let c = |x: f64| (x, 0.0);
            let one = c(1.0);
            // The motor M(s) = km/(s (1 + s Tm)), and the PI zeros placed at Tm (Tv = TA = Tm): the loops
            // are built from them, not from the cancelled forms (8) and (14).
            let lag = add(one, mul(s, c(tm)));
            // P-PI: velocity loop L_v = Kv (1 + s Tv)/s * km/(1 + s Tm), s Q = L_v/(1 + L_v) V_ref, so
            // Q = G V_ref with G = L_v/((1 + L_v) s); V_ref = Kp (Qd - Q) + F Qd, F = s + s^2/(km Kv).
            let l_v = mul(div(mul(c(kv), lag), s), div(c(km), lag));
            let g = div(l_v, mul(add(one, l_v), s));
            let f = add(s, mul(mul(s, s), c(ppi_acceleration_gain(km, kv))));
            // Q/Qd = G (Kp + F)/(1 + G Kp)
            let h = div(mul(g, add(c(kp), f)), add(c(1.0), mul(g, c(kp))));
            assert!(
                (h.0 - 1.0).abs() < 1e-12 && h.1.abs() < 1e-12,
                "ppi w={w}: {h:?}"
            );
            // P-P-PI: acceleration loop L_a = KA (1 + s TA)/s * s^2 M(s) = KA (1 + s TA)/s * km s/(1 + s Tm),
            // s^2 Q = Gi A_ref with Gi = L_a/(1 + L_a); A_ref = Kv (Kp (Qd - Q) + s Qd - s Q) + c s^2 Qd.
            let l_a = mul(div(mul(c(ka), lag), s), div(mul(c(km), s), lag));
            let gi = div(l_a, add(one, l_a));
            let s2 = mul(s, s);
            let cc = c(pppi_acceleration_gain(km, ka));
            // s^2 Q = Gi [Kv Kp Qd + Kv s Qd + cc s^2 Qd - (Kv Kp + Kv s) Q]
            let num = mul(gi, add(add(c(kv3 * kp3), mul(c(kv3), s)), mul(cc, s2)));
            let den = add(s2, mul(gi, add(c(kv3 * kp3), mul(c(kv3), s))));
            let h = div(num, den);
            assert!(
                (h.0 - 1.0).abs() < 1e-12 && h.1.abs() < 1e-12,
                "pppi w={w}: {h:?}"
            );
        }
    }

    /// On the nominal model (exact ZOH plant, controller at 0.1 ms, ideal measurements) velocity +
    /// acceleration feedforward cuts the quintic tracking error (pi rad in 0.1 s) by more than 20x.
    #[test]
    fn feedforward_cuts_the_quintic_tracking_error() {
        use crate::design::{design_ppi, design_pppi, DesignSpec};
        use crate::regulator::testplant::{step_ideal, Motor};
        use crate::regulator::{JointController, Limits, PpiController, PppiController};
        use crate::trajectory::Quintic;
        let model = MotorModel::SECTION_IV;
        let spec = DesignSpec::SECTION_IV;
        let ts = 1e-4;
        let traj = Quintic::new(0.0, std::f64::consts::PI, 0.0, 0.1).unwrap();
        let run = |mut c: JointController| {
            let mut m = Motor::at_rest(&model);
            let mut emax = 0.0f64;
            for k in 0..3000 {
                let r = traj.sample(k as f64 * ts);
                emax = emax.max((r.q - m.q).abs());
                let u = step_ideal(&mut c, &m, &r);
                m.hold(u, ts);
            }
            emax
        };
        let ppi = design_ppi(&model, &spec).unwrap().gains;
        let pppi = design_pppi(&model, &spec, 1000.0, None).unwrap().gains;
        let mk_ppi = |ff| {
            JointController::from(
                PpiController::new(ppi, model.km, ts, Limits::none(), ff).unwrap(),
            )
        };
        let mk_pppi = |ff| {
            JointController::from(
                PppiController::new(pppi, model.km, ts, Limits::none(), ff).unwrap(),
            )
        };
        for (name, off, on) in [
            (
                "ppi",
                run(mk_ppi(Feedforward::none())),
                run(mk_ppi(Feedforward::velocity_acceleration())),
            ),
            (
                "pppi",
                run(mk_pppi(Feedforward::none())),
                run(mk_pppi(Feedforward::velocity_acceleration())),
            ),
        ] {
            // Without feedforward the error is a sizeable part of the move (~ 2 zeta/wn x peak velocity).
            assert!(off > 0.3, "{name}: {off}");
            assert!(on * 20.0 < off, "{name}: off {off} on {on}");
        }
        // Velocity feedforward alone helps but less than both.
        let v_only = Feedforward {
            velocity: true,
            acceleration: false,
            static_friction: 0.0,
        };
        let e_v = run(mk_pppi(v_only));
        assert!(
            e_v < run(mk_pppi(Feedforward::none()))
                && e_v > run(mk_pppi(Feedforward::velocity_acceleration()))
        );
    }
}
