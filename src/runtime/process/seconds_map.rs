//! `--hlog` in a process run: the seconds mirror's counters (`account::seconds`) in one memfd mapping
//! that the parent makes once per process ([`share`]) and every worker process of a run maps from its
//! inherited fd (`open`), by `process::mapping`'s one pattern. The stages of each worker count into it
//! as they count into a threaded run's mirror (one writer per slot: the slot's stage), and the parent's
//! sampler cuts it once a second, so a process run's log has the same intervals as a threaded run's. The
//! parent's mapping lives as long as the parent (the mirror holds `'static` references into it); a
//! worker's as long as the worker.

use std::os::fd::RawFd;
use std::process::Command;
use std::ptr::NonNull;
use std::sync::atomic::AtomicU64;
use std::sync::OnceLock;

use super::control::ControlError;
use super::mapping::{make_once, open_for_life, Mapping, Shareable};
use crate::runtime::account::seconds::{shared_len, MIRROR};

/// Every slot's counters, one after the other (`seconds::shared_len` of them).
#[repr(transparent)]
struct Counts([AtomicU64]);

// SAFETY: atomics only (zero a valid value of each); `at` views exactly `bytes()` bytes.
unsafe impl Shareable for Counts {
    fn bytes() -> usize {
        shared_len() * std::mem::size_of::<AtomicU64>()
    }
    unsafe fn at<'a>(p: NonNull<u8>) -> &'a Self {
        // SAFETY: the caller's contract: `bytes()` bytes mapped, page-aligned (so aligned for AtomicU64),
        // for 'a; `Counts` is a transparent wrapper of the slice, so the cast keeps its length.
        unsafe {
            let s: &'a [AtomicU64] =
                std::slice::from_raw_parts(p.as_ptr().cast::<AtomicU64>(), shared_len());
            &*(s as *const [AtomicU64] as *const Counts)
        }
    }
}

/// The parent's mapping: its fd (handed to each worker) and its counters.
static MAPPING: OnceLock<Mapping<Counts>> = OnceLock::new();

/// Makes the mapping (the first time in this process) and lets this process's mirror count into it and
/// read it. Call before the mirror is enabled (`--hlog`'s `Seconds::start`), in the parent of a process
/// run.
///
/// # Errors
/// [`ControlError::Os`] when the mapping cannot be made.
pub fn share() -> Result<(), ControlError> {
    let m = make_once(&MAPPING, c"deltaloop:seconds")?;
    MIRROR.share(&m.get().0);
    Ok(())
}

/// Lets the worker `cmd` will start inherit the mapping's fd, when the mirror is shared and counting
/// (a run with `--hlog`); its number there.
pub(super) fn hand_to(cmd: &mut Command) -> Option<RawFd> {
    let m = MAPPING.get()?;
    MIRROR.is_enabled().then(|| m.hand_to(cmd))
}

/// A worker process: maps the inherited `fd` for its life and counts its stages' values into it.
///
/// # Errors
/// [`ControlError::NotMemfd`] when `fd` is no memfd of the mirror's length; [`ControlError::Os`] when
/// `mmap` fails.
pub(super) fn open(fd: RawFd) -> Result<(), ControlError> {
    let counts = open_for_life::<Counts>(fd)?;
    if !MIRROR.share(&counts.0) {
        return Err(ControlError::NotMemfd {
            fd,
            len: Counts::bytes(),
        });
    }
    MIRROR.enable_shared();
    Ok(())
}
