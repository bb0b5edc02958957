//! Helpers of the process-isolation tests (`tests/process*.rs`): the binary cargo built, what a run may
//! leave behind (processes, names in /dev/shm), and waiting for it to go.

use std::path::Path;
use std::time::{Duration, Instant};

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
