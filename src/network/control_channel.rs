//! The control channel between a run's parent host and a host that runs one of its workers
//! (`deltaloop worker --listen ADDR:PORT`): one TCP connection per run, never in the loop.
//!
//! Each message is one frame: a kind byte, its body's length (u32, little-endian) and the body, the
//! CBOR of a [`Msg`]. Each kind has its own bound on the length ([`max_len`]), checked before anything
//! is read past the header: an oversize, truncated, unknown or malformed frame is an error
//! ([`ChannelError`]), never a panic.
//!
//! The conversation, parent (P) and listener (L):
//! 1. handshake: P sends [`Msg::Hello`] (the crate's version, [`PROTOCOL`], the effective scenario's
//!    hash [`scenario_hash`], the run's nonce); L answers with its own `Hello`, or [`Msg::Refused`]
//!    naming both values when the versions differ; P checks L's versions too, so a mismatch is refused
//!    by name on both sides;
//! 2. `Ping`/`Pong` round trips, NTP's four instants, for the clock offset
//!    (`deltaloop_channels::offset`);
//! 3. P sends the [`Msg::Job`]; L refuses a job whose scenario's hash is not the handshake's, naming
//!    both, then starts its local worker and sends [`Msg::Ready`];
//! 4. P sends [`Msg::Go`] (the release of period 0 on the run's clock); during the run L sends
//!    [`Msg::State`] (the worker's beat, the plant's progress, its stop and abort) every 50 ms, P sends
//!    `State` every 50 ms and within 1 ms when its stop or abort changes; each state carries its send
//!    instant and echoes the peer's last one with the instant it came ([`State::echo`]), so each of
//!    L's states closes a round trip P follows the clock offset with; L sends [`Msg::Ended`] when its
//!    worker has ended;
//! 5. P sends [`Msg::Drain`] once every worker has ended; L answers with [`Msg::Back`] (the worker's
//!    record), P with [`Msg::Bye`].
//!
//! Every wait for the peer has a bound ([`Channel::recv`] takes it): a silent peer is an error naming
//! its address; an end of file or a reset is the peer's loss.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::runtime::process::job::{
    Back, Job, MAX_BACK_BYTES, MAX_JOB_BYTES, MAX_REPLAY_JOB_BYTES,
};
use crate::scenario::Scenario;

/// The control channel's protocol version: a peer of another is refused. 2: each [`State`] carries
/// its send instant and echoes the peer's last one with its receive instant (the offset followed
/// during the run).
pub const PROTOCOL: u16 = 2;

/// The crate's version, in the handshake: a peer of another is refused.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The default bound on every wait for the peer (connect, handshake, a message during the run), s.
pub const DEFAULT_PEER_TIMEOUT_S: f64 = crate::runtime::process::job::PEER_TIMEOUT_MS as f64 / 1e3;

/// The largest body of a small message (hello, ping, state, ...), bytes.
pub const MAX_SMALL_BYTES: u32 = 64 * 1024;

/// How many round trips the clock offset is estimated from.
pub const ROUND_TRIPS: usize = 16;

/// The handshake, each side's.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    /// The deltaloop version ([`VERSION`]).
    pub crate_version: String,
    /// The channel's protocol version ([`PROTOCOL`]).
    pub protocol: u16,
    /// The effective scenario's hash ([`scenario_hash`]); the listener's is empty.
    pub scenario_hash: String,
    /// The run's nonce (the listener echoes it).
    pub nonce: u64,
}

impl Hello {
    /// This side's hello.
    pub fn ours(scenario_hash: String, nonce: u64) -> Hello {
        Hello {
            crate_version: VERSION.into(),
            protocol: PROTOCOL,
            scenario_hash,
            nonce,
        }
    }
}

/// The run's shared state as one side sends it (relaxed readings of its control mapping).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct State {
    /// The remote worker's beat: the periods it has stepped (listener to parent).
    pub beat: u64,
    /// The plant's progress, when the remote worker holds the plant (listener to parent).
    pub progress: u64,
    /// The run ends before this period (either way: the receiver lowers its own to it).
    pub last_cycle: u64,
    /// A worker caught a panic (either way: the receiver sets its own).
    pub abort: bool,
    /// The sender's clock when it sent this, ns (the parent's side: the run's clock; the listener's:
    /// its `CLOCK_MONOTONIC`).
    pub sent_ns: u64,
    /// The peer's last state received before this one: its `sent_ns`, and the sender's clock when it
    /// came, ns; `None` before any came. With `sent_ns` and the instant this state is received, the
    /// four instants of a round trip (NTP's symmetric mode): the parent follows the clock offset
    /// during the run from the listener's states.
    pub echo: Option<[u64; 2]>,
}

impl State {
    /// Whether the run's shared state differs (beat, progress, stop, abort; the instants aside).
    pub fn differs(&self, other: &State) -> bool {
        (self.beat, self.progress, self.last_cycle, self.abort)
            != (other.beat, other.progress, other.last_cycle, other.abort)
    }
}

/// One message of the channel.
#[derive(Serialize, Deserialize)]
pub enum Msg {
    /// The handshake.
    Hello(Hello),
    /// The peer is refused, and why (both values named).
    Refused(String),
    /// A round trip's request: the parent's clock when sent, ns.
    Ping(u64),
    /// Its answer: the request's instant, the listener's clock when it came and when it left, ns.
    Pong([u64; 3]),
    /// The worker's job.
    Job(Box<Job>),
    /// The remote worker is built, pinned and waiting for the release.
    Ready,
    /// The release of period 0 on the run's clock, ns.
    Go(u64),
    /// The run will not start: leave.
    Cancel,
    /// The shared state.
    State(State),
    /// The remote worker has ended.
    Ended,
    /// Every worker has ended: drain, stop, hand back.
    Drain,
    /// The remote worker's record.
    Back(Box<Back>),
    /// The remote side failed (its error, in words).
    Failed(String),
    /// The conversation is over.
    Bye,
}

/// Its name only (a job or a record is large).
impl std::fmt::Debug for Msg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Msg {
    /// The kind byte of its frame.
    pub fn kind(&self) -> u8 {
        match self {
            Msg::Hello(_) => 1,
            Msg::Refused(_) => 2,
            Msg::Ping(_) => 3,
            Msg::Pong(_) => 4,
            Msg::Job(_) => 5,
            Msg::Ready => 6,
            Msg::Go(_) => 7,
            Msg::Cancel => 8,
            Msg::State(_) => 9,
            Msg::Ended => 10,
            Msg::Drain => 11,
            Msg::Back(_) => 12,
            Msg::Failed(_) => 13,
            Msg::Bye => 14,
        }
    }

    /// Its name, in errors.
    pub fn name(&self) -> &'static str {
        kind_name(self.kind())
    }
}

fn kind_name(kind: u8) -> &'static str {
    match kind {
        1 => "hello",
        2 => "refusal",
        3 => "ping",
        4 => "pong",
        5 => "job",
        6 => "ready",
        7 => "go",
        8 => "cancel",
        9 => "state",
        10 => "ended",
        11 => "drain",
        12 => "record",
        13 => "failure",
        14 => "bye",
        _ => "unknown",
    }
}

/// The bound on a frame's body of `kind`, bytes; `None` for a kind that is none of [`Msg`]'s.
pub fn max_len(kind: u8) -> Option<u32> {
    match kind {
        5 => Some((MAX_JOB_BYTES + MAX_REPLAY_JOB_BYTES) as u32),
        12 => Some(MAX_BACK_BYTES as u32),
        1..=14 => Some(MAX_SMALL_BYTES),
        _ => None,
    }
}

/// Why the channel failed.
#[derive(Debug, thiserror::Error)]
pub enum ChannelError {
    /// The connection could not be made.
    #[error("the control channel to {addr}: connect failed: {source}")]
    Connect {
        /// The peer.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The peer said nothing within the bound.
    #[error("the control channel to {addr}: no {what} within {seconds} s (the peer timeout): the peer does not answer")]
    Timeout {
        /// The peer.
        addr: SocketAddr,
        /// What was waited for.
        what: &'static str,
        /// The bound, s.
        seconds: f64,
    },
    /// The connection ended (end of file or a reset): the peer is lost.
    #[error("the control channel to {addr} closed ({what}): {why} (the peer is lost)")]
    Closed {
        /// The peer.
        addr: SocketAddr,
        /// What was waited for.
        what: &'static str,
        /// End of file, a reset, a truncated frame.
        why: String,
    },
    /// Reading or writing failed otherwise.
    #[error("the control channel to {addr}: {source}")]
    Io {
        /// The peer.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A frame of a kind no message has.
    #[error("the control channel to {addr}: a frame of unknown kind {kind}: the peer is no deltaloop of this protocol")]
    UnknownKind {
        /// The peer.
        addr: SocketAddr,
        /// The kind byte.
        kind: u8,
    },
    /// A frame longer than its kind's bound.
    #[error("the control channel to {addr}: a {what} of {len} bytes is out of range: it must be at most {max} bytes")]
    TooLong {
        /// The peer.
        addr: SocketAddr,
        /// The kind's name.
        what: &'static str,
        /// Its length.
        len: u32,
        /// The bound.
        max: u32,
    },
    /// A frame whose body is not its kind's CBOR.
    #[error("the control channel to {addr}: a malformed {what}: {why}")]
    Malformed {
        /// The peer.
        addr: SocketAddr,
        /// The kind's name.
        what: &'static str,
        /// Why.
        why: String,
    },
    /// A peer of another deltaloop or protocol version.
    #[error("the control channel to {addr}: refused: the peer is deltaloop {theirs_crate} (control protocol {theirs_protocol}), this is deltaloop {ours_crate} (control protocol {ours_protocol})")]
    Version {
        /// The peer.
        addr: SocketAddr,
        /// This side's crate version.
        ours_crate: String,
        /// This side's protocol.
        ours_protocol: u16,
        /// The peer's crate version.
        theirs_crate: String,
        /// The peer's protocol.
        theirs_protocol: u16,
    },
    /// A job whose scenario is not the one the handshake named.
    #[error("the control channel to {addr}: refused: the job's effective scenario hashes to {job}, the handshake named {hello}")]
    Scenario {
        /// The peer.
        addr: SocketAddr,
        /// The handshake's hash.
        hello: String,
        /// The job's scenario's hash.
        job: String,
    },
    /// The peer refused this side, and said why.
    #[error("the peer at {addr} refused: {why}")]
    Refused {
        /// The peer.
        addr: SocketAddr,
        /// Its words.
        why: String,
    },
    /// The peer failed, and said why.
    #[error("the peer at {addr} failed: {why}")]
    Failed {
        /// The peer.
        addr: SocketAddr,
        /// Its words.
        why: String,
    },
    /// A message other than the one the conversation is at.
    #[error("the control channel to {addr}: a {got} where a {expected} was due")]
    Unexpected {
        /// The peer.
        addr: SocketAddr,
        /// What was due.
        expected: &'static str,
        /// What came.
        got: &'static str,
    },
}

/// The effective scenario's hash: FNV-1a (64 bits) of its CBOR serialization (ciborium, the fields in
/// their declaration order, the shortest float that round-trips: one byte string per scenario value, the
/// same on every host of one deltaloop version), as 16 hex digits.
pub fn scenario_hash(scenario: &Scenario) -> String {
    let mut bytes = Vec::new();
    // a Scenario always serializes (plain data); a failure would hash the empty string, which no
    // scenario's hash equals
    let _ = ciborium::into_writer(scenario, &mut bytes);
    format!("{:016x}", fnv1a(&bytes))
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// One end of the control channel: a TCP stream and its peer's address.
pub struct Channel {
    stream: TcpStream,
    /// The peer's address.
    pub addr: SocketAddr,
}

fn seconds(d: Duration) -> f64 {
    d.as_secs_f64()
}

impl Channel {
    /// Connects to `addr` within `timeout`.
    ///
    /// # Errors
    /// [`ChannelError::Timeout`] when the connection is not made in time, [`ChannelError::Connect`]
    /// when it is refused.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Channel, ChannelError> {
        let stream =
            TcpStream::connect_timeout(&addr, timeout).map_err(|source| match source.kind() {
                std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock => {
                    ChannelError::Timeout {
                        addr,
                        what: "connection",
                        seconds: seconds(timeout),
                    }
                }
                _ => ChannelError::Connect { addr, source },
            })?;
        Channel::over(stream)
    }

    /// The channel over an accepted `stream`.
    ///
    /// # Errors
    /// [`ChannelError::Io`] when the peer's address cannot be read.
    pub fn over(stream: TcpStream) -> Result<Channel, ChannelError> {
        let addr = stream.peer_addr().map_err(|source| ChannelError::Io {
            addr: SocketAddr::from(([0, 0, 0, 0], 0)),
            source,
        })?;
        let _ = stream.set_nodelay(true);
        Ok(Channel { stream, addr })
    }

    /// A second handle on the same connection (one thread reads, another writes).
    ///
    /// # Errors
    /// [`ChannelError::Io`].
    pub fn try_clone(&self) -> Result<Channel, ChannelError> {
        Ok(Channel {
            stream: self.stream.try_clone().map_err(|source| self.io(source))?,
            addr: self.addr,
        })
    }

    /// Shuts the connection both ways (the peer reads an end of file; a thread blocked reading here
    /// returns).
    pub fn shutdown(&self) {
        let _ = self.stream.shutdown(std::net::Shutdown::Both);
    }

    fn io(&self, source: std::io::Error) -> ChannelError {
        ChannelError::Io {
            addr: self.addr,
            source,
        }
    }

    /// Sends `msg` as one frame.
    ///
    /// # Errors
    /// [`ChannelError::Closed`] for a peer gone, [`ChannelError::Io`] otherwise,
    /// [`ChannelError::TooLong`] for a message over its kind's bound.
    pub fn send(&mut self, msg: &Msg) -> Result<(), ChannelError> {
        let mut body = Vec::new();
        ciborium::into_writer(msg, &mut body).map_err(|e| ChannelError::Malformed {
            addr: self.addr,
            what: msg.name(),
            why: e.to_string(),
        })?;
        let max = max_len(msg.kind()).unwrap_or(0);
        let len = u32::try_from(body.len()).unwrap_or(u32::MAX);
        if len > max {
            return Err(ChannelError::TooLong {
                addr: self.addr,
                what: msg.name(),
                len,
                max,
            });
        }
        let mut head = [0u8; 5];
        head[0] = msg.kind();
        head[1..].copy_from_slice(&len.to_le_bytes());
        let sent = self
            .stream
            .write_all(&head)
            .and_then(|()| self.stream.write_all(&body))
            .and_then(|()| self.stream.flush());
        sent.map_err(|e| self.lost_or_io(e, "sending"))
    }

    fn lost_or_io(&self, e: std::io::Error, what: &'static str) -> ChannelError {
        use std::io::ErrorKind::*;
        match e.kind() {
            UnexpectedEof | ConnectionReset | ConnectionAborted | BrokenPipe | NotConnected => {
                ChannelError::Closed {
                    addr: self.addr,
                    what,
                    why: e.to_string(),
                }
            }
            _ => self.io(e),
        }
    }

    /// The next message, waiting at most `timeout` for it (`None`: no bound) and for each part of it.
    ///
    /// # Errors
    /// [`ChannelError::Timeout`] naming `what` and the peer, [`ChannelError::Closed`] for an end of
    /// file or a reset (also in the middle of a frame), [`ChannelError::UnknownKind`],
    /// [`ChannelError::TooLong`], [`ChannelError::Malformed`].
    pub fn recv(
        &mut self,
        timeout: Option<Duration>,
        what: &'static str,
    ) -> Result<Msg, ChannelError> {
        self.stream
            .set_read_timeout(timeout)
            .map_err(|e| self.io(e))?;
        let mut head = [0u8; 5];
        self.read_exact(&mut head, timeout, what)?;
        let kind = head[0];
        let len = u32::from_le_bytes([head[1], head[2], head[3], head[4]]);
        let max = max_len(kind).ok_or(ChannelError::UnknownKind {
            addr: self.addr,
            kind,
        })?;
        if len > max {
            return Err(ChannelError::TooLong {
                addr: self.addr,
                what: kind_name(kind),
                len,
                max,
            });
        }
        let mut body = vec![0u8; len as usize];
        self.read_exact(&mut body, timeout, what)?;
        let msg: Msg = ciborium::from_reader(&body[..]).map_err(|e| ChannelError::Malformed {
            addr: self.addr,
            what: kind_name(kind),
            why: e.to_string(),
        })?;
        if msg.kind() != kind {
            return Err(ChannelError::Malformed {
                addr: self.addr,
                what: kind_name(kind),
                why: format!("its body is a {}", msg.name()),
            });
        }
        Ok(msg)
    }

    fn read_exact(
        &mut self,
        buf: &mut [u8],
        timeout: Option<Duration>,
        what: &'static str,
    ) -> Result<(), ChannelError> {
        self.stream.read_exact(buf).map_err(|e| match e.kind() {
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => {
                ChannelError::Timeout {
                    addr: self.addr,
                    what,
                    seconds: timeout.map_or(0.0, seconds),
                }
            }
            std::io::ErrorKind::UnexpectedEof => ChannelError::Closed {
                addr: self.addr,
                what,
                why: "end of file".into(),
            },
            _ => self.lost_or_io(e, what),
        })
    }

    /// The parent's handshake: sends `ours`, reads the listener's answer within `timeout`, refuses a
    /// listener of another version. Returns the listener's hello.
    ///
    /// # Errors
    /// [`ChannelError::Version`] naming both versions, [`ChannelError::Refused`] with the listener's
    /// words (it names both values), what [`Channel::recv`] gives.
    pub fn handshake_parent(
        &mut self,
        ours: &Hello,
        timeout: Duration,
    ) -> Result<Hello, ChannelError> {
        self.send(&Msg::Hello(ours.clone()))?;
        match self.recv(Some(timeout), "handshake")? {
            Msg::Hello(theirs) => {
                self.check_versions(ours, &theirs)?;
                Ok(theirs)
            }
            Msg::Refused(why) => Err(ChannelError::Refused {
                addr: self.addr,
                why,
            }),
            other => Err(ChannelError::Unexpected {
                addr: self.addr,
                expected: "hello",
                got: other.name(),
            }),
        }
    }

    /// The listener's handshake: reads the parent's hello within `timeout`, refuses one of another
    /// version (telling it why, both values named), else answers with its own. Returns the parent's
    /// hello.
    ///
    /// # Errors
    /// [`ChannelError::Version`] naming both versions, what [`Channel::recv`] gives.
    pub fn handshake_listener(&mut self, timeout: Duration) -> Result<Hello, ChannelError> {
        let theirs = match self.recv(Some(timeout), "handshake")? {
            Msg::Hello(h) => h,
            other => {
                return Err(ChannelError::Unexpected {
                    addr: self.addr,
                    expected: "hello",
                    got: other.name(),
                })
            }
        };
        let ours = Hello::ours(String::new(), theirs.nonce);
        if let Err(e) = self.check_versions(&ours, &theirs) {
            let _ = self.send(&Msg::Refused(format!(
                "this listener is deltaloop {} (control protocol {}), the parent is deltaloop {} \
                 (control protocol {})",
                ours.crate_version, ours.protocol, theirs.crate_version, theirs.protocol
            )));
            return Err(e);
        }
        self.send(&Msg::Hello(ours))?;
        Ok(theirs)
    }

    fn check_versions(&self, ours: &Hello, theirs: &Hello) -> Result<(), ChannelError> {
        if theirs.crate_version != ours.crate_version || theirs.protocol != ours.protocol {
            return Err(ChannelError::Version {
                addr: self.addr,
                ours_crate: ours.crate_version.clone(),
                ours_protocol: ours.protocol,
                theirs_crate: theirs.crate_version.clone(),
                theirs_protocol: theirs.protocol,
            });
        }
        Ok(())
    }

    /// The listener's check of a job against the handshake: its scenario's hash must be the one the
    /// hello named; a mismatch is refused, the parent told (both hashes named).
    ///
    /// # Errors
    /// [`ChannelError::Scenario`].
    pub fn check_scenario(&mut self, hello: &Hello, job: &Job) -> Result<(), ChannelError> {
        let hash = scenario_hash(&job.scenario);
        if hash != hello.scenario_hash {
            let _ = self.send(&Msg::Refused(format!(
                "the job's effective scenario hashes to {hash}, the handshake named {}",
                hello.scenario_hash
            )));
            return Err(ChannelError::Scenario {
                addr: self.addr,
                hello: hello.scenario_hash.clone(),
                job: hash,
            });
        }
        Ok(())
    }

    /// Writes raw bytes (tests: a truncated or oversize frame).
    #[cfg(test)]
    fn raw(&mut self, bytes: &[u8]) {
        self.stream.write_all(bytes).expect("write");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    const T: Duration = Duration::from_secs(30);

    /// A listener on 127.0.0.1 (an ephemeral port) and a connected pair.
    fn pair() -> (Channel, Channel) {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        let c = Channel::connect(addr, T).unwrap();
        let (s, _) = l.accept().unwrap();
        (c, Channel::over(s).unwrap())
    }

    #[test]
    fn messages_cross_in_frames() {
        let (mut c, mut s) = pair();
        c.send(&Msg::Go(123)).unwrap();
        c.send(&Msg::State(State {
            beat: 7,
            progress: 8,
            last_cycle: 9,
            abort: true,
            sent_ns: 10,
            echo: Some([11, 12]),
        }))
        .unwrap();
        c.send(&Msg::Bye).unwrap();
        assert!(matches!(s.recv(Some(T), "go").unwrap(), Msg::Go(123)));
        match s.recv(Some(T), "state").unwrap() {
            Msg::State(st) => assert_eq!(
                (
                    st.beat,
                    st.progress,
                    st.last_cycle,
                    st.abort,
                    st.sent_ns,
                    st.echo
                ),
                (7, 8, 9, true, 10, Some([11, 12]))
            ),
            other => panic!("{}", other.name()),
        }
        assert!(matches!(s.recv(Some(T), "bye").unwrap(), Msg::Bye));
    }

    #[test]
    fn a_handshake_of_one_version_passes() {
        let (mut c, mut s) = pair();
        let t = std::thread::spawn(move || s.handshake_listener(T).map(|h| h.nonce));
        let theirs = c
            .handshake_parent(&Hello::ours("abc".into(), 42), T)
            .unwrap();
        assert_eq!(theirs.nonce, 42);
        assert_eq!(t.join().unwrap().unwrap(), 42);
    }

    #[test]
    fn another_version_is_refused_by_name_on_both_sides() {
        let (mut c, mut s) = pair();
        let t = std::thread::spawn(move || {
            s.handshake_listener(T).map(|_| ()).unwrap_err().to_string()
        });
        let old = Hello {
            crate_version: "0.0.1".into(),
            protocol: PROTOCOL,
            scenario_hash: "x".into(),
            nonce: 1,
        };
        let parent = c.handshake_parent(&old, T).unwrap_err().to_string();
        let listener = t.join().unwrap();
        for e in [&parent, &listener] {
            assert!(e.contains("0.0.1") && e.contains(VERSION), "{e}");
        }
        // and a protocol of another number
        let (mut c, mut s) = pair();
        let t = std::thread::spawn(move || {
            s.handshake_listener(T).map(|_| ()).unwrap_err().to_string()
        });
        let other = Hello {
            protocol: PROTOCOL + 1,
            ..Hello::ours("x".into(), 1)
        };
        let parent = c.handshake_parent(&other, T).unwrap_err().to_string();
        let listener = t.join().unwrap();
        for e in [&parent, &listener] {
            assert!(
                e.contains(&format!("protocol {}", PROTOCOL + 1))
                    && e.contains(&format!("protocol {PROTOCOL}")),
                "{e}"
            );
        }
    }

    fn job_of(scenario: Scenario) -> Job {
        Job {
            parent_pid: 1,
            worker: 0,
            core: 0,
            scenario,
            trace: false,
            harden: None,
            keep_period_work: false,
            clock: crate::runtime::time::clock::ClockParts {
                origin_mono_ns: 0,
                tsc: None,
            },
            control_fd: -1,
            links: [None; 4],
            nonce: 0,
            net_delay: None,
            taps: Default::default(),
            timeline: None,
            replay: None,
            seconds_fd: None,
            live_fd: None,
            breaks: None,
            ts_ns: 1,
            cycles: 1,
            remote: None,
        }
    }

    #[test]
    fn another_scenario_is_refused_by_name_on_both_sides() {
        let (mut c, mut s) = pair();
        let scenario = Scenario::default();
        let mut other = scenario.clone();
        other.name = "another".into();
        assert_ne!(scenario_hash(&scenario), scenario_hash(&other));
        assert_eq!(scenario_hash(&scenario), scenario_hash(&scenario.clone()));
        let hash = scenario_hash(&scenario);
        let other_hash = scenario_hash(&other);
        let t = std::thread::spawn(move || {
            let hello = s.handshake_listener(T).unwrap();
            let job = match s.recv(Some(T), "job").unwrap() {
                Msg::Job(j) => j,
                other => panic!("{}", other.name()),
            };
            s.check_scenario(&hello, &job).unwrap_err().to_string()
        });
        c.handshake_parent(&Hello::ours(hash.clone(), 5), T)
            .unwrap();
        c.send(&Msg::Job(Box::new(job_of(other)))).unwrap();
        let listener = t.join().unwrap();
        let parent = match c.recv(Some(T), "ready").unwrap() {
            Msg::Refused(why) => ChannelError::Refused { addr: c.addr, why }.to_string(),
            other => panic!("{}", other.name()),
        };
        for e in [&parent, &listener] {
            assert!(e.contains(&hash) && e.contains(&other_hash), "{e}");
        }
    }

    #[test]
    fn oversize_truncated_unknown_and_malformed_frames_are_errors() {
        // oversize: a ping frame claiming 1 MB
        let (mut c, mut s) = pair();
        let mut head = vec![3u8];
        head.extend_from_slice(&(1u32 << 20).to_le_bytes());
        c.raw(&head);
        let e = s.recv(Some(T), "ping").unwrap_err().to_string();
        assert!(
            e.contains("1048576 bytes") && e.contains(&MAX_SMALL_BYTES.to_string()),
            "{e}"
        );
        // truncated: a frame of 100 bytes, 3 sent, then the end
        let (mut c, mut s) = pair();
        let mut head = vec![9u8];
        head.extend_from_slice(&100u32.to_le_bytes());
        head.extend_from_slice(&[1, 2, 3]);
        c.raw(&head);
        drop(c);
        let e = s.recv(Some(T), "state").unwrap_err();
        assert!(matches!(e, ChannelError::Closed { .. }), "{e}");
        // unknown kind
        let (mut c, mut s) = pair();
        c.raw(&[200, 0, 0, 0, 0]);
        let e = s.recv(Some(T), "state").unwrap_err().to_string();
        assert!(e.contains("unknown kind 200"), "{e}");
        // malformed: garbage CBOR
        let (mut c, mut s) = pair();
        c.raw(&[9, 3, 0, 0, 0, 0xff, 0xff, 0xff]);
        let e = s.recv(Some(T), "state").unwrap_err().to_string();
        assert!(e.contains("malformed state"), "{e}");
        // a body of another kind than its byte
        let (mut c, mut s) = pair();
        let mut body = Vec::new();
        ciborium::into_writer(&Msg::Bye, &mut body).unwrap();
        let mut f = vec![6u8];
        f.extend_from_slice(&(body.len() as u32).to_le_bytes());
        f.extend_from_slice(&body);
        c.raw(&f);
        let e = s.recv(Some(T), "ready").unwrap_err().to_string();
        assert!(e.contains("its body is a bye"), "{e}");
    }

    #[test]
    fn a_silent_peer_times_out_naming_its_address() {
        let (mut c, s) = pair();
        let addr = c.addr;
        let e = c
            .handshake_parent(&Hello::ours("x".into(), 1), Duration::from_millis(200))
            .unwrap_err();
        assert!(matches!(e, ChannelError::Timeout { .. }), "{e}");
        let e = e.to_string();
        assert!(
            e.contains(&addr.to_string()) && e.contains("handshake"),
            "{e}"
        );
        drop(s);
        // a peer that closes is lost, not silent
        let (mut c, s) = pair();
        drop(s);
        let e = c.recv(Some(T), "ready").unwrap_err();
        assert!(matches!(e, ChannelError::Closed { .. }), "{e}");
    }
}
