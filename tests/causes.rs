//! Every miss has a cause: each cause provoked on purpose, and the attribution checked by behaviour (which
//! cause dominates, and that the causes sum to the misses), never by timing figures.

mod common;

use deltaloop::runtime::host::cores::allowed_cores;
use deltaloop::runtime::{Mode, Policy, RunReport};
use deltaloop::scenario::Scenario;

/// The whole loop on one worker pinned to `core`, real time, chained.
fn sequential_on(core: usize, ts_s: f64, cycles: u64) -> Scenario {
    let placement = format!("plant+encoder+control+dac@{core}");
    let mut s = common::scenario(Mode::Realtime, Policy::Chained, &placement, cycles);
    s.timing.ts_s = ts_s;
    s
}

fn run(s: &Scenario) -> RunReport {
    common::run(s, false)
}

fn check_sum(r: &RunReport) {
    assert_eq!(
        r.misses_by_cause.total(),
        r.deadline_misses,
        "{:?}",
        r.misses_by_cause
    );
}

/// Synthetic load past the period on the control board: the loop's own busy time is past its budget in
/// every period, so own-caused misses dominate (whatever the shared host adds meanwhile).
#[test]
fn load_past_the_period_is_charged_to_own() {
    let _g = common::serial();
    let core = *allowed_cores().last().unwrap();
    let mut s = sequential_on(core, 100e-6, 3_000);
    s.load_ns.control = 150_000;
    let r = run(&s);
    check_sum(&r);
    let m = r.misses_by_cause;
    assert!(r.deadline_misses > 1_000, "{}", r.table());
    assert!(m.own > r.deadline_misses / 2, "{m:?}\n{}", r.table());
    assert!(m.own > m.os + m.host, "{m:?}");
}

/// A busy thread of the same priority pinned to the worker's core: the scheduler switches the worker out
/// for whole time slices, every such gap shows an involuntary switch, so os-caused misses dominate and the
/// noise summary counts the switches on that core.
#[test]
fn competing_thread_on_the_workers_core_is_charged_to_os() {
    let _g = common::serial();
    let core = *allowed_cores().last().unwrap();
    let competitor = common::Competitor::on(core);
    let s = sequential_on(core, 100e-6, 5_000);
    let r = run(&s);
    competitor.stop();
    check_sum(&r);
    eprintln!("{}", r.table());
    let m = r.misses_by_cause;
    assert!(r.deadline_misses > 0, "{}", r.table());
    assert!(m.os > m.own + m.host, "{m:?}\n{}", r.table());
    let n = &r.noise[0];
    assert_eq!(n.core, Some(core));
    assert!(n.thread.involuntary_switches > 0 && n.gaps.os > 0, "{n:?}");
    assert!(n.cpu_available_pct < 100.0, "{n:?}");
}

/// Lockstep has no deadlines to miss and logs no gaps: the causes are all zero and sum to the misses.
#[test]
fn lockstep_has_no_causes() {
    let mut s = Scenario::default();
    s.timing.mode = Mode::Lockstep;
    s.timing.cycles = 500;
    let r = run(&s);
    check_sum(&r);
    assert_eq!(r.deadline_misses, 0);
    assert!(r.noise.is_empty());
}
