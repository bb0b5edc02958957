//! The stages of the ring and the workers that step them: the plant, the three boards, what they share,
//! the ring of the four owned by node and lent to the workers, and a worker's loop.
//!
//! - [`shared`]: counters, stop reasons, the abort flag, the lockstep wait (a leaf the others use);
//! - [`contract`]: the [`Stage`](contract::Stage) trait, what the runtime asks of every stage (a leaf);
//! - [`board`]: a board with its links, metrics and lifecycle;
//! - [`control`]: the control board's stage, with its trace and live figures;
//! - [`plant`]: the simulated robot with its links;
//! - [`ring`]: the four stages of a run as data, in data-flow order, and their lending to workers;
//! - [`handback`]: what each stage and worker hands back after a run, as plain serializable records;
//! - [`tap`]: each stage's ring of the decisions real time made, for the recorder;
//! - [`stamps`]: each stage's and worker's instants of the last periods, for timelines and breaks (a leaf);
//! - [`worker`]: one pinned thread stepping its stages period after period.

pub mod board;
pub mod contract;
pub mod control;
pub mod handback;
pub mod plant;
pub mod ring;
pub mod shared;
pub mod stamps;
pub mod tap;
pub mod worker;

#[cfg(test)]
#[path = "../../../channels/tests/support/counting_alloc.rs"]
mod counting_alloc;
#[cfg(test)]
mod no_alloc;
