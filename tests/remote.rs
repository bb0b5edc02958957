//! A worker on another host (`%host=ADDR:PORT`, `deltaloop worker --listen`), on one machine over
//! 127.0.0.1: a one-worker placement whose worker is remote gives the counts a local process run gives
//! (periods, steps, the latch, every sample accounted for) and its clock offset as an estimate; the
//! listener serves a second run; a listener killed mid-run is a lost worker (exit 2, the address named),
//! not a hang; the forms that cannot run are refused before anything starts. Behaviour only, no timing.

mod common;

use common::listener::Listener;
use common::procs::{deltaloop, eventually, exe, gone, report, run, spawn, workers_of};
use std::process::{Output, Stdio};
use std::time::Duration;

use deltaloop::runtime::account::ledger::Ledger;
use deltaloop::runtime::time::wait::WaitMode;
use deltaloop::runtime::{Policy, RunReport};
use deltaloop::scenario::Scenario;
use deltaloop_channels::ProcessLinkKind;

/// Runs `deltaloop run --isolation process --wait hybrid --placement PLACEMENT --duration 120 --json` and
/// `extra` against `listener`; once it is connected and the listener's worker process is up, lets it run
/// a little, kills the listener (SIGKILL) and waits for the run to end: its output and the listener's
/// worker processes.
fn killed_mid_run(listener: &mut Listener, placement: &str, extra: &[&str]) -> (Output, Vec<u32>) {
    let mut args = vec![
        "run",
        "--isolation",
        "process",
        "--wait",
        "hybrid",
        "--placement",
        placement,
        "--duration",
        "120",
        "--json",
    ];
    args.extend_from_slice(extra);
    let run = spawn(&args);
    listener.wait_for("connected");
    // its worker process up: the run goes on
    let workers = workers_of(listener.child.id(), 1).expect("the listener started no worker");
    std::thread::sleep(Duration::from_millis(500));
    listener.child.kill().unwrap();
    listener.child.wait().unwrap();
    (run.wait_with_output().expect("the run ends"), workers)
}

/// The main job chained in real time with process isolation and the hybrid wait (a remote worker needs
/// it), in `placement`, for `cycles` periods.
fn scenario(placement: &str, cycles: u64) -> Scenario {
    let mut s = common::procs::scenario(placement, Policy::Chained, cycles);
    s.timing.wait = WaitMode::Hybrid;
    s
}

/// The counts of a run that do not depend on its timing: one worker steps every node in order each
/// period, so every period's sample reaches the latch whatever the host does.
fn counts(r: &RunReport) -> (u64, Vec<(String, u64)>, u64, Vec<String>) {
    let l = Ledger::of(r);
    (
        r.cycles,
        r.steps.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        l.latch.received,
        l.broken,
    )
}

#[test]
fn a_remote_worker_gives_a_local_process_runs_counts_and_the_listener_serves_again() {
    let _serial = common::serial();
    let listener = Listener::start(&[]);
    let remote = format!("plant+encoder+control+dac@1%host={}", listener.addr);
    let local = run(&scenario("plant+encoder+control+dac@1", 20_000));
    let far = run(&scenario(&remote, 20_000));
    assert_eq!(counts(&far), counts(&local), "remote against local");
    assert!(Ledger::of(&far).broken.is_empty());
    assert_eq!(far.cycles, 20_000);
    assert_eq!(far.placement, remote);
    assert_eq!(far.remote_workers.len(), 1);
    let rw = &far.remote_workers[0];
    assert_eq!(
        (rw.worker, rw.address.as_str()),
        (0, listener.addr.as_str())
    );
    assert!(rw.clock_offset_estimated && rw.round_trips > 0);
    assert!(rw.note.contains("sample-to-latch latency needs no offset"));
    assert!(local.remote_workers.is_empty());
    // the worker ran in the listener's child, not here
    assert_ne!(far.workers[0].pid, std::process::id());
    listener.wait_for("done: its worker ran 20000 periods");
    // one connection at a time: the same listener serves the next run
    let again = run(&scenario(&remote, 2_000));
    assert_eq!(again.cycles, 2_000);
    assert!(Ledger::of(&again).broken.is_empty());
    listener.wait_for("done: its worker ran 2000 periods");
}

#[test]
fn a_listener_killed_mid_run_is_a_lost_worker_named_not_a_hang() {
    let _serial = common::serial();
    let mut listener = Listener::start(&[]);
    let placement = format!("plant+encoder+control+dac@1%host={}", listener.addr);
    let (out, workers) = killed_mid_run(&mut listener, &placement, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    // the lost peer named, by its address, and the worker that ran there
    assert!(stderr.contains(&listener.addr), "{stderr}");
    assert!(stderr.contains("died during the run"), "{stderr}");
    assert!(stderr.contains("plant+encoder+control+dac"), "{stderr}");
    // the listener's worker went with it (its death signal)
    for p in &workers {
        assert!(
            eventually(Duration::from_secs(60), || gone(*p)),
            "worker {p} outlived its listener"
        );
    }
}

#[test]
fn remote_forms_that_cannot_run_are_refused_by_name_before_the_run() {
    let host = "plant+encoder+control+dac@1%host=127.0.0.1:9";
    for (args, says) in [
        (
            vec!["run", "--placement", host, "--cycles", "10"],
            "needs --isolation process",
        ),
        (
            vec![
                "run",
                "--placement",
                host,
                "--cycles",
                "10",
                "--isolation",
                "process",
                "--mode",
                "lockstep",
            ],
            "needs --mode realtime",
        ),
        (
            vec![
                "run",
                "--placement",
                host,
                "--cycles",
                "10",
                "--isolation",
                "process",
            ],
            "--wait hybrid",
        ),
        (
            vec![
                "run",
                "--placement",
                "plant+encoder+control+dac@1%127.0.0.1:9",
                "--cycles",
                "10",
            ],
            "'%127.0.0.1:9'",
        ),
        (
            vec![
                "run",
                "--placement",
                "plant+encoder+control+dac%host=127.0.0.1:9",
            ],
            "names no core",
        ),
        (
            vec![
                "run",
                "--placement",
                host,
                "--cycles",
                "10",
                "--isolation",
                "process",
                "--wait",
                "hybrid",
                "--peer-timeout",
                "0",
            ],
            "--peer-timeout 0 s is out of range",
        ),
        (
            vec![
                "run",
                "--placement",
                "plant+encoder+dac@0/control@1%host=127.0.0.1:9",
                "--cycles",
                "10",
                "--isolation",
                "process",
                "--wait",
                "hybrid",
            ],
            "memfd link between this host and a worker on another host",
        ),
        (
            vec!["worker", "--listen", "nowhere:7000"],
            "--listen 'nowhere:7000' is not an IP address and a port",
        ),
        (
            vec!["worker", "--listen", "127.0.0.1:0", "--peer-timeout", "0"],
            "--peer-timeout 0 s is out of range",
        ),
    ] {
        let out = deltaloop(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
}

#[test]
fn a_parent_whose_peer_never_answers_fails_naming_the_address() {
    let _serial = common::serial();
    // a socket that accepts (the kernel's backlog) and never speaks
    let silent = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = silent.local_addr().unwrap().to_string();
    let placement = format!("plant+encoder+control+dac@1%host={addr}");
    let out = deltaloop(&[
        "run",
        "--isolation",
        "process",
        "--wait",
        "hybrid",
        "--placement",
        &placement,
        "--cycles",
        "100",
        "--peer-timeout",
        "0.5",
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&addr)
            && stderr.contains("no handshake within 0.5 s")
            && stderr.contains("does not answer"),
        "{stderr}"
    );
    drop(silent);
}

fn udp_scenario(placement: &str, cycles: u64) -> Scenario {
    let mut s = scenario(placement, cycles);
    s.timing.policy = Policy::Chained;
    s.timing.process_link = ProcessLinkKind::Udp;
    s
}

#[test]
fn two_workers_one_remote_over_udp_account_for_every_sample() {
    let _serial = common::serial();
    let listener = Listener::start(&[]);
    let placement = format!("plant+encoder+dac@0/control@1%host={}", listener.addr);
    let r = run(&udp_scenario(&placement, 5_000));
    assert_eq!(r.cycles, 5_000);
    let l = Ledger::of(&r);
    assert!(l.broken.is_empty(), "{}", l.table());
    for (node, steps) in &r.steps {
        assert_eq!(*steps, 5_000, "{node}");
    }
    assert_eq!(r.remote_workers.len(), 1);
    assert_eq!(r.remote_workers[0].worker, 1);
    // the control board's two links cross the hosts: their hops are estimates
    assert_eq!(
        r.remote_workers[0].links_across_hosts,
        ["encoder->control", "control->dac"]
    );
    assert_eq!(r.workers.len(), 2);
    assert!(r.process_fault.is_none());
    listener.wait_for("done: its worker ran 5000 periods");
}

#[test]
fn a_listener_killed_mid_run_is_a_process_fault_report_of_the_remote_worker() {
    let _serial = common::serial();
    let mut listener = Listener::start(&[]);
    let placement = format!("plant+encoder+dac@0/control@1%host={}", listener.addr);
    let (out, _) = killed_mid_run(&mut listener, &placement, &["--process-link", "udp"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(&listener.addr), "{stderr}");
    let report = report(&out);
    let f = &report["process_fault"];
    assert_eq!(f["worker"], 1, "{f}");
    assert_eq!(f["nodes"], "control", "{f}");
    assert_eq!(
        report["remote_workers"],
        serde_json::Value::Null,
        "a lost worker hands nothing back"
    );
}

#[test]
fn the_listener_in_a_network_namespace_runs_the_control_board_over_the_veth() {
    use deltaloop::network::netns::{End, NetnsPair};
    let _serial = common::serial();
    let pair = match NetnsPair::create() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("the_listener_in_a_network_namespace: skipped: {e}");
            return;
        }
    };
    let b = pair.addr(End::B);
    let listener = Listener::start_with(pair.command(End::B, exe()), &format!("{b}:0"), &[]);
    let placement = format!("plant+encoder+dac@0/control@1%host={}", listener.addr);
    let out = pair
        .command(End::A, exe())
        .args([
            "run",
            "--isolation",
            "process",
            "--process-link",
            "udp",
            "--wait",
            "hybrid",
            "--placement",
            &placement,
            "--cycles",
            "5000",
            "--json",
        ])
        .stdin(Stdio::null())
        .output()
        .expect("the run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    // a real-time run may trip on a loaded machine (exit 2 with its report): the behaviour is the report
    let report = report(&out);
    assert_eq!(report["cycles"], 5000, "{stderr}");
    let rw = &report["remote_workers"][0];
    assert_eq!(rw["address"], listener.addr.as_str(), "{report}");
    assert_eq!(rw["clock_offset_estimated"], true);
    assert!(report["process_fault"].is_null(), "{stderr}");
    for node in ["plant", "encoder", "control", "dac"] {
        assert_eq!(report["steps"][node], 5000, "{node}: {stderr}");
    }
    listener.wait_for("done: its worker ran 5000 periods");
    drop(listener);
    drop(pair);
}
