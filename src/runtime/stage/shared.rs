//! What every stage of a run shares: its counters, why it stops, the run's abort flag and the lockstep wait
//! for a frame.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use deltaloop_channels::{Frame, Rx, SendError, Tx};

use crate::runtime::faults::inject::{Due, StageFaults, NOTICE_NS};
use crate::runtime::placement::NodeId;
use crate::runtime::stage::tap::Sent;
use crate::runtime::time::clock::Clock;

/// Counters of one stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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
    /// Frames of its input link lost by design: taken off the ring and discarded unrecorded, standing for
    /// a wire that loses them (an injected `drop:`). The ledger counts them apart from the received ones.
    pub dropped: u64,
    /// Lockstep notices taken off its input link (see [`NOTICE_NS`]): frames that carry no sample, set
    /// aside (neither used nor stale); the ledger takes them out of the frames a board used.
    pub notices: u64,
    /// Injected duplicate copies taken off its input link: recorded (the link's sequence check sees them
    /// twice), then set aside; the ledger takes them out of the frames a board used.
    pub copies: u64,
    /// Frames it offered to its output link that are no step's output: lockstep notices and injected
    /// duplicate copies, sent or refused. The ledger takes them out of the frames a board sent.
    pub extras_out: u64,
}

/// Why a stage could not go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StageStop {
    /// A peer stage is gone (its worker ended early); lockstep cannot go on without it.
    PeerGone,
}

/// A flag every stage of a run shares: set when a worker's step panicked, it ends the lockstep waits.
/// Relaxed loads and stores: why they suffice is written at
/// [`Shared`](crate::runtime::stage::worker::Shared) (the run's shared state, its stop and this flag).
pub type Abort = SharedCell<AtomicBool>;

/// An atomic of a run's shared state: owned by this process (threads), or in the mapping the parent of a
/// process run shares with its worker processes (`crate::runtime::process`), which lives as long as the
/// worker process does. Either way a plain reference to the atomic: the loop reads it as it reads any.
#[derive(Debug)]
pub enum SharedCell<T: 'static> {
    /// In this process's memory.
    Own(Arc<T>),
    /// In a mapping that is never unmapped while the process lives.
    Mapped(&'static T),
}

impl<T> std::ops::Deref for SharedCell<T> {
    type Target = T;
    #[inline]
    fn deref(&self) -> &T {
        match self {
            SharedCell::Own(a) => a,
            SharedCell::Mapped(r) => r,
        }
    }
}

impl<T> Clone for SharedCell<T> {
    fn clone(&self) -> Self {
        match self {
            SharedCell::Own(a) => SharedCell::Own(a.clone()),
            SharedCell::Mapped(r) => SharedCell::Mapped(r),
        }
    }
}

impl<T: Default> Default for SharedCell<T> {
    fn default() -> Self {
        SharedCell::Own(Arc::default())
    }
}

impl<T> SharedCell<T> {
    /// `value`, owned here.
    pub fn own(value: T) -> Self {
        SharedCell::Own(Arc::new(value))
    }
}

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

/// What a stage does with a frame it took off its input link, by the faults it has (none: always
/// [`Screened::Take`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Screened {
    /// A lockstep notice: the upstream had nothing for this sample (see [`NOTICE_NS`]); never recorded.
    Notice,
    /// Lost on the wire by an injected drop: never recorded (the link sees a gap), counted in
    /// [`StageCounters::dropped`].
    Dropped,
    /// The frame before it again (an injected duplicate): recorded, then discarded.
    Duplicate,
    /// A frame to use.
    Take,
}

/// Screens `frame`, taken off the link in the stage's period `k`: the one place the notice, the injected
/// drop and the duplicate are told from a frame to take. A notice, a dropped frame and a duplicate copy are
/// counted here ([`StageCounters::notices`], [`StageCounters::dropped`], [`StageCounters::copies`]); the caller
/// records a duplicate (it is a frame the link delivered) and decides what each outcome means to it.
#[inline]
pub fn screen<T>(
    faults: &mut Option<Box<StageFaults>>,
    counters: &mut StageCounters,
    frame: &Frame<T>,
    k: u64,
) -> Screened {
    let Some(f) = faults.as_mut() else {
        return Screened::Take;
    };
    if frame.sent_ns == NOTICE_NS {
        counters.notices += 1;
        return Screened::Notice;
    }
    if f.drop_frame(frame.sample_ns, k) {
        counters.dropped += 1;
        return Screened::Dropped;
    }
    if f.duplicate(frame.seq, k, frame.sample_ns) {
        counters.copies += 1;
        return Screened::Duplicate;
    }
    Screened::Take
}

/// Does what an injection makes due on `node` in its period `k`: spins its stall from `start_ns` (the
/// step's start), then panics if one is due: an unwinding panic, as a bug's would be, without the panic
/// hook's printing (and its backtrace, tens of ms) before the worker catches it; the report carries the
/// message.
#[inline]
pub fn act_due(due: Due, node: NodeId, k: u64, clock: &Clock, start_ns: u64) {
    if due.stall_ns > 0 {
        clock.spin_until(start_ns + due.stall_ns);
    }
    if due.panic {
        std::panic::resume_unwind(Box::new(format!("injected panic: {node} at period {k}")));
    }
}

/// Sends `payload`, the output for `sample_ns`, at `now_ns`, and once more with the same sequence number
/// when an injected duplicate is due (`twice`: the copy is counted in [`StageCounters::extras_out`]);
/// counts a send refused by a full link or a gone receiver.
/// Returns what became of the first send, as the stage's tap records it.
#[inline]
pub fn send_counted<T: Copy + Send + 'static>(
    tx: &mut Tx<T>,
    counters: &mut StageCounters,
    payload: T,
    sample_ns: u64,
    now_ns: u64,
    twice: bool,
) -> Sent {
    match tx.send_payload(payload, sample_ns, now_ns) {
        Ok(seq) => {
            if twice {
                counters.extras_out += 1;
                // the same frame again, with the same sequence number
                let frame = Frame {
                    seq,
                    sample_ns,
                    sent_ns: now_ns,
                    payload,
                };
                if tx.try_send(frame).is_err() {
                    counters.full += 1;
                }
            }
            Sent::Sent
        }
        Err(SendError::Full(_)) => {
            counters.full += 1;
            Sent::Full
        }
        Err(SendError::Disconnected(_)) => {
            counters.disconnected += 1;
            Sent::Gone
        }
    }
}
