//! Joint-control design formulas (paper sections II and III): P-PI gains from eqs. (9), (10), (12), (13),
//! P-P-PI gains from eqs. (16)-(20), and a PID pole-placement baseline for the same `wn`, `zeta`.
//!
//! All functions are pure and return typed errors ([`DesignError`]) whose variants carry the offending value
//! and the bound it breaks. Units: SI, motor side. `km` is in rad/(V s^2) for a voltage-controlled drive
//! (rad/(A s^2) for a current-controlled one): `M(s) = km / (s (1 + s Tm))`, eq. (7).

use serde::{Deserialize, Serialize};

use deltaloop_number::short;

/// The servo model of eq. (7): `M(s) = km / (s (1 + s Tm))`, from command (V or A) to motor position (rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotorModel {
    /// Gain `km`, rad/(V s^2) (or rad/(A s^2) for current control). Section IV: 4.03; section V: 837.7.
    pub km: f64,
    /// Mechanical time constant `Tm`, s. Section IV: 0.0172; section V: 0.4.
    pub tm_s: f64,
}

impl MotorModel {
    /// The single joint of section IV (PAPER): `km = 4.03` rad/(V s^2), `Tm = 0.0172` s.
    pub const SECTION_IV: MotorModel = MotorModel {
        km: 4.03,
        tm_s: 0.0172,
    };
}

/// Closed-loop design requirement: natural frequency and damping ratio of (8) or (14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DesignSpec {
    /// Natural frequency `wn`, rad/s (section IV: 34).
    pub wn_rad_s: f64,
    /// Damping ratio `zeta`, dimensionless (section IV: 0.7).
    pub zeta: f64,
}

impl DesignSpec {
    /// The closed loop asked for in section IV (PAPER): `wn = 34` rad/s, `zeta = 0.7`.
    pub const SECTION_IV: DesignSpec = DesignSpec {
        wn_rad_s: 34.0,
        zeta: 0.7,
    };
}

/// A joint's control law. Named `ppi`, `pppi`, `pid` in files and on the command line ([`Scheme::key`],
/// [`std::str::FromStr`]). The paper's studies compare the first two ([`Scheme::PAPER`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Scheme {
    /// P-PI (Fig. 2), eqs. (9), (10), (12), (13).
    Ppi,
    /// P-P-PI (Fig. 3), eqs. (16)-(20).
    Pppi,
    /// PID baseline by pole placement.
    Pid,
}

impl Scheme {
    /// Every scheme, in the order of [`Scheme::key`]'s names.
    pub const ALL: [Scheme; 3] = [Scheme::Ppi, Scheme::Pppi, Scheme::Pid];

    /// The two schemes the paper compares (Fig. 6, section V), labelled 1 and 2.
    pub const PAPER: [Scheme; 2] = [Scheme::Ppi, Scheme::Pppi];

    /// `ppi`, `pppi` or `pid`.
    pub fn key(self) -> &'static str {
        match self {
            Scheme::Ppi => "ppi",
            Scheme::Pppi => "pppi",
            Scheme::Pid => "pid",
        }
    }

    /// The paper's label (Fig. 6): `1 P-PI`, `2 P-P-PI`; the PID baseline, not in the paper, `PID`.
    pub fn label(self) -> &'static str {
        match self {
            Scheme::Ppi => "1 P-PI",
            Scheme::Pppi => "2 P-P-PI",
            Scheme::Pid => "PID",
        }
    }
}

/// A name that is not a [`Scheme`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("scheme '{}' is not one of: ppi pppi pid", deltaloop_number::cut(.0))]
pub struct UnknownScheme(pub String);

impl std::str::FromStr for Scheme {
    type Err = UnknownScheme;
    fn from_str(s: &str) -> Result<Scheme, UnknownScheme> {
        Scheme::ALL
            .into_iter()
            .find(|k| k.key() == s)
            .ok_or_else(|| UnknownScheme(s.to_string()))
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

/// P-PI gains (Fig. 2): position gain `Kp` (1/s) on the position error, regulator `Kv (1 + s Tv)/s` on the
/// velocity error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PpiGains {
    /// Position gain `Kp`, 1/s (velocity reference per rad of position error).
    pub kp: f64,
    /// Velocity PI gain `Kv`, V/rad (command per rad/s of velocity error, per second).
    pub kv: f64,
    /// PI zero time constant `Tv`, s (set to `Tm` to cancel the motor pole).
    pub tv_s: f64,
}

/// P-P-PI gains (Fig. 3): position gain `Kp`, velocity gain `Kv`, regulator `KA (1 + s TA)/s` on the
/// acceleration error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PppiGains {
    /// Position gain `Kp`, 1/s.
    pub kp: f64,
    /// Velocity gain `Kv`, 1/s (acceleration reference per rad/s of velocity error).
    pub kv: f64,
    /// Acceleration PI gain `KA`, V s/rad (command per rad/s^2 of acceleration error, per second).
    pub ka: f64,
    /// PI zero time constant `TA`, s.
    pub ta_s: f64,
}

/// PID gains: `u = kp e + ki integral(e) + kd de/dt` with `e = qd - q` (rad). The discrete PID in
/// [`crate::regulator::PidController`] takes the derivative on the measurement (`-kd dq/dt`, filtered).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PidGains {
    /// Proportional gain, V/rad.
    pub kp: f64,
    /// Integral gain, V/(rad s).
    pub ki: f64,
    /// Derivative gain, V s/rad.
    pub kd: f64,
}

impl PpiGains {
    /// Disturbance rejection factor `XR = Kp Kv`, eq. (12).
    pub fn xr(&self) -> f64 {
        self.kp * self.kv
    }
}

impl PppiGains {
    /// Disturbance rejection factor `XR = Kp Kv KA`, eq. (16).
    pub fn xr(&self) -> f64 {
        self.kp * self.kv * self.ka
    }
}

/// The line a run prints for the law: `P-PI Kp .. Kv .. Tv .. s (XR ..)`.
impl std::fmt::Display for PpiGains {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (kp, kv, tv_s, xr) = (self.kp, self.kv, self.tv_s, self.xr());
        write!(f, "P-PI Kp {kp:.3} Kv {kv:.5} Tv {tv_s:.4} s (XR {xr:.2})")
    }
}

/// The line a run prints for the law: `P-P-PI Kp .. Kv .. KA .. TA .. s (XR ..)`.
impl std::fmt::Display for PppiGains {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (kp, kv, ka, ta_s, xr) = (self.kp, self.kv, self.ka, self.ta_s, self.xr());
        write!(
            f,
            "P-P-PI Kp {kp:.3} Kv {kv:.3} KA {ka:.5} TA {ta_s:.4} s (XR {xr:.2})"
        )
    }
}

/// The line a run prints for the law: `PID kp .. ki .. kd ..`.
impl std::fmt::Display for PidGains {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (kp, ki, kd) = (self.kp, self.ki, self.kd);
        write!(f, "PID kp {kp:.4} ki {ki:.4} kd {kd:.6}")
    }
}

/// A P-PI design: the gains with their rejection factor and recovery time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PpiDesign {
    /// The gains.
    pub gains: PpiGains,
    /// Disturbance rejection factor `XR = Kp Kv`, eq. (12).
    pub xr: f64,
    /// Disturbance recovery time constant `TR = max(Tm, 1/(zeta wn))`, s, eq. (13).
    pub tr_s: f64,
}

/// A P-P-PI design: the gains with their rejection factor and recovery time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PppiDesign {
    /// The gains.
    pub gains: PppiGains,
    /// Disturbance rejection factor `XR = Kp Kv KA`, eq. (16).
    pub xr: f64,
    /// Disturbance recovery time constant `TR = max(TA, 1/(zeta wn))`, s, eq. (17).
    pub tr_s: f64,
}

/// Largest relative mismatch `|T' - TA| / TA` accepted between the P-P-PI regulator zero `TA` and the inner
/// closed-loop pole `T' = (Tm + km KA TA)/(1 + km KA)` when `TA < Tm` (section III: the cancellation is
/// only approximate unless `TA = Tm`). 10 %.
pub const MAX_TA_MISMATCH: f64 = 0.10;

/// Why a design (or a controller construction) was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// A parameter that must be finite and strictly positive is not.
    #[error("{name} = {} is invalid: it must be finite and > 0", short(*value))]
    NotPositive {
        /// Parameter name as the user knows it (e.g. `km`, `wn`, `xr`).
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// A parameter that must be finite and >= 0 is not.
    #[error("{name} = {} is invalid: it must be finite and >= 0", short(*value))]
    Negative {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The requested P-P-PI rejection factor is at or below `wn^2/km`, which would need `KA <= 0`, eq. (19).
    #[error(
        "xr = {} is infeasible: the P-P-PI needs xr > wn^2/km = {} (else KA <= 0, eq. 19)", short(*xr), short(*min_xr)
    )]
    XrTooLow {
        /// The requested rejection factor.
        xr: f64,
        /// The bound `wn^2/km` it must exceed.
        min_xr: f64,
    },
    /// `TA` outside `[min_ta_s, max_ta_s]`: `TA > Tm` is refused, and `TA < Tm` only while the pole/zero
    /// mismatch stays within [`MAX_TA_MISMATCH`].
    ///
    /// Like [`DesignError::OutOfRange`], its message is the workspace's one range error
    /// ([`deltaloop_number::OutOfRange`], [`DesignError::range`]); the variant keeps plain numbers so
    /// that the error stays `Copy`.
    #[error("{}", self.range().map(|r| r.to_string()).unwrap_or_default())]
    TaOutOfRange {
        /// The requested `TA`, s.
        ta_s: f64,
        /// Smallest accepted `TA`, s.
        min_ta_s: f64,
        /// Largest accepted `TA` (= `Tm`), s.
        max_ta_s: f64,
    },
    /// The PID pole placement needs a negative derivative gain: the third pole is too slow.
    #[error(
        "third pole p = {} rad/s needs kd = {} < 0: \
         p must be >= 1/Tm - 2 zeta wn = {} rad/s", short(*third_pole_rad_s), short(*kd), short(*min_third_pole_rad_s)
    )]
    NegativeKd {
        /// The third pole, rad/s.
        third_pole_rad_s: f64,
        /// The (negative) derivative gain it would need.
        kd: f64,
        /// The smallest third pole giving `kd >= 0`, rad/s.
        min_third_pole_rad_s: f64,
    },
    /// A design parameter outside the range the formulas are meant for (and f64 can carry: `wn = 1e-300`
    /// squares to zero and gives an infinite KA).
    /// Its message is [`deltaloop_number::OutOfRange`]'s ([`DesignError::range`]).
    #[error("{}", self.range().map(|r| r.to_string()).unwrap_or_default())]
    OutOfRange {
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
    },
    /// The design formulas gave a gain that is not a finite positive number (the spec's numbers are too far
    /// apart for f64): never returned as a design.
    #[error(
        "the design gives {name} = {}: not a finite positive gain (the spec is degenerate)", short(*value)
    )]
    Degenerate {
        /// The gain (`kp`, `kv`, `ka`, `ki`, `kd`).
        name: &'static str,
        /// What the formula gave.
        value: f64,
    },
    /// Output limits are not an interval `u_min < u_max` (infinite bounds are allowed, NaN is not).
    #[error(
        "limits u_min = {}, u_max = {} are invalid: they need u_min < u_max and no NaN", short(*u_min), short(*u_max)
    )]
    InvalidLimits {
        /// Lower limit.
        u_min: f64,
        /// Upper limit.
        u_max: f64,
    },
}

impl DesignError {
    /// The value outside its range as the workspace's one range error, for the two range variants
    /// ([`DesignError::TaOutOfRange`], [`DesignError::OutOfRange`]); `None` for the others.
    pub fn range(&self) -> Option<deltaloop_number::OutOfRange> {
        use deltaloop_number::{Bound, OutOfRange};
        match *self {
            DesignError::TaOutOfRange {
                ta_s,
                min_ta_s,
                max_ta_s,
            } => Some(
                OutOfRange::new(
                    "ta = ",
                    ta_s,
                    Bound::Within(min_ta_s.into(), max_ta_s.into()),
                )
                .unit(" s")
                .note(
                    " s (TA <= Tm, and TA >= Tm/(1 + 0.1 (1 + km KA)) so that the pole/zero \
                         cancellation holds within 10 %)",
                ),
            ),
            DesignError::OutOfRange {
                name,
                value,
                min,
                max,
            } => Some(OutOfRange::key(
                name,
                value,
                Bound::Within(min.into(), max.into()),
            )),
            _ => None,
        }
    }
}

/// Checks `value` is finite and > 0.
pub(crate) fn positive(name: &'static str, value: f64) -> Result<f64, DesignError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(DesignError::NotPositive { name, value })
    }
}

/// Checks `value` is finite and >= 0.
pub(crate) fn non_negative(name: &'static str, value: f64) -> Result<f64, DesignError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value)
    } else {
        Err(DesignError::Negative { name, value })
    }
}

/// The range of the design's natural frequency wn, rad/s: from a 100 s time constant to well past any
/// sampling rate this tool runs (1 MHz is 6.3e6 rad/s).
pub const WN_RANGE_RAD_S: (f64, f64) = (1e-2, 1e7);
/// The range of the design's damping zeta.
pub const ZETA_RANGE: (f64, f64) = (1e-3, 100.0);
/// The range of the motor model's km (rad/(V s^2)) and the designs' XR: beyond it f64 products over- or
/// underflow in the formulas.
pub const KM_XR_RANGE: (f64, f64) = (1e-9, 1e12);
/// The range of the motor model's time constant Tm, s.
pub const TM_RANGE_S: (f64, f64) = (1e-9, 1e6);

/// Checks `value` is finite and within `[min, max]`.
pub(crate) fn within(
    name: &'static str,
    value: f64,
    (min, max): (f64, f64),
) -> Result<f64, DesignError> {
    positive(name, value)?;
    if (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(DesignError::OutOfRange {
            name,
            value,
            min,
            max,
        })
    }
}

/// Checks a gain the formulas gave is finite and > 0.
fn gain(name: &'static str, value: f64) -> Result<f64, DesignError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(DesignError::Degenerate { name, value })
    }
}

fn check_model_spec(
    model: &MotorModel,
    spec: &DesignSpec,
) -> Result<(f64, f64, f64, f64), DesignError> {
    Ok((
        within("km", model.km, KM_XR_RANGE)?,
        within("tm", model.tm_s, TM_RANGE_S)?,
        within("wn", spec.wn_rad_s, WN_RANGE_RAD_S)?,
        within("zeta", spec.zeta, ZETA_RANGE)?,
    ))
}

/// P-PI design, eqs. (9), (10), (12), (13): `Kv = 2 zeta wn / km`, `Kp = wn^2/(km Kv) = wn/(2 zeta)`,
/// `Tv = Tm` (the PI zero cancels the motor pole, giving the closed loop (8)), `XR = Kp Kv = wn^2/km`,
/// `TR = max(Tm, 1/(zeta wn))`.
///
/// # Errors
/// [`DesignError::NotPositive`] if `km`, `Tm`, `wn` or `zeta` is not finite and > 0.
pub fn design_ppi(model: &MotorModel, spec: &DesignSpec) -> Result<PpiDesign, DesignError> {
    let (km, tm, wn, zeta) = check_model_spec(model, spec)?;
    let kv = gain("kv", 2.0 * zeta * wn / km)?;
    let kp = gain("kp", wn * wn / (km * kv))?;
    let gains = PpiGains { kp, kv, tv_s: tm };
    Ok(PpiDesign {
        gains,
        xr: gains.xr(),
        tr_s: tm.max(1.0 / (zeta * wn)),
    })
}

/// P-P-PI design, eqs. (16)-(20): `Kp = wn/(2 zeta)` (18), `KA = (km XR/wn^2 - 1)/km` (19),
/// `Kv = XR/(Kp KA)` (20), `TA = Tm` unless `ta_s` is given, `TR = max(TA, 1/(zeta wn))` (17).
///
/// `ta_s = Some(TA)` with `TA < Tm` is accepted while the inner-loop pole
/// `T' = (Tm + km KA TA)/(1 + km KA)` stays within [`MAX_TA_MISMATCH`] of the zero `TA`, i.e.
/// `TA >= Tm / (1 + 0.1 (1 + km KA))` (the paper's condition `km KA TA >> Tm`, made a number).
/// `TA > Tm` is refused: it moves the zero below the pole it is meant to cancel and gains nothing (TR only grows).
///
/// # Errors
/// [`DesignError::NotPositive`] for a bad `km`, `Tm`, `wn`, `zeta`, `xr` or `ta`;
/// [`DesignError::XrTooLow`] if `xr <= wn^2/km`; [`DesignError::TaOutOfRange`] for a `TA` outside the range above.
pub fn design_pppi(
    model: &MotorModel,
    spec: &DesignSpec,
    xr: f64,
    ta_s: Option<f64>,
) -> Result<PppiDesign, DesignError> {
    let (km, tm, wn, zeta) = check_model_spec(model, spec)?;
    let xr = within("xr", xr, KM_XR_RANGE)?;
    let min_xr = wn * wn / km;
    if xr <= min_xr {
        return Err(DesignError::XrTooLow { xr, min_xr });
    }
    let kp = gain("kp", wn / (2.0 * zeta))?;
    let ka = gain("ka", (km * xr / (wn * wn) - 1.0) / km)?;
    let kv = gain("kv", xr / (kp * ka))?;
    let ta = match ta_s {
        None => tm,
        Some(ta) => {
            let ta = positive("ta", ta)?;
            let min_ta = tm / (1.0 + MAX_TA_MISMATCH * (1.0 + km * ka));
            if ta > tm || ta < min_ta {
                return Err(DesignError::TaOutOfRange {
                    ta_s: ta,
                    min_ta_s: min_ta,
                    max_ta_s: tm,
                });
            }
            ta
        }
    };
    let gains = PppiGains {
        kp,
        kv,
        ka,
        ta_s: ta,
    };
    Ok(PppiDesign {
        gains,
        xr: gains.xr(),
        tr_s: ta.max(1.0 / (zeta * wn)),
    })
}

/// PID baseline by pole placement on `M(s)`, for the same `wn`, `zeta` and a third real pole at `-p`
/// (default `p = wn`): the closed-loop characteristic polynomial of `C(s) = kp + ki/s + kd s` with `M(s)`,
/// `Tm s^3 + (1 + km kd) s^2 + km kp s + km ki`, is matched to `Tm (s^2 + 2 zeta wn s + wn^2)(s + p)`:
/// `kd = (Tm (p + 2 zeta wn) - 1)/km`, `kp = Tm (wn^2 + 2 zeta wn p)/km`, `ki = Tm wn^2 p / km`.
///
/// # Errors
/// [`DesignError::NotPositive`] for a bad `km`, `Tm`, `wn`, `zeta` or `p`; [`DesignError::NegativeKd`] when
/// `p < 1/Tm - 2 zeta wn` (a slow motor pole would need negative derivative action).
pub fn design_pid(
    model: &MotorModel,
    spec: &DesignSpec,
    third_pole_rad_s: Option<f64>,
) -> Result<PidGains, DesignError> {
    let (km, tm, wn, zeta) = check_model_spec(model, spec)?;
    let p = positive("third_pole", third_pole_rad_s.unwrap_or(wn))?;
    let kd = (tm * (p + 2.0 * zeta * wn) - 1.0) / km;
    if kd < 0.0 {
        return Err(DesignError::NegativeKd {
            third_pole_rad_s: p,
            kd,
            min_third_pole_rad_s: 1.0 / tm - 2.0 * zeta * wn,
        });
    }
    if !kd.is_finite() {
        return Err(DesignError::Degenerate {
            name: "kd",
            value: kd,
        });
    }
    Ok(PidGains {
        kp: gain("kp", tm * (wn * wn + 2.0 * zeta * wn * p) / km)?,
        ki: gain("ki", tm * wn * wn * p / km)?,
        kd,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SEC4: MotorModel = MotorModel::SECTION_IV;
    const SPEC4: DesignSpec = DesignSpec::SECTION_IV;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn section_iv_ppi_gains() {
        let d = design_ppi(&SEC4, &SPEC4).unwrap();
        assert!(close(d.gains.kv, 11.81, 0.005), "kv {}", d.gains.kv);
        assert!(close(d.gains.kp, 24.29, 0.005), "kp {}", d.gains.kp);
        assert_eq!(d.gains.tv_s, 0.0172);
        assert!(close(d.xr, 286.8, 0.05), "xr {}", d.xr);
        // XR = wn^2/km for the P-PI; the paper prints 289.17 (its rounded 24.3 * 11.9): within 1 % of it.
        assert!(close(d.xr, 34.0 * 34.0 / 4.03, 1e-9));
        assert!((289.17 - d.xr).abs() / d.xr < 0.01, "xr {}", d.xr);
        // TR = max(Tm, 1/(zeta wn)) = 1/23.8 s.
        assert!(close(d.tr_s, 1.0 / 23.8, 1e-12));
    }

    #[test]
    fn section_iv_pppi_gains() {
        let d = design_pppi(&SEC4, &SPEC4, 1000.0, None).unwrap();
        assert!(close(d.gains.kp, 24.29, 0.005), "kp {}", d.gains.kp);
        assert!(close(d.gains.ka, 0.617, 0.0005), "ka {}", d.gains.ka);
        assert!(close(d.gains.kv, 66.7, 0.05), "kv {}", d.gains.kv);
        assert_eq!(d.gains.ta_s, 0.0172);
        assert!(close(d.xr, 1000.0, 1e-9));
        // With KA rounded to 0.6 as printed, Kv = XR/(Kp 0.6) = the paper's 68.6.
        assert!(close(1000.0 / (d.gains.kp * 0.6), 68.6, 0.05));
        // (14) matches the spec: 1/Kp = 2 zeta/wn and (1 + km KA)/(km XR) = 1/wn^2.
        assert!(close(
            (1.0 + 4.03 * d.gains.ka) / (4.03 * d.xr),
            1.0 / (34.0 * 34.0),
            1e-15
        ));
    }

    #[test]
    fn section_v_ppi_xr() {
        let m = MotorModel {
            km: 837.7,
            tm_s: 0.4,
        };
        let s = DesignSpec {
            wn_rad_s: 62.8,
            zeta: 0.7,
        };
        let d = design_ppi(&m, &s).unwrap();
        assert!(close(d.xr, 4.7, 0.01), "xr {}", d.xr);
        assert!(close(d.tr_s, 0.4, 1e-15));
    }

    #[test]
    fn bad_specs_give_typed_errors_naming_the_bound() {
        let e = design_pppi(&SEC4, &SPEC4, 200.0, None).unwrap_err();
        match e {
            DesignError::XrTooLow { xr, min_xr } => {
                assert_eq!(xr, 200.0);
                assert!(close(min_xr, 286.85, 0.01));
            }
            other => panic!("{other:?}"),
        }
        let msg = e.to_string();
        assert!(
            msg.contains("xr = 200") && msg.contains("wn^2/km = 286.8"),
            "{msg}"
        );
        // Exactly at the bound is infeasible too (KA = 0).
        assert!(matches!(
            design_pppi(&SEC4, &SPEC4, 34.0 * 34.0 / 4.03, None),
            Err(DesignError::XrTooLow { .. })
        ));
        for (m, s, name) in [
            (MotorModel { km: 0.0, ..SEC4 }, SPEC4, "km"),
            (MotorModel { tm_s: -1.0, ..SEC4 }, SPEC4, "tm"),
            (
                SEC4,
                DesignSpec {
                    wn_rad_s: f64::NAN,
                    ..SPEC4
                },
                "wn",
            ),
            (
                SEC4,
                DesignSpec {
                    zeta: f64::INFINITY,
                    ..SPEC4
                },
                "zeta",
            ),
        ] {
            assert!(
                matches!(design_ppi(&m, &s), Err(DesignError::NotPositive { name: n, .. }) if n == name)
            );
            assert!(matches!(
                design_pid(&m, &s, None),
                Err(DesignError::NotPositive { .. })
            ));
        }
        assert!(matches!(
            design_pppi(&SEC4, &SPEC4, -5.0, None),
            Err(DesignError::NotPositive { name: "xr", .. })
        ));
    }

    /// `design --wn 1e-300` used to print KA = inf and XR = NaN and exit 0.
    #[test]
    fn a_spec_outside_the_formulas_range_is_refused_not_designed() {
        let m = SEC4;
        let tiny = DesignSpec {
            wn_rad_s: 1e-300,
            ..SPEC4
        };
        assert_eq!(
            design_pppi(&m, &tiny, 1000.0, None).unwrap_err(),
            DesignError::OutOfRange {
                name: "wn",
                value: 1e-300,
                min: 1e-2,
                max: 1e7
            }
        );
        assert!(matches!(
            design_ppi(&m, &tiny),
            Err(DesignError::OutOfRange { name: "wn", .. })
        ));
        let ok = SPEC4;
        assert!(matches!(
            design_pppi(&m, &ok, 1e300, None),
            Err(DesignError::OutOfRange { name: "xr", .. })
        ));
        let huge = MotorModel { km: 1e300, ..SEC4 };
        assert!(matches!(
            design_ppi(&huge, &ok),
            Err(DesignError::OutOfRange { name: "km", .. })
        ));
        // inside the ranges, every gain of every design is finite and positive at the corners
        for &(wn, zeta) in &[(1e-2, 1e-3), (1e7, 100.0), (1e-2, 100.0), (1e7, 1e-3)] {
            let spec = DesignSpec { wn_rad_s: wn, zeta };
            for km in [1e-9, 1e12] {
                let m = MotorModel { km, tm_s: 1.0 };
                match design_ppi(&m, &spec) {
                    Ok(d) => assert!(d.gains.kp.is_finite() && d.gains.kv.is_finite()),
                    Err(e) => assert!(matches!(e, DesignError::Degenerate { .. }), "{e}"),
                }
            }
        }
    }

    #[test]
    fn ta_above_tm_or_far_below_is_refused_with_its_bound() {
        // TA > Tm refused; slightly below Tm accepted; far below refused with the bound.
        let e = design_pppi(&SEC4, &SPEC4, 1000.0, Some(0.02)).unwrap_err();
        assert!(matches!(e, DesignError::TaOutOfRange { max_ta_s, .. } if max_ta_s == 0.0172));
        let d = design_pppi(&SEC4, &SPEC4, 1000.0, Some(0.015)).unwrap();
        assert_eq!(d.gains.ta_s, 0.015);
        // TR = max(TA, 1/(zeta wn)) = 1/23.8 = 0.042 s here.
        assert!(close(d.tr_s, 1.0 / 23.8, 1e-12));
        match design_pppi(&SEC4, &SPEC4, 1000.0, Some(0.005)).unwrap_err() {
            DesignError::TaOutOfRange { min_ta_s, .. } => {
                // Tm / (1 + 0.1 (1 + km KA)) with 1 + km KA = km XR / wn^2.
                let expect = 0.0172 / (1.0 + 0.1 * 4.03 * 1000.0 / 1156.0);
                assert!(close(min_ta_s, expect, 1e-12));
                // At the bound the inner pole T' is 10 % off the zero.
                let ka = d.gains.ka;
                let tp = (0.0172 + 4.03 * ka * min_ta_s) / (1.0 + 4.03 * ka);
                assert!(close((tp - min_ta_s) / min_ta_s, MAX_TA_MISMATCH, 1e-9));
            }
            other => panic!("{other:?}"),
        }
    }

    /// The PID closed loop `Tm s^3 + (1 + km kd) s^2 + km kp s + km ki` has its roots at the requested poles:
    /// evaluate the polynomial at the roots of `s^2 + 2 zeta wn s + wn^2` and at `-p`.
    #[test]
    fn pid_places_the_poles() {
        let g = design_pid(&SEC4, &SPEC4, None).unwrap();
        let (km, tm) = (4.03, 0.0172);
        let poly = |re: f64, im: f64| {
            // evaluate with complex arithmetic: c3 s^3 + c2 s^2 + c1 s + c0
            let c = [km * g.ki, km * g.kp, 1.0 + km * g.kd, tm];
            let (mut pr, mut pi) = (0.0, 0.0);
            for &ck in c.iter().rev() {
                let (nr, ni) = (pr * re - pi * im + ck, pr * im + pi * re);
                pr = nr;
                pi = ni;
            }
            (pr, pi)
        };
        let wd = 34.0 * (1.0f64 - 0.49).sqrt();
        for (re, im) in [(-23.8, wd), (-23.8, -wd), (-34.0, 0.0)] {
            let (pr, pi) = poly(re, im);
            assert!(pr.abs() < 1e-9 && pi.abs() < 1e-9, "{re}+{im}j: {pr} {pi}");
        }
        assert!(g.kd > 0.0);
        // Slow third pole on a fast motor: negative kd refused, bound named.
        let e = design_pid(&SEC4, &SPEC4, Some(1.0)).unwrap_err();
        assert!(
            matches!(e, DesignError::NegativeKd { min_third_pole_rad_s, .. } if close(min_third_pole_rad_s, 1.0 / 0.0172 - 47.6, 1e-9))
        );
    }
}
