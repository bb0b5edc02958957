//! The loop-bound shortest sampling time of `bench min-ts` moves when the loop gets slower (synthetic load)
//! and stays put when the machine gets noisier (a busy thread pinned to the loop's core). Behaviour only:
//! the bound checked is the load itself (a loop whose work exceeds its period misses every deadline by
//! itself), not a timing figure of this machine.

mod common;

use deltaloop::bench::min_ts::{run_min_ts, MinTsOptions};
use deltaloop::bench::probe::{RunSetup, Target};
use deltaloop::bench::search::SearchSpec;
use deltaloop::runtime::host::cores::allowed_cores;
use deltaloop::runtime::time::wait::Wait;

const LOAD_NS: u64 = 150_000;

/// The shortest period searched: well above twice the plain loop's own work (a few us), so that a loop
/// sharing its core half and half with a competitor still has the slack to catch up after each time slice
/// it loses. Below about twice its work, a loop that cannot recover from a gap by itself owns the misses
/// after it (`docs/runtime.md`, "Causes"), and with a competitor that is a genuine, but noisy, answer.
const MIN_NS: u64 = 40_000;

fn loop_bound(load_control_ns: u64) -> Option<f64> {
    let opts = MinTsOptions {
        targets: vec![Target::Plain],
        search: SearchSpec {
            start_ns: MIN_NS,
            min_ns: MIN_NS,
            max_ns: 600_000,
            resolution: 0.3,
            miss_ratio: 0.05,
            cycles: 2_000,
            coarse_cycles: 1_000,
            coarse_max_ns: 100_000_000,
            max_full_runs: deltaloop::bench::search::MAX_FULL_RUNS,
            full_max_ns: u64::MAX,
        },
        noise_ns: 10_000_000,
        pingpong_samples: 10,
        noise_cores: Vec::new(),
        setup: RunSetup {
            load_ns: [0, 0, load_control_ns, 0],
            harden: None,
            wait: Wait::Spin,
            replay: None,
            worker_exe: None,
        },
        rounds: 1,
        seed: 1,
        round_noise_ns: 10_000_000,
        round_run_max_ns: 100_000_000,
        miss_ratio_over_floor: 0.05,
        rounds_ts_ns: None,
        sustain: None,
        round_answers: false,
    };
    let r = run_min_ts(&opts, |_| {}).expect("bench runs");
    r.results[0].loop_bound_min_ts_s
}

#[test]
fn loop_bound_moves_with_load_and_not_with_a_competing_thread() {
    let quiet = loop_bound(0).expect("the plain loop has a loop bound");
    let loaded = loop_bound(LOAD_NS).expect("the loaded loop has a loop bound");
    // the plain loop runs on the first allowed core: a busy thread there takes whole time slices from it
    let core = allowed_cores()[0];
    let competitor = common::Competitor::on(core);
    let noisy = loop_bound(0);
    competitor.stop();
    let noisy = noisy.expect("the loop bound is a number under a competing thread too");
    let load_s = LOAD_NS as f64 * 1e-9;
    assert!(
        loaded >= load_s,
        "loaded {loaded} s below its own load {load_s} s"
    );
    assert!(quiet < load_s, "quiet {quiet} s");
    assert!(
        noisy < load_s,
        "noisy {noisy} s: the competitor's gaps are not the loop's own"
    );
}
