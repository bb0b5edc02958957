//! `--process-link udp`: the links between worker processes are UDP datagrams on 127.0.0.1 (the sockets
//! bound by the parent and inherited). A real-time run accounts for every period (what the network lost
//! is lost by design, counted from the sequence numbers), tracks the move, and leaves no process behind;
//! lockstep and `--wait spin` are refused by name, and so is a process link that does not exist. No
//! timing is asserted.

mod common;

use deltaloop::runtime::account::ledger::Ledger;
use deltaloop::runtime::time::wait::WaitMode;
use deltaloop::runtime::{Isolation, Mode, Policy};
use deltaloop_channels::ProcessLinkKind;

#[test]
fn a_realtime_udp_run_accounts_for_every_period_and_tracks_the_move() {
    let _serial = common::serial();
    // 3 s of loop time at Ts = 1 ms (a debug build on a busy machine keeps few 50 us deadlines), the
    // hybrid wait's margin given (the measured one, milliseconds on a loaded VM, would make it a spin)
    let cycles = 3_000;
    let mut s = common::scenario(Mode::Realtime, Policy::Chained, "io-control", cycles);
    s.timing.ts_s = 1e-3;
    s.timing.isolation = Isolation::Process;
    s.timing.process_link = ProcessLinkKind::Udp;
    s.timing.wait = WaitMode::Hybrid;
    s.timing.wait_margin_us = Some(200.0);
    let mut lockstep = s.clone();
    lockstep.timing.mode = Mode::Lockstep;
    lockstep.timing.isolation = Isolation::Thread;
    lockstep.timing.process_link = ProcessLinkKind::Memfd;
    let reference = common::run(&lockstep, false);
    let r = common::procs::run(&s);
    assert_eq!(r.cycles, cycles);
    assert_eq!(r.process_link.as_deref(), Some("udp"));
    let l = Ledger::of(&r);
    assert!(l.broken.is_empty(), "{}", l.table());
    // io-control: plant, encoder and D/A in one worker, control in the other; the two links to and
    // from the control board are datagrams, the two others stay inside the I/O worker
    for (name, udp) in [
        ("plant->encoder", false),
        ("encoder->control", true),
        ("control->dac", true),
        ("dac->plant", false),
    ] {
        let c = &r.link_counters[name];
        assert_eq!(c.udp.is_some(), udp, "{name}");
        if let Some(u) = c.udp {
            assert_eq!(u.foreign, 0, "{name}: another run's datagrams");
            assert_eq!(u.malformed, 0, "{name}");
            assert_eq!(
                u.duplicates, 0,
                "{name}: the veth and loopback never duplicate"
            );
            // every frame sent is delivered, lost (counted from the sequence numbers), or in flight
            assert_eq!(
                c.sent,
                u.delivered + u.lost(c.sent),
                "{name}: delivered {} (received {} + in flight {})",
                u.delivered,
                c.received,
                c.in_flight
            );
            assert_eq!(u.delivered, c.received + c.in_flight, "{name}");
            assert!(c.sent > 0, "{name}");
        }
    }
    // the period accounted for: every board stepped every period it could, with its input or missed
    for b in &l.boards {
        assert_eq!(b.with_input + b.missed, b.steps, "{}", b.node);
    }
    // the move tracked, when the run kept its deadlines (a busy machine can take the cores for
    // milliseconds, and then no loop tracks: that is timing, not the link's behaviour): the tracking
    // error within twice the lockstep run's and 100 counts, no plant fault
    if r.miss_ratio < 0.1 && r.watchdog_trips == Some(0) {
        assert!(r.plant_fault.is_none(), "{:?}", r.plant_fault);
        for j in 0..3 {
            let (got, want) = (
                r.tracking().unwrap().max_abs_error_counts[j],
                reference.tracking().unwrap().max_abs_error_counts[j],
            );
            assert!(
                got.is_finite() && got <= 2.0 * want + 100.0,
                "joint {j}: {got} counts against lockstep's {want}"
            );
        }
    } else {
        eprintln!(
            "the tracking bound not checked: miss ratio {:.3}, {} watchdog trips (the machine is busy)",
            r.miss_ratio, r.watchdog_trips.unwrap()
        );
    }
    assert!(
        reference.tracking().unwrap().max_abs_error_counts[0] > 0.0,
        "the move happened"
    );
    for w in &r.workers {
        assert_ne!(w.pid, std::process::id());
    }
}

fn refused(args: &[&str]) -> String {
    let mut all = vec![
        "run",
        "--isolation",
        "process",
        "--placement",
        "io-control",
        "--cycles",
        "200",
    ];
    all.extend_from_slice(args);
    let (ok, _, err) = common::deltaloop(&all);
    assert!(!ok, "{args:?} ran");
    err
}

#[test]
fn lockstep_over_udp_is_refused_by_name() {
    let err = refused(&["--process-link", "udp", "--mode", "lockstep"]);
    assert!(
        err.contains("--process-link udp is real time only") && err.contains("lockstep"),
        "{err}"
    );
}

#[test]
fn a_spinning_wait_over_udp_is_refused_by_name() {
    let err = refused(&[
        "--process-link",
        "udp",
        "--mode",
        "realtime",
        "--wait",
        "spin",
    ]);
    assert!(
        err.contains("--wait spin") && err.contains("hybrid"),
        "{err}"
    );
}

#[test]
fn a_bad_process_link_is_named() {
    let err = refused(&["--process-link", "tcp"]);
    assert!(
        err.contains("\"tcp\"") && err.contains("memfd, iceoryx2, udp"),
        "{err}"
    );
}

#[test]
fn a_network_plan_is_refused_where_it_cannot_work() {
    use deltaloop::runtime::process::parent::udp_refusal;
    use deltaloop::runtime::process::{NetHost, NetPlan};
    let mut s = common::scenario(Mode::Realtime, Policy::Chained, "io-control", 100);
    s.timing.isolation = Isolation::Process;
    s.timing.process_link = ProcessLinkKind::Udp;
    s.timing.wait = WaitMode::Hybrid;
    s.timing.wait_margin_us = Some(200.0);
    let spec = s.build(false, None).unwrap().spec;
    let host = NetHost {
        netns: "deltaloop-1-0-a".into(),
        addr: std::net::Ipv4Addr::new(198, 51, 100, 1),
    };
    assert_eq!(udp_refusal(&spec, &NetPlan::default()), None);
    let both = NetPlan {
        hosts: vec![Some(host.clone()), Some(host.clone())],
        delay: None,
    };
    assert_eq!(udp_refusal(&spec, &both), None);
    let half = NetPlan {
        hosts: vec![Some(host.clone()), None],
        delay: None,
    };
    let why = udp_refusal(&spec, &half).expect("refused");
    assert!(why.contains("1 of the 2 worker processes"), "{why}");
    // a network plan is for udp links only
    let mut memfd = spec.clone();
    memfd.process_link = ProcessLinkKind::Memfd;
    let why = udp_refusal(&memfd, &both).expect("refused");
    assert!(why.contains("--process-link udp, not memfd"), "{why}");
}
