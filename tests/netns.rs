//! Two network namespaces joined by a veth pair (`deltaloop::network::netns`): a UDP link of
//! `deltaloop-channels` carries frames from a child process in one namespace to a child in the other,
//! the namespaces are gone after the guard drops, and a dead run's are removed at the next start.
//!
//! Needs root and iproute2 (CI runs as root and `.ci/run` installs iproute2). Elsewhere each test
//! prints why it skips and passes: it checks only that the refusal is the clear error and that
//! nothing was made.

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, SocketAddrV4, UdpSocket};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use deltaloop::network::netns::{self, End, NetnsError, NetnsPair, NETNS_PREFIX};
use deltaloop_channels::{udp_rx, udp_tx};

const ROLE: &str = "DELTALOOP_NETNS_CHILD";
const PORT: u16 = 47_000;
const NONCE: u64 = 0xD17A_0026;
const FRAMES: u64 = 2_000;

/// One test at a time: every `NetnsPair::create` removes the dead runs' namespaces, which would take
/// the stale one of `a_dead_runs_namespaces_...` before that test's own call could name it.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The pair, or `None` after printing why this machine cannot make one (not root, no `ip`).
fn pair_or_skip(test: &str) -> Option<NetnsPair> {
    match NetnsPair::create() {
        Ok(p) => Some(p),
        Err(e @ (NetnsError::NotRoot { .. } | NetnsError::NoIp { .. })) => {
            eprintln!("{test}: skipped: {e}");
            let made = netns::list().unwrap_or_default();
            let mine = format!("{NETNS_PREFIX}{}-", std::process::id());
            assert!(made.iter().all(|n| !n.starts_with(&mine)), "nothing made");
            None
        }
        Err(e) => panic!("{test}: {e}"),
    }
}

fn child(pair: &NetnsPair, end: End, role: &str) -> Command {
    let mut c = pair.command(end, std::env::current_exe().unwrap());
    c.args(["child_entry", "--exact", "--nocapture", "--test-threads=1"])
        .env(ROLE, role)
        .stdin(Stdio::null())
        .stdout(Stdio::piped());
    c
}

/// The children's side: `rx` binds B's address and counts frames; `tx` sends from A to B.
#[test]
fn child_entry() {
    let Ok(role) = std::env::var(ROLE) else {
        return;
    };
    let b = SocketAddr::V4(SocketAddrV4::new(netns::ADDR_B, PORT));
    match role.as_str() {
        "rx" => {
            let sock = UdpSocket::bind(b).unwrap();
            let mut rx = udp_rx::<[f64; 3]>(sock, NONCE, 256, "a->b").unwrap();
            println!("ready");
            let t = Instant::now();
            let mut got = 0u64;
            let mut bad = 0u64;
            while got < FRAMES && t.elapsed() < Duration::from_secs(20) {
                match rx.try_recv() {
                    Some(f) => {
                        if f.payload != [f.seq as f64, 1.0, 2.0] {
                            bad += 1;
                        }
                        got += 1;
                    }
                    None => std::thread::sleep(Duration::from_micros(50)),
                }
            }
            let u = rx.udp_stats().unwrap();
            println!(
                "got {got} bad {bad} gaps {} foreign {} malformed {}",
                u.seq.gaps, u.foreign, u.malformed
            );
        }
        "tx" => {
            let sock = UdpSocket::bind(SocketAddrV4::new(netns::ADDR_A, 0)).unwrap();
            let mut tx = udp_tx::<[f64; 3]>(sock, b, NONCE, 256, "a->b").unwrap();
            for i in 0..FRAMES {
                // Paced, so that nothing is dropped on the way: this checks the path, not the load.
                while tx.send_payload([i as f64, 1.0, 2.0], i, i).is_err() {
                    std::thread::sleep(Duration::from_micros(100));
                }
                std::thread::sleep(Duration::from_micros(20));
            }
            println!("sent {}", tx.stats().sent);
        }
        "full" => {
            // 198.51.100.3 is on the veth's subnet and nobody has it: each datagram waits in the
            // neighbour's queue for an ARP answer that never comes, holding its share of the
            // smallest send buffer, until the kernel refuses the next with EAGAIN.
            let sock = UdpSocket::bind(SocketAddrV4::new(netns::ADDR_A, 0)).unwrap();
            let one: libc::c_int = 1;
            // SAFETY: the fd is the open socket `sock` owns; the value is a c_int of the size given.
            let r = unsafe {
                libc::setsockopt(
                    std::os::fd::AsRawFd::as_raw_fd(&sock),
                    libc::SOL_SOCKET,
                    libc::SO_SNDBUF,
                    (&one as *const libc::c_int).cast(),
                    std::mem::size_of::<libc::c_int>() as libc::socklen_t,
                )
            };
            assert_eq!(r, 0);
            let nobody = SocketAddr::V4(SocketAddrV4::new(
                std::net::Ipv4Addr::new(198, 51, 100, 3),
                PORT,
            ));
            let mut tx = udp_tx::<[f64; 3]>(sock, nobody, NONCE, 4, "a->nobody").unwrap();
            for i in 0..1_000u64 {
                match tx.send_payload([0.0; 3], i, i) {
                    Ok(_) => {}
                    Err(deltaloop_channels::SendError::Full(f)) => {
                        let u = tx.udp_stats().unwrap();
                        println!(
                            "full at seq {} after {} sent: would_block {} full_events {}",
                            f.seq,
                            tx.stats().sent,
                            u.would_block,
                            tx.stats().full_events
                        );
                        return;
                    }
                    Err(e) => panic!("{e}"),
                }
            }
            println!("never full");
        }
        other => panic!("unknown role {other}"),
    }
}

#[test]
fn a_udp_link_crosses_the_veth_and_the_namespaces_go_with_the_guard() {
    let _serial = one_at_a_time();
    let host_addrs = || {
        Command::new("ip")
            .args(["-o", "addr"])
            .output()
            .unwrap()
            .stdout
    };
    let before = host_addrs();
    let Some(pair) = pair_or_skip("a_udp_link_crosses_the_veth") else {
        return;
    };
    // Only inside: this process's own network is as it was.
    assert_eq!(
        host_addrs(),
        before,
        "an address outside the namespaces changed"
    );
    let names = [pair.name(End::A).to_string(), pair.name(End::B).to_string()];
    let listed = netns::list().unwrap();
    assert!(names.iter().all(|n| listed.contains(n)), "{listed:?}");
    let mut rx = child(&pair, End::B, "rx").spawn().unwrap();
    // The receiver binds before it says ready (the test harness prints its own lines first).
    let mut out = BufReader::new(rx.stdout.take().unwrap());
    let mut line = String::new();
    // (The harness's "test child_entry ... " comes first on the line.)
    while !line.trim_end().ends_with("ready") {
        line.clear();
        assert!(
            out.read_line(&mut line).unwrap() > 0,
            "the receiver ended before it was ready"
        );
    }
    let tx = child(&pair, End::A, "tx").output().unwrap();
    assert!(tx.status.success(), "{tx:?}");
    assert!(String::from_utf8_lossy(&tx.stdout).contains(&format!("sent {FRAMES}")));
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut out, &mut rest).unwrap();
    assert!(rx.wait().unwrap().success());
    assert!(
        rest.contains(&format!("got {FRAMES} bad 0 gaps 0 foreign 0 malformed 0")),
        "{rest}"
    );

    drop(pair);
    let listed = netns::list().unwrap();
    assert!(names.iter().all(|n| !listed.contains(n)), "{listed:?}");
}

#[test]
fn a_sender_whose_send_buffer_is_full_is_refused_as_full() {
    let _serial = one_at_a_time();
    let Some(pair) = pair_or_skip("a_sender_whose_send_buffer_is_full") else {
        return;
    };
    let out = child(&pair, End::A, "full").output().unwrap();
    assert!(out.status.success(), "{out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find_map(|l| l.find("full at").map(|i| &l[i..]))
        .unwrap_or_else(|| panic!("{text}"));
    // The frame handed back is the one after those sent; one refusal, counted on both counters.
    let sent: u64 = line
        .split(" after ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(sent >= 1, "{line}");
    assert!(line.starts_with(&format!("full at seq {sent} ")), "{line}");
    assert!(line.ends_with("would_block 1 full_events 1"), "{line}");
}

#[test]
fn a_dead_runs_namespaces_are_removed_at_the_next_start() {
    let _serial = one_at_a_time();
    let Some(first) = pair_or_skip("a_dead_runs_namespaces") else {
        return;
    };
    drop(first);
    // A pid that is no process: a child that has been waited for.
    let mut c = Command::new("true").spawn().unwrap();
    let dead = c.id();
    c.wait().unwrap();
    let stale = format!("{NETNS_PREFIX}{dead}-0-a");
    let status = Command::new("ip")
        .args(["netns", "add", &stale])
        .status()
        .unwrap();
    assert!(status.success());
    // A name of the prefix whose pid lives (this process) is left alone, whatever made it.
    let live = format!("{NETNS_PREFIX}{}-999-a", std::process::id());
    assert!(Command::new("ip")
        .args(["netns", "add", &live])
        .status()
        .unwrap()
        .success());

    let pair = NetnsPair::create().unwrap();
    assert!(
        pair.removed_stale().contains(&stale),
        "{:?}",
        pair.removed_stale()
    );
    assert!(!pair.removed_stale().contains(&live));
    let listed = netns::list().unwrap();
    assert!(!listed.contains(&stale) && listed.contains(&live));
    drop(pair);
    assert!(Command::new("ip")
        .args(["netns", "del", &live])
        .status()
        .unwrap()
        .success());
}
