//! Helpers shared by the integration tests. Each test crate uses some of them, so the rest would be dead
//! code there.
#![allow(dead_code)]

pub mod listener;
pub mod procs;

use std::process::{Command, Output};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use deltaloop::runtime::account::trace::TraceRow;
use deltaloop::runtime::{run_loop, Mode, Policy, RunReport};
use deltaloop::scenario::Scenario;

static SERIAL: Mutex<()> = Mutex::new(());

/// Real-time tests spin on both cores: within one test binary they run one at a time, each holding this.
pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The built-in scenario (the main job) with the loop's mode, policy, placement and periods set.
pub fn scenario(mode: Mode, policy: Policy, placement: &str, cycles: u64) -> Scenario {
    let mut s = Scenario::default();
    s.timing.mode = mode;
    s.timing.policy = policy;
    s.timing.placement = placement.parse().unwrap();
    s.timing.cycles = cycles;
    s
}

/// Builds `s` (recording its trace if `trace`) and runs it to its end.
pub fn run(s: &Scenario, trace: bool) -> RunReport {
    let built = s.build(trace, None).expect("scenario builds");
    run_loop(&built.spec, built.nodes, |_| {}, &AtomicBool::new(false)).expect("run")
}

/// The bits of every row of a trace ([`TraceRow::to_bits`]), to compare runs bit for bit.
pub fn bits(rows: &[TraceRow]) -> Vec<[u64; 11]> {
    rows.iter().map(TraceRow::to_bits).collect()
}

/// Runs `cmd` to completion and asserts that it succeeded, showing its stderr otherwise.
pub fn output_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("running the command");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs the `deltaloop` binary with `args`: whether it succeeded, its stdout and its stderr.
pub fn deltaloop(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(args)
        .output()
        .expect("running deltaloop");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The smallest `bench min-ts --json` run that still searches, runs its rounds and latches: one
/// configuration (io-control, chained, rtrb), short probes, a lenient miss ratio (so a busy machine still
/// finds an answer), a fixed seed. Tests add their own flags after it.
pub const SMALL_MIN_TS: &[&str] = &[
    "bench",
    "min-ts",
    "--quick",
    "--json",
    "--cycles",
    "2000",
    "--coarse-cycles",
    "500",
    "--noise-s",
    "0.05",
    "--placements",
    "io-control",
    "--policies",
    "chained",
    "--links",
    "rtrb",
    "--start-ts",
    "50e-6",
    "--max-ts",
    "200e-6",
    "--miss-ratio",
    "0.9",
    "--seed",
    "11",
];

/// Runs the `deltaloop` binary with `args` and gives its JSON report on stdout (it must succeed).
pub fn run_json(args: &[&str]) -> serde_json::Value {
    let (ok, out, err) = deltaloop(args);
    assert!(ok, "deltaloop {args:?} failed: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("not JSON ({e}): {out}\n{err}"))
}

/// `deltaloop-NAME-PID` in the temp folder, absent (removed if an earlier run left it): an `--out` folder
/// for the command under test to create.
pub fn fresh_out_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("deltaloop-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Runs the `deltaloop` binary with `args`, sends it SIGINT (Ctrl-C) `after` its start, and waits for it
/// to end: its status, stdout and stderr.
pub fn interrupted(args: &[&str], after: std::time::Duration) -> Output {
    let child = Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("running deltaloop");
    std::thread::sleep(after);
    // SAFETY: kill with the pid of our own child, not yet waited for, and a valid signal number.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    assert_eq!(rc, 0);
    child.wait_with_output().expect("waiting for deltaloop")
}

/// `deltaloop plant --input INPUT --out OUT [extra]`, with backtraces off, to completion.
pub fn plant_cli(input: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(["plant", "--input"])
        .arg(input)
        .arg("--out")
        .arg(out)
        .args(extra)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("running deltaloop plant")
}

/// The strings of a JSON array (a report's list of names or messages); panics, showing the value, where it
/// is not an array of strings.
pub fn strings(v: &serde_json::Value) -> Vec<&str> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|s| s.as_str().unwrap_or_else(|| panic!("not a string: {s}")))
        .collect()
}

/// A thread spinning on one core (a competitor for the worker pinned there) until [`Competitor::stop`].
pub struct Competitor {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<()>,
}

impl Competitor {
    /// Starts the spinning thread, pinned to `core`.
    pub fn on(core: usize) -> Competitor {
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                core_affinity::set_for_current(core_affinity::CoreId { id: core });
                let mut x: u64 = 0;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_add(1));
                }
            })
        };
        Competitor { stop, thread }
    }

    /// Stops the thread and waits for it.
    pub fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap();
    }
}
