//! The studies' lockstep loop: the one sequential loop (`runtime::sequential`) in virtual time, chained
//! ticks, with a command delay, so that the value computed from the sample at `t_k` is latched at
//! `t_k + D Ts` for any `D >= 0`, fractional included (the plant integrates the period in two pieces
//! around the latch). `D = 0` is the chained policy and `D = 3` the pipelined one, bit for bit (a test
//! checks both against the runtime's plain loop). A run ends where the plant faults.
//!
//! It is single-threaded and a pure function of its inputs: the studies run many of them at once on rayon's
//! pool.

use deltaloop_nodes::messages::Commands;
use deltaloop_nodes::node::Tick;

use crate::runtime::sequential::{self, Lockstep, Watch};
use crate::runtime::{Nodes, Policy};

pub use crate::runtime::sequential::MAX_DELAY_PERIODS;

/// A missed sample pattern: periods whose D/A value never reaches the plant (the previous one is held), as
/// a real-time run's deadline misses do.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Misses {
    /// Sorted period indices whose command is dropped.
    pub periods: Vec<u64>,
}

/// What one run recorded, joint by joint, one row per sample.
#[derive(Debug, Clone, Default)]
pub struct LoopRun {
    /// Sampling period, s.
    pub ts_s: f64,
    /// Sample instants of the rows, s.
    pub t_s: Vec<f64>,
    /// Reference motor angles, rad.
    pub q_ref: Vec<[f64; 3]>,
    /// Measured motor angles (encoder), rad.
    pub q_meas: Vec<[f64; 3]>,
    /// Commands before the D/A, V.
    pub u_v: Vec<[f64; 3]>,
    /// D/A joint-samples clipped to the converter's range, cumulative up to each row.
    pub saturated_cum: Vec<u64>,
    /// Largest |reference - measured| of each joint, counts (the control board's own figure).
    pub max_abs_error_counts: [f64; 3],
    /// The plant's fault, if it faulted (the run stops there).
    pub plant_fault: Option<String>,
    /// Non-finite commands the D/A board refused.
    pub non_finite: u64,
}

impl LoopRun {
    /// D/A clips at or after `t_s`.
    pub fn saturated_after(&self, t_s: f64) -> u64 {
        let i = self.t_s.partition_point(|&t| t < t_s);
        let before = if i == 0 { 0 } else { self.saturated_cum[i - 1] };
        self.saturated_cum.last().copied().unwrap_or(0) - before
    }

    /// Largest |reference - measured| of joint `j` over the rows at or after `t_s`, counts.
    pub fn max_error_after_counts(&self, j: usize, t_s: f64, counts_per_rad: f64) -> f64 {
        let i = self.t_s.partition_point(|&t| t < t_s);
        self.q_ref[i..]
            .iter()
            .zip(&self.q_meas[i..])
            .map(|(r, m)| ((r[j] - m[j]) * counts_per_rad).abs())
            .fold(0.0, f64::max)
    }
}

/// Runs `cycles` periods of `ts_s` with a command delay of `delay_periods` (0 chained, 3 pipelined) and the
/// D/A values of `misses` dropped.
///
/// # Panics
/// Never for `delay_periods` within `[0, MAX_DELAY_PERIODS]` (the callers check it); out of it, the delay
/// is clamped.
pub fn run(
    mut nodes: Nodes,
    ts_s: f64,
    cycles: u64,
    delay_periods: f64,
    misses: &Misses,
) -> LoopRun {
    let ts_ns = deltaloop_number::seconds_to_ns(ts_s);
    let dt_s = ts_ns as f64 * 1e-9;
    let n = usize::try_from(cycles).unwrap_or(usize::MAX);
    let mut out = LoopRun {
        ts_s: dt_s,
        t_s: Vec::with_capacity(n),
        q_ref: Vec::with_capacity(n),
        q_meas: Vec::with_capacity(n),
        u_v: Vec::with_capacity(n),
        saturated_cum: Vec::with_capacity(n),
        ..LoopRun::default()
    };
    let mut pace = Lockstep::new(ts_ns, delay_periods)
        .dropping(&misses.periods)
        .stopping_on_fault();
    let mut rows = Rows {
        out: &mut out,
        dt_s,
    };
    sequential::run(
        &mut nodes,
        Policy::Chained,
        ts_ns,
        cycles,
        &mut pace,
        &mut rows,
    );
    out.plant_fault = nodes.plant.fault().map(|f| f.to_string());
    out.max_abs_error_counts = nodes.control.max_abs_error_counts();
    out.non_finite = nodes.dac.stats().non_finite;
    out
}

/// The rows of a [`LoopRun`], one per sample the control board produced commands from.
struct Rows<'a> {
    out: &'a mut LoopRun,
    /// The sampling period, s.
    dt_s: f64,
}

impl Watch for Rows<'_> {
    fn commands(&mut self, tick: Tick, nodes: &Nodes, cmds: &Commands) {
        let out = &mut *self.out;
        out.t_s.push(tick.period as f64 * self.dt_s);
        let (q_ref, q_meas) = nodes.control.last_angles();
        out.q_ref.push(q_ref);
        out.q_meas.push(q_meas);
        out.u_v.push(cmds.u_v);
        out.saturated_cum.push(nodes.dac.stats().saturated);
    }
}
