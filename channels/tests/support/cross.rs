//! What the cross-process tests of every process link share (`tests/memfd.rs`, `tests/iceoryx2.rs`, each
//! including this file with `#[path]`): the payload, the child process (this test binary run again), the
//! two-way pump both sides run, the streaming child, and the ledger line a child prints.

#![allow(dead_code)] // each test file uses its own part

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use deltaloop_channels::{LinkReport, Plain, Rx, SendError, Tx};

/// A payload wide enough to be torn if a slot were published before it was written.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Wide {
    pub a: u64,
    pub b: u64,
    pub c: u64,
    pub check: u64,
}

// SAFETY: four u64s: every bit pattern is a value, no pointer.
unsafe impl Plain for Wide {}

impl Wide {
    pub fn for_seq(s: u64) -> Self {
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

/// Spin a little, then yield: progress even when both processes share one busy core.
pub fn backoff(spins: &mut u32) {
    *spins += 1;
    if *spins < 64 {
        std::hint::spin_loop();
    } else {
        *spins = 0;
        std::thread::yield_now();
    }
}

/// A bound on every wait of the tests, so that a broken link fails the test instead of hanging it. No
/// assertion depends on timing: a correct link finishes far inside it on any machine.
pub const PATIENCE: Duration = Duration::from_secs(120);

pub fn env_u64(name: &str) -> u64 {
    std::env::var(name)
        .unwrap_or_else(|_| panic!("{name} not set"))
        .parse()
        .unwrap()
}

/// This test binary, to run again as a child in `role` (the environment variable `role_var` names it),
/// with its stdout piped; the child runs the test `child_entry` only.
pub fn child(role_var: &str, role: &str) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args(["child_entry", "--exact", "--nocapture", "--test-threads=1"])
        .env(role_var, role)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    c
}

/// Sends `n` frames (`Wide::for_seq(seq)`, sample and send instants = seq) on `tx` while receiving
/// `n - keep` on `rx`, checking each received frame's sequence number and payload; `who` names the side
/// in failures, `on_stuck` runs before a failure for being stuck (e.g. to kill the child).
pub fn pump(
    who: &str,
    tx: &mut Tx<Wide>,
    rx: &mut Rx<Wide>,
    n: u64,
    keep: u64,
    mut on_stuck: impl FnMut(),
) {
    let (mut sent, mut got, mut spins) = (0u64, 0u64, 0u32);
    let start = Instant::now();
    while sent < n || got < n - keep {
        let mut progress = false;
        if sent < n {
            match tx.send_payload(Wide::for_seq(sent), sent, sent) {
                Ok(seq) => {
                    assert_eq!(seq, sent, "{who}: seq must advance only on success");
                    sent += 1;
                    progress = true;
                }
                Err(SendError::Full(f)) => {
                    assert_eq!(f.seq, sent);
                    assert_eq!(
                        f.payload,
                        Wide::for_seq(sent),
                        "{who}: Full hands the frame back"
                    );
                }
                Err(e) => panic!("{who}: {e}"),
            }
        }
        if got < n - keep {
            if let Some(f) = rx.try_recv() {
                assert_eq!(f.seq, got, "{who}: lost, duplicated or reordered");
                assert_eq!(f.payload, Wide::for_seq(got), "{who}: torn frame");
                rx.record(&f, f.sent_ns);
                got += 1;
                progress = true;
            }
        }
        if !progress {
            backoff(&mut spins);
        }
        if start.elapsed() > PATIENCE {
            on_stuck();
            panic!("{who}: stuck at sent {sent} got {got}");
        }
    }
}

/// The child's end of the two-way test: [`pump`] with the parent, then, once the parent has dropped its
/// sending half, drains what is left and prints its ledger as one line: `LEDGER sent received drained
/// lost duplicated full_events` (after the harness's own `test child_entry ... `).
pub fn child_two_way(mut tx: Tx<Wide>, mut rx: Rx<Wide>, n: u64, keep: u64) {
    pump("child", &mut tx, &mut rx, n, keep, || {});
    let start = Instant::now();
    while !rx.is_abandoned() {
        std::thread::sleep(Duration::from_millis(1));
        assert!(
            start.elapsed() < PATIENCE,
            "child: the parent never dropped its half"
        );
    }
    let drained = rx.drain();
    let r = LinkReport::new(&tx.stats(), rx.stats());
    let t = tx.stats();
    println!(
        "LEDGER {} {} {} {} {} {}",
        t.sent, r.received, drained, r.lost, r.duplicated, t.full_events
    );
}

/// The numbers of the child's `LEDGER` line in `stdout`.
pub fn ledger(stdout: &str) -> [u64; 6] {
    let v: Vec<u64> = stdout
        .lines()
        .find_map(|l| Some(&l[l.find("LEDGER ")? + 7..]))
        .unwrap_or_else(|| panic!("no ledger in {stdout}"))
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    v.try_into()
        .unwrap_or_else(|v| panic!("ledger {v:?}: six numbers expected"))
}

/// Streams frames on `tx` for ever (until killed) and takes whatever comes on `rx`; prints `READY` first.
pub fn child_stream(mut tx: Tx<Wide>, mut rx: Rx<Wide>) -> ! {
    println!("READY");
    let mut seq = 0u64;
    let mut spins = 0u32;
    let start = Instant::now();
    loop {
        match tx.send_payload(Wide::for_seq(seq), seq, seq) {
            Ok(_) => seq += 1,
            Err(_) => backoff(&mut spins),
        }
        let _ = rx.try_recv();
        assert!(start.elapsed() < PATIENCE, "child: never killed");
    }
}

/// Reads the child's stdout up to the line that ends with `word` and returns what followed it there.
pub fn wait_for(lines: &mut impl Iterator<Item = std::io::Result<String>>, word: &str) -> String {
    for l in lines.by_ref() {
        let l = l.unwrap();
        // The harness prints "test child_entry ... " before the child's own output, on the same line.
        if let Some(i) = l.find(word) {
            return l[i + word.len()..].trim().to_string();
        }
    }
    panic!("the child ended before printing {word}");
}

/// Takes frames from `rx` until `count` arrived, checking order and payload; returns the next sequence
/// number expected. `on_each` runs between polls (e.g. to keep the other link busy).
pub fn take_in_order(rx: &mut Rx<Wide>, count: u64, mut on_each: impl FnMut()) -> u64 {
    let mut expected = 0u64;
    let mut spins = 0u32;
    let start = Instant::now();
    while expected < count {
        match rx.try_recv() {
            Some(f) => {
                assert_eq!(f.seq, expected);
                assert_eq!(f.payload, Wide::for_seq(expected));
                rx.record(&f, f.sent_ns);
                expected += 1;
            }
            None => backoff(&mut spins),
        }
        on_each();
        assert!(start.elapsed() < PATIENCE, "the child stopped streaming");
    }
    expected
}
