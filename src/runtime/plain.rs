//! The plain single-threaded loop over the same nodes: no links, no workers, no clock. It is the reference
//! the lockstep runtime must equal bit for bit under every placement: the one sequential loop
//! ([`super::sequential`]) in virtual time, with the command delay of the policy.

use deltaloop_nodes::messages::Commands;
use deltaloop_nodes::node::Tick;

use super::sequential::{self, policy_delay_periods, Lockstep, Watch};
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
    let mut rows = Rows {
        trace: Trace::with_capacity(if trace { cycles as usize } else { 0 }),
        on: trace,
    };
    let mut pace = Lockstep::new(ts_ns, policy_delay_periods(policy));
    sequential::run(&mut nodes, policy, ts_ns, cycles, &mut pace, &mut rows);
    PlainResult {
        trace: rows.trace.rows,
        final_joint_angles: nodes.plant.joint_angles(),
        max_abs_error_counts: nodes.control.max_abs_error_counts(),
        nodes,
    }
}

/// The trace's rows, one per period the control board produced commands in (if asked for).
struct Rows {
    trace: Trace,
    on: bool,
}

impl Watch for Rows {
    #[inline]
    fn commands(&mut self, tick: Tick, nodes: &Nodes, cmds: &Commands) {
        if self.on {
            self.trace
                .record(tick.period, tick.sample_ns, &nodes.control, cmds.u_v);
        }
    }
}
