//! The record file's format: its constants, the header that rebuilds the run, and the trailer that
//! closes it (see the [module's docs](super)).

use serde::{Deserialize, Serialize};

use crate::runtime::stage::tap::SOURCES;

/// The first bytes of a record file.
pub const MAGIC: &[u8; 8] = b"DLRECORD";
/// The record format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The largest header accepted, bytes.
pub const MAX_HEADER_BYTES: u32 = 1 << 20;
/// The largest block (and trailer) accepted, bytes.
pub const MAX_BLOCK_BYTES: u64 = 1 << 24;
/// The most events a reader keeps decoded ahead of the replay, all sources together.
pub const MAX_BUFFERED_EVENTS: usize = 1 << 22;
/// The source byte that marks the trailer.
pub(super) const TRAILER: u8 = 0xFF;

/// What the record was made with; enough to rebuild the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// The deltaloop version that wrote it.
    pub deltaloop: String,
    /// The effective scenario (the file with the flags applied), TOML.
    pub scenario_toml: String,
    /// The `run` flags as given.
    pub argv: Vec<String>,
    /// Sampling period, ns.
    pub ts_ns: u64,
    /// Periods asked for.
    pub cycles: u64,
    /// chained or pipelined.
    pub policy: String,
    /// The placement's spec.
    pub placement: String,
    /// lockstep or realtime.
    pub mode: String,
    /// The text of the robot parameter file (`robot.params_file`), if the scenario has one: the replay
    /// reads it from here, so that it needs nothing but the record.
    #[serde(default)]
    pub robot_toml: Option<String>,
}

/// What the recorded run reported, to check a replay against (floats as bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Outcome {
    /// Peak tracking error per joint, counts (f64 bits).
    pub max_abs_error_counts: [u64; 3],
    /// Final joint angles, rad (f64 bits).
    pub final_joint_angles: [u64; 3],
    /// The D/A codes held at the end.
    pub final_dac_codes: [i32; 3],
    /// Periods the plant reached.
    pub periods: u64,
    /// The D/A board's watchdog trips.
    pub watchdog_trips: u64,
}

/// The end of a record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Trailer {
    /// Events written per source (plant, encoder, control, dac).
    pub events: [u64; SOURCES],
    /// Events lost to a full ring (non-zero: the record is incomplete).
    pub lost: u64,
    /// Bytes of encoded events (before compression).
    pub raw_bytes: u64,
    /// CRC-32 of the block bytes.
    pub crc32: u32,
    /// CRC-32 of the header's bytes: a header that is not the one the events were recorded with (another
    /// scenario) is refused.
    pub header_crc32: u32,
    /// What the recorded run reported.
    pub outcome: Outcome,
}
