//! `run --timeline FILE.json`: the Chrome trace event format Perfetto and chrome://tracing open. A
//! real-time run with a stall injected into the control board: the file parses; each worker has a named
//! track; every step lies inside its worker's period, which starts at or after its release, and one that
//! ends past its deadline says it is late; the flows join each frame's send to its receipt, on another
//! track where the link crosses workers; the stall is a gap on the control board's track, and the misses
//! it made carry their cause. Nothing here depends on how fast the machine is: a busy machine adds gaps,
//! misses and late periods, never removes the stall's.

mod common;

use std::collections::HashMap;

use serde_json::Value;

const EPS_US: f64 = 1e-3;

fn events(v: &Value) -> &Vec<Value> {
    v["traceEvents"]
        .as_array()
        .expect("traceEvents is an array")
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} of {v} is a number"))
}

/// Every step lies inside its worker's period, which starts at or after its release, and a step that ends
/// past its deadline says it is late. Returns the periods and the steps.
fn spans_inside_their_periods(ev: &[Value]) -> (usize, usize) {
    let periods: HashMap<(u64, u64), &Value> = ev
        .iter()
        .filter(|e| e["ph"] == "X" && e["cat"] == "period")
        .map(|e| {
            (
                (
                    e["tid"].as_u64().unwrap(),
                    e["args"]["period"].as_u64().unwrap(),
                ),
                e,
            )
        })
        .collect();
    let mut steps = 0;
    for s in ev.iter().filter(|e| e["ph"] == "X" && e["cat"] == "step") {
        steps += 1;
        let key = (
            s["tid"].as_u64().unwrap(),
            s["args"]["period"].as_u64().unwrap(),
        );
        let p = periods
            .get(&key)
            .unwrap_or_else(|| panic!("no period for {s}"));
        let (ts, end) = (f(s, "ts"), f(s, "ts") + f(s, "dur"));
        assert!(f(s, "dur") >= 0.0, "{s}");
        assert!(
            ts + EPS_US >= f(p, "ts"),
            "{s} starts before its period {p}"
        );
        assert!(
            end <= f(p, "ts") + f(p, "dur") + EPS_US,
            "{s} ends after its period {p}"
        );
        assert!(
            ts + EPS_US >= f(&s["args"], "release_us"),
            "{s} before its release"
        );
        if end > f(&s["args"], "deadline_us") + EPS_US {
            assert_eq!(s["args"]["late"], true, "{s} past its deadline, not late");
        }
    }
    (periods.len(), steps)
}

#[test]
fn a_timeline_has_tracks_spans_in_their_periods_flows_and_the_stall_as_a_gap() {
    let _serial = common::serial();
    let dir = common::fresh_out_dir("timeline");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.json");
    let (_, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "realtime",
        "--placement",
        "split",
        "--ts",
        "200e-6",
        "--overrun",
        "catch-up",
        "--cycles",
        "3000",
        "--inject",
        "stall:control@2500:5ms",
        "--timeline",
        path.to_str().unwrap(),
        "--timeline-periods",
        "1000",
    ]);
    // the run may fail (a busy machine can miss every deadline), but its outputs are written
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}: {err}"));
    let v: Value = serde_json::from_str(&text).expect("the timeline parses");
    let ev = events(&v);
    // a named track per worker, by its nodes and core
    let names: HashMap<u64, &str> = ev
        .iter()
        .filter(|e| e["ph"] == "M" && e["name"] == "thread_name")
        .map(|e| {
            (
                e["tid"].as_u64().unwrap(),
                e["args"]["name"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    let control = *names
        .iter()
        .find(|(_, n)| n.contains("control+dac"))
        .expect("the control board's track")
        .0;
    let plant = *names
        .iter()
        .find(|(_, n)| n.contains("plant+encoder"))
        .expect("the plant's track")
        .0;
    assert!(names.values().all(|n| n.contains("core ")), "{names:?}");
    let (periods, steps) = spans_inside_their_periods(ev);
    assert!(periods >= 2 * 900, "{periods} periods");
    assert!(steps >= 4 * 900, "{steps} steps");
    // flows: one send and one receipt per frame (a busy machine makes boards give up on late inputs,
    // which then join no flow), the same sample, on another track across workers
    let mut flows: HashMap<u64, (Option<&Value>, Option<&Value>)> = HashMap::new();

    for e in ev.iter().filter(|e| e["cat"] == "frame") {
        let slot = flows.entry(e["id"].as_u64().unwrap()).or_default();
        match e["ph"].as_str() {
            Some("s") => slot.0 = Some(e),
            Some("f") => slot.1 = Some(e),
            other => panic!("a frame event of phase {other:?}"),
        }
    }
    let mut by_link: HashMap<&str, usize> = HashMap::new();
    for (id, (s, r)) in &flows {
        let (s, r) = (
            s.expect("a send"),
            r.unwrap_or_else(|| panic!("flow {id}: no receipt")),
        );
        assert_eq!(s["args"]["sample"], r["args"]["sample"]);
        let link = s["name"].as_str().unwrap();
        *by_link.entry(link).or_default() += 1;
        let crosses = matches!(link, "encoder->control" | "dac->plant");
        assert_eq!(s["tid"] != r["tid"], crosses, "{link}: {s} -> {r}");
    }
    for link in [
        "plant->encoder",
        "encoder->control",
        "control->dac",
        "dac->plant",
    ] {
        assert!(
            by_link.get(link).copied().unwrap_or(0) > 0,
            "{link}: {by_link:?}"
        );
    }
    // the stall: a gap on the control board's track, in the stalled period
    let gap = ev.iter().find(|e| {
        e["cat"] == "gap"
            && e["tid"] == control
            && (2500..=2502).contains(&e["args"]["period"].as_u64().unwrap())
    });
    let gap = gap.unwrap_or_else(|| panic!("no gap at period 2500 on the control track: {err}"));
    assert!(
        ["own", "os", "host"].contains(&gap["args"]["cause"].as_str().unwrap()),
        "{gap}"
    );
    // the misses it made, on the plant's track, each with its cause
    let misses: Vec<&Value> = ev
        .iter()
        .filter(|e| e["cat"] == "miss" && e["args"]["sample"].as_u64().unwrap() >= 2500)
        .collect();
    assert!(!misses.is_empty(), "no miss after the stall");
    for m in misses {
        assert_eq!(m["tid"], plant);
        let cause = m["args"]["cause"].as_str().unwrap();
        assert!(
            ["own", "own_full_link", "os", "host", "unexplained"].contains(&cause),
            "{m}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--record` with `--timeline`: the stamps are rings of their own beside the taps the recorder drains, so
/// one real-time run writes both, each as it would alone: the record replays bit for bit (the replay's
/// trace.csv is the run's, byte for byte, and so is its tracking), and the timeline parses with every
/// step inside its period and the run's last periods in it.
#[test]
fn one_run_writes_its_record_and_its_timeline() {
    let _serial = common::serial();
    let dir = common::fresh_out_dir("timeline-record");
    std::fs::create_dir_all(&dir).unwrap();
    let (path, rec, run, rep) = (
        dir.join("t.json"),
        dir.join("r.rec"),
        dir.join("run"),
        dir.join("rep"),
    );
    let (_, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "realtime",
        "--placement",
        "split",
        "--ts",
        "200e-6",
        "--cycles",
        "2000",
        "--inject",
        "stall:control@1500:2ms",
        "--record",
        rec.to_str().unwrap(),
        "--timeline",
        path.to_str().unwrap(),
        "--timeline-periods",
        "500",
        "--out",
        run.to_str().unwrap(),
    ]);
    // the run may fail (a busy machine can miss every deadline), but its outputs are written
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}: {err}"));
    assert!(rec.is_file(), "{err}");
    let v: Value = serde_json::from_str(&text).expect("the timeline parses");
    let (periods, steps) = spans_inside_their_periods(events(&v));
    assert!(
        periods >= 2 * 450 && steps >= 4 * 450,
        "{periods} periods, {steps} steps"
    );
    assert_eq!(v["otherData"]["periods"], serde_json::json!([1500, 1999]));
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--replay",
        rec.to_str().unwrap(),
        "--out",
        rep.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let csv = |d: &std::path::Path| std::fs::read(d.join("trace.csv")).unwrap();
    assert_eq!(
        csv(&run),
        csv(&rep),
        "the replay's trace is the run's, byte for byte"
    );
    let tracking = |d: &std::path::Path| -> Value {
        let r: Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap();
        r["tracking"].clone()
    };
    assert_eq!(tracking(&run), tracking(&rep));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--timeline-from P` holds the periods from P on.
#[test]
fn a_timeline_from_a_period_holds_the_periods_from_it() {
    let _serial = common::serial();
    let dir = common::fresh_out_dir("timeline-from");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.json");
    let (_, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "realtime",
        "--ts",
        "200e-6",
        "--cycles",
        "1000",
        "--timeline",
        path.to_str().unwrap(),
        "--timeline-from",
        "100",
        "--timeline-periods",
        "50",
    ]);
    let v: Value = serde_json::from_str(
        &std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}: {err}")),
    )
    .unwrap();
    let ks: Vec<u64> = events(&v)
        .iter()
        .filter(|e| e["ph"] == "X" && e["cat"] != "latch")
        .map(|e| e["args"]["period"].as_u64().unwrap())
        .collect();
    assert!(!ks.is_empty());
    assert!(ks.iter().all(|k| (100..150).contains(k)), "{ks:?}");
    assert_eq!(v["otherData"]["periods"], serde_json::json!([100, 149]));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Bad input is refused before the run, naming the flag and its bound, and writes nothing.
#[test]
fn bad_timeline_input_is_refused_before_the_run() {
    let dir = common::fresh_out_dir("timeline-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let t = dir.join("t.json");
    let t = t.to_str().unwrap();
    let d = dir.to_str().unwrap();
    let cases: [(&[&str], &str); 6] = [
        (
            &["--mode", "lockstep", "--timeline", t],
            "--timeline needs --mode realtime",
        ),
        (
            &[
                "--mode",
                "realtime",
                "--timeline",
                t,
                "--timeline-periods",
                "100001",
            ],
            "--timeline-periods 100001",
        ),
        (
            &[
                "--mode",
                "realtime",
                "--timeline",
                t,
                "--timeline-periods",
                "0",
            ],
            "[1, 100000]",
        ),
        (
            &["--mode", "realtime", "--timeline", d],
            "not a regular file",
        ),
        (
            &["--mode", "realtime", "--timeline", t, "--hlog", t],
            "the same file as",
        ),
        (
            &[
                "--mode",
                "realtime",
                "--cycles",
                "100",
                "--timeline",
                t,
                "--timeline-from",
                "100",
            ],
            "--timeline-from 100",
        ),
    ];
    for (args, want) in cases {
        let mut all = vec!["run"];
        all.extend_from_slice(args);
        let (ok, _, err) = common::deltaloop(&all);
        assert!(!ok, "{args:?} ran");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(
            !std::path::Path::new(t).exists(),
            "{args:?} wrote the timeline"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
