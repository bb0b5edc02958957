//! The UDP link between hosts: one frame per datagram over std's non-blocking `UdpSocket`, behind the
//! same [`crate::Tx`] and [`crate::Rx`] as every link kind ([`crate::LinkKind::Udp`]); the halves are
//! opened by `hosts.rs` ([`crate::udp_tx`], [`crate::udp_rx`]).
//!
//! Wire layout, version [`UDP_WIRE_VERSION`], every field little-endian:
//!
//! ```text
//! offset  0  u8   version (1)
//! offset  1  u8   kind (0: a frame)
//! offset  2  u16  payload length, bytes (T::WIRE_BYTES)
//! offset  4  u32  reserved, 0
//! offset  8  u64  nonce: the run's, given to both halves by the caller
//! offset 16  u64  sequence number
//! offset 24  u64  sample instant, ns (the sender's clock)
//! offset 32  u64  send instant, ns (the sender's clock)
//! offset 40       payload: its `Wire` form, T::WIRE_BYTES bytes
//! ```
//!
//! The sender writes the constant part once and, per frame, the three numbers and the payload into a
//! preallocated buffer, then makes one `send` on a connected socket: no allocation. A send the kernel
//! refuses with `EAGAIN` (its send buffer full) or `ENOBUFS` is [`crate::SendError::Full`]; `ECONNREFUSED`
//! (an ICMP "port unreachable" came back for an earlier datagram: nobody listens at the peer's port) is
//! [`crate::SendError::Disconnected`]; any other error is [`crate::SendError::Full`] and counted in
//! [`UdpTxStats::errors`] with its errno.
//!
//! The receiver reads into a preallocated buffer one byte longer than a frame's datagram (so a longer
//! one is seen as such), checks it and classifies its sequence number with a [`SeqTracker`] before it
//! delivers anything: a datagram of another version or kind, or with another nonce, is foreign; one
//! whose length, reserved word or payload is wrong is malformed; a frame whose sequence number was seen
//! is a duplicate; one older than the newest delivered and not seen is late (reordered, or older than
//! the tracker's window: stale); all are dropped and counted in [`UdpRxStats`], so the frames delivered
//! have strictly increasing sequence numbers, and a late frame is a missed sample, as on every link.
//! The receiver's socket buffer is sized for `capacity` datagrams (`SO_RCVBUF`): the kernel drops what
//! does not fit, and the receiver sees those as gaps.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;

use crate::netdelay::{Admit, DelayStage, DelayStats, NetDelay, NetDelayError};
use crate::stats::SeqTracker;
use crate::wire::Wire;
use crate::Frame;

/// The wire layout's version; a datagram of another is foreign.
pub const UDP_WIRE_VERSION: u8 = 1;
/// The header's length, bytes (the payload follows it).
pub const UDP_HEADER_BYTES: usize = 40;
/// The largest payload, bytes: a frame's datagram then fits one Ethernet frame (1500 bytes of MTU, less
/// 28 of IPv4 and UDP headers, less [`UDP_HEADER_BYTES`], with room to spare).
pub const UDP_MAX_PAYLOAD_BYTES: usize = 1400;
/// The socket receive buffer asked per frame of capacity, on top of the datagram's length, bytes: the
/// kernel charges each datagram its buffer's true size (the datagram and about 600 bytes of `sk_buff`
/// bookkeeping on x86-64), so `capacity` is a bound in frames only up to that estimate.
pub const UDP_RCVBUF_OVERHEAD_BYTES: usize = 640;

const KIND_FRAME: u8 = 0;

/// A UDP link half that cannot be made: the value and its bound, or the system call that failed.
#[derive(Debug, thiserror::Error)]
pub enum UdpError {
    /// The payload's wire form is longer than [`UDP_MAX_PAYLOAD_BYTES`].
    #[error(
        "link {name:?}: payload of {bytes} bytes on the wire is above the largest, {max} bytes"
    )]
    Payload {
        /// Link name.
        name: &'static str,
        /// `T::WIRE_BYTES`.
        bytes: usize,
        /// [`UDP_MAX_PAYLOAD_BYTES`].
        max: usize,
    },
    /// The capacity is 0 or above [`crate::MAX_CAPACITY`].
    #[error("link {name:?}: capacity {capacity} frames is not in 1..={max}")]
    Capacity {
        /// Link name.
        name: &'static str,
        /// The capacity given, frames.
        capacity: usize,
        /// [`crate::MAX_CAPACITY`].
        max: usize,
    },
    /// A socket call failed.
    #[error("link {name:?}: {call}: {source}")]
    Io {
        /// Link name.
        name: &'static str,
        /// The call (`connect`, `set_nonblocking`, `setsockopt(SO_RCVBUF)`, ...).
        call: &'static str,
        /// What the kernel said.
        #[source]
        source: io::Error,
    },
    /// The delay stage's configuration breaks a bound.
    #[error("link {name:?}: delay stage: {source}")]
    Delay {
        /// Link name.
        name: &'static str,
        /// Which bound.
        #[source]
        source: NetDelayError,
    },
}

/// The sending half's socket counters ([`crate::Tx::udp_stats`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct UdpTxStats {
    /// Datagrams the kernel took.
    pub datagrams: u64,
    /// Sends refused with `EAGAIN` or `ENOBUFS` (the send buffer full): each a [`crate::SendError::Full`].
    pub would_block: u64,
    /// Sends refused with `ECONNREFUSED` (nobody listened at the peer's port): each a
    /// [`crate::SendError::Disconnected`].
    pub refused: u64,
    /// Sends refused with any other error (each a [`crate::SendError::Full`]), or taken short.
    pub errors: u64,
    /// The errno of the last of those, 0 when none.
    pub last_errno: i32,
}

/// The receiving half's socket counters ([`crate::Rx::udp_stats`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UdpRxStats {
    /// Datagrams read from the socket.
    pub datagrams: u64,
    /// Frames delivered (handed to the caller).
    pub delivered: u64,
    /// Datagrams of another wire version or kind, or with another nonce: dropped.
    pub foreign: u64,
    /// Datagrams of this version and nonce whose length, reserved word or payload was wrong: dropped.
    pub malformed: u64,
    /// Sequence checks of the well-formed frames, before delivery: `gaps` (sequence numbers never
    /// seen), `duplicates` (dropped), `reordered` (late: older than the newest delivered and not seen
    /// before, dropped), `stale` (older than the window: dropped).
    pub seq: SeqTracker,
    /// Reads that failed with an error other than `EAGAIN`.
    pub errors: u64,
    /// The errno of the last of those, 0 when none.
    pub last_errno: i32,
    /// The socket's receive buffer as the kernel set it (`SO_RCVBUF` read back), bytes.
    pub rcvbuf_bytes: usize,
    /// The delay stage's counters, when the receiver has one.
    pub delay: Option<DelayStats>,
}

impl UdpRxStats {
    /// Frames dropped on the receiving side for their sequence number: duplicates, late and stale.
    pub fn dropped_by_sequence(&self) -> u64 {
        self.seq
            .duplicates
            .saturating_add(self.seq.reordered)
            .saturating_add(self.seq.stale)
    }
}

/// What one send came to.
pub(crate) enum Sent {
    Ok,
    Full,
    Refused,
}

/// The sending half's socket and buffer.
pub(crate) struct UdpTx<T> {
    sock: UdpSocket,
    buf: Box<[u8]>,
    encode: fn(&T, &mut [u8]),
    stats: UdpTxStats,
}

impl<T> UdpTx<T> {
    #[inline]
    pub(crate) fn send(&mut self, f: &Frame<T>) -> Sent {
        self.buf[16..24].copy_from_slice(&f.seq.to_le_bytes());
        self.buf[24..32].copy_from_slice(&f.sample_ns.to_le_bytes());
        self.buf[32..40].copy_from_slice(&f.sent_ns.to_le_bytes());
        (self.encode)(&f.payload, &mut self.buf[UDP_HEADER_BYTES..]);
        match self.sock.send(&self.buf) {
            Ok(n) if n == self.buf.len() => {
                self.stats.datagrams = self.stats.datagrams.wrapping_add(1);
                Sent::Ok
            }
            Ok(_) => {
                self.stats.errors = self.stats.errors.wrapping_add(1);
                Sent::Full
            }
            Err(e) => {
                let errno = e.raw_os_error().unwrap_or(0);
                if errno == libc::EAGAIN || errno == libc::ENOBUFS {
                    self.stats.would_block = self.stats.would_block.wrapping_add(1);
                    Sent::Full
                } else if errno == libc::ECONNREFUSED {
                    self.stats.refused = self.stats.refused.wrapping_add(1);
                    Sent::Refused
                } else {
                    self.stats.errors = self.stats.errors.wrapping_add(1);
                    self.stats.last_errno = errno;
                    Sent::Full
                }
            }
        }
    }

    pub(crate) fn stats(&self) -> UdpTxStats {
        self.stats
    }
}

/// The clock a delayed receiver reads, ns.
pub type NetClock = Box<dyn FnMut() -> u64 + Send>;

/// The receiving half's socket, buffer, sequence check and optional delay stage.
pub(crate) struct UdpRx<T> {
    sock: UdpSocket,
    buf: Box<[u8]>,
    wire_len: usize,
    nonce: u64,
    decode: fn(&[u8]) -> Option<T>,
    max_reads: usize,
    delay: Option<(DelayStage<Frame<T>>, NetClock)>,
    stats: UdpRxStats,
}

/// One datagram read.
enum Read<T> {
    Frame(Frame<T>),
    Dropped,
    Empty,
}

impl<T: Copy> UdpRx<T> {
    /// Reads one datagram and checks it (no sequence check).
    #[inline]
    fn read(&mut self) -> Read<T> {
        let n = match self.sock.recv(&mut self.buf) {
            Ok(n) => n,
            Err(e) => {
                let errno = e.raw_os_error().unwrap_or(0);
                if errno != libc::EAGAIN {
                    self.stats.errors = self.stats.errors.wrapping_add(1);
                    self.stats.last_errno = errno;
                }
                return Read::Empty;
            }
        };
        self.stats.datagrams = self.stats.datagrams.wrapping_add(1);
        let b = &self.buf[..n];
        if n < UDP_HEADER_BYTES {
            // Too short to say whose it is: the version and nonce, if present, decide.
            if b.first().is_some_and(|&v| v != UDP_WIRE_VERSION) {
                self.stats.foreign = self.stats.foreign.wrapping_add(1);
            } else {
                self.stats.malformed = self.stats.malformed.wrapping_add(1);
            }
            return Read::Dropped;
        }
        let word = |o: usize| u64::from_le_bytes(b[o..o + 8].try_into().unwrap_or([0; 8]));
        if b[0] != UDP_WIRE_VERSION || b[1] != KIND_FRAME || word(8) != self.nonce {
            self.stats.foreign = self.stats.foreign.wrapping_add(1);
            return Read::Dropped;
        }
        let len = usize::from(u16::from_le_bytes([b[2], b[3]]));
        if n != self.wire_len || UDP_HEADER_BYTES + len != self.wire_len || b[4..8] != [0; 4] {
            self.stats.malformed = self.stats.malformed.wrapping_add(1);
            return Read::Dropped;
        }
        let Some(payload) = (self.decode)(&b[UDP_HEADER_BYTES..n]) else {
            self.stats.malformed = self.stats.malformed.wrapping_add(1);
            return Read::Dropped;
        };
        Read::Frame(Frame {
            seq: word(16),
            sample_ns: word(24),
            sent_ns: word(32),
            payload,
        })
    }

    /// The sequence check: whether `f` is newer than every frame delivered.
    #[inline]
    fn admit(&mut self, f: &Frame<T>) -> bool {
        let newer = f.seq >= self.stats.seq.expected;
        self.stats.seq.observe(f.seq);
        if newer {
            self.stats.delivered = self.stats.delivered.wrapping_add(1);
        }
        newer
    }

    /// The next frame to deliver, if any: at most `max_reads` datagrams are read per call (each takes
    /// one from the socket's bounded buffer, so the call ends, and a flood cannot hold it).
    #[inline]
    pub(crate) fn pop(&mut self) -> Option<Frame<T>> {
        if self.delay.is_none() {
            for _ in 0..self.max_reads {
                match self.read() {
                    Read::Frame(f) => {
                        if self.admit(&f) {
                            return Some(f);
                        }
                    }
                    Read::Dropped => {}
                    Read::Empty => return None,
                }
            }
            return None;
        }
        // Delayed: move what the socket holds into the stage, then release what is due.
        for _ in 0..self.max_reads {
            match self.read() {
                Read::Frame(f) => {
                    if let Some((stage, clock)) = self.delay.as_mut() {
                        let now = clock();
                        let _: Admit = stage.push(f, now);
                    }
                }
                Read::Dropped => {}
                Read::Empty => break,
            }
        }
        loop {
            let f = {
                let (stage, clock) = self.delay.as_mut()?;
                let now = clock();
                stage.pop_due(now)?
            };
            if self.admit(&f) {
                return Some(f);
            }
        }
    }

    /// Empties the socket and the delay stage, due or not (after the run), classifying what it takes;
    /// returns how many frames it would have delivered.
    pub(crate) fn drain(&mut self) -> u64 {
        let mut n: u64 = 0;
        for _ in 0..self.max_reads.saturating_mul(4) {
            match self.read() {
                Read::Frame(f) => match self.delay.as_mut() {
                    Some((stage, _)) => {
                        let _ = stage.push(f, u64::MAX);
                    }
                    None => n += u64::from(self.admit(&f)),
                },
                Read::Dropped => {}
                Read::Empty => break,
            }
        }
        while let Some(f) = self.delay.as_mut().and_then(|(s, _)| s.pop_due(u64::MAX)) {
            n += u64::from(self.admit(&f));
        }
        n
    }

    pub(crate) fn stats(&self) -> UdpRxStats {
        let mut s = self.stats;
        s.delay = self.delay.as_ref().map(|(d, _)| d.stats());
        s
    }
}

/// The payload's bound: the datagram's length.
fn wire_len<T: Wire>(name: &'static str) -> Result<usize, UdpError> {
    if T::WIRE_BYTES > UDP_MAX_PAYLOAD_BYTES {
        return Err(UdpError::Payload {
            name,
            bytes: T::WIRE_BYTES,
            max: UDP_MAX_PAYLOAD_BYTES,
        });
    }
    Ok(UDP_HEADER_BYTES + T::WIRE_BYTES)
}

fn io_err(name: &'static str, call: &'static str) -> impl FnOnce(io::Error) -> UdpError {
    move |source| UdpError::Io { name, call, source }
}

/// Sets `SO_RCVBUF` to `bytes` and reads back what the kernel made of it (it doubles the value asked,
/// within `net.core.rmem_max`).
fn set_rcvbuf(sock: &UdpSocket, bytes: usize) -> io::Result<usize> {
    let fd = sock.as_raw_fd();
    let v: libc::c_int = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
    let len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: `fd` is the open socket `sock` owns for this call; the option's value is a `c_int` that
    // lives through the call, and `len` is its size.
    let r = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&v as *const libc::c_int).cast(),
            len,
        )
    };
    if r != 0 {
        return Err(io::Error::last_os_error());
    }
    let mut got: libc::c_int = 0;
    let mut got_len = len;
    // SAFETY: as above; `got` and `got_len` are writable locals of the sizes given.
    let r = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&mut got as *mut libc::c_int).cast(),
            &mut got_len,
        )
    };
    if r != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(usize::try_from(got).unwrap_or(0))
}

/// The sending half's socket: connected to `peer`, non-blocking, its datagram's constant part written.
pub(crate) fn open_tx<T: Wire>(
    socket: UdpSocket,
    peer: SocketAddr,
    nonce: u64,
    name: &'static str,
) -> Result<UdpTx<T>, UdpError> {
    let wire_len = wire_len::<T>(name)?;
    socket.connect(peer).map_err(io_err(name, "connect"))?;
    socket
        .set_nonblocking(true)
        .map_err(io_err(name, "set_nonblocking"))?;
    let mut buf = vec![0u8; wire_len].into_boxed_slice();
    buf[0] = UDP_WIRE_VERSION;
    buf[1] = KIND_FRAME;
    buf[2..4].copy_from_slice(&(T::WIRE_BYTES as u16).to_le_bytes());
    buf[8..16].copy_from_slice(&nonce.to_le_bytes());
    Ok(UdpTx {
        sock: socket,
        buf,
        encode: <T as Wire>::to_wire,
        stats: UdpTxStats::default(),
    })
}

/// The receiving half's socket: non-blocking, its receive buffer sized for `capacity` frames, with the
/// delay stage when one is given.
pub(crate) fn open_rx<T: Wire>(
    socket: UdpSocket,
    nonce: u64,
    capacity: usize,
    name: &'static str,
    delay: Option<(NetDelay, NetClock)>,
) -> Result<Box<UdpRx<T>>, UdpError> {
    let wire_len = wire_len::<T>(name)?;
    let delay = match delay {
        Some((cfg, clock)) => Some((
            DelayStage::new(cfg).map_err(|source| UdpError::Delay { name, source })?,
            clock,
        )),
        None => None,
    };
    socket
        .set_nonblocking(true)
        .map_err(io_err(name, "set_nonblocking"))?;
    let ask = capacity.saturating_mul(wire_len + UDP_RCVBUF_OVERHEAD_BYTES) / 2;
    let rcvbuf = set_rcvbuf(&socket, ask).map_err(io_err(name, "setsockopt(SO_RCVBUF)"))?;
    Ok(Box::new(UdpRx {
        sock: socket,
        buf: vec![0u8; wire_len + 1].into_boxed_slice(),
        wire_len,
        nonce,
        decode: <T as Wire>::from_wire,
        max_reads: capacity.saturating_mul(2).saturating_add(16),
        delay,
        stats: UdpRxStats {
            rcvbuf_bytes: rcvbuf,
            ..UdpRxStats::default()
        },
    }))
}
