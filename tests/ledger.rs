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

/// A frame lost on purpose (an injected drop on each link in turn, the in-process stand-in for a wire that
/// loses frames) is neither received nor in flight: the drain after the run finds only what is really left
/// in the link (a count of `sent - received` would have called the lost frame in flight, and the identity
/// could never fail). Counted as lost by design, the link's identity holds; not counted, it fails on the
/// one frame, naming the link.
#[test]
fn a_frame_lost_on_purpose_is_not_in_flight_and_breaks_the_identity_unless_lost_by_design() {
    for (node, link) in [
        ("plant", "plant->encoder"),
        ("encoder", "encoder->control"),
        ("control", "control->dac"),
        ("dac", "dac->plant"),
    ] {
        let mut s = common::scenario(Mode::Lockstep, Policy::Pipelined, "io-control", 1_000);
        s.faults.inject = vec![format!("drop:{node}@500").parse().unwrap()];
        let r = common::run(&s, false);
        let c = &r.link_counters[link];
        assert_eq!(c.lost_by_design, 1, "{link}: {c:?}");
        // lockstep pipelined: one frame is left in each link at the end, the lost one is not among them
        assert_eq!(c.in_flight, 1, "{link}: {c:?}");
        assert_eq!(c.sent - c.received, 2, "{link}: {c:?}");
        let link_broken = |r: &RunReport| -> Vec<String> {
            Ledger::of(r)
                .broken
                .into_iter()
                .filter(|b| b.starts_with("link "))
                .collect()
        };
        assert!(link_broken(&r).is_empty(), "{link}: {:?}", link_broken(&r));
        let mut undeclared = r.clone();
        undeclared
            .link_counters
            .get_mut(link)
            .unwrap()
            .lost_by_design = 0;
        let broken = link_broken(&undeclared);
        assert!(
            broken.iter().any(|b| b.starts_with(&format!(
                "link {link}: {} sent but {} received + 1 in flight + 0 lost by design",
                c.sent, c.received
            ))),
            "{link}: {broken:?}"
        );
    }
}
