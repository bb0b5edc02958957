//! Section V of the paper, reproduced in lockstep (virtual time) on the simulated DELTA robot, with the
//! paper's layout of three boards in a pipeline (each board works on the previous period's data) at the
//! paper's 0.3 ms sampling time: the numbers that must come out the way the experiments did.

use std::sync::atomic::AtomicBool;

use deltaloop::runtime::{run_loop, Mode, Policy, RunReport};
use deltaloop::scenario::Scenario;
use deltaloop_nodes::design::Scheme;
use deltaloop_sim::delta::Configuration;

/// The largest |error| of joint 1 (counts) over the section V run of `scheme` at `xr`.
fn joint1_error(scheme: Scheme, xr: f64, sole_arm: bool, feedforward: bool) -> f64 {
    run(scheme, xr, sole_arm, feedforward)
        .tracking()
        .unwrap()
        .max_abs_error_counts[0]
}

fn run(scheme: Scheme, xr: f64, sole_arm: bool, feedforward: bool) -> RunReport {
    let mut s = Scenario::default();
    s.timing.mode = Mode::Lockstep;
    s.timing.policy = Policy::Pipelined;
    s.timing.placement = "sequential".parse().unwrap();
    s.timing.ts_s = 0.3e-3;
    s.timing.cycles = 1000; // 0.3 s: the first move (10 ms to 85 ms) and its settling
    s.control.law.scheme = Some(scheme);
    s.control.law.xr = Some(xr);
    s.control.feedforward_velocity = feedforward;
    s.control.feedforward_acceleration = feedforward;
    s.control.feedforward_friction = feedforward;
    // "In all trials, the same motor was moved of 5000 encoder counts": joint 1 alone, the robot attached
    s.trajectory.moving = [true, false, false];
    if sole_arm {
        s.robot.configuration = Configuration::SoleArm;
    }
    let b = s.build(false, None).unwrap();
    run_loop(&b.spec, b.nodes, |_| {}, &AtomicBool::new(false)).unwrap()
}

/// "the errors in both cases are as much as half of the previous ones" (P-P-PI, XR = 10, against P-PI,
/// XR = 4.7, whole robot, both with feedforward; joint 1 moving alone, as in the paper: 648 against 1330
/// counts).
#[test]
fn pppi_halves_the_whole_robot_error_of_ppi() {
    let ppi = joint1_error(Scheme::Ppi, 0.0, false, true);
    let pppi = joint1_error(Scheme::Pppi, 10.0, false, true);
    assert!(
        pppi < 0.6 * ppi,
        "P-P-PI {pppi} counts vs P-PI {ppi} counts"
    );
    assert!(
        pppi > 0.2 * ppi,
        "suspiciously large gain: P-P-PI {pppi} vs P-PI {ppi}"
    );
}

/// "the use of feedforward terms gives better results, since the system is in the same condition under which
/// identification was carried out" (P-PI, sole arm) — and the coupling of the whole robot makes P-PI worse.
#[test]
fn feedforward_helps_the_sole_arm_and_coupling_hurts_ppi() {
    let sole_off = joint1_error(Scheme::Ppi, 0.0, true, false);
    let sole_on = joint1_error(Scheme::Ppi, 0.0, true, true);
    let whole_on = joint1_error(Scheme::Ppi, 0.0, false, true);
    assert!(
        sole_on < 0.2 * sole_off,
        "feedforward: {sole_on} vs {sole_off} counts"
    );
    assert!(
        whole_on > 2.0 * sole_on,
        "coupling: whole {whole_on} vs sole arm {sole_on} counts"
    );
}

/// A higher rejection factor rejects the coupling better: XR 18 tracks the whole robot better than XR 10.
#[test]
fn higher_rejection_factor_tracks_better() {
    let xr10 = joint1_error(Scheme::Pppi, 10.0, false, true);
    let xr18 = joint1_error(Scheme::Pppi, 18.0, false, true);
    assert!(xr18 < 0.7 * xr10, "XR 18: {xr18}, XR 10: {xr10} counts");
}
