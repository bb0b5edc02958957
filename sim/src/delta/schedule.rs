//! The one canonical schedule of integration pieces of a sampled plant: a sampling interval on its substep
//! grid, the D/A latches that fall inside it, and integrate-ahead (integrate the rest of the interval as
//! soon as a value is latched, redo from a later latch).
//!
//! The grid: an interval of `periods` sampling periods from `start_ns` holds `periods * substeps` RK4
//! substeps of `h = periods * period_ns / (periods * substeps)` (substeps are per period, not per call: a
//! gap of N periods after a stall is integrated with N times the substeps). A latch at an instant between
//! two grid points splits that substep in two; every other substep is a full one. A cut piece at most
//! 1/[`SHORT_PIECE_DIVISOR`](super::plant::SHORT_PIECE_DIVISOR) of a substep long takes the two-stage
//! Nyström rule instead of RK4 (half the evaluations, the same result to rounding: see
//! [`DeltaPlant::advance_within`]), decided by its place on the grid alone. The state at the end of
//! an interval therefore depends only on the interval, the held value at its start and the latches, not on
//! the order in which its pieces were computed: [`IntegrateAhead`] gives bit for bit what
//! [`DeltaPlant::advance_with_latches`] gives (tested), so lockstep, real time and a replay share it.
//!
//! A latch with no substep split (at the interval's start, as in lockstep) gives exactly
//! `latch_dac_codes` followed by `advance(period)`.

use super::interval::{Interval, Latch};
use super::plant::{Checkpoint, DeltaPlant};
use crate::drive_watchdog::DriveWatchdog;

/// What [`IntegrateAhead::latch_watched`] did: the instant the drive's watchdog disabled the amplifier
/// before the latch, if it did, and the instant the value was applied (`None`: it belongs to a later
/// interval).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Watched {
    /// The watchdog's zero volts, latched at this instant, ns.
    pub tripped_ns: Option<u64>,
    /// The value, applied at this instant, ns.
    pub latched_ns: Option<u64>,
}

/// The latches of an interval integrated at once (lockstep) behind the drive's watchdog (none: the
/// amplifier holds its input for ever): `latch`, the value latched in it if one came (it feeds the
/// watchdog at its instant), then the watchdog's zero volts where it expires inside the interval (one
/// timeout after the last value it was fed; never while values come every period and the timeout is
/// longer than a period), tripping it. Returns the latches in order, for
/// [`DeltaPlant::advance_with_latches`], and how many there are.
pub fn watched_latches(
    interval: Interval,
    latch: Option<Latch>,
    mut watchdog: Option<&mut DriveWatchdog>,
) -> ([Latch; 2], usize) {
    let end = interval.end_ns();
    let mut latches = [Latch::default(); 2];
    let mut n = 0;
    if let Some(l) = latch {
        if let Some(w) = watchdog.as_deref_mut() {
            w.fed(l.at_ns);
        }
        latches[n] = l;
        n += 1;
    }
    if let Some(w) = watchdog {
        if let Some(at) = w.expiry_in(interval.start_ns, end).filter(|&at| at < end) {
            w.trip();
            latches[n] = Latch {
                at_ns: at,
                codes: [0; 3],
            };
            n += 1;
        }
    }
    (latches, n)
}

/// Integrate-ahead over one interval. [`IntegrateAhead::latch`] integrates from the last latch (or the
/// interval's start) to this one with the value held until then, saves the state there, latches, and
/// integrates on to the interval's end, so that the sample at the end is ready before the release; a later
/// latch in the same interval restores the saved state and redoes the rest from it.
/// [`IntegrateAhead::finish`] integrates with the held value when no latch came.
#[derive(Debug, Clone, Copy)]
pub struct IntegrateAhead {
    interval: Interval,
    base: Checkpoint,
    base_ns: u64,
    integrated: bool,
}

impl IntegrateAhead {
    /// Starts the interval with the plant as it is (at the interval's start).
    pub fn begin(plant: &DeltaPlant, interval: Interval) -> IntegrateAhead {
        IntegrateAhead {
            interval,
            base: plant.checkpoint(),
            base_ns: interval.start_ns,
            integrated: false,
        }
    }

    /// The interval.
    pub fn interval(&self) -> Interval {
        self.interval
    }

    /// Whether the plant already stands at the interval's end (its sample is ready).
    pub fn is_integrated(&self) -> bool {
        self.integrated
    }

    /// A latch: applied at `max(latch.at_ns, last latch or start)`, the rest of the interval integrated
    /// with it. Returns that instant, or `None` (and does nothing) when the latch is at or after the
    /// interval's end: it belongs to a later interval.
    pub fn latch(&mut self, plant: &mut DeltaPlant, latch: Latch) -> Option<u64> {
        let end = self.interval.end_ns();
        if latch.at_ns >= end {
            return None;
        }
        let at = latch.at_ns.max(self.base_ns);
        if self.integrated {
            plant.restore(&self.base);
        }
        plant.advance_within(&self.interval, self.base_ns, at);
        plant.latch_dac_codes(latch.codes);
        self.base = plant.checkpoint();
        self.base_ns = at;
        plant.advance_within(&self.interval, at, end);
        self.integrated = true;
        Some(at)
    }

    /// Latches the drive's watchdog's zero volts into the interval where the watchdog expires in it before
    /// `before_ns` (one timeout after the last value it was fed), and trips it. Returns the expiry
    /// instant when it did.
    pub fn trip_watchdog(
        &mut self,
        plant: &mut DeltaPlant,
        watchdog: &mut DriveWatchdog,
        before_ns: u64,
    ) -> Option<u64> {
        let end = self.interval.end_ns();
        let at = watchdog.expiry_in(self.interval.start_ns, before_ns.min(end))?;
        let zero = Latch {
            at_ns: at,
            codes: [0; 3],
        };
        if at < end && self.latch(plant, zero).is_some() {
            watchdog.trip();
            return Some(at);
        }
        None
    }

    /// [`IntegrateAhead::latch`] behind the drive's watchdog (none: the amplifier holds its input for
    /// ever): where the watchdog disables the amplifier before the latch, zero volts are latched at that
    /// instant first, through the same schedule; a value applied feeds the watchdog.
    pub fn latch_watched(
        &mut self,
        plant: &mut DeltaPlant,
        watchdog: Option<&mut DriveWatchdog>,
        latch: Latch,
    ) -> Watched {
        let Some(w) = watchdog else {
            return Watched {
                tripped_ns: None,
                latched_ns: self.latch(plant, latch),
            };
        };
        let tripped_ns = self.trip_watchdog(plant, w, latch.at_ns);
        let latched_ns = self.latch(plant, latch);
        if let Some(at) = latched_ns {
            w.fed(at);
        }
        Watched {
            tripped_ns,
            latched_ns,
        }
    }

    /// Brings the plant to the interval's end: with the held value if no latch came, else nothing to do.
    pub fn finish(&mut self, plant: &mut DeltaPlant) {
        if !self.integrated {
            plant.advance_within(&self.interval, self.base_ns, self.interval.end_ns());
            self.integrated = true;
        }
    }

    /// [`IntegrateAhead::finish`] behind the drive's watchdog (none: the amplifier holds its input for
    /// ever): where the watchdog expires inside what is left of the interval, its zero volts are latched
    /// there first, tripping it. Returns the instant of that zero when it did.
    pub fn finish_watched(
        &mut self,
        plant: &mut DeltaPlant,
        watchdog: Option<&mut DriveWatchdog>,
    ) -> Option<u64> {
        let tripped_ns = watchdog.and_then(|w| self.trip_watchdog(plant, w, u64::MAX));
        self.finish(plant);
        tripped_ns
    }
}
