//! deltaloop-nodes: what runs inside the loop (`docs/design.md`).
//!
//! - [`design`]: the P-PI and P-P-PI design formulas of the paper (eqs. 9-20) and a PID baseline;
//! - [`regulator`]: the discrete-time controllers, one [`regulator::PiCore`] (saturation, anti-windup,
//!   health) under the three laws; [`signals`]: the reference and measurement they read;
//! - [`law`]: one joint's control law as data, built into a controller;
//! - [`svf`]: the state-variable filter of Fig. 4 that reconstructs velocity and acceleration;
//! - [`feedforward`], [`trajectory`]: the inversion of the closed loops, and the quintic references;
//! - [`node`], [`messages`], [`boards`]: the three boards of section V as plain values with a step function.
//!
//! Nothing here spawns threads, reads clocks or allocates per step (`tests/no_alloc.rs` counts the
//! allocations of the boards over every path of their steps).
#![deny(missing_docs)]
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod design;
pub mod feedforward;
pub mod law;
pub mod regulator;
pub mod signals;
pub mod svf;
pub mod trajectory;

pub mod boards;
pub mod messages;
pub mod node;
