//! What every stage of a run knows about time: the mode, the policy, the period and the clock.
//!
//! Timing contract (see `docs/runtime.md`): period `k` is released at `t_k = k Ts`. A board at depth `d`
//! processes, in period `k`, the sample taken at `t_{k-d}`: in the *chained* policy every board has depth 0
//! (encoder -> control -> dac inside the period), in the *pipelined* policy the encoder has depth 1, the
//! control board 2 and the D/A board 3 (each works on what its upstream produced in the previous period).
//! The D/A value computed from sample `s` must be latched before `t_{s+D+1}` (`D` the D/A board's depth);
//! the plant integrates each interval `[t_{k-1}, t_k]` applying every latched value from its latch instant,
//! then samples the encoders at `t_k`.

use crate::runtime::placement::NodeId;
use crate::runtime::time::clock::Clock;
use crate::runtime::time::wait::Wait;
use crate::runtime::{Mode, Overrun, Policy};

/// Everything a stage needs to know about time, shared by all workers of a run.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// Lockstep (virtual time) or real time.
    pub mode: Mode,
    /// Chained or pipelined.
    pub policy: Policy,
    /// Sampling period, ns.
    pub ts_ns: u64,
    /// The monotonic clock (real time; also used to measure compute times in lockstep).
    pub clock: Clock,
    /// Clock reading of the release of period 0, ns.
    pub t0_ns: u64,
    /// What a released worker does when it wakes up periods late.
    pub overrun: Overrun,
    /// How a worker waits for what comes next (real time): its release, or, for a chained board first
    /// on its worker, its period's release before it spins for its input.
    pub wait: Wait,
}

impl Timing {
    /// Sample instant of period `k` in the run's time base (ns since the start of period 0).
    #[inline]
    pub fn sample_ns(&self, k: u64) -> u64 {
        k * self.ts_ns
    }

    /// Clock reading at which period `k` is released.
    #[inline]
    pub fn release_ns(&self, k: u64) -> u64 {
        self.t0_ns + k * self.ts_ns
    }

    /// Now, in the run's time base (ns since the release of period 0; saturates at 0 before it).
    #[inline]
    pub fn now_run_ns(&self) -> u64 {
        self.clock.now_ns().saturating_sub(self.t0_ns)
    }

    /// How many periods after its sample a node processes it.
    pub fn depth(&self, node: NodeId) -> u64 {
        depth_of(self.policy, node)
    }
}

/// How many periods after its sample a node processes it, under `policy`.
pub fn depth_of(policy: Policy, node: NodeId) -> u64 {
    match (policy, node) {
        (_, NodeId::Plant) => 0,
        (Policy::Chained, _) => 0,
        (Policy::Pipelined, n) => n.index() as u64,
    }
}
