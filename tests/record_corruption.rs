//! A record whose checksums are sound but whose events are not (a recorder's bug, a file put together by
//! hand) is refused with an error that says where, or replayed as the record it now is; it never panics.
//!
//! The mutations know the format (`src/runtime/capture/record.rs`): the gzip member is opened, one block's bytes,
//! event count or place in the stream is changed, the CRC-32 and the trailer's counts are computed again
//! and the member is written back, so that what is tested is the reader's checks past the checksum
//! (`tests/record_replay.rs` has the checksum, truncation, version and header cases).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use proptest::prelude::*;

use deltaloop::cli::replay::replay_file;
use deltaloop::cli::run::{execute, RunArgs};
use deltaloop::runtime::capture::record::MAGIC;
use deltaloop::runtime::{Mode, Policy};

/// The trailer's marker in the place of a block's source.
const TRAILER: u8 = 0xFF;

/// One block of the event stream: `[source u8][events varint][bytes varint][bytes]`.
#[derive(Debug, Clone)]
struct Block {
    source: u8,
    events: u64,
    bytes: Vec<u8>,
}

/// A record taken apart: everything before the gzip member, the blocks, the trailer.
#[derive(Debug, Clone)]
struct Parts {
    head: Vec<u8>,
    blocks: Vec<Block>,
    trailer: serde_json::Value,
}

fn varint(b: &[u8], pos: &mut usize) -> u64 {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let x = b[*pos];
        *pos += 1;
        v |= u64::from(x & 0x7F) << shift;
        if x & 0x80 == 0 {
            return v;
        }
    }
    panic!("not a varint at {pos}");
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn take_apart(file: &[u8]) -> Parts {
    assert_eq!(&file[..8], MAGIC);
    let header_len = u32::from_le_bytes(file[12..16].try_into().unwrap()) as usize;
    let head = file[..16 + header_len].to_vec();
    let mut raw = Vec::new();
    flate2::read::GzDecoder::new(&file[16 + header_len..])
        .read_to_end(&mut raw)
        .unwrap();
    let mut blocks = Vec::new();
    let mut pos = 0;
    loop {
        let source = raw[pos];
        pos += 1;
        if source == TRAILER {
            let len = varint(&raw, &mut pos) as usize;
            let trailer = serde_json::from_slice(&raw[pos..pos + len]).unwrap();
            return Parts {
                head,
                blocks,
                trailer,
            };
        }
        let events = varint(&raw, &mut pos);
        let len = varint(&raw, &mut pos) as usize;
        blocks.push(Block {
            source,
            events,
            bytes: raw[pos..pos + len].to_vec(),
        });
        pos += len;
    }
}

/// The record again, with the checksum, the event counts and the raw size its blocks now give.
fn put_together(p: &Parts) -> Vec<u8> {
    let mut raw = Vec::new();
    let mut crc = crc32fast::Hasher::new();
    let mut events = [0u64; 4];
    let mut raw_bytes = 0u64;
    for b in &p.blocks {
        let mut chunk = vec![b.source];
        put_varint(&mut chunk, b.events);
        put_varint(&mut chunk, b.bytes.len() as u64);
        chunk.extend_from_slice(&b.bytes);
        crc.update(&chunk);
        raw.extend_from_slice(&chunk);
        events[usize::from(b.source)] += b.events;
        raw_bytes += b.bytes.len() as u64;
    }
    let mut t = p.trailer.clone();
    t["crc32"] = crc.finalize().into();
    t["events"] = serde_json::json!(events);
    t["raw_bytes"] = raw_bytes.into();
    let tj = serde_json::to_vec(&t).unwrap();
    raw.push(TRAILER);
    put_varint(&mut raw, tj.len() as u64);
    raw.extend_from_slice(&tj);
    let mut gz = flate2::write::GzEncoder::new(p.head.clone(), flate2::Compression::fast());
    gz.write_all(&raw).unwrap();
    gz.finish().unwrap()
}

/// One change to the event stream; indices are taken modulo what they index.
#[derive(Debug, Clone)]
enum Mutation {
    FlipBit {
        block: usize,
        at: usize,
        bit: u8,
    },
    SetByte {
        block: usize,
        at: usize,
        value: u8,
    },
    InsertByte {
        block: usize,
        at: usize,
        value: u8,
    },
    DeleteByte {
        block: usize,
        at: usize,
    },
    /// The block claims `delta` more (or fewer) events than its bytes hold.
    Count {
        block: usize,
        delta: i8,
    },
    Swap {
        a: usize,
        b: usize,
    },
    Drop {
        block: usize,
    },
    Repeat {
        block: usize,
    },
}

impl Mutation {
    /// Applies the change; true when it leaves a block claiming other than the events its bytes hold.
    fn apply(&self, p: &mut Parts) -> bool {
        let n = p.blocks.len();
        fn bytes_of(p: &mut Parts, block: usize) -> &mut Vec<u8> {
            let n = p.blocks.len();
            &mut p.blocks[block % n].bytes
        }
        match *self {
            Mutation::FlipBit { block, at, bit } => {
                let b = bytes_of(p, block);
                let i = at % b.len();
                b[i] ^= 1 << (bit % 8);
            }
            Mutation::SetByte { block, at, value } => {
                let b = bytes_of(p, block);
                let i = at % b.len();
                b[i] = value;
            }
            Mutation::InsertByte { block, at, value } => {
                let b = bytes_of(p, block);
                let i = at % (b.len() + 1);
                b.insert(i, value);
            }
            Mutation::DeleteByte { block, at } => {
                let b = bytes_of(p, block);
                let i = at % b.len();
                b.remove(i);
            }
            Mutation::Count { block, delta } => {
                let e = &mut p.blocks[block % n].events;
                let before = *e;
                *e = e.saturating_add_signed(i64::from(delta));
                return *e != before;
            }
            Mutation::Swap { a, b } => p.blocks.swap(a % n, b % n),
            Mutation::Drop { block } => {
                p.blocks.remove(block % n);
            }
            Mutation::Repeat { block } => {
                let b = p.blocks[block % n].clone();
                p.blocks.insert(block % n, b);
            }
        }
        false
    }
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let ix = 0usize..10_000;
    prop_oneof![
        (ix.clone(), ix.clone(), any::<u8>()).prop_map(|(block, at, bit)| Mutation::FlipBit {
            block,
            at,
            bit
        }),
        (
            ix.clone(),
            ix.clone(),
            prop_oneof![Just(0u8), Just(0x7F), Just(0x80), Just(0xFF)]
        )
            .prop_map(|(block, at, value)| Mutation::SetByte { block, at, value }),
        (ix.clone(), ix.clone(), any::<u8>()).prop_map(|(block, at, value)| Mutation::InsertByte {
            block,
            at,
            value
        }),
        (ix.clone(), ix.clone()).prop_map(|(block, at)| Mutation::DeleteByte { block, at }),
        (
            ix.clone(),
            prop_oneof![Just(-1i8), Just(1), Just(7), Just(-7)]
        )
            .prop_map(|(block, delta)| Mutation::Count { block, delta }),
        (ix.clone(), ix.clone()).prop_map(|(a, b)| Mutation::Swap { a, b }),
        ix.clone().prop_map(|block| Mutation::Drop { block }),
        ix.prop_map(|block| Mutation::Repeat { block }),
    ]
}

/// A short real-time record, pipelined across two workers (latches inside intervals, every event kind
/// of a clean run), taken apart once for every case.
fn seed() -> &'static (PathBuf, Parts) {
    static SEED: std::sync::OnceLock<(PathBuf, Parts)> = std::sync::OnceLock::new();
    SEED.get_or_init(|| {
        // under cargo's scratch folder for integration tests (target/tmp), not /tmp: the record is shared by
        // every case through the static, so no test is the last to use it and could remove it
        let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("record-corruption-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let rec = d.join("seed.rec");
        let a = RunArgs {
            mode: Some(Mode::Realtime),
            policy: Some(Policy::Pipelined),
            placement: Some("io-control".into()),
            cycles: Some(300),
            ts: Some(100e-6),
            record: Some(rec.clone()),
            ..RunArgs::default()
        };
        execute(&a).expect("the recorded run");
        let parts = take_apart(&std::fs::read(&rec).unwrap());
        (d, parts)
    })
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// The tool itself: a record taken apart and put together again unchanged replays as the run it recorded.
#[test]
fn a_record_taken_apart_and_put_together_replays_as_recorded() {
    let (d, parts) = seed();
    assert!(parts.blocks.len() >= 4, "{} blocks", parts.blocks.len());
    let p = write(d, "same.rec", &put_together(parts));
    let r = replay_file(&p, false).expect("the record put together again");
    assert!(r.report.matches_record);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    /// Any of the mutations, checksums made good: an error naming the record or the divergence, or a
    /// replay; never a panic. A block whose event count disagrees with its bytes is always refused.
    #[test]
    fn a_corrupt_event_stream_with_sound_checksums_is_refused_not_panicked(m in mutation()) {
        let (d, parts) = seed();
        let mut p = parts.clone();
        let miscounted = m.apply(&mut p);
        let path = write(d, "case.rec", &put_together(&p));
        let result = std::panic::catch_unwind(|| replay_file(&path, false));
        let Ok(result) = result else {
            return Err(TestCaseError::fail(format!("{m:?}: the replay panicked")));
        };
        match result {
            Ok(_) => prop_assert!(
                !miscounted,
                "{m:?}: a block claiming other than its events was replayed"
            ),
            Err(e) => {
                let e = format!("{e:#}");
                prop_assert!(
                    e.contains("--replay") || e.contains("replay"),
                    "{m:?}: the error names neither the record nor the replay: {e}"
                );
            }
        }
    }
}
