//! The UDP link on 127.0.0.1 (ephemeral ports): order and payloads, the receiver's drops (a forged
//! duplicate, a reordered pair, a gap, foreign and malformed datagrams), the bounded receive buffer, the
//! sender's error mapping, the delay stage behind the receiver, and no allocation per frame.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use deltaloop_channels::netdelay::NetDelay;
use deltaloop_channels::{
    udp_rx, udp_rx_delayed, udp_tx, LinkKind, LinkReport, Rx, SendError, Tx, UdpError,
    UDP_HEADER_BYTES, UDP_WIRE_VERSION,
};

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocs;

const NONCE: u64 = 0x5EED_0F7E_5700_0001;

fn bound() -> UdpSocket {
    UdpSocket::bind("127.0.0.1:0").unwrap()
}

/// A receiver on an ephemeral port, a sender connected to it, and the receiver's address.
fn pair(capacity: usize) -> (Tx<[f64; 3]>, Rx<[f64; 3]>, SocketAddr) {
    let rs = bound();
    let addr = rs.local_addr().unwrap();
    let rx = udp_rx::<[f64; 3]>(rs, NONCE, capacity, "udp").unwrap();
    let tx = udp_tx::<[f64; 3]>(bound(), addr, NONCE, capacity, "udp").unwrap();
    (tx, rx, addr)
}

/// A datagram of the wire layout, by hand.
fn datagram(version: u8, nonce: u64, seq: u64, payload: [f64; 3]) -> Vec<u8> {
    let mut d = vec![version, 0];
    d.extend_from_slice(&24u16.to_le_bytes());
    d.extend_from_slice(&[0; 4]);
    d.extend_from_slice(&nonce.to_le_bytes());
    d.extend_from_slice(&seq.to_le_bytes());
    d.extend_from_slice(&(seq * 10).to_le_bytes());
    d.extend_from_slice(&(seq * 10 + 1).to_le_bytes());
    for v in payload {
        d.extend_from_slice(&v.to_le_bytes());
    }
    assert_eq!(d.len(), UDP_HEADER_BYTES + 24);
    d
}

/// Receives until `n` frames came or 2 s of polling passed (loopback delivers at once; the bound only
/// keeps a broken link from hanging the test).
fn take(rx: &mut Rx<[f64; 3]>, n: usize) -> Vec<deltaloop_channels::Frame<[f64; 3]>> {
    let mut out = Vec::new();
    let t = std::time::Instant::now();
    while out.len() < n && t.elapsed().as_secs() < 2 {
        match rx.try_recv() {
            Some(f) => {
                rx.record(&f, f.sent_ns + 1);
                out.push(f);
            }
            None => std::thread::yield_now(),
        }
    }
    out
}

#[test]
fn every_frame_arrives_in_order_with_its_payload() {
    let (mut tx, mut rx, _) = pair(64);
    let mut got = Vec::new();
    for i in 0..5_000u64 {
        let x = i as f64;
        tx.send_payload([x, -x, 0.5 * x], i * 100, i * 100 + 7)
            .unwrap();
        // One in flight at a time, well under the socket buffer: nothing is dropped by the kernel.
        got.extend(take(&mut rx, 1));
    }
    assert_eq!(got.len(), 5_000);
    for (i, f) in got.iter().enumerate() {
        let x = i as f64;
        assert_eq!(f.seq, i as u64);
        assert_eq!(
            (f.sample_ns, f.sent_ns),
            (i as u64 * 100, i as u64 * 100 + 7)
        );
        assert_eq!(f.payload, [x, -x, 0.5 * x]);
    }
    let u = rx.udp_stats().unwrap();
    assert_eq!(
        (u.datagrams, u.delivered, u.foreign, u.malformed),
        (5_000, 5_000, 0, 0)
    );
    assert_eq!(u.dropped_by_sequence(), 0);
    let r = LinkReport::new(&tx.stats(), rx.stats());
    assert_eq!(
        (r.kind, r.sent, r.received, r.lost),
        (LinkKind::Udp, 5_000, 5_000, 0)
    );
    assert_eq!(tx.udp_stats().unwrap().datagrams, 5_000);
    assert!(rx.udp_stats().unwrap().rcvbuf_bytes > 0);
}

#[test]
fn duplicates_reordering_gaps_and_foreign_datagrams_are_counted_and_never_delivered() {
    let rs = bound();
    let addr = rs.local_addr().unwrap();
    let mut rx = udp_rx::<[f64; 3]>(rs, NONCE, 64, "udp").unwrap();
    let raw = bound();
    let p = [1.0, 2.0, 3.0];
    // 0, 1, 1 (forged duplicate), 3, 2 (the reordered pair: 2 late), 7 (a gap: 4, 5, 6 lost),
    // a foreign nonce, a foreign version, a short datagram, a long one, a bad reserved word.
    for s in [0u64, 1, 1, 3, 2, 7] {
        raw.send_to(&datagram(UDP_WIRE_VERSION, NONCE, s, p), addr)
            .unwrap();
    }
    raw.send_to(&datagram(UDP_WIRE_VERSION, NONCE ^ 1, 8, p), addr)
        .unwrap();
    raw.send_to(&datagram(UDP_WIRE_VERSION + 1, NONCE, 9, p), addr)
        .unwrap();
    raw.send_to(&datagram(UDP_WIRE_VERSION, NONCE, 10, p)[..30], addr)
        .unwrap();
    let mut long = datagram(UDP_WIRE_VERSION, NONCE, 11, p);
    long.push(0);
    raw.send_to(&long, addr).unwrap();
    let mut reserved = datagram(UDP_WIRE_VERSION, NONCE, 12, p);
    reserved[5] = 1;
    raw.send_to(&reserved, addr).unwrap();
    // The last, well formed: everything before it has been read once it is delivered.
    raw.send_to(&datagram(UDP_WIRE_VERSION, NONCE, 13, p), addr)
        .unwrap();

    let got = take(&mut rx, 5);
    let seqs: Vec<u64> = got.iter().map(|f| f.seq).collect();
    assert_eq!(
        seqs,
        [0, 1, 3, 7, 13],
        "delivered once each, in increasing order"
    );
    assert!(got.iter().all(|f| f.payload == p));
    assert!(rx.try_recv().is_none());
    let u = rx.udp_stats().unwrap();
    assert_eq!(u.datagrams, 12);
    assert_eq!(u.delivered, 5);
    assert_eq!(u.seq.duplicates, 1, "the forged 1");
    assert_eq!(u.seq.reordered, 1, "2, after 3");
    assert_eq!(u.foreign, 2, "another nonce, another version");
    assert_eq!(u.malformed, 3, "short, long, reserved word");
    // Never seen: 4, 5, 6, 8..=12 (those of the foreign and malformed datagrams are not theirs).
    assert_eq!(u.seq.gaps, 3 + 5);
    // The caller's own sequence check sees only increasing numbers: every skipped one is a miss,
    // the late 2 included.
    let s = &rx.stats().seq;
    assert_eq!((s.gaps, s.duplicates, s.reordered), (9, 0, 0));
}

#[test]
fn a_full_receive_buffer_drops_in_the_kernel_and_shows_as_gaps() {
    let (mut tx, mut rx, _) = pair(16);
    let rcvbuf = rx.udp_stats().unwrap().rcvbuf_bytes;
    // Far more than the buffer holds, none read meanwhile.
    let offered = 4 * rcvbuf as u64 / 64 + 1_000;
    for i in 0..offered {
        // Loopback hardly ever makes the sender wait (the kernel drops at the full receiver); a
        // refused send is counted and not sent.
        let _ = tx.send_payload([i as f64; 3], i, i);
    }
    let n = tx.stats().sent;
    assert!(n > offered / 2);
    let got = take(&mut rx, n as usize);
    let u = rx.udp_stats().unwrap();
    assert!(!got.is_empty());
    assert!(
        (got.len() as u64) < n,
        "the receive buffer ({rcvbuf} bytes) is bounded: {} of {n} frames arrived",
        got.len()
    );
    // Everything that arrived was delivered in order; the rest are gaps, up to the last delivered.
    assert!(got.windows(2).all(|w| w[0].seq < w[1].seq));
    let last = got.last().unwrap().seq;
    assert_eq!(u.delivered + u.seq.gaps, last + 1);
}

#[test]
fn a_send_to_a_closed_port_is_disconnected_and_counted() {
    // Bind a receiver, take its port, close it: the port is free, nobody listens there.
    let addr = bound().local_addr().unwrap();
    let mut tx = udp_tx::<[f64; 3]>(bound(), addr, NONCE, 4, "udp").unwrap();
    // The first datagram goes; the ICMP port unreachable it causes is reported on a later send.
    let mut refused = false;
    for i in 0..100u64 {
        match tx.send_payload([0.0; 3], i, i) {
            Ok(_) => std::thread::sleep(std::time::Duration::from_millis(1)),
            Err(SendError::Disconnected(f)) => {
                assert_eq!(f.payload, [0.0; 3]);
                refused = true;
                break;
            }
            Err(SendError::Full(_)) => panic!("a closed port is no full buffer"),
        }
    }
    assert!(refused, "no ECONNREFUSED in 100 sends");
    let u = tx.udp_stats().unwrap();
    assert_eq!(u.refused, 1);
    assert_eq!(tx.stats().disconnected_events, 1);
}

#[test]
fn bad_halves_are_errors_naming_the_value() {
    let e = udp_rx::<[f64; 3]>(bound(), NONCE, 0, "r").err().unwrap();
    assert!(matches!(e, UdpError::Capacity { capacity: 0, .. }), "{e}");
    assert!(e.to_string().contains("capacity 0"));
    let e = udp_rx::<[u8; 2000]>(bound(), NONCE, 4, "big")
        .err()
        .unwrap();
    assert!(e.to_string().contains("2000 bytes"), "{e}");
    let bad = NetDelay {
        jitter_ns: 10,
        ..NetDelay::none(8)
    };
    let e = udp_rx_delayed::<u64>(bound(), NONCE, 4, "d", bad, Box::new(|| 0))
        .err()
        .unwrap();
    assert!(e.to_string().contains("jitter 10 ns"), "{e}");
    let e = deltaloop_channels::try_link::<u64>(LinkKind::Udp, 4, "l")
        .err()
        .unwrap();
    assert!(e.to_string().contains("udp_tx"), "{e}");
}

#[test]
fn a_delayed_receiver_delivers_each_frame_at_arrival_plus_the_delay() {
    let now = Arc::new(AtomicU64::new(1_000));
    let clock = {
        let now = now.clone();
        Box::new(move || now.load(Ordering::Relaxed))
    };
    let rs = bound();
    let addr = rs.local_addr().unwrap();
    let delay = NetDelay {
        delay_ns: 50_000,
        ..NetDelay::none(64)
    };
    let mut rx = udp_rx_delayed::<[f64; 3]>(rs, NONCE, 64, "udp", delay, clock).unwrap();
    let mut tx = udp_tx::<[f64; 3]>(bound(), addr, NONCE, 64, "udp").unwrap();
    for i in 0..3u64 {
        tx.send_payload([i as f64; 3], i, i).unwrap();
    }
    // Wait (real time) until the three datagrams are in the stage; the virtual clock stands still.
    let t = std::time::Instant::now();
    while rx.udp_stats().unwrap().delay.unwrap().offered < 3 && t.elapsed().as_secs() < 2 {
        assert!(
            rx.try_recv().is_none(),
            "nothing is due before 1000 + 50000 ns"
        );
        std::thread::yield_now();
    }
    now.store(50_999, Ordering::Relaxed);
    assert!(rx.try_recv().is_none());
    now.store(51_000, Ordering::Relaxed);
    let seqs: Vec<u64> = std::iter::from_fn(|| rx.try_recv())
        .map(|f| f.seq)
        .collect();
    assert_eq!(seqs, [0, 1, 2]);
    let d = rx.udp_stats().unwrap().delay.unwrap();
    assert_eq!((d.offered, d.released, d.lost, d.full_drops), (3, 3, 0, 0));
    // Held frames count as in flight when drained after the run.
    tx.send_payload([9.0; 3], 9, 9).unwrap();
    let t = std::time::Instant::now();
    while rx.udp_stats().unwrap().delay.unwrap().offered < 4 && t.elapsed().as_secs() < 2 {
        let _ = rx.try_recv();
    }
    assert_eq!(rx.drain(), 1);
}

#[test]
fn sending_and_receiving_allocate_nothing() {
    let (mut tx, mut rx, _) = pair(64);
    tx.send_payload([0.0; 3], 0, 0).unwrap();
    let f = take(&mut rx, 1);
    assert_eq!(f.len(), 1);
    let before = allocs();
    let mut got = 0u64;
    for i in 1..=2_000u64 {
        tx.send_payload([i as f64; 3], i, i).unwrap();
        // Loopback: the datagram is in the receiver's buffer when `send` returns; poll a bounded
        // number of times anyway.
        for _ in 0..1_000 {
            if let Some(f) = rx.try_recv() {
                rx.record(&f, f.sent_ns + 5);
                got += 1;
                break;
            }
        }
        // The empty path too.
        assert!(rx.try_recv().is_none());
    }
    let _ = (tx.udp_stats(), rx.udp_stats());
    assert_eq!(allocs() - before, 0, "allocated per frame");
    assert_eq!(got, 2_000);
}
