//! What a running loop shows the live view (`run --monitor`): a lock-free snapshot the stages store
//! into once a period, with relaxed atomics, and the CLI thread reads a few times a second. Nothing here
//! allocates, locks or calls the system; while no view asks for it ([`enable`]) a stage pays one relaxed
//! load of a flag per call.
//!
//! It is one process-wide snapshot (a static): the view watches one run at a time. A process run
//! (`--isolation process`) shares it: the parent makes one mapping of a [`Live`]
//! (`runtime::process::live_map`), [`share`]s it as its own, and each worker process stores into it. Step times go into
//! coarse histograms of counts (four buckets per octave) that the view differences over its last second.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};

use deltaloop_nodes::boards::ControlBoard;

use crate::runtime::account::run_report::LatchCounters;
use crate::runtime::placement::NodeId;

/// Buckets of a step-time histogram: four per octave of ns, 0 ns to 2^64 ns.
pub const BUCKETS: usize = 256;

/// The snapshot. Zeroed memory is a valid value of it (atomics only: a mapping of zeros is one).
#[derive(Debug)]
#[repr(C)]
pub struct Live {
    enabled: AtomicBool,
    /// The last control period that produced a command.
    pub control_period: AtomicU64,
    /// The reference motor angles of that period, rad (f64 bits).
    pub q_ref: [AtomicU64; 3],
    /// The measured motor angles of that period, rad (f64 bits).
    pub q_meas: [AtomicU64; 3],
    /// The largest following error so far of each joint as a fraction of its limit (f64 bits).
    pub peak_of_limit: [AtomicU64; 3],
    /// D/A values latched by their deadline.
    pub on_time: AtomicU64,
    /// D/A values latched after their deadline.
    pub late: AtomicU64,
    /// Step times of each node (data-flow order), counts per bucket ([`bucket`]).
    pub steps: [[AtomicU64; BUCKETS]; 4],
}

/// The process's own snapshot (the one [`live`] gives unless a mapping is [`share`]d).
static OWN: Live = Live {
    enabled: AtomicBool::new(false),
    control_period: AtomicU64::new(0),
    q_ref: [const { AtomicU64::new(0) }; 3],
    q_meas: [const { AtomicU64::new(0) }; 3],
    peak_of_limit: [const { AtomicU64::new(0) }; 3],
    on_time: AtomicU64::new(0),
    late: AtomicU64::new(0),
    steps: [const { [const { AtomicU64::new(0) }; BUCKETS] }; 4],
};

/// A shared snapshot, when a process run shares one.
static SHARED: std::sync::OnceLock<&'static Live> = std::sync::OnceLock::new();

/// The snapshot the stages store into and the view reads: this process's, or the shared one.
#[inline]
pub fn live() -> &'static Live {
    SHARED.get().copied().unwrap_or(&OWN)
}

/// Stores and reads from now on in `l` (a mapping every process of a run maps) instead of this process's
/// own snapshot. Once per process: `false` when another was shared before (nothing changes then).
pub fn share(l: &'static Live) -> bool {
    std::ptr::eq(*SHARED.get_or_init(|| l), l)
}

/// Whether a view watches (the stages store).
pub fn is_enabled() -> bool {
    live().enabled.load(Relaxed)
}

/// Zeroes the snapshot and lets the stages store into it (the view's run starts).
pub fn enable() {
    let live = live();
    for a in live
        .q_ref
        .iter()
        .chain(&live.q_meas)
        .chain(&live.peak_of_limit)
    {
        a.store(0, Relaxed);
    }
    live.control_period.store(0, Relaxed);
    live.on_time.store(0, Relaxed);
    live.late.store(0, Relaxed);
    for b in live.steps.iter().flatten() {
        b.store(0, Relaxed);
    }
    live.enabled.store(true, Relaxed);
}

/// Stops the stages storing (the view's run ended).
pub fn disable() {
    live().enabled.store(false, Relaxed);
}

/// The bucket of `ns`: exact below 4 ns, then four per octave.
#[inline]
pub fn bucket(ns: u64) -> usize {
    if ns < 4 {
        return ns as usize;
    }
    let o = 63 - ns.leading_zeros() as usize; // 2..=63
    let sub = ((ns >> (o - 2)) & 3) as usize;
    4 + (o - 2) * 4 + sub
}

/// The largest value of bucket `i`, ns.
pub fn bucket_high(i: usize) -> u64 {
    if i < 4 {
        return i as u64;
    }
    let (o, sub) = ((i - 4) / 4 + 2, (i - 4) % 4);
    let low = (4 + sub as u64) << (o - 2);
    low.saturating_add((1u64 << (o - 2)) - 1)
}

/// Adds one to a counter only one thread writes (no read-modify-write instruction needed).
#[inline]
fn bump(a: &AtomicU64) {
    a.store(a.load(Relaxed).wrapping_add(1), Relaxed);
}

/// A node's step took `ns` (called by the node's stage, once a step; also counted second by second
/// for `--hlog`, [`crate::runtime::account::seconds`]).
#[inline]
pub fn step(node: NodeId, ns: u64) {
    crate::runtime::account::seconds::node(node, ns);
    let live = live();
    if live.enabled.load(Relaxed) {
        bump(&live.steps[node.index()][bucket(ns)]);
    }
}

/// The control board produced the command of period `k` (called by the control stage).
#[inline]
pub fn control(k: u64, board: &ControlBoard) {
    let live = live();
    if live.enabled.load(Relaxed) {
        let (q_ref, q_meas) = board.last_angles();
        let peak = board.peak_of_limit();
        for j in 0..3 {
            live.q_ref[j].store(q_ref[j].to_bits(), Relaxed);
            live.q_meas[j].store(q_meas[j].to_bits(), Relaxed);
            live.peak_of_limit[j].store(peak[j].to_bits(), Relaxed);
        }
        live.control_period.store(k, Relaxed);
    }
}

/// The plant latched a D/A value; `c` its counters after it (called by the plant stage).
#[inline]
pub fn latched(c: &LatchCounters) {
    let live = live();
    if live.enabled.load(Relaxed) {
        live.on_time.store(c.on_time, Relaxed);
        live.late.store(c.late, Relaxed);
    }
}

/// What `bench min-ts --monitor` shows of the benchmark besides the running loop's snapshot: which
/// configuration runs, in which round, at which Ts. Set by the benchmark's thread before each run (never
/// from the loop), read by the view's thread.
#[derive(Debug)]
pub struct BenchLive {
    /// The configuration running, its index in the benchmark's list.
    pub target: AtomicU64,
    /// 0 while the searches run; `r + 1` in round `r`.
    pub round: AtomicU64,
    /// The run's sampling period, ns.
    pub ts_ns: AtomicU64,
    /// The run's periods.
    pub cycles: AtomicU64,
    /// Runs started so far (the view takes a new value for a new run).
    pub runs: AtomicU64,
    /// Runs started so far of this configuration in its searches (its probes).
    pub probes: AtomicU64,
    /// Runs of the rounds started so far.
    pub round_runs: AtomicU64,
}

/// The benchmark's status.
pub static BENCH: BenchLive = BenchLive {
    target: AtomicU64::new(0),
    round: AtomicU64::new(0),
    ts_ns: AtomicU64::new(0),
    cycles: AtomicU64::new(0),
    runs: AtomicU64::new(0),
    probes: AtomicU64::new(0),
    round_runs: AtomicU64::new(0),
};

/// The benchmark starts a run of configuration `target` at `ts_ns` for `cycles` periods, in `round`
/// (none: a probe of its searches). Called from the benchmark's thread between runs. While a view
/// watches ([`enable`]), the loop's snapshot is zeroed for the new run.
pub fn bench_run(target: usize, round: Option<usize>, ts_ns: u64, cycles: u64) {
    let t = target as u64;
    match round {
        None => {
            if BENCH.target.load(Relaxed) != t || BENCH.round.load(Relaxed) != 0 {
                BENCH.probes.store(0, Relaxed);
            }
            BENCH.probes.fetch_add(1, Relaxed);
            BENCH.round.store(0, Relaxed);
        }
        Some(r) => {
            BENCH.round.store(r as u64 + 1, Relaxed);
            BENCH.round_runs.fetch_add(1, Relaxed);
        }
    }
    BENCH.target.store(t, Relaxed);
    BENCH.ts_ns.store(ts_ns, Relaxed);
    BENCH.cycles.store(cycles, Relaxed);
    if is_enabled() {
        enable();
    }
    BENCH.runs.fetch_add(1, Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value falls in a bucket whose bounds hold it, and the buckets are in order.
    #[test]
    fn buckets_hold_their_values() {
        for v in (0..5000u64).chain([1 << 20, (1 << 20) + 1, 123_456_789, u64::MAX]) {
            let i = bucket(v);
            assert!(i < BUCKETS, "{v}");
            assert!(bucket_high(i) >= v, "{v} in {i} (high {})", bucket_high(i));
            if i > 0 {
                assert!(bucket_high(i - 1) < v, "{v} in {i}");
            }
        }
    }
}
