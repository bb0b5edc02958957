//! The attribution rules of issue 10 (`src/runtime/account/causes.rs`), period by period, on a clock the
//! test drives: the whole loop on one worker, real time, on a [`Script`] whose every reading advances time
//! by a tick and which takes the core away at chosen instants. Which samples miss, and the cause each is
//! charged to, are then a function of the scenario and the script, so they are asserted exactly.
//!
//! One thing the script does not decide: whether a gap is `os` or `host` reads the thread's real
//! `getrusage` (an involuntary switch of the test's thread on a busy machine makes it `os`). The tests
//! assert "a gap" (os or host) there, never which.

use std::sync::atomic::AtomicBool;

use deltaloop::runtime::host::cores::allowed_cores;
use deltaloop::runtime::time::clock::{Script, Timebase};
use deltaloop::runtime::time::wait::Wait;
use deltaloop::runtime::{run_loop, Mode, Overrun, Policy, RunReport};
use deltaloop::scenario::Scenario;

/// The period of every test, ns.
const TS: u64 = 100_000;
/// What one clock reading costs on the script, ns.
const TICK: u64 = 50;

/// The main job on one worker, real time, chained, `TS`, `cycles` periods, with `load_ns` of synthetic
/// load on the control board.
fn scenario(cycles: u64, overrun: Overrun, control_load_ns: u64) -> Scenario {
    let core = *allowed_cores().last().unwrap();
    let mut s = Scenario::default();
    s.timing.mode = Mode::Realtime;
    s.timing.policy = Policy::Chained;
    s.timing.placement = format!("plant+encoder+control+dac@{core}").parse().unwrap();
    s.timing.cycles = cycles;
    s.timing.ts_s = TS as f64 * 1e-9;
    s.timing.overrun = overrun;
    s.load_ns.control = control_load_ns;
    s
}

fn run(s: &Scenario, script: Script) -> RunReport {
    run_keeping(s, script, false)
}

/// [`run`], keeping each period's work if `keep` (the benchmarks' gap-free figures).
fn run_keeping(s: &Scenario, script: Script, keep: bool) -> RunReport {
    let mut built = s.build(false, None).expect("scenario builds");
    built.spec.wait = Wait::Spin;
    built.spec.keep_period_work = keep;
    let script = script.leak();
    built.spec.scripted_clock = Some(script);
    let r = run_loop(&built.spec, built.nodes, |_| {}, &AtomicBool::new(false)).expect("run");
    assert_eq!(r.clock, Timebase::Scripted);
    assert_eq!(script.stalls_fired(), script.stalls(), "every stall fired");
    assert_eq!(r.misses_by_cause.total(), r.deadline_misses);
    r
}

/// The missed samples with their causes, os and host written `gap`.
fn misses(r: &RunReport) -> Vec<(u64, &'static str)> {
    r.first_misses
        .iter()
        .map(|m| {
            (
                m.sample,
                if m.cause.is_gap() {
                    "gap"
                } else {
                    m.cause.name()
                },
            )
        })
        .collect()
}

/// With no stall the loop never misses, and two runs on the same script are the same run: the same
/// latencies, the same busy times, the same number of clock readings.
#[test]
fn a_script_without_stalls_misses_nothing_and_repeats_exactly() {
    let s = scenario(300, Overrun::CatchUp, 0);
    let (a, b) = (run(&s, Script::new(TICK)), run(&s, Script::new(TICK)));
    assert_eq!(a.deadline_misses, 0, "{}", a.table());
    assert_eq!(a.deadlines_checked, 299);
    assert_eq!(a.e2e_latency_ns, b.e2e_latency_ns);
    assert_eq!(a.workers, b.workers);
    assert_eq!(a.noise[0].gaps, b.noise[0].gaps);
    assert!(a.e2e_latency_ns.max < TS / 4, "{:?}", a.e2e_latency_ns);
}

/// The core taken away while the worker waits for period 51's release (300 us from 50 us into period 50):
/// period 51 starts 250 us late and misses, 52 runs behind it and misses too (its backlog), 53 is on time
/// again. Both misses are the gap's, none is the loop's own.
#[test]
fn a_core_taken_before_a_release_is_charged_to_the_gap() {
    let s = scenario(300, Overrun::CatchUp, 0);
    let r = run(&s, Script::new(TICK).stall(50, 50_000, 300_000));
    assert_eq!(misses(&r), [(51, "gap"), (52, "gap")], "{}", r.table());
    let g = r.noise[0].gaps;
    assert_eq!(g.os + g.host, 1, "one gap: {g:?}");
    assert_eq!(g.own, 0, "{g:?}");
    // its length: from period 51's release to when the worker saw the time again
    let n = &r.noise[0];
    assert!(
        (249_000..=251_000).contains(&n.longest_gap_ns),
        "{}",
        n.longest_gap_ns
    );
}

/// The core taken away in the middle of the control board's work (its 20 us of load, 10 us into period
/// 50, for 300 us): the work of period 50 is stretched past the period, which one period's work alone does
/// not make the loop's own (the periods before worked 20 us), so it is a gap. 51 and 52 catch up behind
/// it, 78 us a period, and miss; 53 is on time. The gap is as long as the work grew: the load is a spin to
/// an instant, so the 10.3 us of it still to go when the core was taken are not worked again, and the
/// work grew by 289.7 us.
#[test]
fn a_core_taken_inside_the_work_is_a_gap_as_long_as_the_stretch() {
    let s = scenario(300, Overrun::CatchUp, 20_000);
    let r = run(&s, Script::new(TICK).stall(50, 10_000, 300_000));
    assert_eq!(
        misses(&r),
        [(50, "gap"), (51, "gap"), (52, "gap")],
        "{}",
        r.table()
    );
    let g = r.noise[0].gaps;
    assert_eq!((g.os + g.host, g.own), (1, 0), "{g:?}");
    assert!(
        (289_000..=290_000).contains(&r.noise[0].longest_gap_ns),
        "{}",
        r.noise[0].longest_gap_ns
    );
}

/// 150 us of work in a 100 us period, every period: the loop's own, from the first period on (no single
/// interference explains work above the budget in every recent period), and every deadline missed.
#[test]
fn work_past_the_period_is_own_in_every_period() {
    let s = scenario(100, Overrun::CatchUp, 150_000);
    let r = run(&s, Script::new(TICK));
    assert_eq!(r.deadline_misses, r.deadlines_checked, "{}", r.table());
    assert_eq!(r.misses_by_cause.own, r.deadline_misses, "{}", r.table());
    assert!(misses(&r).iter().all(|m| m.1 == "own"));
}

/// 95 us of work in a 100 us period drains a backlog by under 5 us a period. After 1 ms taken away in
/// period 20's work, it is behind for some 200 periods: the recovery bound of a gap of length G is
/// 2 G / Ts + 16 periods (36 for the 1 ms less the load's rest that it swallowed), so the samples up to
/// 20 plus the bound are the gap's and every later miss the loop's own.
#[test]
fn a_loop_that_drains_too_slowly_owns_the_misses_past_the_recovery_bound() {
    let s = scenario(600, Overrun::CatchUp, 95_000);
    let r = run(&s, Script::new(TICK).stall(20, 50_000, 1_000_000));
    let m = misses(&r);
    let first = m.first().expect("misses").0;
    let last = m.last().unwrap().0;
    assert_eq!(first, 20, "{}", r.table());
    assert_eq!(m.len() as u64, last - first + 1, "one run of misses: {m:?}");
    let gap = r.noise[0].longest_gap_ns;
    assert!((950_000..=1_000_000).contains(&gap), "{gap}");
    let bound = 2 * gap / TS + 16;
    assert!(
        last > 20 + bound + 50,
        "behind for long: {last}\n{}",
        r.table()
    );
    for &(s, cause) in &m {
        let want = if s <= 20 + bound { "gap" } else { "own" };
        assert_eq!(cause, want, "sample {s}: {m:?}");
    }
}

/// With `--overrun skip`, a stall over two releases skips to the period released last: the two skipped
/// samples miss (they never get a D/A value) and take the gap's cause; the period it skipped to is on
/// time.
#[test]
fn skipped_samples_take_the_cause_of_the_gap_they_were_skipped_in() {
    let s = scenario(300, Overrun::Skip, 0);
    let r = run(&s, Script::new(TICK).stall(50, 50_000, 300_000));
    assert_eq!(misses(&r), [(51, "gap"), (52, "gap")], "{}", r.table());
    assert_eq!(r.workers[0].skipped_periods, 2);
    let g = r.noise[0].gaps;
    assert_eq!((g.os + g.host, g.own), (1, 0), "{g:?}");
}

/// The own work bound (`own_work`, kept when the run is asked to keep each period's work) leaves out the
/// periods a detected gap overlapped and counts them: with the core taken inside period 50's work (as
/// above), periods 50, 51 and 52 are tagged, and 49 too is left out (its wait holds the plant's integration
/// ahead of it, into period 50). Over the other 295 the latency and the busy time are the loop's own: the
/// raw p99 latency holds the catch-up, the gap-free one does not.
#[test]
fn the_own_work_bound_leaves_out_and_counts_the_periods_a_gap_overlapped() {
    let s = scenario(300, Overrun::CatchUp, 20_000);
    let r = run_keeping(&s, Script::new(TICK).stall(50, 10_000, 300_000), true);
    assert_eq!(misses(&r).len(), 3);
    let o = r.own_work.as_ref().expect("kept");
    assert_eq!((o.periods, o.left_out), (299, 4), "{o:?}");
    assert_eq!(o.latency.count, 295, "{o:?}");
    assert_eq!(o.workers.len(), 1);
    assert_eq!(o.workers[0].count, 295, "{o:?}");
    assert!(r.e2e_latency_ns.p99 > TS, "{:?}", r.e2e_latency_ns);
    assert!(o.latency.p99_ns < 30_000, "{o:?}");
    assert!(o.workers[0].p99_ns < 30_000, "{o:?}");
    let (bound, share) = deltaloop::bench::probe::own_work_bound(&r).expect("a bound");
    assert_eq!(bound, o.latency.p99_ns.max(o.workers[0].p99_ns));
    assert!((share - 4.0 / 299.0).abs() < 1e-12, "{share}");
    // not asked: not kept
    let r = run(&s, Script::new(TICK));
    assert!(r.own_work.is_none());
}

/// io-control, chained, on two workers of the script's time: the control worker (timed by its input, not
/// released) loses its core for 8 ms (80 periods) at its first reading in period 50, while it spins for
/// sample 50; the plant's worker runs on. The encoder's link (64 frames) fills and refuses the samples
/// after it, and the control worker then takes the 64 queued frames back to back.
///
/// Before issue 22 section 2 the control worker logged no gap here: a worker that is not released has no
/// late start, and its late end read as a late input (downstream); the refused samples were then
/// `own_full_link` and the late inputs past 16 periods `own`. Now the input it took had waited 8 ms on
/// the link after it was sent: a gap of that length, and every miss behind it is the gap's.
///
/// The two workers read the script in turn (`Script::in_turns`): exactly one of them runs between two
/// readings, so the interleaving is the code's, not the OS's, and the run is deterministic however busy
/// the machine: two runs of the same script are the same run (the same misses, causes, latencies and
/// number of readings). Before the turns, this test was ignored: on a loaded machine a thread the OS
/// switched out saw the script's time race ahead by the other's readings.
#[test]
fn a_core_taken_from_a_worker_timed_by_its_input_is_its_gap() {
    let cores = allowed_cores();
    if cores.len() < 2 {
        eprintln!("skipped: two cores are needed, this process may run on {cores:?}");
        return;
    }
    let mut s = scenario(400, Overrun::CatchUp, 0);
    s.timing.placement = format!("plant+encoder+dac@{}/control@{}", cores[0], cores[1])
        .parse()
        .unwrap();
    let capacity = s.timing.link_capacity as u64;
    let stall_ns = 8_000_000;
    assert!(stall_ns / TS > capacity + 10, "the stall fills the link");
    // the control board is node 2: its worker's first node; the plant's worker's is node 0
    let script = || {
        Script::new(TICK)
            .stall_worker(2, 50, 0, stall_ns)
            .in_turns(&[0, 2])
    };
    let r = run(&s, script());
    let again = run(&s, script());
    // os or host reads the threads' real getrusage: compared as one, a gap
    let causes = |r: &RunReport| {
        let m = r.misses_by_cause;
        (m.os + m.host, m.own, m.own_full_link, m.unexplained, m.peer)
    };
    assert_eq!(
        (r.deadline_misses, causes(&r), r.full_links),
        (again.deadline_misses, causes(&again), again.full_links),
        "two runs of one script in turns are one run\n{}\n{}",
        r.table(),
        again.table()
    );
    assert_eq!(misses(&r), misses(&again));
    assert_eq!(r.links["encoder->control"], again.links["encoder->control"]);
    let control = r
        .noise
        .iter()
        .find(|n| {
            r.workers
                .get(n.worker)
                .is_some_and(|w| w.nodes == ["control"])
        })
        .expect("the control worker's noise row");
    assert!(
        control.gaps.os + control.gaps.host >= 1,
        "the control worker logged its gap: {:?}\n{}",
        control.gaps,
        r.table()
    );
    assert!(
        control.longest_gap_ns >= stall_ns - 2 * TS,
        "as long as the stall: {}\n{}",
        control.longest_gap_ns,
        r.table()
    );
    assert!(r.full_links > 0, "the link filled\n{}", r.table());
    assert!(
        r.deadline_misses >= capacity,
        "{}\n{}",
        r.deadline_misses,
        r.table()
    );
    let m = r.misses_by_cause;
    assert_eq!((m.own, m.own_full_link), (0, 0), "{m:?}\n{}", r.table());
    // No standing queue after it (issue 22 section 2): the control worker drained the 64 frames back
    // to back, not one a period, so most frames of the run crossed the link at once (a queue kept
    // after the gap would hold every later frame for the stall's length: a hop p50 of milliseconds).
    let hop = r.links["encoder->control"];
    assert!(hop.p50 < TS / 4, "{hop:?}\n{}", r.table());
    assert!(
        r.link_counters["encoder->control"].in_flight <= 1,
        "{}",
        r.table()
    );
}
