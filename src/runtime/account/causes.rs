//! Every miss has a cause: each worker logs the gaps it sees (a period that started late, ended past its
//! deadline, or worked past its budget), classifies each gap once, after the period's work (never on the
//! period's critical path), and after the run every missed deadline is charged to the gap that caused it.
//!
//! Causes (see `docs/runtime.md`, "Causes"):
//! * `own`: the loop's own busy time past its budget: the worker's work (the sum of its stages' compute
//!   times, which exclude the waits for input) stayed above the period over the last
//!   [`RECENT`] periods, so no single interference explains it; or a send refused by a full link while
//!   no gap explains why its receiver fell behind (the link's capacity is then the reason; a full link
//!   while a worker was in a gap or still behind one is that gap's consequence);
//! * `os`: the worker was switched out or faulted: `getrusage(RUSAGE_THREAD)` counted an involuntary
//!   context switch or a page fault since the previous reading;
//! * `host`: nothing the guest can see explains the gap (the hypervisor took the vCPU, an SMI, or what no
//!   counter caught; steal where it is reported is shown beside it in the noise summary);
//! * `peer`: with worker processes, a miss after a worker process died or hung (was stopped): every
//!   sample goes round the whole ring, so each one whose window reaches past the fault's period needed
//!   the process that is gone (its full or abandoned links included); it is the peer's, not `own`;
//! * `unexplained`: a missed deadline with no gap logged in its window on any worker (the attribution
//!   could not place it; it should be near zero).
//!
//! Downstream periods (a catch-up's back-to-back late periods, a board late because its input came late,
//! the periods a skip jumped over) are tagged as such and charged to the gap they follow.

use serde::Serialize;

use crate::runtime::host::procstat::Rusage;

/// Periods over which the worker's work must stay above the budget for a gap to be its own.
pub const RECENT: usize = 16;

/// How many periods a worker tags at most (4 bits each: 100 MB at the most, for the 2e8 periods of the
/// longest soak); misses after that count as unexplained.
pub const MAX_TAGGED_PERIODS: u64 = 200_000_000;

/// How many os or host gaps a worker keeps the length of (for the recovery bound of [`attribute`]).
pub const MAX_GAP_EVENTS: usize = 1 << 16;

/// Gaps classified so far in this process by every worker, by cause (host, os, own), for the live view
/// (`run --monitor`): one relaxed add per gap, after the period's work (an on-time period adds nothing).
pub static LIVE_GAPS: [std::sync::atomic::AtomicU64; 3] =
    [const { std::sync::atomic::AtomicU64::new(0) }; 3];

/// The tag of one period of one worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Tag {
    /// On time, no gap.
    None = 0,
    /// A gap of the loop's own making.
    Own = 1,
    /// A gap the OS made (switch, fault).
    Os = 2,
    /// A gap nothing in the guest explains.
    Host = 3,
    /// Late only because of an earlier gap (its own backlog, a late input, a skip).
    Downstream = 4,
    /// A send refused by a full link: own for the sample lost there, but not the origin of the periods
    /// behind it (they follow the gap that made the receiver fall behind).
    FullLink = 5,
}

impl Tag {
    fn from_u8(v: u8) -> Tag {
        match v {
            1 => Tag::Own,
            2 => Tag::Os,
            3 => Tag::Host,
            4 => Tag::Downstream,
            5 => Tag::FullLink,
            _ => Tag::None,
        }
    }

    fn is_cause(self) -> bool {
        matches!(self, Tag::Own | Tag::Os | Tag::Host)
    }
}

/// Deadline misses by cause; the five sum to `deadline_misses`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct MissesByCause {
    /// Nothing the guest can see explains them (hypervisor, SMI, uncounted).
    pub host: u64,
    /// The worker was switched out or faulted.
    pub os: u64,
    /// The loop's own busy time past its budget.
    pub own: u64,
    /// No gap was logged in their window.
    pub unexplained: u64,
    /// Of `own`, the samples a full link refused (not a sixth cause: counted in `own` already).
    pub own_full_link: u64,
    /// After a worker process died or hung: the samples whose window reaches past the fault's period
    /// (each needed the process that was gone).
    pub peer: u64,
}

impl MissesByCause {
    /// Their sum.
    pub fn total(&self) -> u64 {
        self.host + self.os + self.own + self.unexplained + self.peer
    }

    /// Adds another's counts.
    pub fn add(&mut self, o: &MissesByCause) {
        self.host += o.host;
        self.os += o.os;
        self.own += o.own;
        self.unexplained += o.unexplained;
        self.own_full_link += o.own_full_link;
        self.peer += o.peer;
    }

    /// `own 3, os 120, host 7, unexplained 0`, and `(2 of own: full links)` when a link refused a sample,
    /// `, peer 900` when a worker process died or hung.
    pub fn line(&self) -> String {
        let full = if self.own_full_link > 0 {
            format!(" ({} of own: full links)", self.own_full_link)
        } else {
            String::new()
        };
        let peer = if self.peer > 0 {
            format!(", peer {}", self.peer)
        } else {
            String::new()
        };
        format!(
            "own {}, os {}, host {}, unexplained {}{full}{peer}",
            self.own, self.os, self.host, self.unexplained
        )
    }
}

/// The timing of one period of a worker, as the worker saw it (clock readings, ns).
#[derive(Debug, Clone, Copy)]
pub struct PeriodTimes {
    /// Whether the worker waits for the period's release (else it waits for its input).
    pub released: bool,
    /// The period's release instant.
    pub release_ns: u64,
    /// Its deadline: the next period's release.
    pub deadline_ns: u64,
    /// When the worker started it (after the release, for a released worker).
    pub start_ns: u64,
    /// When its last stage ended.
    pub end_ns: u64,
    /// The worker's work in it: the sum of its stages' compute times, ns (waits for input excluded).
    pub work_ns: u64,
    /// Whether a link refused one of its sends because it was full (the sample is lost there).
    pub full_link: bool,
    /// For a worker timed by its input (not released): the instant the frame its first stage took in this
    /// period was sent (the upstream's send stamp), `None` when it took none (or is released). The worker
    /// was due from then on, so `start_ns` (when it took the frame) far after it means its core was taken
    /// while it waited: a gap, as a late start is for a released worker. Without it such a worker logged
    /// no gap of its own, only a late end, read as a late input (downstream).
    pub input_sent_ns: Option<u64>,
}

/// Gaps a worker saw, by cause, and their sizes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct GapCounts {
    /// Gaps of the loop's own making.
    pub own: u64,
    /// Gaps the OS made.
    pub os: u64,
    /// Gaps nothing in the guest explains.
    pub host: u64,
    /// Sum of the os and host gaps' lengths, ns (how late the period started or ended past its deadline).
    pub noise_ns: u64,
    /// The longest single os or host gap, ns.
    pub longest_ns: u64,
    /// `getrusage` calls made after gaps.
    pub rusage_reads: u64,
    /// Periods in which a link refused a send because it was full (counted in `own` too).
    pub full_links: u64,
}

/// Writes one byte of each 4 KiB page of `v`, so that the pages are resident before the run: a zeroed
/// allocation is mapped lazily, and faulting its pages in one by one during a long run would grow the
/// resident memory (and cost a page fault in the loop) period after period.
pub fn touch_pages<T: Copy + Default>(v: &mut [T]) {
    let step = (4096 / std::mem::size_of::<T>().max(1)).max(1);
    for i in (0..v.len()).step_by(step) {
        v[i] = std::hint::black_box(T::default());
    }
}

/// One worker's log of its periods' tags, filled by [`GapLog::observe`] after each period.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct GapLog {
    tags: Vec<u8>,
    recent: [u64; RECENT],
    recent_len: usize,
    recent_i: usize,
    last: Rusage,
    prev_end: u64,
    budget_ns: u64,
    threshold_ns: u64,
    in_gap: bool,
    /// The period logged last (`None` before the first).
    last_k: Option<u64>,
    skip_from: Option<u64>,
    /// (period, length ns) of each os or host gap, in order (preallocated; full: no more are kept).
    events: Vec<(u64, u64)>,
    /// How many of `events` are kept.
    events_len: usize,
    /// What it counted.
    pub gaps: GapCounts,
}

impl GapLog {
    /// A log for `periods` periods of `ts_ns` (allocated here, before the run; capped at
    /// [`MAX_TAGGED_PERIODS`]); takes the first `getrusage` reading. The budget of a period is `ts_ns`; a
    /// period that starts more than `ts_ns / 4` (at least 1 us) after its release is a gap.
    pub fn new(periods: u64, ts_ns: u64) -> GapLog {
        let n = periods.min(MAX_TAGGED_PERIODS) as usize;
        // two periods a byte: period k in the low (even k) or high (odd k) nibble of byte k / 2
        let mut tags = vec![0; n.div_ceil(2)];
        touch_pages(&mut tags);
        // written in full (and so resident) before the run: a long run with many gaps fills it
        let mut events = vec![(0, 0); MAX_GAP_EVENTS];
        touch_pages(&mut events);
        // read after the allocations, so that their page faults are not the first gap's
        let last = Rusage::thread();
        GapLog {
            tags,
            recent: [0; RECENT],
            recent_len: 0,
            recent_i: 0,
            last,
            prev_end: 0,
            budget_ns: ts_ns,
            threshold_ns: (ts_ns / 4).max(1_000),
            in_gap: false,
            last_k: None,
            skip_from: None,
            events,
            events_len: 0,
            gaps: GapCounts::default(),
        }
    }

    /// How many periods the loop may take to recover from the gap logged at period `k`: `2 G / Ts + 16`
    /// for a gap of length `G` (a loop whose work is at most half its period drains a backlog `G` within
    /// `2 G / Ts` periods), `None` when the gap's length was not kept.
    pub fn recovery_periods(&self, k: u64) -> Option<u64> {
        let i = self.events[..self.events_len]
            .binary_search_by_key(&k, |e| e.0)
            .ok()?;
        Some(2 * self.events[i].1 / self.budget_ns.max(1) + 16)
    }

    /// Reads the thread's `getrusage`, counted; the next period is due from the end of that reading at the
    /// earliest (`read_end`: the clock after it, ns, if read), as after its work.
    fn read_rusage(&mut self, read_end: &mut impl FnMut() -> Option<u64>) -> Rusage {
        let now = Rusage::thread();
        self.gaps.rusage_reads += 1;
        if let Some(t) = read_end() {
            self.prev_end = self.prev_end.max(t);
        }
        now
    }

    /// The period logged last (the period of its data), if any.
    pub fn last_logged(&self) -> Option<u64> {
        self.last_k
    }

    /// The tag of period `k`.
    pub fn tag(&self, k: u64) -> Tag {
        usize::try_from(k / 2)
            .ok()
            .and_then(|i| self.tags.get(i))
            .map_or(Tag::None, |&v| Tag::from_u8((v >> (4 * (k % 2))) & 0xf))
    }

    fn set(&mut self, k: u64, tag: Tag) {
        if let Some(t) = usize::try_from(k / 2)
            .ok()
            .and_then(|i| self.tags.get_mut(i))
        {
            let shift = 4 * (k % 2);
            *t = (*t & !(0xf << shift)) | ((tag as u8) << shift);
        }
    }

    /// The worker skipped periods `from..to` after a stall (`Overrun::Skip`): they take the cause of the
    /// gap that period `to` shows.
    #[inline]
    pub fn skipped(&mut self, from: u64, to: u64) {
        if to > from {
            self.skip_from = Some(from);
        }
    }

    /// Logs period `k` (called after its work), as [`GapLog::observe_read`] does with a `getrusage` that
    /// takes no time (a test's logs, whose periods are given).
    #[inline]
    pub fn observe(&mut self, k: u64, p: PeriodTimes) {
        self.observe_read(k, p, || None);
    }

    /// Logs period `k` (called after its work). A gap costs one `getrusage` (and one more at the first
    /// period back on time, so that the next gap's reading is fresh); an on-time period costs no system
    /// call. `read_end` gives the clock once such a reading is done (ns; `None`: not read): until then
    /// the worker was busy with its own log, so the next period's late start is counted from there. A
    /// `getrusage` took 0.7-1.1 us on this VM, as much as the gap threshold at Ts up to 4 us: counted
    /// from the period's end, it made the period after every gap a new 1 us "host" gap, and an
    /// overloaded loop at 1.5 us charged 83-89 % of its misses to the host (docs/runtime.md).
    #[inline]
    pub fn observe_read(
        &mut self,
        k: u64,
        p: PeriodTimes,
        mut read_end: impl FnMut() -> Option<u64>,
    ) {
        // A worker logs by the period of its data: a chained board that re-phased on a newer sample never
        // logs the samples it skipped (lost upstream, e.g. refused by a full link while it was behind a
        // gap). Left on time, those periods would end the chain of downstream periods that leads the
        // misses there back to the gap; behind a gap they are downstream of it, as skipped periods are.
        if let Some(last) = self.last_k.filter(|&l| self.in_gap && k > l + 1) {
            for j in last + 1..k {
                if self.tag(j) == Tag::None {
                    self.set(j, Tag::Downstream);
                }
            }
        }
        self.last_k = Some(k);
        self.recent[self.recent_i] = p.work_ns;
        self.recent_i = (self.recent_i + 1) % RECENT;
        self.recent_len = (self.recent_len + 1).min(RECENT);
        let prev_end = self.prev_end;
        self.prev_end = p.end_ns;
        let skip_from = self.skip_from.take();
        // After a skip the worker is late for the period it waited for (`from`), released `k - from`
        // periods before this one: the stall is measured from that release, not from this period's (which
        // came less than a period before the worker woke, and would hide a 50 ms stall as a few us).
        let due_ns = match skip_from {
            Some(from) => p
                .release_ns
                .saturating_sub(k.saturating_sub(from).saturating_mul(self.budget_ns)),
            None => p.release_ns,
        };
        // How late it started: a released worker from its release, a worker timed by its input from the
        // instant that input was sent (it spins on the link, so an input left waiting means it was not
        // running); either behind its own backlog only from the end of its period before.
        let wait_gap = match (p.released, p.input_sent_ns) {
            (true, _) => p.start_ns.saturating_sub(due_ns.max(prev_end)),
            (false, Some(sent_ns)) => p.start_ns.saturating_sub(sent_ns.max(prev_end)),
            (false, None) => 0,
        };
        let late_end = p.end_ns > p.deadline_ns;
        let gap_start = wait_gap > self.threshold_ns;
        let over = p.work_ns > self.budget_ns;
        if !(late_end || gap_start || over || skip_from.is_some() || p.full_link) {
            self.set(k, Tag::None);
            if self.in_gap {
                self.in_gap = false;
                self.last = self.read_rusage(&mut read_end);
            }
            return;
        }
        self.in_gap = true;
        let backlog = prev_end > p.release_ns;
        let min_recent = self.recent[..self.recent_len]
            .iter()
            .copied()
            .min()
            .unwrap_or(0);
        // How much longer than its least recent work it worked: a stretch within the gap threshold is not
        // a gap (a start that late would not be one either), so work past the budget by no more, in a
        // period that started on time, is the loop's own, however the recent periods went. (Before, such
        // a period was own only when all 16 recent ones had worked past the budget too: a loop whose
        // work spread around its period logged "host" gaps in the periods that dipped under it.)
        let stretched = if over {
            p.work_ns.saturating_sub(min_recent)
        } else {
            0
        };
        let tag = if p.full_link {
            // a sample lost to a full link: the link's capacity is the loop's own design (a link as deep
            // as the longest gap behind it refuses nothing), whatever made its receiver fall behind
            self.gaps.full_links += 1;
            Tag::FullLink
        } else if backlog && !gap_start && !over && skip_from.is_none() {
            Tag::Downstream
        } else {
            let own_stretch = stretched <= self.threshold_ns && !gap_start && skip_from.is_none();
            if over && (min_recent > self.budget_ns || own_stretch) {
                Tag::Own
            } else {
                let now = self.read_rusage(&mut read_end);
                let disturbed = self.last.disturbed_by(&now);
                self.last = now;
                if disturbed {
                    Tag::Os
                } else if !gap_start && !over {
                    // started on time, worked within its budget, not disturbed, and still ended late:
                    // it waited for an input that came late (a gap upstream, on another worker)
                    Tag::Downstream
                } else {
                    Tag::Host
                }
            }
        };
        let live = match tag {
            Tag::Host => 0,
            Tag::Os => 1,
            Tag::Own | Tag::FullLink => 2,
            _ => 3,
        };
        if let Some(c) = LIVE_GAPS.get(live) {
            c.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        match tag {
            Tag::Own | Tag::FullLink => self.gaps.own += 1,
            Tag::Os | Tag::Host => {
                if tag == Tag::Os {
                    self.gaps.os += 1;
                } else {
                    self.gaps.host += 1;
                }
                // its own length: how late it started plus, when it worked past its budget, how much
                // longer than the least recent work it worked (a switch-out in the middle of the work),
                // or, with no backlog behind it, how far past the deadline it ended if that is more. A
                // switch-out in the middle of a catch-up period starts on time behind its backlog: only
                // the work's excess shows it.
                let stall = wait_gap + stretched;
                let len = if backlog {
                    stall
                } else {
                    stall.max(p.end_ns.saturating_sub(p.deadline_ns))
                };
                self.gaps.noise_ns += len;
                self.gaps.longest_ns = self.gaps.longest_ns.max(len);
                if self.events_len < self.events.len() {
                    self.events[self.events_len] = (k, len);
                    self.events_len += 1;
                }
            }
            _ => {}
        }
        if let Some(from) = skip_from {
            for j in from..k {
                self.set(j, tag);
            }
        }
        self.set(k, tag);
    }
}

/// A sweep over one log in [`attribute`].
#[derive(Clone, Copy, Default)]
struct Cursor {
    /// The next period to read.
    pos: u64,
    /// The cause the periods up to it lead back to: its period and tag.
    chain: Option<(u64, Tag)>,
    /// Where the run of gaps (of any tag) they are in began.
    run: Option<u64>,
    /// The gap of that chain whose recovery bound reaches furthest: its period, tag and the last period
    /// it covers.
    reach: Option<(u64, Tag, u64)>,
}

/// Charges each missed sample to a cause. `missed` are the sample indices whose D/A value did not latch
/// by its deadline; `depth` is the D/A board's depth (the sample is worked on in periods `s ..= s+depth`);
/// `logs` are the workers' logs, most upstream first.
///
/// A miss goes to a cause tagged in its window: `own` if any worker worked past its budget there (the miss
/// was then certain), else the most upstream worker's; else, following the workers' downstream periods back
/// from the window, to the most recent gap they follow (on any worker), unless it lies past that gap's recovery bound
/// ([`GapLog::recovery_periods`]): then the loop failed to catch up by itself and the miss is `own`; else,
/// when the window holds a late input no gap explains, `host` (or `own` once such late periods have
/// lasted [`RECENT`] in a row); else it is unexplained. A miss of a sample some worker never logged
/// (the run stopped while that worker was stalled: a flight recorder's last break) is unexplained too,
/// unless a stretch of the loop's own in its window or a gap of the os or the host explains it: the
/// worker's gap was never logged, and the full links the others met behind it are its consequence.
pub fn attribute(
    missed: impl IntoIterator<Item = u64>,
    depth: u64,
    logs: &[&GapLog],
) -> MissesByCause {
    attribute_each(missed, depth, logs, None, |_, _| {})
}

/// The cause one missed sample was charged to (by [`attribute`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MissCause {
    /// The loop's own busy time past its budget.
    Own,
    /// A send a full link refused (own as well).
    OwnFullLink,
    /// The worker was switched out or faulted.
    Os,
    /// Nothing the guest can see explains it.
    Host,
    /// No gap was logged in its window.
    Unexplained,
    /// A worker process it needed had died or hung (`--isolation process`).
    Peer,
}

impl MissCause {
    /// `own`, `own_full_link`, `os`, `host`, `unexplained` or `peer`.
    pub fn name(self) -> &'static str {
        match self {
            MissCause::Own => "own",
            MissCause::OwnFullLink => "own_full_link",
            MissCause::Os => "os",
            MissCause::Host => "host",
            MissCause::Unexplained => "unexplained",
            MissCause::Peer => "peer",
        }
    }

    /// Whether the host's side (os or host) caused it: a gap, not the loop.
    pub fn is_gap(self) -> bool {
        matches!(self, MissCause::Os | MissCause::Host)
    }
}

/// One missed sample and the cause it was charged to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Miss {
    /// The sample (period) index.
    pub sample: u64,
    /// Its cause.
    pub cause: MissCause,
}

/// [`attribute`], and the first `keep` misses with their causes, in sample order. `peer_from`: the period
/// a worker process died or hung in (`--isolation process`), if one did: every miss whose window reaches
/// it (`s + depth >= peer_from`) is [`MissCause::Peer`], whatever the logs show (the loop is a ring:
/// each sample needed every worker, the one gone included).
pub fn attribute_listing(
    missed: impl IntoIterator<Item = u64>,
    depth: u64,
    logs: &[&GapLog],
    keep: usize,
    peer_from: Option<u64>,
) -> (MissesByCause, Vec<Miss>) {
    let mut list = Vec::new();
    let m = attribute_each(missed, depth, logs, peer_from, |sample, cause| {
        if list.len() < keep {
            list.push(Miss { sample, cause });
        }
    });
    (m, list)
}

/// [`attribute`], calling `each(sample, cause)` for every miss in order.
fn attribute_each(
    missed: impl IntoIterator<Item = u64>,
    depth: u64,
    logs: &[&GapLog],
    peer_from: Option<u64>,
    mut each: impl FnMut(u64, MissCause),
) -> MissesByCause {
    let mut out = MissesByCause::default();
    // Per log, a cursor sweeping forward over the periods before the current sample: the most recent
    // cause with no on-time period after it (`missed` comes in increasing order, so the sweep is linear).
    // With it, the first period of the run of gaps (of any tag) it is in, if any.
    let mut cursors = vec![Cursor::default(); logs.len()];
    // the period the earliest-ending log logged last: a sample past it some worker never reached
    let first_end = logs.iter().filter_map(|l| l.last_logged()).min();
    for s in missed {
        if peer_from.is_some_and(|f| s + depth >= f) {
            out.peer += 1;
            each(s, MissCause::Peer);
            continue;
        }
        let window = s..=s + depth;
        let in_window = |want: fn(Tag) -> bool| {
            logs.iter()
                .find_map(|log| window.clone().map(|k| log.tag(k)).find(|&t| want(t)))
        };
        // Behind the window: the most recent gap any worker's downstream periods lead back to (the sweep
        // is linear over the run, as `missed` comes in increasing order).
        // The most recent chain on any log, and the most recent that still explains the miss: an own
        // one, or a gap whose recovery bound reaches the sample. A chain past its bound does not hide an
        // older, longer gap on another worker that still covers it (a worker's small gap while another's
        // core was taken for milliseconds: the misses are the long gap's).
        let mut best: Option<u64> = None;
        let mut within: Option<(u64, Tag)> = None;
        for (i, log) in logs.iter().enumerate() {
            let Cursor {
                pos,
                chain,
                run,
                reach,
            } = &mut cursors[i];
            while *pos < s {
                let t = log.tag(*pos);
                if t.is_cause() {
                    *chain = Some((*pos, t));
                    if matches!(t, Tag::Os | Tag::Host) {
                        let bound = log.recovery_periods(*pos).unwrap_or(u64::MAX);
                        let covers = pos.saturating_add(bound);
                        if reach.is_none_or(|r| covers > r.2) {
                            *reach = Some((*pos, t, covers));
                        }
                    }
                } else if t == Tag::None {
                    *chain = None;
                    *reach = None;
                }
                if t == Tag::None {
                    *run = None;
                } else if run.is_none() {
                    *run = Some(*pos);
                }
                // a full link neither starts nor ends a chain: the periods behind it follow the gap
                // before it
                *pos += 1;
            }
            // downstream periods inside the window lead back too
            if let Some((k, t)) = *chain {
                if best.is_none_or(|b| k > b) {
                    best = Some(k);
                }
                let bound = log.recovery_periods(k).unwrap_or(u64::MAX);
                // A short gap in the middle of the catch-up from a long one does not end the long
                // one's cover: past its own bound, the chain is still the long gap's while that covers.
                let cover = if t == Tag::Own || s <= k.saturating_add(bound) {
                    Some((k, t))
                } else {
                    reach.filter(|r| s <= r.2).map(|r| (r.0, r.1))
                };
                if let Some(c) = cover.filter(|c| within.is_none_or(|w| c.0 > w.0)) {
                    within = Some(c);
                }
            }
        }
        // A loop still behind long after every gap that could explain it did not recover by itself:
        // less than half its period to spare, so the misses past that are its own.
        let behind = within.map(|w| w.1).or(best.map(|_| Tag::Own));
        let is_gap = |t: &Tag| matches!(t, Tag::Os | Tag::Host);
        // Work past the budget makes the miss certain whatever else happened: own first. Then a send a
        // full link refused: the consequence of a gap when a worker was in one or still behind one (its
        // core taken, the receiver fell behind, the link filled meanwhile), else the link's capacity is
        // the reason, own.
        let mut cause = in_window(|t| t == Tag::Own)
            .or_else(|| {
                in_window(|t| t == Tag::FullLink).map(|_| {
                    in_window(|t| matches!(t, Tag::Os | Tag::Host))
                        .or(behind.filter(is_gap))
                        .unwrap_or(Tag::FullLink)
                })
            })
            .or_else(|| in_window(Tag::is_cause))
            .or(behind);
        // A worker that never logged this sample was stalled where no log can see (the run stopped before
        // it logged its gap): the others' full links and late inputs follow from a gap not logged.
        let unreached = first_end.is_some_and(|k| k < s);
        let logged_gap = in_window(|t| t == Tag::Own).is_some()
            || cause.is_some_and(|t| matches!(t, Tag::Os | Tag::Host));
        if unreached && !logged_gap {
            cause = None;
        }
        if cause.is_none() && !unreached && in_window(|t| t == Tag::Downstream).is_some() {
            // A worker waited for an input that came late, and no worker logged a gap that explains it.
            // Late period after period with no gap anywhere ([`RECENT`] or more in a row): each worker
            // fits its period but the chain of them does not, own. Else the wait or the hop itself
            // stalled (the vCPU taken, an interrupt, while spinning on the link), which no per-gap
            // counter sees: host.
            let sustained = cursors
                .iter()
                .any(|c| c.run.is_some_and(|r| s - r >= RECENT as u64));
            cause = Some(if sustained { Tag::Own } else { Tag::Host });
        }
        let charged = match cause {
            Some(Tag::FullLink) => {
                out.own += 1;
                out.own_full_link += 1;
                MissCause::OwnFullLink
            }
            Some(Tag::Own) => {
                out.own += 1;
                MissCause::Own
            }
            Some(Tag::Os) => {
                out.os += 1;
                MissCause::Os
            }
            Some(Tag::Host) => {
                out.host += 1;
                MissCause::Host
            }
            _ => {
                out.unexplained += 1;
                MissCause::Unexplained
            }
        };
        each(s, charged);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log of `periods` periods of 10 us as `period` gives them, in which no gap was disturbed. The log
    /// reads this thread's real getrusage: on a loaded machine the thread may be switched out between two
    /// readings, which makes a gap os; a few tries find an undisturbed log.
    fn undisturbed(periods: u64, period: impl Fn(u64) -> PeriodTimes) -> GapLog {
        (0..20)
            .map(|_| {
                let mut log = GapLog::new(periods, 10_000);
                for k in 0..periods {
                    log.observe(k, period(k));
                }
                log
            })
            .find(|log| (0..periods).all(|k| log.tag(k) != Tag::Os))
            .expect("an undisturbed try")
    }

    /// Period `k` of `ts`, started at `start_ns` behind its backlog (back to back with the one before), with
    /// `work` ns of work.
    fn behind(k: u64, ts: u64, start_ns: u64, work: u64) -> PeriodTimes {
        PeriodTimes {
            released: true,
            release_ns: k * ts,
            deadline_ns: (k + 1) * ts,
            start_ns,
            end_ns: start_ns + work,
            work_ns: work,
            full_link: false,
            input_sent_ns: None,
        }
    }

    fn times(k: u64, ts: u64, start_late: u64, work: u64) -> PeriodTimes {
        let release = k * ts;
        PeriodTimes {
            released: true,
            release_ns: release,
            deadline_ns: release + ts,
            start_ns: release + start_late,
            end_ns: release + start_late + work,
            work_ns: work,
            full_link: false,
            input_sent_ns: None,
        }
    }

    /// A log of 100 periods of `ts` whose periods `0..k` started 100 ns after their releases and worked
    /// 2 us: on time.
    fn on_time_until(k: u64, ts: u64) -> GapLog {
        let mut log = GapLog::new(100, ts);
        for j in 0..k {
            log.observe(j, times(j, ts, 100, 2_000));
        }
        log
    }

    /// Work above the budget period after period is the loop's own; the periods behind it are charged
    /// to it, and the tags sum to the misses given.
    #[test]
    fn sustained_work_past_the_budget_is_own() {
        let ts = 10_000;
        let mut log = GapLog::new(100, ts);
        for k in 0..RECENT as u64 {
            log.observe(k, times(k, ts, 0, 15_000));
        }
        assert_eq!(log.tag(RECENT as u64 - 1), Tag::Own);
        let m = attribute(0..RECENT as u64, 0, &[&log]);
        assert_eq!(m.total(), RECENT as u64);
        assert!(m.own >= m.total() - 1, "{m:?}");
    }

    /// A loop whose work spreads around its period (1.3 us and 0.9 us in turn, at 1 us, back to back
    /// behind its backlog): no period of it is a gap, each one past its budget is its own, and so is every
    /// miss. Until issue 22's last pass a period past its budget was own only when all 16 recent ones were
    /// too, so each 1.3 us period here read its getrusage, found nothing, and logged a "host" gap.
    #[test]
    fn a_loop_whose_work_spreads_around_its_period_owns_its_misses() {
        let ts = 1_000;
        let n = 64;
        let mut log = GapLog::new(n, ts);
        let mut end = 0;
        for k in 0..n {
            let work = if k % 2 == 0 { 1_300 } else { 900 };
            let p = behind(k, ts, end.max(k * ts), work);
            end = p.end_ns;
            log.observe(k, p);
        }
        assert_eq!(log.gaps.os + log.gaps.host, 0, "{:?}", log.gaps);
        assert!((0..n).all(|k| matches!(log.tag(k), Tag::Own | Tag::Downstream)));
        let m = attribute(1..n, 0, &[&log]);
        assert_eq!((m.own, m.total()), (n - 1, n - 1), "{m:?}");
        // a real stall still is one: the same loop with period 40 started 5 us after its backlog
        let mut log = GapLog::new(n, ts);
        let mut end = 0;
        for k in 0..n {
            let work = if k % 2 == 0 { 1_300 } else { 900 };
            let late = if k == 40 { 5_000 } else { 0 };
            let p = behind(k, ts, end.max(k * ts) + late, work);
            end = p.end_ns;
            log.observe(k, p);
        }
        assert_eq!(log.gaps.os + log.gaps.host, 1, "{:?}", log.gaps);
        assert!(matches!(log.tag(40), Tag::Os | Tag::Host));
    }

    /// The worker's own `getrusage` after a gap (1.1 us here) is not a late start of the period behind it:
    /// with the reading's end given, one gap and a catch-up behind it; counted from the period's end as
    /// before (the same times, `observe`), the reading made a second gap at 2 us (threshold 1 us).
    #[test]
    fn the_logs_own_reading_is_not_the_next_periods_late_start() {
        let ts = 2_000;
        let read_ns = 1_100;
        let gaps_with = |given: bool| {
            let mut log = GapLog::new(20, ts);
            log.observe(0, times(0, ts, 100, 1_500));
            // period 1 starts 5 us late: a gap; 2..6 back to back behind it, each right after the one
            // before, or after its reading where the log read getrusage
            let mut start = ts + 5_000;
            for k in 1..6 {
                let p = behind(k, ts, start, 1_500);
                let mut read = false;
                log.observe_read(k, p, || {
                    read = true;
                    given.then_some(p.end_ns + read_ns)
                });
                start = p.end_ns + if read { read_ns } else { 0 };
            }
            (log.gaps.os + log.gaps.host, log.tag(2))
        };
        let (with, second) = gaps_with(true);
        assert_eq!((with, second), (1, Tag::Downstream));
        let (without, second) = gaps_with(false);
        assert_eq!(
            without, 5,
            "every period behind a gap started 1.1 us after its end: a gap"
        );
        assert!(matches!(second, Tag::Os | Tag::Host));
    }

    /// A late start after an on-time period, then back-to-back catch-up periods: one gap, and every miss
    /// behind it charged to that gap, not to a new cause.
    #[test]
    fn catch_up_periods_are_charged_to_the_gap_they_follow() {
        let ts = 10_000;
        let mut log = on_time_until(10, ts);
        // period 10 starts 35 us late (a 3.5-period stall); 11..13 run back to back behind it
        let mut end = 10 * ts + 35_000 + 2_000;
        log.observe(10, times(10, ts, 35_000, 2_000));
        for k in 11..14 {
            let p = behind(k, ts, end, 2_000);
            end += 2_000;
            log.observe(k, p);
        }
        assert!(matches!(log.tag(10), Tag::Os | Tag::Host));
        assert_eq!(log.tag(11), Tag::Downstream);
        let m = attribute(10..14, 0, &[&log]);
        assert_eq!(m.total(), 4);
        assert_eq!(m.unexplained, 0);
        assert_eq!(m.own, 0);
        assert_eq!(log.gaps.os + log.gaps.host, 1, "one gap");
        assert_eq!(log.gaps.longest_ns, 35_000);
    }

    /// A stall that the worker skips over (`Overrun::Skip`: it wakes 35 us late for period 10 and goes
    /// straight to period 13, released 5 us before) is a gap as long as the stall, not as the 5 us since
    /// the last release; the skipped periods take its cause.
    #[test]
    fn a_skipped_stall_has_its_length() {
        let ts = 10_000;
        let mut log = on_time_until(10, ts);
        log.skipped(10, 13);
        log.observe(13, times(13, ts, 5_000, 2_000));
        let tag = log.tag(13);
        assert!(matches!(tag, Tag::Os | Tag::Host), "{tag:?}");
        for k in 10..13 {
            assert_eq!(log.tag(k), tag, "period {k}");
        }
        assert_eq!(log.gaps.longest_ns, 35_000);
        assert_eq!(log.gaps.noise_ns, 35_000);
        assert_eq!(log.recovery_periods(13), Some(2 * 35_000 / ts + 16));
    }

    /// A switch-out in the middle of a catch-up period (it starts on time behind its backlog) is a gap
    /// as long as the work it stretched, so the recovery bound behind it is that long too (measured from
    /// the start alone, it was 0, and the misses of the catch-up after it were charged to `own`).
    #[test]
    fn a_switch_out_inside_a_catch_up_period_has_its_length() {
        let ts = 10_000;
        let mut log = on_time_until(10, ts);
        log.observe(10, times(10, ts, 35_000, 2_000));
        // period 11 starts right behind 10 (backlog) and its 2 us of work take 30 us
        log.observe(11, behind(11, ts, 10 * ts + 37_000, 30_000));
        assert!(matches!(log.tag(11), Tag::Os | Tag::Host));
        assert_eq!(log.recovery_periods(11), Some(2 * 28_000 / ts + 16));
        assert_eq!(log.gaps.longest_ns, 35_000);
        assert_eq!(log.gaps.noise_ns, 35_000 + 28_000);
    }

    /// A loop that stays behind long past what its gap explains (here: never catches up after a 35 us
    /// stall at 10 us periods, bound 2*3.5+16 = 23 periods) owns the misses past the bound.
    #[test]
    fn never_recovering_after_a_gap_is_own_past_the_bound() {
        let ts = 10_000;
        let mut log = GapLog::new(200, ts);
        log.observe(0, times(0, ts, 0, 2_000));
        log.observe(1, times(1, ts, 35_000, 9_000));
        let mut end = ts + 35_000 + 9_000;
        for k in 2..100 {
            let p = behind(k, ts, end, 9_000);
            end += 9_000 + 1_200; // 10.2 us per period: the backlog only grows
            log.observe(k, p);
        }
        assert_eq!(log.recovery_periods(1), Some(2 * 35_000 / ts + 16));
        let m = attribute(1..100, 0, &[&log]);
        assert_eq!(m.total(), 99);
        assert_eq!(
            m.os + m.host,
            24,
            "periods 1..=24 charged to the gap: {m:?}"
        );
        assert_eq!(m.own, 75, "{m:?}");
    }

    /// A period whose send a full link refused, with no gap on any worker, is the loop's own: the link's
    /// capacity is the reason.
    #[test]
    fn a_send_refused_by_a_full_link_is_own() {
        let ts = 10_000;
        let mut log = GapLog::new(10, ts);
        for k in 0..10 {
            let mut p = times(k, ts, 0, 1_000);
            p.full_link = k == 6;
            log.observe(k, p);
        }
        assert_eq!(log.tag(6), Tag::FullLink);
        assert_eq!(log.tag(5), Tag::None);
        assert_eq!((log.gaps.own, log.gaps.full_links), (1, 1));
        let m = attribute([6], 0, &[&log]);
        assert_eq!((m.own, m.own_full_link), (1, 1), "{m:?}");
        assert_eq!(
            m.line(),
            "own 1, os 0, host 0, unexplained 0 (1 of own: full links)"
        );
        let m = attribute([5], 0, &[&log]);
        assert_eq!(m.unexplained, 1, "the period before is not charged: {m:?}");
    }

    /// A full link inside a catch-up is that gap's consequence, as the catch-up periods after it are: the
    /// link filled while the loop was behind the stall.
    #[test]
    fn a_full_link_inside_a_catch_up_is_the_gaps() {
        let ts = 10_000;
        let mut log = GapLog::new(20, ts);
        for k in 0..3 {
            log.observe(k, times(k, ts, 100, 2_000));
        }
        // period 3 starts 35 us late, 4..8 run back to back behind it, 5's send is refused
        log.observe(3, times(3, ts, 35_000, 2_000));
        let mut end = 3 * ts + 37_000;
        for k in 4..8 {
            let mut p = behind(k, ts, end, 2_000);
            p.full_link = k == 5;
            end += 2_000;
            log.observe(k, p);
        }
        assert_eq!(log.tag(5), Tag::FullLink);
        assert_eq!(log.tag(6), Tag::Downstream);
        let m = attribute(3..8, 0, &[&log]);
        assert_eq!((m.own, m.own_full_link), (0, 0), "{m:?}");
        assert_eq!(m.os + m.host, 5, "{m:?}");
    }

    /// A sender's full link while the receiver's worker is behind a gap of its own (its core was taken)
    /// is that gap's consequence; the same full link with no gap on any worker is the link's capacity,
    /// own; and with work past the budget in the window, own comes first.
    #[test]
    fn a_full_link_while_the_receiver_is_behind_a_gap_is_the_gaps() {
        let ts = 10_000;
        // the receiver: on time, then 35 us stolen at period 3, then behind until 7
        let mut rx = GapLog::new(20, ts);
        for k in 0..3 {
            rx.observe(k, times(k, ts, 100, 2_000));
        }
        rx.observe(3, times(3, ts, 35_000, 2_000));
        let mut end = 3 * ts + 37_000;
        for k in 4..7 {
            rx.observe(k, behind(k, ts, end, 2_000));
            end += 2_000;
        }
        assert!(matches!(rx.tag(3), Tag::Os | Tag::Host));
        // the sender: on time throughout, its send of period 5 refused
        let tx = undisturbed(20, |k| {
            let mut p = times(k, ts, 100, 1_000);
            p.full_link = k == 5;
            p
        });
        let m = attribute([5], 0, &[&tx, &rx]);
        assert_eq!(m.os + m.host, 1, "{m:?}");
        assert_eq!(m.own, 0, "{m:?}");
        // no gap anywhere: the capacity is the reason
        let m = attribute([5], 0, &[&tx]);
        assert_eq!((m.own, m.own_full_link), (1, 1), "{m:?}");
        // work past the budget in the same window: own first
        let mut over = GapLog::new(20, ts);
        for k in 0..20 {
            over.observe(k, times(k, ts, 0, 15_000));
        }
        let m = attribute([5], 0, &[&tx, &rx, &over]);
        assert_eq!((m.own, m.own_full_link), (1, 0), "{m:?}");
    }

    /// Period `k` of `ts` of a worker timed by its input: the input sent `sent` ns after the release and
    /// taken at `taken` ns after it, then `work` ns of work.
    fn input_timed(k: u64, ts: u64, sent: u64, taken: u64, work: u64) -> PeriodTimes {
        let release = k * ts;
        PeriodTimes {
            released: false,
            release_ns: release,
            deadline_ns: release + ts,
            start_ns: release + taken,
            end_ns: release + taken + work,
            work_ns: work,
            full_link: false,
            input_sent_ns: Some(release + sent),
        }
    }

    /// A worker timed by its input (not released) whose core is taken while it spins for that input: the
    /// input waits 300 us on the link before it is taken. That is a gap of the worker's own, as long as
    /// the input waited, not a late input (the input came on time); the frames queued meanwhile are taken
    /// back to back behind it, downstream. Before issue 22 section 2 such a worker logged no gap at all,
    /// only late ends read as late inputs, and the misses behind it had no gap to be charged to.
    #[test]
    fn an_input_timed_worker_whose_input_waited_logs_a_gap_as_long_as_the_wait() {
        let ts = 10_000;
        let mut log = GapLog::new(50, ts);
        for k in 0..10 {
            log.observe(k, input_timed(k, ts, 1_000, 1_300, 2_000));
        }
        // sample 10 sent 1 us into its period, taken 300 us later
        log.observe(10, input_timed(10, ts, 1_000, 301_000, 2_000));
        // 11..14 were sent on time meanwhile, and are taken back to back behind it
        let mut end = 10 * ts + 303_000;
        for k in 11..15 {
            let mut p = input_timed(k, ts, 1_000, 0, 2_000);
            p.start_ns = end;
            p.end_ns = end + 2_000;
            end += 2_000;
            log.observe(k, p);
        }
        assert!((0..10).all(|k| log.tag(k) == Tag::None));
        assert!(
            matches!(log.tag(10), Tag::Os | Tag::Host),
            "{:?}",
            log.tag(10)
        );
        assert!((11..15).all(|k| log.tag(k) == Tag::Downstream));
        assert_eq!(log.gaps.os + log.gaps.host, 1, "one gap");
        assert_eq!(log.gaps.longest_ns, 300_000, "as long as the input waited");
        assert_eq!(log.recovery_periods(10), Some(2 * 30 + 16));
        let m = attribute(10..15, 0, &[&log]);
        assert_eq!((m.os + m.host, m.own, m.unexplained), (5, 0, 0), "{m:?}");
        // a hop of 300 ns (the input taken 300 ns after it was sent) is no gap
        let mut log = GapLog::new(5, ts);
        log.observe(0, input_timed(0, ts, 1_000, 1_300, 2_000));
        assert_eq!(log.tag(0), Tag::None);
    }

    /// The io-control chained loop at 10 us with a 64-frame link, period by period: the control worker
    /// (timed by its input) loses its core for 1 ms while it waits for sample 10. The plant's worker goes
    /// on: its D/A board times out every period (late ends, downstream), and its encoder's sends of
    /// samples 74..=109 are refused (the link holds 10..=73). The control worker comes back, takes 10..=73
    /// back to back, then re-phases on 110. Every miss is the gap's: none is the loop's own, and none is
    /// a full link's (the link was full because its receiver's core was taken). Before the fix, the
    /// control worker logged no gap, the refused samples were `own_full_link` and the other misses past
    /// 16 periods `own` (late inputs with no gap anywhere).
    #[test]
    fn a_full_link_behind_an_input_timed_workers_stall_is_the_stalls() {
        let ts = 10_000;
        let (stall_at, back_at, cap) = (10u64, 110u64, 64u64);
        let plant = undisturbed(200, |k| {
            let mut p = times(k, ts, 100, 2_000);
            if (stall_at..back_at).contains(&k) {
                // its D/A board waited for control's output to the deadline, and ended just past it
                p.end_ns = p.deadline_ns + 200;
                p.full_link = (stall_at + cap..back_at).contains(&k);
            }
            p
        });
        let mut control = GapLog::new(200, ts);
        for k in 0..stall_at {
            control.observe(k, input_timed(k, ts, 2_100, 2_400, 1_000));
        }
        // sample 10 is taken when the core is back, 1 ms after it was sent
        let back_ns = back_at * ts;
        control.observe(
            stall_at,
            PeriodTimes {
                start_ns: back_ns,
                end_ns: back_ns + 1_000,
                ..input_timed(stall_at, ts, 2_100, 0, 1_000)
            },
        );
        let mut end = back_ns + 1_000;
        for k in stall_at + 1..stall_at + cap {
            let mut p = input_timed(k, ts, 2_100, 0, 1_000);
            p.start_ns = end;
            p.end_ns = end + 1_000;
            end += 1_000;
            control.observe(k, p);
        }
        // then it re-phases on sample 110, sent at once as the link had room again
        for k in back_at..200 {
            control.observe(k, input_timed(k, ts, 2_100, 2_400, 1_000));
        }
        assert!(matches!(control.tag(stall_at), Tag::Os | Tag::Host));
        assert!(
            (stall_at + cap..back_at).all(|k| control.tag(k) == Tag::Downstream),
            "the samples it never got are downstream of its gap"
        );
        assert_eq!(control.tag(back_at), Tag::None);
        let m = attribute(stall_at..back_at, 0, &[&plant, &control]);
        assert_eq!(m.total(), back_at - stall_at);
        assert_eq!((m.own, m.own_full_link, m.unexplained), (0, 0, 0), "{m:?}");
        // with the control worker's stall not logged (late ends only, as before the fix: no send instant),
        // the same misses were the loop's own: the refused samples, and the late inputs past 16 periods
        // (a few tries find a log that getrusage did not see disturbed, as `undisturbed` does)
        let blind = (0..20)
            .map(|_| {
                let mut log = GapLog::new(200, ts);
                for k in (0..200).filter(|k| !(stall_at + cap..back_at).contains(k)) {
                    let mut p = input_timed(k, ts, 2_100, 2_400, 1_000);
                    p.input_sent_ns = None;
                    if (stall_at..stall_at + cap).contains(&k) {
                        p.end_ns = back_ns + (k - stall_at + 1) * 1_000;
                    }
                    log.observe(k, p);
                }
                log
            })
            .find(|log| (0..200).all(|k| log.tag(k) != Tag::Os))
            .expect("an undisturbed try");
        let m = attribute(stall_at..back_at, 0, &[&plant, &blind]);
        assert_eq!(m.own_full_link, back_at - stall_at - cap, "{m:?}");
        assert_eq!(m.own, m.total() - RECENT as u64, "{m:?}");
    }

    /// A small gap on one worker past its short recovery bound does not hide another worker's long gap that
    /// still covers the miss: the sender logs a 3 us gap at period 30 and then only refused sends, while
    /// the receiver has been behind its 500 us gap since period 3 (bound 2 * 50 + 16 periods).
    #[test]
    fn a_short_gaps_bound_does_not_hide_a_long_gap_on_another_worker() {
        let ts = 10_000;
        let mut rx = GapLog::new(200, ts);
        for k in 0..3 {
            rx.observe(k, times(k, ts, 100, 2_000));
        }
        rx.observe(3, times(3, ts, 500_000, 2_000));
        let mut end = 3 * ts + 502_000;
        for k in 4..60 {
            rx.observe(k, behind(k, ts, end, 2_000));
            end += 2_000;
        }
        let tx = (0..20)
            .map(|_| {
                let mut log = GapLog::new(200, ts);
                for k in 0..60 {
                    let mut p = times(k, ts, if k == 30 { 3_000 } else { 100 }, 1_000);
                    p.full_link = k > 30;
                    log.observe(k, p);
                }
                log
            })
            .find(|log| (0..60).all(|k| k == 30 || log.tag(k) != Tag::Os))
            .expect("an undisturbed try");
        assert!(matches!(tx.tag(30), Tag::Os | Tag::Host));
        assert_eq!(tx.recovery_periods(30), Some(16));
        // sample 55 is past the sender's bound (30 + 16), within the receiver's (3 + 116)
        let m = attribute([55], 0, &[&tx, &rx]);
        assert_eq!((m.own, m.own_full_link), (0, 0), "{m:?}");
        assert_eq!(m.os + m.host, 1, "{m:?}");
    }

    /// A short gap in the middle of one worker's catch-up from its long gap does not end the long gap's
    /// cover on that worker: the receiver's core is taken 500 us at period 3 (bound 2 * 50 + 16 periods),
    /// and while it works off its backlog it starts one period 3 us late (period 20: a gap, bound 16);
    /// the sender's sends are refused from period 31 on. Sample 55 is past the short gap's bound and
    /// within the long one's. Measured, `run --placement split --policy pipelined --ts 3.4e-6`: a 1.3 ms
    /// `os` gap of the control worker, a 1 us `host` gap 5 periods into its catch-up, and the 363 misses
    /// after that one's bound were `own` and `own_full_link`.
    #[test]
    fn a_short_gap_inside_a_long_gaps_catch_up_does_not_end_its_cover() {
        let ts = 10_000;
        let rx = undisturbed(200, |k| match k {
            0..=2 => times(k, ts, 100, 2_000),
            3 => times(3, ts, 500_000, 2_000),
            // behind its backlog, back to back from 3 * ts + 502_000 (period 20 starts 3 us late), until
            // it is on time again at period 66
            4..=65 => {
                let start = 3 * ts + 502_000 + (k - 4) * 2_000 + if k >= 20 { 3_000 } else { 0 };
                behind(k, ts, start, 2_000)
            }
            _ => times(k, ts, 100, 2_000),
        });
        assert!(matches!(rx.tag(3), Tag::Os | Tag::Host));
        assert!(
            matches!(rx.tag(20), Tag::Os | Tag::Host),
            "{:?}",
            rx.tag(20)
        );
        assert_eq!(rx.recovery_periods(20), Some(16));
        assert_eq!(rx.recovery_periods(3), Some(2 * 50 + 16));
        let tx = undisturbed(200, |k| {
            let mut p = times(k, ts, 100, 1_000);
            p.full_link = k > 30;
            p
        });
        let m = attribute([55], 0, &[&tx, &rx]);
        assert_eq!((m.own, m.own_full_link), (0, 0), "{m:?}");
        assert_eq!(m.os + m.host, 1, "{m:?}");
        // once the receiver is on time again, a refused send is the link's capacity: own
        let m = attribute([150], 0, &[&tx, &rx]);
        assert_eq!((m.own, m.own_full_link), (1, 1), "{m:?}");
    }

    /// The run stopped (a flight recorder's last break) while the receiving worker was stalled: its log
    /// ends at period 40 with no gap, the sender's sends were refused from period 31 on. A miss at 35,
    /// which the receiver logged on time, is the link's capacity (own, full link); the misses at 50 and
    /// 55, which it never logged, are unexplained, not own: its gap was never logged. An own stretch in
    /// the window (85) stays own.
    #[test]
    fn a_miss_a_stalled_worker_never_logged_is_unexplained_not_a_full_link() {
        let ts = 10_000;
        let tx = undisturbed(200, |k| {
            let mut p = times(k, ts, 100, 1_000);
            p.full_link = k > 30;
            // periods 70-85 work 500 ns past their budget (from 71 on, as the ones before them: own)
            if (70..=85).contains(&k) {
                p.full_link = false;
                p.work_ns = ts + 500;
                p.end_ns = p.start_ns + ts + 500;
            }
            p
        });
        let rx = undisturbed(41, |k| times(k, ts, 100, 2_000));
        assert_eq!(rx.last_logged(), Some(40));
        let m = attribute([35], 0, &[&tx, &rx]);
        assert_eq!((m.own, m.own_full_link), (1, 1), "{m:?}");
        let m = attribute([50, 55], 0, &[&tx, &rx]);
        assert_eq!((m.own, m.own_full_link, m.unexplained), (0, 0, 2), "{m:?}");
        assert_eq!(tx.tag(85), Tag::Own);
        let m = attribute([85], 0, &[&tx, &rx]);
        assert_eq!(m.own, 1, "{m:?}");
    }

    /// A miss whose window shows only late inputs (a worker that started on time, worked within its budget,
    /// was not switched out, and still ended late) and no gap behind them: the wait itself stalled, host.
    #[test]
    fn a_late_input_no_gap_explains_is_host() {
        let ts = 10_000;
        let log = undisturbed(10, |k| {
            let mut p = times(k, ts, 0, 1_000);
            if k == 5 {
                p.end_ns = p.deadline_ns + 3_000; // waited for an input past the deadline
            }
            p
        });
        assert_eq!(log.tag(5), Tag::Downstream);
        let m = attribute([5], 0, &[&log]);
        assert_eq!(m.host, 1, "{m:?}");
    }

    /// A chain whose workers each fit the period but whose sum does not: every period late behind late
    /// inputs, nobody over budget, nobody switched out. The first misses look like a stalled hop (host);
    /// from [`RECENT`] late periods in a row on, the misses are the loop's own.
    #[test]
    fn a_chain_too_long_for_its_period_is_own() {
        let ts = 10_000;
        let log = undisturbed(100, |k| {
            let mut p = times(k, ts, 0, 6_000);
            // started on time (released), 6 us of work, but waited for the other worker's 8 us
            p.end_ns = p.release_ns + 14_000;
            p
        });
        assert!((0..100).all(|k| log.tag(k) == Tag::Downstream));
        let m = attribute(0..100, 0, &[&log]);
        assert_eq!(m.total(), 100);
        assert_eq!(m.host, RECENT as u64, "{m:?}");
        assert_eq!(m.own, 100 - RECENT as u64, "{m:?}");
    }

    /// Two periods share a byte of the tag log: setting one leaves its neighbour as it was.
    #[test]
    fn neighbouring_periods_keep_their_own_tags() {
        let mut log = GapLog::new(5, 10_000);
        let tags = [Tag::Own, Tag::Host, Tag::FullLink, Tag::Downstream, Tag::Os];
        for (k, &t) in tags.iter().enumerate() {
            log.set(k as u64, t);
        }
        log.set(1, Tag::None);
        assert_eq!(
            (0..6).map(|k| log.tag(k)).collect::<Vec<_>>(),
            [
                Tag::Own,
                Tag::None,
                Tag::FullLink,
                Tag::Downstream,
                Tag::Os,
                Tag::None
            ]
        );
    }

    /// After a worker process died or hung at period 120 (peer_from), every miss whose window reaches
    /// period 120 is the peer's: with depth 3, samples 117 on; those before keep their causes. Here the
    /// sender's link is full from 120 on (the receiver's process is stopped) and the worker logs the
    /// full links: without the peer they would be own (full links).
    #[test]
    fn misses_after_a_peer_process_is_gone_are_the_peers() {
        let ts = 10_000;
        let log = undisturbed(200, |k| {
            let mut p = times(k, ts, 100, 1_000);
            p.full_link = k >= 120;
            p
        });
        let missed = 100..200u64;
        let depth = 3;
        let without = attribute(missed.clone(), depth, &[&log]);
        assert_eq!(without.own_full_link, 200 - 117, "{without:?}");
        let (m, list) = attribute_listing(missed.clone(), depth, &[&log], usize::MAX, Some(120));
        assert_eq!(m.total(), 100);
        assert_eq!(m.peer, 200 - 117, "{m:?}");
        assert_eq!(m.own, 0, "{m:?}");
        // before the window reaches the fault: no gap logged there, unexplained as without a peer
        assert_eq!(m.unexplained, 117 - 100, "{m:?}");
        assert!(list
            .iter()
            .all(|x| (x.cause == MissCause::Peer) == (x.sample >= 117)));
        assert_eq!(m.line(), "own 0, os 0, host 0, unexplained 17, peer 83");
        // no fault: no peer
        let (m, _) = attribute_listing(missed, depth, &[&log], 0, None);
        assert_eq!((m.peer, m.own_full_link), (0, 200 - 117));
    }

    /// A miss with no gap anywhere in or behind its window is unexplained.
    #[test]
    fn a_miss_without_a_gap_is_unexplained() {
        let ts = 10_000;
        let mut log = GapLog::new(10, ts);
        for k in 0..10 {
            log.observe(k, times(k, ts, 0, 1_000));
        }
        let m = attribute([5], 0, &[&log]);
        assert_eq!(m.unexplained, 1);
    }
}
