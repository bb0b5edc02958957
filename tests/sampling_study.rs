//! `deltaloop study`: the instability criterion on signals whose decay rate is known in closed form, the
//! studies' lockstep loop against the runtime's, the time-domain XR_max against the linear analysis and the
//! paper's trend, determinism, shards, and bad input.

mod common;

use common::deltaloop;
use deltaloop_sim::delta::Configuration;

use deltaloop::runtime::plain::run_plain;
use deltaloop::runtime::Policy;
use deltaloop::study::instability::{envelope, Criterion, Reason, DAC_LSB_V};
use deltaloop::study::lockstep::{self, LoopRun, Misses};
use deltaloop::study::xr_max::{self, judge_at, linear_xr_max, Point, Search};
use deltaloop::study::{build_nodes, Case};

/// `x(t) = c + b t + a t^2 + A e^(sigma t) sin(w t)`: the envelope's fitted rate is `sigma`.
#[test]
fn criterion_recovers_known_decay_and_growth_rates() {
    let ts = 1e-4;
    let w = std::f64::consts::TAU * 230.0;
    for sigma in [-40.0, -12.0, -3.0, 0.0, 4.0, 15.0] {
        let x: Vec<f64> = (0..2000)
            .map(|k| {
                let t = k as f64 * ts;
                0.3 + 2.0 * t - 5.0 * t * t + 0.5 * (sigma * t).exp() * (w * t).sin()
            })
            .collect();
        let env = envelope(&x, ts, 0.0, 48, DAC_LSB_V);
        assert!(env.used >= 3, "sigma {sigma}: {} windows used", env.used);
        assert!(
            (env.rate_per_s - sigma).abs() < 0.6 + 0.02 * sigma.abs(),
            "sigma {sigma}: fitted {}",
            env.rate_per_s
        );
    }
}

/// Below the floor nothing oscillates; a run that clipped the D/A or whose plant faulted is unstable
/// whatever its envelope.
#[test]
fn criterion_flags_floor_saturation_and_faults() {
    let ts = 1e-4;
    let quiet = vec![1.0; 1000];
    let env = envelope(&quiet, ts, 0.0, 48, DAC_LSB_V);
    assert_eq!(env.used, 0);
    assert_eq!(env.rate_per_s, f64::NEG_INFINITY);
    let mut run = LoopRun {
        ts_s: ts,
        t_s: (0..1000).map(|k| k as f64 * ts).collect(),
        q_ref: vec![[0.0; 3]; 1000],
        q_meas: vec![[0.0; 3]; 1000],
        u_v: vec![[1.0, 0.0, 0.0]; 1000],
        saturated_cum: vec![0; 1000],
        ..LoopRun::default()
    };
    let c = Criterion::default();
    assert!(c.judge(&run, 0.05).stable);
    // a clip before the move's end does not count; one after it does
    run.saturated_cum[100..].fill(1);
    assert!(c.judge(&run, 0.05).stable);
    run.saturated_cum[900..].fill(2);
    let v = c.judge(&run, 0.05);
    assert!(!v.stable && v.reason == Reason::Saturated, "{v:?}");
    run.plant_fault = Some("left the workspace".into());
    assert_eq!(c.judge(&run, 0.05).reason, Reason::PlantFault);
}

/// The studies' loop with 0 and 3 periods of delay is the runtime's chained and pipelined lockstep, bit for
/// bit (its plain reference loop, which the runtime's tests hold equal to every placement).
#[test]
fn study_loop_is_the_runtime_chained_and_pipelined_loop() {
    for (d, policy) in [(0.0, Policy::Chained), (3.0, Policy::Pipelined)] {
        let case = Case {
            delay_periods: d,
            duration_s: 0.12,
            ..Case::section_v(12.0, 0.3e-3, Configuration::WholeRobot)
        };
        let cycles = 400;
        let mine = lockstep::run(
            build_nodes(&case).unwrap(),
            case.ts_s,
            cycles,
            d,
            &Misses::default(),
        );
        let theirs = run_plain(build_nodes(&case).unwrap(), policy, 300_000, cycles, true);
        // the pipeline has not reached the control board with the last samples of the run yet
        let depth = if d > 0.0 { 2 } else { 0 };
        assert_eq!(mine.u_v.len(), theirs.trace.len() + depth, "{policy:?}");
        for (i, row) in theirs.trace.iter().enumerate() {
            assert_eq!(mine.u_v[i], row.u_v, "{policy:?} row {i}");
            assert_eq!(mine.q_meas[i], row.q_meas, "{policy:?} row {i}");
        }
        if d == 0.0 {
            assert_eq!(mine.max_abs_error_counts, theirs.max_abs_error_counts);
        }
    }
}

fn sole(ts_s: f64) -> Point {
    Point {
        ts_s,
        policy: "pipelined",
        delay_periods: 3.0,
        arm: Configuration::SoleArm,
    }
}

/// Known stable and known unstable: the linear analysis puts the pipelined sole arm's limit at 0.3 ms at
/// XR 11.68; XR 8 decays, XR 16 grows into the D/A's range.
#[test]
fn criterion_passes_a_stable_run_and_flags_an_unstable_one() {
    let s = Search::default();
    let v = judge_at(&sole(0.3e-3), 8.0, &s).unwrap();
    assert!(v.stable, "{v:?}");
    let v = judge_at(&sole(0.3e-3), 16.0, &s).unwrap();
    assert!(!v.stable, "{v:?}");
}

/// The pipelined sole arm's time-domain XR_max at the paper's three sampling times is within [1.0, 1.2] of
/// the linear prediction (the dry friction damps the oscillation a little: the time domain stands a little
/// more), the linear prediction is `margins --sweep-xr --delay-samples 3`'s, XR_max rises as Ts falls,
/// and the whole robot (whose plate and forearms double the inertia at the home pose) stands at least
/// the sole arm's XR.
#[test]
fn time_domain_xr_max_agrees_with_the_linear_analysis_and_rises_as_ts_falls() {
    let points: Vec<(usize, Point)> = [0.3e-3, 0.2e-3, 0.16e-3]
        .into_iter()
        .map(sole)
        .chain([Point {
            arm: Configuration::WholeRobot,
            ..sole(0.3e-3)
        }])
        .enumerate()
        .collect();
    let rows = xr_max::run(&points, &Search::default(), false, &|| {}).unwrap();
    let mut last = 0.0;
    for (r, lin_want) in rows.iter().zip([11.68, 14.52, 16.71]) {
        let td = r.xr_max_time_domain.unwrap();
        let lin = r.xr_max_linear.unwrap();
        assert!((lin - lin_want).abs() < 0.01, "{}: linear {lin}", r.ts_s);
        assert!(
            (1.0..=1.2).contains(&(td / lin)),
            "Ts {}: time domain {td} vs linear {lin}",
            r.ts_s
        );
        assert!(td > last, "Ts {}: {td} after {last}", r.ts_s);
        let (lo, hi) = r.search.bracket;
        assert!(hi.unwrap() / lo <= 1.02 + 1e-12, "bracket {lo} {hi:?}");
        last = td;
    }
    let whole = rows[3].xr_max_time_domain.unwrap();
    assert!(
        whole >= rows[0].xr_max_time_domain.unwrap(),
        "whole robot {whole} vs sole arm {:?}",
        rows[0].xr_max_time_domain
    );
    let lin_whole = linear_xr_max(
        0.3e-3,
        3.0,
        Configuration::WholeRobot,
        200.0 * std::f64::consts::PI,
    )
    .unwrap()
    .unwrap();
    assert!(lin_whole > rows[0].xr_max_linear.unwrap());
}

/// Same inputs, same JSON, and the merge of the shards is the single run's JSON.
#[test]
fn outputs_repeat_and_shards_merge_into_the_single_run() {
    let dir = std::env::temp_dir().join(format!("deltaloop-study-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = [
        "study",
        "xr-max",
        "--ts",
        "0.3e-3,0.2e-3,0.16e-3",
        "--json",
        "--no-ablations",
    ];
    let (ok, whole, err) = deltaloop(&base);
    assert!(ok, "{err}");
    let (ok, again, _) = deltaloop(&base);
    assert!(ok);
    assert_eq!(whole, again, "two runs differ");
    let mut files = Vec::new();
    for k in 1..=2 {
        let f = dir.join(format!("shard{k}.json"));
        let shard = format!("{k}/2");
        let mut args = base.to_vec();
        args.extend(["--shard", &shard, "--out", f.to_str().unwrap()]);
        let (ok, _, err) = deltaloop(&args);
        assert!(ok, "{err}");
        files.push(f);
    }
    let (ok, merged, err) = deltaloop(&[
        "study",
        "merge",
        files[1].to_str().unwrap(),
        files[0].to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let a: serde_json::Value = serde_json::from_str(&whole).unwrap();
    let b: serde_json::Value = serde_json::from_str(&merged).unwrap();
    assert_eq!(a, b);
    assert_eq!(a["results"].as_array().unwrap().len(), 3);
    let (ok, _, err) = deltaloop(&["study", "merge", files[0].to_str().unwrap()]);
    assert!(!ok && err.contains("shard 2/2 is missing"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Every flag is checked before any run: the error names the flag, the value and the bound.
#[test]
fn bad_input_is_refused_before_any_run() {
    let many: Vec<String> = (0..65).map(|i| format!("{}e-4", 1 + i % 9)).collect();
    let many = many.join(",");
    for (args, want) in [
        (vec!["--ts", "0"], vec!["--ts", "0", "1e-6"]),
        (vec!["--ts", "0.5"], vec!["--ts", "0.5", "0.01"]),
        (vec!["--ts", "nan"], vec!["--ts", "NaN"]),
        (vec!["--ts", many.as_str()], vec!["--ts", "65", "64"]),
        (vec!["--shard", "3/2"], vec!["--shard", "3/2", "N = 2"]),
        (vec!["--shard", "1-2"], vec!["--shard", "K/N"]),
        (
            vec!["--delay-periods", "-1"],
            vec!["--delay-periods", "-1", "64"],
        ),
        (
            vec!["--delay-periods", "100"],
            vec!["--delay-periods", "100", "64"],
        ),
    ] {
        let mut a = vec!["study", "xr-max"];
        a.extend(&args);
        let (ok, _, err) = deltaloop(&a);
        assert!(!ok, "{args:?} accepted");
        for w in want {
            assert!(err.contains(w), "{args:?}: '{w}' not in: {err}");
        }
    }
}

/// Section V: 24 runs (6 panels, labels 1-4), every label-4 error equal to the shipped scenario's under the
/// runtime (the paper's one-motor move is the scenarios' default), and the paper's claim: P-P-PI at XR 10
/// has about half of P-PI's whole-robot error.
#[test]
fn section_v_covers_every_panel_and_matches_the_scenarios() {
    use deltaloop::study::section_v;
    let (rows, runs) = section_v::run(&|| {}).unwrap();
    assert_eq!(rows.len(), 24);
    assert_eq!(runs.len(), 24);
    let labels: Vec<u8> = rows.iter().map(|r| r.feedforward).collect();
    assert_eq!(&labels[..8], &[1, 2, 3, 4, 1, 2, 3, 4]);
    for (i, p) in section_v::PANELS.iter().enumerate() {
        let mut s = deltaloop::scenario::Scenario::from_file(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("scenarios")
                .join(format!("{}.toml", p.name)),
        )
        .unwrap();
        s.timing.duration_s = section_v::RUN_S;
        let b = s.build(false, None).unwrap();
        let rep = deltaloop::runtime::run_loop(
            &b.spec,
            b.nodes,
            |_| {},
            &std::sync::atomic::AtomicBool::new(false),
        )
        .unwrap();
        let row = &rows[4 * i + 3];
        assert_eq!(row.name, format!("{}-ff4", p.name));
        assert_eq!(row.outcome.status, "ok", "{}", row.name);
        assert_eq!(
            row.outcome.max_abs_error_counts,
            Some(rep.tracking().unwrap().max_abs_error_counts[0]),
            "{}",
            row.name
        );
    }
    let err = |name: &str| {
        rows.iter()
            .find(|r| r.name == name)
            .and_then(|r| r.outcome.max_abs_error_counts)
            .unwrap()
    };
    let ratio = err("fig9-pppi-xr10-whole-robot-ff4") / err("fig8-ppi-whole-robot-ff4");
    assert!((0.3..0.6).contains(&ratio), "P-P-PI / P-PI = {ratio}");
}

/// A fractional delay lies between its neighbours: the sole arm at 0.3 ms stands less XR the longer the
/// command waits, and `--delay-periods 3` is the pipelined policy.
#[test]
fn xr_max_falls_as_the_delay_grows_fractional_included() {
    let at = |d: f64| {
        let p = Point {
            delay_periods: d,
            policy: "custom",
            ..sole(0.3e-3)
        };
        xr_max::search_point(&p, &Search::default(), &|| {})
            .unwrap()
            .xr_max
            .unwrap()
    };
    let (d2, d25, d3) = (at(2.0), at(2.5), at(3.0));
    assert!(d2 > d25 && d25 > d3, "{d2} {d25} {d3}");
    let pipelined = xr_max::search_point(&sole(0.3e-3), &Search::default(), &|| {})
        .unwrap()
        .xr_max
        .unwrap();
    assert_eq!(d3, pipelined);
}

/// ts-curve takes its sampling times from a bench file and its delay from a run report (latency
/// percentiles in periods), and refuses values out of range naming the key.
#[test]
fn ts_curve_reads_bench_and_run_files_and_refuses_bad_ones() {
    let dir = std::env::temp_dir().join(format!("deltaloop-tscurve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bench = dir.join("bench.json");
    std::fs::write(
        &bench,
        r#"{"results": [{"placement": "io-control", "policy": "pipelined", "link": "rtrb", "work_bound_ts_s": 1.6e-4}]}"#,
    )
    .unwrap();
    let run = dir.join("run.json");
    std::fs::write(
        &run,
        r#"{"ts_s": 3e-4, "miss_ratio": 0.0, "e2e_latency_ns": {"p50": 150000, "p99": 600000, "p999": 0, "max": 0}}"#,
    )
    .unwrap();
    let (ok, out, err) = deltaloop(&[
        "study",
        "ts-curve",
        "--ts",
        "3e-4",
        "--no-svf-sweep",
        "--from-bench",
        bench.to_str().unwrap(),
        "--from-run",
        run.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let pts = v["points"].as_array().unwrap();
    // 0.3 ms chained and pipelined, the bench's 0.16 ms pipelined, the run's p50 and p99
    assert_eq!(pts.len(), 5, "{out}");
    let delays: Vec<f64> = pts
        .iter()
        .map(|p| p["delay_periods"].as_f64().unwrap())
        .collect();
    for (got, want) in delays.iter().zip([0.0, 3.0, 3.0, 0.5, 2.0]) {
        assert!((got - want).abs() < 1e-9, "{delays:?}");
    }
    assert_eq!(pts[2]["ts_s"].as_f64(), Some(1.6e-4));
    for p in pts {
        assert!(p["max_abs_error_counts"].as_f64().unwrap() > 0.0, "{p}");
        assert!(p["best"].as_bool().unwrap());
    }
    // a longer delay stands less XR
    let xr = |i: usize| pts[i]["xr_max_time_domain"].as_f64().unwrap();
    assert!(xr(3) > xr(4) && xr(0) > xr(1), "{out}");
    std::fs::write(
        &bench,
        r#"{"results": [{"placement": "x", "policy": "chained", "link": "rtrb", "work_bound_ts_s": 1e-9}]}"#,
    )
    .unwrap();
    let (ok, _, err) = deltaloop(&["study", "ts-curve", "--from-bench", bench.to_str().unwrap()]);
    assert!(
        !ok && err.contains("results[0].work_bound_ts_s") && err.contains("1e-6"),
        "{err}"
    );
    std::fs::write(&run, r#"{"ts_s": 3e-4, "miss_ratio": 0.0}"#).unwrap();
    let (ok, _, err) = deltaloop(&["study", "ts-curve", "--from-run", run.to_str().unwrap()]);
    assert!(!ok && err.contains("e2e_latency_ns.p50"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Robustness: every design against every payload and inertia, and the error grows with both (more mass
/// on the plate couples more torque into joint 1; more inertia lags the same command more).
#[test]
fn robustness_error_grows_with_payload_and_inertia() {
    use deltaloop::study::robustness;
    let rows = robustness::run(&|| {}).unwrap();
    assert_eq!(rows.len(), 3 * (5 + 6));
    for d in robustness::DESIGNS {
        for varied in ["payload", "inertia"] {
            let e: Vec<f64> = rows
                .iter()
                .filter(|r| r.design == d.name && r.varied == varied)
                .map(|r| r.max_abs_error_counts.unwrap())
                .collect();
            assert!(
                e.windows(2).all(|w| w[1] > w[0]),
                "{} {varied}: {e:?}",
                d.name
            );
        }
    }
}

/// Where the time domain falls short of the linear prediction at short sampling times, the encoder's
/// quantization explains it: at 10 us chained, the sole arm with a 2^24 counts/rev encoder comes back to
/// the linear limit (within 15 %), more than twice what it stands with the paper's 10 000 counts/rev.
#[test]
fn quantization_sets_the_limit_at_short_sampling_times() {
    use deltaloop::study::PlantChange;
    let p = Point {
        policy: "chained",
        delay_periods: 0.0,
        ..sole(10e-6)
    };
    let coarse = xr_max::search_point(&p, &Search::default(), &|| {})
        .unwrap()
        .xr_max
        .unwrap();
    let fine = Search {
        plant: PlantChange {
            fine_encoder: true,
            ..PlantChange::default()
        },
        ..Search::default()
    };
    let fine = xr_max::search_point(&p, &fine, &|| {})
        .unwrap()
        .xr_max
        .unwrap();
    let lin = linear_xr_max(
        10e-6,
        0.0,
        Configuration::SoleArm,
        200.0 * std::f64::consts::PI,
    )
    .unwrap()
    .unwrap();
    assert!(
        (fine / lin - 1.0).abs() < 0.15,
        "fine encoder {fine} vs linear {lin}"
    );
    assert!(
        fine > 2.0 * coarse,
        "fine {fine} vs 10 000 counts/rev {coarse}"
    );
}

/// ts-curve's shards (a source with all its filters each) merge into the single run's JSON, the filters
/// kept being those sampled at least 10 times their frequency (1 at 1 ms, 3 at 0.16 ms).
#[test]
fn ts_curve_shards_merge_into_the_single_run() {
    let dir = std::env::temp_dir().join(format!("deltaloop-tsshard-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = ["study", "ts-curve", "--ts", "1e-3,1.6e-4", "--json"];
    let (ok, whole, err) = deltaloop(&base);
    assert!(ok, "{err}");
    let a: serde_json::Value = serde_json::from_str(&whole).unwrap();
    let per_source: Vec<usize> = [1e-3, 1.6e-4]
        .iter()
        .map(|t| {
            a["points"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|p| p["ts_s"].as_f64() == Some(*t) && p["policy"] == "chained")
                .count()
        })
        .collect();
    assert_eq!(per_source, vec![1, 3]);
    let mut files = Vec::new();
    for k in 1..=3 {
        let f = dir.join(format!("ts{k}.json"));
        let shard = format!("{k}/3");
        let out_dir = dir.join(format!("d{k}"));
        let mut args = base.to_vec();
        args.extend(["--shard", &shard, "--out", out_dir.to_str().unwrap()]);
        let (ok, out, err) = deltaloop(&args);
        assert!(ok, "{err}");
        std::fs::write(&f, out).unwrap();
        files.push(f);
    }
    let mut args = vec!["study", "merge"];
    args.extend(files.iter().map(|f| f.to_str().unwrap()));
    let (ok, merged, err) = deltaloop(&args);
    assert!(ok, "{err}");
    let b: serde_json::Value = serde_json::from_str(&merged).unwrap();
    assert_eq!(a, b);
    std::fs::remove_dir_all(&dir).ok();
}
