//! Process isolation (`--isolation process`): each worker a process of its own, started from the binary
//! cargo built (`CARGO_BIN_EXE_deltaloop`, never this test executable). Lockstep is bit for bit the
//! threaded lockstep and the sequential loop; a real-time run accounts for every sample and leaves no
//! process and nothing in /dev/shm; Ctrl-C ends it cleanly (exit 130, outputs written); a parent killed
//! with SIGKILL takes its workers with it; bad input is refused before the run. No timing is asserted.

mod common;

use common::procs::{
    children_of, deltaloop, eventually, exe, gone, report, run as run_in_processes, scratch, shm,
    start_long_io_control, worker_pids,
};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use deltaloop::runtime::account::ledger::Ledger;
use deltaloop::runtime::{Isolation, Mode, Policy, RunReport};
use deltaloop::scenario::Scenario;
use serde_json::Value;

/// The deterministic fields of a report's JSON (what lockstep computes, not how long it took).
fn deterministic(r: &Value) -> Value {
    let keys = [
        "cycles",
        "deadlines_checked",
        "deadline_misses",
        "tracking",
        "final_dac_codes",
        "final_joint_angles",
        "link_counters",
        "missed_inputs",
        "stale_frames",
        "skipped_samples",
        "steps",
        "watchdog_trips",
        "dac_saturated",
        "faults",
        "plant_fault",
        "late_latches",
        "full_links",
        "dropped_latches",
        "trip",
    ];
    let mut m = serde_json::Map::new();
    for k in keys {
        m.insert(k.into(), r.get(k).cloned().unwrap_or(Value::Null));
    }
    Value::Object(m)
}

fn lockstep_run(placement: &str, policy: &str, isolation: &str, dir: &Path) -> (Value, Vec<u8>) {
    let trace = dir.join(format!("{placement}-{policy}-{isolation}.csv"));
    let out = deltaloop(&[
        "run",
        "--mode",
        "lockstep",
        "--policy",
        policy,
        "--placement",
        placement,
        "--cycles",
        "3000",
        "--isolation",
        isolation,
        "--trace",
        trace.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{placement} {policy} {isolation}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (report(&out), std::fs::read(&trace).unwrap())
}

#[test]
fn lockstep_in_processes_is_the_threaded_lockstep_and_the_sequential_loop_bit_for_bit() {
    let _serial = common::serial();
    let dir = scratch("lockstep");
    // (two cores: at most two workers, so a three-worker placement cannot be assigned here)
    for policy in ["chained", "pipelined"] {
        let (seq, seq_trace) = lockstep_run("sequential", policy, "thread", &dir);
        for placement in ["io-control", "split", "sequential"] {
            let (threads, threads_trace) = lockstep_run(placement, policy, "thread", &dir);
            let (procs, procs_trace) = lockstep_run(placement, policy, "process", &dir);
            assert!(procs_trace.len() > 3000 * 20, "a trace of every period");
            assert_eq!(
                procs_trace, threads_trace,
                "{placement} {policy}: trace differs from the threaded run's"
            );
            assert_eq!(
                procs_trace, seq_trace,
                "{placement} {policy}: trace differs from the sequential loop's"
            );
            assert_eq!(
                deterministic(&procs),
                deterministic(&threads),
                "{placement} {policy}"
            );
            assert_eq!(
                deterministic(&procs),
                deterministic(&seq),
                "{placement} {policy}"
            );
            assert_eq!(procs["isolation"], "process");
            assert_eq!(procs["process_link"], "memfd");
            assert_eq!(threads["isolation"], "thread");
            assert!(threads.get("process_link").is_none());
            // each worker names its own process, none of them the parent's or another's
            let pids = worker_pids(&procs);
            let mut distinct = pids.clone();
            distinct.dedup();
            assert_eq!(distinct.len(), pids.len(), "{pids:?}");
            for p in pids {
                assert!(gone(p as u32), "worker process {p} outlived its run");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_realtime_run_in_processes_accounts_for_every_sample_and_leaves_nothing() {
    let _serial = common::serial();
    let shm_before = shm();
    for (placement, policy) in [
        ("io-control", Policy::Chained),
        ("split", Policy::Pipelined),
    ] {
        let r = run_in_processes(&common::procs::scenario(placement, policy, 5_000));
        assert_eq!(r.cycles, 5_000, "{placement}");
        let l = Ledger::of(&r);
        assert!(l.broken.is_empty(), "{placement} {policy}:\n{}", l.table());
        assert_eq!(r.workers.len(), 2);
        let pids: Vec<u32> = r.workers.iter().map(|w| w.pid).collect();
        assert_ne!(pids[0], pids[1]);
        for &p in &pids {
            assert_ne!(p, std::process::id());
            assert!(gone(p), "worker process {p} outlived the run");
        }
        assert_eq!(r.isolation, Isolation::Process);
        assert_eq!(r.process_link.as_deref(), Some("memfd"));
        assert!(!r.interrupted);
    }
    assert!(children_of(std::process::id()).is_empty());
    assert_eq!(shm(), shm_before, "nothing left in /dev/shm");
}

/// A 60 s real-time io-control process run with `extra`, once its two worker processes are up.
fn start_long_run(extra: &[&str]) -> (std::process::Child, Vec<u32>) {
    start_long_io_control(&["--mode", "realtime", "--duration", "60"], extra)
}

#[test]
fn ctrl_c_ends_a_process_run_cleanly() {
    let _serial = common::serial();
    let dir = scratch("ctrlc");
    let out_dir = dir.join("out");
    let (mut child, workers) = start_long_run(&["--out", out_dir.to_str().unwrap()]);
    // let it run a little, then Ctrl-C (SIGINT to the parent only: the workers ignore it anyway)
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: kill with a pid this test started and SIGINT.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert_eq!(status.code(), Some(130), "{stderr}");
    for w in &workers {
        assert!(
            eventually(Duration::from_secs(10), || gone(*w)),
            "worker {w} left"
        );
    }
    let report: Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["interrupted"], true);
    assert_eq!(report["isolation"], "process");
    assert!(out_dir.join("trace.csv").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_workers_end_with_a_parent_killed_by_sigkill() {
    let _serial = common::serial();
    let (mut child, workers) = start_long_run(&[]);
    std::thread::sleep(Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();
    for w in &workers {
        assert!(
            eventually(Duration::from_secs(20), || gone(*w)),
            "worker {w} outlived its parent"
        );
    }
}

#[test]
fn bad_process_flags_are_refused_before_the_run() {
    let cases: [(&[&str], &str); 4] = [
        (
            &["run", "--process-link", "memfd", "--cycles", "10"],
            "--process-link memfd is for --isolation process: this run's isolation is thread",
        ),
        (&["run", "--isolation", "fork"], "fork"),
        (
            &[
                "run",
                "--isolation",
                "process",
                "--process-link",
                "iceoryx2",
            ],
            "iceoryx2",
        ),
        (
            &["run", "--isolation", "process", "--process-link", "shm"],
            "shm",
        ),
    ];
    for (args, says) in cases {
        let out = deltaloop(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

/// `deltaloop __worker` (the hidden subcommand a worker process runs) given `job` on its stdin: its exit
/// code and stderr.
fn worker_given(job: &[u8]) -> (Option<i32>, String) {
    let mut c = Command::new(exe())
        .arg("__worker")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::io::Write::write_all(c.stdin.as_mut().unwrap(), job).unwrap();
    drop(c.stdin.take());
    let out = c.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_worker_job_of_another_kind_is_refused() {
    // not a job at all, on the hidden subcommand's stdin
    let (code, err) = worker_given(b"not a job at all, twenty bytes+");
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("not a deltaloop worker job"), "{err}");
    // a job of another version
    let mut frame = b"DLJOB\0\0\x01".to_vec();
    frame.extend_from_slice(&5u16.to_le_bytes());
    frame.extend_from_slice(b"0.0.1");
    frame.extend_from_slice(&0u64.to_le_bytes());
    let (code, err) = worker_given(&frame);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("a worker job of deltaloop 0.0.1"), "{err}");
    assert!(err.contains("refused"), "{err}");
}

#[test]
fn a_worker_process_that_dies_fails_the_run_naming_it() {
    let _serial = common::serial();
    for how in [
        &["--mode", "realtime", "--duration", "60"][..],
        // lockstep: the other worker waits for frames that never come, until the links are declared lost
        &["--mode", "lockstep", "--cycles", "50000000"][..],
    ] {
        a_worker_dies(how);
    }
}

fn a_worker_dies(how: &[&str]) {
    let (child, workers) = start_long_io_control(how, &[]);
    std::thread::sleep(Duration::from_millis(300));
    // the one that runs the control board, whichever it is: the parent names it
    let victim = workers[workers.len() - 1];
    // SAFETY: kill with a pid of a process this test's child started, and SIGKILL.
    unsafe { libc::kill(victim as libc::pid_t, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("(pid {victim}, ")),
        "the error names the pid: {err}"
    );
    assert!(
        err.contains("died during the run: killed by SIGKILL (signal 9)"),
        "{err}"
    );
    assert!(
        err.contains("plant+encoder+dac") || err.contains("control"),
        "the error names the nodes: {err}"
    );
    for w in &workers {
        assert!(
            eventually(Duration::from_secs(10), || gone(*w)),
            "worker {w} left"
        );
    }
}

#[test]
fn the_scenario_key_loop_isolation_reads_and_defaults_to_thread() {
    let s: Scenario = toml::from_str("[loop]\nisolation = \"process\"\nprocess_link = \"memfd\"\n")
        .expect("the keys read");
    assert_eq!(s.timing.isolation, Isolation::Process);
    assert_eq!(Scenario::default().timing.isolation, Isolation::Thread);
    let e = toml::from_str::<Scenario>("[loop]\nisolation = \"fork\"\n").unwrap_err();
    assert!(e.to_string().contains("fork"), "{e}");
    // a thread scenario written out has no isolation key: files and records stay as they were
    let text = toml::to_string(&Scenario::default()).unwrap();
    assert!(!text.contains("isolation"), "{text}");
}

fn with_faults(mode: Mode, placement: &str, cycles: u64, faults: &[&str]) -> Scenario {
    let mut s = common::scenario(mode, Policy::Chained, placement, cycles);
    for f in faults {
        s.faults
            .inject
            .push(deltaloop::runtime::faults::inject::Injection::parse(f).unwrap());
    }
    s
}

#[test]
fn injected_faults_report_the_same_from_worker_processes() {
    let _serial = common::serial();
    // lockstep: what every injection did, when, how it was detected, is the threaded run's
    for placement in ["io-control", "split"] {
        let s = with_faults(
            Mode::Lockstep,
            placement,
            1_500,
            &[
                "nan:encoder@600",
                "drop:control@700",
                "duplicate:dac@800",
                "bitflip:encoder@900:12",
            ],
        );
        let threads = common::run(&s, true);
        let procs = run_in_processes(&s);
        let j = |r: &RunReport| serde_json::to_value(&r.injected).unwrap();
        assert_eq!(j(&procs), j(&threads), "{placement}");
        assert_eq!(procs.injected.len(), 4);
        assert_eq!(
            deterministic(&serde_json::to_value(&procs).unwrap()),
            deterministic(&serde_json::to_value(&threads).unwrap()),
            "{placement}"
        );
    }
    // a step that panics in a worker process is caught there, as in a thread: the run stops, and the
    // report names the node and the period
    let s = with_faults(Mode::Realtime, "io-control", 4_000, &["panic:control@1000"]);
    let r = run_in_processes(&s);
    assert_eq!(r.panics.len(), 1, "{:?}", r.panics);
    assert_eq!(r.panics[0].node, "control");
    assert_eq!(r.panics[0].period, 1000);
    assert!(r.cycles < 4_000, "the run stopped: {} periods", r.cycles);
    for w in &r.workers {
        assert!(gone(w.pid));
    }
}
