//! The outputs of a process run (`--isolation process`) that its stages' taps feed: `--record` and the
//! streamed MCAP trace, the taps memfd rings the parent drains (`runtime::process::taps`). A lockstep
//! record of a process run holds the threaded lockstep record's events, source by source; a real-time
//! process run's record replays as a threaded one's does; a process run's MCAP trace reads back with every
//! period's messages. The binary cargo built runs them (`CARGO_BIN_EXE_deltaloop`: the workers are that
//! executable started again). No timing is asserted.

mod common;

use common::procs::scratch;
use common::run_json;
use std::collections::BTreeMap;
use std::path::Path;

use deltaloop::cli::replay::replay_file;
use deltaloop::cli::soak::SOAK_MIN_READINGS;
use deltaloop::runtime::capture::record::{Ev, Reader};

/// Runs a real-time deltaloop run with `args` and gives its JSON report: a busy machine may fail the
/// run (misses, a trip), which writes its report and outputs all the same; any other error fails.
fn realtime_json(args: &[&str]) -> serde_json::Value {
    let (ok, out, err) = common::deltaloop(args);
    assert!(
        ok || err.contains("the run failed"),
        "deltaloop {args:?}: {err}"
    );
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"))
}

/// Every event of a record, source by source, and its header.
fn events(path: &Path) -> (deltaloop::runtime::capture::record::Header, [Vec<Ev>; 4]) {
    let mut r = Reader::open(path).unwrap();
    let mut all: [Vec<Ev>; 4] = Default::default();
    for (src, v) in all.iter_mut().enumerate() {
        while let Some(ev) = r.next(src).unwrap() {
            v.push(ev);
        }
    }
    (r.header.clone(), all)
}

/// A lockstep `--record` of a process run holds, source by source, the events of the threaded lockstep
/// record of the same scenario and placement, and replays as it does. What legitimately differs: the
/// header's scenario names the isolation (`isolation = "process"`) and its argv the flags; and the bytes
/// of the file, since the blocks are cut where the recorder found the rings when it drained them.
#[test]
fn a_lockstep_process_record_holds_the_threaded_records_events() {
    let d = scratch("lockstep");
    for placement in ["io-control", "split"] {
        let mut files = Vec::new();
        for isolation in ["thread", "process"] {
            let rec = d.join(format!("{placement}-{isolation}.rec"));
            let v = run_json(&[
                "run",
                "--mode",
                "lockstep",
                "--placement",
                placement,
                "--cycles",
                "3000",
                "--isolation",
                isolation,
                "--record",
                rec.to_str().unwrap(),
                "--json",
            ]);
            assert_eq!(v["isolation"], isolation);
            files.push((rec, v));
        }
        let (h_t, ev_t) = events(&files[0].0);
        let (h_p, ev_p) = events(&files[1].0);
        for src in 0..4 {
            assert!(!ev_t[src].is_empty(), "{placement}: source {src} recorded");
            assert_eq!(
                ev_t[src].len(),
                ev_p[src].len(),
                "{placement}: source {src}'s events"
            );
            assert!(
                ev_t[src] == ev_p[src],
                "{placement}: source {src}'s events differ"
            );
        }
        let without_isolation = |toml: &str| -> String {
            toml.lines()
                .filter(|l| !l.trim_start().starts_with("isolation"))
                .collect::<Vec<_>>()
                .join("\n")
        };
        assert!(h_p.scenario_toml.contains("isolation = \"process\""));
        assert_eq!(
            without_isolation(&h_t.scenario_toml),
            without_isolation(&h_p.scenario_toml)
        );
        assert_eq!(
            (
                h_t.ts_ns,
                h_t.cycles,
                &h_t.policy,
                &h_t.placement,
                &h_t.mode
            ),
            (
                h_p.ts_ns,
                h_p.cycles,
                &h_p.policy,
                &h_p.placement,
                &h_p.mode
            )
        );
        let t_t = Reader::open(&files[0].0).unwrap().validate().unwrap();
        let t_p = Reader::open(&files[1].0).unwrap().validate().unwrap();
        assert_eq!(t_t.events, t_p.events, "{placement}: events per source");
        assert_eq!((t_t.lost, t_p.lost), (0, 0));
        assert_eq!(t_t.outcome, t_p.outcome, "{placement}: the outcome");
        // both replay, and to the same end
        let r_t = replay_file(&files[0].0, false).unwrap();
        let r_p = replay_file(&files[1].0, false).unwrap();
        assert!(r_t.report.matches_record && r_p.report.matches_record);
        assert_eq!(
            r_t.report.final_joint_angles.map(f64::to_bits),
            r_p.report.final_joint_angles.map(f64::to_bits)
        );
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// A real-time process run's record replays bit for bit, as a threaded one's does: the replay's trace
/// is the run's row for row, and its tracking error, final joint angles and D/A codes, periods and steps
/// the run's.
#[test]
fn a_realtime_process_record_replays_the_run() {
    let _serial = common::serial();
    let d = scratch("realtime");
    for placement in ["io-control", "split"] {
        let rec = d.join(format!("{placement}.rec"));
        let csv = d.join(format!("{placement}.csv"));
        let v = realtime_json(&[
            "run",
            "--mode",
            "realtime",
            "--placement",
            placement,
            "--cycles",
            "4000",
            "--isolation",
            "process",
            "--record",
            rec.to_str().unwrap(),
            "--trace",
            csv.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(v["isolation"], "process");
        let r = replay_file(&rec, true).unwrap();
        let rep = &r.report;
        assert!(rep.matches_record, "{placement}: the trailer's outcome");
        let f3 = |x: &serde_json::Value| -> [u64; 3] {
            let a = x.as_array().unwrap();
            [0, 1, 2].map(|i| a[i].as_f64().unwrap().to_bits())
        };
        assert_eq!(
            f3(&v["tracking"]["max_abs_error_counts"]),
            rep.max_abs_error_counts.map(f64::to_bits),
            "{placement}: tracking error"
        );
        let codes: Vec<i64> = v["final_dac_codes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_i64().unwrap())
            .collect();
        assert_eq!(
            codes,
            rep.final_dac_codes.map(i64::from).to_vec(),
            "{placement}: final codes"
        );
        assert_eq!(v["cycles"].as_u64(), Some(rep.periods));
        for (i, n) in ["plant", "encoder", "control", "dac"].iter().enumerate() {
            assert_eq!(
                v["steps"][n].as_u64(),
                Some(rep.steps[i]),
                "{placement}: {n} steps"
            );
        }
        // the replay's trace is the run's, row for row (the CSV's numbers read back to the same bits)
        let rows = r.trace.as_ref().unwrap();
        let text = std::fs::read_to_string(&csv).unwrap();
        let csv_rows: Vec<&str> = text.lines().skip(1).collect();
        assert_eq!(csv_rows.len(), rows.rows.len(), "{placement}: trace rows");
        for (line, row) in csv_rows.iter().zip(&rows.rows) {
            let period: u64 = line.split(',').next().unwrap().parse().unwrap();
            assert_eq!(period, row.period, "{placement}: {line}");
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// The (topic, message as JSON) of every message in `path`.
fn messages(path: &Path) -> Vec<(String, serde_json::Value)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.channel.topic.clone(),
                serde_json::from_slice(&m.data).unwrap(),
            )
        })
        .collect()
}

/// The independent Python reader (`tests/scripts/check_mcap.py`) reads `path`, or the test says why it
/// skipped it (as `tests/trace_mcap.rs` does).
fn python_reads(path: &Path, rows: usize, total: usize) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/check_mcap.py");
    match std::process::Command::new("python3")
        .arg(&script)
        .arg(path)
        .arg(rows.to_string())
        .arg(total.to_string())
        .arg("{}")
        .output()
    {
        Err(e) => eprintln!("skipped the Python mcap reader: python3 does not run ({e})"),
        Ok(o) if o.status.code() == Some(77) => eprintln!(
            "skipped the Python mcap reader: {}",
            String::from_utf8_lossy(&o.stdout)
        ),
        Ok(o) => {
            let said = String::from_utf8_lossy(&o.stdout);
            assert!(
                o.status.success(),
                "the Python reader: {said}{}",
                String::from_utf8_lossy(&o.stderr)
            );
            assert!(said.contains(&format!("ok {total} messages")), "{said}");
        }
    }
}

/// A lockstep process run's streamed MCAP trace (`run --trace F.mcap`) has every period's messages: the
/// joints' rows of every period, in order, with the values of the threaded run's; each board's steps
/// and each link's hops as many as the threaded run's (their times are the run's own); the Python reader
/// reads it.
#[test]
fn a_process_runs_mcap_trace_has_every_periods_messages() {
    let d = scratch("mcap");
    let cycles = 2000u64;
    let mut got = Vec::new();
    for isolation in ["thread", "process"] {
        let path = d.join(format!("{isolation}.mcap"));
        let v = run_json(&[
            "run",
            "--mode",
            "lockstep",
            "--placement",
            "io-control",
            "--cycles",
            &cycles.to_string(),
            "--isolation",
            isolation,
            "--trace",
            path.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(v["isolation"], isolation);
        got.push((path, messages(&d.join(format!("{isolation}.mcap")))));
    }
    let count = |msgs: &[(String, serde_json::Value)]| {
        let mut c: BTreeMap<String, usize> = BTreeMap::new();
        for m in msgs {
            *c.entry(m.0.clone()).or_default() += 1;
        }
        c
    };
    let (c_t, c_p) = (count(&got[0].1), count(&got[1].1));
    assert_eq!(c_t, c_p, "the messages per topic");
    for j in 1..=3 {
        let topic = format!("/joint{j}");
        let joint = |msgs: &[(String, serde_json::Value)]| -> Vec<serde_json::Value> {
            msgs.iter()
                .filter(|m| m.0 == topic)
                .map(|m| m.1.clone())
                .collect()
        };
        let (a, b) = (joint(&got[0].1), joint(&got[1].1));
        assert_eq!(a.len() as u64, cycles, "{topic}: a row per period");
        let periods: Vec<u64> = b.iter().map(|m| m["period"].as_u64().unwrap()).collect();
        assert!(periods.windows(2).all(|w| w[0] < w[1]), "{topic} in order");
        assert!(a == b, "{topic}: the values of the threaded run's");
    }
    // the per-period channels the stages' taps feed, from both processes
    for topic in [
        "/board/plant/step",
        "/board/encoder/step",
        "/board/control/step",
        "/board/dac/step",
        "/link/encoder_control/frame",
        "/link/control_dac/frame",
        "/plant/latch",
    ] {
        let n = c_p.get(topic).copied().unwrap_or(0) as u64;
        assert!(
            n + 1 >= cycles,
            "{topic}: {n} messages for {cycles} periods"
        );
    }
    python_reads(&got[1].0, cycles as usize, got[1].1.len());
    std::fs::remove_dir_all(&d).unwrap();
}

/// `soak --trace F.mcap --isolation process`: the trace streamed from the worker processes holds what the
/// soak's report says it wrote, and the report gives each worker process's resident memory (by pid, read
/// by the parent) beside the parent's.
#[test]
fn a_process_soaks_streamed_trace_holds_what_its_report_says() {
    let _serial = common::serial();
    let d = scratch("soak");
    let path = d.join("soak.mcap");
    let (_, out, err) = common::deltaloop(&[
        "soak",
        "--no-harden",
        "--isolation",
        "process",
        "--placement",
        "io-control",
        "--cycles",
        "40000",
        "--ts",
        "1e-4",
        "--trace",
        path.to_str().unwrap(),
        "--rss-growth-kb",
        "100000",
        "--json",
    ]);
    // a busy machine may fail the soak's own checks; the trace is written all the same
    let v: serde_json::Value =
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
    let t = &v["trace"];
    let n = |k: &str| t[k].as_u64().unwrap_or_else(|| panic!("{k}: {t}"));
    assert_eq!(std::fs::metadata(&path).unwrap().len(), n("bytes"), "{t}");
    assert!(n("rows_written") > 0, "{t}");
    assert!(n("rows_written") + n("rows_lost_ring_full") + n("rows_past_size_bound") <= 40000);
    let msgs = messages(&path);
    assert_eq!(msgs.len() as u64, n("messages"), "{t}");
    for j in 1..=3 {
        let rows = msgs.iter().filter(|m| m.0 == format!("/joint{j}")).count() as u64;
        assert_eq!(rows, n("rows_written"), "/joint{j}");
    }
    assert!(msgs.iter().any(|m| m.0 == "/board/control/step_time"));
    // the resident memory of each worker process, read by the parent, beside its own
    let pids = common::procs::worker_pids(&v["run"]);
    let workers = v["rss"]["workers"].as_array().unwrap();
    assert_eq!(
        workers
            .iter()
            .map(|w| w["pid"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        pids,
        "{}",
        v["rss"]
    );
    let failures = common::strings(&v["failures"]);
    for w in workers {
        // The parent takes a reading a second at most, from its CLI thread: on a busy machine that thread
        // may take fewer than the soak needs, which the soak then reports as a failure naming the pid.
        let readings = w["readings"].as_u64().unwrap();
        if readings < SOAK_MIN_READINGS {
            let says = format!(
                "reading(s) of worker process {}'s resident memory",
                w["pid"]
            );
            assert!(
                failures.iter().any(|f| f.contains(&says)),
                "{w}: {failures:?}"
            );
            eprintln!("worker memory not checked: the machine was busy ({w})");
            continue;
        }
        assert!(w["start_kb"].as_u64().unwrap() > 0, "{w}");
        assert!(w["max_kb"].as_u64() >= w["start_kb"].as_u64(), "{w}");
    }
    if v["rss"]["readings"].as_u64().unwrap() > 0 {
        assert!(v["rss"]["start_kb"].as_u64().unwrap() > 0, "{}", v["rss"]);
    } else {
        assert!(failures
            .iter()
            .any(|f| f.contains("reading(s) of resident memory")));
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// `--timeline` of a real-time process run: the file parses; its tracks are the two worker processes
/// (each named by its nodes and its process id, the report's `workers[].pid`); each has its periods and
/// the steps of its own stages only; every step lies inside its worker's period; the flows join a send
/// on one process's track to its receipt on the other's. Behaviour only, no timing.
#[test]
fn a_process_runs_timeline_has_a_track_per_worker_process() {
    let _serial = common::serial();
    let d = scratch("timeline");
    let path = d.join("t.json");
    let v = realtime_json(&[
        "run",
        "--mode",
        "realtime",
        "--placement",
        "io-control",
        "--cycles",
        "4000",
        "--isolation",
        "process",
        "--timeline",
        path.to_str().unwrap(),
        "--timeline-periods",
        "500",
        "--json",
    ]);
    let pids = common::procs::worker_pids(&v);
    assert_eq!(pids.len(), 2);
    assert_ne!(pids[0], pids[1], "two processes");
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap())
        .expect("the timeline parses");
    let ev = t["traceEvents"].as_array().unwrap();
    let names: BTreeMap<u64, String> = ev
        .iter()
        .filter(|e| e["ph"] == "M" && e["name"] == "thread_name")
        .map(|e| {
            (
                e["tid"].as_u64().unwrap(),
                e["args"]["name"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    for (tid, pid) in pids.iter().enumerate() {
        let name = &names[&(tid as u64)];
        assert!(name.contains(&format!("process {pid}")), "{name}");
    }
    assert!(names[&0].contains("plant+encoder+dac"), "{}", names[&0]);
    assert!(names[&1].contains("control"), "{}", names[&1]);
    // periods on both tracks, and each step on the track of the process that holds its stage, inside
    // one of that track's periods
    let mut periods: BTreeMap<(u64, u64), (f64, f64)> = BTreeMap::new();
    for e in ev.iter().filter(|e| e["ph"] == "X" && e["cat"] == "period") {
        let ts = e["ts"].as_f64().unwrap();
        periods.insert(
            (
                e["tid"].as_u64().unwrap(),
                e["args"]["period"].as_u64().unwrap(),
            ),
            (ts, ts + e["dur"].as_f64().unwrap()),
        );
    }
    for tid in 0..2u64 {
        let n = periods.keys().filter(|k| k.0 == tid).count();
        assert!(n > 100, "track {tid}: {n} periods");
    }
    let mut steps = [0usize; 2];
    for s in ev.iter().filter(|e| e["ph"] == "X" && e["cat"] == "step") {
        let tid = s["tid"].as_u64().unwrap();
        let name = s["name"].as_str().unwrap();
        assert_eq!(tid, u64::from(name == "control"), "{s}");
        let p = periods
            .get(&(tid, s["args"]["period"].as_u64().unwrap()))
            .unwrap_or_else(|| panic!("no period for {s}"));
        let ts = s["ts"].as_f64().unwrap();
        assert!(
            ts + 1e-3 >= p.0 && ts + s["dur"].as_f64().unwrap() <= p.1 + 1e-3,
            "{s} {p:?}"
        );
        steps[tid as usize] += 1;
    }
    assert!(steps[0] > 100 && steps[1] > 100, "{steps:?}");
    // each flow of a link between the processes starts on its sender's track and ends on its
    // receiver's (how many frames came in time is the machine's business, not asserted)
    let starts: BTreeMap<(String, u64), u64> = ev
        .iter()
        .filter(|e| e["ph"] == "s")
        .map(|e| {
            (
                (
                    e["name"].as_str().unwrap().to_string(),
                    e["id"].as_u64().unwrap(),
                ),
                e["tid"].as_u64().unwrap(),
            )
        })
        .collect();
    for e in ev.iter().filter(|e| e["ph"] == "f") {
        let name = e["name"].as_str().unwrap().to_string();
        let from = starts
            .get(&(name.clone(), e["id"].as_u64().unwrap()))
            .unwrap_or_else(|| panic!("no start for {e}"));
        let to = e["tid"].as_u64().unwrap();
        match name.as_str() {
            "encoder->control" => assert_eq!((*from, to), (0, 1), "{e}"),
            "control->dac" => assert_eq!((*from, to), (1, 0), "{e}"),
            _ => assert_eq!((*from, to), (0, 0), "{e}"),
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// `--plant replay:FILE` with process isolation: the plant's worker process gets the counts in its job,
/// and a lockstep controller-only process run writes the threaded one's trace byte for byte, under both
/// two-worker placements.
#[test]
fn a_controller_only_process_run_is_the_threaded_one() {
    let d = scratch("plant");
    let recorded = d.join("recorded.csv");
    run_json(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "1500",
        "--scheme",
        "pid",
        "--trace",
        recorded.to_str().unwrap(),
        "--json",
    ]);
    // the counts of another controller's run: replayed, they give other commands than the simulated
    // plant does
    let plant = format!("replay:{}", recorded.display());
    for placement in ["io-control", "split"] {
        let mut traces = Vec::new();
        for isolation in ["thread", "process"] {
            let t = d.join(format!("{placement}-{isolation}.csv"));
            let v = run_json(&[
                "run",
                "--mode",
                "lockstep",
                "--placement",
                placement,
                "--cycles",
                "1500",
                "--isolation",
                isolation,
                "--plant",
                &plant,
                "--trace",
                t.to_str().unwrap(),
                "--json",
            ]);
            assert_eq!(v["isolation"], isolation);
            traces.push(std::fs::read(&t).unwrap());
        }
        let sim = d.join(format!("{placement}-sim.csv"));
        run_json(&[
            "run",
            "--mode",
            "lockstep",
            "--placement",
            placement,
            "--cycles",
            "1500",
            "--isolation",
            "process",
            "--trace",
            sim.to_str().unwrap(),
            "--json",
        ]);
        assert!(traces[0].len() > 1000, "{placement}: a trace");
        assert!(traces[0] == traces[1], "{placement}: the traces differ");
        assert!(
            std::fs::read(&sim).unwrap() != traces[1],
            "{placement}: the replay was not used"
        );
    }
    std::fs::remove_dir_all(&d).unwrap();
}
