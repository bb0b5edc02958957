//! Benchmarks and budgets: what the partitioned loop sustains on this machine, where each period's time
//! goes, and the baselines measured beside it (`deltaloop bench min-ts`, `deltaloop budget`; results and
//! method in `docs/benchmarks.md`).
//!
//! * [`search`]: the shortest-sampling-time search (bracketing, bisection, full-length confirmation);
//! * [`probe`]: one measured run of a configuration (runtime or the real-time plain loop), and the
//!   definition of the work-bound sampling time;
//! * [`plain_rt`]: the real-time plain loop, the sequential no-links baseline;
//! * [`noise`]: the machine's noise floor (oslat-style spinning) and the miss ratio it alone causes;
//! * [`min_ts`]: the benchmark with its ratios; [`crate::plot::bench`]: its CSV and SVG files;
//! * [`budget`]: the per-period breakdown and the load sweep; [`t800`]: the FLOP and byte counts and their
//!   projection onto the paper's transputers;
//! * [`floor`]: the floor under the critical path, measured in the same run (same-size ping-pongs, board
//!   steps, the plant's hand-over, clock reads);
//! * [`compare`]: `--compare BASE.json`, a run against a saved one, and what a run records of its build;
//! * [`clock_cal`]: `Instant::now` against the TSC, and whether the TSC is sound on the loop's cores;
//! * [`machine`]: the description of the machine;
//! * [`rounds`]: what each round measures besides the loops, host states, ratios within rounds;
//! * [`stats`]: medians, order-statistic intervals, the sign test, Holm, the seeded shuffle of the rounds.

/// The longest single run a benchmark makes, s (1 h): one `bench wakeup` (its three modes), one run of
/// `bench min-ts` at its `--max-ts`, one of `budget` at its `--ts`. A timed run cannot be stopped halfway
/// with a result, and each flag's own bound would let a product of two of them last for days.
pub const MAX_RUN_S: f64 = 3600.0;

pub mod budget;
pub mod clock_cal;
pub mod compare;
pub mod floor;
pub mod machine;
pub mod min_ts;
pub mod network;
pub mod noise;
pub mod plain_rt;
pub mod probe;
pub mod rounds;
pub mod search;
pub mod stats;
pub mod t800;
pub mod wakeup;
pub mod work_probe;
