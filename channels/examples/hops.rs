//! Hop latency of the two process links (memfd and iceoryx2) against an rtrb link between the same two
//! cores, side by side, in alternating rounds: between two threads and between two processes, with the
//! cache-line ping-pong (the floor) beside each.
//!
//! ```text
//! cargo run --release -p deltaloop-channels --example hops --features iceoryx2 -- [--rounds 20] [--trips 50000] [--seed 1]
//! ```
//!
//! Without `--features iceoryx2` (the cargo feature is off by default) the two iceoryx2 configurations
//! and their ratios are left out and the other five run as they do with it.
//!
//! Seven configurations, each a persistent echo pinned to the second core while this process's main
//! thread, pinned to the first, sends a `Frame<u64>` and waits for it to come back:
//!
//! * `thread rtrb`, `thread memfd`, `thread iceoryx2`: an echo thread over deltaloop's `Tx`/`Rx` of each
//!   kind (capacity 64);
//! * `process memfd`, `process iceoryx2`: the same echo code in a child process (this binary run again
//!   with `--child`) over two `MemfdLink`s it inherited, and over two `Iceoryx2Link`s of the parent's run
//!   it opened by name;
//! * `thread pingpong`, `process pingpong`: one 8-byte cell bounced between the two cores (A writes odd,
//!   B answers even), in process memory between threads, and in a memfd mapping shared with the child
//!   between processes: the floor under any link between those cores.
//!
//! A round runs every configuration once, in an order shuffled per round (seeded); each configuration
//! times `--trips` single round trips (after 2 000 of warm-up) with `Instant`, and a hop is half a round
//! trip, clock reading included (the clock pair's own cost is printed). Per round: the hop p50 and p99 of
//! each configuration, and the ratios of each process link to rtrb within the round. Over rounds: the median and its
//! distribution-free 95 % interval from order statistics (as `deltaloop bench` does; docs/benchmarks.md).

use std::os::fd::{AsFd, AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::process::{Command, Stdio};
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

#[cfg(feature = "iceoryx2")]
use deltaloop_channels::{iceoryx2_rx, iceoryx2_tx, Iceoryx2Link, Iceoryx2Run};
use deltaloop_channels::{link, memfd_rx, memfd_tx, LinkKind, MemfdLink, Rx, Tx};
use hdrhistogram::Histogram;

const IDLE: u64 = 0;
const RING0: u64 = 1; // ring i is mode RING0 + i
const PING: u64 = 100;
const EXIT: u64 = 200;
const WARMUP: u64 = 2_000;
const CAPACITY: usize = 64;
/// Whether this build has the iceoryx2 link (the cargo feature `iceoryx2`): configurations 5 and 6.
const IOX: bool = cfg!(feature = "iceoryx2");

/// The control word and the ping-pong cell, each on its own 128-byte line.
#[repr(C, align(128))]
struct Line(AtomicU64);
#[repr(C)]
struct Cells {
    ctrl: Line,
    cell: Line,
}

/// The echo: serves whatever mode the control word names until it names another.
fn serve(cells: &Cells, rings: &mut [(Rx<u64>, Tx<u64>)]) {
    loop {
        let mode = cells.ctrl.0.load(Ordering::Acquire);
        match mode {
            EXIT => return,
            PING => loop {
                let v = cells.cell.0.load(Ordering::Acquire);
                if v % 2 == 1 {
                    cells.cell.0.store(v + 1, Ordering::Release);
                } else if cells.ctrl.0.load(Ordering::Relaxed) != PING {
                    break;
                } else {
                    std::hint::spin_loop();
                }
            },
            m if (RING0..RING0 + rings.len() as u64).contains(&m) => {
                let (rx, tx) = &mut rings[(m - RING0) as usize];
                loop {
                    if let Some(f) = rx.try_recv() {
                        // One frame in flight in a ring of 64: never refused.
                        let _ = tx.try_send(f);
                    } else if cells.ctrl.0.load(Ordering::Relaxed) != m {
                        break;
                    } else {
                        std::hint::spin_loop();
                    }
                }
            }
            _ => std::thread::sleep(Duration::from_millis(1)),
        }
    }
}

fn pin(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

fn hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).unwrap()
}

/// Times `trips` round trips over ring `i` of the server behind `cells`: the hop histogram (ns).
fn ring_trips(
    cells: &Cells,
    i: usize,
    tx: &mut Tx<u64>,
    rx: &mut Rx<u64>,
    trips: u64,
) -> Histogram<u64> {
    let mode = RING0 + i as u64;
    cells.ctrl.0.store(mode, Ordering::Release);
    let mut h = hist();
    for t in 0..WARMUP + trips {
        let t0 = Instant::now();
        tx.send_payload(t, 0, 0).expect("echo ring refused a frame");
        let f = loop {
            if let Some(f) = rx.try_recv() {
                break f;
            }
            std::hint::spin_loop();
        };
        let dt = t0.elapsed().as_nanos() as u64;
        assert_eq!(f.payload, t, "echo out of order");
        if t >= WARMUP {
            h.saturating_record(dt / 2);
        }
    }
    cells.ctrl.0.store(IDLE, Ordering::Release);
    h
}

/// Times `trips` bounces of the cell of the server behind `cells`: the hop histogram (ns).
fn ping_trips(cells: &Cells, trips: u64) -> Histogram<u64> {
    cells.cell.0.store(0, Ordering::Release);
    cells.ctrl.0.store(PING, Ordering::Release);
    let mut h = hist();
    let mut v = 0u64;
    for t in 0..WARMUP + trips {
        let t0 = Instant::now();
        cells.cell.0.store(v + 1, Ordering::Release);
        while cells.cell.0.load(Ordering::Acquire) != v + 2 {
            std::hint::spin_loop();
        }
        let dt = t0.elapsed().as_nanos() as u64;
        v += 2;
        if t >= WARMUP {
            h.saturating_record(dt / 2);
        }
    }
    cells.ctrl.0.store(IDLE, Ordering::Release);
    h
}

/// A 4 KiB memfd mapping shared with the child, for the control word and the ping-pong cell.
struct SharedCells {
    fd: OwnedFd,
    ptr: NonNull<Cells>,
}

impl SharedCells {
    fn create() -> Self {
        // SAFETY: a NUL-terminated name and valid flags.
        let raw =
            unsafe { libc::memfd_create(c"deltaloop:hops-cells".as_ptr(), libc::MFD_CLOEXEC) };
        assert!(
            raw >= 0,
            "memfd_create: {}",
            std::io::Error::last_os_error()
        );
        // SAFETY: the new fd the call returned, owned by nothing else.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: a plain call on an fd we own.
        assert_eq!(unsafe { libc::ftruncate(fd.as_raw_fd(), 4096) }, 0);
        Self::map(fd)
    }

    fn map(fd: OwnedFd) -> Self {
        // SAFETY: a new shared mapping of 4096 bytes at an address the kernel picks: it aliases nothing.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                4096,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_POPULATE,
                fd.as_raw_fd(),
                0,
            )
        };
        assert!(
            p != libc::MAP_FAILED,
            "mmap: {}",
            std::io::Error::last_os_error()
        );
        SharedCells {
            fd,
            ptr: NonNull::new(p.cast()).unwrap(),
        }
    }

    fn cells(&self) -> &Cells {
        // SAFETY: the mapping is page-aligned, 4096 >= size_of::<Cells>() bytes, lives as long as self,
        // and Cells is atomics only (valid for any bytes, zero at first).
        unsafe { self.ptr.as_ref() }
    }

    /// Clears close-on-exec on this fd in `cmd`'s child only (as `MemfdLink::hand_to` does).
    fn hand_to(&self, cmd: &mut Command) -> RawFd {
        deltaloop_channels::inherit_fd(cmd, self.fd.as_fd())
    }
}

impl Drop for SharedCells {
    fn drop(&mut self) {
        // SAFETY: our own mapping of 4096 bytes; no reference into it outlives self.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), 4096) };
    }
}

fn env_num(name: &str) -> usize {
    std::env::var(name).unwrap().parse().unwrap()
}

/// The child: opens its halves and the cells from the inherited fds, pins itself, serves until EXIT.
fn child_main() {
    let take = |name: &str| {
        let raw = env_num(name) as RawFd;
        // SAFETY: the parent handed this fd to this process at exec and named it in `name`; nothing
        // else here owns it.
        unsafe { OwnedFd::from_raw_fd(raw) }
    };
    let (down, up, cells) = (take("HOPS_DOWN"), take("HOPS_UP"), take("HOPS_CELLS"));
    let core = env_num("HOPS_CORE");
    let rx = memfd_rx::<u64>(down.as_fd(), CAPACITY, "down").unwrap();
    let tx = memfd_tx::<u64>(up.as_fd(), CAPACITY, "up").unwrap();
    #[allow(unused_mut)] // without the feature, no iceoryx2 ring is added
    let mut rings = vec![(rx, tx)];
    #[cfg(feature = "iceoryx2")]
    let _run = {
        let run = Iceoryx2Run::join(&std::env::var("HOPS_RUN").unwrap()).unwrap();
        let iox_rx = iceoryx2_rx::<u64>(&run, "hops down", CAPACITY, "iox down").unwrap();
        let iox_tx = iceoryx2_tx::<u64>(&run, "hops up", CAPACITY, "iox up").unwrap();
        rings.push((iox_rx, iox_tx));
        run
    };
    let cells = SharedCells::map(cells);
    if !pin(core) {
        eprintln!("child: could not pin to core {core}");
    }
    serve(cells.cells(), &mut rings);
}

/// One figure over rounds: median and the order-statistic 95 % interval of the median.
fn stat(v: &[f64]) -> (f64, f64, f64) {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let med = if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    };
    // The largest k with 1 - 2 P(Bin(n, 1/2) <= k - 1) >= 0.95 ([min, max] when none).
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

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--child") {
        child_main();
        return;
    }
    let arg = |name: &str, default: u64| -> u64 {
        args.iter()
            .position(|a| a == name)
            .map(|i| {
                args[i + 1]
                    .parse()
                    .unwrap_or_else(|_| panic!("{name}: a number"))
            })
            .unwrap_or(default)
    };
    let rounds = arg("--rounds", 20) as usize;
    let trips = arg("--trips", 50_000);
    let mut seed = arg("--seed", 1);
    let ids = core_affinity::get_core_ids().unwrap_or_default();
    assert!(ids.len() >= 2, "needs two cores, has {}", ids.len());
    let (core_a, core_b) = (ids[0].id, ids[1].id);
    assert!(pin(core_a), "could not pin to core {core_a}");

    // Threads: rtrb and memfd rings, cells in process memory.
    let thread_cells: &'static Cells = Box::leak(Box::new(Cells {
        ctrl: Line(AtomicU64::new(IDLE)),
        cell: Line(AtomicU64::new(0)),
    }));
    let (mut rtrb_tx, rtrb_rx_b) = link::<u64>(LinkKind::Rtrb, CAPACITY, "rtrb a->b");
    let (rtrb_tx_b, mut rtrb_rx) = link::<u64>(LinkKind::Rtrb, CAPACITY, "rtrb b->a");
    let (mut mfd_tx, mfd_rx_b) = link::<u64>(LinkKind::Memfd, CAPACITY, "memfd a->b");
    let (mfd_tx_b, mut mfd_rx) = link::<u64>(LinkKind::Memfd, CAPACITY, "memfd b->a");
    #[allow(unused_mut)] // without the feature, no iceoryx2 ring is added
    let mut thread_rings = vec![(rtrb_rx_b, rtrb_tx_b), (mfd_rx_b, mfd_tx_b)];
    #[cfg(feature = "iceoryx2")]
    let (mut iox_tx, mut iox_rx) = {
        let (iox_tx, iox_rx_b) = link::<u64>(LinkKind::Iceoryx2, CAPACITY, "iceoryx2 a->b");
        let (iox_tx_b, iox_rx) = link::<u64>(LinkKind::Iceoryx2, CAPACITY, "iceoryx2 b->a");
        thread_rings.push((iox_rx_b, iox_tx_b));
        (iox_tx, iox_rx)
    };
    let server = std::thread::spawn(move || {
        assert!(pin(core_b), "could not pin to core {core_b}");
        serve(thread_cells, &mut thread_rings);
    });

    // Processes: two memfd links and the cells in a memfd mapping, inherited by the child.
    let down = MemfdLink::<u64>::create(CAPACITY, "hops down").unwrap();
    let up = MemfdLink::<u64>::create(CAPACITY, "hops up").unwrap();
    let shared = SharedCells::create();
    // And two iceoryx2 links of this run, which the child opens by name.
    #[cfg(feature = "iceoryx2")]
    let (run, iox_down, iox_up) = {
        let run = Iceoryx2Run::new().unwrap();
        let iox_down = Iceoryx2Link::<u64>::create(&run, "hops down", CAPACITY).unwrap();
        let iox_up = Iceoryx2Link::<u64>::create(&run, "hops up", CAPACITY).unwrap();
        (run, iox_down, iox_up)
    };
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.arg("--child").stdin(Stdio::null());
    let fds = [
        down.hand_to(&mut cmd),
        up.hand_to(&mut cmd),
        shared.hand_to(&mut cmd),
    ];
    cmd.env("HOPS_DOWN", fds[0].to_string())
        .env("HOPS_UP", fds[1].to_string())
        .env("HOPS_CELLS", fds[2].to_string())
        .env("HOPS_CORE", core_b.to_string());
    #[cfg(feature = "iceoryx2")]
    cmd.env("HOPS_RUN", run.id());
    let mut child = cmd.spawn().unwrap();
    let mut p_tx = down.tx("process a->b").unwrap();
    let mut p_rx = up.rx("process b->a").unwrap();
    #[cfg(feature = "iceoryx2")]
    let mut pi_tx = iox_down.tx("process iceoryx2 a->b").unwrap();
    #[cfg(feature = "iceoryx2")]
    let mut pi_rx = iox_up.rx("process iceoryx2 b->a").unwrap();
    // iceoryx2 delivers only to the ports attached when it sends: wait for the child's.
    #[cfg(feature = "iceoryx2")]
    {
        let t0 = Instant::now();
        while iox_down.subscribers() == 0 || iox_up.publishers() == 0 {
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "the child never opened its iceoryx2 halves"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    let all_names = [
        "thread rtrb",
        "thread memfd",
        "process memfd",
        "thread pingpong",
        "process pingpong",
        "thread iceoryx2",
        "process iceoryx2",
    ];
    // Configurations 5 and 6 (iceoryx2) only with the feature.
    let names = &all_names[..if IOX { 7 } else { 5 }];
    let mut p50 = vec![vec![]; names.len()];
    let mut p99 = vec![vec![]; names.len()];
    let mut clock = vec![];
    println!("hops: cores {core_a} (measuring) and {core_b} (echo), {rounds} rounds x {trips} round trips per configuration, seed {seed}");
    for round in 0..rounds {
        // Shuffle the order of the configurations (Fisher-Yates, splitmix64).
        let mut order: Vec<usize> = (0..names.len()).collect();
        for i in (1..order.len()).rev() {
            let j = (splitmix(&mut seed) % (i as u64 + 1)) as usize;
            order.swap(i, j);
        }
        for &c in &order {
            let h = match c {
                0 => ring_trips(thread_cells, 0, &mut rtrb_tx, &mut rtrb_rx, trips),
                1 => ring_trips(thread_cells, 1, &mut mfd_tx, &mut mfd_rx, trips),
                2 => ring_trips(shared.cells(), 0, &mut p_tx, &mut p_rx, trips),
                3 => ping_trips(thread_cells, trips),
                4 => ping_trips(shared.cells(), trips),
                #[cfg(feature = "iceoryx2")]
                5 => ring_trips(thread_cells, 2, &mut iox_tx, &mut iox_rx, trips),
                #[cfg(feature = "iceoryx2")]
                6 => ring_trips(shared.cells(), 1, &mut pi_tx, &mut pi_rx, trips),
                _ => unreachable!("configuration {c} of {}", names.len()),
            };
            p50[c].push(h.value_at_quantile(0.5) as f64);
            p99[c].push(h.value_at_quantile(0.99) as f64);
        }
        let mut ch = hist();
        for _ in 0..10_000 {
            let t0 = Instant::now();
            ch.saturating_record(t0.elapsed().as_nanos() as u64);
        }
        clock.push(ch.value_at_quantile(0.5) as f64);
        eprintln!(
            "round {round:>2}: p50 {:?} ns",
            (0..names.len()).map(|c| p50[c][round]).collect::<Vec<_>>()
        );
    }
    thread_cells.ctrl.0.store(EXIT, Ordering::Release);
    shared.cells().ctrl.0.store(EXIT, Ordering::Release);
    server.join().unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "child: {status:?}");

    let fmt = |v: &[f64]| {
        let (m, lo, hi) = stat(v);
        format!("{m:.0} [{lo:.0}, {hi:.0}]")
    };
    let fmt_r = |v: &[f64]| {
        let (m, lo, hi) = stat(v);
        format!("{m:.3} [{lo:.3}, {hi:.3}]")
    };
    println!("\n| configuration | hop p50 (ns) | hop p99 (ns) |");
    println!("|---|---|---|");
    for c in 0..names.len() {
        println!("| {} | {} | {} |", names[c], fmt(&p50[c]), fmt(&p99[c]));
    }
    let ratio = |a: usize, b: usize, v: &Vec<Vec<f64>>| -> Vec<f64> {
        v[a].iter().zip(&v[b]).map(|(x, y)| x / y).collect()
    };
    println!("\n| ratio within rounds | p50 | p99 |");
    println!("|---|---|---|");
    for (label, a, b) in [
        ("thread memfd / thread rtrb", 1, 0),
        ("process memfd / thread rtrb", 2, 0),
        ("process memfd / thread memfd", 2, 1),
        ("process pingpong / thread pingpong", 4, 3),
        ("thread rtrb / thread pingpong", 0, 3),
        ("process memfd / process pingpong", 2, 4),
        ("thread iceoryx2 / thread rtrb", 5, 0),
        ("process iceoryx2 / thread rtrb", 6, 0),
        ("process iceoryx2 / thread iceoryx2", 6, 5),
        ("process iceoryx2 / process memfd", 6, 2),
        ("process iceoryx2 / process pingpong", 6, 4),
    ] {
        if a >= names.len() {
            continue;
        }
        println!(
            "| {label} | {} | {} |",
            fmt_r(&ratio(a, b, &p50)),
            fmt_r(&ratio(a, b, &p99))
        );
    }
    println!(
        "\nclock pair (Instant::now twice) p50, included in every round trip: {} ns; medians [95 % interval] over {rounds} rounds",
        fmt(&clock)
    );
}
