//! Per-link statistics: message counts, full events, sequence checks and hop latency.

use std::fmt;

use hdrhistogram::Histogram;

use crate::LinkKind;

/// Lowest discernible hop latency of the histogram (ns). Smaller values (including 0, as in lockstep
/// virtual time) are recorded in the lowest bucket.
pub const HOP_HIST_LOW_NS: u64 = 1;
/// Highest trackable hop latency (ns): 10 s. Larger values are clamped to it and counted in
/// [`RxStats::hop_saturated`]; they never panic and never make the histogram grow.
pub const HOP_HIST_HIGH_NS: u64 = 10_000_000_000;
/// Significant decimal digits of the hop histogram: 3 (values below 2048 ns are exact; above, the
/// relative error is at most 0.1 %).
pub const HOP_HIST_SIGFIG: u8 = 3;
/// How many sequence numbers behind the newest one [`SeqTracker`] remembers, to tell a duplicate from
/// a late (reordered) frame.
pub const SEQ_WINDOW: u64 = 64;

/// The sender's counters, returned by value from [`crate::Tx::stats`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct TxStats {
    /// Link name given to [`crate::link`].
    pub name: &'static str,
    /// Link kind.
    pub kind: LinkKind,
    /// Link capacity (messages).
    pub capacity: usize,
    /// Frames accepted by the link.
    pub sent: u64,
    /// Sends refused because the link was full (each frame was handed back in `SendError::Full`).
    pub full_events: u64,
    /// Sends refused because the receiver was gone (frame handed back in `SendError::Disconnected`).
    pub disconnected_events: u64,
}

impl TxStats {
    pub(crate) fn new(name: &'static str, kind: LinkKind, capacity: usize) -> Self {
        TxStats {
            name,
            kind,
            capacity,
            sent: 0,
            full_events: 0,
            disconnected_events: 0,
        }
    }
}

/// Sequence-number checks over a stream of frames: gaps (lost frames), duplicates and reordering,
/// in O(1) time and memory per frame (a [`SEQ_WINDOW`]-bit window behind the newest sequence number).
///
/// Rules, for a frame with sequence number `s` when the next expected number is `e` (initially 0):
/// * `s == e`: in order.
/// * `s > e`: `s - e` numbers were skipped and are counted as lost (`gaps`).
/// * `s < e` and within the window: a duplicate if `s` was already seen, otherwise a late (reordered)
///   frame, which also takes one back off `gaps` since it was not lost after all.
/// * `s < e - SEQ_WINDOW`: too old to classify, counted in `stale`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SeqTracker {
    /// Next expected sequence number (newest seen + 1; 0 before the first frame).
    pub expected: u64,
    /// Bit `i` is set when sequence number `expected - 1 - i` has been seen.
    window: u64,
    /// Sequence numbers never seen (net of late arrivals).
    pub gaps: u64,
    /// Frames whose sequence number had already been seen.
    pub duplicates: u64,
    /// Frames that arrived after a frame with a higher sequence number.
    pub reordered: u64,
    /// Frames older than the window (duplicate or late: cannot tell).
    pub stale: u64,
}

impl SeqTracker {
    /// Checks one sequence number (no allocation, no panic for any `u64`).
    #[inline]
    pub fn observe(&mut self, s: u64) {
        if s >= self.expected {
            let skipped = s - self.expected;
            self.gaps = self.gaps.saturating_add(skipped);
            let shift = skipped.saturating_add(1);
            self.window = if shift >= SEQ_WINDOW {
                0
            } else {
                self.window << shift
            };
            self.window |= 1;
            self.expected = s.saturating_add(1);
        } else {
            let age = self.expected - 1 - s;
            if age >= SEQ_WINDOW {
                self.stale = self.stale.saturating_add(1);
            } else if self.window & (1u64 << age) != 0 {
                self.duplicates = self.duplicates.saturating_add(1);
            } else {
                self.window |= 1u64 << age;
                self.reordered = self.reordered.saturating_add(1);
                self.gaps = self.gaps.saturating_sub(1);
            }
        }
    }
}

/// The receiver's statistics, borrowed from [`crate::Rx::stats`].
#[derive(Clone, Debug)]
pub struct RxStats {
    /// Link name given to [`crate::link`].
    pub name: &'static str,
    /// Link kind.
    pub kind: LinkKind,
    /// Link capacity (messages).
    pub capacity: usize,
    /// Frames taken out of the link (by `try_recv` or `recv_spin_until`; not by [`crate::Rx::drain`]).
    pub received: u64,
    /// Frames [`crate::Rx::drain`] took out of the link: once the sender has stopped, the frames that were
    /// in flight.
    pub drained: u64,
    /// Frames passed to [`crate::Rx::record`].
    pub recorded: u64,
    /// Sequence checks of the recorded frames.
    pub seq: SeqTracker,
    /// `recv_spin_until` calls that reached their deadline with no frame.
    pub timeouts: u64,
    /// Hop latencies above [`HOP_HIST_HIGH_NS`], recorded as that bound.
    pub hop_saturated: u64,
    /// Recorded frames whose `sent_ns` was later than the receive instant (clocks disagree); recorded as 0.
    pub clock_backwards: u64,
    /// Hop latency `now_ns - sent_ns` of the recorded frames (ns), bounds
    /// [`HOP_HIST_LOW_NS`]..=[`HOP_HIST_HIGH_NS`], [`HOP_HIST_SIGFIG`] digits, auto-resize off.
    pub hop_ns: Histogram<u64>,
    /// Called with each hop as recorded (`hook.1` is the argument the hook is given first, e.g. the
    /// link's index), when set ([`crate::Rx::on_hop`]): a plain function, so no allocation or lock.
    pub hop_hook: Option<HopHook>,
}

/// A function a receiver calls with each hop latency it records, ns, and the slot it was given with it.
pub type HopHook = (fn(usize, u64), usize);

impl RxStats {
    pub(crate) fn new(name: &'static str, kind: LinkKind, capacity: usize) -> Self {
        let hop_ns = Histogram::new_with_bounds(HOP_HIST_LOW_NS, HOP_HIST_HIGH_NS, HOP_HIST_SIGFIG)
            .expect("constant histogram bounds are valid");
        debug_assert!(!hop_ns.is_auto_resize());
        RxStats {
            name,
            kind,
            capacity,
            received: 0,
            drained: 0,
            recorded: 0,
            seq: SeqTracker::default(),
            timeouts: 0,
            hop_saturated: 0,
            clock_backwards: 0,
            hop_ns,
            hop_hook: None,
        }
    }

    /// Records one hop latency sample and its sequence number; no allocation, no panic.
    #[inline]
    pub(crate) fn record(&mut self, seq: u64, sent_ns: u64, now_ns: u64) -> u64 {
        self.recorded = self.recorded.saturating_add(1);
        self.seq.observe(seq);
        let mut hop = match now_ns.checked_sub(sent_ns) {
            Some(h) => h,
            None => {
                self.clock_backwards = self.clock_backwards.saturating_add(1);
                0
            }
        };
        if hop > HOP_HIST_HIGH_NS {
            self.hop_saturated = self.hop_saturated.saturating_add(1);
            hop = HOP_HIST_HIGH_NS;
        }
        // Within the fixed bounds `record` only increments a preallocated counter. It cannot fail
        // here; if it ever did, count it rather than panic.
        if self.hop_ns.record(hop).is_err() {
            self.hop_saturated = self.hop_saturated.saturating_add(1);
        }
        if let Some((f, slot)) = self.hop_hook {
            f(slot, hop);
        }
        hop
    }

    /// Zeroes every counter and the histogram (keeps name, kind, capacity and the sequence state's
    /// expected number, so a stream that continues is not reported as a gap). No allocation.
    pub fn reset(&mut self) {
        self.received = 0;
        self.drained = 0;
        self.recorded = 0;
        self.seq = SeqTracker {
            expected: self.seq.expected,
            window: self.seq.window,
            ..SeqTracker::default()
        };
        self.timeouts = 0;
        self.hop_saturated = 0;
        self.clock_backwards = 0;
        self.hop_ns.reset();
    }
}

/// One link's statistics after a run: the sender's and the receiver's counters merged, with hop
/// latency percentiles. Serializes to JSON with these field names.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LinkReport {
    /// Link name (the sender's).
    pub name: &'static str,
    /// Link kind.
    pub kind: LinkKind,
    /// Link capacity (messages).
    pub capacity: usize,
    /// Frames accepted by the link.
    pub sent: u64,
    /// Frames taken out of the link.
    pub received: u64,
    /// Frames still in the link when its receiver drained it ([`crate::Rx::drain`], after the sender
    /// stopped); 0 when it was not drained. Counted, never computed as `sent - received`: a frame lost
    /// in the link is then in no count, and `sent != received + in_flight` shows it.
    pub in_flight: u64,
    /// Sends refused because the link was full.
    pub full_events: u64,
    /// Sends refused because the receiver was gone.
    pub disconnected_events: u64,
    /// Sequence numbers never received (net of late arrivals), from the recorded frames.
    pub lost: u64,
    /// Frames received twice.
    pub duplicated: u64,
    /// Frames received after a later one.
    pub reordered: u64,
    /// Frames too old for the sequence window to classify.
    pub stale: u64,
    /// Receive deadlines missed.
    pub timeouts: u64,
    /// Number of hop latency samples recorded.
    pub hop_samples: u64,
    /// Hop latencies above 10 s, clamped.
    pub hop_saturated: u64,
    /// Frames stamped later than their receive instant.
    pub clock_backwards: u64,
    /// Smallest hop latency (ns); 0 when there are no samples.
    pub hop_min_ns: u64,
    /// Median hop latency (ns, histogram resolution); 0 when there are no samples.
    pub hop_p50_ns: u64,
    /// 99th percentile hop latency (ns); 0 when there are no samples.
    pub hop_p99_ns: u64,
    /// 99.9th percentile hop latency (ns); 0 when there are no samples.
    pub hop_p999_ns: u64,
    /// Largest hop latency (ns); 0 when there are no samples.
    pub hop_max_ns: u64,
    /// Mean hop latency (ns); 0 when there are no samples.
    pub hop_mean_ns: f64,
}

impl LinkReport {
    /// Merges the two halves' statistics. Name, kind and capacity are taken from `tx`; pass the two
    /// halves of the same link.
    pub fn new(tx: &TxStats, rx: &RxStats) -> Self {
        let h = &rx.hop_ns;
        let n = h.len();
        let q = |p: f64| if n == 0 { 0 } else { h.value_at_quantile(p) };
        LinkReport {
            name: tx.name,
            kind: tx.kind,
            capacity: tx.capacity,
            sent: tx.sent,
            received: rx.received,
            in_flight: rx.drained,
            full_events: tx.full_events,
            disconnected_events: tx.disconnected_events,
            lost: rx.seq.gaps,
            duplicated: rx.seq.duplicates,
            reordered: rx.seq.reordered,
            stale: rx.seq.stale,
            timeouts: rx.timeouts,
            hop_samples: n,
            hop_saturated: rx.hop_saturated,
            clock_backwards: rx.clock_backwards,
            hop_min_ns: if n == 0 { 0 } else { h.min() },
            hop_p50_ns: q(0.5),
            hop_p99_ns: q(0.99),
            hop_p999_ns: q(0.999),
            hop_max_ns: if n == 0 { 0 } else { h.max() },
            hop_mean_ns: if n == 0 { 0.0 } else { h.mean() },
        }
    }
}

impl fmt::Display for LinkReport {
    /// One line: `name [kind, cap N]: sent .. recv .. full .. lost .. dup .. reord .. timeouts .. hop p50/p99/max .. ns`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} [{}, cap {}]: sent {} recv {} full {} lost {} dup {} reord {} timeouts {} hop p50/p99/max {}/{}/{} ns",
            self.name,
            self.kind,
            self.capacity,
            self.sent,
            self.received,
            self.full_events,
            self.lost,
            self.duplicated,
            self.reordered,
            self.timeouts,
            self.hop_p50_ns,
            self.hop_p99_ns,
            self.hop_max_ns
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(seqs: &[u64]) -> SeqTracker {
        let mut t = SeqTracker::default();
        for &s in seqs {
            t.observe(s);
        }
        t
    }

    #[test]
    fn in_order_stream_is_clean() {
        let t = track(&(0..1000).collect::<Vec<_>>());
        assert_eq!((t.gaps, t.duplicates, t.reordered, t.stale), (0, 0, 0, 0));
        assert_eq!(t.expected, 1000);
    }

    #[test]
    fn gaps_duplicates_reordering_and_stale_are_told_apart() {
        // 0 1 [2 3 missing] 4 4(dup) 3(late) 1(dup) 5 ... 200 then 10 (stale, 190 behind)
        let mut seqs = vec![0, 1, 4, 4, 3, 1];
        seqs.extend(5..=200);
        seqs.push(10);
        let t = track(&seqs);
        assert_eq!(t.gaps, 1, "only 2 is lost: 3 came late");
        assert_eq!(t.duplicates, 2);
        assert_eq!(t.reordered, 1);
        assert_eq!(t.stale, 1);
    }

    #[test]
    fn first_frame_not_zero_counts_the_skipped_numbers() {
        let t = track(&[5, 6]);
        assert_eq!(t.gaps, 5);
    }

    #[test]
    fn extreme_sequence_numbers_do_not_panic() {
        let t = track(&[u64::MAX, 0, u64::MAX, u64::MAX - 1]);
        assert_eq!(t.gaps, u64::MAX);
        assert!(t.duplicates + t.stale + t.reordered >= 2);
    }

    #[test]
    fn a_sequence_exactly_one_window_behind_is_stale_one_less_is_a_duplicate() {
        // 0, then SEQ_WINDOW (so 0 is exactly SEQ_WINDOW behind expected-1: out of the window).
        let t = track(&[0, SEQ_WINDOW, 0]);
        assert_eq!(t.stale, 1);
        // 0, then SEQ_WINDOW - 1: 0 is age 63, still inside, seen: duplicate.
        let t = track(&[0, SEQ_WINDOW - 1, 0]);
        assert_eq!(t.duplicates, 1);
        assert_eq!(t.gaps, SEQ_WINDOW - 2);
    }

    #[test]
    fn hop_latency_percentiles_are_exact_for_small_values() {
        let mut rx = RxStats::new("t", LinkKind::Rtrb, 8);
        // hops 1..=100 ns, in a shuffled order
        for i in 0..100u64 {
            let hop = (i * 37) % 100 + 1;
            rx.record(i, 1_000, 1_000 + hop);
        }
        let tx = TxStats {
            sent: 100,
            ..TxStats::new("t", LinkKind::Rtrb, 8)
        };
        rx.received = 100;
        let r = LinkReport::new(&tx, &rx);
        assert_eq!(r.hop_samples, 100);
        assert_eq!(r.hop_min_ns, 1);
        assert_eq!(r.hop_p50_ns, 50);
        assert_eq!(r.hop_p99_ns, 99);
        assert_eq!(r.hop_max_ns, 100);
        assert!((r.hop_mean_ns - 50.5).abs() < 1e-9);
        assert_eq!(r.lost, 0);
    }

    #[test]
    fn saturation_and_backwards_clock_are_counted_not_panics() {
        let mut rx = RxStats::new("t", LinkKind::Rtrb, 8);
        let cap = rx.hop_ns.distinct_values();
        // each returns the hop as the histogram holds it
        assert_eq!(rx.record(0, 0, u64::MAX), HOP_HIST_HIGH_NS); // ~584 years
        assert_eq!(rx.record(1, 500, 100), 0); // sent after received
        assert_eq!(rx.record(2, 0, HOP_HIST_HIGH_NS), HOP_HIST_HIGH_NS); // exactly the bound
        assert_eq!(rx.hop_saturated, 1);
        assert_eq!(rx.clock_backwards, 1);
        assert_eq!(rx.hop_ns.len(), 3);
        assert_eq!(rx.hop_ns.distinct_values(), cap, "histogram must not grow");
        assert!(rx.hop_ns.max() >= HOP_HIST_HIGH_NS);
        assert!(rx.hop_ns.max() <= HOP_HIST_HIGH_NS + HOP_HIST_HIGH_NS / 1000);
    }

    #[test]
    fn reset_keeps_the_stream_position() {
        let mut rx = RxStats::new("t", LinkKind::Rtrb, 8);
        for i in 0..10 {
            rx.record(i, 0, 5);
        }
        rx.reset();
        rx.record(10, 0, 5);
        assert_eq!(rx.seq.gaps, 0);
        assert_eq!(rx.recorded, 1);
        assert_eq!(rx.hop_ns.len(), 1);
    }
}
