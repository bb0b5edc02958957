//! D/A converter: bipolar two's-complement codes in, volts out, with saturation.
//!
//! `volts = code * range_v / 2^(bits - 1)` for `code` in `[-2^(bits-1), 2^(bits-1) - 1]`; a 12-bit +-10 V
//! converter has an LSB of 10/2048 = 4.883 mV and outputs from -10 V to +9.9951 V.

use serde::{Deserialize, Serialize};

use deltaloop_number::OutOfRange;

/// Errors in D/A parameters: a value outside its interval (`dac.bits`, `dac.range_v`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(transparent)]
pub struct DacError(#[from] pub OutOfRange);

/// D/A parameters (section `[dac]` of the DELTA parameter file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DacParams {
    /// Resolution, bits, 2 ..= 24 (default 12).
    pub bits: u32,
    /// Full-scale range, volts: outputs span `[-range_v, range_v)` (default 10).
    pub range_v: f64,
}

impl Default for DacParams {
    /// 12 bit, +-10 V.
    fn default() -> Self {
        DacParams {
            bits: 12,
            range_v: 10.0,
        }
    }
}

impl DacParams {
    /// Checks the bounds.
    ///
    /// # Errors
    /// [`DacError`] naming the value and its bound.
    pub fn validate(&self) -> Result<(), DacError> {
        OutOfRange::check("dac.bits", f64::from(self.bits), 2.0, 24.0)?;
        OutOfRange::check("dac.range_v", self.range_v, 1e-3, 1e3)?;
        Ok(())
    }
}

/// A D/A converter (pure, allocation-free).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dac {
    params: DacParams,
    lsb_v: f64,
    min_code: i32,
    max_code: i32,
}

impl Dac {
    /// Builds a converter.
    ///
    /// # Errors
    /// [`DacError`] when the parameters are out of bounds.
    pub fn new(params: DacParams) -> Result<Dac, DacError> {
        params.validate()?;
        let half = 1i32 << (params.bits - 1);
        Ok(Dac {
            params,
            lsb_v: params.range_v / f64::from(half),
            min_code: -half,
            max_code: half - 1,
        })
    }

    /// The parameters.
    pub fn params(&self) -> DacParams {
        self.params
    }

    /// One code step, volts.
    pub fn lsb_v(&self) -> f64 {
        self.lsb_v
    }

    /// Lowest and highest codes.
    pub fn code_range(&self) -> (i32, i32) {
        (self.min_code, self.max_code)
    }

    /// Clamps a code to the converter's range; the flag tells whether it had to.
    #[inline]
    pub fn saturate(&self, code: i32) -> (i32, bool) {
        let c = code.clamp(self.min_code, self.max_code);
        (c, c != code)
    }

    /// The output voltage for a code (saturated to the range).
    #[inline]
    pub fn volts(&self, code: i32) -> f64 {
        f64::from(self.saturate(code).0) * self.lsb_v
    }

    /// The nearest code for a voltage, saturated; a non-finite voltage gives code 0 (0 V).
    #[inline]
    pub fn code(&self, volts: f64) -> i32 {
        if !volts.is_finite() {
            return 0;
        }
        let c = (volts / self.lsb_v).round();
        c.clamp(f64::from(self.min_code), f64::from(self.max_code)) as i32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twelve_bit_ten_volt_codes_round_trip_and_saturate() {
        let dac = Dac::new(DacParams::default()).unwrap();
        assert_eq!(dac.code_range(), (-2048, 2047));
        assert!((dac.lsb_v() - 10.0 / 2048.0).abs() < 1e-15);
        for code in -2048..=2047 {
            assert_eq!(dac.code(dac.volts(code)), code);
        }
        assert_eq!(dac.volts(2047), 2047.0 * 10.0 / 2048.0);
        assert_eq!(dac.volts(5000), dac.volts(2047));
        assert_eq!(dac.volts(-5000), -10.0);
        assert_eq!(dac.code(12.0), 2047);
        assert_eq!(dac.code(-12.0), -2048);
        assert_eq!(dac.code(f64::NAN), 0);
        assert_eq!(dac.saturate(3000), (2047, true));
        assert_eq!(dac.saturate(-7), (-7, false));
        // Rounding to the nearest code: 1 V = 204.8 codes -> 205.
        assert_eq!(dac.code(1.0), 205);
    }

    #[test]
    fn other_resolutions_and_bad_parameters() {
        let dac = Dac::new(DacParams {
            bits: 16,
            range_v: 5.0,
        })
        .unwrap();
        assert_eq!(dac.code_range(), (-32768, 32767));
        assert_eq!(dac.volts(-32768), -5.0);
        let err = Dac::new(DacParams {
            bits: 30,
            range_v: 10.0,
        })
        .unwrap_err();
        assert_eq!(
            err,
            DacError(OutOfRange::check("dac.bits", 30.0, 2.0, 24.0).unwrap_err())
        );
        assert!(Dac::new(DacParams {
            bits: 12,
            range_v: f64::NAN
        })
        .is_err());
    }
}
