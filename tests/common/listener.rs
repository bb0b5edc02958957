//! A `deltaloop worker --listen` started by a test (`tests/remote.rs`, `tests/remote_clock.rs`): its
//! address, read from its first line on stderr, and the rest of its stderr as lines; killed and reaped
//! when dropped.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A running listener.
pub struct Listener {
    /// Its process.
    pub child: Child,
    /// The address it bound (`127.0.0.1:PORT`).
    pub addr: String,
    /// Its stderr's lines after the first, as they come.
    pub lines: std::sync::mpsc::Receiver<String>,
}

impl Listener {
    /// `deltaloop worker --listen 127.0.0.1:0` (a free port) with `extra` flags.
    pub fn start(extra: &[&str]) -> Listener {
        Listener::start_with(Command::new(super::procs::exe()), "127.0.0.1:0", extra)
    }

    /// A listener started by `cmd` (the binary, or `ip netns exec NAME` the binary) on `addr`.
    pub fn start_with(mut cmd: Command, addr: &str, extra: &[&str]) -> Listener {
        let mut child = cmd
            .args(["worker", "--listen", addr])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("the listener starts");
        let err = child.stderr.take().expect("piped");
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("listener: {line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let first = lines
            .recv_timeout(Duration::from_secs(60))
            .expect("the listener's first line");
        // "worker --listen 127.0.0.1:PORT: waiting for a run"
        let addr = first
            .strip_prefix("worker --listen ")
            .and_then(|r| r.split(": ").next())
            .unwrap_or_else(|| panic!("no address in '{first}'"))
            .to_string();
        Listener { child, addr, lines }
    }

    /// Waits for a line containing `what` (up to two minutes: only a hang exceeds it).
    pub fn wait_for(&self, what: &str) -> String {
        let until = Instant::now() + Duration::from_secs(120);
        while Instant::now() < until {
            if let Ok(l) = self.lines.recv_timeout(Duration::from_secs(1)) {
                if l.contains(what) {
                    return l;
                }
            }
        }
        panic!("the listener never said '{what}'");
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
