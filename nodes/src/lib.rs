//! deltaloop-nodes: see the crate description and `../shared/design.md` (copied to `docs/design.md`).
#![deny(missing_docs)]
#![warn(clippy::undocumented_unsafe_blocks)]

pub mod design;
pub mod feedforward;
pub mod regulator;
pub mod svf;
pub mod trajectory;

pub mod boards;
pub mod messages;
pub mod node;
