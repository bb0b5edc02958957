//! `--monitor` in a process run: the live view's snapshot (`account::live`) in one memfd mapping that
//! the parent makes once per process ([`share`]) and every worker process of a run maps from its
//! inherited fd (`open`). The stages of each worker store into it as a threaded run's stages store
//! into the process's snapshot (each field has one writer: the stage that owns it), and the view reads it
//! in the parent. The parent's mapping lives as long as the parent; a worker's as long as the worker.

use std::os::fd::{AsFd, OwnedFd, RawFd};
use std::process::Command;
use std::sync::OnceLock;

use super::control::{map_inherited_for_life, memfd_mapping, ControlError};
use crate::runtime::account::live::{self, Live};

/// The parent's mapping: its fd (handed to each worker) and the snapshot in it.
static MAPPING: OnceLock<(OwnedFd, &'static Live)> = OnceLock::new();

const LEN: usize = std::mem::size_of::<Live>();

/// Makes the mapping (the first time in this process) and lets this process's view read it. Call before
/// the view starts (it zeroes and enables the snapshot), in the parent of a process run.
///
/// # Errors
/// [`ControlError::Os`] when the mapping cannot be made.
pub fn share() -> Result<(), ControlError> {
    if MAPPING.get().is_none() {
        let (fd, p) = memfd_mapping(c"deltaloop:live", LEN)?;
        // SAFETY: LEN bytes mapped shared, page-aligned (so aligned for `Live`), zero-filled by the kernel
        // (`Live` is atomics only: zero is a valid value of each, `enabled` false), never unmapped (the
        // static holds it for the process's life), so the reference is 'static.
        let l: &'static Live = unsafe { p.cast::<Live>().as_ref() };
        let _ = MAPPING.set((fd, l));
    }
    if let Some((_, l)) = MAPPING.get() {
        live::share(l);
    }
    Ok(())
}

/// Lets the worker `cmd` will start inherit the mapping's fd, when the snapshot is shared and a view
/// watches (`--monitor`); its number there.
pub(super) fn hand_to(cmd: &mut Command) -> Option<RawFd> {
    let (fd, _) = MAPPING.get()?;
    live::is_enabled().then(|| deltaloop_channels::inherit_fd(cmd, fd.as_fd()))
}

/// A worker process: maps the inherited `fd` for its life and stores its stages' snapshot into it (the
/// parent's view enabled it).
///
/// # Errors
/// [`ControlError::NotMemfd`] when `fd` is no memfd of a snapshot's length; [`ControlError::Os`] when
/// `mmap` fails.
pub(super) fn open(fd: RawFd) -> Result<(), ControlError> {
    let p = map_inherited_for_life(fd, LEN)?;
    // SAFETY: as in `share`: LEN bytes of the parent's mapping, page-aligned, never unmapped while this
    // process lives; atomics only.
    let l: &'static Live = unsafe { p.cast::<Live>().as_ref() };
    if !live::share(l) {
        return Err(ControlError::NotMemfd { fd, len: LEN });
    }
    Ok(())
}
