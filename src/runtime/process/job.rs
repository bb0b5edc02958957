//! What the parent hands a worker process (its [`Job`], on the child's stdin) and what the worker hands
//! back (its [`Back`], on its stdout): each one frame, a magic, the deltaloop version, a length and CBOR
//! bytes, bounded in size, refused when of another version.

use std::io::{Read, Write};
use std::net::SocketAddr;
use std::os::fd::RawFd;

use serde::{Deserialize, Serialize};

use crate::runtime::stage::handback::StageBack;
use crate::runtime::stage::worker::WorkerOutcome;
use crate::runtime::time::clock::ClockParts;
use crate::scenario::Scenario;

/// The version a job and a record carry; a worker refuses any other.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The largest job, bytes (a scenario and a few numbers: a few kB).
pub const MAX_JOB_BYTES: u64 = 1 << 20;

/// The most bytes the replayed counts (`--plant replay`) add to the plant worker's job: 16 bytes of CBOR
/// at most per sample, `counts_replay::MAX_REPLAY_SAMPLES` samples at most.
pub const MAX_REPLAY_JOB_BYTES: u64 =
    16 * crate::runtime::capture::counts_replay::MAX_REPLAY_SAMPLES as u64;

/// The largest record a worker hands back, bytes (the trace holds at most `trace::MAX_ROWS` rows).
pub const MAX_BACK_BYTES: u64 = 1 << 31;

/// The bound on every wait of a worker on another host for its peer (connect, handshake, each message
/// during the run), ms (`network::control_channel::DEFAULT_PEER_TIMEOUT_S`).
pub const PEER_TIMEOUT_MS: u64 = 5_000;

/// The byte a worker writes on its stdout when its worker has ended (before its record, after the drain).
pub const ENDED: u8 = b'E';

const JOB_MAGIC: [u8; 8] = *b"DLJOB\0\0\x01";
const BACK_MAGIC: [u8; 8] = *b"DLBACK\0\x01";

/// One worker's job.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Job {
    /// The parent's pid: a worker whose parent is another (the parent died before it started) leaves.
    pub parent_pid: u32,
    /// Which worker of the placement it runs (index).
    pub worker: usize,
    /// The core it pins to.
    pub core: usize,
    /// The effective scenario: the parent read the user's files and applied the flags once; the worker
    /// builds the nodes and the loop spec from it (`Scenario::build` is deterministic, the hybrid wait's
    /// margin is in it as measured by the parent).
    pub scenario: Scenario,
    /// Keep the per-period trace.
    pub trace: bool,
    /// `--harden`'s SCHED_FIFO priority.
    pub harden: Option<i32>,
    /// Keep each period's work (the gap-free bounds).
    pub keep_period_work: bool,
    /// The run's clock, decided once in the parent.
    pub clock: ClockParts,
    /// The fd of the control mapping, inherited.
    pub control_fd: RawFd,
    /// For each link (`i`: from stage `i` to stage `i + 1`), its end in this worker when it joins this
    /// worker to another one ([`LinkEnd`]); `None` when both ends are this worker's (a link of the
    /// `--link` kind inside the process) or neither is.
    pub links: [Option<LinkEnd>; 4],
    /// The run's nonce (random per run, drawn by the parent): every UDP datagram of the run carries it,
    /// and a receiver drops any other as foreign.
    #[serde(default)]
    pub nonce: u64,
    /// The delay stage on the receiving side of each UDP link this worker receives (`deltaloop bench
    /// network`), its seed made per link (the seed given, plus the link's index); `None`: none.
    #[serde(default)]
    pub net_delay: Option<deltaloop_channels::netdelay::NetDelay>,
    /// The rings of the taps of the stages it holds (`--record`, a streamed trace; see
    /// `process::taps`), inherited.
    #[serde(default)]
    pub taps: super::taps::TapFds,
    /// `--timeline`: keep the stamps of its stages and periods (real time only; see
    /// `process::stamps_back`).
    #[serde(default)]
    pub timeline: super::stamps_back::TimelineJob,
    /// `--break-*`: the breaks asked for and the inherited fd of the run's break state (real time only;
    /// see `process::stamps_back`).
    #[serde(default)]
    pub breaks: Option<super::stamps_back::BreaksJob>,
    /// `--plant replay`: the counts the plant replays (to the worker that holds the plant only).
    #[serde(default)]
    pub replay: Option<Vec<[u32; 3]>>,
    /// `--hlog`: the inherited fd of the seconds mirror's mapping (`seconds_map`).
    #[serde(default)]
    pub seconds_fd: Option<RawFd>,
    /// `--monitor`: the inherited fd of the live snapshot's mapping (`live_map`).
    #[serde(default)]
    pub live_fd: Option<RawFd>,
    /// The sampling period and the periods to run, as the parent built them (checked).
    pub ts_ns: u64,
    /// As above.
    pub cycles: u64,
    /// For a worker on another host (`%host=`): where, and how the control channel to it behaves. The
    /// process the parent starts for it is then the local proxy (`__proxy`), not the worker.
    #[serde(default)]
    pub remote: Option<RemoteJob>,
}

impl Job {
    /// What a job for a worker on another host cannot carry: the parent's memfds (its links to the other
    /// workers, taps, `--timeline`'s stamps, `--break-*`'s state, `--hlog`'s and `--monitor`'s mappings) do
    /// not cross hosts.
    /// `None` for a local job.
    pub fn remote_refusal(&self) -> Option<&'static str> {
        let memfds = self.taps.events.iter().any(Option::is_some)
            || self.taps.rows.is_some()
            || self.seconds_fd.is_some()
            || self.live_fd.is_some()
            || self.timeline.is_some()
            || self.breaks.is_some();
        // a link end this host made for the worker (a memfd, a socket bound here) does not cross
        let links = self
            .links
            .iter()
            .flatten()
            .any(|l| matches!(l, LinkEnd::Memfd(_) | LinkEnd::Udp { fd: Some(_), .. }));
        match (self.remote.is_some(), memfds, links) {
            (false, _, _) => None,
            (true, true, _) => Some(
                "--record, a streamed trace, --timeline, --break-*, --hlog or --monitor with a worker on \
                 another host",
            ),
            (true, false, true) => Some(
                "a memfd link between this host and a worker on another host (a memfd does not cross \
                 hosts: give --process-link udp)",
            ),
            (true, false, false) => None,
        }
    }
}

/// What the local proxy of a worker on another host needs (`crate::network::proxy`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RemoteJob {
    /// The `deltaloop worker --listen` address.
    pub address: std::net::SocketAddr,
    /// The bound on every wait for the peer (connect, handshake, each message during the run), ms.
    pub peer_timeout_ms: u64,
}

/// One end of a link between two worker processes, as its worker opens it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinkEnd {
    /// The fd of the link's memfd ring, inherited (`--process-link memfd`).
    Memfd(RawFd),
    /// A UDP socket (`--process-link udp`): the sender's sends to `peer`, the receiver's is bound at
    /// `bind` (the sender's is bound at `bind` too, its port usually 0).
    Udp {
        /// The address this end's socket is bound to.
        bind: SocketAddr,
        /// The other end's address: where the sender sends (the receiver does not connect to it: the
        /// run's nonce tells its datagrams from any other).
        peer: SocketAddr,
        /// The socket itself, bound by the parent and inherited, when the parent can bind it (the
        /// worker runs in the parent's network namespace: no port is chosen and then raced for);
        /// `None`: the worker binds `bind` itself (it runs in a network namespace of its own, where
        /// the parent's sockets do not live).
        fd: Option<RawFd>,
    },
}

/// What a worker process hands back.
#[derive(Serialize, Deserialize)]
pub struct Back {
    /// Its worker's outcome.
    pub worker: WorkerOutcome,
    /// The records of its stages.
    pub stages: Vec<StageBack>,
    /// The run's clock once its boards were stopped (the D/A zero written), ns.
    pub stopped_ns: u64,
    /// What its taps lost to a full ring: events, rows.
    #[serde(default)]
    pub taps_lost: [u64; 2],
    /// Its stamps (`--timeline`, `--break-*`).
    #[serde(default)]
    pub stamps: Option<super::stamps_back::StampsBack>,
    /// When it ran on another host: its address and its clock's offset (its local proxy's estimate).
    #[serde(default)]
    pub remote: Option<crate::runtime::account::remote::RemoteWorkerReport>,
}

/// Why a frame could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// Reading or writing the pipe failed.
    #[error("the worker pipe: {0}")]
    Io(#[from] std::io::Error),
    /// Not a frame of the kind expected.
    #[error("not a deltaloop {what} (its first bytes are not the magic)")]
    Magic {
        /// Job or record.
        what: &'static str,
    },
    /// A frame of another deltaloop version.
    #[error("a {what} of deltaloop {found}, this is {VERSION}: refused")]
    Version {
        /// Job or record.
        what: &'static str,
        /// Its version.
        found: String,
    },
    /// Too long.
    #[error("a {what} of {len} bytes is out of range: it must be at most {max} bytes")]
    TooLong {
        /// Job or record.
        what: &'static str,
        /// Its length.
        len: u64,
        /// The bound.
        max: u64,
    },
    /// CBOR.
    #[error("the {what}'s bytes: {why}")]
    Cbor {
        /// Job or record.
        what: &'static str,
        /// Why.
        why: String,
    },
}

fn write_frame<T: Serialize>(
    w: &mut impl Write,
    magic: [u8; 8],
    value: &T,
    what: &'static str,
) -> Result<(), FrameError> {
    let mut body = Vec::new();
    ciborium::into_writer(value, &mut body).map_err(|e| FrameError::Cbor {
        what,
        why: e.to_string(),
    })?;
    w.write_all(&magic)?;
    w.write_all(&(VERSION.len() as u16).to_le_bytes())?;
    w.write_all(VERSION.as_bytes())?;
    w.write_all(&(body.len() as u64).to_le_bytes())?;
    w.write_all(&body)?;
    w.flush()?;
    Ok(())
}

fn read_frame<T: serde::de::DeserializeOwned>(
    r: &mut impl Read,
    magic: [u8; 8],
    max: u64,
    what: &'static str,
) -> Result<T, FrameError> {
    let mut m = [0u8; 8];
    r.read_exact(&mut m)?;
    if m != magic {
        return Err(FrameError::Magic { what });
    }
    let mut n = [0u8; 2];
    r.read_exact(&mut n)?;
    let n = u16::from_le_bytes(n) as usize;
    let mut v = vec![0u8; n.min(64)];
    r.read_exact(&mut v)?;
    let found = String::from_utf8_lossy(&v).into_owned();
    if n > 64 || found != VERSION {
        return Err(FrameError::Version { what, found });
    }
    let mut len = [0u8; 8];
    r.read_exact(&mut len)?;
    let len = u64::from_le_bytes(len);
    if len > max {
        return Err(FrameError::TooLong { what, len, max });
    }
    let mut body = vec![0u8; len as usize];
    r.read_exact(&mut body)?;
    ciborium::from_reader(&body[..]).map_err(|e| FrameError::Cbor {
        what,
        why: e.to_string(),
    })
}

/// Writes `job`.
///
/// # Errors
/// [`FrameError`].
pub fn write_job(w: &mut impl Write, job: &Job) -> Result<(), FrameError> {
    write_frame(w, JOB_MAGIC, job, "worker job")
}

/// Reads a job (at most [`MAX_JOB_BYTES`] and the replayed counts' [`MAX_REPLAY_JOB_BYTES`], of this
/// version).
///
/// # Errors
/// [`FrameError`].
pub fn read_job(r: &mut impl Read) -> Result<Job, FrameError> {
    read_frame(
        r,
        JOB_MAGIC,
        MAX_JOB_BYTES + MAX_REPLAY_JOB_BYTES,
        "worker job",
    )
}

/// Writes `back`.
///
/// # Errors
/// [`FrameError`].
pub fn write_back(w: &mut impl Write, back: &Back) -> Result<(), FrameError> {
    write_frame(w, BACK_MAGIC, back, "worker record")
}

/// Reads a record (at most [`MAX_BACK_BYTES`], of this version).
///
/// # Errors
/// [`FrameError`].
pub fn read_back(r: &mut impl Read) -> Result<Back, FrameError> {
    read_frame(r, BACK_MAGIC, MAX_BACK_BYTES, "worker record")
}
