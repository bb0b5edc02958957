//! What the split into worker processes buys (issue 25 section 3): a worker process killed (SIGKILL) or
//! hung (SIGSTOP) during a real-time run. The parent sees it (its stdout closed, or its progress stalled
//! past the hang bound), the surviving process runs on until its watchdogs bring the outputs to the safe
//! state, and the run writes its report naming the process and the cause (the lost boards' figures
//! absent from it, never 0; a whole run's all there), and exits 2; when the plant's
//! process is the one lost, the run fails with no report and leaves nothing behind. Each case starts the
//! binary cargo built (`CARGO_BIN_EXE_deltaloop`) and asserts behaviour only, never a time: no worker is
//! left (a `/proc` scan) and nothing is left in /dev/shm.

mod common;

use common::procs::{
    deltaloop, nothing_left, report, shm, spawn, start_long_io_control, workers_of,
};
use std::process::Output;
use std::time::Duration;

use serde_json::Value;

/// A real-time process run of the main job in `placement` at Ts = 1 ms (a debug build keeps up: at the
/// main job's 50 us it misses most deadlines, and its D/A watchdog zeroes before any fault), 3000
/// periods, `--json` and `extra` added; started, its worker pids (once both are up), then its output.
fn run(placement: &str, extra: &[&str]) -> (Output, Vec<u32>) {
    let mut args = vec!["--json"];
    args.extend_from_slice(extra);
    run_printing(placement, &args)
}

/// [`run`] printing what `extra` asks for (without `--json`: the readable table).
fn run_printing(placement: &str, extra: &[&str]) -> (Output, Vec<u32>) {
    let mut args = vec![
        "run",
        "--mode",
        "realtime",
        "--placement",
        placement,
        "--isolation",
        "process",
        "--ts",
        "1e-3",
        "--cycles",
        "3000",
    ];
    args.extend_from_slice(extra);
    let child = spawn(&args);
    // (a run that fails before its workers are up shows it in its output)
    let workers = workers_of(child.id(), 2).unwrap_or_default();
    let out = child.wait_with_output().unwrap();
    (out, workers)
}

/// The run's report (stdout's JSON), its exit code 2 and its error line naming the fault.
fn failed_with_report(out: &Output) -> Value {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("the run failed: worker process"), "{err}");
    report(out)
}

/// A case where the control process is lost: the report names it, its stage is missing, the misses after
/// it are the peer's, and the surviving process's watchdog reached the safe state.
fn control_lost(r: &Value, injected: &str, hung: bool, workers: &[u32]) {
    let f = &r["process_fault"];
    assert_eq!(f["injected"], injected, "{f}");
    assert_eq!(f["hung"], hung, "{f}");
    assert!(
        workers.contains(&(f["pid"].as_u64().unwrap() as u32)),
        "{f} names a worker of {workers:?}"
    );
    assert_eq!(common::strings(&f["missing_stages"]), ["control"], "{f}");
    assert!(f["period"].as_u64().unwrap() >= 500, "{f}");
    assert!(r["nodes"].get("control").is_none(), "no figures of control");
    // nor its plain numbers: absent, never 0 (the D/A board's, in the surviving process, are numbers)
    for key in ["tracking", "trip", "faults"] {
        assert!(r.get(key).is_none(), "{key} of a lost control board: {r}");
    }
    assert!(r["dac_saturated"].is_u64(), "{r}");
    assert!(r["link_counters"].get("encoder->control").is_none());
    assert!(r["link_counters"].get("plant->encoder").is_some());
    assert!(r["misses_by_cause"]["peer"].as_u64().unwrap() > 0, "{r}");
    // every lost worker is listed, the first also as `process_fault`
    let all = r["process_faults"].as_array().expect("process_faults");
    assert_eq!(all.len(), 1, "{r}");
    assert_eq!(&all[0], f);
    // `workers[]` lists the lost one at its place, with its pid, marked lost
    let ws = r["workers"].as_array().unwrap();
    assert_eq!(ws.len(), 2, "both workers: {r}");
    assert!(ws[0].get("lost").is_none(), "{}", ws[0]);
    assert_eq!(ws[1]["lost"], true, "{}", ws[1]);
    assert_eq!(ws[1]["pid"], f["pid"]);
    assert_eq!(common::strings(&ws[1]["nodes"]), ["control"]);
    assert_eq!(ws[1]["periods"], f["period"]);
    assert!(workers.contains(&(ws[0]["pid"].as_u64().unwrap() as u32)));
    // io-control: the D/A board is in the surviving process; its watchdog zeroed the outputs (on a busy
    // machine a host gap may have tripped it before the fault, and the first zero after it is then the
    // drive's: both are the safe state)
    assert!(r["watchdog_trips"].as_u64().unwrap() >= 1, "{f}");
    let safe = f["safe_state"].as_str().unwrap();
    assert!(
        safe.contains("the D/A board's watchdog wrote zero volts")
            || safe.contains("the drive's watchdog cut the motor"),
        "{f}"
    );
    // its instant, unless the plant's 64-event log was full before the fault (it says so)
    assert!(
        f["time_to_safe_state_ms"].as_f64().is_some() || safe.contains("not logged"),
        "{f}"
    );
}

#[test]
fn killing_the_control_process_leaves_the_io_process_to_zero_the_outputs() {
    let _serial = common::serial();
    let shm_before = shm();
    let dir = common::fresh_out_dir("process-faults-kill-control");
    let (out, workers) = run(
        "io-control",
        &[
            "--inject",
            "kill:control@500",
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    let r = failed_with_report(&out);
    control_lost(&r, "kill:control@500", false, &workers);
    let f = &r["process_fault"];
    assert_eq!(f["what"], "killed by SIGKILL (signal 9)", "{f}");
    assert!(
        f["detected_by"].as_str().unwrap().contains("stdout closed"),
        "{f}"
    );
    // the report is written (the trace went with the control board's process)
    let written: Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(written["process_fault"], r["process_fault"]);
    nothing_left(&workers, &shm_before);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn hanging_the_control_process_is_seen_and_it_is_killed() {
    let _serial = common::serial();
    let shm_before = shm();
    let (out, workers) = run("io-control", &["--inject", "hang:control@500"]);
    let r = failed_with_report(&out);
    control_lost(&r, "hang:control@500", true, &workers);
    let f = &r["process_fault"];
    assert!(
        f["what"].as_str().unwrap().starts_with("stopped (hung"),
        "{f}"
    );
    assert!(
        f["detected_by"]
            .as_str()
            .unwrap()
            .contains("its progress stalled"),
        "{f}"
    );
    nothing_left(&workers, &shm_before);
}

#[test]
fn killing_the_process_with_the_dac_leaves_the_drive_to_cut_the_motor() {
    let _serial = common::serial();
    let shm_before = shm();
    let dir = common::fresh_out_dir("process-faults-kill-dac");
    let (out, workers) = run_printing(
        "split",
        &["--inject", "kill:dac@500", "--out", dir.to_str().unwrap()],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("the run failed: worker process"), "{err}");
    let r: Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let f = &r["process_fault"];
    assert_eq!(
        common::strings(&f["missing_stages"]),
        ["control", "dac"],
        "{f}"
    );
    assert_eq!(f["what"], "killed by SIGKILL (signal 9)", "{f}");
    // the drive's watchdog, inside the plant, in the surviving process
    assert!(r["drive_watchdog_trips"].as_u64().unwrap() >= 1, "{f}");
    assert!(
        f["safe_state"]
            .as_str()
            .unwrap()
            .contains("the drive's watchdog cut the motor"),
        "{f}"
    );
    assert!(r["misses_by_cause"]["peer"].as_u64().unwrap() > 0);
    // the lost boards' plain numbers are absent, and the table says so instead of printing 0
    for key in [
        "tracking",
        "trip",
        "watchdog_trips",
        "dac_saturated",
        "faults",
    ] {
        assert!(r.get(key).is_none(), "{key} of a lost board: {r}");
    }
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("tracking: not reported: board lost (control)"),
        "{table}"
    );
    assert!(
        table.contains("watchdog trips (drive), the D/A board's not reported: board lost")
            && table.contains("D/A clips not reported: board lost")
            && table.contains("faults not reported: board lost"),
        "{table}"
    );
    nothing_left(&workers, &shm_before);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A whole process run's report has every board's figures: `tracking` (two arrays of three numbers),
/// `trip` (null: none), the D/A board's `watchdog_trips` and `dac_saturated`, and `faults`, numbers. A
/// busy machine may fail the run (misses, a trip): its report is written all the same.
#[test]
fn a_whole_process_runs_report_has_every_boards_figures() {
    let _serial = common::serial();
    let shm_before = shm();
    let (out, workers) = run("io-control", &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(matches!(out.status.code(), Some(0 | 2)), "{err}");
    let r = report(&out);
    assert!(r.get("process_fault").is_none(), "{err}");
    for key in ["max_abs_error_counts", "following_error_of_limit"] {
        let v = r["tracking"][key].as_array().expect(key);
        assert!(v.len() == 3 && v.iter().all(Value::is_f64), "{key}: {r}");
    }
    assert!(r.get("trip").is_some(), "{r}");
    for key in [
        "watchdog_trips",
        "dac_saturated",
        "faults",
        "drive_watchdog_trips",
    ] {
        assert!(r[key].is_u64(), "{key}: {r}");
    }
    nothing_left(&workers, &shm_before);
}

#[test]
fn killing_the_plants_process_fails_the_run_and_leaves_nothing() {
    let _serial = common::serial();
    let shm_before = shm();
    let dir = common::fresh_out_dir("process-faults-kill-plant");
    let (out, workers) = run(
        "io-control",
        &["--inject", "kill:plant@500", "--out", dir.to_str().unwrap()],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("plant+encoder+dac) died during the run: killed by SIGKILL (signal 9)"),
        "{err}"
    );
    assert!(
        err.contains("it ran the plant, so the run has no report"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "no report");
    // (the folder itself is made before the run, for its lock, as for every run with --out)
    let files = std::fs::read_dir(&dir).map_or(0, |d| d.count());
    assert_eq!(files, 0, "no output written");
    let _ = std::fs::remove_dir_all(&dir);
    nothing_left(&workers, &shm_before);
}

/// The end of a long io-control run whose worker process `victim` a test signalled (no injection): exit 2
/// naming it; when it ran the plant, no report (none); else the report, whose fault is `victim`'s, `hung`
/// or not, injected by nobody.
fn lost_from_outside(out: &Output, victim: u32, hung: bool) -> Option<Value> {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    if err.contains("it ran the plant") {
        assert!(err.contains(&format!("(pid {victim}, ")), "{err}");
        return None;
    }
    let r = report(out);
    let f = &r["process_fault"];
    assert_eq!(f["pid"], victim, "{f}");
    assert_eq!(f["hung"], hung, "{f}");
    assert_eq!(f["injected"], Value::Null, "{f}");
    Some(r)
}

/// A worker stopped from outside (SIGSTOP, no injection) is seen hung by its stalled progress and
/// killed: the run ends and names it.
#[test]
fn a_worker_stopped_by_sigstop_is_seen_hung() {
    let _serial = common::serial();
    let shm_before = shm();
    let (child, workers) = start_long_io_control(&["--mode", "realtime", "--duration", "60"], &[]);
    std::thread::sleep(Duration::from_millis(300));
    let victim = workers[1];
    // SAFETY: kill with the pid of a process this test's child started, and SIGSTOP.
    unsafe { libc::kill(victim as libc::pid_t, libc::SIGSTOP) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    if let Some(r) = lost_from_outside(&out, victim, true) {
        let f = &r["process_fault"];
        assert!(
            f["what"]
                .as_str()
                .unwrap()
                .contains("the kernel showed it stopped by a signal"),
            "{f}"
        );
        assert!(r["interrupted"] == false, "{r}");
    } else {
        assert!(err.contains("stopped (hung"), "{err}");
    }
    nothing_left(&workers, &shm_before);
}

/// A worker process that crashes (SIGSEGV, as a bad pointer in it would) is the same case as a killed
/// one: the parent sees it end, names the signal, and the survivor's watchdogs reach the safe state (or,
/// when the crashed process ran the plant, the run fails naming it and leaves nothing).
#[test]
fn a_worker_that_crashes_with_sigsegv_is_a_lost_worker() {
    let _serial = common::serial();
    let shm_before = shm();
    let (child, workers) = start_long_io_control(
        &["--mode", "realtime", "--duration", "60"],
        &["--ts", "1e-3"],
    );
    std::thread::sleep(Duration::from_millis(300));
    let victim = workers[1];
    // Rust's runtime catches a SIGSEGV to tell a stack overflow: one sent by kill(2) (no faulting
    // instruction) finds its guard page untouched, restores the default action and returns. So the first
    // signal arms the default, and the second crashes the process, as a real bad access would.
    for _ in 0..2 {
        // SAFETY: kill with the pid of a process this test's child started, and SIGSEGV.
        unsafe { libc::kill(victim as libc::pid_t, libc::SIGSEGV) };
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("killed by SIGSEGV (signal 11)"), "{err}");
    if let Some(r) = lost_from_outside(&out, victim, false) {
        let f = &r["process_fault"];
        assert_eq!(common::strings(&f["missing_stages"]), ["control"], "{f}");
        assert!(r["watchdog_trips"].as_u64().unwrap() >= 1, "{f}");
    }
    nothing_left(&workers, &shm_before);
}

#[test]
fn kill_and_hang_are_refused_where_they_cannot_act() {
    let cases: [(&[&str], &str); 4] = [
        (
            &["run", "--cycles", "100", "--inject", "kill:control@10"],
            "'kill:control@10': kill and hang act on a worker process and need --isolation process",
        ),
        (
            &[
                "run",
                "--mode",
                "lockstep",
                "--isolation",
                "process",
                "--cycles",
                "100",
                "--inject",
                "hang:control@10",
            ],
            "'hang:control@10': kill and hang need --mode realtime",
        ),
        (
            &["run", "--isolation", "process", "--inject", "kill:motor@10"],
            "unknown node 'motor'",
        ),
        (
            &[
                "run",
                "--mode",
                "realtime",
                "--isolation",
                "process",
                "--cycles",
                "100",
                "--inject",
                "kill:control@500",
            ],
            "period 500 is out of range: it must be < 100",
        ),
    ];
    for (args, want) in cases {
        let out = deltaloop(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}: nothing ran");
    }
}
