//! Why a study's case, or its linear prediction, cannot be made: [`CaseError`].

use deltaloop_nodes::boards::EncoderBoardError;
use deltaloop_nodes::design::DesignError;
use deltaloop_number::OutOfRange;
use deltaloop_sim::delta::{KinError, ParamError, SimError};

use crate::analysis::AnalysisError;
use crate::scenario::ScenarioError;

/// Why a study's case (its scenario, its changed plant) or its linear prediction cannot be made. A
/// wrapper prints its own line and gives what it wraps as the source (`case study-pppi-...`, then the
/// scenario's error).
#[derive(Debug, thiserror::Error)]
pub enum CaseError {
    /// A value outside its range (the inertia scale).
    #[error(transparent)]
    Range(#[from] OutOfRange),
    /// An inertia scale that leaves the drive less inertia than the upper arm's own.
    #[error("inertia scale {scale}: the drive inertia {drive:.3e} kg m^2 is below the upper arm's own {arm:.3e}")]
    InertiaBelowArm {
        /// The scale.
        scale: f64,
        /// The drive inertia it gives, kg m^2 (motor side).
        drive: f64,
        /// The upper arm's own, kg m^2 (motor side).
        arm: f64,
    },
    /// The changed parameter set is refused.
    #[error("changed parameter set")]
    ChangedParams(#[source] Box<ParamError>),
    /// The mass matrix at the home pose cannot be computed.
    #[error("inertia at the home pose")]
    Inertia(#[source] KinError),
    /// The case's scenario cannot be built (`name` is the scenario's).
    #[error("case {name}")]
    Scenario {
        /// The scenario's name.
        name: String,
        /// Why.
        #[source]
        source: Box<ScenarioError>,
    },
    /// The changed plant cannot be built.
    #[error("building the changed plant")]
    ChangedPlant(#[source] Box<SimError>),
    /// The fine encoder board cannot be built.
    #[error("building the fine encoder board")]
    FineEncoder(#[source] Box<EncoderBoardError>),
    /// The P-P-PI design at `xr` is refused (the linear prediction).
    #[error("XR {xr}")]
    Design {
        /// The XR.
        xr: f64,
        /// Why.
        #[source]
        source: DesignError,
    },
    /// The sampled-loop analysis fails (the linear prediction).
    #[error(transparent)]
    Analysis(#[from] AnalysisError),
}
