//! Links between hosts: the halves of a UDP link ([`crate::LinkKind::Udp`], `udp.rs`) as [`Tx`] and
//! [`Rx`], the same types every link kind has, so a stage that holds a `Tx<T>` or an `Rx<T>` needs no
//! change to run on another host. Each half is opened by the process that uses it, on a socket it
//! bound; both are given the run's nonce (`docs/links.md`, "Between hosts").

use std::net::{SocketAddr, UdpSocket};

use crate::link::{Rx, Tx, MAX_CAPACITY};
use crate::netdelay::NetDelay;
use crate::udp::{self, NetClock, UdpError};
use crate::wire::Wire;

fn check_capacity(capacity: usize, name: &'static str) -> Result<(), UdpError> {
    if capacity == 0 || capacity > MAX_CAPACITY {
        return Err(UdpError::Capacity {
            name,
            capacity,
            max: MAX_CAPACITY,
        });
    }
    Ok(())
}

/// The sending half of a UDP link: `socket` (bound by the caller, e.g. to `0.0.0.0:0` or an
/// address of the namespace or host) is connected to `peer` and made non-blocking; every datagram
/// carries `nonce` (the run's, the same at the receiver). `capacity` is reported in the statistics;
/// the sender holds no queue (the kernel's send buffer is the link's).
///
/// # Errors
/// [`UdpError::Payload`], [`UdpError::Capacity`]; [`UdpError::Io`] when `connect` or
/// `set_nonblocking` fails.
pub fn udp_tx<T: Wire>(
    socket: UdpSocket,
    peer: SocketAddr,
    nonce: u64,
    capacity: usize,
    name: &'static str,
) -> Result<Tx<T>, UdpError> {
    check_capacity(capacity, name)?;
    let half = udp::open_tx::<T>(socket, peer, nonce, name)?;
    Ok(Tx::from_udp(half, name, capacity))
}

/// The receiving half of a UDP link on `socket` (bound by the caller; connect it to the sender's
/// address too, and the kernel drops datagrams from any other before they are counted): made
/// non-blocking, its receive buffer sized for `capacity` frames ([`crate::UDP_RCVBUF_OVERHEAD_BYTES`]), and
/// only frames carrying `nonce` are taken.
///
/// # Errors
/// [`UdpError::Payload`], [`UdpError::Capacity`]; [`UdpError::Io`] when `set_nonblocking` or
/// `setsockopt(SO_RCVBUF)` fails.
pub fn udp_rx<T: Wire>(
    socket: UdpSocket,
    nonce: u64,
    capacity: usize,
    name: &'static str,
) -> Result<Rx<T>, UdpError> {
    check_capacity(capacity, name)?;
    let half = udp::open_rx::<T>(socket, nonce, capacity, name, None)?;
    Ok(Rx::from_udp(half, name, capacity))
}

/// As [`udp_rx`], with a delay stage ([`NetDelay`]: the delay, jitter and loss of a network this
/// machine's kernel cannot emulate) between the socket and the caller: each frame read is admitted
/// at `clock()` (ns, the caller's clock, read once per datagram and once per release) and delivered
/// once due. The stage's queue holds `delay.capacity` frames; what does not fit is dropped and
/// counted ([`crate::UdpRxStats::delay`]).
///
/// # Errors
/// As [`udp_rx`], and [`UdpError::Delay`] when `delay` breaks a bound.
pub fn udp_rx_delayed<T: Wire>(
    socket: UdpSocket,
    nonce: u64,
    capacity: usize,
    name: &'static str,
    delay: NetDelay,
    clock: NetClock,
) -> Result<Rx<T>, UdpError> {
    check_capacity(capacity, name)?;
    let half = udp::open_rx::<T>(socket, nonce, capacity, name, Some((delay, clock)))?;
    Ok(Rx::from_udp(half, name, capacity))
}
