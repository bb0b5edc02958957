//! The driver of one sampling interval: its schedule of integration pieces and D/A latches.

use crate::delta::interval::{Interval, Latch};

use super::{DeltaPlant, SHORT_PIECE_DIVISOR};

impl DeltaPlant {
    /// Integrates one sampling interval with the D/A values latched inside it: the canonical schedule of
    /// integration pieces (see [`crate::delta::schedule`]). `latches` are in time order; each is applied at
    /// `max(at_ns, interval start, previous latch)`; those at or after the interval's end belong to a
    /// later interval and are left alone. Returns how many were applied (a prefix of `latches`).
    /// Allocation-free; does nothing more once faulted.
    pub fn advance_with_latches(&mut self, interval: Interval, latches: &[Latch]) -> usize {
        self.advance_with_latches_by::<true>(interval, latches)
    }

    /// [`DeltaPlant::advance_with_latches`] with every piece integrated by RK4, short ones too (no
    /// [`SHORT_PIECE_DIVISOR`] rule): the schedule as it was before the short-piece rule, kept so that
    /// tests compare the two and the benchmark times both. Not what a loop runs.
    pub fn advance_with_latches_rk4(&mut self, interval: Interval, latches: &[Latch]) -> usize {
        self.advance_with_latches_by::<false>(interval, latches)
    }

    pub(super) fn advance_with_latches_by<const SHORT_RULE: bool>(
        &mut self,
        interval: Interval,
        latches: &[Latch],
    ) -> usize {
        let end = interval.end_ns();
        let mut cur = interval.start_ns;
        let mut applied = 0;
        for l in latches {
            if l.at_ns >= end {
                break;
            }
            let at = l.at_ns.max(cur);
            self.advance_within_by::<SHORT_RULE>(&interval, cur, at);
            self.latch_dac_codes(l.codes);
            cur = at;
            applied += 1;
        }
        self.advance_within_by::<SHORT_RULE>(&interval, cur, end);
        applied
    }

    /// Integrates from `from_ns` to `to_ns` (clamped to the interval) with the held command, on the
    /// interval's substep grid (full substeps of `span / (periods * substeps)`, cut where `from_ns` or
    /// `to_ns` falls between two grid points). Nothing happens for an empty piece, an empty interval or a
    /// faulted plant.
    ///
    /// Each full substep and each cut piece longer than `1 / SHORT_PIECE_DIVISOR` of a full substep is one
    /// RK4 step; a cut piece at most that long is one step of the two-stage Nyström rule (two
    /// evaluations, not four: [`SHORT_PIECE_DIVISOR`]). Which rule a piece takes depends only on where it lies on the grid (an
    /// exact integer comparison), so integrate-ahead, the straight schedule and a replay agree bit for
    /// bit; an interval with no cut (a latch at its start, as in lockstep) is RK4 throughout.
    pub fn advance_within(&mut self, interval: &Interval, from_ns: u64, to_ns: u64) {
        self.advance_within_by::<true>(interval, from_ns, to_ns);
    }

    /// [`DeltaPlant::advance_within`], with the short-piece rule (`SHORT_RULE`) or RK4 for every piece
    /// (crate-visible for the tests that compare the two).
    pub(crate) fn advance_within_by<const SHORT_RULE: bool>(
        &mut self,
        interval: &Interval,
        from_ns: u64,
        to_ns: u64,
    ) {
        let (start, end) = (interval.start_ns, interval.end_ns());
        let from = from_ns.clamp(start, end) - start;
        let to = to_ns.clamp(start, end) - start;
        let m = u128::from(interval.periods) * u128::from(self.substeps);
        let span = u128::from(end - start);
        if self.fault.is_some() || to <= from || m == 0 || span == 0 {
            return;
        }
        // Positions in units of 1/m ns: grid point j is at j * span.
        let mut cur = u128::from(from) * m;
        let stop = u128::from(to) * m;
        let m_f = m as f64;
        let tm = self.motor_torques();
        let active = self.active();
        while cur < stop {
            let next = ((cur / span + 1) * span).min(stop);
            // A full substep gives `span * 1e-9 / m`, the very `dt / substeps` of `advance`.
            let len = next - cur;
            let h = len as f64 * 1e-9 / m_f;
            // `len <= span` and `span < 2^64`: no overflow.
            let ok = if SHORT_RULE && len * u128::from(SHORT_PIECE_DIVISOR) <= span {
                self.substep::<false, true>(h, &tm, active)
            } else {
                self.substep::<false, false>(h, &tm, active)
            };
            if !ok {
                return;
            }
            cur = next;
        }
    }

    /// One substep of `h` seconds by the short-piece rule whatever its length (for the tests that measure
    /// the rule's error beyond the threshold); false when it faulted.
    #[cfg(test)]
    pub(crate) fn short_substep(&mut self, h: f64) -> bool {
        let tm = self.motor_torques();
        let active = self.active();
        self.substep::<false, true>(h, &tm, active)
    }
}
