//! Why a scenario cannot be read, checked or built: [`ScenarioError`].

use std::path::PathBuf;

use deltaloop_nodes::boards::{ControlBoardError, DacBoardError, EncoderBoardError};
use deltaloop_nodes::law::LawError;
use deltaloop_nodes::trajectory::TrajectoryError;
use deltaloop_number::{short, OutOfRange};
use deltaloop_sim::delta::{ParamError, SimError};

use crate::input::InputError;
use crate::runtime::faults::inject::RunInjectionError;

/// Why a scenario cannot be read, checked or built. A wrapper (a file, a joint, a board) prints its own
/// line and gives what it wraps as the source, so the CLI's chain reads `parsing scenario s.toml`, then
/// the TOML's error.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// A value outside its range, named as the user wrote it.
    #[error(transparent)]
    Range(#[from] OutOfRange),
    /// The scenario file (or the robot's parameter file) cannot be read.
    #[error(transparent)]
    Input(#[from] InputError),
    /// The TOML is invalid, has unknown keys or values of the wrong type.
    #[error(transparent)]
    Toml(#[from] toml::de::Error),
    /// The scenario file `path` is refused; the source says why.
    #[error("parsing scenario {}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: Box<ScenarioError>,
    },
    /// An injection outside the run or the counter (`name` is how the user wrote the key).
    #[error("{name}{error}")]
    Injection {
        /// `faults.inject = ` or `--inject `, as [`crate::scenario::text::key_name`] or a flag gives it.
        name: String,
        /// The bad injection (shown in the message, not given as the source).
        error: RunInjectionError,
    },
    /// The run is longer than [`MAX_CYCLES`](super::data::MAX_CYCLES) periods; each key as the user
    /// wrote it (`--cycles ` or `loop.cycles = `).
    #[error(
        "the run is {periods:e} periods ({cycles_name}{cycles}, {duration_name}{} s at {ts_name}{} s): \
         at most {max:e} periods per run",
        short(*duration_s),
        short(*ts_s),
        max = super::data::MAX_CYCLES
    )]
    TooLong {
        /// The run's periods.
        periods: f64,
        /// The cycles' key or flag.
        cycles_name: String,
        /// The cycles given (0: from the duration).
        cycles: u64,
        /// The duration's key or flag.
        duration_name: String,
        /// The duration, s.
        duration_s: f64,
        /// The sampling time's key or flag.
        ts_name: String,
        /// The sampling time, s.
        ts_s: f64,
    },
    /// A trace longer than [`MAX_TRACE_ROWS`](super::data::MAX_TRACE_ROWS) rows.
    #[error(
        "a trace of {periods:e} periods is too long: a trace holds at most {max:e} rows \
         ({mb} MB); shorten the run or drop --trace/--out",
        max = super::data::MAX_TRACE_ROWS,
        mb = super::data::MAX_TRACE_ROWS
            * std::mem::size_of::<crate::runtime::account::trace::TraceRow>()
            / 1_000_000
    )]
    TraceTooLong {
        /// The run's periods.
        periods: f64,
    },
    /// `loop.cycles` and `loop.duration_s` both given in a scenario file.
    #[error(
        "loop.cycles and loop.duration_s are both given: a run's length is one or the other \
         (as --cycles and --duration)"
    )]
    BothLengths,
    /// The robot's parameter set (`what` names its file, and whether it was recorded) is refused.
    #[error("robot parameters {what}")]
    Params {
        /// The file, `s.toml` or `s.toml (as recorded)`.
        what: String,
        /// Why (boxed: the error stays small).
        #[source]
        source: Box<ParamError>,
    },
    /// The plant refuses the parameters.
    #[error("building the DELTA plant")]
    Plant(#[source] Box<SimError>),
    /// The encoder board refuses its values.
    #[error("building the encoder board")]
    Encoder(#[source] Box<EncoderBoardError>),
    /// More than three `[[control.joints]]` entries.
    #[error("control.joints has {0} entries: at most 3 (one per joint)")]
    TooManyJoints(usize),
    /// A joint's law (1-based `joint`) cannot be built.
    #[error("joint {joint}")]
    Joint {
        /// The joint, 1 to 3.
        joint: usize,
        /// Why.
        #[source]
        source: LawError,
    },
    /// A joint's trajectory is refused (shown in the message, not given as the source).
    #[error("trajectory: {0}")]
    Trajectory(TrajectoryError),
    /// Not three joint setups (never: the robot's home pose has three joints).
    #[error("three joints")]
    ThreeJoints,
    /// The control board refuses its values (boxed: the error stays small).
    #[error(transparent)]
    Control(Box<ControlBoardError>),
    /// The D/A board refuses its values (boxed: the error stays small).
    #[error(transparent)]
    Dac(Box<DacBoardError>),
}
