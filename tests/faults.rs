//! Faults injected, detected, survived (`docs/faults.md`): one test per kind, in lockstep where the
//! behaviour is deterministic (and then equal under every placement), in real time only for what needs
//! time (a stall against the watchdog, the clean stop after a panic). The trip limits' defaults trip no
//! shipped scenario; a 16-bit counter wrapping at speed is normal operation.

mod common;

use deltaloop::runtime::faults::inject::InjectedReport;
use deltaloop::runtime::{Mode, Policy, RunReport};
use deltaloop::scenario::Scenario;
use std::path::PathBuf;

/// 50 us periods: the first move runs from 10 ms (period 200) to 85 ms (period 1700), then the joints
/// stand still until 210 ms (period 4200).
fn lockstep(policy: Policy, placement: &str, cycles: u64, inject: &[&str]) -> Scenario {
    let mut s = common::scenario(Mode::Lockstep, policy, placement, cycles);
    s.faults.inject = inject.iter().map(|s| s.parse().unwrap()).collect();
    s
}

/// A chained sequential lockstep run of `cycles` periods with one fault injected.
fn chained(cycles: u64, fault: &str) -> RunReport {
    run(&lockstep(Policy::Chained, "sequential", cycles, &[fault]))
}

/// A run with its trace.
fn run(s: &Scenario) -> RunReport {
    common::run(s, true)
}

fn bits(r: &RunReport) -> Vec<[u64; 11]> {
    common::bits(&r.trace.as_ref().unwrap().rows)
}

fn only(r: &RunReport) -> &InjectedReport {
    assert_eq!(r.injected.len(), 1, "{}", r.table());
    &r.injected[0]
}

/// Lockstep with a fault is deterministic and the same under every placement (the sequential one is the
/// reference), for every kind that acts on data, in both policies.
#[test]
fn lockstep_with_a_fault_is_the_same_under_every_placement() {
    let faults = [
        "nan:encoder@600",
        "nan:control@600",
        "drop:plant@600",
        "drop:encoder@600",
        "drop:control@600",
        "drop:dac@600",
        "duplicate:plant@600",
        "duplicate:control@600",
        "duplicate:dac@600",
        "freeze:encoder@600",
        "bitflip:encoder@600:12",
    ];
    for policy in [Policy::Chained, Policy::Pipelined] {
        for f in faults {
            let reference = run(&lockstep(policy, "sequential", 1500, &[f]));
            let clean = run(&lockstep(policy, "sequential", 1500, &[]));
            // a duplicate is discarded: it changes nothing, the others do
            assert_eq!(
                bits(&reference) == bits(&clean),
                f.starts_with("duplicate"),
                "{policy} {f}"
            );
            for placement in ["io-control", "split"] {
                let other = run(&lockstep(policy, placement, 1500, &[f]));
                assert!(bits(&other) == bits(&reference), "{policy} {f} {placement}");
                assert_eq!(
                    other.injected, reference.injected,
                    "{policy} {f} {placement}"
                );
            }
            let i = only(&reference);
            assert!(i.detected_at_period.is_some(), "{policy} {f}: {i:?}");
        }
    }
}

/// A NaN in the encoder's states is caught by the control board (its law holds the last command); a NaN
/// in a command by the D/A board (it holds the previous code). Chained: in the same period.
#[test]
fn nan_is_detected_downstream_and_held() {
    let r = chained(1000, "nan:encoder@500");
    let i = only(&r);
    assert_eq!(i.detected_at_period, Some(500));
    assert!(i.detected_by.contains("control"), "{i:?}");
    assert!(
        r.faults.unwrap() >= 1 && r.trip().is_none(),
        "{}",
        r.table()
    );
    let r = chained(1000, "nan:control@500");
    let i = only(&r);
    assert_eq!(i.detected_at_period, Some(500));
    assert_eq!(r.dac_stats.non_finite, 1);
    assert!(i.reaction.contains("previous code held"), "{i:?}");
}

/// A dropped frame is a missed input of its receiver (the link counts the gap); a dropped D/A frame is
/// one sample without a value (a deadline miss, counted); nothing else is lost. A duplicated frame is
/// discarded by its sequence number.
#[test]
fn drop_and_duplicate_are_counted_by_the_receiver() {
    let io_control = |fault: &str| run(&lockstep(Policy::Pipelined, "io-control", 1000, &[fault]));
    for (node, link, receiver) in [
        ("plant", "plant->encoder", "encoder"),
        ("encoder", "encoder->control", "control"),
        ("control", "control->dac", "dac"),
        ("dac", "dac->plant", "plant"),
    ] {
        let r = io_control(&format!("drop:{node}@500"));
        let i = only(&r);
        assert!(i.detected_at_period.is_some(), "{node}: {i:?}");
        assert_eq!(
            r.link_counters[link].lost, 1,
            "{node}: {:?}",
            r.link_counters
        );
        assert_eq!(
            r.missed_inputs[receiver], 1,
            "{node}: {:?}",
            r.missed_inputs
        );
        // the one sample whose D/A value never came is a miss, and is the only one
        assert_eq!(r.deadline_misses, 1, "{node}: {}", r.table());
        let r = io_control(&format!("duplicate:{node}@500"));
        let i = only(&r);
        assert!(i.detected_at_period.is_some(), "{node}: {i:?}");
        assert_eq!(r.link_counters[link].duplicated, 1, "{node}");
        assert_eq!(r.deadline_misses, 0, "{node}: {}", r.table());
    }
}

/// A counter frozen while the joint moves: the command saturates and the counter stands still, which a
/// healthy joint cannot do for 5 ms: the loop trips, and the D/A writes zero from the tripping sample on.
/// Frozen during the dwell (the joint stands still) it cannot be seen: the counter reads what it would.
#[test]
fn freeze_is_caught_while_the_joint_moves_and_not_while_it_stands_still() {
    let r = chained(2000, "freeze:encoder@400");
    let i = only(&r);
    let t = r.trip().expect("tripped");
    assert_eq!(t.cause, "counter stuck while saturated");
    assert_eq!(i.detected_at_period, Some(t.period));
    let ms = i.time_to_safe_state_ms.expect("safe state");
    assert!(ms < 20.0, "within the D/A watchdog's 20 ms: {ms} ms");
    let rows = &r.trace.as_ref().unwrap().rows;
    assert!(rows
        .iter()
        .filter(|row| row.period > t.period)
        .all(|row| row.u_v == [0.0; 3]));
    assert_eq!(r.final_dac_codes, [0; 3]);
    // 2000..3000: 100 ms to 150 ms, the joints stand still
    let r = chained(4000, "freeze:encoder@2000:50ms");
    let i = only(&r);
    assert_eq!(i.detected_at_period, None, "{i:?}");
    assert!(r.trip().is_none(), "{}", r.table());
    assert!(i.detected_by.contains("stood still"), "{i:?}");
}

/// A high bit flipped jumps the count further than the motor can move in a period: a trip in that very
/// period. A low bit (8 counts) is within what the joint may do and within the following-error limit:
/// not detectable, and the loop simply moves the joint by 8 counts.
#[test]
fn bitflip_of_a_high_bit_trips_at_once_a_low_one_is_not_detectable() {
    let r = chained(1000, "bitflip:encoder@500:12");
    let i = only(&r);
    let t = r.trip().expect("tripped");
    assert_eq!((t.cause, t.period), ("counter jump", 500));
    assert!((t.value_counts - 4096.0).abs() < 50.0, "{t:?}");
    assert_eq!(i.detected_at_period, Some(500));
    assert_eq!(
        i.time_to_safe_state_ms,
        Some(0.0),
        "the same period's value"
    );
    let r = chained(1000, "bitflip:encoder@500:3");
    let i = only(&r);
    assert_eq!(i.detected_at_period, None);
    assert!(r.trip().is_none());
    assert!(i.detected_by.contains("not detectable"), "{i:?}");
}

/// In lockstep a stall delays nothing: the run is bit for bit the run without it, and says so.
#[test]
fn stall_in_lockstep_changes_nothing() {
    let with = run(&lockstep(
        Policy::Chained,
        "io-control",
        800,
        &["stall:control@300:2ms"],
    ));
    let without = run(&lockstep(Policy::Chained, "io-control", 800, &[]));
    assert_eq!(bits(&with), bits(&without));
    let i = only(&with);
    assert_eq!(i.applied_at_period, Some(300));
    assert_eq!(i.detected_at_period, None);
}

/// A panic in a step does not escape: in lockstep every worker stops (the waits see the abort), the
/// report says which step panicked, and the D/A output is zero.
#[test]
fn panic_in_lockstep_stops_every_worker_and_zeroes_the_output() {
    for node in ["plant", "encoder", "control", "dac"] {
        let r = run(&lockstep(
            Policy::Pipelined,
            "split",
            1_000_000,
            &[&format!("panic:{node}@700")],
        ));
        assert_eq!(r.panics.len(), 1, "{node}");
        let p = &r.panics[0];
        assert_eq!((p.node, p.period), (node, 700));
        assert!(p.message.contains("injected panic"), "{}", p.message);
        assert!(r.cycles < 1_000, "{node}: the run stopped ({})", r.cycles);
        assert_eq!(r.final_dac_codes, [0; 3]);
        assert_eq!(only(&r).detected_at_period, Some(700));
    }
}

/// In real time a panicking D/A board stops the run: every worker ends (the report is still written, and
/// the binary exits with a failure); a control board stalling past the D/A watchdog makes it write zero.
#[test]
fn realtime_panic_stops_cleanly_and_a_long_stall_trips_the_watchdog() {
    let _g = common::serial();
    let dir = std::env::temp_dir().join(format!("deltaloop-faults-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let (ok, stdout, stderr) = common::deltaloop(&[
        "run",
        "--mode",
        "realtime",
        "--ts",
        "200e-6",
        "--cycles",
        "100000",
        "--inject",
        "panic:dac@2000",
        "--out",
        d,
        "--json",
    ]);
    assert!(!ok, "a panic fails the run");
    assert!(stderr.contains("panicked (dac at period 2000"), "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).expect("the report is printed");
    assert_eq!(report["panics"][0]["node"], "dac");
    assert_eq!(report["final_dac_codes"], serde_json::json!([0, 0, 0]));
    assert!(report["cycles"].as_u64().unwrap() < 100_000);
    assert!(dir.join("report.json").is_file(), "the outputs are written");
    let _ = std::fs::remove_dir_all(&dir);

    let mut s = Scenario::default();
    s.timing.ts_s = 200e-6;
    s.timing.cycles = 2_000;
    s.faults.inject = vec!["stall:control@500:60ms".parse().unwrap()];
    // The D/A board's watchdog counts the periods its worker runs without a command: if the machine also
    // takes that worker's core for the stall's length (a loaded 2-vCPU VM can), it comes back to a
    // command already there and holds it, or the loop trips on its following error first. Up to three
    // tries for a run in which the watchdog brought the outputs to the safe state.
    let safe =
        |r: &RunReport| r.watchdog_trips.unwrap() >= 1 && only(r).reaction.contains("safe state");
    let mut r = run(&s);
    for _ in 0..2 {
        if safe(&r) {
            break;
        }
        r = run(&s);
    }
    let host_took_time = r.misses_by_cause.os + r.misses_by_cause.host > 0;
    if !safe(&r) && host_took_time {
        // what holds however busy the machine: the stall was detected and the run ended with the D/A at
        // zero; whether the watchdog or the trip got there first is the host's doing here
        eprintln!(
            "skipped the watchdog-first assertion: three runs lost time to the host ({} os, {} host misses)\n{}",
            r.misses_by_cause.os,
            r.misses_by_cause.host,
            r.table()
        );
        assert!(only(&r).detected_at_period.is_some(), "{:?}", only(&r));
        assert_eq!(r.final_dac_codes, [0, 0, 0], "{}", r.table());
        return;
    }
    let i = only(&r);
    assert!(r.watchdog_trips.unwrap() >= 1, "{}", r.table());
    assert!(i.detected_at_period.is_some(), "{i:?}");
    assert!(i.reaction.contains("safe state"), "{i:?}\n{}", r.table());
}

/// Bad injections are refused before anything runs, naming the text and the bound.
#[test]
fn bad_injections_are_refused_naming_the_text_and_the_bound() {
    for (args, needles) in [
        (
            vec!["--inject", "melt:control@5"],
            vec!["melt", "kinds are"],
        ),
        (
            vec!["--inject", "stall:brain@5:1ms"],
            vec!["brain", "nodes are"],
        ),
        (
            vec!["--inject", "nan:plant@5"],
            vec!["nan does not apply to plant"],
        ),
        (
            vec!["--inject", "freeze:control@5"],
            vec!["only to encoder"],
        ),
        (
            vec!["--inject", "stall:control@5:2s"],
            vec![
                "'stall:control@5:2s'",
                "stall length 2 s is out of range: it must be within (0, 1] s",
            ],
        ),
        (
            vec!["--inject", "stall:control@5"],
            vec!["needs its length"],
        ),
        (
            vec!["--inject", "bitflip:encoder@5:40"],
            vec!["bit 40", "< 32"],
        ),
        (vec!["--inject", "panic:dac@5000"], vec!["5000", "< 1000"]),
        (vec!["--inject", "drop:dac@x"], vec!["'x'"]),
        (vec!["--ferror", "-1"], vec!["--ferror", "-1"]),
    ] {
        let mut a = vec!["run", "--mode", "lockstep", "--cycles", "1000"];
        a.extend(args.iter().copied());
        let (ok, _, err) = common::deltaloop(&a);
        assert!(!ok, "{args:?}");
        for n in needles {
            assert!(err.contains(n), "{args:?}: {err}");
        }
    }
    // one injection too many, from the command line and from a scenario: each names where it came from
    let many: Vec<String> = (1..=65).map(|k| format!("stall:control@{k}:1ms")).collect();
    let mut a = vec!["run", "--mode", "lockstep", "--cycles", "1000"];
    for m in &many {
        a.extend(["--inject", m.as_str()]);
    }
    let (ok, _, err) = common::deltaloop(&a);
    assert!(!ok);
    assert!(
        err.contains("--inject 65 injections: at most 64 per run"),
        "{err}"
    );
    let dir = common::fresh_out_dir("faults-many");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("many.toml");
    let list: Vec<String> = many.iter().map(|m| format!("\"{m}\"")).collect();
    std::fs::write(
        &path,
        format!(
            "[loop]\ncycles = 1000\n[faults]\ninject = [{}]\n",
            list.join(",")
        ),
    )
    .unwrap();
    let (ok, _, err) = common::deltaloop(&["run", "--scenario", path.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        err.contains("faults.inject = 65 injections: at most 64 per run"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The trip limits' defaults trip no shipped scenario, in lockstep, with a margin: at most half the limit.
#[test]
fn the_default_limits_trip_no_shipped_scenario() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(files.len() >= 10);
    for f in files {
        let mut s = Scenario::from_file(&f).unwrap();
        s.timing.mode = Mode::Lockstep;
        let r = run(&s);
        assert!(r.trip().is_none(), "{}: {:?}", f.display(), r.trip());
        for x in r.tracking().unwrap().following_error_of_limit {
            assert!(x < 0.5, "{}: {x}", f.display());
        }
    }
}

/// A 16-bit counter on a 200 000-count encoder, through a 1.4 rad (joint) move back and forth: the count
/// wraps about seven times each way, and the loop computes exactly what it computes with a 32-bit counter
/// that never wraps.
#[test]
fn a_16_bit_counter_wrapping_at_speed_is_normal_operation() {
    let dir = std::env::temp_dir().join(format!("deltaloop-wrap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut traces = Vec::new();
    for width in [16, 32] {
        let robot = dir.join(format!("robot-{width}.toml"));
        std::fs::write(
            &robot,
            format!("[encoder]\ncounts_per_rev = 200000\nwidth_bits = {width}\n"),
        )
        .unwrap();
        let mut s = lockstep(Policy::Chained, "sequential", 0, &[]);
        s.timing.cycles = 0;
        s.timing.duration_s = 0.8;
        s.robot.configuration = deltaloop_sim::delta::Configuration::SoleArm;
        s.robot.params_file = Some(robot);
        s.trajectory.distance_counts = 1.4 * 10.0 * 200_000.0 / std::f64::consts::TAU;
        s.trajectory.move_s = 0.3;
        s.trajectory.dwell_s = 0.1;
        s.faults.min_ferror_counts = 20_000.0;
        let r = run(&s);
        assert!(r.plant_fault.is_none(), "{:?}", r.plant_fault);
        assert!(r.trip().is_none(), "{:?}", r.trip());
        assert_eq!(r.encoder_stats.ambiguous_jumps, 0);
        let rows = &r.trace.as_ref().unwrap().rows;
        let far = rows
            .iter()
            .map(|row| row.q_meas[0].abs())
            .fold(0.0, f64::max);
        assert!(
            far * 200_000.0 / std::f64::consts::TAU > 6.0 * 65_536.0,
            "six wraps or more: {far} rad"
        );
        traces.push(bits(&r));
        let peak = r.final_joint_angles[0];
        assert!(peak.abs() < 0.1, "back home: {peak}");
    }
    assert_eq!(traces[0], traces[1], "16-bit wraps change nothing");
    let _ = std::fs::remove_dir_all(&dir);
}
