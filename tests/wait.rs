//! `--wait spin|sleep|hybrid`: every mode runs every period and says which wait it used; bad values are
//! refused naming the flag; `bench wakeup` reports a histogram per mode holding every wake-up. Behaviour
//! only: no timing figure is checked.

mod common;

use std::sync::atomic::AtomicBool;

use deltaloop::runtime::run_loop;
use deltaloop::runtime::wait::WaitMode;
use deltaloop::runtime::Mode;
use deltaloop::scenario::Scenario;
use serde_json::Value;

use common::deltaloop;

/// Each wait mode runs the whole loop (1 ms periods, 300 of them) and names itself in the report; the
/// causes still sum to the misses.
#[test]
fn every_wait_mode_runs_every_period() {
    for (mode, margin, name) in [
        (WaitMode::Spin, None, "spin"),
        (WaitMode::Sleep, None, "sleep"),
        (WaitMode::Hybrid, Some(200.0), "hybrid (margin 200.0 us)"),
    ] {
        let mut s = Scenario::default();
        s.timing.mode = Mode::Realtime;
        s.timing.placement = "sequential".into();
        s.timing.ts_s = 1e-3;
        s.timing.cycles = 300;
        s.timing.wait = mode;
        s.timing.wait_margin_us = margin;
        let built = s.build(false, None).unwrap();
        let r = run_loop(&built.spec, built.nodes, |_| {}, &AtomicBool::new(false)).unwrap();
        assert_eq!(r.cycles, 300, "{name}");
        assert_eq!(r.wait, name);
        assert_eq!(r.misses_by_cause.total(), r.deadline_misses, "{name}");
    }
}

#[test]
fn bad_wait_values_name_the_flag() {
    let (ok, _, err) = deltaloop(&["run", "--wait", "nap", "--cycles", "10"]);
    assert!(
        !ok && err.contains("'nap'") && err.contains("spin sleep hybrid"),
        "{err}"
    );
    let (ok, _, err) = deltaloop(&[
        "run",
        "--wait",
        "hybrid",
        "--wait-margin-us",
        "-3",
        "--cycles",
        "10",
    ]);
    assert!(
        !ok && err.contains("-3") && err.contains("[0, 1e6]"),
        "{err}"
    );
}

#[test]
fn bench_wakeup_reports_each_mode() {
    let (ok, out, err) = deltaloop(&["bench", "wakeup", "--samples", "40", "--json"]);
    assert!(ok, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    let modes = v["modes"].as_array().unwrap();
    let names: Vec<&str> = modes.iter().map(|m| m["wait"].as_str().unwrap()).collect();
    assert_eq!(names[..2], ["spin", "sleep"]);
    assert!(names[2].starts_with("hybrid (margin "), "{names:?}");
    for m in modes {
        let total: u64 = m["buckets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b.as_u64().unwrap())
            .sum();
        assert_eq!(total, 40, "{m}");
    }
    let (ok, _, err) = deltaloop(&["bench", "wakeup", "--samples", "3"]);
    assert!(
        !ok && err.contains("--samples 3") && err.contains("[10, 10000000]"),
        "{err}"
    );
}
