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

/// A value a tap carries, with the plain wire form it crosses a process boundary in (a memfd ring's
/// frames hold bytes only, `deltaloop_channels::Plain`: no enum, no `Option`, no `bool`).
pub trait TapValue: Copy + Send + 'static {
    /// Its wire form.
    type Wire: deltaloop_channels::Plain;
    /// To the wire form (no allocation).
    fn to_wire(&self) -> Self::Wire;
    /// Back from the wire form; `None` for bytes no `to_wire` gives (a tag this build never writes).
    fn from_wire(w: &Self::Wire) -> Option<Self>;
}

/// Where a tap pushes: a ring inside this process, or the sending half of a memfd ring whose receiver is
/// in the parent (a worker process's tap, `crate::runtime::process::taps`).
enum Sink<T: TapValue> {
    Ring(rtrb::Producer<T>),
    Memfd(deltaloop_channels::Tx<T::Wire>),
}

/// A stage's end of its ring (of [`Ev`]; or of another `Copy` value, as the control stage's rows for a
/// streamed trace, `ring`).
pub struct Tap<T: TapValue = Ev> {
    sink: Sink<T>,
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

impl<T: TapValue> Tap<T> {
    /// Pushes an event: no allocation, no lock, no system call. A full ring loses it (counted), unless the
    /// tap waits for room (lockstep: virtual time, the recorder catches up).
    #[inline]
    pub fn push(&mut self, ev: T) {
        match &mut self.sink {
            Sink::Ring(tx) => {
                if tx.push(ev).is_ok() {
                    return;
                }
                if self.wait_for_room {
                    while !tx.is_abandoned() {
                        std::thread::yield_now();
                        if tx.push(ev).is_ok() {
                            return;
                        }
                    }
                }
            }
            Sink::Memfd(tx) => {
                let w = ev.to_wire();
                if tx.send_payload(w, 0, 0).is_ok() {
                    return;
                }
                if self.wait_for_room {
                    while !tx.is_abandoned() {
                        std::thread::yield_now();
                        if tx.send_payload(w, 0, 0).is_ok() {
                            return;
                        }
                    }
                }
            }
        }
        self.lost.fetch_add(1, Ordering::Relaxed);
    }

    /// A tap pushing into `tx`, the sending half of a memfd ring (a worker process's: the receiver is
    /// the parent's drain), counting what it loses in `lost` (handed back with the worker's records).
    pub fn over_memfd(
        tx: deltaloop_channels::Tx<T::Wire>,
        lost: Arc<AtomicU64>,
        wait_for_room: bool,
        timed: bool,
    ) -> Tap<T> {
        Tap {
            sink: Sink::Memfd(tx),
            lost,
            wait_for_room,
            timed,
        }
    }
}

/// The drain's end of one tap: a ring inside this process, or the receiving half of a worker process's
/// memfd ring. [`TapRx::is_abandoned`] turns true once the tap is gone (dropped with its stage; for a
/// worker process's, dropped or declared lost by the parent once the process ended).
pub enum TapRx<T: TapValue> {
    /// A ring of this process.
    Ring(rtrb::Consumer<T>),
    /// A worker process's ring, with the value taken ahead by [`TapRx::is_empty`].
    Memfd(Box<deltaloop_channels::Rx<T::Wire>>, Option<T>),
}

impl<T: TapValue> TapRx<T> {
    /// The oldest value, if any (a wire value no tap writes is skipped).
    pub fn pop(&mut self) -> Result<T, rtrb::PopError> {
        match self {
            TapRx::Ring(rx) => rx.pop(),
            TapRx::Memfd(rx, ahead) => {
                if let Some(v) = ahead.take() {
                    return Ok(v);
                }
                while let Some(f) = rx.try_recv() {
                    if let Some(v) = T::from_wire(&f.payload) {
                        return Ok(v);
                    }
                }
                Err(rtrb::PopError::Empty)
            }
        }
    }

    /// Whether nothing is waiting now.
    pub fn is_empty(&mut self) -> bool {
        match self {
            TapRx::Ring(rx) => rx.is_empty(),
            TapRx::Memfd(..) => match self.pop() {
                Ok(v) => {
                    if let TapRx::Memfd(_, ahead) = self {
                        *ahead = Some(v);
                    }
                    false
                }
                Err(_) => true,
            },
        }
    }

    /// Whether the tap is gone (its values may still be waiting).
    pub fn is_abandoned(&self) -> bool {
        match self {
            TapRx::Ring(rx) => rx.is_abandoned(),
            TapRx::Memfd(rx, _) => rx.is_abandoned(),
        }
    }
}

/// The recorder's end of the four rings.
pub struct Drain {
    pub(crate) rx: [TapRx<Ev>; SOURCES],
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
        sink: Sink::Ring(tx),
        lost: lost.clone(),
        wait_for_room,
        timed,
    };
    (
        [tap(a), tap(b), tap(c), tap(d)],
        Drain {
            rx: [ra, rb, rc, rd].map(TapRx::Ring),
            lost: lost.clone(),
        },
    )
}

/// One tap of `capacity` values of `T` and its consumer, with the counter of values lost to a full ring
/// (shared with the tap). The ring is allocated and every slot touched here, before the run (with
/// `fill`). `wait_for_room`: as [`taps`].
pub fn ring<T: TapValue>(
    capacity: usize,
    fill: T,
    wait_for_room: bool,
) -> (Tap<T>, TapRx<T>, Arc<AtomicU64>) {
    let lost = Arc::new(AtomicU64::new(0));
    let (mut tx, mut rx) = rtrb::RingBuffer::<T>::new(capacity);
    while tx.push(fill).is_ok() {}
    while rx.pop().is_ok() {}
    (
        Tap {
            sink: Sink::Ring(tx),
            lost: lost.clone(),
            wait_for_room,
            timed: false,
        },
        TapRx::Ring(rx),
        lost,
    )
}

/// The wire form of an [`Ev`]: seven words, the first the kind (low byte) and which `Option`s are set
/// (bits 8 and 9) and, for a step, what became of its output (bits 16-23).
pub type EvWire = [u64; 7];

const SOME_A: u64 = 1 << 8;
const SOME_B: u64 = 1 << 9;

impl TapValue for Ev {
    type Wire = EvWire;
    #[inline]
    fn to_wire(&self) -> EvWire {
        let opt = |o: Option<u64>, bit: u64| (o.map_or(0, |_| bit), o.unwrap_or(0));
        match *self {
            Ev::Step {
                k,
                ke,
                sample_ns,
                input_ns,
                out,
                step_ns,
                hop_ns,
            } => {
                let (fa, a) = opt(input_ns, SOME_A);
                let (fb, b) = opt(hop_ns, SOME_B);
                let sent = match out {
                    Sent::Held => 0u64,
                    Sent::Sent => 1,
                    Sent::Full => 2,
                    Sent::Gone => 3,
                };
                [1 | fa | fb | sent << 16, k, ke, sample_ns, a, step_ns, b]
            }
            Ev::Begin { start_ns, periods } => [2, start_ns, periods, 0, 0, 0, 0],
            Ev::Latch {
                at_ns,
                codes,
                sample_ns,
            } => {
                let (fa, a) = opt(sample_ns, SOME_A);
                let c = codes.map(|c| u64::from(c as u32));
                [3 | fa, at_ns, c[0], c[1], c[2], a, 0]
            }
            Ev::End => [4, 0, 0, 0, 0, 0, 0],
            Ev::Sample { k, sent, step_ns } => [5, k, u64::from(sent), step_ns, 0, 0, 0],
            Ev::Hop {
                seq,
                sample_ns,
                hop_ns,
            } => [6, seq, sample_ns, hop_ns, 0, 0, 0],
        }
    }

    #[inline]
    fn from_wire(w: &EvWire) -> Option<Ev> {
        let opt = |bit: u64, v: u64| (w[0] & bit != 0).then_some(v);
        Some(match w[0] & 0xff {
            1 => Ev::Step {
                k: w[1],
                ke: w[2],
                sample_ns: w[3],
                input_ns: opt(SOME_A, w[4]),
                out: match (w[0] >> 16) & 0xff {
                    0 => Sent::Held,
                    1 => Sent::Sent,
                    2 => Sent::Full,
                    3 => Sent::Gone,
                    _ => return None,
                },
                step_ns: w[5],
                hop_ns: opt(SOME_B, w[6]),
            },
            2 => Ev::Begin {
                start_ns: w[1],
                periods: w[2],
            },
            3 => Ev::Latch {
                at_ns: w[1],
                codes: [w[2], w[3], w[4]].map(|c| c as u32 as i32),
                sample_ns: opt(SOME_A, w[5]),
            },
            4 => Ev::End,
            5 => Ev::Sample {
                k: w[1],
                sent: w[2] != 0,
                step_ns: w[3],
            },
            6 => Ev::Hop {
                seq: w[1],
                sample_ns: w[2],
                hop_ns: w[3],
            },
            _ => return None,
        })
    }
}

impl TapValue for crate::runtime::account::trace::TraceRow {
    /// `TraceRow::to_bits`: the period, the sample instant, then the bits of each `f64`.
    type Wire = [u64; 11];
    #[inline]
    fn to_wire(&self) -> [u64; 11] {
        self.to_bits()
    }
    #[inline]
    fn from_wire(b: &[u64; 11]) -> Option<Self> {
        let f = |i: usize| [b[i], b[i + 1], b[i + 2]].map(f64::from_bits);
        Some(crate::runtime::account::trace::TraceRow {
            period: b[0],
            sample_ns: b[1],
            q_ref: f(2),
            q_meas: f(5),
            u_v: f(8),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind of event, each `Option` set and not, each output, comes back from its wire form as it
    /// was; a tag no `to_wire` writes is refused.
    #[test]
    fn events_and_rows_survive_their_wire_form() {
        let mut evs = vec![
            Ev::Begin {
                start_ns: 7,
                periods: 3,
            },
            Ev::End,
            Ev::Sample {
                k: 9,
                sent: true,
                step_ns: 11,
            },
            Ev::Sample {
                k: u64::MAX,
                sent: false,
                step_ns: 0,
            },
            Ev::Hop {
                seq: 1,
                sample_ns: 2,
                hop_ns: 3,
            },
        ];
        for out in [Sent::Held, Sent::Sent, Sent::Full, Sent::Gone] {
            for (input_ns, hop_ns) in [(None, None), (Some(0), Some(u64::MAX)), (Some(5), None)] {
                evs.push(Ev::Step {
                    k: 1,
                    ke: 2,
                    sample_ns: 3,
                    input_ns,
                    out,
                    step_ns: 4,
                    hop_ns,
                });
            }
        }
        for sample_ns in [None, Some(0), Some(u64::MAX)] {
            evs.push(Ev::Latch {
                at_ns: 99,
                codes: [i32::MIN, -1, i32::MAX],
                sample_ns,
            });
        }
        for e in evs {
            assert_eq!(Ev::from_wire(&e.to_wire()), Some(e), "{e:?}");
        }
        assert_eq!(Ev::from_wire(&[0; 7]), None);
        assert_eq!(Ev::from_wire(&[1 | 9 << 16, 0, 0, 0, 0, 0, 0]), None);
        let r = crate::runtime::account::trace::TraceRow {
            period: 4,
            sample_ns: 200,
            q_ref: [0.1, -0.0, f64::NAN],
            q_meas: [1.0, 2.0, 3.0],
            u_v: [f64::INFINITY, -1e-300, 5.0],
        };
        let back = crate::runtime::account::trace::TraceRow::from_wire(&r.to_wire()).unwrap();
        assert_eq!(back.to_bits(), r.to_bits());
    }

    /// A tap over a memfd ring gives its drain what it pushed, in order, and the drain sees it abandoned
    /// once it is dropped (as a worker process's tap is when its stages go).
    #[test]
    fn a_tap_over_a_memfd_ring_reaches_its_drain() {
        let link = deltaloop_channels::MemfdLink::<EvWire>::create(8, "tap").unwrap();
        let lost = Arc::new(AtomicU64::new(0));
        let mut tap: Tap = Tap::over_memfd(link.tx("tap").unwrap(), lost.clone(), false, true);
        let mut rx: TapRx<Ev> = TapRx::Memfd(Box::new(link.rx("tap").unwrap()), None);
        assert!(rx.is_empty());
        tap.push(Ev::End);
        tap.hop(1, 2, 3);
        assert!(!rx.is_empty());
        assert!(!rx.is_abandoned());
        for _ in 0..10 {
            tap.push(Ev::Begin {
                start_ns: 0,
                periods: 1,
            });
        }
        // the end taken ahead by `is_empty` left room for one more: 7 of the 10 taken, 3 lost
        assert_eq!(lost.load(Ordering::Relaxed), 3);
        drop(tap);
        assert!(rx.is_abandoned());
        assert_eq!(rx.pop(), Ok(Ev::End));
        assert!(matches!(rx.pop(), Ok(Ev::Hop { seq: 1, .. })));
        let mut n = 0;
        while rx.pop().is_ok() {
            n += 1;
        }
        assert_eq!(n, 7);
    }
}
