//! The floor under a period's critical path, measured in the same run as the loop (issue 9, "Targets"):
//! what the same work costs with nothing of the runtime around it.
//!
//! * one **same-size rtrb ping-pong** one way per cross-core hop of the critical path: a frame of the real
//!   message's size (`size_of::<Frame<T>>()`) bounced between two bare rtrb rings pinned to the cores the
//!   hop's two workers ran on, beside the one-cache-line ping-pong on the same cores
//!   ([`deltaloop_channels::pingpong_one_way_ns`]);
//! * the **three board steps**, as the run measured them (their compute histograms);
//! * the **plant's hand-over**: reading the encoder counts of a plant whose interval is already
//!   integrated (what the plant does at a release once it has integrated ahead), timed here;
//! * the **clock reads** a loop cannot do without: one to see the release, one to stamp the latch.
//!
//! Chained: the critical path is plant -> encoder -> control -> D/A, so the floor is the hand-over, the
//! three board steps, the hops of `plant->encoder`, `encoder->control` and `control->dac` that cross cores
//! (`dac->plant` is not on the path: the latch instant is the D/A board's send) and the two clock reads.
//! Pipelined: each worker only does its own stages in a period, so the floor is the largest over workers of
//! its stages' compute (the plant's hand-over in place of its integration), plus one clock read, plus the
//! **ends of its cross-core links**: a send into a ring whose lines the peer's core read last, and a receive
//! of a frame the peer's core wrote, each timed alone on the worker's core (the cache lines of the slot and
//! the ring's index come over from the other core: what a worker pays per link and period even when its
//! input is already there). The plain
//! loop: the hand-over, the three board steps, two clock reads, no hop.
//!
//! p50 floors add the parts' medians, p99 floors their p99s (an upper figure: the parts' tails do not all
//! come in the same period).

use std::sync::Barrier;

use deltaloop_channels::{rtrb, Frame};
use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use serde::Serialize;

use super::probe::{Measured, Target, LINKS};
use crate::runtime::account::run_report::Percentiles;
use crate::runtime::placement::NodeId;
use crate::runtime::time::clock::Clock;
use crate::runtime::Policy;

/// Round trips per ping-pong sample: the two clock reads of a sample are spread over `2 * ROUNDS` one-way
/// trips (about 1.4 ns each at 27.5 ns per read).
const ROUNDS: u32 = 10;

/// Spins of a waiting ping-pong thread before it also yields (so it cannot hang on one core).
const SPINS_BEFORE_YIELD: u32 = 1 << 16;

/// The clock reads on a chained period's path that no loop can do without: the release and the latch stamp.
pub const PATH_CLOCK_READS: u32 = 2;

/// One link's frame: its payload and the whole frame with the header, bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct FrameSize {
    /// Link name.
    pub link: &'static str,
    /// `size_of` of the message, bytes.
    pub payload_bytes: usize,
    /// `size_of::<Frame<message>>()`: what one slot of the ring holds, bytes.
    pub frame_bytes: usize,
}

/// The frame sizes as one line: `plant->encoder 40 B (12 B payload), ...`.
pub fn frames_line(sizes: &[FrameSize]) -> String {
    sizes
        .iter()
        .map(|f| {
            format!(
                "{} {} B ({} B payload)",
                f.link, f.frame_bytes, f.payload_bytes
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The frame sizes of the four links, in data-flow order.
pub fn frame_sizes() -> [FrameSize; 4] {
    fn f<T>(link: &'static str) -> FrameSize {
        FrameSize {
            link,
            payload_bytes: std::mem::size_of::<T>(),
            frame_bytes: std::mem::size_of::<Frame<T>>(),
        }
    }
    [
        f::<CountsSample>(LINKS[0].0),
        f::<JointStates>(LINKS[1].0),
        f::<Commands>(LINKS[2].0),
        f::<DacCodes>(LINKS[3].0),
    ]
}

/// One hop of the floor: a cross-core link on the critical path and its ping-pongs on the same cores.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HopFloor {
    /// Link name.
    pub link: &'static str,
    /// The sender's core.
    pub from_core: usize,
    /// The receiver's core.
    pub to_core: usize,
    /// The frame bounced, bytes (`size_of::<Frame<message>>()`).
    pub frame_bytes: usize,
    /// Same-size rtrb ping-pong, one way, p50 and p99 over the samples, ns.
    pub rtrb_one_way_ns: Percentiles,
    /// One cache line bounced between the same cores, one way, median, ns.
    pub cacheline_one_way_p50_ns: u64,
    /// The hop the loop measured on this link, p50, ns.
    pub loop_hop_p50_ns: u64,
    /// `loop_hop_p50_ns / rtrb_one_way_ns.p50`.
    pub hop_over_pingpong: f64,
    /// Process isolation only (absent in thread isolation): the same-size ping-pong over two memfd links
    /// (rtrb's protocol in a `memfd_create` mapping, deltaloop's `Tx`/`Rx` halves, as between the worker
    /// processes) between the same cores, one way, p50 and p99, ns: the process hop's own floor.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memfd_one_way_ns: Option<Percentiles>,
    /// Process isolation only: `loop_hop_p50_ns / memfd_one_way_ns.p50`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hop_over_memfd_pingpong: Option<f64>,
}

/// One end of a cross-core link on a pipelined worker: what one send (or one receive) costs on its core
/// when the other core touched the ring's lines last.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LinkEndFloor {
    /// Link name.
    pub link: &'static str,
    /// `send` or `receive`.
    pub end: &'static str,
    /// The worker's core.
    pub core: usize,
    /// The peer's core.
    pub peer_core: usize,
    /// The frame, bytes (`size_of::<Frame<message>>()`).
    pub frame_bytes: usize,
    /// One push (send) or one pop (receive), timed between two clock reads less one read, ns.
    pub ns: Percentiles,
}

/// A pipelined worker's floor, while the busiest is looked for.
#[derive(Default)]
struct WorkerFloor {
    /// Its boards' steps (node, p50, p99), ns.
    boards: Vec<(&'static str, u64, u64)>,
    /// Whether it runs the plant (its hand-over counts).
    plant: bool,
    /// The floor's p50 so far, ns.
    sum_p50_ns: u64,
    /// Its cross-core link ends.
    ends: Vec<LinkEndFloor>,
}

/// The floor of one run's critical path, and its parts.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Floor {
    /// The cross-core hops on the path (chained).
    pub hops: Vec<HopFloor>,
    /// The cross-core link ends of the busiest worker (pipelined).
    pub link_ends: Vec<LinkEndFloor>,
    /// The board steps counted (node, p50, p99), ns.
    pub boards: Vec<(&'static str, u64, u64)>,
    /// The plant's hand-over (encoder counts of an integrated interval), p50 and p99, ns.
    pub handover_ns: Percentiles,
    /// Clock reads counted.
    pub clock_reads: u32,
    /// One clock read, ns.
    pub clock_read_ns: f64,
    /// The floor at p50, ns.
    pub floor_p50_ns: u64,
    /// The floor at p99, ns.
    pub floor_p99_ns: u64,
}

/// The p50 / p99 / p99.9 / max of `v` (sorted in place), ns.
fn percentiles(v: &mut [u64]) -> Percentiles {
    if v.is_empty() {
        return Percentiles::default();
    }
    v.sort_unstable();
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Percentiles {
        count: v.len() as u64,
        p50: at(0.5),
        p99: at(0.99),
        p999: at(0.999),
        max: v[v.len() - 1],
    }
}

fn pin_to(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

/// Spins until `take` gives a value, yielding the core every `SPINS_BEFORE_YIELD` tries.
fn spin_until<T>(mut take: impl FnMut() -> Option<T>) -> T {
    let mut spins = 0u32;
    loop {
        if let Some(v) = take() {
            return v;
        }
        std::hint::spin_loop();
        spins += 1;
        if spins == SPINS_BEFORE_YIELD {
            spins = 0;
            std::thread::yield_now();
        }
    }
}

fn spin_pop<T>(rx: &mut rtrb::Consumer<T>) -> T {
    spin_until(|| rx.pop().ok())
}

/// A frame of `T` bounced between two bare rtrb rings of `capacity` slots, thread A pinned to `cores.0`
/// and B to `cores.1`: `samples` samples of 10 round trips each, timed by A; one value per sample,
/// the one-way time (round trip / 2), ns.
pub fn rtrb_pingpong<T: Copy + Default + Send>(
    samples: usize,
    capacity: usize,
    cores: (usize, usize),
) -> Vec<u64> {
    rtrb_pingpong_counted::<T>(samples, capacity, cores).0
}

/// [`rtrb_pingpong`], with the number of times the frame came back (the sequence number B increments).
fn rtrb_pingpong_counted<T: Copy + Default + Send>(
    samples: usize,
    capacity: usize,
    cores: (usize, usize),
) -> (Vec<u64>, u64) {
    let (mut ab_tx, mut ab_rx) = rtrb::RingBuffer::<Frame<T>>::new(capacity.max(1));
    let (mut ba_tx, mut ba_rx) = rtrb::RingBuffer::<Frame<T>>::new(capacity.max(1));
    bounce(
        samples,
        cores,
        move |f| {
            while ab_tx.push(f).is_err() {
                std::hint::spin_loop();
            }
            spin_pop(&mut ba_rx)
        },
        move || {
            let mut f = spin_pop(&mut ab_rx);
            f.seq += 1;
            while ba_tx.push(f).is_err() {
                std::hint::spin_loop();
            }
        },
    )
}

/// A frame of `T` bounced between two deltaloop links of `kind` (each `capacity` frames; `Tx::try_send`
/// and `Rx::try_recv`, so each trip also counts one send and one receive in the halves' statistics), thread
/// A pinned to `cores.0` and B to `cores.1`: as [`rtrb_pingpong`] otherwise (`samples` samples of 10 round
/// trips, one way, ns). With [`LinkKind::Memfd`](deltaloop_channels::LinkKind::Memfd) the frames go
/// through memfd mappings as between worker processes (the same physical lines; only the page tables
/// differ between processes). Empty when the links cannot be made.
pub fn link_pingpong<T: Copy + Default + Send + 'static>(
    kind: deltaloop_channels::LinkKind,
    samples: usize,
    capacity: usize,
    cores: (usize, usize),
) -> Vec<u64> {
    let (Ok((mut ab_tx, mut ab_rx)), Ok((mut ba_tx, mut ba_rx))) = (
        deltaloop_channels::try_link::<T>(kind, capacity.max(1), "pingpong a->b"),
        deltaloop_channels::try_link::<T>(kind, capacity.max(1), "pingpong b->a"),
    ) else {
        return Vec::new();
    };
    bounce(
        samples,
        cores,
        move |f| {
            while ab_tx.try_send(f).is_err() {
                std::hint::spin_loop();
            }
            spin_until(|| ba_rx.try_recv())
        },
        move || {
            let mut f = spin_until(|| ab_rx.try_recv());
            f.seq += 1;
            while ba_tx.try_send(f).is_err() {
                std::hint::spin_loop();
            }
        },
    )
    .0
}

/// The ping-pong's two pinned threads: A (on `cores.0`) times `samples` samples of [`ROUNDS`] round
/// trips, each `trip` (send the frame, wait for its echo); B (on `cores.1`) runs `echo` (receive, count,
/// send back) once per trip. One value per sample, the one-way time (round trip / 2), ns, and the number
/// of times the frame came back.
fn bounce<T: Copy + Default>(
    samples: usize,
    cores: (usize, usize),
    mut trip: impl FnMut(Frame<T>) -> Frame<T> + Send,
    mut echo: impl FnMut() + Send,
) -> (Vec<u64>, u64) {
    let ready = Barrier::new(2);
    let total = samples as u64 * u64::from(ROUNDS);
    std::thread::scope(|s| {
        s.spawn(|| {
            pin_to(cores.1);
            ready.wait();
            for _ in 0..total {
                echo();
            }
        });
        let a = s.spawn(|| {
            pin_to(cores.0);
            let clock = Clock::start();
            ready.wait();
            let mut out = Vec::with_capacity(samples);
            let mut f = Frame::new(0, 0, 0, T::default());
            for _ in 0..samples {
                let t0 = clock.now_ns();
                for _ in 0..ROUNDS {
                    f.sent_ns = t0;
                    f = trip(f);
                }
                let t1 = clock.now_ns();
                out.push(t1.saturating_sub(t0) / (2 * u64::from(ROUNDS)));
            }
            (out, f.seq)
        });
        a.join().expect("ping-pong thread A panicked")
    })
}

/// The same-size memfd ping-pong of link `index` (0 plant->encoder .. 3 dac->plant), one way, ns.
fn memfd_pingpong_of_link(
    index: usize,
    samples: usize,
    capacity: usize,
    cores: (usize, usize),
) -> Vec<u64> {
    use deltaloop_channels::LinkKind::Memfd;
    match index {
        0 => link_pingpong::<CountsSample>(Memfd, samples, capacity, cores),
        1 => link_pingpong::<JointStates>(Memfd, samples, capacity, cores),
        2 => link_pingpong::<Commands>(Memfd, samples, capacity, cores),
        _ => link_pingpong::<DacCodes>(Memfd, samples, capacity, cores),
    }
}

/// The same-size rtrb ping-pong of link `index` (0 plant->encoder .. 3 dac->plant), one way, ns.
fn pingpong_of_link(
    index: usize,
    samples: usize,
    capacity: usize,
    cores: (usize, usize),
) -> Vec<u64> {
    match index {
        0 => rtrb_pingpong::<CountsSample>(samples, capacity, cores),
        1 => rtrb_pingpong::<JointStates>(samples, capacity, cores),
        2 => rtrb_pingpong::<Commands>(samples, capacity, cores),
        _ => rtrb_pingpong::<DacCodes>(samples, capacity, cores),
    }
}

/// How a link end is timed ([`link_end`]).
#[derive(Debug, Clone, Copy)]
pub struct EndProbe {
    /// Timed pushes or pops.
    pub samples: usize,
    /// The ring's capacity, frames.
    pub capacity: usize,
    /// The timed thread's core and its peer's.
    pub cores: (usize, usize),
    /// One clock read, taken off each timing, ns.
    pub clock_read_ns: f64,
}

/// One end of a cross-core link, `samples` times: the timed thread, pinned to `cores.0`, pushes a frame of
/// `T` into a ring the peer (pinned to `cores.1`) pops from (`send`), or pops a frame the peer pushed
/// (`!send`); a separate flag, not the ring, tells it when the peer is done, so that the ring's lines are
/// where the peer left them when the timed push or pop begins. ns per end, less one clock read.
pub fn link_end<T: Copy + Default + Send>(send: bool, probe: &EndProbe) -> Vec<u64> {
    use std::sync::atomic::{AtomicU64, Ordering};
    let EndProbe {
        samples,
        capacity,
        cores,
        clock_read_ns,
    } = *probe;
    let (tx, rx) = rtrb::RingBuffer::<Frame<T>>::new(capacity.max(1));
    // the timed thread holds one end, the peer the other
    let (mut mine, mut peer) = match send {
        true => ((Some(tx), None), (None, Some(rx))),
        false => ((None, Some(rx)), (Some(tx), None)),
    };
    // the peer's count of frames it is done with (popped, or pushed), and the timed thread's of those it
    // took (a receive): flags beside the ring, so that neither side reads the other's ring index to wait
    let done = AtomicU64::new(0);
    let taken = AtomicU64::new(0);
    let ready = Barrier::new(2);
    let wait_for = |flag: &AtomicU64, n: u64| {
        let mut spins = 0u32;
        while flag.load(Ordering::Acquire) < n {
            std::hint::spin_loop();
            spins += 1;
            if spins == SPINS_BEFORE_YIELD {
                spins = 0;
                std::thread::yield_now();
            }
        }
    };
    let read = clock_read_ns.round() as u64;
    let n = samples as u64;
    std::thread::scope(|s| {
        s.spawn(|| {
            pin_to(cores.1);
            ready.wait();
            for k in 1..=n {
                match (peer.0.as_mut(), peer.1.as_mut()) {
                    (_, Some(rx)) => {
                        std::hint::black_box(spin_pop(rx));
                    }
                    (Some(tx), _) => {
                        // the next frame once the timed thread took the one before
                        wait_for(&taken, k - 1);
                        while tx.push(Frame::new(k, k, k, T::default())).is_err() {
                            std::hint::spin_loop();
                        }
                    }
                    _ => {}
                }
                done.store(k, Ordering::Release);
            }
        });
        let a = s.spawn(|| {
            pin_to(cores.0);
            let clock = Clock::start();
            ready.wait();
            let mut out = Vec::with_capacity(samples);
            for k in 1..=n {
                let ok_and_took = match (mine.0.as_mut(), mine.1.as_mut()) {
                    (Some(tx), _) => {
                        // the peer popped the frame before: the slot's and the index's lines are on its core
                        wait_for(&done, k - 1);
                        let t0 = clock.now_ns();
                        let ok = tx.push(Frame::new(k, k, k, T::default())).is_ok();
                        (ok, clock.now_ns() - t0)
                    }
                    (_, Some(rx)) => {
                        wait_for(&done, k);
                        let t0 = clock.now_ns();
                        let ok = rx.pop().map(std::hint::black_box).is_ok();
                        let took = clock.now_ns() - t0;
                        taken.store(k, Ordering::Release);
                        (ok, took)
                    }
                    _ => (false, 0),
                };
                if let (true, took) = ok_and_took {
                    out.push(took.saturating_sub(read));
                }
            }
            out
        });
        a.join().expect("link-end thread panicked")
    })
}

/// [`link_end`] of link `index` (0 plant->encoder .. 3 dac->plant).
fn link_end_of(index: usize, send: bool, probe: &EndProbe) -> Vec<u64> {
    match index {
        0 => link_end::<CountsSample>(send, probe),
        1 => link_end::<JointStates>(send, probe),
        2 => link_end::<Commands>(send, probe),
        _ => link_end::<DacCodes>(send, probe),
    }
}

/// The same-size rtrb ping-pong at frame sizes of 32, 64, 96 and 120 bytes between `cores`: what the size
/// of a frame costs a hop (`f32` states would make `encoder->control` 64 B; its `f64` frame is 96 B, 120 B
/// before the lean frames). One way, ns, per frame size in bytes.
pub fn pingpong_by_frame_size(samples: usize, cores: (usize, usize)) -> Vec<(usize, Percentiles)> {
    let mut out = Vec::new();
    let mut one = |bytes: usize, mut v: Vec<u64>| out.push((bytes, percentiles(&mut v)));
    one(
        std::mem::size_of::<Frame<u64>>(),
        rtrb_pingpong::<u64>(samples, 64, cores),
    );
    one(
        std::mem::size_of::<Frame<[f32; 9]>>(),
        rtrb_pingpong::<[f32; 9]>(samples, 64, cores),
    );
    one(
        std::mem::size_of::<Frame<[f64; 9]>>(),
        rtrb_pingpong::<[f64; 9]>(samples, 64, cores),
    );
    one(
        std::mem::size_of::<Frame<[f64; 12]>>(),
        rtrb_pingpong::<[f64; 12]>(samples, 64, cores),
    );
    out
}

/// The plant's hand-over: `encoder_counts()` of the main job's plant, timed over `samples` batches of 100
/// calls on the calling thread's core, ns per call.
pub fn handover_ns(samples: usize) -> Percentiles {
    let Ok(built) = crate::scenario::Scenario::default().build(false, None) else {
        return Percentiles::default();
    };
    let plant = built.nodes.plant;
    let clock = Clock::start();
    let mut v = Vec::with_capacity(samples);
    for _ in 0..samples {
        let t0 = clock.now_ns();
        for _ in 0..100 {
            std::hint::black_box(std::hint::black_box(&plant).encoder_counts());
        }
        v.push((clock.now_ns() - t0) / 100);
    }
    percentiles(&mut v)
}

/// The floor of `m`'s critical path (see the module), measuring the ping-pongs between the cores its
/// workers ran on and the hand-over on the plant's core, now. `capacity`: the loop's link capacity, frames;
/// `samples`: ping-pong samples per hop.
pub fn floor(
    target: &Target,
    m: &Measured,
    clock_read_ns: f64,
    capacity: usize,
    samples: usize,
) -> Floor {
    let node = |n: &'static str| {
        let p = m.breakdown.nodes.get(n).copied().unwrap_or_default();
        (n, p.p50, p.p99)
    };
    let plant_core = m.node_cores.get("plant").copied();
    let handover = pinned_on(plant_core, || handover_ns(samples.max(1)));
    let reads = |k: u32| (f64::from(k) * clock_read_ns).round() as u64;
    let mut hops = Vec::new();
    let mut link_ends = Vec::new();
    let (boards, with_plant, clock_reads) = match target.policy() {
        Policy::Chained => {
            for (i, (name, from, to)) in LINKS[..3].iter().enumerate() {
                let (Some(a), Some(b)) = (
                    m.node_cores.get(from.name()).copied(),
                    m.node_cores.get(to.name()).copied(),
                ) else {
                    continue;
                };
                if !m.breakdown.cross_core_links.contains(name) {
                    continue;
                }
                let mut v = pingpong_of_link(i, samples, capacity, (a, b));
                let p = percentiles(&mut v);
                let cl =
                    deltaloop_channels::pingpong_one_way_ns(samples.max(1), 100, Some((a, b)), {
                        let c = Clock::start();
                        move || c.now_ns()
                    })
                    .map_or(0, |r| {
                        let mut v = r.one_way_ns;
                        percentiles(&mut v).p50
                    });
                let hop = m.breakdown.links.get(name).map_or(0, |l| l.p50);
                let memfd = (target.isolation() == crate::runtime::Isolation::Process)
                    .then(|| {
                        let mut v = memfd_pingpong_of_link(i, samples, capacity, (a, b));
                        percentiles(&mut v)
                    })
                    .filter(|p| p.count > 0);
                hops.push(HopFloor {
                    memfd_one_way_ns: memfd,
                    hop_over_memfd_pingpong: memfd
                        .filter(|p| p.p50 > 0)
                        .map(|p| hop as f64 / p.p50 as f64),
                    link: name,
                    from_core: a,
                    to_core: b,
                    frame_bytes: frame_sizes()[i].frame_bytes,
                    rtrb_one_way_ns: p,
                    cacheline_one_way_p50_ns: cl,
                    loop_hop_p50_ns: hop,
                    hop_over_pingpong: if p.p50 > 0 {
                        hop as f64 / p.p50 as f64
                    } else {
                        f64::NAN
                    },
                });
            }
            (
                vec![node("encoder"), node("control"), node("dac")],
                true,
                PATH_CLOCK_READS,
            )
        }
        Policy::Pipelined => {
            // the worker whose stages' floor is the largest, with the ends of its cross-core links
            let mut best = WorkerFloor::default();
            for (nodes, _) in &m.breakdown.workers {
                let mut b = Vec::new();
                let mut plant = false;
                let ids: Vec<NodeId> = nodes
                    .split('+')
                    .filter_map(|n| NodeId::ALL.iter().copied().find(|id| id.name() == n))
                    .collect();
                for id in &ids {
                    match id {
                        NodeId::Plant => plant = true,
                        id => b.push(node(id.name())),
                    }
                }
                let mut ends = Vec::new();
                for (i, (name, from, to)) in LINKS.iter().enumerate() {
                    if !m.breakdown.cross_core_links.contains(name) {
                        continue;
                    }
                    let (Some(a), Some(z)) = (
                        m.node_cores.get(from.name()).copied(),
                        m.node_cores.get(to.name()).copied(),
                    ) else {
                        continue;
                    };
                    if ids.contains(from) && ids.contains(to) {
                        continue; // both ends on this worker: not a crossing
                    }
                    for (send, mine, core, peer) in [(true, *from, a, z), (false, *to, z, a)] {
                        if !ids.contains(&mine) {
                            continue;
                        }
                        let probe = EndProbe {
                            samples,
                            capacity,
                            cores: (core, peer),
                            clock_read_ns,
                        };
                        let mut v = link_end_of(i, send, &probe);
                        ends.push(LinkEndFloor {
                            link: name,
                            end: if send { "send" } else { "receive" },
                            core,
                            peer_core: peer,
                            frame_bytes: frame_sizes()[i].frame_bytes,
                            ns: percentiles(&mut v),
                        });
                    }
                }
                let sum = b.iter().map(|x| x.1).sum::<u64>()
                    + if plant { handover.p50 } else { 0 }
                    + ends.iter().map(|e| e.ns.p50).sum::<u64>();
                if sum >= best.sum_p50_ns {
                    best = WorkerFloor {
                        boards: b,
                        plant,
                        sum_p50_ns: sum,
                        ends,
                    };
                }
            }
            link_ends = best.ends;
            (best.boards, best.plant, 1)
        }
    };
    let plant = |q: u64| if with_plant { q } else { 0 };
    let floor_p50_ns = hops.iter().map(|h| h.rtrb_one_way_ns.p50).sum::<u64>()
        + link_ends.iter().map(|e| e.ns.p50).sum::<u64>()
        + boards.iter().map(|b| b.1).sum::<u64>()
        + plant(handover.p50)
        + reads(clock_reads);
    let floor_p99_ns = hops.iter().map(|h| h.rtrb_one_way_ns.p99).sum::<u64>()
        + link_ends.iter().map(|e| e.ns.p99).sum::<u64>()
        + boards.iter().map(|b| b.2).sum::<u64>()
        + plant(handover.p99)
        + reads(clock_reads);
    Floor {
        hops,
        link_ends,
        boards,
        handover_ns: handover,
        clock_reads,
        clock_read_ns,
        floor_p50_ns,
        floor_p99_ns,
    }
}

/// Runs `f` on a thread pinned to `core` (or on a fresh unpinned one), so the caller's affinity is kept.
fn pinned_on<R: Send>(core: Option<usize>, f: impl FnOnce() -> R + Send) -> R {
    std::thread::scope(|s| {
        s.spawn(move || {
            if let Some(c) = core {
                pin_to(c);
            }
            f()
        })
        .join()
        .expect("floor thread panicked")
    })
}

/// `a / b`, NaN when `b` is 0.
pub fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        a as f64 / b as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::probe::{Breakdown, WorkBound};

    /// The frame sizes are those of the types the links carry, header included.
    #[test]
    fn frame_sizes_are_the_link_types() {
        let s = frame_sizes();
        assert_eq!(s[0].payload_bytes, 12);
        assert_eq!(s[0].frame_bytes, 24 + 16, "12 B of counts padded to 8 B");
        // lean frames: what the receiver uses, no trace fields
        assert_eq!(s[1].frame_bytes, 24 + 72, "nine f64 states");
        assert_eq!(s[2].frame_bytes, 24 + 24, "three f64 commands");
        assert_eq!(s[3].frame_bytes, std::mem::size_of::<Frame<DacCodes>>());
        for f in s {
            assert!(f.frame_bytes >= f.payload_bytes + 24);
        }
    }

    /// The ping-pong returns one sample per request, and the bounced frame comes back each time (the
    /// receiver increments its sequence number): a lost frame would hang, a duplicated one leave B behind.
    #[test]
    fn a_link_end_gives_one_value_per_sample_at_either_end() {
        let last = *crate::runtime::host::cores::allowed_cores().last().unwrap();
        for send in [true, false] {
            let probe = EndProbe {
                samples: 50,
                capacity: 4,
                cores: (0, last),
                clock_read_ns: 20.0,
            };
            let v = link_end::<Commands>(send, &probe);
            assert_eq!(v.len(), 50, "send {send}");
        }
    }

    #[test]
    fn rtrb_pingpong_gives_one_value_per_sample() {
        let last = *crate::runtime::host::cores::allowed_cores().last().unwrap();
        let (v, back) = rtrb_pingpong_counted::<JointStates>(20, 4, (0, last));
        assert_eq!(v.len(), 20);
        assert_eq!(back, 20 * u64::from(ROUNDS));
    }

    fn measured(cross: Vec<&'static str>, node_cores: [(&'static str, usize); 4]) -> Measured {
        let p = |p50, p99| Percentiles {
            count: 1000,
            p50,
            p99,
            p999: p99,
            max: p99,
        };
        Measured {
            ts_ns: 20_000,
            cycles: 1000,
            miss_ratio: 0.0,
            misses_by_cause: Default::default(),
            own_miss_ratio: 0.0,
            e2e_latency_ns: p(1000, 2000),
            work: WorkBound::new((1000, 2000), (900, 1900)),
            release_jitter_ns: p(20, 40),
            breakdown: Breakdown {
                nodes: [
                    ("plant", p(500, 900)),
                    // the plant's worker's boards far above the control board's, so that the
                    // pipelined floor's choice of the busiest worker cannot turn on the link ends it
                    // measures (a few hundred ns, more on a loaded machine)
                    ("encoder", p(4000, 9000)),
                    ("control", p(60, 120)),
                    ("dac", p(3000, 7000)),
                ]
                .into_iter()
                .collect(),
                links: LINKS.iter().map(|l| (l.0, p(300, 600))).collect(),
                cross_core_links: cross,
                workers: vec![
                    ("plant+encoder+dac".into(), p(900, 1900)),
                    ("control".into(), p(100, 200)),
                ],
            },
            max_abs_error_counts: [0.0; 3],
            plant_fault: None,
            trip: None,
            own_work: None,
            cores: vec![0, 1],
            node_cores: node_cores.into_iter().collect(),
        }
    }

    /// The chained floor is the hand-over, the three boards, the cross-core hops on the path (never
    /// `dac->plant`) and two clock reads; the pipelined one the busiest worker's own stages and one read.
    #[test]
    fn the_floor_adds_the_parts_on_the_path() {
        // two cores where there are two (on one, the ping-pong threads take turns: slow, still right)
        let last = *crate::runtime::host::cores::allowed_cores().last().unwrap();
        let cores = [("plant", 0), ("encoder", 0), ("control", last), ("dac", 0)];
        let m = measured(
            vec!["encoder->control", "control->dac", "dac->plant"],
            cores,
        );
        let chained = Target::threaded(
            "io-control",
            Policy::Chained,
            deltaloop_channels::LinkKind::Rtrb,
        );
        let f = floor(&chained, &m, 25.0, 8, 10);
        let links: Vec<_> = f.hops.iter().map(|h| h.link).collect();
        assert_eq!(links, ["encoder->control", "control->dac"]);
        assert_eq!(f.hops[0].frame_bytes, frame_sizes()[1].frame_bytes);
        assert_eq!(f.hops[0].loop_hop_p50_ns, 300);
        let hops: u64 = f.hops.iter().map(|h| h.rtrb_one_way_ns.p50).sum();
        assert_eq!(
            f.floor_p50_ns,
            hops + 4000 + 60 + 3000 + f.handover_ns.p50 + 50
        );
        let hops99: u64 = f.hops.iter().map(|h| h.rtrb_one_way_ns.p99).sum();
        assert_eq!(
            f.floor_p99_ns,
            hops99 + 9000 + 120 + 7000 + f.handover_ns.p99 + 50
        );
        let pipelined = Target::threaded(
            "io-control",
            Policy::Pipelined,
            deltaloop_channels::LinkKind::Rtrb,
        );
        let f = floor(&pipelined, &m, 25.0, 8, 10);
        assert!(f.hops.is_empty());
        // the plant's worker sends on encoder->control and receives on control->dac across the cores;
        // dac->plant stays on its core
        let ends: Vec<_> = f
            .link_ends
            .iter()
            .map(|e| (e.link, e.end, e.core))
            .collect();
        assert_eq!(
            ends,
            [
                ("encoder->control", "send", 0),
                ("control->dac", "receive", 0)
            ]
        );
        let ends50: u64 = f.link_ends.iter().map(|e| e.ns.p50).sum();
        assert_eq!(
            f.floor_p50_ns,
            ends50 + 4000 + 3000 + f.handover_ns.p50 + 25
        );
        // a control board far above the other two: the control worker is the busiest, and its ends count
        let mut heavy = m.clone();
        heavy.breakdown.nodes.insert(
            "control",
            Percentiles {
                count: 1000,
                p50: 20_000,
                p99: 30_000,
                p999: 30_000,
                max: 30_000,
            },
        );
        let f = floor(&pipelined, &heavy, 25.0, 8, 10);
        let ends: Vec<_> = f.link_ends.iter().map(|e| (e.link, e.end)).collect();
        assert_eq!(
            ends,
            [("encoder->control", "receive"), ("control->dac", "send")]
        );
        let ends50: u64 = f.link_ends.iter().map(|e| e.ns.p50).sum();
        assert_eq!(f.floor_p50_ns, ends50 + 20_000 + 25);
        let plain = floor(&Target::Plain, &measured(vec![], cores), 25.0, 8, 10);
        assert!(plain.hops.is_empty());
        assert_eq!(plain.floor_p50_ns, 7060 + plain.handover_ns.p50 + 50);
    }

    #[test]
    fn percentiles_of_a_known_sample() {
        let mut v: Vec<u64> = (1..=100).rev().collect();
        let p = percentiles(&mut v);
        assert_eq!((p.p50, p.p99, p.max), (51, 99, 100));
        assert_eq!(percentiles(&mut []), Percentiles::default());
    }
}
