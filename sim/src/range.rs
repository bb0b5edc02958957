//! The one error of a parameter outside its allowed interval, shared by the D/A, the encoder and the DELTA
//! parameter file.

use deltaloop_nodes::number::short;

/// A value outside its allowed interval (a non-finite value is outside every interval).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{key} = {} is out of range: it must be within [{}, {}]", short(*value), short(*min), short(*max))]
pub struct OutOfRange {
    /// Dotted key, e.g. `drive.gear_ratio`, `dac.bits`.
    pub key: &'static str,
    /// The value given.
    pub value: f64,
    /// Lowest allowed value.
    pub min: f64,
    /// Highest allowed value.
    pub max: f64,
}

impl OutOfRange {
    /// `Ok` when `value` is finite and within `[min, max]`.
    ///
    /// # Errors
    /// [`OutOfRange`] naming `key`, the value and the bounds.
    pub fn check(key: &'static str, value: f64, min: f64, max: f64) -> Result<(), OutOfRange> {
        if value.is_finite() && value >= min && value <= max {
            Ok(())
        } else {
            Err(OutOfRange {
                key,
                value,
                min,
                max,
            })
        }
    }
}
