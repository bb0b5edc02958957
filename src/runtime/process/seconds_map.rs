//! `--hlog` in a process run: the seconds mirror's counters (`account::seconds`) in one memfd mapping
//! that the parent makes once per process ([`share`]) and every worker process of a run maps from its
//! inherited fd (`open`). The stages of each worker count into it as they count into a threaded run's
//! mirror (one writer per slot: the slot's stage), and the parent's sampler cuts it once a second, so a
//! process run's log has the same intervals as a threaded run's. The parent's mapping lives as long as
//! the parent (the mirror holds `'static` references into it); a worker's as long as the worker.

use std::os::fd::{AsFd, OwnedFd, RawFd};
use std::process::Command;
use std::sync::atomic::AtomicU64;
use std::sync::OnceLock;

use super::control::{map_inherited_for_life, memfd_mapping, ControlError};
use crate::runtime::account::seconds::{shared_len, MIRROR};

/// The parent's mapping: its fd (handed to each worker) and its counters.
static MAPPING: OnceLock<(OwnedFd, &'static [AtomicU64])> = OnceLock::new();

fn len_bytes() -> usize {
    shared_len() * std::mem::size_of::<AtomicU64>()
}

/// Makes the mapping (the first time in this process) and lets this process's mirror count into it and
/// read it. Call before the mirror is enabled (`--hlog`'s `Seconds::start`), in the parent of a process
/// run.
///
/// # Errors
/// [`ControlError::Os`] when the mapping cannot be made.
pub fn share() -> Result<(), ControlError> {
    if MAPPING.get().is_none() {
        let (fd, p) = memfd_mapping(c"deltaloop:seconds", len_bytes())?;
        // SAFETY: `len_bytes()` bytes mapped shared, page-aligned (so aligned for AtomicU64), zero-filled
        // by the kernel (a valid AtomicU64 each), never unmapped (the static holds it for the process's
        // life), so the slice is 'static; atomics only, shared with other processes as atomics.
        let counts: &'static [AtomicU64] =
            unsafe { std::slice::from_raw_parts(p.as_ptr().cast::<AtomicU64>(), shared_len()) };
        let _ = MAPPING.set((fd, counts));
    }
    if let Some((_, counts)) = MAPPING.get() {
        MIRROR.share(counts);
    }
    Ok(())
}

/// Lets the worker `cmd` will start inherit the mapping's fd, when the mirror is shared and counting
/// (a run with `--hlog`); its number there.
pub(super) fn hand_to(cmd: &mut Command) -> Option<RawFd> {
    let (fd, _) = MAPPING.get()?;
    MIRROR
        .is_enabled()
        .then(|| deltaloop_channels::inherit_fd(cmd, fd.as_fd()))
}

/// A worker process: maps the inherited `fd` for its life and counts its stages' values into it.
///
/// # Errors
/// [`ControlError::NotMemfd`] when `fd` is no memfd of the mirror's length; [`ControlError::Os`] when
/// `mmap` fails.
pub(super) fn open(fd: RawFd) -> Result<(), ControlError> {
    let p = map_inherited_for_life(fd, len_bytes())?;
    // SAFETY: as in `share`: `len_bytes()` bytes of the parent's mapping, page-aligned, never unmapped
    // while this process lives; atomics only.
    let counts: &'static [AtomicU64] =
        unsafe { std::slice::from_raw_parts(p.as_ptr().cast::<AtomicU64>(), shared_len()) };
    if !MIRROR.share(counts) {
        return Err(ControlError::NotMemfd {
            fd,
            len: len_bytes(),
        });
    }
    MIRROR.enable_shared();
    Ok(())
}
