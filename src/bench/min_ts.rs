//! `deltaloop bench min-ts`: for each placement, policy and link kind, the shortest sampling time whose
//! deadline-miss ratio stays at or below a threshold, beside its baselines measured in the same run: the
//! sequential plain loop on one core, the machine's noise floor, and the core-to-core ping-pong.

use std::collections::BTreeMap;

type Result<T, E = super::probe::ProbeError> = std::result::Result<T, E>;
use serde::Serialize;

use super::floor::{floor, ratio, Floor};
use super::machine::Machine;
use super::noise::{NoiseFloor, NoiseSummary};
use super::probe::{measure, measure_logged, Links, Measured, RunSetup, Target};
use super::rounds::{
    between_pingpongs, by_host_state, host_states, judge, measure_round_floor, paired_by_round,
    run_states, HostStates, ProcessOverThread, RatioStat, RoundFloor, StateFigures,
};
use super::search::{search, ProbePoint, SearchSpec};
use super::stats::{median_interval_rank, rounds_needed, SplitMix, Stat, CONFIDENCE};
use crate::runtime::account::causes::MissesByCause;
use crate::runtime::account::run_report::Percentiles;
use crate::runtime::{Isolation, Policy};
use deltaloop_channels::{LinkKind, ProcessLinkKind};

/// What to measure.
#[derive(Debug, Clone)]
pub struct MinTsOptions {
    /// The configurations to search, in order.
    pub targets: Vec<Target>,
    /// The search (its `start_ns` is the first probe of every target).
    pub search: SearchSpec,
    /// How long the noise-floor recording spins on each core, ns.
    pub noise_ns: u64,
    /// Ping-pong samples (each of 100 round trips).
    pub pingpong_samples: usize,
    /// Cores the noise floor spins on (empty: all allowed cores).
    pub noise_cores: Vec<usize>,
    /// How every measured loop runs; its `harden` is also the noise floor's (every spinning thread's).
    pub setup: RunSetup,
    /// Rounds of fixed-Ts runs after the searches (every configuration once per round, in a shuffled
    /// order), at least 1.
    pub rounds: usize,
    /// The seed of the rounds' orders.
    pub seed: u64,
    /// How long each round's noise recording spins on each core, ns.
    pub round_noise_ns: u64,
    /// The longest loop time of one configuration's run in a round, ns (its cycles are
    /// `min(--cycles, max(1000, this / Ts))`): 0.3 s by default (15 000 periods at the rounds' 20 us),
    /// 0.2 s with `--quick`. The answers do not come from this run but from the round's bisections; the
    /// work figures do, and over forty rounds of 0.3 s runs they repeated within +-15 % over the step
    /// probe across a change of host speed (docs/benchmarks.md, "Measured: forty rounds in five
    /// minutes").
    pub round_run_max_ns: u64,
    /// The threshold of `min_ts_over_floor_s`: the loop's miss ratio over the do-nothing loop's on the same
    /// cores.
    pub miss_ratio_over_floor: f64,
    /// The sampling time of every configuration's run in the rounds, ns; `None`: each configuration's own
    /// search answer (raw, else loop-bound, else over-floor, else its best probe), the behaviour before
    /// `--rounds-ts`. A fixed Ts makes the rounds' figures comparable from run to run and between
    /// configurations: the search answers of two runs differ by 2-5x on this host, and the chained loops'
    /// critical path p99 grows with the Ts it is measured at (docs/benchmarks.md, "The rounds' Ts").
    pub rounds_ts_ns: Option<u64>,
    /// `--sustain N`: also search `sustained_min_ts_s`, whose confirmation runs N periods (none: not
    /// asked; at most [`MAX_SUSTAIN_PERIODS`]).
    pub sustain: Option<u64>,
    /// The round answers (the default; `--no-round-answers` turns them off): in each round, a bisection
    /// on the grid ([`super::search::grid_bisect`]) around the search's loop-bound and over-floor answers,
    /// so those answers are medians with an interval over the rounds.
    pub round_answers: bool,
}

/// `bench min-ts`'s rounds by default (`--quick`: 6). Three quiet back-to-back runs of 20 rounds
/// repeated the answers within +-4-24 %; of 40 rounds (211-230 s a run, with the rounds' runs at 0.3 s
/// and the bisections sharing their runs) every answer, own work bound and p50 within +-15 % over the
/// step probe while the host sped up; a bootstrap of the 20-round runs' rounds put the chance that all
/// five configurations' answers repeat within +-15 % at 0.56 (loop-bound) and 0.09 (over-floor) for 20
/// rounds, 0.83 and 0.35 for 40 (docs/benchmarks.md, "Measured: the step probe beside each run" and
/// "Forty rounds in five minutes").
pub const DEFAULT_ROUNDS: usize = 40;

/// An answer's value over the rounds (the round answers): each round's bisection on the grid over the
/// search's range, in the same round's host state and against the same round's floor.
#[derive(Debug, Clone, Serialize)]
pub struct RoundAnswer {
    /// The median over the rounds, s (null: no probe passed in half the rounds or more).
    pub median_s: Option<f64>,
    /// `[low, high]` of the median from order statistics, s; a round whose short search found nothing
    /// counts as above every value, so `high` is null when such rounds reach the interval.
    pub ci95_s: [Option<f64>; 2],
    /// The probability that the interval covers the true median.
    pub coverage: f64,
    /// The rounds whose short search found a passing Ts.
    pub found_in: usize,
    /// The rounds searched.
    pub rounds: usize,
    /// Each round's value, s (null: every probe of its bisection failed: above the grid).
    pub per_round_s: Vec<Option<f64>>,
    /// The grid's lowest and highest points, s (the search's range; the loop-bound grid below the raw
    /// answer).
    pub grid_s: [f64; 2],
    /// The rounds whose value is the grid's lowest point: every probe passed, so the round's answer is
    /// that point or below it (their count says how far the median can be read as an upper bound).
    pub at_low_end: usize,
}

impl RoundAnswer {
    /// The statistic of the rounds' values (`None`: none found in that round) on the grid `grid` (its
    /// lowest and highest points, ns).
    fn of(values: &[Option<f64>], grid: (u64, u64)) -> Option<RoundAnswer> {
        let all: Vec<f64> = values.iter().map(|v| v.unwrap_or(f64::INFINITY)).collect();
        let st = Stat::of(&all)?;
        let finite = |x: f64| x.is_finite().then_some(x);
        Some(RoundAnswer {
            median_s: finite(st.median),
            ci95_s: [finite(st.ci95[0]), finite(st.ci95[1])],
            coverage: st.coverage,
            found_in: values.iter().filter(|v| v.is_some()).count(),
            rounds: values.len(),
            per_round_s: values.to_vec(),
            grid_s: [grid.0 as f64 * 1e-9, grid.1 as f64 * 1e-9],
            at_low_end: values
                .iter()
                .filter(|v| v.is_some_and(|v| deltaloop_number::seconds_to_ns(v) <= grid.0))
                .count(),
        })
    }
}

/// The most periods `--sustain N` runs in one confirmation: 1e7 (200 s of loop time at 20 us, and each
/// run keeps 4 bytes a period per worker for the gap-free figures: 40 MB a worker).
pub const MAX_SUSTAIN_PERIODS: u64 = 10_000_000;

/// The fewest periods `--sustain N` runs: 1000 (fewer hold nothing for long).
pub const MIN_SUSTAIN_PERIODS: u64 = 1_000;

/// A probe's criterion for `sustained_min_ts_s`: the miss ratio over the floor, or 1 (fails at any
/// threshold below 1) when the run tripped to its safe state or the plant faulted.
pub fn sustained_ratio(m: &Measured, floor_miss_ratio: f64) -> f64 {
    if m.trip.is_some() || m.plant_fault.is_some() {
        1.0
    } else {
        m.miss_ratio - floor_miss_ratio
    }
}

/// One configuration in one round: a fixed-Ts run of `--cycles` periods (at most about a second of loop
/// time) and the floor measured after it.
#[derive(Debug, Clone, Serialize, Default)]
pub struct RoundFigures {
    /// The round, from 0.
    pub round: usize,
    /// Its place in the round's order, from 0.
    pub position: usize,
    /// Sampling time, ns.
    pub ts_ns: u64,
    /// Periods run.
    pub cycles: u64,
    /// Deadline-miss ratio, all causes.
    pub miss_ratio: f64,
    /// Own-caused misses over the periods checked.
    pub own_miss_ratio: f64,
    /// The do-nothing loop's miss ratio at this Ts on the same cores, from this round's noise recording.
    pub floor_miss_ratio: f64,
    /// `miss_ratio - floor_miss_ratio`.
    pub miss_ratio_over_floor: f64,
    /// The misses by cause.
    pub misses_by_cause: MissesByCause,
    /// D/A values that latched (0: nothing latched, no chained critical path measured).
    pub latched: u64,
    /// The work bound (p99 of the larger of the critical path and the busiest worker), s (null: nothing
    /// measured).
    pub work_bound_ts_s: Option<f64>,
    /// The critical path at p50, ns.
    pub critical_path_p50_ns: Option<u64>,
    /// The critical path at p99, ns.
    pub critical_path_p99_ns: Option<u64>,
    /// The busiest worker's busy time per period at p50, ns.
    pub busiest_worker_p50_ns: Option<u64>,
    /// Median hop of the cross-core links on the path (chained), ns.
    pub cross_core_hop_p50_ns: Option<u64>,
    /// The same links' hop at p99 (the median over them of each link's p99; chained), ns.
    pub cross_core_hop_p99_ns: Option<u64>,
    /// The p99 of the per-period work (critical path and busiest worker, the larger) over the periods no
    /// detected gap touched, s.
    pub own_work_bound_ts_s: Option<f64>,
    /// The share of the periods left out of it.
    pub own_work_left_out: Option<f64>,
    /// The floor under the critical path at p50, ns.
    pub floor_p50_ns: Option<u64>,
    /// `critical_path_p50_ns / floor_p50_ns`.
    pub critical_path_over_floor_p50: Option<f64>,
    /// Per cross-core link on the path: the loop's hop p50 over the same-size rtrb ping-pong's, this round.
    pub hops_over_same_size_pingpong: BTreeMap<String, f64>,
    /// The median of those.
    pub hop_over_same_size_pingpong: Option<f64>,
    /// Process isolation only (absent otherwise): per cross-core link on the path, the loop's hop p50
    /// over the same-size ping-pong over memfd links between the same cores, this round.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub hops_over_same_size_memfd_pingpong: BTreeMap<String, f64>,
    /// Process isolation only: the median of those.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hop_over_same_size_memfd_pingpong: Option<f64>,
    /// Process isolation only: the same-size memfd ping-pong p50 over the same-size rtrb ping-pong p50
    /// between the same cores, median over the hops, this round.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memfd_over_rtrb_pingpong: Option<f64>,
    /// `cross_core_hop_p50_ns` over this round's cache-line ping-pong.
    pub hop_over_pingpong: Option<f64>,
    /// `work_bound_ts_s` over this round's fixed-work compute probe.
    pub work_bound_over_compute_probe: Option<f64>,
    /// `critical_path_p50_ns` over this round's fixed-work compute probe.
    pub critical_path_p50_over_compute_probe: Option<f64>,
    /// The step probe beside this run ([`super::work_probe::step_beside`]: the plain loop's lockstep
    /// period timed on this run's cores right after its fixed-Ts run and right after its answers'
    /// bisections), ns a period: the yardstick of the `*_over_step_probe` figures (none: not measured).
    pub step_probe_ns: Option<f64>,
    /// `loop_bound_min_ts_s` over `step_probe_ns`: the answer in periods of the plain loop's lockstep
    /// work on the same cores in the same minute (dimensionless).
    pub loop_bound_over_step_probe: Option<f64>,
    /// `min_ts_over_floor_s` over `step_probe_ns`.
    pub min_ts_over_floor_over_step_probe: Option<f64>,
    /// `own_work_bound_ts_s` over `step_probe_ns`.
    pub own_work_bound_over_step_probe: Option<f64>,
    /// `critical_path_p50_ns` over `step_probe_ns`.
    pub critical_path_p50_over_step_probe: Option<f64>,
    /// `busiest_worker_p50_ns` over `step_probe_ns`.
    pub busiest_worker_p50_over_step_probe: Option<f64>,
    /// The round answers: this round's bisection on the grid around the search's loop-bound answer, s
    /// (null: turned off, no search answer to start from, or no probe passed).
    pub loop_bound_min_ts_s: Option<f64>,
    /// The same around the search's over-floor answer, against this round's floor, s.
    pub min_ts_over_floor_s: Option<f64>,
    /// The cache-line ping-pong p50 around this round's fixed-Ts run, the larger of the one right
    /// before and the one right after it, ns ([`super::rounds::between_pingpongs`]): the host state it
    /// ran in, which `by_host_state` groups the rounds by.
    pub run_pingpong_p50_ns: f64,
}

/// One configuration's answer.
#[derive(Debug, Clone, Serialize)]
pub struct MinTsResult {
    /// Placement preset or spec (`plain-sequential`: the plain loop).
    pub placement: String,
    /// `chained` or `pipelined`.
    pub policy: Policy,
    /// Link kind (`none` for the plain loop; in process isolation: of the links inside a worker process).
    pub link: Links,
    /// Where the workers ran: `thread` (the plain loop too) or `process`.
    pub isolation: Isolation,
    /// The links between the worker processes (`memfd`; null in thread isolation).
    pub process_link: Option<ProcessLinkKind>,
    /// The shortest sampling time found, s (null when even the longest probed period failed).
    pub min_ts_s: Option<f64>,
    /// The loop-bound shortest sampling time: the smallest Ts at which the misses the loop causes itself
    /// (`own`) stay at or below the threshold, host- and OS-caused ones counted beside it, s. With the
    /// round answers (the default) the median over the rounds (`round_loop_bound_min_ts`; null when half
    /// the rounds or more found none on their grid), else the search's answer (null: even the longest
    /// probed period failed, i.e. the loop's own work is longer than it).
    pub loop_bound_min_ts_s: Option<f64>,
    /// Its interval over the rounds, s (order statistics; a null end: rounds that found none reach it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loop_bound_min_ts_s_ci95: Option<[Option<f64>; 2]>,
    /// The search's own loop-bound answer, s: one search, one sample of the host.
    pub search_loop_bound_min_ts_s: Option<f64>,
    /// The misses by cause of the search's full-length run at `search_loop_bound_min_ts_s`.
    pub loop_bound_misses_by_cause: Option<MissesByCause>,
    /// The miss ratio (all causes) of that run.
    pub loop_bound_miss_ratio: Option<f64>,
    /// Why `loop_bound_min_ts_s` is null, when it is (the search found none, or the rounds found too few);
    /// with the round answers, also why the search found none where the rounds found one.
    pub loop_bound_none_reason: Option<String>,
    /// The shortest Ts at which the loop's miss ratio exceeds the do-nothing loop's on the same cores (the
    /// noise recording's, no work) by at most `--miss-ratio-over-floor`, s: with the round answers the
    /// median over the rounds (`round_min_ts_over_floor`), else the search's (null: not up to `--max-ts`).
    pub min_ts_over_floor_s: Option<f64>,
    /// Its interval over the rounds, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_ts_over_floor_s_ci95: Option<[Option<f64>; 2]>,
    /// The search's own over-floor answer, s.
    pub search_min_ts_over_floor_s: Option<f64>,
    /// The probes of that search (their `miss_ratio` is the excess over the floor).
    pub over_floor_probes: Vec<ProbePoint>,
    /// With `--sustain N` (absent without it): the shortest Ts at which the loop, with the setup the
    /// benchmark runs it with, ran N periods without a trip (the control board's safe stop, a plant fault)
    /// and within `--miss-ratio-over-floor` over the floor, s (null: none up to `--max-ts`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sustained_min_ts_s: Option<Option<f64>>,
    /// With `--sustain N`: the probes of that search (a tripped run's `miss_ratio` is 1), and why the
    /// answer is null when it is (the last full-length run's trip or its ratio).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sustained_probes: Option<Vec<ProbePoint>>,
    /// With `--sustain N`, when `sustained_min_ts_s` is null: why.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sustained_none_reason: Option<String>,
    /// With the round answers (absent with `--no-round-answers`): the loop-bound answer over the rounds
    /// (null: the search found no answer to centre the grid on).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub round_loop_bound_min_ts: Option<Option<RoundAnswer>>,
    /// With the round answers: the over-floor answer over the rounds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub round_min_ts_over_floor: Option<Option<RoundAnswer>>,
    /// Where the rounds ran, s: `min_ts_s`, else `loop_bound_min_ts_s`, else `min_ts_over_floor_s`, else
    /// the best probe's Ts (`rounds_ts_from` says which).
    pub rounds_ts_s: f64,
    /// Which answer the rounds ran at.
    pub rounds_ts_from: &'static str,
    /// Periods of each round's run.
    pub rounds_cycles: u64,
    /// The p99 of the per-period work over the periods no detected gap touched, median over rounds, s:
    /// what the loop's own work needs, the host's stolen periods left out (critical path and busiest
    /// worker, the larger; see `probe::own_work_bound`).
    pub own_work_bound_ts_s: Option<f64>,
    /// Its interval.
    pub own_work_bound_ts_s_ci95: Option<[f64; 2]>,
    /// The share of the periods left out of it (no gap-free period: all), median over rounds.
    pub own_work_left_out: Option<f64>,
    /// `[low, high]` of the median `work_bound_ts_s` over rounds (order statistics), s.
    pub work_bound_ts_s_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `critical_path_p50_ns`.
    pub critical_path_p50_ns_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `critical_path_p99_ns`.
    pub critical_path_p99_ns_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `busiest_worker_p50_ns`.
    pub busiest_worker_p50_ns_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `cross_core_hop_p50_ns`.
    pub cross_core_hop_p50_ns_ci95: Option<[f64; 2]>,
    /// The cross-core hop at p99 (chained), median over rounds, ns.
    pub cross_core_hop_p99_ns: Option<u64>,
    /// Its interval.
    pub cross_core_hop_p99_ns_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `critical_path_over_floor_p50`.
    pub critical_path_over_floor_p50_ci95: Option<[f64; 2]>,
    /// The miss ratio of the rounds' runs at `rounds_ts_s`, median over rounds.
    pub round_miss_ratio: Option<f64>,
    /// Its interval.
    pub round_miss_ratio_ci95: Option<[f64; 2]>,
    /// The own-caused miss ratio of the rounds' runs, median.
    pub round_own_miss_ratio: Option<f64>,
    /// Its interval.
    pub round_own_miss_ratio_ci95: Option<[f64; 2]>,
    /// The rounds' miss ratio over the same round's do-nothing loop, median.
    pub round_miss_ratio_over_floor: Option<f64>,
    /// Its interval.
    pub round_miss_ratio_over_floor_ci95: Option<[f64; 2]>,
    /// Floor-normalised: the cross-core hop p50 over the same round's same-size rtrb ping-pong, median over
    /// rounds (comparable across host states).
    pub hop_over_same_size_pingpong: Option<f64>,
    /// Its interval.
    pub hop_over_same_size_pingpong_ci95: Option<[f64; 2]>,
    /// Process isolation only (absent otherwise): the cross-core hop p50 over the same round's same-size
    /// ping-pong over memfd links between the same cores (the process hop over its own floor), median.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hop_over_same_size_memfd_pingpong: Option<f64>,
    /// Its interval.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hop_over_same_size_memfd_pingpong_ci95: Option<[f64; 2]>,
    /// Floor-normalised: the work bound over the same round's fixed-work compute probe, median.
    pub work_bound_over_compute_probe: Option<f64>,
    /// Its interval.
    pub work_bound_over_compute_probe_ci95: Option<[f64; 2]>,
    /// Floor-normalised: the critical path p50 over the same round's compute probe, median.
    pub critical_path_p50_over_compute_probe: Option<f64>,
    /// Its interval.
    pub critical_path_p50_over_compute_probe_ci95: Option<[f64; 2]>,
    /// The step probe beside each round's run ([`RoundFigures::step_probe_ns`]), median over the rounds, ns
    /// a period.
    pub step_probe_ns: Option<f64>,
    /// Its interval.
    pub step_probe_ns_ci95: Option<[f64; 2]>,
    /// Host-speed-normalised: each round's loop-bound answer over the step probe beside it, median over
    /// the rounds that found an answer (dimensionless: periods of the plain loop's lockstep work).
    pub loop_bound_over_step_probe: Option<f64>,
    /// Its interval.
    pub loop_bound_over_step_probe_ci95: Option<[f64; 2]>,
    /// The same for the over-floor answer.
    pub min_ts_over_floor_over_step_probe: Option<f64>,
    /// Its interval.
    pub min_ts_over_floor_over_step_probe_ci95: Option<[f64; 2]>,
    /// The same for the own work bound.
    pub own_work_bound_over_step_probe: Option<f64>,
    /// Its interval.
    pub own_work_bound_over_step_probe_ci95: Option<[f64; 2]>,
    /// The same for the critical path p50.
    pub critical_path_p50_over_step_probe: Option<f64>,
    /// Its interval.
    pub critical_path_p50_over_step_probe_ci95: Option<[f64; 2]>,
    /// The same for the busiest worker's p50.
    pub busiest_worker_p50_over_step_probe: Option<f64>,
    /// Its interval.
    pub busiest_worker_p50_over_step_probe_ci95: Option<[f64; 2]>,
    /// Each round's figures, in round order.
    pub rounds: Vec<RoundFigures>,
    /// The figures of the rounds of each host state the rounds fell in ([`super::rounds::by_host_state`]:
    /// the answers `loop_bound_min_ts_s` and `min_ts_over_floor_s` (of the rounds that found one),
    /// `work_bound_ts_s`, `own_work_bound_ts_s`, `critical_path_p50_ns`, `critical_path_p99_ns`,
    /// `busiest_worker_p50_ns`, `cross_core_hop_p50_ns`): the raw figures two runs can be compared by
    /// when their rounds caught the host's states in other shares.
    pub by_host_state: Vec<StateFigures>,
    /// Miss ratio of the full-length run at `min_ts_s` (when none was found: of the last full-length run,
    /// or else of the probe with the lowest miss ratio; the work bound and latencies below come from that
    /// same run).
    pub miss_ratio: f64,
    /// Cycles of that run.
    pub cycles: u64,
    /// The misses of that run by cause (`host`, `os`, `own`, `unexplained`).
    pub misses_by_cause: MissesByCause,
    /// The work-bound sampling time, s: the p99 of the larger of the critical path of one period (chained:
    /// sample-to-latch latency; pipelined: the busiest worker) and the busiest worker's busy time per
    /// period; the median over the rounds (0 when no round measured any work).
    pub work_bound_ts_s: f64,
    /// The median of the work bound, s.
    pub work_p50_s: f64,
    /// Which bound binds at p99: the critical path or the busiest worker (null: nothing measured).
    pub binds: Option<crate::bench::probe::Binds>,
    /// End-to-end (sample to D/A latch) latency at `min_ts_s`, ns.
    pub e2e_latency_ns: Percentiles,
    /// What the noise floor alone allows for this loop's median work (the noise model of `noise.rs`, on
    /// the cores the loop ran on), s
    /// (null: the noise alone forbids the threshold at every Ts up to 10 ms).
    pub noise_min_ts_s: Option<f64>,
    /// `min_ts_s / noise_min_ts_s`.
    pub vs_noise: Option<f64>,
    /// Median hop of the links that cross cores at `min_ts_s`, ns (chained only: a pipelined hop waits a
    /// period by design; `dac->plant` is left out for the same reason: the plant reads it at its release).
    pub cross_core_hop_p50_ns: Option<u64>,
    /// The critical path of that run at p50, ns (chained: sample to latch; pipelined: the busiest worker).
    pub critical_path_p50_ns: u64,
    /// The critical path at p99, ns.
    pub critical_path_p99_ns: u64,
    /// The busiest worker's busy time per period at p50, ns.
    pub busiest_worker_p50_ns: u64,
    /// The floor under that run's critical path at p50, measured right after it ([`super::floor`]), ns.
    pub floor_p50_ns: Option<u64>,
    /// The floor at p99, ns.
    pub floor_p99_ns: Option<u64>,
    /// `critical_path_p50_ns / floor_p50_ns`.
    pub critical_path_over_floor_p50: Option<f64>,
    /// `critical_path_p99_ns / floor_p99_ns`.
    pub critical_path_over_floor_p99: Option<f64>,
    /// The floor's parts.
    pub floor: Option<Floor>,
    /// Everything measured at `min_ts_s`.
    #[serde(skip)]
    pub measured: Option<Measured>,
    /// The probes of the search.
    pub probes: Vec<ProbePoint>,
    /// The misses by cause of each probe of the search, in the same order.
    pub probe_causes: Vec<MissesByCause>,
    /// The probes of the loop-bound search (their `miss_ratio` is the own-caused one).
    pub loop_bound_probes: Vec<ProbePoint>,
    /// The misses by cause of each, and its miss ratio of all causes.
    pub loop_bound_probe_causes: Vec<(f64, MissesByCause)>,
}

/// The ratios the report prints. Those of two search answers (`*_min_ts`, `min_ts_over_*`) are single
/// values; the others are taken within each round (same round, same host state) and carry the rounds'
/// median, interval and values; the comparisons (a link kind against rtrb, a configuration against the plain
/// loop) also carry the sign test, its Holm-adjusted p-value over all of them and a verdict.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Ratios {
    /// Per placement/policy: min Ts with mpsc links over min Ts with rtrb links (one search each).
    pub mpsc_over_rtrb_min_ts: BTreeMap<String, RatioStat>,
    /// Per placement/policy: min Ts with crossbeam links over min Ts with rtrb links (one search each).
    pub crossbeam_over_rtrb_min_ts: BTreeMap<String, RatioStat>,
    /// Per placement/policy (chained): cross-core hop p50 with mpsc over rtrb, within rounds (comparison).
    pub mpsc_over_rtrb_hop_p50: BTreeMap<String, RatioStat>,
    /// Per placement/policy (chained): cross-core hop p50 with crossbeam over rtrb (comparison).
    pub crossbeam_over_rtrb_hop_p50: BTreeMap<String, RatioStat>,
    /// Per placement/policy: work bound with mpsc over rtrb, within rounds (comparison).
    pub mpsc_over_rtrb_work_bound: BTreeMap<String, RatioStat>,
    /// Per placement/policy: work bound with crossbeam over rtrb (comparison).
    pub crossbeam_over_rtrb_work_bound: BTreeMap<String, RatioStat>,
    /// Per configuration: work bound over the plain sequential loop's, within rounds (comparison).
    pub work_bound_over_plain: BTreeMap<String, RatioStat>,
    /// Per configuration: min Ts over what the noise floor alone allows for its work (one search).
    pub min_ts_over_noise: BTreeMap<String, RatioStat>,
    /// Per chained configuration: cross-core hop p50 over the same round's cache-line ping-pong.
    pub hop_over_pingpong: BTreeMap<String, RatioStat>,
    /// Per chained configuration and cross-core link: the loop's hop p50 over the same-size rtrb
    /// ping-pong's one way p50 between the same cores, within rounds.
    pub hop_over_same_size_pingpong: BTreeMap<String, RatioStat>,
    /// Per configuration: critical path p50 over the floor p50, within rounds.
    pub critical_path_over_floor_p50: BTreeMap<String, RatioStat>,
    /// Per configuration: min Ts over the plain sequential loop's min Ts (one search each).
    pub min_ts_over_plain: BTreeMap<String, RatioStat>,
    /// With `--isolations thread,process` (absent otherwise): per process configuration, its figures over
    /// the thread configuration of the same placement, policy and link, within rounds (comparisons).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub process_over_thread: BTreeMap<String, ProcessOverThread>,
}

/// How the rounds ran and how far their intervals reach.
#[derive(Debug, Clone, Serialize)]
pub struct RoundsInfo {
    /// Rounds run.
    pub rounds: usize,
    /// The seed of their orders (`--seed` runs the same orders again).
    pub seed: u64,
    /// The coverage of a `_ci95` interval over all the rounds: the probability that it holds the median
    /// (order statistics; 0.969 for 6 rounds, [min, max]).
    pub coverage: f64,
    /// The order statistics the interval takes (1-based: `[X_(k), X_(n+1-k)]`).
    pub interval_rank: usize,
    /// How many comparisons the verdicts were corrected for (Holm).
    pub comparisons: usize,
    /// The fewest rounds with which one of them can come out significant (sign test, Holm, 0.05).
    pub rounds_needed_for_a_verdict: usize,
    /// The longest loop time of one round's run, s (a run's cycles are `min(--cycles, that / Ts)`).
    pub max_run_s: f64,
}

/// The whole benchmark, as printed by `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct MinTsReport {
    /// One entry per configuration.
    pub results: Vec<MinTsResult>,
    /// The noise floor.
    pub noise_floor: NoiseSummary,
    /// Core-to-core one-way latency of one cache line, median over the samples, ns.
    pub pingpong_one_way_ns: f64,
    /// Its smallest sample, ns.
    pub pingpong_one_way_min_ns: f64,
    /// One clock read, ns (mean of 10^6).
    pub clock_read_ns: f64,
    /// The frame each link carries, bytes.
    pub frame_sizes: Vec<super::floor::FrameSize>,
    /// The ratios.
    pub ratios: Ratios,
    /// The rounds: their number, seed and interval coverage.
    pub rounds: RoundsInfo,
    /// Each round's floor and the host states the rounds fell into.
    pub host_states: HostStates,
    /// The machine.
    pub machine: Machine,
    /// What the binary was built from.
    pub build: super::compare::BuildInfo,
    /// Load average at the end of the run.
    pub loadavg_1min_end: f64,
    /// The search settings.
    pub settings: Settings,
    /// The noise model's miss ratio over a grid of `Ts`, for plots: (ts_s, no work, per configuration).
    #[serde(skip)]
    pub noise_curves: Vec<NoiseCurve>,
    /// The raw noise recording (for `noise-gaps.csv`).
    #[serde(skip)]
    pub noise: NoiseFloor,
}

/// A noise-model curve: the miss ratio the noise alone causes, against `Ts`, for a given work.
#[derive(Debug, Clone)]
pub struct NoiseCurve {
    /// Label (`noise, no work` or the configuration).
    pub label: String,
    /// Work per period, ns.
    pub work_ns: u64,
    /// (Ts s, miss ratio).
    pub points: Vec<(f64, f64)>,
}

/// The settings of a run, echoed in its report.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    /// Miss-ratio threshold.
    pub miss_ratio: f64,
    /// Cycles of the reported runs.
    pub cycles: u64,
    /// Cycles of the steering probes.
    pub coarse_cycles: u64,
    /// Relative resolution.
    pub resolution: f64,
    /// First probe, s.
    pub start_ts_s: f64,
    /// Noise recording per core, s.
    pub noise_s: f64,
    /// `SCHED_FIFO` priority of the spinning threads, if asked.
    pub harden: Option<i32>,
    /// How released threads waited.
    pub wait: String,
    /// Synthetic load per node (plant, encoder, control, dac), ns.
    pub load_ns: [u64; 4],
    /// Rounds after the searches.
    pub rounds: usize,
    /// The threshold of `min_ts_over_floor_s`.
    pub miss_ratio_over_floor: f64,
    /// `--rounds-ts`: the rounds' fixed Ts, s; null: each configuration's search answer (`search`).
    pub rounds_ts_s: Option<f64>,
    /// `--sustain N`: the periods of `sustained_min_ts_s`'s confirmation runs (null: not asked).
    pub sustain: Option<u64>,
    /// Each round's noise recording per core, s.
    pub round_noise_s: f64,
    /// Where the counts came from: `sim` or the replay file (controller-only).
    pub plant: String,
}

pub use super::rounds::pingpong;

/// `sim`, or `replay:FILE` (controller-only).
pub fn plant_name(replay: Option<&crate::runtime::capture::counts_replay::Replay>) -> String {
    replay.map_or("sim".into(), |r| format!("replay:{}", r.path.display()))
}

/// `placement policy` (thread isolation), `placement policy process memfd` (process): the configurations
/// whose link kinds are compared with each other.
fn key(r: &MinTsResult) -> String {
    format!(
        "{} {}{}",
        r.placement,
        r.policy,
        super::probe::isolation_suffix(r.isolation, r.process_link)
    )
}

/// The configuration as it prints: `placement policy link` (thread), `... process memfd` (process).
pub fn label(r: &MinTsResult) -> String {
    format!(
        "{} {} {}{}",
        r.placement,
        r.policy,
        r.link,
        super::probe::isolation_suffix(r.isolation, r.process_link)
    )
}

/// The median hop of the cross-core links on a chained run's path, ns (`dac->plant` left out: the plant
/// takes the D/A codes at its next release by design, so that hop waits a period).
fn cross_hop(target: &Target, m: &Measured) -> Option<u64> {
    super::probe::cross_core_hop(target.policy(), &m.breakdown).map(|h| h.0)
}

/// The cycles of one round's run at `ts_ns`: `--cycles`, at most `max_ns` of loop time (at least 1000).
fn round_cycles(cycles: u64, ts_ns: u64, max_ns: u64) -> u64 {
    cycles.min((max_ns / ts_ns.max(1)).max(1000)).max(1)
}

/// One round's figures of one configuration, from its run and the floor measured after it.
fn round_figures(
    round: usize,
    position: usize,
    target: &Target,
    m: &Measured,
    fl: &Floor,
    rf: &RoundFloor,
    noise: &NoiseFloor,
) -> RoundFigures {
    let floor_miss = noise.on_cores(&m.cores).miss_ratio(m.ts_ns, 0);
    let w = &m.work;
    let cp =
        (w.critical_path_p50_ns > 0).then_some((w.critical_path_p50_ns, w.critical_path_p99_ns));
    let bw = (w.busiest_worker_p50_ns > 0).then_some(w.busiest_worker_p50_ns);
    let wb = (w.work_bound_p99_ns > 0 && cp.is_some()).then_some(w.work_bound_p99_ns as f64 * 1e-9);
    let hop = cross_hop(target, m);
    let hops: BTreeMap<String, f64> = fl
        .hops
        .iter()
        .filter(|h| h.hop_over_pingpong.is_finite() && h.loop_hop_p50_ns > 0)
        .map(|h| (h.link.to_string(), h.hop_over_pingpong))
        .collect();
    let memfd_hops: BTreeMap<String, f64> = fl
        .hops
        .iter()
        .filter_map(|h| Some((h.link.to_string(), h.hop_over_memfd_pingpong?)))
        .filter(|h| h.1.is_finite() && h.1 > 0.0)
        .collect();
    let memfd_over_rtrb: Vec<f64> = fl
        .hops
        .iter()
        .filter_map(|h| {
            let m = h.memfd_one_way_ns?.p50;
            (m > 0 && h.rtrb_one_way_ns.p50 > 0).then(|| m as f64 / h.rtrb_one_way_ns.p50 as f64)
        })
        .collect();
    let hop99 = super::probe::cross_core_hop(target.policy(), &m.breakdown).map(|h| h.1);
    let probe = rf.compute_probe_ns;
    let per_probe = |x: f64| (probe.is_finite() && probe > 0.0).then(|| x / probe);
    RoundFigures {
        round,
        position,
        ts_ns: m.ts_ns,
        cycles: m.cycles,
        miss_ratio: m.miss_ratio,
        own_miss_ratio: m.own_miss_ratio,
        floor_miss_ratio: floor_miss,
        miss_ratio_over_floor: m.miss_ratio - floor_miss,
        misses_by_cause: m.misses_by_cause,
        latched: m.e2e_latency_ns.count,
        work_bound_ts_s: wb,
        critical_path_p50_ns: cp.map(|c| c.0),
        critical_path_p99_ns: cp.map(|c| c.1),
        busiest_worker_p50_ns: bw,
        cross_core_hop_p50_ns: hop.filter(|h| *h > 0),
        cross_core_hop_p99_ns: hop99.filter(|h| *h > 0),
        own_work_bound_ts_s: m.own_work.map(|w| w.0 as f64 * 1e-9),
        own_work_left_out: m.own_work.map(|w| w.1),
        floor_p50_ns: (fl.floor_p50_ns > 0).then_some(fl.floor_p50_ns),
        critical_path_over_floor_p50: cp
            .map(|c| ratio(c.0, fl.floor_p50_ns))
            .filter(|v| v.is_finite()),
        hop_over_same_size_pingpong: {
            let v: Vec<f64> = hops.values().copied().collect();
            super::stats::median(&v)
        },
        hops_over_same_size_pingpong: hops,
        hop_over_same_size_memfd_pingpong: {
            let v: Vec<f64> = memfd_hops.values().copied().collect();
            super::stats::median(&v)
        },
        hops_over_same_size_memfd_pingpong: memfd_hops,
        memfd_over_rtrb_pingpong: super::stats::median(&memfd_over_rtrb),
        hop_over_pingpong: hop
            .filter(|h| *h > 0)
            .and_then(|h| (rf.pingpong_p50_ns > 0.0).then(|| h as f64 / rf.pingpong_p50_ns)),
        work_bound_over_compute_probe: wb.and_then(|x| per_probe(x * 1e9)),
        critical_path_p50_over_compute_probe: cp.and_then(|c| per_probe(c.0 as f64)),
        step_probe_ns: None,
        loop_bound_over_step_probe: None,
        min_ts_over_floor_over_step_probe: None,
        own_work_bound_over_step_probe: None,
        critical_path_p50_over_step_probe: None,
        busiest_worker_p50_over_step_probe: None,
        loop_bound_min_ts_s: None,
        min_ts_over_floor_s: None,
        run_pingpong_p50_ns: f64::NAN,
    }
}

impl RoundFigures {
    /// Sets `step_probe_ns` and the figures over it (each none where the figure or the probe is).
    fn set_step_probe(&mut self, step_ns: Option<f64>) {
        let step = step_ns.filter(|v| v.is_finite() && *v > 0.0);
        self.step_probe_ns = step;
        let over = |x: Option<f64>| step.and_then(|p| x.map(|x| x / p));
        self.loop_bound_over_step_probe = over(self.loop_bound_min_ts_s.map(|t| t * 1e9));
        self.min_ts_over_floor_over_step_probe = over(self.min_ts_over_floor_s.map(|t| t * 1e9));
        self.own_work_bound_over_step_probe = over(self.own_work_bound_ts_s.map(|t| t * 1e9));
        self.critical_path_p50_over_step_probe = over(self.critical_path_p50_ns.map(|v| v as f64));
        self.busiest_worker_p50_over_step_probe =
            over(self.busiest_worker_p50_ns.map(|v| v as f64));
    }
}

/// The figures [`MinTsResult::by_host_state`] splits by host state.
const BY_STATE: &[super::rounds::RoundFigure<RoundFigures>] = &[
    ("loop_bound_min_ts_s", |r| r.loop_bound_min_ts_s),
    ("min_ts_over_floor_s", |r| r.min_ts_over_floor_s),
    ("work_bound_ts_s", |r| r.work_bound_ts_s),
    ("own_work_bound_ts_s", |r| r.own_work_bound_ts_s),
    ("critical_path_p50_ns", |r| {
        r.critical_path_p50_ns.map(|v| v as f64)
    }),
    ("critical_path_p99_ns", |r| {
        r.critical_path_p99_ns.map(|v| v as f64)
    }),
    ("busiest_worker_p50_ns", |r| {
        r.busiest_worker_p50_ns.map(|v| v as f64)
    }),
    ("cross_core_hop_p50_ns", |r| {
        r.cross_core_hop_p50_ns.map(|v| v as f64)
    }),
];

/// The figures a result's host-state lines print: (key, scale, unit).
const STATE_SHOWN: &[(&str, f64, &str)] = &[
    ("loop_bound_min_ts_s", 1e6, "us"),
    ("min_ts_over_floor_s", 1e6, "us"),
    ("critical_path_p50_ns", 1.0, "ns"),
    ("busiest_worker_p50_ns", 1.0, "ns"),
];

/// The statistic of one figure over a result's rounds.
fn stat(rounds: &[RoundFigures], f: impl Fn(&RoundFigures) -> Option<f64>) -> Option<Stat> {
    let v: Vec<f64> = rounds.iter().filter_map(f).collect();
    Stat::of(&v)
}

/// Sets each figure key of `r` to its median over `r.rounds` and its `_ci95` beside it.
fn fold_rounds(r: &mut MinTsResult) {
    let rs = &r.rounds;
    let u = |x: Option<u64>| x.map(|v| v as f64);
    let wb = stat(rs, |x| x.work_bound_ts_s);
    let cp50 = stat(rs, |x| u(x.critical_path_p50_ns));
    let cp99 = stat(rs, |x| u(x.critical_path_p99_ns));
    let bw50 = stat(rs, |x| u(x.busiest_worker_p50_ns));
    let hop = stat(rs, |x| u(x.cross_core_hop_p50_ns));
    let hop99 = stat(rs, |x| u(x.cross_core_hop_p99_ns));
    let hmm = stat(rs, |x| x.hop_over_same_size_memfd_pingpong);
    let over = stat(rs, |x| x.critical_path_over_floor_p50);
    let miss = stat(rs, |x| Some(x.miss_ratio));
    let own_miss = stat(rs, |x| Some(x.own_miss_ratio));
    let of = stat(rs, |x| Some(x.miss_ratio_over_floor));
    let hss = stat(rs, |x| x.hop_over_same_size_pingpong);
    let wcp = stat(rs, |x| x.work_bound_over_compute_probe);
    let ccp = stat(rs, |x| x.critical_path_p50_over_compute_probe);
    let own = stat(rs, |x| x.own_work_bound_ts_s);
    (r.own_work_bound_ts_s, r.own_work_bound_ts_s_ci95) = Stat::pair(own);
    r.own_work_left_out = stat(rs, |x| x.own_work_left_out).map(|s| s.median);
    let ci = |s: &Option<Stat>| s.map(|s| s.ci95);
    let med_u = |s: &Option<Stat>| s.map(|s| s.median.round() as u64);
    if let Some(w) = wb {
        r.work_bound_ts_s = w.median;
    }
    r.work_bound_ts_s_ci95 = ci(&wb);
    if let Some(v) = med_u(&cp50) {
        r.critical_path_p50_ns = v;
    }
    r.critical_path_p50_ns_ci95 = ci(&cp50);
    if let Some(v) = med_u(&cp99) {
        r.critical_path_p99_ns = v;
    }
    r.critical_path_p99_ns_ci95 = ci(&cp99);
    if let Some(v) = med_u(&bw50) {
        r.busiest_worker_p50_ns = v;
    }
    r.busiest_worker_p50_ns_ci95 = ci(&bw50);
    if hop.is_some() {
        r.cross_core_hop_p50_ns = med_u(&hop);
    }
    r.cross_core_hop_p50_ns_ci95 = ci(&hop);
    r.cross_core_hop_p99_ns = med_u(&hop99);
    r.cross_core_hop_p99_ns_ci95 = ci(&hop99);
    (
        r.hop_over_same_size_memfd_pingpong,
        r.hop_over_same_size_memfd_pingpong_ci95,
    ) = Stat::pair(hmm);
    if let Some(o) = over {
        r.critical_path_over_floor_p50 = Some(o.median);
    }
    r.critical_path_over_floor_p50_ci95 = ci(&over);
    (r.round_miss_ratio, r.round_miss_ratio_ci95) = Stat::pair(miss);
    (r.round_own_miss_ratio, r.round_own_miss_ratio_ci95) = Stat::pair(own_miss);
    (
        r.round_miss_ratio_over_floor,
        r.round_miss_ratio_over_floor_ci95,
    ) = Stat::pair(of);
    (
        r.hop_over_same_size_pingpong,
        r.hop_over_same_size_pingpong_ci95,
    ) = Stat::pair(hss);
    (
        r.work_bound_over_compute_probe,
        r.work_bound_over_compute_probe_ci95,
    ) = Stat::pair(wcp);
    (
        r.critical_path_p50_over_compute_probe,
        r.critical_path_p50_over_compute_probe_ci95,
    ) = Stat::pair(ccp);
    let st = |f: fn(&RoundFigures) -> Option<f64>| Stat::pair(stat(rs, f));
    (r.step_probe_ns, r.step_probe_ns_ci95) = st(|x| x.step_probe_ns);
    (
        r.loop_bound_over_step_probe,
        r.loop_bound_over_step_probe_ci95,
    ) = st(|x| x.loop_bound_over_step_probe);
    (
        r.min_ts_over_floor_over_step_probe,
        r.min_ts_over_floor_over_step_probe_ci95,
    ) = st(|x| x.min_ts_over_floor_over_step_probe);
    (
        r.own_work_bound_over_step_probe,
        r.own_work_bound_over_step_probe_ci95,
    ) = st(|x| x.own_work_bound_over_step_probe);
    (
        r.critical_path_p50_over_step_probe,
        r.critical_path_p50_over_step_probe_ci95,
    ) = st(|x| x.critical_path_p50_over_step_probe);
    (
        r.busiest_worker_p50_over_step_probe,
        r.busiest_worker_p50_over_step_probe_ci95,
    ) = st(|x| x.busiest_worker_p50_over_step_probe);
}

/// The grid a round bisects: the R20 points ([`super::search::grid_points`]) over the search's whole
/// range, `min_ns` to `max_ns`, at or below `cap_s` if given (none: no grid point there). Not around the
/// search's answer: one search is one sample of the host, and three quiet runs' loop-bound searches of
/// one configuration answered 20.7, 7.4 and 8.7 us; a grid 2.5x either way of each (the first version)
/// held the first run's rounds at its low end, 8.9 us, against 4.0 us for the other two. Over the whole
/// range (48 points by default) a bisection takes 6 probes instead of 5, and every run probes the same
/// points wherever its search landed.
fn round_grid(search: &SearchSpec, cap_s: Option<f64>) -> Option<Vec<u64>> {
    let cap = cap_s.map_or(u64::MAX, deltaloop_number::seconds_to_ns);
    let g = super::search::grid_points(search.min_ns.max(1), search.max_ns.min(cap));
    (!g.is_empty()).then_some(g)
}

/// An answer the rounds take again: what bounds its grid, and which miss ratio its probes judge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RoundKind {
    /// `loop_bound_min_ts_s`: the own-caused miss ratio against `--miss-ratio`; the grid stops below the
    /// raw answer (the loop-bound answer is never above the raw one).
    LoopBound,
    /// `min_ts_over_floor_s`: the miss ratio over the round's floor against `--miss-ratio-over-floor`.
    OverFloor,
}

impl RoundKind {
    /// The highest Ts the grid may hold, s (none: no cap).
    fn cap_s(self, r: &MinTsResult) -> Option<f64> {
        match self {
            RoundKind::LoopBound => r.min_ts_s,
            RoundKind::OverFloor => None,
        }
    }

    /// The grid every round of `r` bisects ([`round_grid`]): the one both the probes and the report's
    /// `grid_s` are taken from.
    fn grid(self, opts: &MinTsOptions, r: &MinTsResult) -> Option<Vec<u64>> {
        round_grid(&opts.search, self.cap_s(r))
    }

    /// The miss ratio a probe must not exceed.
    fn threshold(self, opts: &MinTsOptions) -> f64 {
        match self {
            RoundKind::LoopBound => opts.search.miss_ratio,
            RoundKind::OverFloor => opts.miss_ratio_over_floor,
        }
    }

    /// The probe's ratio: own-caused misses, or all misses less the round's floor on the run's cores
    /// at `ts_ns`.
    fn ratio(self, m: &Measured, noise: &NoiseFloor, ts_ns: u64) -> f64 {
        match self {
            RoundKind::LoopBound => m.own_miss_ratio,
            RoundKind::OverFloor => m.miss_ratio - noise.on_cores(&m.cores).miss_ratio(ts_ns, 0),
        }
    }

    /// Its name in progress lines.
    fn what(self) -> &'static str {
        match self {
            RoundKind::LoopBound => "loop-bound",
            RoundKind::OverFloor => "over the floor",
        }
    }
}

/// The runs of one configuration's round bisections, by `(Ts, cycles)`: the loop-bound and the
/// over-floor bisections of a round walk the same grid (unless the raw answer caps the loop-bound one
/// below it) from the same middle point, and wherever both probe the same point the second takes the
/// first's run instead of a new one. Measured on 25 December 2026 (two default rounds): 16 of 55
/// probes were such repeats. Each answer is still its own bisection of runs of this round.
struct SharedRuns<T> {
    runs: Vec<((u64, u64), T)>,
}

impl<T> SharedRuns<T> {
    fn new() -> SharedRuns<T> {
        SharedRuns { runs: Vec::new() }
    }

    /// The run at `ts_ns` x `cycles`: the one already taken there, or a new one from `run`; and
    /// whether it was already taken.
    fn get<E>(
        &mut self,
        ts_ns: u64,
        cycles: u64,
        run: impl FnOnce() -> Result<T, E>,
    ) -> Result<(&T, bool), E> {
        let at = self.runs.iter().position(|(k, _)| *k == (ts_ns, cycles));
        let (i, taken) = match at {
            Some(i) => (i, true),
            None => {
                self.runs.push(((ts_ns, cycles), run()?));
                (self.runs.len() - 1, false)
            }
        };
        Ok((&self.runs[i].1, taken))
    }
}

/// One round's value of the answer `kind` of `r` (none: no grid to bisect): a bisection on
/// [`RoundKind::grid`] with steering-probe lengths, each probe judged on this round's floor `noise`,
/// its runs taken from `runs` where the round's other bisection has run there already.
/// A loop-bound round in which every probe failed takes the raw answer, its grid's cap: the search's
/// full-length run there held every miss, so the loop's own ones too.
fn round_answer(
    opts: &MinTsOptions,
    target: &Target,
    r: &MinTsResult,
    kind: RoundKind,
    noise: &NoiseFloor,
    runs: &mut SharedRuns<Measured>,
    mut progress: impl FnMut(&str),
) -> Result<Option<f64>> {
    let Some(grid) = kind.grid(opts, r) else {
        return Ok(None);
    };
    let thr = kind.threshold(opts);
    let out = super::search::grid_bisect(
        &grid,
        thr,
        |ts| opts.search.coarse_at(ts),
        |ts, cycles| {
            let (m, taken) = runs.get(ts, cycles, || measure(target, ts, cycles, &opts.setup))?;
            let ratio = kind.ratio(m, noise, ts);
            progress(&format!(
                "{}: Ts {:.3} us x {cycles} -> {ratio:.2e} {}{}",
                kind.what(),
                ts as f64 * 1e-3,
                if ratio <= thr { "pass" } else { "fail" },
                if taken {
                    " (the same run as the other answer's)"
                } else {
                    ""
                }
            ));
            Ok::<_, super::probe::ProbeError>(ratio)
        },
    )?;
    Ok(out.found.map(|t| t as f64 * 1e-9).or(kind.cap_s(r)))
}

/// One probe's progress line: `head: Ts X us x C -> what R pass` (the four searches' lines differ only in
/// `head` and `what`).
fn probe_line(head: &str, what: &str, p: &ProbePoint) -> String {
    format!(
        "{head}: Ts {:.3} us x {} -> {what} {:.2e} {}",
        p.ts_ns as f64 * 1e-3,
        p.cycles,
        p.miss_ratio,
        if p.pass { "pass" } else { "fail" },
    )
}

/// Runs the benchmark: one search per configuration (raw, loop-bound, over the floor), then `opts.rounds`
/// rounds of fixed-Ts runs, every configuration once per round in a shuffled order, each round with its
/// floor. `progress(line)` gets a line per probe and per phase.
///
/// # Errors
/// A configuration that cannot be built or run.
pub fn run_min_ts(opts: &MinTsOptions, progress: impl FnMut(&str)) -> Result<MinTsReport> {
    run_min_ts_logged(opts, progress, None)
}

/// [`run_min_ts`], the latency histograms of every round's run into `hlog` if given (`--hlog`).
///
/// # Errors
/// As [`run_min_ts`].
pub fn run_min_ts_logged(
    opts: &MinTsOptions,
    mut progress: impl FnMut(&str),
    mut hlog: Option<&mut crate::export::hlog::Rounds>,
) -> Result<MinTsReport> {
    let machine = Machine::detect();
    let cores = if opts.noise_cores.is_empty() {
        crate::runtime::host::cores::allowed_cores()
    } else {
        opts.noise_cores.clone()
    };
    progress(&format!(
        "noise floor: spinning {:.1} s on cores {cores:?}",
        opts.noise_ns as f64 * 1e-9
    ));
    let noise = NoiseFloor::measure(&cores, opts.noise_ns, opts.setup.harden);
    progress("ping-pong");
    let (pp_med, pp_min) = pingpong(opts.pingpong_samples);
    let clock_read = super::budget::clock_read_ns(1_000_000);
    let capacity = crate::scenario::Scenario::default().timing.link_capacity;
    let thr = opts.search.miss_ratio;
    let n = opts.targets.len();
    let mut results = Vec::new();
    for (i, target) in opts.targets.iter().enumerate() {
        // One full-length or probe run of this target at `ts` for `cycles` periods.
        let run_at = |ts, cycles| {
            crate::runtime::account::live::bench_run(i, None, ts, cycles); // --monitor's status
            measure(target, ts, cycles, &opts.setup)
        };
        let out = search(
            &opts.search,
            |ts, cycles| run_at(ts, cycles).map(|m| (m.miss_ratio, m)),
            |p, lo, hi| {
                progress(&format!(
                    "{}  (bracket {} .. {})",
                    probe_line(&format!("[{}/{n}] {target}", i + 1), "miss", p),
                    lo.map_or("?".into(), |v| format!("{:.3}", v as f64 * 1e-3)),
                    hi.map_or("?".into(), |v| format!("{:.3} us", v as f64 * 1e-3)),
                ))
            },
        )?;
        let probes: Vec<ProbePoint> = out.probes.iter().map(|p| p.0).collect();
        let probe_causes: Vec<MissesByCause> =
            out.probes.iter().map(|p| p.1.misses_by_cause).collect();
        let last_full = out
            .probes
            .iter()
            .rev()
            .find(|p| p.0.full)
            .map(|p| p.1.clone());
        // When nothing passed, report what the loop did at its best probe (lowest miss ratio; full-length
        // runs first), so the work bound and the latencies are still there to read.
        let best_probe = || {
            out.probes
                .iter()
                .min_by(|a, b| a.0.miss_ratio.total_cmp(&b.0.miss_ratio))
                .map(|p| p.1.clone())
        };
        let m = out
            .found
            .as_ref()
            .map(|f| f.1.clone())
            .or(last_full)
            .or_else(best_probe);
        let raw_ns = out.found.as_ref().map(|f| f.0);
        let (min_ts, m) = match (&out.found, m) {
            (Some((ts, _)), Some(m)) => (Some(*ts as f64 * 1e-9), Some(m)),
            (_, m) => (None, m),
        };
        let work_p50 = m.as_ref().map_or(0, |m| m.work.work_bound_p50_ns);
        let used = m.as_ref().map(|m| m.cores.clone()).unwrap_or_default();
        let noise_min = noise
            .on_cores(&used)
            .min_ts_ns(work_p50, thr)
            .map(|t| t as f64 * 1e-9);
        let hop = m.as_ref().and_then(|m| cross_hop(target, m));
        // The loop-bound search: the same search on the own-caused miss ratio, from the work bound up, and
        // never above the raw answer: own-caused misses are a subset of all misses, so the raw answer's
        // full-length run already holds the loop-bound criterion.
        let lb_max = raw_ns.map_or(opts.search.max_ns, |r| r.min(opts.search.max_ns));
        let lb_start = m
            .as_ref()
            .map_or(opts.search.start_ns, |m| m.work.critical_path_p99_ns)
            .clamp(opts.search.min_ns.max(1), lb_max);
        let lb = search(
            &SearchSpec {
                start_ns: lb_start,
                max_ns: lb_max,
                ..opts.search
            },
            |ts, cycles| run_at(ts, cycles).map(|m| (m.own_miss_ratio, m)),
            |p, _, _| {
                progress(&probe_line(
                    &format!("[{}/{n}] {target} loop-bound", i + 1),
                    "own-caused miss",
                    p,
                ))
            },
        )?;
        let (lb_ts, lb_m) = match (&lb.found, raw_ns, &out.found) {
            (Some(f), _, _) => (Some(f.0), Some(f.1.clone())),
            // nothing below the raw answer passed the full run: the raw answer's run holds it
            (None, Some(r), Some(f)) => (Some(r), Some(f.1.clone())),
            _ => (None, None),
        };
        let lb_reason = lb_ts.is_none().then(|| {
            let probes: Vec<_> = lb
                .probes
                .iter()
                .map(|p| (p.0, p.1.misses_by_cause))
                .collect();
            loop_bound_none_reason(&probes, thr, lb_max)
        });
        // The over-floor search: the miss ratio less the do-nothing loop's at the same Ts on the same cores.
        let of_max = if opts.miss_ratio_over_floor >= thr {
            lb_max
        } else {
            opts.search.max_ns
        };
        let of = search(
            &SearchSpec {
                start_ns: lb_ts
                    .unwrap_or(opts.search.start_ns)
                    .clamp(opts.search.min_ns.max(1), of_max),
                max_ns: of_max,
                miss_ratio: opts.miss_ratio_over_floor,
                ..opts.search
            },
            |ts, cycles| {
                run_at(ts, cycles).map(|m| {
                    let f = noise.on_cores(&m.cores).miss_ratio(ts, 0);
                    (m.miss_ratio - f, m)
                })
            },
            |p, _, _| {
                progress(&probe_line(
                    &format!("[{}/{n}] {target} over the floor", i + 1),
                    "miss over floor",
                    p,
                ))
            },
        )?;
        let of_ts = of.found.as_ref().map(|f| f.0).or(match &out.found {
            Some(f) if opts.miss_ratio_over_floor >= thr => Some(f.0),
            _ => None,
        });
        // `--sustain N`: the over-floor criterion held for N periods with no trip, from the over-floor
        // answer (a run that holds it that long holds it for the search's shorter runs too, mostly)
        let sustained = match opts.sustain {
            None => None,
            Some(periods) => {
                let sus = search(
                    &SearchSpec {
                        start_ns: of_ts
                            .or(lb_ts)
                            .unwrap_or(opts.search.start_ns)
                            .clamp(opts.search.min_ns.max(1), opts.search.max_ns),
                        miss_ratio: opts.miss_ratio_over_floor,
                        cycles: periods,
                        // each confirmation runs N periods (up to 1e7): the four 5 % steps only
                        max_full_runs: super::search::CONFIRM_TRIES,
                        // N periods each, as asked
                        full_max_ns: u64::MAX,
                        ..opts.search
                    },
                    |ts, cycles| {
                        run_at(ts, cycles).map(|m| {
                            let f = noise.on_cores(&m.cores).miss_ratio(ts, 0);
                            (sustained_ratio(&m, f), m)
                        })
                    },
                    |p, _, _| {
                        progress(&probe_line(
                            &format!("[{}/{n}] {target} sustained", i + 1),
                            "miss over floor",
                            p,
                        ))
                    },
                )?;
                let why =
                    sus.found
                        .is_none()
                        .then(|| match sus.probes.iter().rev().find(|p| p.0.full) {
                            Some((p, m)) => format!(
                                "the last {}-period run, at {:.3} us, {}",
                                p.cycles,
                                p.ts_ns as f64 * 1e-3,
                                match (&m.trip, &m.plant_fault) {
                                    (Some(t), _) => format!("tripped: {t}"),
                                    (None, Some(f)) => format!("ended with a plant fault: {f}"),
                                    _ => format!(
                                        "missed {:.2e} over the floor (threshold {:.0e})",
                                        p.miss_ratio, opts.miss_ratio_over_floor
                                    ),
                                }
                            ),
                            None => format!(
                                "no steering probe passed up to {:.1} us",
                                opts.search.max_ns as f64 * 1e-3
                            ),
                        });
                Some((
                    sus.found.as_ref().map(|f| f.0 as f64 * 1e-9),
                    sus.probes.iter().map(|p| p.0).collect::<Vec<_>>(),
                    why,
                ))
            }
        };
        let (rounds_ts, from) = match (opts.rounds_ts_ns, raw_ns, lb_ts, of_ts) {
            (Some(t), ..) => (t, "--rounds-ts"),
            (None, Some(t), _, _) => (t, "min_ts_s"),
            (None, None, Some(t), _) => (t, "loop_bound_min_ts_s"),
            (None, None, None, Some(t)) => (t, "min_ts_over_floor_s"),
            _ => (
                m.as_ref().map_or(opts.search.start_ns, |m| m.ts_ns),
                "best probe",
            ),
        };
        progress(&format!("[{}/{n}] {target}: the floor", i + 1));
        let fl = m.as_ref().map(|m| {
            floor(
                target,
                m,
                clock_read,
                capacity,
                super::budget::FLOOR_SAMPLES,
            )
        });
        let (cp50, cp99, bw50) = m.as_ref().map_or((0, 0, 0), |m| {
            (
                m.work.critical_path_p50_ns,
                m.work.critical_path_p99_ns,
                m.work.busiest_worker_p50_ns,
            )
        });
        results.push(MinTsResult {
            critical_path_p50_ns: cp50,
            critical_path_p99_ns: cp99,
            busiest_worker_p50_ns: bw50,
            floor_p50_ns: fl.as_ref().map(|f| f.floor_p50_ns),
            floor_p99_ns: fl.as_ref().map(|f| f.floor_p99_ns),
            critical_path_over_floor_p50: fl.as_ref().map(|f| ratio(cp50, f.floor_p50_ns)),
            critical_path_over_floor_p99: fl.as_ref().map(|f| ratio(cp99, f.floor_p99_ns)),
            floor: fl,
            placement: target.placement(),
            policy: target.policy(),
            link: target.link(),
            isolation: target.isolation(),
            process_link: target.process_link(),
            min_ts_s: min_ts,
            loop_bound_min_ts_s: lb_ts.map(|t| t as f64 * 1e-9),
            loop_bound_min_ts_s_ci95: None,
            search_loop_bound_min_ts_s: lb_ts.map(|t| t as f64 * 1e-9),
            loop_bound_misses_by_cause: lb_m.as_ref().map(|m| m.misses_by_cause),
            loop_bound_miss_ratio: lb_m.as_ref().map(|m| m.miss_ratio),
            loop_bound_none_reason: lb_reason,
            min_ts_over_floor_s: of_ts.map(|t| t as f64 * 1e-9),
            min_ts_over_floor_s_ci95: None,
            search_min_ts_over_floor_s: of_ts.map(|t| t as f64 * 1e-9),
            over_floor_probes: of.probes.iter().map(|p| p.0).collect(),
            sustained_min_ts_s: sustained.as_ref().map(|s| s.0),
            sustained_probes: sustained.as_ref().map(|s| s.1.clone()),
            sustained_none_reason: sustained.and_then(|s| s.2),
            round_loop_bound_min_ts: None,
            round_min_ts_over_floor: None,
            rounds_ts_s: rounds_ts as f64 * 1e-9,
            rounds_ts_from: from,
            rounds_cycles: round_cycles(opts.search.cycles, rounds_ts, opts.round_run_max_ns),
            own_work_bound_ts_s: None,
            own_work_bound_ts_s_ci95: None,
            own_work_left_out: None,
            work_bound_ts_s_ci95: None,
            critical_path_p50_ns_ci95: None,
            critical_path_p99_ns_ci95: None,
            busiest_worker_p50_ns_ci95: None,
            cross_core_hop_p50_ns_ci95: None,
            cross_core_hop_p99_ns: None,
            cross_core_hop_p99_ns_ci95: None,
            critical_path_over_floor_p50_ci95: None,
            round_miss_ratio: None,
            round_miss_ratio_ci95: None,
            round_own_miss_ratio: None,
            round_own_miss_ratio_ci95: None,
            round_miss_ratio_over_floor: None,
            round_miss_ratio_over_floor_ci95: None,
            hop_over_same_size_pingpong: None,
            hop_over_same_size_pingpong_ci95: None,
            hop_over_same_size_memfd_pingpong: None,
            hop_over_same_size_memfd_pingpong_ci95: None,
            work_bound_over_compute_probe: None,
            work_bound_over_compute_probe_ci95: None,
            critical_path_p50_over_compute_probe: None,
            critical_path_p50_over_compute_probe_ci95: None,
            step_probe_ns: None,
            step_probe_ns_ci95: None,
            loop_bound_over_step_probe: None,
            loop_bound_over_step_probe_ci95: None,
            min_ts_over_floor_over_step_probe: None,
            min_ts_over_floor_over_step_probe_ci95: None,
            own_work_bound_over_step_probe: None,
            own_work_bound_over_step_probe_ci95: None,
            critical_path_p50_over_step_probe: None,
            critical_path_p50_over_step_probe_ci95: None,
            busiest_worker_p50_over_step_probe: None,
            busiest_worker_p50_over_step_probe_ci95: None,
            rounds: Vec::new(),
            by_host_state: Vec::new(),
            probe_causes,
            loop_bound_probes: lb.probes.iter().map(|p| p.0).collect(),
            loop_bound_probe_causes: lb
                .probes
                .iter()
                .map(|p| (p.1.miss_ratio, p.1.misses_by_cause))
                .collect(),
            miss_ratio: m.as_ref().map_or(1.0, |m| m.miss_ratio),
            cycles: m.as_ref().map_or(0, |m| m.cycles),
            misses_by_cause: m.as_ref().map(|m| m.misses_by_cause).unwrap_or_default(),
            work_bound_ts_s: m
                .as_ref()
                .map_or(0.0, |m| m.work.work_bound_p99_ns as f64 * 1e-9),
            work_p50_s: work_p50 as f64 * 1e-9,
            binds: m.as_ref().map(|m| m.work.binds),
            e2e_latency_ns: m.as_ref().map(|m| m.e2e_latency_ns).unwrap_or_default(),
            noise_min_ts_s: noise_min,
            vs_noise: min_ts.zip(noise_min).map(|(t, n)| t / n),
            cross_core_hop_p50_ns: hop,
            measured: m,
            probes,
        });
    }
    // The rounds: every configuration once per round at its rounds' Ts, in a shuffled order, beside the
    // round's own floor.
    let mut rng = SplitMix::new(opts.seed);
    let mut floors = Vec::new();
    let labels: Vec<String> = opts.targets.iter().map(|t| t.to_string()).collect();
    let step_nodes = super::work_probe::step_probe_nodes();
    let step_on = |cores: &[usize]| {
        step_nodes
            .as_ref()
            .map_or(Vec::new(), |n| super::work_probe::step_probe_on(cores, n))
    };
    for round in 0..opts.rounds {
        let order = rng.permutation(n);
        progress(&format!(
            "round {}/{}: the host's floor",
            round + 1,
            opts.rounds
        ));
        let (rf, rnoise) = measure_round_floor(
            round,
            order.iter().map(|&i| labels[i].clone()).collect(),
            &cores,
            opts.round_noise_ns,
            opts.setup.harden,
            opts.pingpong_samples,
        );
        for (pos, &i) in order.iter().enumerate() {
            let target = &opts.targets[i];
            let ts = deltaloop_number::seconds_to_ns(results[i].rounds_ts_s);
            let cycles = results[i].rounds_cycles;
            progress(&format!(
                "round {}/{}: [{}/{n}] {target} at {:.3} us x {cycles}",
                round + 1,
                opts.rounds,
                pos + 1,
                ts as f64 * 1e-3
            ));
            crate::runtime::account::live::bench_run(i, Some(round), ts, cycles); // --monitor's status
            if let Some(h) = hlog.as_deref_mut() {
                h.begin(&labels[i], round);
            }
            let (m, pp) = between_pingpongs(|| {
                measure_logged(target, ts, cycles, &opts.setup, hlog.as_deref_mut())
            });
            let m = m?;
            let fl = floor(target, &m, clock_read, capacity, ROUND_FLOOR_SAMPLES);
            let mut figures = round_figures(round, pos, target, &m, &fl, &rf, &rnoise);
            figures.run_pingpong_p50_ns = pp;
            let step_after_run = step_on(&m.cores);
            if opts.round_answers {
                let head = format!(
                    "round {}/{}: [{}/{n}] {target}",
                    round + 1,
                    opts.rounds,
                    pos + 1
                );
                let mut line = |l: &str| progress(&format!("{head} {l}"));
                let r = &results[i];
                let mut runs = SharedRuns::new();
                for (kind, answer) in [
                    (RoundKind::LoopBound, &mut figures.loop_bound_min_ts_s),
                    (RoundKind::OverFloor, &mut figures.min_ts_over_floor_s),
                ] {
                    *answer = round_answer(opts, target, r, kind, &rnoise, &mut runs, &mut line)?;
                }
                let step_after_answers = step_on(&m.cores);
                figures.set_step_probe(super::work_probe::step_beside(
                    &step_after_run,
                    &step_after_answers,
                ));
            } else {
                figures.set_step_probe(super::work_probe::step_beside(&step_after_run, &[]));
            }
            results[i].rounds.push(figures);
        }
        floors.push(rf);
    }
    for r in &mut results {
        r.rounds.sort_by_key(|x| x.round);
        fold_rounds(r);
        if opts.round_answers {
            let lb: Vec<Option<f64>> = r.rounds.iter().map(|x| x.loop_bound_min_ts_s).collect();
            let of: Vec<Option<f64>> = r.rounds.iter().map(|x| x.min_ts_over_floor_s).collect();
            let span = |kind: RoundKind| {
                kind.grid(opts, r)
                    .and_then(|g| Some((*g.first()?, *g.last()?)))
            };
            let lbr = span(RoundKind::LoopBound).and_then(|g| RoundAnswer::of(&lb, g));
            let ofr = span(RoundKind::OverFloor).and_then(|g| RoundAnswer::of(&of, g));
            // the headline answers are the rounds' medians
            r.loop_bound_min_ts_s = lbr.as_ref().and_then(|a| a.median_s);
            r.loop_bound_min_ts_s_ci95 = lbr.as_ref().map(|a| a.ci95_s);
            r.min_ts_over_floor_s = ofr.as_ref().and_then(|a| a.median_s);
            r.min_ts_over_floor_s_ci95 = ofr.as_ref().map(|a| a.ci95_s);
            if r.loop_bound_min_ts_s.is_none() && r.loop_bound_none_reason.is_none() {
                if let Some(a) = &lbr {
                    r.loop_bound_none_reason = Some(format!(
                        "the search found {}, and the rounds' grids ({:.3} to {:.3} us) found a passing Ts in only {} of {} rounds",
                        r.search_loop_bound_min_ts_s
                            .map_or("none".into(), |t| format!("{:.3} us", t * 1e6)),
                        a.grid_s[0] * 1e6,
                        a.grid_s[1] * 1e6,
                        a.found_in,
                        a.rounds
                    ));
                }
            }
            r.round_loop_bound_min_ts = Some(lbr);
            r.round_min_ts_over_floor = Some(ofr);
        }
    }
    let states = host_states(&floors);
    for r in &mut results {
        let own = run_states(
            &floors,
            r.rounds.iter().map(|x| (x.round, x.run_pingpong_p50_ns)),
        );
        r.by_host_state = by_host_state(&own, &r.rounds, |x| x.round, BY_STATE);
    }
    let mut ratios = ratios(&results);
    let comparisons = judge_all(&mut ratios);
    let noise_curves = noise_curves(&noise, &results);
    let (rank, coverage) = median_interval_rank(opts.rounds, CONFIDENCE).unwrap_or((1, 0.0));
    Ok(MinTsReport {
        results,
        noise_floor: noise.summary(thr),
        pingpong_one_way_ns: pp_med,
        pingpong_one_way_min_ns: pp_min,
        clock_read_ns: clock_read,
        frame_sizes: super::floor::frame_sizes().to_vec(),
        ratios,
        rounds: RoundsInfo {
            rounds: opts.rounds,
            seed: opts.seed,
            coverage,
            interval_rank: rank,
            comparisons,
            rounds_needed_for_a_verdict: rounds_needed(comparisons, 1.0 - CONFIDENCE),
            max_run_s: opts.round_run_max_ns as f64 * 1e-9,
        },
        host_states: states,
        machine,
        build: super::compare::BuildInfo::detect(),
        loadavg_1min_end: super::machine::loadavg_1min(),
        settings: Settings {
            miss_ratio: thr,
            cycles: opts.search.cycles,
            coarse_cycles: opts.search.coarse_cycles,
            resolution: opts.search.resolution,
            start_ts_s: opts.search.start_ns as f64 * 1e-9,
            noise_s: opts.noise_ns as f64 * 1e-9,
            harden: opts.setup.harden,
            wait: opts.setup.wait.to_string(),
            load_ns: opts.setup.load_ns,
            rounds: opts.rounds,
            miss_ratio_over_floor: opts.miss_ratio_over_floor,
            rounds_ts_s: opts.rounds_ts_ns.map(|t| t as f64 * 1e-9),
            sustain: opts.sustain,
            round_noise_s: opts.round_noise_ns as f64 * 1e-9,
            plant: plant_name(opts.setup.replay.as_ref()),
        },
        noise_curves,
        noise,
    })
}

/// Ping-pong samples per hop of a round's floor (fewer than the search's: a round runs every configuration).
pub const ROUND_FLOOR_SAMPLES: usize = 1_000;

/// Per-round ratios of figure `f` between result `a` and result `b` (rounds paired by index).
fn paired(
    a: &MinTsResult,
    b: &MinTsResult,
    f: impl Fn(&RoundFigures) -> Option<f64>,
) -> Option<RatioStat> {
    let v: Vec<f64> = a
        .rounds
        .iter()
        .zip(&b.rounds)
        .filter_map(|(x, y)| Some(f(x)? / f(y)?))
        .collect();
    RatioStat::of_rounds(&v)
}

/// Applies Holm to every comparison of `r`; returns how many there were.
fn judge_all(r: &mut Ratios) -> usize {
    let mut cmp: Vec<&mut RatioStat> = Vec::new();
    for m in [
        &mut r.mpsc_over_rtrb_hop_p50,
        &mut r.crossbeam_over_rtrb_hop_p50,
        &mut r.mpsc_over_rtrb_work_bound,
        &mut r.crossbeam_over_rtrb_work_bound,
        &mut r.work_bound_over_plain,
    ] {
        cmp.extend(m.values_mut());
    }
    for p in r.process_over_thread.values_mut() {
        cmp.extend(p.comparisons_mut());
    }
    let k = cmp.len();
    judge(&mut cmp);
    k
}

fn ratios(results: &[MinTsResult]) -> Ratios {
    let mut r = Ratios::default();
    let find = |k: &str, link: LinkKind| {
        results
            .iter()
            .find(|x| key(x) == k && x.link == Links::Kind(link))
    };
    let plain_r = results.iter().find(|x| x.link == Links::None);
    let plain = plain_r.and_then(|x| x.min_ts_s);
    let hop = |x: &RoundFigures| x.cross_core_hop_p50_ns.map(|v| v as f64);
    let wb = |x: &RoundFigures| x.work_bound_ts_s;
    for x in results {
        let k = key(x);
        let label = label(x);
        if x.isolation == Isolation::Process {
            if let Some(t) = results.iter().find(|t| {
                t.isolation == Isolation::Thread
                    && t.placement == x.placement
                    && t.policy == x.policy
                    && t.link == x.link
            }) {
                r.process_over_thread
                    .insert(label.clone(), process_over_thread(x, t));
            }
        }
        if let Some(v) = x.vs_noise {
            r.min_ts_over_noise
                .insert(label.clone(), RatioStat::single(v));
        }
        if let (Some(a), Some(p)) = (x.min_ts_s, plain) {
            r.min_ts_over_plain
                .insert(label.clone(), RatioStat::single(a / p));
        }
        if let Some(p) = plain_r.filter(|p| p.link != x.link) {
            if let Some(s) = paired(x, p, wb) {
                r.work_bound_over_plain.insert(label.clone(), s);
            }
        }
        let rv = |f: fn(&RoundFigures) -> Option<f64>| {
            RatioStat::of_rounds(&x.rounds.iter().filter_map(f).collect::<Vec<_>>())
        };
        if let Some(s) = rv(|y| y.critical_path_over_floor_p50) {
            r.critical_path_over_floor_p50.insert(label.clone(), s);
        }
        if let Some(s) = rv(|y| y.hop_over_pingpong) {
            r.hop_over_pingpong.insert(label.clone(), s);
        }
        let links: std::collections::BTreeSet<&String> = x
            .rounds
            .iter()
            .flat_map(|y| y.hops_over_same_size_pingpong.keys())
            .collect();
        for l in links {
            let v: Vec<f64> = x
                .rounds
                .iter()
                .filter_map(|y| y.hops_over_same_size_pingpong.get(l).copied())
                .collect();
            if let Some(s) = RatioStat::of_rounds(&v) {
                r.hop_over_same_size_pingpong
                    .insert(format!("{label} {l}"), s);
            }
        }
        if x.link != Links::Kind(LinkKind::Rtrb) {
            continue;
        }
        for (other, ts_map, hop_map, wb_map) in [
            (
                LinkKind::Mpsc,
                &mut r.mpsc_over_rtrb_min_ts,
                &mut r.mpsc_over_rtrb_hop_p50,
                &mut r.mpsc_over_rtrb_work_bound,
            ),
            (
                LinkKind::Crossbeam,
                &mut r.crossbeam_over_rtrb_min_ts,
                &mut r.crossbeam_over_rtrb_hop_p50,
                &mut r.crossbeam_over_rtrb_work_bound,
            ),
        ] {
            if let Some(o) = find(&k, other) {
                if let (Some(a), Some(b)) = (o.min_ts_s, x.min_ts_s) {
                    ts_map.insert(k.clone(), RatioStat::single(a / b));
                }
                if let Some(s) = paired(o, x, hop) {
                    hop_map.insert(k.clone(), s);
                }
                if let Some(s) = paired(o, x, wb) {
                    wb_map.insert(k.clone(), s);
                }
            }
        }
    }
    r
}

/// The figures of process configuration `p` over those of thread configuration `t` (same placement, policy
/// and link), within rounds.
fn process_over_thread(p: &MinTsResult, t: &MinTsResult) -> ProcessOverThread {
    let by =
        |f: fn(&RoundFigures) -> Option<f64>| paired_by_round(&p.rounds, &t.rounds, |x| x.round, f);
    let own = |v: &[f64]| RatioStat::of_rounds(v);
    ProcessOverThread {
        cross_core_hop_p50: by(|x| x.cross_core_hop_p50_ns.map(|v| v as f64)),
        cross_core_hop_p99: by(|x| x.cross_core_hop_p99_ns.map(|v| v as f64)),
        critical_path_p50: by(|x| x.critical_path_p50_ns.map(|v| v as f64)),
        busiest_worker_p50: by(|x| x.busiest_worker_p50_ns.map(|v| v as f64)),
        own_work_bound: by(|x| x.own_work_bound_ts_s),
        // within rounds with --round-answers, else the two searches' answers
        min_ts_over_floor: by(|x| x.min_ts_over_floor_s).or_else(|| {
            Some(RatioStat::single(
                p.min_ts_over_floor_s? / t.min_ts_over_floor_s?,
            ))
        }),
        process_hop_over_memfd_pingpong: own(&p
            .rounds
            .iter()
            .filter_map(|x| x.hop_over_same_size_memfd_pingpong)
            .collect::<Vec<_>>()),
        memfd_over_rtrb_pingpong: own(&p
            .rounds
            .iter()
            .filter_map(|x| x.memfd_over_rtrb_pingpong)
            .collect::<Vec<_>>()),
    }
}

/// The `Ts` grid of the noise curves: 0.5 us to 200 us, 3 % steps, ns.
fn ts_grid() -> Vec<u64> {
    let mut v = Vec::new();
    let mut t = 500.0f64;
    while t <= 200_000.0 {
        v.push(t.round() as u64);
        t *= 1.03;
    }
    v
}

fn noise_curves(noise: &NoiseFloor, results: &[MinTsResult]) -> Vec<NoiseCurve> {
    let grid = ts_grid();
    let mut works = vec![("noise floor, no work".to_string(), 0u64, Vec::new())];
    for r in results.iter().filter(|r| r.link.is_baseline()) {
        works.push((
            format!("noise model, {} {} work", r.placement, r.policy),
            deltaloop_number::seconds_to_ns(r.work_p50_s),
            r.measured
                .as_ref()
                .map(|m| m.cores.clone())
                .unwrap_or_default(),
        ));
    }
    works
        .into_iter()
        .map(|(label, work_ns, cores)| {
            let n = noise.on_cores(&cores);
            NoiseCurve {
                label,
                work_ns,
                points: grid
                    .iter()
                    .map(|&ts| (ts as f64 * 1e-9, n.miss_ratio(ts, work_ns)))
                    .collect(),
            }
        })
        .collect()
}

impl MinTsReport {
    /// The readable report: the settings, the host states, (with `verbose`) every figure of every
    /// configuration, the ratios and the noise floor, then the comparisons' verdicts and the summary table.
    pub fn table(&self, verbose: bool) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(s, "machine: {}", self.machine.line());
        let _ = writeln!(s, "plant: {}", self.settings.plant);
        let _ = writeln!(
            s,
            "search: miss ratio <= {:.0e}, final runs {} cycles (steering probes {}), resolution {:.0} %; load average {:.2} at start, {:.2} at end",
            self.settings.miss_ratio,
            self.settings.cycles,
            self.settings.coarse_cycles,
            self.settings.resolution * 100.0,
            self.machine.loadavg_1min,
            self.loadavg_1min_end
        );
        let ri = &self.rounds;
        let _ = writeln!(
            s,
            "rounds: {} (seed {}), every configuration once per round in a shuffled order; intervals [X_({}), X_({})] of the rounds cover the median with {:.1} %",
            ri.rounds,
            ri.seed,
            ri.interval_rank,
            ri.rounds + 1 - ri.interval_rank,
            ri.coverage * 100.0
        );
        let _ = writeln!(s, "{}", self.host_states.line());
        if verbose {
            s.push_str(&self.detail());
        }
        self.verdicts(&mut s);
        self.summary(&mut s);
        s
    }

    /// The comparisons and their verdicts.
    fn verdicts(&self, s: &mut String) {
        use std::fmt::Write as _;
        let r = &self.ratios;
        let _ = writeln!(
            s,
            "comparisons (ratio of medians within rounds, sign test, Holm over {} comparisons; a verdict needs at least {} rounds here):",
            self.rounds.comparisons, self.rounds.rounds_needed_for_a_verdict
        );
        for (name, m) in [
            ("hop p50 mpsc / rtrb", &r.mpsc_over_rtrb_hop_p50),
            ("hop p50 crossbeam / rtrb", &r.crossbeam_over_rtrb_hop_p50),
            ("work bound mpsc / rtrb", &r.mpsc_over_rtrb_work_bound),
            (
                "work bound crossbeam / rtrb",
                &r.crossbeam_over_rtrb_work_bound,
            ),
            ("work bound / plain sequential", &r.work_bound_over_plain),
        ] {
            for (k, v) in m {
                let _ = writeln!(s, "  {name} [{k}]: {}", v.line());
            }
        }
        for (k, p) in &r.process_over_thread {
            let _ = writeln!(
                s,
                "  process / thread, same placement, policy and link [{k}]:"
            );
            for (name, v) in p.named() {
                let _ = writeln!(s, "    {name}: {}", v.line());
            }
        }
    }

    /// The closing summary: a row per configuration.
    fn summary(&self, s: &mut String) {
        use std::fmt::Write as _;
        let us = |t: Option<f64>| t.map_or("none".into(), |t| format!("{:.2}", t * 1e6));
        let mi = |v: f64, ci: Option<[f64; 2]>, k: f64| match ci {
            Some(c) => format!("{:.2} [{:.2}, {:.2}]", v * k, c[0] * k, c[1] * k),
            None if v > 0.0 => format!("{:.2} [-]", v * k),
            None => "-".into(),
        };
        let rounds_answer = self
            .results
            .iter()
            .any(|r| r.round_loop_bound_min_ts.is_some());
        let _ = writeln!(
            s,
            "summary ({} rounds; {}; figures median [interval] over the rounds at the Ts shown):",
            self.rounds.rounds,
            if rounds_answer {
                "raw answer from one search; loop and floor+ in us, median [interval] over the rounds' grids (found in k of n rounds)"
            } else {
                "answers in us from one search each (--no-round-answers)"
            }
        );
        let _ = writeln!(
            s,
            "{:<40} {:>7} {:>26} {:>26} {:>8} {:>22} {:>22} {:>22} {:>22}",
            "configuration",
            "raw",
            "loop",
            "floor+",
            "at Ts",
            "own work bound us",
            "work bound us",
            "crit. path p50 us",
            "busiest p50 us"
        );
        // an answer: the rounds' median [interval] (k/n), or the search's value
        let answer = |v: Option<f64>, round: &Option<Option<RoundAnswer>>| match round {
            Some(Some(a)) => format!(
                "{} [{}, {}] {}/{}",
                us(a.median_s),
                us(a.ci95_s[0]),
                a.ci95_s[1].map_or(">".into(), |v| format!("{:.2}", v * 1e6)),
                a.found_in,
                a.rounds
            ),
            _ => us(v),
        };
        for r in &self.results {
            let of = answer(r.min_ts_over_floor_s, &r.round_min_ts_over_floor);
            // with --sustain, the sustained answer beside the over-floor one
            let floor_plus = match r.sustained_min_ts_s {
                Some(sus) => format!("{of}/{}", us(sus)),
                None => of,
            };
            let _ = writeln!(
                s,
                "{:<40} {:>7} {:>26} {:>26} {:>8.2} {:>22} {:>22} {:>22} {:>22}",
                label(r),
                us(r.min_ts_s),
                answer(r.loop_bound_min_ts_s, &r.round_loop_bound_min_ts),
                floor_plus,
                r.rounds_ts_s * 1e6,
                r.own_work_bound_ts_s.map_or("-".into(), |v| mi(
                    v,
                    r.own_work_bound_ts_s_ci95,
                    1e6
                )),
                mi(r.work_bound_ts_s, r.work_bound_ts_s_ci95, 1e6),
                mi(
                    r.critical_path_p50_ns as f64,
                    r.critical_path_p50_ns_ci95,
                    1e-3
                ),
                mi(
                    r.busiest_worker_p50_ns as f64,
                    r.busiest_worker_p50_ns_ci95,
                    1e-3
                ),
            );
        }
        let _ = writeln!(
            s,
            "(raw: every miss <= {:.0e}; loop: own-caused misses <= {:.0e}; floor+: misses over the do-nothing loop's <= {:.0e}; '>': rounds that found none reach the interval; --verbose for every figure)",
            self.settings.miss_ratio, self.settings.miss_ratio, self.settings.miss_ratio_over_floor
        );
        if self.results.iter().any(|r| r.step_probe_ns.is_some()) {
            let _ = writeln!(
                s,
                "over the step probe beside each run (the plain loop's lockstep period on the run's cores, ns; figures in those periods: compare these across host speeds):"
            );
            let x = super::stats::median_in_interval;
            for r in &self.results {
                let Some(step) = r.step_probe_ns else {
                    continue;
                };
                let _ =
                    writeln!(
                    s,
                    "  {:<40} step {step:.0} ns: loop {}, floor+ {}, own work bound {}, busiest p50 {}",
                    label(r),
                    x(r.loop_bound_over_step_probe, r.loop_bound_over_step_probe_ci95),
                    x(
                        r.min_ts_over_floor_over_step_probe,
                        r.min_ts_over_floor_over_step_probe_ci95
                    ),
                    x(
                        r.own_work_bound_over_step_probe,
                        r.own_work_bound_over_step_probe_ci95
                    ),
                    x(
                        r.busiest_worker_p50_over_step_probe,
                        r.busiest_worker_p50_over_step_probe_ci95
                    ),
                );
            }
        }
        if rounds_answer {
            for r in &self.results {
                if let Some(Some(a)) = &r.round_loop_bound_min_ts {
                    let _ = writeln!(
                        s,
                        "  {}: loop-bound search {}, grid {:.2}-{:.2} us{}",
                        label(r),
                        us(r.search_loop_bound_min_ts_s),
                        a.grid_s[0] * 1e6,
                        a.grid_s[1] * 1e6,
                        if a.at_low_end > 0 {
                            format!(
                                " ({} of {} rounds at its low end: the answer may be lower)",
                                a.at_low_end, a.rounds
                            )
                        } else {
                            String::new()
                        }
                    );
                }
            }
        }
        if self.host_states.distinct {
            let _ = writeln!(
                s,
                "by host state (the rounds fell in {} states; compare two runs state by state, or by the floor-normalised figures):",
                self.host_states.states.len()
            );
            for r in &self.results {
                let lines = super::rounds::state_lines(&r.by_host_state, STATE_SHOWN);
                if !lines.is_empty() {
                    let _ = writeln!(s, "  {}:", label(r));
                }
                for l in lines {
                    let _ = writeln!(s, "  {l}");
                }
            }
        }
        if let Some(n) = self.settings.sustain {
            let _ = writeln!(
                s,
                "(--sustain {n}: floor+ shows over-floor/sustained, the sustained answer held the same threshold for {n} periods in one run with no trip)"
            );
            for r in &self.results {
                if let Some(why) = &r.sustained_none_reason {
                    let _ = writeln!(s, "  {}: no sustained answer: {why}", label(r));
                }
            }
        }
    }

    /// Every figure of every configuration, the noise floor and the ratios.
    fn detail(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<40} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>9} {:>10} {:>9} {:>7}",
            "configuration",
            "min Ts us",
            "miss",
            "work p99",
            "e2e p50",
            "e2e p99",
            "p99.9",
            "e2e max",
            "noise-only",
            "vs noise",
            "hop p50"
        );
        for r in &self.results {
            let _ = writeln!(
                s,
                "{:<40} {:>9} {:>9.2e} {:>9.3} {:>9} {:>8} {:>8} {:>9} {:>10} {:>9} {:>7}",
                label(r),
                r.min_ts_s
                    .map_or("none".into(), |t| format!("{:.3}", t * 1e6)),
                r.miss_ratio,
                r.work_bound_ts_s * 1e6,
                r.e2e_latency_ns.p50,
                r.e2e_latency_ns.p99,
                r.e2e_latency_ns.p999,
                r.e2e_latency_ns.max,
                r.noise_min_ts_s
                    .map_or("none".into(), |t| format!("{:.3}", t * 1e6)),
                r.vs_noise.map_or("-".into(), |v| format!("{v:.2}x")),
                r.cross_core_hop_p50_ns
                    .map_or("-".into(), |v| v.to_string()),
            );
        }
        let _ = writeln!(
            s,
            "(times in us except e2e and hop in ns; work p99 = work-bound Ts)"
        );
        for r in &self.results {
            let _ = writeln!(
                s,
                "{}: loop-bound min Ts {} (own-caused misses <= {:.0e}{}); rounds at {:.3} us ({}), {} cycles each: work bound {}",
                label(r),
                r.loop_bound_min_ts_s
                    .map_or("none".into(), |t| format!("{:.3} us", t * 1e6)),
                self.settings.miss_ratio,
                match (r.loop_bound_miss_ratio, r.loop_bound_misses_by_cause) {
                    (Some(x), Some(c)) => format!("; all causes {x:.2e}: {}", c.line()),
                    _ => String::new(),
                },
                r.rounds_ts_s * 1e6,
                r.rounds_ts_from,
                r.rounds_cycles,
                match r.work_bound_ts_s_ci95 {
                    Some(c) => format!(
                        "median {:.3} us [{:.3}, {:.3}] over {} rounds",
                        r.work_bound_ts_s * 1e6,
                        c[0] * 1e6,
                        c[1] * 1e6,
                        r.rounds.len()
                    ),
                    None => "none measured".into(),
                }
            );
            if let Some(f) = &r.floor {
                let _ = writeln!(
                    s,
                    "{}: critical path p50 {} ns, p99 {} ns; busiest worker p50 {} ns\n  {}",
                    label(r),
                    r.critical_path_p50_ns,
                    r.critical_path_p99_ns,
                    r.busiest_worker_p50_ns,
                    super::budget::floor_line(f, r.critical_path_p50_ns, r.critical_path_p99_ns)
                        .replace('\n', "\n  ")
                );
            }
            if let Some(m) = r
                .measured
                .as_ref()
                .filter(|m| m.misses_by_cause.total() > 0)
            {
                let _ = writeln!(
                    s,
                    "{}: misses by cause at {:.3} us: {}",
                    label(r),
                    m.ts_ns as f64 * 1e-3,
                    m.misses_by_cause.line()
                );
            }
        }
        for r in self.results.iter().filter(|r| r.min_ts_s.is_none()) {
            // a steering probe can pass where the full-length runs then fail: say which is which
            let lowest = |full: bool| {
                r.probes
                    .iter()
                    .filter(|p| p.full == full)
                    .min_by(|a, b| a.miss_ratio.total_cmp(&b.miss_ratio))
                    .map_or("none run".to_string(), |p| {
                        format!(
                            "{:.2e} at {:.3} us ({} cycles)",
                            p.miss_ratio,
                            p.ts_ns as f64 * 1e-3,
                            p.cycles
                        )
                    })
            };
            let _ = writeln!(
                s,
                "{}: none found: no full-length run passed (lowest full-length miss ratio {}; lowest of the steering probes {})",
                label(r),
                lowest(true),
                lowest(false)
            );
        }
        let nf = &self.noise_floor;
        for c in &nf.cores {
            let _ = writeln!(
                s,
                "noise floor core {}: gap p50 {} ns p99 {} ns p99.9 {} ns max {} ns; gaps > 1 us: {}, > 10 us: {}, > 100 us: {} in {:.1} s",
                c.core.map_or("?".into(), |v| v.to_string()),
                c.gap_ns.p50,
                c.gap_ns.p99,
                c.gap_ns.p999,
                c.gap_ns.max,
                c.gaps_over_1us,
                c.gaps_over_10us,
                c.gaps_over_100us,
                nf.duration_s
            );
        }
        let _ = writeln!(
            s,
            "noise floor alone (no work) allows Ts >= {} at a miss ratio <= {:.0e}; time lost in gaps > 10 us: {}",
            nf.min_ts_no_work_s
                .map_or("(none up to 10 ms)".into(), |t| format!("{:.3} us", t * 1e6)),
            nf.miss_ratio_threshold,
            nf.lost_time_fraction
                .iter()
                .map(|f| format!("{:.2} %", f * 100.0))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let _ = writeln!(
            s,
            "ping-pong one way: median {:.0} ns, min {:.0} ns; clock read {:.1} ns",
            self.pingpong_one_way_ns, self.pingpong_one_way_min_ns, self.clock_read_ns
        );
        let _ = writeln!(
            s,
            "frames: {}",
            crate::bench::floor::frames_line(&self.frame_sizes)
        );
        let ratio_block = |s: &mut String, name: &str, m: &BTreeMap<String, RatioStat>| {
            for (k, v) in m {
                let _ = writeln!(s, "  {name} [{k}]: {}", v.line());
            }
        };
        for r in &self.results {
            if let Some(why) = &r.loop_bound_none_reason {
                let whose = if r.loop_bound_min_ts_s.is_some() {
                    "the search's loop-bound answer none (the rounds found one)"
                } else {
                    "loop-bound none"
                };
                let _ = writeln!(s, "{}: {whose}: {why}", label(r));
            }
        }
        let _ = writeln!(s, "ratios:");
        ratio_block(
            &mut s,
            "min Ts mpsc / rtrb",
            &self.ratios.mpsc_over_rtrb_min_ts,
        );
        ratio_block(
            &mut s,
            "min Ts crossbeam / rtrb",
            &self.ratios.crossbeam_over_rtrb_min_ts,
        );
        ratio_block(
            &mut s,
            "hop p50 mpsc / rtrb",
            &self.ratios.mpsc_over_rtrb_hop_p50,
        );
        ratio_block(
            &mut s,
            "hop p50 crossbeam / rtrb",
            &self.ratios.crossbeam_over_rtrb_hop_p50,
        );
        ratio_block(
            &mut s,
            "min Ts / noise-only",
            &self.ratios.min_ts_over_noise,
        );
        ratio_block(
            &mut s,
            "hop p50 / ping-pong",
            &self.ratios.hop_over_pingpong,
        );
        ratio_block(
            &mut s,
            "hop p50 / same-size rtrb ping-pong",
            &self.ratios.hop_over_same_size_pingpong,
        );
        ratio_block(
            &mut s,
            "critical path p50 / floor p50",
            &self.ratios.critical_path_over_floor_p50,
        );
        ratio_block(
            &mut s,
            "min Ts / plain sequential",
            &self.ratios.min_ts_over_plain,
        );
        s
    }
}

/// Why a loop-bound search found no answer, from its probes (each with its misses by cause), its threshold
/// `thr` and its bound `bound_ns`: the lowest own-caused ratio among the full-length runs (else among the
/// steering probes, when the confirmation never ran one), and how far the runs reached.
fn loop_bound_none_reason(
    probes: &[(ProbePoint, MissesByCause)],
    thr: f64,
    bound_ns: u64,
) -> String {
    let lowest = |full_only: bool| {
        probes
            .iter()
            .filter(|p| p.0.full || !full_only)
            .min_by(|a, b| a.0.miss_ratio.total_cmp(&b.0.miss_ratio))
    };
    let at_bound = |ts: u64, otherwise: &'static str| {
        if ts >= bound_ns {
            " (the search's bound)"
        } else {
            otherwise
        }
    };
    // the longest Ts a full-length run reached (the confirmation's walk up)
    let reached = probes.iter().filter(|p| p.0.full).map(|p| p.0.ts_ns).max();
    match (reached, lowest(true), lowest(false)) {
        (Some(reached), Some((p, mm)), _) => format!(
            "own-caused misses above {thr:.0e} in every full-length run, up to {:.1} us{}; lowest \
             {:.2e} at {:.3} us ({} cycles, full-length; {})",
            reached as f64 * 1e-3,
            at_bound(reached, " (the confirmation's last run)"),
            p.miss_ratio,
            p.ts_ns as f64 * 1e-3,
            p.cycles,
            mm.line()
        ),
        // no steering probe passed: the confirmation never ran a full-length run
        (_, _, Some((p, mm))) => {
            let longest = probes.iter().map(|p| p.0.ts_ns).max().unwrap_or(bound_ns);
            format!(
                "no full-length run: own-caused misses above {thr:.0e} in every steering probe, up to \
                 {:.1} us{}; lowest {:.2e} at {:.3} us ({} cycles; {})",
                longest as f64 * 1e-3,
                at_bound(longest, ""),
                p.miss_ratio,
                p.ts_ns as f64 * 1e-3,
                p.cycles,
                mm.line()
            )
        }
        _ => "no probe ran".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn probe(ts_us: u64, miss_ratio: f64, full: bool) -> (ProbePoint, MissesByCause) {
        let p = ProbePoint {
            ts_ns: ts_us * 1000,
            cycles: if full { 200_000 } else { 20_000 },
            miss_ratio,
            pass: false,
            full,
        };
        (p, MissesByCause::default())
    }

    /// Two bisections of one grid sharing their runs find what each finds alone, and run once per
    /// distinct point: a loop whose own misses fall below 1e-3 above 2.2 us and whose misses over the
    /// floor fall below 1e-2 above 1.3 us (both walk 2.818, 0.708, 1.413 us first).
    #[test]
    fn the_round_bisections_share_a_run_where_they_probe_the_same_point_and_answer_as_alone() {
        use super::super::search::{grid_bisect, grid_points};
        // which of a run's two ratios a bisection judges
        type Pick = fn((f64, f64)) -> f64;
        let grid = grid_points(200, 44_668);
        // a run's own-caused and over-floor miss ratios at Ts
        let run = |ts: u64| {
            (
                if ts >= 2_200 { 0.0 } else { 0.1 },
                if ts >= 1_300 { 0.0 } else { 0.5 },
            )
        };
        let cycles = |_| 20_000;
        let alone = |pick: Pick, thr: f64| {
            grid_bisect(&grid, thr, cycles, |ts, _| Ok::<_, ()>(pick(run(ts)))).unwrap()
        };
        let (own, over): (Pick, Pick) = (|r| r.0, |r| r.1);
        let (lb_alone, of_alone) = (alone(own, 1e-3), alone(over, 1e-2));
        let mut runs = SharedRuns::new();
        let mut taken = 0;
        let mut bisect = |pick: Pick, thr: f64| {
            grid_bisect(&grid, thr, cycles, |ts, c| {
                let (&m, _) = runs.get(ts, c, || {
                    taken += 1;
                    Ok::<_, ()>(run(ts))
                })?;
                Ok::<_, ()>(pick(m))
            })
            .unwrap()
        };
        let lb = bisect(own, 1e-3);
        let of = bisect(over, 1e-2);
        assert_eq!(lb.found, lb_alone.found);
        assert_eq!(of.found, of_alone.found);
        assert_eq!(lb.found, Some(2_239));
        assert_eq!(of.found, Some(1_413));
        let mut points: Vec<u64> = lb_alone
            .probes
            .iter()
            .chain(&of_alone.probes)
            .map(|p| p.ts_ns)
            .collect();
        points.sort_unstable();
        points.dedup();
        assert_eq!(taken, points.len());
        assert!(taken <= lb.probes.len() + of.probes.len() - 3, "{taken}");
    }

    /// The default search's bounds: 1 us to 50 us.
    fn search_1_to_50_us() -> SearchSpec {
        SearchSpec {
            start_ns: 20_000,
            min_ns: 1_000,
            max_ns: 50_000,
            resolution: 0.05,
            miss_ratio: 1e-3,
            cycles: 200_000,
            coarse_cycles: 20_000,
            coarse_max_ns: 200_000_000,
            max_full_runs: crate::bench::search::MAX_FULL_RUNS,
            full_max_ns: u64::MAX,
        }
    }

    #[test]
    fn a_round_grid_is_the_searchs_whole_range_below_the_cap() {
        let s = search_1_to_50_us();
        // R20 points from 1 us to 44.668 us (the next, 50.119 us, is past the bound)
        let g = round_grid(&s, None).unwrap();
        assert_eq!((g[0], *g.last().unwrap(), g.len()), (1_000, 44_668, 34));
        assert!(g.windows(2).all(|w| w[1] > w[0]));
        // a bisection of 34 points takes ceil(log2(35)) = 6 probes
        assert_eq!((g.len() as f64 + 1.0).log2().ceil(), 6.0);
        // the loop-bound grid stops at the raw answer
        let g = round_grid(&s, Some(5e-6)).unwrap();
        assert_eq!(*g.last().unwrap(), 4_467);
        // a cap below the search's range: nothing to bisect
        assert!(round_grid(&s, Some(0.5e-6)).is_none());
    }

    #[test]
    fn a_null_reason_names_the_longest_full_run_and_the_lowest_full_ratio() {
        let probes = [
            probe(3, 4e-4, false),
            probe(4, 3e-3, true),
            probe(30, 1.5e-3, true),
            probe(8, 2e-3, true),
        ];
        let r = loop_bound_none_reason(&probes, 1e-3, 50_000);
        assert!(
            r.starts_with("own-caused misses above 1e-3 in every full-length run, up to 30.0 us (the confirmation's last run); lowest 1.50e-3 at 30.000 us (200000 cycles, full-length;"),
            "{r}"
        );
        let at_bound = [probe(3, 4e-4, false), probe(50, 2e-3, true)];
        let r = loop_bound_none_reason(&at_bound, 1e-3, 50_000);
        assert!(r.contains("up to 50.0 us (the search's bound)"), "{r}");
    }

    #[test]
    fn a_null_reason_without_a_full_run_says_so_and_names_the_steering_probes() {
        let probes = [
            probe(3, 5e-3, false),
            probe(50, 2e-3, false),
            probe(20, 3e-3, false),
        ];
        let r = loop_bound_none_reason(&probes, 1e-3, 50_000);
        assert!(
            r.starts_with("no full-length run: own-caused misses above 1e-3 in every steering probe, up to 50.0 us (the search's bound); lowest 2.00e-3 at 50.000 us (20000 cycles;"),
            "{r}"
        );
        assert!(!r.contains("every full-length run"), "{r}");
        assert_eq!(loop_bound_none_reason(&[], 1e-3, 50_000), "no probe ran");
    }
}
