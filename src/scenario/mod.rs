//! Scenarios: what `deltaloop run` runs, as data (TOML), and the builder that turns one into nodes and a
//! [`LoopSpec`](crate::runtime::LoopSpec). Every key has a default (the main job: section V of the paper
//! on the whole robot), so a scenario file only states what it changes. Unknown keys are errors.
//!
//! By job, each file using only those above it in this list: [`build`] (the nodes and the loop spec),
//! [`read`] (a scenario file), [`checks`] (every bound, before anything is built), [`error`]
//! ([`ScenarioError`], why a scenario is refused), [`data`] (the sections, their defaults and bounds),
//! [`text`] (how errors name a key; the three joints' flags).

pub mod build;
pub mod checks;
pub mod data;
pub mod error;
pub mod read;
pub mod text;

pub use build::Built;
pub use data::*;
pub use error::ScenarioError;
