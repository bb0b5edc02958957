//! `run --trace FILE.mcap`: the trace as MCAP. The `mcap` crate's reader reads every message back and its
//! values are the CSV trace's of the same lockstep run (`--out DIR` writes that run's trace.csv); the
//! independent Python reader (`tests/scripts/check_mcap.py`, `pip install mcap`) checks the channels, the
//! schemas and the message count, or the test says why it skipped it. A replay's MCAP trace holds the
//! run's joint messages.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

/// The (topic, message as JSON, log time) of every message in `path`.
fn messages(path: &Path) -> Vec<(String, serde_json::Value, u64)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            let schema = m
                .channel
                .schema
                .as_ref()
                .expect("every channel has a schema");
            assert_eq!(schema.encoding, "jsonschema", "{}", m.channel.topic);
            assert_eq!(m.channel.message_encoding, "json");
            (
                m.channel.topic.clone(),
                serde_json::from_slice(&m.data).unwrap(),
                m.log_time,
            )
        })
        .collect()
}

/// The independent Python reader (`tests/scripts/check_mcap.py`) reads `path` and finds `rows` messages
/// on each joint's channel, `total` in all and each topic of `counts` its count (and in a streamed trace
/// the per-period channels' schemas and timing fields), or the test says why it skipped it.
fn python_reads(path: &Path, rows: usize, total: usize, counts: &BTreeMap<String, usize>) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/check_mcap.py");
    match std::process::Command::new("python3")
        .arg(&script)
        .arg(path)
        .arg(rows.to_string())
        .arg(total.to_string())
        .arg(serde_json::to_string(counts).unwrap())
        .output()
    {
        Err(e) => eprintln!("skipped the Python mcap reader: python3 does not run ({e})"),
        Ok(o) if o.status.code() == Some(77) => {
            eprintln!(
                "skipped the Python mcap reader: {}",
                String::from_utf8_lossy(&o.stdout)
            );
        }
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

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("deltaloop-mcap-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn an_mcap_trace_holds_the_csv_traces_values_and_the_python_reader_reads_it() {
    let d = scratch("lockstep");
    let (mcap_path, out) = (d.join("t.mcap"), d.join("out"));
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--policy",
        "pipelined",
        "--cycles",
        "1500",
        "--inject",
        "stall:control@700:1ms",
        "--trace",
        mcap_path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let csv = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let msgs = messages(&mcap_path);
    let mut per_topic: BTreeMap<&str, usize> = BTreeMap::new();
    for (topic, _, _) in &msgs {
        *per_topic.entry(topic).or_default() += 1;
    }
    for j in 1..=3 {
        let joint: Vec<(&serde_json::Value, u64)> = msgs
            .iter()
            .filter(|m| m.0 == format!("/joint{j}"))
            .map(|m| (&m.1, m.2))
            .collect();
        assert_eq!(joint.len(), rows.len(), "/joint{j}: one message a row");
        for ((m, log_ns), row) in joint.iter().zip(&rows) {
            let f = |k: &str| m[k].as_f64().unwrap();
            assert_eq!(m["period"].as_u64().unwrap().to_string(), row[0]);
            assert_eq!(format!("{:.9}", f("t_s")), row[1], "t_s");
            assert_eq!(
                *log_ns as f64 * 1e-9,
                f("t_s"),
                "log time is the sample instant"
            );
            assert_eq!(
                format!("{:.9e}", f("reference_rad")),
                row[1 + j],
                "/joint{j} reference"
            );
            assert_eq!(
                format!("{:.9e}", f("position_rad")),
                row[4 + j],
                "/joint{j} position"
            );
            assert_eq!(
                format!("{:.9e}", f("command_v")),
                row[7 + j],
                "/joint{j} command"
            );
            let err = (f("reference_rad") - f("position_rad")) * 10_000.0 / std::f64::consts::TAU;
            assert!((f("error_counts") - err).abs() <= 1e-6 * err.abs().max(1.0));
            assert!(m["dac_code"].is_i64());
        }
    }
    // the run's summaries: a step time per board, a hop per link, the events
    for t in [
        "/board/plant/step_time",
        "/board/encoder/step_time",
        "/board/control/step_time",
        "/board/dac/step_time",
        "/link/plant_encoder/hop",
        "/link/dac_plant/hop",
        "/e2e_latency",
    ] {
        assert_eq!(per_topic.get(t), Some(&1), "{t}: {per_topic:?}");
    }
    // per period from the stages' taps (the trace is streamed): each board's step, each latch's latency
    for b in ["encoder", "control", "dac"] {
        let steps: Vec<&serde_json::Value> = msgs
            .iter()
            .filter(|m| m.0 == format!("/board/{b}/step"))
            .map(|m| &m.1)
            .collect();
        // a board steps from the period its first sample reaches it (the pipeline's depth, up to 3)
        assert!(
            steps.len() + 3 >= rows.len(),
            "/board/{b}/step: {}",
            steps.len()
        );
        assert!(steps
            .windows(2)
            .all(|w| w[0]["period"].as_u64() < w[1]["period"].as_u64()));
        assert!(steps
            .iter()
            .all(|s| ["sent", "held", "full", "gone"].contains(&s["output"].as_str().unwrap())));
        // lockstep times its steps and hops too (on the wall clock: they are the only values of the
        // file that differ run to run, and no comparison here or with a replay looks at them)
        assert!(steps
            .iter()
            .all(|s| s["step_ns"].is_u64() && s["hop_ns"].is_u64() == s["input_period"].is_u64()));
    }
    let latches: Vec<(&serde_json::Value, u64)> = msgs
        .iter()
        .filter(|m| m.0 == "/plant/latch")
        .map(|m| (&m.1, m.2))
        .collect();
    assert!(
        latches.len() + 10 >= rows.len(),
        "{} latches",
        latches.len()
    );
    for (l, log_ns) in &latches {
        if let Some(p) = l["sample_period"].as_u64() {
            let at_ns = (l["at_s"].as_f64().unwrap() * 1e9).round() as u64;
            assert_eq!(*log_ns, p * 50_000, "log time is the sample instant");
            assert_eq!(l["latency_ns"].as_u64().unwrap(), at_ns - log_ns, "{l}");
        }
    }
    let events: Vec<&serde_json::Value> = msgs
        .iter()
        .filter(|m| m.0 == "/events")
        .map(|m| &m.1)
        .collect();
    let injected: Vec<_> = events.iter().filter(|e| e["kind"] == "injected").collect();
    assert_eq!(injected.len(), 1, "{events:?}");
    assert!(injected[0]["detail"]
        .as_str()
        .unwrap()
        .contains("stall:control@700"));
    assert!(events.iter().any(|e| e["kind"] == "misses"));

    // the independent reader
    python_reads(&mcap_path, rows.len(), msgs.len(), &BTreeMap::new());
    std::fs::remove_dir_all(&d).unwrap();
}

/// `run --mode realtime --trace FILE.mcap`: per period each step's compute time and each frame's hop,
/// the very values the report's histograms recorded (carried through the taps, not measured again).
/// Every step message has a whole `step_ns`, and a `hop_ns` exactly where the board had an input; each
/// link's `/link/FROM_TO/frame` holds one message per frame its receiver took, as many as the report's
/// `link_counters.L.received` (an injected duplicate included); each node's steps are as many as its
/// histogram's count, and their times, put into a histogram of the report's own bounds (1 ns .. 60 s, 3
/// significant digits), give its p50 exactly; the plain median of the messages is within the
/// histogram's precision of it (3 significant digits: a bucket is at most 1/1024 of its value wide, so
/// within 0.1 %, or 1 ns). Nothing here depends on how fast the machine is; should the writer fall a
/// ring behind (standard error says so), the counts are bounded instead of equal.
#[test]
fn a_real_time_trace_has_each_steps_time_and_each_frames_hop() {
    let _serial = common::serial();
    let d = scratch("times");
    let path = d.join("rt.mcap");
    let (_, out, err) = common::deltaloop(&[
        "run",
        "--mode",
        "realtime",
        "--placement",
        "io-control",
        "--ts",
        "200e-6",
        "--cycles",
        "3000",
        "--inject",
        "duplicate:plant@1000",
        "--min-ferror",
        "1e9",
        "--max-ferror",
        "1e9",
        "--trace",
        path.to_str().unwrap(),
        "--json",
    ]);
    // a busy machine may fail the run (every deadline missed); its outputs are written all the same
    let report: serde_json::Value =
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
    let lost = err.contains("lost to a full ring");
    let msgs = messages(&path);
    let on = |topic: String| -> Vec<&serde_json::Value> {
        msgs.iter().filter(|m| m.0 == topic).map(|m| &m.1).collect()
    };
    let mut counts = BTreeMap::new();
    for node in ["plant", "encoder", "control", "dac"] {
        let steps = on(format!("/board/{node}/step"));
        let hist = &report["nodes"][node];
        let count = hist["count"].as_u64().unwrap() as usize;
        if lost {
            assert!(steps.len() <= count, "{node}: {} > {count}", steps.len());
        } else {
            assert_eq!(steps.len(), count, "{node}: a step message per step timed");
            counts.insert(format!("/board/{node}/step"), count);
        }
        let times: Vec<u64> = steps
            .iter()
            .map(|s| {
                s["step_ns"]
                    .as_u64()
                    .unwrap_or_else(|| panic!("{node}: {s}"))
            })
            .collect();
        if node != "plant" {
            for s in &steps {
                assert_eq!(
                    s["hop_ns"].is_u64(),
                    s["input_period"].is_u64(),
                    "{node}: a hop exactly where it had an input: {s}"
                );
            }
            assert!(
                steps.iter().any(|s| s["hop_ns"].is_u64()),
                "{node}: no step had an input"
            );
        }
        if lost {
            continue;
        }
        // the same measurement: into a histogram of the report's bounds, the report's p50 exactly
        let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).unwrap();
        for &t in &times {
            h.saturating_record(t.max(1));
        }
        let p50 = hist["p50"].as_u64().unwrap();
        assert_eq!(h.value_at_quantile(0.5), p50, "{node}: p50");
        assert_eq!(h.max(), hist["max"].as_u64().unwrap(), "{node}: max");
        // and the median of the messages (the ceil(n/2)-th value, the rank hdrhistogram's p50 takes)
        // within the histogram's precision of it
        let mut sorted = times.clone();
        sorted.sort_unstable();
        let median = sorted[(sorted.len() - 1) / 2].max(1);
        let tolerance = median / 1000 + 1;
        assert!(
            p50.abs_diff(median) <= tolerance,
            "{node}: median {median} ns, p50 {p50} ns"
        );
    }
    for (link, topic) in [
        ("plant->encoder", "plant_encoder"),
        ("encoder->control", "encoder_control"),
        ("control->dac", "control_dac"),
        ("dac->plant", "dac_plant"),
    ] {
        let frames = on(format!("/link/{topic}/frame"));
        let received = report["link_counters"][link]["received"].as_u64().unwrap() as usize;
        if lost {
            assert!(frames.len() <= received, "{link}");
        } else {
            assert_eq!(
                frames.len(),
                received,
                "{link}: a frame message per frame received"
            );
            counts.insert(format!("/link/{topic}/frame"), received);
        }
        assert!(frames.iter().all(|f| f["hop_ns"].is_u64()), "{link}");
        if link == "plant->encoder" && !lost {
            // the injected copy: one sequence number twice
            let mut seqs: Vec<u64> = frames.iter().map(|f| f["seq"].as_u64().unwrap()).collect();
            seqs.sort_unstable();
            let twice = seqs.windows(2).filter(|w| w[0] == w[1]).count();
            assert_eq!(
                twice as u64,
                report["link_counters"][link]["copies"].as_u64().unwrap(),
                "{link}: the copies"
            );
        }
    }
    let rows = on("/joint1".to_string()).len();
    python_reads(&path, rows, msgs.len(), &counts);
    std::fs::remove_dir_all(&d).unwrap();
}

/// A replay's MCAP trace has the run's joint messages (the replayed trace is the run's, bit for bit); its
/// timing summaries are the ones its report holds.
#[test]
fn a_replays_mcap_trace_has_the_runs_joint_messages() {
    let d = scratch("replay");
    let (rec, run, rep) = (d.join("a.rec"), d.join("run.mcap"), d.join("rep.mcap"));
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "800",
        "--record",
        rec.to_str().unwrap(),
        "--trace",
        run.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--replay",
        rec.to_str().unwrap(),
        "--trace",
        rep.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let joints = |p: &Path| -> Vec<(String, serde_json::Value, u64)> {
        messages(p)
            .into_iter()
            .filter(|m| m.0.starts_with("/joint"))
            .collect()
    };
    assert_eq!(joints(&run), joints(&rep));
    let topics: Vec<String> = messages(&rep).into_iter().map(|m| m.0).collect();
    assert!(topics.iter().any(|t| t == "/e2e_latency"));
    assert!(
        !topics.iter().any(|t| t.starts_with("/board/")),
        "a replay times no step"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// An unknown extension, or an unknown --trace-format, is refused before the run, naming it; an MCAP
/// file given as --plant replay: is refused by name.
#[test]
fn unknown_trace_formats_are_refused_before_the_run() {
    let d = scratch("bad");
    let t = d.join("t.json");
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "100",
        "--trace",
        t.to_str().unwrap(),
    ]);
    assert!(
        !ok && err.contains("unknown trace extension `.json`") && err.contains(".csv or .mcap"),
        "{err}"
    );
    assert!(!err.contains("periods"), "before the run: {err}");
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "100",
        "--trace",
        t.to_str().unwrap(),
        "--trace-format",
        "parquet",
    ]);
    assert!(!ok && err.contains("parquet"), "{err}");
    // with --trace-format, any name
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "100",
        "--trace",
        t.to_str().unwrap(),
        "--trace-format",
        "mcap",
    ]);
    assert!(ok, "{err}");
    assert_eq!(&std::fs::read(&t).unwrap()[..5], b"\x89MCAP");
    let m = d.join("counts.mcap");
    std::fs::write(&m, b"\x89MCAP0\r\n").unwrap();
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "100",
        "--plant",
        &format!("replay:{}", m.display()),
    ]);
    assert!(
        !ok && err.contains("an MCAP trace") && err.contains("counts.mcap"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// `soak --trace FILE.mcap`: the trace streamed while the soak runs, with `run`'s channels and schemas;
/// the soak's JSON says what it wrote, and the file holds exactly that: one message per row on each joint
/// channel, in period order, and the run's summaries and events; the crate's reader and the Python one
/// agree. With a bound of 2 MB the file ends within it, the rows past it counted.
#[test]
fn a_soaks_streamed_trace_holds_what_its_report_says() {
    let d = scratch("soak");
    for (name, mb, cycles, ts) in [
        ("all", "64", "30000", "1e-4"),
        ("bound", "2", "300000", "1e-5"),
    ] {
        let path = d.join(format!("{name}.mcap"));
        let (ok, out, err) = common::deltaloop(&[
            "soak",
            "--no-harden",
            "--cycles",
            cycles,
            "--ts",
            ts,
            "--trace",
            path.to_str().unwrap(),
            "--trace-max-mb",
            mb,
            "--rss-growth-kb",
            "100000",
            "--json",
        ]);
        // a busy machine may fail the soak's own checks (misses without a cause, say); the trace is
        // written all the same, and its figures are what this test checks
        let v: serde_json::Value =
            serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
        let _ = ok;
        let t = &v["trace"];
        let n = |k: &str| t[k].as_u64().unwrap_or_else(|| panic!("{k}: {t}"));
        let bytes = std::fs::metadata(&path).unwrap().len();
        assert_eq!(bytes, n("bytes"), "{t}");
        assert!(bytes <= n("max_bytes"), "{t}");
        assert_eq!(n("max_bytes"), mb.parse::<u64>().unwrap() * 1_000_000);
        assert_eq!(
            t["ring_overflowed"].as_bool(),
            Some(n("rows_lost_ring_full") > 0)
        );
        let cycles: u64 = cycles.parse().unwrap();
        assert!(n("rows_written") > 0, "{t}");
        assert!(
            n("rows_written") + n("rows_lost_ring_full") + n("rows_past_size_bound") <= cycles,
            "{t}"
        );
        if name == "bound" {
            assert!(
                n("rows_past_size_bound") > 0,
                "300000 rows do not fit in 2 MB: {t}"
            );
        } else {
            assert_eq!(n("rows_past_size_bound"), 0, "{t}");
        }
        let msgs = messages(&path);
        assert_eq!(msgs.len() as u64, n("messages"), "{t}");
        for j in 1..=3 {
            let periods: Vec<u64> = msgs
                .iter()
                .filter(|m| m.0 == format!("/joint{j}"))
                .map(|m| m.1["period"].as_u64().unwrap())
                .collect();
            assert_eq!(periods.len() as u64, n("rows_written"), "/joint{j}");
            assert!(
                periods.windows(2).all(|w| w[0] < w[1]),
                "/joint{j} in period order"
            );
        }
        for topic in [
            "/board/control/step_time",
            "/link/control_dac/hop",
            "/e2e_latency",
            "/events",
        ] {
            assert!(msgs.iter().any(|m| m.0 == topic), "{topic}");
        }
        python_reads(
            &path,
            n("rows_written") as usize,
            msgs.len(),
            &BTreeMap::new(),
        );
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// What `soak --trace` refuses before it runs: a CSV trace (a soak streams MCAP only), a folder, a size
/// bound outside [2, 16384] MB, a bound without a trace, and `--record` beside it.
#[test]
fn a_soaks_trace_refuses_bad_input_before_the_run() {
    let d = scratch("soakbad");
    let folder = d.join("dir.mcap");
    std::fs::create_dir_all(&folder).unwrap();
    let file = d.join("t.mcap");
    let (f, csv) = (file.to_str().unwrap(), d.join("t.csv"));
    for (args, wants) in [
        (
            vec!["--trace", csv.to_str().unwrap()],
            vec!["MCAP only", "t.csv"],
        ),
        (
            vec!["--trace", f, "--trace-format", "csv"],
            vec!["MCAP only"],
        ),
        (
            vec!["--trace", folder.to_str().unwrap()],
            vec!["dir.mcap", "a folder"],
        ),
        (
            vec!["--trace", f, "--trace-max-mb", "1"],
            vec!["--trace-max-mb 1 MB", "[2, 16384]"],
        ),
        (
            vec!["--trace", f, "--trace-max-mb", "20000"],
            vec!["--trace-max-mb 20000 MB", "[2, 16384]"],
        ),
        (vec!["--trace-max-mb", "8"], vec!["--trace"]),
        (
            vec!["--trace", f, "--record", d.join("r.rec").to_str().unwrap()],
            vec!["--record"],
        ),
    ] {
        let mut all = vec!["soak", "--no-harden"];
        all.extend_from_slice(&args);
        let began = std::time::Instant::now();
        let (ok, out, err) = common::deltaloop(&all);
        assert!(!ok, "{args:?}: {out}");
        assert!(wants.iter().all(|w| err.contains(w)), "{args:?}: {err}");
        assert!(!out.contains("soak:"), "{args:?}: it ran: {out}");
        assert!(!file.exists(), "{args:?}: nothing written");
        let _ = began;
    }
    std::fs::remove_dir_all(&d).unwrap();
}
