//! What every stage of a run shares: its counters, why it stops, the run's abort flag and the lockstep wait
//! for a frame.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use deltaloop_channels::{Frame, Rx};

/// Counters of one stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageCounters {
    /// Periods stepped.
    pub steps: u64,
    /// Periods whose input did not come by its deadline (the node stepped without it).
    pub missed_inputs: u64,
    /// Periods whose output was sent after the period's deadline.
    pub overruns: u64,
    /// Frames discarded unused: received for an older sample than expected (or held for a later period
    /// the run did not reach).
    pub stale: u64,
    /// Samples a board never got (lost upstream) and skipped over to a newer one.
    pub skipped_samples: u64,
    /// Sends refused because the link was full.
    pub full: u64,
    /// The link's other end vanished.
    pub disconnected: u64,
}

/// Why a stage could not go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageStop {
    /// A peer stage is gone (its worker ended early); lockstep cannot go on without it.
    PeerGone,
}

/// A flag every stage of a run shares: set when a worker's step panicked, it ends the lockstep waits.
pub type Abort = Arc<AtomicBool>;

/// Spins until a frame comes; `None` once the sender is gone and the link is empty.
///
/// Lockstep has no deadlines, so after a while of spinning it yields the core (a system call, allowed here:
/// lockstep is virtual time): on a machine with more runnable threads than cores the peer it waits for may
/// be descheduled, and spinning would only hold it off.
/// `abort` set (a worker's step panicked) ends the wait with `None` too: the peer will never send.
pub fn spin_recv_lockstep<T: Copy + Send + 'static>(
    rx: &mut Rx<T>,
    abort: &AtomicBool,
) -> Option<Frame<T>> {
    let mut spins: u32 = 0;
    loop {
        if let Some(f) = rx.try_recv() {
            return Some(f);
        }
        spins = spins.saturating_add(1);
        if spins.is_multiple_of(1024) {
            if rx.is_abandoned() {
                return rx.try_recv();
            }
            if abort.load(Ordering::Relaxed) {
                return None;
            }
        }
        if spins > LOCKSTEP_SPINS_BEFORE_YIELD {
            std::thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Spins of a lockstep wait before it starts yielding the core.
const LOCKSTEP_SPINS_BEFORE_YIELD: u32 = 20_000;
