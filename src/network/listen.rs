//! `deltaloop worker --listen ADDR:PORT`: a host that runs one worker of a run whose parent is on another
//! host (its placement entry `%host=ADDR:PORT`).
//!
//! It accepts one TCP connection at a time (a run; a second parent waits in the backlog, and its
//! handshake times out if the first run lasts longer than its `--peer-timeout`), handshakes
//! ([`Channel::handshake_listener`]: another version is refused by name), answers the parent's round
//! trips for the clock offset on its own `CLOCK_MONOTONIC`, receives the job (refused when its scenario
//! is not the one the handshake named, or its core is not one this host allows), and then starts the
//! worker exactly as a parent does: a control mapping of its own, `deltaloop __worker` with the job on
//! its stdin (the lifeline) and `PR_SET_PDEATHSIG`. It is that worker's local parent: it relays the
//! worker's ready, end, beat, progress, stop and abort up the channel and the parent's release, stop,
//! abort and drain down into the mapping, then hands the worker's record back.
//!
//! The relay is in two threads of this process, never in the loop: one reads the parent's messages and
//! stores them at once; the other sends the state every [`RELAY_MS`] (a heartbeat too: the parent
//! takes silence for the peer's loss), and the worker's end and record as they come (it waits on the
//! worker's stdout). The waits for the start poll the mapping every 1 ms. Each state sent carries its
//! send instant on this host's `CLOCK_MONOTONIC` and echoes the parent's last state with the instant
//! it came: the parent's proxy closes a round trip with each (the clock offset followed during the run).
//!
//! The parent's loss (an end of file, a reset, nothing for the peer timeout) is the lifeline's end of
//! file: the worker is stopped (SIGKILL), reaped, its mapping dropped, and the listener waits for the
//! next connection.

use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use super::control_channel::{Channel, ChannelError, Msg, State};
use crate::runtime::host::cores::allowed_cores;
use crate::runtime::process::control::ControlMap;
use crate::runtime::process::job::{read_back, write_job, Job, ENDED};
use crate::runtime::process::ProcessError;

/// How often the listener sends the worker's state, ms.
pub const RELAY_MS: u64 = 50;

/// What `worker --listen` is told.
#[derive(Debug, Clone)]
pub struct Listen {
    /// The address to listen on.
    pub address: SocketAddr,
    /// The bound on every wait for the parent, s.
    pub peer_timeout: Duration,
    /// The deltaloop executable its workers are started from (`/proc/self/exe`).
    pub exe: PathBuf,
    /// Serve this many runs, then return (`None`: until killed).
    pub runs: Option<u64>,
}

/// Why listening failed (a run's failure is printed and the listener goes on).
#[derive(Debug, thiserror::Error)]
pub enum ListenError {
    /// The address could not be bound (in use, not this host's).
    #[error("worker --listen {addr}: cannot listen there: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Accepting failed.
    #[error("worker --listen {addr}: accept failed: {source}")]
    Accept {
        /// The address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Why one run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunFailed {
    /// The channel.
    #[error(transparent)]
    Channel(#[from] ChannelError),
    /// The worker process.
    #[error(transparent)]
    Process(#[from] ProcessError),
    /// The job cannot run here.
    #[error("refused the job: {0}")]
    Refused(String),
    /// The parent was lost during the run; the worker was stopped.
    #[error("the parent at {0} was lost during the run: its worker was stopped")]
    ParentLost(SocketAddr),
}

/// Listens on `opts.address` and serves runs one after the other; `say` gets a line for each run's
/// start and end (the CLI prints them).
///
/// # Errors
/// [`ListenError`] when the address cannot be bound or accepting fails; a run's failure is said and the
/// listener goes on.
pub fn serve(opts: &Listen, say: &mut dyn FnMut(String)) -> Result<(), ListenError> {
    let listener = TcpListener::bind(opts.address).map_err(|source| ListenError::Bind {
        addr: opts.address,
        source,
    })?;
    let local = listener.local_addr().unwrap_or(opts.address);
    // a job written to a worker that died is an EPIPE error, reported, not the listener's death
    // SAFETY: SIG_IGN for SIGPIPE changes only this process's disposition and installs no handler.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_IGN) };
    say(format!("worker --listen {local}: waiting for a run"));
    let mut served = 0;
    while opts.runs.is_none_or(|n| served < n) {
        let (stream, peer) = listener.accept().map_err(|source| ListenError::Accept {
            addr: local,
            source,
        })?;
        served += 1;
        say(format!("run {served} from {peer}: connected"));
        match serve_one(stream, opts) {
            Ok(what) => say(format!("run {served} from {peer}: {what}")),
            Err(e) => say(format!("run {served} from {peer}: {e}")),
        }
    }
    Ok(())
}

/// The local worker process; killed (SIGKILL) and reaped when dropped unreaped.
struct Worker(Child);

impl Drop for Worker {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec the call fills.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn spawn(exe: &Path, control: &ControlMap, job: &Job) -> Result<(Worker, Job), RunFailed> {
    let mut cmd = Command::new(exe);
    cmd.arg("__worker")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let control_fd = control.hand_to(&mut cmd);
    // dies with this host's run (this thread waits for the worker to its end); Ctrl-C is the listener's
    crate::runtime::process::lifeline::die_with_parent(&mut cmd);
    let child = cmd.spawn().map_err(|source| ProcessError::Spawn {
        worker: job.worker,
        nodes: "this host's".into(),
        source,
    })?;
    let local = Job {
        parent_pid: std::process::id(),
        control_fd,
        taps: Default::default(),
        timeline: None,
        seconds_fd: None,
        live_fd: None,
        breaks: None,
        remote: None,
        ..job.clone()
    };
    Ok((Worker(child), local))
}

/// Serves one run on `stream`; says how it ended.
fn serve_one(stream: std::net::TcpStream, opts: &Listen) -> Result<String, RunFailed> {
    let mut ch = Channel::over(stream)?;
    let timeout = opts.peer_timeout;
    let hello = ch.handshake_listener(timeout)?;
    // the round trips, then the job
    let job = loop {
        match ch.recv(Some(timeout), "job")? {
            Msg::Ping(t0) => {
                let t1 = monotonic_ns();
                ch.send(&Msg::Pong([t0, t1, monotonic_ns()]))?;
            }
            Msg::Job(job) => break job,
            Msg::Cancel | Msg::Bye => return Ok("cancelled before the job".into()),
            other => {
                return Err(ChannelError::Unexpected {
                    addr: ch.addr,
                    expected: "job",
                    got: other.name(),
                }
                .into())
            }
        }
    };
    ch.check_scenario(&hello, &job)?;
    let refuse = |ch: &mut Channel, why: String| {
        let _ = ch.send(&Msg::Refused(why.clone()));
        Err(RunFailed::Refused(why))
    };
    if job.nonce != hello.nonce {
        return refuse(&mut ch, "the job's nonce is not the handshake's".into());
    }
    let allowed = allowed_cores();
    if !allowed.contains(&job.core) {
        return refuse(
            &mut ch,
            format!(
                "worker {} asks for core {} of host {}, which lets it run on cores {allowed:?} only",
                job.worker,
                job.core,
                opts.address
            ),
        );
    }
    let control = ControlMap::create().map_err(ProcessError::from)?;
    let block = control.block();
    block.last_cycle.store(job.cycles, Ordering::Relaxed);
    let (mut worker, local) = spawn(&opts.exe, &control, &job)?;
    let mut stdin = worker.0.stdin.take();
    if let Some(s) = stdin.as_mut() {
        if let Err(e) = write_job(s, &local) {
            let why = format!("its job could not be written to the worker process: {e}");
            let _ = ch.send(&Msg::Failed(why.clone()));
            return Err(RunFailed::Refused(why));
        }
    }
    // ready: built, linked and pinned
    let started = Instant::now();
    while block.ready.load(Ordering::Acquire) < 1 {
        if let Ok(Some(st)) = worker.0.try_wait() {
            let why = format!(
                "the worker process (pid {}) ended before it was ready: {st} (its error is on the \
                 listener's stderr)",
                worker.0.id()
            );
            let _ = ch.send(&Msg::Failed(why.clone()));
            return Err(RunFailed::Refused(why));
        }
        if started.elapsed() > Duration::from_secs(crate::runtime::process::parent::READY_TIMEOUT_S)
        {
            let why = "the worker process was not ready in time".to_string();
            let _ = ch.send(&Msg::Failed(why.clone()));
            return Err(RunFailed::Refused(why));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    ch.send(&Msg::Ready)?;
    let go_wait = Duration::from_secs(crate::runtime::process::parent::READY_TIMEOUT_S) + timeout;
    match ch.recv(Some(go_wait), "go")? {
        Msg::Go(t0) => {
            block.t0_ns.store(t0, Ordering::Release);
            block.go.store(1, Ordering::Release);
        }
        Msg::Cancel | Msg::Bye => {
            block.go.store(2, Ordering::Release);
            return Ok("the parent cancelled the run before its start".into());
        }
        other => {
            block.go.store(2, Ordering::Release);
            return Err(ChannelError::Unexpected {
                addr: ch.addr,
                expected: "go",
                got: other.name(),
            }
            .into());
        }
    }
    relay(ch, &control, worker, stdin, job.worker, timeout)
}

/// The run's relay, from the release to the record.
fn relay(
    ch: Channel,
    control: &ControlMap,
    mut worker: Worker,
    stdin: Option<std::process::ChildStdin>,
    me: usize,
    timeout: Duration,
) -> Result<String, RunFailed> {
    let addr = ch.addr;
    let block = control.block();
    let mut reader = ch.try_clone()?;
    let writer = Mutex::new(ch);
    let lost = AtomicBool::new(false);
    let done = AtomicBool::new(false);
    // the parent's last state: its send instant and when it came here (echoed in the next state up, so
    // that the parent closes a round trip with it: the clock offset followed during the run)
    let echo: Mutex<Option<[u64; 2]>> = Mutex::new(None);
    let pid = worker.0.id();
    let mut out = worker.0.stdout.take();
    let result = std::thread::scope(|s| {
        // the parent's messages, stored at once
        s.spawn(|| loop {
            let got = reader.recv(Some(timeout), "the run's state");
            let came_ns = monotonic_ns();
            match got {
                Ok(Msg::State(st)) => {
                    if let Ok(mut e) = echo.lock() {
                        *e = Some([st.sent_ns, came_ns]);
                    }
                    block.last_cycle.fetch_min(st.last_cycle, Ordering::Relaxed);
                    if st.abort {
                        block.abort.store(true, Ordering::Relaxed);
                    }
                }
                Ok(Msg::Drain) => block.drain.store(1, Ordering::Release),
                Ok(Msg::Bye) => break,
                Ok(_) | Err(_) if done.load(Ordering::Acquire) => break,
                Ok(_) | Err(_) => {
                    // the parent is lost: as the lifeline's end of file, the worker stopped at once
                    lost.store(true, Ordering::Release);
                    block.last_cycle.fetch_min(0, Ordering::Relaxed);
                    block.abort.store(true, Ordering::Relaxed);
                    // SAFETY: kill with the pid of a child this process started and has not reaped
                    // (the main thread reaps it only after this scope), and a valid signal.
                    unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
                    reader.shutdown();
                    break;
                }
            }
        });
        // the worker's state up, every RELAY_MS, until its record is sent
        s.spawn(|| {
            while !done.load(Ordering::Acquire) && !lost.load(Ordering::Acquire) {
                let mut st = State {
                    beat: block.beats.get(me).map_or(0, |b| b.load(Ordering::Relaxed)),
                    progress: block.progress.load(Ordering::Relaxed),
                    last_cycle: block.last_cycle.load(Ordering::Relaxed),
                    abort: block.abort.load(Ordering::Relaxed),
                    sent_ns: 0,
                    echo: echo.lock().ok().and_then(|e| *e),
                };
                // the send instant read with the writer held, right before the frame goes
                let sent = writer.lock().map(|mut w| {
                    st.sent_ns = monotonic_ns();
                    w.send(&Msg::State(st))
                });
                if !matches!(sent, Ok(Ok(()))) {
                    break;
                }
                let until = Instant::now() + Duration::from_millis(RELAY_MS);
                while Instant::now() < until && !done.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        });
        // the worker's end, then its record (read as it comes: the wait is on its stdout)
        let got = (|| -> Result<String, RunFailed> {
            let out = out
                .as_mut()
                .ok_or_else(|| ProcessError::Job("the worker's stdout is not piped".into()))?;
            let mut byte = [0u8; 1];
            let ended = std::io::Read::read(out, &mut byte);
            if !matches!(ended, Ok(1)) || byte[0] != ENDED {
                return Err(died(&lost, addr, &mut worker));
            }
            send(&writer, &Msg::Ended)?;
            let back = match read_back(out) {
                Ok(b) => b,
                Err(_) => return Err(died(&lost, addr, &mut worker)),
            };
            let periods = back.worker.periods.ran;
            send(&writer, &Msg::Back(Box::new(back)))?;
            Ok(format!("done: its worker ran {periods} periods"))
        })();
        done.store(true, Ordering::Release);
        if let Err(e) = &got {
            if let Ok(mut w) = writer.lock() {
                if !matches!(e, RunFailed::ParentLost(_)) {
                    let _ = w.send(&Msg::Failed(e.to_string()));
                }
                w.shutdown();
            }
        }
        got
    });
    drop(stdin);
    drop(worker);
    result
}

fn send(writer: &Mutex<Channel>, msg: &Msg) -> Result<(), RunFailed> {
    match writer.lock() {
        Ok(mut w) => Ok(w.send(msg)?),
        Err(_) => Err(ProcessError::Job("the channel's writer was poisoned".into()).into()),
    }
}

/// The worker's stdout closed before its end or record: the parent's loss (the listener stopped it),
/// or the worker died.
fn died(lost: &AtomicBool, addr: SocketAddr, worker: &mut Worker) -> RunFailed {
    // the reader may still be storing the loss: a moment for it
    for _ in 0..100 {
        if lost.load(Ordering::Acquire) {
            return RunFailed::ParentLost(addr);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let st = worker.0.wait().map(|s| s.to_string()).unwrap_or_default();
    RunFailed::Refused(format!(
        "the worker process (pid {}) died during the run: {st}",
        worker.0.id()
    ))
}

/// The default listener options for `address`.
pub fn listen_on(address: SocketAddr) -> Listen {
    Listen {
        address,
        peer_timeout: Duration::from_secs_f64(super::control_channel::DEFAULT_PEER_TIMEOUT_S),
        exe: PathBuf::from("/proc/self/exe"),
        runs: None,
    }
}
