//! A value shared by the parent and every worker process of a run through one memfd mapping: the parent
//! makes it ([`Mapping::zeroed`], [`Mapping::with`]) and hands its fd to each worker it starts
//! ([`Mapping::hand_to`]); a worker maps the inherited fd for the rest of its life ([`open_for_life`],
//! a `&'static` view). A parent that keeps the value for its own life holds the [`Mapping`] in a static
//! (`OnceLock<Mapping<T>>`, as `--hlog`'s seconds mirror and `--monitor`'s snapshot do), whose
//! [`Mapping::get`] is then `&'static` too; one kept for a run drops it after the run (the flight
//! recorder's break state), which unmaps it. Nothing is named in the filesystem; the kernel frees the
//! memory with the last fd and mapping.

use std::os::fd::{AsFd, OwnedFd, RawFd};
use std::process::Command;
use std::ptr::NonNull;
use std::sync::OnceLock;

use super::control::{map_inherited_for_life, memfd_mapping, ControlError};

/// What may live in a mapping shared between processes.
///
/// # Safety
/// Every bit pattern of [`Shareable::bytes`] bytes (zeros included) must be a valid value of `Self`:
/// atomics and integers only, no pointer, no reference, nothing that needs dropping; and
/// [`Shareable::at`] must view exactly those bytes.
pub(super) unsafe trait Shareable: Sync + Send + 'static {
    /// The bytes a mapping of it holds.
    fn bytes() -> usize;
    /// The value in the mapping at `p`.
    ///
    /// # Safety
    /// `p` is mapped shared, page-aligned, for at least [`Shareable::bytes`] bytes, for `'a`.
    unsafe fn at<'a>(p: NonNull<u8>) -> &'a Self;
}

/// A value of `T` in a memfd mapping this process made (close-on-exec: only the workers it is handed
/// to inherit it); unmapped when dropped.
pub(super) struct Mapping<T: ?Sized + Shareable> {
    fd: OwnedFd,
    p: NonNull<u8>,
    value: NonNull<T>,
}

// SAFETY: `T: Shareable` is `Sync + Send` (atomics and integers): the mapping may be shared and moved
// between threads as the value may.
unsafe impl<T: ?Sized + Shareable> Send for Mapping<T> {}
// SAFETY: as above.
unsafe impl<T: ?Sized + Shareable> Sync for Mapping<T> {}

impl<T: ?Sized + Shareable> Mapping<T> {
    /// A new mapping of `T`'s bytes, zeroed (a valid value by [`Shareable`]'s contract), its memfd named
    /// `name`.
    ///
    /// # Errors
    /// [`ControlError::Os`] when `memfd_create`, `ftruncate` or `mmap` fails.
    pub(super) fn zeroed(name: &std::ffi::CStr) -> Result<Mapping<T>, ControlError> {
        let (fd, p) = memfd_mapping(name, T::bytes())?;
        // SAFETY: `p` is mapped shared, page-aligned, for `T::bytes()` bytes, until `drop`.
        let value = NonNull::from(unsafe { T::at(p) });
        Ok(Mapping { fd, p, value })
    }

    /// The value.
    pub(super) fn get(&self) -> &T {
        // SAFETY: mapped until `drop`, which the borrow of `self` outlasts; every bit pattern a value.
        unsafe { self.value.as_ref() }
    }

    /// Lets the worker `cmd` will start inherit the mapping's fd (and no other child: the fd stays
    /// close-on-exec here); its number there.
    pub(super) fn hand_to(&self, cmd: &mut Command) -> RawFd {
        deltaloop_channels::inherit_fd(cmd, self.fd.as_fd())
    }
}

impl<T: Shareable> Mapping<T> {
    /// A new mapping holding `value`, its memfd named `name`.
    ///
    /// # Errors
    /// As [`Mapping::zeroed`].
    pub(super) fn with(name: &std::ffi::CStr, value: T) -> Result<Mapping<T>, ControlError> {
        let m = Mapping::<T>::zeroed(name)?;
        // SAFETY: the mapping holds `size_of::<T>()` bytes at `value`, aligned (page-aligned start),
        // written by nobody else yet (no worker started); the zeros overwritten need no drop.
        unsafe { m.value.as_ptr().write(value) };
        Ok(m)
    }
}

impl<T: ?Sized + Shareable> Drop for Mapping<T> {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `zeroed`, `T::bytes()` bytes, unmapped once; no reference into it
        // outlives `self` (`get` borrows `self`).
        unsafe { libc::munmap(self.p.as_ptr().cast(), T::bytes()) };
    }
}

/// The mapping `cell` holds for the rest of this process's life, made (zeroed, its memfd named `name`)
/// the first time: what a value the parent shares with the workers of every run it starts lives in (the
/// seconds mirror, the live snapshot).
///
/// # Errors
/// As [`Mapping::zeroed`], the first time.
pub(super) fn make_once<T: ?Sized + Shareable>(
    cell: &'static OnceLock<Mapping<T>>,
    name: &std::ffi::CStr,
) -> Result<&'static Mapping<T>, ControlError> {
    if let Some(m) = cell.get() {
        return Ok(m);
    }
    let m = Mapping::zeroed(name)?;
    // (a mapping made by another thread first wins; this one is then unmapped, never referenced)
    Ok(cell.get_or_init(|| m))
}

/// A worker process's view of the mapping of `T` its parent made, from the inherited `fd`: mapped for
/// the rest of the process's life (never unmapped, so `'static`), the fd closed.
///
/// # Errors
/// [`ControlError::NotMemfd`] when `fd` is no memfd of `T`'s bytes; [`ControlError::Os`] when `mmap`
/// fails.
pub(super) fn open_for_life<T: ?Sized + Shareable>(fd: RawFd) -> Result<&'static T, ControlError> {
    let p = map_inherited_for_life(fd, T::bytes())?;
    // SAFETY: mapped shared, page-aligned, for `T::bytes()` bytes, never unmapped while this process
    // lives; every bit pattern a value.
    Ok(unsafe { T::at(p) })
}

// SAFETY: the break state is integers and atomics only (`repr(C)`, no pointer): every bit pattern is a
// value; `at` views its `size_of` bytes.
unsafe impl Shareable for crate::runtime::stage::stamps::Watch {
    fn bytes() -> usize {
        std::mem::size_of::<Self>()
    }
    unsafe fn at<'a>(p: NonNull<u8>) -> &'a Self {
        // SAFETY: the caller's contract: mapped and aligned (page-aligned) for these bytes.
        unsafe { p.cast::<Self>().as_ref() }
    }
}
