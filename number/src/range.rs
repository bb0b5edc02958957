//! The one error of a value outside its range.

use std::borrow::Cow;
use std::fmt;

use crate::text::short;

/// A number as an error echoes it: a real in its shortest round-trip form ([`short`]), a whole number as
/// written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Number {
    /// A real number.
    Real(f64),
    /// A whole number.
    Whole(u64),
    /// A whole number that may be negative.
    Signed(i64),
}

impl fmt::Display for Number {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Number::Real(v) => f.write_str(&short(*v)),
            Number::Whole(n) => write!(f, "{n}"),
            Number::Signed(n) => write!(f, "{n}"),
        }
    }
}

impl From<f64> for Number {
    fn from(v: f64) -> Number {
        Number::Real(v)
    }
}

macro_rules! whole {
    ($variant:ident: $($t:ty),*) => {$(
        impl From<$t> for Number {
            fn from(n: $t) -> Number {
                Number::$variant(n as _)
            }
        }
    )*};
}
whole!(Whole: u8, u16, u32, u64, usize);
whole!(Signed: i32, i64);

/// The range a value breaks, as the message states it after `is out of range: `.
#[derive(Debug, Clone, PartialEq)]
pub enum Bound {
    /// `it must be within [lo, hi]`.
    Within(Number, Number),
    /// `it must be within (lo, hi]`.
    AboveUpTo(Number, Number),
    /// `it must be within [lo, hi)`.
    AtLeastBelow(Number, Number),
    /// `it must be >= lo`.
    AtLeast(Number),
    /// `it must be > lo`.
    Above(Number),
    /// `it must be < hi`.
    Below(Number),
    /// `at most hi`.
    AtMost(Number),
    /// `it must be finite and > 0`.
    FinitePositive,
}

impl fmt::Display for Bound {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Bound::Within(lo, hi) => write!(f, "it must be within [{lo}, {hi}]"),
            Bound::AboveUpTo(lo, hi) => write!(f, "it must be within ({lo}, {hi}]"),
            Bound::AtLeastBelow(lo, hi) => write!(f, "it must be within [{lo}, {hi})"),
            Bound::AtLeast(lo) => write!(f, "it must be >= {lo}"),
            Bound::Above(lo) => write!(f, "it must be > {lo}"),
            Bound::Below(hi) => write!(f, "it must be < {hi}"),
            Bound::AtMost(hi) => write!(f, "at most {hi}"),
            Bound::FinitePositive => f.write_str("it must be finite and > 0"),
        }
    }
}

impl Bound {
    /// Whether `v` lies in the range (a NaN lies in none; an infinity only in a range open above, none
    /// here).
    pub fn holds(&self, v: Number) -> bool {
        use std::cmp::Ordering::{Equal, Greater, Less};
        let finite = !matches!(v, Number::Real(x) if !x.is_finite());
        let at_least = |b: &Number| matches!(v.compare(b), Some(Greater | Equal));
        let above = |b: &Number| matches!(v.compare(b), Some(Greater));
        let at_most = |b: &Number| matches!(v.compare(b), Some(Less | Equal));
        let below = |b: &Number| matches!(v.compare(b), Some(Less));
        finite
            && match self {
                Bound::Within(lo, hi) => at_least(lo) && at_most(hi),
                Bound::AboveUpTo(lo, hi) => above(lo) && at_most(hi),
                Bound::AtLeastBelow(lo, hi) => at_least(lo) && below(hi),
                Bound::AtLeast(lo) => at_least(lo),
                Bound::Above(lo) => above(lo),
                Bound::Below(hi) => below(hi),
                Bound::AtMost(hi) => at_most(hi),
                Bound::FinitePositive => above(&Number::Whole(0)),
            }
    }
}

impl Number {
    /// The order of two numbers: exact between whole numbers, as f64 when either is real (`None` for a
    /// NaN).
    fn compare(&self, other: &Number) -> Option<std::cmp::Ordering> {
        let whole = |n: &Number| match *n {
            Number::Real(_) => None,
            Number::Whole(n) => Some(i128::from(n)),
            Number::Signed(n) => Some(i128::from(n)),
        };
        let real = |n: &Number| match *n {
            Number::Real(x) => x,
            Number::Whole(n) => n as f64,
            Number::Signed(n) => n as f64,
        };
        match (whole(self), whole(other)) {
            (Some(a), Some(b)) => Some(a.cmp(&b)),
            _ => real(self).partial_cmp(&real(other)),
        }
    }
}

/// A value outside its range: `{name}{value}{unit} is out of range: {bound}{note}`, e.g.
/// `loop.ts_s = 1e-300 s is out of range: it must be within [1e-7, 1] s`.
///
/// ```
/// use deltaloop_number::{Bound, OutOfRange};
/// let e = OutOfRange::check("dac.bits", 1e-300, 1.0, 32.0).unwrap_err();
/// assert_eq!(e.to_string(), "dac.bits = 1e-300 is out of range: it must be within [1, 32]");
/// let e = OutOfRange::new("--ts ", 0.5, Bound::Within(1e-7.into(), 0.1.into())).unit(" s").note(" s");
/// assert_eq!(e.to_string(), "--ts 0.5 s is out of range: it must be within [1e-7, 0.1] s");
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name}{value}{unit} is out of range: {bound}{note}")]
pub struct OutOfRange {
    /// What comes before the value, as the user wrote it: `dac.bits = `, `--ts `, `D/A resolution `.
    pub name: Cow<'static, str>,
    /// The value given.
    pub value: Number,
    /// The value's unit with its leading space (` s`, ` ms`, ` frames`), or empty.
    pub unit: &'static str,
    /// The range it breaks.
    pub bound: Bound,
    /// What follows the bound: its unit, or why the bound holds (` s`, ` (10 ms)`), or empty.
    pub note: Cow<'static, str>,
}

impl OutOfRange {
    /// `name` followed by `value`, outside `bound`; no unit, no note.
    pub fn new(name: impl Into<Cow<'static, str>>, value: impl Into<Number>, bound: Bound) -> Self {
        OutOfRange {
            name: name.into(),
            value: value.into(),
            unit: "",
            bound,
            note: Cow::Borrowed(""),
        }
    }

    /// The same with the value's unit (with its leading space, ` s`).
    pub fn unit(mut self, unit: &'static str) -> Self {
        self.unit = unit;
        self
    }

    /// The same with a note after the bound (its unit, or why it holds).
    pub fn note(mut self, note: impl Into<Cow<'static, str>>) -> Self {
        self.note = note.into();
        self
    }

    /// `Ok` when `value` is finite and within `[min, max]`, else the error `key = value is out of range:
    /// it must be within [min, max]`.
    ///
    /// # Errors
    /// [`OutOfRange`] naming `key`, the value and the bounds.
    pub fn check(key: &'static str, value: f64, min: f64, max: f64) -> Result<(), OutOfRange> {
        if value.is_finite() && value >= min && value <= max {
            Ok(())
        } else {
            Err(Self::key(key, value, Bound::Within(min.into(), max.into())))
        }
    }

    /// A scenario or parameter file's key: `key = value`, outside `bound`.
    pub fn key(key: &str, value: impl Into<Number>, bound: Bound) -> Self {
        Self::new(format!("{key} = "), value, bound)
    }

    /// `Ok` when `value` lies in `bound`, else [`OutOfRange::new`] of `name`, `value`, `bound`, `unit`,
    /// `note`.
    ///
    /// # Errors
    /// The value outside its bound.
    pub fn test(
        name: impl Into<Cow<'static, str>>,
        value: impl Into<Number>,
        unit: &'static str,
        bound: Bound,
        note: impl Into<Cow<'static, str>>,
    ) -> Result<(), OutOfRange> {
        let value = value.into();
        if bound.holds(value) {
            Ok(())
        } else {
            Err(Self::new(name, value, bound).unit(unit).note(note))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Bound, Number, OutOfRange};

    #[test]
    fn messages_name_the_value_and_the_bound() {
        let e = OutOfRange::check("dac.bits", 1e-300, 1.0, 32.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "dac.bits = 1e-300 is out of range: it must be within [1, 32]"
        );
        let e = OutOfRange::new(
            "--watchdog-ms ",
            f64::NAN,
            Bound::AboveUpTo(0.into(), 60_000.into()),
        )
        .unit(" ms")
        .note(" ms");
        assert_eq!(
            e.to_string(),
            "--watchdog-ms NaN ms is out of range: it must be within (0, 60000] ms"
        );
        let e = OutOfRange::key("loop.watchdog_periods", 0u32, Bound::AtLeast(1.into()));
        assert_eq!(
            e.to_string(),
            "loop.watchdog_periods = 0 is out of range: it must be >= 1"
        );
        assert_eq!(
            Number::from(1_000_000_000_000u64).to_string(),
            "1000000000000"
        );
        assert_eq!(Number::from(1e12).to_string(), "1e12");
    }

    #[test]
    fn bounds_hold_for_finite_values_inside_only() {
        let w = Bound::Within(0.into(), 1.into());
        assert!(w.holds(0.0.into()) && w.holds(1.0.into()) && w.holds(1u32.into()));
        assert!(!w.holds(f64::NAN.into()) && !w.holds(1.5.into()));
        assert!(!Bound::AboveUpTo(0.into(), 1.into()).holds(0.0.into()));
        let half_open = Bound::AtLeastBelow(0.into(), 1.into());
        assert!(half_open.holds(0.0.into()) && !half_open.holds(1.0.into()));
        assert_eq!(half_open.to_string(), "it must be within [0, 1)");
        assert!(!Bound::FinitePositive.holds(f64::INFINITY.into()));
        assert!(Bound::Below(32.into()).holds(31u32.into()));
        assert!(!Bound::Below(32.into()).holds(32u32.into()));
        assert!(OutOfRange::test("x ", 5u64, "", Bound::AtMost(4.into()), "").is_err());
        // whole numbers compare exactly, past 2^53 too
        let big = Bound::AtMost(Number::Whole((1 << 60) + 1));
        assert!(big.holds(Number::Whole((1 << 60) + 1)));
        assert!(!big.holds(Number::Whole((1 << 60) + 2)));
        assert!(Bound::Above(Number::Signed(-1)).holds(0u32.into()));
    }
}
