//! Which address of this host faces another one (a leaf).

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};

/// This host's address toward a peer could not be found.
#[derive(Debug, thiserror::Error)]
#[error("this host's address toward {peer}: {call} failed: {source} (is there a route to it?)")]
pub struct RouteError {
    /// The peer.
    pub peer: SocketAddr,
    /// The call that failed: `bind`, `connect` or `local_addr`.
    pub call: &'static str,
    /// Why.
    #[source]
    pub source: std::io::Error,
}

/// The address of this host toward `peer`: the source address the kernel's routes give a datagram to
/// it (a UDP socket connected to it, which sends nothing, and its local address). The local end of a
/// UDP link to a worker on another host binds there, so that the remote worker can send to it.
///
/// # Errors
/// [`RouteError`]: the bind, the connect (no route to `peer`) or the address read.
pub fn local_ip_toward(peer: SocketAddr) -> Result<IpAddr, RouteError> {
    let err = |call: &'static str| move |source| RouteError { peer, call, source };
    let any: SocketAddr = match peer {
        SocketAddr::V4(_) => (Ipv4Addr::UNSPECIFIED, 0).into(),
        SocketAddr::V6(_) => (Ipv6Addr::UNSPECIFIED, 0).into(),
    };
    let s = UdpSocket::bind(any).map_err(err("bind"))?;
    s.connect(peer).map_err(err("connect"))?;
    s.local_addr().map(|a| a.ip()).map_err(err("local_addr"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loopback_faces_the_loopback() {
        let ip = local_ip_toward("127.0.0.1:7000".parse().unwrap()).unwrap();
        assert_eq!(ip, IpAddr::V4(Ipv4Addr::LOCALHOST));
    }
}
