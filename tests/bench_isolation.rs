//! `bench min-ts` and `budget` with `--isolations thread,process`: both isolations of a configuration are
//! measured in the same rounds, every entry names its isolation and process link, the process/thread ratios
//! carry their median, interval and per-round values; bad isolation flags are refused naming the value.
//! Behaviour only: nothing here depends on how fast the machine is (tiny runs, no timing asserted).

mod common;

use serde_json::Value;

use common::{deltaloop, run_json as json};

/// Each entry of `list` names its isolation (`thread` or `process`) and its process link (`memfd` or
/// null for thread); returns the entries of each isolation.
fn by_isolation(list: &[Value]) -> (Vec<&Value>, Vec<&Value>) {
    let mut thread = Vec::new();
    let mut process = Vec::new();
    for r in list {
        match r["isolation"].as_str() {
            Some("thread") => {
                assert!(r["process_link"].is_null(), "{r}");
                thread.push(r);
            }
            Some("process") => {
                assert_eq!(r["process_link"], "memfd", "{r}");
                process.push(r);
            }
            _ => panic!("no isolation in {r}"),
        }
    }
    (thread, process)
}

/// A ratio object: a median, an interval of two numbers (or none for a single value), and the rounds; a
/// comparison with rounds also has its verdict.
fn check_ratio(name: &str, r: &Value, rounds: usize, comparison: bool) {
    assert!(r["median"].is_number(), "{name}: {r}");
    let per = r["rounds"]
        .as_array()
        .unwrap_or_else(|| panic!("{name}: {r}"));
    if per.is_empty() {
        assert!(
            r["ci95"].is_null(),
            "{name}: a single value has no interval: {r}"
        );
    } else {
        assert!(per.len() <= rounds, "{name}: {r}");
        let ci = r["ci95"]
            .as_array()
            .unwrap_or_else(|| panic!("{name}: {r}"));
        assert_eq!(ci.len(), 2, "{name}: {r}");
        assert!(
            ci[0].as_f64().unwrap() <= ci[1].as_f64().unwrap(),
            "{name}: {r}"
        );
        if comparison {
            assert!(r["verdict"].is_string(), "{name}: {r}");
        } else {
            assert!(r["verdict"].is_null(), "{name}: {r}");
        }
    }
}

/// The ratios of the one process configuration against its thread twin; the figures every run has
/// (critical path, busiest worker) are there whenever both runs latched.
fn check_process_over_thread(v: &Value, key: &str, rounds: usize) {
    let p = &v[key];
    let map = p.as_object().unwrap_or_else(|| panic!("no {key}"));
    assert_eq!(map.len(), 1, "{p}");
    let (label, r) = map.iter().next().unwrap();
    assert_eq!(label, "io-control chained rtrb process memfd", "{p}");
    for (name, comparison) in [
        ("cross_core_hop_p50", true),
        ("cross_core_hop_p99", true),
        ("critical_path_p50", true),
        ("busiest_worker_p50", true),
        ("own_work_bound", true),
        ("min_ts_over_floor", true),
        ("process_hop_over_memfd_pingpong", false),
        ("memfd_over_rtrb_pingpong", false),
    ] {
        let x = &r[name];
        assert!(x.is_object() || x.is_null(), "{name}: {r}");
        if x.is_object() {
            check_ratio(name, x, rounds, comparison);
        }
    }
    // the busiest worker is measured in every run, latched or not
    assert!(r["busiest_worker_p50"].is_object(), "{r}");
    // the memfd ping-pong is measured beside every chained process run with a cross-core hop
    assert!(r["memfd_over_rtrb_pingpong"].is_object(), "{r}");
}

#[test]
fn min_ts_measures_both_isolations_in_the_same_rounds() {
    let v = json(
        &[
            common::SMALL_MIN_TS,
            &[
                "--isolations",
                "thread,process",
                "--rounds",
                "2",
                "--no-plain",
            ],
        ]
        .concat(),
    );
    let results = v["results"].as_array().expect("results");
    assert_eq!(results.len(), 2, "{v}");
    let (thread, process) = by_isolation(results);
    assert_eq!((thread.len(), process.len()), (1, 1), "{v}");
    for r in [thread[0], process[0]] {
        assert_eq!(r["placement"], "io-control", "{r}");
        assert_eq!(r["link"], "rtrb", "{r}");
        let rounds = r["rounds"].as_array().unwrap();
        assert_eq!(rounds.len(), 2, "{r}");
    }
    // the same rounds: each round's order holds both configurations
    for f in v["host_states"]["rounds"].as_array().unwrap() {
        let order: Vec<&str> = f["order"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap())
            .collect();
        assert!(order.contains(&"io-control chained rtrb"), "{f}");
        assert!(
            order.contains(&"io-control chained rtrb process memfd"),
            "{f}"
        );
    }
    // the process hop over its own floor, in each round that had a hop
    let p = process[0];
    for x in p["rounds"].as_array().unwrap() {
        if x["cross_core_hop_p50_ns"].is_number() {
            assert!(x["hop_over_same_size_memfd_pingpong"].is_number(), "{x}");
        }
    }
    assert!(thread[0]["rounds"][0]
        .get("hop_over_same_size_memfd_pingpong")
        .is_none());
    check_process_over_thread(&v["ratios"], "process_over_thread", 2);
    assert!(
        v["rounds"]["comparisons"].as_u64().unwrap() >= 2,
        "{}",
        v["rounds"]
    );
}

#[test]
fn budget_measures_both_isolations_in_the_same_rounds() {
    let v = json(&[
        "budget",
        "--json",
        "--ts",
        "50e-6",
        "--cycles",
        "2000",
        "--rounds",
        "2",
        "--seed",
        "3",
        "--placements",
        "io-control",
        "--policies",
        "chained",
        "--no-plain",
        "--isolations",
        "thread,process",
        "--process-link",
        "memfd",
    ]);
    let rows = v["budgets"].as_array().expect("budgets");
    assert_eq!(rows.len(), 2, "{v}");
    let (thread, process) = by_isolation(rows);
    assert_eq!((thread.len(), process.len()), (1, 1), "{v}");
    for r in [thread[0], process[0]] {
        assert_eq!(r["rounds"].as_array().unwrap().len(), 2, "{r}");
    }
    // the process run's floor has the memfd ping-pong beside the rtrb one, the thread run's has none
    for h in process[0]["floor"]["hops"].as_array().unwrap() {
        assert!(h["memfd_one_way_ns"]["p50"].is_number(), "{h}");
    }
    for h in thread[0]["floor"]["hops"].as_array().unwrap() {
        assert!(h.get("memfd_one_way_ns").is_none(), "{h}");
    }
    check_process_over_thread(&v, "process_over_thread", 2);
}

#[test]
fn thread_only_keeps_todays_keys() {
    let v = json(&[
        "budget",
        "--json",
        "--ts",
        "50e-6",
        "--cycles",
        "1000",
        "--rounds",
        "1",
        "--placements",
        "io-control",
        "--policies",
        "chained",
        "--no-plain",
    ]);
    let rows = v["budgets"].as_array().unwrap();
    assert_eq!(rows.len(), 1, "{v}");
    assert_eq!(rows[0]["isolation"], "thread");
    assert!(rows[0]["process_link"].is_null());
    assert!(v.get("process_over_thread").is_none(), "{v}");
}

#[test]
fn bad_isolation_flags_are_refused_naming_the_value() {
    for (args, want) in [
        (
            &["bench", "min-ts", "--isolations", "bogus"][..],
            &["bogus", "--isolations"][..],
        ),
        (&["budget", "--isolations", "thread,bogus"], &["bogus"]),
        (
            &["bench", "min-ts", "--process-link", "memfd"],
            &["--process-link memfd", "--isolations process", "thread"],
        ),
        (
            &[
                "budget",
                "--isolations",
                "thread",
                "--process-link",
                "memfd",
            ],
            &["--process-link memfd", "--isolations process"],
        ),
        (
            &[
                "bench",
                "min-ts",
                "--isolations",
                "process",
                "--process-link",
                "iceoryx2",
            ],
            &["--process-link iceoryx2", "memfd"],
        ),
        (
            &["budget", "--isolations", "process", "--process-link", "tcp"],
            &["tcp"],
        ),
        (
            &["budget", "--isolations", "process", "--process-link", "udp"],
            &["--process-link udp", "bench network", "memfd"],
        ),
    ] {
        let (ok, _, err) = deltaloop(args);
        assert!(!ok, "{args:?} was accepted");
        for w in want {
            assert!(err.contains(w), "{args:?}: {w:?} not in: {err}");
        }
    }
}

/// `bench min-ts --hlog` with `--isolations thread,process`: the process configuration's runs are logged
/// as the thread one's (its workers count into the parent's mirror, one mapping they all map): its tags
/// are there, per round, and each holds what its workers counted.
#[test]
fn min_ts_logs_the_process_configurations_runs() {
    let d = common::fresh_out_dir("bench-iso-hlog");
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("min-ts.hlog");
    let v = json(
        &[
            common::SMALL_MIN_TS,
            &[
                "--isolations",
                "thread,process",
                "--rounds",
                "2",
                "--no-plain",
                "--hlog",
                path.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    assert_eq!(v["results"].as_array().unwrap().len(), 2, "{v}");
    let text = std::fs::read_to_string(&path).unwrap();
    let logged = deltaloop::export::hlog::read(text.as_bytes()).unwrap();
    let mut counts = std::collections::BTreeMap::<String, u64>::new();
    for i in &logged {
        *counts.entry(i.tag.clone()).or_default() += i.hist.len();
    }
    for isolation in ["", "-process-memfd"] {
        for r in 0..2 {
            for n in ["node_plant", "node_control", "link_encoder_control"] {
                let tag = format!("io-control-chained-rtrb{isolation}_r{r}_{n}");
                let c = counts
                    .get(&tag)
                    .unwrap_or_else(|| panic!("{tag}: {:?}", counts.keys()));
                assert!(*c > 0, "{tag}: nothing counted");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// `--plant replay:FILE` with `--isolations thread,process`: both isolations of the configuration run
/// controller-only (the counts go in the plant worker's job) and give their results.
#[test]
fn min_ts_replays_a_plant_in_both_isolations() {
    let d = common::fresh_out_dir("bench-iso-replay");
    std::fs::create_dir_all(&d).unwrap();
    let recorded = d.join("recorded.csv");
    let (ok, _, err) = deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "3000",
        "--trace",
        recorded.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    let plant = format!("replay:{}", recorded.display());
    let v = json(
        &[
            common::SMALL_MIN_TS,
            &[
                "--isolations",
                "thread,process",
                "--rounds",
                "2",
                "--no-plain",
                "--plant",
                &plant,
            ],
        ]
        .concat(),
    );
    let results = v["results"].as_array().expect("results");
    let (thread, process) = by_isolation(results);
    assert_eq!((thread.len(), process.len()), (1, 1), "{v}");
    for r in [thread[0], process[0]] {
        assert_eq!(r["rounds"].as_array().unwrap().len(), 2, "{r}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
