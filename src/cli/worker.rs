//! `deltaloop __worker` (hidden, internal): one worker process of a run with `--isolation process`.
//! deltaloop starts it itself; its job comes on stdin, its records go back on stdout, its errors on
//! stderr (the parent's). See `docs/runtime.md`, "Process isolation".

/// Runs the worker process's job.
///
/// # Errors
/// The worker's error (a bad job, a link that cannot be opened), which the parent reports with the
/// worker's exit status.
pub fn run() -> anyhow::Result<()> {
    deltaloop_worker_main()
        .map_err(|e| anyhow::anyhow!("worker process {}: {e}", std::process::id()))
}

fn deltaloop_worker_main() -> Result<(), crate::runtime::process::ProcessError> {
    crate::runtime::process::child::main()
}
