//! `deltaloop plant` with rows far apart: each gap is integrated in RK4 substeps of at most
//! `MAX_STEP_S` (250 us), a gap longer than `MAX_GAP_S` or a file spanning more than `MAX_SPAN_S` is
//! refused naming the line, the value and the bound, and a fault inside a gap fails the run.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use deltaloop::cli::plant::{CommandReader, MAX_GAP_S, MAX_SPAN_S, MAX_STEP_S};
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant};

const HEADER: &str = "t_s,u1_v,u2_v,u3_v\n";

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("deltaloop-gaps-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `deltaloop plant --input dir/NAME.csv --out dir/NAME.out.csv [extra]` on `body`.
fn plant(dir: &Path, name: &str, body: &str, extra: &[&str]) -> (Output, PathBuf) {
    let input = dir.join(format!("{name}.csv"));
    let out = dir.join(format!("{name}.out.csv"));
    std::fs::write(&input, body).unwrap();
    (common::plant_cli(&input, &out, extra), out)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The data rows of an output CSV, as text (shortest round-trip: equal text is equal bits).
fn rows(out: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(out)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

#[test]
fn the_bounds_are_what_the_docs_say() {
    assert_eq!(MAX_STEP_S, 250e-6);
    assert_eq!(MAX_GAP_S, 25.0);
    assert_eq!(MAX_SPAN_S, 3600.0);
}

/// The file of the bug report: it printed the state at rest at t = 100000 s, exit 0.
#[test]
fn a_gap_longer_than_the_bound_is_refused_naming_the_line_the_gap_and_the_bound() {
    let dir = temp_dir("refused");
    for (body, wants) in [
        (
            format!("{HEADER}0,0,0,0\n100000,0,0,0\n"),
            &[
                "line 3",
                "column t_s",
                "100000 s after the previous row's 0 s",
                "25 s at most",
            ][..],
        ),
        (
            format!("{HEADER}0,0,0,0\n0.001,0,0,0\n25.0011,0,0,0\n"),
            &[
                "line 4",
                "25.0001 s after the previous row's 0.001 s",
                "25 s at most",
            ],
        ),
        (
            format!("{HEADER}0,0,0,0\n1e300,0,0,0\n"),
            &["line 3", "1e300 s after", "25 s at most"],
        ),
    ] {
        let (o, out) = plant(&dir, "far", &body, &[]);
        let e = stderr(&o);
        assert!(!o.status.success(), "{body:?}: exit 0: {e}");
        assert!(wants.iter().all(|w| e.contains(w)), "{body:?}: {e}");
        assert!(
            !out.exists(),
            "{body:?}: a refused run wrote {}",
            out.display()
        );
    }
    // exactly at the bound is accepted (held command: the arms are not let fall)
    let mut reader = {
        let p = dir.join("at.csv");
        std::fs::write(&p, format!("{HEADER}0,0,0,0\n25,0,0,0\n")).unwrap();
        CommandReader::open(&p).unwrap()
    };
    assert!(reader.next_row().unwrap().is_some());
    assert_eq!(reader.next_row().unwrap().unwrap().0, 25.0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Many gaps each within the bound still cannot make a run longer than an hour of simulated time.
#[test]
fn a_file_spanning_more_than_the_bound_is_refused_naming_the_line() {
    let dir = temp_dir("span");
    let p = dir.join("long.csv");
    let mut body = String::from(HEADER);
    for k in 0..=181 {
        body.push_str(&format!("{},0,0,0\n", 20 * k));
    }
    std::fs::write(&p, body).unwrap();
    let mut reader = CommandReader::open(&p).unwrap();
    let mut read = 0;
    let e = loop {
        match reader.next_row() {
            Ok(Some(_)) => read += 1,
            Ok(None) => panic!("all {read} rows read"),
            Err(e) => break e.to_string(),
        }
    };
    // rows 0..=180 (t = 0..3600 s) are lines 2..=182; t = 3620 s is line 183
    assert_eq!(read, 181, "{e}");
    assert!(
        e.contains("line 183")
            && e.contains("3620 s after the first row's 0 s")
            && e.contains("3600 s"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Under gravity at 0 V from rest the arms fall out of range at 0.589 s (1 us reference steps): a gap of 1 s
/// is a failure naming its line and a joint just past its limit, not garbage (it was "joint 1 at
/// 154639828074 rad") and not a success.
#[test]
fn a_fall_inside_one_gap_fails_with_the_fault_where_it_happened() {
    let dir = temp_dir("fall");
    for gap in ["1", "10", "25"] {
        let (o, out) = plant(
            &dir,
            "fall",
            &format!("{HEADER}0,0,0,0\n{gap},0,0,0\n"),
            &[],
        );
        let e = stderr(&o);
        assert!(!o.status.success(), "gap {gap}: exit 0: {e}");
        assert!(
            e.contains("line 3") && e.contains("joint 1 at 1.50") && e.contains("left its range"),
            "gap {gap}: {e}"
        );
        assert!(e.contains("at t = 0.589"), "gap {gap}: {e}");
        assert!(!out.exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Independent fact: the fall from rest at 0 V over 0.3 s in one gap ends where 300 000 steps of 1 us
/// end (the arms have fallen by 0.45 rad); RK4 at 250 us is at rounding here (7.6e-15 rad measured).
#[test]
fn one_long_gap_matches_a_fine_step_integration() {
    let dir = temp_dir("fine");
    let (o, out) = plant(&dir, "fine", &format!("{HEADER}0,0,0,0\n0.3,0,0,0\n"), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = rows(&out);
    let mut fine = DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 1).unwrap();
    for _ in 0..300_000 {
        fine.advance(1e-6);
    }
    assert_eq!(fine.fault(), None);
    let (q, dq) = (fine.joint_angles(), fine.joint_rates());
    assert!(q[0] > 0.4, "{q:?}");
    for i in 0..3 {
        let got_q: f64 = r[1][1 + i].parse().unwrap();
        let got_dq: f64 = r[1][4 + i].parse().unwrap();
        assert!(
            (got_q - q[i]).abs() < 1e-9,
            "q{}: {got_q} against {}",
            i + 1,
            q[i]
        );
        assert!(
            (got_dq - dq[i]).abs() < 1e-8,
            "dq{}: {got_dq} against {}",
            i + 1,
            dq[i]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Independent of the substep rule's arithmetic: gaps of 2^-7 s at the default 4 substeps are 32
/// substeps of 2^-12 s (244 us, under 250 us), so the file must give, bit for bit, the file with a row
/// every 2^-12 s at one substep per row (all times exact in binary).
#[test]
fn a_gap_split_in_bounded_steps_equals_the_same_gap_written_as_short_rows() {
    let dir = temp_dir("rows");
    let u = "1,-0.5,0.3";
    let mut coarse = String::from(HEADER);
    for k in 0..=25 {
        coarse.push_str(&format!("{},{u}\n", f64::from(k) / 128.0));
    }
    let mut fine = String::from(HEADER);
    for k in 0..=25 * 32 {
        fine.push_str(&format!("{},{u}\n", f64::from(k) / 4096.0));
    }
    let (o, out) = plant(&dir, "coarse", &coarse, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let coarse_rows = rows(&out);
    let (o, out) = plant(&dir, "fine", &fine, &["--substeps", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let fine_rows = rows(&out);
    assert_eq!(coarse_rows.len(), 26);
    for (k, row) in coarse_rows.iter().enumerate() {
        assert_eq!(row, &fine_rows[32 * k], "t = {k}/128 s");
    }
    // and the arm did move (1 V on joint 1 for 0.195 s)
    assert!(
        coarse_rows[25][1].parse::<f64>().unwrap() > 0.1,
        "{:?}",
        coarse_rows[25]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Ordinary files keep their results: over 0.15 s on a 1 ms grid at the default 4 substeps (250 us) and a
/// 0.2 ms grid,
/// the output is bit for bit `advance(gap)` of a plant of 4 substeps, the rule before the bound.
#[test]
fn rows_at_1_ms_or_finer_give_what_they_gave_before() {
    let dir = temp_dir("ordinary");
    for (dt, n) in [(0.001, 150), (0.0002, 750)] {
        let times: Vec<String> = (0..=n).map(|k| format!("{}", f64::from(k) * dt)).collect();
        let mut body = String::from(HEADER);
        for t in &times {
            body.push_str(&format!("{t},1,-0.5,0.3\n"));
        }
        let (o, out) = plant(&dir, "grid", &body, &[]);
        assert!(o.status.success(), "{}", stderr(&o));
        let r = rows(&out);
        let mut old = DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 4).unwrap();
        old.set_command_volts([1.0, -0.5, 0.3]);
        for k in 1..times.len() {
            let t1: f64 = times[k].parse().unwrap();
            let t0: f64 = times[k - 1].parse().unwrap();
            old.advance(t1 - t0);
            let q = old.joint_angles();
            let dq = old.joint_rates();
            for i in 0..3 {
                assert_eq!(
                    r[k][1 + i].parse::<f64>().unwrap().to_bits(),
                    q[i].to_bits(),
                    "dt {dt} row {k}"
                );
                assert_eq!(
                    r[k][4 + i].parse::<f64>().unwrap().to_bits(),
                    dq[i].to_bits(),
                    "dt {dt} row {k}"
                );
            }
        }
        assert!(
            old.joint_angles()[0] > 0.05,
            "dt {dt}: the arm did not move"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
