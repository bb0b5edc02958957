//! `run --hlog FILE`: the run's latency histograms as HdrHistogram's interval log. The log decodes back
//! into histograms whose percentiles are the report's (end-to-end, each node, each link, each worker's
//! release jitter); an --hlog path that is a folder or a device, or another output's file, is refused
//! before the run.

mod common;

use deltaloop::export::hlog;

/// The log's intervals grouped by tag (tags in the order they first come), each tag's intervals
/// checked to follow one another without a hole, and added up.
fn by_tag(logged: &[hlog::Interval]) -> Vec<(String, usize, hdrhistogram::Histogram<u64>)> {
    let mut out: Vec<(
        String,
        usize,
        hdrhistogram::Histogram<u64>,
        std::time::Duration,
    )> = Vec::new();
    for iv in logged {
        match out.iter_mut().find(|t| t.0 == iv.tag) {
            Some(t) => {
                let gap = iv.start.as_secs_f64() - t.3.as_secs_f64();
                assert!(
                    gap.abs() < 0.002,
                    "{}: an interval at {:?} after one ending at {:?}",
                    iv.tag,
                    iv.start,
                    t.3
                );
                t.1 += 1;
                t.2.add(&iv.hist).unwrap();
                t.3 = iv.start + iv.length;
            }
            None => {
                assert_eq!(iv.start, std::time::Duration::ZERO, "{}", iv.tag);
                out.push((iv.tag.clone(), 1, iv.hist.clone(), iv.length));
            }
        }
    }
    out.into_iter().map(|t| (t.0, t.1, t.2)).collect()
}

/// The tags of a run's log, and each tag's intervals added up equal the report's percentiles.
fn check_against_report(logged: &[hlog::Interval], report: &serde_json::Value) -> usize {
    let tagged = by_tag(logged);
    let tags: Vec<&str> = tagged.iter().map(|t| t.0.as_str()).collect();
    let mut want = vec!["e2e".to_string()];
    for n in ["plant", "encoder", "control", "dac"] {
        want.push(format!("node_{n}"));
    }
    for l in [
        "plant_encoder",
        "encoder_control",
        "control_dac",
        "dac_plant",
    ] {
        want.push(format!("link_{l}"));
    }
    let workers = report["workers"].as_array().unwrap().len();
    for w in 0..workers {
        want.push(format!("release_jitter_w{w}"));
    }
    assert_eq!(tags, want);
    let intervals = tagged[0].1;
    for (tag, n, h) in &tagged {
        assert_eq!(*n, intervals, "{tag}: every tag has the same intervals");
        let p = if tag == "e2e" {
            &report["e2e_latency_ns"]
        } else if let Some(n) = tag.strip_prefix("node_") {
            &report["nodes"][n]
        } else if let Some(l) = tag.strip_prefix("link_") {
            &report["links"][l.replacen('_', "->", 1)]
        } else {
            let w: usize = tag
                .strip_prefix("release_jitter_w")
                .unwrap()
                .parse()
                .unwrap();
            &report["workers"][w]["release_jitter_ns"]
        };
        let got = if h.is_empty() {
            [0, 0, 0, 0, 0]
        } else {
            [
                h.len(),
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.99),
                h.value_at_quantile(0.999),
                h.max(),
            ]
        };
        let want: Vec<u64> = ["count", "p50", "p99", "p999", "max"]
            .iter()
            .map(|k| p[k].as_u64().unwrap_or_else(|| panic!("{tag}.{k}: {p}")))
            .collect();
        assert_eq!(got.to_vec(), want, "{tag}");
    }
    intervals
}

#[test]
fn the_log_decodes_into_the_reports_percentiles() {
    let d = common::fresh_out_dir("hlog");
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("run.hlog");
    let (ok, out, err) = common::deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--policy",
        "pipelined",
        "--placement",
        "split",
        "--cycles",
        "3000",
        "--hlog",
        path.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    assert!(!err.contains("--hlog"), "every tag's seconds add up: {err}");
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.starts_with("#deltaloop"), "{text}");
    assert!(
        text.contains("#[StartTime: ") && text.contains("#[BaseTime: "),
        "{text}"
    );
    let logged = hlog::read(text.as_bytes()).unwrap();
    check_against_report(&logged, &report);
    // the same run with each worker its own process: the workers count into the parent's mirror
    // through one mapping, so the log is a threaded run's, tag for tag
    let procs = d.join("process.hlog");
    let (ok, out, err) = common::deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--policy",
        "pipelined",
        "--placement",
        "split",
        "--isolation",
        "process",
        "--cycles",
        "3000",
        "--hlog",
        procs.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    assert!(!err.contains("--hlog"), "every tag's seconds add up: {err}");
    let preport: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(preport["isolation"], "process", "{preport}");
    let plogged = hlog::read(std::fs::read_to_string(&procs).unwrap().as_bytes()).unwrap();
    check_against_report(&plogged, &preport);
    assert_eq!(
        preport["e2e_latency_ns"]["count"], report["e2e_latency_ns"]["count"],
        "lockstep: the same samples latched"
    );
    // a folder, a device, another output's file: refused before the run
    let refused = |extra: &[&str], says: &str| {
        let mut a = vec!["run", "--mode", "lockstep", "--cycles", "100"];
        a.extend_from_slice(extra);
        let (ok, _, err) = common::deltaloop(&a);
        assert!(
            !ok && err.contains("--hlog") && err.contains(says),
            "{extra:?}: {err}"
        );
        assert!(!err.contains("periods"), "before the run: {err}");
    };
    refused(&["--hlog", d.to_str().unwrap()], "folder");
    refused(&["--hlog", "/dev/null"], "a character device");
    let same = d.join("same");
    let s = same.to_str().unwrap();
    refused(&["--trace", s, "--hlog", s], "the same file as --trace");
    std::fs::remove_dir_all(&d).unwrap();
}

/// A real-time run's log: its intervals (about one per second of the run: how many depends on how the
/// machine scheduled the CLI's thread, so not checked) follow one another and add up to the report's
/// histograms, worker release jitter included.
#[test]
fn a_real_time_runs_seconds_add_up_to_the_run() {
    let d = common::fresh_out_dir("hlog-rt");
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("rt.hlog");
    let (ok, out, err) = common::deltaloop(&[
        "run",
        "--mode",
        "realtime",
        "--placement",
        "split",
        "--duration",
        "2.5",
        "--hlog",
        path.to_str().unwrap(),
        "--json",
    ]);
    // on a busy machine the loop may trip (a run that failed): its outputs are written all the same
    assert!(ok || err.contains("the run failed"), "{err}");
    assert!(!err.contains("--hlog"), "every tag's seconds add up: {err}");
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    let logged = hlog::read(&std::fs::read(&path).unwrap()).unwrap();
    let n = check_against_report(&logged, &report);
    eprintln!("{n} intervals per tag");
    std::fs::remove_dir_all(&d).unwrap();
}

/// `bench wakeup --cyclictest-json FILE` writes cyclictest's layout; a device is refused before the run.
#[test]
fn bench_wakeup_writes_cyclictests_json() {
    let d = common::fresh_out_dir("ctjson");
    std::fs::create_dir_all(&d).unwrap();
    let f = d.join("wakeup.json");
    let (ok, _, err) = common::deltaloop(&[
        "bench",
        "wakeup",
        "--samples",
        "20",
        "--cyclictest-json",
        f.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
    assert_eq!(j["num_threads"], 3);
    assert_eq!(j["thread"]["1"]["cycles"], 20);
    assert!(j["cmdline:"]
        .as_str()
        .unwrap()
        .contains("--cyclictest-json"));
    let (ok, _, err) = common::deltaloop(&[
        "bench",
        "wakeup",
        "--samples",
        "20",
        "--cyclictest-json",
        "/dev/null",
    ]);
    assert!(
        !ok && err.contains("--cyclictest-json") && err.contains("a character device"),
        "{err}"
    );
    assert!(!err.contains("wake-up lateness"), "before the run: {err}");
    std::fs::remove_dir_all(&d).unwrap();
}

/// Each `(tag, histogram)` of a log, the intervals of a tag added up.
fn sums(
    logged: &[hlog::Interval],
) -> std::collections::BTreeMap<String, hdrhistogram::Histogram<u64>> {
    let mut out = std::collections::BTreeMap::new();
    for (tag, _, h) in by_tag_any_start(logged) {
        out.insert(tag, h);
    }
    out
}

/// [`by_tag`] for a benchmark's log, whose tags start at their round's run, not at 0.
fn by_tag_any_start(
    logged: &[hlog::Interval],
) -> Vec<(String, usize, hdrhistogram::Histogram<u64>)> {
    let mut out: Vec<(String, usize, hdrhistogram::Histogram<u64>)> = Vec::new();
    for iv in logged {
        match out.iter_mut().find(|t| t.0 == iv.tag) {
            Some(t) => {
                t.1 += 1;
                t.2.add(&iv.hist).unwrap();
            }
            None => out.push((iv.tag.clone(), 1, iv.hist.clone())),
        }
    }
    out
}

/// `bench min-ts --hlog` and `budget --hlog`: a tag per configuration, round and histogram, and a
/// chained runtime configuration's end-to-end latency in each round is the critical path that round
/// reports; the flags' bad input is refused before anything runs.
#[test]
fn the_benchmarks_log_every_rounds_run() {
    let d = common::fresh_out_dir("hlog-bench");
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("bench.hlog");
    let p = path.to_str().unwrap();
    let args = [common::SMALL_MIN_TS, &["--rounds", "2", "--hlog", p]].concat();
    let (ok, out, err) = common::deltaloop(&args);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.starts_with("#deltaloop") && text.contains("bench min-ts"),
        "{text}"
    );
    let s = sums(&hlog::read(text.as_bytes()).unwrap());
    let runtime = "io-control-chained-rtrb";
    let plain = "plain-sequential-chained-none";
    for r in 0..2 {
        for n in [
            "e2e",
            "node_plant",
            "node_dac",
            "link_control_dac",
            "release_jitter_w0",
        ] {
            assert!(
                s.contains_key(&format!("{runtime}_r{r}_{n}")),
                "{runtime}_r{r}_{n}: {:?}",
                s.keys()
            );
        }
        for n in ["e2e", "node_control", "release_jitter_w0"] {
            assert!(
                s.contains_key(&format!("{plain}_r{r}_{n}")),
                "{plain}_r{r}_{n}: {:?}",
                s.keys()
            );
        }
        assert!(!s.contains_key(&format!("{plain}_r{r}_link_control_dac")));
    }
    let res = v["results"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["link"] == "rtrb")
        .unwrap();
    for round in res["rounds"].as_array().unwrap() {
        let r = round["round"].as_u64().unwrap();
        let h = &s[&format!("{runtime}_r{r}_e2e")];
        assert_eq!(h.len(), round["latched"].as_u64().unwrap(), "round {r}");
        // null when nothing latched (a busy machine)
        match round["critical_path_p50_ns"].as_u64() {
            Some(p50) => assert_eq!(h.value_at_quantile(0.5), p50, "round {r}"),
            None => assert!(h.is_empty(), "round {r}"),
        }
    }

    let path = d.join("budget.hlog");
    let p = path.to_str().unwrap();
    let (ok, out, err) = common::deltaloop(&[
        "budget",
        "--json",
        "--ts",
        "50e-6",
        "--cycles",
        "2000",
        "--placements",
        "io-control",
        "--policies",
        "chained",
        "--rounds",
        "2",
        "--hlog",
        p,
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let s = sums(&hlog::read(&std::fs::read(&path).unwrap()).unwrap());
    let row = v["budgets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["link"] == "rtrb")
        .unwrap();
    for round in row["rounds"].as_array().unwrap() {
        let r = round["round"].as_u64().unwrap();
        let h = &s[&format!("{runtime}_r{r}_e2e")];
        assert_eq!(
            h.len(),
            round["latched"].as_u64().unwrap(),
            "budget round {r}"
        );
        if !h.is_empty() {
            assert_eq!(
                h.value_at_quantile(0.5),
                round["critical_path_p50_ns"].as_u64().unwrap(),
                "budget round {r}"
            );
        }
    }
    assert!(
        s.contains_key(&format!("{plain}_r1_node_dac")),
        "{:?}",
        s.keys()
    );

    // refused before anything runs
    let dd = d.to_str().unwrap();
    let same = d.join("probes.csv");
    let refused: &[(&[&str], &str)] = &[
        (
            &["bench", "min-ts", "--noise-only", "--hlog", p],
            "--noise-only runs no loop",
        ),
        (
            &["bench", "min-ts", "--hlog", "/dev/null"],
            "a character device",
        ),
        (&["bench", "min-ts", "--hlog", dd], "folder"),
        (
            &[
                "bench",
                "min-ts",
                "--out",
                dd,
                "--hlog",
                same.to_str().unwrap(),
            ],
            "--out",
        ),
        (
            &["budget", "--no-breakdown", "--hlog", p],
            "--no-breakdown runs no breakdown",
        ),
        (&["budget", "--hlog", "/dev/null"], "a character device"),
    ];
    for (args, says) in refused {
        let (ok, _, err) = common::deltaloop(args);
        assert!(
            !ok && err.contains("--hlog") && err.contains(says),
            "{args:?}: {err}"
        );
        assert!(
            !err.contains("noise floor:") && !err.contains("round"),
            "before the run: {err}"
        );
    }
    std::fs::remove_dir_all(&d).unwrap();
}
