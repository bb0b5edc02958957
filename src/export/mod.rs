//! Outputs in other tools' formats, and the helpers they share: MCAP traces (Foxglove, PlotJuggler),
//! HdrHistogram interval logs, cyclictest's JSON, Chrome trace timelines (Perfetto); and a JSON value that keeps its keys in order.

pub mod hlog;
pub mod mcap;
pub mod ordered;
pub mod timeline;
