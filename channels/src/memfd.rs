//! The memfd region: a ring of frames in a `memfd_create` mapping, its header and the checks made on
//! opening it, and the halves that push and pop.
//!
//! Layout (all of it atomics or slots, so no byte of it is ever read non-atomically while the other side
//! could write it):
//!
//! ```text
//! offset 0    header (one 128-byte line): magic, layout version, frame size, frame alignment, frame
//!             type hash, capacity, length; each half's state and process id
//! offset 128  head (consumer's index), alone on its 128-byte line
//! offset 256  tail (producer's index), alone on its 128-byte line
//! offset 384+ capacity slots of Frame<T>, from a multiple of max(128, align_of::<Frame<T>>())
//! ```
//!
//! The creator ([`MemfdLink::create`]) makes the memfd (close-on-exec), sizes it, reserves its memory
//! (`fallocate`, so too little memory is an error now, not a SIGBUS in the loop), seals its size, maps
//! it, writes the header and publishes the magic last. Each half maps the fd on its own, checks every
//! header field against the type and capacity it was asked for, and claims its side in the header (a
//! side is claimed once: a second producer or consumer is an error, so the ring stays single-producer
//! single-consumer across processes). Nothing is ever named in `/dev/shm` or the filesystem: the memory
//! lives while an fd or a mapping of it does, and the kernel frees it when the last one goes, however
//! the processes end.

use std::ffi::CString;
use std::fmt;
use std::marker::PhantomData;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::CommandExt;
use std::process::Command;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use crate::ring::{Consumer, Producer, Shared};
use crate::Frame;

/// The header's first word: `b"DLMEMFD\0"` little-endian. A mapping without it is no deltaloop link.
pub const MEMFD_MAGIC: u64 = u64::from_le_bytes(*b"DLMEMFD\0");
/// The layout version this build writes and reads; a header with another is refused.
pub const MEMFD_LAYOUT_VERSION: u64 = 1;
/// Largest alignment of `Frame<T>` a memfd link takes (bytes): one page.
pub const MEMFD_MAX_ALIGN: usize = 4096;
/// Largest capacity of a memfd link (frames), as for every link kind ([`crate::MAX_CAPACITY`]).
const MAX_FRAMES: usize = 1 << 24;

const VACANT: u32 = 0;
const ATTACHED: u32 = 1;
const DROPPED: u32 = 2;
const LOST: u32 = 3;

/// One of a link's two halves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Side {
    /// The sending half (the producer).
    Tx,
    /// The receiving half (the consumer).
    Rx,
}

impl Side {
    /// The other half.
    pub const fn peer(self) -> Side {
        match self {
            Side::Tx => Side::Rx,
            Side::Rx => Side::Tx,
        }
    }
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::Tx => "sending (tx)",
            Side::Rx => "receiving (rx)",
        })
    }
}

/// What the header says of one half of a memfd link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HalfState {
    /// No process has opened this half yet.
    Vacant,
    /// A process holds this half.
    Attached,
    /// The half was dropped (by its holder, normally: its `Drop` sets this). The peer sees the link
    /// abandoned.
    Dropped,
    /// The link's creator declared the holder dead ([`MemfdLink::mark_lost`]): a process killed by a
    /// signal runs no `Drop`, so only a process that saw it die (the parent, by `waitpid`) can say so.
    /// The peer sees the link abandoned.
    Lost,
    /// A value this build never writes (the header was overwritten); read as abandoned.
    Corrupt(u32),
}

impl HalfState {
    fn of(v: u32) -> Self {
        match v {
            VACANT => HalfState::Vacant,
            ATTACHED => HalfState::Attached,
            DROPPED => HalfState::Dropped,
            LOST => HalfState::Lost,
            other => HalfState::Corrupt(other),
        }
    }
}

impl fmt::Display for HalfState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HalfState::Vacant => f.write_str("vacant"),
            HalfState::Attached => f.write_str("attached"),
            HalfState::Dropped => f.write_str("dropped"),
            HalfState::Lost => f.write_str("lost"),
            HalfState::Corrupt(v) => write!(f, "corrupt ({v})"),
        }
    }
}

/// A memfd link that cannot be made or opened. Every variant names the value and what it should be.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum MemfdError {
    /// A system call failed (`errno` is the OS error number).
    #[error("{call} failed: {} (errno {errno})", std::io::Error::from_raw_os_error(*errno))]
    Os {
        /// The call, e.g. `memfd_create`, `fallocate`, `mmap`.
        call: &'static str,
        /// The OS error number.
        errno: i32,
    },
    /// Capacity 0 or above the maximum.
    #[error("memfd link capacity {capacity} frames is outside 1..={max}")]
    Capacity {
        /// Requested capacity (frames).
        capacity: usize,
        /// The maximum (frames).
        max: usize,
    },
    /// `Frame<T>` is aligned to more than a page.
    #[error("memfd link frame alignment {align} bytes exceeds the maximum {max}")]
    Alignment {
        /// `align_of::<Frame<T>>()` (bytes).
        align: usize,
        /// [`MEMFD_MAX_ALIGN`].
        max: usize,
    },
    /// The fd is not a memfd whose size is sealed (`F_GET_SEALS` failed or lacks shrink and grow).
    #[error("fd {fd} is not a size-sealed memfd ({reason})")]
    NotMemfd {
        /// The fd number.
        fd: RawFd,
        /// What the check found.
        reason: &'static str,
    },
    /// The mapping is shorter than the header.
    #[error("memfd link of {len} bytes is shorter than its {min}-byte header")]
    TooShort {
        /// The memfd's length (bytes).
        len: u64,
        /// The header's length (bytes).
        min: u64,
    },
    /// The first word is not [`MEMFD_MAGIC`].
    #[error("memfd link magic {found:#018x}, expected {expected:#018x}: not a deltaloop link")]
    BadMagic {
        /// What the header holds.
        found: u64,
        /// [`MEMFD_MAGIC`].
        expected: u64,
    },
    /// A header field disagrees with what the opener asked for: the frame type, its size or alignment,
    /// the capacity, the layout version or the length.
    #[error("memfd link {what} is {found}, expected {expected} (opened with the wrong frame type, capacity or build?)")]
    Mismatch {
        /// Which field: `layout version`, `frame size (bytes)`, `frame alignment (bytes)`, `frame type
        /// hash`, `capacity (frames)` or `length (bytes)`.
        what: &'static str,
        /// What the header (or the memfd) holds.
        found: u64,
        /// What this opener expects.
        expected: u64,
    },
    /// The half is held, was dropped, or its holder was declared lost: each half is opened once.
    #[error("the {side} half of memfd link is {state}, not vacant: each half is opened once")]
    HalfTaken {
        /// The half asked for.
        side: Side,
        /// Its state in the header.
        state: HalfState,
    },
    /// The ring's indices in the header are outside `0..2 * capacity`.
    #[error("memfd link indices head {head}, tail {tail} are outside 0..{limit}")]
    Indices {
        /// The head index found.
        head: u64,
        /// The tail index found.
        tail: u64,
        /// `2 * capacity`.
        limit: u64,
    },
    /// Capacity times the frame size does not fit the address space.
    #[error("memfd link of {capacity} frames of {frame_bytes} bytes is too large to map")]
    TooLarge {
        /// Requested capacity (frames).
        capacity: usize,
        /// `size_of::<Frame<T>>()` (bytes).
        frame_bytes: usize,
    },
}

fn os(call: &'static str) -> MemfdError {
    MemfdError::Os {
        call,
        errno: std::io::Error::last_os_error().raw_os_error().unwrap_or(0),
    }
}

#[repr(C)]
struct Header {
    magic: AtomicU64,
    version: AtomicU64,
    frame_size: AtomicU64,
    frame_align: AtomicU64,
    type_hash: AtomicU64,
    capacity: AtomicU64,
    total_len: AtomicU64,
    tx_state: AtomicU32,
    rx_state: AtomicU32,
    tx_pid: AtomicU32,
    rx_pid: AtomicU32,
}

impl Header {
    fn state(&self, side: Side) -> &AtomicU32 {
        match side {
            Side::Tx => &self.tx_state,
            Side::Rx => &self.rx_state,
        }
    }
    fn pid(&self, side: Side) -> &AtomicU32 {
        match side {
            Side::Tx => &self.tx_pid,
            Side::Rx => &self.rx_pid,
        }
    }
}

#[repr(C, align(128))]
struct Line<T>(T);

#[repr(C)]
struct Control {
    header: Line<Header>,
    head: Line<AtomicU64>,
    tail: Line<AtomicU64>,
}

const CONTROL_LEN: usize = std::mem::size_of::<Control>();

/// Where the slots start and how long the memfd is, for `Frame<T>` and a capacity.
#[derive(Clone, Copy, Debug)]
struct Layout {
    frame_size: u64,
    frame_align: u64,
    type_hash: u64,
    capacity: u64,
    slots_offset: usize,
    total_len: usize,
}

/// FNV-1a, 64 bits: a fixed hash of the frame type's name, the same in every process of one build.
fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn layout<T>(capacity: usize) -> Result<Layout, MemfdError> {
    if capacity == 0 || capacity > MAX_FRAMES {
        return Err(MemfdError::Capacity {
            capacity,
            max: MAX_FRAMES,
        });
    }
    let size = std::mem::size_of::<Frame<T>>();
    let align = std::mem::align_of::<Frame<T>>();
    if align > MEMFD_MAX_ALIGN {
        return Err(MemfdError::Alignment {
            align,
            max: MEMFD_MAX_ALIGN,
        });
    }
    let a = align.max(128);
    let slots_offset = CONTROL_LEN.div_ceil(a) * a;
    let total_len = size
        .checked_mul(capacity)
        .and_then(|b| b.checked_add(slots_offset))
        .filter(|&t| t <= isize::MAX as usize)
        .ok_or(MemfdError::TooLarge {
            capacity,
            frame_bytes: size,
        })?;
    Ok(Layout {
        frame_size: size as u64,
        frame_align: align as u64,
        type_hash: fnv1a(std::any::type_name::<Frame<T>>()),
        capacity: capacity as u64,
        slots_offset,
        total_len,
    })
}

/// A shared mapping of a memfd, unmapped on drop.
struct Mapping {
    ptr: NonNull<u8>,
    len: usize,
}

// SAFETY: a Mapping is an address range that no Rust object aliases; every access to it goes through
// atomics (the header and indices) or the ring protocol (the slots), which order it between threads.
unsafe impl Send for Mapping {}
// SAFETY: as for Send: shared references only reach atomics.
unsafe impl Sync for Mapping {}

impl Mapping {
    /// Maps `len` bytes of `fd`, shared, read and write, with every page faulted in now.
    fn new(fd: BorrowedFd<'_>, len: usize) -> Result<Self, MemfdError> {
        // SAFETY: a new shared mapping at an address the kernel picks: it aliases no Rust object; the
        // arguments are valid (length checked non-zero by the callers, fd borrowed open).
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_POPULATE,
                fd.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(os("mmap"));
        }
        let ptr = NonNull::new(p.cast::<u8>()).ok_or(MemfdError::Os {
            call: "mmap",
            errno: 0,
        })?;
        Ok(Mapping { ptr, len })
    }

    fn control(&self) -> &Control {
        debug_assert!(self.len >= CONTROL_LEN);
        // SAFETY: the mapping is page-aligned (so aligned for Control's 128), at least CONTROL_LEN long
        // (checked before any Mapping is made: the creator sizes it, openers check the length), and
        // Control is atomics only, valid for any bytes; the reference lives no longer than `self`.
        unsafe { &*self.ptr.as_ptr().cast::<Control>() }
    }

    fn header(&self) -> &Header {
        &self.control().header.0
    }
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: our own mapping, of this length; every reference into it borrows `self`, so none
        // outlives it.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), self.len) };
    }
}

fn memfd_name(name: &str) -> CString {
    let mut s: String = format!("deltaloop:{name}")
        .chars()
        .map(|c| if c == '\0' { '?' } else { c })
        .collect();
    // memfd_create takes at most 249 bytes of name.
    while s.len() > 240 {
        s.pop();
    }
    CString::new(s).unwrap_or_default()
}

/// Makes the memfd: close-on-exec, `len` bytes reserved, size sealed.
fn create_fd(name: &str, len: usize) -> Result<OwnedFd, MemfdError> {
    let cname = memfd_name(name);
    // SAFETY: `cname` is NUL-terminated and lives across the call; the flags are valid.
    let raw =
        unsafe { libc::memfd_create(cname.as_ptr(), libc::MFD_CLOEXEC | libc::MFD_ALLOW_SEALING) };
    if raw < 0 {
        return Err(os("memfd_create"));
    }
    // SAFETY: `raw` is the new fd the call just returned: open, and owned by nothing else.
    let fd = unsafe { OwnedFd::from_raw_fd(raw) };
    let len_off = libc::off_t::try_from(len).map_err(|_| MemfdError::Os {
        call: "ftruncate",
        errno: libc::EFBIG,
    })?;
    // SAFETY: plain calls on an fd we own.
    if unsafe { libc::ftruncate(fd.as_raw_fd(), len_off) } != 0 {
        return Err(os("ftruncate"));
    }
    // Reserve the pages now: too little memory fails here, before any run, instead of a SIGBUS later.
    // SAFETY: as above.
    if unsafe { libc::fallocate(fd.as_raw_fd(), 0, 0, len_off) } != 0 {
        return Err(os("fallocate"));
    }
    let seals = libc::F_SEAL_SHRINK | libc::F_SEAL_GROW | libc::F_SEAL_SEAL;
    // SAFETY: as above.
    if unsafe { libc::fcntl(fd.as_raw_fd(), libc::F_ADD_SEALS, seals) } != 0 {
        return Err(os("fcntl(F_ADD_SEALS)"));
    }
    Ok(fd)
}

/// Maps `fd` and checks its header against `Frame<T>` and `capacity`.
fn open_mapping<T>(fd: BorrowedFd<'_>, capacity: usize) -> Result<(Mapping, Layout), MemfdError> {
    let want = layout::<T>(capacity)?;
    let raw = fd.as_raw_fd();
    // SAFETY: a query on a borrowed open fd.
    let seals = unsafe { libc::fcntl(raw, libc::F_GET_SEALS) };
    if seals < 0 {
        return Err(MemfdError::NotMemfd {
            fd: raw,
            reason: "F_GET_SEALS failed: not a memfd",
        });
    }
    let need = libc::F_SEAL_SHRINK | libc::F_SEAL_GROW;
    if seals & need != need {
        return Err(MemfdError::NotMemfd {
            fd: raw,
            reason: "its size is not sealed",
        });
    }
    // SAFETY: all-zero is a valid `stat` (integers only), and fstat fills it for a borrowed open fd.
    let mut st: libc::stat = unsafe { std::mem::zeroed() };
    // SAFETY: as above.
    if unsafe { libc::fstat(raw, &mut st) } != 0 {
        return Err(os("fstat"));
    }
    let len = u64::try_from(st.st_size).unwrap_or(0);
    if len < CONTROL_LEN as u64 {
        return Err(MemfdError::TooShort {
            len,
            min: CONTROL_LEN as u64,
        });
    }
    let map = Mapping::new(fd, len as usize)?;
    let h = map.header();
    let magic = h.magic.load(Ordering::Acquire);
    if magic != MEMFD_MAGIC {
        return Err(MemfdError::BadMagic {
            found: magic,
            expected: MEMFD_MAGIC,
        });
    }
    let checks = [
        (
            "layout version",
            h.version.load(Ordering::Relaxed),
            MEMFD_LAYOUT_VERSION,
        ),
        (
            "frame size (bytes)",
            h.frame_size.load(Ordering::Relaxed),
            want.frame_size,
        ),
        (
            "frame alignment (bytes)",
            h.frame_align.load(Ordering::Relaxed),
            want.frame_align,
        ),
        (
            "frame type hash",
            h.type_hash.load(Ordering::Relaxed),
            want.type_hash,
        ),
        (
            "capacity (frames)",
            h.capacity.load(Ordering::Relaxed),
            want.capacity,
        ),
        ("length (bytes)", len, want.total_len as u64),
    ];
    for (what, found, expected) in checks {
        if found != expected {
            return Err(MemfdError::Mismatch {
                what,
                found,
                expected,
            });
        }
    }
    Ok((map, want))
}

/// One half's view of the region: its own mapping, its side claimed in the header.
pub(crate) struct Half<T> {
    map: Mapping,
    slots: NonNull<Frame<T>>,
    side: Side,
    _t: PhantomData<fn() -> T>,
}

// SAFETY: a Half moves `Frame<T>` values between threads (or processes) through the ring protocol; that
// is sound when `T: Send`. The raw slot pointer points into `map`, which moves with it.
unsafe impl<T: Send> Send for Half<T> {}

impl<T> Half<T> {
    /// Maps `fd`, checks it, and claims `side`.
    fn open(fd: BorrowedFd<'_>, capacity: usize, side: Side) -> Result<Self, MemfdError> {
        let (map, layout) = open_mapping::<T>(fd, capacity)?;
        let h = map.header();
        if let Err(s) =
            h.state(side)
                .compare_exchange(VACANT, ATTACHED, Ordering::AcqRel, Ordering::Acquire)
        {
            return Err(MemfdError::HalfTaken {
                side,
                state: HalfState::of(s),
            });
        }
        h.pid(side).store(std::process::id(), Ordering::Relaxed);
        // SAFETY: `slots_offset` is within the mapping (the length check above equals
        // `slots_offset + capacity * size`), so the pointer is in bounds and not null; it is aligned
        // for Frame<T> (the offset is a multiple of its alignment, the mapping page-aligned).
        let slots = unsafe { NonNull::new_unchecked(map.ptr.as_ptr().add(layout.slots_offset)) }
            .cast::<Frame<T>>();
        Ok(Half {
            map,
            slots,
            side,
            _t: PhantomData,
        })
    }

    /// True once the other half was dropped or declared lost (Acquire: every frame it published before
    /// is visible after this returns true).
    #[inline]
    pub(crate) fn peer_gone(&self) -> bool {
        self.map
            .header()
            .state(self.side.peer())
            .load(Ordering::Acquire)
            >= DROPPED
    }
}

impl<T> Drop for Half<T> {
    fn drop(&mut self) {
        // Release: the peer that reads "dropped" with Acquire sees every frame published before.
        let _ = self.map.header().state(self.side).compare_exchange(
            ATTACHED,
            DROPPED,
            Ordering::AcqRel,
            Ordering::Relaxed,
        );
    }
}

// SAFETY: head and tail are the region's two index lines, the same for both halves (they map the same
// memfd); the capacity was checked against the header and the memfd's length on open, so slots
// `0..capacity` lie in the mapping, aligned for Frame<T>; `write`/`read` are called under the ring
// protocol's contract.
unsafe impl<T: Copy> Shared for Half<T> {
    type Item = Frame<T>;
    type Idx = AtomicU64;
    #[inline]
    fn head(&self) -> &AtomicU64 {
        &self.map.control().head.0
    }
    #[inline]
    fn tail(&self) -> &AtomicU64 {
        &self.map.control().tail.0
    }
    #[inline]
    unsafe fn write(&self, slot: u64, value: Frame<T>) {
        // SAFETY: the caller's contract: `slot < capacity` (in the mapping) and exclusive.
        unsafe { self.slots.as_ptr().add(slot as usize).write(value) }
    }
    #[inline]
    unsafe fn read(&self, slot: u64) -> Frame<T> {
        // SAFETY: the caller's contract: `slot < capacity`, published. The bytes are a `Frame<T>` this
        // build's producer wrote (the header's type checks), or for a process link `T: Plain`.
        unsafe { self.slots.as_ptr().add(slot as usize).read() }
    }
}

/// The producing half of a memfd link.
pub(crate) type MemfdTx<T> = Producer<Half<T>>;
/// The consuming half of a memfd link.
pub(crate) type MemfdRx<T> = Consumer<Half<T>>;

/// The error for a half whose header holds indices out of range.
fn indices_error<T>(half: &Half<T>, capacity: usize) -> MemfdError {
    let c = half.map.control();
    MemfdError::Indices {
        head: c.head.0.load(Ordering::Relaxed),
        tail: c.tail.0.load(Ordering::Relaxed),
        limit: 2 * capacity as u64,
    }
}

/// Opens the sending half of the memfd link `fd` of `capacity` frames.
pub(crate) fn open_tx<T: Copy>(
    fd: BorrowedFd<'_>,
    capacity: usize,
) -> Result<MemfdTx<T>, MemfdError> {
    let half = Half::<T>::open(fd, capacity, Side::Tx)?;
    let err = indices_error(&half, capacity);
    Producer::new(half, capacity as u64).ok_or(err)
}

/// Opens the receiving half of the memfd link `fd` of `capacity` frames.
pub(crate) fn open_rx<T: Copy>(
    fd: BorrowedFd<'_>,
    capacity: usize,
) -> Result<MemfdRx<T>, MemfdError> {
    let half = Half::<T>::open(fd, capacity, Side::Rx)?;
    let err = indices_error(&half, capacity);
    Consumer::new(half, capacity as u64).ok_or(err)
}

/// Both halves of a new memfd link in this process (between two threads): the fd is closed once both
/// are mapped, so no other process can open it.
pub(crate) fn pair<T: Copy>(
    capacity: usize,
    name: &str,
) -> Result<(MemfdTx<T>, MemfdRx<T>), MemfdError> {
    let region = MemfdLink::<T>::create_any(capacity, name)?;
    let tx = open_tx::<T>(region.fd(), capacity)?;
    let rx = open_rx::<T>(region.fd(), capacity)?;
    Ok((tx, rx))
}

/// A memfd link as its creator holds it: the memfd and a mapping of the header. The two halves are
/// opened from its fd, here ([`MemfdLink::tx`], [`MemfdLink::rx`]) or in a child that inherited it
/// ([`MemfdLink::hand_to`], then [`crate::memfd_tx`] / [`crate::memfd_rx`] there).
///
/// The creator outlives the halves it hands out in the sense that matters: it is the one that can
/// declare a half's process dead ([`MemfdLink::mark_lost`]). Dropping it closes its fd and mapping;
/// the memory lives on while any half maps it.
///
/// ```
/// use deltaloop_channels::{HalfState, MemfdLink, Side};
/// let link = MemfdLink::<[f64; 3]>::create(4, "encoder->control").unwrap();
/// let mut tx = link.tx("encoder->control").unwrap();
/// let mut rx = link.rx("encoder->control").unwrap();
/// tx.send_payload([1.0, 2.0, 3.0], 10, 20).unwrap();
/// assert_eq!(rx.try_recv().unwrap().payload, [1.0, 2.0, 3.0]);
/// assert_eq!(link.state(Side::Tx), HalfState::Attached);
/// drop(tx);
/// assert!(rx.is_abandoned());
/// assert_eq!(link.state(Side::Tx), HalfState::Dropped);
/// ```
pub struct MemfdLink<T> {
    fd: OwnedFd,
    map: Mapping,
    layout: Layout,
    _t: PhantomData<fn() -> T>,
}

impl<T> fmt::Debug for MemfdLink<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("MemfdLink")
            .field("fd", &self.fd.as_raw_fd())
            .field("capacity", &self.layout.capacity)
            .field("len_bytes", &self.layout.total_len)
            .field("tx", &self.state(Side::Tx))
            .field("rx", &self.state(Side::Rx))
            .finish()
    }
}

impl<T: crate::Plain> MemfdLink<T> {
    /// Makes a memfd link of `capacity` frames of `Frame<T>`, named `deltaloop:NAME` in
    /// `/proc/PID/fd` (nowhere in the filesystem). Its fd is close-on-exec: [`MemfdLink::hand_to`]
    /// passes it to one child.
    ///
    /// # Errors
    /// [`MemfdError::Capacity`] for 0 or above 2^24; [`MemfdError::Alignment`], [`MemfdError::TooLarge`];
    /// [`MemfdError::Os`] when `memfd_create`, `ftruncate`, `fallocate` (too little memory:
    /// `ENOSPC`/`ENOMEM`), `fcntl` or `mmap` fails.
    pub fn create(capacity: usize, name: &str) -> Result<Self, MemfdError> {
        Self::create_any(capacity, name)
    }
}

impl<T> MemfdLink<T> {
    /// [`MemfdLink::create`] for any `T`: only for halves that stay in this process.
    pub(crate) fn create_any(capacity: usize, name: &str) -> Result<Self, MemfdError> {
        let layout = layout::<T>(capacity)?;
        let fd = create_fd(name, layout.total_len)?;
        let map = Mapping::new(fd.as_fd(), layout.total_len)?;
        let h = map.header();
        h.version.store(MEMFD_LAYOUT_VERSION, Ordering::Relaxed);
        h.frame_size.store(layout.frame_size, Ordering::Relaxed);
        h.frame_align.store(layout.frame_align, Ordering::Relaxed);
        h.type_hash.store(layout.type_hash, Ordering::Relaxed);
        h.capacity.store(layout.capacity, Ordering::Relaxed);
        h.total_len
            .store(layout.total_len as u64, Ordering::Relaxed);
        // Published last: an opener that sees the magic (Acquire) sees every field above.
        h.magic.store(MEMFD_MAGIC, Ordering::Release);
        Ok(MemfdLink {
            fd,
            map,
            layout,
            _t: PhantomData,
        })
    }

    /// The memfd (close-on-exec in this process).
    pub fn fd(&self) -> BorrowedFd<'_> {
        self.fd.as_fd()
    }

    /// Capacity (frames).
    pub fn capacity(&self) -> usize {
        self.layout.capacity as usize
    }

    /// Length of the memfd (bytes): header, indices and slots.
    pub fn len_bytes(&self) -> usize {
        self.layout.total_len
    }

    /// What the header says of `side`.
    pub fn state(&self, side: Side) -> HalfState {
        HalfState::of(self.map.header().state(side).load(Ordering::Acquire))
    }

    /// The process id that opened `side`, once it has been opened.
    pub fn pid(&self, side: Side) -> Option<u32> {
        match self.state(side) {
            HalfState::Vacant => None,
            _ => Some(self.map.header().pid(side).load(Ordering::Relaxed)),
        }
    }

    /// Declares the process holding `side` dead (seen by `waitpid`, a pidfd or a closed pipe): unless
    /// the half was already dropped, it becomes [`HalfState::Lost`], and the peer's `is_abandoned` turns
    /// true, so its sends are refused as `Disconnected` once the ring is full and its receives end in
    /// `RecvError::Disconnected` once the frames in flight are taken. Frames the dead process published
    /// before it died stay readable. Returns the state before.
    ///
    /// A process killed by a signal never sets its half's state itself: without this call its peer sees
    /// the link full (or empty) for ever, never abandoned.
    pub fn mark_lost(&self, side: Side) -> HalfState {
        let cell = self.map.header().state(side);
        let mut cur = cell.load(Ordering::Acquire);
        loop {
            if cur >= DROPPED {
                return HalfState::of(cur);
            }
            match cell.compare_exchange(cur, LOST, Ordering::AcqRel, Ordering::Acquire) {
                Ok(_) => return HalfState::of(cur),
                Err(now) => cur = now,
            }
        }
    }

    /// Arranges for `cmd`'s child to inherit this memfd, and returns the fd number it will have there
    /// (the same as here): pass it to the child (an argument or an environment variable) with the
    /// capacity, and open the half there with [`crate::memfd_tx`] or [`crate::memfd_rx`].
    ///
    /// How: the fd stays close-on-exec in this process, so no other child started meanwhile (by another
    /// thread) inherits it; a `pre_exec` hook clears `FD_CLOEXEC` in this child only, between its fork
    /// and its exec (one `fcntl` pair: async-signal-safe, no allocation). Spawn `cmd` while this link
    /// lives: if the number were reused by then, the child's open fails the header checks (an error,
    /// never a wrong mapping).
    pub fn hand_to(&self, cmd: &mut Command) -> RawFd {
        inherit_fd(cmd, self.fd.as_fd())
    }
}

/// Arranges for `cmd`'s child to inherit `fd`, and returns the fd number it will have there (the same as
/// here): the way a memfd (a link's, a control mapping's) reaches a child process.
///
/// The fd stays close-on-exec in this process, so no other child started meanwhile (by another thread)
/// inherits it; a `pre_exec` hook clears `FD_CLOEXEC` in this child only, between its fork and its exec.
/// Spawn `cmd` while `fd` is open: the number is what the hook clears.
pub fn inherit_fd(cmd: &mut Command, fd: BorrowedFd<'_>) -> RawFd {
    let fd = fd.as_raw_fd();
    // SAFETY: the hook runs in the child between fork and exec, where only async-signal-safe calls are
    // allowed: it makes two `fcntl` calls on an fd number and builds an io::Error from errno (no
    // allocation, no lock).
    unsafe {
        cmd.pre_exec(move || {
            let flags = libc::fcntl(fd, libc::F_GETFD);
            if flags < 0 || libc::fcntl(fd, libc::F_SETFD, flags & !libc::FD_CLOEXEC) < 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        })
    };
    fd
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_puts_the_indices_on_their_own_lines() {
        assert_eq!(std::mem::size_of::<Header>(), 72);
        assert_eq!(CONTROL_LEN, 384);
        assert_eq!(std::mem::offset_of!(Control, head), 128);
        assert_eq!(std::mem::offset_of!(Control, tail), 256);
        let l = layout::<u64>(8).unwrap();
        assert_eq!((l.slots_offset, l.frame_size), (384, 32));
        assert_eq!(l.total_len, 384 + 8 * 32);
        #[repr(align(512))]
        #[derive(Clone, Copy)]
        #[allow(dead_code)]
        struct Big(u8);
        let l = layout::<Big>(2).unwrap();
        assert_eq!(l.slots_offset, 512);
        #[repr(align(8192))]
        #[derive(Clone, Copy)]
        #[allow(dead_code)]
        struct Huge(u8);
        assert_eq!(
            layout::<Huge>(1).unwrap_err(),
            MemfdError::Alignment {
                align: 8192,
                max: 4096
            }
        );
        assert!(matches!(
            layout::<u8>(0),
            Err(MemfdError::Capacity { capacity: 0, .. })
        ));
    }

    #[test]
    fn type_hash_tells_same_size_types_apart() {
        assert_ne!(
            layout::<u64>(1).unwrap().type_hash,
            layout::<i64>(1).unwrap().type_hash
        );
        assert_ne!(
            layout::<u64>(1).unwrap().type_hash,
            layout::<f64>(1).unwrap().type_hash
        );
    }

    #[test]
    fn names_are_bounded_and_nul_free() {
        assert_eq!(memfd_name("a\0b").to_str().unwrap(), "deltaloop:a?b");
        assert!(memfd_name(&"x".repeat(1000)).as_bytes().len() <= 240);
    }
}
