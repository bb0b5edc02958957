//! Reports shared by the commands: files written atomically, and the plot of a run's trace.

pub mod files;
pub mod trace_plot;

pub use files::{check_output_path, write_atomic, OutputSet};
