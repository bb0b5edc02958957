//! `--monitor` in a process run: the live view's snapshot (`account::live`) in one memfd mapping that
//! the parent makes once per process ([`share`]) and every worker process of a run maps from its
//! inherited fd (`open`), by `process::mapping`'s one pattern. The stages of each worker store into it
//! as a threaded run's stages store into the process's snapshot (each field has one writer: the stage
//! that owns it), and the view reads it in the parent. The parent's mapping lives as long as the parent;
//! a worker's as long as the worker.

use std::os::fd::RawFd;
use std::process::Command;
use std::ptr::NonNull;
use std::sync::OnceLock;

use super::control::ControlError;
use super::mapping::{make_once, open_for_life, Mapping, Shareable};
use crate::runtime::account::live::{self, Live};

// SAFETY: `Live` is atomics only: zero is a valid value of each (`enabled` false); `at` views its
// `size_of` bytes.
unsafe impl Shareable for Live {
    fn bytes() -> usize {
        std::mem::size_of::<Live>()
    }
    unsafe fn at<'a>(p: NonNull<u8>) -> &'a Self {
        // SAFETY: the caller's contract: mapped, page-aligned (so aligned for `Live`), for 'a.
        unsafe { p.cast::<Live>().as_ref() }
    }
}

/// The parent's mapping: its fd (handed to each worker) and the snapshot in it.
static MAPPING: OnceLock<Mapping<Live>> = OnceLock::new();

/// Makes the mapping (the first time in this process) and lets this process's view read it. Call before
/// the view starts (it zeroes and enables the snapshot), in the parent of a process run.
///
/// # Errors
/// [`ControlError::Os`] when the mapping cannot be made.
pub fn share() -> Result<(), ControlError> {
    let m = make_once(&MAPPING, c"deltaloop:live")?;
    live::share(m.get());
    Ok(())
}

/// Lets the worker `cmd` will start inherit the mapping's fd, when the snapshot is shared and a view
/// watches (`--monitor`); its number there.
pub(super) fn hand_to(cmd: &mut Command) -> Option<RawFd> {
    let m = MAPPING.get()?;
    live::is_enabled().then(|| m.hand_to(cmd))
}

/// A worker process: maps the inherited `fd` for its life and stores its stages' snapshot into it (the
/// parent's view enabled it).
///
/// # Errors
/// [`ControlError::NotMemfd`] when `fd` is no memfd of a snapshot's length; [`ControlError::Os`] when
/// `mmap` fails.
pub(super) fn open(fd: RawFd) -> Result<(), ControlError> {
    let l = open_for_life::<Live>(fd)?;
    if !live::share(l) {
        return Err(ControlError::NotMemfd {
            fd,
            len: Live::bytes(),
        });
    }
    Ok(())
}
