//! The iceoryx2 link: publish-subscribe of `Frame<T>` over [iceoryx2]'s shared memory, behind the same
//! [`Tx`]/[`Rx`] as every other kind.
//!
//! Every link is one publish-subscribe service with one publisher and one subscriber, no history, a
//! subscriber queue of the link's capacity and **safe overflow off**; the publisher discards what a full
//! queue cannot take (`BackpressureStrategy::DiscardData`), which iceoryx2 reports as a send delivered to
//! no one, so a full link refuses the frame and hands it back as rtrb does ([`crate::SendError::Full`],
//! counted). Each half is an iceoryx2 node of its own with its port.
//!
//! Everything a run makes lives under its [`Iceoryx2Run`]: the files under
//! `/tmp/deltaloop-iceoryx2-<uid>/<run id>/` (mode 0700) and the shared memory objects named
//! `/dev/shm/dl<run id>_*`, where the run id is the creating process's pid and a random nonce, so two runs
//! never meet. iceoryx2 is built without its `dev_permissions` feature: every file and object it makes is
//! the owner's only (mode 0600, directories 0700). A run whose process was killed leaves them behind;
//! [`remove_dead_runs`] finds the runs whose process is gone and removes what they left, returning the
//! names so that the caller can warn naming them.
//!
//! [iceoryx2]: https://docs.rs/iceoryx2

use std::cell::Cell;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use iceoryx2::config::Config;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{
    ipc, BackpressureStrategy, CallbackProgression, FileName, Node, NodeBuilder, NodeState,
    PortFactory as _, SemanticString as _, ServiceName, SignalHandlingMode, ZeroCopySend,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use crate::{Frame, Plain};

/// Largest capacity of an iceoryx2 link (frames), as for every link kind ([`crate::MAX_CAPACITY`]).
const MAX_CAPACITY: usize = 1 << 24;

/// The directory under which every run keeps its iceoryx2 files: `/tmp/deltaloop-iceoryx2-<uid>`.
pub fn iceoryx2_base_dir() -> PathBuf {
    // SAFETY: getuid cannot fail and touches no memory.
    let uid = unsafe { libc::getuid() };
    PathBuf::from(format!("/tmp/deltaloop-iceoryx2-{uid}"))
}

/// The prefix of a run's shared memory objects in `/dev/shm`: `dl<run id>_`.
fn shm_prefix(id: &str) -> String {
    format!("dl{id}_")
}

/// An iceoryx2 link or run that cannot be made or opened. Every variant names the value at fault.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Iceoryx2Error {
    /// A run id that is not `<pid>x<16 hex digits>` (as [`Iceoryx2Run::id`] gives).
    #[error("iceoryx2 run id {given:?} is not <pid>x<16 hex digits>")]
    RunId {
        /// The string given.
        given: String,
    },
    /// A capacity of 0 or above [`crate::MAX_CAPACITY`].
    #[error("iceoryx2 link {name:?}: capacity {capacity} frames is outside 1..={max}")]
    Capacity {
        /// Link name.
        name: String,
        /// Requested capacity (frames).
        capacity: usize,
        /// [`crate::MAX_CAPACITY`].
        max: usize,
    },
    /// A system call or a file operation failed.
    #[error("iceoryx2 run {what} {path:?}: {reason}")]
    Io {
        /// What was done (`create directory`, `check directory`, `read directory`, `remove`).
        what: &'static str,
        /// The path.
        path: PathBuf,
        /// The OS error.
        reason: String,
    },
    /// iceoryx2 refused a step: the configuration, the node, the service (e.g. opened with another
    /// frame type or capacity than it was created with) or a port.
    #[error("iceoryx2 link {name:?}: {step} failed: {reason}")]
    Iceoryx2 {
        /// Link (or service) name.
        name: String,
        /// The step: `config`, `node`, `service name`, `create service`, `open service`, `publisher`,
        /// `subscriber`, `list nodes`, `remove a dead node`.
        step: &'static str,
        /// iceoryx2's error.
        reason: String,
    },
}

fn iox_err(name: &str, step: &'static str, reason: impl fmt::Debug) -> Iceoryx2Error {
    Iceoryx2Error::Iceoryx2 {
        name: name.to_string(),
        step,
        reason: format!("{reason:?}"),
    }
}

/// One run's iceoryx2 namespace: its id (the creating process's pid and a nonce), its directory and
/// its shared-memory prefix. The parent makes it ([`Iceoryx2Run::new`]) and passes [`Iceoryx2Run::id`]
/// to each child, which joins it ([`Iceoryx2Run::join`]). A clone is the same run, not its owner.
#[derive(Debug)]
pub struct Iceoryx2Run {
    id: String,
    dir: PathBuf,
    config: Config,
    owner: bool,
}

impl Iceoryx2Run {
    /// A new run of this process: id `<pid>x<nonce>` with a random 64-bit nonce; creates its directory
    /// (mode 0700).
    ///
    /// # Errors
    /// [`Iceoryx2Error::Io`] when the directory cannot be made; [`Iceoryx2Error::Iceoryx2`] when
    /// iceoryx2 refuses the paths.
    pub fn new() -> Result<Self, Iceoryx2Error> {
        let mut nonce = [0u8; 8];
        // SAFETY: writes at most 8 bytes into the 8-byte buffer.
        let n = unsafe { libc::getrandom(nonce.as_mut_ptr().cast(), nonce.len(), 0) };
        let nonce = if n == 8 {
            u64::from_le_bytes(nonce)
        } else {
            // No getrandom: the address of a stack value and a counter are unique enough inside one pid.
            static COUNT: AtomicU64 = AtomicU64::new(0);
            (&nonce as *const _ as u64) ^ COUNT.fetch_add(1, Ordering::Relaxed).rotate_left(32)
        };
        let id = format!("{}x{nonce:016x}", std::process::id());
        let mut run = Self::at(id)?;
        run.owner = true;
        make_private_dir(&iceoryx2_base_dir())?;
        make_private_dir(&run.dir)?;
        Ok(run)
    }

    /// Joins the run `id` (from [`Iceoryx2Run::id`] of the process that made it).
    ///
    /// # Errors
    /// [`Iceoryx2Error::RunId`] for an id of another form.
    pub fn join(id: &str) -> Result<Self, Iceoryx2Error> {
        if parse_run_id(id).is_none() {
            return Err(Iceoryx2Error::RunId {
                given: id.to_string(),
            });
        }
        Self::at(id.to_string())
    }

    fn at(id: String) -> Result<Self, Iceoryx2Error> {
        let dir = iceoryx2_base_dir().join(&id);
        let mut config = Config::default();
        let root = format!("{}/", dir.display());
        let root = iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| iox_err(&root, "config", e))?;
        config.global.set_root_path(&root);
        let prefix = shm_prefix(&id);
        config.global.prefix =
            FileName::new(prefix.as_bytes()).map_err(|e| iox_err(&prefix, "config", e))?;
        // A subscriber keeps the connections of publishers that left with frames undelivered, 128 by
        // default, and scans every slot on each receive (a slotmap of 129): 4.2 us per hop between
        // threads here (dev build, hops example). A link has one publisher for its whole life, so one
        // slot keeps what a gone publisher left, and a receive scans two.
        config
            .defaults
            .publish_subscribe
            .subscriber_expired_connection_buffer = 1;
        Ok(Iceoryx2Run {
            id,
            dir,
            config,
            owner: false,
        })
    }

    /// The run's id, `<pid>x<16 hex digits>`: what a child passes to [`Iceoryx2Run::join`].
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The run's directory (`/tmp/deltaloop-iceoryx2-<uid>/<id>`).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The prefix of the run's shared-memory objects in `/dev/shm` (`dl<id>_`).
    pub fn shm_prefix(&self) -> String {
        shm_prefix(&self.id)
    }

    fn node(&self, name: &str) -> Result<Node<ipc::Service>, Iceoryx2Error> {
        NodeBuilder::new()
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| iox_err(name, "node", e))
    }

    fn service_name(&self, name: &str) -> Result<ServiceName, Iceoryx2Error> {
        let s = format!("deltaloop/{}/{name}", self.id);
        ServiceName::new(&s).map_err(|e| iox_err(name, "service name", e))
    }

    /// Removes what iceoryx2 left of the processes of this run that died without dropping their halves
    /// (a SIGKILL, an abort): their ports leave every service of the run, so their peers see the link
    /// abandoned, as [`crate::MemfdLink::mark_lost`] does for a memfd link. Returns how many dead
    /// processes' nodes were cleaned up.
    ///
    /// iceoryx2 tells a dead process by its node's monitor file, which the process holds locked while it
    /// lives: the kernel releases the lock when the process ends, however it ends, so a process is seen
    /// dead from the first call after its death. iceoryx2 does the same cleanup on its own when a half
    /// opens its service and when a node is dropped (its `cleanup_dead_nodes_on_open` and
    /// `cleanup_dead_nodes_on_destruction`) and when a node is made, this call makes none. Not for the
    /// real-time loop (it lists and locks files).
    pub fn clean_up_dead_processes(&self) -> Result<u64, Iceoryx2Error> {
        let mut cleaned = 0u64;
        let mut failed = None;
        Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(dead) = state {
                match dead.try_remove_stale_resources() {
                    Ok(()) => cleaned += 1,
                    Err(e) => failed = Some(e),
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| iox_err(&self.id, "list nodes", e))?;
        match failed {
            Some(e) => Err(iox_err(&self.id, "remove a dead node", e)),
            None => Ok(cleaned),
        }
    }
}

impl Drop for Iceoryx2Run {
    fn drop(&mut self) {
        // The owner removes the run's files once no node of it is left (every half and link dropped):
        // its directory and the objects iceoryx2 keeps in /dev/shm beyond the last node (the run's
        // management segment). A run still in use (a node file left, e.g. a child's) is left alone.
        if self.owner && dir_is_empty(&self.dir.join("nodes")) {
            let _ = remove_run(&self.id);
        }
    }
}

fn dir_is_empty(dir: &Path) -> bool {
    match std::fs::read_dir(dir) {
        Ok(mut d) => d.next().is_none(),
        Err(e) => e.kind() == std::io::ErrorKind::NotFound,
    }
}

/// Removes the run `id`'s objects in `/dev/shm` and its directory; returns what it removed.
fn remove_run(id: &str) -> Result<Vec<PathBuf>, Iceoryx2Error> {
    let io = |what, path: &Path, e: std::io::Error| Iceoryx2Error::Io {
        what,
        path: path.to_path_buf(),
        reason: e.to_string(),
    };
    let mut removed = vec![];
    let prefix = shm_prefix(id);
    let shm = Path::new("/dev/shm");
    if let Ok(entries) = std::fs::read_dir(shm) {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let path = e.path();
                match std::fs::remove_file(&path) {
                    Ok(()) => removed.push(path),
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e) => return Err(io("remove", &path, e)),
                }
            }
        }
    }
    let dir = iceoryx2_base_dir().join(id);
    match std::fs::remove_dir_all(&dir) {
        Ok(()) => removed.push(dir),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io("remove", &dir, e)),
    }
    Ok(removed)
}

/// Makes `dir` with mode 0700, or checks that the one there is this user's and closed to others (a
/// directory in `/tmp` that another user made first must not hold this user's runs).
fn make_private_dir(dir: &Path) -> Result<(), Iceoryx2Error> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    let err = |what, reason: String| Iceoryx2Error::Io {
        what,
        path: dir.to_path_buf(),
        reason,
    };
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            let m = std::fs::symlink_metadata(dir)
                .map_err(|e| err("check directory", e.to_string()))?;
            // SAFETY: getuid cannot fail and touches no memory.
            let uid = unsafe { libc::getuid() };
            if !m.is_dir() || m.uid() != uid || m.mode() & 0o077 != 0 {
                return Err(err(
                    "check directory",
                    format!(
                        "a {} of uid {} with mode {:o}, expected a directory of uid {uid} with mode 700",
                        if m.is_dir() { "directory" } else { "file" },
                        m.uid(),
                        m.mode() & 0o7777
                    ),
                ));
            }
            Ok(())
        }
        Err(e) => Err(err("create directory", e.to_string())),
    }
}

/// `<pid>x<16 hex digits>` -> the pid.
fn parse_run_id(id: &str) -> Option<u32> {
    let (pid, nonce) = id.split_once('x')?;
    if nonce.len() != 16 || !nonce.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

fn process_alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: signal 0 only checks that the process exists and may be signalled; it sends nothing.
    let r = unsafe { libc::kill(pid, 0) };
    // EPERM: a process of another user has that pid now, so it is not the run (whose directory is ours).
    r == 0
}

/// Finds the iceoryx2 runs of this user whose process is gone (killed, or ended without cleaning up)
/// and removes everything they left: their directory under [`iceoryx2_base_dir`] and their objects in
/// `/dev/shm`. Returns the paths removed (directories and `/dev/shm` objects), sorted, so that the
/// caller can warn naming them; empty when there was nothing to remove.
///
/// A run is dead when no process has its pid (`kill(pid, 0)` fails). A pid reused by another process
/// of this user keeps a dead run's files until that process ends too.
///
/// # Errors
/// [`Iceoryx2Error::Io`] when a directory cannot be read or a file cannot be removed.
pub fn remove_dead_runs() -> Result<Vec<PathBuf>, Iceoryx2Error> {
    let base = iceoryx2_base_dir();
    let mut dead = std::collections::BTreeSet::new();
    match std::fs::read_dir(&base) {
        Ok(entries) => {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if parse_run_id(&name).is_some_and(|pid| !process_alive(pid)) {
                    dead.insert(name);
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => {
            return Err(Iceoryx2Error::Io {
                what: "read directory",
                path: base,
                reason: e.to_string(),
            })
        }
    }
    // Objects in /dev/shm of dead runs, also of runs whose directory is gone already; only this user's.
    // SAFETY: getuid cannot fail and touches no memory.
    let uid = unsafe { libc::getuid() };
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        use std::os::unix::fs::MetadataExt;
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some((id, _)) = name.strip_prefix("dl").and_then(|r| r.split_once('_')) else {
                continue;
            };
            let mine = e.metadata().is_ok_and(|m| m.uid() == uid);
            if mine && parse_run_id(id).is_some_and(|pid| !process_alive(pid)) {
                dead.insert(id.to_string());
            }
        }
    }
    let mut removed = vec![];
    for id in dead {
        removed.extend(remove_run(&id)?);
    }
    removed.sort();
    Ok(removed)
}

/// What crosses the link: the frame, as iceoryx2's payload type.
#[repr(transparent)]
#[derive(Clone, Copy)]
struct Wire<T>(Frame<T>);

impl<T> fmt::Debug for Wire<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Frame {{ seq: {}, .. }}", self.0.seq)
    }
}

// SAFETY: `Wire<T>` is a `Frame<T>`: three u64 and a `T`, no pointer of its own. Between processes the
// public constructors (`Iceoryx2Link`, `iceoryx2_tx`, `iceoryx2_rx`) take only `T: Plain` (every bit
// pattern valid, no pointer, the same layout in both processes, which run the same binary; iceoryx2
// checks the type's name, size and alignment when a service is opened). The in-process links of
// `link(LinkKind::Iceoryx2, ..)` (any `Copy` type) are services of this process's own run, named with a
// counter only this process hands out, so only this address space ever reads them.
unsafe impl<T: Copy + Send + 'static> ZeroCopySend for Wire<T> {}

type Factory<T> = PortFactory<ipc::Service, Wire<T>, ()>;

fn builder_settings<T: Copy + Send + 'static>(
    node: &Node<ipc::Service>,
    service: &ServiceName,
    capacity: usize,
) -> iceoryx2::service::builder::publish_subscribe::Builder<Wire<T>, (), ipc::Service> {
    node.service_builder(service)
        .publish_subscribe::<Wire<T>>()
        .enable_safe_overflow(false)
        .subscriber_max_buffer_size(capacity)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .max_publishers(1)
        .max_subscribers(1)
}

fn check_capacity(name: &str, capacity: usize) -> Result<(), Iceoryx2Error> {
    if capacity == 0 || capacity > MAX_CAPACITY {
        return Err(Iceoryx2Error::Capacity {
            name: name.to_string(),
            capacity,
            max: MAX_CAPACITY,
        });
    }
    Ok(())
}

/// A half's view of its peer: attached now, or seen attached before and gone now. A half sees its peer
/// when it opens after it, when a frame passes between them, or when `is_abandoned` is asked while the
/// peer is attached; before that, a peer that is not there is one that has not come yet.
struct Peer {
    seen: Cell<bool>,
}

impl Peer {
    fn new(count: usize) -> Self {
        Peer {
            seen: Cell::new(count > 0),
        }
    }

    fn gone(&self, count: usize) -> bool {
        if count > 0 {
            self.seen.set(true);
            false
        } else {
            self.seen.get()
        }
    }
}

/// The sending port: a node, the service and the publisher (dropped in that order: the publisher
/// first).
struct IoxTxPort<T: Copy + Send + 'static> {
    publisher: Publisher<ipc::Service, Wire<T>, ()>,
    service: Factory<T>,
    _node: Node<ipc::Service>,
    peer: Peer,
}

/// The receiving port, as [`IoxTxPort`].
struct IoxRxPort<T: Copy + Send + 'static> {
    subscriber: Subscriber<ipc::Service, Wire<T>, ()>,
    service: Factory<T>,
    _node: Node<ipc::Service>,
    peer: Peer,
}

// SAFETY: iceoryx2's `ipc::Service` keeps each port's shared state in an `Rc` (its single-threaded
// policy), which is why its ports are not `Send`. Every clone of those `Rc`s lives inside this struct
// (the publisher, the service and the node it was made from; a sample holds one only inside
// `IoxTxPort::send`), so moving the struct to another thread moves every clone at once and no two
// threads ever touch the counts. The struct is not `Sync`. Nothing in iceoryx2's ports is tied to the
// thread that made them (file locks are per process; no thread-local state).
unsafe impl<T: Copy + Send + 'static> Send for IoxTxPort<T> {}
// SAFETY: as for `IoxTxPort`: every `Rc` clone lives in the struct (a received sample's only inside
// `IoxRxPort::pop`).
unsafe impl<T: Copy + Send + 'static> Send for IoxRxPort<T> {}

/// The sending half of an iceoryx2 link, as [`crate::Tx`] holds it.
pub(crate) trait IoxSend<T>: Send {
    /// Sends `frame`; gives it back when no subscriber took it (its queue full, or none attached).
    fn send(&mut self, frame: Frame<T>) -> Result<(), Frame<T>>;
    /// The subscriber was attached and is gone.
    fn peer_gone(&self) -> bool;
}

/// The receiving half of an iceoryx2 link, as [`crate::Rx`] holds it.
pub(crate) trait IoxRecv<T>: Send {
    /// The oldest frame, if any.
    fn pop(&mut self) -> Option<Frame<T>>;
    /// The publisher was attached and is gone.
    fn peer_gone(&self) -> bool;
}

impl<T: Copy + Send + 'static> IoxSend<T> for IoxTxPort<T> {
    #[inline]
    fn send(&mut self, frame: Frame<T>) -> Result<(), Frame<T>> {
        match self.publisher.send_copy(Wire(frame)) {
            Ok(n) if n > 0 => {
                self.peer.seen.set(true);
                Ok(())
            }
            _ => Err(frame),
        }
    }

    #[inline]
    fn peer_gone(&self) -> bool {
        self.peer
            .gone(self.service.dynamic_config().number_of_subscribers())
    }
}

impl<T: Copy + Send + 'static> IoxRecv<T> for IoxRxPort<T> {
    #[inline]
    fn pop(&mut self) -> Option<Frame<T>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                let w: Wire<T> = *sample.payload();
                drop(sample);
                self.peer.seen.set(true);
                Some(w.0)
            }
            _ => None,
        }
    }

    #[inline]
    fn peer_gone(&self) -> bool {
        self.peer
            .gone(self.service.dynamic_config().number_of_publishers())
    }
}

fn open_service<T: Copy + Send + 'static>(
    run: &Iceoryx2Run,
    service: &str,
    capacity: usize,
    name: &str,
) -> Result<(Node<ipc::Service>, Factory<T>), Iceoryx2Error> {
    check_capacity(name, capacity)?;
    let node = run.node(name)?;
    let sname = run.service_name(service)?;
    let factory = builder_settings::<T>(&node, &sname, capacity)
        .open()
        .map_err(|e| iox_err(name, "open service", e))?;
    Ok((node, factory))
}

/// Opens the publisher of `service` in `run`.
pub(crate) fn tx_port<T: Copy + Send + 'static>(
    run: &Iceoryx2Run,
    service: &str,
    capacity: usize,
    name: &str,
) -> Result<Box<dyn IoxSend<T>>, Iceoryx2Error> {
    let (node, factory) = open_service::<T>(run, service, capacity, name)?;
    let publisher = factory
        .publisher_builder()
        .max_loaned_samples(1)
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| iox_err(name, "publisher", e))?;
    let peer = Peer::new(factory.dynamic_config().number_of_subscribers());
    let port = IoxTxPort {
        publisher,
        service: factory,
        _node: node,
        peer,
    };
    Ok(Box::new(port))
}

/// Opens the subscriber of `service` in `run`.
pub(crate) fn rx_port<T: Copy + Send + 'static>(
    run: &Iceoryx2Run,
    service: &str,
    capacity: usize,
    name: &str,
) -> Result<Box<dyn IoxRecv<T>>, Iceoryx2Error> {
    let (node, factory) = open_service::<T>(run, service, capacity, name)?;
    let subscriber = factory
        .subscriber_builder()
        .buffer_size(capacity)
        .create()
        .map_err(|e| iox_err(name, "subscriber", e))?;
    let peer = Peer::new(factory.dynamic_config().number_of_publishers());
    let port = IoxRxPort {
        subscriber,
        service: factory,
        _node: node,
        peer,
    };
    Ok(Box::new(port))
}

/// An iceoryx2 link as its creator holds it: the service, which lives while this or a half does. The
/// parent creates it, passes the run's id, the link's `service` name and capacity to the children, and
/// each opens its half ([`crate::iceoryx2_tx`], [`crate::iceoryx2_rx`]; or [`Iceoryx2Link::tx`], [`Iceoryx2Link::rx`]
/// in this process).
pub struct Iceoryx2Link<T: Plain> {
    service: Factory<T>,
    _node: Node<ipc::Service>,
    run: Iceoryx2Run,
    name: String,
    capacity: usize,
}

impl<T: Plain> fmt::Debug for Iceoryx2Link<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Iceoryx2Link")
            .field("run", &self.run.id)
            .field("service", &self.name)
            .field("capacity", &self.capacity)
            .finish()
    }
}

impl<T: Plain> Iceoryx2Link<T> {
    /// Creates the service `service` of `run` for `Frame<T>` and `capacity` frames: one publisher, one
    /// subscriber, a queue of `capacity`, no history, safe overflow off.
    ///
    /// # Errors
    /// [`Iceoryx2Error::Capacity`] for 0 or above [`crate::MAX_CAPACITY`]; [`Iceoryx2Error::Iceoryx2`] when
    /// the service exists already or iceoryx2 cannot make it (too little shared memory among them).
    pub fn create(
        run: &Iceoryx2Run,
        service: &str,
        capacity: usize,
    ) -> Result<Self, Iceoryx2Error> {
        check_capacity(service, capacity)?;
        let node = run.node(service)?;
        let sname = run.service_name(service)?;
        let factory = builder_settings::<T>(&node, &sname, capacity)
            .create()
            .map_err(|e| iox_err(service, "create service", e))?;
        Ok(Iceoryx2Link {
            service: factory,
            _node: node,
            run: run.clone(),
            name: service.to_string(),
            capacity,
        })
    }

    /// The service's name inside the run, as given to [`Iceoryx2Link::create`].
    pub fn service(&self) -> &str {
        &self.name
    }

    /// The capacity (frames).
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// How many publishers (0 or 1) the service has now, dead processes' included until
    /// [`Iceoryx2Run::clean_up_dead_processes`] removes them.
    pub fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// How many subscribers (0 or 1) the service has now; as [`Iceoryx2Link::publishers`].
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// The run the link belongs to.
    pub fn run(&self) -> &Iceoryx2Run {
        &self.run
    }
}

impl Clone for Iceoryx2Run {
    /// The same run, not its owner (its drop removes nothing).
    fn clone(&self) -> Self {
        Iceoryx2Run {
            id: self.id.clone(),
            dir: self.dir.clone(),
            config: self.config.clone(),
            owner: false,
        }
    }
}

/// This process's own run, for the in-process links of `link(LinkKind::Iceoryx2, ..)`.
static LOCAL_RUN: OnceLock<Result<Iceoryx2Run, Iceoryx2Error>> = OnceLock::new();

/// At exit: removes the local run's files when no link of it is left (a static is never dropped).
extern "C" fn remove_local_run() {
    if let Some(Ok(run)) = LOCAL_RUN.get() {
        if dir_is_empty(&run.dir.join("nodes")) {
            let _ = remove_run(&run.id);
        }
    }
}

fn local_run() -> Result<&'static Iceoryx2Run, Iceoryx2Error> {
    LOCAL_RUN
        .get_or_init(|| {
            // What runs of processes before this one left (killed, or links alive at exit).
            let _ = remove_dead_runs();
            let run = Iceoryx2Run::new()?;
            // SAFETY: registers a plain function with no arguments, which touches only the static.
            unsafe { libc::atexit(remove_local_run) };
            Ok(run)
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// Both halves of a new in-process iceoryx2 link (between threads of this process).
#[allow(clippy::type_complexity)]
pub(crate) fn pair<T: Copy + Send + 'static>(
    capacity: usize,
    name: &str,
) -> Result<(Box<dyn IoxSend<T>>, Box<dyn IoxRecv<T>>), Iceoryx2Error> {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let run = local_run()?;
    check_capacity(name, capacity)?;
    let service = format!("local-{}", NEXT.fetch_add(1, Ordering::Relaxed));
    let node = run.node(name)?;
    let sname = run.service_name(&service)?;
    let factory = builder_settings::<T>(&node, &sname, capacity)
        .create()
        .map_err(|e| iox_err(name, "create service", e))?;
    let tx = tx_port::<T>(run, &service, capacity, name)?;
    let rx = rx_port::<T>(run, &service, capacity, name)?;
    // The halves hold the service; the creator's node and factory may go.
    drop((factory, node));
    // Each half has seen the other: the receiver opened after the sender, and the sender sees it now.
    let _ = tx.peer_gone();
    Ok((tx, rx))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_open_to_others_is_refused_naming_it() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("deltaloop-iox-open-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = make_private_dir(&dir).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("mode 777") && msg.contains("mode 700"),
            "{msg}"
        );
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        make_private_dir(&dir).unwrap();
        std::fs::remove_dir(&dir).unwrap();
    }

    #[test]
    fn run_ids_parse_and_refuse() {
        assert_eq!(parse_run_id("123x0123456789abcdef"), Some(123));
        for bad in [
            "",
            "x",
            "123",
            "123x",
            "123x0123",
            "a23x0123456789abcdef",
            "123x0123456789abcdeg",
        ] {
            assert_eq!(parse_run_id(bad), None, "{bad}");
            assert!(matches!(
                Iceoryx2Run::join(bad),
                Err(Iceoryx2Error::RunId { .. })
            ));
        }
    }
}
