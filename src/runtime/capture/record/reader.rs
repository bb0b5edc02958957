//! A record read back, source by source, with every size bounded.

use std::collections::VecDeque;
use std::io::{BufReader, Read};
use std::path::Path;

use super::codec::Codec;
use super::error::{bail, Context as _, RecordError, Result};
use super::format::{
    Header, Trailer, FORMAT_VERSION, MAGIC, MAX_BLOCK_BYTES, MAX_BUFFERED_EVENTS, MAX_HEADER_BYTES,
    TRAILER,
};
use crate::runtime::stage::tap::{Ev, SOURCES};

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
