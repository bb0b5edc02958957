//! The studies' lockstep loop: the runtime's plain chained loop (`runtime::plain::run_plain`) with a
//! delay line between the D/A board and the plant, so that the value computed from the sample at `t_k` is
//! latched at `t_k + D Ts` for any `D >= 0`, fractional included (the plant integrates the period in two
//! pieces around the latch). `D = 0` is the chained policy and `D = 3` the pipelined one, bit for bit (a
//! test checks both against the runtime).
//!
//! It is single-threaded and a pure function of its inputs: the studies run many of them at once on rayon's
//! pool.

use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::node::{Node, Tick};
use deltaloop_sim::delta::{Interval, Latch};

use crate::runtime::Nodes;

/// The largest command delay the loop takes, periods.
pub const MAX_DELAY_PERIODS: f64 = 64.0;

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
    let d = delay_periods.clamp(0.0, MAX_DELAY_PERIODS);
    let whole = d.floor() as u64;
    let frac = d - d.floor();
    let frac_ns = (frac * ts_ns as f64).round() as u64;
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
    // codes[k]: what the D/A board produced from sample k (None: dropped)
    let mut codes: Vec<Option<[i32; 3]>> = Vec::with_capacity(n);
    let code_of = |codes: &[Option<[i32; 3]>], k: u64, back: u64| -> Option<[i32; 3]> {
        k.checked_sub(back)
            .and_then(|i| codes.get(usize::try_from(i).ok()?).copied().flatten())
    };
    let (mut states, mut cmds, mut out_codes) = (
        JointStates::default(),
        Commands::default(),
        DacCodes::default(),
    );
    let mut miss_iter = misses.periods.iter().peekable();
    for k in 0..cycles {
        if k > 0 {
            // the interval [t_{k-1}, t_k] through the sim's schedule: with a fractional delay, the value
            // of two samples back is held until `frac` of the period, then the one of one sample back
            let interval = Interval::one((k - 1) * ts_ns, ts_ns);
            let mut latches = [Latch::default(); 2];
            let mut n = 0;
            let mut push = |c: Option<[i32; 3]>, at_ns: u64| {
                if let Some(codes) = c {
                    latches[n] = Latch { at_ns, codes };
                    n += 1;
                }
            };
            if frac > 0.0 {
                push(code_of(&codes, k, whole + 2), interval.start_ns);
                push(code_of(&codes, k, whole + 1), interval.start_ns + frac_ns);
            } else {
                push(code_of(&codes, k, whole + 1), interval.start_ns);
            }
            nodes.plant.advance_with_latches(interval, &latches[..n]);
            if let Some(f) = nodes.plant.fault() {
                out.plant_fault = Some(f.to_string());
                break;
            }
        }
        let counts = CountsSample {
            counts: nodes.plant.encoder_counts(),
        };
        let tick = Tick {
            period: k,
            sample_ns: k * ts_ns,
        };
        nodes.encoder.step(tick, Some(&counts), &mut states);
        let fresh = nodes.control.step(tick, Some(&states), &mut cmds);
        if fresh {
            out.t_s.push(k as f64 * dt_s);
            let (q_ref, q_meas) = nodes.control.last_angles();
            out.q_ref.push(q_ref);
            out.q_meas.push(q_meas);
            out.u_v.push(cmds.u_v);
        }
        let produced = nodes.dac.step(tick, Some(&cmds), &mut out_codes);
        if fresh {
            out.saturated_cum.push(nodes.dac.stats().saturated);
        }
        while miss_iter.peek().is_some_and(|&&p| p < k) {
            miss_iter.next();
        }
        let missed = miss_iter.peek().is_some_and(|&&p| p == k);
        codes.push((produced && !missed).then_some(out_codes.codes));
    }
    out.max_abs_error_counts = nodes.control.max_abs_error_counts();
    out.non_finite = nodes.dac.stats().non_finite;
    out
}
