//! A worker process (`deltaloop __worker`): reads its [`Job`] from stdin, builds the nodes from the
//! effective scenario, keeps its worker's stages, opens its links to the other workers from the inherited
//! memfds, reports ready, waits for the release of period 0, runs its worker as a thread would
//! (`worker::run`), waits until every worker has ended, drains, stops its boards and writes its
//! records back on stdout.
//!
//! Its lifeline is stdin: only the parent holds the write end, so end of file means the parent is gone,
//! and the worker leaves at once (`_exit`); `PR_SET_PDEATHSIG` (set between fork and exec) is the second
//! line. SIGINT is ignored (set between fork and exec too): Ctrl-C reaches the parent only.

use std::io::{Read, Write};
use std::os::fd::{BorrowedFd, FromRawFd, RawFd};
use std::sync::atomic::Ordering;
use std::time::Duration;

use deltaloop_channels::{
    memfd_rx, memfd_tx, udp_rx, udp_rx_delayed, udp_tx, LinkKind, Plain, Rx, Tx, Wire,
};

use super::control::{open_for_life, ControlBlock};
use super::job::{read_job, write_back, Back, Job, LinkEnd, ENDED};
use super::ProcessError;
use crate::runtime::host::harden::{lock_memory, MemLock};
use crate::runtime::placement::{NodeId, Placement};
use crate::runtime::run::{local_link, stages_of, Links, LoopSpec};
use crate::runtime::stage::handback::{records, stop_held, LINK_NAMES};
use crate::runtime::stage::worker;
use crate::runtime::time::clock::Clock;
use crate::runtime::time::timing::Timing;
use crate::runtime::Mode;

/// Exit status of a worker whose parent is gone.
pub const EXIT_PARENT_GONE: i32 = 70;

/// The worker process's whole life; returns once its records are written (the caller exits 0).
///
/// # Errors
/// [`ProcessError`] for a bad job (another version, too long, not a job), a parent that is not the one
/// named, links or a control mapping that cannot be opened, or a scenario that does not build.
pub fn main() -> Result<(), ProcessError> {
    let mut stdin = std::io::stdin().lock();
    let job = read_job(&mut stdin)?;
    drop(stdin);
    // SAFETY: getppid takes nothing and cannot fail.
    let ppid = unsafe { libc::getppid() };
    if u32::try_from(ppid).ok() != Some(job.parent_pid) {
        // the parent died before PR_SET_PDEATHSIG could take effect: nobody to work for
        // SAFETY: _exit ends the process at once, as intended.
        unsafe { libc::_exit(EXIT_PARENT_GONE) };
    }
    let control = open_for_life(job.control_fd)?;
    lifeline(control);
    if let Some(fd) = job.seconds_fd {
        super::seconds_map::open(fd)?;
    }
    if let Some(fd) = job.live_fd {
        super::live_map::open(fd)?;
    }
    let built = job
        .scenario
        .build(job.trace, job.harden)
        .map_err(|e| ProcessError::Job(format!("the scenario does not build: {e}")))?;
    let mut spec = built.spec;
    spec.keep_period_work = job.keep_period_work;
    // `--plant replay`: the counts the parent read, in the job of the plant's worker
    spec.replay = job.replay.as_deref().map(std::sync::Arc::from);
    if spec.ts_ns != job.ts_ns || spec.cycles != job.cycles {
        return Err(ProcessError::Job(format!(
            "the scenario builds Ts = {} ns and {} periods here, the parent's {} ns and {} periods",
            spec.ts_ns, spec.cycles, job.ts_ns, job.cycles
        )));
    }
    let me = job.worker;
    let placement = spec.placement.clone();
    if me >= placement.workers.len() {
        return Err(ProcessError::Job(format!(
            "worker {me} of a placement of {} workers",
            placement.workers.len()
        )));
    }
    let links = links(&spec, &job, &placement, me)?;
    let mut stages = stages_of(&spec, built.nodes, links)?;
    let taps_lost = super::taps::open(&job.taps, &mut stages)?;
    let shared = control.shared(me);
    // the timing as the parent's, but for t0, known at the release
    let clock = Clock::from_parts(job.clock);
    let held: Vec<NodeId> = NodeId::ALL
        .into_iter()
        .filter(|&n| placement.worker_of(n) == Some(me))
        .collect();
    // hardened as the threads are: the memory locked here (the parent locks its own), SCHED_FIFO asked
    // by `worker::run` itself
    if let Some(MemLock { error: Some(e), .. }) = spec.harden.map(|_| lock_memory()) {
        eprintln!("warning: worker {me}: mlockall refused ({e})");
    }
    let timing = Timing {
        mode: spec.mode,
        policy: spec.policy,
        ts_ns: spec.ts_ns,
        clock,
        t0_ns: 0,
        overrun: spec.overrun,
        wait: spec.wait,
    };
    stages.arm(&shared.abort, &spec.faults, &timing);
    // `--timeline`, `--break-*`: this worker's stages' and periods' stamps, lent to them as in a threaded
    // run, the break state in the parent's mapping
    let mut stamp_set = match spec.mode {
        Mode::Realtime => super::stamps_back::set(
            job.timeline,
            job.breaks.as_ref(),
            placement.workers.len(),
            timing.depth(NodeId::Dac),
            spec.ts_ns,
        )?,
        Mode::Lockstep => None,
    };
    if let Some(set) = stamp_set.as_mut() {
        stages.swap_stamps(&mut set.plant, &mut set.boards);
    }
    let outcome = {
        let mut lent = stages.lend(&placement)?;
        let mine = std::mem::take(&mut lent[me]);
        drop(lent);
        // pinned (and the memory locked) before it reports ready
        if !core_affinity::set_for_current(core_affinity::CoreId { id: job.core }) {
            eprintln!("warning: worker {me}: pinning to core {} failed", job.core);
        }
        control.ready.fetch_add(1, Ordering::AcqRel);
        loop {
            match control.go.load(Ordering::Acquire) {
                0 => std::thread::sleep(Duration::from_micros(50)),
                1 => break,
                _ => return Ok(()),
            }
        }
        let timing = Timing {
            t0_ns: control.t0_ns.load(Ordering::Acquire),
            ..timing
        };
        let keep_work = spec.keep_period_work && spec.mode == Mode::Realtime;
        worker::run(
            mine,
            job.core,
            timing,
            &shared,
            spec.harden,
            keep_work,
            stamp_set.as_mut().and_then(|s| s.workers.get_mut(me)),
        )
    };
    control.ended.fetch_add(1, Ordering::AcqRel);
    let mut out = std::io::stdout().lock();
    out.write_all(&[ENDED])
        .and_then(|()| out.flush())
        .map_err(super::job::FrameError::from)?;
    // nothing is drained before every worker has ended (nothing sends any more)
    while control.drain.load(Ordering::Acquire) == 0 {
        std::thread::sleep(Duration::from_millis(1));
    }
    // the stamps packed once every worker has ended: no break is announced after this
    let stamps = stamp_set.map(|mut set| {
        stages.swap_stamps(&mut set.plant, &mut set.boards);
        super::stamps_back::pack(set, me, &held)
    });
    let codes = stop_held(&mut stages, &held);
    let stopped_ns = clock.now_ns();
    let stages_back = records(&mut stages, &held, codes);
    let back = Back {
        worker: outcome,
        stages: stages_back,
        stopped_ns,
        taps_lost: taps_lost.counts(),
        stamps,
        remote: None,
    };
    write_back(&mut out, &back)?;
    Ok(())
}

/// Watches stdin (after the job): end of file or an error means the parent is gone; the worker then
/// stops every worker of the run it can reach (the shared stop and abort) and leaves at once.
fn lifeline(control: &'static ControlBlock) {
    let spawned = std::thread::Builder::new()
        .name("deltaloop-lifeline".into())
        .spawn(move || {
            let mut buf = [0u8; 64];
            let mut stdin = std::io::stdin();
            loop {
                match stdin.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
            }
            control.last_cycle.fetch_min(0, Ordering::Relaxed);
            control.abort.store(true, Ordering::Relaxed);
            // SAFETY: _exit ends the process at once, as intended (no unwinding, no atexit handlers).
            unsafe { libc::_exit(EXIT_PARENT_GONE) };
        });
    if spawned.is_err() {
        // without a lifeline the PR_SET_PDEATHSIG still ends the worker with its parent
        eprintln!("warning: the worker's lifeline thread could not start");
    }
}

/// The four links as this worker holds them: a link between two of its stages is of the spec's `--link`
/// kind, inside this process; a link to another worker is the memfd the parent made, opened from the
/// inherited fd (the fd closed after: the mapping holds the memory), or a UDP socket (inherited, or bound
/// here inside a network namespace); a half this worker does not hold belongs to a stage it never steps,
/// and is a stand-in link's.
fn links(
    spec: &LoopSpec,
    job: &Job,
    placement: &Placement,
    me: usize,
) -> Result<Links, ProcessError> {
    Ok(Links {
        counts: link_of(spec, job, placement, me, 0)?,
        states: link_of(spec, job, placement, me, 1)?,
        commands: link_of(spec, job, placement, me, 2)?,
        codes: link_of(spec, job, placement, me, 3)?,
    })
}

/// The UDP socket of one end: the inherited one, or one bound here at `bind`.
fn udp_socket(
    bind: std::net::SocketAddr,
    fd: Option<RawFd>,
    name: &str,
) -> Result<std::net::UdpSocket, ProcessError> {
    match fd {
        // SAFETY: an fd the parent handed this process for this link's socket (inherited at exec), open
        // and this process's alone; the UdpSocket takes it over (and closes it when dropped).
        Some(fd) => Ok(unsafe { std::net::UdpSocket::from_raw_fd(fd) }),
        None => std::net::UdpSocket::bind(bind)
            .map_err(|e| ProcessError::Job(format!("link {name}: bind {bind}: {e}"))),
    }
}

fn link_of<T: Plain + Wire>(
    spec: &LoopSpec,
    job: &Job,
    placement: &Placement,
    me: usize,
    i: usize,
) -> Result<(Tx<T>, Rx<T>), ProcessError> {
    let cap = spec.link_capacity;
    let name = LINK_NAMES[i];
    let from = placement.worker_of(NodeId::ALL[i]);
    let to = placement.worker_of(NodeId::ALL[(i + 1) % 4]);
    let stand_in = || local_link::<T>(LinkKind::Rtrb, cap, name, i);
    let end = || -> Result<LinkEnd, ProcessError> {
        job.links[i].ok_or_else(|| ProcessError::Job(format!("no end for link {name}")))
    };
    let opened = |fd: RawFd| {
        // SAFETY: an fd the parent handed this process for this link (inherited at exec), open until
        // closed below; borrowed only for the open.
        unsafe { BorrowedFd::borrow_raw(fd) }
    };
    let close = |fd: RawFd| {
        // SAFETY: the inherited fd is this process's alone and is not used after the open (the half
        // maps the memory itself).
        unsafe { libc::close(fd) };
    };
    let udp = |e: deltaloop_channels::UdpError| ProcessError::Job(e.to_string());
    Ok(match (from == Some(me), to == Some(me)) {
        (true, true) => local_link(spec.link, cap, name, i)?,
        (true, false) => {
            let tx = match end()? {
                LinkEnd::Memfd(fd) => {
                    let tx = memfd_tx::<T>(opened(fd), cap, name)?;
                    close(fd);
                    tx
                }
                LinkEnd::Udp { bind, peer, fd } => {
                    udp_tx::<T>(udp_socket(bind, fd, name)?, peer, job.nonce, cap, name)
                        .map_err(udp)?
                }
            };
            (tx, stand_in()?.1)
        }
        (false, true) => {
            let mut rx = match end()? {
                LinkEnd::Memfd(fd) => {
                    let rx = memfd_rx::<T>(opened(fd), cap, name)?;
                    close(fd);
                    rx
                }
                LinkEnd::Udp { bind, fd, .. } => {
                    let sock = udp_socket(bind, fd, name)?;
                    match job.net_delay {
                        None => udp_rx::<T>(sock, job.nonce, cap, name).map_err(udp)?,
                        Some(d) => {
                            let d = deltaloop_channels::netdelay::NetDelay {
                                seed: d.seed.wrapping_add(i as u64),
                                ..d
                            };
                            // the delay stage reads the run's clock (the parent's timebase)
                            let clock = Clock::from_parts(job.clock);
                            let now: deltaloop_channels::NetClock =
                                Box::new(move || clock.now_ns());
                            udp_rx_delayed::<T>(sock, job.nonce, cap, name, d, now).map_err(udp)?
                        }
                    }
                }
            };
            rx.on_hop(crate::runtime::account::seconds::hop, i);
            (stand_in()?.0, rx)
        }
        (false, false) => stand_in()?,
    })
}
