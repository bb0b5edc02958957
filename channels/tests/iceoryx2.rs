//! The iceoryx2 link between processes, as `tests/memfd.rs` tests the memfd one (their scaffolding is
//! `support/cross.rs`): two processes send frames both ways and the ledger adds up; a child killed with
//! SIGKILL mid-run leaves the parent's halves usable, its death is declared by iceoryx2's dead-node
//! cleanup, and nothing of the run is left once it is dropped; a whole run killed is found and removed
//! by `remove_dead_runs`; and the service refuses a wrong type, a wrong capacity and a second publisher.
//!
//! Only with the cargo feature `iceoryx2`: `cargo test -p deltaloop-channels --features iceoryx2`.
#![cfg(feature = "iceoryx2")]

use std::io::{BufRead, BufReader};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};

use deltaloop_channels::{
    iceoryx2_base_dir, iceoryx2_rx, iceoryx2_tx, remove_dead_runs, Iceoryx2Error, Iceoryx2Link,
    Iceoryx2Run, LinkKind, LinkReport, ProcessLinkKind, RecvError, SendError, TxStats,
};

#[path = "support/cross.rs"]
mod cross;
use cross::{env_u64, Wide};

const ROLE: &str = "DELTALOOP_ICEORYX2_CHILD";

fn child(role: &str) -> std::process::Command {
    cross::child(ROLE, role)
}

fn env(name: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| panic!("{name} not set"))
}

/// The child's side of the tests; does nothing when the binary was not started as a child.
#[test]
fn child_entry() {
    let Ok(role) = std::env::var(ROLE) else {
        return;
    };
    let cap = env_u64("CAP") as usize;
    match role.as_str() {
        "two-way" => {
            let run = Iceoryx2Run::join(&env("RUN")).unwrap();
            let rx = iceoryx2_rx::<Wide>(&run, "down", cap, "parent->child").unwrap();
            let tx = iceoryx2_tx::<Wide>(&run, "up", cap, "child->parent").unwrap();
            cross::child_two_way(tx, rx, env_u64("N"), env_u64("KEEP"));
        }
        "stream" => {
            let run = Iceoryx2Run::join(&env("RUN")).unwrap();
            let tx = iceoryx2_tx::<Wide>(&run, "up", cap, "child->parent").unwrap();
            let rx = iceoryx2_rx::<Wide>(&run, "down", cap, "parent->child").unwrap();
            cross::child_stream(tx, rx);
        }
        "own-run" => {
            // A run of this child's own (its pid in the id), with a link in use, killed mid-run.
            let run = Iceoryx2Run::new().unwrap();
            let link = Iceoryx2Link::<Wide>::create(&run, "self", cap).unwrap();
            let tx = link.tx("self tx").unwrap();
            let rx = link.rx("self rx").unwrap();
            println!("RUN {}", run.id());
            cross::child_stream(tx, rx);
        }
        "sizes" => child_sizes(cap),
        other => panic!("unknown child role {other}"),
    }
}

/// Payloads of the sizes the runtime sends (counts, commands, DAC codes, joint states), each filled from
/// the sequence number so that a torn or misplaced frame shows.
trait FromSeq: deltaloop_channels::Plain + PartialEq + std::fmt::Debug {
    fn from_seq(s: u64) -> Self;
}
impl FromSeq for [u32; 3] {
    fn from_seq(s: u64) -> Self {
        [s as u32, !(s as u32), (s as u32).rotate_left(7)]
    }
}
impl FromSeq for [i32; 4] {
    fn from_seq(s: u64) -> Self {
        [s as i32, -(s as i32), 3, (s as i32) ^ 0x55]
    }
}
impl FromSeq for [f64; 3] {
    fn from_seq(s: u64) -> Self {
        [s as f64, -(s as f64), 0.5 * s as f64]
    }
}
impl FromSeq for [f64; 9] {
    fn from_seq(s: u64) -> Self {
        std::array::from_fn(|i| (s * 9 + i as u64) as f64)
    }
}

const SIZES_N: u64 = 5_000;

/// Sends `SIZES_N` frames on each of four links of different payload sizes, interleaved, then waits for
/// the parent to drop its halves.
fn child_sizes(cap: usize) {
    let run = Iceoryx2Run::join(&env("RUN")).unwrap();
    let mut a = iceoryx2_tx::<[u32; 3]>(&run, "counts", cap, "counts").unwrap();
    let mut b = iceoryx2_tx::<[f64; 3]>(&run, "commands", cap, "commands").unwrap();
    let mut c = iceoryx2_tx::<[i32; 4]>(&run, "codes", cap, "codes").unwrap();
    let mut d = iceoryx2_tx::<[f64; 9]>(&run, "states", cap, "states").unwrap();
    fn step<T: FromSeq>(tx: &mut deltaloop_channels::Tx<T>) -> bool {
        let s = tx.next_seq();
        s >= SIZES_N || tx.send_payload(T::from_seq(s), s, s).is_ok() && s + 1 >= SIZES_N
    }
    let mut spins = 0u32;
    let start = std::time::Instant::now();
    loop {
        let done = [step(&mut a), step(&mut b), step(&mut c), step(&mut d)];
        if done.iter().all(|&x| x) {
            break;
        }
        cross::backoff(&mut spins);
        assert!(start.elapsed() < cross::PATIENCE, "child: stuck");
    }
    while !(a.is_abandoned() && b.is_abandoned() && c.is_abandoned() && d.is_abandoned()) {
        std::thread::sleep(std::time::Duration::from_millis(1));
        assert!(
            start.elapsed() < cross::PATIENCE,
            "child: the parent never left"
        );
    }
}

fn take_all<T: FromSeq>(rx: &mut deltaloop_channels::Rx<T>, got: &mut u64) {
    while let Some(f) = rx.try_recv() {
        assert_eq!(f.seq, *got, "lost, duplicated or reordered");
        assert_eq!(f.payload, T::from_seq(f.seq), "torn frame");
        *got += 1;
    }
}

#[test]
fn frames_of_the_runtimes_sizes_cross_intact() {
    const CAP: usize = 4;
    let run = Iceoryx2Run::new().unwrap();
    let la = Iceoryx2Link::<[u32; 3]>::create(&run, "counts", CAP).unwrap();
    let lb = Iceoryx2Link::<[f64; 3]>::create(&run, "commands", CAP).unwrap();
    let lc = Iceoryx2Link::<[i32; 4]>::create(&run, "codes", CAP).unwrap();
    let ld = Iceoryx2Link::<[f64; 9]>::create(&run, "states", CAP).unwrap();
    let (mut a, mut b) = (la.rx("counts").unwrap(), lb.rx("commands").unwrap());
    let (mut c, mut d) = (lc.rx("codes").unwrap(), ld.rx("states").unwrap());
    let mut cmd = child("sizes");
    cmd.env("RUN", run.id()).env("CAP", CAP.to_string());
    let mut proc = cmd.spawn().unwrap();
    let mut got = [0u64; 4];
    let mut spins = 0u32;
    let start = std::time::Instant::now();
    while got.iter().any(|&g| g < SIZES_N) {
        take_all(&mut a, &mut got[0]);
        take_all(&mut b, &mut got[1]);
        take_all(&mut c, &mut got[2]);
        take_all(&mut d, &mut got[3]);
        cross::backoff(&mut spins);
        if start.elapsed() > cross::PATIENCE {
            let _ = proc.kill();
            panic!("parent: stuck at {got:?}");
        }
    }
    drop((a, b, c, d));
    assert!(proc.wait().unwrap().success());
}

#[test]
fn two_processes_send_both_ways_with_no_loss_and_a_ledger_that_adds_up() {
    const N: u64 = 200_000;
    const CAP: usize = 8; // small: many full queues
    const KEEP: u64 = 5; // frames each side leaves in flight, to be drained
    let run = Iceoryx2Run::new().unwrap();
    let down = Iceoryx2Link::<Wide>::create(&run, "down", CAP).unwrap();
    let up = Iceoryx2Link::<Wide>::create(&run, "up", CAP).unwrap();
    let mut tx = down.tx("parent->child").unwrap();
    let mut rx = up.rx("child->parent").unwrap();
    let mut cmd = child("two-way");
    cmd.env("RUN", run.id())
        .env("N", N.to_string())
        .env("KEEP", KEEP.to_string())
        .env("CAP", CAP.to_string());
    let mut proc = cmd.spawn().unwrap();
    // Frames sent before the child's subscriber attaches are refused as Full, and the pump retries them.
    cross::pump("parent", &mut tx, &mut rx, N, KEEP, || {
        let _ = proc.kill();
    });
    assert_eq!((down.publishers(), down.subscribers()), (1, 1));
    let tx_stats = tx.stats();
    drop(tx);
    assert_eq!(down.publishers(), 0, "a dropped half leaves the service");
    let out = proc.wait_with_output().unwrap();
    assert!(out.status.success(), "child failed: {:?}", out.status);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let [c_sent, c_received, c_drained, c_lost, c_dup, _c_full] = cross::ledger(&stdout);
    // The child exited normally: its halves' drops left the services, so this side sees the link
    // abandoned, and the frames in flight are still there.
    assert_eq!(up.publishers(), 0);
    assert!(rx.is_abandoned());
    let drained = rx.drain();
    let child_tx = TxStats {
        name: "child->parent",
        kind: LinkKind::Iceoryx2,
        capacity: CAP,
        sent: c_sent,
        full_events: 0,
        disconnected_events: 0,
    };
    let r = LinkReport::new(&child_tx, rx.stats());
    assert_eq!(tx_stats.sent, N);
    assert_eq!((c_received, c_drained), (N - KEEP, KEEP));
    assert_eq!(tx_stats.sent, c_received + c_drained);
    assert_eq!((c_lost, c_dup), (0, 0));
    assert_eq!(c_sent, N);
    assert_eq!((r.received, drained), (N - KEEP, KEEP));
    assert_eq!(c_sent, r.received + drained);
    assert_eq!((r.lost, r.duplicated, r.reordered), (0, 0, 0));
    assert_eq!(r.kind, LinkKind::Iceoryx2);
    assert_eq!(ProcessLinkKind::Iceoryx2.link_kind(), r.kind);
}

/// Every file of run `id`: under its directory, and its objects in /dev/shm.
fn files_of(id: &str) -> Vec<PathBuf> {
    let mut v = vec![];
    fn walk(p: &Path, v: &mut Vec<PathBuf>) {
        if let Ok(d) = std::fs::read_dir(p) {
            for e in d.flatten() {
                walk(&e.path(), v);
            }
        }
        if p.exists() {
            v.push(p.to_path_buf());
        }
    }
    walk(&iceoryx2_base_dir().join(id), &mut v);
    if let Ok(d) = std::fs::read_dir("/dev/shm") {
        for e in d.flatten() {
            if e.file_name()
                .to_string_lossy()
                .starts_with(&format!("dl{id}_"))
            {
                v.push(e.path());
            }
        }
    }
    v.sort();
    v
}

#[test]
fn a_child_killed_mid_run_is_declared_by_the_dead_node_cleanup_and_the_run_leaves_nothing() {
    const CAP: usize = 16;
    let run = Iceoryx2Run::new().unwrap();
    let id = run.id().to_string();
    {
        let up = Iceoryx2Link::<Wide>::create(&run, "up", CAP).unwrap();
        let down = Iceoryx2Link::<Wide>::create(&run, "down", CAP).unwrap();
        let mut rx = up.rx("child->parent").unwrap();
        let mut tx = down.tx("parent->child").unwrap();
        let mut cmd = child("stream");
        cmd.env("RUN", &id).env("CAP", CAP.to_string());
        let mut proc = cmd.spawn().unwrap();
        let mut lines = BufReader::new(proc.stdout.take().unwrap()).lines();
        cross::wait_for(&mut lines, "READY");
        let expected = cross::take_in_order(&mut rx, 20_000, || {
            let _ = tx.send_payload(Wide::for_seq(0), 0, 0);
        });
        proc.kill().unwrap(); // SIGKILL
        let status = proc.wait().unwrap();
        assert_eq!(status.signal(), Some(libc::SIGKILL));

        // A killed process runs no Drop: its ports stay in the services, nothing looks abandoned.
        assert_eq!((up.publishers(), down.subscribers()), (1, 1));
        assert!(!rx.is_abandoned());
        assert!(!tx.is_abandoned());
        // Usable: sends toward the dead child fill its queue and are refused as Full.
        let refused = loop {
            if let Err(e) = tx.send_payload(Wide::for_seq(1), 1, 1) {
                break e;
            }
        };
        assert!(matches!(refused, SendError::Full(_)), "{refused:?}");
        // Declared: iceoryx2 sees the dead node (its monitor lock is free) and removes its ports.
        // Two: each half is a node of its own.
        assert_eq!(run.clean_up_dead_processes().unwrap(), 2);
        assert_eq!((up.publishers(), down.subscribers()), (0, 0));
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
        assert!(!files_of(&id).is_empty(), "the run's files, while it lives");
    }
    drop(run);
    assert_eq!(files_of(&id), Vec::<PathBuf>::new(), "left behind");
}

#[test]
fn a_killed_run_is_found_and_removed_and_a_live_one_is_left_alone() {
    let mut cmd = child("own-run");
    cmd.env("CAP", "4");
    let mut proc = cmd.spawn().unwrap();
    let mut lines = BufReader::new(proc.stdout.take().unwrap()).lines();
    let id = cross::wait_for(&mut lines, "RUN ");
    assert!(id.starts_with(&format!("{}x", proc.id())), "{id}");
    cross::wait_for(&mut lines, "READY");
    let live = files_of(&id);
    assert!(
        live.iter().any(|p| p.starts_with("/dev/shm")),
        "the run's shared memory: {live:?}"
    );
    // Alive: not touched.
    let removed = remove_dead_runs().unwrap();
    assert!(
        !removed.iter().any(|p| p.to_string_lossy().contains(&id)),
        "{removed:?}"
    );
    assert_eq!(files_of(&id), live);
    proc.kill().unwrap();
    proc.wait().unwrap();
    // Dead: what it left is there, then found, removed, and named. (Another process's
    // `remove_dead_runs` may take it first, e.g. a test of a second checkout on this machine: then there is
    // nothing to name, and nothing must be left all the same.)
    let before = files_of(&id);
    assert!(
        before == live || before.is_empty(),
        "a SIGKILL removes nothing"
    );
    let removed = remove_dead_runs().unwrap();
    if !before.is_empty() {
        let dir = iceoryx2_base_dir().join(&id);
        assert!(removed.contains(&dir), "{removed:?}");
        assert!(
            removed
                .iter()
                .any(|p| p.starts_with("/dev/shm") && p.to_string_lossy().contains(&id)),
            "{removed:?}"
        );
    }
    assert_eq!(files_of(&id), Vec::<PathBuf>::new(), "left behind");
}

#[test]
fn the_service_refuses_a_wrong_type_capacity_or_second_publisher() {
    let run = Iceoryx2Run::new().unwrap();
    let link = Iceoryx2Link::<u64>::create(&run, "checks", 4).unwrap();
    let step = |e: Iceoryx2Error| match e {
        Iceoryx2Error::Iceoryx2 { step, reason, .. } => (step, reason),
        other => panic!("{other}"),
    };
    // Same size, another type: iceoryx2 compares the type's name.
    let e = iceoryx2_rx::<i64>(&run, "checks", 4, "x").err().unwrap();
    assert_eq!(step(e).0, "open service");
    let e = iceoryx2_rx::<[u64; 2]>(&run, "checks", 4, "x")
        .err()
        .unwrap();
    assert_eq!(step(e).0, "open service");
    // A larger queue than the service has.
    let e = iceoryx2_rx::<u64>(&run, "checks", 5, "x").err().unwrap();
    assert_eq!(step(e).0, "open service");
    // No such service.
    let e = iceoryx2_tx::<u64>(&run, "nope", 4, "x").err().unwrap();
    assert!(e.to_string().contains("open service"), "{e}");
    // One publisher, one subscriber.
    let _tx = link.tx("x").unwrap();
    let e = link.tx("x").err().unwrap();
    assert_eq!(step(e).0, "publisher");
    let _rx = link.rx("x").unwrap();
    let e = link.rx("x").err().unwrap();
    assert_eq!(step(e).0, "subscriber");
    // Capacity bounds, and a malformed run id.
    assert!(matches!(
        Iceoryx2Link::<u64>::create(&run, "zero", 0),
        Err(Iceoryx2Error::Capacity { capacity: 0, .. })
    ));
    let e = Iceoryx2Run::join("12345").err().unwrap();
    assert!(e.to_string().contains("\"12345\""), "{e}");
}
