//! The memfd link between processes: the header's checks (wrong type, wrong capacity, a half opened
//! twice, an fd that is no link), abandonment across processes (dropped, declared lost), and two
//! processes: this test binary re-executes itself (`std::env::current_exe()`, with `DELTALOOP_MEMFD_CHILD`
//! naming the child's role) with the memfds inherited, sends frames both ways, and checks sequence
//! numbers, payloads and the ledger; and a child killed with SIGKILL mid-run.

use std::io::{BufRead, BufReader};
use std::os::fd::{AsFd, AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::ExitStatusExt;

use deltaloop_channels::{
    memfd_rx, memfd_tx, HalfState, LinkKind, LinkReport, MemfdError, MemfdLink, RecvError,
    SendError, Side, TxStats, MEMFD_MAGIC,
};

#[path = "support/cross.rs"]
mod cross;
use cross::{env_u64, Wide};

const ROLE: &str = "DELTALOOP_MEMFD_CHILD";

/// The fd `name` names, inherited at exec.
fn inherited(name: &str) -> OwnedFd {
    let raw = env_u64(name) as RawFd;
    // SAFETY: the parent handed this fd to this process at exec (`MemfdLink::hand_to`) and named it in
    // `name`; nothing else in this process owns it.
    unsafe { OwnedFd::from_raw_fd(raw) }
}

fn child(role: &str) -> std::process::Command {
    cross::child(ROLE, role)
}

/// The child's side of the tests; does nothing when the binary was not started as a child.
#[test]
fn child_entry() {
    let Ok(role) = std::env::var(ROLE) else {
        return;
    };
    match role.as_str() {
        "two-way" => child_two_way(),
        "stream" => child_stream(),
        other => panic!("unknown child role {other}"),
    }
}

/// Receives `N - KEEP` of the parent's frames and sends `N` of its own, then prints its ledger
/// ([`cross::child_two_way`]).
fn child_two_way() {
    let (n, keep, cap) = (env_u64("N"), env_u64("KEEP"), env_u64("CAP") as usize);
    let down_fd = inherited("FD_DOWN");
    let up_fd = inherited("FD_UP");
    let rx = memfd_rx::<Wide>(down_fd.as_fd(), cap, "parent->child").unwrap();
    let tx = memfd_tx::<Wide>(up_fd.as_fd(), cap, "child->parent").unwrap();
    drop((down_fd, up_fd)); // the halves hold their own mappings
    cross::child_two_way(tx, rx, n, keep);
}

/// Streams frames to the parent for ever (until killed), and takes whatever the parent sends.
fn child_stream() {
    let cap = env_u64("CAP") as usize;
    let up_fd = inherited("FD_UP");
    let down_fd = inherited("FD_DOWN");
    let tx = memfd_tx::<Wide>(up_fd.as_fd(), cap, "child->parent").unwrap();
    let rx = memfd_rx::<Wide>(down_fd.as_fd(), cap, "parent->child").unwrap();
    cross::child_stream(tx, rx);
}

#[test]
fn two_processes_send_both_ways_with_no_loss_and_a_ledger_that_adds_up() {
    const N: u64 = 200_000;
    const CAP: usize = 8; // small: many full rings, many wraps of the indices
    const KEEP: u64 = 5; // frames each side leaves in flight, to be drained
    let down = MemfdLink::<Wide>::create(CAP, "parent->child").unwrap();
    let up = MemfdLink::<Wide>::create(CAP, "child->parent").unwrap();
    let mut tx = down.tx("parent->child").unwrap();
    let mut rx = up.rx("child->parent").unwrap();
    let mut cmd = child("two-way");
    let fd_down = down.hand_to(&mut cmd);
    let fd_up = up.hand_to(&mut cmd);
    cmd.env("FD_DOWN", fd_down.to_string())
        .env("FD_UP", fd_up.to_string())
        .env("N", N.to_string())
        .env("KEEP", KEEP.to_string())
        .env("CAP", CAP.to_string());
    let mut proc = cmd.spawn().unwrap();
    cross::pump("parent", &mut tx, &mut rx, N, KEEP, || {
        let _ = proc.kill();
    });
    assert_eq!(down.pid(Side::Rx), Some(proc.id()));
    let tx_stats = tx.stats();
    drop(tx);
    assert_eq!(down.state(Side::Tx), HalfState::Dropped);
    let out = proc.wait_with_output().unwrap();
    assert!(out.status.success(), "child failed: {:?}", out.status);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let [c_sent, c_received, c_drained, c_lost, c_dup, _c_full] = cross::ledger(&stdout);
    // The child exited normally: its halves' drops marked them, so this side sees the link abandoned.
    assert_eq!(up.state(Side::Tx), HalfState::Dropped);
    assert_eq!(down.state(Side::Rx), HalfState::Dropped);
    assert!(rx.is_abandoned());
    let drained = rx.drain();
    // The child's sending counters as its ledger line gave them.
    let child_tx = TxStats {
        name: "child->parent",
        kind: LinkKind::Memfd,
        capacity: CAP,
        sent: c_sent,
        full_events: 0,
        disconnected_events: 0,
    };
    let r = LinkReport::new(&child_tx, rx.stats());
    // parent -> child: sent = received + in flight, nothing lost.
    assert_eq!(tx_stats.sent, N);
    assert_eq!((c_received, c_drained), (N - KEEP, KEEP));
    assert_eq!(tx_stats.sent, c_received + c_drained);
    assert_eq!((c_lost, c_dup), (0, 0));
    // child -> parent: the same.
    assert_eq!(c_sent, N);
    assert_eq!((r.received, drained), (N - KEEP, KEEP));
    assert_eq!(c_sent, r.received + drained);
    assert_eq!((r.lost, r.duplicated, r.reordered), (0, 0, 0));
    assert_eq!(r.kind, LinkKind::Memfd);
}

/// The memfds of this process whose name contains `tag` (from `/proc/self/fd`), and the mappings of
/// them (from `/proc/self/maps`).
fn memfds_named(tag: &str) -> (usize, usize) {
    let fds = std::fs::read_dir("/proc/self/fd")
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter(|p| {
            let s = p.to_string_lossy();
            s.starts_with("/memfd:deltaloop:") && s.contains(tag)
        })
        .count();
    let maps = std::fs::read_to_string("/proc/self/maps")
        .unwrap()
        .lines()
        .filter(|l| l.contains("/memfd:deltaloop:") && l.contains(tag))
        .count();
    (fds, maps)
}

fn dev_shm() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| Some(e.ok()?.file_name().to_string_lossy().into_owned()))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn a_child_killed_mid_run_leaves_the_parents_halves_usable_and_detectable_and_nothing_behind() {
    const CAP: usize = 16;
    let tag = "killed-child";
    let shm_before = dev_shm();
    assert_eq!(memfds_named(tag), (0, 0));
    {
        let up = MemfdLink::<Wide>::create(CAP, "killed-child up").unwrap();
        let down = MemfdLink::<Wide>::create(CAP, "killed-child down").unwrap();
        let mut rx = up.rx("child->parent").unwrap();
        let mut tx = down.tx("parent->child").unwrap();
        let mut cmd = child("stream");
        let fd_up = up.hand_to(&mut cmd);
        let fd_down = down.hand_to(&mut cmd);
        cmd.env("FD_UP", fd_up.to_string())
            .env("FD_DOWN", fd_down.to_string())
            .env("CAP", CAP.to_string());
        let mut proc = cmd.spawn().unwrap();
        let mut lines = BufReader::new(proc.stdout.take().unwrap()).lines();
        cross::wait_for(&mut lines, "READY");
        // Mid-run: take 20 000 frames while the child streams, then kill it where it stands.
        let expected = cross::take_in_order(&mut rx, 20_000, || {
            let _ = tx.send_payload(Wide::for_seq(0), 0, 0);
        });
        let pid = proc.id();
        proc.kill().unwrap(); // SIGKILL
        let status = proc.wait().unwrap(); // reaped: no zombie
        assert_eq!(status.signal(), Some(libc::SIGKILL));

        // A killed process runs no Drop: its halves still read "attached", the link is not abandoned.
        assert_eq!(up.state(Side::Tx), HalfState::Attached);
        assert_eq!(up.pid(Side::Tx), Some(pid));
        assert_eq!(down.state(Side::Rx), HalfState::Attached);
        assert!(!rx.is_abandoned());
        assert!(!tx.is_abandoned());
        // Usable: sends toward the dead child fill the ring and are refused as Full, not lost.
        let refused = loop {
            match tx.send_payload(Wide::for_seq(1), 1, 1) {
                Ok(_) => {}
                Err(e) => break e,
            }
        };
        assert!(matches!(refused, SendError::Full(_)), "{refused:?}");
        // Detectable once the parent declares the death it saw (waitpid above).
        assert_eq!(up.mark_lost(Side::Tx), HalfState::Attached);
        assert_eq!(down.mark_lost(Side::Rx), HalfState::Attached);
        assert_eq!(up.state(Side::Tx), HalfState::Lost);
        assert!(rx.is_abandoned() && tx.is_abandoned());
        assert!(matches!(
            tx.send_payload(Wide::for_seq(1), 1, 1),
            Err(SendError::Disconnected(_))
        ));
        // Every frame the child published before it died is still there, in order, then the end.
        let mut in_flight = 0u64;
        loop {
            match rx.recv_spin_until(0, || 1) {
                Ok(f) => {
                    assert_eq!(f.seq, expected + in_flight, "lost or reordered at the end");
                    assert_eq!(f.payload, Wide::for_seq(f.seq), "torn frame at the end");
                    in_flight += 1;
                }
                Err(RecvError::Disconnected) => break,
                Err(e) => panic!("{e}"),
            }
        }
        assert!(in_flight <= CAP as u64);
        assert_eq!(rx.stats().seq.gaps, 0);
        assert_eq!(
            memfds_named(tag).0,
            2,
            "the two links' fds, while they live"
        );
    }
    // Nothing behind: no fd, no mapping, nothing in /dev/shm.
    assert_eq!(memfds_named(tag), (0, 0));
    assert_eq!(dev_shm(), shm_before);
}

#[test]
fn the_header_refuses_a_wrong_type_capacity_second_opener_or_foreign_fd() {
    let link = MemfdLink::<u64>::create(4, "checks").unwrap();
    let fd = link.fd();
    let what = |e: MemfdError| match e {
        MemfdError::Mismatch {
            what,
            found,
            expected,
        } => (what, found, expected),
        other => panic!("{other}"),
    };
    // Same size and alignment, another type: told apart by the type's name.
    let e = memfd_rx::<i64>(fd, 4, "x").err().unwrap();
    assert!(e.to_string().contains("frame type hash"), "{e}");
    assert_eq!(what(e).0, "frame type hash");
    let e = memfd_rx::<[u64; 2]>(fd, 4, "x").err().unwrap();
    assert_eq!(what(e), ("frame size (bytes)", 32, 40));
    let e = memfd_rx::<u64>(fd, 5, "x").err().unwrap();
    assert_eq!(what(e), ("capacity (frames)", 4, 5));
    // The failed opens claimed nothing; the first real one does, the second is refused.
    assert_eq!(link.state(Side::Rx), HalfState::Vacant);
    let _rx = memfd_rx::<u64>(fd, 4, "x").unwrap();
    let e = memfd_rx::<u64>(fd, 4, "x").err().unwrap();
    assert_eq!(
        e,
        MemfdError::HalfTaken {
            side: Side::Rx,
            state: HalfState::Attached
        }
    );
    assert!(e.to_string().contains("receiving (rx) half"), "{e}");
    let _tx = link.tx("x").unwrap();
    assert!(matches!(
        link.tx("x"),
        Err(MemfdError::HalfTaken { side: Side::Tx, .. })
    ));
    // Not a memfd at all.
    let file = std::fs::File::open("/proc/self/exe").unwrap();
    let e = memfd_tx::<u64>(file.as_fd(), 4, "x").err().unwrap();
    assert!(matches!(e, MemfdError::NotMemfd { .. }), "{e}");
    // A sealed memfd that is no deltaloop link.
    let foreign = foreign_memfd(4096);
    let e = memfd_tx::<u64>(foreign.as_fd(), 4, "x").err().unwrap();
    assert_eq!(
        e,
        MemfdError::BadMagic {
            found: 0,
            expected: MEMFD_MAGIC
        }
    );
    // Capacity bounds on create.
    assert!(matches!(
        MemfdLink::<u64>::create(0, "zero"),
        Err(MemfdError::Capacity { capacity: 0, .. })
    ));
}

/// A sealed memfd of `len` zero bytes, made without deltaloop.
fn foreign_memfd(len: i64) -> OwnedFd {
    // SAFETY: a NUL-terminated name and valid flags.
    let raw = unsafe { libc::memfd_create(c"foreign".as_ptr(), libc::MFD_ALLOW_SEALING) };
    assert!(raw >= 0);
    // SAFETY: the new fd the call returned, owned by nothing else.
    let fd = unsafe { OwnedFd::from_raw_fd(raw) };
    // SAFETY: plain calls on an fd we own.
    unsafe {
        assert_eq!(libc::ftruncate(fd.as_raw_fd(), len), 0);
        let seals = libc::F_SEAL_SHRINK | libc::F_SEAL_GROW;
        assert_eq!(libc::fcntl(fd.as_raw_fd(), libc::F_ADD_SEALS, seals), 0);
    }
    fd
}

#[test]
fn a_half_declared_lost_is_abandoned_for_its_peer_in_one_process_too() {
    let link = MemfdLink::<[f64; 3]>::create(2, "lost").unwrap();
    let mut tx = link.tx("lost").unwrap();
    let mut rx = link.rx("lost").unwrap();
    tx.send_payload([1.0; 3], 0, 0).unwrap();
    assert_eq!(link.mark_lost(Side::Tx), HalfState::Attached);
    assert_eq!(link.mark_lost(Side::Tx), HalfState::Lost, "idempotent");
    assert!(rx.is_abandoned());
    assert_eq!(rx.try_recv().unwrap().payload, [1.0; 3]);
    assert_eq!(rx.recv_spin_until(0, || 1), Err(RecvError::Disconnected));
    // A dropped half stays dropped: declaring it lost changes nothing.
    drop(rx);
    assert_eq!(link.state(Side::Rx), HalfState::Dropped);
    assert_eq!(link.mark_lost(Side::Rx), HalfState::Dropped);
    assert_eq!(link.state(Side::Rx), HalfState::Dropped);
    assert!(tx.is_abandoned());
}
