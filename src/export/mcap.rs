//! The trace as MCAP (`--trace FILE.mcap`), the log format Foxglove and PlotJuggler open (and ROS 2 and
//! copper-rs export): a channel per kind of signal, a JSON Schema for each, JSON messages, log time the
//! sample instant (ns of loop time).
//!
//! Per period (one message per control period and joint, from the control board's trace): `/joint1` ..
//! `/joint3`, the reference, the position, the tracking error, the command and its D/A code. Summaries of
//! the run (one message each, logged at its end, from the report): `/board/NODE/step_time` (each node's
//! compute time), `/link/FROM_TO/hop` (each link's hop latency), `/e2e_latency`; `/events`: the trip to
//! the safe state, each injected fault and panic at its period, and the misses (by cause) and watchdog
//! trips of the run as counts at its end; a replay leaves the summaries out where its report has them
//! null. A streamed trace (`mcap_stream`) adds the per-period timing: each step's compute time on
//! `/board/NODE/step` and each frame's hop on `/link/FROM_TO/frame`.

use std::collections::BTreeMap;
use std::io::{Cursor, Seek, Write};

use serde::Serialize;
use serde_json::{json, Value};

use crate::runtime::account::trace::{Trace, TraceRow};

/// The `profile` of the files written (none of the well-known ones applies).
pub const PROFILE: &str = "";
/// The schema of `/joint1` .. `/joint3`.
pub const JOINT_SCHEMA: &str = "deltaloop.JointSample";
/// The schema of the timing summaries.
pub const SUMMARY_SCHEMA: &str = "deltaloop.LatencySummary";
/// The schema of `/events`.
pub const EVENT_SCHEMA: &str = "deltaloop.Event";

/// Why the MCAP file could not be written (in memory: only on a bug).
#[derive(Debug, thiserror::Error)]
pub enum McapWriteError {
    /// The MCAP writer failed.
    #[error("MCAP: {0}")]
    Mcap(#[from] ::mcap::McapError),
    /// A message did not serialize.
    #[error("MCAP message: {0}")]
    Json(#[from] serde_json::Error),
}

/// What turns the trace's motor angles and volts into counts and D/A codes.
#[derive(Debug, Clone, Copy)]
pub struct Scale {
    /// Encoder counts per motor radian.
    pub counts_per_rad: f64,
    /// The D/A converter.
    pub dac: deltaloop_sim::dac::Dac,
}

/// One joint's sample of one period (`/joint1` .. `/joint3`).
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct JointSample {
    /// The control period.
    pub period: u64,
    /// The sample instant, s of loop time.
    pub t_s: f64,
    /// The reference motor angle, rad.
    pub reference_rad: f64,
    /// The measured motor angle, rad.
    pub position_rad: f64,
    /// Reference minus position, encoder counts.
    pub error_counts: f64,
    /// The control board's command, V.
    pub command_v: f64,
    /// The command's D/A code (the converter's nearest code, saturated).
    pub dac_code: i32,
}

/// The schema of `/board/NODE/step` (per period, from the stages' taps: a streamed trace).
pub const STEP_SCHEMA: &str = "deltaloop.BoardStep";
/// The schema of `/board/plant/step` (per period, from the plant's tap: a streamed trace).
pub const PLANT_STEP_SCHEMA: &str = "deltaloop.PlantStep";
/// The schema of `/link/FROM_TO/frame` (per frame received, from the receiver's tap: a streamed trace).
pub const FRAME_SCHEMA: &str = "deltaloop.FrameHop";
/// The schema of `/plant/latch` (per latch, from the plant's tap: a streamed trace).
pub const LATCH_SCHEMA: &str = "deltaloop.Latch";

/// One board's step in one period (`/board/NODE/step`), as its tap saw it.
#[derive(Debug, Clone, Serialize)]
pub struct BoardStep {
    /// The worker's period.
    pub period: u64,
    /// The board's effective period (its period plus the samples it skipped over).
    pub data_period: u64,
    /// The period of the sample it worked on.
    pub sample_period: u64,
    /// The period of the sample its input belonged to (null: it stepped without an input).
    pub input_period: Option<u64>,
    /// What became of its output: `sent`, `held` (nothing fresh), `full` (refused by a full link),
    /// `gone` (the link's other end gone).
    pub output: &'static str,
    /// Its compute time, ns: the value its compute histogram (`nodes.NODE` of the report) recorded.
    pub step_ns: u64,
    /// The hop of its input's frame, ns: the value its input link's hop histogram recorded when the
    /// frame was taken (null: no input).
    pub hop_ns: Option<u64>,
}

/// The plant's step in one period (`/board/plant/step`), as its tap saw it.
#[derive(Debug, Clone, Serialize)]
pub struct PlantStep {
    /// The period.
    pub period: u64,
    /// Its compute time, ns (from the period's start to its sample's send: closing the interval
    /// integrated ahead, sampling): the value its compute histogram (`nodes.plant`) recorded.
    pub step_ns: u64,
    /// Whether the link to the encoder board took the sample.
    pub sent: bool,
}

/// One frame a link's receiver recorded (`/link/FROM_TO/frame`): taken, stale or a copy, each frame its
/// hop histogram counts.
#[derive(Debug, Clone, Serialize)]
pub struct FrameHop {
    /// The frame's sequence number on its link.
    pub seq: u64,
    /// The period of the frame's sample.
    pub sample_period: u64,
    /// Send to receipt, ns: the value the link's hop histogram recorded (clamped at 10 s).
    pub hop_ns: u64,
}

/// One D/A value the plant latched (`/plant/latch`), as its tap saw it.
#[derive(Debug, Clone, Serialize)]
pub struct LatchSample {
    /// The period of the sample the value was computed from (null: the drive watchdog's zero).
    pub sample_period: Option<u64>,
    /// The latch instant, s of loop time.
    pub at_s: f64,
    /// Sample instant to latch, ns (null: the drive watchdog's zero).
    pub latency_ns: Option<u64>,
    /// The D/A codes latched.
    pub codes: [i32; 3],
    /// Whether it was the drive watchdog's zero volts.
    pub watchdog_zero: bool,
}

/// The JSON Schema of `/board/NODE/step`.
pub fn step_schema() -> Vec<u8> {
    let int = |d: &str| json!({"type": "integer", "description": d});
    schema(json!({
        "period": int("the worker's period"),
        "data_period": int("the board's effective period (its period plus the samples it skipped over)"),
        "sample_period": int("the period of the sample it worked on"),
        "input_period": {"type": ["integer", "null"], "description": "the period of its input's sample (null: no input)"},
        "output": {"type": "string", "enum": ["sent", "held", "full", "gone"]},
        "step_ns": int("compute time of the step, ns (what the node's histogram recorded)"),
        "hop_ns": {"type": ["integer", "null"], "description": "hop of its input's frame, send to receipt, ns (null: no input)"},
    }))
}

/// The JSON Schema of `/board/plant/step`.
pub fn plant_step_schema() -> Vec<u8> {
    let int = |d: &str| json!({"type": "integer", "description": d});
    schema(json!({
        "period": int("the period"),
        "step_ns": int("compute time of the plant's step, ns (what its histogram recorded)"),
        "sent": {"type": "boolean", "description": "whether the link to the encoder board took the sample"},
    }))
}

/// The JSON Schema of `/link/FROM_TO/frame`.
pub fn frame_schema() -> Vec<u8> {
    let int = |d: &str| json!({"type": "integer", "description": d});
    schema(json!({
        "seq": int("the frame's sequence number on its link"),
        "sample_period": int("the period of the frame's sample"),
        "hop_ns": int("send to receipt, ns (what the link's hop histogram recorded)"),
    }))
}

/// The JSON Schema of `/plant/latch`.
pub fn latch_schema() -> Vec<u8> {
    schema(json!({
        "sample_period": {"type": ["integer", "null"], "description": "the period of the value's sample (null: the drive watchdog's zero)"},
        "at_s": {"type": "number", "description": "latch instant, s of loop time"},
        "latency_ns": {"type": ["integer", "null"], "description": "sample instant to latch, ns"},
        "codes": {"type": "array", "items": {"type": "integer"}, "description": "the D/A codes latched"},
        "watchdog_zero": {"type": "boolean", "description": "the drive watchdog's zero volts"},
    }))
}

/// A summary of a timing histogram, ns (the report's percentiles).
#[derive(Debug, Clone, Serialize)]
struct Summary<'a> {
    name: &'a str,
    count: u64,
    p50_ns: u64,
    p99_ns: u64,
    p999_ns: u64,
    max_ns: u64,
}

/// One event (`/events`).
#[derive(Debug, Clone, Serialize)]
struct Event {
    kind: &'static str,
    period: Option<u64>,
    t_s: f64,
    count: Option<u64>,
    detail: String,
}

fn schema(properties: Value) -> Vec<u8> {
    let required: Vec<&String> = properties
        .as_object()
        .map_or(Vec::new(), |o| o.keys().collect());
    serde_json::to_vec(&json!({
        "type": "object",
        "properties": properties,
        "required": required,
    }))
    .expect("a constant schema serializes")
}

fn joint_schema() -> Vec<u8> {
    let num = |d: &str| json!({"type": "number", "description": d});
    schema(json!({
        "period": {"type": "integer", "description": "control period"},
        "t_s": num("sample instant, s of loop time"),
        "reference_rad": num("reference motor angle, rad"),
        "position_rad": num("measured motor angle, rad"),
        "error_counts": num("reference - position, encoder counts"),
        "command_v": num("control board command, V"),
        "dac_code": {"type": "integer", "description": "the command's D/A code"},
    }))
}

fn summary_schema() -> Vec<u8> {
    let int = |d: &str| json!({"type": "integer", "description": d});
    schema(json!({
        "name": {"type": "string"},
        "count": int("values in the histogram"),
        "p50_ns": int("median, ns"),
        "p99_ns": int("99th percentile, ns"),
        "p999_ns": int("99.9th percentile, ns"),
        "max_ns": int("largest, ns"),
    }))
}

fn event_schema() -> Vec<u8> {
    schema(json!({
        "kind": {"type": "string", "enum": ["trip", "injected", "panic", "misses", "watchdog_trips", "drive_watchdog_trips"]},
        "period": {"type": ["integer", "null"], "description": "the period it happened in (null: a count over the run)"},
        "t_s": {"type": "number", "description": "s of loop time"},
        "count": {"type": ["integer", "null"], "description": "how many, for a count over the run"},
        "detail": {"type": "string"},
    }))
}

/// The MCAP writer and each channel's next sequence number.
struct Out<W: Write + Seek> {
    w: ::mcap::Writer<W>,
    seq: BTreeMap<u16, u32>,
}

impl<W: Write + Seek> Out<W> {
    /// Writes `msg` on `channel` at `log_ns`; returns the bytes of its JSON.
    fn message(
        &mut self,
        channel: u16,
        log_ns: u64,
        msg: &impl Serialize,
    ) -> Result<usize, McapWriteError> {
        let seq = self.seq.entry(channel).or_insert(0);
        *seq += 1;
        let data = serde_json::to_vec(msg)?;
        self.w.write_to_known_channel(
            &::mcap::records::MessageHeader {
                channel_id: channel,
                sequence: *seq,
                log_time: log_ns,
                publish_time: log_ns,
            },
            &data,
        )?;
        Ok(data.len())
    }
}

/// The events of a run's report (`report`: the JSON object of `run --json`, or of `run --replay`'s):
/// its trip, injected faults and panics at their periods, then the misses and watchdog trips as counts.
fn events(report: &Value, ts_s: f64, end_s: f64) -> Vec<Event> {
    let mut out = Vec::new();
    let u = |v: &Value| v.as_u64();
    if let Some(t) = report.get("trip").filter(|t| !t.is_null()) {
        out.push(Event {
            kind: "trip",
            period: u(&t["period"]),
            t_s: t["t_s"].as_f64().unwrap_or(end_s),
            count: None,
            detail: format!(
                "{} on joint {}: {} > limit {}",
                t["cause"].as_str().unwrap_or("?"),
                t["joint"],
                t["value_counts"],
                t["limit_counts"]
            ),
        });
    }
    for i in report["injected"].as_array().into_iter().flatten() {
        let period = u(&i["applied_at_period"]).or(u(&i["period"]));
        out.push(Event {
            kind: "injected",
            period,
            t_s: period.map_or(end_s, |p| p as f64 * ts_s),
            count: None,
            detail: format!(
                "{}: detected by {}; {}",
                i["spec"].as_str().unwrap_or("?"),
                i["detected_by"].as_str().unwrap_or("?"),
                i["reaction"].as_str().unwrap_or("?")
            ),
        });
    }
    for p in report["panics"].as_array().into_iter().flatten() {
        let period = u(&p["period"]);
        out.push(Event {
            kind: "panic",
            period,
            t_s: period.map_or(end_s, |k| k as f64 * ts_s),
            count: None,
            detail: format!(
                "{} on worker {}: {}",
                p["node"].as_str().unwrap_or("?"),
                p["worker"],
                p["message"].as_str().unwrap_or("?")
            ),
        });
    }
    let by_cause = &report["misses_by_cause"];
    out.push(Event {
        kind: "misses",
        period: None,
        t_s: end_s,
        count: u(&report["deadline_misses"]),
        detail: if by_cause.is_null() {
            "causes not known (a replay)".to_string()
        } else {
            format!(
                "host {}, os {}, own {} (full link {}), unexplained {}",
                by_cause["host"],
                by_cause["os"],
                by_cause["own"],
                by_cause["own_full_link"],
                by_cause["unexplained"]
            )
        },
    });
    for (kind, key, what) in [
        (
            "watchdog_trips",
            "watchdog_trips",
            "the D/A board's watchdog",
        ),
        (
            "drive_watchdog_trips",
            "drive_watchdog_trips",
            "the drive's watchdog",
        ),
    ] {
        let count = u(&report[key]);
        let missing = &report["process_fault"]["missing_stages"];
        let detail = match (count, missing.as_array()) {
            (Some(_), _) => what.to_string(),
            // a lost board's counts are absent from the report, not 0
            (None, Some(stages)) if !stages.is_empty() => format!(
                "{what}: not known, its worker process was lost (stages {})",
                stages
                    .iter()
                    .filter_map(Value::as_str)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            (None, _) => format!("{what}: not in the report"),
        };
        out.push(Event {
            kind,
            period: None,
            t_s: end_s,
            count,
            detail,
        });
    }
    out
}

/// The messages `/events` gets from `report` ([`TraceWriter::finish`]).
pub(crate) fn event_count(report: &Value) -> usize {
    events(report, 0.0, 0.0).len()
}

/// `name` as a topic's path element (`plant->encoder` -> `plant_encoder`).
fn topic_name(name: &str) -> String {
    name.replace("->", "_")
}

/// The writer's options: uncompressed, chunked, with a summary; `seekable`: false for a stream that
/// cannot seek (the file then buffers a chunk at a time in memory).
pub fn options(seekable: bool) -> ::mcap::WriteOptions {
    ::mcap::WriteOptions::new()
        .compression(None)
        .profile(PROFILE)
        .library(concat!("deltaloop ", env!("CARGO_PKG_VERSION")))
        .disable_seeking(!seekable)
}

/// An MCAP trace being written: the schemas and the joint channels first, then the rows as they come
/// ([`TraceWriter::row`]), then at the end the run's summaries and events ([`TraceWriter::finish`]).
/// [`write()`] and the streamed trace (`soak --trace`, the module `mcap_stream`) both write through it, so
/// their channels and schemas are the same.
pub struct TraceWriter<W: Write + Seek> {
    out: Out<W>,
    joints: [u16; 3],
    summary: u16,
    event: u16,
    scale: Scale,
}

impl<W: Write + Seek> TraceWriter<W> {
    /// Starts the file on `w` with `opts` ([`options`]): the header, the three schemas, `/joint1` ..
    /// `/joint3`.
    ///
    /// # Errors
    /// The writer's ([`McapWriteError`]).
    pub fn new(w: W, scale: Scale, opts: ::mcap::WriteOptions) -> Result<Self, McapWriteError> {
        let mut out = Out {
            w: opts.create(w)?,
            seq: BTreeMap::new(),
        };
        let none = BTreeMap::new();
        let joint = out
            .w
            .add_schema(JOINT_SCHEMA, "jsonschema", &joint_schema())?;
        let summary = out
            .w
            .add_schema(SUMMARY_SCHEMA, "jsonschema", &summary_schema())?;
        let event = out
            .w
            .add_schema(EVENT_SCHEMA, "jsonschema", &event_schema())?;
        let mut joints = [0u16; 3];
        for (j, c) in joints.iter_mut().enumerate() {
            *c = out
                .w
                .add_channel(joint, &format!("/joint{}", j + 1), "json", &none)?;
        }
        Ok(TraceWriter {
            out,
            joints,
            summary,
            event,
            scale,
        })
    }

    /// Adds a channel `topic` of a schema (`name`, its JSON Schema `data`: added once, on first use).
    ///
    /// # Errors
    /// The writer's ([`McapWriteError`]).
    pub fn channel(&mut self, topic: &str, name: &str, data: &[u8]) -> Result<u16, McapWriteError> {
        let schema = self.out.w.add_schema(name, "jsonschema", data)?;
        Ok(self
            .out
            .w
            .add_channel(schema, topic, "json", &BTreeMap::new())?)
    }

    /// Writes `msg` as JSON on `channel` at `log_ns`; returns the bytes of its JSON.
    ///
    /// # Errors
    /// The writer's ([`McapWriteError`]).
    pub fn message(
        &mut self,
        channel: u16,
        log_ns: u64,
        msg: &impl Serialize,
    ) -> Result<usize, McapWriteError> {
        self.out.message(channel, log_ns, msg)
    }

    /// Writes one row: a message on each joint's channel. Returns the bytes of the three messages' JSON.
    ///
    /// # Errors
    /// The writer's ([`McapWriteError`]).
    pub fn row(&mut self, r: &TraceRow) -> Result<usize, McapWriteError> {
        let t_s = r.sample_ns as f64 * 1e-9;
        let mut bytes = 0;
        for (j, &c) in self.joints.iter().enumerate() {
            let msg = JointSample {
                period: r.period,
                t_s,
                reference_rad: r.q_ref[j],
                position_rad: r.q_meas[j],
                error_counts: (r.q_ref[j] - r.q_meas[j]) * self.scale.counts_per_rad,
                command_v: r.u_v[j],
                dac_code: self.scale.dac.code(r.u_v[j]),
            };
            bytes += self.out.message(c, r.sample_ns, &msg)?;
        }
        Ok(bytes)
    }

    /// Writes the run's summaries and events from `report` (the run's JSON report, or the replay's; `rows`
    /// stands for its periods when it has no `cycles`) and ends the file; returns the writer.
    ///
    /// # Errors
    /// The writer's ([`McapWriteError`]).
    pub fn finish(mut self, report: &Value, ts_ns: u64, rows: u64) -> Result<W, McapWriteError> {
        let none = BTreeMap::new();
        let out = &mut self.out;
        let periods = report["cycles"].as_u64().unwrap_or(rows);
        let end_ns = periods.saturating_mul(ts_ns);
        let end_s = end_ns as f64 * 1e-9;
        let mut summaries: Vec<(String, String, &Value)> = Vec::new();
        for (key, prefix, suffix) in [
            ("nodes", "/board/", "/step_time"),
            ("links", "/link/", "/hop"),
        ] {
            if let Some(m) = report[key].as_object() {
                for (name, p) in m {
                    summaries.push((
                        format!("{prefix}{}{suffix}", topic_name(name)),
                        name.clone(),
                        p,
                    ));
                }
            }
        }
        if !report["e2e_latency_ns"].is_null() {
            summaries.push((
                "/e2e_latency".to_string(),
                "end-to-end".to_string(),
                &report["e2e_latency_ns"],
            ));
        }
        for (topic, name, p) in summaries {
            let c = out.w.add_channel(self.summary, &topic, "json", &none)?;
            let get = |k: &str| p[k].as_u64().unwrap_or(0);
            let msg = Summary {
                name: &name,
                count: get("count"),
                p50_ns: get("p50"),
                p99_ns: get("p99"),
                p999_ns: get("p999"),
                max_ns: get("max"),
            };
            out.message(c, end_ns, &msg)?;
        }
        let ev = out.w.add_channel(self.event, "/events", "json", &none)?;
        for e in events(report, ts_ns as f64 * 1e-9, end_s) {
            let log_ns = deltaloop_number::seconds_to_ns(e.t_s);
            out.message(ev, log_ns, &e)?;
        }
        out.w.finish()?;
        Ok(self.out.w.into_inner())
    }
}

/// The trace and the run's summaries as an MCAP file. `report` is the run's JSON report (or the
/// replay's), `ts_ns` the sampling period.
///
/// # Errors
/// Only on a bug ([`McapWriteError`]): it writes to memory.
pub fn write(
    trace: &Trace,
    scale: &Scale,
    report: &Value,
    ts_ns: u64,
) -> Result<Vec<u8>, McapWriteError> {
    let w = Cursor::new(Vec::with_capacity(trace.rows.len() * 600));
    let mut tw = TraceWriter::new(w, *scale, options(true))?;
    for r in &trace.rows {
        tw.row(r)?;
    }
    Ok(tw
        .finish(report, ts_ns, trace.rows.len() as u64)?
        .into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every message reads back with the crate's own reader, on its channel, with its schema.
    #[test]
    fn the_file_reads_back() {
        let mut t = Trace::with_capacity(4);
        for k in 0..4u64 {
            t.rows.push(TraceRow {
                period: k,
                sample_ns: k * 50_000,
                q_ref: [0.1 * k as f64, 0.0, -0.5],
                q_meas: [0.1 * k as f64 - 1e-4, 0.0, -0.5],
                u_v: [1.5, 0.0, -20.0],
            });
        }
        let dac = deltaloop_sim::dac::Dac::new(deltaloop_sim::dac::DacParams::default()).unwrap();
        let scale = Scale {
            counts_per_rad: 10_000.0 / std::f64::consts::TAU,
            dac,
        };
        let report = json!({"cycles": 4, "nodes": {"control": {"count": 4, "p50": 10, "p99": 20, "p999": 20, "max": 30}},
            "links": {"plant->encoder": {"count": 4, "p50": 1, "p99": 2, "p999": 2, "max": 3}},
            "e2e_latency_ns": null, "deadline_misses": 0, "watchdog_trips": 0, "drive_watchdog_trips": 0,
            "injected": [], "panics": [], "trip": null, "misses_by_cause": null});
        let bytes = write(&t, &scale, &report, 50_000).unwrap();
        let mut topics: BTreeMap<String, usize> = BTreeMap::new();
        for m in ::mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            *topics.entry(m.channel.topic.clone()).or_default() += 1;
            if m.channel.topic == "/joint3" {
                let s: JointSample = serde_json::from_slice(&m.data).unwrap();
                assert_eq!(s.command_v, -20.0);
                assert_eq!(s.dac_code, dac.code(-20.0));
                assert_eq!(m.log_time, s.period * 50_000);
                assert_eq!(m.channel.schema.as_ref().unwrap().name, JOINT_SCHEMA);
            }
        }
        let want: Vec<(&str, usize)> = vec![
            ("/board/control/step_time", 1),
            ("/events", 3),
            ("/joint1", 4),
            ("/joint2", 4),
            ("/joint3", 4),
            ("/link/plant_encoder/hop", 1),
        ];
        let got: Vec<(&str, usize)> = topics.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        assert_eq!(got, want);
    }

    /// A count the report does not have is null with the reason: a lost D/A board's trips are not 0.
    #[test]
    fn a_lost_boards_count_is_null_and_says_why() {
        let lost = json!({"deadline_misses": 7, "drive_watchdog_trips": 2, "misses_by_cause": null,
            "process_fault": {"missing_stages": ["dac"]}});
        let ev = events(&lost, 50e-6, 1.0);
        let trips = ev.iter().find(|e| e.kind == "watchdog_trips").unwrap();
        assert_eq!(trips.count, None);
        assert_eq!(
            trips.detail,
            "the D/A board's watchdog: not known, its worker process was lost (stages dac)"
        );
        let drive = ev
            .iter()
            .find(|e| e.kind == "drive_watchdog_trips")
            .unwrap();
        assert_eq!(
            (drive.count, drive.detail.as_str()),
            (Some(2), "the drive's watchdog")
        );
        // no lost board named: the count is simply absent
        let ev = events(&json!({"deadline_misses": 0}), 50e-6, 1.0);
        let trips = ev.iter().find(|e| e.kind == "watchdog_trips").unwrap();
        assert_eq!(trips.detail, "the D/A board's watchdog: not in the report");
    }
}
