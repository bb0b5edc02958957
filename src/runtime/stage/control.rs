//! The control stage: the control board's [`BoardStage`] with what only it does after a fresh step: the
//! live view's tracking figures and the per-period trace (`--trace`), which it owns, or its rows streamed
//! (`soak --trace`).

use deltaloop_channels::{RxStats, TxStats};
use deltaloop_nodes::boards::ControlBoard;

use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::account::trace::{Trace, TraceRow};
use crate::runtime::faults::inject::StageFaults;
use crate::runtime::placement::NodeId;
use crate::runtime::stage::board::BoardStage;
use crate::runtime::stage::contract::Stage;
use crate::runtime::stage::shared::{Abort, StageCounters, StageStop};
use crate::runtime::stage::tap::Tap;
use crate::runtime::time::timing::Timing;
use crate::runtime::Policy;

/// The control board's stage and the trace it writes.
pub struct ControlStage {
    /// The board with its links.
    pub board: BoardStage<ControlBoard>,
    /// The trace of each fresh step (none: `--trace` not asked for). Its rows are allocated and touched
    /// before the run ([`Trace::with_capacity`]).
    pub trace: Option<Box<Trace>>,
    /// The rows of a streamed trace (`soak --trace`), pushed into a preallocated ring a writer thread
    /// drains (none: not streamed).
    pub rows: Option<Tap<TraceRow>>,
}

impl ControlStage {
    /// The stage of `board`, writing `trace` if given.
    pub fn new(board: BoardStage<ControlBoard>, trace: Option<Box<Trace>>) -> Self {
        Self {
            board,
            trace,
            rows: None,
        }
    }
}

impl Stage for ControlStage {
    #[inline]
    fn id(&self) -> NodeId {
        NodeId::Control
    }

    #[inline]
    fn period(&mut self, k: u64, t: &Timing, _begin_ns: u64) -> Result<(), StageStop> {
        if let Some(sample_ns) = self.board.period(k, t)? {
            let board = &self.board;
            crate::runtime::account::live::control(k, &board.node);
            if let Some(trace) = self.trace.as_deref_mut() {
                trace.record(k, sample_ns, &board.node, board.last_out().u_v);
            }
            if let Some(rows) = self.rows.as_mut() {
                let (q_ref, q_meas) = board.node.last_angles();
                let u_v = board.last_out().u_v;
                rows.push(TraceRow {
                    period: k,
                    sample_ns,
                    q_ref,
                    q_meas,
                    u_v,
                });
            }
        }
        Ok(())
    }

    #[inline]
    fn last_compute_ns(&self) -> u64 {
        self.board.last_compute_ns
    }

    #[inline]
    fn last_start_ns(&self) -> Option<u64> {
        self.board.last_start_ns
    }

    #[inline]
    fn first_input_ns(&self) -> Option<(u64, u64)> {
        self.board.first_input_ns
    }

    #[inline]
    fn data_period(&self, k: u64) -> u64 {
        self.board.data_period(k)
    }

    #[inline]
    fn counters(&self) -> StageCounters {
        self.board.counters
    }

    #[inline]
    fn full_sends(&self) -> u64 {
        self.board.counters.full
    }

    fn compute(&self) -> &LatencyHist {
        &self.board.compute
    }

    fn arm(&mut self, abort: &Abort, faults: Option<Box<StageFaults>>) {
        Stage::arm(&mut self.board, abort, faults);
    }

    fn faults(&self) -> Option<&StageFaults> {
        self.board.faults.as_deref()
    }

    #[inline]
    fn released(&self, policy: Policy) -> bool {
        Stage::released(&self.board, policy)
    }

    fn set_tap(&mut self, tap: Tap) {
        self.board.rec = Some(tap);
    }

    fn output_stats(&self) -> TxStats {
        self.board.tx.stats()
    }

    fn input_stats(&self) -> &RxStats {
        self.board.rx.stats()
    }

    fn input_udp(&self) -> Option<deltaloop_channels::UdpRxStats> {
        self.board.rx.udp_stats()
    }

    fn drain_input(&mut self) -> u64 {
        Stage::drain_input(&mut self.board)
    }
}
