//! The three boards of the paper's transputer controller (section V), as [`Node`](crate::node::Node)s:
//!
//! | paper                                              | here                 |
//! |----------------------------------------------------|----------------------|
//! | board 2: encoder decoding + velocity/acceleration  | [`EncoderBoard`]     |
//! | board 1: control law (and the host link)           | [`ControlBoard`]     |
//! | board 3: D/A output                                | [`DacBoard`]         |

mod control;
mod dac;
mod encoder;

pub use control::{ControlBoard, ControlBoardError, JointSetup, Trip, TripCause, TripLimits};
pub use dac::{DacBoard, DacBoardError, DacBoardStats};
pub use encoder::{EncoderBoard, EncoderBoardError, EncoderBoardStats};
