//! The command line: one module per subcommand, each with its `Args` and `run`.

pub mod bench;
pub mod budget;
pub mod design;
pub mod joint;
pub mod loops;
pub mod margins;
pub mod plant;
pub mod replay;
pub mod run;
pub mod soak;
pub mod study;
