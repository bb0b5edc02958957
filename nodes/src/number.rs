//! Numbers and text as a user wrote them, for the messages that echo them: a number in the shortest form
//! that reads back to the same value ([`short`]), a text cut to a bounded length ([`cut`]), a number with
//! fixed decimals ([`fixed`]). The workspace's (`deltaloop_number`), named here where the loop's code has
//! always found them.

pub use deltaloop_number::{cut, cut_to, fixed, short, MAX_ECHO_BYTES};
