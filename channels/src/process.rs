//! Links between processes: the halves of a [`MemfdLink`] as [`Tx`] and [`Rx`], the same types every
//! link kind has, so a stage that holds a `Tx<T>` or an `Rx<T>` needs no change to run in its own
//! process.
//!
//! The parent creates each link ([`MemfdLink::create`]), hands its fd to the child that holds one half
//! ([`MemfdLink::hand_to`] on the child's `Command`, and the fd number and capacity as an argument or
//! environment variable), and keeps the [`MemfdLink`] to declare a half lost when its process dies
//! ([`MemfdLink::mark_lost`]). The child opens its half with [`memfd_tx`] or [`memfd_rx`]; the parent
//! (or a second child) opens the other.

use std::os::fd::BorrowedFd;

use crate::link::{Rx, Tx};
use crate::memfd::{self, MemfdError, MemfdLink};
use crate::Plain;

/// Opens the sending half of the memfd link `fd` (a memfd made by [`MemfdLink::create`] for
/// `Frame<T>` and `capacity` frames, e.g. inherited from the parent), named `name` in reports. The fd
/// is only borrowed: the half maps the memfd, and the fd may be closed afterwards.
///
/// # Errors
/// [`MemfdError::NotMemfd`] for another kind of fd; [`MemfdError::BadMagic`] for a memfd that is no
/// deltaloop link; [`MemfdError::Mismatch`] when the header's frame size, alignment, type, capacity,
/// layout version or length differ from `T` and `capacity`; [`MemfdError::HalfTaken`] when the sending
/// half was opened before (each half is opened once); [`MemfdError::Os`] when `mmap` fails.
pub fn memfd_tx<T: Plain>(
    fd: BorrowedFd<'_>,
    capacity: usize,
    name: &'static str,
) -> Result<Tx<T>, MemfdError> {
    let p = memfd::open_tx::<T>(fd, capacity)?;
    Ok(Tx::from_memfd(p, name, capacity))
}

/// Opens the receiving half of the memfd link `fd`; as [`memfd_tx`] otherwise.
///
/// # Errors
/// As [`memfd_tx`].
pub fn memfd_rx<T: Plain>(
    fd: BorrowedFd<'_>,
    capacity: usize,
    name: &'static str,
) -> Result<Rx<T>, MemfdError> {
    let c = memfd::open_rx::<T>(fd, capacity)?;
    Ok(Rx::from_memfd(c, name, capacity))
}

impl<T: Plain> MemfdLink<T> {
    /// Opens the sending half in this process, named `name` in reports.
    ///
    /// # Errors
    /// [`MemfdError::HalfTaken`] when it was opened before; [`MemfdError::Os`] when `mmap` fails.
    pub fn tx(&self, name: &'static str) -> Result<Tx<T>, MemfdError> {
        memfd_tx(self.fd(), self.capacity(), name)
    }

    /// Opens the receiving half in this process, named `name` in reports.
    ///
    /// # Errors
    /// As [`MemfdLink::tx`].
    pub fn rx(&self, name: &'static str) -> Result<Rx<T>, MemfdError> {
        memfd_rx(self.fd(), self.capacity(), name)
    }
}
