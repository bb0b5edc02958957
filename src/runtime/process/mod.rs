//! Process isolation (`--isolation process`): each worker of the placement a process of its own, this
//! executable started again (`deltaloop __worker`), its links to the other workers memfd rings
//! (`--process-link memfd`), the run's shared control in a memfd mapping; the report gathered from the
//! records the workers write back, by the same function as a threaded run's. See `docs/runtime.md`,
//! "Process isolation".
//!
//! - [`parent`]: the run: the mappings, the workers started and watched, their records gathered;
//! - [`child`]: a worker process's life;
//! - [`job`]: what crosses the pipes (the job, the records), framed and versioned;
//! - [`control`]: the shared control mapping (a leaf);
//! - `watch`: the parent's watch while the run goes on (ends, deaths, hangs, the `kill:` and `hang:`
//!   injections);
//! - `lost`: the report of a run that lost a worker process (not the plant's);
//! - `mapping`: a value the parent and every worker share through one memfd mapping (the break state,
//!   the seconds mirror, the live snapshot);
//! - [`live_map`]: `--monitor`'s live snapshot, in one mapping the workers store into;
//! - [`pids`]: the running workers' pids, for the soak's memory readings;
//! - [`seconds_map`]: `--hlog`'s second-by-second counters, in one mapping the workers count into;
//! - [`stamps_back`]: `--timeline`'s and `--break-*`'s stamps, kept in each worker and handed back, the
//!   break state shared;
//! - [`taps`]: the stages' taps (`--record`, a streamed trace) as memfd rings the parent drains.

pub mod child;
pub mod control;
pub mod job;
pub mod lifeline;
pub mod live_map;
mod lost;
mod mapping;
pub mod parent;
pub mod pids;
pub mod seconds_map;
pub mod stamps_back;
pub mod taps;
mod watch;

pub use parent::{
    run_processes, run_processes_net, run_processes_tapped, run_processes_with, NetHost, NetPlan,
};

/// Why a process run could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// What a threaded run could fail with (a placement that does not fit, a bad parameter, a link).
    #[error(transparent)]
    Run(#[from] crate::runtime::run::RunError),
    /// The placement does not fit.
    #[error(transparent)]
    Placement(#[from] crate::runtime::placement::PlacementError),
    /// A memfd link could not be made or opened.
    #[error("a link between worker processes: {0}")]
    Memfd(#[from] deltaloop_channels::MemfdError),
    /// The control mapping could not be made or opened.
    #[error(transparent)]
    Control(#[from] control::ControlError),
    /// A job or a record could not be written or read.
    #[error(transparent)]
    Frame(#[from] job::FrameError),
    /// A job this worker cannot run.
    #[error("bad worker job: {0}")]
    Job(String),
    /// `--process-link udp` refused for this run (lockstep, `--wait spin`), or a network plan given
    /// without it: why.
    #[error("{0}")]
    Udp(String),
    /// Something a process run does not do (yet), named.
    #[error("{0} is not with --isolation process yet")]
    NotYet(&'static str),
    /// A worker process could not be started.
    #[error("worker process {worker} ({nodes}) could not be started: {source}")]
    Spawn {
        /// Its index.
        worker: usize,
        /// Its nodes.
        nodes: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A worker process ended before it was ready (its own error is on stderr, above).
    #[error(
        "worker process {worker} (pid {pid}, {nodes}) ended before the run started: {how} \
         (its error, if it gave one, is above)"
    )]
    StartFailed {
        /// Its index.
        worker: usize,
        /// Its pid.
        pid: u32,
        /// Its nodes.
        nodes: String,
        /// How it ended.
        how: String,
    },
    /// The workers were not all ready in time.
    #[error("worker processes not ready after {seconds} s: {ready} of {workers} were")]
    NotReady {
        /// The wait, s.
        seconds: u64,
        /// Ready.
        ready: u32,
        /// All.
        workers: usize,
    },
    /// The worker process that ran the plant died or hung during the run: there is no plant to report,
    /// the run stopped.
    #[error(
        "worker process {worker} (pid {pid}, {nodes}) died during the run: {how}; it ran the plant, so \
         the run has no report: the other workers were stopped and its links declared lost"
    )]
    Died {
        /// Its index.
        worker: usize,
        /// Its pid.
        pid: u32,
        /// Its nodes.
        nodes: String,
        /// How it ended.
        how: String,
    },
    /// A worker's record is missing or malformed.
    #[error("worker process {worker} (pid {pid}, {nodes}) gave no record: {why}")]
    NoRecord {
        /// Its index.
        worker: usize,
        /// Its pid.
        pid: u32,
        /// Its nodes.
        nodes: String,
        /// Why.
        why: String,
    },
}
