//! Reports shared by the commands: files written atomically, the pieces of their SVG charts, and the plot
//! of a run's trace.

pub mod chart;
pub mod files;
pub mod trace_plot;

pub use files::{check_output_path, write_atomic, OutputSet};
