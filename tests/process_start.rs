//! A process run whose workers cannot start fails at once, with the worker's error, and leaves nothing
//! behind: no process, no fd, no mapping, nothing in /dev/shm. (One test in its own binary: it counts this
//! process's fds and mappings, which other tests running beside it would move.)

mod common;

use std::path::Path;
use std::sync::atomic::AtomicBool;

use deltaloop::runtime::process::{run_processes_with, ProcessError};
use deltaloop::runtime::{Isolation, Mode, Policy};
use deltaloop::scenario::Scenario;

use common::procs::shm;

fn fds() -> usize {
    std::fs::read_dir("/proc/self/fd").unwrap().count()
}

fn memfd_maps() -> usize {
    std::fs::read_to_string("/proc/self/maps")
        .unwrap()
        .lines()
        .filter(|l| l.contains("memfd:"))
        .count()
}

fn children() -> usize {
    let me = std::process::id().to_string();
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read_to_string(e.path().join("stat")).ok())
        .filter(|s| {
            s.rsplit_once(')')
                .map(|(_, r)| r.split_whitespace().nth(1) == Some(me.as_str()))
                .unwrap_or(false)
        })
        .count()
}

#[test]
fn workers_that_cannot_start_fail_the_run_at_once_and_leave_nothing() {
    let mut s = Scenario::default();
    s.timing.mode = Mode::Lockstep;
    s.timing.policy = Policy::Chained;
    s.timing.placement = "io-control".parse().unwrap();
    s.timing.cycles = 1000;
    s.timing.isolation = Isolation::Process;
    let built = s.build(false, None).unwrap();
    let before = (fds(), memfd_maps(), shm(), children());
    // an executable that is no deltaloop: it exits at once, before it is ready
    for exe in ["/bin/false", "/bin/true"] {
        let e = run_processes_with(
            Path::new(exe),
            &s,
            &built.spec,
            |_| {},
            &AtomicBool::new(false),
        )
        .expect_err("no run without workers");
        let text = e.to_string();
        assert!(
            matches!(e, ProcessError::StartFailed { .. } | ProcessError::Frame(_)),
            "{exe}: {text}"
        );
        assert_eq!(
            (fds(), memfd_maps(), shm(), children()),
            before,
            "{exe}: {text}"
        );
    }
    // an executable that cannot be started at all
    let e = run_processes_with(
        Path::new("/nonexistent/deltaloop"),
        &s,
        &built.spec,
        |_| {},
        &AtomicBool::new(false),
    )
    .expect_err("no run without workers");
    assert!(matches!(e, ProcessError::Spawn { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("worker process 0 (plant+encoder+dac)"),
        "{e}"
    );
    assert_eq!((fds(), memfd_maps(), shm(), children()), before);
    // and a real one still runs after
    let r = run_processes_with(
        Path::new(env!("CARGO_BIN_EXE_deltaloop")),
        &s,
        &built.spec,
        |_| {},
        &AtomicBool::new(false),
    )
    .expect("the run");
    assert_eq!(r.cycles, 1000);
    assert_eq!((fds(), memfd_maps(), shm(), children()), before);
}
