//! The pids of the worker processes of the process run going on now, for a reader off the real-time
//! threads (`soak`'s resident-memory readings of each worker, `/proc/PID/status`, read by the parent,
//! never by a worker). Set by the parent once its workers are started, cleared when its run returns.

use std::sync::Mutex;

static LIVE: Mutex<Vec<u32>> = Mutex::new(Vec::new());

/// The pids of the running process run's workers, in placement order (empty: none is running, or its
/// workers are threads).
pub fn live_worker_pids() -> Vec<u32> {
    LIVE.lock().map(|v| v.clone()).unwrap_or_default()
}

/// The pids registered while it lives (the parent's run), cleared when it is dropped.
pub(crate) struct Registered;

impl Registered {
    /// Registers `pids`.
    pub(crate) fn new(pids: Vec<u32>) -> Registered {
        if let Ok(mut v) = LIVE.lock() {
            *v = pids;
        }
        Registered
    }
}

impl Drop for Registered {
    fn drop(&mut self) {
        if let Ok(mut v) = LIVE.lock() {
            v.clear();
        }
    }
}
