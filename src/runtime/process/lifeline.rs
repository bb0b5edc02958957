//! What every worker process's spawn sets, between fork and exec, so that it dies with the process that
//! started it and leaves Ctrl-C to it: `PR_SET_PDEATHSIG` (SIGKILL when the spawning thread ends: the
//! second line behind the stdin lifeline, `process::child`) and SIGINT ignored. The parent's workers and
//! a `worker --listen` host's worker are spawned with it.

use std::os::unix::process::CommandExt;
use std::process::Command;

/// Sets the hook on `cmd`. The death signal is tied to the calling thread: call it from the thread that
/// waits for the worker to its end.
pub fn die_with_parent(cmd: &mut Command) {
    // SAFETY: the hook runs in the child between fork and exec and makes two system calls, both
    // async-signal-safe (prctl, signal); it allocates nothing and takes no lock.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGKILL as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            libc::signal(libc::SIGINT, libc::SIG_IGN);
            Ok(())
        });
    }
}
