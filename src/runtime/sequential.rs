//! The one sequential loop: the plant and the three boards of the DELTA stepped in data-flow order on one
//! thread, with no links. It serves the plain reference loop ([`super::plain::run_plain`], which the
//! lockstep runtime equals bit for bit under every placement), the studies' lockstep runs
//! (`crate::study::lockstep`) and the plain real-time baseline of the benchmarks (`crate::bench::plain_rt`).
//!
//! Each period `k` of [`run`]: the [`Pace`] brings the plant to the sampling instant `t_k = k Ts`, the
//! plant's encoders are sampled, the encoder, control and D/A boards step on that sample in order, the
//! [`Watch`] sees the commands, and the pace takes the D/A value to the plant. What differs between the
//! three callers is passed in:
//! - the pace: [`Lockstep`] (virtual time; the value computed from the sample at `t_k` latched at
//!   `t_k + D Ts` for any delay `D` in `[0, MAX_DELAY_PERIODS]`, fractional included; D/A values of
//!   chosen samples dropped), or the benchmark's real-time pace (released by the monotonic clock, the
//!   value latched when the D/A board returns, the interval integrated ahead; it times each step);
//! - the watch: what is recorded of each sample (the trace's rows, the studies' histories, nothing);
//! - the [`Policy`] the boards' ticks follow: chained, every board works on the sample in its own period;
//!   pipelined, each board takes its upstream's output of the previous period, so the encoder board
//!   steps on sample `k` in period `k + 1`, the control board in `k + 2` and the D/A board in `k + 3`
//!   (and the last samples of a run do not reach the boards downstream).
//!
//! Delay 0 under the chained policy is the runtime's chained loop and delay 3 under the pipelined policy
//! its pipelined loop ([`policy_delay_periods`]). The boards' order within a period does not matter
//! beyond data flow (each board has its own state), so a pipelined run is the chained run of the same
//! samples with the pipeline's ticks: `tests/sampling_study.rs` holds the studies' delays 0 and 3 equal
//! to [`super::plain::run_plain`] under both policies.
//!
//! Nothing in [`run`] or [`Lockstep`] allocates: the delay line is a fixed ring.

use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::node::{Node, Tick};
use deltaloop_sim::delta::{DeltaPlant, Interval, Latch};

use super::{Nodes, Policy};

/// The largest command delay [`Lockstep`] takes, periods.
pub const MAX_DELAY_PERIODS: f64 = 64.0;

/// Entries of [`Lockstep`]'s delay line: the D/A values of the last `MAX_DELAY_PERIODS + 2` samples
/// (a fractional delay reads two samples back beyond its whole periods).
const RING: usize = MAX_DELAY_PERIODS as usize + 2;

/// The command delay of a policy under [`Lockstep`], periods: 0 chained, 3 pipelined (the D/A value of
/// the sample at `t_k` reaches the plant at `t_{k+3}`).
pub fn policy_delay_periods(policy: Policy) -> f64 {
    match policy {
        Policy::Chained => 0.0,
        Policy::Pipelined => 3.0,
    }
}

/// One step of a period, in data-flow order, as [`Pace::stepped`] is told of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// The plant's encoders were sampled.
    Sample,
    /// The encoder board stepped (or had nothing to step on).
    Encoder,
    /// The control board stepped (or had nothing to step on).
    Control,
    /// The D/A board stepped (or had nothing to step on).
    Dac,
}

/// How the plant gets from one sample to the next, and when a D/A value reaches it.
pub trait Pace {
    /// Brings the plant to the sampling instant of period `k` (`t_k = k Ts`), before its encoders are
    /// sampled. Returns `false` to end the run before period `k`.
    fn to_sample(&mut self, k: u64, plant: &mut DeltaPlant) -> bool;

    /// Told after each step of a period, in order (for a pace that times the steps). The default does
    /// nothing.
    #[inline]
    fn stepped(&mut self, _step: Step) {}

    /// The D/A value computed from the sample of period `k` (`None`: the D/A board produced none), when
    /// the D/A board has returned.
    fn latch(&mut self, k: u64, codes: Option<[i32; 3]>, plant: &mut DeltaPlant);
}

/// What a run records of each sample.
pub trait Watch {
    /// The control board produced `cmds` at `tick` (its period and the instant of the sample it worked
    /// on); the D/A board has stepped on them. The default does nothing.
    #[inline]
    fn commands(&mut self, _tick: Tick, _nodes: &Nodes, _cmds: &Commands) {}
}

/// A [`Watch`] that records nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unwatched;

impl Watch for Unwatched {}

/// Runs `cycles` periods of `ts_ns` of the sequential loop over `nodes`, with board ticks after `policy`,
/// the plant brought from sample to sample by `pace`, and each sample's commands shown to `watch`.
///
/// The encoder board starts on the first sample (its input under both policies). A board steps only on
/// a fresh output of its upstream; here each always has one (no link loses a message), so every board
/// steps in every period its ticks reach.
pub fn run<P: Pace, W: Watch>(
    nodes: &mut Nodes,
    policy: Policy,
    ts_ns: u64,
    cycles: u64,
    pace: &mut P,
    watch: &mut W,
) {
    // The period, after the sample's own, in which each board (encoder, control, D/A) steps on it.
    let lag: [u64; 3] = match policy {
        Policy::Chained => [0, 0, 0],
        Policy::Pipelined => [1, 2, 3],
    };
    let (mut states, mut cmds, mut codes) = (
        JointStates::default(),
        Commands::default(),
        DacCodes::default(),
    );
    nodes.encoder.start(&CountsSample {
        counts: nodes.plant.encoder_counts(),
    });
    for k in 0..cycles {
        if !pace.to_sample(k, &mut nodes.plant) {
            break;
        }
        let counts = CountsSample {
            counts: nodes.plant.encoder_counts(),
        };
        pace.stepped(Step::Sample);
        let sample_ns = k * ts_ns;
        let tick = |lag: u64| Tick {
            period: k + lag,
            sample_ns,
        };
        let within = |lag: u64| k + lag < cycles;
        let fresh = within(lag[0]) && nodes.encoder.step(tick(lag[0]), Some(&counts), &mut states);
        pace.stepped(Step::Encoder);
        let commanded =
            fresh && within(lag[1]) && nodes.control.step(tick(lag[1]), Some(&states), &mut cmds);
        pace.stepped(Step::Control);
        let fresh =
            commanded && within(lag[2]) && nodes.dac.step(tick(lag[2]), Some(&cmds), &mut codes);
        pace.stepped(Step::Dac);
        if commanded {
            watch.commands(tick(lag[1]), nodes, &cmds);
        }
        pace.latch(k, fresh.then_some(codes.codes), &mut nodes.plant);
    }
}

/// Virtual time: the plant integrates each interval `[t_{k-1}, t_k]` at once, with the D/A value of the
/// sample at `t_j` latched at `t_j + D Ts` (for a fractional `D`, the interval is integrated in two pieces
/// around the latch, through the sim's schedule), and the values of chosen samples dropped (the previous
/// one is held), as a real-time run's deadline misses do.
#[derive(Debug, Clone)]
pub struct Lockstep<'a> {
    ts_ns: u64,
    /// Whole periods of the delay.
    whole: u64,
    /// Whether the delay has a fractional part, and that part of a period, ns.
    fractional: bool,
    frac_ns: u64,
    /// `ring[j % RING]`: the D/A value of sample `j` (`None`: none, or dropped).
    ring: [Option<[i32; 3]>; RING],
    /// Sorted samples whose value is dropped, and the first not yet passed.
    dropped: &'a [u64],
    next_dropped: usize,
    stop_on_fault: bool,
}

impl<'a> Lockstep<'a> {
    /// Periods of `ts_ns` with a command delay of `delay_periods` (clamped to `[0, MAX_DELAY_PERIODS]`),
    /// no value dropped, running on when the plant faults (it then stands still).
    pub fn new(ts_ns: u64, delay_periods: f64) -> Lockstep<'static> {
        let d = delay_periods.clamp(0.0, MAX_DELAY_PERIODS);
        let frac = d - d.floor();
        Lockstep {
            ts_ns,
            whole: d.floor() as u64,
            fractional: frac > 0.0,
            frac_ns: (frac * ts_ns as f64).round() as u64,
            ring: [None; RING],
            dropped: &[],
            next_dropped: 0,
            stop_on_fault: false,
        }
    }

    /// The D/A values of the samples `periods` (sorted) dropped.
    pub fn dropping(self, periods: &'a [u64]) -> Lockstep<'a> {
        Lockstep {
            dropped: periods,
            next_dropped: 0,
            ..self
        }
    }

    /// The run ends at the first interval after which the plant has faulted.
    pub fn stopping_on_fault(self) -> Lockstep<'a> {
        Lockstep {
            stop_on_fault: true,
            ..self
        }
    }

    /// The D/A value of sample `k - back`, if there is one.
    #[inline]
    fn value(&self, k: u64, back: u64) -> Option<[i32; 3]> {
        let j = k.checked_sub(back)?;
        self.ring[(j % RING as u64) as usize]
    }
}

impl Pace for Lockstep<'_> {
    #[inline]
    fn to_sample(&mut self, k: u64, plant: &mut DeltaPlant) -> bool {
        if k == 0 {
            return true;
        }
        // the interval [t_{k-1}, t_k] through the sim's schedule: with a fractional delay, the value of
        // two samples back (beyond the whole periods) is held until the fraction of the period, then the
        // one of one sample back
        let interval = Interval::one((k - 1) * self.ts_ns, self.ts_ns);
        let mut latches = [Latch::default(); 2];
        let mut n = 0;
        let mut push = |c: Option<[i32; 3]>, at_ns: u64| {
            if let Some(codes) = c {
                latches[n] = Latch { at_ns, codes };
                n += 1;
            }
        };
        if self.fractional {
            push(self.value(k, self.whole + 2), interval.start_ns);
            push(
                self.value(k, self.whole + 1),
                interval.start_ns + self.frac_ns,
            );
        } else {
            push(self.value(k, self.whole + 1), interval.start_ns);
        }
        plant.advance_with_latches(interval, &latches[..n]);
        !(self.stop_on_fault && plant.fault().is_some())
    }

    #[inline]
    fn latch(&mut self, k: u64, codes: Option<[i32; 3]>, _plant: &mut DeltaPlant) {
        while self.dropped.get(self.next_dropped).is_some_and(|&p| p < k) {
            self.next_dropped += 1;
        }
        let dropped = self.dropped.get(self.next_dropped) == Some(&k);
        self.ring[(k % RING as u64) as usize] = codes.filter(|_| !dropped);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// A pace that only writes down what the loop told it.
    #[derive(Default)]
    struct Log {
        calls: Vec<String>,
        stop_at: Option<u64>,
    }

    impl Pace for Log {
        fn to_sample(&mut self, k: u64, _plant: &mut DeltaPlant) -> bool {
            if self.stop_at == Some(k) {
                return false;
            }
            self.calls.push(format!("to {k}"));
            true
        }
        fn stepped(&mut self, step: Step) {
            self.calls.push(format!("{step:?}"));
        }
        fn latch(&mut self, k: u64, codes: Option<[i32; 3]>, _plant: &mut DeltaPlant) {
            self.calls.push(format!("latch {k} {}", codes.is_some()));
        }
    }

    /// The ticks the control board worked at.
    #[derive(Default)]
    struct Ticks(Vec<(u64, u64)>);

    impl Watch for Ticks {
        fn commands(&mut self, tick: Tick, _nodes: &Nodes, _cmds: &Commands) {
            self.0.push((tick.period, tick.sample_ns));
        }
    }

    fn nodes() -> Nodes {
        Scenario::default().build(false, None).unwrap().nodes
    }

    #[test]
    fn a_chained_period_samples_steps_every_board_and_latches_in_order() {
        let (mut pace, mut ticks) = (Log::default(), Ticks::default());
        run(
            &mut nodes(),
            Policy::Chained,
            1000,
            3,
            &mut pace,
            &mut ticks,
        );
        let period = |k: u64| {
            [
                format!("to {k}"),
                "Sample".into(),
                "Encoder".into(),
                "Control".into(),
                "Dac".into(),
                format!("latch {k} true"),
            ]
        };
        assert_eq!(pace.calls, [period(0), period(1), period(2)].concat());
        assert_eq!(ticks.0, [(0, 0), (1, 1000), (2, 2000)]);
    }

    /// Pipelined, each board steps on a sample one period after its upstream: the control board on
    /// sample k in period k + 2, and the last samples of the run reach no D/A value.
    #[test]
    fn pipelined_ticks_lag_one_period_per_board_and_the_last_samples_stop_short() {
        let (mut pace, mut ticks) = (Log::default(), Ticks::default());
        run(
            &mut nodes(),
            Policy::Pipelined,
            1000,
            6,
            &mut pace,
            &mut ticks,
        );
        assert_eq!(ticks.0, [(2, 0), (3, 1000), (4, 2000), (5, 3000)]);
        let latched: Vec<&String> = pace
            .calls
            .iter()
            .filter(|c| c.starts_with("latch"))
            .collect();
        assert_eq!(
            latched,
            [
                "latch 0 true",
                "latch 1 true",
                "latch 2 true",
                "latch 3 false",
                "latch 4 false",
                "latch 5 false"
            ]
        );
    }

    #[test]
    fn a_pace_ends_the_run_before_the_period_it_refuses() {
        let mut pace = Log {
            stop_at: Some(2),
            ..Log::default()
        };
        run(
            &mut nodes(),
            Policy::Chained,
            1000,
            10,
            &mut pace,
            &mut Unwatched,
        );
        assert_eq!(pace.calls.len(), 12);
        assert_eq!(pace.calls.last().unwrap(), "latch 1 true");
    }

    /// The delay line gives back the value of the sample `back` periods ago as far back as the largest
    /// delay reads (its whole periods and two), and nothing for samples before the run or dropped.
    #[test]
    fn the_delay_line_reaches_back_to_the_largest_delay_and_drops_what_it_is_told() {
        let dropped = [3, 70, 71];
        let mut l = Lockstep::new(1000, MAX_DELAY_PERIODS).dropping(&dropped);
        let mut plant = nodes().plant;
        let code = |j: u64| [j as i32, -(j as i32), 7];
        for j in 0..200 {
            l.latch(j, Some(code(j)), &mut plant);
            let k = j + 1;
            for back in 1..=RING as u64 {
                let want = k
                    .checked_sub(back)
                    .filter(|s| !dropped.contains(s))
                    .map(code);
                assert_eq!(l.value(k, back), want, "k {k} back {back}");
            }
        }
    }
}
