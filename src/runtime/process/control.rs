//! The run's shared control in a small memfd mapping: the state the workers share as threads
//! (`Shared`: progress, the last period, the abort flag), plus the start and end handshakes of a
//! process run (ready, go, ended, drain), the release instant `t0_ns`, and each worker process's own
//! progress (`beats`: what the parent watches for a hung worker). The parent creates it, every
//! worker process inherits its fd at exec (and only they: it is close-on-exec in the parent, cleared in
//! each worker between fork and exec) and maps it; nothing is named in the filesystem, and the kernel
//! frees it when the last fd and mapping go, however the processes end.

use std::os::fd::{AsFd, AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64};

use crossbeam::utils::CachePadded;

use crate::runtime::stage::shared::SharedCell;
use crate::runtime::stage::worker::Shared;

/// "DLCTRL" and a layout version: what a worker checks before it trusts the mapping.
const MAGIC: u64 = u64::from_le_bytes(*b"DLCTRL\0\x02");

/// The most worker processes a run has: one per node.
pub const MAX_WORKERS: usize = 4;

/// The mapping's layout. Zeroed memory is a valid value of every field (atomics only).
#[repr(C)]
pub struct ControlBlock {
    /// `MAGIC`, stored last by the parent.
    pub magic: AtomicU64,
    /// Worker processes that are built, pinned and waiting for `go`.
    pub ready: AtomicU32,
    /// 0: wait; 1: run (`t0_ns` is set); 2: the run will not start (leave).
    pub go: AtomicU32,
    /// Worker processes whose worker has ended.
    pub ended: AtomicU32,
    /// Set by the parent once every worker has ended (or the ones left, after a death): drain, stop,
    /// hand back.
    pub drain: AtomicU32,
    /// The release instant of period 0 on the run's clock, ns.
    pub t0_ns: AtomicU64,
    /// `Shared::progress`.
    pub progress: CachePadded<AtomicU64>,
    /// `Shared::last_cycle`.
    pub last_cycle: CachePadded<AtomicU64>,
    /// `Shared::abort`.
    pub abort: CachePadded<AtomicBool>,
    /// Each worker process's progress, by worker index: the periods its worker has stepped (`k + 1`
    /// after period `k`), a relaxed store once a period by that worker alone (`Shared::beat`), each on
    /// cache lines of its own. The parent reads them to see a hung worker and to time a `kill:` or
    /// `hang:` injection.
    pub beats: [CachePadded<AtomicU64>; MAX_WORKERS],
}

/// Bytes mapped: the block, rounded up to a page.
const LEN: usize = 4096;
const _: () = assert!(std::mem::size_of::<ControlBlock>() <= LEN);

/// Why the control mapping could not be made or opened.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// A system call failed.
    #[error("the run's control mapping: {call} failed: {source}")]
    Os {
        /// The call.
        call: &'static str,
        /// Its error.
        #[source]
        source: std::io::Error,
    },
    /// The fd given is no control mapping of this version.
    #[error("fd {0} is no deltaloop control mapping of this version")]
    NotControl(RawFd),
    /// The fd given is no memfd of the length its mapping needs.
    #[error("fd {fd} is no memfd of at least {len} bytes")]
    NotMemfd {
        /// The fd.
        fd: RawFd,
        /// The bytes its mapping needs.
        len: usize,
    },
}

fn os(call: &'static str) -> ControlError {
    ControlError::Os {
        call,
        source: std::io::Error::last_os_error(),
    }
}

/// The control mapping, as the parent holds it (and unmaps it when dropped).
pub struct ControlMap {
    fd: OwnedFd,
    block: std::ptr::NonNull<ControlBlock>,
}

// SAFETY: the block is atomics only; sharing references to it between threads is what atomics are for.
unsafe impl Send for ControlMap {}
// SAFETY: as above.
unsafe impl Sync for ControlMap {}

/// A shared mapping of `len` bytes of `fd` (at least `len` long: created so, or checked by the caller).
fn map_len(fd: RawFd, len: usize) -> Result<std::ptr::NonNull<u8>, ControlError> {
    // SAFETY: a fresh shared mapping of `len` bytes of `fd`; the kernel picks the address; the result is
    // checked against MAP_FAILED.
    let p = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            len,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            fd,
            0,
        )
    };
    if p == libc::MAP_FAILED {
        return Err(os("mmap"));
    }
    std::ptr::NonNull::new(p.cast()).ok_or_else(|| os("mmap"))
}

/// A new memfd named `name`, `len` bytes of zeros, close-on-exec, and its shared mapping: what the
/// control mapping and the other mappings a process run shares (`seconds_map`) are made of.
///
/// # Errors
/// [`ControlError::Os`] when `memfd_create`, `ftruncate` or `mmap` fails.
pub(super) fn memfd_mapping(
    name: &std::ffi::CStr,
    len: usize,
) -> Result<(OwnedFd, std::ptr::NonNull<u8>), ControlError> {
    // SAFETY: a NUL-terminated name; flags the call knows.
    let raw = unsafe { libc::memfd_create(name.as_ptr(), libc::MFD_CLOEXEC) };
    if raw < 0 {
        return Err(os("memfd_create"));
    }
    // SAFETY: `raw` is a fresh fd this function owns from here on.
    let fd = unsafe { OwnedFd::from_raw_fd(raw) };
    let size = libc::off_t::try_from(len).map_err(|_| ControlError::Os {
        call: "ftruncate",
        source: std::io::Error::from(std::io::ErrorKind::InvalidInput),
    })?;
    // SAFETY: a valid fd and a length that fits an off_t.
    if unsafe { libc::ftruncate(fd.as_raw_fd(), size) } != 0 {
        return Err(os("ftruncate"));
    }
    let p = map_len(fd.as_raw_fd(), len)?;
    Ok((fd, p))
}

/// A worker process's mapping of the inherited memfd `fd` of at least `len` bytes, for the rest of the
/// process's life (never unmapped), the fd closed.
///
/// # Errors
/// [`ControlError::NotMemfd`] when `fd` is no regular file (a memfd) of at least `len` bytes;
/// [`ControlError::Os`] when `mmap` fails.
pub(super) fn map_inherited_for_life(
    fd: RawFd,
    len: usize,
) -> Result<std::ptr::NonNull<u8>, ControlError> {
    // SAFETY: `st` is a plain C struct the call fills.
    let mut st: libc::stat = unsafe { std::mem::zeroed() };
    // SAFETY: `fd` is an int; a bad one is EBADF, reported.
    if unsafe { libc::fstat(fd, &mut st) } != 0 {
        return Err(ControlError::NotMemfd { fd, len });
    }
    if (st.st_mode & libc::S_IFMT) != libc::S_IFREG || (st.st_size as u64) < len as u64 {
        return Err(ControlError::NotMemfd { fd, len });
    }
    let p = map_len(fd, len)?;
    // SAFETY: the fd was inherited for this process alone and is not used after this (the mapping holds
    // the memory).
    unsafe { libc::close(fd) };
    Ok(p)
}

impl ControlMap {
    /// A new mapping, zeroed, its magic set.
    ///
    /// # Errors
    /// [`ControlError::Os`] when `memfd_create`, `ftruncate` or `mmap` fails.
    pub fn create() -> Result<ControlMap, ControlError> {
        let (fd, p) = memfd_mapping(c"deltaloop:control", LEN)?;
        let block = p.cast();
        let m = ControlMap { fd, block };
        m.block()
            .magic
            .store(MAGIC, std::sync::atomic::Ordering::Release);
        Ok(m)
    }

    /// The block.
    pub fn block(&self) -> &ControlBlock {
        // SAFETY: mapped for LEN >= size_of::<ControlBlock>() bytes, page-aligned, zero-filled by the
        // kernel (a valid value of every atomic field), unmapped only in `drop`, after the borrow ends.
        unsafe { self.block.as_ref() }
    }

    /// Lets the child `cmd` will start inherit the mapping's fd (and no other child: the fd stays
    /// close-on-exec here; the flag is cleared in that child between fork and exec). Returns the fd's
    /// number, the same in the child.
    pub fn hand_to(&self, cmd: &mut Command) -> RawFd {
        deltaloop_channels::inherit_fd(cmd, self.fd.as_fd())
    }
}

impl Drop for ControlMap {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `create`, LEN bytes, unmapped once; no reference into it outlives
        // `self` (`block` borrows `self`).
        unsafe { libc::munmap(self.block.as_ptr().cast(), LEN) };
    }
}

/// A worker process's view of the mapping of the inherited `fd`: mapped for the rest of the process's
/// life (never unmapped: the worker's `Shared` holds `'static` references into it), the fd closed.
///
/// # Errors
/// [`ControlError::NotMemfd`] when the fd is no memfd of at least the block's size,
/// [`ControlError::NotControl`] when it has not the magic; [`ControlError::Os`] when `mmap` fails.
pub fn open_for_life(fd: RawFd) -> Result<&'static ControlBlock, ControlError> {
    let p = map_inherited_for_life(fd, LEN)?;
    // SAFETY: mapped for LEN bytes, page-aligned, never unmapped while the process lives (so 'static);
    // atomics only, every bit pattern a value.
    let block: &'static ControlBlock = unsafe { p.cast().as_ref() };
    if block.magic.load(std::sync::atomic::Ordering::Acquire) != MAGIC {
        return Err(ControlError::NotControl(fd));
    }
    Ok(block)
}

impl ControlBlock {
    /// The run's shared state as worker `worker`'s process reads and writes it: every atomic in the
    /// mapping, so progress, a stop and an abort reach every process exactly as they reach threads; its
    /// own progress goes to its beat (none past [`MAX_WORKERS`]: the placement has at most that many).
    pub(crate) fn shared(&'static self, worker: usize) -> Shared {
        Shared {
            progress: SharedCell::Mapped(&self.progress),
            last_cycle: SharedCell::Mapped(&*self.last_cycle),
            abort: SharedCell::Mapped(&*self.abort),
            beat: self.beats.get(worker).map(|b| &**b),
        }
    }
}
