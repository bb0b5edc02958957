//! Scenarios: what `deltaloop run` runs, as data (TOML), and the builder that turns one into nodes and a
//! [`LoopSpec`]. Every key has a default (the main job: section V of the paper on the whole robot), so a
//! scenario file only states what it changes. Unknown keys are errors.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use deltaloop_channels::LinkKind;
use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard, JointSetup};
use deltaloop_nodes::design::{MotorModel, Scheme};
use deltaloop_nodes::feedforward::Feedforward;
use deltaloop_nodes::law::JointLaw;
use deltaloop_nodes::regulator::Limits;
use deltaloop_nodes::svf::SvfDiscretization;
use deltaloop_nodes::trajectory::QuinticCycle;
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant};
use serde::{Deserialize, Serialize};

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
    /// `whole-robot` (alias `whole`) or `sole-arm`.
    #[serde(with = "configuration_text")]
    pub configuration: Configuration,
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
    /// `rtrb`, `mpsc`, `crossbeam` or `arrayqueue`.
    pub link: LinkKind,
    /// Capacity of each link, frames.
    pub link_capacity: usize,
    /// Periods without a fresh command before the D/A board zeroes its outputs.
    pub watchdog_periods: u32,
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
    pub svf_method: SvfDiscretization,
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
            configuration: Configuration::WholeRobot,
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
            link: LinkKind::Rtrb,
            link_capacity: 64,
            watchdog_periods: 10,
        }
    }
}

impl Default for ControlSection {
    fn default() -> Self {
        ControlSection {
            law: JointLaw {
                scheme: Some(Scheme::Pppi),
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
            svf_method: SvfDiscretization::Zoh,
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
        let config = self.robot.configuration;
        let plant = DeltaPlant::new(&params, config, self.robot.substeps)
            .context("building the DELTA plant")?;
        let method = self.control.svf_method;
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
            warnings.extend(svf.warning().map(|w| w.to_string()));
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
            let (controller, text) = law
                .build(&model, t.ts_s, limits, ff)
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
        let dac = DacBoard::new(params.dac.bits, params.dac.range_v, t.watchdog_periods)?;
        let placement = Placement::parse(&t.placement)?;
        let l = self.load_ns;
        let spec = LoopSpec {
            placement,
            mode: t.mode,
            policy: t.policy,
            overrun: t.overrun,
            ts_ns,
            cycles: self.cycles(),
            link: t.link,
            link_capacity: t.link_capacity,
            load_ns: [l.plant, l.encoder, l.control, l.dac],
            trace,
            harden,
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

/// `robot.configuration` as text: `whole-robot` (alias `whole`) or `sole-arm`. (The enum is
/// `deltaloop_sim`'s; it has no serde derive of its own.)
mod configuration_text {
    use deltaloop_sim::delta::Configuration;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(c: &Configuration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(match c {
            Configuration::WholeRobot => "whole-robot",
            Configuration::SoleArm => "sole-arm",
        })
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Configuration, D::Error> {
        let text = String::deserialize(d)?;
        match text.as_str() {
            "whole-robot" | "whole" => Ok(Configuration::WholeRobot),
            "sole-arm" => Ok(Configuration::SoleArm),
            other => Err(serde::de::Error::custom(format!(
                "robot.configuration = '{other}' is not one of: whole-robot sole-arm"
            ))),
        }
    }
}
