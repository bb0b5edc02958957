//! Frequency-domain and sampled-data analysis of the joint loops (paper Fig. 5).
//!
//! - [`tf`]: rational transfer functions in `s` and `z`, products, sums, feedback, roots, pure delay;
//! - [`loops`]: the P-PI and P-P-PI loops with or without the state-variable filter and the amplifier;
//! - [`margins`]: phase margin, gain margin, crossover and delay margin of an open-loop response;
//! - [`sampled`]: the loop sampled at `Ts` (ZOH plant, Tustin PI, discretized filter), its margins and
//!   closed-loop poles;
//! - the three panels of Fig. 5 as SVG are drawn in [`crate::plot::frequency`].

pub mod loops;
pub mod margins;
pub mod sampled;
pub mod tf;

/// Errors of the analysis.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    /// A parameter outside its range: the workspace's one range error.
    #[error(transparent)]
    OutOfRange(#[from] deltaloop_number::OutOfRange),
    /// A parameter that is not of the kind the analysis takes (a plant that is not strictly proper, a pole
    /// that is not finite).
    #[error("{name} = {}: it must be {bound}", deltaloop_number::short(*value))]
    BadParameter {
        /// Which parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The bound it breaks.
        bound: &'static str,
    },
    /// Two transfer functions of different domains (s and z, or two sampling times) were combined.
    #[error("cannot combine transfer functions of different domains (s and z, or different Ts)")]
    DomainMismatch,
    /// A sum of terms with different delays is not rational.
    #[error("cannot add terms with different delays ({left_s} s and {right_s} s)")]
    DelayInSum {
        /// Delay of the left term (s).
        left_s: f64,
        /// Delay of the right term (s).
        right_s: f64,
    },
    /// A feedback loop around a delay is not rational.
    #[error("cannot close a loop around a pure delay as a rational transfer function")]
    DelayInFeedback,
    /// A signal is marked as filtered but no filter was given.
    #[error("a measurement is marked as filtered but no state-variable filter was given")]
    FilterMissing,
    /// The P-PI scheme has no acceleration loop.
    #[error("the P-PI scheme has no acceleration loop to open")]
    NoAccelerationLoop,
    /// The design formulas refused a specification.
    #[error("design: {0}")]
    Design(String),
    /// The discretized filter could not be built.
    #[error("state-variable filter: {0}")]
    Filter(String),
}
