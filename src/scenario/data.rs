//! A scenario as data: its sections, their defaults and the bounds the checks hold them to.

use std::path::PathBuf;

use deltaloop_channels::{LinkKind, ProcessLinkKind};
use deltaloop_nodes::design::Scheme;
use deltaloop_nodes::law::JointLaw;
use deltaloop_nodes::svf::SvfDiscretization;
use deltaloop_sim::delta::Configuration;
use serde::{Deserialize, Serialize};

use crate::runtime::faults::inject::Injection;
use crate::runtime::time::wait::WaitMode;
use crate::runtime::{Isolation, Mode, Overrun, Placement, Policy};

use super::text::three_joints;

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
    /// `rtrb`, `mpsc`, `crossbeam`, `arrayqueue` or `memfd`.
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
    /// `thread` (every worker a thread of one process, the default) or `process` (every worker a process
    /// of its own). Not written when it is the default, so scenarios and records stay as they were.
    #[serde(skip_serializing_if = "is_default")]
    pub isolation: Isolation,
    /// The links between worker processes: `memfd` (with `isolation = "process"` only).
    #[serde(skip_serializing_if = "is_default")]
    pub process_link: ProcessLinkKind,
    /// The bound on every wait for a worker on another host (`%host=ADDR:PORT`): the connection, the
    /// handshake, each message of the control channel during the run, s (none: 5 s). Not written when
    /// not given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peer_timeout_s: Option<f64>,
}

/// Whether `v` is its type's default (a key left out of what is written).
fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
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
            isolation: Isolation::Thread,
            process_link: ProcessLinkKind::Memfd,
            peer_timeout_s: None,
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
/// The most rows a trace may hold (preallocated before the run: 88 bytes a row): the trace's own cap,
/// [`crate::runtime::account::trace::MAX_ROWS`], checked here before the run instead of truncating in it.
pub const MAX_TRACE_ROWS: usize = crate::runtime::account::trace::MAX_ROWS;
/// The largest link capacity, frames.
pub const MAX_LINK_CAPACITY: usize = 65_536;
/// The largest synthetic load on one node's step, ns (10 ms: two hundred of the main job's periods).
pub const MAX_LOAD_NS: u64 = 10_000_000;
/// The longest scenario file read, bytes.
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;
/// The most RK4 substeps per period.
pub const MAX_SUBSTEPS: u32 = 1000;

impl Scenario {
    /// The number of periods the scenario runs.
    pub fn cycles(&self) -> u64 {
        if self.timing.cycles > 0 {
            self.timing.cycles
        } else {
            (self.timing.duration_s / self.timing.ts_s).round().max(1.0) as u64
        }
    }
}
