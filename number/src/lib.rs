//! deltaloop-number: numbers and text as a user wrote them, for the messages that echo them, and the one
//! error of a value outside its range, shared by every crate of the workspace (`docs/design.md`).
//!
//! - [`short`]: a number in the shortest form that reads back to the same value;
//! - [`cut`]: a text cut to a bounded length; [`fixed`]: a number with a fixed count of decimals;
//! - [`OutOfRange`]: a value outside its range, named as the user wrote it, with the bound it breaks;
//! - [`seconds_to_ns`]: the one conversion of a time in seconds to whole nanoseconds.
//!
//! A leaf: it depends on no other crate of the workspace.
#![deny(missing_docs)]

mod range;
mod text;

pub use range::{Bound, Number, OutOfRange};
pub use text::{cut, cut_to, fixed, short, MAX_ECHO_BYTES};

/// `s` seconds in whole nanoseconds, rounded to the nearest (`(s * 1e9).round()`); a negative or NaN
/// time gives 0 and one beyond `u64::MAX` ns gives `u64::MAX` (the saturating cast). Callers check the
/// range of `s` first.
///
/// ```
/// assert_eq!(deltaloop_number::seconds_to_ns(50e-6), 50_000);
/// assert_eq!(deltaloop_number::seconds_to_ns(0.3e-3), 300_000);
/// ```
#[inline]
pub fn seconds_to_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}
