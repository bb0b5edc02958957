//! The typed link: one split constructor, a sending half and a receiving half.
//!
//! Dispatch over link kinds is an enum inside [`Tx`]/[`Rx`] with one `match` per operation; for a
//! given link the branch always goes the same way, so it predicts perfectly. `benches/links.rs`
//! measures the rtrb path against bare `rtrb` (see `docs/links.md`).

use std::sync::atomic::{fence, Ordering};
use std::sync::{mpsc, Arc};

use crossbeam::channel as cb;
use crossbeam::queue::ArrayQueue;

#[cfg(feature = "iceoryx2")]
use crate::iceoryx::{self, Iceoryx2Error, IoxRecv, IoxSend};
use crate::memfd::{self, MemfdError, MemfdRx, MemfdTx};
use crate::stats::{RxStats, TxStats};
use crate::udp::{Sent, UdpRx, UdpRxStats, UdpTx, UdpTxStats};
use crate::{Frame, LinkKind};

/// Largest accepted link capacity (messages): 2^24. deltaloop links carry one message per period;
/// anything near this bound is a configuration mistake, not a design.
pub const MAX_CAPACITY: usize = 1 << 24;

/// A link that cannot be built.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// Capacity 0: a rendezvous link cannot be non-blocking (mpsc and crossbeam would refuse every
    /// `try_send` with no receiver waiting; `ArrayQueue` cannot be built).
    #[error("link {name:?}: capacity 0 is not allowed (minimum 1 message)")]
    ZeroCapacity {
        /// Link name.
        name: &'static str,
    },
    /// Capacity above [`MAX_CAPACITY`].
    #[error("link {name:?}: capacity {capacity} messages exceeds the maximum {max}")]
    TooLarge {
        /// Link name.
        name: &'static str,
        /// Requested capacity (messages).
        capacity: usize,
        /// [`MAX_CAPACITY`].
        max: usize,
    },
    /// A memfd link ([`LinkKind::Memfd`]) could not be made: a system call failed (too little memory, no
    /// `memfd_create`) or the frame type cannot be mapped.
    #[error("link {name:?}: {source}")]
    Memfd {
        /// Link name.
        name: &'static str,
        /// What went wrong.
        #[source]
        source: MemfdError,
    },
    /// An in-process iceoryx2 link ([`LinkKind::Iceoryx2`]) could not be made: its run directory, its
    /// node or its service. Only with the cargo feature `iceoryx2`.
    #[cfg(feature = "iceoryx2")]
    #[error("link {name:?}: {source}")]
    Iceoryx2 {
        /// Link name.
        name: &'static str,
        /// What went wrong.
        #[source]
        source: Iceoryx2Error,
    },
    /// An iceoryx2 link ([`LinkKind::Iceoryx2`]) was asked of a build without the cargo feature
    /// `iceoryx2` of deltaloop-channels (off by default; `docs/links.md`, "iceoryx2").
    #[error(
        "link {name:?}: this build has no iceoryx2 link (the cargo feature `iceoryx2` of \
         deltaloop-channels is off); build with `--features deltaloop-channels/iceoryx2` \
         (or `-p deltaloop-channels --features iceoryx2`), or use memfd"
    )]
    Iceoryx2NotBuilt {
        /// Link name.
        name: &'static str,
    },
    /// A UDP link ([`LinkKind::Udp`]) joins two hosts: its halves are made on sockets, with
    /// [`crate::udp_tx`] and [`crate::udp_rx`], not by [`try_link`].
    #[error("link {name:?}: a udp link joins two hosts: make its halves with udp_tx and udp_rx on sockets")]
    UdpNeedsSockets {
        /// Link name.
        name: &'static str,
    },
}

/// A send that did not happen; the frame is handed back either way.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SendError<T> {
    /// The link holds `capacity` frames already. Counted in [`TxStats::full_events`]; nothing blocked
    /// and nothing was dropped.
    #[error("link full: frame seq {} handed back", .0.seq)]
    Full(Frame<T>),
    /// The receiving half has been dropped. Counted in [`TxStats::disconnected_events`].
    #[error("link receiver gone: frame seq {} handed back", .0.seq)]
    Disconnected(Frame<T>),
}

impl<T> SendError<T> {
    /// The frame that was not sent.
    pub fn into_frame(self) -> Frame<T> {
        match self {
            SendError::Full(f) | SendError::Disconnected(f) => f,
        }
    }

    /// The frame that was not sent, by reference.
    pub fn frame(&self) -> &Frame<T> {
        match self {
            SendError::Full(f) | SendError::Disconnected(f) => f,
        }
    }
}

/// A receive that produced no frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RecvError {
    /// The passed-in clock reached the deadline with the link empty. Counted in [`RxStats::timeouts`].
    #[error("no frame by deadline {deadline_ns} ns (clock read {now_ns} ns)")]
    Timeout {
        /// The deadline (ns).
        deadline_ns: u64,
        /// The last clock reading (ns), `>= deadline_ns`.
        now_ns: u64,
    },
    /// The sending half has been dropped and every frame it sent has been received.
    #[error("link sender gone and link empty")]
    Disconnected,
}

enum TxInner<T> {
    Rtrb(rtrb::Producer<Frame<T>>),
    Mpsc(mpsc::SyncSender<Frame<T>>, Arc<()>),
    Crossbeam(cb::Sender<Frame<T>>, Arc<()>),
    ArrayQueue(Arc<ArrayQueue<Frame<T>>>),
    Memfd(MemfdTx<T>),
    #[cfg(feature = "iceoryx2")]
    Iceoryx2(Box<dyn IoxSend<T>>),
    Udp(UdpTx<T>),
}

enum RxInner<T> {
    Rtrb(rtrb::Consumer<Frame<T>>),
    Mpsc(mpsc::Receiver<Frame<T>>, Arc<()>),
    Crossbeam(cb::Receiver<Frame<T>>, Arc<()>),
    ArrayQueue(Arc<ArrayQueue<Frame<T>>>),
    Memfd(MemfdRx<T>),
    #[cfg(feature = "iceoryx2")]
    Iceoryx2(Box<dyn IoxRecv<T>>),
    // Boxed: its buffer, counters and delay stage would make every `Rx` as large.
    Udp(Box<UdpRx<T>>),
}

/// The sending half of a link. `Send`, not `Clone`: exactly one producer.
pub struct Tx<T> {
    inner: TxInner<T>,
    next_seq: u64,
    stats: TxStats,
}

/// The receiving half of a link. `Send`, not `Clone`: exactly one consumer.
pub struct Rx<T> {
    inner: RxInner<T>,
    stats: RxStats,
}

/// Builds a link of `kind` holding at most `capacity` frames, named `name` in reports.
///
/// All memory is allocated here: the queue (`capacity` frames) and the receiver's hop-latency
/// histogram (1 ns..10 s, 3 digits, about 200 KiB). Nothing allocates afterwards.
///
/// # Panics
/// If `capacity` is 0 or above [`MAX_CAPACITY`], or the link cannot be built (every case of
/// [`try_link`]'s errors); use [`try_link`] to get a [`LinkError`] instead.
///
/// ```
/// use deltaloop_channels::{link, LinkKind, SendError};
/// let (mut tx, mut rx) = link::<u32>(LinkKind::Rtrb, 1, "a->b");
/// tx.send_payload(7, 0, 0).unwrap();
/// let Err(SendError::Full(frame)) = tx.send_payload(8, 0, 0) else { panic!() };
/// assert_eq!((frame.payload, tx.stats().full_events), (8, 1));
/// assert_eq!(rx.try_recv().unwrap().payload, 7);
/// ```
pub fn link<T: Copy + Send + 'static>(
    kind: LinkKind,
    capacity: usize,
    name: &'static str,
) -> (Tx<T>, Rx<T>) {
    match try_link(kind, capacity, name) {
        Ok(pair) => pair,
        Err(e) => panic!("{e}"),
    }
}

/// Like [`link`], but an out-of-range capacity is a [`LinkError`] naming the value and the bound.
///
/// # Errors
/// [`LinkError::ZeroCapacity`] for 0, [`LinkError::TooLarge`] above [`MAX_CAPACITY`];
/// [`LinkError::Memfd`] when a memfd link's mapping fails; for [`LinkKind::Iceoryx2`], its failures
/// with the cargo feature `iceoryx2` and [`LinkError::Iceoryx2NotBuilt`] without it.
pub fn try_link<T: Copy + Send + 'static>(
    kind: LinkKind,
    capacity: usize,
    name: &'static str,
) -> Result<(Tx<T>, Rx<T>), LinkError> {
    if capacity == 0 {
        return Err(LinkError::ZeroCapacity { name });
    }
    if capacity > MAX_CAPACITY {
        return Err(LinkError::TooLarge {
            name,
            capacity,
            max: MAX_CAPACITY,
        });
    }
    let (ti, ri) = match kind {
        LinkKind::Rtrb => {
            let (p, c) = rtrb::RingBuffer::new(capacity);
            (TxInner::Rtrb(p), RxInner::Rtrb(c))
        }
        LinkKind::Mpsc => {
            let (s, r) = mpsc::sync_channel(capacity);
            let token = Arc::new(());
            (TxInner::Mpsc(s, token.clone()), RxInner::Mpsc(r, token))
        }
        LinkKind::Crossbeam => {
            let (s, r) = cb::bounded(capacity);
            let token = Arc::new(());
            (
                TxInner::Crossbeam(s, token.clone()),
                RxInner::Crossbeam(r, token),
            )
        }
        LinkKind::ArrayQueue => {
            let q = Arc::new(ArrayQueue::new(capacity));
            (TxInner::ArrayQueue(q.clone()), RxInner::ArrayQueue(q))
        }
        LinkKind::Memfd => {
            let (p, c) = memfd::pair::<T>(capacity, name)
                .map_err(|source| LinkError::Memfd { name, source })?;
            (TxInner::Memfd(p), RxInner::Memfd(c))
        }
        #[cfg(feature = "iceoryx2")]
        LinkKind::Iceoryx2 => {
            let (p, c) = iceoryx::pair::<T>(capacity, name)
                .map_err(|source| LinkError::Iceoryx2 { name, source })?;
            (TxInner::Iceoryx2(p), RxInner::Iceoryx2(c))
        }
        #[cfg(not(feature = "iceoryx2"))]
        LinkKind::Iceoryx2 => return Err(LinkError::Iceoryx2NotBuilt { name }),
        LinkKind::Udp => return Err(LinkError::UdpNeedsSockets { name }),
    };
    let tx = Tx {
        inner: ti,
        next_seq: 0,
        stats: TxStats::new(name, kind, capacity),
    };
    let rx = Rx {
        inner: ri,
        stats: RxStats::new(name, kind, capacity),
    };
    Ok((tx, rx))
}

impl<T: Copy + Send + 'static> Tx<T> {
    /// Hands `frame` to the link without blocking.
    ///
    /// On success the next [`Tx::send_payload`] uses `frame.seq + 1`.
    ///
    /// # Errors
    /// * [`SendError::Full`] with the frame when the link already holds `capacity` frames; counted.
    /// * [`SendError::Disconnected`] with the frame when the receiver has been dropped; counted.
    ///   `mpsc` and `crossbeam` report it at once; `rtrb` and `arrayqueue` accept frames into the
    ///   ring until it is full and report it then (this keeps the happy path as cheap as bare
    ///   `rtrb`). [`Tx::is_abandoned`] tells at once for every kind.
    #[inline]
    pub fn try_send(&mut self, frame: Frame<T>) -> Result<(), SendError<T>> {
        let seq = frame.seq;
        let r = match &mut self.inner {
            TxInner::Rtrb(p) => match p.push(frame) {
                Ok(()) => Ok(()),
                Err(rtrb::PushError::Full(f)) => {
                    if p.is_abandoned() {
                        Err(SendError::Disconnected(f))
                    } else {
                        Err(SendError::Full(f))
                    }
                }
            },
            TxInner::Mpsc(s, _) => match s.try_send(frame) {
                Ok(()) => Ok(()),
                Err(mpsc::TrySendError::Full(f)) => Err(SendError::Full(f)),
                Err(mpsc::TrySendError::Disconnected(f)) => Err(SendError::Disconnected(f)),
            },
            TxInner::Crossbeam(s, _) => match s.try_send(frame) {
                Ok(()) => Ok(()),
                Err(cb::TrySendError::Full(f)) => Err(SendError::Full(f)),
                Err(cb::TrySendError::Disconnected(f)) => Err(SendError::Disconnected(f)),
            },
            TxInner::ArrayQueue(q) => match q.push(frame) {
                Ok(()) => Ok(()),
                Err(f) => {
                    if Arc::strong_count(q) == 1 {
                        Err(SendError::Disconnected(f))
                    } else {
                        Err(SendError::Full(f))
                    }
                }
            },
            TxInner::Memfd(p) => match p.push(frame) {
                Ok(()) => Ok(()),
                Err(f) => {
                    if p.shared().peer_gone() {
                        Err(SendError::Disconnected(f))
                    } else {
                        Err(SendError::Full(f))
                    }
                }
            },
            #[cfg(feature = "iceoryx2")]
            TxInner::Iceoryx2(p) => match p.send(frame) {
                Ok(()) => Ok(()),
                Err(f) => {
                    if p.peer_gone() {
                        Err(SendError::Disconnected(f))
                    } else {
                        Err(SendError::Full(f))
                    }
                }
            },
            TxInner::Udp(p) => match p.send(&frame) {
                Sent::Ok => Ok(()),
                Sent::Full => Err(SendError::Full(frame)),
                Sent::Refused => Err(SendError::Disconnected(frame)),
            },
        };
        match &r {
            Ok(()) => {
                self.stats.sent = self.stats.sent.wrapping_add(1);
                self.next_seq = seq.wrapping_add(1);
            }
            Err(SendError::Full(_)) => {
                self.stats.full_events = self.stats.full_events.wrapping_add(1)
            }
            Err(SendError::Disconnected(_)) => {
                self.stats.disconnected_events = self.stats.disconnected_events.wrapping_add(1)
            }
        }
        r
    }

    /// Frames `payload` with the next sequence number, the sample instant `sample_ns` and the send
    /// instant `now_ns` (both ns, caller's clock), and sends it. Returns the sequence number used.
    ///
    /// The sequence number advances only when the link accepts the frame, so receiver-side gaps mean
    /// frames lost inside the link (never expected), while refused sends show in
    /// [`TxStats::full_events`].
    ///
    /// # Errors
    /// As [`Tx::try_send`]; the refused frame (with the sequence number it would have had) comes back.
    #[inline]
    pub fn send_payload(
        &mut self,
        payload: T,
        sample_ns: u64,
        now_ns: u64,
    ) -> Result<u64, SendError<T>> {
        let seq = self.next_seq;
        self.try_send(Frame {
            seq,
            sample_ns,
            sent_ns: now_ns,
            payload,
        })
        .map(|()| seq)
    }
}

impl<T> Tx<T> {
    /// The sender's counters (a copy).
    #[inline]
    pub fn stats(&self) -> TxStats {
        self.stats
    }

    /// Zeroes the counters (e.g. after warm-up); the sequence number keeps counting.
    pub fn reset_stats(&mut self) {
        self.stats.sent = 0;
        self.stats.full_events = 0;
        self.stats.disconnected_events = 0;
    }

    /// The sequence number the next [`Tx::send_payload`] will use.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// True once the receiving half has been dropped. For a memfd link: once the receiving half was
    /// dropped (its holder's `Drop` marks it in the shared header) or declared lost by the link's
    /// creator ([`crate::MemfdLink::mark_lost`]); a receiving process killed by a signal marks nothing,
    /// so until its death is declared the link only looks full.
    #[inline]
    pub fn is_abandoned(&self) -> bool {
        match &self.inner {
            TxInner::Rtrb(p) => p.is_abandoned(),
            TxInner::Mpsc(_, t) | TxInner::Crossbeam(_, t) => Arc::strong_count(t) == 1,
            TxInner::ArrayQueue(q) => Arc::strong_count(q) == 1,
            TxInner::Memfd(p) => p.shared().peer_gone(),
            #[cfg(feature = "iceoryx2")]
            TxInner::Iceoryx2(p) => p.peer_gone(),
            // A datagram link cannot tell: the run's control channel declares a peer lost.
            TxInner::Udp(_) => false,
        }
    }

    /// The sending half over a memfd ring opened elsewhere in the crate.
    pub(crate) fn from_memfd(p: MemfdTx<T>, name: &'static str, capacity: usize) -> Self {
        Tx {
            inner: TxInner::Memfd(p),
            next_seq: 0,
            stats: TxStats::new(name, LinkKind::Memfd, capacity),
        }
    }

    /// The sending half over an iceoryx2 publisher opened elsewhere in the crate.
    #[cfg(feature = "iceoryx2")]
    pub(crate) fn from_iceoryx2(
        p: Box<dyn IoxSend<T>>,
        name: &'static str,
        capacity: usize,
    ) -> Self {
        Tx {
            inner: TxInner::Iceoryx2(p),
            next_seq: 0,
            stats: TxStats::new(name, LinkKind::Iceoryx2, capacity),
        }
    }

    /// The sending half over a UDP socket made elsewhere in the crate.
    pub(crate) fn from_udp(p: UdpTx<T>, name: &'static str, capacity: usize) -> Self {
        Tx {
            inner: TxInner::Udp(p),
            next_seq: 0,
            stats: TxStats::new(name, LinkKind::Udp, capacity),
        }
    }

    /// A UDP link's socket counters ([`crate::udp_tx`]); `None` for every other kind.
    pub fn udp_stats(&self) -> Option<UdpTxStats> {
        match &self.inner {
            TxInner::Udp(p) => Some(p.stats()),
            _ => None,
        }
    }
}

/// Outcome of one non-blocking poll.
enum Poll<T> {
    Frame(Frame<T>),
    Empty,
    Disconnected,
}

impl<T: Copy + Send + 'static> Rx<T> {
    #[inline]
    fn poll(&mut self) -> Poll<T> {
        let p = match &mut self.inner {
            RxInner::Rtrb(c) => match c.pop() {
                Ok(f) => Poll::Frame(f),
                // `is_abandoned` is an Acquire load of the flag the producer's drop sets, so any
                // push before the drop is visible to the second pop.
                Err(_) if c.is_abandoned() => match c.pop() {
                    Ok(f) => Poll::Frame(f),
                    Err(_) => Poll::Disconnected,
                },
                Err(_) => Poll::Empty,
            },
            RxInner::Mpsc(r, _) => match r.try_recv() {
                Ok(f) => Poll::Frame(f),
                Err(mpsc::TryRecvError::Empty) => Poll::Empty,
                Err(mpsc::TryRecvError::Disconnected) => Poll::Disconnected,
            },
            RxInner::Crossbeam(r, _) => match r.try_recv() {
                Ok(f) => Poll::Frame(f),
                Err(cb::TryRecvError::Empty) => Poll::Empty,
                Err(cb::TryRecvError::Disconnected) => Poll::Disconnected,
            },
            RxInner::ArrayQueue(q) => match q.pop() {
                Some(f) => Poll::Frame(f),
                None if Arc::strong_count(q) == 1 => {
                    // The producer's Arc drop is a Release decrement; this fence makes every push
                    // before it visible to the second pop.
                    fence(Ordering::Acquire);
                    match q.pop() {
                        Some(f) => Poll::Frame(f),
                        None => Poll::Disconnected,
                    }
                }
                None => Poll::Empty,
            },
            RxInner::Memfd(c) => match c.pop() {
                Some(f) => Poll::Frame(f),
                // `peer_gone` is an Acquire load of the state the producer's drop (or the creator's
                // `mark_lost`) stores, so any frame published before is visible to the second pop.
                None if c.shared().peer_gone() => match c.pop() {
                    Some(f) => Poll::Frame(f),
                    None => Poll::Disconnected,
                },
                None => Poll::Empty,
            },
            #[cfg(feature = "iceoryx2")]
            RxInner::Iceoryx2(c) => match c.pop() {
                Some(f) => Poll::Frame(f),
                // iceoryx2 keeps a gone publisher's undelivered frames readable: look once more.
                None if c.peer_gone() => match c.pop() {
                    Some(f) => Poll::Frame(f),
                    None => Poll::Disconnected,
                },
                None => Poll::Empty,
            },
            RxInner::Udp(c) => match c.pop() {
                Some(f) => Poll::Frame(f),
                None => Poll::Empty,
            },
        };
        if let Poll::Frame(_) = p {
            self.stats.received = self.stats.received.wrapping_add(1);
        }
        p
    }

    /// Takes the oldest frame, if any, without blocking. Counts it in [`RxStats::received`]; call
    /// [`Rx::record`] to add its hop latency and sequence checks.
    #[inline]
    pub fn try_recv(&mut self) -> Option<Frame<T>> {
        // rtrb and memfd: pop directly (a frame left behind by a dropped producer is still popped).
        let direct = match &mut self.inner {
            RxInner::Rtrb(c) => Some(c.pop().ok()),
            RxInner::Memfd(c) => Some(c.pop()),
            #[cfg(feature = "iceoryx2")]
            RxInner::Iceoryx2(c) => Some(c.pop()),
            RxInner::Udp(c) => Some(c.pop()),
            _ => None,
        };
        if let Some(f) = direct {
            if f.is_some() {
                self.stats.received = self.stats.received.wrapping_add(1);
            }
            return f;
        }
        match self.poll() {
            Poll::Frame(f) => Some(f),
            Poll::Empty | Poll::Disconnected => None,
        }
    }

    /// Takes every frame left in the link and returns how many there were: called once the sender has
    /// stopped, the frames in flight. They are counted in [`RxStats::drained`], not in
    /// [`RxStats::received`], and not recorded (no hop latency, no sequence check), so a report built
    /// after the drain reads the run's receives as they were. Not for the real-time loop: it is the
    /// count after the run.
    ///
    /// ```
    /// use deltaloop_channels::{link, LinkKind, LinkReport};
    /// let (mut tx, mut rx) = link::<u32>(LinkKind::Rtrb, 4, "a->b");
    /// for v in 0..3 {
    ///     tx.send_payload(v, 0, 0).unwrap();
    /// }
    /// rx.try_recv().unwrap();
    /// assert_eq!(LinkReport::new(&tx.stats(), rx.stats()).in_flight, 0, "not drained yet");
    /// assert_eq!(rx.drain(), 2);
    /// let r = LinkReport::new(&tx.stats(), rx.stats());
    /// assert_eq!((r.sent, r.received, r.in_flight), (3, 1, 2));
    /// ```
    pub fn drain(&mut self) -> u64 {
        let received = self.stats.received;
        let mut n: u64 = 0;
        while self.try_recv().is_some() {
            n = n.wrapping_add(1);
        }
        // A UDP link's delay stage holds frames not yet due: they are in flight too.
        if let RxInner::Udp(c) = &mut self.inner {
            n = n.wrapping_add(c.drain());
        }
        self.stats.received = received;
        self.stats.drained = self.stats.drained.wrapping_add(n);
        n
    }

    /// Spins (`std::hint::spin_loop`) until a frame arrives or the passed-in clock `now()` reaches
    /// `deadline_ns` (ns). No sleep, no system call: `now` is the only time source, read once per
    /// poll. A frame already in the link is returned even when the deadline has passed.
    ///
    /// # Errors
    /// * [`RecvError::Timeout`] when `now() >= deadline_ns` with the link empty; counted in
    ///   [`RxStats::timeouts`].
    /// * [`RecvError::Disconnected`] when the sender is gone and the link is empty.
    #[inline]
    pub fn recv_spin_until(
        &mut self,
        deadline_ns: u64,
        mut now: impl FnMut() -> u64,
    ) -> Result<Frame<T>, RecvError> {
        loop {
            // Read the clock before polling: a frame present at time `t` is never a timeout.
            let t = now();
            match self.poll() {
                Poll::Frame(f) => return Ok(f),
                Poll::Disconnected => return Err(RecvError::Disconnected),
                Poll::Empty => {}
            }
            if t >= deadline_ns {
                self.stats.timeouts = self.stats.timeouts.wrapping_add(1);
                return Err(RecvError::Timeout {
                    deadline_ns,
                    now_ns: t,
                });
            }
            std::hint::spin_loop();
        }
    }
}

impl<T> Rx<T> {
    /// Records `frame`'s hop latency `now_ns - frame.sent_ns` (ns) into the histogram and checks its
    /// sequence number (gaps, duplicates, reordering). No allocation, no panic: latencies above 10 s
    /// are clamped and counted in [`RxStats::hop_saturated`], a `sent_ns` after `now_ns` is recorded as 0
    /// and counted in [`RxStats::clock_backwards`]. Returns the hop as the histogram holds it (ns, after
    /// the clamp), for a caller that keeps it per frame (the streamed trace's hops).
    #[inline]
    pub fn record(&mut self, frame: &Frame<T>, now_ns: u64) -> u64 {
        self.stats.record(frame.seq, frame.sent_ns, now_ns)
    }

    /// Calls `f(slot, hop_ns)` with each hop latency recorded from now on (after the clamp, as the
    /// histogram holds it): a second account of the hops, e.g. second by second.
    pub fn on_hop(&mut self, f: fn(usize, u64), slot: usize) {
        self.stats.hop_hook = Some((f, slot));
    }

    /// The receiver's statistics.
    #[inline]
    pub fn stats(&self) -> &RxStats {
        &self.stats
    }

    /// Zeroes the counters and the histogram (e.g. after warm-up), without allocating; the sequence
    /// check continues from the last frame seen.
    pub fn reset_stats(&mut self) {
        self.stats.reset();
    }

    /// True once the sending half has been dropped (frames it sent may still be waiting). For a memfd
    /// link: once the sending half was dropped or declared lost by the link's creator
    /// ([`crate::MemfdLink::mark_lost`]); a sending process killed by a signal marks nothing, so until
    /// its death is declared the link only looks empty.
    #[inline]
    pub fn is_abandoned(&self) -> bool {
        match &self.inner {
            RxInner::Rtrb(c) => c.is_abandoned(),
            RxInner::Mpsc(_, t) | RxInner::Crossbeam(_, t) => Arc::strong_count(t) == 1,
            RxInner::ArrayQueue(q) => Arc::strong_count(q) == 1,
            RxInner::Memfd(c) => c.shared().peer_gone(),
            #[cfg(feature = "iceoryx2")]
            RxInner::Iceoryx2(c) => c.peer_gone(),
            // A datagram link cannot tell: the run's control channel declares a peer lost.
            RxInner::Udp(_) => false,
        }
    }

    /// The receiving half over a memfd ring opened elsewhere in the crate.
    pub(crate) fn from_memfd(c: MemfdRx<T>, name: &'static str, capacity: usize) -> Self {
        Rx {
            inner: RxInner::Memfd(c),
            stats: RxStats::new(name, LinkKind::Memfd, capacity),
        }
    }

    /// The receiving half over an iceoryx2 subscriber opened elsewhere in the crate.
    #[cfg(feature = "iceoryx2")]
    pub(crate) fn from_iceoryx2(
        c: Box<dyn IoxRecv<T>>,
        name: &'static str,
        capacity: usize,
    ) -> Self {
        Rx {
            inner: RxInner::Iceoryx2(c),
            stats: RxStats::new(name, LinkKind::Iceoryx2, capacity),
        }
    }

    /// The receiving half over a UDP socket made elsewhere in the crate.
    pub(crate) fn from_udp(c: Box<UdpRx<T>>, name: &'static str, capacity: usize) -> Self {
        Rx {
            inner: RxInner::Udp(c),
            stats: RxStats::new(name, LinkKind::Udp, capacity),
        }
    }
}

impl<T: Copy> Rx<T> {
    /// A UDP link's socket counters ([`crate::udp_rx`]): what was dropped before delivery, and why;
    /// `None` for every other kind.
    pub fn udp_stats(&self) -> Option<UdpRxStats> {
        match &self.inner {
            RxInner::Udp(c) => Some(c.stats()),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capacity_bounds_are_errors_naming_value_and_bound() {
        for kind in LinkKind::EVERY {
            let e = try_link::<u8>(kind, 0, "x").err().unwrap();
            assert_eq!(e, LinkError::ZeroCapacity { name: "x" });
            assert!(e.to_string().contains("capacity 0"));
            let e = try_link::<u8>(kind, MAX_CAPACITY + 1, "y").err().unwrap();
            assert_eq!(
                e,
                LinkError::TooLarge {
                    name: "y",
                    capacity: MAX_CAPACITY + 1,
                    max: MAX_CAPACITY
                }
            );
            assert!(e.to_string().contains(&format!("{}", MAX_CAPACITY + 1)));
        }
    }

    #[test]
    #[should_panic(expected = "capacity 0")]
    fn link_panics_on_zero_capacity() {
        let _ = link::<u8>(LinkKind::Rtrb, 0, "z");
    }

    #[test]
    fn try_send_moves_next_seq() {
        let (mut tx, mut rx) = link::<u8>(LinkKind::Rtrb, 4, "s");
        tx.try_send(Frame::new(41, 0, 0, 1)).unwrap();
        assert_eq!(tx.send_payload(2, 0, 0).unwrap(), 42);
        assert_eq!(rx.try_recv().unwrap().seq, 41);
        assert_eq!(rx.try_recv().unwrap().seq, 42);
    }
}
