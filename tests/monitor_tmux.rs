//! `run --monitor` in a real terminal: tmux runs it in a pseudo-terminal, the test reads the screen
//! (capture-pane) while the loop runs, then sends Ctrl-C (send-keys) and checks that the run ended as
//! without the view: exit 130, its outputs written, the terminal given back. Skipped, saying so, where
//! tmux is not installed. The screen is polled with generous bounds; nothing timed is asserted.

mod common;

use std::path::{Path, PathBuf};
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

/// One deltaloop command in a tmux pane of its own server, with a folder for its outputs; the server is
/// killed and the folder removed when it is dropped.
struct Pane {
    socket: String,
    dir: PathBuf,
}

impl Pane {
    /// Starts `deltaloop ARGS` (the binary cargo built) in a `cols` x `rows` pane, or `None` where tmux is
    /// not installed (said on stderr). The shell's trap runs `true` on Ctrl-C (its children keep the
    /// default), so it goes on to write deltaloop's exit status to `rc`, then keeps the pane open for the
    /// last capture. `args` may name files in [`Pane::dir`] (given to it as `dir`).
    fn start(
        name: &str,
        (cols, rows): (u16, u16),
        args: impl FnOnce(&Path) -> String,
    ) -> Option<Pane> {
        if Command::new("tmux").arg("-V").output().is_err() {
            eprintln!("skipped: tmux is not installed (apt-get install tmux); .ci/run installs it");
            return None;
        }
        let pid = std::process::id();
        let pane = Pane {
            socket: format!("deltaloop-{name}-{pid}"),
            dir: std::env::temp_dir().join(format!("deltaloop-{name}-{pid}")),
        };
        let _ = std::fs::remove_dir_all(&pane.dir);
        std::fs::create_dir_all(&pane.dir).unwrap();
        let cmd = format!(
            "trap true INT; '{}' {}; echo $? > '{}'; sleep 120",
            env!("CARGO_BIN_EXE_deltaloop"),
            args(&pane.dir),
            pane.rc().display()
        );
        let (x, y) = (cols.to_string(), rows.to_string());
        tmux(
            &pane.socket,
            &["new-session", "-d", "-s", "mon", "-x", &x, "-y", &y, &cmd],
        )
        .expect("tmux starts a session");
        Some(pane)
    }

    /// Where the shell writes deltaloop's exit status.
    fn rc(&self) -> PathBuf {
        self.dir.join("rc")
    }

    /// The screen now, if tmux answers.
    fn screen(&self) -> Option<String> {
        tmux(&self.socket, &["capture-pane", "-p", "-t", "mon"])
    }

    /// The first screen on which `done` holds, polled for up to two minutes; panics with the last screen
    /// (naming `wanted`) if none did.
    fn wait_for(&self, wanted: &[&str], done: impl Fn(&str) -> bool) -> String {
        poll(Duration::from_secs(120), || {
            self.screen().filter(|s| done(s))
        })
        .unwrap_or_else(|| {
            panic!(
                "the view never showed all of {wanted:?}; the screen:\n{:?}",
                self.screen()
            )
        })
    }

    /// Sends Ctrl-C, waits for the exit status, and returns it with the screen after.
    fn interrupt(&self) -> (Option<String>, String) {
        tmux(&self.socket, &["send-keys", "-t", "mon", "C-c"]).expect("send-keys");
        let code = poll(Duration::from_secs(120), || {
            std::fs::read_to_string(self.rc())
                .ok()
                .filter(|s| s.ends_with('\n'))
        });
        (code, self.screen().unwrap_or_default())
    }
}

impl Drop for Pane {
    fn drop(&mut self) {
        let _ = tmux(&self.socket, &["kill-server"]);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[test]
fn the_monitor_draws_in_a_terminal_and_ctrl_c_ends_the_run_as_without_it() {
    let _g = common::serial();
    let Some(pane) = Pane::start("monitor", (120, 40), |d| {
        format!(
            "run --mode lockstep --cycles 100000000 --monitor --hlog '{}'",
            d.join("run.hlog").display()
        )
    }) else {
        return;
    };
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
    let screen = pane.wait_for(&wanted, |s| {
        s.contains("deltaloop monitor")
            && s.lines()
                .any(|l| l.contains("control") && !l.contains(" - "))
            && wanted.iter().all(|w| s.contains(w))
    });
    for want in wanted {
        assert!(screen.contains(want), "{want}:\n{screen}");
    }
    let (code, after) = pane.interrupt();
    assert_eq!(
        code.as_deref(),
        Some("130\n"),
        "the exit status; the screen:\n{after}"
    );
    // the outputs written, the terminal given back: the report's table is on the normal screen
    let hlog = std::fs::read_to_string(pane.dir.join("run.hlog")).unwrap();
    assert!(hlog.contains("Tag=e2e,"));
    assert!(after.contains("was interrupted after"), "{after}");
    assert!(
        !after.contains("deltaloop monitor"),
        "the alternate screen left: {after}"
    );
}

/// `run --monitor --isolation process`: the control board steps in a process of its own and stores into
/// the parent's snapshot through a shared mapping, so the view's control row gets its step times (a row
/// of " - " would be a snapshot nobody stored into) and its period counts on; Ctrl-C ends it as a
/// threaded run.
#[test]
fn the_monitor_draws_a_process_run_from_its_workers() {
    let _g = common::serial();
    let Some(pane) = Pane::start("monitor-process", (120, 40), |_| {
        "run --mode lockstep --isolation process --placement io-control --cycles 100000000 --monitor"
            .to_string()
    }) else {
        return;
    };
    let screen = pane.wait_for(&["deltaloop monitor", "control", "plant"], |s| {
        s.contains("deltaloop monitor")
            && ["control", "plant"]
                .iter()
                .all(|n| s.lines().any(|l| l.contains(n) && !l.contains(" - ")))
    });
    for n in ["control", "plant"] {
        assert!(
            screen.lines().any(|l| l.contains(n) && !l.contains(" - ")),
            "{n}'s step times from its worker process:\n{screen}"
        );
    }
    let (code, after) = pane.interrupt();
    assert_eq!(
        code.as_deref(),
        Some("130\n"),
        "the exit status; the screen:\n{after}"
    );
    assert!(after.contains("was interrupted after"), "{after}");
}

/// `bench min-ts --monitor` in a real terminal: the benchmark's view shows the configuration running,
/// the run, the progress and the latest line; Ctrl-C gives the terminal back and exits 130.
#[test]
fn the_bench_monitor_draws_in_a_terminal_and_ctrl_c_gives_it_back() {
    let _g = common::serial();
    // the small benchmark of the CLI tests (without --json), with rounds enough to outlast the test
    let args: Vec<&str> = common::SMALL_MIN_TS
        .iter()
        .copied()
        .filter(|a| *a != "--json")
        .collect();
    let Some(pane) = Pane::start("bench-monitor", (130, 30), |_| {
        format!("{} --rounds 100 --monitor", args.join(" "))
    }) else {
        return;
    };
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
    let screen = pane.wait_for(&wanted, |s| wanted.iter().all(|w| s.contains(w)));
    assert!(screen.contains("Ctrl-C ends the benchmark"), "{screen}");
    let (code, after) = pane.interrupt();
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
}
