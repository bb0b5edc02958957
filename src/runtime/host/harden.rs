//! Optional real-time hardening: locking memory (`mlockall`) and the `SCHED_FIFO` policy for the workers.
//! Each is tried, and what took effect and what did not is reported; nothing fails the run.

use std::fmt;

/// What `mlockall` did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MemLock {
    /// Whether it took effect.
    pub ok: bool,
    /// The error, if not.
    pub error: Option<String>,
}

/// Locks current and future memory of the process (`mlockall(MCL_CURRENT | MCL_FUTURE)`).
pub fn lock_memory() -> MemLock {
    // SAFETY: mlockall takes flags only and touches no memory of ours; it is safe to call at any time.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        MemLock {
            ok: true,
            error: None,
        }
    } else {
        MemLock {
            ok: false,
            error: Some(std::io::Error::last_os_error().to_string()),
        }
    }
}

/// What asking for `SCHED_FIFO` did for one worker thread.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RtThread {
    /// The priority asked for.
    pub priority: i32,
    /// The error, if it did not take effect.
    pub error: Option<String>,
    /// Why it was not asked at all (the thread stayed under the normal scheduler), if it was not: see
    /// [`RtThread::not_asked`].
    pub not_asked: Option<String>,
}

impl fmt::Display for RtThread {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(why) = &self.not_asked {
            // `why` says SCHED_FIFO was not asked and why
            return write!(f, "SCHED_OTHER ({why})");
        }
        match &self.error {
            None => write!(f, "SCHED_FIFO priority {}", self.priority),
            Some(e) => write!(f, "SCHED_FIFO priority {} refused ({e})", self.priority),
        }
    }
}

/// Sets the calling thread to `SCHED_FIFO` at `priority`.
pub fn set_fifo_current(priority: i32) -> RtThread {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param that outlives the call; pthread_self() is the calling thread.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    RtThread {
        priority,
        error: (rc != 0).then(|| std::io::Error::from_raw_os_error(rc).to_string()),
        not_asked: None,
    }
}

impl RtThread {
    /// SCHED_FIFO at `priority` was asked for the thread but not requested, for the reason `why` (it
    /// stays under the normal scheduler): a worker that would spin through every period under the
    /// kernel's RT throttling.
    pub fn not_asked(priority: i32, why: String) -> RtThread {
        RtThread {
            priority,
            error: None,
            not_asked: Some(why),
        }
    }
}
