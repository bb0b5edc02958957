//! Placements: which worker (pinned thread) runs which nodes, on which core.
//!
//! A placement is a preset name or a spec: workers separated by `/`, the nodes of one worker by `+`,
//! optionally `@CORE` after a worker to pin it to that core id. A worker steps its nodes in data-flow order
//! (plant, encoder, control, dac), whatever the order they are written in: `dac+plant` and `plant+dac` are
//! the same worker.
//!
//! | preset       | spec                          |
//! |--------------|-------------------------------|
//! | `sequential` | `plant+encoder+control+dac`   |
//! | `io-control` | `plant+encoder+dac/control`   |
//! | `split`      | `plant+encoder/control+dac`   |

use std::fmt;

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
    /// Core id asked for with `@CORE`, if any.
    pub core: Option<usize>,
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
        for worker in spec.split('/') {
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
            workers.push(WorkerSpec { nodes, core });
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

    /// The `sequential` preset: one worker runs every node.
    pub fn sequential() -> Placement {
        Placement {
            name: "sequential".into(),
            workers: vec![WorkerSpec {
                nodes: NodeId::ALL.to_vec(),
                core: None,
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
                },
                WorkerSpec {
                    nodes: vec![NodeId::Control],
                    core: None,
                },
            ],
        }
    }

    /// The cores the workers get on a process allowed to run on `allowed` (sorted core ids): a worker's
    /// `@CORE` if given (it must be allowed), else the allowed cores in order, skipping those asked for.
    ///
    /// # Errors
    /// [`PlacementError::CoreNotAllowed`], [`PlacementError::SharedCore`] or
    /// [`PlacementError::TooManyWorkers`].
    pub fn assign_cores(&self, allowed: &[usize]) -> Result<Vec<usize>, PlacementError> {
        if self.workers.len() > allowed.len() {
            return Err(PlacementError::TooManyWorkers {
                spec: self.name.clone(),
                workers: self.workers.len(),
                cores: allowed.len(),
                allowed: allowed.to_vec(),
            });
        }
        let mut cores: Vec<Option<usize>> = Vec::with_capacity(self.workers.len());
        for (i, w) in self.workers.iter().enumerate() {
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
            .map(|c| c.unwrap_or_else(|| free.next().expect("checked: no more workers than cores")))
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
                match w.core {
                    Some(c) => format!("{}@{c}", nodes.join("+")),
                    None => nodes.join("+"),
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
}
