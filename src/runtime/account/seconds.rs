//! The run's latency histograms second by second, for `--hlog FILE`: while a log is asked for
//! ([`enable`]), every value the stages record into their whole-run histograms (end-to-end, each node's
//! step, each link's hop, each worker's release lateness) is also counted here, in a lock-free mirror
//! with HdrHistogram's own buckets (1 ns to 60 s, 3 significant figures). A [`Sampler`] off the real-time
//! threads (the CLI's thread, between its progress calls) reads the mirror about once a second and turns
//! what came since its last reading into one interval histogram per tag.
//!
//! The stages pay one relaxed load of a flag per value while no log is asked for, and a relaxed load and
//! store of one counter when one is: each counter has one writer (a tag is recorded by one thread), so no
//! read-modify-write instruction is needed. Nothing here allocates, locks or calls the system in the loop;
//! the counters are allocated and touched by [`enable`], before the run.
//!
//! Like [`crate::runtime::account::live`], it is one process-wide mirror (a static): one run at a time.
//! A process run (`--isolation process`) shares it: the parent puts every slot's counters in one memfd
//! mapping ([`Mirror::share`], `runtime::process::seconds_map`), each worker process counts its stages'
//! values into the same mapping, and the parent's [`Sampler`] reads them there. A slot still has one
//! writer: its stage, in whichever process runs it.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::sync::OnceLock;

use hdrhistogram::Histogram;

use crate::runtime::account::metrics::{HIST_HIGH_NS, HIST_SIGFIG};
use crate::runtime::placement::NodeId;

/// Slots: the end-to-end latency, the four nodes' steps, the four links' hops (data-flow order:
/// plant->encoder first) and four workers' release lateness (a worker's slot is the first node it runs).
pub const SLOTS: usize = 13;
/// The slot of the end-to-end latency.
pub const E2E: usize = 0;
/// The first node slot (plant); the nodes follow in data-flow order.
pub const NODE0: usize = 1;
/// The first link slot (plant->encoder); the links follow in data-flow order.
pub const LINK0: usize = 5;
/// The first worker slot (the worker running the plant); a worker's is `JITTER0 + its first node's index`.
pub const JITTER0: usize = 9;

/// The mirror's bucket of `ns` (at most `HIST_HIGH_NS`): HdrHistogram's counts
/// index for a histogram of lowest value 1 and 3 significant figures (2 048 exact values, then 1 024
/// buckets per octave).
#[inline]
pub fn index(ns: u64) -> usize {
    // sub-bucket half count magnitude 10, unit magnitude 0: the leading-zero base is 64 - 0 - 10 - 1
    let bucket = 53 - (ns | 2047).leading_zeros() as usize;
    let sub = (ns >> bucket) as usize;
    (bucket << 10) + sub
}

/// The lowest value of bucket `i` (the inverse of [`index`]).
pub fn value_at(i: usize) -> u64 {
    let b = i >> 10;
    if b == 0 {
        return i as u64;
    }
    (((i & 1023) + 1024) as u64) << (b - 1)
}

/// Counters per slot: enough for [`HIST_HIGH_NS`].
fn buckets() -> usize {
    index(HIST_HIGH_NS) + 1
}

/// Counters of every slot, one after the other: what a shared mirror's region holds ([`Mirror::share`]).
pub fn shared_len() -> usize {
    SLOTS * buckets()
}

/// Counters per slot, each with one writer; a disabled mirror counts nothing.
#[derive(Debug)]
pub struct Mirror {
    enabled: AtomicBool,
    counts: [OnceLock<Box<[AtomicU64]>>; SLOTS],
    /// Every slot's counters in one region shared between processes, when a process run shares it.
    shared: OnceLock<&'static [AtomicU64]>,
}

impl Default for Mirror {
    fn default() -> Self {
        Self::new()
    }
}

impl Mirror {
    /// A disabled mirror with no counters yet.
    pub const fn new() -> Mirror {
        Mirror {
            enabled: AtomicBool::new(false),
            counts: [const { OnceLock::new() }; SLOTS],
            shared: OnceLock::new(),
        }
    }

    /// Counts from now on into `region` ([`shared_len`] counters, slot after slot: a mapping every
    /// process of a run maps) instead of this process's own counters. Once per process: `false` when
    /// another region or a region of another length was given before (nothing changes then).
    pub fn share(&self, region: &'static [AtomicU64]) -> bool {
        if region.len() != shared_len() {
            return false;
        }
        std::ptr::eq(*self.shared.get_or_init(|| region), region)
    }

    /// The counters of `slot`: the shared region's when there is one, else this process's (none before
    /// the first [`Mirror::enable`]).
    #[inline]
    fn slot(&self, slot: usize) -> Option<&[AtomicU64]> {
        match self.shared.get() {
            Some(all) => all.get(slot * buckets()..(slot + 1) * buckets()),
            None => self.counts.get(slot).and_then(OnceLock::get).map(|c| &**c),
        }
    }

    /// Allocates (the first time, unless shared), zeroes and touches every counter, then counts. Not
    /// during a run.
    pub fn enable(&self) {
        if self.shared.get().is_none() {
            for slot in &self.counts {
                slot.get_or_init(|| (0..buckets()).map(|_| AtomicU64::new(0)).collect());
            }
        }
        for slot in 0..SLOTS {
            for a in self.slot(slot).into_iter().flatten() {
                a.store(0, Relaxed);
            }
        }
        self.enabled.store(true, Relaxed);
    }

    /// Counts from now on, into the shared region the parent zeroed (a worker process of a run whose
    /// parent enabled the mirror): nothing is zeroed here.
    pub fn enable_shared(&self) {
        if self.shared.get().is_some() {
            self.enabled.store(true, Relaxed);
        }
    }

    /// Whether it counts (a run with `--hlog` is going on).
    pub fn is_enabled(&self) -> bool {
        self.enabled.load(Relaxed)
    }

    /// Stops counting.
    pub fn disable(&self) {
        self.enabled.store(false, Relaxed);
    }

    /// Counts `ns` in `slot`, saturated to `HIST_HIGH_NS` (0 has a bucket of its own, as in a
    /// histogram: a hop recorded as 0 is counted as 0). One thread writes a slot.
    #[inline]
    pub fn count(&self, slot: usize, ns: u64) {
        if self.enabled.load(Relaxed) {
            if let Some(c) = self.slot(slot) {
                if let Some(a) = c.get(index(ns.min(HIST_HIGH_NS))) {
                    a.store(a.load(Relaxed).wrapping_add(1), Relaxed);
                }
            }
        }
    }
}

/// The process's mirror, which the stages count into.
pub static MIRROR: Mirror = Mirror::new();

/// Allocates, zeroes and touches the process's counters, then lets the stages count (a run whose log is
/// asked for starts). Call before the run, never during one.
pub fn enable() {
    MIRROR.enable();
}

/// Stops the stages counting (the run ended).
pub fn disable() {
    MIRROR.disable();
}

#[inline]
fn count(slot: usize, ns: u64) {
    MIRROR.count(slot, ns);
}

/// A node's step took `ns` (what its stage records into its compute histogram, 0 as 1 ns as there).
#[inline]
pub fn node(node: NodeId, ns: u64) {
    count(NODE0 + node.index(), ns.max(1));
}

/// A D/A value latched `ns` after its sample (what the plant records into its end-to-end histogram, 0
/// as 1 ns as there).
#[inline]
pub fn e2e(ns: u64) {
    count(E2E, ns.max(1));
}

/// Link `i` (data-flow order) recorded a hop of `ns` (what its receiver records into its hop histogram).
/// Its signature is the channels' hop hook's.
#[inline]
pub fn hop(i: usize, ns: u64) {
    if i < 4 {
        count(LINK0 + i, ns);
    }
}

/// The worker whose first node is `first` began a released period `ns` after its release (0 as 1 ns,
/// as its histogram records it).
#[inline]
pub fn jitter(first: NodeId, ns: u64) {
    count(JITTER0 + first.index(), ns.max(1));
}

/// One slot's histogram since the sampler's last reading.
#[derive(Debug, Clone)]
pub struct Slice {
    /// The slot ([`E2E`], `NODE0 + i`, `LINK0 + i`, `JITTER0 + i`).
    pub slot: usize,
    /// What came since the last reading (1 ns .. 60 s, 3 significant figures, as the report's).
    pub hist: Histogram<u64>,
}

/// Reads the mirror off the real-time threads and hands out what came since its last reading.
#[derive(Debug)]
pub struct Sampler {
    seen: Vec<Vec<u64>>,
}

impl Default for Sampler {
    fn default() -> Self {
        Self::new()
    }
}

impl Sampler {
    /// A sampler that has seen nothing (make it after [`enable`]).
    pub fn new() -> Sampler {
        Sampler {
            seen: vec![vec![0; buckets()]; SLOTS],
        }
    }

    /// Each slot's histogram of what came into the process's mirror since the last call (every slot,
    /// empty ones too). Allocates: never call it from the loop.
    pub fn take(&mut self) -> Vec<Slice> {
        self.take_from(&MIRROR)
    }

    /// [`Sampler::take`] from `mirror`.
    pub fn take_from(&mut self, mirror: &Mirror) -> Vec<Slice> {
        let mut out = Vec::with_capacity(SLOTS);
        for (slot, seen) in self.seen.iter_mut().enumerate() {
            let mut hist = Histogram::new_with_bounds(1, HIST_HIGH_NS, HIST_SIGFIG)
                .expect("constant histogram bounds are valid");
            if let Some(c) = mirror.slot(slot) {
                for (i, (a, s)) in c.iter().zip(seen.iter_mut()).enumerate() {
                    let now = a.load(Relaxed);
                    let d = now.wrapping_sub(*s);
                    if d > 0 {
                        hist.saturating_record_n(value_at(i), d);
                        *s = now;
                    }
                }
            }
            out.push(Slice { slot, hist });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mirror's buckets are HdrHistogram's: a value's bucket starts at the histogram's lowest
    /// equivalent value, and the next bucket starts past its highest.
    #[test]
    fn buckets_are_hdrhistograms() {
        let h = Histogram::<u64>::new_with_bounds(1, HIST_HIGH_NS, HIST_SIGFIG).unwrap();
        let mut v = 1u64;
        while v <= HIST_HIGH_NS {
            for x in [v, v + 1, v.saturating_mul(3) / 2, v * 2 - 1] {
                let x = x.min(HIST_HIGH_NS);
                let i = index(x);
                assert_eq!(value_at(i), h.lowest_equivalent(x), "{x}");
                assert_eq!(value_at(i + 1), h.highest_equivalent(x) + 1, "{x}");
            }
            v *= 2;
        }
        assert!(index(HIST_HIGH_NS) < buckets());
        for i in 0..buckets() {
            assert_eq!(index(value_at(i)), i);
        }
        assert_eq!(index(0), 0);
        assert_eq!(index(1), 1);
    }

    /// Each reading holds what came since the one before, and the readings add up to what was counted.
    #[test]
    fn readings_are_what_came_since_the_last() {
        let m = Mirror::new();
        m.count(E2E, 5);
        assert!(m.slot(E2E).is_none(), "counted before enable");
        m.enable();
        let mut s = Sampler::new();
        for v in [0u64, 1, 2_500, 2_501, 7_000_000, u64::MAX] {
            m.count(E2E, v);
        }
        m.count(LINK0 + 3, 40_000);
        let a = s.take_from(&m);
        assert_eq!(a.len(), SLOTS);
        assert_eq!(a[E2E].hist.len(), 6);
        assert_eq!(a[E2E].hist.count_at(0), 1, "0 has its bucket");
        assert_eq!(
            a[E2E].hist.max(),
            a[E2E].hist.highest_equivalent(HIST_HIGH_NS)
        );
        assert_eq!(a[LINK0 + 3].hist.len(), 1);
        assert!(a[NODE0].hist.is_empty());
        m.count(E2E, 2_500);
        m.disable();
        m.count(E2E, 2_500);
        let b = s.take_from(&m);
        assert_eq!(
            b[E2E].hist.len(),
            1,
            "only what came since, and nothing once disabled"
        );
        assert!(b[LINK0 + 3].hist.is_empty());
        let mut whole = a[E2E].hist.clone();
        whole.add(&b[E2E].hist).unwrap();
        let mut want = Histogram::<u64>::new_with_bounds(1, HIST_HIGH_NS, HIST_SIGFIG).unwrap();
        for v in [0u64, 1, 2_500, 2_501, 7_000_000, HIST_HIGH_NS, 2_500] {
            want.record(v).unwrap();
        }
        assert_eq!(whole, want);
    }

    /// A shared region (as two processes map it: here two mirrors over the same counters) holds what
    /// both count, each its own slots, and the sampler of the one that enabled it reads it all.
    #[test]
    fn two_mirrors_sharing_a_region_count_into_it_and_one_sampler_reads_both() {
        let region: &'static [AtomicU64] = Box::leak(
            (0..shared_len())
                .map(|_| AtomicU64::new(7))
                .collect::<Box<[AtomicU64]>>(),
        );
        let parent = Mirror::new();
        let worker = Mirror::new();
        assert!(parent.share(region) && worker.share(region));
        assert!(parent.share(region), "the same region again");
        let other: &'static [AtomicU64] = Box::leak(
            (0..shared_len())
                .map(|_| AtomicU64::new(0))
                .collect::<Box<[AtomicU64]>>(),
        );
        assert!(!parent.share(other), "another region is refused");
        assert!(
            !Mirror::new().share(&other[1..]),
            "a region of another length is refused"
        );
        worker.enable_shared();
        worker.count(E2E, 3);
        assert_eq!(
            region[index(3)].load(Relaxed),
            8,
            "the worker counts into the region"
        );
        parent.enable();
        assert!(
            region.iter().all(|a| a.load(Relaxed) == 0),
            "the parent's enable zeroes the region"
        );
        let mut s = Sampler::new();
        worker.count(E2E, 2_500);
        worker.count(LINK0 + 1, 900);
        parent.count(NODE0 + 2, 40);
        let a = s.take_from(&parent);
        assert_eq!(a[E2E].hist.len(), 1);
        assert_eq!(a[E2E].hist.max(), a[E2E].hist.highest_equivalent(2_500));
        assert_eq!(a[LINK0 + 1].hist.len(), 1);
        assert_eq!(a[NODE0 + 2].hist.len(), 1);
        assert!(
            parent.counts.iter().all(|c| c.get().is_none()),
            "no counters of its own"
        );
    }
}
