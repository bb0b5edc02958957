//! Two network namespaces joined by a veth pair: two "hosts" on one machine, made with iproute2's `ip`.
//!
//! [`NetnsPair::create`] makes `deltaloop-<pid>-<n>-a` and `deltaloop-<pid>-<n>-b` (`<pid>` this
//! process's, `<n>` a counter of the pairs it made, so that two pairs of one process never meet), a veth
//! pair `dl0` (in `a`) / `dl0` (in `b`) between them with [`ADDR_A`]/[`ADDR_B`] of TEST-NET-2
//! (198.51.100.0/24, RFC 5737: documentation addresses, routed nowhere, and given only inside the two
//! namespaces; not TEST-NET-1, which this VM's own `eth0` uses), and brings the veth and each namespace's loopback up. Nothing of the machine's own
//! network is touched: no address, route or interface outside the two namespaces.
//!
//! Cleanup: the guard removes both namespaces when dropped (the veth goes with them), also while a
//! panic unwinds (the release profile unwinds). A process killed before its guard dropped leaves its
//! namespaces; the next [`NetnsPair::create`] (or [`remove_dead_runs`]) removes every namespace of the
//! prefix whose pid is no longer a process, and returns their names for the caller's warning.
//!
//! Running inside a namespace: [`NetnsPair::command`] is `ip netns exec NAME PROGRAM ...`, a child
//! process whose every socket is in the namespace. Not `setns(2)` on a thread: the boards that run in
//! the namespaces are worker processes (issue 25), for which a child process is what is needed anyway;
//! `ip netns exec` also gives the child the namespace's own `/sys` and `/etc/netns` files, and it needs
//! no `unsafe` here. (A thread that called `setns` would have to stay in the namespace, or switch back,
//! for as long as its sockets are in use.)
//!
//! Only as root, with `ip` on the `PATH`: otherwise [`NetnsError::NotRoot`] or [`NetnsError::NoIp`],
//! and nothing is touched.

use std::net::Ipv4Addr;
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};

/// Every namespace this module makes is named with this prefix.
pub const NETNS_PREFIX: &str = "deltaloop-";
/// The address of namespace `a`'s end of the veth (TEST-NET-2).
pub const ADDR_A: Ipv4Addr = Ipv4Addr::new(198, 51, 100, 1);
/// The address of namespace `b`'s end of the veth (TEST-NET-2).
pub const ADDR_B: Ipv4Addr = Ipv4Addr::new(198, 51, 100, 2);
/// The prefix length of both addresses.
pub const PREFIX_LEN: u8 = 24;
/// The veth's name inside each namespace.
pub const VETH: &str = "dl0";

static SERIAL: AtomicU32 = AtomicU32::new(0);

/// Why the namespaces could not be made or removed.
#[derive(Debug, thiserror::Error)]
pub enum NetnsError {
    /// Not root: network namespaces and veth pairs need `CAP_SYS_ADMIN` and `CAP_NET_ADMIN`.
    #[error(
        "network namespaces need root (effective uid 0); this process runs as uid {euid}: nothing was touched"
    )]
    NotRoot {
        /// The effective uid.
        euid: u32,
    },
    /// `ip` (iproute2) could not be run.
    #[error("iproute2's `ip` could not be run ({source}): install iproute2; nothing was touched")]
    NoIp {
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// An `ip` command failed.
    #[error("`{command}` failed ({status}): {stderr}")]
    Ip {
        /// The command line.
        command: String,
        /// Its exit status.
        status: String,
        /// What it wrote on stderr (trimmed).
        stderr: String,
    },
}

/// Runs `ip ARGS`, its output captured.
fn ip(args: &[&str]) -> Result<Output, NetnsError> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|source| NetnsError::NoIp { source })?;
    if !out.status.success() {
        return Err(NetnsError::Ip {
            command: format!("ip {}", args.join(" ")),
            status: out.status.to_string(),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    Ok(out)
}

/// Checks the preconditions: root, and `ip` runs.
fn preflight() -> Result<(), NetnsError> {
    // SAFETY: `geteuid` takes nothing, touches no memory and cannot fail.
    let euid = unsafe { libc::geteuid() };
    if euid != 0 {
        return Err(NetnsError::NotRoot { euid });
    }
    ip(&["-V"]).map(|_| ())
}

/// The names of the network namespaces `ip netns list` shows (the first word of each line).
///
/// # Errors
/// [`NetnsError::NoIp`] or [`NetnsError::Ip`].
pub fn list() -> Result<Vec<String>, NetnsError> {
    let out = ip(&["netns", "list"])?;
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect())
}

/// The pid in a name this module made (`deltaloop-<pid>-...`), if it is one.
pub fn pid_of(name: &str) -> Option<u32> {
    let rest = name.strip_prefix(NETNS_PREFIX)?;
    let (pid, tail) = rest.split_once('-')?;
    if tail.is_empty() || pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

/// Whether `pid` is a live process (of this pid namespace).
fn alive(pid: u32) -> bool {
    std::path::Path::new("/proc").join(pid.to_string()).exists()
}

/// Removes every namespace of [`NETNS_PREFIX`] whose pid is no process any more (a run killed before
/// its guard dropped), and returns their names, for the caller's warning. A live run's are left alone.
///
/// # Errors
/// [`NetnsError::NotRoot`], [`NetnsError::NoIp`], or [`NetnsError::Ip`] naming the namespace that
/// could not be removed.
pub fn remove_dead_runs() -> Result<Vec<String>, NetnsError> {
    preflight()?;
    let mut removed = Vec::new();
    for name in list()? {
        if let Some(pid) = pid_of(&name) {
            if !alive(pid) {
                ip(&["netns", "del", &name])?;
                removed.push(name);
            }
        }
    }
    Ok(removed)
}

/// One of the two namespaces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// Namespace `a`, address [`ADDR_A`].
    A,
    /// Namespace `b`, address [`ADDR_B`].
    B,
}

/// Two namespaces joined by a veth pair; both removed on drop.
#[derive(Debug)]
pub struct NetnsPair {
    a: String,
    b: String,
    removed_stale: Vec<String>,
}

impl NetnsPair {
    /// Removes the namespaces of dead runs ([`remove_dead_runs`]), then makes the pair. On a failure
    /// half way, what was made is removed before the error returns.
    ///
    /// # Errors
    /// [`NetnsError::NotRoot`] or [`NetnsError::NoIp`] before anything is touched; [`NetnsError::Ip`]
    /// naming the `ip` command that failed.
    pub fn create() -> Result<Self, NetnsError> {
        let removed_stale = remove_dead_runs()?;
        let n = SERIAL.fetch_add(1, Ordering::Relaxed);
        let id = format!("{NETNS_PREFIX}{}-{n}", std::process::id());
        let pair = NetnsPair {
            a: format!("{id}-a"),
            b: format!("{id}-b"),
            removed_stale,
        };
        // From here on a failure drops `pair`, which removes whatever of it exists.
        ip(&["netns", "add", &pair.a])?;
        ip(&["netns", "add", &pair.b])?;
        ip(&[
            "-n", &pair.a, "link", "add", VETH, "type", "veth", "peer", "name", VETH, "netns",
            &pair.b,
        ])?;
        for (ns, addr) in [(&pair.a, ADDR_A), (&pair.b, ADDR_B)] {
            let cidr = format!("{addr}/{PREFIX_LEN}");
            ip(&["-n", ns, "addr", "add", &cidr, "dev", VETH])?;
            ip(&["-n", ns, "link", "set", VETH, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(pair)
    }

    /// The namespace's name.
    pub fn name(&self, end: End) -> &str {
        match end {
            End::A => &self.a,
            End::B => &self.b,
        }
    }

    /// The namespace's address on the veth.
    pub fn addr(&self, end: End) -> Ipv4Addr {
        match end {
            End::A => ADDR_A,
            End::B => ADDR_B,
        }
    }

    /// The dead runs' namespaces [`NetnsPair::create`] removed first (to warn, naming them).
    pub fn removed_stale(&self) -> &[String] {
        &self.removed_stale
    }

    /// `ip netns exec NAME program`: a command whose process runs inside the namespace (add its
    /// arguments, environment and stdio, then spawn it).
    pub fn command(&self, end: End, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", self.name(end)]).arg(program);
        c
    }
}

impl Drop for NetnsPair {
    /// Removes both namespaces (the veth goes with them). A namespace that cannot be removed now is
    /// left for the next run's [`remove_dead_runs`], since its name carries this process's pid.
    fn drop(&mut self) {
        let existing = list().unwrap_or_default();
        for ns in [&self.a, &self.b] {
            if existing.iter().any(|e| e == ns) {
                let _ = ip(&["netns", "del", ns]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_names_of_the_prefix_with_a_pid_are_this_modules() {
        assert_eq!(pid_of("deltaloop-1234-0-a"), Some(1234));
        assert_eq!(pid_of("deltaloop-1234-a"), Some(1234));
        assert_eq!(pid_of("deltaloop-12x4-0-a"), None);
        assert_eq!(pid_of("deltaloop--0-a"), None);
        assert_eq!(pid_of("deltaloop-1234"), None);
        assert_eq!(pid_of("other-1234-0-a"), None);
        assert_eq!(pid_of("deltaloop-1234-"), None);
    }
}
