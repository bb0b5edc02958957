//! What the runtime asks of every stage of the ring ([`Stage`]): the plant stage and the board stages
//! implement it, and the ring ([`Stages::ring`](crate::runtime::stage::ring::Stages::ring)), its workers,
//! its arming, its metrics and the run's report iterate over the four through it instead of matching each.
//!
//! A leaf of the stage room beside [`super::shared`]: the stages' files implement it, the ring and the
//! workers use it.

use deltaloop_channels::{RxStats, TxStats};

use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::faults::inject::StageFaults;
use crate::runtime::placement::NodeId;
use crate::runtime::stage::shared::{Abort, StageCounters, StageStop};
use crate::runtime::stage::tap::Tap;
use crate::runtime::time::timing::Timing;
use crate::runtime::Policy;

/// One stage of the ring: a node with its input link (from the stage before it in data-flow order) and its
/// output link (to the stage after it), stepped by a worker period after period.
///
/// Dispatch is dynamic (`&mut dyn Stage`): a worker calls [`Stage::period`] once per stage and period, and
/// the few accessors once per period; the A/B figures of the change are in `docs/runtime.md`.
pub trait Stage: Send {
    /// Which node it is.
    fn id(&self) -> NodeId;

    /// One period `k`, in the time mode of `t` (lockstep: wait for the input, whatever it takes; real time:
    /// by the release and the deadline); `begin_ns` is the worker's clock reading at the period's start
    /// (the plant's step starts there; a board's starts when its input comes).
    ///
    /// # Errors
    /// [`StageStop::PeerGone`] when lockstep cannot go on (a peer's worker ended early).
    fn period(&mut self, k: u64, t: &Timing, begin_ns: u64) -> Result<(), StageStop>;

    /// Work it does while its worker waits for the next release (real time): the plant latches the D/A
    /// values that arrived and integrates ahead; a board has none. `now_ns` is the wait's clock reading just
    /// before. Returns whether it did any.
    #[inline]
    fn idle(&mut self, _t: &Timing, _now_ns: u64) -> bool {
        false
    }

    /// Its compute time in the period it ran last, ns (its wait for input excluded).
    fn last_compute_ns(&self) -> u64;

    /// When its step began in the period it ran last (its input taken, or its wait given up), clock ns;
    /// `None` when it did not step, or when it is always released (the plant).
    #[inline]
    fn last_start_ns(&self) -> Option<u64> {
        None
    }

    /// The send instant (the upstream's stamp) and the take instant of the first frame it took off its
    /// input link in the period it ran last, stale ones included, clock ns (real time): when a worker timed
    /// by its input was due, and when it took its input. `None` when it took none (no input came, or it used
    /// one held from an earlier period), or when it is the plant.
    #[inline]
    fn first_input_ns(&self) -> Option<(u64, u64)> {
        None
    }

    /// The period of the data it worked on in its own period `k` (a chained board re-phased on a newer
    /// sample is ahead of its own count; the plant's is `k`).
    #[inline]
    fn data_period(&self, k: u64) -> u64 {
        k
    }

    /// Its counters so far.
    fn counters(&self) -> StageCounters;

    /// Sends its output link refused so far because it was full. Each stage overrides it to read its one
    /// counter: the worker asks twice a period, and the default copies all of [`Stage::counters`].
    #[inline]
    fn full_sends(&self) -> u64 {
        self.counters().full
    }

    /// Its compute time of each period, ns.
    fn compute(&self) -> &LatencyHist;

    /// Gives it the run's abort flag and its faults (none: nothing injected, nothing checked), before the
    /// run.
    fn arm(&mut self, abort: &Abort, faults: Option<Box<StageFaults>>);

    /// The faults injected into it and its log of them (none: nothing injected).
    fn faults(&self) -> Option<&StageFaults>;

    /// Whether its worker must wait for the period's release before stepping it (the plant always; boards
    /// in the pipelined policy; chained boards instead wait for their input).
    fn released(&self, policy: Policy) -> bool;

    /// Gives it its tap of `run --record`, before the run.
    fn set_tap(&mut self, tap: Tap);

    /// Its output link's sender counters (a copy).
    fn output_stats(&self) -> TxStats;

    /// Its input link's receiver statistics.
    fn input_stats(&self) -> &RxStats;

    /// Its input link's socket counters, when that link is a UDP one (`--process-link udp`).
    fn input_udp(&self) -> Option<deltaloop_channels::UdpRxStats> {
        None
    }

    /// After the run (every worker ended): takes what is still in its input link, and returns how many
    /// frames that was (they were in flight when the run ended).
    fn drain_input(&mut self) -> u64;
}
