//! `run --monitor` in a real terminal: tmux runs it in a pseudo-terminal, the test reads the screen
//! (capture-pane) while the loop runs, then sends Ctrl-C (send-keys) and checks that the run ended as
//! without the view: exit 130, its outputs written, the terminal given back. Skipped, saying so, where
//! tmux is not installed. The screen is polled with generous bounds; nothing timed is asserted.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

/// `tmux -L SOCKET ARGS...`: its stdout, none when it failed.
fn tmux(socket: &str, args: &[&str]) -> Option<String> {
    let o = Command::new("tmux")
        .args(["-L", socket, "-f", "/dev/null"])
        .args(args)
        .output()
        .ok()?;
    o.status
        .success()
        .then(|| String::from_utf8_lossy(&o.stdout).into_owned())
}

/// Polls `what` every 200 ms for up to `bound`, returning its first `Some`.
fn poll<T>(bound: Duration, mut what: impl FnMut() -> Option<T>) -> Option<T> {
    let t0 = Instant::now();
    while t0.elapsed() < bound {
        if let Some(v) = what() {
            return Some(v);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    None
}

#[test]
fn the_monitor_draws_in_a_terminal_and_ctrl_c_ends_the_run_as_without_it() {
    if Command::new("tmux").arg("-V").output().is_err() {
        eprintln!("skipped: tmux is not installed (apt-get install tmux); .ci/run installs it");
        return;
    }
    let _g = common::serial();
    let pid = std::process::id();
    let socket = format!("deltaloop-monitor-{pid}");
    let d = std::env::temp_dir().join(format!("deltaloop-monitor-{pid}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let (rc, hlog) = (d.join("rc"), d.join("run.hlog"));
    // the shell's trap runs `true` on Ctrl-C (its children keep the default), so it goes on to write
    // deltaloop's exit status, then keeps the pane open for the last capture
    let cmd = format!(
        "trap true INT; '{}' run --mode lockstep --cycles 100000000 --monitor --hlog '{}'; echo $? > '{}'; sleep 120",
        env!("CARGO_BIN_EXE_deltaloop"),
        hlog.display(),
        rc.display()
    );
    tmux(
        &socket,
        &[
            "new-session",
            "-d",
            "-s",
            "mon",
            "-x",
            "120",
            "-y",
            "40",
            &cmd,
        ],
    )
    .expect("tmux starts a session");
    let wanted = [
        "period ",
        "joint 1",
        "joint 3",
        "following error / limit",
        "p99 ns",
        "plant",
        "misses ",
        "by cause (live estimate",
        "gaps so far",
        "max |error| of the joints",
    ];
    // a capture can catch a frame half drawn (a loaded machine writes it in pieces): poll until one whole
    // frame is on the screen, a second redraw with step times of the last second
    let screen = poll(Duration::from_secs(120), || {
        let s = tmux(&socket, &["capture-pane", "-p", "-t", "mon"])?;
        (s.contains("deltaloop monitor")
            && s.lines()
                .any(|l| l.contains("control") && !l.contains(" - "))
            && wanted.iter().all(|w| s.contains(w)))
        .then_some(s)
    });
    let Some(screen) = screen else {
        let last = tmux(&socket, &["capture-pane", "-p", "-t", "mon"]);
        let _ = tmux(&socket, &["kill-server"]);
        panic!("the view never showed all of {wanted:?}; the screen:\n{last:?}");
    };
    for want in wanted {
        assert!(screen.contains(want), "{want}:\n{screen}");
    }
    tmux(&socket, &["send-keys", "-t", "mon", "C-c"]).expect("send-keys");
    let code = poll(Duration::from_secs(120), || {
        std::fs::read_to_string(&rc)
            .ok()
            .filter(|s| s.ends_with('\n'))
    });
    let after = tmux(&socket, &["capture-pane", "-p", "-t", "mon"]).unwrap_or_default();
    let _ = tmux(&socket, &["kill-server"]);
    assert_eq!(
        code.as_deref(),
        Some("130\n"),
        "the exit status; the screen:\n{after}"
    );
    // the outputs written, the terminal given back: the report's table is on the normal screen
    assert!(std::fs::read_to_string(&hlog).unwrap().contains("Tag=e2e,"));
    assert!(after.contains("was interrupted after"), "{after}");
    assert!(
        !after.contains("deltaloop monitor"),
        "the alternate screen left: {after}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// `bench min-ts --monitor` in a real terminal: the benchmark's view shows the configuration running,
/// the run, the progress and the latest line; Ctrl-C gives the terminal back and exits 130.
#[test]
fn the_bench_monitor_draws_in_a_terminal_and_ctrl_c_gives_it_back() {
    if Command::new("tmux").arg("-V").output().is_err() {
        eprintln!("skipped: tmux is not installed (apt-get install tmux); .ci/run installs it");
        return;
    }
    let _g = common::serial();
    let pid = std::process::id();
    let socket = format!("deltaloop-bench-monitor-{pid}");
    let d = std::env::temp_dir().join(format!("deltaloop-bench-monitor-{pid}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let rc = d.join("rc");
    // the small benchmark of the CLI tests (without --json), with rounds enough to outlast the test
    let args: Vec<&str> = common::SMALL_MIN_TS
        .iter()
        .copied()
        .filter(|a| *a != "--json")
        .collect();
    let cmd = format!(
        "trap true INT; '{}' {} --rounds 100 --monitor; echo $? > '{}'; sleep 120",
        env!("CARGO_BIN_EXE_deltaloop"),
        args.join(" "),
        rc.display()
    );
    tmux(
        &socket,
        &[
            "new-session",
            "-d",
            "-s",
            "mon",
            "-x",
            "130",
            "-y",
            "30",
            &cmd,
        ],
    )
    .expect("tmux starts a session");
    let wanted = [
        "deltaloop bench monitor",
        "bench min-ts: ",
        "configuration ",
        " this run ",
        "by cause (live estimate)",
        "step time, last second",
        "searches [",
        "rounds   [",
        " latest ",
    ];
    let screen = poll(Duration::from_secs(120), || {
        let s = tmux(&socket, &["capture-pane", "-p", "-t", "mon"])?;
        wanted.iter().all(|w| s.contains(w)).then_some(s)
    });
    let Some(screen) = screen else {
        let last = tmux(&socket, &["capture-pane", "-p", "-t", "mon"]);
        let _ = tmux(&socket, &["kill-server"]);
        panic!("the view never showed all of {wanted:?}; the screen:\n{last:?}");
    };
    assert!(screen.contains("Ctrl-C ends the benchmark"), "{screen}");
    tmux(&socket, &["send-keys", "-t", "mon", "C-c"]).expect("send-keys");
    let code = poll(Duration::from_secs(120), || {
        std::fs::read_to_string(&rc)
            .ok()
            .filter(|s| s.ends_with('\n'))
    });
    let after = tmux(&socket, &["capture-pane", "-p", "-t", "mon"]).unwrap_or_default();
    let _ = tmux(&socket, &["kill-server"]);
    assert_eq!(
        code.as_deref(),
        Some("130\n"),
        "the exit status; the screen:\n{after}"
    );
    assert!(after.contains("interrupted (Ctrl-C)"), "{after}");
    assert!(
        !after.contains("deltaloop bench monitor"),
        "the alternate screen left: {after}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}
