//! Every SVG plot of the root crate: the shared chart pieces ([`chart`]) and one file per figure family.
//!
//! - [`error`]: [`PlotError`], why a plot or a benchmark's file cannot be made;
//! - [`chart`]: frames, axes, pens, legends and time panels shared by the others;
//! - [`trace`]: the plot of a run's trace (`run --out`);
//! - [`frequency`]: the three panels of the paper's Fig. 5 (Nichols, closed-loop Bode);
//! - [`joint`]: Fig. 6 (a)-(d), the single-joint study;
//! - [`study`]: the cycle-time studies (section V panels, XR_max and error against Ts, robustness);
//! - [`mod@bench`]: the benchmark's CSV and SVG files.

pub mod bench;
pub mod chart;
pub mod error;
pub mod frequency;
pub mod joint;
pub mod study;
pub mod trace;

pub use error::PlotError;
