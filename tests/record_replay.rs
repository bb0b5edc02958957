//! `run --record` / `run --replay`: a replay gives the recorded run again bit for bit (trace rows, tracking
//! error, final joint angles and D/A codes, the counters the decisions determine), in lockstep and in real
//! time, for both policies and several placements, with provoked stalls and `--overrun skip`; a record of
//! another version, a corrupt, truncated or incomplete one is refused. Real-time runs assert replay
//! equality only, never timing.

use std::path::{Path, PathBuf};

use deltaloop::cli::replay::replay_file;
use deltaloop::cli::run::{execute, RunArgs};
use deltaloop::runtime::account::ledger::Ledger;
use deltaloop::runtime::capture::record::{self, Ev, Outcome, Recorder};
use deltaloop::runtime::{Mode, Overrun, Policy, RunReport};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("deltaloop-rr-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn args(mode: Mode, policy: Policy, placement: &str, cycles: u64, rec: &Path) -> RunArgs {
    RunArgs {
        mode: Some(mode),
        policy: Some(policy),
        placement: Some(placement.into()),
        cycles: Some(cycles),
        record: Some(rec.to_path_buf()),
        trace: Some(rec.with_extension("csv")),
        ..RunArgs::default()
    }
}

/// Records with `a`, replays, and checks the replay against the run bit for bit.
fn record_and_replay(a: &RunArgs) -> RunReport {
    let path = a.record.clone().unwrap();
    let (run, _) = execute(a).expect("the recorded run");
    let r = replay_file(&path, true).expect("the replay");
    let what = format!(
        "{:?} {:?} {:?} {:?}",
        a.mode, a.policy, a.placement, a.overrun
    );
    let rows = |t: &deltaloop::runtime::account::trace::Trace| -> Vec<[u64; 11]> {
        t.rows.iter().map(|r| r.to_bits()).collect()
    };
    let (t_run, t_rep) = (run.trace.as_ref().unwrap(), r.trace.as_ref().unwrap());
    assert_eq!(t_run.rows.len(), t_rep.rows.len(), "{what}: trace rows");
    assert!(rows(t_run) == rows(t_rep), "{what}: trace rows differ");
    let bits = |v: [f64; 3]| v.map(f64::to_bits);
    let rep = &r.report;
    assert_eq!(
        bits(run.tracking().unwrap().max_abs_error_counts),
        bits(rep.max_abs_error_counts),
        "{what}: tracking error"
    );
    assert_eq!(
        bits(run.final_joint_angles),
        bits(rep.final_joint_angles),
        "{what}: final joint angles"
    );
    assert_eq!(
        run.final_dac_codes, rep.final_dac_codes,
        "{what}: final codes"
    );
    assert_eq!(run.cycles, rep.periods, "{what}: periods");
    assert_eq!(
        run.watchdog_trips,
        Some(rep.watchdog_trips),
        "{what}: watchdog trips"
    );
    let steps = ["plant", "encoder", "control", "dac"].map(|n| run.steps[n]);
    assert_eq!(steps, rep.steps, "{what}: steps");
    let missed = ["encoder", "control", "dac"].map(|n| run.missed_inputs[n]);
    assert_eq!(missed, rep.missed_inputs, "{what}: steps without input");
    assert_eq!(
        run.drive_watchdog_trips, rep.drive_watchdog_zeros,
        "{what}: drive zeros"
    );
    assert!(rep.matches_record, "{what}: the trailer's outcome");
    run
}

#[test]
fn lockstep_replays_bit_for_bit_for_both_policies_and_three_placements() {
    let d = dir("lockstep");
    for policy in [Policy::Chained, Policy::Pipelined] {
        for placement in ["sequential", "io-control", "split"] {
            let rec = d.join(format!("{policy}-{placement}.rec"));
            record_and_replay(&args(Mode::Lockstep, policy, placement, 3_000, &rec));
        }
    }
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn realtime_replays_bit_for_bit_for_both_policies_and_three_placements() {
    let d = dir("realtime");
    for policy in [Policy::Chained, Policy::Pipelined] {
        for placement in ["sequential", "io-control", "split"] {
            let rec = d.join(format!("{policy}-{placement}.rec"));
            let run = record_and_replay(&args(Mode::Realtime, policy, placement, 6_000, &rec));
            // recording is observation only: the samples still add up
            let l = Ledger::of(&run);
            assert!(l.broken.is_empty(), "{policy} {placement}:\n{}", l.table());
        }
    }
    let _ = std::fs::remove_dir_all(d);
}

/// A run whose workers sleep between periods (`--wait hybrid`, a 20 us margin at 50 us periods: each one
/// sleeps for most of every period, so D/A values come while the plant's worker sleeps and are latched
/// when it wakes, at the instants they were sent) replays bit for bit: sleeping changes when the plant
/// computes, not what.
#[test]
fn a_run_whose_workers_sleep_between_periods_replays_bit_for_bit() {
    let d = dir("hybrid");
    for policy in [Policy::Chained, Policy::Pipelined] {
        for placement in ["io-control", "split"] {
            let rec = d.join(format!("{policy}-{placement}.rec"));
            let mut a = args(Mode::Realtime, policy, placement, 6_000, &rec);
            a.wait = deltaloop::cli::flags::WaitArgs {
                wait: Some(deltaloop::runtime::time::wait::WaitMode::Hybrid),
                wait_margin_us: Some(20.0),
            };
            let run = record_and_replay(&a);
            assert_eq!(run.wait, "hybrid (margin 20.0 us)");
            let l = Ledger::of(&run);
            assert!(l.broken.is_empty(), "{policy} {placement}:\n{}", l.table());
        }
    }
    let _ = std::fs::remove_dir_all(d);
}

/// A 5 ms stall of the control board (100 periods at 50 us), catching up or skipping, with links of 4
/// frames: samples are missed, refused and skipped, and the replay still gives the run again.
#[test]
fn realtime_with_a_provoked_stall_and_overrun_skip_replays_bit_for_bit() {
    let d = dir("stall");
    for (policy, placement, overrun) in [
        (Policy::Chained, "io-control", Overrun::Skip),
        (Policy::Pipelined, "split", Overrun::Skip),
        (Policy::Pipelined, "io-control", Overrun::CatchUp),
    ] {
        let rec = d.join(format!("{policy}-{placement}-{overrun}.rec"));
        let mut a = args(Mode::Realtime, policy, placement, 6_000, &rec);
        a.overrun = Some(overrun);
        a.link_capacity = Some(4);
        a.inject = vec!["stall:control@2000:5ms".into()];
        let run = record_and_replay(&a);
        let l = Ledger::of(&run);
        assert!(
            l.broken.is_empty(),
            "{policy} {placement} {overrun}:\n{}",
            l.table()
        );
    }
    let _ = std::fs::remove_dir_all(d);
}

fn replay_error(path: &Path) -> String {
    match replay_file(path, false) {
        Ok(_) => panic!("{} was replayed", path.display()),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn another_version_a_corrupt_or_truncated_record_is_refused() {
    let d = dir("refused");
    let rec = d.join("good.rec");
    execute(&args(
        Mode::Lockstep,
        Policy::Chained,
        "sequential",
        2_000,
        &rec,
    ))
    .unwrap();
    let good = std::fs::read(&rec).unwrap();
    assert!(replay_file(&rec, false).is_ok());
    let write = |name: &str, bytes: &[u8]| {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    // another deltaloop version, same length
    let mine = format!("\"deltaloop\":\"{}\"", env!("CARGO_PKG_VERSION"));
    let at = good
        .windows(mine.len())
        .position(|w| w == mine.as_bytes())
        .expect("the version in the header");
    let mut other = good.clone();
    let v = at + mine.len() - 2;
    other[v] = if other[v] == b'9' { b'8' } else { b'9' };
    let e = replay_error(&write("version.rec", &other));
    assert!(
        e.contains("recorded by deltaloop") && e.contains("same version"),
        "{e}"
    );
    // another format
    let mut fmt = good.clone();
    fmt[8] = 99;
    let e = replay_error(&write("format.rec", &fmt));
    assert!(e.contains("record format 99"), "{e}");
    // not a record at all
    let e = replay_error(&write("text.rec", b"a scenario, not a record\n"));
    assert!(e.contains("not a deltaloop record"), "{e}");
    // truncated: every cut refused, none panics
    for cut in [good.len() - 1, good.len() - 9, good.len() / 2, 40, 17] {
        let e = replay_error(&write("cut.rec", &good[..cut]));
        assert!(
            e.contains("truncated") || e.contains("corrupt") || e.contains("header"),
            "cut at {cut}: {e}"
        );
    }
    // another scenario in the header (XR 18 -> 17, same length): not the header the events belong to
    let xr = b"xr = 18.0";
    let at = good
        .windows(xr.len())
        .position(|w| w == xr)
        .expect("the scenario's XR in the header");
    let mut scen = good.clone();
    scen[at + 6] = b'7';
    let e = replay_error(&write("scenario.rec", &scen));
    assert!(
        e.contains("not the one these events were recorded with"),
        "{e}"
    );
    // a flipped byte in the compressed stream
    let mut flip = good.clone();
    let header_end = 16 + u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let mid = header_end + (good.len() - header_end) / 2;
    flip[mid] ^= 0x5A;
    let e = replay_error(&write("flip.rec", &flip));
    assert!(e.contains("corrupt") || e.contains("truncated"), "{e}");
    let _ = std::fs::remove_dir_all(d);
}

/// The header of a 500-period lockstep run recorded into `d`, for records written by hand.
fn lockstep_header(d: &Path) -> record::Header {
    let rec = d.join("good.rec");
    execute(&args(
        Mode::Lockstep,
        Policy::Chained,
        "sequential",
        500,
        &rec,
    ))
    .unwrap();
    record::Reader::open(&rec).unwrap().header
}

/// A record of `header` whose plant source holds `events` (the other sources none), written to
/// `d/name.rec`.
fn written(d: &Path, name: &str, header: &record::Header, events: Vec<Ev>) -> PathBuf {
    let (taps, mut drain) = record::taps(false);
    let [mut plant, ..] = taps;
    for ev in events {
        plant.push(ev);
    }
    let path = d.join(format!("{name}.rec"));
    let file = std::fs::File::create(&path).unwrap();
    let mut r = Recorder::new(file, header).unwrap();
    r.drain_once(&mut drain);
    r.finish(&drain, Outcome::default()).unwrap();
    path
}

/// A record whose rings overflowed is incomplete: refused, naming the count.
#[test]
fn an_incomplete_record_is_refused_with_the_count_lost() {
    let d = dir("incomplete");
    let header = lockstep_header(&d);
    let ends = vec![Ev::End; record::RING_EVENTS + 3];
    let e = replay_error(&written(&d, "incomplete", &header, ends));
    assert!(e.contains("incomplete record: 3 events were lost"), "{e}");
    let _ = std::fs::remove_dir_all(d);
}

/// A record whose plant events lie past the run (an interval longer than the run's periods, which the
/// replay would spend hours integrating, or a sample after its last period, whose count overflowed) is
/// refused naming the value and the bound, not replayed. Found by the corruption property test
/// (`tests/record_corruption.proptest-regressions`: a flipped bit made a sample's period `u64::MAX`).
#[test]
fn a_record_with_an_interval_or_a_sample_past_the_run_is_refused() {
    let d = dir("past");
    let header = lockstep_header(&d);
    for (name, events, wanted) in [
        (
            "interval",
            vec![
                Ev::Begin {
                    start_ns: 0,
                    periods: 1 << 40,
                },
                Ev::End,
            ],
            "an interval of 1099511627776 periods at 0 ns, longer than the run's 500 periods",
        ),
        (
            "sample",
            vec![Ev::Sample {
                k: u64::MAX,
                sent: true,
                step_ns: 0,
            }],
            "a sample of period 18446744073709551615, past the run's 500 periods",
        ),
    ] {
        let e = replay_error(&written(&d, name, &header, events));
        assert!(e.contains(wanted), "{name}: {e}");
    }
    let _ = std::fs::remove_dir_all(d);
}

/// Faults that change a value cannot be replayed from decisions: `--record` refuses them before the run.
#[test]
fn record_refuses_a_fault_that_changes_a_value() {
    let d = dir("nan");
    let rec = d.join("nan.rec");
    let mut a = args(Mode::Lockstep, Policy::Chained, "sequential", 500, &rec);
    a.inject = vec!["nan:encoder@100".into()];
    let e = format!("{:#}", execute(&a).unwrap_err());
    assert!(e.contains("--inject nan:encoder@100"), "{e}");
    assert!(!rec.exists(), "nothing written");
    let _ = std::fs::remove_dir_all(d);
}

/// A record needs nothing but itself: a run with a robot parameter file replays after the file is gone (its
/// text is in the record's header), bit for bit.
#[test]
fn a_robot_parameter_file_travels_in_the_record() {
    let d = dir("robot");
    let robot = d.join("robot.toml");
    // a payload on the plate, so that the file matters
    std::fs::write(&robot, "[mass]\npayload_kg = 0.5\n").unwrap();
    let rec = d.join("run.rec");
    let mut a = args(Mode::Lockstep, Policy::Chained, "io-control", 3_000, &rec);
    a.config = Some(robot.clone());
    let (with_file, _) = execute(&a).expect("the recorded run");
    let mut b = args(
        Mode::Lockstep,
        Policy::Chained,
        "io-control",
        3_000,
        &d.join("lirmm.rec"),
    );
    b.record = None;
    let (lirmm, _) = execute(&b).expect("the LIRMM run");
    assert_ne!(
        with_file.final_joint_angles, lirmm.final_joint_angles,
        "the parameter file changes the run"
    );
    std::fs::remove_file(&robot).unwrap();
    let r = replay_file(&rec, false).expect("the replay, with the file gone");
    assert_eq!(
        with_file.final_joint_angles.map(f64::to_bits),
        r.report.final_joint_angles.map(f64::to_bits)
    );
    let _ = std::fs::remove_dir_all(&d);
}
