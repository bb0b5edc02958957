//! Hostile and careless inputs: every parser (scenario TOML, robot TOML, command CSV, placement specs, flag
//! values) under property-based tests (it returns a value or an error, never panics, and an error names
//! what it refused), and a corpus of bad command lines run against the binary: each exits non-zero with
//! an error naming the flag, key or line and the value, writes nothing, and leaves earlier outputs as they
//! were.

use std::path::{Path, PathBuf};
use std::process::Command;

use deltaloop::cli::budget::parse_sweep;
use deltaloop::cli::flags::parse_loads;
use deltaloop::cli::plant::CommandReader;
use deltaloop::runtime::Placement;
use deltaloop::scenario::Scenario;
use deltaloop_sim::delta::DeltaParams;
use proptest::prelude::*;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("deltaloop-hostile-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A number as text: ordinary values, the edges of f64, and things that are not numbers.
fn number_text() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:e}")),
        (-1e7f64..1e7).prop_map(|v| format!("{v}")),
        Just("1e300".to_string()),
        Just("-1e300".to_string()),
        Just("1e-300".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-0.0".to_string()),
        Just("18446744073709551615".to_string()),
        Just("\"text\"".to_string()),
        "[a-z]{1,6}",
    ]
}

const SCENARIO_KEYS: [(&str, &str); 14] = [
    ("loop", "ts_s"),
    ("loop", "duration_s"),
    ("loop", "cycles"),
    ("loop", "link_capacity"),
    ("loop", "watchdog_periods"),
    ("robot", "substeps"),
    ("control", "xr"),
    ("control", "wn_rad_s"),
    ("control", "zeta"),
    ("control", "svf_wn_rad_s"),
    ("trajectory", "start_s"),
    ("trajectory", "move_s"),
    ("trajectory", "distance_counts"),
    ("load_ns", "control"),
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Any value for any scenario key parses and checks to a scenario or to an error naming the key (or
    /// the TOML position); never a panic, and nothing is built that breaks a bound.
    #[test]
    fn scenario_values_are_accepted_or_refused_by_name(key in 0..SCENARIO_KEYS.len(), v in number_text()) {
        let (table, name) = SCENARIO_KEYS[key];
        let text = format!("[{table}]\n{name} = {v}\n");
        match Scenario::from_toml_str(&text, Path::new(".")) {
            Err(e) => {
                let e = format!("{e:#}");
                prop_assert!(e.contains(name) || e.contains("line 2") || e.contains("TOML"), "{text}: {e}");
            }
            Ok(s) => {
                // the size check may refuse it; what it lets through must build or be refused by name
                let checked = s.check_sizes(false, &|k| format!("{k} = "));
                if checked.is_ok() {
                    prop_assert!(s.cycles() <= deltaloop::scenario::MAX_CYCLES);
                    if let Err(e) = s.build(false, None) {
                        let e = format!("{e:#}");
                        prop_assert!(!e.is_empty() && !e.contains("panicked"), "{text}: {e}");
                    }
                } else {
                    let e = format!("{:#}", checked.unwrap_err());
                    prop_assert!(e.contains(name) || e.contains("periods"), "{text}: {e}");
                }
            }
        }
    }

    /// Arbitrary text is a scenario or an error; never a panic.
    #[test]
    fn scenario_text_never_panics(text in "\\PC{0,200}") {
        let _ = Scenario::from_toml_str(&text, Path::new("."));
    }

    /// Any value for a robot parameter is accepted within its bound or refused naming the key.
    #[test]
    fn robot_values_are_accepted_or_refused_by_name(
        key in prop::sample::select(vec![
            ("geometry", "base_radius_m"), ("geometry", "plate_radius_m"), ("geometry", "upper_arm_m"),
            ("mass", "payload_kg"), ("drive", "gear_ratio"), ("drive", "identified_km"),
            ("encoder", "counts_per_rev"), ("encoder", "width_bits"), ("dac", "bits"), ("dac", "range_v"),
        ]),
        v in number_text(),
    ) {
        let text = format!("[{}]\n{} = {v}\n", key.0, key.1);
        match DeltaParams::from_toml_str(&text) {
            Ok(p) => prop_assert!(p.validate().is_ok()),
            Err(e) => {
                let e = e.to_string();
                prop_assert!(e.contains(key.1) || e.contains("line") || e.contains("TOML"), "{text}: {e}");
            }
        }
    }

    /// A command CSV row of any text is read as a finite row or refused naming its line.
    #[test]
    fn command_csv_rows_are_finite_or_refused_by_line(cells in prop::collection::vec(number_text(), 1..6)) {
        let dir = scratch("csv");
        let p = dir.join("c.csv");
        std::fs::write(&p, format!("t_s,u1_v,u2_v,u3_v\n0,0,0,0\n{}\n", cells.join(","))).unwrap();
        let mut r = CommandReader::open(&p).unwrap();
        prop_assert!(r.next_row().unwrap().is_some());
        match r.next_row() {
            Ok(Some((t, u))) => {
                prop_assert!(t.is_finite() && t > 0.0 && u.iter().all(|x| x.is_finite()));
            }
            Ok(None) => prop_assert!(cells.iter().all(|c| c.is_empty())),
            Err(e) => prop_assert!(e.to_string().contains("line 3"), "{e}"),
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Placement specs: a placement places each of the four nodes once, or the error names what is wrong.
    #[test]
    fn placement_specs_place_every_node_once_or_are_refused(
        spec in "(plant|encoder|control|dac|sequential|io-control|split|x|)([+/@](plant|encoder|control|dac|[0-9]{1,3})){0,6}"
    ) {
        match Placement::parse(&spec) {
            Ok(p) => {
                let mut nodes: Vec<String> = p.workers.iter().flat_map(|w| w.nodes.iter().map(|n| format!("{n:?}"))).collect();
                nodes.sort();
                nodes.dedup();
                prop_assert_eq!(nodes.len(), 4, "{}: {:?}", spec, p);
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// --load-ns and --sweep-load values: a bounded whole number of ns, or an error quoting the item.
    #[test]
    fn load_flags_are_bounded_or_refused(node in "(plant|encoder|control|dac|gpu)", v in number_text()) {
        let item = format!("{node}={v}");
        match parse_loads(std::slice::from_ref(&item)) {
            Ok(l) => prop_assert!(l.iter().all(|&x| x <= deltaloop::scenario::MAX_LOAD_NS)),
            Err(e) => prop_assert!(format!("{e:#}").contains(&item), "{e:#}"),
        }
        match parse_sweep(&format!("{item},{v}")) {
            Ok((_, vals)) => prop_assert!(vals.iter().all(|&x| x <= deltaloop::scenario::MAX_LOAD_NS)),
            Err(e) => prop_assert!(format!("{e:#}").contains("--sweep-load"), "{e:#}"),
        }
    }
}

/// The corpus: bad command lines as a careless user types them. Each must exit non-zero (not 101, not a
/// signal), print an error naming `want`, write nothing new into the output folder, and leave the file
/// already there untouched.
#[test]
fn every_bad_command_line_is_refused_by_name_and_writes_nothing() {
    let dir = scratch("corpus");
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let keep = out.join("report.json");
    std::fs::write(&keep, "earlier result").unwrap();
    let good_csv = dir.join("u.csv");
    std::fs::write(
        &good_csv,
        "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,0.1,0.1,0.1\n",
    )
    .unwrap();
    let bad_robot = dir.join("robot.toml");
    std::fs::write(&bad_robot, "[geometry]\nplate_radius_m = 0.5\n").unwrap();
    let o = out.to_str().unwrap();
    let csv = good_csv.to_str().unwrap();
    let robot = bad_robot.to_str().unwrap();
    let trace = out.join("trace.csv");
    let t = trace.to_str().unwrap();
    let kept = keep.to_str().unwrap();
    let (loop_a, loop_b) = (dir.join("loop-a"), dir.join("loop-b"));
    std::os::unix::fs::symlink(&loop_b, &loop_a).unwrap();
    std::os::unix::fs::symlink(&loop_a, &loop_b).unwrap();
    let looped = loop_a.to_str().unwrap();
    let scenario = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let moving4 = scenario(
        "moving4.toml",
        "[trajectory]\nmoving = [true, false, true, true]\n",
    );
    let moving2 = scenario("moving2.toml", "[trajectory]\nmoving = [true, false]\n");
    let both_lengths = scenario("lengths.toml", "[loop]\ncycles = 100\nduration_s = 0.1\n");
    let bench = dir.join("bench.json");
    std::fs::write(
        &bench,
        r#"{"results": [{"work_bound_ts_s": 0.006, "policy": "chained", "placement": "p", "link": "l"}]}"#,
    )
    .unwrap();
    let bench = bench.to_str().unwrap();
    let corpus: Vec<(Vec<&str>, &str)> = vec![
        // a sampling time the studies' filter cannot take is refused before the sweep, not in each run of it
        (
            vec!["study", "xr-max", "--ts", "3e-4,5e-3", "--out", kept],
            "--ts 0.005 s is out of range: it must be < 0.005 s (pi/wn_f, where the state-variable filter, wn_f = 628.3 rad/s, reaches the Nyquist frequency pi/ts)",
        ),
        (
            vec![
                "study",
                "ts-curve",
                "--ts",
                "1e-3",
                "--from-bench",
                bench,
                "--out",
                o,
            ],
            "bench p/l: ts_s 0.006 s is out of range: it must be < 0.005 s (pi/wn_f, where",
        ),
        // a scenario's `moving` has one flag per joint: a fourth was dropped without a word
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--scenario",
                &moving4,
                "--out",
                o,
            ],
            "trajectory.moving has 4 entries: it must have exactly 3",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--scenario",
                &moving2,
                "--out",
                o,
            ],
            "trajectory.moving has 2 entries",
        ),
        // a run's length in a file is cycles or duration_s, as on the command line: cycles won silently
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--scenario",
                &both_lengths,
                "--out",
                o,
            ],
            "loop.cycles and loop.duration_s are both given",
        ),
        // two outputs on one file: the record would be lost under the trace, the earlier result under both
        (
            vec![
                "run", "--mode", "lockstep", "--cycles", "2000", "--record", kept, "--trace", kept,
            ],
            "the same file as --record",
        ),
        (
            vec![
                "run", "--mode", "lockstep", "--cycles", "2000", "--trace", kept, "--out", o,
            ],
            "the same file as --trace",
        ),
        (
            vec!["run", "--mode", "lockstep", "--trace", looped],
            "levels of symlinks",
        ),
        // a final run's length is bounded before the search starts, not found out in the middle of it
        (
            vec![
                "bench",
                "min-ts",
                "--quick",
                "--cycles",
                "1000000000000",
                "--out",
                o,
            ],
            "--cycles 1000000000000 is out of range",
        ),
        // the same node loaded twice: which value wins would be a guess
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--load-ns",
                "control=5",
                "--load-ns",
                "control=6",
                "--out",
                o,
            ],
            "already loaded by 'control=5'",
        ),
        // an --out that is already a file: said what it is, not "File exists"
        (
            vec![
                "run", "--mode", "lockstep", "--cycles", "100", "--out", kept,
            ],
            "is a regular file, not a folder",
        ),
        (
            vec!["joint", "--out", "/dev/null"],
            "is a character device, not a folder",
        ),
        // the loop's timing flags are named as typed, not as the scenario keys they set
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--watchdog-ms",
                "nan",
                "--out",
                o,
            ],
            "--watchdog-ms NaN ms is out of range",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--drive-watchdog-ms",
                "1e9",
                "--out",
                o,
            ],
            "--drive-watchdog-ms 1e9 ms is out of range",
        ),
        (
            vec![
                "run",
                "--wait",
                "spin",
                "--wait-margin-us",
                "nan",
                "--out",
                o,
            ],
            "--wait-margin-us NaN us is out of range",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--cycles",
                "2000",
                "--duration",
                "0.1",
                "--out",
                o,
            ],
            "cannot be used with",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--cycles",
                "18446744073709551615",
                "--out",
                o,
            ],
            "--cycles",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--duration",
                "1e300",
                "--out",
                o,
            ],
            "--duration 1e300",
        ),
        (
            vec!["run", "--mode", "lockstep", "--ts", "0", "--out", o],
            "--ts 0",
        ),
        (
            vec!["run", "--mode", "lockstep", "--ts", "nan", "--trace", t],
            "--ts NaN",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--link-capacity",
                "16777216",
                "--out",
                o,
            ],
            "--link-capacity 16777216",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--load-ns",
                "control=100000000000",
                "--out",
                o,
            ],
            "control=100000000000",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--load-ns",
                "gpu=5",
                "--out",
                o,
            ],
            "gpu",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--placement",
                "plant+encoder/control",
                "--out",
                o,
            ],
            "dac",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--placement",
                "plant+encoder+dac/control@99",
                "--out",
                o,
            ],
            "99",
        ),
        (
            vec!["run", "--mode", "lockstep", "--substeps", "0", "--out", o],
            "--substeps 0",
        ),
        (
            vec!["--clock", "rdtscp", "run", "--mode", "lockstep", "--out", o],
            "'rdtscp'",
        ),
        (
            vec!["run", "--mode", "lockstep", "--config", robot, "--out", o],
            "plate_radius_m",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--scenario",
                "/dev/zero",
                "--out",
                o,
            ],
            "/dev/zero",
        ),
        (
            vec![
                "run",
                "--mode",
                "lockstep",
                "--cycles",
                "100",
                "--trace",
                "/dev/null",
            ],
            "/dev/null",
        ),
        (
            vec![
                "design", "pppi", "--km", "4.03", "--tm", "0.0172", "--zeta", "0.7", "--xr",
                "1000", "--wn", "1e-300",
            ],
            "wn = 1e-300",
        ),
        (
            vec![
                "design", "pppi", "--km", "4.03", "--tm", "0.0172", "--zeta", "0.7", "--xr",
                "1e300", "--wn", "34",
            ],
            "xr = 1e300",
        ),
        (
            vec![
                "margins", "--scheme", "pppi", "--km", "4.03", "--tm", "0.0172", "--kp", "24.3",
                "--kv", "68.6", "--ka", "0.6", "--ta", "0.017", "--ts", "1e-300", "--out", o,
            ],
            "--ts 1e-300",
        ),
        (
            vec![
                "margins", "--scheme", "pppi", "--km", "4.03", "--tm", "0.0172", "--kp", "1e300",
                "--kv", "68.6", "--ka", "0.6", "--ta", "0.017", "--out", o,
            ],
            "kp = 1e300",
        ),
        (
            vec![
                "margins",
                "--scheme",
                "pppi",
                "--amp-tau",
                "1e300",
                "--out",
                o,
            ],
            "--amp-tau 1e300 s is out of range",
        ),
        (
            vec!["plant", "--input", "/dev/zero", "--out", t],
            "/dev/zero",
        ),
        (
            vec!["plant", "--input", csv, "--out", "/dev/null"],
            "/dev/null",
        ),
        (
            vec!["plant", "--input", csv, "--config", robot, "--out", t],
            "plate_radius_m",
        ),
    ];
    let mut failures = Vec::new();
    for (args, want) in &corpus {
        let r = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
            .args(args)
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        let code = r.status.code();
        if code.is_none() || code == Some(0) || code == Some(101) || err.contains("panicked") {
            failures.push(format!("{args:?}: exit {code:?}: {err}"));
        } else if !err.contains(want) {
            failures.push(format!("{args:?}: the error does not name {want:?}: {err}"));
        }
        let mut names: Vec<String> = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        if names != ["report.json"] || std::fs::read(&keep).unwrap() != b"earlier result" {
            failures.push(format!("{args:?}: the output folder changed: {names:?}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    use std::os::unix::fs::FileTypeExt as _;
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An output on a file the same command reads (the scenario, the record being replayed, the counts of
/// `--plant replay:`, the command CSV), named directly or through a link, is refused before any work, and
/// the input is left byte for byte as it was.
#[test]
fn an_output_never_replaces_an_input() {
    let dir = scratch("over-input");
    let at = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let bin = || Command::new(env!("CARGO_BIN_EXE_deltaloop"));
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/main.toml"),
        dir.join("sc.toml"),
    )
    .unwrap();
    std::os::unix::fs::symlink(dir.join("sc.toml"), dir.join("link.csv")).unwrap();
    let made = |args: &[&str]| {
        let o = bin().args(args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    made(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "300",
        "--record",
        &at("rec"),
    ]);
    made(&[
        "run",
        "--mode",
        "lockstep",
        "--cycles",
        "300",
        "--trace",
        &at("t.csv"),
    ]);
    std::fs::write(
        dir.join("cmd.csv"),
        "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,0,0,0\n",
    )
    .unwrap();
    let replay = format!("replay:{}", at("t.csv"));
    let (sc, link, rec, t, cmd) = (
        at("sc.toml"),
        at("link.csv"),
        at("rec"),
        at("t.csv"),
        at("cmd.csv"),
    );
    let cases: Vec<(Vec<&str>, &str, &str)> = vec![
        (
            vec![
                "run",
                "--scenario",
                &sc,
                "--mode",
                "lockstep",
                "--cycles",
                "100",
                "--trace",
                &sc,
            ],
            "sc.toml",
            "the same file as the input --scenario",
        ),
        (
            vec![
                "run",
                "--scenario",
                &sc,
                "--mode",
                "lockstep",
                "--cycles",
                "100",
                "--record",
                &link,
            ],
            "sc.toml",
            "the same file as the input --scenario",
        ),
        (
            vec!["run", "--replay", &rec, "--trace", &rec],
            "rec",
            "the same file as the input --replay",
        ),
        (
            vec![
                "run", "--mode", "lockstep", "--cycles", "200", "--plant", &replay, "--trace", &t,
            ],
            "t.csv",
            "the same file as the input --plant replay:",
        ),
        (
            vec!["plant", "--input", &cmd, "--out", &cmd],
            "cmd.csv",
            "the same file as the input --input",
        ),
    ];
    // a record of a controller-only run could not be replayed (it holds no counts): refused before it runs
    let o = bin()
        .args([
            "run", "--mode", "realtime", "--cycles", "300", "--plant", &replay, "--record",
        ])
        .arg(dir.join("prec"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--record with --plant replay:"), "{err}");
    assert!(!dir.join("prec").exists());
    for (args, input, want) in &cases {
        let before = std::fs::read(dir.join(input)).unwrap();
        let o = bin()
            .args(args)
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert_eq!(
            std::fs::read(dir.join(input)).unwrap(),
            before,
            "{args:?} changed {input}"
        );
    }
    // the record still replays
    made(&["run", "--replay", &at("rec")]);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A standard output whose reader is gone (`deltaloop ... --json | head` once head has exited) ends the
/// program by SIGPIPE, as any Unix filter, not by a panic in `println!` (exit 101).
#[test]
fn a_closed_standard_output_ends_quietly_not_by_a_panic() {
    use std::os::unix::process::ExitStatusExt as _;
    let (reader, writer) = std::io::pipe().unwrap();
    // no reader from the start: the first write fails, whenever it comes
    drop(reader);
    let o = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args([
            "design", "ppi", "--km", "4.03", "--tm", "0.0172", "--wn", "34", "--zeta", "0.7",
        ])
        .arg("--json")
        .stdout(writer)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        o.status.signal(),
        Some(libc::SIGPIPE),
        "{:?}: {err}",
        o.status
    );
}

/// An error's cause is printed once: an error that shows its cause in its own message does not also give
/// it as its source, which the error chain prints again (`state-variable filter: wn_f = ...` was followed
/// by `caused by: wn_f = ...`, a missing file's `No such file` printed twice).
#[test]
fn a_cause_is_printed_once() {
    let dir = scratch("once");
    let sc = dir.join("svf.toml");
    std::fs::write(&sc, "[control]\nsvf_wn_rad_s = 1e5\n").unwrap();
    let sc = sc.to_str().unwrap();
    for (line, cause) in [
        (
            "run --mode lockstep --cycles 100 --scenario SC",
            "Nyquist frequency",
        ),
        ("run --scenario /nonexistent/s.toml", "No such file"),
        ("study merge /nonexistent/shard.json", "No such file"),
        (
            "run --mode lockstep --cycles 100 --trace /proc/x.csv",
            "No such file",
        ),
    ] {
        let args = words(line, &[("SC", sc)]);
        let err = refused_at_once(&args, cause);
        assert_eq!(err.matches(cause).count(), 1, "{line}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The words of a command line, each word that is a key of `values` replaced by its value.
fn words<'a>(line: &'a str, values: &[(&str, &'a str)]) -> Vec<&'a str> {
    line.split(' ')
        .map(|w| values.iter().find(|(k, _)| *k == w).map_or(w, |(_, v)| *v))
        .collect()
}

/// Runs `args`, which must be refused at once: exit 2 with `want` in the error within a few seconds; gives
/// the error. A command that would run instead (for a year, were its length not bounded) is killed, and
/// the test fails rather than hangs.
fn refused_at_once(args: &[&str], want: &str) -> String {
    let mut child = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > std::time::Duration::from_secs(10) {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!("{args:?} was not refused: still running after 10 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(
        err.contains(want),
        "{args:?}: the error does not name {want:?}: {err}"
    );
    err.into_owned()
}

/// A run's length is bounded as a product of the flags that make it, not only flag by flag: each within
/// its bound, `bench wakeup --samples 10000000 --period 1` was a run of 347 days, `bench min-ts --cycles
/// 1000000000` a final run of 14 h at its 50 us `--max-ts`, `budget --cycles 1000000000` one of 5.6 h
/// at its 20 us `--ts`; and `bench min-ts --resolution 1e-300` would bisect to the last bit.
#[test]
fn a_run_length_made_of_two_flags_is_bounded_before_the_run() {
    for (line, want) in [
        (
            "bench wakeup --samples 10000000 --period 1",
            "--samples 10000000 with --period 1 s is a run of 3e7 s (3 wait modes x 10000000 wake-ups 1 s apart): it must be at most 3600 s",
        ),
        (
            "bench min-ts --cycles 1000000000",
            "--cycles 1000000000 at --max-ts 5e-5 s is a run of 50000 s: it must be at most 3600 s",
        ),
        (
            "budget --cycles 1000000000",
            "--cycles 1000000000 at --ts 2e-5 s is a run of 20000 s: it must be at most 3600 s",
        ),
        (
            "budget --ts 1e-3 --sweep-load control=0,1000 --sweep-cycles 10000000",
            "--sweep-cycles 10000000 at --ts 0.001 s is a run of 10000 s",
        ),
        (
            "bench min-ts --resolution 1e-300",
            "--resolution 1e-300 is out of range: it must be within [0.001, 1]",
        ),
    ] {
        refused_at_once(&words(line, &[]), want);
    }
}

/// Error messages echo what the user gave in a bounded form: a long text cut to its first bytes with its
/// length (`... (100000 bytes)`), a number in its shortest round-trip form (`1e-300`, not 300 digits).
#[test]
fn errors_echo_long_values_short() {
    let dir = scratch("echo");
    let long = "a".repeat(100_000);
    let load = format!("control={long}");
    let robot = dir.join("robot.toml");
    std::fs::write(&robot, "[mass]\npayload_kg = -1e-300\n").unwrap();
    let svf = dir.join("svf.toml");
    std::fs::write(&svf, "[control]\nsvf_zeta = -1e-300\n").unwrap();
    let values = [
        ("LONG", long.as_str()),
        ("LOAD", load.as_str()),
        ("ROBOT", robot.to_str().unwrap()),
        ("SVF", svf.to_str().unwrap()),
    ];
    let cut = "... (100000 bytes)";
    for (line, want) in [
        ("run --placement LONG", "... (100000 bytes)': unknown node"),
        ("run --inject LONG", cut),
        (
            "run --load-ns LOAD",
            "... (100000 bytes)' is not a whole number",
        ),
        (
            "study xr-max --shard LONG",
            "... (100000 bytes)' is not of the form K/N",
        ),
        ("bench min-ts --placements LONG", cut),
        ("run --wait LONG", "... (100000 bytes)' for '--wait"),
        (
            "study xr-max --policy LONG",
            "... (100000 bytes)' for '--policy",
        ),
        ("run --out LONG", "bytes) File name too long"),
        ("run --trace LONG", "bytes) File name too long"),
        (
            "run --scenario LONG",
            "... (100000 bytes): File name too long",
        ),
        ("study xr-max --ts 1e-300", "--ts 1e-300 s is out of range"),
        (
            "study ts-curve --ts 1e-301",
            "--ts 1e-301 s is out of range",
        ),
        (
            "study xr-max --delay-periods=-1e-300",
            "--delay-periods -1e-300 is out",
        ),
        (
            "bench wakeup --period 1e-300",
            "--period 1e-300 s is out of range",
        ),
        (
            "bench min-ts --noise-s 1e-300",
            "--noise-s 1e-300 is out of range",
        ),
        (
            "bench min-ts --miss-ratio=-1e-300",
            "--miss-ratio -1e-300 is out",
        ),
        ("budget --miss-ratio=-1e-301", "--miss-ratio -1e-301 is out"),
        (
            "run --mode lockstep --config ROBOT",
            "payload_kg = -1e-300 is out of range",
        ),
        (
            "run --mode lockstep --scenario SVF",
            "zeta_f = -1e-300 is invalid",
        ),
    ] {
        let err = refused_at_once(&words(line, &values), want);
        assert!(err.len() < 1000, "{line}: {} bytes of error", err.len());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `deltaloop ARGS`: (exit code, stdout, stderr).
fn deltaloop(args: &[&str]) -> (Option<i32>, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(args)
        .output()
        .unwrap();
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (o.status.code(), text(&o.stdout), text(&o.stderr))
}

/// Shards with the same N, total and rows' key but of another sweep (`--ts 3e-4` and `--ts 2e-4`) are not
/// merged into a sweep nobody ran: the merge names the first differing setting and both values.
#[test]
fn shards_of_other_settings_are_not_merged() {
    let dir = scratch("settings");
    let (a, b) = (dir.join("a.json"), dir.join("b.json"));
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    for (ts, shard, out) in [("3e-4", "1/2", a), ("2e-4", "2/2", b)] {
        let args = [
            "study",
            "xr-max",
            "--ts",
            ts,
            "--no-ablations",
            "--shard",
            shard,
            "--out",
            out,
        ];
        let (code, _, err) = deltaloop(&args);
        assert_eq!(code, Some(0), "{args:?}: {err}");
    }
    let (code, out, err) = deltaloop(&["study", "merge", a, b]);
    assert_eq!(code, Some(2), "merged: {out}");
    assert!(
        err.contains("b.json: shard of another sweep: its settings.ts[0] is 0.0002,")
            && err.contains("a.json's is 0.0003"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--delay-periods` replaces `--policy` (every point is `custom` at that delay), so shards that differ only
/// in the `--policy` it overrides are of one sweep and merge; shards of two delays are not.
#[test]
fn shards_that_differ_only_in_an_overridden_policy_merge() {
    let dir = scratch("overridden-policy");
    let file = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let shard = |policy: &str, delay: &str, k: &str, out: &str| {
        let args = [
            "study",
            "xr-max",
            "--ts",
            "3e-4",
            "--no-ablations",
            "--policy",
            policy,
            "--delay-periods",
            delay,
            "--shard",
            k,
            "--out",
            out,
        ];
        let (code, _, err) = deltaloop(&args);
        assert_eq!(code, Some(0), "{args:?}: {err}");
    };
    let (a, b, c) = (file("a.json"), file("b.json"), file("c.json"));
    shard("chained", "1.5", "1/2", &a);
    shard("pipelined", "1.5", "2/2", &b);
    shard("pipelined", "2", "2/2", &c);
    let (code, out, err) = deltaloop(&["study", "merge", &a, &b]);
    assert_eq!(code, Some(0), "{err}");
    let merged: serde_json::Value = serde_json::from_str(&out).unwrap();
    let rows = merged["results"].as_array().unwrap();
    assert_eq!(rows.len(), 1, "{out}");
    assert_eq!(rows[0]["policy"], "custom", "{out}");
    assert_eq!(rows[0]["delay_periods"], 1.5, "{out}");
    let (code, _, err) = deltaloop(&["study", "merge", &a, &c]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains(
            "c.json: shard of another sweep: its settings.policies[0].delay_periods is 2.0,"
        ),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A shard past the sweep's points (`--shard 2/2` of a one-point sweep) says it has none, exits 0, and
/// its JSON (no rows) merges with the other shards into the single run's JSON.
#[test]
fn an_empty_shard_says_so_and_merges() {
    let dir = scratch("empty-shard");
    let base = ["study", "xr-max", "--ts", "3e-4", "--no-ablations"];
    let note = "shard 2/2 has no points: the sweep has 1 in all, so the shards past 1 are empty";
    let mut args = base.to_vec();
    args.extend(["--shard", "2/2"]);
    let (code, out, err) = deltaloop(&args);
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains(note), "{out}");
    let mut files = Vec::new();
    for k in 1..=2 {
        let f = dir.join(format!("s{k}.json")).to_str().unwrap().to_string();
        let shard = format!("{k}/2");
        let mut args = base.to_vec();
        args.extend(["--json", "--shard", &shard, "--out", &f]);
        let (code, _, err) = deltaloop(&args);
        assert_eq!(code, Some(0), "{err}");
        assert_eq!(err.contains(note), k == 2, "{err}");
        files.push(f);
    }
    let (code, merged, err) = deltaloop(&["study", "merge", &files[0], &files[1]]);
    assert_eq!(code, Some(0), "{err}");
    let mut args = base.to_vec();
    args.push("--json");
    let (_, whole, _) = deltaloop(&args);
    let parse = |t: &str| serde_json::from_str::<serde_json::Value>(t).unwrap();
    assert_eq!(parse(&merged), parse(&whole));
    std::fs::remove_dir_all(&dir).unwrap();
}
