//! Scenario files and `deltaloop run` outputs: every file in `scenarios/` builds, bad values are errors that
//! name the value and its bound, and `--out` writes the report, the trace and the plot without leaving
//! anything half-written.

mod common;

use std::path::Path;
use std::process::Command;

use deltaloop::runtime::{Mode, Policy};
use deltaloop::scenario::{Scenario, ScenarioError};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_deltaloop"))
}

#[test]
fn every_shipped_scenario_builds_and_the_main_one_is_the_default() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let s = Scenario::from_file(&path)
                .unwrap_or_else(|e| panic!("{}: {:#}", path.display(), anyhow::Error::from(e)));
            s.build(false, None)
                .unwrap_or_else(|e| panic!("{}: {:#}", path.display(), anyhow::Error::from(e)));
            n += 1;
        }
    }
    assert!(n >= 8, "{n} scenarios");
    let main = Scenario::from_file(&dir.join("main.toml")).unwrap();
    let default = Scenario::default();
    assert_eq!(main.timing, default.timing);
    assert_eq!(main.control, default.control);
    assert_eq!(main.trajectory, default.trajectory);
    assert_eq!(
        (default.timing.mode, default.timing.policy),
        (Mode::Realtime, Policy::Chained)
    );
}

/// The scenario file `toml_text` read back (from `s.toml` in a temporary folder named by `tag`, removed
/// after).
fn read_scenario(tag: &str, toml_text: &str) -> Result<Scenario, ScenarioError> {
    let dir = std::env::temp_dir().join(format!("deltaloop-scn-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("s.toml");
    std::fs::write(&p, toml_text).unwrap();
    let s = Scenario::from_file(&p);
    std::fs::remove_dir_all(&dir).unwrap();
    s
}

fn build_error(toml_text: &str) -> String {
    let r = read_scenario(&toml_text.len().to_string(), toml_text)
        .and_then(|s| s.build(false, None).map(|_| ()));
    // the whole chain, as the command line prints it
    format!("{:#}", anyhow::Error::from(r.expect_err("must be refused")))
}

/// The scenario `toml_text` is refused with a message that contains every one of `wants`.
fn assert_refused_naming(toml_text: &str, wants: &[&str]) {
    let e = build_error(toml_text);
    assert!(wants.iter().all(|w| e.contains(w)), "{toml_text:?}: {e}");
}

#[test]
fn bad_scenarios_name_the_value_and_the_bound() {
    for (toml_text, wants) in [
        ("[loop]\nts_s = 2.0\n", &["loop.ts_s = 2", "[1e-7, 1]"][..]),
        ("[control]\nxr = 3.0\n", &["xr = 3", "wn^2/km"]),
        (
            "[control]\nsvf_method = \"rk4\"\n",
            &["svf_method", "`rk4`", "`zoh`, `tustin`, `euler`"],
        ),
        ("[loop]\nlink = \"tcp\"\n", &["link", "`tcp`", "`rtrb`"]),
        ("[control]\nscheme = \"lqr\"\n", &["`lqr`", "`pppi`"]),
        ("[robot]\nconfiguration = \"half\"\n", &["'half'"]),
        (
            "[loop]\nplacement = \"plant+encoder/control\"\n",
            &["'dac' is not placed"],
        ),
        ("[loop]\nlnk = \"rtrb\"\n", &["unknown field `lnk`"]),
        (
            "[loop]\nwatchdog_ms = -1.0\n",
            &["loop.watchdog_ms = -1", "(0, 60000]"],
        ),
        (
            "[loop]\nwatchdog_periods = 0\n",
            &["loop.watchdog_periods = 0", ">= 1"],
        ),
        (
            "[loop]\ndrive_watchdog_ms = 1e9\n",
            &["loop.drive_watchdog_ms = 1e9 ms", "[0, 60000]"],
        ),
    ] {
        assert_refused_naming(toml_text, wants);
    }
    let e = build_error("[control]\nsvf_wn_rad_s = 1e6\n");
    assert!(e.contains("1000000") || e.contains("1e6"), "{e}");
}

#[test]
fn run_out_writes_report_trace_and_plot() {
    let dir = std::env::temp_dir().join(format!("deltaloop-run-out-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    common::output_ok(
        bin()
            .args(["run", "--mode", "lockstep", "--cycles", "2000", "--out"])
            .arg(&dir),
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["cycles"], 2000);
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    assert!(trace.starts_with("period,t_s,q_ref1_rad"));
    assert_eq!(trace.lines().count(), 2001, "header + one row per period");
    let svg = std::fs::read_to_string(dir.join("tracking.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("tracking error (counts)"));
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A file that changes one key of the common control law keeps the others (it used to lose wn and zeta,
/// which serde filled from an empty law instead of the main job's).
#[test]
fn a_scenario_changing_only_xr_keeps_the_rest_of_the_law() {
    let s = read_scenario("xr", "[control]\nxr = 10.0\n").unwrap();
    assert_eq!(s.control.law.xr, Some(10.0));
    assert_eq!(s.control.law.wn_rad_s, Some(62.8));
    assert_eq!(s.control.law.zeta, Some(0.7));
    assert_eq!(
        s.control.law.scheme,
        Some(deltaloop_nodes::design::Scheme::Pppi)
    );
    let built = s.build(false, None).unwrap();
    assert!(built.laws[0].contains("XR 10.00"), "{}", built.laws[0]);
}

/// Run lengths, trace sizes and link capacities taken from the user are bounded before anything is
/// allocated or run (a 2^64-1 cycle count or a 1e300 s duration used to run for ever).
#[test]
fn run_lengths_and_sizes_are_bounded_before_the_run() {
    for (toml_text, wants) in [
        (
            "[loop]\ncycles = 18446744073709551615\n",
            &["1.8446744073709552e19 periods", "at most 1e9"][..],
        ),
        (
            "[loop]\nduration_s = 1e300\n",
            &["loop.duration_s = 1e300", "at most 1e9"],
        ),
        (
            "[loop]\nlink_capacity = 16777216\n",
            &["16777216", "[4, 65536]"],
        ),
        (
            "[robot]\nsubsteps = 0\n",
            &["robot.substeps = 0", "[1, 1000]"],
        ),
    ] {
        assert_refused_naming(toml_text, wants);
    }
    // a trace is preallocated: its bound is checked when one is asked for, not otherwise
    let s = read_scenario("trace", "[loop]\ncycles = 6000000\n").unwrap();
    assert!(s.build(false, None).is_ok());
    let e = s
        .build(true, None)
        .err()
        .expect("trace refused")
        .to_string();
    assert!(e.contains("at most 5e6 rows"), "{e}");
}

/// `run --trace` and `run --out` never replace a device, a FIFO or a folder, and say so before the run;
/// an output that is a symlink is written through to its target.
#[test]
fn run_outputs_are_never_written_over_a_device_and_follow_symlinks() {
    let out = bin()
        .args([
            "run",
            "--mode",
            "lockstep",
            "--cycles",
            "500",
            "--trace",
            "/dev/null",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--trace") && err.contains("/dev/null") && err.contains("a character device"),
        "{err}"
    );
    assert!(!err.contains("periods"), "refused before the run: {err}");
    let dir = std::env::temp_dir().join(format!("deltaloop-run-link-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("real.csv"), "old").unwrap();
    std::os::unix::fs::symlink("real.csv", dir.join("link.csv")).unwrap();
    let out = bin()
        .args(["run", "--mode", "lockstep", "--cycles", "500", "--trace"])
        .arg(dir.join("link.csv"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::symlink_metadata(dir.join("link.csv"))
        .unwrap()
        .file_type()
        .is_symlink());
    let text = std::fs::read_to_string(dir.join("real.csv")).unwrap();
    assert_eq!(
        text.lines().count(),
        501,
        "header + 500 rows through the link"
    );
    // --out into a folder where trace.csv is a folder: refused before the run, nothing written
    std::fs::create_dir_all(dir.join("out/trace.csv")).unwrap();
    let out = bin()
        .args(["run", "--mode", "lockstep", "--cycles", "500", "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--out") && err.contains("a folder"),
        "{err}"
    );
    let names: Vec<_> = std::fs::read_dir(dir.join("out"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["trace.csv"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A synthetic load beyond 10 ms per step used to run for ever (1e11 ns) or be silently dropped (2^64-1).
#[test]
fn synthetic_loads_are_bounded_in_flags_and_files() {
    let e = build_error("[load_ns]\ncontrol = 100000000000\n");
    assert!(
        e.contains("load_ns.control = 100000000000 ns") && e.contains("at most 10000000 ns"),
        "{e}"
    );
    for v in ["100000000000", "18446744073709551615"] {
        let out = bin()
            .args(["run", "--mode", "lockstep", "--cycles", "100", "--load-ns"])
            .arg(format!("control={v}"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains("--load-ns") && err.contains(v),
            "{err}"
        );
    }
}

/// Errors say what the user wrote: the flag (`--ts`, not `loop.ts_s`) when a flag set the value, the key
/// when a file did, and the value in its shortest form.
#[test]
fn errors_name_the_flag_or_the_key_that_set_the_value() {
    let run = |args: &[&str]| {
        let out = bin().args(args).output().unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run(&["run", "--mode", "lockstep", "--ts", "1e-300"]);
    assert!(
        e.contains("--ts 1e-300 s is out of range: it must be within [1e-7, 1] s"),
        "{e}"
    );
    let e = run(&["run", "--mode", "lockstep", "--duration", "1e300"]);
    assert!(e.contains("--duration 1e300 s") && e.len() < 200, "{e}");
    let e = run(&["run", "--mode", "lockstep", "--link-capacity", "16777216"]);
    assert!(e.contains("--link-capacity 16777216 frames"), "{e}");
    // a key from a file keeps its name, e.g. a negative start of the move
    let e = build_error("[trajectory]\nstart_s = -0.5\n");
    assert!(
        e.contains("trajectory.start_s = -0.5 is out of range: it must be within [0, 3600]"),
        "{e}"
    );
    let e = build_error("[trajectory]\nmove_s = 0.0\n");
    assert!(e.contains("trajectory.move_s = 0 is out of range"), "{e}");
}

/// A run whose plant faulted used to exit 0: it now fails, and its report is still printed and written.
#[test]
fn a_run_whose_plant_faults_exits_non_zero_and_still_writes_its_report() {
    let dir = std::env::temp_dir().join(format!("deltaloop-run-fault-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // a joint range the move leaves: the plant faults at about 54 ms
    std::fs::write(dir.join("robot.toml"), "[limits]\njoint_max_rad = 0.2\n").unwrap();
    let out = bin()
        .args(["run", "--mode", "lockstep", "--cycles", "4000", "--config"])
        .arg(dir.join("robot.toml"))
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("the run failed: the plant faulted") && err.contains("left its range"),
        "{err}"
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/report.json")).unwrap()).unwrap();
    assert!(
        report["plant_fault"]
            .as_str()
            .is_some_and(|f| f.contains("joint 1")),
        "{report}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A run in which no D/A value ever reached the plant printed an end-to-end latency of 0 and exited 0: it
/// now fails, and its report shows the empty statistics as empty (count 0, `-` in the table). Here the
/// control board's first step spins 10 ms while the whole run lasts 100 periods of 20 us (2 ms), so no
/// command can come before the run ends, whatever the machine's speed.
#[test]
fn a_run_in_which_no_command_reached_the_plant_fails_and_shows_no_latency() {
    let dir = std::env::temp_dir().join(format!("deltaloop-run-open-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = bin()
        .args([
            "run", "--mode", "realtime", "--cycles", "100", "--ts", "2e-5",
        ])
        .args(["--load-ns", "control=10000000", "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("the run failed: no D/A value reached the plant"),
        "{err}"
    );
    let e2e = table
        .lines()
        .find(|l| l.starts_with("end-to-end"))
        .unwrap_or_else(|| panic!("no end-to-end row: {table}"));
    assert_eq!(
        e2e.split_whitespace().filter(|c| *c == "-").count(),
        4,
        "{e2e}"
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/report.json")).unwrap()).unwrap();
    assert_eq!(report["e2e_latency_ns"]["count"], 0, "{report}");
    assert!(report["deadline_misses"].as_u64().unwrap() > 0, "{report}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The watchdog is a time: the same 20 ms at every sampling time, as whole periods rounded up; the older
/// count of periods still replaces it when given.
#[test]
fn watchdog_is_a_time_turned_into_whole_periods() {
    let mut s = Scenario::default();
    assert_eq!(s.timing.watchdog_ms, 20.0);
    assert_eq!(s.timing.watchdog_periods().unwrap(), 400, "20 ms at 50 us");
    s.timing.ts_s = 160e-6;
    assert_eq!(
        s.timing.watchdog_periods().unwrap(),
        125,
        "20 ms at 0.16 ms"
    );
    s.timing.ts_s = 3e-3;
    assert_eq!(
        s.timing.watchdog_periods().unwrap(),
        7,
        "20 ms at 3 ms: 6.67 rounded up"
    );
    s.timing.watchdog_periods = Some(10);
    assert_eq!(s.timing.watchdog_periods().unwrap(), 10);
    assert_eq!(s.timing.drive_watchdog_ns().unwrap(), Some(100_000_000));
    s.timing.drive_watchdog_ms = 0.0;
    assert_eq!(s.timing.drive_watchdog_ns().unwrap(), None);
}
