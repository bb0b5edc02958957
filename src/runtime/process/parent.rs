//! A run whose workers are processes: the parent's side. It makes the control mapping and a memfd link
//! for each link between two workers, starts one worker process per worker of the placement (this
//! executable, `__worker`, from the thread that then waits for them), hands each its job on its stdin,
//! waits until all are ready, releases period 0, watches them (progress, Ctrl-C, a death), tells them to
//! drain once every worker has ended, reads their records and computes the report from them alone.
//!
//! Cleanup: every worker process is killed and reaped on every way out of [`run_processes`] that did not
//! reap it (a guard's `Drop`); the memfds are fds and mappings only (nothing in `/dev/shm` or the
//! filesystem), freed by the kernel with the last of them.

use std::io::Write as _;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::os::fd::AsFd as _;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use deltaloop_channels::netdelay::NetDelay;
use deltaloop_channels::{inherit_fd, MemfdLink, Plain, ProcessLinkKind, Side};
use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};

use super::control::ControlMap;
use super::job::{read_back, write_job, Job, LinkEnd};
use super::watch::{hang_bound_ns, how, watch, Plan, Proc};
use super::{lost, ProcessError};
use crate::runtime::account::run_report::RunReport;
use crate::runtime::host::cores::allowed_cores;
use crate::runtime::host::harden::lock_memory;
use crate::runtime::host::procstat::CpuCounters;
use crate::runtime::placement::{NodeId, Placement};
use crate::runtime::run::{
    check_spec, collect, recorded_of, timing_from_now, Ended, Host, LoopSpec,
};
use crate::runtime::stage::handback::{Gathered, LINK_NAMES};
use crate::runtime::stage::stamps::{Recorded, StampSpec};
use crate::runtime::time::clock::{self, Clock, Timebase};
use crate::runtime::time::wait::Wait;
use crate::runtime::{Isolation, Mode};
use crate::scenario::Scenario;

/// How long the workers may take to build their nodes, open their links and pin, s.
pub const READY_TIMEOUT_S: u64 = 60;

/// The hang bound in lockstep, ns: virtual time has no deadline to keep, and a lockstep worker waits (and
/// yields) whenever its peer is behind, so only progress stopped for this long is a hang.
pub const LOCKSTEP_HANG_NS: u64 = 10_000_000_000;

/// The first port of the UDP links' receivers inside network namespaces (link `i` on this port + `i`):
/// the namespaces are the run's own, fresh, so no other socket holds it there.
pub const NETNS_UDP_PORT_BASE: u16 = 47_100;

/// A link between two workers the parent made, as it hands its ends to the workers (`side`: the end's
/// worker sends or receives) and declares a dead one's half lost.
trait CrossLink {
    fn hand_to(&self, cmd: &mut Command, side: Side) -> LinkEnd;
    fn mark_lost(&self, side: Side);
}

impl<T: Plain> CrossLink for MemfdLink<T> {
    fn hand_to(&self, cmd: &mut Command, _side: Side) -> LinkEnd {
        LinkEnd::Memfd(MemfdLink::hand_to(self, cmd))
    }
    fn mark_lost(&self, side: Side) {
        let _ = MemfdLink::mark_lost(self, side);
    }
}

/// A UDP link between two workers: its two ends' addresses, and the sockets when the parent binds them
/// (both workers in its own network namespace: bound here at port 0 and inherited, so no port is
/// picked and then raced for).
struct UdpCross {
    tx: (SocketAddr, Option<UdpSocket>),
    rx: (SocketAddr, Option<UdpSocket>),
}

impl CrossLink for UdpCross {
    fn hand_to(&self, cmd: &mut Command, side: Side) -> LinkEnd {
        let ((bind, sock), peer) = match side {
            Side::Tx => (&self.tx, self.rx.0),
            Side::Rx => (&self.rx, self.tx.0),
        };
        LinkEnd::Udp {
            bind: *bind,
            peer,
            fd: sock.as_ref().map(|s| inherit_fd(cmd, s.as_fd())),
        }
    }
    // a datagram link has no shared state to mark: the survivor's receives time out (missed samples)
    fn mark_lost(&self, _side: Side) {}
}

/// Where the worker processes run on the network (`--process-link udp`; `deltaloop bench network`).
#[derive(Debug, Clone, Default)]
pub struct NetPlan {
    /// Per worker (placement order): the network namespace it runs in and its address there; `None`
    /// (or a shorter list): the parent's namespace, on 127.0.0.1.
    pub hosts: Vec<Option<NetHost>>,
    /// The delay stage on the receiving side of every UDP link (its seed made per link), or none.
    pub delay: Option<NetDelay>,
}

/// A worker's network namespace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NetHost {
    /// The namespace's name: the worker is started as `ip netns exec NAME deltaloop __worker`.
    pub netns: String,
    /// The worker's address inside it.
    pub addr: Ipv4Addr,
}

impl NetPlan {
    fn host(&self, w: usize) -> Option<&NetHost> {
        self.hosts.get(w).and_then(Option::as_ref)
    }
}

fn udp_cross(
    plan: &NetPlan,
    placement: &crate::runtime::placement::Placement,
    from: usize,
    to: usize,
    i: usize,
) -> Result<Box<dyn CrossLink>, ProcessError> {
    let name = LINK_NAMES[i];
    let remote = |w: usize| placement.workers.get(w).and_then(|x| x.host);
    // a worker on another host (`%host=`) binds its own end on that host's address; the end here binds
    // on this host's address toward it
    let toward = [remote(from), remote(to)]
        .into_iter()
        .flatten()
        .next()
        .map(crate::network::route::local_ip_toward)
        .transpose()
        .map_err(|e| ProcessError::Job(format!("link {name}: {e}")))?;
    let end = |w: usize, port: u16| -> Result<(SocketAddr, Option<UdpSocket>), ProcessError> {
        if let Some(h) = remote(w) {
            return Ok((SocketAddr::new(h.ip(), port), None));
        }
        match plan.host(w) {
            Some(h) => Ok((SocketAddr::V4(SocketAddrV4::new(h.addr, port)), None)),
            None => {
                let ip = toward.unwrap_or(std::net::IpAddr::V4(Ipv4Addr::LOCALHOST));
                let s = UdpSocket::bind((ip, 0))
                    .map_err(|e| ProcessError::Job(format!("link {name}: bind {ip}:0: {e}")))?;
                let a = s.local_addr().map_err(|e| {
                    ProcessError::Job(format!("link {name}: the bound socket's address: {e}"))
                })?;
                Ok((a, Some(s)))
            }
        }
    };
    Ok(Box::new(UdpCross {
        tx: end(from, 0)?,
        rx: end(to, NETNS_UDP_PORT_BASE + i as u16)?,
    }))
}

fn cross<T: Plain>(cap: usize, i: usize) -> Result<Box<dyn CrossLink>, ProcessError> {
    Ok(Box::new(MemfdLink::<T>::create(cap, LINK_NAMES[i])?))
}

/// A nonce for the run's datagrams: std's per-process random hash keys, this pid and the time, mixed.
fn run_nonce() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    if let Ok(d) = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH) {
        h.write_u128(d.as_nanos());
    }
    h.finish()
}

/// The worker processes; those not reaped when it is dropped are killed (SIGKILL) and reaped.
struct Procs(Vec<Proc>);

impl Drop for Procs {
    fn drop(&mut self) {
        for p in &mut self.0 {
            if p.status.is_none() {
                let _ = p.child.kill();
                p.status = p.child.wait().ok();
            }
            p.stdin = None;
        }
    }
}

/// SIGPIPE ignored while it lives (a job written to a worker that died already is then an `EPIPE`
/// error, reported, not the parent's death), the disposition before put back after.
struct NoSigpipe(libc::sighandler_t);

impl NoSigpipe {
    fn new() -> NoSigpipe {
        // SAFETY: `signal` with SIG_IGN changes only this process's disposition of SIGPIPE and installs
        // no handler code.
        NoSigpipe(unsafe { libc::signal(libc::SIGPIPE, libc::SIG_IGN) })
    }
}

impl Drop for NoSigpipe {
    fn drop(&mut self) {
        if self.0 != libc::SIG_ERR {
            // SAFETY: puts back the disposition `signal` returned (SIG_DFL or SIG_IGN: deltaloop installs
            // no SIGPIPE handler).
            unsafe { libc::signal(libc::SIGPIPE, self.0) };
        }
    }
}

/// Runs the loop of `spec` with each worker of its placement a process of its own, the nodes built by
/// each worker from `scenario` (the effective scenario `spec` was built from: the user's files read and
/// the flags applied once, here). `on_progress(periods_done)` is called from this thread a few times a
/// second; `interrupt` set (Ctrl-C) stops every worker at the same period, as in a threaded run, and the
/// report is still gathered.
///
/// # Errors
/// [`ProcessError`]: what a threaded run fails with, a worker that cannot start, dies, or gives no
/// record, and what a process run does not do yet (a scripted clock, iceoryx2).
pub fn run_processes(
    scenario: &Scenario,
    spec: &LoopSpec,
    on_progress: impl FnMut(u64),
    interrupt: &AtomicBool,
) -> Result<RunReport, ProcessError> {
    run_processes_with(
        Path::new("/proc/self/exe"),
        scenario,
        spec,
        on_progress,
        interrupt,
    )
}

/// [`run_processes`] with the worker processes started from the executable `exe` (a deltaloop binary of
/// this same version: a library's tests give the one cargo built, `CARGO_BIN_EXE_deltaloop`).
/// `/proc/self/exe` is this process's executable, even if its file was replaced or removed since it
/// started.
///
/// # Errors
/// As [`run_processes`].
pub fn run_processes_with(
    exe: &Path,
    scenario: &Scenario,
    spec: &LoopSpec,
    on_progress: impl FnMut(u64),
    interrupt: &AtomicBool,
) -> Result<RunReport, ProcessError> {
    run_processes_tapped(
        exe,
        scenario,
        spec,
        on_progress,
        interrupt,
        super::taps::ProcessTaps::none(),
        None,
    )
    .map(|r| r.0)
}

/// [`run_processes_with`], each worker's stages pushing into their rings of `taps` (`--record`, a
/// streamed trace: `process::taps`), which a thread of this process drains, and keeping the stamps
/// `stamps` asks for (`--timeline`, `--break-*`, real time only: `process::stamps_back`), whose windows
/// it gives back.
/// `taps` is dropped when this returns, every worker reaped: the drain then sees every tap gone.
///
/// # Errors
/// As [`run_processes`].
pub fn run_processes_tapped(
    exe: &Path,
    scenario: &Scenario,
    spec: &LoopSpec,
    on_progress: impl FnMut(u64),
    interrupt: &AtomicBool,
    taps: super::taps::ProcessTaps,
    stamps: Option<&StampSpec>,
) -> Result<(RunReport, Option<Recorded>), ProcessError> {
    run_processes_net(
        exe,
        scenario,
        spec,
        on_progress,
        interrupt,
        taps,
        stamps,
        &NetPlan::default(),
    )
}

/// [`run_processes_tapped`] with the workers placed on the network by `net` (`--process-link udp`:
/// each worker in a network namespace of its own, or on 127.0.0.1, and a delay stage on the receiving
/// side of each UDP link).
///
/// # Errors
/// As [`run_processes_tapped`]; [`ProcessError::Udp`] for `--process-link udp` in lockstep or with
/// `--wait spin`, or a namespace given with another process link.
#[allow(clippy::too_many_arguments)]
pub fn run_processes_net(
    exe: &Path,
    scenario: &Scenario,
    spec: &LoopSpec,
    mut on_progress: impl FnMut(u64),
    interrupt: &AtomicBool,
    taps: super::taps::ProcessTaps,
    stamps: Option<&StampSpec>,
    net: &NetPlan,
) -> Result<(RunReport, Option<Recorded>), ProcessError> {
    if spec.scripted_clock.is_some() {
        return Err(ProcessError::NotYet("a scripted clock"));
    }
    if spec.process_link == ProcessLinkKind::Iceoryx2 {
        return Err(ProcessError::NotYet("--process-link iceoryx2"));
    }
    let udp = spec.process_link == ProcessLinkKind::Udp;
    if let Some(why) = udp_refusal(spec, net) {
        return Err(ProcessError::Udp(why));
    }
    // a worker in a namespace runs `ip netns exec NAME EXE`: `/proc/self/exe` would then be ip's own
    let exe_resolved;
    let exe = if net.hosts.iter().any(Option::is_some) && exe == Path::new("/proc/self/exe") {
        exe_resolved = std::env::current_exe().map_err(|source| ProcessError::Spawn {
            worker: 0,
            nodes: "all".into(),
            source,
        })?;
        exe_resolved.as_path()
    } else {
        exe
    };
    let mut spec = spec.clone();
    spec.isolation = Isolation::Process;
    let spec = &spec;
    check_spec(spec)?;
    let cores = spec.placement.assign_cores(&allowed_cores())?;
    let placement = &spec.placement;
    let n = placement.workers.len();
    let nodes_of = |w: usize| {
        NodeId::ALL
            .into_iter()
            .filter(|&x| placement.worker_of(x) == Some(w))
            .map(|x| x.name())
            .collect::<Vec<_>>()
            .join("+")
    };
    // the scenario as the workers build it: the hybrid wait's margin as measured here
    let mut scenario = scenario.clone();
    if let Wait::Hybrid { margin_ns } = spec.wait {
        scenario.timing.wait_margin_us = Some(margin_ns as f64 / 1e3);
    }
    let _no_sigpipe = NoSigpipe::new();
    let memlock = spec.harden.map(|_| lock_memory());
    let control = ControlMap::create()?;
    let block = control.block();
    block.last_cycle.store(spec.cycles, Ordering::Relaxed);
    // a memfd for each link between two workers
    let cap = spec.link_capacity;
    let owner = |i: usize| placement.worker_of(NodeId::ALL[i]);
    let mut links: Vec<Option<Box<dyn CrossLink>>> = Vec::with_capacity(4);
    for i in 0..4 {
        let crosses = owner(i) != owner((i + 1) % 4);
        links.push(match (crosses, i) {
            (false, _) => None,
            (true, _) if udp => match (owner(i), owner((i + 1) % 4)) {
                (Some(from), Some(to)) => Some(udp_cross(net, placement, from, to, i)?),
                _ => None,
            },
            (true, 0) => Some(cross::<CountsSample>(cap, 0)?),
            (true, 1) => Some(cross::<JointStates>(cap, 1)?),
            (true, 2) => Some(cross::<Commands>(cap, 2)?),
            (true, _) => Some(cross::<DacCodes>(cap, 3)?),
        });
    }
    // one timebase, decided here: real time on the process's, lockstep on the one chosen or `Instant`
    let clock = match spec.mode {
        Mode::Realtime => Clock::start(),
        Mode::Lockstep => Clock::on(clock::chosen().unwrap_or(Timebase::Instant)),
    };
    let parts = clock
        .parts()
        .ok_or(ProcessError::NotYet("a scripted clock"))?;
    // as in a threaded run: a stop lands past where any worker can be
    let stop_margin = (2 * cap as u64 + 4).max(1_000_000 / spec.ts_ns);
    // `--break-*`: the break state every worker's stages share, in a mapping for the run
    let breaks = match (stamps.and_then(|s| s.breaks.as_ref()), spec.mode) {
        (Some(b), Mode::Realtime) => {
            let depth = crate::runtime::time::timing::depth_of(spec.policy, NodeId::Dac);
            let m = super::stamps_back::watch_mapping(b, depth, spec.ts_ns, stop_margin)?;
            Some((b, m))
        }
        _ => None,
    };
    let mut procs = Procs(Vec::with_capacity(n));
    let nonce = run_nonce();
    // a worker on another host (`%host=`): its local proxy is started in its place (`network::proxy`)
    let remote_of = |w: usize| {
        placement.workers[w]
            .host
            .map(|address| super::job::RemoteJob {
                address,
                peer_timeout_ms: scenario
                    .timing
                    .peer_timeout_s
                    .map_or(super::job::PEER_TIMEOUT_MS, |s| (s * 1e3).ceil() as u64),
            })
    };
    for (w, &core) in cores.iter().enumerate() {
        // a worker in a network namespace: `ip netns exec NAME EXE __worker` (ip execs EXE in place: the
        // same process, its fds and death signal kept)
        let mut cmd = match net.host(w) {
            Some(h) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", h.netns.as_str()]).arg(exe);
                c
            }
            None => Command::new(exe),
        };
        cmd.arg(match remote_of(w) {
            Some(_) => "__proxy",
            None => "__worker",
        })
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
        let control_fd = control.hand_to(&mut cmd);
        let seconds_fd = super::seconds_map::hand_to(&mut cmd);
        let live_fd = super::live_map::hand_to(&mut cmd);
        let mut link_ends = [None; 4];
        for (i, l) in links.iter().enumerate() {
            if let Some(l) = l {
                if owner(i) == Some(w) {
                    link_ends[i] = Some(l.hand_to(&mut cmd, Side::Tx));
                } else if owner((i + 1) % 4) == Some(w) {
                    link_ends[i] = Some(l.hand_to(&mut cmd, Side::Rx));
                }
            }
        }
        let tap_fds = taps.hand_to(&mut cmd, |i| owner(i) == Some(w));
        let breaks_job = breaks
            .as_ref()
            .map(|(b, m)| super::stamps_back::hand_to(m, b, &mut cmd));
        crate::runtime::process::lifeline::die_with_parent(&mut cmd);
        let mut child = cmd.spawn().map_err(|source| ProcessError::Spawn {
            worker: w,
            nodes: nodes_of(w),
            source,
        })?;
        let stdin = child.stdin.take();
        procs.0.push(Proc {
            child,
            stdin,
            nodes: nodes_of(w),
            plant: placement.worker_of(NodeId::Plant) == Some(w),
            status: None,
        });
        let job = Job {
            parent_pid: std::process::id(),
            worker: w,
            core,
            scenario: scenario.clone(),
            trace: spec.trace,
            harden: spec.harden,
            keep_period_work: spec.keep_period_work,
            clock: parts,
            control_fd,
            links: link_ends,
            nonce,
            net_delay: net.delay.filter(|_| udp),
            taps: tap_fds,
            timeline: super::stamps_back::job_of(stamps),
            breaks: breaks_job,
            replay: spec
                .replay
                .as_ref()
                .filter(|_| owner(0) == Some(w))
                .map(|r| r.to_vec()),
            seconds_fd,
            live_fd,
            ts_ns: spec.ts_ns,
            cycles: spec.cycles,
            remote: remote_of(w),
        };
        if let Some(what) = job.remote_refusal() {
            return Err(ProcessError::NotYet(what));
        }
        let p = procs.0.last_mut().expect("pushed");
        let written = p.stdin.as_mut().map(|s| write_job(s, &job));
        if let Some(Err(e)) = written {
            // a worker that is gone already: its status says why
            if let Ok(Some(st)) = p.child.try_wait() {
                p.status = Some(st);
                return Err(ProcessError::StartFailed {
                    worker: w,
                    pid: p.child.id(),
                    nodes: p.nodes.clone(),
                    how: how(st),
                });
            }
            return Err(e.into());
        }
        if let Some(s) = p.stdin.as_mut() {
            let _ = s.flush();
        }
    }
    let _pids = super::pids::Registered::new(procs.0.iter().map(|p| p.child.id()).collect());
    // every worker built, linked and pinned before period 0 is released
    let started = Instant::now();
    while (block.ready.load(Ordering::Acquire) as usize) < n {
        for (w, p) in procs.0.iter_mut().enumerate() {
            if let Ok(Some(st)) = p.child.try_wait() {
                p.status = Some(st);
                block.go.store(2, Ordering::Release);
                return Err(ProcessError::StartFailed {
                    worker: w,
                    pid: p.child.id(),
                    nodes: p.nodes.clone(),
                    how: how(st),
                });
            }
        }
        if started.elapsed() > Duration::from_secs(READY_TIMEOUT_S) {
            block.go.store(2, Ordering::Release);
            return Err(ProcessError::NotReady {
                seconds: READY_TIMEOUT_S,
                ready: block.ready.load(Ordering::Acquire),
                workers: n,
            });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let timing = timing_from_now(spec, clock);
    let counters_before = (spec.mode == Mode::Realtime).then(CpuCounters::read);
    block.t0_ns.store(timing.t0_ns, Ordering::Release);
    block.go.store(1, Ordering::Release);
    // the hang bound and the survivors' time after a fault, from the two watchdogs' times
    let dac_watchdog_ns = scenario
        .timing
        .watchdog_periods()
        .map_or(0, |p| u64::from(p) * spec.ts_ns);
    let drive_watchdog_ns = spec.drive_watchdog_ns.unwrap_or(0);
    let stall_ns = spec
        .faults
        .iter()
        .filter(|i| i.kind == crate::runtime::faults::inject::FaultKind::Stall)
        .map(|i| i.arg)
        .max()
        .unwrap_or(0);
    let bound_ns = match spec.mode {
        Mode::Realtime => hang_bound_ns(dac_watchdog_ns, drive_watchdog_ns, spec.ts_ns, stall_ns),
        // lockstep has no deadline: only a worker stopped for good is hung
        Mode::Lockstep => LOCKSTEP_HANG_NS,
    };
    let settle_ns = dac_watchdog_ns.max(drive_watchdog_ns) + 100_000_000;
    let worker_of = |n: NodeId| placement.worker_of(n);
    let plan = Plan {
        mode: spec.mode,
        ts_ns: spec.ts_ns,
        timing: &timing,
        block,
        interrupt,
        hang_bound_ns: bound_ns,
        settle_periods: settle_ns.div_ceil(spec.ts_ns),
        stop_margin,
        signals: spec
            .faults
            .iter()
            .filter(|i| i.kind.is_process())
            .filter_map(|i| worker_of(i.node).map(|w| (w, *i)))
            .collect(),
    };
    // a dead worker's halves are declared lost: the others see the links abandoned, as after a drop
    let mut lose = |w: usize| {
        for (i, l) in links.iter().enumerate() {
            if let Some(l) = l {
                if owner(i) == Some(w) {
                    l.mark_lost(Side::Tx);
                }
                if owner((i + 1) % 4) == Some(w) {
                    l.mark_lost(Side::Rx);
                }
            }
        }
    };
    let watched = watch(&mut procs.0, &plan, &mut on_progress, &mut lose);
    let interrupted = watched.interrupted;
    on_progress(block.progress.load(Ordering::Relaxed));
    let counters = counters_before.map(|b| (b, CpuCounters::read()));
    block.drain.store(1, Ordering::Release);
    // the records, in placement order
    let mut parts_back = Vec::new();
    let mut workers = Vec::with_capacity(n);
    let mut no_record = None;
    // when the last worker had stopped its boards (the D/A zero written), on the run's clock
    let mut stopped_ns = 0;
    let mut stamp_backs = Vec::with_capacity(n);
    let mut remote_workers = Vec::new();
    for (w, p) in procs.0.iter_mut().enumerate() {
        if p.status.is_some() {
            continue;
        }
        let read = match p.child.stdout.as_mut() {
            Some(out) => read_back(out),
            None => Err(super::job::FrameError::Magic {
                what: "worker record",
            }),
        };
        let st = p.child.wait().ok();
        p.status = st;
        match read {
            Ok(back) => {
                stopped_ns = stopped_ns.max(back.stopped_ns);
                taps.add_lost(back.taps_lost);
                stamp_backs.push(back.stamps.unwrap_or_default());
                remote_workers.extend(back.remote);
                parts_back.extend(back.stages);
                workers.push(back.worker);
            }
            Err(e) => {
                if no_record.is_none() {
                    no_record = Some((w, p.child.id(), p.nodes.clone(), e.to_string()));
                }
            }
        }
    }
    // a fault of the plant's process: nothing to report
    if let Some(f) = watched.faults.iter().find(|f| procs.0[f.worker].plant) {
        return Err(ProcessError::Died {
            worker: f.worker,
            pid: f.pid,
            nodes: procs.0[f.worker].nodes.clone(),
            how: f.what.clone(),
        });
    }
    // every lost worker's stages are absent from the report; the first fault is `process_fault`
    let first = watched.faults.first().cloned();
    let nodes_lost = |w: usize| -> Vec<NodeId> {
        NodeId::ALL
            .into_iter()
            .filter(|&n| placement.worker_of(n) == Some(w))
            .collect()
    };
    let missing: Vec<NodeId> = NodeId::ALL
        .into_iter()
        .filter(|&n| {
            watched
                .faults
                .iter()
                .any(|f| placement.worker_of(n) == Some(f.worker))
        })
        .collect();
    if let Some((worker, pid, nodes, why)) = no_record {
        return Err(ProcessError::NoRecord {
            worker,
            pid,
            nodes,
            why,
        });
    }
    if stopped_ns == 0 {
        stopped_ns = clock.now_ns();
    }
    let gathered = Gathered::assemble(parts_back, workers, &missing).ok_or_else(|| {
        ProcessError::NoRecord {
            worker: 0,
            pid: 0,
            nodes: "all".into(),
            why: "a stage's record is missing or given twice".into(),
        }
    })?;
    let process_faults: Vec<_> = watched
        .faults
        .iter()
        .map(|f| {
            lost::fault(
                f,
                &procs.0[f.worker].nodes,
                &nodes_lost(f.worker),
                gathered.plant_stage(),
                gathered.plant(),
                bound_ns,
            )
        })
        .collect();
    let lost_workers = lost::workers(&watched.faults, &cores, &nodes_lost);
    drop(procs);
    drop(links);
    drop(control);
    drop(breaks);
    let host = Host::read(spec, memlock);
    let recorded = match (stamps, spec.mode) {
        (Some(s), Mode::Realtime) => {
            let (timeline, breaks) = super::stamps_back::merge(stamp_backs, s.timeline);
            let plant = gathered.plant();
            let mut rec = recorded_of(
                timeline,
                breaks,
                plant.last_period,
                &|s| plant.sample_on_time(s),
                &gathered.workers,
                &timing,
            );
            rec.pids = Some(gathered.workers.iter().map(|w| w.pid).collect());
            Some(rec)
        }
        _ => None,
    };
    let ended = Ended::of(&gathered.workers, stopped_ns).with_peer_from(first.map(|f| f.period));
    let mut report = collect(
        &ended,
        spec,
        &timing,
        gathered,
        &host,
        interrupted,
        &counters,
    );
    lost::add(&mut report, process_faults, lost_workers);
    for r in &mut remote_workers {
        r.links_across_hosts = links_across(&spec.placement, r.worker);
        // the recorded round trips stay out of the JSON report (`run --out` writes them as a CSV)
        r.keep_samples_aside();
    }
    report.remote_workers = remote_workers;
    Ok((report, recorded))
}

/// The links (by name, in data-flow order) with one end on worker `w` and the other on another worker:
/// for a worker on another host, the links whose hop latencies are on two hosts' clocks.
fn links_across(placement: &Placement, w: usize) -> Vec<String> {
    let owner = |i: usize| placement.worker_of(NodeId::ALL[i % 4]);
    crate::runtime::stage::handback::LINK_NAMES
        .iter()
        .enumerate()
        .filter(|&(i, _)| {
            owner(i) != owner(i + 1) && (owner(i) == Some(w) || owner(i + 1) == Some(w))
        })
        .map(|(_, n)| (*n).to_string())
        .collect()
}

/// Why `spec` cannot run over `net`, if it cannot: UDP links in lockstep (a datagram can be lost, and
/// lockstep needs every message) or with workers that only spin (`--wait spin`: the kernel's network
/// softirqs must run on the workers' cores, so they wait hybrid or sleep), namespaces given to some
/// workers only, or a namespace or delay stage given with another process link.
pub fn udp_refusal(spec: &LoopSpec, net: &NetPlan) -> Option<String> {
    let udp = spec.process_link == ProcessLinkKind::Udp;
    if !udp {
        return (net.hosts.iter().any(Option::is_some) || net.delay.is_some()).then(|| {
            format!(
                "network namespaces and a delay stage are for --process-link udp, not {}",
                spec.process_link
            )
        });
    }
    if spec.mode == Mode::Lockstep {
        return Some(
            "--process-link udp is real time only: a datagram can be lost, and lockstep needs every \
             message (use --process-link memfd for a lockstep run)"
                .into(),
        );
    }
    let workers = spec.placement.workers.len();
    let placed = (0..workers).filter(|&w| net.host(w).is_some()).count();
    if placed != 0 && placed != workers {
        return Some(format!(
            "{placed} of the {workers} worker processes are given a network namespace: give every \
             worker one (a socket on 127.0.0.1 is not reachable from another namespace) or none"
        ));
    }
    if spec.wait == Wait::Spin {
        return Some(
            "--process-link udp with --wait spin: a worker that only spins keeps the kernel's network \
             softirqs off its core; use --wait hybrid (or sleep)"
                .into(),
        );
    }
    None
}
