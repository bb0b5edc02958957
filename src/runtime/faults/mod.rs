//! Faults injected on purpose (`--inject`) and what the run observed of them.

pub mod inject;
