//! `run --record FILE`: what real time decided, taken at the stages' boundaries and streamed to disk.
//!
//! In the loop each stage pushes small [`Ev`] values into its own preallocated ring ([`Tap`]): no
//! allocation, no lock, no system call (a full ring in real time loses the event and counts it; in
//! lockstep, virtual time, the stage waits for room instead). A recorder thread (normal priority, not
//! pinned; [`Recorder`]) drains the rings, delta-encodes the events (LEB128 varints, zigzag for signed
//! differences), and writes them through gzip (`flate2`, pure Rust) to the file, so memory stays flat in
//! the run length.
//!
//! The file: `MAGIC`, the format version (u32 LE), the header's length (u32 LE) and the header as JSON
//! ([`Header`]: deltaloop version, the effective scenario as TOML, the `run` flags, Ts, cycles, policy,
//! placement, mode); then one gzip member holding blocks `[source u8][events varint][bytes varint][bytes]`
//! and, last, `[0xFF][bytes varint][trailer JSON]` ([`Trailer`]: events per source, events lost, the
//! CRC-32 of the block bytes, what the recorded run reported). [`Reader`] reads it back with every size
//! bounded, and refuses a file of another format or deltaloop version, a truncated or corrupt one, and an
//! incomplete record.

use std::collections::VecDeque;
use std::io::{BufReader, Read, Write};
use std::path::Path;
use std::sync::atomic::Ordering;

use serde::{Deserialize, Serialize};

pub use crate::runtime::stage::tap::{taps, Drain, Ev, Sent, Tap, RING_EVENTS, SOURCES};

/// The first bytes of a record file.
pub const MAGIC: &[u8; 8] = b"DLRECORD";
/// The record format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The largest header accepted, bytes.
pub const MAX_HEADER_BYTES: u32 = 1 << 20;
/// The largest block (and trailer) accepted, bytes.
pub const MAX_BLOCK_BYTES: u64 = 1 << 24;
/// The most events a reader keeps decoded ahead of the replay, all sources together.
pub const MAX_BUFFERED_EVENTS: usize = 1 << 22;
const TRAILER: u8 = 0xFF;

/// Why a record could not be written or read back: what and where, with the bound broken. Its text is
/// the message; where a lower error caused it, that error is its source (the CLI prints it as
/// `caused by`).
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file is not a record this build reads, or is truncated, corrupt or incomplete.
    #[error("{0}")]
    Invalid(String),
    /// What was being done when a lower error (I/O, JSON) happened.
    #[error("{what}")]
    Caused {
        /// What was being done, and where.
        what: String,
        /// The error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The file could not be opened as a regular file.
    #[error(transparent)]
    Input(#[from] crate::input::InputError),
    /// A write failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A header or trailer could not be written as JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// A result of writing or reading a record.
pub type Result<T, E = RecordError> = std::result::Result<T, E>;

/// Returns a [`RecordError::Invalid`] with the formatted message.
macro_rules! bail {
    ($($t:tt)*) => {
        return Err(RecordError::Invalid(format!($($t)*)))
    };
}

/// What was being done, added to a lower error or to a missing value.
trait Context<T> {
    /// The error, caused by the lower one (if any), with `what` as its message.
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T>;
    /// As [`Context::with_context`] with a fixed message.
    fn context(self, what: &str) -> Result<T>
    where
        Self: Sized,
    {
        self.with_context(|| what.to_string())
    }
}

impl<T, E: std::error::Error + Send + Sync + 'static> Context<T> for std::result::Result<T, E> {
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| RecordError::Caused {
            what: what(),
            source: Box::new(e),
        })
    }
}

impl<T> Context<T> for Option<T> {
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.ok_or_else(|| RecordError::Invalid(what()))
    }
}

/// What the record was made with; enough to rebuild the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// The deltaloop version that wrote it.
    pub deltaloop: String,
    /// The effective scenario (the file with the flags applied), TOML.
    pub scenario_toml: String,
    /// The `run` flags as given.
    pub argv: Vec<String>,
    /// Sampling period, ns.
    pub ts_ns: u64,
    /// Periods asked for.
    pub cycles: u64,
    /// chained or pipelined.
    pub policy: String,
    /// The placement's spec.
    pub placement: String,
    /// lockstep or realtime.
    pub mode: String,
    /// The text of the robot parameter file (`robot.params_file`), if the scenario has one: the replay
    /// reads it from here, so that it needs nothing but the record.
    #[serde(default)]
    pub robot_toml: Option<String>,
}

/// What the recorded run reported, to check a replay against (floats as bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct Outcome {
    /// Peak tracking error per joint, counts (f64 bits).
    pub max_abs_error_counts: [u64; 3],
    /// Final joint angles, rad (f64 bits).
    pub final_joint_angles: [u64; 3],
    /// The D/A codes held at the end.
    pub final_dac_codes: [i32; 3],
    /// Periods the plant reached.
    pub periods: u64,
    /// The D/A board's watchdog trips.
    pub watchdog_trips: u64,
}

/// The end of a record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Trailer {
    /// Events written per source (plant, encoder, control, dac).
    pub events: [u64; SOURCES],
    /// Events lost to a full ring (non-zero: the record is incomplete).
    pub lost: u64,
    /// Bytes of encoded events (before compression).
    pub raw_bytes: u64,
    /// CRC-32 of the block bytes.
    pub crc32: u32,
    /// CRC-32 of the header's bytes: a header that is not the one the events were recorded with (another
    /// scenario) is refused.
    pub header_crc32: u32,
    /// What the recorded run reported.
    pub outcome: Outcome,
}

fn put_varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push((v as u8) | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn unzigzag(v: u64) -> i64 {
    ((v >> 1) as i64) ^ -((v & 1) as i64)
}

/// Reads a LEB128 varint from `bytes` at `*pos`; `None` when it runs off the end or past 64 bits.
fn get_varint(bytes: &[u8], pos: &mut usize) -> Option<u64> {
    let mut v: u64 = 0;
    for shift in (0..64).step_by(7) {
        let b = *bytes.get(*pos)?;
        *pos += 1;
        v |= u64::from(b & 0x7F).checked_shl(shift)?;
        if b & 0x80 == 0 {
            if shift == 63 && b > 1 {
                return None;
            }
            return Some(v);
        }
    }
    None
}

/// The state of one source's delta coding: what each field is predicted from.
#[derive(Debug, Clone, Copy, Default)]
struct Codec {
    ts_ns: u64,
    k: u64,
    sample_ns: u64,
    iv_start: u64,
    iv_end: u64,
    codes: [i32; 3],
    latch_sample: u64,
    plant_k: u64,
}

const STEP: u8 = 0;
const BEGIN: u8 = 1;
const LATCH: u8 = 2;
const END: u8 = 3;
const SAMPLE: u8 = 4;
/// Tag bit: every field of the event is as predicted (its varints are left out): a board's step of the next
/// period on its own sample, a one-period interval following the last, the next period's sample.
const PLAIN: u8 = 0x80;

impl Codec {
    fn new(ts_ns: u64) -> Codec {
        Codec {
            ts_ns,
            ..Codec::default()
        }
    }

    fn d(a: u64, b: u64) -> u64 {
        zigzag(a.wrapping_sub(b) as i64)
    }

    fn u(base: u64, z: u64) -> u64 {
        base.wrapping_add(unzigzag(z) as u64)
    }

    fn encode(&mut self, ev: &Ev, buf: &mut Vec<u8>) {
        match *ev {
            Ev::Step {
                k,
                ke,
                sample_ns,
                input_ns,
                out,
            } => {
                let o = match out {
                    Sent::Held => 0,
                    Sent::Sent => 1,
                    Sent::Full => 2,
                    Sent::Gone => 3,
                };
                let tag = STEP | o << 3 | u8::from(input_ns.is_some()) << 5;
                let predicted = self
                    .sample_ns
                    .wrapping_add(k.wrapping_sub(self.k).wrapping_mul(self.ts_ns));
                let v = [
                    Self::d(k, self.k.wrapping_add(1)),
                    Self::d(ke, k),
                    Self::d(sample_ns, predicted),
                    input_ns.map_or(0, |i| Self::d(i, sample_ns)),
                ];
                if v == [0; 4] {
                    buf.push(tag | PLAIN);
                } else {
                    buf.push(tag);
                    let n = if input_ns.is_some() { 4 } else { 3 };
                    for x in &v[..n] {
                        put_varint(buf, *x);
                    }
                }
                self.k = k;
                self.sample_ns = sample_ns;
            }
            Ev::Begin { start_ns, periods } => {
                let d = Self::d(start_ns, self.iv_end);
                if d == 0 && periods == 1 {
                    buf.push(BEGIN | PLAIN);
                } else {
                    buf.push(BEGIN);
                    put_varint(buf, d);
                    put_varint(buf, periods);
                }
                self.iv_start = start_ns;
                self.iv_end = start_ns.wrapping_add(periods.wrapping_mul(self.ts_ns));
            }
            Ev::Latch {
                at_ns,
                codes,
                sample_ns,
            } => {
                buf.push(LATCH | u8::from(sample_ns.is_some()) << 3);
                put_varint(buf, Self::d(at_ns, self.iv_start));
                for (c, p) in codes.iter().zip(&mut self.codes) {
                    put_varint(buf, zigzag(i64::from(*c) - i64::from(*p)));
                    *p = *c;
                }
                if let Some(s) = sample_ns {
                    put_varint(buf, Self::d(s, self.latch_sample.wrapping_add(self.ts_ns)));
                    self.latch_sample = s;
                }
            }
            Ev::End => buf.push(END),
            Ev::Sample { k, sent } => {
                let d = Self::d(k, self.plant_k.wrapping_add(1));
                if d == 0 {
                    buf.push(SAMPLE | u8::from(sent) << 3 | PLAIN);
                } else {
                    buf.push(SAMPLE | u8::from(sent) << 3);
                    put_varint(buf, d);
                }
                self.plant_k = k;
            }
        }
    }

    fn decode(&mut self, bytes: &[u8], pos: &mut usize) -> Option<Ev> {
        let full = *bytes.get(*pos)?;
        *pos += 1;
        let plain = full & PLAIN != 0;
        let tag = full & !PLAIN;
        let mut v = || {
            if plain {
                Some(0)
            } else {
                get_varint(bytes, pos)
            }
        };
        Some(match tag & 7 {
            STEP => {
                let out = match (tag >> 3) & 3 {
                    0 => Sent::Held,
                    1 => Sent::Sent,
                    2 => Sent::Full,
                    _ => Sent::Gone,
                };
                let k = Self::u(self.k.wrapping_add(1), v()?);
                let ke = Self::u(k, v()?);
                let predicted = self
                    .sample_ns
                    .wrapping_add(k.wrapping_sub(self.k).wrapping_mul(self.ts_ns));
                let sample_ns = Self::u(predicted, v()?);
                let input_ns = if tag >> 5 & 1 == 1 {
                    Some(Self::u(sample_ns, v()?))
                } else {
                    None
                };
                if tag >> 6 != 0 {
                    return None;
                }
                self.k = k;
                self.sample_ns = sample_ns;
                Ev::Step {
                    k,
                    ke,
                    sample_ns,
                    input_ns,
                    out,
                }
            }
            BEGIN if tag == BEGIN => {
                let start_ns = Self::u(self.iv_end, v()?);
                let periods = if plain { 1 } else { v()? };
                self.iv_start = start_ns;
                self.iv_end = start_ns.wrapping_add(periods.wrapping_mul(self.ts_ns));
                Ev::Begin { start_ns, periods }
            }
            LATCH if tag >> 4 == 0 && !plain => {
                let at_ns = Self::u(self.iv_start, v()?);
                let mut codes = [0; 3];
                for (c, p) in codes.iter_mut().zip(&mut self.codes) {
                    let n = i64::from(*p) + unzigzag(v()?);
                    *c = i32::try_from(n).ok()?;
                    *p = *c;
                }
                let sample_ns = if tag >> 3 & 1 == 1 {
                    let s = Self::u(self.latch_sample.wrapping_add(self.ts_ns), v()?);
                    self.latch_sample = s;
                    Some(s)
                } else {
                    None
                };
                Ev::Latch {
                    at_ns,
                    codes,
                    sample_ns,
                }
            }
            END if tag == END && !plain => Ev::End,
            SAMPLE if tag >> 4 == 0 => {
                let k = Self::u(self.plant_k.wrapping_add(1), v()?);
                self.plant_k = k;
                Ev::Sample {
                    k,
                    sent: tag >> 3 & 1 == 1,
                }
            }
            _ => return None,
        })
    }
}

/// The recorder: drains the taps into the file.
pub struct Recorder<W: Write> {
    gz: flate2::write::GzEncoder<W>,
    codecs: [Codec; SOURCES],
    buf: Vec<u8>,
    events: [u64; SOURCES],
    raw_bytes: u64,
    crc: crc32fast::Hasher,
    header_crc32: u32,
    error: Option<std::io::Error>,
}

impl<W: Write> Recorder<W> {
    /// Writes the header to `w` and starts the event stream.
    ///
    /// # Errors
    /// The write's I/O error.
    pub fn new(mut w: W, header: &Header) -> Result<Recorder<W>> {
        let json = serde_json::to_vec(header)?;
        let len = u32::try_from(json.len())
            .ok()
            .filter(|&l| l <= MAX_HEADER_BYTES)
            .with_context(|| {
                format!(
                    "record header of {} bytes: longer than {MAX_HEADER_BYTES}",
                    json.len()
                )
            })?;
        w.write_all(MAGIC)?;
        w.write_all(&FORMAT_VERSION.to_le_bytes())?;
        w.write_all(&len.to_le_bytes())?;
        w.write_all(&json)?;
        Ok(Recorder {
            gz: flate2::write::GzEncoder::new(w, flate2::Compression::default()),
            codecs: [Codec::new(header.ts_ns); SOURCES],
            buf: Vec::with_capacity(1 << 16),
            events: [0; SOURCES],
            raw_bytes: 0,
            crc: crc32fast::Hasher::new(),
            header_crc32: crc32fast::hash(&json),
            error: None,
        })
    }

    fn write_block(&mut self, src: u8, n: u64) {
        let mut head = Vec::with_capacity(24);
        head.push(src);
        put_varint(&mut head, n);
        put_varint(&mut head, self.buf.len() as u64);
        self.crc.update(&head);
        self.crc.update(&self.buf);
        self.raw_bytes += (head.len() + self.buf.len()) as u64;
        if self.error.is_none() {
            if let Err(e) = self
                .gz
                .write_all(&head)
                .and_then(|()| self.gz.write_all(&self.buf))
            {
                self.error = Some(e);
            }
        }
        self.buf.clear();
    }

    /// Drains what the rings hold now. Returns whether every tap is gone and its ring empty.
    pub fn drain_once(&mut self, drain: &mut Drain) -> bool {
        let mut all_done = true;
        for (i, rx) in drain.rx.iter_mut().enumerate() {
            let gone = rx.is_abandoned();
            let mut n = 0u64;
            while let Ok(ev) = rx.pop() {
                self.codecs[i].encode(&ev, &mut self.buf);
                n += 1;
                if self.buf.len() >= 1 << 15 {
                    self.events[i] += n;
                    self.write_block(i as u8, n);
                    n = 0;
                }
            }
            if n > 0 {
                self.events[i] += n;
                self.write_block(i as u8, n);
            }
            all_done &= gone;
        }
        all_done
    }

    /// Drains the rings every millisecond until every tap is gone (the run ended and its stages were
    /// dropped).
    pub fn drain_until_done(&mut self, drain: &mut Drain) {
        while !self.drain_once(drain) {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }

    /// Events lost so far to full rings.
    pub fn lost(drain: &Drain) -> u64 {
        drain.lost.load(Ordering::Relaxed)
    }

    /// Bytes of encoded events so far (before compression), and events per source.
    pub fn raw(&self) -> (u64, [u64; SOURCES]) {
        (self.raw_bytes, self.events)
    }

    /// Writes the trailer and ends the stream; returns the trailer and the writer.
    ///
    /// # Errors
    /// The first I/O error of the stream.
    pub fn finish(mut self, drain: &Drain, outcome: Outcome) -> Result<(Trailer, W)> {
        let trailer = Trailer {
            events: self.events,
            lost: Recorder::<W>::lost(drain),
            raw_bytes: self.raw_bytes,
            crc32: self.crc.clone().finalize(),
            header_crc32: self.header_crc32,
            outcome,
        };
        if let Some(e) = self.error.take() {
            return Err(e).context("writing the record");
        }
        let json = serde_json::to_vec(&trailer)?;
        let mut head = vec![TRAILER];
        put_varint(&mut head, json.len() as u64);
        self.gz.write_all(&head)?;
        self.gz.write_all(&json)?;
        let w = self.gz.finish().context("writing the record")?;
        Ok((trailer, w))
    }
}

/// A record file read back, source by source, with every size bounded.
pub struct Reader {
    /// Its header.
    pub header: Header,
    gz: flate2::read::GzDecoder<BufReader<std::fs::File>>,
    codecs: [Codec; SOURCES],
    queues: [VecDeque<Ev>; SOURCES],
    buffered: usize,
    events: [u64; SOURCES],
    crc: crc32fast::Hasher,
    trailer: Option<Trailer>,
    block: Vec<u8>,
    path: String,
    offset: u64,
    header_crc32: u32,
}

impl Reader {
    /// Opens a record and reads its header; refuses another format or deltaloop version.
    ///
    /// # Errors
    /// The file cannot be read, is not a record, or is of another format or version.
    pub fn open(path: &Path) -> Result<Reader> {
        let shown = path.display().to_string();
        // a regular file, checked before it is opened (a FIFO would block); the stream is bounded by
        // the header's and the blocks' own limits
        let file = crate::input::open_regular(path, "--replay", None)?;
        let mut r = BufReader::new(file);
        let mut fixed = [0u8; 16];
        r.read_exact(&mut fixed)
            .with_context(|| format!("--replay {shown}: shorter than a record's 16-byte start"))?;
        if &fixed[..8] != MAGIC {
            bail!("--replay {shown}: not a deltaloop record (its first bytes are not {MAGIC:?})");
        }
        let format = u32::from_le_bytes(fixed[8..12].try_into().expect("4 bytes"));
        if format != FORMAT_VERSION {
            bail!("--replay {shown}: record format {format}, this deltaloop reads format {FORMAT_VERSION}");
        }
        let len = u32::from_le_bytes(fixed[12..16].try_into().expect("4 bytes"));
        if len > MAX_HEADER_BYTES {
            bail!("--replay {shown}: header of {len} bytes at offset 12: longer than {MAX_HEADER_BYTES}");
        }
        let mut json = vec![0u8; len as usize];
        r.read_exact(&mut json)
            .with_context(|| format!("--replay {shown}: header of {len} bytes truncated"))?;
        let header: Header = serde_json::from_slice(&json)
            .with_context(|| format!("--replay {shown}: header at offset 16 is not valid"))?;
        let mine = env!("CARGO_PKG_VERSION");
        if header.deltaloop != mine {
            bail!(
                "--replay {shown}: recorded by deltaloop {}, this is deltaloop {mine}: a replay needs the same version",
                header.deltaloop
            );
        }
        Ok(Reader {
            codecs: [Codec::new(header.ts_ns); SOURCES],
            header,
            gz: flate2::read::GzDecoder::new(r),
            queues: Default::default(),
            buffered: 0,
            events: [0; SOURCES],
            crc: crc32fast::Hasher::new(),
            trailer: None,
            block: Vec::new(),
            path: shown,
            offset: 0,
            header_crc32: crc32fast::hash(&json),
        })
    }

    fn read_exact(&mut self, n: usize, what: &str) -> Result<()> {
        self.block.resize(n, 0);
        let (gz, block) = (&mut self.gz, &mut self.block);
        gz.read_exact(block).with_context(|| {
            format!(
                "--replay {}: truncated or corrupt: {what} at byte {} of the event stream",
                self.path, self.offset
            )
        })?;
        self.offset += n as u64;
        Ok(())
    }

    fn varint(&mut self, what: &str) -> Result<u64> {
        let mut v = 0u64;
        let mut bytes = Vec::new();
        for shift in (0..64).step_by(7) {
            self.read_exact(1, what)?;
            let b = self.block[0];
            bytes.push(b);
            v |= u64::from(b & 0x7F) << shift;
            if b & 0x80 == 0 {
                self.crc.update(&bytes);
                return Ok(v);
            }
        }
        bail!(
            "--replay {}: corrupt: {what} at byte {} is not a varint",
            self.path,
            self.offset
        )
    }

    /// Reads the next block into its source's queue. Returns false at the trailer.
    fn read_block(&mut self) -> Result<bool> {
        if self.trailer.is_some() {
            return Ok(false);
        }
        self.read_exact(1, "a block's source")?;
        let src = self.block[0];
        if src == TRAILER {
            let len = get_bounded(
                self.varint_nocrc("the trailer's length")?,
                "the trailer",
                self,
            )?;
            self.read_exact(len, "the trailer")?;
            let t: Trailer = serde_json::from_slice(&self.block).with_context(|| {
                format!("--replay {}: corrupt: the trailer is not valid", self.path)
            })?;
            self.trailer = Some(t);
            return Ok(false);
        }
        let s = usize::from(src);
        if s >= SOURCES {
            bail!(
                "--replay {}: corrupt: block source {src} at byte {} (sources are 0..{SOURCES})",
                self.path,
                self.offset - 1
            );
        }
        self.crc.update(&[src]);
        let n = self.varint("a block's event count")?;
        let len = self.varint("a block's length")?;
        let len = get_bounded(len, "a block", self)?;
        if n > len as u64 {
            bail!(
                "--replay {}: corrupt: {n} events in a block of {len} bytes at byte {}",
                self.path,
                self.offset
            );
        }
        self.read_exact(len, "a block")?;
        self.crc.update(&self.block);
        let mut pos = 0;
        for _ in 0..n {
            let ev = self.codecs[s]
                .decode(&self.block, &mut pos)
                .with_context(|| {
                    format!(
                    "--replay {}: corrupt: an event of source {s} in the block ending at byte {}",
                    self.path, self.offset
                )
                })?;
            self.queues[s].push_back(ev);
        }
        if pos != len {
            bail!(
                "--replay {}: corrupt: block ending at byte {} has {} bytes after its {n} events",
                self.path,
                self.offset,
                len - pos
            );
        }
        self.events[s] += n;
        self.buffered += n as usize;
        if self.buffered > MAX_BUFFERED_EVENTS {
            bail!(
                "--replay {}: more than {MAX_BUFFERED_EVENTS} events decoded ahead of the replay: the sources are too far apart",
                self.path
            );
        }
        Ok(true)
    }

    fn varint_nocrc(&mut self, what: &str) -> Result<u64> {
        let crc = self.crc.clone();
        let v = self.varint(what);
        self.crc = crc;
        v
    }

    /// The next event of source `src` (a [`crate::runtime::NodeId::index`]); `None` at its end.
    ///
    /// # Errors
    /// The file is truncated or corrupt (where, and the bound broken).
    pub fn next(&mut self, src: usize) -> Result<Option<Ev>> {
        loop {
            if let Some(ev) = self.queues[src].pop_front() {
                self.buffered -= 1;
                return Ok(Some(ev));
            }
            if !self.read_block()? {
                return Ok(None);
            }
        }
    }

    /// Reads the whole record and checks its trailer: event counts, checksum, nothing lost, nothing after
    /// it. Returns the trailer.
    ///
    /// # Errors
    /// Truncated, corrupt, or incomplete (events lost in the recorded run: the count).
    pub fn validate(mut self) -> Result<Trailer> {
        while self.read_block()? {
            for q in &mut self.queues {
                q.clear();
            }
            self.buffered = 0;
        }
        let t = self
            .trailer
            .clone()
            .with_context(|| format!("--replay {}: truncated: no trailer", self.path))?;
        let mut rest = [0u8; 1];
        match self.gz.read(&mut rest) {
            Ok(0) => {}
            Ok(_) => bail!(
                "--replay {}: corrupt: bytes after the trailer (byte {})",
                self.path,
                self.offset
            ),
            Err(e) => bail!("--replay {}: corrupt after the trailer: {e}", self.path),
        }
        if t.events != self.events {
            bail!(
                "--replay {}: corrupt: the trailer counts {:?} events per source, the stream holds {:?}",
                self.path,
                t.events,
                self.events
            );
        }
        let crc = self.crc.finalize();
        if t.crc32 != crc {
            bail!(
                "--replay {}: corrupt: checksum {crc:08x} of the events, the trailer says {:08x}",
                self.path,
                t.crc32
            );
        }
        if t.header_crc32 != self.header_crc32 {
            bail!(
                "--replay {}: the header (scenario and flags) is not the one these events were recorded with: its checksum is {:08x}, the trailer says {:08x}",
                self.path,
                self.header_crc32,
                t.header_crc32
            );
        }
        if t.lost > 0 {
            bail!(
                "--replay {}: incomplete record: {} events were lost to a full ring in the recorded run; it cannot be replayed",
                self.path,
                t.lost
            );
        }
        Ok(t)
    }
}

fn get_bounded(len: u64, what: &str, r: &Reader) -> Result<usize> {
    if len > MAX_BLOCK_BYTES {
        bail!(
            "--replay {}: corrupt: {what} of {len} bytes at byte {}: longer than {MAX_BLOCK_BYTES}",
            r.path,
            r.offset
        );
    }
    Ok(len as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The plant's record is all its trajectory depends on: a real-time plant stage integrating ahead
    /// (two values in one interval, the second redoing the rest; a value kept pending for the next one; a
    /// gap of skipped periods; the drive watchdog's zero inside it), replayed from its events alone through
    /// the sim's schedule, stands where the stage stands, bit for bit.
    #[test]
    fn the_plants_record_replays_through_the_sims_schedule_bit_for_bit() {
        use crate::runtime::stage::plant::PlantStage;
        use crate::runtime::time::clock::Clock;
        use crate::runtime::time::timing::Timing;
        use crate::runtime::{Mode, Overrun, Policy};
        use deltaloop_channels::{link, LinkKind};
        use deltaloop_nodes::messages::{CountsSample, DacCodes};
        use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant, Interval, Latch};
        use deltaloop_sim::drive_watchdog::DriveWatchdog;

        const TS: u64 = 200_000;
        let plant =
            || DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 4).unwrap();
        let t = Timing {
            mode: Mode::Realtime,
            policy: Policy::Chained,
            ts_ns: TS,
            clock: Clock::start(),
            // far in the future: the latch instants are the test's, not the clock's
            t0_ns: 1_000_000_000,
            overrun: Overrun::Skip,
            wait: crate::runtime::time::wait::Wait::Spin,
        };
        let (mut dac_tx, rx) = link::<DacCodes>(LinkKind::Rtrb, 64, "dac->plant");
        let (tx, _enc_rx) = link::<CountsSample>(LinkKind::Rtrb, 64, "plant->encoder");
        let mut stage = PlantStage::new(plant(), rx, tx, 0)
            .with_drive_watchdog(DriveWatchdog::new(3 * TS / 2).unwrap());
        let (taps, mut drain) = taps(false);
        let [tap, ..] = taps;
        stage.rec = Some(tap);
        let mut send = |codes: [i32; 3], sample_ns: u64, at_ns: u64| {
            let c = DacCodes {
                codes,
                watchdog_zero: false,
            };
            dac_tx.send_payload(c, sample_ns, t.t0_ns + at_ns).unwrap();
        };
        stage.period(0, &t, t.clock.now_ns()).unwrap();
        send([-400, 300, 100], 0, 1_500);
        stage.poll(&t, t.clock.now_ns());
        send([-200, 100, 50], 0, 90_001);
        send([300, -300, 0], TS, TS + 2_000);
        stage.poll(&t, t.clock.now_ns());
        stage.period(1, &t, t.clock.now_ns()).unwrap();
        stage.period(2, &t, t.clock.now_ns()).unwrap();
        // periods 3 and 4 skipped: [t_3, t_5] integrated as one gap (the drive tripped at 2.51 Ts, before it)
        stage.period(5, &t, t.clock.now_ns()).unwrap();
        send([100, 200, -300], 5 * TS, 5 * TS + 150_000);
        stage.poll(&t, t.clock.now_ns());
        assert!(
            stage.drive_watchdog.unwrap().trips() >= 1,
            "the drive tripped"
        );
        // the replay, from the events alone
        let mut p = plant();
        let (mut open, mut latches) = (None, Vec::new());
        let (mut zeros, mut n) = (0, 0);
        while let Ok(ev) = drain.rx[0].pop() {
            n += 1;
            match ev {
                Ev::Begin { start_ns, periods } => {
                    open = Some(Interval {
                        start_ns,
                        periods,
                        period_ns: TS,
                    })
                }
                Ev::Latch {
                    at_ns,
                    codes,
                    sample_ns,
                } => {
                    zeros += u32::from(sample_ns.is_none());
                    latches.push(Latch { at_ns, codes });
                }
                Ev::End => {
                    p.advance_with_latches(open.take().unwrap(), &latches);
                    latches.clear();
                }
                Ev::Sample { .. } | Ev::Step { .. } => {}
            }
        }
        // the interval integrated ahead after the last sample, with the value that came in it
        assert_eq!(latches.len(), 1);
        p.advance_with_latches(open.take().unwrap(), &latches);
        assert!(zeros >= 1, "the drive's zero was recorded");
        assert!(n > 12);
        let bits = |p: &DeltaPlant| {
            let mut v = p.state_bits().to_vec();
            v.extend(p.command_volts().map(f64::to_bits));
            v
        };
        assert_eq!(bits(&p), bits(&stage.plant));
        assert_ne!(bits(&p), bits(&plant()), "it moved");
    }

    #[test]
    fn events_round_trip_through_the_delta_coding() {
        let evs = [
            Ev::Begin {
                start_ns: 0,
                periods: 1,
            },
            Ev::Latch {
                at_ns: 12_345,
                codes: [-2048, 2047, 0],
                sample_ns: Some(0),
            },
            Ev::Latch {
                at_ns: 40_000,
                codes: [0; 3],
                sample_ns: None,
            },
            Ev::End,
            Ev::Sample { k: 1, sent: true },
            Ev::Step {
                k: 7,
                ke: 9,
                sample_ns: 3 * 50_000,
                input_ns: Some(2 * 50_000),
                out: Sent::Full,
            },
            // as predicted: one byte
            Ev::Step {
                k: 8,
                ke: 8,
                sample_ns: 4 * 50_000,
                input_ns: Some(4 * 50_000),
                out: Sent::Sent,
            },
            Ev::Begin {
                start_ns: 50_000,
                periods: 1,
            },
            Ev::Begin {
                start_ns: 100_000,
                periods: 3,
            },
            Ev::Sample { k: 2, sent: false },
            Ev::Step {
                k: u64::MAX,
                ke: 0,
                sample_ns: u64::MAX,
                input_ns: None,
                out: Sent::Gone,
            },
        ];
        let mut enc = Codec::new(50_000);
        let mut buf = Vec::new();
        for e in &evs {
            enc.encode(e, &mut buf);
        }
        let mut dec = Codec::new(50_000);
        let mut pos = 0;
        for e in &evs {
            assert_eq!(dec.decode(&buf, &mut pos).as_ref(), Some(e));
        }
        assert_eq!(pos, buf.len());
        assert_eq!(dec.decode(&buf, &mut pos), None, "nothing after the end");
        // a step, an interval and a sample as predicted take a byte each
        let mut c = Codec::new(50_000);
        let mut b = Vec::new();
        for e in [
            Ev::Begin {
                start_ns: 0,
                periods: 1,
            },
            Ev::Sample { k: 1, sent: true },
            Ev::Step {
                k: 1,
                ke: 1,
                sample_ns: 50_000,
                input_ns: Some(50_000),
                out: Sent::Sent,
            },
        ] {
            c.encode(&e, &mut b);
        }
        assert_eq!(b.len(), 3);
    }

    #[test]
    fn zigzag_and_varints_cover_the_extremes() {
        for v in [0i64, 1, -1, i64::MAX, i64::MIN] {
            assert_eq!(unzigzag(zigzag(v)), v);
            let mut b = Vec::new();
            put_varint(&mut b, zigzag(v));
            let mut pos = 0;
            assert_eq!(get_varint(&b, &mut pos), Some(zigzag(v)));
        }
        // 11 continuation bytes: past 64 bits, refused
        let mut pos = 0;
        assert_eq!(get_varint(&[0xFF; 11], &mut pos), None);
    }
}
