//! deltaloop-sim: the simulated world (`docs/design.md`).
//!
//! - [`joint_drive`], [`disturbance`]: the voltage-controlled AXEM MD 15 HS drive of section IV;
//! - [`delta`]: the LIRMM DELTA robot of section V (kinematics, reduced dynamics, drives, parameters);
//! - [`encoder`], [`dac`], [`friction`]: the devices and the stick/slip friction;
//! - [`drive_watchdog`]: the amplifier's own watchdog (output disabled when no D/A value comes);
//! - [`integrate`]: the deterministic fixed-step RK4.
//!
//! Nothing here knows about threads or links.
#![deny(missing_docs)]
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod dac;
pub mod delta;
pub mod disturbance;
pub mod drive_watchdog;
pub mod encoder;
pub mod friction;
pub mod integrate;
pub mod joint_drive;
