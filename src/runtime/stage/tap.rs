//! A stage's tap: what real time decided, as each stage saw it ([`Ev`]), pushed into a preallocated ring
//! per stage without allocation, lock or system call, and drained off the real-time threads by the
//! recorder (`capture::record`) or the streamed trace (`export::mcap_stream`). The figures a stage
//! measured for its histograms (a step's compute time, a frame's hop) ride along in the events; a
//! streamed trace's taps are [`timed_taps`], which also get an [`Ev::Hop`] per frame a stage's receiver
//! recorded. A record keeps no time: its codec leaves the figures out, and its taps get no hops.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Events each stage's ring holds (about 0.8 s of a 50 us loop at the plant's 4 events a period).
pub const RING_EVENTS: usize = 1 << 16;
/// Sources: the stages in data-flow order (plant, encoder, control, dac), as [`crate::runtime::NodeId::index`].
pub const SOURCES: usize = 4;

/// What a board did with its step's output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sent {
    /// Nothing fresh: nothing sent.
    Held,
    /// Fresh and sent.
    Sent,
    /// Fresh, refused by a full link.
    Full,
    /// Fresh, the link's other end gone.
    Gone,
}

/// One decision of real time, as a stage saw it. Instants are ns in the loop's time base.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ev {
    /// A board stepped: in its own period `k`, as effective period `ke`, for sample `sample_ns`, with the
    /// input of sample `input_ns` (none: it stepped without one), and what became of its output.
    Step {
        /// The worker's period.
        k: u64,
        /// The board's effective period (the tick it was given).
        ke: u64,
        /// The sample instant it worked on (its output's label), ns.
        sample_ns: u64,
        /// The sample instant of the input it had, ns.
        input_ns: Option<u64>,
        /// Its output.
        out: Sent,
        /// Its compute time, ns: the value its compute histogram recorded for this step (not in a
        /// record: a decoded step has 0).
        step_ns: u64,
        /// The hop of its input's frame, ns: the value the receiver's hop histogram recorded when the
        /// frame was taken (this period, or an earlier one for a frame held for this one); none without
        /// an input (and in a decoded record).
        hop_ns: Option<u64>,
    },
    /// The plant began integrating an interval of `periods` periods from `start_ns`.
    Begin {
        /// Its start, ns.
        start_ns: u64,
        /// Periods it spans.
        periods: u64,
    },
    /// The plant latched `codes` at `at_ns` in the open interval: a D/A frame of sample `sample_ns`, or
    /// (none) the drive watchdog's zero.
    Latch {
        /// The instant, ns.
        at_ns: u64,
        /// The D/A codes.
        codes: [i32; 3],
        /// The D/A frame's sample instant, ns (none: the drive watchdog's zero volts).
        sample_ns: Option<u64>,
    },
    /// The open interval was integrated to its end.
    End,
    /// The plant sampled its encoders in period `k` and sent the counts (or the link refused them).
    Sample {
        /// The period.
        k: u64,
        /// Whether the link took them.
        sent: bool,
        /// The plant's compute time of the period, ns: the value its compute histogram recorded (not in
        /// a record: a decoded sample has 0).
        step_ns: u64,
    },
    /// A stage's receiver recorded a frame (taken, stale or a copy: each frame its link's hop histogram
    /// counts): its sequence number, its sample instant and its hop as the histogram holds it. Only
    /// `timed_taps` (a streamed trace's) get these; never in a record.
    Hop {
        /// The frame's sequence number on its link.
        seq: u64,
        /// The frame's sample instant, ns.
        sample_ns: u64,
        /// Send to receipt, ns (clamped as the histogram clamps it).
        hop_ns: u64,
    },
}

/// A stage's end of its ring (of [`Ev`]; or of another `Copy` value, as the control stage's rows for a
/// streamed trace, `ring`).
pub struct Tap<T = Ev> {
    tx: rtrb::Producer<T>,
    lost: Arc<AtomicU64>,
    wait_for_room: bool,
    timed: bool,
}

impl Tap {
    /// Pushes [`Ev::Hop`] of a frame its stage's receiver recorded, if this tap takes hops
    /// (`timed_taps`; a record's does not): no allocation, no lock, no system call.
    #[inline]
    pub fn hop(&mut self, seq: u64, sample_ns: u64, hop_ns: u64) {
        if self.timed {
            self.push(Ev::Hop {
                seq,
                sample_ns,
                hop_ns,
            });
        }
    }
}

impl<T: Copy> Tap<T> {
    /// Pushes an event: no allocation, no lock, no system call. A full ring loses it (counted), unless the
    /// tap waits for room (lockstep: virtual time, the recorder catches up).
    #[inline]
    pub fn push(&mut self, ev: T) {
        if self.tx.push(ev).is_ok() {
            return;
        }
        if self.wait_for_room {
            while !self.tx.is_abandoned() {
                std::thread::yield_now();
                if self.tx.push(ev).is_ok() {
                    return;
                }
            }
        }
        self.lost.fetch_add(1, Ordering::Relaxed);
    }
}

/// The recorder's end of the four rings.
pub struct Drain {
    pub(crate) rx: [rtrb::Consumer<Ev>; SOURCES],
    pub(crate) lost: Arc<AtomicU64>,
}

/// The four taps (plant, encoder, control, dac) and their drain, as a record takes them (no
/// [`Ev::Hop`]). The rings are allocated and touched here, before the run. `wait_for_room`: lockstep (a
/// full ring waits instead of losing the event).
pub fn taps(wait_for_room: bool) -> ([Tap; SOURCES], Drain) {
    four(wait_for_room, false)
}

/// [`taps`], each also taking an [`Ev::Hop`] per frame its stage's receiver records: a streamed trace's.
pub fn timed_taps(wait_for_room: bool) -> ([Tap; SOURCES], Drain) {
    four(wait_for_room, true)
}

fn four(wait_for_room: bool, timed: bool) -> ([Tap; SOURCES], Drain) {
    let lost = Arc::new(AtomicU64::new(0));
    let mk = || {
        let (mut tx, mut rx) = rtrb::RingBuffer::<Ev>::new(RING_EVENTS);
        // touch every slot, so that no page fault waits in the loop
        while tx.push(Ev::End).is_ok() {}
        while rx.pop().is_ok() {}
        (tx, rx)
    };
    let [(a, ra), (b, rb), (c, rc), (d, rd)] = [mk(), mk(), mk(), mk()];
    let tap = |tx| Tap {
        tx,
        lost: lost.clone(),
        wait_for_room,
        timed,
    };
    (
        [tap(a), tap(b), tap(c), tap(d)],
        Drain {
            rx: [ra, rb, rc, rd],
            lost: lost.clone(),
        },
    )
}

/// One tap of `capacity` values of `T` and its consumer, with the counter of values lost to a full ring
/// (shared with the tap). The ring is allocated and every slot touched here, before the run (with
/// `fill`). `wait_for_room`: as [`taps`].
pub fn ring<T: Copy>(
    capacity: usize,
    fill: T,
    wait_for_room: bool,
) -> (Tap<T>, rtrb::Consumer<T>, Arc<AtomicU64>) {
    let lost = Arc::new(AtomicU64::new(0));
    let (mut tx, mut rx) = rtrb::RingBuffer::<T>::new(capacity);
    while tx.push(fill).is_ok() {}
    while rx.pop().is_ok() {}
    (
        Tap {
            tx,
            lost: lost.clone(),
            wait_for_room,
            timed: false,
        },
        rx,
        lost,
    )
}
