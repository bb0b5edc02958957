//! The parent's watch over its worker processes while the run goes on: their ends, a death (its stdout
//! closed), a hang (its progress stalled past the hang bound: it is killed and reaped as a dead one), the
//! `kill:` and `hang:` injections (the signal sent when the named worker's progress reaches the period),
//! Ctrl-C and the progress bar.
//!
//! The parent sleeps in `poll` on the workers' stdout pipes (an end writes a byte, a death closes the
//! pipe: either wakes it at once), and otherwise wakes every [`WAKE_MS`] to read the progress the
//! workers publish in the control mapping (`ControlBlock::beats`). Nothing here runs in the loop: the
//! workers only store their beat, once a period, with no system call.

use std::os::fd::AsRawFd;
use std::os::unix::process::ExitStatusExt;
use std::process::{Child, ChildStdin, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use super::control::ControlBlock;
use super::job::ENDED;
use crate::runtime::faults::inject::{FaultKind, Injection};
use crate::runtime::time::timing::Timing;
use crate::runtime::Mode;

/// How often the parent wakes when no worker ends or dies, ms: the resolution of the hang watch and of
/// the progress bar. Each wake is a `poll` return and a few relaxed loads (a few us of a core, 20 times
/// a second).
pub const WAKE_MS: i32 = 50;

/// The least hang bound, ns: a worker whose progress has not moved for this long (or the longer bound
/// [`hang_bound_ns`] gives) is hung.
pub const MIN_HANG_NS: u64 = 1_000_000_000;

/// The hang bound of a run, ns: the larger of [`MIN_HANG_NS`], twice the D/A board's watchdog, twice the
/// drive's, and 1000 periods, plus the longest stall injected into it. Why: the safe state is the
/// watchdogs' job, not the parent's (the survivors' D/A board and drive zero the outputs within their own
/// times, whether or not the parent has seen anything), so the bound need not be short; it must only
/// never take a live worker for a hung one. A worker's progress stops while its core is taken: the host's
/// gaps measured here are 1-5.5 ms (docs/benchmarks.md), the RT throttling pauses a SCHED_FIFO worker for
/// 50 ms a second, a loaded machine preempts for tens of ms, and an injected stall spins up to 1 s. One
/// second is 10 times the drive's 100 ms and 200 times the longest gap seen.
pub fn hang_bound_ns(
    dac_watchdog_ns: u64,
    drive_watchdog_ns: u64,
    ts_ns: u64,
    stall_ns: u64,
) -> u64 {
    MIN_HANG_NS
        .max(2 * dac_watchdog_ns)
        .max(2 * drive_watchdog_ns)
        .max(1000 * ts_ns)
        + stall_ns
}

/// One worker process.
pub(super) struct Proc {
    /// The process.
    pub child: Child,
    /// The job pipe, kept open for the whole run: the worker's lifeline (end of file: the parent is gone).
    pub stdin: Option<ChildStdin>,
    /// The nodes it runs, `plant+encoder+dac`.
    pub nodes: String,
    /// Whether it runs the plant.
    pub plant: bool,
    /// Its status once reaped.
    pub status: Option<ExitStatus>,
}

/// How a process ended, in words.
pub(super) fn how(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(s)) => {
            let name = match s {
                libc::SIGKILL => "SIGKILL",
                libc::SIGSEGV => "SIGSEGV",
                libc::SIGABRT => "SIGABRT",
                libc::SIGTERM => "SIGTERM",
                libc::SIGBUS => "SIGBUS",
                libc::SIGINT => "SIGINT",
                _ => "a signal",
            };
            format!("killed by {name} (signal {s})")
        }
        (None, None) => "ended".into(),
    }
}

/// What the watch needs of the run.
pub(super) struct Plan<'a> {
    /// Lockstep or real time.
    pub mode: Mode,
    /// The sampling period, ns.
    pub ts_ns: u64,
    /// The run's timing (its clock and the release of period 0).
    pub timing: &'a Timing,
    /// The control mapping.
    pub block: &'a ControlBlock,
    /// Ctrl-C.
    pub interrupt: &'a AtomicBool,
    /// The hang bound, ns ([`hang_bound_ns`]).
    pub hang_bound_ns: u64,
    /// In real time, the periods the survivors run on after a fault before they stop: the watchdogs'
    /// time and a margin, so that their safe state is reached and in their records.
    pub settle_periods: u64,
    /// How far past the progress and the clock a stop lands, periods (as in a threaded run).
    pub stop_margin: u64,
    /// The `kill:` and `hang:` injections, each with the index of the worker that runs its node.
    pub signals: Vec<(usize, Injection)>,
}

/// A worker process that died or hung, as the watch saw it.
#[derive(Debug, Clone)]
pub(super) struct Seen {
    /// Its index.
    pub worker: usize,
    /// Its pid.
    pub pid: u32,
    /// What happened, in words.
    pub what: String,
    /// Whether it hung (its progress stalled) rather than died.
    pub hung: bool,
    /// The injection that did it, if one did.
    pub injected: Option<Injection>,
    /// The periods its worker had stepped at the fault.
    pub period: u64,
    /// The fault's instant, ns of run time.
    pub at_ns: u64,
    /// How it was seen.
    pub detected_by: String,
    /// When it was seen, ns of run time.
    pub detected_at_ns: u64,
}

/// What the watch saw.
pub(super) struct Watched {
    /// Ctrl-C came.
    pub interrupted: bool,
    /// The workers that died or hung, in the order seen.
    pub faults: Vec<Seen>,
}

/// The state letter of process `pid` in `/proc/PID/stat` (`R`, `S`, `T` for stopped by a signal, ...).
fn proc_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit_once(')')?
        .1
        .split_whitespace()
        .next()?
        .chars()
        .next()
}

/// An injection sent: the periods its worker had stepped and the instant, ns of run time.
type Sent = Option<(u64, u64)>;

/// Watches `procs` until every one has ended or is gone. `lose(w)` declares worker `w`'s link halves
/// lost (the others see their links abandoned). After a fault the survivors run on (real time) for
/// `plan.settle_periods`, so that their watchdogs bring the outputs to the safe state, then stop; a fault
/// of the plant's process, or any in lockstep, stops them at once.
pub(super) fn watch(
    procs: &mut [Proc],
    plan: &Plan<'_>,
    on_progress: &mut dyn FnMut(u64),
    lose: &mut dyn FnMut(usize),
) -> Watched {
    let n = procs.len();
    let block = plan.block;
    let beat = |w: usize| block.beats.get(w).map_or(0, |b| b.load(Ordering::Relaxed));
    let now = || plan.timing.now_run_ns();
    let mut ended = vec![false; n];
    // each worker's beat and when it last moved, ns of run time
    let mut moved: Vec<(u64, u64)> = (0..n).map(|w| (beat(w), now())).collect();
    let mut pending: Vec<(usize, Injection, Sent)> =
        plan.signals.iter().map(|&(w, i)| (w, i, None)).collect();
    let mut faults: Vec<Seen> = Vec::new();
    let mut interrupted = false;
    let mut last_progress = Instant::now();
    // stops the survivors after worker `w`'s fault at its period `period`
    let stop_after = |plant: bool, period: u64| {
        let done = block.progress.load(Ordering::Relaxed);
        match (plan.mode, plant) {
            (Mode::Realtime, false) => {
                let by_clock = now() / plan.ts_ns + 1;
                block.last_cycle.fetch_min(
                    (period + plan.settle_periods).max(by_clock) + plan.stop_margin,
                    Ordering::Relaxed,
                );
            }
            (mode, _) => {
                let by_clock = match mode {
                    Mode::Realtime => now() / plan.ts_ns + 1,
                    Mode::Lockstep => 0,
                };
                block
                    .last_cycle
                    .fetch_min(by_clock.max(done) + 1, Ordering::Relaxed);
                block.abort.store(true, Ordering::Relaxed);
            }
        }
    };
    let sent_to = |pending: &[(usize, Injection, Sent)], w: usize, kind: FaultKind| {
        pending
            .iter()
            .find(|p| p.0 == w && p.1.kind == kind && p.2.is_some())
            .map(|p| (p.1, p.2.unwrap_or_default()))
    };
    loop {
        let faults_before = faults.len();
        let watched: Vec<usize> = (0..n)
            .filter(|&w| !ended[w] && procs[w].status.is_none())
            .collect();
        if watched.is_empty() {
            break;
        }
        // sooner when an injection is due (real time: its period's release)
        let mut wake = WAKE_MS;
        for (w, inj, sent) in &pending {
            if sent.is_none() && watched.contains(w) {
                let left_ms =
                    inj.period.saturating_mul(plan.ts_ns).saturating_sub(now()) / 1_000_000;
                wake = wake.min(i32::try_from(left_ms).unwrap_or(WAKE_MS).max(1));
            }
        }
        let mut fds: Vec<libc::pollfd> = watched
            .iter()
            .map(|&w| libc::pollfd {
                fd: procs[w].child.stdout.as_ref().map_or(-1, |o| o.as_raw_fd()),
                events: libc::POLLIN,
                revents: 0,
            })
            .collect();
        // SAFETY: `fds` is a valid array of `fds.len()` pollfd structs that outlives the call.
        let ready = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, wake) };
        let done = block.progress.load(Ordering::Relaxed);
        if last_progress.elapsed() >= Duration::from_millis(200) {
            on_progress(done);
            last_progress = Instant::now();
        }
        if !interrupted && plan.interrupt.load(Ordering::Relaxed) {
            interrupted = true;
            // no released worker runs ahead of the clock, and no other one ahead of the plant
            let by_clock = match plan.mode {
                Mode::Realtime => now() / plan.ts_ns + 1,
                Mode::Lockstep => 0,
            };
            block
                .last_cycle
                .fetch_min(done.max(by_clock) + plan.stop_margin, Ordering::Relaxed);
        }
        // the injections due: the signal once the named worker has stepped the period
        for (w, inj, sent) in pending.iter_mut() {
            let alive = !ended[*w] && procs[*w].status.is_none();
            if sent.is_some() || !alive {
                continue;
            }
            let b = beat(*w);
            if b >= inj.period {
                if let Some(sig) = inj.kind.signal() {
                    // SAFETY: kill with the pid of a child this process started and has not reaped
                    // (so the pid is still its), and a valid signal.
                    unsafe { libc::kill(procs[*w].child.id() as libc::pid_t, sig) };
                    *sent = Some((b, now()));
                }
            }
        }
        // ends and deaths
        if ready > 0 {
            for (f, &w) in fds.iter().zip(&watched) {
                if f.revents == 0 {
                    continue;
                }
                let p = &mut procs[w];
                let mut byte = [0u8; 1];
                let got = p
                    .child
                    .stdout
                    .as_mut()
                    .map_or(Ok(0), |o| std::io::Read::read(o, &mut byte));
                if matches!(got, Ok(1)) && byte[0] == ENDED {
                    ended[w] = true;
                    continue;
                }
                // its stdout closed before its worker ended: it died (reaped now, it is exiting)
                let st = p.child.wait().ok();
                p.status = st;
                let seen_ns = now();
                let injected = sent_to(&pending, w, FaultKind::Kill);
                let (period, at_ns) = injected.map_or((beat(w), seen_ns), |i| i.1);
                lose(w);
                stop_after(p.plant, period);
                faults.push(Seen {
                    worker: w,
                    pid: p.child.id(),
                    what: st.map_or("ended, its status unknown".into(), how),
                    hung: false,
                    injected: injected.map(|i| i.0),
                    period,
                    at_ns,
                    detected_by: "its stdout closed (poll), and waitpid gave its status".into(),
                    detected_at_ns: seen_ns,
                });
            }
        }
        // hangs: progress that has not moved for the bound
        let t = now();
        let mut stalled = Vec::new();
        for &w in &watched {
            if ended[w] || procs[w].status.is_some() {
                continue;
            }
            let b = beat(w);
            if b != moved[w].0 {
                moved[w] = (b, t);
            } else if t.saturating_sub(moved[w].1) >= plan.hang_bound_ns {
                stalled.push(w);
            }
        }
        if plan.mode == Mode::Lockstep && stalled.len() > 1 {
            // in lockstep a worker waiting for a hung one stops moving too: the hung one is the one the
            // kernel shows stopped, else the one behind (it stopped first), else the first
            let pick = stalled
                .iter()
                .copied()
                .min_by_key(|&w| {
                    let stopped = proc_state(procs[w].child.id()) == Some('T');
                    (!stopped, moved[w].0, w)
                })
                .unwrap_or(stalled[0]);
            stalled = vec![pick];
        }
        for w in stalled {
            let p = &mut procs[w];
            let pid = p.child.id();
            let stopped = proc_state(pid) == Some('T');
            let _ = p.child.kill();
            p.status = p.child.wait().ok();
            let injected = sent_to(&pending, w, FaultKind::Hang);
            let (period, at_ns) = injected.map_or(moved[w], |i| i.1);
            let stalled_ms = t.saturating_sub(moved[w].1) as f64 * 1e-6;
            lose(w);
            stop_after(p.plant, period);
            faults.push(Seen {
                worker: w,
                pid,
                what: format!(
                    "stopped (hung{}): its progress stayed at {} periods; killed by the parent (SIGKILL) and reaped",
                    if stopped { ", the kernel showed it stopped by a signal" } else { "" },
                    moved[w].0
                ),
                hung: true,
                injected: injected.map(|i| i.0),
                period,
                at_ns,
                detected_by: format!(
                    "its progress stalled for {stalled_ms:.0} ms (the hang bound is {:.0} ms)",
                    plan.hang_bound_ns as f64 * 1e-6
                ),
                detected_at_ns: t,
            });
        }
        if faults.len() > faults_before {
            // after a fault the others may wait a moment for the frames it will not send (lockstep): the
            // bound runs again from now
            for m in moved.iter_mut() {
                m.1 = t;
            }
        }
    }
    Watched {
        interrupted,
        faults,
    }
}
