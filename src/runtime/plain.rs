//! The plain single-threaded loop over the same nodes: no links, no workers, no clock. It is the reference
//! the lockstep runtime must equal bit for bit under every placement, and the sequential baseline of the
//! benchmarks.

use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::node::{Node, Tick};
use deltaloop_sim::delta::{Interval, Latch};

use super::Policy;
use crate::runtime::account::trace::{Trace, TraceRow};
use crate::runtime::Nodes;

/// What the plain loop produced.
#[derive(Debug, Clone)]
pub struct PlainResult {
    /// One row per period in which the control board produced commands.
    pub trace: Vec<TraceRow>,
    /// The plant's joint angles at the end, rad.
    pub final_joint_angles: [f64; 3],
    /// Largest tracking error of each joint, counts.
    pub max_abs_error_counts: [f64; 3],
    /// The nodes, handed back.
    pub nodes: Nodes,
}

/// Runs `cycles` periods of `ts_ns` with the semantics of the lockstep runtime under `policy` (see
/// `crate::runtime::time::timing`): chained, each sample goes through encoder, control and D/A in its own period and its D/A value
/// drives the interval that follows; pipelined, each board takes its upstream's output of the previous period.
pub fn run_plain(
    mut nodes: Nodes,
    policy: Policy,
    ts_ns: u64,
    cycles: u64,
    trace: bool,
) -> PlainResult {
    let mut tr = Trace::with_capacity(if trace { cycles as usize } else { 0 });
    let t = |k: u64| k * ts_ns;
    // The encoder board's first input, under both policies, is sample 0: it starts on it.
    nodes.encoder.start(&CountsSample {
        counts: nodes.plant.encoder_counts(),
    });
    match policy {
        Policy::Chained => {
            let mut codes: Option<DacCodes> = None;
            let (mut states, mut cmds, mut out_codes) = (
                JointStates::default(),
                Commands::default(),
                DacCodes::default(),
            );
            for k in 0..cycles {
                if k > 0 {
                    integrate(&mut nodes, t(k - 1), ts_ns, codes);
                }
                let counts = CountsSample {
                    counts: nodes.plant.encoder_counts(),
                };
                let tick = Tick {
                    period: k,
                    sample_ns: t(k),
                };
                nodes.encoder.step(tick, Some(&counts), &mut states);
                if nodes.control.step(tick, Some(&states), &mut cmds) && trace {
                    tr.record(k, t(k), &nodes.control, cmds.u_v);
                }
                codes = nodes
                    .dac
                    .step(tick, Some(&cmds), &mut out_codes)
                    .then_some(out_codes);
            }
        }
        Policy::Pipelined => {
            // What each link holds at the start of a period: the upstream's output of the previous one.
            let mut counts_prev: Option<(u64, CountsSample)> = None;
            let mut states_prev: Option<(u64, JointStates)> = None;
            let mut cmds_prev: Option<(u64, Commands)> = None;
            let mut codes_prev: Option<DacCodes> = None;
            let (mut states, mut cmds, mut codes) = (
                JointStates::default(),
                Commands::default(),
                DacCodes::default(),
            );
            for k in 0..cycles {
                if k > 0 {
                    integrate(&mut nodes, t(k - 1), ts_ns, codes_prev);
                }
                let counts_now = (
                    t(k),
                    CountsSample {
                        counts: nodes.plant.encoder_counts(),
                    },
                );
                let mut states_now = None;
                if let Some((s, c)) = counts_prev {
                    nodes.encoder.step(Tick::new(k, s), Some(&c), &mut states);
                    states_now = Some((s, states));
                }
                let mut cmds_now = None;
                if let Some((s, st)) = states_prev {
                    if nodes.control.step(Tick::new(k, s), Some(&st), &mut cmds) {
                        if trace {
                            tr.record(k, s, &nodes.control, cmds.u_v);
                        }
                        cmds_now = Some((s, cmds));
                    }
                }
                let mut codes_now = None;
                if let Some((s, c)) = cmds_prev {
                    if nodes.dac.step(Tick::new(k, s), Some(&c), &mut codes) {
                        codes_now = Some(codes);
                    }
                }
                counts_prev = Some(counts_now);
                states_prev = states_now;
                cmds_prev = cmds_now;
                codes_prev = codes_now;
            }
        }
    }
    PlainResult {
        trace: tr.rows,
        final_joint_angles: nodes.plant.joint_angles(),
        max_abs_error_counts: nodes.control.max_abs_error_counts(),
        nodes,
    }
}

/// The plant over the interval `[from_ns, from_ns + ts_ns]` with the D/A value of the period before, if
/// any, latched at its start: the sim's schedule (the physics lives in `sim`).
#[inline]
fn integrate(nodes: &mut Nodes, from_ns: u64, ts_ns: u64, codes: Option<DacCodes>) {
    let interval = Interval::one(from_ns, ts_ns);
    match codes {
        Some(c) => nodes.plant.advance_with_latches(
            interval,
            &[Latch {
                at_ns: from_ns,
                codes: c.codes,
            }],
        ),
        None => nodes.plant.advance_with_latches(interval, &[]),
    };
}
