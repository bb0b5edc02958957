//! The instants a timeline needs (`run --timeline`) and the flight recorder's breaks (`--break-*`): per
//! worker and per stage, each period's stamps, kept in preallocated rings of the last periods.
//!
//! What is kept, each in a [`Ring`] keyed by period (or, for the D/A values, by sample):
//! - each worker's periods ([`Period`]): release, start, end, and the gap tag its gap log gave it;
//! - each stage's steps ([`Step`]): start and end, its input's sample and the instant it was taken off its
//!   link, the sample it sent (at its step's end), and for the plant the interval it integrated;
//! - the plant's D/A values by sample ([`Latch`]): sent, received, latched.
//!
//! Writing a stamp is a few stores into a slot allocated (and touched) before the run: no allocation,
//! lock or system call. Off (no `--timeline`, no `--break-*`), every hook is an `Option` that is `None`,
//! checked once per step. Lockstep keeps none: its stamps would be the clock readings of a run in
//! virtual time, which have no releases or deadlines to lie in; the command line refuses a timeline of
//! a lockstep run.
//!
//! The flight recorder ([`Watch`]): the plant checks each sample's deadline `d + 2` periods after it
//! (`d` the D/A board's depth) and each latch's latency as it lands, O(1) a period. A sample that broke
//! is announced (an atomic store with release ordering); each ring, at its next write past the break's
//! window, copies the window into a slot of its own, preallocated for the `K` breaks (once per break:
//! `N` entries); the last break asks every worker to stop a little later, as Ctrl-C's stop does.

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

use crate::runtime::account::causes::touch_pages;

/// "None" in a stamp's field (no input, nothing sent, not latched).
pub const NONE: u64 = u64::MAX;

/// The most periods a timeline keeps (`--timeline-periods`): 100 000 periods, some 50 bytes each per stage
/// and per worker.
pub const MAX_TIMELINE_PERIODS: u64 = 100_000;

/// The most periods a break keeps (`--break-periods`).
pub const MAX_BREAK_PERIODS: u64 = 10_000;

/// The largest latency threshold of a break (`--break-latency-ns`), ns: 1 s. The rings keep the periods
/// the check waits for a late sample's latch, as many as the threshold holds.
pub const MAX_BREAK_LATENCY_NS: u64 = 1_000_000_000;

/// The most breaks a run keeps (`--break-count`).
pub const MAX_BREAK_COUNT: u64 = 16;

/// Periods a break's timeline holds after the sample that broke (its frames reach the D/A board within
/// 3 periods, pipelined).
pub const BREAK_AFTER: u64 = 8;

/// Periods before a sample that a gap may lie and still be named the cause the loop sees for its miss.
pub const GAP_LOOKBACK: u64 = 16;

/// A miss's cause, as a break filter names it (`--break-on-miss own,os`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// The loop's own work: a stretch of its own, not a full link's refusal.
    Own,
    /// The OS switched the worker out or faulted it.
    Os,
    /// Nothing the guest can see.
    Host,
    /// No gap logged near it.
    Unexplained,
    /// The loop's own work: a link it sends on was full (last, so the others keep the index a process
    /// run's stamps carry them by).
    OwnFullLink,
}

impl Cause {
    /// Every cause, in the order of their bits.
    pub const ALL: [Cause; 5] = [
        Cause::Own,
        Cause::Os,
        Cause::Host,
        Cause::Unexplained,
        Cause::OwnFullLink,
    ];

    /// `own`, `os`, `host`, `unexplained`, `own_full_link`.
    pub fn name(self) -> &'static str {
        match self {
            Cause::Own => "own",
            Cause::Os => "os",
            Cause::Host => "host",
            Cause::Unexplained => "unexplained",
            Cause::OwnFullLink => "own_full_link",
        }
    }

    /// The cause of that name.
    pub fn parse(s: &str) -> Option<Cause> {
        Cause::ALL.into_iter().find(|c| c.name() == s)
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }

    /// The bits a filter naming `self` breaks on: `own` is the loop's own work of either kind (a full
    /// link's refusal included, as the counts' `own` is), `own_full_link` only the full links.
    fn filter_bits(self) -> u8 {
        match self {
            Cause::Own => Cause::Own.bit() | Cause::OwnFullLink.bit(),
            c => c.bit(),
        }
    }

    /// Whether the loop's own work, of either kind.
    fn is_own(self) -> bool {
        matches!(self, Cause::Own | Cause::OwnFullLink)
    }

    /// The cause of a gap tag ([`Tag`](crate::runtime::account::causes::Tag) as `u8`), if it is one.
    pub fn of_tag(tag: u8) -> Option<Cause> {
        match tag {
            1 => Some(Cause::Own),
            5 => Some(Cause::OwnFullLink),
            2 => Some(Cause::Os),
            3 => Some(Cause::Host),
            _ => None,
        }
    }
}

/// Which periods a timeline keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimelineWindow {
    /// How many periods.
    pub periods: u64,
    /// From this period on (none: the last ones of the run).
    pub from: Option<u64>,
}

impl TimelineWindow {
    /// Its part of `all` (a run's whole window): `periods` from `from`, or the last `periods`.
    pub fn cut(&self, all: Window) -> Window {
        match (self.from, all.span()) {
            (Some(f), _) => all.between(f, f + self.periods - 1),
            (None, Some((_, hi))) => {
                let lo = (hi + 1).saturating_sub(self.periods);
                all.between(lo, hi)
            }
            (None, None) => all,
        }
    }
}

/// What breaks the run, and what it keeps of each break.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BreakSpec {
    /// A sample whose sample-to-latch latency exceeds this, ns.
    pub latency_ns: Option<u64>,
    /// A missed deadline of one of these causes (empty: any cause; none: misses do not break).
    pub on_miss: Option<Vec<Cause>>,
    /// Periods each break keeps (its timeline ends [`BREAK_AFTER`] periods after the sample).
    pub periods: u64,
    /// Breaks to keep: the run stops after the last.
    pub count: u64,
}

/// The stamps a run is asked to keep.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StampSpec {
    /// `--timeline`: the periods of its file.
    pub timeline: Option<TimelineWindow>,
    /// `--break-*`.
    pub breaks: Option<BreakSpec>,
}

impl StampSpec {
    /// Slots of each ring: the timeline's periods, or a break's with room for its detection, which may
    /// come up to `periods` periods after its sample (a miss whose cause is still to be logged), or the
    /// periods of its latency threshold.
    pub fn ring_len(&self, depth: u64, ts_ns: u64) -> usize {
        let t = self.timeline.map_or(0, |w| w.periods);
        let b = self.breaks.as_ref().map_or(0, |b| {
            2 * b.periods + BREAK_AFTER + depth + 2 + latency_periods(b.latency_ns, depth, ts_ns)
        });
        t.max(b).max(1) as usize
    }
}

/// Periods after its sample at which a sample not latched yet has a latency past `latency_ns` (at least
/// `depth + 2`, past the deadline and the D/A frame's flight); 0 without a threshold.
fn latency_periods(latency_ns: Option<u64>, depth: u64, ts_ns: u64) -> u64 {
    latency_ns.map_or(0, |l| {
        (l.min(MAX_BREAK_LATENCY_NS).div_ceil(ts_ns.max(1))).max(depth + 1) + 1
    })
}

/// What one stage did in one period (clock ns, unless a name says loop time).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// Its step's start: its input taken, or its wait given up (the plant: its worker's release reading).
    pub start_ns: u64,
    /// Its step's end, which is when it sent its output.
    pub end_ns: u64,
    /// The sample instant of the input it stepped on, loop time ns ([`NONE`]: none came).
    pub input_sample_ns: u64,
    /// When that input was taken off its link ([`NONE`]: none, or held from an earlier period).
    pub taken_ns: u64,
    /// The sample instant of the output it sent at `end_ns`, loop time ns ([`NONE`]: none).
    pub sent_sample_ns: u64,
    /// The plant: the period the interval it closed began at ([`NONE`]: none, period 0, or a board).
    pub from_period: u64,
}

impl Default for Step {
    fn default() -> Self {
        Step {
            start_ns: 0,
            end_ns: 0,
            input_sample_ns: NONE,
            taken_ns: NONE,
            sent_sample_ns: NONE,
            from_period: NONE,
        }
    }
}

/// What one worker saw of one period (clock ns).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Period {
    /// Its release.
    pub release_ns: u64,
    /// When the worker began it.
    pub begin_ns: u64,
    /// When its last stage ended.
    pub end_ns: u64,
    /// The gap tag its gap log gave the period of the data its last stage worked on (0: none).
    pub gap: u8,
    /// That period (a chained board re-phased on a newer sample counts ahead of its own).
    pub data_period: u64,
}

/// One sample's D/A value at the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Latch {
    /// When the D/A board sent it, clock ns ([`NONE`]: not received).
    pub sent_ns: u64,
    /// When the plant took it off its link, clock ns ([`NONE`]: not received).
    pub received_ns: u64,
    /// When it was applied, loop time ns ([`NONE`]: not latched).
    pub latched_ns: u64,
}

impl Default for Latch {
    fn default() -> Self {
        Latch {
            sent_ns: NONE,
            received_ns: NONE,
            latched_ns: NONE,
        }
    }
}

/// The run's break state, shared by every ring (atomics; see the module's text). Integers and atomics
/// only, no pointer (`repr(C)`): a process run keeps it in a memfd mapping every worker process maps
/// (`process::stamps_back`), where each stage reads and stores it as threads do.
#[derive(Debug)]
#[repr(C)]
pub struct Watch {
    latency_ns: u64,
    latency_periods: u64,
    on_miss: u8,
    periods: u64,
    count: usize,
    depth: u64,
    stop_margin: u64,
    announced: AtomicUsize,
    /// For each break: the period past which its window is complete.
    copy_after: [AtomicU64; MAX_BREAK_COUNT as usize],
    /// For each break: the last period of its window.
    window_end: [AtomicU64; MAX_BREAK_COUNT as usize],
    /// Each worker's last 4 gaps: (data period << 8) | tag, in a ring of 4.
    gaps: [[AtomicU64; 4]; 4],
    gap_count: [AtomicU64; 4],
    stop: AtomicU64,
}

impl Watch {
    /// The state of `spec`'s breaks, for a run whose D/A board works `depth` periods behind the sample and
    /// whose stops land `stop_margin` periods ahead.
    pub fn new(spec: &BreakSpec, depth: u64, ts_ns: u64, stop_margin: u64) -> Watch {
        Watch {
            latency_ns: spec.latency_ns.unwrap_or(NONE),
            latency_periods: latency_periods(spec.latency_ns, depth, ts_ns),
            on_miss: spec.on_miss.as_ref().map_or(0, |c| {
                if c.is_empty() {
                    Cause::ALL.iter().fold(0, |m, c| m | c.bit())
                } else {
                    c.iter().fold(0, |m, c| m | c.filter_bits())
                }
            }),
            periods: spec.periods,
            count: spec.count.clamp(1, MAX_BREAK_COUNT) as usize,
            depth,
            stop_margin: stop_margin.max(BREAK_AFTER + 1),
            announced: AtomicUsize::new(0),
            copy_after: std::array::from_fn(|_| AtomicU64::new(NONE)),
            window_end: std::array::from_fn(|_| AtomicU64::new(NONE)),
            gaps: std::array::from_fn(|_| std::array::from_fn(|_| AtomicU64::new(NONE))),
            gap_count: std::array::from_fn(|_| AtomicU64::new(0)),
            stop: AtomicU64::new(NONE),
        }
    }

    /// Breaks announced so far.
    pub fn announced(&self) -> usize {
        self.announced.load(Ordering::Acquire)
    }

    /// The period the run should stop before, once the last break is in.
    #[inline]
    pub fn stop_at(&self) -> Option<u64> {
        let s = self.stop.load(Ordering::Relaxed);
        (s != NONE).then_some(s)
    }

    /// Worker `w` logged a gap tagged `tag` (a cause) at `period`.
    #[inline]
    fn gap(&self, w: usize, period: u64, tag: u8) {
        if let (Some(slots), Some(n)) = (self.gaps.get(w), self.gap_count.get(w)) {
            let i = n.fetch_add(1, Ordering::Relaxed) as usize % 4;
            slots[i].store((period << 8) | u64::from(tag), Ordering::Relaxed);
        }
    }

    /// The cause of the gaps logged near sample `s` so far (the loop's own first, the most recent of
    /// those; else the most recent), if any.
    #[inline]
    fn cause_near(&self, s: u64) -> Option<Cause> {
        let (lo, hi) = (s.saturating_sub(GAP_LOOKBACK), s + self.depth + 1);
        let mut best: Option<(u64, Cause)> = None;
        for slots in &self.gaps {
            for g in slots {
                let v = g.load(Ordering::Relaxed);
                if v == NONE {
                    continue;
                }
                let (p, c) = (v >> 8, Cause::of_tag((v & 0xff) as u8));
                let Some(c) = c else { continue };
                if p < lo || p > hi {
                    continue;
                }
                best = match best {
                    Some((_, b)) if b.is_own() && !c.is_own() => best,
                    Some((bp, b)) if b.is_own() == c.is_own() && bp >= p => best,
                    _ => Some((p, c)),
                };
            }
        }
        best.map(|b| b.1)
    }

    /// Announces a break of sample `s` detected in period `detected`; returns its index, or none when
    /// every break is in already. Only the plant's stage announces.
    fn announce(&self, s: u64, detected: u64) -> Option<usize> {
        let n = self.announced.load(Ordering::Relaxed);
        if n >= self.count {
            return None;
        }
        let end = s + BREAK_AFTER;
        self.window_end[n].store(end, Ordering::Relaxed);
        self.copy_after[n].store(end.max(detected), Ordering::Relaxed);
        self.announced.store(n + 1, Ordering::Release);
        if n + 1 == self.count {
            self.stop
                .store(end.max(detected) + self.stop_margin, Ordering::Relaxed);
        }
        Some(n)
    }
}

/// A ring's or the plant's hold on the run's [`Watch`]: the run's own (threads of one process) or one
/// in a mapping this process keeps for its life (a worker process of a process run).
#[derive(Debug, Clone)]
pub enum WatchRef {
    /// Made by the run, shared by its threads.
    Own(Arc<Watch>),
    /// In a shared mapping, never unmapped while this process lives.
    Mapped(&'static Watch),
}

impl std::ops::Deref for WatchRef {
    type Target = Watch;
    #[inline]
    fn deref(&self) -> &Watch {
        match self {
            WatchRef::Own(w) => w,
            WatchRef::Mapped(w) => w,
        }
    }
}

/// A ring of the last stamps, keyed by period (or sample), with a slot per break for the window it
/// froze. Allocated and touched before the run; written with no allocation.
#[derive(Debug)]
pub struct Ring<T: Copy + Default> {
    keys: Box<[u64]>,
    items: Box<[T]>,
    from: Option<u64>,
    watch: Option<WatchRef>,
    frozen_keys: Box<[u64]>,
    frozen: Box<[T]>,
    copied: usize,
}

impl<T: Copy + Default> Ring<T> {
    /// A ring of `len` slots (keeping the keys `from..from + len` if `from` is given, else the last
    /// `len` keys), with room for the breaks of `watch`.
    pub fn new(len: usize, from: Option<u64>, watch: Option<WatchRef>) -> Ring<T> {
        let mut keys = vec![NONE; len.max(1)].into_boxed_slice();
        touch_pages(&mut keys);
        let mut items = vec![T::default(); len.max(1)].into_boxed_slice();
        touch_pages(&mut items);
        let frozen_len = watch.as_ref().map_or(0, |w| w.count * w.periods as usize);
        let mut frozen_keys = vec![NONE; frozen_len].into_boxed_slice();
        touch_pages(&mut frozen_keys);
        let mut frozen = vec![T::default(); frozen_len].into_boxed_slice();
        touch_pages(&mut frozen);
        Ring {
            keys,
            items,
            from,
            watch,
            frozen_keys,
            frozen,
            copied: 0,
        }
    }

    #[inline]
    fn index(&self, key: u64) -> Option<usize> {
        let len = self.keys.len() as u64;
        match self.from {
            Some(f) if key < f || key - f >= len => None,
            Some(f) => Some((key - f) as usize),
            None => Some((key % len) as usize),
        }
    }

    /// The slot of `key`, emptied first if it held another key; none outside the kept window.
    #[inline]
    pub fn slot(&mut self, key: u64) -> Option<&mut T> {
        let i = self.index(key)?;
        if self.keys[i] != key {
            self.keys[i] = key;
            self.items[i] = T::default();
        }
        Some(&mut self.items[i])
    }

    /// `key`'s item, if the ring holds it.
    pub fn get(&self, key: u64) -> Option<&T> {
        let i = self.index(key)?;
        (self.keys[i] == key).then(|| &self.items[i])
    }

    /// Freezes the window of a break announced and complete by period `now`: one relaxed load (with
    /// acquire ordering) when there is none.
    #[inline]
    pub fn tick(&mut self, now: u64) {
        let Some(w) = self.watch.as_ref() else {
            return;
        };
        if self.copied >= w.announced.load(Ordering::Acquire) {
            return;
        }
        if now >= w.copy_after[self.copied].load(Ordering::Relaxed) {
            self.freeze();
        }
    }

    /// Copies the window of the next break into its slot.
    fn freeze(&mut self) {
        let Some(w) = self.watch.as_ref() else {
            return;
        };
        let b = self.copied;
        let n = w.periods as usize;
        let end = w.window_end[b].load(Ordering::Relaxed);
        let first = (end + 1).saturating_sub(n as u64);
        for j in 0..n {
            let key = first + j as u64;
            let slot = b * n + j;
            match self.index(key).filter(|&i| self.keys[i] == key) {
                Some(i) => {
                    self.frozen_keys[slot] = key;
                    self.frozen[slot] = self.items[i];
                }
                None => self.frozen_keys[slot] = NONE,
            }
        }
        self.copied += 1;
    }

    /// After the run: freezes the windows of the breaks announced that it had not reached.
    pub fn finish(&mut self) {
        let announced = self.watch.as_ref().map_or(0, |w| w.announced());
        while self.copied < announced {
            self.freeze();
        }
    }

    /// What it holds, in key order.
    pub fn entries(&self) -> Vec<(u64, T)> {
        let mut v: Vec<(u64, T)> = self
            .keys
            .iter()
            .zip(self.items.iter())
            .filter(|(k, _)| **k != NONE)
            .map(|(k, t)| (*k, *t))
            .collect();
        v.sort_by_key(|e| e.0);
        v
    }

    /// Breaks whose windows it froze so far (after [`Ring::finish`]: every break announced).
    pub fn frozen_count(&self) -> usize {
        self.copied
    }

    /// What break `b`'s window froze, in key order.
    pub fn frozen(&self, b: usize) -> Vec<(u64, T)> {
        let n = self.watch.as_ref().map_or(0, |w| w.periods as usize);
        let r = b * n..((b + 1) * n).min(self.frozen.len());
        self.frozen_keys[r.clone()]
            .iter()
            .zip(self.frozen[r].iter())
            .filter(|(k, _)| **k != NONE)
            .map(|(k, t)| (*k, *t))
            .collect()
    }
}

/// A board's stamps.
pub type BoardStamps = Ring<Step>;

impl Ring<Step> {
    /// A board's step in its period `k` (clock ns; the samples in loop time, none as `None`).
    #[inline]
    pub fn step(
        &mut self,
        k: u64,
        start_ns: u64,
        end_ns: u64,
        input_sample_ns: Option<u64>,
        taken_ns: Option<u64>,
        sent_sample_ns: Option<u64>,
    ) {
        if let Some(s) = self.slot(k) {
            *s = Step {
                start_ns,
                end_ns,
                input_sample_ns: input_sample_ns.unwrap_or(NONE),
                taken_ns: taken_ns.unwrap_or(NONE),
                sent_sample_ns: sent_sample_ns.unwrap_or(NONE),
                from_period: NONE,
            };
        }
        self.tick(k);
    }
}

/// A worker's stamps.
#[derive(Debug)]
pub struct WorkerStamps {
    /// Its periods.
    pub ring: Ring<Period>,
    /// Its index in the placement.
    pub worker: usize,
}

impl WorkerStamps {
    /// Period `k` of the worker (after its gap log's), and the stop the last break asks for, if any.
    #[inline]
    pub fn period(&mut self, k: u64, p: Period) -> Option<u64> {
        if let Some(s) = self.ring.slot(k) {
            *s = p;
        }
        let watch = self.ring.watch.as_ref()?;
        if Cause::of_tag(p.gap).is_some() {
            watch.gap(self.worker, p.data_period, p.gap);
        }
        let stop = watch.stop_at();
        self.ring.tick(k);
        stop
    }
}

/// How a sample broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BreakKind {
    /// It missed its deadline.
    Miss,
    /// Its sample-to-latch latency passed the threshold: the latency, ns (none: not latched yet when
    /// the loop saw it, the threshold's periods after the sample).
    Latency(Option<u64>),
}

/// One break.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Break {
    /// The sample (its period) that broke.
    pub sample: u64,
    /// The plant's period in which the loop saw it.
    pub detected: u64,
    /// How it broke.
    pub kind: BreakKind,
    /// The cause the loop saw then (the gaps logged near it; none: no gap near it yet).
    pub seen: Option<Cause>,
}

/// The plant's stamps: its steps, its D/A values by sample, and the break checks.
#[derive(Debug)]
pub struct PlantStamps {
    /// Its steps.
    pub steps: Ring<Step>,
    /// The D/A values, by sample.
    pub latches: Ring<Latch>,
    watch: Option<WatchRef>,
    ts_ns: u64,
    next_check: u64,
    pending: Option<(u64, u64)>,
    last_break: Option<u64>,
    /// The breaks it announced (capacity reserved before the run).
    pub breaks: Vec<Break>,
}

impl PlantStamps {
    /// The plant's stamps in rings of `len`, for a run of period `ts_ns`.
    pub fn new(len: usize, from: Option<u64>, watch: Option<WatchRef>, ts_ns: u64) -> Self {
        let count = watch.as_ref().map_or(0, |w| w.count);
        PlantStamps {
            steps: Ring::new(len, from, watch.clone()),
            latches: Ring::new(len, from, watch.clone()),
            watch,
            ts_ns: ts_ns.max(1),
            next_check: 0,
            pending: None,
            last_break: None,
            breaks: Vec::with_capacity(count),
        }
    }

    /// Whether a break may start at sample `s`: breaks left, and `s` past the last one's window.
    #[inline]
    fn open(breaks: &[Break], last_break: Option<u64>, w: &Watch, s: u64) -> bool {
        breaks.len() < w.count && last_break.is_none_or(|b| s >= b + w.periods)
    }

    /// Announces the break of sample `s` (`breaks` has room for every break: reserved before the run).
    fn announce(breaks: &mut Vec<Break>, last_break: &mut Option<u64>, w: &Watch, brk: Break) {
        if breaks.len() < breaks.capacity() && w.announce(brk.sample, brk.detected).is_some() {
            breaks.push(brk);
            *last_break = Some(brk.sample);
        }
    }

    /// The plant's period `k` (real time): its step from `start_ns` to `end_ns` (sending sample `k`),
    /// closing the interval from period `prev`; then the deadline check of the samples `d + 2` periods
    /// back against `on_time` (a bit per sample, the plant stage's), and the
    /// decision on a miss waiting for its cause.
    #[inline]
    pub fn period(
        &mut self,
        k: u64,
        prev: Option<u64>,
        start_ns: u64,
        end_ns: u64,
        on_time: &[u64],
    ) {
        let sent = k * self.ts_ns;
        if let Some(s) = self.steps.slot(k) {
            *s = Step {
                start_ns,
                end_ns,
                input_sample_ns: NONE,
                taken_ns: NONE,
                sent_sample_ns: sent,
                from_period: prev.unwrap_or(NONE),
            };
        }
        self.steps.tick(k);
        self.latches.tick(k);
        let Some(w) = self.watch.as_deref() else {
            return;
        };
        // a sample not latched the threshold's periods after it: its latency is past the threshold
        // (one latched with a latency past it breaks as it latches, [`PlantStamps::latched`])
        if let Some(s) = (w.latency_ns != NONE)
            .then(|| k.checked_sub(w.latency_periods))
            .flatten()
        {
            let latched = self.latches.get(s).is_some_and(|l| l.latched_ns != NONE);
            if !latched && Self::open(&self.breaks, self.last_break, w, s) {
                let brk = Break {
                    sample: s,
                    detected: k,
                    kind: BreakKind::Latency(None),
                    seen: w.cause_near(s),
                };
                Self::announce(&mut self.breaks, &mut self.last_break, w, brk);
            }
        }
        if w.on_miss == 0 {
            return;
        }
        if let Some(upto) = k.checked_sub(w.depth + 2) {
            while self.next_check <= upto {
                let s = self.next_check;
                self.next_check += 1;
                let on = usize::try_from(s / 64)
                    .ok()
                    .and_then(|i| on_time.get(i))
                    .is_some_and(|b| b >> (s % 64) & 1 == 1);
                if !on && self.pending.is_none() && Self::open(&self.breaks, self.last_break, w, s)
                {
                    // decided when a gap near it is logged, or unexplained after `periods`
                    self.pending = Some((s, k + w.periods));
                }
            }
        }
        if let Some((s, until)) = self.pending {
            let seen = w.cause_near(s);
            if seen.is_some() || k >= until {
                self.pending = None;
                let cause = seen.unwrap_or(Cause::Unexplained);
                if w.on_miss & cause.bit() != 0 && Self::open(&self.breaks, self.last_break, w, s) {
                    let brk = Break {
                        sample: s,
                        detected: k,
                        kind: BreakKind::Miss,
                        seen,
                    };
                    Self::announce(&mut self.breaks, &mut self.last_break, w, brk);
                }
            }
        }
    }

    /// The D/A value of sample instant `sample_ns` (loop time), sent at `sent_ns`, taken off the link at
    /// `now_ns` (clock).
    #[inline]
    pub fn received(&mut self, sample_ns: u64, sent_ns: u64, now_ns: u64) {
        if let Some(l) = self.latches.slot(sample_ns / self.ts_ns) {
            l.sent_ns = sent_ns;
            l.received_ns = now_ns;
        }
    }

    /// The D/A value of sample instant `sample_ns` applied at `applied_ns` (both loop time), in the
    /// plant's period `k`; a latency past the threshold breaks.
    #[inline]
    pub fn latched(&mut self, sample_ns: u64, applied_ns: u64, k: u64) {
        let s = sample_ns / self.ts_ns;
        if let Some(l) = self.latches.slot(s) {
            l.latched_ns = applied_ns;
        }
        let Some(w) = self.watch.as_deref() else {
            return;
        };
        let latency = applied_ns.saturating_sub(sample_ns);
        if w.latency_ns != NONE
            && latency > w.latency_ns
            && Self::open(&self.breaks, self.last_break, w, s)
        {
            let brk = Break {
                sample: s,
                detected: k,
                kind: BreakKind::Latency(Some(latency)),
                seen: w.cause_near(s),
            };
            Self::announce(&mut self.breaks, &mut self.last_break, w, brk);
        }
    }

    /// After the run: freezes what the rings had not.
    pub fn finish(&mut self) {
        self.steps.finish();
        self.latches.finish();
    }
}

/// The stamps of a run, made before it: the plant's, each board's, each worker's, and the break state.
#[derive(Debug)]
pub struct StampSet {
    /// The plant's (lent to its stage while the run lasts: `Stages::swap_stamps`).
    pub plant: Option<Box<PlantStamps>>,
    /// The encoder, control and D/A boards' (lent likewise).
    pub boards: [Option<Box<BoardStamps>>; 3],
    /// Each worker's.
    pub workers: Vec<WorkerStamps>,
}

impl StampSet {
    /// The stamps `spec` asks for, for `workers` workers, a D/A board `depth` periods behind, periods of
    /// `ts_ns`, and stops landing `stop_margin` periods ahead.
    pub fn new(
        spec: &StampSpec,
        workers: usize,
        depth: u64,
        ts_ns: u64,
        stop_margin: u64,
    ) -> StampSet {
        let watch = spec
            .breaks
            .as_ref()
            .map(|b| WatchRef::Own(Arc::new(Watch::new(b, depth, ts_ns, stop_margin))));
        StampSet::with_watch(spec, workers, depth, ts_ns, watch)
    }

    /// [`StampSet::new`] with the break state `watch` made elsewhere (a process run's, in a mapping
    /// every worker process shares; none without `--break-*`).
    pub fn with_watch(
        spec: &StampSpec,
        workers: usize,
        depth: u64,
        ts_ns: u64,
        watch: Option<WatchRef>,
    ) -> StampSet {
        let len = spec.ring_len(depth, ts_ns);
        let from = spec.timeline.and_then(|t| t.from);
        StampSet {
            plant: Some(Box::new(PlantStamps::new(len, from, watch.clone(), ts_ns))),
            boards: std::array::from_fn(|_| Some(Box::new(Ring::new(len, from, watch.clone())))),
            workers: (0..workers)
                .map(|w| WorkerStamps {
                    ring: Ring::new(len, from, watch.clone()),
                    worker: w,
                })
                .collect(),
        }
    }
}

/// The stamps of some periods, as the exports read them.
#[derive(Debug, Clone, Default)]
pub struct Window {
    /// Each worker's periods.
    pub workers: Vec<Vec<(u64, Period)>>,
    /// Each node's steps (plant, encoder, control, dac).
    pub steps: [Vec<(u64, Step)>; 4],
    /// The D/A values by sample.
    pub latches: Vec<(u64, Latch)>,
}

impl Window {
    /// The window's periods' keys, least and greatest (none: empty).
    pub fn span(&self) -> Option<(u64, u64)> {
        let keys = self
            .workers
            .iter()
            .flatten()
            .map(|e| e.0)
            .chain(self.steps.iter().flatten().map(|e| e.0));
        keys.fold(None, |acc, k| match acc {
            None => Some((k, k)),
            Some((lo, hi)) => Some((lo.min(k), hi.max(k))),
        })
    }

    /// Only the periods `lo..=hi` of it.
    pub fn between(mut self, lo: u64, hi: u64) -> Window {
        for w in &mut self.workers {
            w.retain(|e| e.0 >= lo && e.0 <= hi);
        }
        for s in &mut self.steps {
            s.retain(|e| e.0 >= lo && e.0 <= hi);
        }
        self.latches.retain(|e| e.0 >= lo && e.0 <= hi);
        self
    }
}

/// What the stamps of a run give after it: the timeline's window, each break's, and what they need to
/// be read (the run's release of period 0 on the clock, its period, its workers).
#[derive(Debug, Clone)]
pub struct Recorded {
    /// The clock reading of period 0's release, ns.
    pub t0_ns: u64,
    /// The sampling period, ns.
    pub ts_ns: u64,
    /// Each node's depth (plant, encoder, control, dac).
    pub depth: [u64; 4],
    /// Each worker's nodes (in data-flow order) and core.
    pub workers: Vec<(Vec<crate::runtime::placement::NodeId>, Option<usize>)>,
    /// The timeline's periods (none: no `--timeline`).
    pub timeline: Option<Window>,
    /// Each break and its window.
    pub breaks: Vec<(Break, Window)>,
    /// The misses of the samples in the windows, with the cause the run's attribution charged each to.
    pub misses: Vec<(u64, &'static str)>,
    /// Each link's name (link `i` from node `i` to node `i + 1`).
    pub links: [&'static str; 4],
    /// Each worker's process id in a process run (`--isolation process`; none: the workers are threads
    /// of one process).
    pub pids: Option<Vec<u32>>,
}

impl StampSet {
    /// After the run (every worker joined): the windows, `spec`'s timeline and each break's.
    pub fn into_windows(self, spec: &StampSpec) -> (Option<Window>, Vec<(Break, Window)>) {
        let (Some(mut plant), [Some(mut b0), Some(mut b1), Some(mut b2)]) =
            (self.plant, self.boards)
        else {
            return (None, Vec::new());
        };
        let mut workers = self.workers;
        plant.finish();
        for b in [&mut b0, &mut b1, &mut b2] {
            b.finish();
        }
        for w in &mut workers {
            w.ring.finish();
        }
        let timeline = spec.timeline.map(|t| {
            let all = Window {
                workers: workers.iter().map(|w| w.ring.entries()).collect(),
                steps: [
                    plant.steps.entries(),
                    b0.entries(),
                    b1.entries(),
                    b2.entries(),
                ],
                latches: plant.latches.entries(),
            };
            t.cut(all)
        });
        let breaks = plant
            .breaks
            .iter()
            .enumerate()
            .map(|(b, brk)| {
                (
                    *brk,
                    Window {
                        workers: workers.iter().map(|w| w.ring.frozen(b)).collect(),
                        steps: [
                            plant.steps.frozen(b),
                            b0.frozen(b),
                            b1.frozen(b),
                            b2.frozen(b),
                        ],
                        latches: plant.latches.frozen(b),
                    },
                )
            })
            .collect();
        (timeline, breaks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(count: u64, periods: u64) -> BreakSpec {
        BreakSpec {
            latency_ns: Some(5_000),
            on_miss: Some(Vec::new()),
            periods,
            count,
        }
    }

    /// The ring keeps the last keys, or the keys from its start; a slot taken by a newer key is emptied.
    #[test]
    fn a_ring_keeps_the_last_keys_or_those_from_its_start() {
        let mut r: Ring<Period> = Ring::new(4, None, None);
        for k in 0..10 {
            r.slot(k).unwrap().begin_ns = k;
        }
        assert_eq!(
            r.entries().iter().map(|e| e.0).collect::<Vec<_>>(),
            [6, 7, 8, 9]
        );
        assert_eq!(r.get(5), None);
        let mut f: Ring<Period> = Ring::new(4, Some(3), None);
        for k in 0..10 {
            if let Some(s) = f.slot(k) {
                s.begin_ns = k;
            }
        }
        assert_eq!(
            f.entries().iter().map(|e| e.0).collect::<Vec<_>>(),
            [3, 4, 5, 6]
        );
    }

    /// A miss at sample 40 with a host gap logged at 40 on another worker breaks at 40; the window froze
    /// by each ring holds 40 and the periods before it, and the last break asks for a stop.
    #[test]
    fn a_miss_breaks_at_its_sample_with_the_cause_seen_and_its_window_frozen() {
        let s = StampSpec {
            timeline: None,
            breaks: Some(BreakSpec {
                latency_ns: None,
                ..spec(1, 20)
            }),
        };
        let mut set = StampSet::new(&s, 2, 0, 1_000, 10);
        let mut on_time = vec![u64::MAX; 2];
        on_time[0] &= !(1 << 40);
        for k in 0..100u64 {
            let p = Period {
                release_ns: k * 1_000,
                begin_ns: k * 1_000,
                end_ns: k * 1_000 + 100,
                gap: if k == 40 { 3 } else { 0 },
                data_period: k,
            };
            set.workers[1].period(k, p);
            set.workers[0].period(k, Period { gap: 0, ..p });
            set.plant.as_mut().unwrap().period(
                k,
                k.checked_sub(1),
                k * 1_000,
                k * 1_000 + 50,
                &on_time,
            );
            set.boards[0].as_mut().unwrap().step(
                k,
                k * 1_000 + 60,
                k * 1_000 + 70,
                Some(k * 1_000),
                None,
                None,
            );
        }
        let b = set.plant.as_mut().unwrap().breaks[0];
        assert_eq!(
            (b.sample, b.kind, b.seen),
            (40, BreakKind::Miss, Some(Cause::Host))
        );
        assert_eq!(
            set.workers[0].ring.watch.as_ref().unwrap().stop_at(),
            Some(40 + BREAK_AFTER + 10)
        );
        let (_, breaks) = set.into_windows(&s);
        let (_, w) = &breaks[0];
        let keys: Vec<u64> = w.steps[0].iter().map(|e| e.0).collect();
        assert_eq!(keys, (29..=48).collect::<Vec<_>>());
        assert!(w.workers[1].iter().any(|e| e.0 == 40 && e.1.gap == 3));
    }

    /// A miss whose cause is not among the asked ones does not break; a latency past the bound does.
    #[test]
    fn a_filtered_miss_does_not_break_and_a_late_latch_does() {
        let mut b = spec(2, 10);
        b.on_miss = Some(vec![Cause::Own]);
        b.latency_ns = Some(50_000);
        let s = StampSpec {
            timeline: None,
            breaks: Some(b),
        };
        let mut set = StampSet::new(&s, 1, 0, 1_000, 10);
        let mut on_time = vec![u64::MAX; 1];
        on_time[0] &= !(1 << 5);
        for k in 0..40u64 {
            let p = Period {
                gap: if k == 5 { 2 } else { 0 },
                data_period: k,
                ..Period::default()
            };
            set.workers[0].period(k, p);
            set.plant.as_mut().unwrap().period(k, None, 0, 0, &on_time);
        }
        assert!(
            set.plant.as_mut().unwrap().breaks.is_empty(),
            "an os miss, asked for own"
        );
        set.plant.as_mut().unwrap().latched(30_000, 86_000, 36);
        assert_eq!(
            set.plant.as_mut().unwrap().breaks[0].kind,
            BreakKind::Latency(Some(56_000))
        );
    }

    /// A miss at sample 5 charged to an own stretch (tag 1) and one at 25 charged to a full link (tag 5),
    /// filtered three ways: `own_full_link` breaks at the full link only, `own` at both, `os` at neither.
    #[test]
    fn own_full_link_breaks_at_a_full_link_and_own_at_either_kind() {
        let breaks_at = |on_miss: Vec<Cause>| {
            let mut b = spec(2, 10);
            b.on_miss = Some(on_miss);
            b.latency_ns = None;
            let s = StampSpec {
                timeline: None,
                breaks: Some(b),
            };
            let mut set = StampSet::new(&s, 1, 0, 1_000, 10);
            let mut on_time = vec![u64::MAX; 1];
            on_time[0] &= !(1 << 5 | 1 << 25);
            for k in 0..60u64 {
                let gap = match k {
                    5 => 1,
                    25 => 5,
                    _ => 0,
                };
                let p = Period {
                    gap,
                    data_period: k,
                    ..Period::default()
                };
                set.workers[0].period(k, p);
                set.plant.as_mut().unwrap().period(k, None, 0, 0, &on_time);
            }
            let plant = set.plant.as_ref().unwrap();
            plant
                .breaks
                .iter()
                .map(|b| (b.sample, b.seen))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            breaks_at(vec![Cause::OwnFullLink]),
            [(25, Some(Cause::OwnFullLink))]
        );
        assert_eq!(
            breaks_at(vec![Cause::Own]),
            [(5, Some(Cause::Own)), (25, Some(Cause::OwnFullLink))]
        );
        assert!(breaks_at(vec![Cause::Os]).is_empty());
        assert_eq!(Cause::parse("own_full_link"), Some(Cause::OwnFullLink));
    }

    /// Writing the stamps allocates nothing: steps, periods, latches, the break checks and a break's copy.
    #[test]
    fn writing_stamps_allocates_nothing() {
        use super::super::counting_alloc::allocs;
        let s = StampSpec {
            timeline: Some(TimelineWindow {
                periods: 500,
                from: None,
            }),
            breaks: Some(spec(4, 50)),
        };
        let mut set = StampSet::new(&s, 2, 3, 1_000, 10);
        let on_time = vec![0u64; 64];
        let before = allocs();
        for k in 0..3_000u64 {
            let p = Period {
                gap: if k % 200 == 0 { 3 } else { 0 },
                data_period: k,
                ..Period::default()
            };
            for w in &mut set.workers {
                std::hint::black_box(w.period(k, p));
            }
            for b in set.boards.iter_mut().flatten() {
                b.step(k, k, k + 1, Some(k), Some(k), Some(k));
            }
            set.plant.as_mut().unwrap().received(k * 1_000, k, k);
            set.plant
                .as_mut()
                .unwrap()
                .latched(k * 1_000, k * 1_000 + 10_000, k);
            set.plant
                .as_mut()
                .unwrap()
                .period(k, k.checked_sub(1), k, k + 1, &on_time);
        }
        assert_eq!(allocs() - before, 0);
        assert_eq!(
            set.plant.as_mut().unwrap().breaks.len(),
            4,
            "four breaks copied on the way"
        );
    }
}
