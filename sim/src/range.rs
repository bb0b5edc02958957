//! The one error of a parameter outside its allowed interval, shared by the D/A, the encoder and the DELTA
//! parameter file, and the form in which the sim's errors echo a number.

/// `v` as a user would write it, for an error to echo: the shortest form that reads back to the same value,
/// in exponent notation when it is very large or very small (`1e-300`, not 300 digits). The rule of
/// `deltaloop_nodes::number::short`, kept here because the simulated world does not depend on the loop's
/// crate (`docs/design.md`, "Where things live").
pub fn short(v: f64) -> String {
    let plain = v == 0.0 || !v.is_finite() || (1e-4..1e6).contains(&v.abs());
    if plain {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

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

#[cfg(test)]
mod tests {
    use super::{short, OutOfRange};

    /// Ordinary numbers as `{}` prints them; tiny and huge ones in exponent form, which reads back exactly.
    #[test]
    fn numbers_are_echoed_short_and_exact() {
        assert_eq!(short(0.5), "0.5");
        assert_eq!(short(-12.75), "-12.75");
        assert_eq!(short(0.0), "0");
        assert_eq!(short(f64::NAN), "NaN");
        assert_eq!(short(1e-300), "1e-300");
        assert_eq!(short(-2.5e7), "-2.5e7");
        for v in [1e-300, 3.3e-5, 0.1 + 0.2, 1e300, 123_456_789.0] {
            assert_eq!(short(v).parse::<f64>().unwrap().to_bits(), v.to_bits());
        }
        let e = OutOfRange::check("dac.bits", 1e-300, 1.0, 32.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "dac.bits = 1e-300 is out of range: it must be within [1, 32]"
        );
    }
}
