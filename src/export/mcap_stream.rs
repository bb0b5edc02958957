//! The MCAP trace streamed while the loop runs (`soak --trace FILE.mcap`, `run --trace FILE.mcap`): the
//! control stage pushes each row into a preallocated ring (its tap, `runtime::stage::tap::ring`: no
//! allocation, lock or system call; in real time a full ring loses the row and counts it), and a writer
//! thread off the real-time ones drains the ring into the file through [`TraceWriter`] (the channels and
//! schemas of the trace written whole). With the stages' taps (as `--record` drains them, and a frame's
//! hop besides: `tap::timed_taps`) it adds what they decided and measured each period: `/board/NODE/step`
//! (encoder, control, dac: the sample each worked on, its input's, what became of its output, the step's
//! compute time and its input's hop; `/board/plant/step`: the plant's compute time), `/link/FROM_TO/frame`
//! (each frame a receiver recorded, with its hop) and `/plant/latch` (each D/A value latched, its latency
//! from its sample). The times are the very values the report's histograms recorded, carried in the
//! events: nothing is measured twice.
//! The file is bounded: once the next message would take it past `max_bytes` (with room kept for the
//! summary), rows and events are counted and no longer written. Memory stays flat: a chunk at a time is
//! buffered, and each chunk leaves a small index in the summary.

use std::cell::Cell;
use std::io::Write;
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use serde::Serialize;
use serde_json::Value;

use super::mcap::{
    frame_schema, latch_schema, options, plant_step_schema, step_schema, BoardStep, FrameHop,
    LatchSample, McapWriteError, PlantStep, Scale, TraceWriter, FRAME_SCHEMA, LATCH_SCHEMA,
    PLANT_STEP_SCHEMA, STEP_SCHEMA,
};
use crate::runtime::account::trace::TraceRow;
use crate::runtime::stage::tap::{Drain, Ev, Sent, SOURCES};

/// Rows the ring between the control stage and the writer holds (about 3.3 s of a 50 us loop; 5.8 MB).
pub const RING_ROWS: usize = 1 << 16;
/// The chunk the file is written in, bytes: buffered in memory until full, then written.
pub const CHUNK_BYTES: u64 = 1 << 20;
/// The smallest size bound of a streamed trace, MB (`--trace-max-mb`): its header, summary and a chunk.
pub const MIN_MAX_MB: u64 = 2;
/// The largest size bound of a streamed trace, MB (`--trace-max-mb`): 16 GiB.
pub const MAX_MAX_MB: u64 = 16_384;
/// The size bound of a streamed trace unless `--trace-max-mb` says otherwise, MB.
pub const DEFAULT_MAX_MB: u64 = 1_024;

/// The links' topics (`/link/TOPIC/frame`) in data-flow order: link `i` runs from source `i` to source
/// `(i + 1) % 4`.
const LINK_TOPICS: [&str; SOURCES] = [
    "plant_encoder",
    "encoder_control",
    "control_dac",
    "dac_plant",
];

/// Bytes of an MCAP message record besides its data (opcode, length, channel, sequence, two times),
/// plus its entry in the chunk's message index.
const MESSAGE_OVERHEAD: u64 = 31 + 16;

/// What a streamed trace wrote and what it could not (the soak's report and JSON, `trace`).
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct Streamed {
    /// The file.
    pub path: String,
    /// The file's size, bytes.
    pub bytes: u64,
    /// Its bound, bytes (`--trace-max-mb` MB of 10^6 bytes).
    pub max_bytes: u64,
    /// Rows written (a message on each of `/joint1` .. `/joint3`).
    pub rows_written: u64,
    /// Messages in the file (rows times three, and the summaries and events at the end).
    pub messages: u64,
    /// Rows the ring between the control stage and the writer had no room for: lost, counted.
    pub rows_lost_ring_full: u64,
    /// Whether a ring (the rows', or a stage's) overflowed at least once.
    pub ring_overflowed: bool,
    /// Rows that came after the file reached its bound: not written.
    pub rows_past_size_bound: u64,
    /// Steps written (`/board/NODE/step`, the plant's included; 0 without the stages' taps).
    pub steps_written: u64,
    /// Frames' hops written (`/link/FROM_TO/frame`).
    pub hops_written: u64,
    /// Latches written (`/plant/latch`).
    pub latches_written: u64,
    /// The stages' decisions their rings had no room for: lost, counted.
    pub events_lost_ring_full: u64,
    /// Steps, hops and latches that came after the file reached its bound: not written.
    pub events_past_size_bound: u64,
}

/// Counts the bytes written through it into a cell the writer's owner reads.
struct Counting<W: Write> {
    w: W,
    n: Rc<Cell<u64>>,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.w.write(buf)?;
        self.n.set(self.n.get() + n as u64);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }
}

type Sink<W> = ::mcap::write::NoSeek<Counting<W>>;

/// The writer's end of a streamed trace: drains the rows' ring into the file.
pub struct StreamWriter<W: Write> {
    tw: Option<TraceWriter<Sink<W>>>,
    rx: crate::runtime::stage::tap::TapRx<TraceRow>,
    lost: Arc<AtomicU64>,
    drain: Option<Drain>,
    /// The channels of the steps (plant, encoder, control, dac: by source), of the frames each source
    /// received (the link into it), and of the latches.
    steps: [u16; SOURCES],
    hops: [u16; SOURCES],
    latch: u16,
    ts_ns: u64,
    steps_written: u64,
    hops_written: u64,
    latches: u64,
    events_past: u64,
    written: Rc<Cell<u64>>,
    /// Bytes of the file so far, estimated from the messages written (the chunk being filled included).
    estimate: u64,
    /// Bytes kept for what comes after the last row: the summaries, the events, the summary section.
    reserve: u64,
    max_bytes: u64,
    rows: u64,
    past_bound: u64,
    error: Option<McapWriteError>,
}

impl<W: Write> StreamWriter<W> {
    /// Starts the file on `w` (the header, the schemas, the joint channels; with `drain`, the stages'
    /// rings, the board steps' and latches' channels), to hold at most `max_bytes`, draining `rx` (the
    /// control stage's ring of rows; `lost` counts what it had no room for). `ts_ns`: the sampling
    /// period.
    ///
    /// # Errors
    /// The writer's ([`McapWriteError`]).
    pub fn new(
        w: W,
        scale: Scale,
        max_bytes: u64,
        ts_ns: u64,
        rx: crate::runtime::stage::tap::TapRx<TraceRow>,
        lost: Arc<AtomicU64>,
        drain: Option<Drain>,
    ) -> Result<Self, McapWriteError> {
        let written = Rc::new(Cell::new(0));
        let sink = ::mcap::write::NoSeek::new(Counting {
            w,
            n: written.clone(),
        });
        let opts = options(false).chunk_size(Some(CHUNK_BYTES));
        let mut tw = TraceWriter::new(sink, scale, opts)?;
        let (mut steps, mut hops, mut latch) = ([0u16; SOURCES], [0u16; SOURCES], 0);
        if drain.is_some() {
            steps[0] = tw.channel("/board/plant/step", PLANT_STEP_SCHEMA, &plant_step_schema())?;
            for (i, name) in ["encoder", "control", "dac"].iter().enumerate() {
                steps[i + 1] =
                    tw.channel(&format!("/board/{name}/step"), STEP_SCHEMA, &step_schema())?;
            }
            // the links in data-flow order; source `s` receives the link into it, `(s + 3) % 4`
            for (i, link) in LINK_TOPICS.iter().enumerate() {
                hops[(i + 1) % SOURCES] = tw.channel(
                    &format!("/link/{link}/frame"),
                    FRAME_SCHEMA,
                    &frame_schema(),
                )?;
            }
            latch = tw.channel("/plant/latch", LATCH_SCHEMA, &latch_schema())?;
        }
        // the summary: a chunk index a chunk (about 100 bytes and 10 a channel), the schemas, channels,
        // statistics, summaries and events (a few kB); and a chunk's own records
        let reserve = 64 * 1024 + (max_bytes / CHUNK_BYTES + 1) * 256;
        Ok(StreamWriter {
            tw: Some(tw),
            rx,
            lost,
            drain,
            steps,
            hops,
            latch,
            ts_ns: ts_ns.max(1),
            steps_written: 0,
            hops_written: 0,
            latches: 0,
            events_past: 0,
            estimate: 4096,
            written,
            reserve,
            max_bytes,
            rows: 0,
            past_bound: 0,
            error: None,
        })
    }

    /// Whether the file has room for one more message (and no error stopped it).
    fn room(&self) -> bool {
        self.error.is_none() && self.estimate.saturating_add(self.reserve) < self.max_bytes
    }

    fn row(&mut self, r: &TraceRow) {
        if !self.room() {
            self.past_bound += 1;
            return;
        }
        let Some(tw) = self.tw.as_mut() else { return };
        match tw.row(r) {
            Ok(bytes) => {
                self.estimate += bytes as u64 + 3 * MESSAGE_OVERHEAD;
                self.rows += 1;
            }
            Err(e) => self.error = Some(e),
        }
    }

    /// One stage's decision (`source`: its index in data-flow order): a step, a frame's hop or a latch;
    /// the plant's other events (its intervals) are the record's, not the trace's.
    fn event(&mut self, source: usize, ev: Ev) {
        let ts = self.ts_ns;
        let traced = match ev {
            Ev::Step { .. } => source > 0,
            Ev::Sample { .. } | Ev::Hop { .. } | Ev::Latch { .. } => true,
            Ev::Begin { .. } | Ev::End => false,
        };
        if !traced {
            return;
        }
        if !self.room() {
            self.events_past += 1;
            return;
        }
        let written = match ev {
            Ev::Step {
                k,
                ke,
                sample_ns,
                input_ns,
                out,
                step_ns,
                hop_ns,
            } => {
                let msg = BoardStep {
                    period: k,
                    data_period: ke,
                    sample_period: sample_ns / ts,
                    input_period: input_ns.map(|i| i / ts),
                    output: match out {
                        Sent::Held => "held",
                        Sent::Sent => "sent",
                        Sent::Full => "full",
                        Sent::Gone => "gone",
                    },
                    step_ns,
                    hop_ns,
                };
                self.steps_written += 1;
                self.tw
                    .as_mut()
                    .map(|tw| tw.message(self.steps[source], sample_ns, &msg))
            }
            Ev::Sample { k, sent, step_ns } => {
                let msg = PlantStep {
                    period: k,
                    step_ns,
                    sent,
                };
                self.steps_written += 1;
                let log_ns = k.saturating_mul(ts);
                self.tw
                    .as_mut()
                    .map(|tw| tw.message(self.steps[0], log_ns, &msg))
            }
            Ev::Hop {
                seq,
                sample_ns,
                hop_ns,
            } => {
                let msg = FrameHop {
                    seq,
                    sample_period: sample_ns / ts,
                    hop_ns,
                };
                self.hops_written += 1;
                self.tw
                    .as_mut()
                    .map(|tw| tw.message(self.hops[source], sample_ns, &msg))
            }
            Ev::Latch {
                at_ns,
                codes,
                sample_ns,
            } => {
                let msg = LatchSample {
                    sample_period: sample_ns.map(|s| s / ts),
                    at_s: at_ns as f64 * 1e-9,
                    latency_ns: sample_ns.map(|s| at_ns.saturating_sub(s)),
                    codes,
                    watchdog_zero: sample_ns.is_none(),
                };
                self.latches += 1;
                self.tw
                    .as_mut()
                    .map(|tw| tw.message(self.latch, sample_ns.unwrap_or(at_ns), &msg))
            }
            _ => return,
        };
        match written {
            Some(Ok(bytes)) => self.estimate += bytes as u64 + MESSAGE_OVERHEAD,
            Some(Err(e)) => self.error = Some(e),
            None => {}
        }
    }

    /// Writes what the ring holds now. Returns whether the control stage is gone (the run ended) and the
    /// ring empty.
    pub fn drain_once(&mut self) -> bool {
        let gone = self.rx.is_abandoned();
        while let Ok(r) = self.rx.pop() {
            self.row(&r);
        }
        let mut done = gone && self.rx.is_empty();
        if let Some(mut d) = self.drain.take() {
            for (i, rx) in d.rx.iter_mut().enumerate() {
                let gone = rx.is_abandoned();
                while let Ok(ev) = rx.pop() {
                    self.event(i, ev);
                }
                done &= gone && rx.is_empty();
            }
            self.drain = Some(d);
        }
        done
    }

    /// Drains the ring every millisecond until the control stage is gone and its ring empty.
    pub fn drain_until_done(&mut self) {
        while !self.drain_once() {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }

    /// Writes the run's summaries and events (`report`: the run's JSON report) and ends the file. Returns
    /// what was written (`path`: the file's name, for it).
    ///
    /// # Errors
    /// The first error of the writer.
    pub fn finish(mut self, report: &Value, path: &str) -> Result<Streamed, McapWriteError> {
        self.drain_once();
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let tw = self.tw.take().expect("finished once");
        let mut sink = tw.finish(report, self.ts_ns, self.rows)?;
        sink.flush().map_err(::mcap::McapError::from)?;
        let lost = self.lost.load(Ordering::Relaxed);
        let events_lost = self
            .drain
            .as_ref()
            .map_or(0, |d| d.lost.load(Ordering::Relaxed));
        let summaries = report["nodes"].as_object().map_or(0, |m| m.len())
            + report["links"].as_object().map_or(0, |m| m.len())
            + usize::from(!report["e2e_latency_ns"].is_null());
        let events = super::mcap::event_count(report);
        Ok(Streamed {
            path: path.to_string(),
            bytes: self.written.get(),
            max_bytes: self.max_bytes,
            rows_written: self.rows,
            messages: 3 * self.rows
                + self.steps_written
                + self.hops_written
                + self.latches
                + (summaries + events) as u64,
            rows_lost_ring_full: lost,
            ring_overflowed: lost + events_lost > 0,
            rows_past_size_bound: self.past_bound,
            steps_written: self.steps_written,
            hops_written: self.hops_written,
            latches_written: self.latches,
            events_lost_ring_full: events_lost,
            events_past_size_bound: self.events_past,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::stage::tap::ring;

    fn scale() -> Scale {
        Scale {
            counts_per_rad: 10_000.0 / std::f64::consts::TAU,
            dac: deltaloop_sim::dac::Dac::new(deltaloop_sim::dac::DacParams::default()).unwrap(),
        }
    }

    fn report() -> Value {
        serde_json::json!({"cycles": 40_000, "nodes": {}, "links": {}, "e2e_latency_ns": null,
            "deadline_misses": 0, "watchdog_trips": 0, "drive_watchdog_trips": 0, "injected": [],
            "panics": [], "trip": null, "misses_by_cause": null})
    }

    fn row(k: u64) -> TraceRow {
        TraceRow {
            period: k,
            sample_ns: k * 50_000,
            q_ref: [0.1, 0.2, 0.3],
            q_meas: [0.1, 0.2, 0.3 + k as f64 * 1e-6],
            u_v: [1.0, -2.0, 3.0],
        }
    }

    /// Streamed rows read back in order with the crate's reader, the messages counted as in the file,
    /// and a full ring's losses counted, not written.
    #[test]
    fn streamed_rows_read_back_and_losses_are_counted() {
        let (mut tap, rx, lost) = ring(8, TraceRow::default(), false);
        let mut file = Vec::new();
        let mut w = StreamWriter::new(&mut file, scale(), 1 << 30, 50_000, rx, lost, None).unwrap();
        for k in 0..12 {
            tap.push(row(k)); // 8 fit, 4 lost
        }
        assert!(!w.drain_once(), "the tap is still there");
        for k in 12..15 {
            tap.push(row(k));
        }
        drop(tap);
        w.drain_until_done();
        let s = w.finish(&report(), "t.mcap").unwrap();
        assert_eq!(
            (s.rows_written, s.rows_lost_ring_full, s.ring_overflowed),
            (11, 4, true)
        );
        assert_eq!(s.bytes, file.len() as u64);
        let mut periods = Vec::new();
        let mut n = 0;
        for m in ::mcap::MessageStream::new(&file).unwrap() {
            let m = m.unwrap();
            n += 1;
            if m.channel.topic == "/joint1" {
                let j: super::super::mcap::JointSample = serde_json::from_slice(&m.data).unwrap();
                periods.push(j.period);
            }
        }
        assert_eq!(n, s.messages);
        let want: Vec<u64> = (0..8).chain(12..15).collect();
        assert_eq!(periods, want);
    }

    /// The stages' decisions become per-period messages: a board's step on its channel at its sample
    /// instant with its compute time and its input's hop, the plant's step with its compute time, a
    /// frame's hop on its link's channel, a latch with its latency from its sample; the plant's intervals
    /// are left out.
    #[test]
    fn the_stages_decisions_become_per_period_messages() {
        use crate::runtime::stage::tap::timed_taps;
        let (_tap, rx, lost) = ring(8, TraceRow::default(), false);
        let (ev_taps, drain) = timed_taps(false);
        let [mut plant, _enc, mut control, _dac] = ev_taps;
        let mut file = Vec::new();
        let mut w =
            StreamWriter::new(&mut file, scale(), 1 << 30, 50_000, rx, lost, Some(drain)).unwrap();
        control.hop(9, 250_000, 700);
        control.push(Ev::Step {
            k: 4,
            ke: 5,
            sample_ns: 250_000,
            input_ns: Some(250_000),
            out: Sent::Full,
            step_ns: 1_234,
            hop_ns: Some(700),
        });
        plant.push(Ev::Sample {
            k: 5,
            sent: true,
            step_ns: 2_345,
        });
        plant.push(Ev::Begin {
            start_ns: 250_000,
            periods: 1,
        });
        plant.push(Ev::Latch {
            at_ns: 290_000,
            codes: [1, -2, 3],
            sample_ns: Some(250_000),
        });
        plant.push(Ev::Latch {
            at_ns: 380_000,
            codes: [0; 3],
            sample_ns: None,
        });
        plant.push(Ev::End);
        w.drain_once();
        drop((plant, control, _tap, _enc, _dac));
        w.drain_until_done();
        let s = w.finish(&report(), "t.mcap").unwrap();
        assert_eq!(
            (s.steps_written, s.hops_written, s.latches_written),
            (2, 1, 2)
        );
        let msgs: Vec<(String, serde_json::Value, u64)> = ::mcap::MessageStream::new(&file)
            .unwrap()
            .map(|m| m.unwrap())
            .filter(|m| !m.channel.topic.starts_with("/events"))
            .map(|m| {
                (
                    m.channel.topic.clone(),
                    serde_json::from_slice(&m.data).unwrap(),
                    m.log_time,
                )
            })
            .collect();
        // drained in data-flow order: the plant's ring first
        let want = vec![
            (
                "/board/plant/step".to_string(),
                serde_json::json!({"period": 5, "step_ns": 2_345, "sent": true}),
                250_000,
            ),
            (
                "/plant/latch".to_string(),
                serde_json::json!({"sample_period": 5, "at_s": 290e-6, "latency_ns": 40_000,
                    "codes": [1, -2, 3], "watchdog_zero": false}),
                250_000,
            ),
            (
                "/plant/latch".to_string(),
                serde_json::json!({"sample_period": null, "at_s": 380e-6, "latency_ns": null,
                    "codes": [0, 0, 0], "watchdog_zero": true}),
                380_000,
            ),
            // the control board receives encoder->control
            (
                "/link/encoder_control/frame".to_string(),
                serde_json::json!({"seq": 9, "sample_period": 5, "hop_ns": 700}),
                250_000,
            ),
            (
                "/board/control/step".to_string(),
                serde_json::json!({"period": 4, "data_period": 5, "sample_period": 5,
                    "input_period": 5, "output": "full", "step_ns": 1_234, "hop_ns": 700}),
                250_000,
            ),
        ];
        assert_eq!(msgs, want);
    }

    /// A file at its bound takes no more rows (counted) and ends within the bound.
    #[test]
    fn the_file_stays_within_its_bound() {
        let max = MIN_MAX_MB * 1_000_000;
        let (mut tap, rx, lost) = ring(RING_ROWS, TraceRow::default(), false);
        let mut file = Vec::new();
        let mut w = StreamWriter::new(&mut file, scale(), max, 50_000, rx, lost, None).unwrap();
        for k in 0..40_000 {
            tap.push(row(k));
            if k % 1000 == 0 {
                w.drain_once();
            }
        }
        drop(tap);
        w.drain_until_done();
        let s = w.finish(&report(), "t.mcap").unwrap();
        assert!(s.rows_past_size_bound > 0, "{s:?}");
        assert_eq!(s.rows_written + s.rows_past_size_bound, 40_000);
        assert_eq!(s.rows_lost_ring_full, 0);
        assert!(s.bytes <= max, "{} > {max}", s.bytes);
        assert!(
            s.bytes > max / 2,
            "{} of {max}: the bound wastes half",
            s.bytes
        );
        assert_eq!(
            ::mcap::MessageStream::new(&file).unwrap().count() as u64,
            s.messages
        );
    }
}
