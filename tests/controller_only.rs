//! Controller-only mode (`--plant replay:FILE`): the boards get the counts of a recorded lockstep trace at
//! each release instead of a live plant. The same counts give the same commands, bit for bit; bad files are
//! refused with the file, line, column and value.

use std::sync::atomic::AtomicBool;

use deltaloop::runtime::account::trace::TraceRow;
use deltaloop::runtime::capture::counts_replay::Replay;
use deltaloop::runtime::{run_loop, Mode, Policy, RunReport};
use deltaloop::scenario::Scenario;

/// 2000 periods of 50 us: into the first move (10 ms to 85 ms), where the counts change every period.
const CYCLES: u64 = 2000;

fn scenario(placement: &str) -> Scenario {
    let mut s = Scenario::default();
    s.timing.mode = Mode::Lockstep;
    s.timing.policy = Policy::Chained;
    s.timing.placement = placement.parse().unwrap();
    s.timing.cycles = CYCLES;
    s
}

fn run(s: &Scenario, replay: Option<&Replay>) -> RunReport {
    let mut built = s.build(true, None).expect("scenario builds");
    if let Some(r) = replay {
        r.check_covers(built.spec.cycles)
            .expect("the file covers the run");
        built.spec.replay = Some(r.counts.clone());
    }
    run_loop(&built.spec, built.nodes, |_| {}, &AtomicBool::new(false)).expect("run")
}

/// A fresh folder of this test process, under cargo's scratch folder for integration tests (target/tmp).
fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("controller-only-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn commands(r: &RunReport) -> Vec<(u64, [u64; 3])> {
    r.trace
        .as_ref()
        .expect("traced")
        .rows
        .iter()
        .map(|row: &TraceRow| (row.sample_ns, row.u_v.map(f64::to_bits)))
        .collect()
}

/// A simulated lockstep run, its trace written as the CSV `run --trace` writes, read back as a replay: the
/// controller-only run computes the same commands, bit for bit, under both placements, and its plant
/// integrated nothing.
#[test]
fn replayed_counts_give_the_simulated_runs_commands_bit_for_bit() {
    let sim = run(&scenario("sequential"), None);
    let csv = sim.trace.as_ref().unwrap().to_csv().unwrap();
    let dir = temp_dir("bit_for_bit");
    let path = dir.join("trace.csv");
    std::fs::write(&path, csv).unwrap();
    let p = deltaloop_sim::delta::DeltaParams::lirmm();
    let replay =
        Replay::from_trace_csv(&path, p.encoder.counts_per_rev, p.encoder.width_bits).unwrap();
    assert_eq!(replay.counts.len() as u64, CYCLES);
    assert_eq!(replay.recorded_ts_ns, 50_000);
    // the counts moved: a replay of a robot at rest would prove nothing
    assert_ne!(replay.counts[0], replay.counts[CYCLES as usize - 1]);
    let want = commands(&sim);
    assert_eq!(want.len() as u64, CYCLES);
    for placement in ["sequential", "io-control"] {
        let r = run(&scenario(placement), Some(&replay));
        assert_eq!(commands(&r), want, "{placement}");
        assert_eq!(r.deadline_misses, 0, "{placement}");
        // nothing was integrated: the robot stayed where it started
        let start = scenario(placement).build(false, None).unwrap().nodes.plant;
        assert_eq!(r.final_joint_angles, start.joint_angles(), "{placement}");
    }
}

/// A file shorter than the run is refused before it starts, naming the file and both lengths.
#[test]
fn a_short_file_is_refused_up_front() {
    let mut s = scenario("sequential");
    s.timing.cycles = 10;
    let sim = run(&s, None);
    let dir = temp_dir("short");
    let path = dir.join("short.csv");
    std::fs::write(&path, sim.trace.unwrap().to_csv().unwrap()).unwrap();
    let r = Replay::from_trace_csv(&path, 10_000, 32).unwrap();
    let e = r.check_covers(11).unwrap_err().to_string();
    assert!(
        e.contains("short.csv has 10 samples, the run needs 11"),
        "{e}"
    );
    let e = Replay::from_trace_csv(&dir.join("none.csv"), 10_000, 32)
        .unwrap_err()
        .to_string();
    assert!(e.contains("none.csv"), "{e}");
}
