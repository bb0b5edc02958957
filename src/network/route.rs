//! Which address of this host faces another one (a leaf).

/// The address of this host toward `peer`: the source address the kernel's routes give a datagram to
/// it (a UDP socket connected to it, which sends nothing, and its local address). The local end of a
/// UDP link to a worker on another host binds there, so that the remote worker can send to it.
///
/// # Errors
/// The bind, the connect (no route to `peer`) or the address read, in words.
pub fn local_ip_toward(peer: std::net::SocketAddr) -> Result<std::net::IpAddr, String> {
    let any: std::net::SocketAddr = match peer {
        std::net::SocketAddr::V4(_) => (std::net::Ipv4Addr::UNSPECIFIED, 0).into(),
        std::net::SocketAddr::V6(_) => (std::net::Ipv6Addr::UNSPECIFIED, 0).into(),
    };
    let s = std::net::UdpSocket::bind(any).map_err(|e| format!("bind {any}: {e}"))?;
    s.connect(peer)
        .map_err(|e| format!("no route to the worker host {peer}: {e}"))?;
    s.local_addr()
        .map(|a| a.ip())
        .map_err(|e| format!("this host's address toward {peer}: {e}"))
}
