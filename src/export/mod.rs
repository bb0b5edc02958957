//! Outputs in other tools' formats, and the helpers they share: MCAP traces (Foxglove, PlotJuggler),
//! HdrHistogram interval logs, cyclictest's JSON, Chrome trace timelines (Perfetto); and a JSON value that
//! keeps its keys in order. An MCAP trace is written whole after a run (`mcap`) or streamed while it runs
//! (`mcap_stream`, `soak --trace`).

pub mod hlog;
pub mod mcap;
pub mod mcap_stream;
pub mod ordered;
pub mod timeline;
