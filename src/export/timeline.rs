//! Timelines in the Chrome trace event format (`run --timeline FILE.json`, the flight recorder's
//! `break-P.json`), which Perfetto (ui.perfetto.dev) and chrome://tracing open, and the flight recorder's
//! text of a break (`break-P.txt`).
//!
//! The JSON object format: `traceEvents` and `displayTimeUnit`, `ts` and `dur` in microseconds as floats
//! (nanoseconds survive as the fraction) from the release of period 0. One process; a track (`tid`) per
//! worker, named by its nodes and core (metadata events `thread_name`); on it a complete event (`X`) per
//! period of the worker, and inside it one per step of each of its stages (the plant's closes the interval
//! it integrated, and samples); a flow (`s` to `f`) from each frame's send to its receipt; a zero-length
//! span where the plant took a D/A value off its link; instant events (`i`) for each gap with its cause
//! and each missed deadline with the cause the run's attribution charged it to.

use std::collections::HashMap;
use std::fmt::Write as _;

use serde_json::{json, Value};

use crate::runtime::placement::NodeId;
use crate::runtime::stage::stamps::{Break, BreakKind, Recorded, Step, Window, NONE};

/// Microseconds from the run's period 0 (`t0_ns`) to clock reading `ns`, as a float.
fn us(rec: &Recorded, ns: u64) -> f64 {
    (ns as i128 - rec.t0_ns as i128) as f64 / 1e3
}

/// The name of a gap tag (the gap log's `Tag` as `u8`), if it is a gap.
fn gap_name(tag: u8) -> Option<&'static str> {
    match tag {
        1 => Some("own"),
        2 => Some("os"),
        3 => Some("host"),
        5 => Some("own (full link)"),
        _ => None,
    }
}

/// The worker (track) of each node.
fn worker_of(rec: &Recorded) -> [Option<usize>; 4] {
    let mut w = [None; 4];
    for (i, (nodes, _)) in rec.workers.iter().enumerate() {
        for n in nodes {
            w[n.index()] = Some(i);
        }
    }
    w
}

/// The name of worker `i`'s track: its nodes and its core (and in a process run its process id).
fn track_name(rec: &Recorded, i: usize) -> String {
    let (nodes, core) = &rec.workers[i];
    let names: Vec<&str> = nodes.iter().map(|n| n.name()).collect();
    let core = core.map_or("unpinned".to_string(), |c| format!("core {c}"));
    match rec.pids.as_ref().and_then(|p| p.get(i)) {
        Some(pid) => format!("worker {i}: {} ({core}, process {pid})", names.join("+")),
        None => format!("worker {i}: {} ({core})", names.join("+")),
    }
}

/// The timeline of window `w` of the run `rec`, as a Chrome trace JSON object; `title` names the run.
pub fn chrome_trace(rec: &Recorded, w: &Window, title: &str) -> Value {
    let mut ev: Vec<Value> = Vec::new();
    ev.push(
        json!({"name": "process_name", "ph": "M", "pid": 1, "tid": 0,
        "args": {"name": title}}),
    );
    for i in 0..rec.workers.len() {
        ev.push(json!({"name": "thread_name", "ph": "M", "pid": 1, "tid": i,
            "args": {"name": track_name(rec, i)}}));
        ev.push(
            json!({"name": "thread_sort_index", "ph": "M", "pid": 1, "tid": i,
            "args": {"sort_index": i}}),
        );
    }
    let ts = rec.ts_ns;
    let release = |k: u64| rec.t0_ns + k * ts;
    // each worker's periods, and its gaps
    for (i, periods) in w.workers.iter().enumerate() {
        for (k, p) in periods {
            let late = p.end_ns > release(p.data_period + 1);
            ev.push(json!({"name": format!("period {k}"), "cat": "period", "ph": "X", "pid": 1,
                "tid": i, "ts": us(rec, p.begin_ns), "dur": (p.end_ns.saturating_sub(p.begin_ns)) as f64 / 1e3,
                "args": {"period": k, "data_period": p.data_period,
                    "release_us": us(rec, p.release_ns), "deadline_us": us(rec, release(p.data_period + 1)),
                    "late": late}}));
            if let Some(cause) = gap_name(p.gap) {
                ev.push(
                    json!({"name": format!("gap: {cause}"), "cat": "gap", "ph": "i", "s": "t",
                    "pid": 1, "tid": i, "ts": us(rec, p.begin_ns),
                    "args": {"period": k, "data_period": p.data_period, "cause": cause}}),
                );
            }
        }
    }
    let on = worker_of(rec);
    // each stage's steps
    for n in NodeId::ALL {
        let Some(tid) = on[n.index()] else { continue };
        for (k, s) in &w.steps[n.index()] {
            let sample = match n {
                NodeId::Plant => s.sent_sample_ns,
                _ => s.input_sample_ns,
            };
            let mut args = json!({"period": k, "release_us": us(rec, release(*k)),
                "deadline_us": us(rec, release(*k + 1)),
                "late": s.end_ns > release(*k + 1)});
            if sample != NONE {
                args["sample"] = json!(sample / ts);
            }
            if n == NodeId::Plant {
                args["interval"] = match s.from_period {
                    NONE => Value::Null,
                    f => json!([f, k]),
                };
            }
            if s.sent_sample_ns != NONE {
                args["sent_sample"] = json!(s.sent_sample_ns / ts);
            }
            ev.push(
                json!({"name": n.name(), "cat": "step", "ph": "X", "pid": 1, "tid": tid,
                "ts": us(rec, s.start_ns), "dur": s.end_ns.saturating_sub(s.start_ns) as f64 / 1e3,
                "args": args}),
            );
        }
    }
    // the plant's receipts of D/A values
    if let Some(tid) = on[NodeId::Plant.index()] {
        for (s, l) in &w.latches {
            if l.received_ns == NONE {
                continue;
            }
            let mut args = json!({"sample": s});
            if l.latched_ns != NONE {
                args["latched_us"] = json!(l.latched_ns as f64 / 1e3);
                args["latency_ns"] = json!(l.latched_ns.saturating_sub(s * ts));
            }
            ev.push(
                json!({"name": "D/A value", "cat": "latch", "ph": "X", "pid": 1, "tid": tid,
                "ts": us(rec, l.received_ns), "dur": 0.0, "args": args}),
            );
        }
    }
    // a flow per frame: from its sender's step end to its receiver's taking it
    for (link, name) in rec.links.iter().enumerate() {
        let (from, to) = (link, (link + 1) % 4);
        let (Some(tid_from), Some(tid_to)) = (on[from], on[to]) else {
            continue;
        };
        let sent: HashMap<u64, &Step> = w.steps[from]
            .iter()
            .filter(|(_, s)| s.sent_sample_ns != NONE)
            .map(|(_, s)| (s.sent_sample_ns / ts, s))
            .collect();
        let taken: Vec<(u64, u64)> = if to == NodeId::Plant.index() {
            w.latches
                .iter()
                .filter(|(_, l)| l.received_ns != NONE)
                .map(|(s, l)| (*s, l.received_ns))
                .collect()
        } else {
            w.steps[to]
                .iter()
                .filter(|(_, s)| s.input_sample_ns != NONE && s.taken_ns != NONE)
                .map(|(_, s)| (s.input_sample_ns / ts, s.taken_ns))
                .collect()
        };
        for (sample, at) in taken {
            let Some(s) = sent.get(&sample) else { continue };
            let id = sample * 4 + link as u64;
            ev.push(
                json!({"name": name, "cat": "frame", "ph": "s", "id": id, "pid": 1,
                "tid": tid_from, "ts": us(rec, s.end_ns), "args": {"sample": sample}}),
            );
            ev.push(
                json!({"name": name, "cat": "frame", "ph": "f", "bp": "e", "id": id, "pid": 1,
                "tid": tid_to, "ts": us(rec, at), "args": {"sample": sample}}),
            );
        }
    }
    // the misses, at their deadlines, on the plant's track
    if let (Some(tid), Some((lo, hi))) = (on[NodeId::Plant.index()], w.span()) {
        let d = rec.depth[NodeId::Dac.index()];
        for (s, cause) in rec.misses.iter().filter(|m| m.0 >= lo && m.0 <= hi) {
            ev.push(
                json!({"name": format!("miss: {cause}"), "cat": "miss", "ph": "i", "s": "t",
                "pid": 1, "tid": tid, "ts": us(rec, release(s + d + 1)),
                "args": {"sample": s, "cause": cause}}),
            );
        }
    }
    json!({
        "traceEvents": ev,
        "displayTimeUnit": "ns",
        "otherData": {
            "title": title,
            "ts_ns": ts,
            "time_origin": "the release of period 0; ts and dur in microseconds",
            "periods": w.span().map(|(lo, hi)| json!([lo, hi])),
        }
    })
}

/// The flight recorder's text of break `b` with its window `w`: the period, how it broke, the cause the
/// loop saw and the one the run's attribution charged, the stamps of its sample, the gaps in the window
/// and the state of each link at the end of the sample's period.
pub fn break_text(rec: &Recorded, b: &Break, w: &Window) -> String {
    let ts = rec.ts_ns;
    let s = b.sample;
    let mut t = String::new();
    let rel = |ns: u64| format!("{:.3} us", us(rec, ns));
    let _ = writeln!(
        t,
        "break at sample {s} (period {s}), seen in the plant's period {}",
        b.detected
    );
    let _ = match b.kind {
        BreakKind::Miss => writeln!(
            t,
            "how: its D/A value was not latched by its deadline ({})",
            rel(rec.t0_ns + (s + rec.depth[3] + 1) * ts)
        ),
        BreakKind::Latency(Some(l)) => {
            writeln!(t, "how: sample-to-latch latency {l} ns, past the threshold")
        }
        BreakKind::Latency(None) => writeln!(
            t,
            "how: sample-to-latch latency past the threshold (not latched by period {})",
            b.detected
        ),
    };
    let _ = writeln!(
        t,
        "cause seen in the loop: {} (the gaps the workers had logged near it)",
        b.seen.map_or("none logged yet", |c| c.name())
    );
    let exact = rec.misses.iter().find(|m| m.0 == s).map(|m| m.1);
    let _ = writeln!(
        t,
        "cause attributed after the run: {}",
        exact.unwrap_or("none (the sample met its deadline)")
    );
    let _ = writeln!(
        t,
        "window: periods {}",
        match w.span() {
            Some((lo, hi)) => format!("{lo}..={hi}"),
            None => "none kept".to_string(),
        }
    );
    let _ = writeln!(
        t,
        "\nstamps of sample {s} (clock, us from period 0's release):"
    );
    for n in NodeId::ALL {
        let step = w.steps[n.index()].iter().find(|(_, st)| match n {
            NodeId::Plant => st.sent_sample_ns == s * ts,
            _ => st.input_sample_ns == s * ts,
        });
        match step {
            Some((k, st)) => {
                let taken = match st.taken_ns {
                    NONE => String::new(),
                    ns => format!(", input taken {}", rel(ns)),
                };
                let sent = match st.sent_sample_ns {
                    NONE => ", nothing sent".to_string(),
                    _ => format!(", sent {}", rel(st.end_ns)),
                };
                let _ = writeln!(
                    t,
                    "  {:<8} period {k}: step {} to {}{taken}{sent}",
                    n.name(),
                    rel(st.start_ns),
                    rel(st.end_ns)
                );
            }
            None => {
                let _ = writeln!(t, "  {:<8} no step on sample {s} in the window", n.name());
            }
        }
    }
    match w.latches.iter().find(|(k, _)| *k == s) {
        Some((_, l)) => {
            let recv = match l.received_ns {
                NONE => "not received".to_string(),
                ns => format!("sent {}, received {}", rel(l.sent_ns), rel(ns)),
            };
            let latched = match l.latched_ns {
                NONE => "not latched".to_string(),
                ns => format!(
                    "latched at {:.3} us, latency {} ns",
                    ns as f64 / 1e3,
                    ns.saturating_sub(s * ts)
                ),
            };
            let _ = writeln!(t, "  D/A value: {recv}; {latched}");
        }
        None => {
            let _ = writeln!(t, "  D/A value: not received in the window");
        }
    }
    let _ = writeln!(t, "\ngaps in the window:");
    let mut any = false;
    for (i, periods) in w.workers.iter().enumerate() {
        for (k, p) in periods {
            if let Some(c) = gap_name(p.gap) {
                any = true;
                let _ = writeln!(
                    t,
                    "  {} period {k} (data period {}): {c}, began {} ended {}",
                    track_name(rec, i),
                    p.data_period,
                    rel(p.begin_ns),
                    rel(p.end_ns)
                );
            }
        }
    }
    if !any {
        let _ = writeln!(t, "  none");
    }
    let _ = writeln!(
        t,
        "\nlinks at the end of period {s} (frames sent and taken in the window):"
    );
    for (link, name) in rec.links.iter().enumerate() {
        let (from, to) = (link, (link + 1) % 4);
        let last_sent = w.steps[from]
            .iter()
            .filter(|(k, st)| *k <= s && st.sent_sample_ns != NONE)
            .map(|(_, st)| st.sent_sample_ns / ts)
            .max();
        let last_taken = if to == NodeId::Plant.index() {
            w.latches
                .iter()
                .filter(|(_, l)| l.received_ns != NONE && l.received_ns <= rec.t0_ns + (s + 1) * ts)
                .map(|(k, _)| *k)
                .max()
        } else {
            w.steps[to]
                .iter()
                .filter(|(k, st)| *k <= s && st.input_sample_ns != NONE && st.taken_ns != NONE)
                .map(|(_, st)| st.input_sample_ns / ts)
                .max()
        };
        let fmt = |v: Option<u64>| v.map_or("none".to_string(), |v| format!("sample {v}"));
        let behind = match (last_sent, last_taken) {
            (Some(a), Some(b)) if a >= b => format!("{} frames in flight", a - b),
            (Some(_), None) => "nothing taken yet".to_string(),
            _ => "nothing in flight".to_string(),
        };
        let _ = writeln!(
            t,
            "  {name:<17} last sent {}, last taken {}: {behind}",
            fmt(last_sent),
            fmt(last_taken)
        );
    }
    t
}
