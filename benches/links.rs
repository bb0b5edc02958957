//! Link benchmarks: one-hop latency between two pinned threads for every link kind, beside the raw
//! cache-line ping-pong (the floor) and bare `rtrb` (the cost of deltaloop's framing, statistics and
//! kind dispatch); and single-thread push+pop cost per kind. `LinkKind::EVERY` includes the process link
//! `memfd` (the ring), and with the cargo feature `iceoryx2` of deltaloop-channels (off by default) the
//! second one, `iceoryx2` (a publish-subscribe service), here between two threads (the cross-process
//! figures come from `cargo run --release -p deltaloop-channels --example hops --features iceoryx2`).
//!
//! Run: `cargo bench --bench links -- --warm-up-time 1 --measurement-time 3`; with the iceoryx2 rows:
//! `cargo bench --bench links --features deltaloop-channels/iceoryx2 -- --warm-up-time 1
//! --measurement-time 3`. Results: `docs/links.md`.
//!
//! One-hop latency is measured as a ping-pong: A sends, B echoes, A waits for the echo; criterion
//! times `iters` round trips with `iter_custom` and we report half of it per iteration. After the
//! criterion groups, a tail pass times single round trips into an HdrHistogram (criterion gives no tails).
//!
//! Between two processes (group `one_hop_process`): the echo runs in a child process (this bench binary
//! started again with `DELTALOOP_BENCH_ECHO` set, before criterion parses anything) over two
//! [`MemfdLink`]s it inherited, pinned to the second core, beside the same echo over rtrb between two
//! threads on the same cores. Criterion's timing stays sound across the process boundary: only the
//! measuring thread reads the clock (`iter_custom` times `iters` round trips in this process), and the
//! child is a persistent echo started once per benchmark, outside the timed loops, as the echo thread is.

use std::hint::black_box;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use criterion::{criterion_group, Criterion, Throughput};
use crossbeam::utils::CachePadded;
use deltaloop_channels::rtrb::RingBuffer;
use deltaloop_channels::{
    link, memfd_rx, memfd_tx, pingpong_one_way_ns, Frame, LinkKind, MemfdLink, Rx, Tx,
};
use hdrhistogram::Histogram;

/// Main (measuring) thread core and echo thread core, when the machine has two cores to give.
///
/// Computed once, before any pinning: `get_core_ids` reads the calling thread's affinity mask, which
/// shrinks to one core after the measuring thread is pinned.
fn cores() -> Option<(usize, usize)> {
    static CORES: OnceLock<Option<(usize, usize)>> = OnceLock::new();
    *CORES.get_or_init(|| {
        let ids = core_affinity::get_core_ids()?;
        if ids.len() >= 2 {
            Some((ids[0].id, ids[1].id))
        } else {
            None
        }
    })
}

fn pin(core: Option<usize>) {
    if let Some(c) = core {
        core_affinity::set_for_current(core_affinity::CoreId { id: c });
    }
}

const STOP: u64 = u64::MAX;

/// The two ends of a one-way channel of `Frame<u64>` the echo runs over: deltaloop's links, or bare
/// rtrb (statically dispatched: the bare echo pays nothing for sharing the code).
trait Ends: Send + 'static {
    /// The sending end.
    type Tx: Send + 'static;
    /// The receiving end.
    type Rx: Send + 'static;
    /// Sends `f`; false when refused.
    fn send(tx: &mut Self::Tx, f: Frame<u64>) -> bool;
    /// The next frame, if any.
    fn recv(rx: &mut Self::Rx) -> Option<Frame<u64>>;
}

/// deltaloop's link (framing, statistics, kind dispatch).
struct Linked;

impl Ends for Linked {
    type Tx = Tx<u64>;
    type Rx = Rx<u64>;
    #[inline]
    fn send(tx: &mut Tx<u64>, f: Frame<u64>) -> bool {
        tx.try_send(f).is_ok()
    }
    #[inline]
    fn recv(rx: &mut Rx<u64>) -> Option<Frame<u64>> {
        rx.try_recv()
    }
}

/// Bare rtrb carrying the same `Frame<u64>`: no stats, no dispatch.
struct Bare;

impl Ends for Bare {
    type Tx = deltaloop_channels::rtrb::Producer<Frame<u64>>;
    type Rx = deltaloop_channels::rtrb::Consumer<Frame<u64>>;
    #[inline]
    fn send(tx: &mut Self::Tx, f: Frame<u64>) -> bool {
        tx.push(f).is_ok()
    }
    #[inline]
    fn recv(rx: &mut Self::Rx) -> Option<Frame<u64>> {
        rx.pop().ok()
    }
}

/// One one-way channel: its sending and receiving ends.
type Channel<E> = (<E as Ends>::Tx, <E as Ends>::Rx);

/// A persistent echo thread: receives on `a->b`, sends the same frame back on `b->a`.
struct Echo<E: Ends> {
    tx: E::Tx,
    rx: E::Rx,
    handle: Option<JoinHandle<()>>,
}

impl<E: Ends> Echo<E> {
    /// Starts the echo on `echo_core` over the two channels `(a->b, b->a)`.
    fn start(
        ((tx, mut rx_b), (mut tx_b, rx)): (Channel<E>, Channel<E>),
        echo_core: Option<usize>,
    ) -> Self {
        let handle = std::thread::spawn(move || {
            pin(echo_core);
            loop {
                if let Some(f) = E::recv(&mut rx_b) {
                    if f.payload == STOP {
                        return;
                    }
                    // Capacity 64 and one frame in flight: the echo can never be refused.
                    if !E::send(&mut tx_b, f) {
                        panic!("echo refused");
                    }
                } else {
                    std::hint::spin_loop();
                }
            }
        });
        Echo {
            tx,
            rx,
            handle: Some(handle),
        }
    }

    #[inline]
    fn round_trip(&mut self, i: u64) -> u64 {
        let _ = E::send(&mut self.tx, Frame::new(i, i, i, i));
        loop {
            if let Some(f) = E::recv(&mut self.rx) {
                return f.payload;
            }
            std::hint::spin_loop();
        }
    }
}

impl<E: Ends> Drop for Echo<E> {
    fn drop(&mut self) {
        let _ = E::send(&mut self.tx, Frame::new(0, 0, 0, STOP));
        if let Some(h) = self.handle.take() {
            h.join().unwrap();
        }
    }
}

/// The echo over deltaloop's link of `kind`, capacity 64.
fn link_echo(kind: LinkKind, echo_core: Option<usize>) -> Echo<Linked> {
    let ab = link::<u64>(kind, 64, "a->b");
    let ba = link::<u64>(kind, 64, "b->a");
    Echo::start((ab, ba), echo_core)
}

/// The same echo over bare rtrb, capacity 64.
fn bare_echo(echo_core: Option<usize>) -> Echo<Bare> {
    let ab = RingBuffer::<Frame<u64>>::new(64);
    let ba = RingBuffer::<Frame<u64>>::new(64);
    Echo::start((ab, ba), echo_core)
}

/// The environment variable that makes this binary the echo child: `DOWN_FD,UP_FD,CORE` (`CORE` empty:
/// not pinned).
const ECHO_ENV: &str = "DELTALOOP_BENCH_ECHO";

/// The echo in a child process over two memfd links (`a->b` down to it, `b->a` back), capacity 64.
struct ProcessEcho {
    tx: Tx<u64>,
    rx: Rx<u64>,
    child: std::process::Child,
    /// The links' memfds, held while the child runs.
    _links: (MemfdLink<u64>, MemfdLink<u64>),
}

impl ProcessEcho {
    /// Starts the child echo pinned to `echo_core`.
    fn start(echo_core: Option<usize>) -> Self {
        use std::os::unix::process::CommandExt;
        let down = MemfdLink::<u64>::create(64, "bench a->b").expect("memfd link");
        let up = MemfdLink::<u64>::create(64, "bench b->a").expect("memfd link");
        let mut cmd = std::process::Command::new(std::env::current_exe().expect("this bench"));
        let d = down.hand_to(&mut cmd);
        let u = up.hand_to(&mut cmd);
        cmd.env(
            ECHO_ENV,
            format!(
                "{d},{u},{}",
                echo_core.map_or(String::new(), |c| c.to_string())
            ),
        )
        .stdin(std::process::Stdio::null());
        // SAFETY: runs in the child between fork and exec and makes one async-signal-safe call (prctl):
        // the echo dies with this process (it spins otherwise).
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(
                    libc::PR_SET_PDEATHSIG,
                    libc::SIGKILL as libc::c_ulong,
                    0,
                    0,
                    0,
                );
                Ok(())
            });
        }
        let child = cmd.spawn().expect("starting the echo process");
        let tx = down.tx("a->b").expect("a->b");
        let rx = up.rx("b->a").expect("b->a");
        ProcessEcho {
            tx,
            rx,
            child,
            _links: (down, up),
        }
    }

    #[inline]
    fn round_trip(&mut self, i: u64) -> u64 {
        let _ = self.tx.try_send(Frame::new(i, i, i, i));
        loop {
            if let Some(f) = self.rx.try_recv() {
                return f.payload;
            }
            std::hint::spin_loop();
        }
    }
}

impl Drop for ProcessEcho {
    fn drop(&mut self) {
        let _ = self.tx.try_send(Frame::new(0, 0, 0, STOP));
        let _ = self.child.wait();
    }
}

/// The echo child's life (`DELTALOOP_BENCH_ECHO` set): opens its halves from the inherited memfds, pins
/// itself, echoes until `STOP`.
fn echo_child(spec: &str) {
    use std::os::fd::{AsFd, FromRawFd, OwnedFd};
    let parts: Vec<&str> = spec.split(',').collect();
    let fd = |i: usize| {
        let raw: i32 = parts[i].parse().expect("an fd number");
        // SAFETY: the parent handed this fd to this process at exec and named it in the environment;
        // nothing else here owns it.
        unsafe { OwnedFd::from_raw_fd(raw) }
    };
    let (down, up) = (fd(0), fd(1));
    let mut rx = memfd_rx::<u64>(down.as_fd(), 64, "a->b").expect("a->b");
    let mut tx = memfd_tx::<u64>(up.as_fd(), 64, "b->a").expect("b->a");
    pin(parts.get(2).and_then(|c| c.parse().ok()));
    loop {
        if let Some(f) = rx.try_recv() {
            if f.payload == STOP {
                return;
            }
            // capacity 64 and one frame in flight: never refused
            let _ = tx.try_send(f);
        } else {
            std::hint::spin_loop();
        }
    }
}

/// One hop between two processes over memfd links, beside the same echo over rtrb between two threads on
/// the same cores.
fn one_hop_process(c: &mut Criterion) {
    let cores = cores();
    pin(cores.map(|c| c.0));
    let echo_core = cores.map(|c| c.1);
    let mut g = c.benchmark_group("one_hop_process");
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    {
        let mut e = link_echo(LinkKind::Rtrb, echo_core);
        for i in 0..1000 {
            assert_eq!(e.round_trip(i), i, "rtrb echo broken");
        }
        g.bench_function("rtrb_thread", |b| {
            b.iter_custom(|iters| {
                let t0 = Instant::now();
                for i in 0..iters {
                    black_box(e.round_trip(i));
                }
                t0.elapsed() / 2
            })
        });
    }
    {
        let mut e = ProcessEcho::start(echo_core);
        for i in 0..1000 {
            assert_eq!(e.round_trip(i), i, "memfd process echo broken");
        }
        g.bench_function("memfd_process", |b| {
            b.iter_custom(|iters| {
                let t0 = Instant::now();
                for i in 0..iters {
                    black_box(e.round_trip(i));
                }
                t0.elapsed() / 2
            })
        });
    }
    g.finish();
}

/// The floor: one cache line bounced between the two cores (A writes odd, B answers even).
struct AtomicEcho {
    cell: Arc<CachePadded<AtomicU64>>,
    k: u64,
    handle: Option<JoinHandle<()>>,
}

impl AtomicEcho {
    fn start(echo_core: Option<usize>) -> Self {
        let cell = Arc::new(CachePadded::new(AtomicU64::new(0)));
        let c = cell.clone();
        let handle = std::thread::spawn(move || {
            pin(echo_core);
            loop {
                let v = c.load(Ordering::Acquire);
                if v == STOP {
                    return;
                }
                if v % 2 == 1 {
                    c.store(v + 1, Ordering::Release);
                } else {
                    std::hint::spin_loop();
                }
            }
        });
        AtomicEcho {
            cell,
            k: 0,
            handle: Some(handle),
        }
    }

    #[inline]
    fn round_trip(&mut self) {
        let v = 2 * self.k + 1;
        self.cell.store(v, Ordering::Release);
        while self.cell.load(Ordering::Acquire) != v + 1 {
            std::hint::spin_loop();
        }
        self.k += 1;
    }
}

impl Drop for AtomicEcho {
    fn drop(&mut self) {
        self.cell.store(STOP, Ordering::Release);
        if let Some(h) = self.handle.take() {
            h.join().unwrap();
        }
    }
}

fn one_hop(c: &mut Criterion) {
    let cores = cores();
    pin(cores.map(|c| c.0));
    let echo_core = cores.map(|c| c.1);
    eprintln!("links bench: measuring thread / echo thread cores = {cores:?}");
    let mut g = c.benchmark_group("one_hop");
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));

    {
        let mut e = AtomicEcho::start(echo_core);
        for _ in 0..1000 {
            e.round_trip();
        }
        assert_eq!(
            e.cell.load(Ordering::Acquire),
            2000,
            "atomic ping-pong broken"
        );
        g.bench_function("pingpong_atomic", |b| {
            b.iter_custom(|iters| {
                let t0 = Instant::now();
                for _ in 0..iters {
                    e.round_trip();
                }
                t0.elapsed() / 2
            })
        });
    }
    {
        let mut e = bare_echo(echo_core);
        for i in 0..1000 {
            assert_eq!(e.round_trip(i), i, "bare rtrb echo broken");
        }
        g.bench_function("rtrb_bare", |b| {
            b.iter_custom(|iters| {
                let t0 = Instant::now();
                for i in 0..iters {
                    black_box(e.round_trip(i));
                }
                t0.elapsed() / 2
            })
        });
    }
    for kind in LinkKind::EVERY {
        let mut e = link_echo(kind, echo_core);
        for i in 0..1000 {
            assert_eq!(e.round_trip(i), i, "{kind} echo broken");
        }
        g.bench_function(kind.name(), |b| {
            b.iter_custom(|iters| {
                let t0 = Instant::now();
                for i in 0..iters {
                    black_box(e.round_trip(i));
                }
                t0.elapsed() / 2
            })
        });
    }
    g.finish();
}

fn push_pop(c: &mut Criterion) {
    let mut g = c.benchmark_group("push_pop");
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .throughput(Throughput::Elements(1));
    {
        let (mut p, mut q) = RingBuffer::<Frame<u64>>::new(64);
        let mut i = 0u64;
        g.bench_function("rtrb_bare", |b| {
            b.iter(|| {
                let _ = p.push(Frame::new(i, i, i, black_box(i)));
                i += 1;
                black_box(q.pop().ok())
            })
        });
    }
    for kind in LinkKind::EVERY {
        let (mut tx, mut rx) = link::<u64>(kind, 64, "push_pop");
        for i in 0..100 {
            tx.send_payload(i, i, i).unwrap();
            assert_eq!(rx.try_recv().unwrap().seq, i);
        }
        let mut t = 0u64;
        g.bench_function(kind.name(), |b| {
            b.iter(|| {
                t += 1;
                let _ = tx.send_payload(black_box(t), t, t);
                black_box(rx.try_recv())
            })
        });
    }
    {
        // The full per-message cost the loop pays on rtrb: send, receive, record (histogram + seq).
        let (mut tx, mut rx) = link::<u64>(LinkKind::Rtrb, 64, "push_pop_record");
        let mut t = 0u64;
        g.bench_function("rtrb_with_record", |b| {
            b.iter(|| {
                t += 1;
                let _ = tx.send_payload(black_box(t), t, t);
                if let Some(f) = rx.try_recv() {
                    rx.record(&f, t + (t & 1023));
                }
            })
        });
        assert_eq!(rx.stats().seq.gaps, 0);
        assert_eq!(rx.stats().recorded, rx.stats().received);
    }
    g.finish();
}

/// Tails (criterion gives none): single round trips timed with `Instant` (its ~20-30 ns overhead
/// included, halved), 200 000 per kind, into an HdrHistogram; printed as one-way ns.
fn tails(_c: &mut Criterion) {
    let cores = cores();
    pin(cores.map(|c| c.0));
    let echo_core = cores.map(|c| c.1);
    const N: u64 = 200_000;
    let report = |name: &str, h: &Histogram<u64>| {
        eprintln!(
            "tail one_hop/{name:<16} p50 {:>6} p99 {:>6} p99.9 {:>7} max {:>9} ns (n = {})",
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.value_at_quantile(0.999),
            h.max(),
            h.len()
        );
    };
    let new_hist = || Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
    {
        let mut e = AtomicEcho::start(echo_core);
        let mut h = new_hist();
        for _ in 0..N {
            let t0 = Instant::now();
            e.round_trip();
            h.saturating_record(t0.elapsed().as_nanos() as u64 / 2);
        }
        report("pingpong_atomic", &h);
    }
    {
        let mut e = bare_echo(echo_core);
        let mut h = new_hist();
        for i in 0..N {
            let t0 = Instant::now();
            black_box(e.round_trip(i));
            h.saturating_record(t0.elapsed().as_nanos() as u64 / 2);
        }
        report("rtrb_bare", &h);
    }
    for kind in LinkKind::EVERY {
        let mut e = link_echo(kind, echo_core);
        let mut h = new_hist();
        for i in 0..N {
            let t0 = Instant::now();
            black_box(e.round_trip(i));
            h.saturating_record(t0.elapsed().as_nanos() as u64 / 2);
        }
        report(kind.name(), &h);
    }
    {
        let mut e = ProcessEcho::start(echo_core);
        let mut h = new_hist();
        for i in 0..N {
            let t0 = Instant::now();
            black_box(e.round_trip(i));
            h.saturating_record(t0.elapsed().as_nanos() as u64 / 2);
        }
        report("memfd_process", &h);
    }
    // The library's reusable baseline (what `bench min-ts` reports as pingpong_one_way_ns).
    let t0 = Instant::now();
    let mut pp = pingpong_one_way_ns(200, 1000, cores, move || t0.elapsed().as_nanos() as u64)
        .expect("ping-pong");
    pp.one_way_ns.sort_unstable();
    eprintln!(
        "pingpong_one_way_ns (200 samples x 1000 round trips, pinned {:?}): median {} ns, min {} ns",
        pp.pinned,
        pp.one_way_ns[pp.one_way_ns.len() / 2],
        pp.one_way_ns[0]
    );
}

criterion_group!(benches, one_hop, one_hop_process, push_pop, tails);

#[path = "support/host_state.rs"]
mod host_state;

fn main() {
    // the echo child of `one_hop_process`, before criterion parses anything
    if let Ok(spec) = std::env::var(ECHO_ENV) {
        echo_child(&spec);
        return;
    }
    host_state::main_with_host_state(benches);
}
