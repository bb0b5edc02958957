//! Board 2 of the paper: decodes the joint encoders and reconstructs velocity and acceleration with the
//! state-variable filter (Fig. 4).

use crate::messages::{CountsSample, JointStates, JOINTS};
use crate::node::{Node, Tick};
use crate::svf::{Svf, SvfDiscretization, SvfError};
use deltaloop_number::{Bound, OutOfRange};

/// Errors in the encoder board's configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncoderBoardError {
    /// The counter width is outside 8..=32 bits (`encoder counter width 40 bits is out of range: ...`).
    #[error(transparent)]
    Width(OutOfRange),
    /// Counts per revolution must be at least 1 (`encoder counts per revolution 0 is out of range: ...`).
    #[error(transparent)]
    CountsPerRev(OutOfRange),
    /// The state-variable filter cannot be built. (Its error is shown in this one's message, so it is not
    /// also given as the source: an error chain would print it twice.)
    #[error("state-variable filter: {0}")]
    Filter(SvfError),
}

impl From<SvfError> for EncoderBoardError {
    fn from(e: SvfError) -> Self {
        EncoderBoardError::Filter(e)
    }
}

/// What the encoder board counted over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct EncoderBoardStats {
    /// Samples decoded.
    pub samples: u64,
    /// Periods with no fresh counts (the filter was held).
    pub missing: u64,
    /// Samples in which a counter moved by more than a quarter of its range: the unwrapping is then
    /// ambiguous (the shaft turned too fast for the counter width and the period).
    pub ambiguous_jumps: u64,
}

/// The encoder board: counter values -> unwrapped motor angles -> state-variable filter, per joint.
///
/// Unwrapping: the counter holds the total count modulo `2^width_bits`; the board adds, each sample, the
/// difference to the previous value taken modulo `2^width_bits` into `[-2^(w-1), 2^(w-1))`. This is exact as
/// long as a shaft moves less than half the counter range between two samples. At [`Node::start`] the first
/// sample is taken as the sign-extended counter value, and the filters start at rest there.
#[derive(Debug, Clone)]
pub struct EncoderBoard {
    rad_per_count: f64,
    width_bits: u32,
    last_raw: [u32; JOINTS],
    total: [i64; JOINTS],
    filters: [Svf; JOINTS],
    last: JointStates,
    stats: EncoderBoardStats,
}

impl EncoderBoard {
    /// A board for encoders of `counts_per_rev` counts per motor revolution and counters `width_bits` wide,
    /// with a state-variable filter of natural frequency `wn_f_rad_s` and damping `zeta_f` sampled at `ts_s`.
    ///
    /// # Errors
    /// [`EncoderBoardError`] naming the bad value.
    pub fn new(
        counts_per_rev: u32,
        width_bits: u32,
        wn_f_rad_s: f64,
        zeta_f: f64,
        ts_s: f64,
        method: SvfDiscretization,
    ) -> Result<Self, EncoderBoardError> {
        OutOfRange::test(
            "encoder counter width ",
            width_bits,
            " bits",
            Bound::Within(8u32.into(), 32u32.into()),
            "",
        )
        .map_err(EncoderBoardError::Width)?;
        OutOfRange::test(
            "encoder counts per revolution ",
            counts_per_rev,
            "",
            Bound::AtLeast(1u32.into()),
            "",
        )
        .map_err(EncoderBoardError::CountsPerRev)?;
        let svf = Svf::new(wn_f_rad_s, zeta_f, ts_s, method)?;
        Ok(Self {
            rad_per_count: std::f64::consts::TAU / f64::from(counts_per_rev),
            width_bits,
            last_raw: [0; JOINTS],
            total: [0; JOINTS],
            filters: [svf.clone(), svf.clone(), svf],
            last: JointStates::default(),
            stats: EncoderBoardStats::default(),
        })
    }

    /// Motor angle of one count, rad.
    pub fn rad_per_count(&self) -> f64 {
        self.rad_per_count
    }

    /// The unwrapped total counts of each joint at the last sample (the integers the angles came from).
    pub fn total_counts(&self) -> [i64; JOINTS] {
        self.total
    }

    /// What the board counted.
    pub fn stats(&self) -> EncoderBoardStats {
        self.stats
    }

    /// The counter's value sign-extended from its width.
    fn sign_extend(&self, raw: u32) -> i64 {
        let w = self.width_bits;
        let v = i64::from(raw) & ((1i64 << w) - 1);
        if v >= 1i64 << (w - 1) {
            v - (1i64 << w)
        } else {
            v
        }
    }

    /// The signed difference of two counter values modulo the counter range.
    fn wrapped_delta(&self, now: u32, before: u32) -> i64 {
        let w = self.width_bits;
        let m = (1i64 << w) - 1;
        let d = (i64::from(now) - i64::from(before)) & m;
        if d >= 1i64 << (w - 1) {
            d - (1i64 << w)
        } else {
            d
        }
    }
}

impl Node for EncoderBoard {
    type In = CountsSample;
    type Out = JointStates;

    /// Takes the first reading as the origin of the unwrapping: each counter sign-extended from its width,
    /// and each filter at rest at that angle.
    fn start(&mut self, first: &CountsSample) {
        for j in 0..JOINTS {
            let raw = first.counts[j];
            self.total[j] = self.sign_extend(raw);
            self.last_raw[j] = raw;
            self.filters[j].reset(self.total[j] as f64 * self.rad_per_count);
        }
    }

    fn step(&mut self, _tick: Tick, input: Option<&CountsSample>, out: &mut JointStates) -> bool {
        let Some(sample) = input else {
            self.stats.missing += 1;
            return false;
        };
        self.stats.samples += 1;
        let quarter = 1i64 << (self.width_bits - 2);
        for j in 0..JOINTS {
            let raw = sample.counts[j];
            let d = self.wrapped_delta(raw, self.last_raw[j]);
            if d.abs() >= quarter {
                self.stats.ambiguous_jumps += 1;
            }
            self.total[j] += d;
            self.last_raw[j] = raw;
            let q = self.total[j] as f64 * self.rad_per_count;
            let f = self.filters[j].step(q);
            self.last.q[j] = q;
            self.last.dq[j] = f.dq;
            self.last.ddq[j] = f.ddq;
        }
        *out = self.last;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn board(width: u32) -> EncoderBoard {
        EncoderBoard::new(
            10_000,
            width,
            200.0 * std::f64::consts::PI,
            0.5,
            1e-4,
            SvfDiscretization::Zoh,
        )
        .unwrap()
    }

    /// A 16-bit counter turning forward through many wraps: the board's total follows the true count.
    #[test]
    fn unwraps_a_16_bit_counter_through_many_wraps() {
        let mut b = board(16);
        let mut out = JointStates::default();
        let mut truth: i64 = -30_000; // within the 16-bit signed range, so the first sample is exact
        for k in 0..2_000u64 {
            let raw = (truth as u32) & 0xffff;
            let counts = [raw, raw, (-truth as u32) & 0xffff];
            if k == 0 {
                b.start(&CountsSample { counts });
            }
            assert!(b.step(
                Tick {
                    period: k,
                    sample_ns: 0
                },
                Some(&CountsSample { counts }),
                &mut out
            ));
            assert_eq!(b.total_counts()[0], truth, "sample {k}");
            assert_eq!(b.total_counts()[2], -truth, "sample {k}");
            truth += 977; // < half of 65 536 per sample
        }
        assert!(truth > 3 * 65_536 * 5);
        assert_eq!(b.stats().ambiguous_jumps, 0);
    }

    /// The first sample of a 16-bit counter holding 0xFFFF means -1 count, not 65 535.
    #[test]
    fn first_sample_is_sign_extended() {
        let mut b = board(16);
        let mut out = JointStates::default();
        let first = CountsSample {
            counts: [0xffff, 1, 0x8000],
        };
        b.start(&first);
        b.step(Tick::default(), Some(&first), &mut out);
        assert_eq!(b.total_counts(), [-1, 1, -32_768]);
        assert!((out.q[0] + std::f64::consts::TAU / 10_000.0).abs() < 1e-15);
        // the filters start at rest: no velocity or acceleration transient
        assert_eq!(out.dq, [0.0; 3]);
    }

    #[test]
    fn missing_input_is_counted_and_holds() {
        let mut b = board(32);
        let mut out = JointStates::default();
        assert!(!b.step(Tick::default(), None, &mut out));
        assert_eq!(b.stats().missing, 1);
    }

    #[test]
    fn bad_width_is_an_error_naming_it() {
        let e =
            EncoderBoard::new(10_000, 40, 100.0, 0.5, 1e-3, SvfDiscretization::Zoh).unwrap_err();
        assert!(e.to_string().contains("40"), "{e}");
    }
}
