//! Helpers of the process-isolation tests (`tests/process*.rs`): the binary cargo built, what a run may
//! leave behind (processes, names in /dev/shm), and waiting for it to go; starting the binary, a long
//! io-control process run, a scenario run in worker processes, and reading a run's JSON report.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use deltaloop::runtime::process::run_processes_with;
use deltaloop::runtime::{Isolation, Mode, Policy, RunReport};
use deltaloop::scenario::Scenario;
use serde_json::Value;

/// The binary cargo built: worker processes are it started again, never the test executable.
pub fn exe() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_deltaloop"))
}

/// The names in /dev/shm now, sorted.
pub fn shm() -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Whether process `pid` is gone (no entry, or a zombie nobody has reaped yet: it runs no more).
pub fn gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state == "Z" || state == "X"),
    }
}

/// The pids of the live (not zombie) processes whose parent is `ppid`, sorted.
pub fn children_of(ppid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        let Some((_, rest)) = stat.rsplit_once(')') else {
            continue;
        };
        let f: Vec<&str> = rest.split_whitespace().collect();
        if f.len() > 2 && f[1].parse::<u32>().ok() == Some(ppid) && f[0] != "Z" {
            out.push(pid);
        }
    }
    out.sort();
    out
}

/// Waits (polling, up to `limit`) until `what` holds; whether it did.
pub fn eventually(limit: Duration, mut what: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if what() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    what()
}

/// No worker of `workers` is left (each gone within 10 s) and /dev/shm is as it was (`shm_before`).
pub fn nothing_left(workers: &[u32], shm_before: &[String]) {
    for w in workers {
        assert!(
            eventually(Duration::from_secs(10), || gone(*w)),
            "worker {w} left"
        );
    }
    assert_eq!(shm(), shm_before, "nothing left in /dev/shm");
}

/// `deltaloop-NAME-PID` in the temp folder, made empty (removed first if an earlier run left it).
pub fn scratch(name: &str) -> std::path::PathBuf {
    let d = super::fresh_out_dir(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary with `args` (stdin closed) to its end: its status, stdout and stderr.
pub fn deltaloop(args: &[&str]) -> Output {
    Command::new(exe())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("deltaloop runs")
}

/// Starts the binary with `args`: stdin closed, stdout and stderr piped (read them with
/// `wait_with_output`).
pub fn spawn(args: &[&str]) -> Child {
    Command::new(exe())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("deltaloop starts")
}

/// How long a test waits for a run's worker processes to appear: only a run that never starts them
/// exceeds it, however busy the machine.
pub const START_BOUND: Duration = Duration::from_secs(120);

/// Waits (up to [`START_BOUND`]) for `n` live child processes of `pid`: their pids, sorted, or none
/// when they did not all appear.
pub fn workers_of(pid: u32, n: usize) -> Option<Vec<u32>> {
    let mut workers = Vec::new();
    eventually(START_BOUND, || {
        workers = children_of(pid);
        workers.len() >= n
    })
    .then_some(workers)
}

/// Starts `deltaloop run --placement io-control --isolation process --json`, in the mode and for the
/// length `how` gives (`--mode realtime --duration 60`), with `extra` added; returns it once its two
/// worker processes are up, with their pids (sorted: the I/O worker, started first, has the lower one
/// unless the pids wrapped; the tests that care name the victim from the run's error or report).
pub fn start_long_io_control(how: &[&str], extra: &[&str]) -> (Child, Vec<u32>) {
    let mut args = vec![
        "run",
        "--placement",
        "io-control",
        "--isolation",
        "process",
        "--json",
    ];
    args.extend_from_slice(how);
    args.extend_from_slice(extra);
    let child = spawn(&args);
    let workers = workers_of(child.id(), 2).unwrap_or_else(|| {
        panic!(
            "the two worker processes of `deltaloop {}` did not appear within {START_BOUND:?}",
            args.join(" ")
        )
    });
    (child, workers)
}

/// The JSON report a run printed on stdout (`--json`), showing its stderr where there is none.
pub fn report(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "no JSON report ({e}): {}",
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// The process ids a report's `workers[]` names, in the placement's order.
pub fn worker_pids(report: &Value) -> Vec<u64> {
    report["workers"]
        .as_array()
        .unwrap_or_else(|| panic!("no workers[]: {report}"))
        .iter()
        .map(|w| w["pid"].as_u64().unwrap())
        .collect()
}

/// The main job in real time with process isolation, in `placement` under `policy`, for `cycles`
/// periods.
pub fn scenario(placement: &str, policy: Policy, cycles: u64) -> Scenario {
    let mut s = super::scenario(Mode::Realtime, policy, placement, cycles);
    s.timing.isolation = Isolation::Process;
    s
}

/// Builds `s` and runs it in worker processes started from [`exe`] (it must succeed): its report.
pub fn run(s: &Scenario) -> RunReport {
    let built = s.build(false, None).expect("the scenario builds");
    run_processes_with(exe(), s, &built.spec, |_| {}, &AtomicBool::new(false))
        .expect("the process run")
}
