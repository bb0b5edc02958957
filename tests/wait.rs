//! `--wait spin|sleep|hybrid`: every mode runs every period and says which wait it used; a sleeping wait
//! gives every worker's core back between periods (the plant's and the chained boards' too) and loses no
//! sample; bad values are refused naming the flag; `bench wakeup` reports a histogram per mode holding
//! every wake-up. Behaviour only: no timing figure is checked.

mod common;

use std::sync::atomic::AtomicBool;

use deltaloop::runtime::account::ledger::Ledger;
use deltaloop::runtime::run_loop;
use deltaloop::runtime::time::wait::WaitMode;
use deltaloop::runtime::{Mode, Policy};
use deltaloop::scenario::Scenario;
use serde_json::Value;

use common::{deltaloop, serial};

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
        s.timing.placement = "sequential".parse().unwrap();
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

/// With a hybrid wait every worker sleeps between its periods, whatever it waits for: the plant's worker
/// (which latches the D/A values as they come, and used to spin whatever the wait), a released board, and
/// a worker of chained boards timed by their input (which used to spin for it). That is what keeps
/// SCHED_FIFO workers under the kernel's RT throttling. Counted by the kernel: each worker's voluntary
/// context switches, in at least one period of five, against next to none when they spin; and no sample
/// is lost or left unaccounted for (the ledger balances).
/// Why a worker's run says the machine kept it off its core, if it does: involuntary context switches in
/// at least one period of ten, or a tenth of the run runnable but waiting for its CPU (schedstat).
fn busy(switched: i64, waited_ns: Option<u64>, runtime_ns: u64, periods: u64) -> Option<String> {
    let waited_ns = waited_ns.unwrap_or(0);
    if switched >= periods as i64 / 10 {
        Some(format!(
            "{switched} involuntary switches in {periods} periods"
        ))
    } else if waited_ns.saturating_mul(10) >= runtime_ns {
        Some(format!(
            "{} ms of its {} ms waiting for its CPU",
            waited_ns / 1_000_000,
            runtime_ns / 1_000_000
        ))
    } else {
        None
    }
}

#[test]
fn a_sleeping_wait_gives_every_worker_its_core_back_between_periods() {
    let _g = serial();
    const PERIODS: u64 = 300;
    for policy in [Policy::Chained, Policy::Pipelined] {
        for placement in ["io-control", "split"] {
            let mut sleeps = Vec::new();
            for (mode, margin) in [(WaitMode::Spin, None), (WaitMode::Hybrid, Some(200.0))] {
                let mut s = Scenario::default();
                s.timing.mode = Mode::Realtime;
                s.timing.policy = policy;
                s.timing.placement = placement.parse().unwrap();
                s.timing.ts_s = 1e-3;
                s.timing.cycles = PERIODS;
                s.timing.wait = mode;
                s.timing.wait_margin_us = margin;
                let built = s.build(false, None).unwrap();
                let r =
                    run_loop(&built.spec, built.nodes, |_| {}, &AtomicBool::new(false)).unwrap();
                let what = format!("{policy} {placement} {}", r.wait);
                assert_eq!(r.cycles, PERIODS, "{what}");
                let l = Ledger::of(&r);
                assert!(l.broken.is_empty(), "{what}:\n{}", l.table());
                assert_eq!(r.noise.len(), 2, "{what}");
                sleeps.push((
                    what,
                    r.noise
                        .iter()
                        .map(|n| {
                            let t = &n.thread;
                            let why = busy(
                                t.involuntary_switches,
                                t.runqueue_wait_ns,
                                n.runtime_ns,
                                PERIODS,
                            );
                            (t.voluntary_switches, why)
                        })
                        .collect::<Vec<_>>(),
                ));
            }
            let (spin, hybrid) = (&sleeps[0], &sleeps[1]);
            // at least one period in five: a worker woken late by a loaded machine (CI's debug build
            // beside a build) finds its wake point past and does not sleep in that period; quiet, it
            // sleeps in nearly every one, and without its sleep it slept 0 times. Where the kernel kept the
            // worker off its core (taken away involuntarily in one period in ten, or runnable but waiting
            // for its CPU a tenth of the run), its wake points passed while it waited: the count says
            // nothing about the wait, and the check is skipped, saying why.
            for (w, (n, busy)) in hybrid.1.iter().enumerate() {
                let n = *n;
                if n < PERIODS as i64 / 5 {
                    if let Some(why) = busy {
                        eprintln!(
                            "{}: worker {w} slept {n} times; not checked: the machine was busy ({why})",
                            hybrid.0
                        );
                        continue;
                    }
                }
                assert!(
                    n >= PERIODS as i64 / 5,
                    "{}: worker {w} slept {n} times",
                    hybrid.0
                );
            }
            for (w, &(n, _)) in spin.1.iter().enumerate() {
                assert!(
                    n < PERIODS as i64 / 10,
                    "{}: worker {w} slept {n} times",
                    spin.0
                );
            }
        }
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
