//! The clock offset followed during a remote run (`%host=`, `deltaloop worker --listen`), on one machine
//! over 127.0.0.1. Both ends then read one clock (`--clock instant`: the run's clock and the listener's
//! are both `CLOCK_MONOTONIC`), so the true offset is one constant and the true drift 0. Every round trip's
//! offset lies within its uncertainty (half its delay) of the true one, whatever the delays: so the
//! intervals of every recorded round trip and of the start's estimate have a point in common, and the
//! bound on the drift (the lines through every fitted sample's interval) holds 0. That holds however
//! busy the machine is (the uncertainty grows with the delay): behaviour, not timing. The statistical
//! 95 % interval is not asserted (by its definition it misses 1 run in 20).

mod common;

use common::listener::Listener;
use common::procs::{exe, scratch};
use std::process::{Command, Stdio};

#[test]
fn on_one_clock_every_round_trip_holds_the_offset_and_the_drift_bound_holds_zero() {
    let _serial = common::serial();
    let listener = Listener::start(&[]);
    let out = scratch("remote-clock");
    let placement = format!("plant+encoder+control+dac@1%host={}", listener.addr);
    let run = Command::new(exe())
        .args([
            "run",
            "--isolation",
            "process",
            "--wait",
            "hybrid",
            "--clock",
            "instant",
            "--placement",
            &placement,
            "--duration",
            "4",
            "--json",
            "--out",
        ])
        .arg(&out)
        .stdin(Stdio::null())
        .output()
        .expect("the run");
    let stderr = String::from_utf8_lossy(&run.stderr);
    // a real-time run may count as failed on a loaded machine (exit 2 with its report): the behaviour is
    // the report's
    let report: serde_json::Value =
        serde_json::from_slice(&run.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"));
    let rw = &report["remote_workers"][0];
    assert!(
        rw.get("clock_samples_sent").is_none() && rw.get("clock_samples").is_none(),
        "the samples are not in the JSON report: {rw}"
    );
    let d = &rw["clock_drift_estimate"];
    assert!(d.is_object(), "no drift estimate: {rw}");
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or_else(|| panic!("{v} in {d}"));
    let bound = &d["drift_bound_ppm"];
    assert!(
        bound.is_array(),
        "no line through every sample on one clock: {d}"
    );
    let (lo, hi) = (f(&bound[0]), f(&bound[1]));
    assert!(
        lo <= 0.0 && 0.0 <= hi,
        "one clock, drift bound [{lo}, {hi}] ppm: {d}"
    );
    let ci = &d["drift_ci95_independent_ppm"];
    assert!(
        f(&ci[0]) <= f(&d["drift_ppm"]) && f(&d["drift_ppm"]) <= f(&ci[1]),
        "{d}"
    );
    // the releases' phase at the end: its bound holds no move (one clock)
    let phase = &d["release_phase_bound_ns"];
    assert!(
        phase[0].as_i64().unwrap() <= 0 && 0 <= phase[1].as_i64().unwrap(),
        "one clock: the remote releases cannot have moved, bound {phase}: {d}"
    );
    assert!(f(&d["fit_points"]) >= 3.0, "{d}");
    assert_eq!(
        f(&d["release_phase_at_end_ns"]) as i64,
        rw["clock_offset_estimate_ns"].as_i64().unwrap() - d["offset_at_end_ns"].as_i64().unwrap()
    );
    // the recorded round trips: every one's interval and the start's share a point (the one offset)
    let csv = std::fs::read_to_string(out.join("clock_samples.csv")).expect("clock_samples.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (o, u, fit) = (
        col("offset_estimate_ns"),
        col("uncertainty_ns"),
        col("fitted"),
    );
    let start = rw["clock_offset_estimate_ns"].as_i64().unwrap();
    let start_u = rw["clock_offset_uncertainty_ns"].as_i64().unwrap();
    let (mut low, mut high) = (start - start_u, start + start_u);
    let (mut rows, mut fitted) = (0, 0);
    for line in lines {
        let v: Vec<&str> = line.split(',').collect();
        let (off, unc): (i64, i64) = (v[o].parse().unwrap(), v[u].parse().unwrap());
        low = low.max(off - unc);
        high = high.min(off + unc);
        assert!(
            low <= high,
            "the round trip {line} is not within its uncertainty of the others' offset"
        );
        rows += 1;
        fitted += usize::from(v[fit] == "1");
    }
    assert!(rows as f64 >= f(&d["fit_points"]), "{rows} rows");
    assert_eq!(fitted as f64, f(&d["fit_points"]));
    assert_eq!(
        (f(&d["round_trips"]) - f(&d["round_trips_rejected"])) as usize,
        rows,
        "every one recorded (a run of seconds does not fill the record)"
    );
    let _ = std::fs::remove_dir_all(&out);
    drop(listener);
    // a run with no remote worker writes no clock_samples.csv
    let local = scratch("local-clock");
    let (ok, _, err) =
        common::deltaloop(&["run", "--cycles", "2000", "--out", local.to_str().unwrap()]);
    assert!(ok || local.join("report.json").exists(), "{err}");
    assert!(!local.join("clock_samples.csv").exists());
    let _ = std::fs::remove_dir_all(&local);
}
