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
use deltaloop_nodes::number::short;
use deltaloop_nodes::regulator::Limits;
use deltaloop_nodes::svf::SvfDiscretization;
use deltaloop_nodes::trajectory::QuinticCycle;
use deltaloop_number::{seconds_to_ns, Bound, OutOfRange};
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant};
use serde::{Deserialize, Serialize};

use crate::runtime::faults::inject::{Injection, MAX_INJECTIONS};
use crate::runtime::time::wait::{measure_margin_for_ns, Wait, WaitMode};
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
    /// Trip limits and injected faults.
    pub faults: FaultsSection,
}

impl RobotSection {
    /// The robot's parameters: the LIRMM set, or the parameter file (its text if given, else the file).
    ///
    /// # Errors
    /// The file cannot be read, or its text is not a valid parameter set: the message names the file.
    pub fn params(&self) -> Result<DeltaParams> {
        Ok(match (&self.params_text, &self.params_file) {
            (Some(text), p) => DeltaParams::from_toml_str(text).with_context(|| {
                format!(
                    "robot parameters {} (as recorded)",
                    p.as_ref().map_or("?".into(), |p| p.display().to_string())
                )
            })?,
            (None, Some(p)) => {
                // checked (regular file, bounded) here; the parsing is the sim crate's
                let text = crate::input::read_text(
                    p,
                    "--config (robot.params_file)",
                    deltaloop_sim::delta::params::MAX_FILE_BYTES,
                )?;
                DeltaParams::from_toml_str(&text)
                    .with_context(|| format!("robot parameters {}", p.display()))?
            }
            (None, None) => DeltaParams::lirmm(),
        })
    }
}

/// `[faults]`: the control board's trip limits (`docs/faults.md`) and the faults to inject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultsSection {
    /// Whether the control board trips at all (following error, counter jump, stuck counter). The
    /// sampling studies turn it off: they look for where the loop goes unstable, which a trip would hide.
    pub trips: bool,
    /// Following error allowed per unit of reference velocity, s (LinuxCNC's `FERROR` over the top
    /// velocity): the limit is `clamp(ferror_s * |v_ref|, min_ferror_counts, max_ferror_counts)`.
    pub ferror_s: f64,
    /// The following-error limit at standstill, counts (LinuxCNC's `MIN_FERROR`).
    pub min_ferror_counts: f64,
    /// The largest following-error limit, counts.
    pub max_ferror_counts: f64,
    /// The reference speed the limit grows with is held at its peak and decays with this time constant,
    /// s (at least the loop's own, `1/Kp`: the lag outlives the move by that much).
    pub velocity_hold_s: f64,
    /// How long a joint's counter may stand still while its command is saturated before the loop trips,
    /// s.
    pub stuck_s: f64,
    /// The motor's top speed for the counter-jump check, rad/s (default: the drive's current limit's
    /// torque over its viscous friction, the speed no command can hold above).
    pub max_motor_speed_rad_s: Option<f64>,
    /// Faults to inject: `KIND:NODE@PERIOD[:ARG]` (see `docs/faults.md`), each parsed when the file is
    /// read.
    pub inject: Vec<Injection>,
}

/// The default following error per unit of reference velocity, s: 4.5 times the no-feedforward loop's
/// lag `1/Kp` = 22 ms. With these defaults the shipped scenarios reach at most 0.47 of the limit
/// (`docs/faults.md`).
pub const DEFAULT_FERROR_S: f64 = 0.1;
/// The default following-error limit at standstill, counts (0.1 motor revolution).
pub const DEFAULT_MIN_FERROR_COUNTS: f64 = 1000.0;
/// The default time constant of the held reference speed, s (2.2 times the main job's `1/Kp` = 22 ms).
pub const DEFAULT_VELOCITY_HOLD_S: f64 = 0.05;
/// The default largest following-error limit, counts (two motor revolutions, 72 degrees at the joint).
pub const DEFAULT_MAX_FERROR_COUNTS: f64 = 20_000.0;

impl Default for FaultsSection {
    fn default() -> Self {
        FaultsSection {
            trips: true,
            ferror_s: DEFAULT_FERROR_S,
            min_ferror_counts: DEFAULT_MIN_FERROR_COUNTS,
            max_ferror_counts: DEFAULT_MAX_FERROR_COUNTS,
            velocity_hold_s: DEFAULT_VELOCITY_HOLD_S,
            stuck_s: 0.005,
            max_motor_speed_rad_s: None,
            inject: Vec::new(),
        }
    }
}

impl FaultsSection {
    /// Checks the injections against the run: at most [`MAX_INJECTIONS`], each within the run's `cycles`
    /// and the counter's `width_bits` ([`Injection::check_all`]); `name` as [`Scenario::check_sizes`]
    /// takes it.
    ///
    /// # Errors
    /// The first bad one, with its text and the bound.
    pub fn check_injections(
        &self,
        cycles: u64,
        width_bits: u32,
        name: &dyn Fn(&'static str) -> String,
    ) -> Result<()> {
        if self.inject.len() > MAX_INJECTIONS {
            bail!(
                "{}{} injections: at most {MAX_INJECTIONS} per run",
                name("faults.inject"),
                self.inject.len()
            );
        }
        Injection::check_all(&self.inject, cycles, width_bits)
            .map_err(|e| anyhow::anyhow!("{}{e}", name("faults.inject")))
    }
}

/// `[robot]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotSection {
    /// `whole-robot` (alias `whole`) or `sole-arm`.
    pub configuration: Configuration,
    /// A DELTA parameter file overriding the built-in LIRMM set (relative to the scenario file).
    pub params_file: Option<PathBuf>,
    /// The text of that file, when it comes from elsewhere than the file (a record's header): read
    /// instead of the file. Not a scenario key.
    #[serde(skip)]
    pub params_text: Option<String>,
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
    /// Preset name or spec (`plant+encoder+dac/control`), parsed when the file is read.
    pub placement: Placement,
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

impl LoopSection {
    /// The two watchdogs' bounds: `watchdog_periods` >= 1 when given, else `watchdog_ms` within
    /// (0, 60000] ms; `drive_watchdog_ms` within [0, 60000] ms (0: none). `name` turns a key into what the
    /// user wrote (`"--watchdog-ms "` or `"loop.watchdog_ms = "`).
    ///
    /// # Errors
    /// The first value out of its range, named, with the bound.
    pub fn check_watchdogs(&self, name: &dyn Fn(&'static str) -> String) -> Result<()> {
        match self.watchdog_periods {
            Some(p) => OutOfRange::test(
                name("loop.watchdog_periods"),
                p,
                "",
                Bound::AtLeast(1u32.into()),
                "",
            )?,
            None => OutOfRange::test(
                name("loop.watchdog_ms"),
                self.watchdog_ms,
                " ms",
                Bound::AboveUpTo(0.0.into(), 60_000.0.into()),
                " ms",
            )?,
        }
        OutOfRange::test(
            name("loop.drive_watchdog_ms"),
            self.drive_watchdog_ms,
            " ms",
            Bound::Within(0.0.into(), 60_000.0.into()),
            " ms (0: none)",
        )?;
        Ok(())
    }

    /// The hybrid wait's margin, when given, within [0, 1e6] us, whatever the wait (a margin given to a
    /// spinning wait is unused, but a NaN is still bad input). `name` as [`LoopSection::check_watchdogs`].
    ///
    /// # Errors
    /// The margin out of its range, named, with the bound.
    pub fn check_wait_margin(&self, name: &dyn Fn(&'static str) -> String) -> Result<()> {
        if let Some(us) = self.wait_margin_us {
            OutOfRange::test(
                name("loop.wait_margin_us"),
                us,
                " us",
                Bound::Within(0.0.into(), 1e6.into()),
                " us",
            )?;
        }
        Ok(())
    }
}

/// A scenario key as the scenario file writes it, for errors: `"loop.ts_s = "`.
fn key_name(key: &'static str) -> String {
    format!("{key} = ")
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
    /// Which joints move (the others hold their home angle): exactly three flags, one per joint.
    #[serde(deserialize_with = "three_joints")]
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
            faults: FaultsSection::default(),
        }
    }
}

impl Default for RobotSection {
    fn default() -> Self {
        RobotSection {
            configuration: Configuration::WholeRobot,
            params_file: None,
            params_text: None,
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
            placement: Placement::io_control(),
            ts_s: DEFAULT_TS_S,
            cycles: 0,
            duration_s: 2.0,
            link: LinkKind::Rtrb,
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

/// The most periods one run may have (about 14 h at 50 us; a soak of 1e8 periods fits ten times).
pub const MAX_CYCLES: u64 = 1_000_000_000;
/// The most rows a trace may hold (preallocated before the run: 88 bytes a row).
pub const MAX_TRACE_ROWS: usize = 5_000_000;
/// The largest link capacity, frames.
pub const MAX_LINK_CAPACITY: usize = 65_536;
/// The largest synthetic load on one node's step, ns (10 ms: two hundred of the main job's periods).
pub const MAX_LOAD_NS: u64 = 10_000_000;
/// The longest scenario file read, bytes.
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;
/// The most RK4 substeps per period.
pub const MAX_SUBSTEPS: u32 = 1000;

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
    /// The file is not a regular file, cannot be read or is longer than [`MAX_SCENARIO_BYTES`]
    /// ([`crate::input`]), or its TOML is invalid or has unknown keys (the message names them).
    pub fn from_file(path: &Path) -> Result<Scenario> {
        let text = crate::input::read_text(path, "--scenario", MAX_SCENARIO_BYTES)?;
        Scenario::from_toml_str(&text, path.parent().unwrap_or(Path::new(".")))
            .and_then(|s| check_one_length(&text).map(|()| s))
            .with_context(|| format!("parsing scenario {}", path.display()))
    }

    /// Parses a scenario's TOML text; a relative `robot.params_file` is taken from `dir`.
    ///
    /// # Errors
    /// Invalid TOML, unknown keys or values of the wrong type (the message names them).
    pub fn from_toml_str(text: &str, dir: &Path) -> Result<Scenario> {
        let mut s: Scenario = toml::from_str(text)?;
        // The common law's keys sit flattened in [control]; serde fills the ones a file leaves out from
        // `JointLaw::default()` (none), not from the main job's law: merge them over it here.
        s.control.law = s.control.law.over(&ControlSection::default().law);
        if let Some(p) = &s.robot.params_file {
            if p.is_relative() {
                s.robot.params_file = Some(dir.join(p));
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

    /// Checks the run's length and sizes (sampling time, periods, trace rows, link capacity, substeps,
    /// loads, trajectory times) before anything is built. `name` turns a scenario key (`loop.ts_s`) into
    /// what the user wrote before the value: `"loop.ts_s = "` for a file's key, `"--ts "` for the flag
    /// that set it.
    ///
    /// # Errors
    /// The first value out of its bounds, with the value and the bound.
    pub fn check_sizes(&self, trace: bool, name: &dyn Fn(&'static str) -> String) -> Result<()> {
        let t = &self.timing;
        let tr = &self.trajectory;
        let f = &self.faults;
        OutOfRange::test(
            name("loop.ts_s"),
            t.ts_s,
            " s",
            Bound::Within(1e-7.into(), 1.0.into()),
            " s",
        )?;
        if t.cycles == 0 {
            OutOfRange::test(
                name("loop.duration_s"),
                t.duration_s,
                " s",
                Bound::Above(0.0.into()),
                format!(
                    " (or give {})",
                    name("loop.cycles").trim_end_matches([' ', '='])
                ),
            )?;
        }
        let periods = if t.cycles > 0 {
            t.cycles as f64
        } else {
            (t.duration_s / t.ts_s).round()
        };
        if periods > MAX_CYCLES as f64 {
            bail!(
                "the run is {periods:e} periods ({}{}, {}{} s at {}{} s): \
                 at most {MAX_CYCLES:e} periods per run",
                name("loop.cycles"),
                t.cycles,
                name("loop.duration_s"),
                short(t.duration_s),
                name("loop.ts_s"),
                short(t.ts_s)
            );
        }
        if trace && periods > MAX_TRACE_ROWS as f64 {
            bail!(
                "a trace of {periods:e} periods is too long: a trace holds at most {MAX_TRACE_ROWS:e} rows \
                 ({} MB); shorten the run or drop --trace/--out",
                MAX_TRACE_ROWS * std::mem::size_of::<crate::runtime::account::trace::TraceRow>() / 1_000_000
            );
        }
        OutOfRange::test(
            name("loop.link_capacity"),
            t.link_capacity,
            " frames",
            Bound::Within(4u32.into(), MAX_LINK_CAPACITY.into()),
            "",
        )?;
        t.check_watchdogs(name)?;
        t.check_wait_margin(name)?;
        OutOfRange::test(
            name("robot.substeps"),
            self.robot.substeps,
            "",
            Bound::Within(1u32.into(), MAX_SUBSTEPS.into()),
            "",
        )?;
        let l = &self.load_ns;
        for (name, ns) in [
            ("plant", l.plant),
            ("encoder", l.encoder),
            ("control", l.control),
            ("dac", l.dac),
        ] {
            OutOfRange::test(
                format!("load_ns.{name} = "),
                ns,
                " ns",
                Bound::AtMost(MAX_LOAD_NS.into()),
                " ns (10 ms: a node's load)",
            )?;
        }
        for (key, v, lo, hi) in [
            ("trajectory.start_s", tr.start_s, 0.0, 3600.0),
            ("trajectory.move_s", tr.move_s, 1e-4, 3600.0),
            ("trajectory.dwell_s", tr.dwell_s, 0.0, 3600.0),
            ("trajectory.distance_counts", tr.distance_counts, -1e7, 1e7),
            ("faults.ferror_s", f.ferror_s, 0.0, 10.0),
            ("faults.min_ferror_counts", f.min_ferror_counts, 1.0, 1e9),
            ("faults.velocity_hold_s", f.velocity_hold_s, 0.0, 10.0),
            ("faults.stuck_s", f.stuck_s, 1e-4, 10.0),
            (
                "faults.max_ferror_counts",
                f.max_ferror_counts,
                f.min_ferror_counts.max(1.0),
                1e9,
            ),
            (
                "faults.max_motor_speed_rad_s",
                f.max_motor_speed_rad_s.unwrap_or(1.0),
                1e-3,
                1e6,
            ),
        ] {
            OutOfRange::test(name(key), v, "", Bound::Within(lo.into(), hi.into()), "")?;
        }
        f.check_injections(self.cycles(), 32, name)?;
        Ok(())
    }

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
        let counts_per_rad = f64::from(params.encoder.counts_per_rev) / std::f64::consts::TAU;
        let f = &self.faults;
        let max_speed_rad_s = f
            .max_motor_speed_rad_s
            .unwrap_or(drive.max_torque_nm / drive.viscous_nm_s_per_rad);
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
        let control =
            ControlBoard::new(joints, params.encoder.counts_per_rev)?.with_limits(limits)?;
        f.check_injections(self.cycles(), params.encoder.width_bits, &key_name)?;
        let dac = DacBoard::new(params.dac.bits, params.dac.range_v, t.watchdog_periods()?)?;
        let drive_watchdog_ns = t.drive_watchdog_ns()?;
        let l = self.load_ns;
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
            wait: if t.mode == Mode::Realtime {
                t.wait(ts_ns, harden)?
            } else {
                Wait::Spin
            },
            faults: f.inject.clone(),
            replay: None,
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

/// A scenario file gives a run's length as `loop.cycles` or as `loop.duration_s`, not both (as `--cycles`
/// and `--duration` conflict): with both, `cycles` would win and `duration_s` be silently dropped. (Only a
/// file the user wrote is checked: the scenario a record carries is serialized with every key.)
///
/// # Errors
/// Both keys in `text`'s `[loop]`, named.
fn check_one_length(text: &str) -> Result<()> {
    /// The keys given, whatever their values (those are the scenario's to judge).
    #[derive(Deserialize)]
    struct Given {
        #[serde(rename = "loop", default)]
        timing: Option<LoopGiven>,
    }
    #[derive(Deserialize)]
    struct LoopGiven {
        cycles: Option<serde::de::IgnoredAny>,
        duration_s: Option<serde::de::IgnoredAny>,
    }
    let given: Given = toml::from_str(text)?;
    if let Some(LoopGiven {
        cycles: Some(_),
        duration_s: Some(_),
    }) = given.timing
    {
        bail!(
            "loop.cycles and loop.duration_s are both given: a run's length is one or the other \
             (as --cycles and --duration)"
        );
    }
    Ok(())
}

/// `trajectory.moving`: an array of exactly three flags, one per joint. (serde's `[bool; 3]` reads the
/// first three of a longer array and drops the rest; a shorter one it refuses without saying which key.)
fn three_joints<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[bool; 3], D::Error> {
    let flags = Vec::<bool>::deserialize(d)?;
    let n = flags.len();
    flags.try_into().map_err(|_| {
        serde::de::Error::custom(format!(
            "trajectory.moving has {n} entries: it must have exactly 3 (one per joint)"
        ))
    })
}
