//! The stages of the ring and the workers that step them: the plant, the three boards, what they share,
//! the ring of the four owned by node and lent to the workers, and a worker's loop.
//!
//! - [`shared`]: counters, stop reasons, the abort flag, the lockstep wait (a leaf the others use);
//! - [`board`]: a board with its links, metrics and lifecycle;
//! - [`plant`]: the simulated robot with its links;
//! - [`ring`]: the four stages of a run and their lending to workers;
//! - [`tap`]: each stage's ring of the decisions real time made, for the recorder;
//! - [`worker`]: one pinned thread stepping its stages period after period.

pub mod board;
pub mod plant;
pub mod ring;
pub mod shared;
pub mod tap;
pub mod worker;

#[cfg(test)]
#[path = "../../../channels/tests/support/counting_alloc.rs"]
mod counting_alloc;
#[cfg(test)]
mod no_alloc;
