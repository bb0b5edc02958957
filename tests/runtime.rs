//! The partitioned loop's behaviour: lockstep determinism across placements and against the plain loop,
//! no lost or duplicated samples in real time, full links / late latches / watchdog provoked on purpose, and
//! clean shutdown at the end and on interrupt. No assertion here depends on how fast the machine is.

mod common;

use common::{bits, run, serial};

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use deltaloop::runtime::plain::run_plain;
use deltaloop::runtime::{run_loop, Mode, Overrun, Policy, RunReport};
use deltaloop::scenario::Scenario;

fn scenario(mode: Mode, policy: Policy, placement: &str, ts_s: f64, cycles: u64) -> Scenario {
    let mut s = common::scenario(mode, policy, placement, cycles);
    s.timing.ts_s = ts_s;
    s
}

/// 3000 periods of 50 us: the first move (from 10 ms to 85 ms) and part of the dwell.
const LOCKSTEP_CYCLES: u64 = 3000;

#[test]
fn lockstep_equals_the_plain_loop_under_every_placement() {
    let _g = serial();
    for policy in [Policy::Chained, Policy::Pipelined] {
        let base = scenario(Mode::Lockstep, policy, "sequential", 50e-6, LOCKSTEP_CYCLES);
        let built = base.build(true, None).unwrap();
        let plain = run_plain(built.nodes, policy, built.spec.ts_ns, LOCKSTEP_CYCLES, true);
        let expected = bits(&plain.trace);
        // chained: every period gives commands; pipelined: the control board starts at period 2
        let skip = if policy == Policy::Chained { 0 } else { 2 };
        assert_eq!(expected.len() as u64, LOCKSTEP_CYCLES - skip, "{policy}");
        // the loop really moved and tracked: the joints left home and came close to the reference
        let moved = plain
            .trace
            .iter()
            .map(|r| (r.q_meas[0] - plain.trace[0].q_meas[0]).abs())
            .fold(0.0, f64::max);
        assert!(
            moved > 2.0,
            "{policy}: joint 1 moved only {moved} rad (motor side)"
        );
        for placement in [
            "sequential",
            "io-control",
            "split",
            "plant+dac/encoder+control",
            "plant/encoder+control+dac",
        ] {
            let r = run(
                &scenario(Mode::Lockstep, policy, placement, 50e-6, LOCKSTEP_CYCLES),
                true,
            );
            let got = bits(&r.trace.as_ref().unwrap().rows);
            assert_eq!(got.len(), expected.len(), "{policy} {placement}");
            let first_diff = got.iter().zip(&expected).position(|(a, b)| a != b);
            assert_eq!(
                first_diff, None,
                "{policy} {placement}: trace differs from the plain loop"
            );
            let fin: Vec<u64> = r.final_joint_angles.iter().map(|v| v.to_bits()).collect();
            let fin_plain: Vec<u64> = plain
                .final_joint_angles
                .iter()
                .map(|v| v.to_bits())
                .collect();
            assert_eq!(fin, fin_plain, "{policy} {placement}: final state differs");
            assert_eq!(
                r.tracking().unwrap().max_abs_error_counts,
                plain.max_abs_error_counts
            );
            assert_eq!(
                (
                    r.deadline_misses,
                    r.late_latches,
                    r.full_links,
                    r.watchdog_trips
                ),
                (0, 0, 0, Some(0))
            );
            // lockstep latency is virtual: 0 chained, 3 periods pipelined
            let e2e_expected = if policy == Policy::Chained {
                1
            } else {
                150_000
            };
            assert!(
                (r.e2e_latency_ns.max as i64 - e2e_expected).abs() <= 150,
                "{policy} {placement}: {:?}",
                r.e2e_latency_ns
            );
        }
    }
}

/// Every link kind carries the same frames: lockstep over each, the memfd ring between processes'
/// included (here between threads), gives the plain loop's trace bit for bit.
#[test]
fn lockstep_is_the_plain_loop_over_every_link_kind() {
    let _g = serial();
    let policy = Policy::Pipelined;
    let base = scenario(Mode::Lockstep, policy, "sequential", 50e-6, 1000);
    let built = base.build(true, None).unwrap();
    let plain = run_plain(built.nodes, policy, built.spec.ts_ns, 1000, true);
    let expected = bits(&plain.trace);
    for kind in deltaloop_channels::LinkKind::ALL {
        let mut s = scenario(Mode::Lockstep, policy, "split", 50e-6, 1000);
        s.timing.link = kind;
        let r = run(&s, true);
        assert_eq!(bits(&r.trace.as_ref().unwrap().rows), expected, "{kind}");
        assert_eq!(r.full_links, 0, "{kind}");
    }
}

#[test]
fn lockstep_twice_gives_identical_bits() {
    let _g = serial();
    let s = scenario(Mode::Lockstep, Policy::Chained, "io-control", 50e-6, 2000);
    let a = run(&s, true);
    let b = run(&s, true);
    assert_eq!(bits(&a.trace.unwrap().rows), bits(&b.trace.unwrap().rows));
}

/// The pipelined loop's extra latency (three periods) is visible in the physics: it tracks worse than the
/// chained loop at the same sampling time.
#[test]
fn pipelining_adds_latency_that_the_physics_feels() {
    let _g = serial();
    let c = run(
        &scenario(Mode::Lockstep, Policy::Chained, "sequential", 100e-6, 2000),
        false,
    );
    let p = run(
        &scenario(
            Mode::Lockstep,
            Policy::Pipelined,
            "sequential",
            100e-6,
            2000,
        ),
        false,
    );
    assert!(
        p.tracking().unwrap().max_abs_error_counts[0]
            > c.tracking().unwrap().max_abs_error_counts[0]
    );
}

fn assert_no_lost_or_duplicated(r: &RunReport) {
    for (name, l) in &r.link_counters {
        assert_eq!(l.lost, 0, "{name}: {l:?}");
        assert_eq!(l.duplicated, 0, "{name}: {l:?}");
        assert_eq!(l.lost_by_design, 0, "{name}: {l:?}");
        assert_eq!(l.sent, l.received + l.in_flight, "{name}: {l:?}");
    }
}

#[test]
fn realtime_million_cycles_loses_and_duplicates_no_sample() {
    let _g = serial();
    for (policy, placement) in [
        (Policy::Chained, "io-control"),
        (Policy::Pipelined, "split"),
    ] {
        let r = run(
            &scenario(Mode::Realtime, policy, placement, 4e-6, 1_000_000),
            false,
        );
        assert_eq!(r.cycles, 1_000_000, "{policy}");
        assert_no_lost_or_duplicated(&r);
        let plant = &r.link_counters["plant->encoder"];
        assert_eq!(plant.sent, 1_000_000, "the plant sampled every period");
    }
}

/// In lockstep every D/A value is latched by its deadline: one per period after the first `1 + D` (`D` the
/// D/A board's depth: 0 chained, 3 pipelined), none late, no miss.
#[test]
fn lockstep_latches_every_dac_value_on_time() {
    let _g = serial();
    for (policy, depth) in [(Policy::Chained, 0), (Policy::Pipelined, 3)] {
        let r = run(
            &scenario(Mode::Lockstep, policy, "split", 50e-6, 2_000),
            false,
        );
        assert_eq!(r.latch_counters.on_time, 2_000 - 1 - depth, "{policy}");
        assert_eq!(
            (r.latch_counters.late, r.deadline_misses),
            (0, 0),
            "{policy}"
        );
        assert_eq!(r.miss_ratio, 0.0, "{policy}");
    }
}

/// At the end of a run the D/A board is stopped and the plant's latch takes its zero volts, even though
/// the last command the loop computed was not zero (the joints hold the robot against gravity).
#[test]
fn stopping_the_run_leaves_zero_volts_on_a_loop_that_was_driving() {
    let _g = serial();
    let r = run(
        &scenario(Mode::Lockstep, Policy::Chained, "io-control", 50e-6, 2_000),
        true,
    );
    let last = r.trace.as_ref().unwrap().rows.last().copied().unwrap();
    assert!(last.u_v.iter().any(|u| u.abs() > 1e-3), "{:?}", last.u_v);
    assert_eq!(r.final_dac_codes, [0, 0, 0]);
}

/// The control board takes three periods per step: its input link fills (counted, never blocking the
/// encoder), the D/A board stops getting fresh commands and its watchdog trips and writes zero.
#[test]
fn slow_control_fills_its_link_and_trips_the_watchdog() {
    let _g = serial();
    let mut s = scenario(Mode::Realtime, Policy::Chained, "io-control", 20e-6, 20_000);
    s.timing.link_capacity = 4;
    s.timing.watchdog_ms = 0.2; // 10 periods
    s.load_ns.control = 60_000;
    let r = run(&s, false);
    assert!(r.full_links > 0, "{}", r.table());
    assert!(
        r.link_counters["encoder->control"].full_events > 0,
        "{:?}",
        r.link_counters
    );
    assert!(r.watchdog_trips.unwrap() >= 1, "{}", r.table());
    assert!(r.deadline_misses > 0);
    assert_eq!(r.cycles, 20_000, "the plant went on at its own pace");
}

/// A worker timed by its input is busy from when the input came, not while it waited: with 100 us of
/// synthetic load on the plant, the control worker of io-control waits about 100 us for every sample, and
/// its busy time stays far below that, while the plant's worker carries the load in its own.
#[test]
fn a_worker_timed_by_its_input_is_not_busy_while_it_waits() {
    let _g = serial();
    let mut s = scenario(Mode::Lockstep, Policy::Chained, "io-control", 50e-6, 300);
    s.load_ns.plant = 100_000;
    let r = run(&s, false);
    let busy = |node: &str| {
        r.workers
            .iter()
            .find(|w| w.nodes.contains(&node))
            .map(|w| w.busy_ns.p50)
            .expect("a worker with the node")
    };
    assert!(busy("plant") >= 100_000, "{}", r.table());
    assert!(busy("control") < 50_000, "{}", r.table());
}

/// `--clock instant` (a global flag) puts the run on `Instant`, and the report says so; `--clock tsc`
/// either runs on the TSC or is refused, naming what the check found.
#[test]
fn the_clock_flag_chooses_the_runs_timebase() {
    let _g = serial();
    let args = |clock: &'static str| {
        [
            "--clock", clock, "run", "--mode", "realtime", "--ts", "50e-6", "--cycles", "200",
            "--json",
        ]
    };
    // The report is printed whether or not the run held: on a loaded machine (a debug build, other tests)
    // a short real-time run can miss every deadline, which fails it ("the run failed: ..."), and its
    // report still says which timebase it ran on.
    let (ok, out, err) = common::deltaloop(&args("instant"));
    assert!(ok || err.contains("the run failed"), "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    assert_eq!(v["clock"], "instant", "{v}");
    let (ok, out, err) = common::deltaloop(&args("tsc"));
    if ok || err.contains("the run failed") {
        let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
        assert_eq!(v["clock"], "tsc", "{v}");
    } else {
        assert!(err.contains("--clock tsc") && err.contains("TSC"), "{err}");
    }
}

/// The D/A board takes two periods per step: every value it writes latches after its deadline; the hardware
/// latch keeps the previous output meanwhile, and each late latch is counted.
#[test]
fn slow_dac_gives_late_latches() {
    let _g = serial();
    let mut s = scenario(Mode::Realtime, Policy::Chained, "split", 20e-6, 10_000);
    s.load_ns.dac = 40_000;
    let r = run(&s, false);
    assert!(r.late_latches > 0, "{}", r.table());
    assert!(r.deadline_misses >= r.late_latches);
    assert!(r.overruns["dac"] > 0);
    assert_no_lost_or_duplicated(&r);
}

/// The same slow D/A board from the command line: every period misses its deadline, yet D/A values
/// are latched (late), and the run exited 0 (as `deltaloop run --ts 1e-6 --cycles 20000` did, latching a
/// few values late at a period no machine meets). No period met its deadline: the run now fails, saying
/// how many of how many periods missed, its report written all the same. 2000 periods (40 ms): long
/// enough for latches, short enough that the following error stays far from its trip (a few % of it).
#[test]
fn a_run_in_which_every_period_missed_its_deadline_fails() {
    let _g = serial();
    let dir = common::fresh_out_dir("all-missed");
    let args = format!(
        "run --mode realtime --policy chained --placement split --ts 20e-6 --cycles 2000 \
         --load-ns dac=40000 --out {}",
        dir.display()
    );
    let (ok, _, err) = common::deltaloop(&args.split_whitespace().collect::<Vec<_>>());
    assert!(!ok && !err.contains("panicked"), "{err}");
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let (missed, checked) = (&v["deadline_misses"], &v["deadlines_checked"]);
    assert!(checked.as_u64().unwrap() > 0 && missed == checked, "{v}");
    assert!(v["late_latches"].as_u64().unwrap() > 0, "{v}");
    assert!(
        err.contains(&format!(
            "the run failed: no period met its deadline: {missed} of {checked} periods checked missed it"
        )),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn interrupt_stops_every_worker_at_the_same_period_and_reports() {
    let _g = serial();
    for mode in [Mode::Realtime, Mode::Lockstep] {
        let s = scenario(mode, Policy::Pipelined, "io-control", 20e-6, 200_000_000);
        let built = s.build(false, None).unwrap();
        let stop = AtomicBool::new(false);
        let r = std::thread::scope(|sc| {
            sc.spawn(|| {
                std::thread::sleep(Duration::from_millis(300));
                stop.store(true, Ordering::Relaxed);
            });
            run_loop(&built.spec, built.nodes, |_| {}, &stop).unwrap()
        });
        assert!(r.interrupted, "{mode}");
        assert!(
            r.cycles > 0 && r.cycles < 200_000_000,
            "{mode}: {}",
            r.cycles
        );
        let periods: Vec<u64> = r.workers.iter().map(|w| w.periods).collect();
        assert!(
            periods.iter().all(|&p| p == periods[0]),
            "{mode}: {periods:?}"
        );
        assert_eq!(r.final_dac_codes, [0, 0, 0]);
        assert_no_lost_or_duplicated(&r);
    }
}

/// Ctrl-C ends a run cleanly: every worker stopped, the D/A output at zero, the report of what ran
/// printed and written. The run did not do what was asked: it used to exit 0 all the same; it now exits
/// 130 (the shell's status for Ctrl-C) and says on stderr how many of its periods ran.
#[cfg(unix)]
#[test]
fn ctrl_c_on_the_binary_ends_cleanly_with_the_report_and_exit_130() {
    let _g = serial();
    let dir = common::fresh_out_dir("ctrl-c");
    let out_dir = dir.display().to_string();
    // lockstep: a loaded machine can make a real-time run fault (the robot falls onto a joint stop
    // while the watchdog holds zero), which fails the run; the interrupt is what is tested here
    let out = common::interrupted(
        &[
            "run", "--mode", "lockstep", "--cycles", "5000000", "--ts", "20e-6", "--json", "--out",
            &out_dir,
        ],
        Duration::from_millis(1500),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["interrupted"], true);
    let cycles = v["cycles"].as_u64().unwrap();
    assert!(cycles < 5_000_000, "{cycles}");
    assert!(
        err.contains(&format!(
            "error: the run was interrupted after {cycles} of 5000000 periods"
        )),
        "{err}"
    );
    // the report written is the one printed, and the trace has a row per period that ran
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(
        (&written["interrupted"], &written["cycles"]),
        (&v["interrupted"], &v["cycles"])
    );
    let rows = std::fs::read_to_string(dir.join("trace.csv"))
        .unwrap()
        .lines()
        .count() as u64;
    assert_eq!(rows, cycles + 1, "a header and a row per period");
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(v["final_dac_codes"], serde_json::json!([0, 0, 0]));
    for key in [
        "placement",
        "mode",
        "policy",
        "ts_s",
        "cycles",
        "deadline_misses",
        "late_latches",
        "full_links",
        "watchdog_trips",
        "e2e_latency_ns",
        "nodes",
        "links",
        "tracking",
        "cores",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    for q in ["p50", "p99", "p999", "max"] {
        assert!(v["e2e_latency_ns"][q].is_u64(), "{q}");
    }
    assert_eq!(
        v["tracking"]["max_abs_error_counts"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
    for n in ["plant", "encoder", "control", "dac"] {
        assert!(v["nodes"][n]["p99"].is_u64(), "{n}");
        assert!(v["cores"][n].is_u64(), "{n}");
    }
}

#[test]
fn bad_run_flags_name_the_value() {
    let (ok, _, err) = common::deltaloop(&[
        "run",
        "--placement",
        "plant+encoder+dac@7/control",
        "--cycles",
        "10",
    ]);
    assert!(!ok);
    assert!(err.contains("core 7"), "{err}");
    let (ok, _, err) = common::deltaloop(&["run", "--ts", "-1", "--cycles", "10"]);
    assert!(!ok);
    assert!(err.contains("-1"), "{err}");
}

/// A plant that needs 2.5 periods per step: catching up, the loop falls further behind every period;
/// skipping, it goes to the current period each time, so it is never more than a period late, and the skipped
/// samples are counted as misses. Neither loses or duplicates a frame.
#[test]
fn overrun_skip_stays_on_time_where_catch_up_falls_behind() {
    let _g = serial();
    let ts_ns = 20_000;
    let mut results = Vec::new();
    for overrun in [Overrun::CatchUp, Overrun::Skip] {
        let mut s = scenario(Mode::Realtime, Policy::Chained, "io-control", 20e-6, 5_000);
        s.timing.overrun = overrun;
        s.load_ns.plant = 50_000;
        let r = run(&s, false);
        assert_no_lost_or_duplicated(&r);
        assert_eq!(
            r.cycles, 5_000,
            "{overrun}: the run reached its last period"
        );
        results.push(r);
    }
    let (catch_up, skip) = (&results[0], &results[1]);
    let w0 = |r: &RunReport| {
        r.workers
            .iter()
            .find(|w| w.nodes.contains(&"plant"))
            .unwrap()
            .clone()
    };
    assert_eq!(w0(catch_up).skipped_periods, 0);
    assert!(
        w0(catch_up).release_jitter_ns.p50 > 10 * ts_ns,
        "{:?}",
        w0(catch_up).release_jitter_ns
    );
    assert!(
        w0(skip).skipped_periods > 1_000,
        "{}",
        w0(skip).skipped_periods
    );
    assert!(
        w0(skip).release_jitter_ns.p99 < ts_ns,
        "{:?}",
        w0(skip).release_jitter_ns
    );
    let plant_samples = skip.link_counters["plant->encoder"].sent;
    assert_eq!(
        plant_samples + w0(skip).skipped_periods,
        5_000,
        "every period was run or skipped"
    );
    assert!(skip.deadline_misses >= w0(skip).skipped_periods - 2);
}

/// The noise table gives each worker's run-queue wait (schedstat: runnable, not running), as the report
/// holds it: an RT-throttling pause of a worker timed by its input shows there even where the worker's
/// gap log has nothing (it waits for its input, not for a release).
#[test]
fn the_noise_table_shows_each_workers_run_queue_wait() {
    let _g = serial();
    let r = run(
        &scenario(Mode::Realtime, Policy::Chained, "io-control", 100e-6, 2_000),
        false,
    );
    let table = r.table();
    let mut lines = table.lines().skip_while(|l| !l.starts_with("noise "));
    let header = lines.next().expect("a noise table");
    assert!(
        header.contains("invcsw   vcsw rq wait us faults"),
        "{header}"
    );
    assert_eq!(r.noise.len(), 2, "{table}");
    for n in &r.noise {
        let row = lines.next().expect("a row per worker");
        let cells: Vec<&str> = row.split_whitespace().collect();
        // w<i> cpu<c>, run ms, noise us, avail%, longest us, own, os, host, invcsw, vcsw, rq wait us, ...
        assert_eq!(cells[0], format!("w{}", n.worker), "{row}");
        let shown = n
            .thread
            .runqueue_wait_ns
            .map_or("-".to_string(), |v| (v / 1000).to_string());
        assert_eq!(cells[10], n.thread.voluntary_switches.to_string(), "{row}");
        assert_eq!(cells[11], shown, "{row}");
    }
}
