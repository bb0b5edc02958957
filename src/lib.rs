//! deltaloop: the P-P-PI robust independent joint controller of Chiacchio, Pierrot, Sciavicco and
//! Siciliano (1993), run as a partitioned real-time loop on pinned cores against a simulated DELTA robot.
//!
//! The root crate places, times, analyses, reports and parses the command line; what runs inside the loop
//! is in `deltaloop-nodes`, the links in `deltaloop-channels`, the simulated world in `deltaloop-sim`.
#![deny(missing_docs)]
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod analysis;
pub mod bench;
pub mod cli;
pub mod export;
pub mod files;
pub mod input;
pub mod joint;
pub mod network;
pub mod paper;
pub mod plot;
pub mod runtime;
pub mod scenario;
pub mod study;
