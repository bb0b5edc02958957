//! The one error of a parameter outside its allowed interval, shared by the D/A, the encoder and the DELTA
//! parameter file, and the form in which the sim's errors echo a number: both are the workspace's
//! (`deltaloop_number`), named here where the sim's code has always found them.

pub use deltaloop_number::{short, OutOfRange};
