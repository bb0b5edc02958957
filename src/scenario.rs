//! Scenarios: what `deltaloop run` runs, as data (TOML), and the builder that turns one into nodes and a
//! [`LoopSpec`]. Every key has a default (the main job: section V of the paper on the whole robot), so a
//! scenario file only states what it changes. Unknown keys are errors.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use deltaloop_channels::LinkKind;
use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard, JointSetup};
use deltaloop_nodes::design::{
    design_pid, design_ppi, design_pppi, DesignSpec, MotorModel, PpiGains, PppiGains,
};
use deltaloop_nodes::regulator::{
    Feedforward, JointController, Limits, PidController, PpiController, PppiController,
};
use deltaloop_nodes::svf::SvfDiscretization;
use deltaloop_nodes::trajectory::QuinticCycle;
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant};
use serde::{Deserialize, Serialize};

use crate::runtime::wait::{measure_margin_ns, Wait, WaitMode};
use crate::runtime::{LoopSpec, Mode, Nodes, Overrun, Placement, Policy};

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A short name for reports.
    pub name: String,
    /// The robot.
    pub robot: RobotSection,
    /// Timing and placement of the loop.
    #[serde(rename = "loop")]
    pub timing: LoopSection,
    /// The control law of the joints.
    pub control: ControlSection,
    /// The reference moves.
    pub trajectory: TrajectorySection,
    /// Synthetic load per node, ns per step.
    pub load_ns: LoadSection,
}

/// `[robot]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSection {
    /// `whole-robot` or `sole-arm`.
    pub configuration: String,
    /// A DELTA parameter file overriding the built-in LIRMM set (relative to the scenario file).
    pub params_file: Option<PathBuf>,
    /// RK4 substeps per sampling period.
    pub substeps: u32,
}

/// `[loop]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopSection {
    /// `lockstep` or `realtime`.
    pub mode: Mode,
    /// `chained` or `pipelined`.
    pub policy: Policy,
    /// After a stall: `catch-up` (run every late period) or `skip` (go to the current period).
    pub overrun: Overrun,
    /// Preset name or spec (`plant+encoder+dac/control`).
    pub placement: String,
    /// Sampling period, s.
    pub ts_s: f64,
    /// Periods to run; 0 means `duration_s / ts_s`.
    pub cycles: u64,
    /// Run length, s of loop time, used when `cycles` is 0.
    pub duration_s: f64,
    /// `rtrb`, `mpsc` or `crossbeam`.
    pub link: String,
    /// Capacity of each link, frames.
    pub link_capacity: usize,
    /// Time without a fresh command before the D/A board (the controller-side watchdog) zeroes its
    /// outputs, ms; turned into whole periods of `ts_s`, rounded up (at least 1).
    pub watchdog_ms: f64,
    /// The same as a count of periods (the older form; when given, it replaces `watchdog_ms`).
    pub watchdog_periods: Option<u32>,
    /// Time without a new D/A value before the simulated drive disables its output, ms (0: no drive
    /// watchdog).
    pub drive_watchdog_ms: f64,
    /// How released workers wait for their releases: `spin`, `sleep` or `hybrid`.
    pub wait: WaitMode,
    /// The hybrid wait's margin, us (none: measured at the start of the run, the p99 wake-up latency of
    /// 100 absolute sleeps plus 5 us).
    pub wait_margin_us: Option<f64>,
}

impl LoopSection {
    /// The D/A board's watchdog in periods of `ts_s`: `watchdog_periods` if given, else `watchdog_ms`
    /// rounded up to whole periods (at least 1).
    ///
    /// # Errors
    /// A message naming the key, the value and the bound.
    pub fn watchdog_periods(&self) -> Result<u32> {
        if let Some(p) = self.watchdog_periods {
            if p == 0 {
                bail!("loop.watchdog_periods = 0 is out of range: it must be >= 1");
            }
            return Ok(p);
        }
        if !(self.watchdog_ms.is_finite() && self.watchdog_ms > 0.0 && self.watchdog_ms <= 60_000.0)
        {
            bail!(
                "loop.watchdog_ms = {} is out of range: it must be within (0, 60000] ms",
                self.watchdog_ms
            );
        }
        let periods = (self.watchdog_ms * 1e-3 / self.ts_s - 1e-9).ceil().max(1.0);
        Ok(periods.min(f64::from(u32::MAX)) as u32)
    }

    /// The wait of the released workers, with the hybrid margin given or measured now (100 sleeps of
    /// 0.5 ms: 50 ms).
    ///
    /// # Errors
    /// A margin that is not finite or outside [0, 1e6] us.
    pub fn wait(&self) -> Result<Wait> {
        Ok(match self.wait {
            WaitMode::Spin => Wait::Spin,
            WaitMode::Sleep => Wait::Sleep,
            WaitMode::Hybrid => {
                let margin_ns = match self.wait_margin_us {
                    Some(us) => {
                        if !(us.is_finite() && (0.0..=1e6).contains(&us)) {
                            bail!("loop.wait_margin_us = {us} is out of range: it must be within [0, 1e6] us");
                        }
                        (us * 1e3).round() as u64
                    }
                    None => measure_margin_ns(100, 500_000, 0.99),
                };
                Wait::Hybrid { margin_ns }
            }
        })
    }

    /// The drive watchdog's timeout, ns (`None` when `drive_watchdog_ms` is 0).
    ///
    /// # Errors
    /// A message naming the key, the value and the bound.
    pub fn drive_watchdog_ns(&self) -> Result<Option<u64>> {
        let ms = self.drive_watchdog_ms;
        if !(ms.is_finite() && (0.0..=60_000.0).contains(&ms)) {
            bail!("loop.drive_watchdog_ms = {ms} is out of range: it must be within [0, 60000] ms (0: none)");
        }
        Ok((ms > 0.0).then(|| ((ms * 1e6).round() as u64).max(1)))
    }
}

/// One joint's control law: the scheme, and either the design spec or explicit gains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct JointLaw {
    /// `pppi`, `ppi` or `pid`.
    pub scheme: Option<String>,
    /// Natural frequency, rad/s.
    pub wn_rad_s: Option<f64>,
    /// Damping ratio.
    pub zeta: Option<f64>,
    /// Disturbance rejection factor (P-P-PI).
    pub xr: Option<f64>,
    /// Acceleration PI time constant TA, s (P-P-PI; default Tm).
    pub ta_s: Option<f64>,
    /// Explicit gains instead of the design: Kp (1/s).
    pub kp: Option<f64>,
    /// Explicit Kv.
    pub kv: Option<f64>,
    /// Explicit KA (P-P-PI).
    pub ka: Option<f64>,
    /// Explicit Tv, s (P-PI).
    pub tv_s: Option<f64>,
}

/// `[control]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSection {
    /// The law of every joint unless overridden in `joints`.
    #[serde(flatten)]
    pub law: JointLaw,
    /// Per-joint overrides (up to 3 tables), each merged over the common law.
    pub joints: Vec<JointLaw>,
    /// Velocity (and acceleration) feedforward, inverting the closed loop (8) or (14).
    pub feedforward_velocity: bool,
    /// Acceleration feedforward.
    pub feedforward_acceleration: bool,
    /// Static-friction feedforward (the paper's 0.05 N m, turned into volts by the drive's torque per volt).
    pub feedforward_friction: bool,
    /// State-variable filter natural frequency, rad/s.
    pub svf_wn_rad_s: f64,
    /// State-variable filter damping.
    pub svf_zeta: f64,
    /// `zoh`, `tustin` or `euler`.
    pub svf_method: String,
}

/// `[trajectory]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectorySection {
    /// Length of each move on the motor side, encoder counts (paper: 5000 = 0.1 pi rad at the joint).
    pub distance_counts: f64,
    /// Duration of each move, s (paper: 0.075).
    pub move_s: f64,
    /// Rest between moves, s.
    pub dwell_s: f64,
    /// First move starts at, s.
    pub start_s: f64,
    /// Which joints move (the others hold their home angle).
    pub moving: [bool; 3],
}

/// `[load_ns]`: synthetic compute load added to each node's step, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct LoadSection {
    /// Plant.
    pub plant: u64,
    /// Encoder board.
    pub encoder: u64,
    /// Control board.
    pub control: u64,
    /// D/A board.
    pub dac: u64,
}

/// The paper's section V sampling time for XR = 18 was 0.16 ms; the main job runs much faster. This is the
/// default sampling period, s (see README for how it was chosen on this machine).
pub const DEFAULT_TS_S: f64 = 50e-6;

/// The D/A board's watchdog by default, ms: longer than the longest gaps a shared host gives (5.5 ms measured,
/// `docs/runtime.md`), short against the mechanics (the arm's motor time constant is tens of ms).
pub const DEFAULT_WATCHDOG_MS: f64 = 20.0;

/// The drive's watchdog by default, ms: after the controller-side one, so that a living controller always
/// zeroes first and the drive's acts only when the D/A board's own worker stalls.
pub const DEFAULT_DRIVE_WATCHDOG_MS: f64 = 100.0;

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "delta-pppi".into(),
            robot: RobotSection::default(),
            timing: LoopSection::default(),
            control: ControlSection::default(),
            trajectory: TrajectorySection::default(),
            load_ns: LoadSection::default(),
        }
    }
}

impl Default for RobotSection {
    fn default() -> Self {
        RobotSection {
            configuration: "whole-robot".into(),
            params_file: None,
            substeps: 1,
        }
    }
}

impl Default for LoopSection {
    fn default() -> Self {
        LoopSection {
            mode: Mode::Realtime,
            policy: Policy::Chained,
            overrun: Overrun::CatchUp,
            placement: "io-control".into(),
            ts_s: DEFAULT_TS_S,
            cycles: 0,
            duration_s: 2.0,
            link: "rtrb".into(),
            link_capacity: 64,
            watchdog_ms: DEFAULT_WATCHDOG_MS,
            watchdog_periods: None,
            drive_watchdog_ms: DEFAULT_DRIVE_WATCHDOG_MS,
            wait: WaitMode::Spin,
            wait_margin_us: None,
        }
    }
}

impl Default for ControlSection {
    fn default() -> Self {
        ControlSection {
            law: JointLaw {
                scheme: Some("pppi".into()),
                wn_rad_s: Some(62.8),
                zeta: Some(0.7),
                xr: Some(18.0),
                ..JointLaw::default()
            },
            joints: Vec::new(),
            feedforward_velocity: true,
            feedforward_acceleration: true,
            feedforward_friction: true,
            svf_wn_rad_s: 200.0 * std::f64::consts::PI,
            svf_zeta: 0.5,
            svf_method: "zoh".into(),
        }
    }
}

impl Default for TrajectorySection {
    fn default() -> Self {
        TrajectorySection {
            distance_counts: 5000.0,
            move_s: 0.075,
            dwell_s: 0.125,
            start_s: 0.01,
            moving: [true; 3],
        }
    }
}

impl JointLaw {
    fn over(&self, base: &JointLaw) -> JointLaw {
        JointLaw {
            scheme: self.scheme.clone().or_else(|| base.scheme.clone()),
            wn_rad_s: self.wn_rad_s.or(base.wn_rad_s),
            zeta: self.zeta.or(base.zeta),
            xr: self.xr.or(base.xr),
            ta_s: self.ta_s.or(base.ta_s),
            kp: self.kp.or(base.kp),
            kv: self.kv.or(base.kv),
            ka: self.ka.or(base.ka),
            tv_s: self.tv_s.or(base.tv_s),
        }
    }
}

/// What the builder made of a scenario.
pub struct Built {
    /// The nodes.
    pub nodes: Nodes,
    /// How to run them.
    pub spec: LoopSpec,
    /// One line per joint describing its law and gains.
    pub laws: Vec<String>,
    /// Warnings (e.g. the filter sampled too slowly).
    pub warnings: Vec<String>,
}

impl Scenario {
    /// Reads a scenario file.
    ///
    /// # Errors
    /// The file cannot be read, or its TOML is invalid or has unknown keys (the message names them).
    pub fn from_file(path: &Path) -> Result<Scenario> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading scenario {}", path.display()))?;
        let mut s: Scenario = toml::from_str(&text)
            .with_context(|| format!("parsing scenario {}", path.display()))?;
        // The common law's keys sit flattened in [control]; serde fills the ones a file leaves out from
        // `JointLaw::default()` (none), not from the main job's law: merge them over it here.
        s.control.law = s.control.law.over(&ControlSection::default().law);
        if let Some(p) = &s.robot.params_file {
            if p.is_relative() {
                s.robot.params_file = Some(path.parent().unwrap_or(Path::new(".")).join(p));
            }
        }
        Ok(s)
    }

    /// The number of periods the scenario runs.
    pub fn cycles(&self) -> u64 {
        if self.timing.cycles > 0 {
            self.timing.cycles
        } else {
            (self.timing.duration_s / self.timing.ts_s).round().max(1.0) as u64
        }
    }

    /// Builds the nodes and the loop spec.
    ///
    /// # Errors
    /// Any value out of its bounds, with the value and the bound named.
    pub fn build(&self, trace: bool, harden: Option<i32>) -> Result<Built> {
        let t = &self.timing;
        if !(t.ts_s.is_finite() && t.ts_s >= 1e-7 && t.ts_s <= 1.0) {
            bail!(
                "loop.ts_s = {} s is out of range: it must be within [1e-7, 1] s",
                t.ts_s
            );
        }
        if t.cycles == 0 && !(t.duration_s.is_finite() && t.duration_s > 0.0) {
            bail!(
                "loop.duration_s = {} s is out of range: it must be > 0 (or give loop.cycles)",
                t.duration_s
            );
        }
        let ts_ns = (t.ts_s * 1e9).round() as u64;
        let params = match &self.robot.params_file {
            Some(p) => DeltaParams::from_file(p)
                .with_context(|| format!("robot parameters {}", p.display()))?,
            None => DeltaParams::lirmm(),
        };
        let config = match self.robot.configuration.as_str() {
            "whole-robot" | "whole" => Configuration::WholeRobot,
            "sole-arm" => Configuration::SoleArm,
            other => bail!("robot.configuration = '{other}' is not one of: whole-robot sole-arm"),
        };
        let plant = DeltaPlant::new(&params, config, self.robot.substeps)
            .context("building the DELTA plant")?;
        let method = match self.control.svf_method.as_str() {
            "zoh" => SvfDiscretization::Zoh,
            "tustin" => SvfDiscretization::Tustin,
            "euler" => SvfDiscretization::ForwardEuler,
            other => bail!("control.svf_method = '{other}' is not one of: zoh tustin euler"),
        };
        let mut warnings = Vec::new();
        let encoder = EncoderBoard::new(
            params.encoder.counts_per_rev,
            params.encoder.width_bits,
            self.control.svf_wn_rad_s,
            self.control.svf_zeta,
            t.ts_s,
            method,
        )
        .context("building the encoder board")?;
        if let Ok(svf) = deltaloop_nodes::svf::Svf::new(
            self.control.svf_wn_rad_s,
            self.control.svf_zeta,
            t.ts_s,
            method,
        ) {
            warnings.extend(svf.warning());
        }
        let drive = params.derived_drive();
        let model = MotorModel {
            km: params.drive.identified_km,
            tm_s: params.drive.identified_tm_s,
        };
        let limits = Limits::symmetric(params.dac.range_v);
        let ff = Feedforward {
            velocity: self.control.feedforward_velocity,
            acceleration: self.control.feedforward_acceleration,
            static_friction: if self.control.feedforward_friction {
                params.drive.static_friction_nm / drive.torque_per_volt_nm_per_v
            } else {
                0.0
            },
        };
        if self.control.joints.len() > 3 {
            bail!(
                "control.joints has {} entries: at most 3 (one per joint)",
                self.control.joints.len()
            );
        }
        let home = plant.motor_angles();
        let rad_per_count = std::f64::consts::TAU / f64::from(params.encoder.counts_per_rev);
        let tr = &self.trajectory;
        let mut laws = Vec::new();
        let mut setups = Vec::with_capacity(3);
        for (j, &home_j) in home.iter().enumerate() {
            let law = self
                .control
                .joints
                .get(j)
                .map_or_else(|| self.control.law.clone(), |o| o.over(&self.control.law));
            let (controller, text) = build_law(&law, &model, t.ts_s, limits, ff)
                .with_context(|| format!("joint {}", j + 1))?;
            laws.push(format!("joint {}: {text}", j + 1));
            // The sole arm has one motor: joints 2 and 3 are absent and hold their home counts.
            let moving = tr.moving[j] && (config == Configuration::WholeRobot || j == 0);
            let dist = if moving {
                tr.distance_counts * rad_per_count
            } else {
                0.0
            };
            let trajectory =
                QuinticCycle::new(home_j, home_j + dist, tr.start_s, tr.move_s, tr.dwell_s)
                    .map_err(|e| anyhow::anyhow!("trajectory: {e}"))?;
            setups.push(JointSetup {
                controller,
                trajectory,
            });
        }
        let joints: [JointSetup; 3] = setups
            .try_into()
            .map_err(|_| anyhow::anyhow!("three joints"))?;
        let control = ControlBoard::new(joints, params.encoder.counts_per_rev)?;
        let dac = DacBoard::new(params.dac.bits, params.dac.range_v, t.watchdog_periods()?)?;
        let drive_watchdog_ns = t.drive_watchdog_ns()?;
        let placement = Placement::parse(&t.placement)?;
        let link: LinkKind = t
            .link
            .parse()
            .map_err(|e| anyhow::anyhow!("loop.link: {e}"))?;
        let l = self.load_ns;
        let spec = LoopSpec {
            placement,
            mode: t.mode,
            policy: t.policy,
            overrun: t.overrun,
            ts_ns,
            cycles: self.cycles(),
            link,
            link_capacity: t.link_capacity,
            load_ns: [l.plant, l.encoder, l.control, l.dac],
            trace,
            harden,
            drive_watchdog_ns,
            wait: if t.mode == Mode::Realtime {
                t.wait()?
            } else {
                Wait::Spin
            },
        };
        Ok(Built {
            nodes: Nodes {
                plant,
                encoder,
                control,
                dac,
            },
            spec,
            laws,
            warnings,
        })
    }
}

fn need(v: Option<f64>, name: &str, scheme: &str) -> Result<f64> {
    v.ok_or_else(|| anyhow::anyhow!("scheme {scheme} needs {name}"))
}

/// Builds one joint's controller from its law: explicit gains if `kp` is given, else the design formulas.
fn build_law(
    law: &JointLaw,
    model: &MotorModel,
    ts_s: f64,
    limits: Limits,
    ff: Feedforward,
) -> Result<(JointController, String)> {
    let scheme = law.scheme.as_deref().unwrap_or("pppi");
    let spec = || -> Result<DesignSpec> {
        Ok(DesignSpec {
            wn_rad_s: need(law.wn_rad_s, "wn_rad_s", scheme)?,
            zeta: need(law.zeta, "zeta", scheme)?,
        })
    };
    Ok(match scheme {
        "pppi" => {
            let gains = match law.kp {
                Some(kp) => PppiGains {
                    kp,
                    kv: need(law.kv, "kv", scheme)?,
                    ka: need(law.ka, "ka", scheme)?,
                    ta_s: law.ta_s.unwrap_or(model.tm_s),
                },
                None => design_pppi(model, &spec()?, need(law.xr, "xr", scheme)?, law.ta_s)?.gains,
            };
            let text = format!(
                "P-P-PI Kp {:.3} Kv {:.3} KA {:.5} TA {:.4} s (XR {:.2})",
                gains.kp,
                gains.kv,
                gains.ka,
                gains.ta_s,
                gains.xr()
            );
            (
                JointController::Pppi(PppiController::new(gains, model.km, ts_s, limits, ff)?),
                text,
            )
        }
        "ppi" => {
            let gains = match law.kp {
                Some(kp) => PpiGains {
                    kp,
                    kv: need(law.kv, "kv", scheme)?,
                    tv_s: law.tv_s.unwrap_or(model.tm_s),
                },
                None => design_ppi(model, &spec()?)?.gains,
            };
            let text = format!(
                "P-PI Kp {:.3} Kv {:.5} Tv {:.4} s (XR {:.2})",
                gains.kp,
                gains.kv,
                gains.tv_s,
                gains.xr()
            );
            (
                JointController::Ppi(PpiController::new(gains, model.km, ts_s, limits, ff)?),
                text,
            )
        }
        "pid" => {
            let gains = design_pid(model, &spec()?, None)?;
            let text = format!(
                "PID kp {:.4} ki {:.4} kd {:.6}",
                gains.kp, gains.ki, gains.kd
            );
            (
                JointController::Pid(PidController::new(gains, ts_s, limits, ff, model)?),
                text,
            )
        }
        other => bail!("scheme '{other}' is not one of: pppi ppi pid"),
    })
}
