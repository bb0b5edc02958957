//! Numbers as a user wrote them: the shortest form that reads back to the same value.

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

#[cfg(test)]
mod tests {
    use super::short;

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
