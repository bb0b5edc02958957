//! What an injection can do to a message: poison a float, reach a counter.

use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};

/// A message an injection can corrupt.
pub trait Message: Copy {
    /// Writes a non-finite value into it; `false` when it carries no float.
    fn poison(&mut self) -> bool {
        false
    }
    /// Joint 1's raw counter, if it is a counter sample.
    fn counter(&mut self) -> Option<&mut u32> {
        None
    }
}

impl Message for CountsSample {
    fn counter(&mut self) -> Option<&mut u32> {
        Some(&mut self.counts[0])
    }
}

impl Message for JointStates {
    fn poison(&mut self) -> bool {
        self.q[0] = f64::NAN;
        true
    }
}

impl Message for Commands {
    fn poison(&mut self) -> bool {
        self.u_v[0] = f64::NAN;
        true
    }
}

impl Message for DacCodes {}

impl Message for u64 {}
