//! Concurrency and behaviour tests for every link kind: ordering across threads, full links,
//! disconnects, deadlines with a fake clock, and statistics from provoked faults.

use std::cell::Cell;

use deltaloop_channels::{
    link, try_link, Frame, LinkError, LinkKind, LinkReport, RecvError, SendError,
};

/// A payload wide enough to be torn if the queue published a slot before writing it.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Wide {
    a: u64,
    b: u64,
    c: u64,
    check: u64,
}

impl Wide {
    fn for_seq(s: u64) -> Self {
        let a = s.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let b = !s;
        let c = s.rotate_left(17);
        Wide {
            a,
            b,
            c,
            check: a ^ b ^ c,
        }
    }
}

/// Spin a little, then yield, so the test makes progress even when both threads share one core.
fn backoff(spins: &mut u32) {
    *spins += 1;
    if *spins < 64 {
        std::hint::spin_loop();
    } else {
        *spins = 0;
        std::thread::yield_now();
    }
}

const N: u64 = 1_000_000;

fn two_thread_ordering(kind: LinkKind, capacity: usize, n: u64) {
    let (mut tx, mut rx) = link::<Wide>(kind, capacity, "ordering");
    let producer = std::thread::spawn(move || {
        let mut fulls = 0u64;
        let mut spins = 0;
        for s in 0..n {
            let mut payload = Wide::for_seq(s);
            loop {
                // sample instant = seq, "sent" at 2*seq: deterministic fake times
                match tx.send_payload(payload, s, 2 * s) {
                    Ok(seq) => {
                        assert_eq!(seq, s, "seq must advance only on success");
                        break;
                    }
                    Err(SendError::Full(f)) => {
                        assert_eq!(f.seq, s);
                        assert_eq!(f.payload, payload, "Full must hand the frame back intact");
                        payload = f.payload;
                        fulls += 1;
                        backoff(&mut spins);
                    }
                    Err(SendError::Disconnected(_)) => panic!("receiver vanished"),
                }
            }
        }
        (tx.stats(), fulls)
    });
    let mut expected = 0u64;
    let mut spins = 0;
    while expected < n {
        match rx.try_recv() {
            Some(f) => {
                assert_eq!(
                    f.seq, expected,
                    "{kind}: lost, duplicated or reordered frame"
                );
                assert_eq!(f.sample_ns, expected);
                assert_eq!(f.payload, Wide::for_seq(expected), "{kind}: torn payload");
                assert_eq!(f.payload.check, f.payload.a ^ f.payload.b ^ f.payload.c);
                rx.record(&f, 2 * expected + 7);
                expected += 1;
            }
            None => backoff(&mut spins),
        }
    }
    let (tx_stats, fulls) = producer.join().unwrap();
    assert!(
        rx.try_recv().is_none(),
        "{kind}: a frame beyond the last appeared"
    );
    assert!(rx.is_abandoned(), "{kind}");
    let r = LinkReport::new(&tx_stats, rx.stats());
    assert_eq!(r.sent, n, "{kind}");
    assert_eq!(r.received, n, "{kind}");
    assert_eq!(
        r.full_events, fulls,
        "{kind}: every refused send is counted once"
    );
    assert_eq!(
        (r.lost, r.duplicated, r.reordered, r.stale),
        (0, 0, 0, 0),
        "{kind}"
    );
    assert_eq!(r.hop_samples, n, "{kind}");
    assert_eq!((r.hop_min_ns, r.hop_max_ns), (7, 7), "{kind}");
    assert_eq!(r.in_flight, 0, "{kind}");
}

#[test]
fn ordering_on_every_link_kind() {
    for kind in LinkKind::EVERY {
        two_thread_ordering(kind, 256, N);
    }
}

#[test]
fn ordering_rtrb_capacity_one() {
    // Every other send can hit a full link: the worst case for hand-back and counting. Fewer frames than
    // the others: each one is a hand-over between the two threads, and on a machine whose cores are busy
    // with other work each hand-over can wait for a time slice (1e6 of them ran for minutes beside two busy
    // processes); 2e4 still refuse thousands of sends.
    two_thread_ordering(LinkKind::Rtrb, 1, 20_000);
}

#[test]
fn full_link_hands_frame_back_counts_and_never_drops() {
    for kind in LinkKind::EVERY {
        for capacity in [1usize, 2, 5] {
            let (mut tx, mut rx) = link::<u32>(kind, capacity, "full");
            for i in 0..capacity as u32 {
                assert_eq!(tx.send_payload(i, 0, 0).unwrap(), u64::from(i));
            }
            // Three refused sends in a row: each returns immediately with the frame.
            for attempt in 0..3u64 {
                match tx.send_payload(1000, 5, 6) {
                    Err(SendError::Full(f)) => {
                        assert_eq!(f, Frame::new(capacity as u64, 5, 6, 1000), "{kind}")
                    }
                    other => panic!("{kind} cap {capacity}: expected Full, got {other:?}"),
                }
                assert_eq!(tx.stats().full_events, attempt + 1);
            }
            assert_eq!(tx.stats().sent, capacity as u64);
            // Free one slot: the refused payload goes in with the next sequence number.
            assert_eq!(rx.try_recv().unwrap().seq, 0);
            assert_eq!(tx.send_payload(1000, 5, 6).unwrap(), capacity as u64);
            // Drain: seqs 1..=capacity in order, nothing dropped.
            let mut seqs = vec![];
            while let Some(f) = rx.try_recv() {
                rx.record(&f, 10);
                seqs.push(f.seq);
            }
            assert_eq!(seqs, (1..=capacity as u64).collect::<Vec<_>>(), "{kind}");
            assert_eq!(rx.stats().received, capacity as u64 + 1);
            let r = LinkReport::new(&tx.stats(), rx.stats());
            assert_eq!(
                (r.sent, r.received, r.full_events),
                (capacity as u64 + 1, capacity as u64 + 1, 3)
            );
            // The stream started at 0 but only 1.. were recorded: exactly one number unaccounted for.
            assert_eq!(r.lost, 1);
        }
    }
}

#[test]
fn zero_capacity_is_an_error_for_every_kind() {
    for kind in LinkKind::EVERY {
        assert!(matches!(
            try_link::<u8>(kind, 0, "zero"),
            Err(LinkError::ZeroCapacity { name: "zero" })
        ));
    }
}

#[test]
fn dropped_receiver_is_visible_to_sender() {
    for kind in LinkKind::EVERY {
        let capacity = 3;
        let (mut tx, rx) = link::<u8>(kind, capacity, "drop-rx");
        assert!(!tx.is_abandoned());
        drop(rx);
        assert!(tx.is_abandoned(), "{kind}");
        // Disconnected comes at once (mpsc, crossbeam) or when the ring would be full (rtrb,
        // arrayqueue), never as a Full event.
        let mut accepted = 0;
        let err = loop {
            match tx.send_payload(1, 0, 0) {
                Ok(_) => accepted += 1,
                Err(e) => break e,
            }
            assert!(
                accepted <= capacity,
                "{kind}: sends to a dead link never fail"
            );
        };
        assert!(matches!(err, SendError::Disconnected(_)), "{kind}: {err:?}");
        assert_eq!(err.frame().seq, accepted as u64);
        let s = tx.stats();
        assert_eq!((s.full_events, s.disconnected_events), (0, 1), "{kind}");
    }
}

#[test]
fn dropped_sender_is_visible_and_pending_frames_survive() {
    for kind in LinkKind::EVERY {
        let (mut tx, mut rx) = link::<u8>(kind, 4, "drop-tx");
        tx.send_payload(10, 0, 0).unwrap();
        tx.send_payload(11, 0, 0).unwrap();
        assert!(!rx.is_abandoned());
        drop(tx);
        assert!(rx.is_abandoned(), "{kind}");
        let calls = Cell::new(0u64);
        let clock = || {
            calls.set(calls.get() + 1);
            calls.get()
        };
        // A deadline the fake clock reaches only after a million polls: a wrong answer is a
        // Timeout, never a hang.
        assert_eq!(rx.recv_spin_until(1_000_000, clock).unwrap().payload, 10);
        assert_eq!(rx.recv_spin_until(1_000_000, clock).unwrap().payload, 11);
        assert_eq!(
            rx.recv_spin_until(1_000_000, clock),
            Err(RecvError::Disconnected),
            "{kind}"
        );
        assert_eq!(calls.get(), 3, "{kind}: one clock read per call");
        assert_eq!(rx.stats().timeouts, 0);
    }
}

#[test]
fn recv_spin_until_times_out_on_the_fake_clock() {
    for kind in LinkKind::EVERY {
        let (_tx, mut rx) = link::<u8>(kind, 2, "timeout");
        let t = Cell::new(0u64);
        let calls = Cell::new(0u32);
        let clock = || {
            calls.set(calls.get() + 1);
            let now = t.get();
            t.set(now + 10);
            now
        };
        // Readings 0, 10, ..., 100: the first reading >= 95 is the 11th.
        let e = rx.recv_spin_until(95, clock).unwrap_err();
        assert_eq!(
            e,
            RecvError::Timeout {
                deadline_ns: 95,
                now_ns: 100
            },
            "{kind}"
        );
        assert_eq!(calls.get(), 11);
        assert_eq!(rx.stats().timeouts, 1);
        // A deadline already in the past: one poll, one timeout.
        calls.set(0);
        assert!(matches!(
            rx.recv_spin_until(0, clock),
            Err(RecvError::Timeout { .. })
        ));
        assert_eq!((calls.get(), rx.stats().timeouts), (1, 2));
    }
}

#[test]
fn recv_spin_until_returns_the_frame_that_arrives_while_spinning() {
    for kind in LinkKind::EVERY {
        let (mut tx, mut rx) = link::<u16>(kind, 2, "arrive");
        let mut calls = 0u64;
        // The "clock" sends the frame on its 5th reading: the 5th poll must find it.
        let f = rx
            .recv_spin_until(1_000, || {
                calls += 1;
                if calls == 5 {
                    tx.send_payload(77, 40, 41).unwrap();
                }
                calls * 10
            })
            .unwrap();
        assert_eq!((f.payload, f.seq, f.sample_ns, f.sent_ns), (77, 0, 40, 41));
        assert_eq!(calls, 5, "{kind}");
        // A frame already waiting is returned even after the deadline.
        tx.send_payload(78, 0, 0).unwrap();
        assert_eq!(rx.recv_spin_until(0, || 5).unwrap().payload, 78);
        assert_eq!(rx.stats().timeouts, 0);
        assert_eq!(rx.stats().received, 2);
    }
}

#[test]
fn provoked_gaps_duplicates_and_reordering_are_detected() {
    for kind in LinkKind::EVERY {
        let (mut tx, mut rx) = link::<u8>(kind, 16, "faults");
        // 0 1 3 3 2 7: seq 2 arrives late, 3 twice, 4 5 6 never.
        for s in [0u64, 1, 3, 3, 2, 7] {
            tx.try_send(Frame::new(s, s * 100, s * 100, 0)).unwrap();
        }
        assert_eq!(
            tx.next_seq(),
            8,
            "send_payload continues after the last frame sent"
        );
        while let Some(f) = rx.try_recv() {
            rx.record(&f, f.sent_ns + 50);
        }
        let r = LinkReport::new(&tx.stats(), rx.stats());
        assert_eq!(r.sent, 6);
        assert_eq!(r.received, 6);
        assert_eq!(r.lost, 3, "{kind}: 4, 5, 6");
        assert_eq!(r.duplicated, 1);
        assert_eq!(r.reordered, 1);
        assert_eq!((r.hop_min_ns, r.hop_p50_ns, r.hop_max_ns), (50, 50, 50));
    }
}

#[test]
fn hop_latency_percentiles_from_passed_in_times() {
    let (mut tx, mut rx) = link::<u64>(LinkKind::Rtrb, 1000, "hops");
    // Hop of frame i is 1000 + i ns, i = 0..1000: p50 = 1499, p99 = 1989, max = 1999 (all < 2048, exact).
    for i in 0..1000u64 {
        tx.send_payload(i, i * 1_000_000, i * 1_000_000).unwrap();
    }
    while let Some(f) = rx.try_recv() {
        rx.record(&f, f.sent_ns + 1000 + f.payload);
    }
    let r = LinkReport::new(&tx.stats(), rx.stats());
    assert_eq!(r.hop_samples, 1000);
    assert_eq!(r.hop_min_ns, 1000);
    assert_eq!(r.hop_p50_ns, 1499);
    assert_eq!(r.hop_p99_ns, 1989);
    assert_eq!(r.hop_p999_ns, 1998);
    assert_eq!(r.hop_max_ns, 1999);
    assert!((r.hop_mean_ns - 1499.5).abs() < 1e-9);
    assert_eq!((r.lost, r.duplicated, r.timeouts), (0, 0, 0));
    // Warm-up reset: counters to zero, stream position kept.
    rx.reset_stats();
    tx.reset_stats();
    tx.send_payload(0, 0, 0).unwrap();
    let f = rx.try_recv().unwrap();
    rx.record(&f, 3);
    let r = LinkReport::new(&tx.stats(), rx.stats());
    assert_eq!(
        (r.sent, r.received, r.lost, r.hop_samples, r.hop_max_ns),
        (1, 1, 0, 1, 3)
    );
}

#[test]
fn report_serializes_and_displays() {
    let (mut tx, mut rx) = link::<u8>(LinkKind::Crossbeam, 4, "ctl->dac");
    tx.send_payload(1, 0, 10).unwrap();
    let f = rx.try_recv().unwrap();
    rx.record(&f, 130);
    let r = LinkReport::new(&tx.stats(), rx.stats());
    let line = r.to_string();
    assert!(
        line.starts_with("ctl->dac [crossbeam, cap 4]: sent 1 recv 1"),
        "{line}"
    );
    assert!(line.contains("hop p50/p99/max 120/120/120 ns"), "{line}");
    let json: serde_json::Value = serde_json::to_value(&r).unwrap();
    assert_eq!(json["name"], "ctl->dac");
    assert_eq!(json["kind"], "crossbeam");
    assert_eq!(json["hop_p99_ns"], 120);
    assert_eq!(json["lost"], 0);
    let kind: LinkKind = serde_json::from_str("\"arrayqueue\"").unwrap();
    assert_eq!(kind, LinkKind::ArrayQueue);
}

/// A report's frames in flight are what a drain found, never `sent - received`: before the drain none, and
/// after it exactly the frames left; the drain counts apart from the frames received and records none.
#[test]
fn in_flight_is_what_the_drain_found() {
    for kind in LinkKind::EVERY {
        let (mut tx, mut rx) = link::<u32>(kind, 8, "a->b");
        for v in 0..5 {
            tx.send_payload(v, 0, 0).unwrap();
        }
        let f = rx.try_recv().unwrap();
        rx.record(&f, 0);
        let r = LinkReport::new(&tx.stats(), rx.stats());
        assert_eq!((r.sent, r.received, r.in_flight), (5, 1, 0), "{kind}");
        let tx_stats = tx.stats();
        drop(tx);
        assert_eq!(rx.drain(), 4, "{kind}");
        assert_eq!(rx.drain(), 0, "{kind}: nothing is left");
        let r = LinkReport::new(&tx_stats, rx.stats());
        assert_eq!(
            (r.received, r.in_flight, r.hop_samples),
            (1, 4, 1),
            "{kind}"
        );
    }
}

/// Without the cargo feature `iceoryx2`, an iceoryx2 link is refused with a typed error that names the
/// link, says the build has no iceoryx2 and how to get it; nothing is built.
#[cfg(not(feature = "iceoryx2"))]
#[test]
fn iceoryx2_is_refused_without_the_feature() {
    assert!(!LinkKind::Iceoryx2.is_built());
    assert!(!LinkKind::EVERY.contains(&LinkKind::Iceoryx2));
    let e = try_link::<u64>(LinkKind::Iceoryx2, 8, "a->b")
        .err()
        .unwrap();
    assert_eq!(e, LinkError::Iceoryx2NotBuilt { name: "a->b" });
    let msg = e.to_string();
    assert!(msg.contains("\"a->b\""), "{msg}");
    assert!(msg.contains("no iceoryx2"), "{msg}");
    assert!(
        msg.contains("--features deltaloop-channels/iceoryx2"),
        "{msg}"
    );
    // The name still parses as a process link (the CLI decides what to do with it).
    let k: deltaloop_channels::ProcessLinkKind = "iceoryx2".parse().unwrap();
    assert_eq!(k, deltaloop_channels::ProcessLinkKind::Iceoryx2);
    assert!(!k.is_built());
}

/// `link` panics with the same message where `try_link` refuses.
#[cfg(not(feature = "iceoryx2"))]
#[test]
#[should_panic(expected = "this build has no iceoryx2 link")]
fn link_panics_on_iceoryx2_without_the_feature() {
    let _ = link::<u64>(LinkKind::Iceoryx2, 8, "a->b");
}

/// With the cargo feature `iceoryx2`, the same call builds a working link.
#[cfg(feature = "iceoryx2")]
#[test]
fn iceoryx2_is_built_with_the_feature() {
    assert!(LinkKind::Iceoryx2.is_built());
    let (mut tx, mut rx) = try_link::<u64>(LinkKind::Iceoryx2, 8, "a->b").unwrap();
    tx.send_payload(7, 0, 0).unwrap();
    assert_eq!(rx.try_recv().unwrap().payload, 7);
}
