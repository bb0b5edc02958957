//! Incremental encoder on a motor shaft: quantized integer counts in a hardware counter that wraps at its
//! width, as quadrature decoder chips do (the encoder board unwraps it).
//!
//! Count convention: the total count is `floor(angle_rad * counts_per_rev / (2 pi))` (count `k` means the
//! shaft is within `[k, k + 1)` counts of the counter's zero); the counter holds that total modulo
//! `2^width_bits`.

use serde::{Deserialize, Serialize};

use deltaloop_number::OutOfRange;

/// Errors in encoder parameters: a value outside its interval (`encoder.counts_per_rev`,
/// `encoder.width_bits`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(transparent)]
pub struct EncoderError(#[from] pub OutOfRange);

/// Encoder parameters (section `[encoder]` of the DELTA parameter file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderParams {
    /// Counts per motor revolution (paper: 10 000), 1 ..= 2^24.
    pub counts_per_rev: u32,
    /// Width of the hardware counter, bits, 8 ..= 32 (default 32; 16 is the classic decoder chip).
    pub width_bits: u32,
}

impl Default for EncoderParams {
    /// 10 000 counts/rev (the paper's), 32-bit counter.
    fn default() -> Self {
        EncoderParams {
            counts_per_rev: 10_000,
            width_bits: 32,
        }
    }
}

/// The fewest counts per revolution accepted: one quadrature line.
pub const MIN_COUNTS_PER_REV: u32 = 4;

impl EncoderParams {
    /// Checks the bounds.
    ///
    /// # Errors
    /// [`EncoderError`] naming the value and its bound.
    pub fn validate(&self) -> Result<(), EncoderError> {
        // at least one quadrature line (4 counts): below it a count is more than a quarter turn and no
        // velocity can be reconstructed from the counter
        OutOfRange::check(
            "encoder.counts_per_rev",
            f64::from(self.counts_per_rev),
            f64::from(MIN_COUNTS_PER_REV),
            f64::from(1u32 << 24),
        )?;
        OutOfRange::check("encoder.width_bits", f64::from(self.width_bits), 8.0, 32.0)?;
        Ok(())
    }
}

/// An encoder: converts shaft angles to counter values (pure, allocation-free).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Encoder {
    params: EncoderParams,
    counts_per_rad: f64,
    mask: u64,
}

impl Encoder {
    /// Builds an encoder.
    ///
    /// # Errors
    /// [`EncoderError`] when the parameters are out of bounds.
    pub fn new(params: EncoderParams) -> Result<Encoder, EncoderError> {
        params.validate()?;
        Ok(Encoder {
            params,
            counts_per_rad: f64::from(params.counts_per_rev) / std::f64::consts::TAU,
            mask: (1u64 << params.width_bits) - 1,
        })
    }

    /// The parameters.
    pub fn params(&self) -> EncoderParams {
        self.params
    }

    /// One count in rad (2 pi / counts_per_rev).
    pub fn resolution_rad(&self) -> f64 {
        1.0 / self.counts_per_rad
    }

    /// The unwrapped total count at a shaft angle (rad): `floor(angle * counts_per_rev / 2 pi)`.
    /// A non-finite angle gives 0 (Rust's saturating float-to-int conversion), never a panic.
    #[inline]
    pub fn total_counts(&self, angle_rad: f64) -> i64 {
        (angle_rad * self.counts_per_rad).floor() as i64
    }

    /// The hardware counter value at a shaft angle: the total count modulo `2^width_bits`.
    #[inline]
    pub fn read(&self, angle_rad: f64) -> u32 {
        self.wrap(self.total_counts(angle_rad))
    }

    /// A total count as the hardware counter holds it (modulo `2^width_bits`).
    #[inline]
    pub fn wrap(&self, total_counts: i64) -> u32 {
        ((total_counts as u64) & self.mask) as u32
    }

    /// The signed change between two counter readings, assuming it is less than half the counter range
    /// (what an unwrapping decoder board computes).
    #[inline]
    pub fn delta(&self, previous: u32, now: u32) -> i64 {
        let span = self.mask.wrapping_add(1);
        let d = u64::from(now).wrapping_sub(u64::from(previous)) & self.mask;
        if d >= span / 2 {
            d as i64 - span as i64
        } else {
            d as i64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn enc(width_bits: u32) -> Encoder {
        Encoder::new(EncoderParams {
            counts_per_rev: 10_000,
            width_bits,
        })
        .unwrap()
    }

    #[test]
    fn quantizes_by_floor_at_10000_counts_per_rev() {
        let e = enc(32);
        let lsb = TAU / 10_000.0;
        assert_eq!(e.total_counts(0.0), 0);
        assert_eq!(e.total_counts(0.999 * lsb), 0);
        assert_eq!(e.total_counts(1.001 * lsb), 1);
        assert_eq!(e.total_counts(-0.001 * lsb), -1);
        // Half a motor revolution is 5000 counts (the paper's move: 0.1 pi rad at the joint x gear 10).
        assert_eq!(e.total_counts(std::f64::consts::PI + 1e-9), 5000);
        assert!((e.resolution_rad() - lsb).abs() < 1e-18);
    }

    #[test]
    fn sixteen_bit_counter_wraps_and_delta_unwraps() {
        let e = enc(16);
        assert_eq!(e.wrap(65_535), 65_535);
        assert_eq!(e.wrap(65_536), 0);
        assert_eq!(e.wrap(65_537), 1);
        assert_eq!(e.wrap(-1), 65_535);
        // 7 revolutions = 70 000 counts -> 70 000 - 65 536 = 4464 in the counter.
        assert_eq!(e.read(7.0 * TAU + 1e-9), 4464);
        assert_eq!(e.delta(65_530, 4), 10);
        assert_eq!(e.delta(4, 65_530), -10);
        let e32 = enc(32);
        assert_eq!(e32.read(-TAU / 10_000.0 * 0.5), u32::MAX);
        assert_eq!(e32.delta(u32::MAX, 2), 3);
    }

    #[test]
    fn bad_parameters_name_the_bound() {
        let err = Encoder::new(EncoderParams {
            counts_per_rev: 10_000,
            width_bits: 40,
        })
        .unwrap_err();
        assert_eq!(
            err,
            EncoderError(OutOfRange::check("encoder.width_bits", 40.0, 8.0, 32.0).unwrap_err())
        );
        assert!(Encoder::new(EncoderParams {
            counts_per_rev: 0,
            width_bits: 16
        })
        .is_err());
    }

    #[test]
    fn non_finite_angle_does_not_panic() {
        let e = enc(16);
        let _ = e.read(f64::NAN);
        let _ = e.read(f64::INFINITY);
    }
}
