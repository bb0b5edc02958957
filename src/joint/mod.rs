//! The paper's single-joint simulation study (section IV, Fig. 6): P-PI against P-P-PI on the simulated
//! AXEM MD 15 HS drive, with and without feedforward, under a step and a sinusoidal disturbance torque.
//!
//! One run ([`run_one`]) is a plain sampled loop at `Ts`: at each sampling instant `t_k = k Ts` the encoder
//! side reads the drive's angle and velocity, the state-variable filter (eq. of Fig. 4) updates `q''f`
//! (and `q'f`), the reference is sampled from the quintic, the controller computes the voltage command,
//! and the drive integrates over `[t_k, t_k + Ts)` with that command held (zero-order hold; no computation
//! delay, as in a discrete-time SIMNON model). [`run_study`] runs a list of [`RunSpec`]s, by default the
//! paper's eight ([`paper_runs`]).
//!
//! # Measurements
//! Section III: "there is no problem to measure position and velocity, while a direct measurement of
//! acceleration in general either is not available", and the filter's output "q''f (and q'f, if q' is not
//! available)" is fed back. The simulated drive has a velocity measurement, so by default both schemes use
//! the measured angle and the measured (ideal) velocity, and P-P-PI uses the filtered acceleration `q''f`.
//! [`VelocitySource::Filtered`] feeds back `q'f` instead, for comparison.

pub mod control;
pub mod metrics;
pub mod output;

use deltaloop_nodes::design::{DesignError, PpiGains, PppiGains, Scheme};
use deltaloop_nodes::svf::{SvfDiscretization, SvfError};
use deltaloop_nodes::trajectory::TrajectoryError;
use deltaloop_number::short;
use deltaloop_sim::disturbance::Disturbance;
use deltaloop_sim::joint_drive::{DriveError, DriveParams, JointDrive};
use serde::Serialize;

pub use control::VelocitySource;
pub use metrics::{DisturbanceResponse, RunMetrics};

/// The two disturbance tests of Fig. 6.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum DisturbanceKind {
    /// Fig. 6(a), (b): a step torque (default 1 N·m at 0.2 s).
    Step,
    /// Fig. 6(c), (d): a sinusoidal torque (default 0.2 N·m at 10 rad/s from t = 0).
    Sine,
}

impl DisturbanceKind {
    /// `"step"` or `"sine"`.
    pub fn key(self) -> &'static str {
        match self {
            DisturbanceKind::Step => "step",
            DisturbanceKind::Sine => "sine",
        }
    }
}

/// One run of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct RunSpec {
    /// Control scheme.
    pub scheme: Scheme,
    /// Disturbance test.
    pub disturbance: DisturbanceKind,
    /// Velocity + acceleration feedforward on.
    pub feedforward: bool,
}

impl RunSpec {
    /// File stem of the run's outputs, e.g. `pppi_step_ff` or `ppi_sine_noff`.
    pub fn stem(&self) -> String {
        format!(
            "{}_{}_{}",
            self.scheme.key(),
            self.disturbance.key(),
            if self.feedforward { "ff" } else { "noff" }
        )
    }
}

/// The paper's eight runs: 2 schemes x 2 feedforward settings x 2 disturbances (step runs first).
pub fn paper_runs() -> Vec<RunSpec> {
    let mut runs = Vec::with_capacity(8);
    for disturbance in [DisturbanceKind::Step, DisturbanceKind::Sine] {
        for feedforward in [false, true] {
            for scheme in Scheme::PAPER {
                runs.push(RunSpec {
                    scheme,
                    disturbance,
                    feedforward,
                });
            }
        }
    }
    runs
}

/// Everything a run depends on; [`StudyConfig::default`] is the paper's section IV setup.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyConfig {
    /// The simulated drive (default [`DriveParams::axem_md15hs`]: printed M(s), +10 % inertia, A(s), limits).
    pub drive: DriveParams,
    /// Sampling time of controller and filter, s (paper: 0.001).
    pub ts_s: f64,
    /// RK4 substeps per sampling period (default 10).
    pub substeps: u32,
    /// Length of each run, s (default 0.5; samples at `k Ts` for `k = 0..=duration/Ts`).
    pub duration_s: f64,
    /// Start of the quintic move, s (default 0).
    pub move_start_s: f64,
    /// Length of the move, s (paper: 0.1).
    pub move_duration_s: f64,
    /// Size of the move, rad, motor side (paper: pi), from `q = 0`.
    pub move_distance_rad: f64,
    /// The step test's torque (paper: 1 N·m at 0.2 s).
    pub step: Disturbance,
    /// The sine test's torque (paper: 0.2 N·m at 10 rad/s; from 0 s).
    pub sine: Disturbance,
    /// P-PI gains (paper: Kp 24.3, Kv 11.9, Tv 0.017).
    pub ppi: PpiGains,
    /// P-P-PI gains (paper: Kp 24.3, Kv 68.6, KA 0.6, TA 0.017).
    pub pppi: PppiGains,
    /// Design-model gain the controllers' feedforward uses, rad/(V·s) (paper: 4.03).
    pub design_km: f64,
    /// Design-model time constant the feedforward uses, s (paper: 0.0172).
    pub design_tm_s: f64,
    /// State-variable filter natural frequency, rad/s (paper: 200 pi).
    pub svf_wn_rad_s: f64,
    /// State-variable filter damping (paper: 0.5).
    pub svf_zeta: f64,
    /// Filter discretization (default ZOH).
    pub svf: SvfDiscretization,
    /// Velocity fed back (default the measured one).
    pub velocity: VelocitySource,
    /// Recovery band: the step's recovery time is the time after onset until |e| stays within this
    /// fraction of its post-onset peak (default 0.05).
    pub recovery_fraction: f64,
}

impl Default for StudyConfig {
    fn default() -> Self {
        let p = |path: &str, fallback: f64| crate::paper::number(path).unwrap_or(fallback);
        StudyConfig {
            drive: DriveParams::axem_md15hs(),
            ts_s: p("section_iv.design.ts_s", 0.001),
            substeps: 10,
            duration_s: 0.5,
            move_start_s: 0.0,
            move_duration_s: p("section_iv.trajectory.duration_s", 0.1),
            move_distance_rad: p("section_iv.trajectory.distance_rad", std::f64::consts::PI),
            step: Disturbance::PAPER_STEP,
            sine: Disturbance::PAPER_SINE,
            ppi: PpiGains {
                kp: p("section_iv.design.ppi.kp", 24.3),
                kv: p("section_iv.design.ppi.kv", 11.9),
                tv_s: p("section_iv.design.ppi.tv_s", 0.017),
            },
            pppi: PppiGains {
                kp: p("section_iv.design.pppi.kp", 24.3),
                kv: p("section_iv.design.pppi.kv", 68.6),
                ka: p("section_iv.design.pppi.ka", 0.6),
                ta_s: p("section_iv.design.pppi.ta_s", 0.017),
            },
            design_km: p("section_iv.motor.km", 4.03),
            design_tm_s: p("section_iv.motor.tm_s", 0.0172),
            svf_wn_rad_s: p(
                "section_iv.design.svf.wn_rad_s",
                200.0 * std::f64::consts::PI,
            ),
            svf_zeta: p("section_iv.design.svf.zeta", 0.5),
            svf: SvfDiscretization::Zoh,
            velocity: VelocitySource::Measured,
            recovery_fraction: 0.05,
        }
    }
}

impl StudyConfig {
    /// End of the move, s.
    pub fn move_end_s(&self) -> f64 {
        self.move_start_s + self.move_duration_s
    }

    /// The disturbance torque of a test.
    pub fn disturbance(&self, kind: DisturbanceKind) -> Disturbance {
        match kind {
            DisturbanceKind::Step => self.step,
            DisturbanceKind::Sine => self.sine,
        }
    }

    /// Number of samples of a run (`k = 0..=duration/Ts`).
    pub fn samples(&self) -> usize {
        (self.duration_s / self.ts_s).round() as usize + 1
    }

    /// Checks the loop parameters (the drive and disturbances are checked when the drive is built).
    ///
    /// # Errors
    /// [`StudyError::Config`] naming the bad value and its bound.
    pub fn validate(&self) -> Result<(), StudyError> {
        let check = |ok: bool, name: &'static str, value: f64, bound: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(StudyError::Config { name, value, bound })
            }
        };
        let positive =
            |name, value: f64, bound| check(value > 0.0 && value.is_finite(), name, value, bound);
        let (ts, d) = (self.ts_s, self.duration_s);
        check(ts > 0.0 && ts <= 0.1, "ts_s", ts, "0 < Ts <= 0.1 s")?;
        let substeps = f64::from(self.substeps);
        let substeps_ok = (1..=10_000).contains(&self.substeps);
        check(substeps_ok, "substeps", substeps, "1 <= substeps <= 10000")?;
        check(
            d >= ts && d <= 100.0,
            "duration_s",
            d,
            "Ts <= duration <= 100 s",
        )?;
        let samples_bound = "at most 1e7 samples (duration/Ts)";
        check(d / ts <= 1.0e7, "duration_s", d, samples_bound)?;
        positive("move_duration_s", self.move_duration_s, "> 0 s")?;
        let start = self.move_start_s;
        check(
            start >= 0.0 && start.is_finite(),
            "move_start_s",
            start,
            ">= 0 s",
        )?;
        let distance = self.move_distance_rad;
        check(
            distance.is_finite(),
            "move_distance_rad",
            distance,
            "finite",
        )?;
        positive("svf_wn_rad_s", self.svf_wn_rad_s, "> 0 rad/s")?;
        positive("svf_zeta", self.svf_zeta, "> 0")?;
        let f = self.recovery_fraction;
        check(
            f > 0.0 && f < 1.0,
            "recovery_fraction",
            f,
            "0 < fraction < 1",
        )?;
        positive("design_km", self.design_km, "> 0")?;
        positive("design_tm_s", self.design_tm_s, "> 0 s")?;
        Ok(())
    }
}

/// The time histories of one run, one entry per sampling instant.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunHistory {
    /// Sampling instants `k Ts`, s.
    pub t_s: Vec<f64>,
    /// Reference angle `q_d(t_k)`, rad.
    pub reference_rad: Vec<f64>,
    /// Measured angle `q(t_k)`, rad.
    pub position_rad: Vec<f64>,
    /// Tracking error `q_d - q`, rad.
    pub error_rad: Vec<f64>,
    /// Voltage command computed at `t_k` and held over `[t_k, t_k + Ts)`, V.
    pub command_v: Vec<f64>,
    /// Disturbance torque at `t_k`, N·m.
    pub disturbance_nm: Vec<f64>,
    /// Whether the drive's voltage or current limit was active over `[t_k, t_k + Ts)`.
    pub saturated: Vec<bool>,
}

/// One finished run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// What was run.
    pub spec: RunSpec,
    /// Its figures of merit.
    pub metrics: RunMetrics,
    /// Its time histories.
    pub history: RunHistory,
}

/// Why a run could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StudyError {
    /// A loop parameter is out of its bounds.
    #[error("study parameter {name} = {} is out of bounds ({bound})", short(*value))]
    Config {
        /// The parameter's name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The bound it breaks.
        bound: &'static str,
    },
    /// The drive or disturbance parameters are bad.
    #[error("drive: {0}")]
    Drive(DriveError),
    /// The reference move could not be built.
    #[error("trajectory: {0}")]
    Trajectory(TrajectoryError),
    /// The state-variable filter could not be built.
    #[error("state-variable filter: {0}")]
    Filter(SvfError),
    /// A scheme the study does not compare (it runs the paper's two, [`Scheme::PAPER`]).
    #[error("the single-joint study compares ppi and pppi (Fig. 6): {scheme} is not one of them")]
    Scheme {
        /// The scheme asked for.
        scheme: Scheme,
    },
    /// The controller could not be built.
    #[error("{what}: {cause}")]
    Controller {
        /// Which controller.
        what: &'static str,
        /// The node crate's error, with its numbers.
        cause: DesignError,
    },
}

/// `From` for the variants above, which show their cause in their own message and so do not give it as
/// their source too (`#[from]` would: an error chain would print the cause twice).
macro_rules! shown_cause {
    ($($cause:ty => $variant:ident),*) => {
        $(impl From<$cause> for StudyError {
            fn from(e: $cause) -> Self {
                StudyError::$variant(e)
            }
        })*
    };
}
shown_cause!(DriveError => Drive, TrajectoryError => Trajectory, SvfError => Filter);

/// Runs one run of the study, and the same loop without disturbance, so that the disturbance's own
/// contribution to the error can be measured (see [`metrics`]).
///
/// # Errors
/// [`StudyError`] for bad configuration; the loop itself never fails (non-finite values are counted in
/// [`RunMetrics::nonfinite_samples`]).
pub fn run_one(cfg: &StudyConfig, spec: RunSpec) -> Result<RunResult, StudyError> {
    cfg.validate()?;
    let (history, nonfinite) = simulate(cfg, spec, cfg.disturbance(spec.disturbance))?;
    let undisturbed = simulate(cfg, spec, Disturbance::None)?.0.error_rad;
    let metrics = metrics::measure(cfg, spec, &history, Some(&undisturbed), nonfinite);
    Ok(RunResult {
        spec,
        metrics,
        history,
    })
}

/// The sampled loop of `spec` with the disturbance `disturbance`: its history and its count of
/// non-finite commands or drive states.
///
/// # Errors
/// [`StudyError`] if the drive or a node cannot be built.
pub fn simulate(
    cfg: &StudyConfig,
    spec: RunSpec,
    disturbance: Disturbance,
) -> Result<(RunHistory, u64), StudyError> {
    cfg.validate()?;
    let mut drive = JointDrive::new(cfg.drive)?.with_disturbance(disturbance)?;
    drive.reset(0.0);
    let mut nodes = control::Nodes::new(cfg, spec)?;
    let n = cfg.samples();
    let mut h = RunHistory {
        t_s: Vec::with_capacity(n),
        reference_rad: Vec::with_capacity(n),
        position_rad: Vec::with_capacity(n),
        error_rad: Vec::with_capacity(n),
        command_v: Vec::with_capacity(n),
        disturbance_nm: Vec::with_capacity(n),
        saturated: Vec::with_capacity(n),
    };
    let mut nonfinite = 0u64;
    for k in 0..n {
        let t = k as f64 * cfg.ts_s;
        let (q, dq) = (drive.q(), drive.dq());
        let (q_ref, u) = nodes.step(t, q, dq);
        if !u.is_finite() {
            nonfinite += 1;
        }
        let flags = drive.advance(u, cfg.ts_s, cfg.substeps, t);
        nonfinite += u64::from(flags.nonfinite_state);
        h.t_s.push(t);
        h.reference_rad.push(q_ref);
        h.position_rad.push(q);
        h.error_rad.push(q_ref - q);
        h.command_v.push(u);
        h.disturbance_nm.push(disturbance.torque_nm(t));
        h.saturated.push(flags.saturated());
    }
    Ok((h, nonfinite))
}

/// Runs every spec in order.
///
/// # Errors
/// The first run's [`StudyError`].
pub fn run_study(cfg: &StudyConfig, specs: &[RunSpec]) -> Result<Vec<RunResult>, StudyError> {
    specs.iter().map(|&s| run_one(cfg, s)).collect()
}

/// P-PI's peak disturbance error over P-P-PI's, for one disturbance and feedforward setting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PeakRatio {
    /// The disturbance test.
    pub disturbance: DisturbanceKind,
    /// Feedforward on.
    pub feedforward: bool,
    /// P-PI's peak disturbance error, rad.
    pub ppi_rad: f64,
    /// P-P-PI's peak disturbance error, rad.
    pub pppi_rad: f64,
    /// `ppi_rad / pppi_rad` (the paper's XR ratio is 1000/289.17 = 3.46).
    pub ratio: f64,
    /// P-PI's disturbance-only peak, rad.
    pub ppi_only_rad: f64,
    /// P-P-PI's disturbance-only peak, rad.
    pub pppi_only_rad: f64,
    /// `ppi_only_rad / pppi_only_rad`.
    pub ratio_only: f64,
}

/// The ratios for every (disturbance, feedforward) pair that has both schemes among `results`.
pub fn peak_ratios(results: &[RunResult]) -> Vec<PeakRatio> {
    let mut out = Vec::new();
    for disturbance in [DisturbanceKind::Step, DisturbanceKind::Sine] {
        for feedforward in [false, true] {
            let find = |scheme| {
                results.iter().find(|r| {
                    r.spec
                        == RunSpec {
                            scheme,
                            disturbance,
                            feedforward,
                        }
                })
            };
            if let (Some(a), Some(b)) = (find(Scheme::Ppi), find(Scheme::Pppi)) {
                let (x, y) = (
                    a.metrics.disturbance.peak_disturbance_error_rad,
                    b.metrics.disturbance.peak_disturbance_error_rad,
                );
                let (xo, yo) = (
                    a.metrics.disturbance.disturbance_only_peak_rad,
                    b.metrics.disturbance.disturbance_only_peak_rad,
                );
                out.push(PeakRatio {
                    disturbance,
                    feedforward,
                    ppi_rad: x,
                    pppi_rad: y,
                    ratio: x / y,
                    ppi_only_rad: xo,
                    pppi_only_rad: yo,
                    ratio_only: xo / yo,
                });
            }
        }
    }
    out
}
