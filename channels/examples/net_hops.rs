//! Hop latency of the UDP link across a veth pair between two network namespaces, at each setting of
//! the delay stage, beside an rtrb hop, a memfd hop and a UDP hop on loopback between the same two
//! cores, in shuffled rounds (the method of `hops.rs`, docs/links.md "What it costs").
//!
//! ```text
//! cargo build --release -p deltaloop-channels --example net_hops
//! sudo ./target/release/examples/net_hops [--rounds 20] [--trips 20000] [--delayed-trips 1000] [--delay-us 0,50,200] [--seed 1]
//! ```
//!
//! Root only (it makes two network namespaces, `deltaloop-<pid>-hops-a` and `-b`, joined by a veth pair
//! with 198.51.100.1/24 and .2/24 inside them only, and removes them at the end; if it is killed first,
//! the next `deltaloop::network::netns::NetnsPair::create` removes them, since their name carries the
//! pid). The measuring process runs in `a` (this binary again, `--measure`), pinned to core 0; every
//! echo is pinned to core 1 and sleeps 1 ms between looks once idle for 2 ms:
//!
//! * `thread rtrb`, `thread memfd`: an echo thread over deltaloop's `Tx`/`Rx` of that kind (capacity
//!   64, `Frame<u64>`; the memfd ring costs the same between threads as between processes, hops.rs);
//! * `udp loopback`: an echo thread in `a` over two UDP links on 127.0.0.1;
//! * `udp veth D us`: an echo process in `b` (`--echo`) over two UDP links across the veth, with the
//!   delay stage holding each frame D us on *both* receivers (one way, per direction); D = 0 runs
//!   without the stage.
//!
//! A hop is half a round trip timed with `CLOCK_MONOTONIC` (both namespaces share the clock), the
//! clock reading included; the one-way delay b -> a is measured exactly on the same clock (the
//! receiver's `record` of the echo's send instant), and the echo returns the instant it received each
//! frame, so each round trip gives NTP's four instants: the clock offset estimated from them
//! (`deltaloop_channels::offset`, the least-delay round trip of the run) is checked against the true
//! offset, 0, and a last configuration delays one direction only (`--asym-us`, a -> b) to show the
//! estimate's error of half the asymmetry. Per round: each configuration's hop p50 and p99,
//! and ratios within the round; over rounds, the median and its distribution-free 95 % interval.

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::process::{Command, Stdio};
use std::time::Duration;

use deltaloop_channels::netdelay::NetDelay;
use deltaloop_channels::offset::{estimate_offset, OffsetEstimate, RoundTrip};
use deltaloop_channels::{link, udp_rx, udp_rx_delayed, udp_tx, LinkKind, Rx, Tx};
use hdrhistogram::Histogram;

const A: Ipv4Addr = Ipv4Addr::new(198, 51, 100, 1);
const B: Ipv4Addr = Ipv4Addr::new(198, 51, 100, 2);
const PORT_A: u16 = 47_100;
const PORT_B: u16 = 47_200;
const NONCE: u64 = 0x4E45_5448_4F50_5301;
const STOP: u64 = u64::MAX;
/// The payload: the trip's number, and the instant the echo received it (ns; 0 from the measurer).
type P = [u64; 2];
const CAPACITY: usize = 64;
/// A round trip that took longer than this is counted lost and the trip is sent again, ns.
const LOST_AFTER_NS: u64 = 100_000_000;

fn mono_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn clock() -> deltaloop_channels::NetClock {
    Box::new(mono_ns)
}

fn pin(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

fn ip(args: &[&str]) {
    let s = Command::new("ip").args(args).status().expect("run ip");
    assert!(s.success(), "ip {} failed", args.join(" "));
}

/// Echoes every frame back until the payload STOP; sleeps 1 ms between looks once idle for 2 ms.
fn echo(mut rx: Rx<P>, mut tx: Tx<P>) -> (u64, u64) {
    let mut last = mono_ns();
    loop {
        match rx.try_recv() {
            Some(f) => {
                let now = mono_ns();
                rx.record(&f, now);
                last = now;
                if f.payload[0] == STOP {
                    let r = rx.stats();
                    return (r.hop_ns.value_at_quantile(0.5), r.recorded);
                }
                while tx
                    .send_payload([f.payload[0], now], f.sample_ns, mono_ns())
                    .is_err()
                {
                    std::hint::spin_loop();
                }
            }
            None => {
                if mono_ns() - last > 2_000_000 {
                    std::thread::sleep(Duration::from_millis(1));
                } else {
                    std::hint::spin_loop();
                }
            }
        }
    }
}

/// What one configuration's run of a round gave.
struct Trips {
    hop: Histogram<u64>,
    one_way_ns: u64,
    lost: u64,
    /// The clock offset estimated from the round trips (echo's minus measurer's: truly 0 here).
    offset: Option<OffsetEstimate>,
    /// The one-way delay a -> b measured on the shared clock (t1 - t0), median, ns.
    forward_ns: u64,
}

/// Times `trips` round trips after `warmup`, keeping each one's four instants in `rts`.
fn trips(
    tx: &mut Tx<P>,
    rx: &mut Rx<P>,
    warmup: u64,
    trips: u64,
    rts: &mut Vec<RoundTrip>,
) -> Trips {
    let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
    let mut fwd = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
    let mut lost = 0;
    rts.clear();
    for t in 0..warmup + trips {
        if t == warmup {
            rx.reset_stats();
        }
        let dt = loop {
            let t0 = mono_ns();
            while tx.send_payload([t, 0], t0, t0).is_err() {
                std::hint::spin_loop();
            }
            let got = loop {
                match rx.try_recv() {
                    Some(f) if f.payload[0] == t => {
                        let now = mono_ns();
                        rx.record(&f, now);
                        if t >= warmup && f.payload[1] != 0 {
                            rts.push(RoundTrip {
                                t0_ns: t0,
                                t1_ns: f.payload[1],
                                t2_ns: f.sent_ns,
                                t3_ns: now,
                            });
                            fwd.saturating_record(f.payload[1].saturating_sub(t0));
                        }
                        break Some(now - t0);
                    }
                    Some(_) => {}
                    None if mono_ns() - t0 > LOST_AFTER_NS => break None,
                    None => std::hint::spin_loop(),
                }
            };
            match got {
                Some(dt) => break dt,
                None => lost += 1,
            }
        };
        if t >= warmup {
            h.saturating_record(dt / 2);
        }
    }
    Trips {
        hop: h,
        one_way_ns: rx.stats().hop_ns.value_at_quantile(0.5),
        lost,
        offset: estimate_offset(rts).ok(),
        forward_ns: fwd.value_at_quantile(0.5),
    }
}

fn bind(addr: Ipv4Addr, port: u16) -> UdpSocket {
    UdpSocket::bind(SocketAddrV4::new(addr, port)).expect("bind")
}

fn delayed_rx(sock: UdpSocket, delay_us: u64, seed: u64) -> Rx<P> {
    if delay_us == 0 {
        return udp_rx::<P>(sock, NONCE, CAPACITY, "udp").unwrap();
    }
    let d = NetDelay {
        delay_ns: delay_us * 1_000,
        jitter_ns: 0,
        loss: 0.0,
        seed,
        capacity: 4 * CAPACITY,
    };
    udp_rx_delayed::<P>(sock, NONCE, CAPACITY, "udp", d, clock()).unwrap()
}

/// The echo process in namespace b: `--echo INDEX DELAY_US`.
fn echo_main(i: u16, delay_us: u64) {
    pin(1);
    let rx = delayed_rx(bind(B, PORT_B + i), delay_us, 2 + u64::from(i));
    let peer = SocketAddr::V4(SocketAddrV4::new(A, PORT_A + i));
    let tx = udp_tx::<P>(bind(B, 0), peer, NONCE, CAPACITY, "udp").unwrap();
    println!("ready");
    let (p50, n) = echo(rx, tx);
    eprintln!("echo {i} (delay {delay_us} us): one-way a -> b p50 {p50} ns over {n} frames");
}

fn stat(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let med = if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    };
    let cdf = |k: usize| -> f64 {
        let mut term = 0.5f64.powi(n as i32);
        let mut sum = term;
        for i in 0..k {
            term *= (n - i) as f64 / (i + 1) as f64;
            sum += term;
        }
        sum
    };
    let mut k = 1;
    while 2 * (k + 1) <= n + 1 && 1.0 - 2.0 * cdf(k) >= 0.95 {
        k += 1;
    }
    (med, s[k - 1], s[n - k])
}

fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

struct Opts {
    rounds: usize,
    trips: u64,
    delayed_trips: u64,
    delays_us: Vec<u64>,
    asym_us: u64,
    seed: u64,
}

fn parse(args: &[String]) -> Opts {
    let mut o = Opts {
        rounds: 20,
        trips: 20_000,
        delayed_trips: 1_000,
        delays_us: vec![0, 50, 200],
        asym_us: 100,
        seed: 1,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let v = it.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--rounds" => o.rounds = v.parse().expect("--rounds"),
            "--trips" => o.trips = v.parse().expect("--trips"),
            "--delayed-trips" => o.delayed_trips = v.parse().expect("--delayed-trips"),
            "--seed" => o.seed = v.parse().expect("--seed"),
            "--asym-us" => o.asym_us = v.parse().expect("--asym-us"),
            "--delay-us" => {
                o.delays_us = v
                    .split(',')
                    .map(|d| d.trim().parse().expect("--delay-us"))
                    .collect()
            }
            _ => panic!("unknown option {a}"),
        }
    }
    assert!(o.rounds >= 1 && o.trips >= 1 && o.delayed_trips >= 1);
    o
}

struct Config {
    name: String,
    tx: Tx<P>,
    rx: Rx<P>,
    delayed: bool,
}

fn measure_main(args: &[String], exe: &str, ns_b: &str) {
    let o = parse(args);
    assert!(pin(0), "cannot pin to core 0");
    let mut configs = Vec::new();
    let mut threads = Vec::new();
    for kind in [LinkKind::Rtrb, LinkKind::Memfd] {
        let (tx, erx) = link::<P>(kind, CAPACITY, "to echo");
        let (etx, rx) = link::<P>(kind, CAPACITY, "from echo");
        threads.push(std::thread::spawn(move || {
            pin(1);
            echo(erx, etx)
        }));
        configs.push(Config {
            name: format!("thread {kind}"),
            tx,
            rx,
            delayed: false,
        });
    }
    {
        let (ra, rb) = (bind(Ipv4Addr::LOCALHOST, 0), bind(Ipv4Addr::LOCALHOST, 0));
        let (aa, ab) = (ra.local_addr().unwrap(), rb.local_addr().unwrap());
        let rx = udp_rx::<P>(ra, NONCE, CAPACITY, "udp").unwrap();
        let erx = udp_rx::<P>(rb, NONCE, CAPACITY, "udp").unwrap();
        let tx = udp_tx::<P>(bind(Ipv4Addr::LOCALHOST, 0), ab, NONCE, CAPACITY, "udp").unwrap();
        let etx = udp_tx::<P>(bind(Ipv4Addr::LOCALHOST, 0), aa, NONCE, CAPACITY, "udp").unwrap();
        threads.push(std::thread::spawn(move || {
            pin(1);
            echo(erx, etx)
        }));
        configs.push(Config {
            name: "udp loopback".into(),
            tx,
            rx,
            delayed: false,
        });
    }
    let mut children = Vec::new();
    // Each setting delays both directions by d; the last delays a -> b only (the echo's receiver), by
    // --asym-us: the offset estimate's error is then half the asymmetry.
    let mut settings: Vec<(u64, u64)> = o.delays_us.iter().map(|&d| (d, d)).collect();
    settings.push((o.asym_us, 0));
    for (i, &(d, back)) in settings.iter().enumerate() {
        let i = i as u16;
        let rx = delayed_rx(bind(A, PORT_A + i), back, 100 + u64::from(i));
        let mut child = Command::new("ip")
            .args([
                "netns",
                "exec",
                ns_b,
                exe,
                "--echo",
                &i.to_string(),
                &d.to_string(),
            ])
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawn the echo");
        let mut line = String::new();
        std::io::BufRead::read_line(
            &mut std::io::BufReader::new(child.stdout.as_mut().unwrap()),
            &mut line,
        )
        .unwrap();
        assert_eq!(line.trim(), "ready");
        let peer = SocketAddr::V4(SocketAddrV4::new(B, PORT_B + i));
        let tx = udp_tx::<P>(bind(A, 0), peer, NONCE, CAPACITY, "udp").unwrap();
        children.push(child);
        configs.push(Config {
            name: if back == d {
                format!("udp veth {d} us")
            } else {
                format!("udp veth {d} us a->b, {back} us b->a")
            },
            tx,
            rx,
            delayed: d > 0 || back > 0,
        });
    }
    let n = configs.len();
    let mut p50 = vec![Vec::new(); n];
    let mut p99 = vec![Vec::new(); n];
    let mut one_way = vec![Vec::new(); n];
    let mut lost = vec![0u64; n];
    let mut offset = vec![Vec::new(); n];
    let mut uncertainty = vec![Vec::new(); n];
    let mut forward = vec![Vec::new(); n];
    let mut within = vec![0usize; n];
    let mut rts = Vec::with_capacity(o.trips.max(o.delayed_trips) as usize);
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = o.seed;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average at start: {}", load.trim());
    for _ in 0..o.rounds {
        for k in (1..n).rev() {
            order.swap(k, (splitmix(&mut rng) % (k as u64 + 1)) as usize);
        }
        for &c in &order {
            let cfg = &mut configs[c];
            let (t, w) = if cfg.delayed {
                (o.delayed_trips, 200)
            } else {
                (o.trips, 2_000)
            };
            let r = trips(&mut cfg.tx, &mut cfg.rx, w, t, &mut rts);
            p50[c].push(r.hop.value_at_quantile(0.5) as f64);
            p99[c].push(r.hop.value_at_quantile(0.99) as f64);
            one_way[c].push(r.one_way_ns as f64);
            lost[c] += r.lost;
            if let Some(e) = r.offset {
                offset[c].push(e.offset_ns as f64);
                uncertainty[c].push(e.uncertainty_ns as f64);
                forward[c].push(r.forward_ns as f64);
                // The true offset is 0: both namespaces read one clock.
                within[c] += usize::from(e.offset_ns.unsigned_abs() <= e.uncertainty_ns);
            }
        }
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load average at end: {}", load.trim());
    println!(
        "{} rounds; hop = half a round trip (ns), median [95 % interval] over rounds",
        o.rounds
    );
    println!("| configuration | hop p50 (ns) | hop p99 (ns) | one-way b->a p50 (ns) | lost |");
    println!("|---|---|---|---|---|");
    let f = |v: &[f64]| {
        let (m, lo, hi) = stat(v);
        format!("{m:.0} [{lo:.0}, {hi:.0}]")
    };
    for c in 0..n {
        let ow = if c < 2 {
            "-".to_string()
        } else {
            f(&one_way[c])
        };
        println!(
            "| {} | {} | {} | {} | {} |",
            configs[c].name,
            f(&p50[c]),
            f(&p99[c]),
            ow,
            lost[c]
        );
    }
    println!(
        "| configuration | one-way a->b p50, measured (ns) | offset estimate (ns) | its uncertainty (ns) | rounds with the true 0 inside |"
    );
    println!("|---|---|---|---|---|");
    for c in 0..n {
        println!(
            "| {} | {} | {} | {} | {} of {} |",
            configs[c].name,
            f(&forward[c]),
            f(&offset[c]),
            f(&uncertainty[c]),
            within[c],
            offset[c].len()
        );
    }
    let ratio = |a: usize, b: usize, v: &[Vec<f64>]| {
        let r: Vec<f64> = v[a].iter().zip(&v[b]).map(|(x, y)| x / y).collect();
        let (m, lo, hi) = stat(&r);
        format!("{m:.3} [{lo:.3}, {hi:.3}]")
    };
    println!("| ratio within rounds | p50 | p99 |");
    println!("|---|---|---|");
    for (a, b) in [(2, 0), (3, 0), (3, 1), (3, 2)] {
        if a < n {
            println!(
                "| {} / {} | {} | {} |",
                configs[a].name,
                configs[b].name,
                ratio(a, b, &p50),
                ratio(a, b, &p99)
            );
        }
    }
    for cfg in &mut configs {
        let _ = cfg.tx.send_payload([STOP, 0], 0, mono_ns());
    }
    for t in threads {
        let _ = t.join();
    }
    for mut c in children {
        let _ = c.wait();
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let exe = std::env::current_exe().unwrap();
    let exe = exe.to_str().unwrap();
    match args.get(1).map(String::as_str) {
        Some("--echo") => {
            return echo_main(args[2].parse().unwrap(), args[3].parse().unwrap());
        }
        Some("--measure") => return measure_main(&args[3..], exe, &args[2]),
        _ => {}
    }
    // SAFETY: `geteuid` takes nothing and cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("net_hops makes network namespaces: run it as root");
        std::process::exit(2);
    }
    let id = format!("deltaloop-{}-hops", std::process::id());
    let (na, nb) = (format!("{id}-a"), format!("{id}-b"));
    ip(&["netns", "add", &na]);
    ip(&["netns", "add", &nb]);
    ip(&[
        "-n", &na, "link", "add", "dl0", "type", "veth", "peer", "name", "dl0", "netns", &nb,
    ]);
    for (ns, addr) in [(&na, A), (&nb, B)] {
        ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", "dl0"]);
        ip(&["-n", ns, "link", "set", "dl0", "up"]);
        ip(&["-n", ns, "link", "set", "lo", "up"]);
    }
    let status = Command::new("ip")
        .args(["netns", "exec", &na, exe, "--measure", &nb])
        .args(&args[1..])
        .status();
    ip(&["netns", "del", &na]);
    ip(&["netns", "del", &nb]);
    std::process::exit(match status {
        Ok(s) => s.code().unwrap_or(1),
        Err(_) => 1,
    });
}
