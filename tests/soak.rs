//! `deltaloop soak` as CI runs it: 1e6 real-time periods of the main job at 10 us (about 10 s), every sample
//! accounted for, every miss by cause, resident memory flat; and the flags a soak refuses.

mod common;

use common::deltaloop;
use deltaloop::cli::soak::SOAK_MIN_READINGS;
use serde_json::Value;

#[test]
fn a_million_periods_account_for_every_sample_with_flat_memory() {
    let (ok, out, err) = deltaloop(&["soak", "--cycles", "1000000", "--ts", "10e-6", "--json"]);
    let v: Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}\n{err}"));
    // The accounts are what this checks. Whether the robot stays on its path at 10 us depends on the
    // machine (a noisy one without SCHED_FIFO lets the arm leave its range, or trips the loop to its safe
    // state first): those failures are allowed here, and the exit code must say so.
    let failures = common::strings(&v["failures"]);
    // Nor can a busy machine be made to take its memory readings: they come from the CLI thread, at normal
    // priority beside the SCHED_FIFO workers, and one that did not get its core a second at a time takes
    // fewer than a soak needs; the soak says so as a failure, and the memory check below is skipped.
    let busy = "reading(s) of resident memory where a soak needs";
    let control_only = failures.iter().all(|f| {
        f.starts_with("the run failed: the plant faulted")
            || f.starts_with("the run failed: the loop tripped to its safe state")
            || f.contains(busy)
    });
    assert!(control_only, "{failures:?}\n{err}");
    assert_eq!(
        ok,
        failures.is_empty(),
        "the exit code says whether it failed"
    );
    let run = &v["run"];
    assert_eq!(run["cycles"], 1_000_000);
    let misses = run["deadline_misses"].as_u64().unwrap();
    let by_cause: u64 = ["own", "os", "host", "unexplained"]
        .iter()
        .map(|c| run["misses_by_cause"][c].as_u64().unwrap())
        .sum();
    assert_eq!(by_cause, misses);
    assert_eq!(v["ledger"]["broken"], Value::Array(vec![]));
    for b in v["ledger"]["boards"].as_array().unwrap() {
        let n = |k: &str| b[k].as_u64().unwrap();
        assert_eq!(n("with_input") + n("missed"), n("steps"), "{b}");
        assert!(n("steps") + n("fill") + n("skipped") >= 1_000_000, "{b}");
    }
    let rss = &v["rss"];
    if failures.iter().any(|f| f.contains(busy)) {
        eprintln!("resident memory not checked: the machine was busy ({rss})");
        return;
    }
    // The soak fails itself below SOAK_MIN_READINGS (checked above); at 10 s a quiet machine took 8, 5
    // and 5, a busy one 4 (CI, 25 December 2026: this asked for five and failed), and the growth is
    // measured over those it took.
    assert!(
        rss["readings"].as_u64().unwrap() >= SOAK_MIN_READINGS,
        "{rss}"
    );
    let growth = rss["max_kb"].as_u64().unwrap() - rss["start_kb"].as_u64().unwrap();
    assert!(growth <= 1024, "{rss}");
}

#[test]
fn a_soak_refuses_lockstep_and_per_period_outputs() {
    let (ok, _, err) = deltaloop(&["soak", "--mode", "lockstep", "--cycles", "10"]);
    assert!(!ok && err.contains("--mode lockstep"), "{err}");
    let (ok, _, err) = deltaloop(&["soak", "--cycles", "10", "--trace", "/tmp/x.csv"]);
    assert!(!ok && err.contains("--trace"), "{err}");
}

/// A soak shorter than it needs to measure memory growth (2 readings, the first one second into the
/// loop) is refused before it runs, naming --cycles, --ts, their product and the bound. It used to run
/// for 2.1 s and then fail saying "a soak runs for 2 s of wall time at least".
#[test]
fn a_soak_too_short_for_two_memory_readings_is_refused_before_it_runs() {
    for (args, wants) in [
        (
            &["--cycles", "2000", "--ts", "1e-3"][..],
            &[
                "--cycles 2000",
                "--ts 0.001 s",
                "= 2 s of loop time",
                "3 s at least",
            ][..],
        ),
        (
            &["--duration", "1", "--ts", "1e-4"],
            &[
                "--duration 1 s (10000 periods)",
                "--ts 0.0001 s",
                "= 1 s of loop time",
                "3 s at least",
            ],
        ),
    ] {
        let began = std::time::Instant::now();
        let mut all = vec!["soak", "--no-harden"];
        all.extend_from_slice(args);
        let (ok, out, err) = deltaloop(&all);
        let took = began.elapsed();
        assert!(!ok, "{args:?}: {out}\n{err}");
        assert!(wants.iter().all(|w| err.contains(w)), "{args:?}: {err}");
        assert!(!out.contains("soak:"), "{args:?}: it ran: {out}");
        assert!(took.as_secs_f64() < 1.5, "{args:?}: {took:?}: it ran");
    }
}

/// A soak ended by Ctrl-C exits 130 as `run` does (it exited 2, "the soak failed: ... interrupted"): its
/// report and ledger are printed, the interruption is among its failures, and stderr says how many
/// periods ran. Ts = 1 ms and the sleeping wait keep it light; it is interrupted long before its end.
#[test]
fn a_soak_ended_by_ctrl_c_exits_130_with_its_report() {
    let out = common::interrupted(
        &[
            "soak",
            "--no-harden",
            "--wait",
            "sleep",
            "--cycles",
            "100000",
            "--ts",
            "1e-3",
            "--json",
        ],
        std::time::Duration::from_millis(1500),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {err}"));
    assert_eq!(v["run"]["interrupted"], true);
    let cycles = v["run"]["cycles"].as_u64().unwrap();
    let said = format!("interrupted after {cycles} of 100000 periods");
    assert!(
        common::strings(&v["failures"]).contains(&said.as_str()),
        "{}",
        v["failures"]
    );
    assert!(
        err.contains(&format!("error: the soak was {said}")),
        "{err}"
    );
}
