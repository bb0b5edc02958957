//! Numbers and text as a user wrote them, for the messages that echo them: a number in the shortest form
//! that reads back to the same value ([`short`]), a text cut to a bounded length ([`cut`]).

/// `v` in its shortest round-trip form, in exponent notation when it is very large or very small
/// (`1e300`, not 301 digits; `2e-7`, not `0.0000002`).
pub fn short(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The longest text [`cut`] echoes whole, bytes (a placement spec, a fault, a flag's value are a few dozen).
pub const MAX_ECHO_BYTES: usize = 120;

/// `text` as an error message echoes it: whole when at most [`MAX_ECHO_BYTES`] bytes, else its first
/// [`MAX_ECHO_BYTES`] bytes (to a character boundary), an ellipsis and its total length,
/// `aaaa... (100000 bytes)`: a 100 kB flag value is not printed back in full.
pub fn cut(text: &str) -> String {
    cut_to(text, MAX_ECHO_BYTES)
}

/// [`cut`] with another bound: `text` whole when at most `max` bytes, else its first `max` bytes (to a
/// character boundary), an ellipsis and its total length.
pub fn cut_to(text: &str, max: usize) -> String {
    if text.len() <= max {
        return text.to_string();
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}... ({} bytes)", &text[..end], text.len())
}

/// `v` with `decimals` decimals, as the design's tables print gains, unless that would show fewer than three
/// significant digits (`|v| < 10^(2 - decimals)`, a TA of 1e-9 printed as 0.000000) or nine or more
/// integer digits: then in exponent form with four significant digits (`1.000e-9`). NaN and infinities as
/// `{}` prints them.
pub fn fixed(v: f64, decimals: usize) -> String {
    let a = v.abs();
    let smallest = 10f64.powi(2 - decimals as i32);
    if v.is_finite() && a != 0.0 && (a < smallest || a >= 1e9) {
        format!("{v:.3e}")
    } else {
        format!("{v:.decimals$}")
    }
}

#[cfg(test)]
mod tests {
    use super::{cut, fixed, short, MAX_ECHO_BYTES};

    #[test]
    fn long_texts_are_cut_with_their_length() {
        assert_eq!(
            cut("plant+encoder/control+dac"),
            "plant+encoder/control+dac"
        );
        let long = "a".repeat(100_000);
        let c = cut(&long);
        assert_eq!(
            c,
            format!("{}... (100000 bytes)", "a".repeat(MAX_ECHO_BYTES))
        );
        // never inside a character
        let wide = "é".repeat(MAX_ECHO_BYTES);
        let c = cut(&wide);
        assert!(
            c.ends_with(&format!("... ({} bytes)", 2 * MAX_ECHO_BYTES)),
            "{c}"
        );
        assert!(c.len() <= MAX_ECHO_BYTES + 30);
        assert_eq!(cut(&"b".repeat(MAX_ECHO_BYTES)), "b".repeat(MAX_ECHO_BYTES));
    }

    #[test]
    fn fixed_decimals_keep_three_significant_digits() {
        assert_eq!(fixed(24.285714, 4), "24.2857");
        assert_eq!(fixed(0.0172, 6), "0.017200");
        assert_eq!(fixed(0.0, 6), "0.000000");
        assert_eq!(fixed(1e-9, 6), "1.000e-9");
        assert_eq!(fixed(-3.2e-5, 4), "-3.200e-5");
        assert_eq!(fixed(2.5e12, 4), "2.500e12");
        assert_eq!(fixed(f64::NAN, 4), "NaN");
    }

    /// Ordinary numbers as `{}` prints them; tiny and huge ones in exponent form, which reads back exactly.
    #[test]
    fn numbers_are_echoed_short_and_exact() {
        assert_eq!(short(0.5), "0.5");
        assert_eq!(short(-12.75), "-12.75");
        assert_eq!(short(1e-300), "1e-300");
        assert_eq!(short(-2.5e7), "-2.5e7");
        for v in [1e-300, 3.3e-5, 0.1 + 0.2, 1e300, 123_456_789.0] {
            assert_eq!(short(v).parse::<f64>().unwrap().to_bits(), v.to_bits());
        }
    }

    #[test]
    fn shortest_forms_read_back_to_the_same_value() {
        for (v, text) in [
            (1e300, "1e300"),
            (50e-6, "5e-5"),
            (0.3e-3, "0.0003"),
            (2.0, "2"),
            (-1.5e-9, "-1.5e-9"),
            (0.0, "0"),
            (f64::NAN, "NaN"),
            (f64::INFINITY, "inf"),
        ] {
            assert_eq!(short(v), text);
            if v.is_finite() {
                assert_eq!(text.parse::<f64>().unwrap(), v);
            }
        }
    }
}
