//! The simulated LIRMM DELTA robot of section V of the paper: a traveling plate tied to the base by three
//! kinematic chains, each driven through a 1:10 gear by a current-controlled brushless motor with a
//! 10 000 counts/rev encoder.
//!
//! * [`params`]: the parameter set (`data/delta-lirmm.toml`, embedded; user files override).
//! * [`kinematics`]: closed-form inverse kinematics, forward kinematics, Jacobian, velocity-product term;
//!   [`closure_lanes`]: the loop closure of the three chains in lanes; [`lanes`]: the lanes ([`lanes::L4`]);
//!   [`trig`]: sine and cosine.
//! * [`dynamics`]: the reduced rigid-body model `B(q) q'' + n(q, q') = tau` (eq. 1), sole arm or whole robot.
//! * [`plant`]: [`DeltaPlant`], the sampled plant: D/A codes or volts in, encoder counts out, RK4 between.
//! * [`interval`]: a sampling interval and a D/A latch inside it.
//! * [`schedule`]: the integration pieces of a sampling interval with its D/A latches, and integrate-ahead.
//!
//! See `docs/delta-robot.md` for the model, its units and how to check it against another simulator.

pub mod closure_lanes;
pub mod dynamics;
pub mod interval;
pub mod kinematics;
pub mod lanes;
pub mod params;
pub mod plant;
pub mod schedule;
pub mod trig;

pub use dynamics::{Configuration, Model, UnknownConfiguration};
pub use interval::{Interval, Latch};
pub use kinematics::{KinError, Kinematics};
pub use params::{DeltaParams, ParamError};
pub use plant::{
    Checkpoint, DeltaPlant, PlantFault, SimError, DEFAULT_SUBSTEPS, SHORT_PIECE_DIVISOR,
};
pub use schedule::IntegrateAhead;

#[cfg(test)]
mod tests;
