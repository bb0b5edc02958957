//! Board 3 of the paper: the D/A output board.

use crate::messages::{Commands, DacCodes, JOINTS};
use crate::node::{Node, Tick};
use deltaloop_number::{Bound, OutOfRange};

/// Errors in the D/A board's configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DacBoardError {
    /// Resolution outside 2..=24 bits (`D/A resolution 30 bits is out of range: ...`).
    #[error(transparent)]
    Bits(OutOfRange),
    /// Range not finite and positive (`D/A range 0 V is out of range: ...`).
    #[error(transparent)]
    Range(OutOfRange),
    /// The watchdog needs at least one period (`watchdog of 0 periods is out of range: ...`).
    #[error(transparent)]
    Watchdog(OutOfRange),
}

/// What the D/A board counted over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct DacBoardStats {
    /// Fresh commands converted.
    pub commands: u64,
    /// Joint-samples whose command was outside the converter's range and was clipped.
    pub saturated: u64,
    /// Joint-samples whose command was not finite (the previous code was held).
    pub non_finite: u64,
    /// Periods with no fresh command (the output was held).
    pub held: u64,
    /// Times the watchdog tripped (a run of `watchdog_periods` periods with no fresh command).
    pub watchdog_trips: u64,
}

/// The D/A board: commands (V) -> bipolar converter codes, with saturation and hold, and a watchdog.
///
/// Codes follow `deltaloop_sim::dac`: `volts = code * range_v / 2^(bits-1)`, codes in
/// `[-2^(bits-1), 2^(bits-1) - 1]`; a command is rounded to the nearest code. With no fresh command the board
/// holds its last codes (as the hardware latch would), and after `watchdog_periods` periods in a row without
/// one it writes zero volts (marked [`DacCodes::watchdog_zero`]: no sample's value) and counts a trip; it
/// stays at zero until a fresh command comes. The board counts periods; the runtime turns the watchdog's
/// time (`loop.watchdog_ms`) into periods of the run's Ts.
#[derive(Debug, Clone)]
pub struct DacBoard {
    codes_per_volt: f64,
    min_code: i32,
    max_code: i32,
    watchdog_periods: u32,
    silent_periods: u32,
    tripped: bool,
    last: DacCodes,
    stats: DacBoardStats,
}

impl DacBoard {
    /// A board for a `bits`-bit converter spanning `[-range_v, range_v)`, whose watchdog trips after
    /// `watchdog_periods` periods with no fresh command.
    ///
    /// # Errors
    /// [`DacBoardError`] naming the bad value.
    pub fn new(bits: u32, range_v: f64, watchdog_periods: u32) -> Result<Self, DacBoardError> {
        OutOfRange::test(
            "D/A resolution ",
            bits,
            " bits",
            Bound::Within(2u32.into(), 24u32.into()),
            "",
        )
        .map_err(DacBoardError::Bits)?;
        OutOfRange::test("D/A range ", range_v, " V", Bound::FinitePositive, "")
            .map_err(DacBoardError::Range)?;
        OutOfRange::test(
            "watchdog of ",
            watchdog_periods,
            " periods",
            Bound::AtLeast(1u32.into()),
            "",
        )
        .map_err(DacBoardError::Watchdog)?;
        let half = 1i32 << (bits - 1);
        Ok(Self {
            codes_per_volt: f64::from(half) / range_v,
            min_code: -half,
            max_code: half - 1,
            watchdog_periods,
            silent_periods: 0,
            tripped: false,
            last: DacCodes::default(),
            stats: DacBoardStats::default(),
        })
    }

    /// The code that outputs zero volts.
    pub const ZERO: DacCodes = DacCodes {
        codes: [0; JOINTS],
        watchdog_zero: false,
    };

    /// What the board counted.
    pub fn stats(&self) -> DacBoardStats {
        self.stats
    }

    /// Its watchdog, periods without a fresh command.
    pub fn watchdog_periods(&self) -> u32 {
        self.watchdog_periods
    }

    /// The codes it is holding now.
    pub fn last_codes(&self) -> DacCodes {
        self.last
    }

    /// The code for `volts`, clipped to the converter's range; `None` for a non-finite command.
    fn code(&self, volts: f64) -> Option<(i32, bool)> {
        if !volts.is_finite() {
            return None;
        }
        let c = (volts * self.codes_per_volt).round();
        if c < f64::from(self.min_code) {
            Some((self.min_code, true))
        } else if c > f64::from(self.max_code) {
            Some((self.max_code, true))
        } else {
            Some((c as i32, false))
        }
    }
}

impl Node for DacBoard {
    type In = Commands;
    type Out = DacCodes;

    /// Writes zero volts: the end of a run (or an emergency stop) leaves the outputs at zero.
    fn stop(&mut self, out: &mut DacCodes) -> bool {
        self.last = Self::ZERO;
        *out = self.last;
        true
    }

    fn step(&mut self, _tick: Tick, input: Option<&Commands>, out: &mut DacCodes) -> bool {
        match input {
            Some(cmd) => {
                self.stats.commands += 1;
                self.silent_periods = 0;
                self.tripped = false;
                self.last.watchdog_zero = false;
                for j in 0..JOINTS {
                    match self.code(cmd.u_v[j]) {
                        Some((c, clipped)) => {
                            self.last.codes[j] = c;
                            self.stats.saturated += u64::from(clipped);
                        }
                        None => self.stats.non_finite += 1,
                    }
                }
                *out = self.last;
                true
            }
            None => {
                self.stats.held += 1;
                self.silent_periods = self.silent_periods.saturating_add(1);
                if !self.tripped && self.silent_periods >= self.watchdog_periods {
                    self.tripped = true;
                    self.stats.watchdog_trips += 1;
                    self.last = DacCodes {
                        watchdog_zero: true,
                        ..Self::ZERO
                    };
                    *out = self.last;
                    return true;
                }
                false
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(u: [f64; 3]) -> Commands {
        Commands { u_v: u }
    }

    #[test]
    fn converts_rounds_and_saturates() {
        let mut b = DacBoard::new(12, 10.0, 3).unwrap();
        let mut out = DacCodes::default();
        assert!(b.step(Tick::default(), Some(&cmd([1.0, -10.5, 12.0])), &mut out));
        // 1 V = 204.8 codes -> 205; -10.5 V clips to -2048; 12 V clips to 2047
        assert_eq!(out.codes, [205, -2048, 2047]);
        assert_eq!(b.stats().saturated, 2);
    }

    #[test]
    fn non_finite_command_holds_the_previous_code() {
        let mut b = DacBoard::new(12, 10.0, 3).unwrap();
        let mut out = DacCodes::default();
        b.step(Tick::default(), Some(&cmd([1.0, 1.0, 1.0])), &mut out);
        b.step(
            Tick::default(),
            Some(&cmd([f64::NAN, 2.0, f64::INFINITY])),
            &mut out,
        );
        assert_eq!(out.codes, [205, 410, 205]);
        assert_eq!(b.stats().non_finite, 2);
    }

    /// No fresh command: hold for watchdog-1 periods, then zero and one trip; a fresh command re-arms it.
    #[test]
    fn watchdog_trips_after_its_periods_and_rearms() {
        let mut b = DacBoard::new(12, 10.0, 3).unwrap();
        let mut out = DacCodes::default();
        b.step(Tick::default(), Some(&cmd([5.0; 3])), &mut out);
        assert!(!b.step(Tick::default(), None, &mut out));
        assert!(!b.step(Tick::default(), None, &mut out));
        assert_eq!(b.last_codes().codes, [1024; 3], "held");
        assert!(b.step(Tick::default(), None, &mut out), "trip writes zero");
        assert_eq!(out.codes, DacBoard::ZERO.codes);
        assert!(
            out.watchdog_zero,
            "the trip's zero is marked as no sample's value"
        );
        for _ in 0..10 {
            assert!(!b.step(Tick::default(), None, &mut out));
        }
        assert_eq!(b.stats().watchdog_trips, 1);
        b.step(Tick::default(), Some(&cmd([5.0; 3])), &mut out);
        assert!(!out.watchdog_zero, "a command's codes are a sample's value");
        for _ in 0..3 {
            b.step(Tick::default(), None, &mut out);
        }
        assert_eq!(b.stats().watchdog_trips, 2);
        assert_eq!(b.stats().held, 16); // 2 held + 11 silent from the trip on + 3
    }
}
