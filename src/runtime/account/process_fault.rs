//! A worker process that died or hung during a run (`--isolation process`), as the report tells it
//! (`process_fault`): which process, what happened, when, how the parent saw it, which stages have no
//! record because of it, and when the survivors' watchdogs brought the outputs to the safe state.

use std::fmt::Write as _;

use serde::Serialize;

/// What happened to a worker process, and what the run saw of it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ProcessFault {
    /// The worker's index in the placement.
    pub worker: usize,
    /// Its pid.
    pub pid: u32,
    /// The nodes it ran, `plant+encoder+dac`.
    pub nodes: String,
    /// What happened: `killed by SIGKILL (signal 9)`, `killed by SIGSEGV (signal 11)`, `exited with
    /// status 101` (a panic outside a step), or `stopped (hung): ...` for a worker whose progress stalled
    /// (then killed by the parent).
    pub what: String,
    /// Whether it hung (its progress stalled) rather than died.
    pub hung: bool,
    /// The injection that caused it (`kill:control@20000`), if one did.
    pub injected: Option<String>,
    /// The periods its worker had stepped when the fault happened (for an injection: when the parent sent
    /// the signal; else when the parent last saw it step).
    pub period: u64,
    /// When, ns of run time (since the release of period 0): the signal's instant for an injection; for a
    /// death, the instant the parent saw it; for a hang, the instant its progress last moved.
    pub at_ns: u64,
    /// How the parent saw it: its stdout closed (`poll`) and `waitpid` gave its status, or its progress
    /// stalled for longer than the hang bound.
    pub detected_by: String,
    /// When the parent saw it, ns of run time.
    pub detected_at_ns: u64,
    /// The hang bound in force, ms: a worker whose progress does not move for this long is hung.
    pub hang_bound_ms: f64,
    /// The stages that ran in it: they handed back no record, so the report has none of their figures
    /// (their nodes, histograms and links with an end in it are left out, not invented).
    pub missing_stages: Vec<&'static str>,
    /// The links with an end in it (declared lost: the survivors saw them abandoned).
    pub lost_links: Vec<&'static str>,
    /// The safe state the surviving workers reached after it, in words (`the D/A board's watchdog wrote
    /// zero volts`, `the drive's watchdog cut the motor`), or why none is known.
    pub safe_state: String,
    /// When, ns of run time (null when not logged: a run with no `--inject` logs no safe-state event, and
    /// the plant's log keeps its first 64 events).
    pub safe_state_at_ns: Option<u64>,
    /// From the fault (`at_ns`) to the safe state, ms of run time.
    pub time_to_safe_state_ms: Option<f64>,
}

impl ProcessFault {
    /// One line for the error and the table: `worker process 1 (pid 4242, control) died during the run:
    /// killed by SIGKILL (signal 9) at period 20000 (...)`.
    pub fn line(&self) -> String {
        let mut s = format!(
            "worker process {} (pid {}, {}) {} during the run: {} at period {} ({:.3} ms of run time)",
            self.worker,
            self.pid,
            self.nodes,
            if self.hung { "hung" } else { "died" },
            self.what,
            self.period,
            self.at_ns as f64 * 1e-6
        );
        if let Some(i) = &self.injected {
            let _ = write!(s, ", injected by {i}");
        }
        let _ = write!(
            s,
            "; seen by {}; its stages ({}) have no record; safe state: {}",
            self.detected_by,
            self.missing_stages.join(", "),
            self.safe_state
        );
        if let Some(t) = self.time_to_safe_state_ms {
            let _ = write!(s, ", {t:.3} ms after the fault");
        }
        s
    }
}
