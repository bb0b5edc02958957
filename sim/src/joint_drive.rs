//! The voltage-controlled single-joint drive of the paper's simulation study (section IV): an AXEM MD 15 HS
//! dc motor behind a power amplifier `A(s) = 1/(1 + 0.005 s)`, with 100 V / 10 A saturation, a load inertia
//! 10 % above the design model's, and a disturbance torque on the shaft.
//!
//! # The model
//!
//! State `x = [q, w, va]` (motor angle rad, motor velocity rad/s, armature voltage V). With `u` the voltage
//! command held over the period (zero-order hold) and `d(t)` the disturbance torque (eq. (5)):
//!
//! ```text
//! u_c  = clamp(u, -V_max, V_max)                    (command clipped at the amplifier input)
//! va'  = (u_c - va) / tau_a                         (amplifier A(s); va = u_c when tau_a = 0)
//! i    = clamp((va - kv w) / Ra, -I_max, I_max)     (armature current, inductance neglected as in M(s))
//! I_s w' = kt i - Fm w - d(t)                       (I_s = Im (1 + inertia_mismatch))
//! q'   = w
//! ```
//!
//! The armature voltage never leaves `[-V_max, V_max]` because it is a first-order lag of a clipped input;
//! the current limit is a hard clip of the current the voltage would drive (the amplifier's current limit).
//! With no mismatch, no saturation and `tau_a = 0` the drive is exactly the design model (7),
//! `M(s) = km/(s (1 + s Tm))` with `km = kt/(Ra B)`, `Tm = Im/B`, `B = kt kv/Ra + Fm`.
//!
//! # Parameter choice (the paper's printed data do not give its printed M(s))
//!
//! The paper lists kt = 0.248 N·m/A, kv = 0.248 V·s/rad, Ra = 1.25 Ω, Fm = 0.001 N·m·s/rad,
//! Im = 0.000423 kg·m² and prints `M(s) = 4.03/(s(1 + 0.0172 s))`. From the listed data,
//! `B = 0.248²/1.25 + 0.001 = 0.0502032` N·m·s/rad, so `km = 0.248/(1.25 · 0.0502032) = 3.952` rad/(V·s)
//! and `Tm = 0.000423/0.0502032 = 0.00843` s: half the printed 0.0172 s. [`DriveParams::axem_md15hs`]
//! keeps kt, kv and Ra and chooses Fm and Im so that the printed M(s) is reproduced exactly:
//!
//! ```text
//! B  = kt/(Ra km)   = 0.248/(1.25 · 4.03)   = 0.0492308 N·m·s/rad
//! Fm = B - kt kv/Ra = 0.0492308 - 0.0492032 = 2.757e-5 N·m·s/rad   (printed: 0.001)
//! Im = Tm B         = 0.0172 · 0.0492308    = 8.4677e-4 kg·m²       (printed: 4.23e-4, almost exactly half)
//! ```
//!
//! The controllers are designed on the printed M(s), so this is the set that makes the "design model"
//! and the simulated drive agree (before the deliberate 10 % inertia mismatch). [`DriveParams::as_printed`]
//! keeps the listed values for comparison.

use crate::disturbance::Disturbance;
use crate::integrate::rk4_hold;
use deltaloop_number::short;
use serde::{Deserialize, Serialize};

/// Physical parameters of the voltage-controlled drive (SI, motor side).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DriveParams {
    /// Torque constant kt, N·m/A (paper: 0.248).
    pub kt_nm_per_a: f64,
    /// Back-EMF constant kv, V·s/rad (paper: 0.248).
    pub kv_v_s_per_rad: f64,
    /// Armature resistance Ra, Ω (paper: 1.25).
    pub ra_ohm: f64,
    /// Viscous friction Fm, N·m·s/rad (default 2.757e-5, chosen to give km = 4.03; paper lists 0.001).
    pub fm_nm_s_per_rad: f64,
    /// Design-model inertia including the load, kg·m² (default 8.4677e-4, chosen to give Tm = 0.0172 s;
    /// paper lists 4.23e-4).
    pub im_kg_m2: f64,
    /// Relative excess of the simulated inertia over `im_kg_m2` (paper: 0.10, i.e. +10 %); > -1.
    pub inertia_mismatch: f64,
    /// Power amplifier time constant, s (paper: 0.005); 0 turns the amplifier dynamics off.
    pub amplifier_tau_s: f64,
    /// Armature voltage limit, V (paper: 100); `f64::INFINITY` for none.
    pub voltage_limit_v: f64,
    /// Armature current limit, A (paper: 10); `f64::INFINITY` for none.
    pub current_limit_a: f64,
}

impl Default for DriveParams {
    fn default() -> Self {
        Self::axem_md15hs()
    }
}

/// The printed design model's gain km, rad/(V·s) (section IV).
pub const PAPER_KM: f64 = 4.03;
/// The printed design model's time constant Tm, s (section IV).
pub const PAPER_TM_S: f64 = 0.0172;

impl DriveParams {
    /// The AXEM MD 15 HS set that reproduces the printed `M(s) = 4.03/(s(1 + 0.0172 s))` exactly (kt, kv,
    /// Ra as printed; Fm, Im solved from km, Tm: see the module docs), with the paper's amplifier, limits and
    /// +10 % simulated inertia.
    pub fn axem_md15hs() -> Self {
        let (kt, kv, ra) = (0.248, 0.248, 1.25);
        let b = kt / (ra * PAPER_KM);
        DriveParams {
            kt_nm_per_a: kt,
            kv_v_s_per_rad: kv,
            ra_ohm: ra,
            fm_nm_s_per_rad: b - kt * kv / ra,
            im_kg_m2: PAPER_TM_S * b,
            inertia_mismatch: 0.10,
            amplifier_tau_s: 0.005,
            voltage_limit_v: 100.0,
            current_limit_a: 10.0,
        }
    }

    /// The motor data exactly as listed in the paper (Fm = 0.001, Im = 0.000423), which give km = 3.952 and
    /// Tm = 0.00843 s instead of the printed 4.03 and 0.0172 s; other fields as [`Self::axem_md15hs`].
    pub fn as_printed() -> Self {
        DriveParams {
            fm_nm_s_per_rad: 0.001,
            im_kg_m2: 0.000423,
            ..Self::axem_md15hs()
        }
    }

    /// The ideal linear drive: no inertia mismatch, no amplifier lag, no saturation (the design model).
    pub fn linear(self) -> Self {
        DriveParams {
            inertia_mismatch: 0.0,
            amplifier_tau_s: 0.0,
            voltage_limit_v: f64::INFINITY,
            current_limit_a: f64::INFINITY,
            ..self
        }
    }

    /// Total viscous damping `B = kt kv/Ra + Fm`, N·m·s/rad.
    pub fn damping_nm_s_per_rad(&self) -> f64 {
        self.kt_nm_per_a * self.kv_v_s_per_rad / self.ra_ohm + self.fm_nm_s_per_rad
    }

    /// Design-model gain `km = kt/(Ra B)`, rad/(V·s) (eq. (7)).
    pub fn km(&self) -> f64 {
        self.kt_nm_per_a / (self.ra_ohm * self.damping_nm_s_per_rad())
    }

    /// Design-model time constant `Tm = Im/B`, s (eq. (7)), with the design (not the simulated) inertia.
    pub fn tm_s(&self) -> f64 {
        self.im_kg_m2 / self.damping_nm_s_per_rad()
    }

    /// Simulated inertia `Im (1 + inertia_mismatch)`, kg·m².
    pub fn simulated_inertia_kg_m2(&self) -> f64 {
        self.im_kg_m2 * (1.0 + self.inertia_mismatch)
    }

    /// Voltage equivalent of a shaft torque at the input of M(s): `Ra/kt` V per N·m (the d' of eq. (11)).
    pub fn volts_per_nm(&self) -> f64 {
        self.ra_ohm / self.kt_nm_per_a
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`DriveError::NotPositive`] for kt, kv, Ra, Im or a limit that is not > 0 (or NaN),
    /// [`DriveError::Negative`] for a negative Fm or amplifier time constant,
    /// [`DriveError::InertiaMismatch`] for a mismatch <= -1 or not finite.
    pub fn validate(&self) -> Result<(), DriveError> {
        let positive = |name: &'static str, value: f64| {
            if value > 0.0 && !value.is_nan() {
                Ok(())
            } else {
                Err(DriveError::NotPositive { name, value })
            }
        };
        let positive_finite = |name: &'static str, value: f64| {
            positive(name, value)?;
            if value.is_finite() {
                Ok(())
            } else {
                Err(DriveError::NotPositive { name, value })
            }
        };
        let non_negative = |name: &'static str, value: f64| {
            if value >= 0.0 && value.is_finite() {
                Ok(())
            } else {
                Err(DriveError::Negative { name, value })
            }
        };
        positive_finite("kt_nm_per_a", self.kt_nm_per_a)?;
        positive_finite("kv_v_s_per_rad", self.kv_v_s_per_rad)?;
        positive_finite("ra_ohm", self.ra_ohm)?;
        positive_finite("im_kg_m2", self.im_kg_m2)?;
        non_negative("fm_nm_s_per_rad", self.fm_nm_s_per_rad)?;
        non_negative("amplifier_tau_s", self.amplifier_tau_s)?;
        positive("voltage_limit_v", self.voltage_limit_v)?;
        positive("current_limit_a", self.current_limit_a)?;
        if !(self.inertia_mismatch > -1.0 && self.inertia_mismatch.is_finite()) {
            return Err(DriveError::InertiaMismatch {
                value: self.inertia_mismatch,
                min_exclusive: -1.0,
            });
        }
        Ok(())
    }
}

/// A drive parameter or call argument that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// A parameter that must be > 0 is not.
    #[error("drive parameter {name} = {} must be > 0", short(*value))]
    NotPositive {
        /// The parameter's name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A parameter that must be >= 0 and finite is not.
    #[error("drive parameter {name} = {} must be finite and >= 0", short(*value))]
    Negative {
        /// The parameter's name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The inertia mismatch would make the simulated inertia non-positive.
    #[error("inertia_mismatch = {} must be finite and > {}", short(*value), short(*min_exclusive))]
    InertiaMismatch {
        /// The mismatch given.
        value: f64,
        /// The exclusive lower bound (-1).
        min_exclusive: f64,
    },
    /// A disturbance parameter is bad.
    #[error(transparent)]
    Disturbance(#[from] crate::disturbance::DisturbanceError),
}

/// Why a drive stopped integrating (as [`crate::delta::PlantFault`] does for the DELTA robot).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DriveFault {
    /// [`JointDrive::advance`] was asked for a period that is not finite and > 0.
    #[error("bad integration period {} s: it must be finite and > 0", short(*period_s))]
    BadStep {
        /// The period asked for, s.
        period_s: f64,
    },
}

/// What happened during one [`JointDrive::advance`] call.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AdvanceFlags {
    /// The command was beyond the voltage limit and was clipped.
    pub voltage_saturated: bool,
    /// The current limit was active at one or more Runge-Kutta stages.
    pub current_saturated: bool,
    /// The command was NaN or infinite and was replaced by 0 V.
    pub nonfinite_command: bool,
    /// The integration produced a non-finite state; the state was left as it was before the call.
    pub nonfinite_state: bool,
}

impl AdvanceFlags {
    /// Either limit was active.
    pub fn saturated(&self) -> bool {
        self.voltage_saturated || self.current_saturated
    }
}

/// Counters over the drive's life (since [`JointDrive::new`] or [`JointDrive::reset`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriveCounters {
    /// Periods advanced.
    pub periods: u64,
    /// Periods with the voltage limit active.
    pub voltage_saturated: u64,
    /// Periods with the current limit active.
    pub current_saturated: u64,
    /// Periods with either limit active.
    pub saturated: u64,
    /// Non-finite commands replaced by 0 V.
    pub nonfinite_commands: u64,
    /// Periods whose integration went non-finite (state kept).
    pub nonfinite_states: u64,
}

/// The simulated single-joint drive: parameters, disturbance and state `[q, w, va]`.
#[derive(Debug, Clone)]
pub struct JointDrive {
    params: DriveParams,
    disturbance: Disturbance,
    /// `[q rad, w rad/s, va V]`.
    x: [f64; 3],
    /// Acceleration at the end of the last period, rad/s² (evaluated from the state and the held command).
    ddq: f64,
    counters: DriveCounters,
    /// Set by a bad step; the drive then stays where it is until [`JointDrive::reset`].
    fault: Option<DriveFault>,
}

impl JointDrive {
    /// A drive at rest at `q = 0` with no disturbance.
    ///
    /// # Errors
    /// Whatever [`DriveParams::validate`] rejects.
    pub fn new(params: DriveParams) -> Result<Self, DriveError> {
        params.validate()?;
        Ok(JointDrive {
            params,
            disturbance: Disturbance::None,
            x: [0.0; 3],
            ddq: 0.0,
            counters: DriveCounters::default(),
            fault: None,
        })
    }

    /// The same drive with a disturbance torque.
    ///
    /// # Errors
    /// [`DriveError::Disturbance`] if the disturbance's parameters are not finite.
    pub fn with_disturbance(mut self, disturbance: Disturbance) -> Result<Self, DriveError> {
        disturbance.validate()?;
        self.disturbance = disturbance;
        Ok(self)
    }

    /// Puts the drive at rest at `q0_rad` (armature voltage 0) and clears the counters and the fault.
    pub fn reset(&mut self, q0_rad: f64) {
        self.x = [if q0_rad.is_finite() { q0_rad } else { 0.0 }, 0.0, 0.0];
        self.ddq = 0.0;
        self.counters = DriveCounters::default();
        self.fault = None;
    }

    /// Why the drive stopped integrating, if it did.
    pub fn fault(&self) -> Option<DriveFault> {
        self.fault
    }

    /// The parameters.
    pub fn params(&self) -> &DriveParams {
        &self.params
    }

    /// The disturbance acting on the shaft.
    pub fn disturbance(&self) -> &Disturbance {
        &self.disturbance
    }

    /// Motor angle, rad.
    pub fn q(&self) -> f64 {
        self.x[0]
    }

    /// Motor velocity, rad/s.
    pub fn dq(&self) -> f64 {
        self.x[1]
    }

    /// Motor acceleration at the end of the last period, rad/s² (0 before the first period).
    pub fn ddq(&self) -> f64 {
        self.ddq
    }

    /// Armature voltage (amplifier output), V.
    pub fn armature_voltage_v(&self) -> f64 {
        self.x[2]
    }

    /// Armature current the present state drives, A (after the current limit).
    pub fn current_a(&self) -> f64 {
        let p = &self.params;
        ((self.x[2] - p.kv_v_s_per_rad * self.x[1]) / p.ra_ohm)
            .clamp(-p.current_limit_a, p.current_limit_a)
    }

    /// Counters since the last reset.
    pub fn counters(&self) -> &DriveCounters {
        &self.counters
    }

    /// Advances the drive by `period_s` seconds from time `t_s` with the command `u_v` (V) held, in
    /// `substeps` RK4 steps (at least 1). The disturbance is evaluated at each Runge-Kutta stage time.
    ///
    /// Never panics and never allocates: a non-finite command is replaced by 0 V, a non-finite result leaves
    /// the state unchanged; both are flagged and counted. A period that is not finite and > 0 records
    /// [`DriveFault::BadStep`], as the DELTA plant does, and the drive does nothing from then on (until
    /// [`JointDrive::reset`]).
    pub fn advance(&mut self, u_v: f64, period_s: f64, substeps: u32, t_s: f64) -> AdvanceFlags {
        let mut flags = AdvanceFlags::default();
        if self.fault.is_some() {
            return flags;
        }
        if !(period_s.is_finite() && period_s > 0.0) {
            self.fault = Some(DriveFault::BadStep { period_s });
            return flags;
        }
        let p = self.params;
        let mut u = u_v;
        if !u.is_finite() {
            u = 0.0;
            flags.nonfinite_command = true;
        }
        if u.abs() > p.voltage_limit_v {
            flags.voltage_saturated = true;
        }
        let u_c = u.clamp(-p.voltage_limit_v, p.voltage_limit_v);
        let inertia = p.simulated_inertia_kg_m2();
        let disturbance = self.disturbance;
        let amp_on = p.amplifier_tau_s > 0.0;
        // State [q, w, va, t]: time rides along (dt/dt = 1) so that every RK4 stage sees its own instant.
        let mut x = [
            self.x[0],
            self.x[1],
            if amp_on { self.x[2] } else { u_c },
            t_s,
        ];
        let before = x;
        let mut current_limited = false;
        let mut deriv = |x: &[f64; 4], dx: &mut [f64; 4]| {
            let va = x[2].clamp(-p.voltage_limit_v, p.voltage_limit_v);
            let i_free = (va - p.kv_v_s_per_rad * x[1]) / p.ra_ohm;
            let i = i_free.clamp(-p.current_limit_a, p.current_limit_a);
            if i != i_free {
                current_limited = true;
            }
            dx[0] = x[1];
            dx[1] = (p.kt_nm_per_a * i - p.fm_nm_s_per_rad * x[1] - disturbance.torque_nm(x[3]))
                / inertia;
            dx[2] = if amp_on {
                (u_c - x[2]) / p.amplifier_tau_s
            } else {
                0.0
            };
            dx[3] = 1.0;
        };
        rk4_hold(&mut x, period_s, substeps, &mut deriv);
        let mut end = [0.0; 4];
        deriv(&x, &mut end);
        flags.current_saturated = current_limited;
        if x.iter().chain(end.iter()).all(|v| v.is_finite()) {
            self.x = [x[0], x[1], x[2]];
            self.ddq = end[1];
        } else {
            flags.nonfinite_state = true;
            self.x = [before[0], before[1], before[2]];
        }
        let c = &mut self.counters;
        c.periods += 1;
        c.voltage_saturated += u64::from(flags.voltage_saturated);
        c.current_saturated += u64::from(flags.current_saturated);
        c.saturated += u64::from(flags.saturated());
        c.nonfinite_commands += u64::from(flags.nonfinite_command);
        c.nonfinite_states += u64::from(flags.nonfinite_state);
        flags
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bad period is recorded as a fault (it used to be integrated as 0 s, silently), and the drive stays
    /// where it is from then on, as the DELTA plant does; a reset clears it.
    #[test]
    fn a_bad_step_records_a_fault_and_stops_the_drive() {
        let mut d = JointDrive::new(DriveParams::axem_md15hs()).unwrap();
        d.advance(5.0, 1e-3, 4, 0.0);
        let q = d.q();
        assert!(q != 0.0 && d.fault().is_none());
        for bad in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
            d.reset(q);
            d.advance(5.0, bad, 4, 0.0);
            match d.fault() {
                Some(DriveFault::BadStep { period_s }) => {
                    assert!(period_s == bad || (bad.is_nan() && period_s.is_nan()))
                }
                None => panic!("no fault for a period of {bad} s"),
            }
            d.advance(5.0, 1e-3, 4, 0.0);
            assert_eq!((d.q(), d.dq()), (q, 0.0), "a faulted drive does not move");
        }
        d.reset(q);
        d.advance(5.0, 1e-3, 4, 0.0);
        assert!(d.fault().is_none() && d.q() != q);
    }

    /// Runs the drive `n` periods of `ts` with a constant command; returns (t, q, w) after each period.
    fn run(
        drive: &mut JointDrive,
        u: f64,
        ts: f64,
        n: usize,
        substeps: u32,
    ) -> Vec<(f64, f64, f64)> {
        (0..n)
            .map(|k| {
                drive.advance(u, ts, substeps, k as f64 * ts);
                ((k + 1) as f64 * ts, drive.q(), drive.dq())
            })
            .collect()
    }

    #[test]
    fn default_set_reproduces_printed_model() {
        let p = DriveParams::axem_md15hs();
        assert!((p.km() - 4.03).abs() < 1e-12, "km {}", p.km());
        assert!((p.tm_s() - 0.0172).abs() < 1e-12, "Tm {}", p.tm_s());
        // The listed data give half the printed time constant (the documented discrepancy).
        let printed = DriveParams::as_printed();
        assert!((printed.km() - 3.952).abs() < 1e-3, "{}", printed.km());
        assert!(
            (printed.tm_s() - 0.008426).abs() < 1e-5,
            "{}",
            printed.tm_s()
        );
        assert!((p.simulated_inertia_kg_m2() / p.im_kg_m2 - 1.1).abs() < 1e-12);
    }

    /// Velocity step response of the linear drive: gain km and time constant Tm within 1 %, measured from
    /// the simulated response (final value and the 63.2 % crossing), and the whole position response
    /// against the closed form of M(s).
    #[test]
    fn linear_drive_matches_design_model() {
        let p = DriveParams::axem_md15hs().linear();
        let mut drive = JointDrive::new(p).unwrap();
        let (u, ts) = (2.0, 0.0001);
        let hist = run(&mut drive, u, ts, 3000, 4); // 0.3 s = 17 Tm
        let w_inf = hist.last().unwrap().2;
        let km_meas = w_inf / u;
        assert!((km_meas / PAPER_KM - 1.0).abs() < 0.01, "km {km_meas}");
        let target = (1.0 - (-1.0f64).exp()) * w_inf;
        let k = hist.iter().position(|&(_, _, w)| w >= target).unwrap();
        let (t0, _, w0) = if k == 0 { (0.0, 0.0, 0.0) } else { hist[k - 1] };
        let (t1, _, w1) = hist[k];
        let tm_meas = t0 + (target - w0) / (w1 - w0) * (t1 - t0);
        assert!((tm_meas / PAPER_TM_S - 1.0).abs() < 0.01, "Tm {tm_meas}");
        let (km, tm) = (PAPER_KM, PAPER_TM_S);
        for &(t, q, _) in hist.iter().step_by(97) {
            let exact = km * u * (t - tm + tm * (-t / tm).exp());
            assert!(
                (q - exact).abs() < 1e-9 * (1.0 + exact.abs()),
                "t {t}: {q} vs {exact}"
            );
        }
    }

    /// With the amplifier, the response to a voltage step is that of M(s) A(s):
    /// `w = km V (1 - (Tm e^{-t/Tm} - Ta e^{-t/Ta}) / (Tm - Ta))` and its integral for q.
    #[test]
    fn amplifier_adds_its_pole() {
        let p = DriveParams {
            amplifier_tau_s: 0.005,
            ..DriveParams::axem_md15hs().linear()
        };
        let mut drive = JointDrive::new(p).unwrap();
        let (u, ts) = (5.0, 0.001);
        let (km, tm, ta) = (PAPER_KM, PAPER_TM_S, 0.005);
        for (t, q, w) in run(&mut drive, u, ts, 200, 10) {
            let w_exact =
                km * u * (1.0 - (tm * (-t / tm).exp() - ta * (-t / ta).exp()) / (tm - ta));
            let q_exact = km
                * u
                * (t - (tm + ta)
                    + (tm * tm * (-t / tm).exp() - ta * ta * (-t / ta).exp()) / (tm - ta));
            assert!(
                (w - w_exact).abs() < 1e-6 * km * u,
                "t {t}: w {w} vs {w_exact}"
            );
            assert!(
                (q - q_exact).abs() < 1e-8 * (1.0 + q_exact),
                "t {t}: q {q} vs {q_exact}"
            );
        }
    }

    /// A huge command: the current never exceeds 10 A, the initial acceleration is the current-limited one
    /// (kt 10 A / I_s), the voltage stays within 100 V and the speed tends to the 100 V no-load speed.
    #[test]
    fn saturation_limits_hold() {
        let p = DriveParams::axem_md15hs();
        let mut drive = JointDrive::new(p).unwrap();
        let ts = 0.001;
        let mut max_i: f64 = 0.0;
        let mut max_v: f64 = 0.0;
        let mut first_acc = None;
        for k in 0..400 {
            let f = drive.advance(1000.0, ts, 10, k as f64 * ts);
            assert!(f.voltage_saturated);
            max_i = max_i.max(drive.current_a().abs());
            max_v = max_v.max(drive.armature_voltage_v().abs());
            if k == 20 {
                assert!(f.current_saturated);
                first_acc = Some(drive.ddq());
            }
        }
        assert!(max_i <= 10.0 + 1e-12, "{max_i}");
        assert!(max_v <= 100.0 + 1e-9, "{max_v}");
        let acc_limit = p.kt_nm_per_a * 10.0 / p.simulated_inertia_kg_m2();
        let a = first_acc.unwrap();
        // At 20 ms the speed is ~50 rad/s: friction takes a tiny bit off.
        assert!(a <= acc_limit && a > 0.99 * acc_limit, "{a} vs {acc_limit}");
        let w_noload = p.km() * 100.0;
        assert!(
            (drive.dq() / w_noload - 1.0).abs() < 0.01,
            "{} vs {w_noload}",
            drive.dq()
        );
        assert!(drive.dq() <= w_noload * (1.0 + 1e-9));
        assert_eq!(drive.counters().voltage_saturated, 400);
    }

    /// A constant disturbance torque at stall is held by kt i = d: with the command that gives i = d/kt
    /// the motor stays at rest (a force balance, independent of the integrator).
    #[test]
    fn step_disturbance_balances_current() {
        let p = DriveParams::axem_md15hs().linear();
        let d = Disturbance::Step {
            amplitude_nm: 1.0,
            at_s: 0.0,
        };
        let mut drive = JointDrive::new(p).unwrap().with_disturbance(d).unwrap();
        let u = 1.0 / p.kt_nm_per_a * p.ra_ohm; // i = 1/kt A at w = 0
        for k in 0..100 {
            drive.advance(u, 0.001, 10, k as f64 * 0.001);
        }
        assert!(
            drive.q().abs() < 1e-12 && drive.dq().abs() < 1e-12,
            "{} {}",
            drive.q(),
            drive.dq()
        );
    }

    #[test]
    fn bad_input_is_flagged_not_panicked() {
        let mut drive = JointDrive::new(DriveParams::axem_md15hs()).unwrap();
        let f = drive.advance(f64::NAN, 0.001, 10, 0.0);
        assert!(f.nonfinite_command);
        assert!(drive.q().is_finite() && drive.dq().is_finite());
        assert_eq!(drive.counters().nonfinite_commands, 1);
        let bad = DriveParams {
            inertia_mismatch: -1.0,
            ..DriveParams::axem_md15hs()
        };
        assert!(matches!(
            JointDrive::new(bad),
            Err(DriveError::InertiaMismatch { .. })
        ));
        let bad = DriveParams {
            ra_ohm: 0.0,
            ..DriveParams::axem_md15hs()
        };
        assert_eq!(
            JointDrive::new(bad).unwrap_err(),
            DriveError::NotPositive {
                name: "ra_ohm",
                value: 0.0
            }
        );
    }

    #[test]
    fn advance_is_deterministic() {
        let go = || {
            let mut d = JointDrive::new(DriveParams::axem_md15hs())
                .unwrap()
                .with_disturbance(Disturbance::PAPER_SINE)
                .unwrap();
            for k in 0..300 {
                d.advance((k as f64 * 0.05).sin() * 30.0, 0.001, 10, k as f64 * 0.001);
            }
            (
                d.q().to_bits(),
                d.dq().to_bits(),
                d.armature_voltage_v().to_bits(),
            )
        };
        assert_eq!(go(), go());
    }
}
