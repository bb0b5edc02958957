//! Golden traces: the lockstep trace and the deterministic part of the report of every shipped scenario
//! (and the main job under several placements and both policies), compared bit for bit with the fixtures in
//! `tests/golden/`. Any change that moves one bit of what lockstep computes fails here.
//!
//! A change that is meant to change the numbers (an issue says the physics or the numbers change)
//! re-records the fixtures in the same commit, with the reason in the commit message:
//!
//! ```sh
//! DELTALOOP_BLESS=1 cargo test --test golden
//! ```
//!
//! A fixture holds, besides the report's counters and final state (floats as their bit patterns, with the
//! decimal beside them for a reader), an FNV-1a hash of each block of 500 trace rows (period, sample instant,
//! reference, measured angle and command of each joint, as bits) and the first and last rows written out: a
//! failure says which block moved first.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use deltaloop::runtime::account::trace::TraceRow;
use deltaloop::runtime::{run_loop, Mode, Policy};
use deltaloop::scenario::Scenario;
use serde_json::{json, Value};

const BLOCK_ROWS: usize = 500;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fixture_dir() -> PathBuf {
    root().join("tests").join("golden")
}

/// FNV-1a, 64 bit, over the little-endian bytes of the words.
fn fnv1a(words: impl IntoIterator<Item = u64>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for w in words {
        for b in w.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

fn row_words(r: &TraceRow) -> [u64; 11] {
    r.to_bits()
}

fn float(v: f64) -> Value {
    json!({ "bits": format!("{:016x}", v.to_bits()), "value": v })
}

fn floats(v: &[f64]) -> Value {
    Value::Array(v.iter().map(|&x| float(x)).collect())
}

fn row_json(r: &TraceRow) -> Value {
    json!({
        "period": r.period,
        "sample_ns": r.sample_ns,
        "q_ref": floats(&r.q_ref),
        "q_meas": floats(&r.q_meas),
        "u_v": floats(&r.u_v),
    })
}

/// Runs the scenario in lockstep with a trace and returns what the fixture holds.
fn record(s: &Scenario) -> Value {
    let built = s.build(true, None).expect("scenario builds");
    let r = run_loop(&built.spec, built.nodes, |_| {}, &AtomicBool::new(false)).expect("run");
    fixture_of(&r)
}

/// [`record`] with every worker a process of its own (the binary cargo built started for each).
fn record_in_processes(s: &Scenario) -> Value {
    let mut s = s.clone();
    s.timing.isolation = deltaloop::runtime::Isolation::Process;
    let built = s.build(true, None).expect("scenario builds");
    let r = deltaloop::runtime::process::run_processes_with(
        Path::new(env!("CARGO_BIN_EXE_deltaloop")),
        &s,
        &built.spec,
        |_| {},
        &AtomicBool::new(false),
    )
    .expect("process run");
    assert_eq!(r.isolation, deltaloop::runtime::Isolation::Process);
    fixture_of(&r)
}

/// What the fixture holds of report `r`.
fn fixture_of(r: &deltaloop::runtime::RunReport) -> Value {
    let trace = r.trace.as_ref().expect("trace asked for");
    assert_eq!(trace.dropped, 0, "the trace must hold every row");
    let rows = &trace.rows;
    let blocks: Vec<Value> = rows
        .chunks(BLOCK_ROWS)
        .map(|c| Value::String(format!("{:016x}", fnv1a(c.iter().flat_map(row_words)))))
        .collect();
    let counters: BTreeMap<&str, Value> = r
        .link_counters
        .iter()
        .map(|(k, c)| {
            (
                *k,
                json!({ "sent": c.sent, "received": c.received, "lost": c.lost,
                        "duplicated": c.duplicated, "in_flight": c.in_flight }),
            )
        })
        .collect();
    json!({
        "placement": r.placement_spec,
        "policy": r.policy,
        "ts_s": float(r.ts_s),
        "cycles": r.cycles,
        "rows": rows.len(),
        "block_rows": BLOCK_ROWS,
        "blocks": blocks,
        "first_row": rows.first().map(row_json),
        "last_row": rows.last().map(row_json),
        "report": {
            "max_abs_error_counts": floats(&r.tracking().unwrap().max_abs_error_counts),
            "final_joint_angles": floats(&r.final_joint_angles),
            "final_dac_codes": r.final_dac_codes,
            "deadline_misses": r.deadline_misses,
            "late_latches": r.late_latches,
            "full_links": r.full_links,
            "watchdog_trips": r.watchdog_trips,
            "dropped_latches": r.dropped_latches,
            "dac_saturated": r.dac_saturated,
            "faults": r.faults,
            "plant_fault": r.plant_fault,
            "missed_inputs": r.missed_inputs,
            "stale_frames": r.stale_frames,
            "skipped_samples": r.skipped_samples,
            "link_counters": counters,
            "e2e_latency_max_ns": r.e2e_latency_ns.max,
        },
    })
}

/// The cases: every shipped scenario in lockstep (the main job forced to lockstep), and the main job's
/// first 4000 periods under three placements and both policies.
fn cases() -> Vec<(String, Scenario)> {
    let mut out = Vec::new();
    let dir = root().join("scenarios");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    for path in files {
        let mut s = Scenario::from_file(&path).unwrap();
        s.timing.mode = Mode::Lockstep;
        let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
        out.push((format!("scenario-{stem}"), s));
    }
    for policy in [Policy::Chained, Policy::Pipelined] {
        for placement in ["sequential", "io-control", "split"] {
            let mut s = Scenario::default();
            s.timing.mode = Mode::Lockstep;
            s.timing.policy = policy;
            s.timing.placement = placement.parse().unwrap();
            s.timing.cycles = 4000;
            out.push((format!("main-{placement}-{policy}"), s));
        }
    }
    out
}

fn first_difference(want: &Value, got: &Value, path: &str) -> Option<String> {
    match (want, got) {
        (Value::Object(a), Value::Object(b)) => {
            // a float is its bits; the decimal beside them is for a reader (and does not round-trip)
            if a.contains_key("bits") {
                return (a.get("bits") != b.get("bits"))
                    .then(|| format!("{path}: fixture {}, now {}", a["value"], b["value"]));
            }
            for (k, va) in a {
                let p = format!("{path}.{k}");
                match b.get(k) {
                    None => return Some(format!("{p}: missing")),
                    Some(vb) => {
                        if let Some(d) = first_difference(va, vb, &p) {
                            return Some(d);
                        }
                    }
                }
            }
            b.keys()
                .find(|k| !a.contains_key(*k))
                .map(|k| format!("{path}.{k}: not in the fixture"))
        }
        (Value::Array(a), Value::Array(b)) => {
            for (i, (va, vb)) in a.iter().zip(b).enumerate() {
                if let Some(d) = first_difference(va, vb, &format!("{path}[{i}]")) {
                    return Some(d);
                }
            }
            (a.len() != b.len())
                .then(|| format!("{path}: {} entries, fixture has {}", b.len(), a.len()))
        }
        _ => (want != got).then(|| format!("{path}: fixture {want}, now {got}")),
    }
}

fn check(name: &str, got: &Value, bless: bool) -> Option<String> {
    let path = fixture_dir().join(format!("{name}.json"));
    if bless {
        std::fs::create_dir_all(fixture_dir()).unwrap();
        let text = serde_json::to_string_pretty(got).unwrap() + "\n";
        std::fs::write(&path, text).unwrap();
        return None;
    }
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => return Some(format!("{name}: no fixture {} ({e})", path.display())),
    };
    let want: Value = serde_json::from_str(&text).unwrap();
    first_difference(&want, got, name)
}

#[test]
fn every_golden_trace_is_unchanged() {
    let bless = std::env::var_os("DELTALOOP_BLESS").is_some();
    let cases = cases();
    assert!(cases.len() >= 14, "{} cases", cases.len());
    let mut failures = Vec::new();
    let mut names = Vec::new();
    for (name, s) in &cases {
        let got = record(s);
        // a fixture that records nothing proves nothing
        assert!(
            got["rows"].as_u64().unwrap() > 1000,
            "{name}: {} rows",
            got["rows"]
        );
        if let Some(d) = check(name, &got, bless) {
            failures.push(d);
        }
        names.push(format!("{name}.json"));
    }
    // no stale fixture left behind by a renamed scenario
    let on_disk: Vec<String> = std::fs::read_dir(fixture_dir())
        .map(|d| {
            d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .filter(|n| n.ends_with(".json"))
                .collect()
        })
        .unwrap_or_default();
    for f in on_disk {
        if !names.contains(&f) {
            failures.push(format!("{f}: a fixture with no case (remove it)"));
        }
    }
    assert!(
        failures.is_empty(),
        "golden traces moved (re-record with DELTALOOP_BLESS=1 only where an issue says the numbers \
         change):\n{}",
        failures.join("\n")
    );
}

/// The same fixtures, every worker a process of its own: the main job under its three placements and
/// both policies, and the main scenario (the fixtures are the threaded runs'; never re-recorded from
/// here).
#[test]
fn the_golden_traces_are_the_same_in_worker_processes() {
    let mut failures = Vec::new();
    let mut checked = 0;
    for (name, s) in cases() {
        if !name.starts_with("main-") && name != "scenario-main" {
            continue;
        }
        let got = record_in_processes(&s);
        if let Some(d) = check(&name, &got, false) {
            failures.push(d);
        }
        checked += 1;
    }
    assert_eq!(checked, 7);
    assert!(
        failures.is_empty(),
        "process isolation moved golden traces:\n{}",
        failures.join("\n")
    );
}

#[test]
fn the_golden_hash_sees_one_bit() {
    // the comparison must be able to fail: one flipped low bit of one command changes the block hash
    let row = TraceRow {
        period: 7,
        sample_ns: 350_000,
        q_ref: [1.0, 2.0, 3.0],
        q_meas: [1.0, 2.0, 3.0],
        u_v: [0.5, -0.5, 0.25],
    };
    let mut flipped = row;
    flipped.u_v[2] = f64::from_bits(flipped.u_v[2].to_bits() ^ 1);
    assert_ne!(fnv1a(row_words(&row)), fnv1a(row_words(&flipped)));
    // and the fixture comparison names the place
    let a = json!({"report": {"x": [1, 2]}});
    let b = json!({"report": {"x": [1, 3]}});
    assert_eq!(
        first_difference(&a, &b, "f").as_deref(),
        Some("f.report.x[1]: fixture 2, now 3")
    );
    assert!(Path::new(&fixture_dir()).is_dir(), "fixtures are committed");
}
