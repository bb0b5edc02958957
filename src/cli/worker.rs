//! `deltaloop worker --listen ADDR:PORT`: serve the workers of runs whose parent is on another host
//! (`network::listen`); and the two hidden, internal commands deltaloop starts itself: `__worker`, one
//! worker process of a run with `--isolation process` (its job on stdin, its records on stdout, its
//! errors on stderr, the parent's), and `__proxy`, the local proxy of a worker on another host
//! (`network::proxy`). See `docs/runtime.md`, "Process isolation" and "Across hosts".

use std::net::SocketAddr;
use std::time::Duration;

use anyhow::bail;

/// `deltaloop worker`.
#[derive(Debug, clap::Args)]
pub struct ListenArgs {
    /// The address to listen on for the control channel, an IP address and a port
    /// (`10.0.0.2:7000`, `[::1]:7000`): the address a parent's placement names in `%host=ADDR:PORT`.
    /// Port 0 takes a free port; the first line on stderr names the address bound.
    #[arg(long, value_name = "ADDR:PORT")]
    pub listen: String,
    /// The bound on every wait for the parent (its handshake, its job, each message during the run),
    /// seconds: a parent silent for longer is lost (its worker is stopped).
    #[arg(long, value_name = "S", default_value_t = deltaloop_peer_timeout_default())]
    pub peer_timeout: f64,
    /// Serve this many runs, then exit 0 (default: until killed).
    #[arg(long, value_name = "N")]
    pub runs: Option<u64>,
}

fn deltaloop_peer_timeout_default() -> f64 {
    crate::network::control_channel::DEFAULT_PEER_TIMEOUT_S
}

/// The longest `--peer-timeout`, s (an hour).
pub const MAX_PEER_TIMEOUT_S: f64 = 3600.0;

/// `deltaloop worker --listen`.
///
/// # Errors
/// A listen address that is no IP address and port, a `--peer-timeout` out of (0, 3600] s, an address
/// that cannot be bound (in use, not this host's).
pub fn listen(args: &ListenArgs) -> anyhow::Result<()> {
    let Ok(address) = args.listen.trim().parse::<SocketAddr>() else {
        bail!(
            "--listen '{}' is not an IP address and a port (10.0.0.2:7000, [::1]:7000; host names are \
             not looked up)",
            deltaloop_number::cut(&args.listen)
        );
    };
    if !(args.peer_timeout > 0.0 && args.peer_timeout <= MAX_PEER_TIMEOUT_S) {
        bail!(
            "--peer-timeout {} s is out of range: it must be above 0 and at most {MAX_PEER_TIMEOUT_S} s",
            args.peer_timeout
        );
    }
    let opts = crate::network::listen::Listen {
        peer_timeout: Duration::from_secs_f64(args.peer_timeout),
        runs: args.runs,
        ..crate::network::listen::listen_on(address)
    };
    crate::network::listen::serve(&opts, &mut |line| eprintln!("{line}"))?;
    Ok(())
}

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

/// Runs the proxy of a worker on another host.
///
/// # Errors
/// The proxy's error (the peer does not answer, refuses, fails), which the parent reports with the
/// proxy's exit status; a peer lost during the run ends the proxy with
/// `network::proxy::EXIT_PEER_LOST`.
pub fn proxy() -> anyhow::Result<()> {
    crate::network::proxy::main()
        .map_err(|e| anyhow::anyhow!("proxy process {}: {e}", std::process::id()))
}
