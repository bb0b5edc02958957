//! The fixed amounts of work a round times on each core beside its loops (`docs/benchmarks.md`,
//! "Rounds"): the yardsticks its work figures are divided by. Each probe spawns a thread pinned to the
//! core it is asked for and returns the median of its samples, ns a sample.
//!
//! - [`compute_probe_ns`]: one dependent chain of multiply-adds. It is latency-bound (each step waits on
//!   the one before), so it sees a slower clock and little else: a busy sibling thread on the host's
//!   core, or another guest's traffic in the caches, leaves it alone.
//! - [`throughput_probe_ns`]: the same number of multiply-adds in eight independent chains, which keep
//!   the core's arithmetic units busy: a sibling thread competing for them slows it.
//! - [`memory_probe_ns`]: a chase of dependent loads through a buffer half the size of one core's
//!   second-level cache, in a random cyclic order: anything that evicts that cache (a sibling thread, the
//!   vCPU moved to another core) slows it.
//! - [`step_probe_ns`]: the loop's own work: the plain sequential loop's four stages (plant, encoder,
//!   control, D/A), stepped in lockstep with no clock, ns a period.

use crate::runtime::sequential::{self, Lockstep, Unwatched};
use crate::runtime::time::clock::Clock;
use crate::runtime::{Nodes, Policy};

/// Steps of one compute or throughput probe sample (multiply-adds).
const PROBE_STEPS: u32 = 2_000;

/// Samples of each probe; the median is reported.
const PROBE_SAMPLES: usize = 201;

/// Independent chains of the throughput probe.
const LANES: usize = 8;

/// The memory probe's buffer, bytes: half of this machine's 1 MiB second-level cache a core (it fits
/// there while the core's cache is its own).
const CHASE_BYTES: usize = 512 * 1024;

/// Dependent loads of one memory probe sample.
const CHASE_LOADS: usize = 2_000;

/// Periods of one step probe sample.
const STEP_PERIODS: u64 = 50;

/// Samples of the step probe (each from the same fresh nodes).
const STEP_SAMPLES: usize = 41;

/// The sampling period the step probe's nodes are built for, ns (the work of a period does not depend
/// on it: the plant's substeps are a count per period).
pub const STEP_TS_NS: u64 = 20_000;

/// Runs `f` on a thread pinned to `core` (if given), `samples` times, and returns the median of what
/// each call returned, ns.
fn median_on(core: Option<usize>, samples: usize, f: impl Fn(&Clock) -> f64 + Send) -> f64 {
    std::thread::scope(|s| {
        s.spawn(move || {
            if let Some(c) = core {
                let _ = core_affinity::set_for_current(core_affinity::CoreId { id: c });
            }
            let clock = Clock::start();
            let v: Vec<f64> = (0..samples).map(|_| f(&clock)).collect();
            super::stats::median(&v).unwrap_or(f64::NAN)
        })
        .join()
        .expect("work probe thread panicked")
    })
}

/// Times 2 000 dependent multiply-adds, 201 times, on `core`: the median, ns.
pub fn compute_probe_ns(core: Option<usize>) -> f64 {
    median_on(core, PROBE_SAMPLES, |clock| {
        let mut x = std::hint::black_box(1.000_001f64);
        let a = std::hint::black_box(0.999_999_9f64);
        let b = std::hint::black_box(1e-9f64);
        let t0 = clock.now_ns();
        for _ in 0..PROBE_STEPS {
            x = x * a + b;
        }
        std::hint::black_box(x);
        (clock.now_ns() - t0) as f64
    })
}

/// Times 2 000 multiply-adds in eight independent chains, 201 times, on `core`: the median, ns.
pub fn throughput_probe_ns(core: Option<usize>) -> f64 {
    median_on(core, PROBE_SAMPLES, |clock| {
        let mut x = std::hint::black_box([1.000_001f64; LANES]);
        let a = std::hint::black_box(0.999_999_9f64);
        let b = std::hint::black_box(1e-9f64);
        let t0 = clock.now_ns();
        for _ in 0..PROBE_STEPS / LANES as u32 {
            for v in &mut x {
                *v = *v * a + b;
            }
        }
        std::hint::black_box(x);
        (clock.now_ns() - t0) as f64
    })
}

/// The memory probe's chain: `next[i]` is the index of the cache line after line `i`, one cycle through
/// every line of [`CHASE_BYTES`] in an order drawn from `seed` (Sattolo's shuffle, so one cycle).
fn chase_chain(seed: u64) -> Vec<usize> {
    let lines = CHASE_BYTES / 64;
    let mut order: Vec<usize> = (0..lines).collect();
    let mut rng = super::stats::SplitMix::new(seed);
    for i in (1..lines).rev() {
        let j = (rng.next_u64() % i as u64) as usize;
        order.swap(i, j);
    }
    let mut next = vec![0usize; lines * 8];
    for w in 0..lines {
        next[order[w] * 8] = order[(w + 1) % lines] * 8;
    }
    next
}

/// Times 2 000 dependent loads through a 512 KiB buffer in a random cyclic order, 201 times, on `core`
/// (the buffer is built and walked once on that core first): the median, ns.
pub fn memory_probe_ns(core: Option<usize>) -> f64 {
    let next = chase_chain(0x5eed_c4a5e);
    median_on(core, PROBE_SAMPLES, move |clock| {
        let mut i = 0usize;
        let t0 = clock.now_ns();
        for _ in 0..CHASE_LOADS {
            i = std::hint::black_box(next[i]);
        }
        std::hint::black_box(i);
        (clock.now_ns() - t0) as f64
    })
}

/// Times 50 lockstep periods of the plain sequential loop over a clone of `nodes` (built
/// for [`STEP_TS_NS`]), 41 times, on `core`: the median, ns a period.
pub fn step_probe_ns(core: Option<usize>, nodes: &Nodes) -> f64 {
    median_on(core, STEP_SAMPLES, |clock| {
        let mut n = nodes.clone();
        let mut pace = Lockstep::new(
            STEP_TS_NS,
            sequential::policy_delay_periods(Policy::Chained),
        );
        let t0 = clock.now_ns();
        sequential::run(
            &mut n,
            Policy::Chained,
            STEP_TS_NS,
            STEP_PERIODS,
            &mut pace,
            &mut Unwatched,
        );
        let dt = (clock.now_ns() - t0) as f64;
        std::hint::black_box(n.plant.joint_angles());
        dt / STEP_PERIODS as f64
    })
}

/// The plain loop's nodes the step probe steps: the default scenario at [`STEP_TS_NS`] (`None` if it
/// cannot be built, which no default does).
pub fn step_probe_nodes() -> Option<Nodes> {
    let s = super::probe::scenario(
        &super::probe::Target::Plain,
        STEP_TS_NS,
        STEP_PERIODS,
        [0; 4],
    )
    .ok()?;
    s.build(false, None).ok().map(|b| b.nodes)
}

/// [`step_probe_ns`] on each of `cores`, in their order, ns a period.
pub fn step_probe_on(cores: &[usize], nodes: &Nodes) -> Vec<f64> {
    cores
        .iter()
        .map(|&c| step_probe_ns(Some(c), nodes))
        .collect()
}

/// The step probe beside one configuration's round, from two readings on its cores (`after_run`: right
/// after its fixed-Ts run; `after_answers`: right after its answers' bisections, each in the cores'
/// order): per core the mean of the two (the one there is if a reading is missing), then the largest
/// over the cores (the loop waits on its slowest worker), ns a period. `None` if no core has a finite,
/// positive reading.
pub fn step_beside(after_run: &[f64], after_answers: &[f64]) -> Option<f64> {
    let ok = |x: Option<&f64>| x.copied().filter(|v| v.is_finite() && *v > 0.0);
    (0..after_run.len().max(after_answers.len()))
        .filter_map(|i| match (ok(after_run.get(i)), ok(after_answers.get(i))) {
            (Some(a), Some(b)) => Some(0.5 * (a + b)),
            (a, b) => a.or(b),
        })
        .reduce(f64::max)
}

/// What each probe timed on each core of a round, in the cores' order, ns (the step probe's a period).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ByCore {
    /// [`compute_probe_ns`].
    pub compute: Vec<f64>,
    /// [`throughput_probe_ns`].
    pub throughput: Vec<f64>,
    /// [`memory_probe_ns`].
    pub memory: Vec<f64>,
    /// [`step_probe_ns`] (empty if the nodes could not be built).
    pub step: Vec<f64>,
}

/// Runs every probe on each of `cores`.
pub fn by_core(cores: &[usize]) -> ByCore {
    let nodes = step_probe_nodes();
    let each = |f: &dyn Fn(Option<usize>) -> f64| cores.iter().map(|&c| f(Some(c))).collect();
    ByCore {
        compute: each(&compute_probe_ns),
        throughput: each(&throughput_probe_ns),
        memory: each(&memory_probe_ns),
        step: nodes.map_or(Vec::new(), |n| step_probe_on(cores, &n)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chase_is_one_cycle_through_every_line() {
        let next = chase_chain(7);
        let lines = CHASE_BYTES / 64;
        let mut seen = vec![false; lines];
        let mut i = 0usize;
        for _ in 0..lines {
            assert_eq!(i % 8, 0);
            assert!(!seen[i / 8], "line {} visited twice", i / 8);
            seen[i / 8] = true;
            i = next[i];
        }
        assert_eq!(i, 0, "the chain closes after every line");
        assert!(seen.iter().all(|&s| s));
    }

    #[test]
    fn beside_a_round_the_slowest_cores_mean_of_its_two_readings() {
        // core 0: (400 + 500) / 2 = 450; core 1: (420 + 440) / 2 = 430; the larger is core 0's
        assert_eq!(step_beside(&[400.0, 420.0], &[500.0, 440.0]), Some(450.0));
        // a missing or broken reading leaves the other one
        assert_eq!(step_beside(&[400.0], &[]), Some(400.0));
        assert_eq!(step_beside(&[f64::NAN, 300.0], &[0.0, 310.0]), Some(305.0));
        assert_eq!(step_beside(&[f64::NAN], &[f64::INFINITY]), None);
        assert_eq!(step_beside(&[], &[]), None);
    }

    #[test]
    fn every_probe_takes_time() {
        assert!(compute_probe_ns(None) > 0.0);
        assert!(throughput_probe_ns(None) > 0.0);
        assert!(memory_probe_ns(None) > 0.0);
        let nodes = step_probe_nodes().expect("the default plain scenario builds");
        assert!(step_probe_ns(None, &nodes) > 0.0);
    }
}
