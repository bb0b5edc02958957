//! The runtime's monotonic clock and spinning waits. Only the runtime reads clocks; nodes and links get
//! instants passed in.
//!
//! One timebase per process, chosen once ([`select`], the `--clock` flag): the TSC where it is sound (see
//! `crate::runtime::time::tsc`), else `Instant` (`CLOCK_MONOTONIC` through the vDSO). Every clock of the process then
//! releases, stamps and (through [`Clock::monotonic_ns`]) sleeps on it.
//!
//! A test can give a run a [`Script`] instead ([`Clock::scripted`], `LoopSpec::scripted_clock`): a clock
//! whose every reading advances time by a fixed tick, and which jumps forward at the instants the test
//! chose (a core taken away for that long). The stages take the clock they are given, so the whole run
//! happens on the script's time, and a run on one worker is then a pure function of the scenario and the
//! script: which periods miss, and why, can be asserted period by period.

use std::fmt;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::Instant;

use crate::runtime::time::tsc;

/// Which clock the user asks for (`--clock`).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum ClockSource {
    /// The TSC if it is sound on this machine's cores, else `Instant`.
    #[default]
    Auto,
    /// The TSC; refused where it is not sound.
    Tsc,
    /// `Instant` (`clock_gettime(CLOCK_MONOTONIC)` through the vDSO).
    Instant,
}

/// The timebase in use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Timebase {
    /// `lfence; rdtsc`, scaled to ns.
    Tsc,
    /// `Instant::now()`.
    Instant,
    /// A test's [`Script`].
    Scripted,
}

impl fmt::Display for Timebase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            Timebase::Tsc => "tsc",
            Timebase::Instant => "instant",
            Timebase::Scripted => "scripted",
        })
    }
}

/// `--clock tsc` where the TSC is not sound.
#[derive(Debug, thiserror::Error)]
#[error(
    "--clock tsc: the TSC cannot be the loop's clock here: {why} (use --clock auto or instant)"
)]
pub struct ClockError {
    /// What the check found.
    pub why: String,
}

static TIMEBASE: OnceLock<Timebase> = OnceLock::new();

/// Chooses the process's timebase; the first choice stands (a later call returns it). With `auto` and on the
/// first [`Clock::start`] without a choice, the TSC is checked (once per process: some 10-40 ms).
///
/// # Errors
/// `tsc` asked for where it is not sound.
pub fn select(source: ClockSource) -> Result<Timebase, ClockError> {
    let chosen = match source {
        ClockSource::Instant => Timebase::Instant,
        ClockSource::Auto => auto(),
        ClockSource::Tsc => {
            let c = tsc::check();
            if !c.sound {
                return Err(ClockError { why: c.why.clone() });
            }
            Timebase::Tsc
        }
    };
    Ok(*TIMEBASE.get_or_init(|| chosen))
}

/// The timebase chosen so far, if any (no check is run).
pub fn chosen() -> Option<Timebase> {
    TIMEBASE.get().copied()
}

/// The process's timebase (the automatic choice if none was made).
pub fn timebase() -> Timebase {
    *TIMEBASE.get_or_init(auto)
}

fn auto() -> Timebase {
    if tsc::check().sound {
        Timebase::Tsc
    } else {
        Timebase::Instant
    }
}

/// TSC ticks to ns: `ns = (ticks - origin) * mult / 2^32`.
#[derive(Debug, Clone, Copy)]
struct TscScale {
    origin: u64,
    mult: u64,
}

impl TscScale {
    #[inline]
    fn ns(&self, ticks: u64) -> u64 {
        ((u128::from(ticks.wrapping_sub(self.origin)) * u128::from(self.mult)) >> 32) as u64
    }
}

/// A [`Clock`] as numbers, to hand to another process ([`Clock::parts`], [`Clock::from_parts`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ClockParts {
    /// `CLOCK_MONOTONIC` at the clock's origin, ns.
    pub origin_mono_ns: u64,
    /// On the TSC: its reading at the origin, and the scale (`ns = (ticks - origin) * mult / 2^32`).
    pub tsc: Option<(u64, u64)>,
}

/// A monotonic clock in integer nanoseconds since its origin, on the process's timebase.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    origin: Instant,
    /// `CLOCK_MONOTONIC` at the origin, ns (read right after it: off by the tens of ns between the two
    /// reads, which only the sleeping waits use, and they spin the rest).
    origin_mono_ns: u64,
    /// The TSC's scale, when it is the timebase.
    tsc: Option<TscScale>,
    /// The script, when a test drives the time (then `tsc` is none).
    script: Option<&'static Script>,
}

fn monotonic_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec the call fills.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Clock {
    /// A clock whose zero is now, on the process's timebase ([`timebase`]).
    pub fn start() -> Clock {
        Clock::on(timebase())
    }

    /// A clock whose zero is now, on `timebase`. The TSC's scale is the process's calibration; where the
    /// TSC is not sound (or has no rate) the clock is on `Instant` instead (see [`Clock::timebase`]).
    pub fn on(timebase: Timebase) -> Clock {
        let tsc = (timebase == Timebase::Tsc && tsc::check().sound).then(|| TscScale {
            origin: tsc::read(),
            mult: (4_294_967_296.0 / tsc::check().ticks_per_ns).round() as u64,
        });
        Clock {
            origin: Instant::now(),
            origin_mono_ns: monotonic_now_ns(),
            tsc,
            script: None,
        }
    }

    /// What another process needs to read this same clock ([`Clock::from_parts`]): its origin on
    /// `CLOCK_MONOTONIC` and, on the TSC, its origin in ticks and its scale. `None` for a scripted clock
    /// (a test's, of this process only).
    pub fn parts(&self) -> Option<ClockParts> {
        if self.script.is_some() {
            return None;
        }
        Some(ClockParts {
            origin_mono_ns: self.origin_mono_ns,
            tsc: self.tsc.map(|t| (t.origin, t.mult)),
        })
    }

    /// The clock of another process of this machine, from its [`Clock::parts`]: the same origin and scale,
    /// so both read the same instants (`Instant` is `CLOCK_MONOTONIC` on Linux; the TSC is one counter
    /// for every core where it is sound, which the parent checked). On `Instant`, the origin is placed
    /// from one pair of readings of `CLOCK_MONOTONIC` and `Instant` here, so it is off by the tens of ns
    /// between them (as `origin_mono_ns` is, the other way round).
    pub fn from_parts(p: ClockParts) -> Clock {
        let mono = monotonic_now_ns();
        let now = Instant::now();
        let since = std::time::Duration::from_nanos(mono.saturating_sub(p.origin_mono_ns));
        Clock {
            origin: now.checked_sub(since).unwrap_or(now),
            origin_mono_ns: p.origin_mono_ns,
            tsc: p.tsc.map(|(origin, mult)| TscScale { origin, mult }),
            script: None,
        }
    }

    /// A clock on `script`'s time: every reading is [`Script::read`]. Its sleeps return at once (see
    /// [`Clock::monotonic_ns`]).
    pub fn scripted(script: &'static Script) -> Clock {
        Clock {
            origin: Instant::now(),
            origin_mono_ns: 0,
            tsc: None,
            script: Some(script),
        }
    }

    /// The script it reads, if a test drives it.
    pub fn script(&self) -> Option<&'static Script> {
        self.script
    }

    /// Its timebase.
    pub fn timebase(&self) -> Timebase {
        match (self.tsc, self.script) {
            (Some(_), _) => Timebase::Tsc,
            (None, None) => Timebase::Instant,
            (None, Some(_)) => Timebase::Scripted,
        }
    }

    /// The `CLOCK_MONOTONIC` reading (ns) of this clock's instant `t_ns`, for absolute sleeps. On the TSC it
    /// is mapped from a fresh reading of both clocks, so that a calibration off by some parts per million
    /// does not add up over a long run (a sleep spins the rest anyway). On a [`Script`] every instant
    /// maps to 0, which is past: a sleep returns at once, and the wait spins on the script's time.
    #[inline]
    pub fn monotonic_ns(&self, t_ns: u64) -> u64 {
        match self.tsc {
            None if self.script.is_some() => 0,
            None => self.origin_mono_ns + t_ns,
            Some(_) => {
                let mono = monotonic_now_ns();
                let now = self.now_ns();
                if t_ns >= now {
                    mono + (t_ns - now)
                } else {
                    mono.saturating_sub(now - t_ns)
                }
            }
        }
    }

    /// Nanoseconds since the origin. On the TSC the reading is as it was before scripts existed; on
    /// `Instant` one predictable branch (no script) comes before it.
    #[inline]
    pub fn now_ns(&self) -> u64 {
        match self.tsc {
            Some(s) => s.ns(tsc::read()),
            None => match self.script {
                None => self.origin.elapsed().as_nanos() as u64,
                Some(script) => script.read(),
            },
        }
    }

    /// Spins (no sleep, no system call) until `t_ns`; returns the instant it saw.
    #[inline]
    pub fn spin_until(&self, t_ns: u64) -> u64 {
        loop {
            let now = self.now_ns();
            if now >= t_ns {
                return now;
            }
            std::hint::spin_loop();
        }
    }
}

/// A stall of a [`Script`]: at the first reading at or after `offset_ns` into period `period`, time jumps
/// forward by `length_ns` (the thread that read it lost its core for that long).
///
/// A stall of one worker ([`Script::stall_worker`]) fires only at that worker's reading, and holds its
/// thread instead: the reading returns once the other threads' readings have advanced the time past the
/// stall's end, so the other workers run on meanwhile, as when one core is taken away.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stall {
    /// The period it falls in (counted from the run's period 0).
    pub period: u64,
    /// How far into that period it comes, ns.
    pub offset_ns: u64,
    /// How long it lasts, ns.
    pub length_ns: u64,
    /// The worker whose core is taken (the index of its first node in data-flow order, as
    /// [`set_worker`] gave it), or `None`: every thread's time jumps.
    pub worker: Option<usize>,
}

thread_local! {
    /// The worker this thread runs, for the stalls of one worker (none: not a worker).
    static WORKER: std::cell::Cell<Option<usize>> = const { std::cell::Cell::new(None) };
    /// Whether this thread has held a [`Script`]'s turn (its first reading waits for the turn without
    /// passing it: it held none to pass).
    static HELD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Says which worker the calling thread runs (the index of its first node in data-flow order), for the
/// [`Script`]'s stalls of one worker and its turns. A worker on a scripted clock calls it before its first
/// period.
pub fn set_worker(first_node: usize) {
    WORKER.with(|w| w.set(Some(first_node)));
    HELD.with(|h| h.set(false));
}

/// Says that the calling worker reads the script no more in turn (its periods are done): a [`Script`]
/// with turns passes its turn on and skips it from then. A worker on a scripted clock calls it after its
/// last period.
pub fn end_worker(script: &Script) {
    if let Some(t) = &script.turns {
        if let Some(me) = WORKER.with(|w| w.get()).and_then(|w| t.slot(w)) {
            t.done[me].store(true, Ordering::Release);
            if t.turn.load(Ordering::Acquire) == me {
                t.pass_from(me, script.now_ns.load(Ordering::Relaxed));
            }
        }
    }
    WORKER.with(|w| w.set(None));
}

/// Turn-taking among the workers that read a [`Script`] ([`Script::in_turns`]): exactly one of them runs
/// between two readings, and each reading hands the turn to the next worker still running, in a fixed
/// order. The interleaving of the workers is then the code's alone, not the OS's, and a run with several
/// workers is as deterministic as one with one.
#[derive(Debug)]
struct Turns {
    /// The workers, by the index of their first node, in turn order.
    order: Vec<usize>,
    /// The slot (index into `order`) whose turn it is.
    turn: AtomicUsize,
    /// Slots whose worker has ended ([`end_worker`]): skipped.
    done: Vec<AtomicBool>,
    /// Slots whose worker is held by a stall of one worker, until this time (0: not held): skipped
    /// while the time is before it, so the others run on without handing it turns it cannot use.
    held_until: Vec<AtomicU64>,
}

impl Turns {
    fn slot(&self, first_node: usize) -> Option<usize> {
        self.order.iter().position(|&w| w == first_node)
    }

    /// Hands the turn from `me` to the next slot still running and not held at time `now_ns` (back to
    /// `me` if none is).
    fn pass_from(&self, me: usize, now_ns: u64) {
        let n = self.order.len();
        let next = (1..=n)
            .map(|i| (me + i) % n)
            .find(|&s| {
                s == me
                    || !(self.done[s].load(Ordering::Acquire)
                        || self.held_until[s].load(Ordering::Acquire) > now_ns)
            })
            .unwrap_or(me);
        self.turn.store(next, Ordering::Release);
    }

    /// Waits for `me`'s turn; after [`HOLD_GIVE_UP`] of real time (a worker that stopped reading without
    /// saying so) takes it.
    fn wait_for(&self, me: usize) {
        let began = Instant::now();
        while self.turn.load(Ordering::Acquire) != me {
            if began.elapsed() > HOLD_GIVE_UP {
                self.turn.store(me, Ordering::Release);
                break;
            }
            std::hint::spin_loop();
        }
    }

    /// Whether any slot but `me` is still running.
    fn others_running(&self, me: usize) -> bool {
        (0..self.order.len()).any(|s| s != me && !self.done[s].load(Ordering::Acquire))
    }
}

/// How long a held thread waits, in real time, for the other threads to advance the time past its stall
/// before the time is advanced for it (no other thread is reading: they ended, or none was running).
const HOLD_GIVE_UP: std::time::Duration = std::time::Duration::from_secs(2);

/// A time a test decides: one timeline shared by every thread that reads it, starting at 0, advanced by
/// `tick_ns` at each reading (the cost of the work between two readings), and jumping forward at its
/// stalls. The stalls are placed in the run's periods, once the run has said where its period 0 is
/// ([`Script::set_periods`], done by `run_loop`); before that none fires.
///
/// On one worker (every node on one core) the readings come in an order that only the code decides, so
/// the run is deterministic. With several workers the readings of the threads interleave as the OS runs
/// them: time still passes only by readings, but which thread saw a stall is not decided.
///
/// A reading costs one atomic add (two at a stall): not for timing anything, for driving the loop.
#[derive(Debug)]
pub struct Script {
    now_ns: AtomicU64,
    tick_ns: u64,
    /// The clock reading of period 0's release, `u64::MAX` until the run says it.
    t0_ns: AtomicU64,
    ts_ns: AtomicU64,
    /// In the order they fire.
    stalls: Vec<Stall>,
    next: AtomicUsize,
    reads: AtomicU64,
    /// With [`Script::in_turns`]: the workers read in turn.
    turns: Option<Turns>,
}

impl Script {
    /// A script whose every reading advances time by `tick_ns` (at least 1 ns, so that a spin ends), with
    /// no stall.
    pub fn new(tick_ns: u64) -> Script {
        Script {
            now_ns: AtomicU64::new(0),
            tick_ns: tick_ns.max(1),
            t0_ns: AtomicU64::new(u64::MAX),
            ts_ns: AtomicU64::new(0),
            stalls: Vec::new(),
            next: AtomicUsize::new(0),
            reads: AtomicU64::new(0),
            turns: None,
        }
    }

    /// The same script read by the workers in turn: `workers` (each by the index of its first node in
    /// data-flow order, as [`set_worker`] gives it) take turns, one reading each, in this order, so that
    /// exactly one of them runs between two readings and a run with several workers is deterministic.
    /// Threads that are no worker of the list (the run's main thread) read without a turn. Every worker
    /// of the list must read the script and call [`end_worker`] when done (the runtime's workers do);
    /// one that stops reading without it loses its turn after 2 s of real time.
    pub fn in_turns(mut self, workers: &[usize]) -> Script {
        self.turns = Some(Turns {
            order: workers.to_vec(),
            turn: AtomicUsize::new(0),
            done: workers.iter().map(|_| AtomicBool::new(false)).collect(),
            held_until: workers.iter().map(|_| AtomicU64::new(0)).collect(),
        });
        self
    }

    /// This thread's slot in the turns, if the script has turns and this thread is one of their workers.
    fn my_turn(&self) -> Option<(&Turns, usize)> {
        let t = self.turns.as_ref()?;
        let me = t.slot(WORKER.with(|w| w.get())?)?;
        Some((t, me))
    }

    /// The same script with one more stall: `length_ns` lost at `offset_ns` into period `period`.
    pub fn stall(mut self, period: u64, offset_ns: u64, length_ns: u64) -> Script {
        self.stalls.push(Stall {
            period,
            offset_ns,
            length_ns,
            worker: None,
        });
        self.stalls.sort_by_key(|s| (s.period, s.offset_ns));
        self
    }

    /// The same script with one more stall of one worker: the worker whose first node (in data-flow
    /// order) has index `first_node` loses its core for `length_ns` at its first reading at or after
    /// `offset_ns` into period `period`, while the other workers run on (see [`Stall`]).
    pub fn stall_worker(
        mut self,
        first_node: usize,
        period: u64,
        offset_ns: u64,
        length_ns: u64,
    ) -> Script {
        self.stalls.push(Stall {
            period,
            offset_ns,
            length_ns,
            worker: Some(first_node),
        });
        self.stalls.sort_by_key(|s| (s.period, s.offset_ns));
        self
    }

    /// The script for the life of the process (a clock is `Copy` and holds a reference to it).
    pub fn leak(self) -> &'static Script {
        Box::leak(Box::new(self))
    }

    /// Where the run's period 0 is released (a clock reading, ns) and its period, ns: the stalls are placed
    /// from here on.
    pub fn set_periods(&self, t0_ns: u64, ts_ns: u64) {
        self.ts_ns.store(ts_ns, Ordering::Relaxed);
        self.t0_ns.store(t0_ns, Ordering::Relaxed);
    }

    /// The clock reading of `offset_ns` into period `k`, once the run has placed its periods.
    pub fn instant_ns(&self, k: u64, offset_ns: u64) -> Option<u64> {
        let t0 = self.t0_ns.load(Ordering::Relaxed);
        (t0 != u64::MAX).then(|| {
            t0.saturating_add(k.saturating_mul(self.ts_ns.load(Ordering::Relaxed)))
                .saturating_add(offset_ns)
        })
    }

    /// One reading: the time now, then time advances by the tick; at the first reading at or past a stall's
    /// instant, the stall's length is added first (this reading sees the time after it).
    pub fn read(&self) -> u64 {
        let turn = self.my_turn();
        if let Some((t, me)) = turn {
            // the turn held since the last reading goes on to the next worker; this reading comes at
            // this worker's next turn
            if HELD.with(|h| h.replace(true)) {
                t.pass_from(me, self.now_ns.load(Ordering::Relaxed));
            }
            t.wait_for(me);
        }
        self.reads.fetch_add(1, Ordering::Relaxed);
        let t = self.now_ns.fetch_add(self.tick_ns, Ordering::Relaxed);
        let i = self.next.load(Ordering::Relaxed);
        if let Some(s) = self.stalls.get(i) {
            let due = self.instant_ns(s.period, s.offset_ns);
            let mine = s.worker.is_none_or(|w| WORKER.with(|c| c.get()) == Some(w));
            if mine
                && due.is_some_and(|d| t >= d)
                && self
                    .next
                    .compare_exchange(i, i + 1, Ordering::Relaxed, Ordering::Relaxed)
                    .is_ok()
            {
                if s.worker.is_none() {
                    self.now_ns.fetch_add(s.length_ns, Ordering::Relaxed);
                    return t + s.length_ns;
                }
                // held: the others' readings move the time on; this thread sees it again past the end
                let end = t.saturating_add(s.length_ns);
                // in turns: skipped by the others until the time passes the end, the turn handed on
                if let Some((tt, me)) = turn {
                    tt.held_until[me].store(end, Ordering::Release);
                    tt.pass_from(me, t);
                }
                let began = Instant::now();
                while self.now_ns.load(Ordering::Relaxed) < end {
                    let alone = turn.is_some_and(|(tt, me)| !tt.others_running(me));
                    if alone || began.elapsed() > HOLD_GIVE_UP {
                        self.now_ns.fetch_max(end, Ordering::Relaxed);
                        break;
                    }
                    std::hint::spin_loop();
                }
                if let Some((tt, me)) = turn {
                    tt.held_until[me].store(0, Ordering::Release);
                    tt.wait_for(me);
                }
                return self.now_ns.fetch_add(self.tick_ns, Ordering::Relaxed);
            }
        }
        t
    }

    /// How many stalls it was given.
    pub fn stalls(&self) -> usize {
        self.stalls.len()
    }

    /// How many of its stalls have fired.
    pub fn stalls_fired(&self) -> usize {
        self.next.load(Ordering::Relaxed)
    }

    /// How many readings it gave.
    pub fn reads(&self) -> u64 {
        self.reads.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each reading advances by the tick; a stall fires once, at the first reading at or past its instant
    /// (not before the periods are placed), and that reading sees the time after it.
    #[test]
    fn a_script_ticks_and_stalls_once() {
        let s = Script::new(10).stall(1, 5, 1_000).leak();
        let c = Clock::scripted(s);
        assert_eq!(c.timebase(), Timebase::Scripted);
        assert_eq!((c.now_ns(), c.now_ns()), (0, 10));
        // period 1 at 100 ns of 100 ns periods, offset 5: instant 105; nothing fires before the placement
        for _ in 0..20 {
            c.now_ns();
        }
        assert_eq!(s.stalls_fired(), 0);
        s.set_periods(0, 100);
        assert_eq!(c.now_ns(), 220 + 1_000, "the first reading past 105 jumps");
        assert_eq!(c.now_ns(), 1_230, "and the tick goes on from there");
        assert_eq!(s.stalls_fired(), 1);
        assert_eq!(c.spin_until(1_300), 1_300);
        assert_eq!(c.monotonic_ns(5_000), 0, "a sleep returns at once");
        assert_eq!(s.reads(), 2 + 20 + 2 + 7);
    }

    /// A stall of one worker fires only at that worker's reading and holds its thread until another
    /// thread's readings have moved the time past its end; a thread of no worker, or of another, is not
    /// held.
    #[test]
    fn a_stall_of_one_worker_holds_only_its_thread() {
        let s = Script::new(10).stall_worker(2, 0, 0, 1_000).leak();
        s.set_periods(0, 100);
        let c = Clock::scripted(s);
        // this thread is no worker: the stall does not fire here
        assert_eq!((c.now_ns(), c.now_ns()), (0, 10));
        assert_eq!(s.stalls_fired(), 0);
        let held = std::thread::spawn(move || {
            set_worker(2);
            c.now_ns()
        });
        // the held thread's reading returns only once the time is past 20 + 1000
        while s.stalls_fired() == 0 {
            std::hint::spin_loop();
        }
        let mut last = 0;
        while !held.is_finished() {
            last = c.now_ns();
        }
        let seen = held.join().unwrap();
        assert!(seen >= 1_020, "{seen}");
        assert!(
            last >= 1_000,
            "the other thread's readings moved the time on: {last}"
        );
    }

    /// The TSC clock (where sound) and the `Instant` clock, started together and read together, agree on
    /// the time elapsed over 30 ms within 0.1 % (the calibration's error is parts per million): the scale
    /// is right, and both count from their start.
    #[test]
    fn the_tsc_clock_and_the_instant_clock_agree() {
        if !tsc::check().sound {
            eprintln!("TSC not sound here: {}", tsc::check().why);
            return;
        }
        let (a, b) = (Clock::on(Timebase::Tsc), Clock::on(Timebase::Instant));
        assert_eq!(
            (a.timebase(), b.timebase()),
            (Timebase::Tsc, Timebase::Instant)
        );
        let (a0, b0) = (a.now_ns(), b.now_ns());
        assert!(a0 < 10_000_000 && b0 < 10_000_000, "{a0} {b0}");
        std::thread::sleep(std::time::Duration::from_millis(30));
        let (a1, b1) = (a.now_ns(), b.now_ns());
        let (da, db) = ((a1 - a0) as f64, (b1 - b0) as f64);
        assert!(db >= 30e6, "{db}");
        assert!((da / db - 1.0).abs() < 1e-3, "tsc {da} ns, instant {db} ns");
    }

    /// On either timebase, the monotonic instant of `now + d` is `CLOCK_MONOTONIC` now plus `d` (within
    /// the reads between), so that an absolute sleep to it ends at `now + d` of the clock.
    #[test]
    fn monotonic_instants_map_on_both_timebases() {
        for tb in [Timebase::Instant, Timebase::Tsc] {
            if tb == Timebase::Tsc && !tsc::check().sound {
                continue;
            }
            let c = Clock::on(tb);
            std::thread::sleep(std::time::Duration::from_millis(2));
            let t = c.now_ns() + 5_000_000;
            let mapped = c.monotonic_ns(t);
            let expect = monotonic_now_ns() + 5_000_000;
            let off = mapped as i64 - expect as i64;
            assert!(off.abs() < 1_000_000, "{tb}: {off} ns");
            // an instant already past maps into the past
            assert!(c.monotonic_ns(0) < monotonic_now_ns(), "{tb}");
        }
    }

    /// The scale is exact for whole ticks: 2^32 / rate ns per tick.
    #[test]
    fn the_tsc_scale_converts_ticks_to_ns() {
        let s = TscScale {
            origin: 1_000,
            mult: (4_294_967_296.0f64 / 2.5).round() as u64,
        };
        assert_eq!(s.ns(1_000), 0);
        assert_eq!(s.ns(1_000 + 2_500_000_000), 999_999_999);
        // wrapping past u64::MAX keeps counting forward
        let w = TscScale {
            origin: u64::MAX - 9,
            mult: 1 << 32,
        };
        assert_eq!(w.ns(10), 20);
    }
}
