//! `deltaloop bench min-ts` and `deltaloop budget` from the command line: the JSON keys and their types,
//! the budget's sums, and errors naming bad flag values. Behaviour only: nothing here depends on how fast
//! the machine is (thresholds are loose, cycle counts tiny).

mod common;

use serde_json::Value;

use common::deltaloop;

fn json(args: &[&str]) -> Value {
    let (ok, out, err) = deltaloop(args);
    assert!(ok, "deltaloop {args:?} failed: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("not JSON ({e}): {out}"))
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

#[test]
fn min_ts_quick_json_has_the_keys_with_sane_types() {
    let dir = std::env::temp_dir().join(format!("deltaloop-bench-cli-{}", std::process::id()));
    let dir_s = dir.to_str().unwrap();
    let v = json(&[common::SMALL_MIN_TS, &["--out", dir_s]].concat());
    let results = v["results"].as_array().expect("results is a list");
    // one runtime configuration and the plain baseline
    assert_eq!(results.len(), 2, "{v}");
    // the rounds run every configuration at one fixed Ts, the default 20 us, whatever its search found
    assert_eq!(v["settings"]["rounds_ts_s"].as_f64(), Some(20e-6), "{v}");
    for r in results {
        for k in ["placement", "policy", "link"] {
            assert!(r[k].is_string(), "{k} in {r}");
        }
        assert_eq!(r["rounds_ts_s"].as_f64(), Some(20e-6), "{r}");
        assert_eq!(r["rounds_ts_from"], "--rounds-ts", "{r}");
        // a busy machine may find no Ts in the range: then no full-length probe passed (timing never
        // decides this test, only the consistency of the answer)
        let m = num(r, "miss_ratio");
        match r["min_ts_s"].as_f64() {
            Some(ts) => {
                assert!(ts > 0.0 && ts <= 200e-6, "{r}");
                assert!((0.0..=0.9).contains(&m), "{r}");
            }
            None => {
                assert!(r["min_ts_s"].is_null(), "{r}");
                let full_passes = r["probes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|p| p["full"] == true && p["pass"] == true)
                    .count();
                assert_eq!(
                    full_passes, 0,
                    "no Ts reported though a full run passed: {r}"
                );
            }
        }
        if let Some(ts) = r["min_ts_s"].as_f64() {
            // a full-length run: `--cycles 2000`, but with --quick at most 0.2 s of loop time and never
            // fewer than `--coarse-cycles 500` periods (docs/benchmarks.md, section 1): a busy machine
            // that answers above 100 us gets a shorter full run, 1704 periods at 117.3 us
            let ts_ns = (ts * 1e9).round() as u64;
            let full = 2000u64.min((200_000_000 / ts_ns).max(500));
            assert_eq!(
                r["cycles"].as_u64(),
                Some(full),
                "the reported point is a full-length run at {ts_ns} ns: {r}"
            );
        }
        // What holds even if every period missed: the figures are numbers of the right sign, and the
        // binding bound is named. That work was measured at all needs a D/A value to have latched in the
        // search's reported run; a busy machine can latch none, and then that check is skipped, said so.
        let wb = num(r, "work_bound_ts_s");
        assert!(wb >= 0.0, "{r}");
        assert!(
            matches!(
                r["binds"].as_str(),
                Some("critical_path" | "busiest_worker")
            ),
            "{r}"
        );
        let e = &r["e2e_latency_ns"];
        let (p50, p99, p999, max) = (num(e, "p50"), num(e, "p99"), num(e, "p999"), num(e, "max"));
        assert!(p50 <= p99 && p99 <= p999 && p999 <= max, "{e}");
        if num(e, "count") == 0.0 {
            eprintln!(
                "skipped: {} {} latched no D/A value in its reported run (a busy machine): no latency to check",
                r["placement"], r["policy"]
            );
        } else {
            assert!(p50 > 0.0, "{e}");
        }
        // the rounds: one entry each, the figure keys medians with their intervals around them
        let rounds = r["rounds"].as_array().expect("rounds is a list");
        assert_eq!(rounds.len(), 6, "{r}");
        for (i, x) in rounds.iter().enumerate() {
            assert_eq!(x["round"].as_u64(), Some(i as u64));
            assert!((0.0..=1.0).contains(&num(x, "miss_ratio")), "{x}");
            // the step probe beside the run always takes time, and each figure over it is the figure
            // divided by it, round by round
            let step = num(x, "step_probe_ns");
            assert!(step > 0.0 && step.is_finite(), "{x}");
            if let Some(bw) = x["busiest_worker_p50_ns"].as_f64() {
                let over = num(x, "busiest_worker_p50_over_step_probe");
                assert!((over - bw / step).abs() <= 1e-9 * over.abs(), "{x}");
            }
            if let Some(lb) = x["loop_bound_min_ts_s"].as_f64() {
                let over = num(x, "loop_bound_over_step_probe");
                assert!((over - lb * 1e9 / step).abs() <= 1e-9 * over.abs(), "{x}");
            }
        }
        let step = num(r, "step_probe_ns");
        let ci = r["step_probe_ns_ci95"].as_array().expect("its interval");
        assert!(
            ci[0].as_f64().unwrap() <= step && step <= ci[1].as_f64().unwrap(),
            "{r}"
        );
        if let Some(ci) = r["work_bound_ts_s_ci95"].as_array() {
            let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
            assert!(lo <= wb && wb <= hi, "median {wb} outside [{lo}, {hi}]");
        } else {
            eprintln!(
                "skipped: no round of {} measured work (nothing latched)",
                r["placement"]
            );
        }
        // the loop-bound answer is never above the raw one (own-caused misses are a subset of all misses)
        if let (Some(raw), Some(lb)) = (r["min_ts_s"].as_f64(), r["loop_bound_min_ts_s"].as_f64()) {
            assert!(lb <= raw, "loop-bound {lb} above raw {raw}: {r}");
        }
        assert!(r["min_ts_over_floor_s"].is_number() || r["min_ts_over_floor_s"].is_null());
        // every probe of the search is listed, the last full-length one at the reported Ts
        let probes = r["probes"].as_array().unwrap();
        assert!(probes.len() >= 2);
    }
    assert_eq!(results[0]["placement"], "io-control");
    assert_eq!(results[1]["placement"], "plain-sequential");
    assert_eq!(results[1]["link"], "none");
    let nf = &v["noise_floor"];
    assert!(
        nf["cores"].as_array().is_some_and(|c| !c.is_empty()),
        "{nf}"
    );
    assert!(num(&nf["cores"][0]["gap_ns"], "p50") > 0.0);
    assert!(num(&v, "pingpong_one_way_ns") > 0.0);
    let m = &v["machine"];
    assert!(m["cores"].as_u64().is_some_and(|c| c >= 2), "{m}");
    for k in ["kernel", "clocksource", "virtualization", "cpu"] {
        assert!(m[k].as_str().is_some_and(|s| !s.is_empty()), "{k} in {m}");
    }
    assert!(v["ratios"]["hop_over_pingpong"].is_object());
    // rounds, seed, coverage and host states
    assert_eq!(v["rounds"]["rounds"].as_u64(), Some(6));
    assert_eq!(v["rounds"]["seed"].as_u64(), Some(11));
    assert!((num(&v["rounds"], "coverage") - (1.0 - 2.0 / 64.0)).abs() < 1e-12);
    let hs = &v["host_states"];
    assert_eq!(hs["rounds"].as_array().map(Vec::len), Some(6), "{hs}");
    let held: u64 = hs["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["count"].as_u64().unwrap())
        .sum();
    assert_eq!(held, 6, "every round in one state: {hs}");
    for m in v["ratios"]["work_bound_over_plain"]
        .as_object()
        .unwrap()
        .values()
    {
        assert!(m["median"].is_number() && m["rounds"].is_array(), "{m}");
        assert!(matches!(
            m["verdict"].as_str(),
            Some("faster" | "slower" | "no difference measurable here")
        ));
    }
    // the files of --out
    for f in [
        "probes.csv",
        "noise.csv",
        "bench-min-ts-chained.svg",
        "rounds.csv",
        "bench-min-ts-rounds.svg",
    ] {
        let p = dir.join(f);
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(text.len() > 100, "{f}");
    }
    let csv = std::fs::read_to_string(dir.join("probes.csv")).unwrap();
    assert!(csv.starts_with("placement,policy,link,ts_s,cycles,full_run,miss_ratio,pass"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn budget_json_sums_make_sense() {
    let v = json(&[
        "budget",
        "--json",
        "--ts",
        "50e-6",
        "--cycles",
        "2000",
        "--placements",
        "io-control",
        "--policies",
        "chained,pipelined",
        "--rounds",
        "6",
    ]);
    // the machine block says which timebase the loops ran on: the TSC exactly when the check found it sound
    let clock = &v["machine"]["clock"];
    let sound = clock["tsc"]["sound"].as_bool().expect("tsc.sound");
    assert_eq!(
        clock["timebase"],
        if sound { "tsc" } else { "instant" },
        "{clock}"
    );
    let rows = v["budgets"].as_array().unwrap();
    assert_eq!(
        rows.len(),
        3,
        "io-control chained, pipelined, and the plain loop"
    );
    for r in rows {
        let ts = r["ts_ns"].as_i64().unwrap();
        assert_eq!(ts, 50_000);
        for n in ["plant", "encoder", "control", "dac"] {
            assert!(num(&r["nodes"][n], "p50") > 0.0, "node {n} in {r}");
        }
        let p99 = r["critical_path_p99_ns"].as_i64().unwrap();
        let p50 = r["critical_path_p50_ns"].as_i64().unwrap();
        assert!(p50 >= 0 && p50 <= p99);
        if r["e2e_latency_ns"]["count"].as_u64() == Some(0) && r["policy"] == "chained" {
            // a busy machine can make every period miss: no D/A value latched, no chained path timed
            eprintln!(
                "skipped: {} chained latched nothing: no critical path to check",
                r["placement"]
            );
        } else {
            assert!(p50 > 0, "{r}");
        }
        // the own work bound is the median of the rounds' own (the mean of the middle two of 6), inside
        // its interval; none only when no round had one
        let mut own: Vec<f64> = r["rounds"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|x| x["own_work_bound_ns"].as_f64())
            .collect();
        own.sort_by(f64::total_cmp);
        match r["own_work_bound_ns"].as_f64() {
            Some(m) => {
                let n = own.len();
                let want = if n % 2 == 1 {
                    own[n / 2]
                } else {
                    (own[n / 2 - 1] + own[n / 2]) / 2.0
                };
                assert_eq!(m, want, "{r}");
                let ci = &r["own_work_bound_ns_ci95"];
                assert!(
                    ci[0].as_f64().unwrap() <= m && m <= ci[1].as_f64().unwrap(),
                    "{r}"
                );
            }
            None => assert!(own.is_empty(), "{r}"),
        }
        // the step probe after each run takes time; the busiest worker over it is the busiest worker
        // p50 divided by it, round by round, and the row's median lies in its interval
        for x in r["rounds"].as_array().unwrap() {
            let step = num(x, "step_probe_ns");
            assert!(step > 0.0 && step.is_finite(), "{x}");
            let over = num(x, "busiest_worker_p50_over_step_probe");
            let want = num(x, "busiest_worker_p50_ns") / step;
            assert!((over - want).abs() <= 1e-9 * want, "{x}");
        }
        let m = num(r, "busiest_worker_p50_over_step_probe");
        let ci = &r["busiest_worker_p50_over_step_probe_ci95"];
        assert!(
            ci[0].as_f64().unwrap() <= m && m <= ci[1].as_f64().unwrap(),
            "{r}"
        );
        // The work bound is the larger of the critical path and the busiest worker, and says which binds.
        let (b50, b99) = (
            r["busiest_worker_p50_ns"].as_i64().unwrap(),
            r["busiest_worker_p99_ns"].as_i64().unwrap(),
        );
        assert!(b50 > 0 && b50 <= b99);
        let (w50, w99) = (
            r["work_bound_p50_ns"].as_i64().unwrap(),
            r["work_bound_p99_ns"].as_i64().unwrap(),
        );
        assert_eq!((w50, w99), (p50.max(b50), p99.max(b99)));
        let binds = if b99 > p99 {
            "busiest_worker"
        } else {
            "critical_path"
        };
        assert_eq!(r["binds"].as_str().unwrap(), binds, "{r}");
        assert_eq!(
            r["slack_ns"].as_i64().unwrap(),
            ts - w99,
            "slack = period - work bound"
        );
        assert_eq!(r["slack_p50_ns"].as_i64().unwrap(), ts - w50);
        let parts = r["critical_path_parts"].as_array().unwrap();
        let sum: i64 = parts.iter().map(|p| p["p50_ns"].as_i64().unwrap()).sum();
        assert_eq!(r["parts_p50_sum_ns"].as_i64().unwrap(), sum);
        assert_eq!(r["unaccounted_p50_ns"].as_i64().unwrap(), p50 - sum);
        assert!(num(r, "clock_read_ns") > 0.0);
        let m = num(r, "miss_ratio");
        assert!((0.0..=1.0).contains(&m));
        match (
            r["placement"].as_str().unwrap(),
            r["policy"].as_str().unwrap(),
        ) {
            // chained: plant, 3 hops and 3 boards, in data-flow order
            ("io-control", "chained") => {
                assert_eq!(parts.len(), 7);
                assert_eq!(parts[0]["what"], "node plant");
                assert_eq!(parts[6]["what"], "node dac");
                let cross = common::strings(&r["cross_core_links"]);
                assert_eq!(cross, ["encoder->control", "control->dac"]);
            }
            // pipelined: the busiest worker's nodes
            ("io-control", "pipelined") => assert!(!parts.is_empty() && parts.len() <= 3),
            ("plain-sequential", _) => assert_eq!(parts.len(), 4),
            other => panic!("unexpected row {other:?}"),
        }
    }
    // the T800 projection beside the paper's 0.16 ms
    let t = v["t800"].as_array().unwrap();
    assert_eq!(t.len(), 2);
    for p in t {
        assert!((num(p, "paper_min_ts_s") - 160e-6).abs() < 1e-12);
        assert!(num(p, "pipelined_min_ts_s") > 0.0);
        assert!(num(p, "chained_min_ts_s") >= num(p, "pipelined_min_ts_s"));
    }
    assert!(v["flop_table"].as_array().unwrap().len() >= 5);
}

#[test]
fn bad_flags_name_the_value() {
    let cases: [(&[&str], &[&str]); 14] = [
        (
            &["bench", "min-ts", "--rounds-ts", "1e-7"],
            &["--rounds-ts 1e-7", "[2e-6, 0.01]"],
        ),
        (
            &["bench", "min-ts", "--rounds-ts", "NaN"],
            &["--rounds-ts NaN", "[2e-6, 0.01]"],
        ),
        (
            &["bench", "min-ts", "--rounds-ts", "fast"],
            &["--rounds-ts \"fast\"", "`search`"],
        ),
        (
            &["bench", "min-ts", "--work-repeats", "5"],
            &["--work-repeats 5", "--rounds"],
        ),
        (
            &["bench", "min-ts", "--rounds", "0"],
            &["--rounds 0", "[1, 100]"],
        ),
        (
            &["bench", "min-ts", "--miss-ratio-over-floor", "1.5"],
            &["--miss-ratio-over-floor 1.5", "[0, 1)"],
        ),
        (&["budget", "--ts", "-1"], &["--ts -1", "[1e-7, 1]"]),
        (&["budget", "--ts=-2e-5"], &["--ts -2e-5 s"]),
        (
            &["bench", "min-ts", "--placements", "io-control,nowhere"],
            &["nowhere"],
        ),
        (
            &["bench", "min-ts", "--miss-ratio", "2"],
            &["--miss-ratio 2", "[0, 1)"],
        ),
        (
            &["bench", "min-ts", "--links", "rtrb,tcp"],
            &["tcp", "rtrb, mpsc, crossbeam, arrayqueue"],
        ),
        (&["budget", "--link", "tcp"], &["--link", "tcp"]),
        (&["budget", "--load-ns", "contrl=5"], &["contrl"]),
        (&["budget", "--sweep-load", "control=0,abc"], &["abc"]),
    ];
    for (args, wants) in cases {
        let (ok, _, err) = deltaloop(args);
        assert!(!ok, "{args:?} should fail");
        for w in wants {
            assert!(
                err.contains(w),
                "{args:?}: error does not name {w:?}: {err}"
            );
        }
    }
}
