//! deltaloop-sim: see the crate description and `../shared/design.md` (copied to `docs/design.md`).
#![deny(missing_docs)]
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod dac;
pub mod delta;
pub mod disturbance;
pub mod encoder;
pub mod friction;
pub mod integrate;
pub mod joint_drive;
