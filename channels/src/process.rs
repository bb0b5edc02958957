//! Links between processes: the halves of a [`MemfdLink`] as [`Tx`] and [`Rx`], the same types every
//! link kind has, so a stage that holds a `Tx<T>` or an `Rx<T>` needs no change to run in its own
//! process.
//!
//! The parent creates each link ([`MemfdLink::create`]), hands its fd to the child that holds one half
//! ([`MemfdLink::hand_to`] on the child's `Command`, and the fd number and capacity as an argument or
//! environment variable), and keeps the [`MemfdLink`] to declare a half lost when its process dies
//! ([`MemfdLink::mark_lost`]). The child opens its half with [`memfd_tx`] or [`memfd_rx`]; the parent
//! (or a second child) opens the other.
//!
//! The iceoryx2 link (`Iceoryx2Link`, with the cargo feature `iceoryx2`) is opened by name instead:
//! the parent makes the run (`Iceoryx2Run`) and each link's service, passes the run's id and the
//! service names to the children, and each side opens its half with `iceoryx2_tx` or `iceoryx2_rx`.

use std::os::fd::BorrowedFd;

#[cfg(feature = "iceoryx2")]
use crate::iceoryx::{self, Iceoryx2Error, Iceoryx2Link, Iceoryx2Run};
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

#[cfg(feature = "iceoryx2")]
/// Opens the sending half of the iceoryx2 link `service` of `run` (made by [`Iceoryx2Link::create`] for
/// `Frame<T>` and `capacity` frames), named `name` in reports.
///
/// A frame sent before the receiving half is attached is refused as [`crate::SendError::Full`] (iceoryx2
/// delivers to the subscribers attached when it sends, and the link keeps no history): open both halves
/// before the run.
///
/// # Errors
/// [`Iceoryx2Error::Capacity`]; [`Iceoryx2Error::Iceoryx2`] when there is no such service, when it was
/// made for another frame type or another capacity, or when its publisher exists already.
pub fn iceoryx2_tx<T: Plain>(
    run: &Iceoryx2Run,
    service: &str,
    capacity: usize,
    name: &'static str,
) -> Result<Tx<T>, Iceoryx2Error> {
    let p = iceoryx::tx_port::<T>(run, service, capacity, name)?;
    Ok(Tx::from_iceoryx2(p, name, capacity))
}

#[cfg(feature = "iceoryx2")]
/// Opens the receiving half of the iceoryx2 link `service` of `run`; as [`iceoryx2_tx`] otherwise.
///
/// # Errors
/// As [`iceoryx2_tx`].
pub fn iceoryx2_rx<T: Plain>(
    run: &Iceoryx2Run,
    service: &str,
    capacity: usize,
    name: &'static str,
) -> Result<Rx<T>, Iceoryx2Error> {
    let c = iceoryx::rx_port::<T>(run, service, capacity, name)?;
    Ok(Rx::from_iceoryx2(c, name, capacity))
}

#[cfg(feature = "iceoryx2")]
impl<T: Plain> Iceoryx2Link<T> {
    /// Opens the sending half in this process, named `name` in reports.
    ///
    /// # Errors
    /// [`Iceoryx2Error::Iceoryx2`] when the publisher exists already (each half is opened once).
    pub fn tx(&self, name: &'static str) -> Result<Tx<T>, Iceoryx2Error> {
        iceoryx2_tx(self.run(), self.service(), self.capacity(), name)
    }

    /// Opens the receiving half in this process, named `name` in reports.
    ///
    /// # Errors
    /// As [`Iceoryx2Link::tx`].
    pub fn rx(&self, name: &'static str) -> Result<Rx<T>, Iceoryx2Error> {
        iceoryx2_rx(self.run(), self.service(), self.capacity(), name)
    }
}
