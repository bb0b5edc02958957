//! `run --replay FILE --out DIR` writes the recorded run's report: the same schema, every field it
//! reproduces equal to the run's, the ones it cannot null and named in `not_replayed`; and the same
//! tracking plot. Diffed field by field against the run's own `report.json`, in lockstep and in real time
//! (with a provoked stall, so that misses, late latches and skipped samples are in play). Real-time runs
//! assert equality of run and replay only, never timing.

mod common;

use std::path::Path;

use deltaloop::export::ordered::Ordered;
use serde_json::Value;

/// Every difference between the run's report `run` and the replay's `rep` under `path`: a field the replay
/// leaves null must be one it names in `not`, any other must be equal; `not` names only null fields.
fn diff(path: &str, run: &Value, rep: &Value, not: &[&str], out: &mut Vec<String>) {
    if not.contains(&path) {
        if !rep.is_null() {
            out.push(format!("{path}: named not replayed but is {rep}"));
        }
        return;
    }
    match (run, rep) {
        (Value::Object(a), Value::Object(b)) => {
            let skip = |k: &str| path.is_empty() && (k == "not_replayed" || k == "replay");
            for k in a.keys().chain(b.keys()) {
                if skip(k) {
                    continue;
                }
                let (x, y) = (a.get(k), b.get(k));
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match (x, y) {
                    (Some(x), Some(y)) => diff(&p, x, y, not, out),
                    _ => out.push(format!("{p}: only in one report ({x:?} / {y:?})")),
                }
            }
        }
        _ if run == rep => {}
        _ => out.push(format!("{path}: run {run}, replay {rep}")),
    }
}

fn report(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// Records `args`, replays the record, and diffs the two `--out` folders' reports and plots.
fn record_replay_diff(name: &str, args: &[&str]) -> Value {
    let run_dir = common::fresh_out_dir(&format!("rrep-{name}-run"));
    let rep_dir = common::fresh_out_dir(&format!("rrep-{name}-replay"));
    let rec =
        std::env::temp_dir().join(format!("deltaloop-rrep-{name}-{}.rec", std::process::id()));
    let (rec_s, run_s) = (rec.to_str().unwrap(), run_dir.to_str().unwrap());
    let mut a = vec!["run", "--record", rec_s, "--out", run_s];
    a.extend_from_slice(args);
    let (_ok, _, err) = common::deltaloop(&a);
    assert!(rec.is_file(), "the recorded run: {err}");
    let (ok, _, err) =
        common::deltaloop(&["run", "--replay", rec_s, "--out", rep_dir.to_str().unwrap()]);
    assert!(ok, "the replay: {err}");
    let (run, rep) = (report(&run_dir), report(&rep_dir));
    let not = common::strings(&rep["not_replayed"]);
    let mut out = Vec::new();
    diff("", &run, &rep, &not, &mut out);
    assert!(
        out.is_empty(),
        "{name}: the reports differ:\n{}",
        out.join("\n")
    );
    assert_eq!(rep["replay"]["matches_record"], Value::Bool(true), "{name}");
    // what a replay reproduces is there, not nulled away
    for key in [
        "tracking",
        "steps",
        "final_dac_codes",
        "deadline_misses",
        "late_latches",
        "e2e_latency_ns",
    ] {
        assert!(!rep[key].is_null(), "{name}: {key} is null");
    }
    // in the run's order, the replay's two keys last
    let keys = |d: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(d.join("report.json")).unwrap();
        match serde_json::from_str(&text).unwrap() {
            Ordered::Map(e) => e.into_iter().map(|(k, _)| k).collect(),
            other => panic!("not an object: {other:?}"),
        }
    };
    let mut want = keys(&run_dir);
    want.extend(["not_replayed".to_string(), "replay".to_string()]);
    assert_eq!(keys(&rep_dir), want, "{name}: the keys' order");
    let svg = |d: &Path| std::fs::read(d.join("tracking.svg")).unwrap();
    assert!(
        svg(&run_dir) == svg(&rep_dir),
        "{name}: the tracking plots differ"
    );
    for d in [&run_dir, &rep_dir] {
        std::fs::remove_dir_all(d).unwrap();
    }
    std::fs::remove_file(&rec).unwrap();
    run
}

#[test]
fn a_lockstep_replays_report_is_the_runs_field_by_field() {
    let run = record_replay_diff(
        "lockstep",
        &[
            "--mode",
            "lockstep",
            "--policy",
            "pipelined",
            "--placement",
            "split",
            "--cycles",
            "3000",
        ],
    );
    assert_eq!(run["deadline_misses"], 0);
}

#[test]
fn a_realtime_replays_report_with_a_stall_is_the_runs_field_by_field() {
    let _g = common::serial();
    let run = record_replay_diff(
        "realtime",
        &[
            "--mode",
            "realtime",
            "--placement",
            "io-control",
            "--cycles",
            "6000",
            "--overrun",
            "skip",
            "--inject",
            "stall:control@2000:5ms",
        ],
    );
    assert!(
        run["deadline_misses"].as_u64().unwrap() > 0,
        "the stall misses"
    );
}
