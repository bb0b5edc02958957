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
        // every identity holds, the boards' too (the notice the receiver sent on counts as no output)
        let l = Ledger::of(&r);
        assert!(l.broken.is_empty(), "{link}:\n{}", l.table());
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

/// Lockstep under `faults`, with the ledger's accounts.
fn faulty(policy: Policy, placement: &str, faults: &[&str], cycles: u64) -> (RunReport, Ledger) {
    let mut s = common::scenario(Mode::Lockstep, policy, placement, cycles);
    s.faults.inject = faults.iter().map(|f| f.parse().unwrap()).collect();
    let r = common::run(&s, false);
    let l = Ledger::of(&r);
    (r, l)
}

/// Every fault kind, on every node it applies to, under both policies and three placements, keeps every
/// identity exact: the notices a board sends for a sample it had nothing for, the copies of a duplicate,
/// the frames a drop loses, the periods a panic's abort cuts off are each counted where they happen, not
/// taken as received or sent samples.
#[test]
fn every_fault_kind_keeps_every_identity() {
    let faults = [
        "drop:plant@500",
        "drop:encoder@500",
        "drop:control@500",
        "drop:dac@500",
        "duplicate:plant@500",
        "duplicate:encoder@500",
        "duplicate:control@500",
        "duplicate:dac@500",
        "nan:encoder@500",
        "nan:control@500",
        "stall:control@500:1ms",
        "freeze:encoder@400",
        "bitflip:encoder@500:12",
        "bitflip:encoder@500:3",
        "panic:plant@500",
        "panic:encoder@500",
        "panic:control@500",
        "panic:dac@500",
    ];
    for policy in [Policy::Chained, Policy::Pipelined] {
        for placement in ["sequential", "io-control", "split"] {
            for f in faults {
                let (_, l) = faulty(policy, placement, &[f], 1_000);
                assert!(
                    l.broken.is_empty(),
                    "{policy} {placement} {f}:\n{}",
                    l.table()
                );
            }
        }
        // several at once, a drop and a duplicate on the same link among them
        let (r, l) = faulty(
            policy,
            "io-control",
            &[
                "drop:encoder@300",
                "duplicate:encoder@310",
                "duplicate:plant@320",
                "drop:dac@330",
                "nan:control@340",
                "duplicate:dac@350",
            ],
            1_000,
        );
        assert!(l.broken.is_empty(), "{policy}:\n{}", l.table());
        let c = &r.link_counters["encoder->control"];
        assert_eq!((c.lost_by_design, c.copies), (1, 1), "{c:?}");
    }
}

/// The notices and copies are counted on each side on their own, so the identities still catch a frame
/// off by one: one notice or copy too few set aside, one too few offered, one frame of a drop not declared.
#[test]
fn under_faults_a_frame_off_by_one_still_breaks_an_identity() {
    let (r, l) = faulty(
        Policy::Pipelined,
        "io-control",
        &["drop:encoder@500"],
        1_000,
    );
    assert!(l.broken.is_empty(), "{}", l.table());
    // the control board had nothing for sample 499 and sent a notice down to the D/A board
    let notices = r.link_counters["control->dac"].notices;
    assert_eq!(notices, 1, "{}", l.table());
    let mut bad = r.clone();
    bad.link_counters.get_mut("control->dac").unwrap().notices -= 1;
    let broken = Ledger::of(&bad).broken;
    assert!(broken.iter().any(|b| b.starts_with("dac: ")), "{broken:?}");
    let mut bad = r.clone();
    bad.link_counters
        .get_mut("control->dac")
        .unwrap()
        .extras_offered -= 1;
    let broken = Ledger::of(&bad).broken;
    assert!(
        broken.iter().any(|b| b.starts_with("control: ")),
        "{broken:?}"
    );
    let mut bad = r;
    bad.link_counters
        .get_mut("encoder->control")
        .unwrap()
        .lost_by_design -= 1;
    let broken = Ledger::of(&bad).broken;
    assert!(
        broken
            .iter()
            .any(|b| b.starts_with("link encoder->control: ")),
        "{broken:?}"
    );

    let (r, l) = faulty(Policy::Chained, "split", &["duplicate:control@500"], 1_000);
    assert!(l.broken.is_empty(), "{}", l.table());
    let c = &r.link_counters["control->dac"];
    assert_eq!(
        (c.copies, c.duplicated, c.extras_offered),
        (1, 1, 1),
        "{c:?}"
    );
    let mut bad = r.clone();
    bad.link_counters.get_mut("control->dac").unwrap().copies -= 1;
    let broken = Ledger::of(&bad).broken;
    // the copy is then a frame duplicated in transit, and one input too many for the D/A board
    assert!(
        broken.iter().any(|b| b.starts_with("link control->dac: ")),
        "{broken:?}"
    );
    assert!(broken.iter().any(|b| b.starts_with("dac: ")), "{broken:?}");
    let mut bad = r;
    bad.link_counters
        .get_mut("control->dac")
        .unwrap()
        .extras_offered -= 1;
    let broken = Ledger::of(&bad).broken;
    assert!(
        broken.iter().any(|b| b.starts_with("control: ")),
        "{broken:?}"
    );
}

/// Real time, with drops and duplicates on every link: the counts add up whatever the machine does.
#[test]
fn realtime_runs_under_drops_and_duplicates_account_for_every_sample() {
    for policy in [Policy::Chained, Policy::Pipelined] {
        let mut s = common::scenario(Mode::Realtime, policy, "io-control", 5_000);
        s.timing.link_capacity = 4;
        s.faults.inject = [
            "drop:plant@1000",
            "duplicate:encoder@1500",
            "drop:control@2000",
            "duplicate:dac@2500",
            "duplicate:plant@3000",
            "drop:dac@3500",
        ]
        .iter()
        .map(|f| f.parse().unwrap())
        .collect();
        let r = common::run(&s, false);
        let l = Ledger::of(&r);
        assert!(l.broken.is_empty(), "{policy}:\n{}", l.table());
    }
}
