//! The builder: a scenario's nodes and loop spec, and the values it derives (the robot's parameters,
//! the watchdogs in periods and ns, the workers' wait).

use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard, JointSetup};
use deltaloop_nodes::design::MotorModel;
use deltaloop_nodes::feedforward::Feedforward;
use deltaloop_nodes::regulator::Limits;
use deltaloop_nodes::trajectory::QuinticCycle;
use deltaloop_number::seconds_to_ns;
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant};

use crate::runtime::time::wait::{
    fifo_fallback_warning, fifo_would_be_throttled, measure_margin_for_ns, Wait, WaitMode,
};
use crate::runtime::{LoopSpec, Mode, Nodes};

use super::data::*;
use super::error::ScenarioError;
use super::text::key_name;

type Result<T> = std::result::Result<T, ScenarioError>;

impl RobotSection {
    /// The robot's parameters: the LIRMM set, or the parameter file (its text if given, else the file).
    ///
    /// # Errors
    /// The file cannot be read, or its text is not a valid parameter set: the message names the file.
    pub fn params(&self) -> Result<DeltaParams> {
        Ok(match (&self.params_text, &self.params_file) {
            (Some(text), p) => {
                DeltaParams::from_toml_str(text).map_err(|source| ScenarioError::Params {
                    what: format!(
                        "{} (as recorded)",
                        p.as_ref().map_or("?".into(), |p| p.display().to_string())
                    ),
                    source: Box::new(source),
                })?
            }
            (None, Some(p)) => {
                // checked (regular file, bounded) here; the parsing is the sim crate's
                let text = crate::input::read_text(
                    p,
                    "--config (robot.params_file)",
                    deltaloop_sim::delta::params::MAX_FILE_BYTES,
                )?;
                DeltaParams::from_toml_str(&text).map_err(|source| ScenarioError::Params {
                    what: p.display().to_string(),
                    source: Box::new(source),
                })?
            }
            (None, None) => DeltaParams::lirmm(),
        })
    }
}

impl LoopSection {
    /// The D/A board's watchdog in periods of `ts_s`: `watchdog_periods` if given, else `watchdog_ms`
    /// rounded up to whole periods (at least 1).
    ///
    /// # Errors
    /// A message naming the key, the value and the bound.
    pub fn watchdog_periods(&self) -> Result<u32> {
        self.check_watchdogs(&key_name)?;
        if let Some(p) = self.watchdog_periods {
            return Ok(p);
        }
        let periods = (self.watchdog_ms * 1e-3 / self.ts_s - 1e-9).ceil().max(1.0);
        Ok(periods.min(f64::from(u32::MAX)) as u32)
    }

    /// The workers' wait, with the hybrid margin given or measured now, about 50 ms of sleeps `period_ns`
    /// apart on a thread scheduled as the workers will be (SCHED_FIFO at `fifo`, if asked:
    /// [`measure_margin_for_ns`]).
    ///
    /// # Errors
    /// A margin that is not finite or outside [0, 1e6] us.
    pub fn wait(&self, period_ns: u64, fifo: Option<i32>) -> Result<Wait> {
        self.check_wait_margin(&key_name)?;
        Ok(match self.wait {
            WaitMode::Spin => Wait::Spin,
            WaitMode::Sleep => Wait::Sleep,
            WaitMode::Hybrid => {
                let margin_ns = match self.wait_margin_us {
                    Some(us) => (us * 1e3).round() as u64,
                    None => measure_margin_for_ns(period_ns, fifo),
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
        self.check_watchdogs(&key_name)?;
        let ms = self.drive_watchdog_ms;
        Ok((ms > 0.0).then(|| ((ms * 1e6).round() as u64).max(1)))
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
    /// Builds the nodes and the loop spec.
    ///
    /// # Errors
    /// Any value out of its bounds, with the value and the bound named.
    pub fn build(&self, trace: bool, harden: Option<i32>) -> Result<Built> {
        self.check_sizes(trace, &key_name)?;
        let t = &self.timing;
        let ts_ns = seconds_to_ns(t.ts_s);
        let params = self.robot.params()?;
        let config = self.robot.configuration;
        let plant = DeltaPlant::new(&params, config, self.robot.substeps)
            .map_err(|e| ScenarioError::Plant(Box::new(e)))?;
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
        .map_err(|e| ScenarioError::Encoder(Box::new(e)))?;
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
                drive.volts_for_torque(params.drive.static_friction_nm)
            } else {
                0.0
            },
        };
        if self.control.joints.len() > 3 {
            return Err(ScenarioError::TooManyJoints(self.control.joints.len()));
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
            let (controller, text) =
                law.build(&model, t.ts_s, limits, ff)
                    .map_err(|source| ScenarioError::Joint {
                        joint: j + 1,
                        source,
                    })?;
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
                    .map_err(ScenarioError::Trajectory)?;
            setups.push(JointSetup {
                controller,
                trajectory,
            });
        }
        let joints: [JointSetup; 3] = setups.try_into().map_err(|_| ScenarioError::ThreeJoints)?;
        let counts_per_rad = f64::from(params.encoder.counts_per_rev) / std::f64::consts::TAU;
        let f = &self.faults;
        let max_speed_rad_s = f.max_motor_speed_rad_s.unwrap_or(drive.top_speed_rad_s());
        let limits = if f.trips {
            deltaloop_nodes::boards::TripLimits {
                ferror_s: f.ferror_s,
                min_ferror_counts: f.min_ferror_counts,
                max_ferror_counts: f.max_ferror_counts,
                max_speed_counts_per_s: max_speed_rad_s * counts_per_rad,
                velocity_hold_s: f.velocity_hold_s,
                stuck_s: f.stuck_s,
            }
        } else {
            deltaloop_nodes::boards::TripLimits::NONE
        };
        let board = |e| ScenarioError::Control(Box::new(e));
        let control = ControlBoard::new(joints, params.encoder.counts_per_rev)
            .map_err(board)?
            .with_limits(limits)
            .map_err(board)?;
        f.check_injections(self.cycles(), params.encoder.width_bits, &key_name)?;
        let dac = DacBoard::new(params.dac.bits, params.dac.range_v, t.watchdog_periods()?)
            .map_err(|e| ScenarioError::Dac(Box::new(e)))?;
        let drive_watchdog_ns = t.drive_watchdog_ns()?;
        let l = self.load_ns;
        let wait = if t.mode == Mode::Realtime {
            t.wait(ts_ns, harden)?
        } else {
            Wait::Spin
        };
        if let Some(p) = harden.filter(|_| t.mode == Mode::Realtime) {
            let (share, period_us) = crate::runtime::host::facts::rt_throttling();
            if let Some(why) = fifo_would_be_throttled(&wait, ts_ns, share, period_us) {
                warnings.push(fifo_fallback_warning(p, &why));
            }
        }
        let spec = LoopSpec {
            placement: t.placement.clone(),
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
            drive_watchdog_ns,
            wait,
            faults: f.inject.clone(),
            replay: None,
            scripted_clock: None,
            keep_period_work: false,
            isolation: t.isolation,
            process_link: t.process_link,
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
