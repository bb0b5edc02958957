//! Every sample accounted for (`deltaloop::runtime::account::ledger`): the identities hold on lockstep runs under
//! every placement and both policies, on real-time runs (catch-up and skip, where samples are refused,
//! missed and skipped for real), and they fail when a count is off by one.

mod common;

use deltaloop::runtime::account::ledger::Ledger;
use deltaloop::runtime::{Mode, Overrun, Policy, RunReport};

fn run(mode: Mode, policy: Policy, placement: &str, overrun: Overrun, cycles: u64) -> RunReport {
    let mut s = common::scenario(mode, policy, placement, cycles);
    s.timing.overrun = overrun;
    // small links, so that a stall in real time refuses frames and the chained boards jump samples
    s.timing.link_capacity = 4;
    common::run(&s, false)
}

#[test]
fn lockstep_runs_account_for_every_sample() {
    for policy in [Policy::Chained, Policy::Pipelined] {
        for placement in ["sequential", "io-control", "split"] {
            let r = run(Mode::Lockstep, policy, placement, Overrun::CatchUp, 3_000);
            let l = Ledger::of(&r);
            assert!(l.broken.is_empty(), "{policy} {placement}:\n{}", l.table());
            // lockstep loses nothing: every board took every sample after its fill
            for b in &l.boards {
                assert_eq!(b.with_input + b.fill, 3_000, "{}", l.table());
                assert_eq!(b.steps + b.fill, 3_000, "{}", l.table());
                assert_eq!((b.missed, b.stale, b.jumped), (0, 0, 0), "{}", l.table());
            }
            assert_eq!(l.latch.on_time + l.latch.pending, l.latch.received);
        }
    }
}

/// Real time at a period this machine misses now and then, with links of 4 frames: whatever the machine
/// does to the run, the counts add up.
#[test]
fn realtime_runs_account_for_every_sample() {
    for (policy, placement, overrun) in [
        (Policy::Chained, "io-control", Overrun::CatchUp),
        (Policy::Chained, "io-control", Overrun::Skip),
        (Policy::Pipelined, "split", Overrun::CatchUp),
        (Policy::Pipelined, "io-control", Overrun::Skip),
    ] {
        let r = run(Mode::Realtime, policy, placement, overrun, 20_000);
        let l = Ledger::of(&r);
        assert!(
            l.broken.is_empty(),
            "{policy} {placement} {overrun}:\n{}",
            l.table()
        );
    }
}

/// The identities can fail: one period more without input, one frame less received, one latch more.
#[test]
fn an_off_by_one_count_is_not_accounted_for() {
    let r = run(
        Mode::Lockstep,
        Policy::Pipelined,
        "split",
        Overrun::CatchUp,
        1_000,
    );
    assert!(Ledger::of(&r).broken.is_empty());
    let mut bad = r.clone();
    *bad.missed_inputs.get_mut("control").unwrap() += 1;
    let broken = Ledger::of(&bad).broken;
    assert_eq!(broken.len(), 1, "{broken:?}");
    assert!(broken[0].starts_with("control: "), "{broken:?}");
    let mut bad = r.clone();
    bad.link_counters
        .get_mut("encoder->control")
        .unwrap()
        .received -= 1;
    let broken = Ledger::of(&bad).broken;
    assert!(
        broken
            .iter()
            .any(|b| b.starts_with("link encoder->control")),
        "{broken:?}"
    );
    let mut bad = r;
    bad.latch_counters.on_time += 1;
    let broken = Ledger::of(&bad).broken;
    assert!(
        broken.iter().any(|b| b.starts_with("plant: ")),
        "{broken:?}"
    );
}
