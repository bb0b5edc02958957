//! What a run captures and plays back: the record of what real time decided (`--record`), its replay in
//! virtual time (`--replay`), and controller-only runs on recorded encoder counts (`--plant replay:FILE`).
//!
//! - [`record`]: the taps at the stages' boundaries, the file format and its reader;
//! - `replay`: the recorded run again, from its decisions alone;
//! - [`counts_replay`]: recorded counts fed to the boards.

pub mod counts_replay;
pub mod record;
pub(crate) mod replay;
