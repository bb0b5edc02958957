//! The joint loops of the paper as transfer functions: P-PI (Fig. 2) and P-P-PI (Fig. 3) around the motor
//! `M(s) = km/(s (1 + s Tm))` (eq. 7), optionally behind the amplifier `A(s) = 1/(1 + s tau)` (section IV),
//! with each fed-back signal (q, dq, ddq) either measured ideally or taken from the state-variable filter
//! of Fig. 4, `H(s) = wn_f^2/(s^2 + 2 zeta_f wn_f s + wn_f^2)`.
//!
//! Every feedback path starts at the one measured signal `q`, so the controller is a single transfer
//! function from `q` to the plant input `u`:
//!
//! - P-PI: `u = Kv (1 + s Tv)/s [Kp (qd - Fq q) - Fv q]`,
//! - P-P-PI: `u = KA (1 + s TA)/s [Kv Kp (qd - Fq q) - Kv Fv q - Fa q]`,
//!
//! with `Fq = 1 | H`, `Fv = s | s H`, `Fa = s^2 | s^2 H` (ideal | filtered). Writing `u = C(s) [g_q qd -
//! sum_i g_i F_i q]` (`C` the PI, `g_i` the gains in front of each path), the loop broken at the plant
//! input is `L(s) = C P sum_i g_i F_i`. That is the one point where *all* the loops break at once, so its
//! margins are those of the whole joint servo against a gain change or a time lag anywhere between the
//! command and the measurement (amplifier, computation, transport): the question the paper asks of
//! Fig. 5. The other break points follow the cascade, inner loops closed and outer loops open: the loop
//! broken in path `i` is `L_i = g_i F_i C P / (1 + sum_{j inside i} g_j F_j C P)` (inside the position
//! path: velocity and acceleration; inside the velocity path: acceleration; inside the acceleration
//! path: nothing). These are the loops one designs inner to outer; only the position break (all other
//! loops closed) has the closed-loop characteristic equation of the whole servo.

use super::tf::{Domain, Tf};
use super::AnalysisError;

/// The motor-side plant `M(s) = km/(s (1 + s Tm))` (eq. 7) with an optional amplifier lag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantModel {
    /// Gain `km` (rad/(V s) for a voltage-driven drive, or per A for a current-driven one).
    pub km: f64,
    /// Mechanical time constant `Tm` (s).
    pub tm_s: f64,
    /// Amplifier time constant `tau` of `A(s) = 1/(1 + s tau)` (s); `None` for no amplifier.
    pub amp_tau_s: Option<f64>,
}

impl PlantModel {
    /// The plant transfer function `A(s) M(s)` in `s`.
    pub fn tf(&self) -> Tf {
        let m = Tf::s(&[self.km], &[0.0, 1.0, self.tm_s]);
        match self.amp_tau_s {
            Some(tau) if tau > 0.0 => m.mul(&Tf::s(&[1.0], &[1.0, tau])).expect("same domain"),
            _ => m,
        }
    }

    /// Checks that the parameters are finite and positive.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        positive("km", self.km)?;
        positive("tm_s", self.tm_s)?;
        if let Some(tau) = self.amp_tau_s {
            deltaloop_number::OutOfRange::test(
                "amp_tau_s = ",
                tau,
                "",
                deltaloop_number::Bound::AtLeast(0.0.into()),
                "",
            )?;
        }
        Ok(())
    }
}

/// The controller gains of one scheme.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Controller {
    /// P-PI (Fig. 2): position P `Kp`, velocity PI `Kv (1 + s Tv)/s`.
    Ppi {
        /// Position gain `Kp` (1/s).
        kp: f64,
        /// Velocity PI gain `Kv`.
        kv: f64,
        /// PI zero time constant `Tv` (s).
        tv_s: f64,
    },
    /// P-P-PI (Fig. 3): position P `Kp`, velocity P `Kv`, acceleration PI `KA (1 + s TA)/s`.
    Pppi {
        /// Position gain `Kp` (1/s).
        kp: f64,
        /// Velocity gain `Kv` (1/s).
        kv: f64,
        /// Acceleration PI gain `KA`.
        ka: f64,
        /// PI zero time constant `TA` (s).
        ta_s: f64,
    },
}

impl Controller {
    /// Checks that the gains are finite and positive.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        match *self {
            Controller::Ppi { kp, kv, tv_s } => {
                positive("kp", kp)?;
                positive("kv", kv)?;
                positive("tv_s", tv_s)
            }
            Controller::Pppi { kp, kv, ka, ta_s } => {
                positive("kp", kp)?;
                positive("kv", kv)?;
                positive("ka", ka)?;
                positive("ta_s", ta_s)
            }
        }
    }

    /// The PI gain and zero time constant `(K, T)` of `K (1 + s T)/s`.
    pub fn pi(&self) -> (f64, f64) {
        match *self {
            Controller::Ppi { kv, tv_s, .. } => (kv, tv_s),
            Controller::Pppi { ka, ta_s, .. } => (ka, ta_s),
        }
    }

    /// The gains `(g_q, g_dq, g_ddq)` in front of each feedback path, between the path and the PI
    /// (`g_ddq = None` for P-PI, which has no acceleration path).
    pub fn path_gains(&self) -> (f64, f64, Option<f64>) {
        match *self {
            Controller::Ppi { kp, .. } => (kp, 1.0, None),
            Controller::Pppi { kp, kv, .. } => (kv * kp, kv, Some(1.0)),
        }
    }
}

/// The parameters of the state-variable filter of Fig. 4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvfParams {
    /// Natural frequency `wn_f` (rad/s).
    pub wn_rad_s: f64,
    /// Damping ratio `zeta_f`.
    pub zeta: f64,
}

impl SvfParams {
    /// `H(s) = wn^2/(s^2 + 2 zeta wn s + wn^2)` times `s^order` (order 0: q_f, 1: dq_f, 2: ddq_f).
    pub fn tf(&self, order: usize) -> Tf {
        let w = self.wn_rad_s;
        let mut num = vec![0.0; order + 1];
        num[order] = w * w;
        Tf::s(&num, &[w * w, 2.0 * self.zeta * w, 1.0])
    }

    /// Checks that the parameters are finite and positive.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        positive("svf wn_rad_s", self.wn_rad_s)?;
        positive("svf zeta", self.zeta)
    }
}

/// How one fed-back signal is obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measure {
    /// The true signal (continuous time); in a sampled loop, `q` sampled and `dq`, `ddq` by backward
    /// differences of the samples.
    Ideal,
    /// The output of the state-variable filter driven by `q`.
    Filtered,
}

/// Which of q, dq, ddq pass through the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Measurements {
    /// Position fed back to the position loop.
    pub q: Measure,
    /// Velocity fed back to the velocity loop.
    pub dq: Measure,
    /// Acceleration fed back to the acceleration loop (P-P-PI only).
    pub ddq: Measure,
}

impl Measurements {
    /// Everything ideal (no filter).
    pub const IDEAL: Measurements = Measurements {
        q: Measure::Ideal,
        dq: Measure::Ideal,
        ddq: Measure::Ideal,
    };
    /// q measured directly (encoder), dq and ddq from the filter: the paper's section IV set-up (the
    /// filter is "necessary to reconstruct both velocity and acceleration") and the configuration that
    /// reproduces its Fig. 5 margins (see docs/frequency-analysis.md).
    pub const PAPER: Measurements = Measurements {
        q: Measure::Ideal,
        dq: Measure::Filtered,
        ddq: Measure::Filtered,
    };

    fn any_filtered(&self) -> bool {
        self.q == Measure::Filtered || self.dq == Measure::Filtered || self.ddq == Measure::Filtered
    }
}

/// Where the loop is opened (`--break-at plant-input|position|velocity|acceleration`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BreakPoint {
    /// At the plant (amplifier) input: all loops open at once.
    PlantInput,
    /// In the position feedback path, the velocity (and acceleration) loops closed.
    Position,
    /// In the velocity feedback path, the acceleration loop closed, the position loop open.
    Velocity,
    /// In the acceleration feedback path, the outer loops open (P-P-PI only).
    Acceleration,
}

/// One loop to analyse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConfig {
    /// The plant (and amplifier).
    pub plant: PlantModel,
    /// The scheme and its gains.
    pub controller: Controller,
    /// The state-variable filter, when any signal is filtered.
    pub svf: Option<SvfParams>,
    /// Which signals pass through the filter.
    pub measurements: Measurements,
    /// Where the loop is opened.
    pub break_point: BreakPoint,
}

impl LoopConfig {
    /// Checks every parameter and that filtered signals have a filter.
    pub fn validate(&self) -> Result<(), AnalysisError> {
        self.plant.validate()?;
        self.controller.validate()?;
        if let Some(f) = &self.svf {
            f.validate()?;
        }
        if self.measurements.any_filtered() && self.svf.is_none() {
            return Err(AnalysisError::FilterMissing);
        }
        if matches!(self.controller, Controller::Ppi { .. })
            && self.break_point == BreakPoint::Acceleration
        {
            return Err(AnalysisError::NoAccelerationLoop);
        }
        Ok(())
    }
}

/// The pieces of a loop in one domain: the PI `C`, the plant `P`, and each feedback path as
/// `(break point, gain g_i, measurement F_i)`.
#[derive(Debug, Clone)]
pub struct LoopParts {
    /// The PI regulator, from its error to the plant input.
    pub c: Tf,
    /// The plant (with amplifier), from its input to `q`.
    pub p: Tf,
    /// The feedback paths from `q`.
    pub paths: Vec<(BreakPoint, f64, Tf)>,
    /// The gain `g_q` applied to the reference `qd` (which is not filtered).
    pub ref_gain: f64,
}

impl LoopParts {
    /// The continuous-time parts of a configuration.
    pub fn continuous(cfg: &LoopConfig) -> Result<LoopParts, AnalysisError> {
        cfg.validate()?;
        let (k, t) = cfg.controller.pi();
        let c = Tf::s(&[k, k * t], &[0.0, 1.0]);
        let p = cfg.plant.tf();
        let measure = |m: Measure, order: usize| -> Result<Tf, AnalysisError> {
            match m {
                Measure::Ideal => {
                    let mut num = vec![0.0; order + 1];
                    num[order] = 1.0;
                    Ok(Tf::s(&num, &[1.0]))
                }
                Measure::Filtered => Ok(cfg.svf.ok_or(AnalysisError::FilterMissing)?.tf(order)),
            }
        };
        let m = cfg.measurements;
        LoopParts::assemble(
            cfg,
            c,
            p,
            measure(m.q, 0)?,
            measure(m.dq, 1)?,
            measure(m.ddq, 2)?,
        )
    }

    /// Builds the parts from the regulator, plant and the three measurement transfer functions (`fa`
    /// ignored for P-PI).
    pub fn assemble(
        cfg: &LoopConfig,
        c: Tf,
        p: Tf,
        fq: Tf,
        fv: Tf,
        fa: Tf,
    ) -> Result<LoopParts, AnalysisError> {
        let (gq, gv, ga) = cfg.controller.path_gains();
        let mut paths = vec![
            (BreakPoint::Position, gq, fq),
            (BreakPoint::Velocity, gv, fv),
        ];
        if let Some(ga) = ga {
            paths.push((BreakPoint::Acceleration, ga, fa));
        }
        Ok(LoopParts {
            c,
            p,
            paths,
            ref_gain: gq,
        })
    }

    fn domain(&self) -> Domain {
        self.p.domain
    }

    /// `sum_i g_i F_i` over the paths from index `from` on (the paths are ordered outer to inner).
    fn feedback_sum(&self, from: usize) -> Result<Tf, AnalysisError> {
        let mut sum = Tf::gain(0.0, self.domain());
        for (_, g, f) in &self.paths[from..] {
            sum = sum.add(&f.scale(*g))?;
        }
        Ok(sum)
    }

    /// The loop transfer function with all loops broken at the plant input, `L = C P sum_i g_i F_i`.
    pub fn plant_input_loop(&self) -> Result<Tf, AnalysisError> {
        self.c.mul(&self.p)?.mul(&self.feedback_sum(0)?)
    }

    /// The loop transfer function opened at `bp`.
    pub fn open_loop(&self, bp: BreakPoint) -> Result<Tf, AnalysisError> {
        if bp == BreakPoint::PlantInput {
            return self.plant_input_loop();
        }
        let index = self
            .paths
            .iter()
            .position(|(b, _, _)| *b == bp)
            .ok_or(AnalysisError::NoAccelerationLoop)?;
        let (_, g, f) = &self.paths[index];
        let cp = self.c.mul(&self.p)?;
        let rest = self.feedback_sum(index + 1)?;
        // g F C P / (1 + inner C P)
        let inner = cp.feedback(&rest)?;
        inner.mul(&f.scale(*g))
    }

    /// The closed loop from the reference to the position, `Q/Qd = g_q C P / (1 + L)`.
    pub fn closed_loop(&self) -> Result<Tf, AnalysisError> {
        let forward = self.c.mul(&self.p)?.scale(self.ref_gain);
        let l = self.plant_input_loop()?;
        // forward/(1 + L) with L = Nl/Dl, forward = Nf/Df: Nf Dl / (Df (Dl + Nl)).
        let num = forward.num.mul(&l.den);
        let den = forward.den.mul(&l.den.add(&l.num));
        Ok(Tf::from_polys(num, den, self.domain()))
    }

    /// The closed-loop poles: roots of `Dl + Nl` of the plant-input loop (the characteristic equation
    /// shared by every break point).
    pub fn closed_loop_poles(&self) -> Result<Vec<num_complex::Complex64>, AnalysisError> {
        finite_poles(self.plant_input_loop()?.closed_loop_poles())
    }

    /// The closed-loop poles as points of the `z` plane for a sampled loop (the `s`-plane poles for a
    /// continuous one).
    pub fn closed_loop_z_poles(&self) -> Result<Vec<num_complex::Complex64>, AnalysisError> {
        finite_poles(self.plant_input_loop()?.closed_loop_z_poles())
    }
}

/// Poles that are all finite numbers, or the error that says the loop could not be solved.
fn finite_poles(
    poles: Vec<num_complex::Complex64>,
) -> Result<Vec<num_complex::Complex64>, AnalysisError> {
    match poles
        .iter()
        .find(|p| !(p.re.is_finite() && p.im.is_finite()))
    {
        Some(p) => Err(AnalysisError::BadParameter {
            name: "closed-loop pole",
            value: if p.re.is_finite() { p.im } else { p.re },
            bound: "finite (the loop's polynomial has no finite roots in f64)",
        }),
        None => Ok(poles),
    }
}

/// The range of every gain, model constant and time constant the loop analysis takes: beyond it the
/// polynomial coefficients of the loop over- or underflow in f64 (1e300 gains gave NaN poles).
pub const PARAMETER_RANGE: (f64, f64) = (1e-12, 1e9);

fn positive(name: &'static str, value: f64) -> Result<(), AnalysisError> {
    let (lo, hi) = PARAMETER_RANGE;
    deltaloop_number::OutOfRange::check(name, value, lo, hi).map_err(AnalysisError::from)
}

impl From<deltaloop_nodes::design::PpiGains> for Controller {
    fn from(g: deltaloop_nodes::design::PpiGains) -> Self {
        Controller::Ppi {
            kp: g.kp,
            kv: g.kv,
            tv_s: g.tv_s,
        }
    }
}

impl From<deltaloop_nodes::design::PppiGains> for Controller {
    fn from(g: deltaloop_nodes::design::PppiGains) -> Self {
        Controller::Pppi {
            kp: g.kp,
            kv: g.kv,
            ka: g.ka,
            ta_s: g.ta_s,
        }
    }
}
