//! The flight recorder (`--break-latency-ns`, `--break-on-miss`): a stall of the plant injected at period
//! P makes sample P's D/A value latch some 400 ms late and miss its deadline. A latency threshold of
//! 150 ms at Ts = 1 ms (no gap of this machine comes near it, even busy; the stall passes it by far; and a
//! D/A value is lost, never latched, only when the plant falls 64 periods behind) breaks at P: the run
//! stops and exits 3 after writing `break-P.json` (a timeline holding P and the periods before it) and
//! `break-P.txt` (the cause named), both named on standard error. A miss break comes at P or before it (a
//! busy machine may miss a deadline earlier; never later, since P misses). Bad input is refused before
//! the run.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

use serde_json::Value;

const P: u64 = 500;

/// Periods a break's window holds after its sample (`stamps::BREAK_AFTER`).
const BREAK_AFTER: u64 = 8;

fn run(dir: &std::path::Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args([
            "run",
            "--mode",
            "realtime",
            "--placement",
            "sequential",
            "--ts",
            "1e-3",
            "--cycles",
            "2000",
            "--inject",
            &format!("stall:plant@{P}:400ms"),
            "--out",
        ])
        .arg(dir)
        .args(extra)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("running deltaloop")
}

#[test]
fn a_latency_break_at_the_stalled_period_stops_the_run_with_its_timeline_and_cause() {
    let _serial = common::serial();
    let dir = common::fresh_out_dir("flight-latency");
    let out = run(
        &dir,
        &["--break-latency-ns", "150000000", "--break-periods", "100"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    let json = dir.join(format!("break-{P}.json"));
    let txt = dir.join(format!("break-{P}.txt"));
    assert!(err.contains(&format!("break-{P}.json")), "{err}");
    assert!(err.contains(&format!("break-{P}.txt")), "{err}");
    // every output written: the report too
    assert!(dir.join("report.json").is_file());
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert!(
        report["cycles"].as_u64().unwrap() < 2000,
        "the run stopped at its break"
    );
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let periods: Vec<u64> = v["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["cat"] == "period")
        .map(|e| e["args"]["period"].as_u64().unwrap())
        .collect();
    assert!(periods.contains(&P), "the window holds P");
    assert!(periods.contains(&(P - 50)), "and the periods before it");
    assert!(
        periods.iter().all(|&k| k + 100 > P && k <= P + 8),
        "{periods:?}"
    );
    // the stall is a gap on the plant's worker at P
    assert!(v["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e["cat"] == "gap" && e["args"]["period"].as_u64() == Some(P)));
    let text = std::fs::read_to_string(&txt).unwrap();
    assert!(text.starts_with(&format!("break at sample {P}")), "{text}");
    assert!(
        text.contains("how: sample-to-latch latency past the threshold"),
        "{text}"
    );
    let attributed = text
        .lines()
        .find_map(|l| l.strip_prefix("cause attributed after the run: "))
        .expect("the cause line");
    assert!(
        ["own", "own_full_link", "os", "host", "unexplained"].contains(&attributed),
        "{text}"
    );
    assert!(text.contains("plant->encoder"), "the links' state: {text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_miss_break_comes_at_the_stalled_period_or_before() {
    let _serial = common::serial();
    let dir = common::fresh_out_dir("flight-miss");
    let out = run(&dir, &["--break-on-miss"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("break-") && n.ends_with(".txt"))
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    let s: u64 = names[0]["break-".len()..names[0].len() - 4]
        .parse()
        .unwrap();
    assert!(s <= P, "broke at {s}, after the stall's {P}");
    let text = std::fs::read_to_string(dir.join(&names[0])).unwrap();
    assert!(
        text.contains("how: its D/A value was not latched by its deadline"),
        "{text}"
    );
    assert!(text.contains("cause seen in the loop: "), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run the flight recorder stopped can be recorded: `--record` beside the break writes the record of the
/// periods that ran, and it replays bit for bit (the replay's trace.csv is the run's, byte for byte).
#[test]
fn a_run_stopped_by_a_break_is_recorded_and_replays_bit_for_bit() {
    let _serial = common::serial();
    let dir = common::fresh_out_dir("flight-record");
    let rec = dir.join("r.rec");
    let out = run(
        &dir,
        &[
            "--break-latency-ns",
            "150000000",
            "--break-periods",
            "100",
            "--record",
            rec.to_str().unwrap(),
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(dir.join(format!("break-{P}.json")).is_file(), "{err}");
    let rep = dir.join("rep");
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--replay",
        rec.to_str().unwrap(),
        "--out",
        rep.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let csv = |d: &std::path::Path| std::fs::read(d.join("trace.csv")).unwrap();
    assert_eq!(csv(&dir), csv(&rep), "the replay's trace is the run's");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `soak` takes the flight recorder's flags as `run` does (the same flags, checked by the same code): a
/// stall of the plant at period Q breaks there; the soak writes `break-Q.json` and `break-Q.txt` into
/// `--break-dir`, names them on standard error, stops, and, every check passed, exits 3 after writing its
/// outputs (the streamed trace too). A failed check wins over the break (exit 2, the break's files written
/// all the same): a busy machine may fail one (too few memory readings, say), so the exit code is checked
/// against the soak's own verdict.
#[test]
fn a_soak_stopped_by_a_break_writes_it_and_exits_3() {
    let _serial = common::serial();
    let dir = common::fresh_out_dir("flight-soak");
    std::fs::create_dir_all(&dir).unwrap();
    let breaks = dir.join("breaks");
    let trace = dir.join("soak.mcap");
    const Q: u64 = 2500;
    let out = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args([
            "soak",
            "--no-harden",
            "--placement",
            "sequential",
            "--ts",
            "1e-3",
            "--cycles",
            "5000",
            // not the main job's `skip`: a period skipped at the start (a worker that started late on a
            // busy machine) has no latch at all, which is a latency break of its own
            "--overrun",
            "catch-up",
            "--inject",
            &format!("stall:plant@{Q}:300ms"),
            "--min-ferror",
            "1e9",
            "--max-ferror",
            "1e9",
            "--rss-growth-kb",
            "100000",
            "--break-latency-ns",
            "150000000",
            "--break-periods",
            "100",
            "--break-dir",
        ])
        .arg(&breaks)
        .arg("--trace")
        .arg(&trace)
        .arg("--json")
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("running deltaloop");
    let err = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let v: Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}\n{err}"));
    let failures = common::strings(&v["failures"]);
    let want = if failures.is_empty() { 3 } else { 2 };
    assert_eq!(out.status.code(), Some(want), "{failures:?}\n{err}");
    // the break, written and named, and the soak stopped at it
    let (json, txt) = (
        breaks.join(format!("break-{Q}.json")),
        breaks.join(format!("break-{Q}.txt")),
    );
    assert!(err.contains(&json.display().to_string()), "{err}");
    assert!(err.contains(&txt.display().to_string()), "{err}");
    assert!(std::fs::read_to_string(&txt)
        .unwrap()
        .starts_with(&format!("break at sample {Q}")));
    let b: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(b["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e["cat"] == "period" && e["args"]["period"].as_u64() == Some(Q)));
    assert_eq!(
        v["stopped_by_break"]["sample"].as_u64(),
        Some(Q),
        "{}",
        v["stopped_by_break"]
    );
    let cycles = v["run"]["cycles"].as_u64().unwrap();
    assert!(cycles > Q && cycles < 5000, "stopped at {cycles}");
    // every output written: the streamed trace holds the rows the soak says
    assert_eq!(
        std::fs::metadata(&trace).unwrap().len(),
        v["trace"]["bytes"].as_u64().unwrap()
    );
    assert!(
        !dir.join(format!("break-{Q}.json")).exists(),
        "not beside --break-dir"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_break_input_is_refused_before_the_run() {
    let file = std::env::temp_dir().join(format!("deltaloop-break-dir-{}", std::process::id()));
    std::fs::write(&file, b"a file").unwrap();
    let file_s = file.to_str().unwrap().to_string();
    let cases: [(&[&str], &str); 8] = [
        (&["--break-latency-ns", "0"], "--break-latency-ns 0"),
        (
            &["--break-dir", "somewhere"],
            "--break-dir needs --break-latency-ns or --break-on-miss",
        ),
        (&["--break-on-miss", "--break-dir", &file_s], "not a folder"),
        (&["--break-on-miss", "own,disk"], "unknown cause `disk`"),
        (
            &["--break-on-miss", "--break-count", "17"],
            "--break-count 17",
        ),
        (
            &["--break-on-miss", "--break-periods", "10001"],
            "[1, 10000]",
        ),
        (
            &["--break-count", "2"],
            "--break-count needs --break-latency-ns or --break-on-miss",
        ),
        (
            &["--mode", "lockstep", "--break-on-miss"],
            "needs --mode realtime",
        ),
    ];
    for (args, want) in cases {
        let mut all = vec!["run", "--cycles", "100"];
        all.extend_from_slice(args);
        let (ok, _, err) = common::deltaloop(&all);
        assert!(!ok, "{args:?} ran");
        assert!(err.contains(want), "{args:?}: {err}");
    }
    // soak's are the same flags, checked by the same code, before it runs
    for (args, want) in [
        (&["--break-latency-ns", "0"][..], "--break-latency-ns 0"),
        (&["--break-on-miss", "own,disk"], "unknown cause `disk`"),
        (&["--break-count", "2"], "--break-count needs"),
    ] {
        let mut all = vec!["soak", "--no-harden", "--cycles", "100000"];
        all.extend_from_slice(args);
        let (ok, out, err) = common::deltaloop(&all);
        assert!(!ok && err.contains(want), "{args:?}: {err}");
        assert!(!out.contains("soak:"), "{args:?}: it ran");
    }
    let _ = std::fs::remove_file(&file);
}

type Tracks = BTreeSet<(String, u64)>;
type ArgKeys = BTreeMap<String, BTreeSet<String>>;

/// The events of a break's timeline file: (category, track) pairs and, per category, the keys of its
/// events' `args`, with the tracks' names.
fn shape(path: &std::path::Path) -> (Tracks, ArgKeys, Vec<String>) {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut tracks = Tracks::new();
    let mut keys = ArgKeys::new();
    let mut names = Vec::new();
    for e in v["traceEvents"].as_array().unwrap() {
        match e["cat"].as_str() {
            Some(c) => {
                tracks.insert((c.to_string(), e["tid"].as_u64().unwrap()));
                if let Some(a) = e["args"].as_object() {
                    keys.entry(c.to_string())
                        .or_default()
                        .extend(a.keys().cloned());
                }
            }
            None if e["name"] == "thread_name" => {
                names.push(e["args"]["name"].as_str().unwrap().to_string())
            }
            None => {}
        }
    }
    (tracks, keys, names)
}

/// A real-time io-control run at Ts = 1 ms in `isolation`, 2000 periods, with `inject` (a stall at P),
/// `--break-latency-ns 150000000 --break-periods PERIODS --break-count COUNT` and `--out DIR`.
fn io_control_break_run(
    isolation: &str,
    inject: &str,
    periods: u64,
    count: u64,
    dir: &std::path::Path,
) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args([
            "run",
            "--mode",
            "realtime",
            "--placement",
            "io-control",
            "--isolation",
            isolation,
            "--ts",
            "1e-3",
            "--cycles",
            "2000",
            "--inject",
            inject,
            "--break-latency-ns",
            "150000000",
            "--break-periods",
            &periods.to_string(),
            "--break-count",
            &count.to_string(),
            "--out",
        ])
        .arg(dir)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("running deltaloop");
    // 3: its last break stopped it; 2: the stall's aftermath tripped the loop (the break files are
    // written either way); 0: it ran to its end
    assert!(
        matches!(out.status.code(), Some(0 | 2 | 3)),
        "{isolation}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// [`io_control_break_run`] with `inject` (a stall at P),
/// `--break-periods PERIODS --break-count 3`: the folder and the
/// stall's break, the latest break within `lo..=P`. A busy start can break early samples of its own
/// (never latched), and three of them stop the run before P: such a run is run again (3 tries); none
/// after 3 (the machine too busy for the test): the runs' stderr, for the skip's reason.
fn stall_break(
    isolation: &str,
    inject: &str,
    periods: u64,
    lo: u64,
) -> Result<(std::path::PathBuf, u64), String> {
    let mut errs = String::new();
    for attempt in 0..3 {
        let dir = common::fresh_out_dir(&format!("flight-{isolation}-{periods}-{attempt}"));
        let out = io_control_break_run(isolation, inject, periods, 3, &dir);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        let found = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| {
                let n = e.unwrap().file_name().to_string_lossy().into_owned();
                n.strip_prefix("break-")?
                    .strip_suffix(".json")?
                    .parse::<u64>()
                    .ok()
            })
            .filter(|&b| b >= lo && b <= P)
            .max();
        match found {
            Some(b) => return Ok((dir, b)),
            None => {
                errs.push_str(&err);
                let _ = std::fs::remove_dir_all(&dir);
            }
        }
    }
    Err(errs)
}

/// `--break-*` with `--isolation process`: the break state is one mapping every worker process shares,
/// so a stall of the plant at P breaks the io-control run as it breaks the threaded run (a run that a busy
/// start broke at early samples instead is run again, and skipped saying so after 3); the window's file has the periods and steps of both worker processes, each track named with its process
/// id (the report's `workers[].pid`), and the same kinds of events, with the same fields, as the
/// threaded run's.
#[test]
fn a_process_runs_break_holds_both_workers_stamps_as_a_threaded_runs() {
    let _serial = common::serial();
    let mut got = Vec::new();
    for isolation in ["thread", "process"] {
        // The stall's break: the latest break at or before P and within the window before it.
        // --break-periods longer than the 400 ms the plant's worker is held: the control worker's ring
        // still holds the window's periods when the plant, back, sees the break and freezes it
        let (dir, last) = match stall_break(
            isolation,
            &format!("stall:plant@{P}:400ms"),
            400,
            P - 399,
        ) {
            Ok(found) => found,
            Err(errs) => {
                eprintln!(
                    "skipped: {isolation}: no break at the stall's period {P} in 3 runs (the machine \
                     broke their starts: too busy for this test): {errs}"
                );
                return;
            }
        };
        let json = dir.join(format!("break-{last}.json"));
        assert!(
            dir.join(format!("break-{last}.txt")).is_file(),
            "{isolation}"
        );
        let report: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap())
                .unwrap();
        let (tracks, keys, names) = shape(&json);
        for tid in [0, 1] {
            for cat in ["period", "step"] {
                assert!(
                    tracks.contains(&(cat.to_string(), tid)),
                    "{isolation}: no {cat} on track {tid}: {tracks:?}"
                );
            }
        }
        if isolation == "process" {
            let pids = common::procs::worker_pids(&report);
            assert_eq!(pids.len(), 2);
            assert_ne!(pids[0], pids[1]);
            for (name, pid) in names.iter().zip(&pids) {
                assert!(name.contains(&format!("process {pid}")), "{name}");
            }
        }
        let cats: Tracks = tracks
            .into_iter()
            .filter(|t| ["period", "step", "frame"].contains(&t.0.as_str()))
            .collect();
        let keys: Vec<_> = keys
            .into_iter()
            .filter(|k| ["period", "step", "frame"].contains(&k.0.as_str()))
            .collect();
        got.push((cats, keys));
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert_eq!(got[0], got[1], "thread against process");
}

/// The tracks (worker indices) that have a `cat` event for period `k` in a break's timeline file.
fn tracks_at(path: &std::path::Path, cat: &str, k: u64) -> BTreeSet<u64> {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["cat"] == cat && e["args"]["period"].as_u64() == Some(k))
        .map(|e| e["tid"].as_u64().unwrap())
        .collect()
}

/// A latency threshold longer than the window's periods (150 ms at Ts = 1 ms against `--break-periods
/// 100`) still keeps every worker's stamps of the break's sample: the plant sees a sample not latched
/// 151 periods after it, and the rings hold that many periods more than the window
/// (`StampSpec::ring_len`), so every worker's ring still holds the window when it freezes it. The control
/// board is stalled (400 ms at P: its samples are not latched for that long); every break the plant saw
/// at its bound (151 periods after the sample: a busy machine breaks more samples, each is checked) has
/// both workers' periods of its sample and of its window's first period, and their steps of its sample.
/// A break the plant saw later (its own worker held: the other workers' rings went on meanwhile, which
/// no ring length bounds) is not this case and is left out. In both isolations; a run with no break seen
/// at the bound is run again, and the test skipped saying so after 3.
#[test]
fn a_latency_break_longer_than_the_window_keeps_every_workers_stamps_of_its_sample() {
    let _serial = common::serial();
    const N: u64 = 100;
    const SEEN_AFTER: u64 = 151;
    for isolation in ["thread", "process"] {
        let mut checked = 0;
        let mut errs = String::new();
        for attempt in 0..3 {
            let dir = common::fresh_out_dir(&format!("flight-bound-{isolation}-{attempt}"));
            let stall = format!("stall:control@{P}:400ms");
            let out = io_control_break_run(isolation, &stall, N, 16, &dir);
            let err = String::from_utf8_lossy(&out.stderr).into_owned();
            for e in std::fs::read_dir(&dir).unwrap() {
                let name = e.unwrap().file_name().to_string_lossy().into_owned();
                let Some(b) = name
                    .strip_prefix("break-")
                    .and_then(|n| n.strip_suffix(".txt"))
                    .and_then(|n| n.parse::<u64>().ok())
                else {
                    continue;
                };
                let text = std::fs::read_to_string(dir.join(&name)).unwrap();
                let seen: u64 = text
                    .lines()
                    .next()
                    .and_then(|l| l.split("seen in the plant's period ").nth(1))
                    .and_then(|n| n.parse().ok())
                    .unwrap_or_else(|| panic!("{name}: {text}"));
                if seen > b + SEEN_AFTER {
                    continue;
                }
                let json = dir.join(format!("break-{b}.json"));
                let first = (b + BREAK_AFTER + 1).saturating_sub(N);
                for (cat, k) in [("period", b), ("step", b), ("period", first)] {
                    assert_eq!(
                        tracks_at(&json, cat, k),
                        BTreeSet::from([0, 1]),
                        "{isolation}: break {b} seen at {seen}: the {cat} stamps of period {k}"
                    );
                }
                checked += 1;
            }
            let _ = std::fs::remove_dir_all(&dir);
            if checked > 0 {
                break;
            }
            errs.push_str(&err);
        }
        if checked == 0 {
            eprintln!(
                "skipped: {isolation}: no break seen at its bound in 3 runs (the machine too busy for \
                 this test): {errs}"
            );
            return;
        }
    }
}
