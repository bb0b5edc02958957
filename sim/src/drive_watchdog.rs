//! The drive's own watchdog: a servo amplifier that disables its output when no new D/A value has come
//! for its timeout (as real drives do, with the timeout stated in ms), independent of the controller-side
//! watchdog on the D/A board. It brings the safe state even when the worker that runs the D/A board is
//! the one that stalls.
//!
//! The watchdog only keeps time; the plant's integrator asks it, for each stretch it integrates, whether
//! the output is disabled inside it ([`DriveWatchdog::expiry_in`]) and integrates up to that instant,
//! disables the output ([`DriveWatchdog::trip`]) and goes on with zero volts.

/// Errors in the drive watchdog's configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveWatchdogError {
    /// The timeout must be positive.
    /// (Its message is the workspace's one range error, [`deltaloop_number::OutOfRange`].)
    #[error("{}", deltaloop_number::OutOfRange::new(
        "drive watchdog timeout ",
        *timeout_ns,
        deltaloop_number::Bound::Above(0u32.into()),
    )
    .unit(" ns"))]
    Timeout {
        /// The value given, ns.
        timeout_ns: u64,
    },
}

/// A drive's watchdog, in integer ns of the run's time base.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveWatchdog {
    timeout_ns: u64,
    /// Instant of the last new D/A value, ns (`None` before the first: the output starts at zero).
    last_ns: Option<u64>,
    enabled: bool,
    trips: u64,
}

impl DriveWatchdog {
    /// A watchdog that disables the output `timeout_ns` after the last new value.
    ///
    /// # Errors
    /// [`DriveWatchdogError::Timeout`] for a zero timeout.
    pub fn new(timeout_ns: u64) -> Result<Self, DriveWatchdogError> {
        if timeout_ns == 0 {
            return Err(DriveWatchdogError::Timeout { timeout_ns });
        }
        Ok(Self {
            timeout_ns,
            last_ns: None,
            enabled: false,
            trips: 0,
        })
    }

    /// The timeout, ns.
    pub fn timeout_ns(&self) -> u64 {
        self.timeout_ns
    }

    /// A new D/A value came at `at_ns`: the output is enabled and the timer restarts.
    #[inline]
    pub fn fed(&mut self, at_ns: u64) {
        self.last_ns = Some(at_ns);
        self.enabled = true;
    }

    /// The instant in `(from_ns, to_ns]` at which the output is disabled, if it is enabled and the timeout
    /// ends in that stretch (an expiry at or before `from_ns` was already due: it is returned as `from_ns`).
    #[inline]
    pub fn expiry_in(&self, from_ns: u64, to_ns: u64) -> Option<u64> {
        let last = self.last_ns?;
        if !self.enabled {
            return None;
        }
        let at = last.saturating_add(self.timeout_ns).max(from_ns);
        (at <= to_ns).then_some(at)
    }

    /// Disables the output (the caller puts zero volts on the amplifier) and counts a trip.
    #[inline]
    pub fn trip(&mut self) {
        if self.enabled {
            self.enabled = false;
            self.trips += 1;
        }
    }

    /// Whether the output is enabled.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Times the output was disabled.
    pub fn trips(&self) -> u64 {
        self.trips
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disables_exactly_one_timeout_after_the_last_value_and_rearms() {
        let mut w = DriveWatchdog::new(1_000).unwrap();
        assert_eq!(
            w.expiry_in(0, 10_000),
            None,
            "nothing to disable before the first value"
        );
        w.fed(500);
        assert_eq!(w.expiry_in(500, 1_499), None);
        assert_eq!(w.expiry_in(1_000, 2_000), Some(1_500));
        w.fed(1_200);
        assert_eq!(
            w.expiry_in(1_200, 2_000),
            None,
            "fed again: the timer restarted"
        );
        assert_eq!(w.expiry_in(2_000, 3_000), Some(2_200));
        w.trip();
        w.trip();
        assert_eq!((w.enabled(), w.trips()), (false, 1));
        assert_eq!(w.expiry_in(2_200, 9_000), None, "disabled stays disabled");
        w.fed(9_000);
        assert!(w.enabled());
    }

    #[test]
    fn zero_timeout_is_refused() {
        assert!(DriveWatchdog::new(0).is_err());
    }
}
