//! The four stages of a run: owned, typed, by node ([`Stages`]), given as data in data-flow order
//! ([`Stages::ring`]: each a [`Stage`]), and lent to the workers, each its share of the ring. What every
//! stage shares (its counters, why it stops, the lockstep wait) is in [`super::shared`], what the runtime
//! asks of each in [`super::contract`].

use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard};
use deltaloop_sim::delta::DeltaPlant;

use crate::runtime::placement::{NodeId, Placement, PlacementError};
use crate::runtime::stage::board::BoardStage;
use crate::runtime::stage::contract::Stage;
use crate::runtime::stage::control::ControlStage;
use crate::runtime::stage::plant::PlantStage;
use crate::runtime::stage::shared::Abort;
use crate::runtime::stage::tap::Tap;
use crate::runtime::time::timing::Timing;

/// The four nodes, built and ready.
#[derive(Debug, Clone)]
pub struct Nodes {
    /// The simulated robot.
    pub plant: DeltaPlant,
    /// Board 2.
    pub encoder: EncoderBoard,
    /// Board 1.
    pub control: ControlBoard,
    /// Board 3.
    pub dac: DacBoard,
}

/// The four stages of a run, by node. Each is boxed on its own and padded to whole cache-line pairs
/// (`CachePadded`: 128-byte aligned and sized on x86_64), so that stages stepped by different workers do
/// not share cache lines (boxes alone do not ensure it: the allocator packs them 16 bytes apart).
pub struct Stages {
    /// The plant.
    pub plant: Padded<PlantStage>,
    /// The encoder board.
    pub encoder: Padded<BoardStage<EncoderBoard>>,
    /// The control board, with the trace it writes if asked for.
    pub control: Padded<ControlStage>,
    /// The D/A board.
    pub dac: Padded<BoardStage<DacBoard>>,
}

/// A stage on the heap, on cache lines of its own.
pub type Padded<T> = Box<crossbeam::utils::CachePadded<T>>;

/// `stage` on the heap, on cache lines of its own.
pub fn padded<T>(stage: T) -> Padded<T> {
    Box::new(crossbeam::utils::CachePadded::new(stage))
}

/// A worker's handle on one stage of [`Stages`].
pub type Lent<'a> = &'a mut dyn Stage;

impl Stages {
    /// The ring as data: the four stages in data-flow order (plant, encoder, control, dac); stage `i`'s
    /// output link is stage `i + 1`'s input (the last one's, the plant's).
    pub fn ring(&mut self) -> [Lent<'_>; 4] {
        [
            &mut **self.plant,
            &mut **self.encoder,
            &mut **self.control,
            &mut **self.dac,
        ]
    }

    /// [`Stages::ring`], to read.
    pub fn ring_ref(&self) -> [&dyn Stage; 4] {
        [&**self.plant, &**self.encoder, &**self.control, &**self.dac]
    }

    /// Gives every stage the run's abort flag and its faults (none: nothing to do, nothing checked).
    pub fn arm(
        &mut self,
        abort: &Abort,
        faults: &[crate::runtime::faults::inject::Injection],
        t: &Timing,
    ) {
        use crate::runtime::faults::inject::StageFaults;
        let up = |n: NodeId| t.depth(NodeId::ALL[(n.index() + 3) % 4]);
        for stage in self.ring() {
            let n = stage.id();
            stage.arm(abort, StageFaults::for_node(n, faults, up(n), t.ts_ns));
        }
    }

    /// Gives every stage its tap of `run --record`, in data-flow order.
    pub fn tap(&mut self, taps: [Tap; 4]) {
        for (stage, tap) in self.ring().into_iter().zip(taps) {
            stage.set_tap(tap);
        }
    }

    /// Swaps the stamps of `--timeline` and `--break-*` with the stages' own: before the run it lends the
    /// plant's and the boards' (encoder, control, dac) to their stages, after it takes them back.
    pub fn swap_stamps(
        &mut self,
        plant: &mut Option<Box<crate::runtime::stage::stamps::PlantStamps>>,
        boards: &mut [Option<Box<crate::runtime::stage::stamps::BoardStamps>>; 3],
    ) {
        std::mem::swap(&mut self.plant.stamps, plant);
        std::mem::swap(&mut self.encoder.stamps, &mut boards[0]);
        std::mem::swap(&mut self.control.board.stamps, &mut boards[1]);
        std::mem::swap(&mut self.dac.stamps, &mut boards[2]);
    }

    /// Lends each worker of `placement` its stages, in data-flow order (plant, encoder, control, dac)
    /// whatever the order they are written in: a worker steps its nodes so, which is what lets one worker
    /// run a board and its upstream in lockstep without waiting on itself.
    ///
    /// # Errors
    /// [`PlacementError::Missing`] for a node no worker runs.
    pub fn lend<'a>(
        &'a mut self,
        placement: &Placement,
    ) -> Result<Vec<Vec<Lent<'a>>>, PlacementError> {
        let mut workers: Vec<Vec<Lent<'a>>> =
            placement.workers.iter().map(|_| Vec::new()).collect();
        for stage in self.ring() {
            let node = stage.id();
            let w = placement
                .worker_of(node)
                .ok_or_else(|| PlacementError::Missing {
                    spec: placement.name.clone(),
                    node,
                })?;
            workers[w].push(stage);
        }
        Ok(workers)
    }
}
