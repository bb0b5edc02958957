//! One joint's control law as data (a scenario's `[control]` table): the scheme, and either the design spec
//! or explicit gains; and [`JointLaw::build`], which turns it into a [`JointController`].

use serde::{Deserialize, Serialize};

use crate::design::{
    design_pid, design_ppi, design_pppi, DesignError, DesignSpec, MotorModel, PidGains, PpiGains,
    PppiGains, Scheme,
};
use crate::feedforward::Feedforward;
use crate::regulator::{JointController, Limits, PidController, PpiController, PppiController};

/// One joint's control law: the scheme, and either the design spec or explicit gains (all of the scheme's
/// gains, when `kp` is given). Every field may be left out, to be taken from a law it is merged over
/// ([`JointLaw::over`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct JointLaw {
    /// The scheme (default `pppi`).
    pub scheme: Option<Scheme>,
    /// Natural frequency, rad/s.
    pub wn_rad_s: Option<f64>,
    /// Damping ratio.
    pub zeta: Option<f64>,
    /// Disturbance rejection factor (P-P-PI).
    pub xr: Option<f64>,
    /// Acceleration PI time constant TA, s (P-P-PI; default Tm).
    pub ta_s: Option<f64>,
    /// Explicit gains instead of the design: Kp (1/s for P-PI and P-P-PI, V/rad for the PID).
    pub kp: Option<f64>,
    /// Explicit Kv (P-PI, P-P-PI).
    pub kv: Option<f64>,
    /// Explicit KA (P-P-PI).
    pub ka: Option<f64>,
    /// Explicit Tv, s (P-PI; default Tm).
    pub tv_s: Option<f64>,
    /// Explicit integral gain ki, V/(rad s) (PID).
    pub ki: Option<f64>,
    /// Explicit derivative gain kd, V s/rad (PID).
    pub kd: Option<f64>,
}

/// Why a law could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LawError {
    /// A key the scheme needs is missing.
    #[error("scheme {scheme} needs {key}")]
    Missing {
        /// The scheme.
        scheme: Scheme,
        /// The missing key.
        key: &'static str,
    },
    /// The design or the controller refused the values.
    #[error(transparent)]
    Design(#[from] DesignError),
}

fn need(v: Option<f64>, key: &'static str, scheme: Scheme) -> Result<f64, LawError> {
    v.ok_or(LawError::Missing { scheme, key })
}

impl JointLaw {
    /// This law with each field it leaves out taken from `base`.
    pub fn over(&self, base: &JointLaw) -> JointLaw {
        JointLaw {
            scheme: self.scheme.or(base.scheme),
            wn_rad_s: self.wn_rad_s.or(base.wn_rad_s),
            zeta: self.zeta.or(base.zeta),
            xr: self.xr.or(base.xr),
            ta_s: self.ta_s.or(base.ta_s),
            kp: self.kp.or(base.kp),
            kv: self.kv.or(base.kv),
            ka: self.ka.or(base.ka),
            tv_s: self.tv_s.or(base.tv_s),
            ki: self.ki.or(base.ki),
            kd: self.kd.or(base.kd),
        }
    }

    /// The controller of this law for a motor `model`, sampled at `ts_s` (s), with output `limits` and
    /// feedforward `ff`, and one line describing it: explicit gains if `kp` is given (then every gain of the
    /// scheme is needed), else the design formulas from `wn_rad_s`, `zeta` (and `xr` for the P-P-PI).
    ///
    /// # Errors
    /// [`LawError::Missing`] naming the key; [`LawError::Design`] for values the design or the controller
    /// refuses.
    pub fn build(
        &self,
        model: &MotorModel,
        ts_s: f64,
        limits: Limits,
        ff: Feedforward,
    ) -> Result<(JointController, String), LawError> {
        let scheme = self.scheme.unwrap_or(Scheme::Pppi);
        let spec = || -> Result<DesignSpec, LawError> {
            Ok(DesignSpec {
                wn_rad_s: need(self.wn_rad_s, "wn_rad_s", scheme)?,
                zeta: need(self.zeta, "zeta", scheme)?,
            })
        };
        Ok(match scheme {
            Scheme::Pppi => {
                let gains = match self.kp {
                    Some(kp) => PppiGains {
                        kp,
                        kv: need(self.kv, "kv", scheme)?,
                        ka: need(self.ka, "ka", scheme)?,
                        ta_s: self.ta_s.unwrap_or(model.tm_s),
                    },
                    None => {
                        design_pppi(model, &spec()?, need(self.xr, "xr", scheme)?, self.ta_s)?.gains
                    }
                };
                let c = PppiController::new(gains, model.km, ts_s, limits, ff)?;
                (JointController::Pppi(c), gains.to_string())
            }
            Scheme::Ppi => {
                let gains = match self.kp {
                    Some(kp) => PpiGains {
                        kp,
                        kv: need(self.kv, "kv", scheme)?,
                        tv_s: self.tv_s.unwrap_or(model.tm_s),
                    },
                    None => design_ppi(model, &spec()?)?.gains,
                };
                let c = PpiController::new(gains, model.km, ts_s, limits, ff)?;
                (JointController::Ppi(c), gains.to_string())
            }
            Scheme::Pid => {
                let gains = match self.kp {
                    Some(kp) => PidGains {
                        kp,
                        ki: need(self.ki, "ki", scheme)?,
                        kd: need(self.kd, "kd", scheme)?,
                    },
                    None => design_pid(model, &spec()?, None)?,
                };
                let c = PidController::new(gains, ts_s, limits, ff, model)?;
                (JointController::Pid(c), gains.to_string())
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODEL: MotorModel = MotorModel::SECTION_IV;

    fn build(law: &JointLaw) -> Result<(JointController, String), LawError> {
        law.build(&MODEL, 1e-4, Limits::none(), Feedforward::none())
    }

    /// The bug: a PID law with explicit gains was built from the design formulas instead (a scenario with
    /// `kp = 10` printed kp 4.5196). The controller now has exactly the gains given.
    #[test]
    fn pid_law_with_explicit_gains_uses_them_not_the_design() {
        let law = JointLaw {
            scheme: Some(Scheme::Pid),
            wn_rad_s: Some(34.0),
            zeta: Some(0.7),
            kp: Some(10.0),
            ki: Some(2.5),
            kd: Some(0.125),
            ..JointLaw::default()
        };
        let (c, text) = build(&law).unwrap();
        let JointController::Pid(pid) = c else {
            panic!("a PID law builds a PID controller");
        };
        assert_eq!(
            *pid.gains(),
            PidGains {
                kp: 10.0,
                ki: 2.5,
                kd: 0.125
            }
        );
        assert!(
            text.starts_with("PID kp 10.0000 ki 2.5000 kd 0.125000"),
            "{text}"
        );
        // and without explicit gains it is the design's (pole placement), which differs
        let designed = design_pid(&MODEL, &DesignSpec::SECTION_IV, None).unwrap();
        let (c, _) = build(&JointLaw {
            kp: None,
            ki: None,
            kd: None,
            ..law
        })
        .unwrap();
        let JointController::Pid(pid) = c else {
            panic!("a PID law builds a PID controller");
        };
        assert_eq!(*pid.gains(), designed);
        assert!((designed.kp - 10.0).abs() > 1.0);
    }

    /// Explicit gains need every gain of the scheme; the error names the missing one.
    #[test]
    fn explicit_gains_missing_one_name_it() {
        for (scheme, key) in [
            (Scheme::Pid, "ki"),
            (Scheme::Ppi, "kv"),
            (Scheme::Pppi, "kv"),
        ] {
            let law = JointLaw {
                scheme: Some(scheme),
                kp: Some(10.0),
                ..JointLaw::default()
            };
            assert_eq!(
                build(&law).unwrap_err(),
                LawError::Missing { scheme, key },
                "{scheme}"
            );
        }
    }
}
