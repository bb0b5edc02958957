//! Scenario files and `deltaloop run` outputs: every file in `scenarios/` builds, bad values are errors that
//! name the value and its bound, and `--out` writes the report, the trace and the plot without leaving
//! anything half-written.

mod common;

use std::path::Path;
use std::process::Command;

use deltaloop::runtime::{Mode, Policy};
use deltaloop::scenario::Scenario;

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
            let s =
                Scenario::from_file(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            s.build(false, None)
                .unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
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

fn build_error(toml_text: &str) -> String {
    let dir = std::env::temp_dir().join(format!(
        "deltaloop-scn-{}-{}",
        std::process::id(),
        toml_text.len()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("s.toml");
    std::fs::write(&p, toml_text).unwrap();
    let r = Scenario::from_file(&p).and_then(|s| s.build(false, None).map(|_| ()));
    std::fs::remove_dir_all(&dir).unwrap();
    format!("{:#}", r.expect_err("must be refused"))
}

#[test]
fn bad_scenarios_name_the_value_and_the_bound() {
    let e = build_error("[loop]\nts_s = 2.0\n");
    assert!(
        e.contains("loop.ts_s = 2") && e.contains("[1e-7, 1]"),
        "{e}"
    );
    let e = build_error("[control]\nxr = 3.0\n");
    assert!(e.contains("xr = 3") && e.contains("wn^2/km"), "{e}");
    let e = build_error("[control]\nsvf_method = \"rk4\"\n");
    assert!(
        e.contains("svf_method") && e.contains("`rk4`") && e.contains("`zoh`, `tustin`, `euler`"),
        "{e}"
    );
    let e = build_error("[loop]\nlink = \"tcp\"\n");
    assert!(
        e.contains("link") && e.contains("`tcp`") && e.contains("`rtrb`"),
        "{e}"
    );
    let e = build_error("[control]\nscheme = \"lqr\"\n");
    assert!(e.contains("`lqr`") && e.contains("`pppi`"), "{e}");
    let e = build_error("[robot]\nconfiguration = \"half\"\n");
    assert!(e.contains("'half'"), "{e}");
    let e = build_error("[loop]\nplacement = \"plant+encoder/control\"\n");
    assert!(e.contains("'dac' is not placed"), "{e}");
    let e = build_error("[loop]\nlnk = \"rtrb\"\n");
    assert!(e.contains("unknown field `lnk`"), "{e}");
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
    let dir = std::env::temp_dir().join(format!("deltaloop-scn-xr-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("s.toml");
    std::fs::write(&p, "[control]\nxr = 10.0\n").unwrap();
    let s = Scenario::from_file(&p).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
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
