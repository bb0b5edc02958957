//! Placements: which worker (pinned thread) runs which nodes, on which core.
//!
//! A placement is a preset name or a spec: workers separated by `/`, the nodes of one worker by `+`,
//! optionally `@CORE` after a worker to pin it to that core id. A worker steps its nodes in data-flow order
//! (plant, encoder, control, dac), whatever the order they are written in: `dac+plant` and `plant+dac` are
//! the same worker.
//!
//! A worker on another host (`--isolation process`, real time): `%host=ADDR:PORT` after its core,
//! `control@1%host=10.0.0.2:7000`, where a `deltaloop worker --listen 10.0.0.2:7000` serves it
//! (docs/runtime.md, "Across hosts"). The address is an IP address and a port (`[::1]:7000` for IPv6; no
//! host names: nothing is looked up), the core is the remote host's and must be given. Refused by name:
//! `%` without `host=`, a host without `@CORE`, two workers at one address, and (before the run,
//! [`Placement::check_hosts`]) a host on a thread run, in lockstep, with a spinning wait, or named by a
//! `kill:`/`hang:` injection.
//!
//! | preset       | spec                          |
//! |--------------|-------------------------------|
//! | `sequential` | `plant+encoder+control+dac`   |
//! | `io-control` | `plant+encoder+dac/control`   |
//! | `split`      | `plant+encoder/control+dac`   |

use std::fmt;
use std::net::SocketAddr;

use deltaloop_number::cut;

/// The four nodes of the loop.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub enum NodeId {
    /// The simulated robot with its encoders and D/A latch.
    Plant,
    /// Board 2: encoder decoding and the state-variable filter.
    Encoder,
    /// Board 1: trajectory, feedforward and the control law.
    Control,
    /// Board 3: D/A output.
    Dac,
}

impl NodeId {
    /// All nodes in data-flow order.
    pub const ALL: [NodeId; 4] = [NodeId::Plant, NodeId::Encoder, NodeId::Control, NodeId::Dac];

    /// The node's name in specs and reports.
    pub fn name(self) -> &'static str {
        match self {
            NodeId::Plant => "plant",
            NodeId::Encoder => "encoder",
            NodeId::Control => "control",
            NodeId::Dac => "dac",
        }
    }

    /// Position in the data flow (plant 0 .. dac 3).
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A name that is not a node's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown node '{}': nodes are plant, encoder, control, dac", cut(.0))]
pub struct UnknownNode(pub String);

impl std::str::FromStr for NodeId {
    type Err = UnknownNode;
    /// `plant`, `encoder`, `control` or `dac` ([`NodeId::name`]).
    fn from_str(s: &str) -> Result<NodeId, UnknownNode> {
        NodeId::ALL
            .into_iter()
            .find(|n| n.name() == s)
            .ok_or_else(|| UnknownNode(s.to_string()))
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a placement spec is not valid.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlacementError {
    /// An empty spec, worker or node name.
    #[error("placement '{}': empty {what}", cut(.spec))]
    Empty {
        /// The spec given.
        spec: String,
        /// What is empty.
        what: &'static str,
    },
    /// A node name that is not one of plant, encoder, control, dac.
    #[error("placement '{}': unknown node '{}' (nodes are plant, encoder, control, dac; presets are sequential, io-control, split)", cut(.spec), cut(.name))]
    UnknownNode {
        /// The spec given.
        spec: String,
        /// The bad name.
        name: String,
    },
    /// A node placed twice.
    #[error("placement '{}': node '{node}' is placed twice", cut(.spec))]
    Duplicate {
        /// The spec given.
        spec: String,
        /// The node.
        node: NodeId,
    },
    /// A node not placed.
    #[error("placement '{}': node '{node}' is not placed (every one of plant, encoder, control, dac must be)", cut(.spec))]
    Missing {
        /// The spec given.
        spec: String,
        /// The node.
        node: NodeId,
    },
    /// `@CORE` that is not a number.
    #[error("placement '{}': core '{}' is not a core number", cut(.spec), cut(.core))]
    BadCore {
        /// The spec given.
        spec: String,
        /// The text after `@`.
        core: String,
    },
    /// A core the process may not run on.
    #[error("placement '{}': worker {worker} asks for core {core}, but this process may only run on cores {allowed:?}", cut(.spec))]
    CoreNotAllowed {
        /// The spec given.
        spec: String,
        /// Worker index.
        worker: usize,
        /// The core asked for.
        core: usize,
        /// The process's allowed cores.
        allowed: Vec<usize>,
    },
    /// Two workers pinned to the same core: both spin, so they would starve each other.
    #[error("placement '{}': workers {first} and {second} are both pinned to core {core}; spinning workers need a core each", cut(.spec))]
    SharedCore {
        /// The spec given.
        spec: String,
        /// First worker.
        first: usize,
        /// Second worker.
        second: usize,
        /// The core.
        core: usize,
    },
    /// Text after `%` that is not `host=ADDR:PORT`.
    #[error("placement '{}': '%{}' after worker {worker} is not a host: the suffix is %host=ADDR:PORT (control@1%host=10.0.0.2:7000)", cut(.spec), cut(.suffix))]
    BadSuffix {
        /// The spec given.
        spec: String,
        /// Worker index.
        worker: usize,
        /// The text after `%`.
        suffix: String,
    },
    /// `host=` with no IP address and port, or port 0.
    #[error("placement '{}': host '{}' of worker {worker} is not an IP address and a port above 0 (10.0.0.2:7000, [::1]:7000; host names are not looked up)", cut(.spec), cut(.host))]
    BadHost {
        /// The spec given.
        spec: String,
        /// Worker index.
        worker: usize,
        /// The text after `host=`.
        host: String,
    },
    /// A worker on another host without `@CORE`.
    #[error("placement '{}': worker {worker} on host {host} names no core: a remote worker's core is its host's and must be given (control@1%host={host})", cut(.spec))]
    HostNeedsCore {
        /// The spec given.
        spec: String,
        /// Worker index.
        worker: usize,
        /// Its host.
        host: SocketAddr,
    },
    /// Two workers at one address (one listener serves one worker of a run).
    #[error("placement '{}': workers {first} and {second} are both at host {host}: a `worker --listen` serves one worker of a run, give each its own address", cut(.spec))]
    SameHost {
        /// The spec given.
        spec: String,
        /// First worker.
        first: usize,
        /// Second worker.
        second: usize,
        /// The address.
        host: SocketAddr,
    },
    /// A worker on another host in a run that cannot have one.
    #[error("placement '{}': worker {worker} is on host {host}, which {why}", cut(.spec))]
    HostRefused {
        /// The spec given.
        spec: String,
        /// Worker index.
        worker: usize,
        /// Its host.
        host: SocketAddr,
        /// Why the run cannot have it.
        why: &'static str,
    },
    /// More workers than allowed cores.
    #[error("placement '{}' has {workers} workers but this process may only run on {cores} cores {allowed:?}", cut(.spec))]
    TooManyWorkers {
        /// The spec given.
        spec: String,
        /// Workers asked for.
        workers: usize,
        /// Cores available.
        cores: usize,
        /// The allowed cores.
        allowed: Vec<usize>,
    },
}

/// One worker: the nodes it runs, and the core it asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerSpec {
    /// Its nodes, in the order written (it steps them in data-flow order).
    pub nodes: Vec<NodeId>,
    /// Core id asked for with `@CORE`, if any (on its host, for a remote worker).
    pub core: Option<usize>,
    /// The address of the `deltaloop worker --listen` that runs it on another host (`%host=ADDR:PORT`);
    /// `None` for a worker of this host.
    pub host: Option<SocketAddr>,
}

/// A placement of the four nodes onto workers. Read from its text ([`std::str::FromStr`], serde: a
/// scenario's `loop.placement` is parsed once, when the file is read) and written back as that text.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Placement {
    /// The text it was parsed from (preset name or spec).
    pub name: String,
    /// The workers.
    pub workers: Vec<WorkerSpec>,
}

impl Placement {
    /// The presets, by name, with their specs.
    pub const PRESETS: [(&'static str, &'static str); 3] = [
        ("sequential", "plant+encoder+control+dac"),
        ("io-control", "plant+encoder+dac/control"),
        ("split", "plant+encoder/control+dac"),
    ];

    /// Parses a preset name or a spec.
    ///
    /// # Errors
    /// [`PlacementError`] naming the bad part.
    pub fn parse(text: &str) -> Result<Placement, PlacementError> {
        let text = text.trim();
        let spec = Self::PRESETS
            .iter()
            .find(|(name, _)| *name == text)
            .map(|(_, spec)| *spec)
            .unwrap_or(text);
        if spec.is_empty() {
            return Err(PlacementError::Empty {
                spec: text.into(),
                what: "spec",
            });
        }
        let mut workers = Vec::new();
        let mut seen = [false; 4];
        for (index, worker) in spec.split('/').enumerate() {
            let (worker, host) = match worker.split_once('%') {
                Some((w, suffix)) => (w, Some(Self::parse_host(text, index, suffix.trim())?)),
                None => (worker, None),
            };
            let (nodes_text, core) = match worker.split_once('@') {
                Some((n, c)) => {
                    let c = c.trim();
                    let core = c.parse::<usize>().map_err(|_| PlacementError::BadCore {
                        spec: text.into(),
                        core: c.into(),
                    })?;
                    (n, Some(core))
                }
                None => (worker, None),
            };
            if nodes_text.trim().is_empty() {
                return Err(PlacementError::Empty {
                    spec: text.into(),
                    what: "worker",
                });
            }
            let mut nodes = Vec::new();
            for name in nodes_text.split('+') {
                let name = name.trim();
                if name.is_empty() {
                    return Err(PlacementError::Empty {
                        spec: text.into(),
                        what: "node name",
                    });
                }
                let node = name
                    .parse::<NodeId>()
                    .map_err(|_| PlacementError::UnknownNode {
                        spec: text.into(),
                        name: name.into(),
                    })?;
                if std::mem::replace(&mut seen[node.index()], true) {
                    return Err(PlacementError::Duplicate {
                        spec: text.into(),
                        node,
                    });
                }
                nodes.push(node);
            }
            if let (Some(host), None) = (host, core) {
                return Err(PlacementError::HostNeedsCore {
                    spec: text.into(),
                    worker: index,
                    host,
                });
            }
            if let Some(host) = host {
                let w: &Vec<WorkerSpec> = &workers;
                if let Some(first) = w.iter().position(|o| o.host == Some(host)) {
                    return Err(PlacementError::SameHost {
                        spec: text.into(),
                        first,
                        second: index,
                        host,
                    });
                }
            }
            workers.push(WorkerSpec { nodes, core, host });
        }
        if let Some(node) = NodeId::ALL.into_iter().find(|n| !seen[n.index()]) {
            return Err(PlacementError::Missing {
                spec: text.into(),
                node,
            });
        }
        Ok(Placement {
            name: text.into(),
            workers,
        })
    }

    /// `host=ADDR:PORT` (the text after a worker's `%`).
    fn parse_host(spec: &str, worker: usize, suffix: &str) -> Result<SocketAddr, PlacementError> {
        let Some(host) = suffix.strip_prefix("host=") else {
            return Err(PlacementError::BadSuffix {
                spec: spec.into(),
                worker,
                suffix: suffix.into(),
            });
        };
        match host.trim().parse::<SocketAddr>() {
            Ok(a) if a.port() != 0 => Ok(a),
            _ => Err(PlacementError::BadHost {
                spec: spec.into(),
                worker,
                host: host.into(),
            }),
        }
    }

    /// The workers on other hosts (`%host=`), with their indices.
    pub fn remote_workers(&self) -> impl Iterator<Item = (usize, SocketAddr)> + '_ {
        self.workers
            .iter()
            .enumerate()
            .filter_map(|(i, w)| w.host.map(|h| (i, h)))
    }

    /// The checks a run with workers on other hosts makes before it starts: a host needs `--isolation
    /// process` (`process`), real time (`lockstep` false: the lockstep waits share memory), a wait that
    /// sleeps (`spins` false: a spinning worker, SCHED_FIFO or not, keeps the kernel's network softirqs
    /// off its core; `--wait hybrid` or `sleep`), and no `kill:`/`hang:` injection on its nodes
    /// (`signalled`: the signal would reach the local proxy, not the remote process).
    ///
    /// # Errors
    /// [`PlacementError::HostRefused`], naming the worker, its host and why.
    pub fn check_hosts(
        &self,
        process: bool,
        lockstep: bool,
        spins: bool,
        signalled: &[NodeId],
    ) -> Result<(), PlacementError> {
        for (worker, host) in self.remote_workers() {
            let signal = signalled
                .iter()
                .any(|n| self.workers[worker].nodes.contains(n));
            let why = if !process {
                "needs --isolation process (a thread run has no worker on another host)"
            } else if lockstep {
                "needs --mode realtime (the lockstep waits share memory between the workers)"
            } else if spins {
                "needs a wait that sleeps (--wait hybrid or sleep): a spinning worker keeps the kernel's \
                 network softirqs off its core"
            } else if signal {
                "cannot take a kill: or hang: injection (the signal would reach its local proxy, not the \
                 remote process)"
            } else {
                continue;
            };
            return Err(PlacementError::HostRefused {
                spec: self.name.clone(),
                worker,
                host,
                why,
            });
        }
        Ok(())
    }

    /// The `sequential` preset: one worker runs every node.
    pub fn sequential() -> Placement {
        Placement {
            name: "sequential".into(),
            workers: vec![WorkerSpec {
                nodes: NodeId::ALL.to_vec(),
                core: None,
                host: None,
            }],
        }
    }

    /// The `io-control` preset: the plant and the I/O boards on one worker, the control board on another.
    pub fn io_control() -> Placement {
        Placement {
            name: "io-control".into(),
            workers: vec![
                WorkerSpec {
                    nodes: vec![NodeId::Plant, NodeId::Encoder, NodeId::Dac],
                    core: None,
                    host: None,
                },
                WorkerSpec {
                    nodes: vec![NodeId::Control],
                    core: None,
                    host: None,
                },
            ],
        }
    }

    /// The cores the workers get on a process allowed to run on `allowed` (sorted core ids): a worker's
    /// `@CORE` if given (it must be allowed), else the allowed cores in order, skipping those asked for.
    /// A worker on another host keeps its `@CORE` (its host's, checked there) and takes none of these.
    ///
    /// # Errors
    /// [`PlacementError::CoreNotAllowed`], [`PlacementError::SharedCore`] or
    /// [`PlacementError::TooManyWorkers`].
    pub fn assign_cores(&self, allowed: &[usize]) -> Result<Vec<usize>, PlacementError> {
        let local = self.workers.iter().filter(|w| w.host.is_none()).count();
        if local > allowed.len() {
            return Err(PlacementError::TooManyWorkers {
                spec: self.name.clone(),
                workers: local,
                cores: allowed.len(),
                allowed: allowed.to_vec(),
            });
        }
        let mut cores: Vec<Option<usize>> = Vec::with_capacity(self.workers.len());
        for (i, w) in self.workers.iter().enumerate() {
            if w.host.is_some() {
                cores.push(None);
                continue;
            }
            if let Some(c) = w.core {
                if !allowed.contains(&c) {
                    return Err(PlacementError::CoreNotAllowed {
                        spec: self.name.clone(),
                        worker: i,
                        core: c,
                        allowed: allowed.to_vec(),
                    });
                }
                if let Some(first) = cores.iter().position(|&o| o == Some(c)) {
                    return Err(PlacementError::SharedCore {
                        spec: self.name.clone(),
                        first,
                        second: i,
                        core: c,
                    });
                }
            }
            cores.push(w.core);
        }
        let asked = cores.clone();
        let mut free = allowed
            .iter()
            .copied()
            .filter(|c| !asked.contains(&Some(*c)));
        Ok(cores
            .into_iter()
            .zip(&self.workers)
            .map(|(c, w)| match w.host {
                Some(_) => w.core.unwrap_or_default(),
                None => {
                    c.unwrap_or_else(|| free.next().expect("checked: no more workers than cores"))
                }
            })
            .collect())
    }

    /// The worker that runs `node` (the first that lists it); `None` if none does (a placement built by
    /// hand rather than parsed).
    pub fn worker_of(&self, node: NodeId) -> Option<usize> {
        self.workers.iter().position(|w| w.nodes.contains(&node))
    }

    /// The spec form (`plant+encoder/control+dac@1`).
    pub fn spec(&self) -> String {
        self.workers
            .iter()
            .map(|w| {
                let nodes: Vec<_> = w.nodes.iter().map(|n| n.name()).collect();
                let at = match w.core {
                    Some(c) => format!("{}@{c}", nodes.join("+")),
                    None => nodes.join("+"),
                };
                match w.host {
                    Some(h) => format!("{at}%host={h}"),
                    None => at,
                }
            })
            .collect::<Vec<_>>()
            .join("/")
    }
}

impl std::str::FromStr for Placement {
    type Err = PlacementError;
    /// [`Placement::parse`].
    fn from_str(s: &str) -> Result<Placement, PlacementError> {
        Placement::parse(s)
    }
}

impl TryFrom<String> for Placement {
    type Error = PlacementError;
    fn try_from(s: String) -> Result<Placement, PlacementError> {
        Placement::parse(&s)
    }
}

impl From<Placement> for String {
    /// The text it was parsed from.
    fn from(p: Placement) -> String {
        p.name
    }
}

/// The text it was parsed from (preset name or spec).
impl fmt::Display for Placement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use NodeId::*;

    #[test]
    fn presets_parse_to_their_specs() {
        let p = Placement::parse("io-control").unwrap();
        assert_eq!(p.workers.len(), 2);
        assert_eq!(p.workers[0].nodes, vec![Plant, Encoder, Dac]);
        assert_eq!(p.workers[1].nodes, vec![Control]);
        assert_eq!(
            Placement::parse("split").unwrap().spec(),
            "plant+encoder/control+dac"
        );
        assert_eq!(Placement::parse("sequential").unwrap().workers.len(), 1);
    }

    #[test]
    fn presets_built_by_hand_are_the_parsed_ones() {
        assert_eq!(
            Placement::sequential(),
            Placement::parse("sequential").unwrap()
        );
        assert_eq!(
            Placement::io_control(),
            Placement::parse("io-control").unwrap()
        );
        let p: Placement = "split".parse().unwrap();
        assert_eq!(p.to_string(), "split");
    }

    #[test]
    fn spec_with_cores() {
        let p = Placement::parse("plant+encoder@1/control+dac@0").unwrap();
        assert_eq!(p.assign_cores(&[0, 1]).unwrap(), vec![1, 0]);
        let p = Placement::parse("plant+encoder/control+dac@0").unwrap();
        assert_eq!(p.assign_cores(&[0, 1]).unwrap(), vec![1, 0]);
    }

    #[test]
    fn bad_specs_name_the_problem() {
        let e = Placement::parse("plant+encoder/control").unwrap_err();
        assert!(e.to_string().contains("'dac' is not placed"), "{e}");
        let e = Placement::parse("plant+encoder+dac/control+plant").unwrap_err();
        assert!(e.to_string().contains("'plant' is placed twice"), "{e}");
        let e = Placement::parse("plant+encoder+dac/contrl").unwrap_err();
        assert!(e.to_string().contains("unknown node 'contrl'"), "{e}");
        let e = Placement::parse("plant+encoder+dac@x/control").unwrap_err();
        assert!(e.to_string().contains("core 'x'"), "{e}");
        let e = Placement::parse("plant+encoder+dac@7/control")
            .unwrap()
            .assign_cores(&[0, 1])
            .unwrap_err();
        assert!(
            e.to_string().contains("core 7") && e.to_string().contains("[0, 1]"),
            "{e}"
        );
        let e = Placement::parse("plant/encoder/control/dac")
            .unwrap()
            .assign_cores(&[0, 1])
            .unwrap_err();
        assert!(e.to_string().contains("4 workers"), "{e}");
        let e = Placement::parse("plant+encoder@1/control+dac@1")
            .unwrap()
            .assign_cores(&[0, 1])
            .unwrap_err();
        assert!(e.to_string().contains("both pinned to core 1"), "{e}");
    }

    #[test]
    fn hosts_parse_and_are_written_back() {
        let p = Placement::parse("plant+encoder+dac@0/control@1%host=10.0.0.2:7000").unwrap();
        assert_eq!(p.workers[1].host, Some("10.0.0.2:7000".parse().unwrap()));
        assert_eq!(p.workers[0].host, None);
        assert_eq!(p.spec(), "plant+encoder+dac@0/control@1%host=10.0.0.2:7000");
        assert_eq!(p.remote_workers().collect::<Vec<_>>().len(), 1);
        // the remote worker's core is its host's: it takes none of these, and clashes with none
        assert_eq!(p.assign_cores(&[0]).unwrap(), vec![0, 1]);
        let v6 = Placement::parse("plant+encoder+control+dac@3%host=[::1]:7000").unwrap();
        assert_eq!(v6.spec(), "plant+encoder+control+dac@3%host=[::1]:7000");
        assert_eq!(v6.assign_cores(&[0, 1]).unwrap(), vec![3]);
    }

    #[test]
    fn ambiguous_host_forms_are_refused_by_name() {
        let e = Placement::parse("plant+encoder+dac@0/control@1%10.0.0.2:7000").unwrap_err();
        assert!(e.to_string().contains("'%10.0.0.2:7000'"), "{e}");
        let e = Placement::parse("plant+encoder+dac@0/control@1%host=box:7000").unwrap_err();
        assert!(e.to_string().contains("host 'box:7000'"), "{e}");
        let e = Placement::parse("plant+encoder+dac@0/control@1%host=10.0.0.2:0").unwrap_err();
        assert!(e.to_string().contains("host '10.0.0.2:0'"), "{e}");
        let e = Placement::parse("plant+encoder+dac@0/control%host=10.0.0.2:7000").unwrap_err();
        assert!(e.to_string().contains("names no core"), "{e}");
        let e =
            Placement::parse("plant+encoder@0%host=10.0.0.2:7000/control+dac@1%host=10.0.0.2:7000")
                .unwrap_err();
        assert!(e.to_string().contains("both at host 10.0.0.2:7000"), "{e}");
        let p = Placement::parse("plant+encoder+dac@0/control@1%host=10.0.0.2:7000").unwrap();
        let e = p.check_hosts(false, false, false, &[]).unwrap_err();
        assert!(e.to_string().contains("--isolation process"), "{e}");
        let e = p.check_hosts(true, true, false, &[]).unwrap_err();
        assert!(e.to_string().contains("lockstep"), "{e}");
        let e = p.check_hosts(true, false, true, &[]).unwrap_err();
        assert!(e.to_string().contains("--wait hybrid"), "{e}");
        let e = p.check_hosts(true, false, false, &[Control]).unwrap_err();
        assert!(e.to_string().contains("kill: or hang:"), "{e}");
        p.check_hosts(true, false, false, &[Plant]).unwrap();
        Placement::parse("io-control")
            .unwrap()
            .check_hosts(false, true, true, &[Control])
            .unwrap();
    }
}
