//! The local proxy of a worker on another host (`deltaloop __proxy`, started by the parent of a process
//! run in the worker's place, for a placement entry with `%host=ADDR:PORT`).
//!
//! To the parent it is a worker process like any other: it reads its job on stdin (the lifeline), maps
//! the run's control mapping, counts itself ready, writes the end byte and then the record on stdout, and
//! its death closes its stdout. So the parent's wait, its watch and its gather need nothing else for a
//! remote worker. What it does in between goes over the control channel to the `deltaloop worker
//! --listen` at the address: the handshake, the clock offset from [`ROUND_TRIPS`] round trips, the job
//! (its clock the remote host's `CLOCK_MONOTONIC` placed on the run's clock by the estimate), the
//! release, and every 50 ms the run's state both ways (the remote worker's beat and the plant's progress
//! into the mapping; the stop and the abort to it), then the drain and the record.
//!
//! A lost peer (an end of file, a reset, or nothing for the peer timeout) ends the proxy with
//! [`EXIT_PEER_LOST`] and the error naming the address on stderr: the parent's watch sees a worker
//! process that died (its stdout closed) and reports it as it reports a killed local worker.
//! Why a process and not a thread of the parent: the watch, the gather and the cleanup are built on a
//! child process (its pid, its stdout, `waitpid`, `kill`); a proxy process is seen by all of them as it
//! is, and dies with the parent as every worker does (its stdin and `PR_SET_PDEATHSIG`).

use std::io::Write as _;
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use deltaloop_channels::offset::{
    estimate_offset, fit_drift, FitError, OffsetEstimate, RoundTrip, SampleRecord, RECORD_CAP,
};

use super::control_channel::{
    scenario_hash, Channel, ChannelError, Hello, Msg, State, ROUND_TRIPS,
};
use crate::runtime::account::remote::{ClockDriftEstimate, RemoteWorkerReport, CLOCK_NOTE};
use crate::runtime::placement::NodeId;
use crate::runtime::process::control::{open_for_life, ControlBlock};
use crate::runtime::process::job::{read_job, write_back, ENDED};
use crate::runtime::process::ProcessError;
use crate::runtime::time::clock::{Clock, ClockParts};

/// Exit status of a proxy whose peer was lost during the run (or never answered).
pub const EXIT_PEER_LOST: i32 = 3;

/// Exit status of a proxy whose parent is gone.
pub const EXIT_PARENT_GONE: i32 = crate::runtime::process::child::EXIT_PARENT_GONE;

/// How often the proxy relays the run's state, ms (as the parent's watch wakes).
pub const RELAY_MS: u64 = 50;

/// How long the remote worker may take to build, link and pin, s (as a local worker:
/// `parent::READY_TIMEOUT_S`).
pub const READY_TIMEOUT_S: u64 = crate::runtime::process::parent::READY_TIMEOUT_S;

/// Why the proxy failed.
#[derive(Debug, thiserror::Error)]
pub enum ProxyError {
    /// The job, the mapping.
    #[error(transparent)]
    Process(#[from] ProcessError),
    /// The control channel.
    #[error("remote worker: {0}")]
    Channel(#[from] ChannelError),
    /// The clock offset could not be estimated.
    #[error("remote worker at {addr}: the clock offset: {why}")]
    Offset {
        /// The peer.
        addr: std::net::SocketAddr,
        /// Why.
        why: String,
    },
}

fn lifeline() {
    let spawned = std::thread::Builder::new()
        .name("deltaloop-proxy-lifeline".into())
        .spawn(|| {
            let mut buf = [0u8; 64];
            let mut stdin = std::io::stdin();
            loop {
                match std::io::Read::read(&mut stdin, &mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
            }
            // the parent is gone: the connection closes with this process, which the listener takes
            // for the parent's loss (it stops its worker)
            // SAFETY: _exit ends the process at once, as intended.
            unsafe { libc::_exit(EXIT_PARENT_GONE) };
        });
    if spawned.is_err() {
        eprintln!("warning: the proxy's lifeline thread could not start");
    }
}

/// The four instants of [`ROUND_TRIPS`] round trips on `clock` (this run's), and the offset of the
/// listener's `CLOCK_MONOTONIC` against it.
fn offset(
    ch: &mut Channel,
    clock: &Clock,
    timeout: Duration,
) -> Result<(OffsetEstimate, Vec<RoundTrip>), ProxyError> {
    let mut trips = Vec::with_capacity(ROUND_TRIPS);
    for _ in 0..ROUND_TRIPS {
        let t0 = clock.now_ns();
        ch.send(&Msg::Ping(t0))?;
        match ch.recv(Some(timeout), "pong")? {
            Msg::Pong([sent, t1, t2]) if sent == t0 => trips.push(RoundTrip {
                t0_ns: t0,
                t1_ns: t1,
                t2_ns: t2,
                t3_ns: clock.now_ns(),
            }),
            other => return Err(unexpected(ch, "pong", &other)),
        }
    }
    let est = estimate_offset(&trips).map_err(|e| ProxyError::Offset {
        addr: ch.addr,
        why: e.to_string(),
    })?;
    Ok((est, trips))
}

fn unexpected(ch: &Channel, expected: &'static str, got: &Msg) -> ProxyError {
    match got {
        Msg::Refused(why) => ChannelError::Refused {
            addr: ch.addr,
            why: why.clone(),
        },
        Msg::Failed(why) => ChannelError::Failed {
            addr: ch.addr,
            why: why.clone(),
        },
        other => ChannelError::Unexpected {
            addr: ch.addr,
            expected,
            got: other.name(),
        },
    }
    .into()
}

/// The proxy's whole life; returns once the remote worker's record is written on stdout.
///
/// # Errors
/// [`ProxyError`]: a bad job, the mapping, the channel (a peer that does not answer, refuses, fails or is
/// lost before the release).
pub fn main() -> Result<(), ProxyError> {
    let mut stdin = std::io::stdin().lock();
    let job = read_job(&mut stdin).map_err(ProcessError::from)?;
    drop(stdin);
    // SAFETY: getppid takes nothing and cannot fail.
    let ppid = unsafe { libc::getppid() };
    if u32::try_from(ppid).ok() != Some(job.parent_pid) {
        // SAFETY: _exit ends the process at once, as intended.
        unsafe { libc::_exit(EXIT_PARENT_GONE) };
    }
    let control = open_for_life(job.control_fd).map_err(ProcessError::from)?;
    lifeline();
    let remote = job
        .remote
        .clone()
        .ok_or_else(|| ProcessError::Job("a proxy's job names no remote host".into()))?;
    let timeout = Duration::from_millis(remote.peer_timeout_ms.max(1));
    let mut ch = Channel::connect(remote.address, timeout)?;
    let hello = Hello::ours(scenario_hash(&job.scenario), job.nonce);
    let theirs = ch.handshake_parent(&hello, timeout)?;
    if theirs.nonce != job.nonce {
        return Err(ChannelError::Refused {
            addr: ch.addr,
            why: format!(
                "it answered nonce {:016x} to this run's {:016x}",
                theirs.nonce, job.nonce
            ),
        }
        .into());
    }
    let clock = Clock::from_parts(job.clock);
    let (est, first_trips) = offset(&mut ch, &clock, timeout)?;
    // the offset followed during the run: the round trips the listener's states close, in a bounded
    // record allocated here (the start's round trips first)
    let mut record = SampleRecord::with_capacity(RECORD_CAP);
    for t in first_trips {
        record.push(t);
    }
    // the remote worker's clock: its host's CLOCK_MONOTONIC, whose origin is where this run's clock
    // reads 0 (by the estimate)
    let origin = u64::try_from(est.offset_ns).map_err(|_| ProxyError::Offset {
        addr: ch.addr,
        why: format!(
            "the remote host's clock reads {} ns at this run's origin (before its own)",
            est.offset_ns
        ),
    })?;
    let mut remote_job = job.clone();
    remote_job.clock = ClockParts {
        origin_mono_ns: origin,
        tsc: None,
    };
    ch.send(&Msg::Job(Box::new(remote_job)))?;
    match ch.recv(
        Some(Duration::from_secs(READY_TIMEOUT_S) + timeout),
        "ready",
    )? {
        Msg::Ready => {}
        other => return Err(unexpected(&ch, "ready", &other)),
    }
    control.ready.fetch_add(1, Ordering::AcqRel);
    // the release, as the parent stores it
    let t0 = loop {
        match control.go.load(Ordering::Acquire) {
            0 => std::thread::sleep(Duration::from_millis(1)),
            1 => break control.t0_ns.load(Ordering::Acquire),
            _ => {
                let _ = ch.send(&Msg::Cancel);
                return Ok(());
            }
        }
    };
    ch.send(&Msg::Go(t0))?;
    let holds_plant = job.scenario.timing.placement.worker_of(NodeId::Plant) == Some(job.worker);
    let (to_main, backs) = mpsc::channel();
    let mut reader = ch.try_clone()?;
    let worker = job.worker;
    std::thread::Builder::new()
        .name("deltaloop-proxy-reader".into())
        .spawn(move || {
            let got = read_run(
                &mut reader,
                control,
                worker,
                holds_plant,
                timeout,
                &clock,
                &mut record,
            );
            match got {
                Ok(back) => {
                    let _ = to_main.send((back, record));
                }
                Err(e) => {
                    eprintln!("error: worker {worker}: {e}");
                    // SAFETY: _exit ends the process at once: its stdout closes, which the parent's
                    // watch sees as this worker's loss.
                    unsafe { libc::_exit(EXIT_PEER_LOST) };
                }
            }
        })
        .map_err(|e| ProcessError::Job(format!("the proxy's reader thread: {e}")))?;
    // the stop and the abort down, every RELAY_MS (a heartbeat as well: the listener takes silence
    // for the parent's loss), then the drain
    let mut sent: Option<State> = None;
    loop {
        let mut st = State {
            beat: 0,
            progress: 0,
            last_cycle: control.last_cycle.load(Ordering::Relaxed),
            abort: control.abort.load(Ordering::Relaxed),
            sent_ns: 0,
            echo: None,
        };
        if control.drain.load(Ordering::Acquire) != 0 {
            st.sent_ns = clock.now_ns();
            ch.send(&Msg::State(st))?;
            ch.send(&Msg::Drain)?;
            break;
        }
        st.sent_ns = clock.now_ns();
        ch.send(&Msg::State(st))?;
        let wait = match sent.is_some_and(|s| !s.differs(&st)) {
            true => RELAY_MS,
            false => 1,
        };
        sent = Some(st);
        let until = Instant::now() + Duration::from_millis(wait);
        while Instant::now() < until && control.drain.load(Ordering::Acquire) == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let (mut back, mut record) = match backs.recv() {
        Ok(b) => b,
        // the reader ended the process on every error; a closed channel here cannot outlive it
        Err(_) => return Ok(()),
    };
    record.finish();
    let end_ns = match back.stopped_ns {
        0 => record.samples().last().map_or(0, |t| t.t3_ns),
        s => s,
    };
    let (drift, why_none, fitted) = match drift_estimate(&record, &est, end_ns, job.ts_ns) {
        Ok((d, kept)) => (Some(d), None, kept),
        Err(e) => (
            None,
            Some(format!(
                "{e} (the listener's states close a round trip every {RELAY_MS} ms: a run of a few \
                 seconds gives enough)"
            )),
            Vec::new(),
        ),
    };
    back.remote = Some(RemoteWorkerReport {
        worker: job.worker,
        address: remote.address.to_string(),
        clock_offset_estimate_ns: est.offset_ns,
        clock_offset_uncertainty_ns: est.uncertainty_ns,
        round_trip_ns: est.delay_ns,
        round_trips: est.samples,
        clock_offset_estimated: true,
        clock_drift_estimate: drift,
        clock_drift_estimate_none: why_none,
        // the parent, which knows the placement, names them
        links_across_hosts: Vec::new(),
        note: CLOCK_NOTE.into(),
        clock_samples_sent: record.samples().to_vec(),
        clock_samples: Default::default(),
        clock_samples_fitted_sent: fitted,
    });
    let mut out = std::io::stdout().lock();
    write_back(&mut out, &back).map_err(ProcessError::from)?;
    let _ = ch.send(&Msg::Bye);
    Ok(())
}

/// The reader's side of the run: the remote state into the mapping, the end byte on stdout at the
/// remote worker's end, and its record.
fn read_run(
    ch: &mut Channel,
    control: &'static ControlBlock,
    worker: usize,
    holds_plant: bool,
    timeout: Duration,
    clock: &Clock,
    record: &mut SampleRecord,
) -> Result<Box<crate::runtime::process::job::Back>, ProxyError> {
    loop {
        let got = ch.recv(Some(timeout), "the run's state")?;
        let came_ns = clock.now_ns();
        match got {
            Msg::State(st) => {
                // the listener's state echoes this side's last: a round trip's four instants
                if let Some([t0_ns, t1_ns]) = st.echo {
                    record.push(RoundTrip {
                        t0_ns,
                        t1_ns,
                        t2_ns: st.sent_ns,
                        t3_ns: came_ns,
                    });
                }
                if let Some(b) = control.beats.get(worker) {
                    b.store(st.beat, Ordering::Relaxed);
                }
                if holds_plant {
                    control.progress.store(st.progress, Ordering::Relaxed);
                }
                control
                    .last_cycle
                    .fetch_min(st.last_cycle, Ordering::Relaxed);
                if st.abort {
                    control.abort.store(true, Ordering::Relaxed);
                }
            }
            Msg::Ended => {
                control.ended.fetch_add(1, Ordering::AcqRel);
                let mut out = std::io::stdout().lock();
                out.write_all(&[ENDED])
                    .and_then(|()| out.flush())
                    .map_err(|e| {
                        ProcessError::from(crate::runtime::process::job::FrameError::from(e))
                    })?;
            }
            Msg::Back(back) => return Ok(back),
            other => return Err(unexpected(ch, "state", &other)),
        }
    }
}

/// The offset followed over the run from `record`, against the start's estimate `start`, at the run's
/// end `end_ns` (this run's clock), for a loop of period `ts_ns`; and the indices of the samples the fit
/// kept. `Err`: why there is none (too few round trips).
fn drift_estimate(
    record: &SampleRecord,
    start: &OffsetEstimate,
    end_ns: u64,
    ts_ns: u64,
) -> Result<(ClockDriftEstimate, Vec<usize>), FitError> {
    let fit = fit_drift(record.samples(), record.window())?;
    let (offset_at_end_ns, fit_unc) = fit.offset_at(end_ns);
    let bound = fit.offset_bound_at(end_ns);
    // the uncertainty reaches both ends of the bound
    let unc = bound.map_or(fit_unc, |[lo, hi]| {
        let far = (i128::from(offset_at_end_ns) - i128::from(lo))
            .max(i128::from(hi) - i128::from(offset_at_end_ns));
        fit_unc.max(u64::try_from(far).unwrap_or(0))
    });
    let minus = |a: i64, b: i64| {
        let v = i128::from(a) - i128::from(b);
        i64::try_from(v).unwrap_or(if v < 0 { i64::MIN } else { i64::MAX })
    };
    let (dep, dep_unc) = fit.largest_departure(start.offset_ns);
    let phase = minus(start.offset_ns, offset_at_end_ns);
    let kept = fit.points.iter().map(|p| p.index).collect();
    Ok((
        ClockDriftEstimate {
            round_trips: record.seen(),
            round_trips_rejected: record.rejected(),
            record_window_round_trips: record.window(),
            fit_window_samples: fit.window_samples,
            fit_points: fit.points.len(),
            drift_ppm: fit.drift_ppm,
            drift_bound_ppm: fit.drift_bound_ppm,
            drift_ci95_independent_ppm: fit.drift_ci95_independent_ppm,
            end_ns,
            offset_at_end_ns,
            offset_at_end_bound_ns: bound,
            offset_at_end_uncertainty_ns: unc,
            largest_departure_from_start_ns: dep,
            largest_departure_uncertainty_ns: dep_unc,
            release_phase_at_end_ns: phase,
            release_phase_at_end_periods: phase as f64 / ts_ns.max(1) as f64,
            release_phase_bound_ns: bound
                .map(|[lo, hi]| [minus(start.offset_ns, hi), minus(start.offset_ns, lo)]),
            release_phase_uncertainty_ns: unc,
        },
        kept,
    ))
}
