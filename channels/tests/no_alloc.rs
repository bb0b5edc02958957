//! No allocation per message: a counting global allocator (per thread) asserts zero allocations
//! over many sends, receives, statistics records, full events and timeouts after `link()`.

use deltaloop_channels::{link, LinkKind, RecvError, SendError};

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocs;

#[test]
fn one_thread_send_recv_record_allocate_nothing() {
    for kind in LinkKind::ALL {
        let (mut tx, mut rx) = link::<[f64; 3]>(kind, 8, "no-alloc");
        // Warm-up (first use paths), then count.
        tx.send_payload([0.0; 3], 0, 0).unwrap();
        let f = rx.try_recv().unwrap();
        rx.record(&f, 1);
        let before = allocs();
        let mut t = 10u64;
        for i in 0..20_000u64 {
            let x = i as f64;
            tx.send_payload([x, 2.0 * x, 3.0 * x], t, t).unwrap();
            let f = rx.try_recv().unwrap();
            rx.record(&f, t + (i % 5000) * 1_000 + 1); // hops across many histogram buckets
            t += 1_000_000;
            if i.is_multiple_of(1000) {
                // full path: fill, refuse, drain
                while tx.send_payload([x; 3], t, t).is_ok() {}
                assert!(matches!(
                    tx.send_payload([x; 3], t, t),
                    Err(SendError::Full(_))
                ));
                while let Some(f) = rx.try_recv() {
                    rx.record(&f, t + u64::MAX / 2); // saturating hop
                }
                // timeout path
                assert!(matches!(
                    rx.recv_spin_until(5, || 10),
                    Err(RecvError::Timeout { .. })
                ));
            }
        }
        let _ = tx.stats();
        let _ = rx.stats().hop_ns.len();
        assert_eq!(allocs() - before, 0, "{kind}: allocated per message");
        assert!(rx.stats().hop_saturated > 0);
        assert_eq!(rx.stats().seq.gaps, 0);
    }
}

#[test]
fn two_threads_send_and_receive_allocate_nothing() {
    for kind in LinkKind::ALL {
        let (mut tx, mut rx) = link::<u64>(kind, 64, "no-alloc-2");
        const M: u64 = 100_000;
        let producer = std::thread::spawn(move || {
            let before = allocs();
            let mut spins = 0u32;
            for i in 0..M {
                while tx.send_payload(i, i, i).is_err() {
                    spins += 1;
                    if spins.is_multiple_of(64) {
                        std::thread::yield_now();
                    }
                }
            }
            allocs() - before
        });
        let before = allocs();
        let mut got = 0u64;
        let mut spins = 0u32;
        while got < M {
            match rx.try_recv() {
                Some(f) => {
                    rx.record(&f, f.sent_ns + 100);
                    got += 1;
                }
                None => {
                    spins += 1;
                    if spins.is_multiple_of(64) {
                        std::thread::yield_now();
                    }
                }
            }
        }
        let rx_allocs = allocs() - before;
        let tx_allocs = producer.join().unwrap();
        assert_eq!((tx_allocs, rx_allocs), (0, 0), "{kind}");
        assert_eq!(rx.stats().seq.gaps, 0);
    }
}

/// iceoryx2 0.10 allocates on the sending side: every `Publisher::send_copy` loans a sample whose
/// shared state is a new `Rc` (`ChunkMutSharedState::new` in `SampleMutUninit::new`), one heap block per
/// send, accepted or refused. Its receiving side allocates nothing. This test states that finding
/// (docs/links.md, "iceoryx2"), so that a version that stops allocating shows here.
#[cfg(feature = "iceoryx2")]
#[test]
fn iceoryx2_allocates_one_block_per_send_and_nothing_per_receive() {
    let (mut tx, mut rx) = link::<[f64; 3]>(LinkKind::Iceoryx2, 8, "no-alloc-iox");
    tx.send_payload([0.0; 3], 0, 0).unwrap();
    let f = rx.try_recv().unwrap();
    rx.record(&f, 1);
    let (mut send_allocs, mut recv_allocs, mut attempts) = (0u64, 0u64, 0u64);
    for i in 0..20_000u64 {
        let before = allocs();
        let r = tx.send_payload([i as f64; 3], i, i);
        send_allocs += allocs() - before;
        attempts += 1;
        assert!(r.is_ok());
        if i.is_multiple_of(1000) {
            // The full path: fill, then one refused send.
            loop {
                let before = allocs();
                let r = tx.send_payload([0.0; 3], i, i);
                send_allocs += allocs() - before;
                attempts += 1;
                if let Err(e) = r {
                    assert!(matches!(e, SendError::Full(_)));
                    break;
                }
            }
        }
        let before = allocs();
        while let Some(f) = rx.try_recv() {
            rx.record(&f, f.sent_ns + 100);
        }
        assert!(matches!(
            rx.recv_spin_until(5, || 10),
            Err(RecvError::Timeout { .. })
        ));
        recv_allocs += allocs() - before;
    }
    assert_eq!(recv_allocs, 0, "iceoryx2: the receiving side allocated");
    assert_eq!(
        send_allocs, attempts,
        "iceoryx2: not one allocation per send (a new version?)"
    );
    assert_eq!(rx.stats().seq.gaps, 0);
}
