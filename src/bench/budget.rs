//! `deltaloop budget`: where one period's time goes, per placement and policy at a chosen sampling time,
//! and (sweep mode) where spreading the boards over cores starts to beat the sequential loop.
//!
//! The critical path of a period (see [`super::probe::work_bound`]):
//! * chained: release -> plant (integrate, sample) -> hop -> encoder -> hop -> control -> hop -> D/A ->
//!   latch; its measured total is the sample-to-latch latency, and the budget lists each node's compute
//!   and each link hop along it; what the parts do not explain (release lateness, the clock reads and
//!   statistics around each step) is shown as `unaccounted`;
//! * pipelined: each worker's own stages within the period; the critical path is the busiest worker;
//! * the plain loop: its four nodes in order, no links.
//!
//! Slack is the period minus the critical path (at p99 and at p50): negative slack is a period that cannot
//! be held.

use std::collections::BTreeMap;

type Result<T, E = super::probe::ProbeError> = std::result::Result<T, E>;
use serde::Serialize;

use super::floor::{floor, ratio, Floor};
use super::probe::{measure, Breakdown, Links, Measured, RunSetup, Target, WorkBound, LINKS};
use super::rounds::{
    between_pingpongs, by_host_state, host_states, judge, measure_round_floor, paired_by_round,
    run_states, HostStates, ProcessOverThread, RatioStat, StateFigures,
};
use super::search::{search, SearchSpec};
use super::stats::{median_interval_rank, SplitMix, Stat, CONFIDENCE};
use super::t800::{project, T800Projection};
use crate::runtime::account::causes::MissesByCause;
use crate::runtime::account::run_report::{PercentileTable, Percentiles};
use crate::runtime::time::clock::Clock;
use crate::runtime::{Isolation, Policy};
use deltaloop_channels::ProcessLinkKind;

/// The cost of one clock read (`Clock::now_ns`), measured over `n` back-to-back reads: mean, ns.
pub fn clock_read_ns(n: u64) -> f64 {
    let clock = Clock::start();
    let start = clock.now_ns();
    let mut last = start;
    for _ in 0..n {
        last = std::hint::black_box(clock.now_ns());
    }
    (last - start) as f64 / n.max(1) as f64
}

/// One part of the critical path.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct PathPart {
    /// `node plant`, `link encoder->control`, `worker plant+encoder+dac`...
    pub what: String,
    /// Its median, ns.
    pub p50_ns: u64,
    /// Its p99, ns.
    pub p99_ns: u64,
}

/// The budget of one configuration at one sampling time.
#[derive(Debug, Clone, Serialize)]
pub struct BudgetRow {
    /// Placement (`plain-sequential` for the plain loop).
    pub placement: String,
    /// Policy.
    pub policy: Policy,
    /// Link kind (`none` for the plain loop; in process isolation: of the links inside a worker process).
    pub link: Links,
    /// Where the workers ran: `thread` (the plain loop too) or `process`.
    pub isolation: Isolation,
    /// The links between the worker processes (`memfd`; null in thread isolation).
    pub process_link: Option<ProcessLinkKind>,
    /// Sampling period, ns.
    pub ts_ns: u64,
    /// Periods run.
    pub cycles: u64,
    /// Deadline-miss ratio at this period.
    pub miss_ratio: f64,
    /// The misses by cause.
    pub misses_by_cause: MissesByCause,
    /// Synthetic load per node, ns.
    pub load_ns: BTreeMap<&'static str, u64>,
    /// Per node, link and worker.
    #[serde(flatten)]
    pub breakdown: Breakdown,
    /// Cost of one clock read, ns.
    pub clock_read_ns: f64,
    /// How late after its release the spin saw the period start (worst released worker), ns.
    pub release_jitter_ns: Percentiles,
    /// Sample-to-latch latency, ns.
    pub e2e_latency_ns: Percentiles,
    /// The parts of the critical path in order.
    pub critical_path_parts: Vec<PathPart>,
    /// Sum of the parts' medians, ns.
    pub parts_p50_sum_ns: u64,
    /// The critical path, the busiest worker and the work bound.
    #[serde(flatten)]
    pub work: WorkBound,
    /// Critical-path median minus the parts' medians (release lateness, clock reads, statistics), ns.
    pub unaccounted_p50_ns: i64,
    /// `ts_ns - work_bound_p99_ns`.
    pub slack_ns: i64,
    /// `ts_ns - work_bound_p50_ns`.
    pub slack_p50_ns: i64,
    /// The floor under the critical path at p50, measured in the same run ([`super::floor`]), ns.
    pub floor_p50_ns: u64,
    /// The floor at p99, ns.
    pub floor_p99_ns: u64,
    /// `critical_path_p50_ns / floor_p50_ns`.
    pub critical_path_over_floor_p50: f64,
    /// `critical_path_p99_ns / floor_p99_ns`.
    pub critical_path_over_floor_p99: f64,
    /// The floor's parts: each cross-core hop's same-size ping-pong, the board steps, the hand-over, the
    /// clock reads.
    pub floor: Floor,
    /// `[low, high]` of the median `critical_path_p50_ns` over the rounds (order statistics), ns.
    pub critical_path_p50_ns_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `critical_path_p99_ns`.
    pub critical_path_p99_ns_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `busiest_worker_p50_ns`.
    pub busiest_worker_p50_ns_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `busiest_worker_p99_ns`.
    pub busiest_worker_p99_ns_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `miss_ratio`.
    pub miss_ratio_ci95: Option<[f64; 2]>,
    /// `[low, high]` of `critical_path_over_floor_p50`.
    pub critical_path_over_floor_p50_ci95: Option<[f64; 2]>,
    /// Floor-normalised: the critical path p50 over the same round's fixed-work compute probe, median.
    pub critical_path_p50_over_compute_probe: Option<f64>,
    /// Its interval.
    pub critical_path_p50_over_compute_probe_ci95: Option<[f64; 2]>,
    /// The step probe right after the run ([`super::work_probe::step_probe_ns`]: the plain loop's
    /// lockstep period on each of the run's cores, the largest), ns a period; with rounds the median over
    /// them (none: not measured).
    pub step_probe_ns: Option<f64>,
    /// Its interval.
    pub step_probe_ns_ci95: Option<[f64; 2]>,
    /// Host-speed-normalised: the critical path p50 over the step probe after the same run
    /// (dimensionless: periods of the plain loop's lockstep work), median over the rounds.
    pub critical_path_p50_over_step_probe: Option<f64>,
    /// Its interval.
    pub critical_path_p50_over_step_probe_ci95: Option<[f64; 2]>,
    /// The same for the busiest worker's p50.
    pub busiest_worker_p50_over_step_probe: Option<f64>,
    /// Its interval.
    pub busiest_worker_p50_over_step_probe_ci95: Option<[f64; 2]>,
    /// The same for the own work bound.
    pub own_work_bound_over_step_probe: Option<f64>,
    /// Its interval.
    pub own_work_bound_over_step_probe_ci95: Option<[f64; 2]>,
    /// The own work bound, ns: the p99 of the per-period work (the critical path's and the busiest
    /// worker's, the larger) over the periods no detected gap touched (`bench min-ts`'s
    /// `own_work_bound_ts_s`), median over the rounds (none: no round had one).
    pub own_work_bound_ns: Option<f64>,
    /// Its interval.
    pub own_work_bound_ns_ci95: Option<[f64; 2]>,
    /// Each round's figures.
    pub rounds: Vec<BudgetRound>,
    /// The figures of the rounds of each host state the rounds fell in ([`super::rounds::by_host_state`]:
    /// `critical_path_p50_ns`, `critical_path_p99_ns`, `busiest_worker_p50_ns`, `busiest_worker_p99_ns`,
    /// `own_work_bound_ns`, `cross_core_hop_p50_ns`, `miss_ratio`): the raw figures two runs can be
    /// compared by when their rounds caught the host's states in other shares.
    pub by_host_state: Vec<StateFigures>,
    /// This run's own work bound (p99 over the gap-free periods, ns) and the share left out.
    #[serde(skip)]
    pub own_work: Option<(u64, f64)>,
}

/// One configuration's figures in one round of `budget`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BudgetRound {
    /// The round, from 0.
    pub round: usize,
    /// Its place in the round's order.
    pub position: usize,
    /// Deadline-miss ratio.
    pub miss_ratio: f64,
    /// Critical path p50, ns.
    pub critical_path_p50_ns: u64,
    /// Critical path p99, ns.
    pub critical_path_p99_ns: u64,
    /// Busiest worker p50, ns.
    pub busiest_worker_p50_ns: u64,
    /// Busiest worker p99, ns.
    pub busiest_worker_p99_ns: u64,
    /// The floor p50, ns.
    pub floor_p50_ns: u64,
    /// `critical_path_p50_ns / floor_p50_ns`.
    pub critical_path_over_floor_p50: f64,
    /// `critical_path_p50_ns` over the round's compute probe.
    pub critical_path_p50_over_compute_probe: f64,
    /// The step probe right after this run, ns a period ([`BudgetRow::step_probe_ns`]).
    pub step_probe_ns: Option<f64>,
    /// `critical_path_p50_ns` over `step_probe_ns`.
    pub critical_path_p50_over_step_probe: Option<f64>,
    /// `busiest_worker_p50_ns` over `step_probe_ns`.
    pub busiest_worker_p50_over_step_probe: Option<f64>,
    /// `own_work_bound_ns` over `step_probe_ns`.
    pub own_work_bound_over_step_probe: Option<f64>,
    /// D/A values latched (0: no chained path measured).
    pub latched: u64,
    /// Median hop of the cross-core links on the path (chained), p50, ns.
    pub cross_core_hop_p50_ns: Option<u64>,
    /// The same links' hop at p99 (the median over them of each link's p99), ns.
    pub cross_core_hop_p99_ns: Option<u64>,
    /// The own work bound: the p99 of the per-period work over the periods no detected gap touched, ns.
    pub own_work_bound_ns: Option<u64>,
    /// The cache-line ping-pong p50 around this run, the larger of the one right before and the one right
    /// after it, ns ([`super::rounds::between_pingpongs`]): the host state it ran in, which
    /// `by_host_state` groups the rounds by.
    pub run_pingpong_p50_ns: f64,
    /// Process isolation only (absent otherwise): the cross-core hop p50 over the same-size ping-pong over
    /// memfd links between the same cores, median over the hops.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hop_over_same_size_memfd_pingpong: Option<f64>,
    /// Process isolation only: that memfd ping-pong p50 over the same-size rtrb ping-pong p50.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memfd_over_rtrb_pingpong: Option<f64>,
}

impl BudgetRow {
    /// This round's figures.
    fn round(&self, round: usize, position: usize, probe_ns: f64, pingpong_ns: f64) -> BudgetRound {
        let step = self.step_probe_ns;
        let over = |x: Option<f64>| step.and_then(|p| x.map(|x| x / p));
        let cp = (self.work.critical_path_p50_ns > 0).then_some(self.work.critical_path_p50_ns);
        BudgetRound {
            step_probe_ns: step,
            critical_path_p50_over_step_probe: over(cp.map(|v| v as f64)),
            busiest_worker_p50_over_step_probe: over(Some(self.work.busiest_worker_p50_ns as f64)),
            own_work_bound_over_step_probe: over(self.own_work.map(|w| w.0 as f64)),
            round,
            position,
            run_pingpong_p50_ns: pingpong_ns,
            miss_ratio: self.miss_ratio,
            critical_path_p50_ns: self.work.critical_path_p50_ns,
            critical_path_p99_ns: self.work.critical_path_p99_ns,
            busiest_worker_p50_ns: self.work.busiest_worker_p50_ns,
            busiest_worker_p99_ns: self.work.busiest_worker_p99_ns,
            floor_p50_ns: self.floor_p50_ns,
            critical_path_over_floor_p50: self.critical_path_over_floor_p50,
            critical_path_p50_over_compute_probe: self.work.critical_path_p50_ns as f64 / probe_ns,
            latched: self.e2e_latency_ns.count,
            cross_core_hop_p50_ns: super::probe::cross_core_hop(self.policy, &self.breakdown)
                .map(|h| h.0)
                .filter(|h| *h > 0),
            cross_core_hop_p99_ns: super::probe::cross_core_hop(self.policy, &self.breakdown)
                .map(|h| h.1)
                .filter(|h| *h > 0),
            own_work_bound_ns: self.own_work.map(|w| w.0),
            hop_over_same_size_memfd_pingpong: super::stats::median(
                &self
                    .floor
                    .hops
                    .iter()
                    .filter_map(|h| h.hop_over_memfd_pingpong)
                    .filter(|v| v.is_finite() && *v > 0.0)
                    .collect::<Vec<_>>(),
            ),
            memfd_over_rtrb_pingpong: super::stats::median(
                &self
                    .floor
                    .hops
                    .iter()
                    .filter_map(|h| {
                        let m = h.memfd_one_way_ns?.p50;
                        (m > 0 && h.rtrb_one_way_ns.p50 > 0)
                            .then(|| m as f64 / h.rtrb_one_way_ns.p50 as f64)
                    })
                    .collect::<Vec<_>>(),
            ),
        }
    }

    /// Folds `rounds` (this configuration's rounds, `self` being the one whose critical path p50 is the
    /// lower median): the figure keys become the medians over the rounds, the work bound, the slack and
    /// the unaccounted time are recomputed from them, and each gets its interval.
    fn fold(&mut self, rounds: Vec<BudgetRound>) {
        let with_path: Vec<&BudgetRound> = rounds
            .iter()
            .filter(|r| r.critical_path_p50_ns > 0)
            .collect();
        let st = |f: fn(&BudgetRound) -> f64, v: &[&BudgetRound]| {
            Stat::of(&v.iter().map(|r| f(r)).collect::<Vec<_>>())
        };
        let all: Vec<&BudgetRound> = rounds.iter().collect();
        let cp50 = st(|r| r.critical_path_p50_ns as f64, &with_path);
        let cp99 = st(|r| r.critical_path_p99_ns as f64, &with_path);
        let bw50 = st(|r| r.busiest_worker_p50_ns as f64, &all);
        let bw99 = st(|r| r.busiest_worker_p99_ns as f64, &all);
        let miss = st(|r| r.miss_ratio, &all);
        let over = st(|r| r.critical_path_over_floor_p50, &with_path);
        let probe = st(|r| r.critical_path_p50_over_compute_probe, &with_path);
        let own = Stat::of(
            &rounds
                .iter()
                .filter_map(|r| r.own_work_bound_ns.map(|v| v as f64))
                .collect::<Vec<_>>(),
        );
        let med = |s: &Option<Stat>, d: u64| s.map_or(d, |s| s.median.round() as u64);
        let w = WorkBound::new(
            (
                med(&cp50, self.work.critical_path_p50_ns),
                med(&cp99, self.work.critical_path_p99_ns),
            ),
            (
                med(&bw50, self.work.busiest_worker_p50_ns),
                med(&bw99, self.work.busiest_worker_p99_ns),
            ),
        );
        self.work = w;
        self.unaccounted_p50_ns = w.critical_path_p50_ns as i64 - self.parts_p50_sum_ns as i64;
        self.slack_ns = self.ts_ns as i64 - w.work_bound_p99_ns as i64;
        self.slack_p50_ns = self.ts_ns as i64 - w.work_bound_p50_ns as i64;
        if let Some(m) = miss {
            self.miss_ratio = m.median;
        }
        if let Some(o) = over {
            self.critical_path_over_floor_p50 = o.median;
        }
        let ci = |s: &Option<Stat>| s.map(|s| s.ci95);
        self.critical_path_p50_ns_ci95 = ci(&cp50);
        self.critical_path_p99_ns_ci95 = ci(&cp99);
        self.busiest_worker_p50_ns_ci95 = ci(&bw50);
        self.busiest_worker_p99_ns_ci95 = ci(&bw99);
        self.miss_ratio_ci95 = ci(&miss);
        self.critical_path_over_floor_p50_ci95 = ci(&over);
        (
            self.critical_path_p50_over_compute_probe,
            self.critical_path_p50_over_compute_probe_ci95,
        ) = Stat::pair(probe);
        (self.own_work_bound_ns, self.own_work_bound_ns_ci95) = Stat::pair(own);
        let opt = |f: fn(&BudgetRound) -> Option<f64>| {
            Stat::pair(Stat::of(&rounds.iter().filter_map(f).collect::<Vec<_>>()))
        };
        (self.step_probe_ns, self.step_probe_ns_ci95) = opt(|r| r.step_probe_ns);
        (
            self.critical_path_p50_over_step_probe,
            self.critical_path_p50_over_step_probe_ci95,
        ) = opt(|r| r.critical_path_p50_over_step_probe);
        (
            self.busiest_worker_p50_over_step_probe,
            self.busiest_worker_p50_over_step_probe_ci95,
        ) = opt(|r| r.busiest_worker_p50_over_step_probe);
        (
            self.own_work_bound_over_step_probe,
            self.own_work_bound_over_step_probe_ci95,
        ) = opt(|r| r.own_work_bound_over_step_probe);
        self.rounds = rounds;
    }
}

/// The budget rows of `targets` over `rounds` rounds, every target once per round in an order shuffled
/// with `seed`, each round with its floor (noise recording of `noise_ns` on `cores`): each row is the round
/// whose critical path p50 is the (lower) median, with the figure keys set to the medians over rounds.
/// Returns the rows, the host states, the per-placement ratios against the plain loop and, per process
/// configuration, its figures over the thread configuration of the same placement, policy and link (all
/// of them judged together: sign test, Holm). `hlog`
/// (`--hlog`): the latency histograms of every run, tagged by configuration and round.
///
/// # Errors
/// A configuration cannot be built or run.
#[allow(clippy::too_many_arguments)]
pub fn budget_rounds(
    targets: &[Target],
    ts_ns: u64,
    cycles: u64,
    setup: &RunSetup,
    clock_read: f64,
    rounds: usize,
    seed: u64,
    noise_ns: u64,
    mut progress: impl FnMut(&str),
    mut hlog: Option<&mut crate::export::hlog::Rounds>,
) -> Result<BudgetRounds> {
    let cores = crate::runtime::host::cores::allowed_cores();
    let mut rng = SplitMix::new(seed);
    let mut all: Vec<Vec<(BudgetRow, BudgetRound)>> = vec![Vec::new(); targets.len()];
    let mut floors = Vec::new();
    let step_nodes = super::work_probe::step_probe_nodes();
    for round in 0..rounds {
        let order = rng.permutation(targets.len());
        progress(&format!(
            "budget round {}/{rounds}: the host's floor",
            round + 1
        ));
        let (rf, _) = measure_round_floor(
            round,
            order.iter().map(|&i| targets[i].to_string()).collect(),
            &cores,
            noise_ns,
            setup.harden,
            200,
        );
        for (pos, &i) in order.iter().enumerate() {
            progress(&format!(
                "budget round {}/{rounds}: {} at {:.3} us",
                round + 1,
                targets[i],
                ts_ns as f64 * 1e-3
            ));
            if let Some(h) = hlog.as_deref_mut() {
                h.begin(&targets[i].to_string(), round);
            }
            let (row, pp) = between_pingpongs(|| {
                budget_row(
                    &targets[i],
                    ts_ns,
                    cycles,
                    setup,
                    clock_read,
                    step_nodes.as_ref(),
                    hlog.as_deref_mut(),
                )
            });
            let row = row?;
            let r = row.round(round, pos, rf.compute_probe_ns, pp);
            all[i].push((row, r));
        }
        floors.push(rf);
    }
    let mut rows = Vec::new();
    for runs in all {
        let mut by_cp: Vec<usize> = (0..runs.len()).collect();
        by_cp.sort_by_key(|&j| runs[j].1.critical_path_p50_ns);
        let pick = by_cp[(by_cp.len() - 1) / 2];
        let rs: Vec<BudgetRound> = runs.iter().map(|x| x.1.clone()).collect();
        let mut row = runs[pick].0.clone();
        row.fold(rs);
        rows.push(row);
    }
    let mut ratios = BTreeMap::new();
    if let Some(plain) = rows.iter().position(|r| r.link == Links::None) {
        for (i, r) in rows.iter().enumerate().filter(|(i, _)| *i != plain) {
            let v: Vec<f64> = r
                .rounds
                .iter()
                .zip(&rows[plain].rounds)
                .filter(|(a, b)| a.critical_path_p50_ns > 0 && b.critical_path_p50_ns > 0)
                .map(|(a, b)| a.critical_path_p50_ns as f64 / b.critical_path_p50_ns as f64)
                .collect();
            if let Some(s) = RatioStat::of_rounds(&v) {
                ratios.insert(row_label(&rows[i]), s);
            }
        }
    }
    let mut process_over_thread = BTreeMap::new();
    for p in rows.iter().filter(|r| r.isolation == Isolation::Process) {
        let Some(t) = rows.iter().find(|t| {
            t.isolation == Isolation::Thread
                && t.placement == p.placement
                && t.policy == p.policy
                && t.link == p.link
        }) else {
            continue;
        };
        let by = |f: fn(&BudgetRound) -> Option<f64>| {
            paired_by_round(&p.rounds, &t.rounds, |x| x.round, f)
        };
        let own = |f: fn(&BudgetRound) -> Option<f64>| {
            RatioStat::of_rounds(&p.rounds.iter().filter_map(f).collect::<Vec<_>>())
        };
        process_over_thread.insert(
            row_label(p),
            ProcessOverThread {
                cross_core_hop_p50: by(|x| x.cross_core_hop_p50_ns.map(|v| v as f64)),
                cross_core_hop_p99: by(|x| x.cross_core_hop_p99_ns.map(|v| v as f64)),
                critical_path_p50: by(|x| {
                    (x.critical_path_p50_ns > 0).then_some(x.critical_path_p50_ns as f64)
                }),
                busiest_worker_p50: by(|x| {
                    (x.busiest_worker_p50_ns > 0).then_some(x.busiest_worker_p50_ns as f64)
                }),
                own_work_bound: by(|x| x.own_work_bound_ns.map(|v| v as f64)),
                min_ts_over_floor: None,
                process_hop_over_memfd_pingpong: own(|x| x.hop_over_same_size_memfd_pingpong),
                memfd_over_rtrb_pingpong: own(|x| x.memfd_over_rtrb_pingpong),
            },
        );
    }
    let mut cmp: Vec<&mut RatioStat> = ratios.values_mut().collect();
    for p in process_over_thread.values_mut() {
        cmp.extend(p.comparisons_mut());
    }
    judge(&mut cmp);
    let states = host_states(&floors);
    for r in &mut rows {
        let own = run_states(
            &floors,
            r.rounds.iter().map(|x| (x.round, x.run_pingpong_p50_ns)),
        );
        r.by_host_state = by_host_state(&own, &r.rounds, |x| x.round, BY_STATE);
    }
    Ok(BudgetRounds {
        rows,
        host_states: states,
        over_plain: ratios,
        process_over_thread,
    })
}

/// `budget`'s rounds by default, each of [`DEFAULT_CYCLES`] periods. Side by side (24 December 2026,
/// 18:59-19:25 UTC, three runs of each interleaved on the quiet machine), 12 rounds of 200 000 periods
/// held the critical path p50 within +-15 % in 0 of 5 configurations and the own work bound in 3 of 5;
/// 24 rounds of 100 000, for 5 % more time (259 s against 247 s), held every critical path and busiest
/// worker p50, p99 and own work bound within target in 5 of 5. The host's slowdowns last seconds, so a
/// 4 s run is hit whole or not at all: twice the runs, each half as long, make the median twice as many
/// independent samples of the same host (docs/benchmarks.md, "Measured: more, shorter rounds"). Again
/// on 25 December 2026: 40 rounds of 50 000 (225-227 s a run) held every critical path and busiest
/// worker p50 within +-1-6 % and every own work bound within +-3-12 %, where 24 of 100 000 (254-258 s)
/// had held the own work bounds to +-18-26 % while the host slowed (docs/benchmarks.md, "Measured:
/// forty rounds in five minutes"). The interval is [14th, 27th] of 40, 96.2 %.
pub const DEFAULT_ROUNDS: usize = 40;

/// Periods of each of `budget`'s runs by default (1 s at its 20 us).
pub const DEFAULT_CYCLES: u64 = 50_000;

/// The figures [`BudgetRow::by_host_state`] splits by host state (a chained path's figures only from the
/// rounds that timed a path).
const BY_STATE: &[super::rounds::RoundFigure<BudgetRound>] = &[
    ("critical_path_p50_ns", |r| {
        (r.critical_path_p50_ns > 0).then_some(r.critical_path_p50_ns as f64)
    }),
    ("critical_path_p99_ns", |r| {
        (r.critical_path_p50_ns > 0).then_some(r.critical_path_p99_ns as f64)
    }),
    ("busiest_worker_p50_ns", |r| {
        Some(r.busiest_worker_p50_ns as f64)
    }),
    ("busiest_worker_p99_ns", |r| {
        Some(r.busiest_worker_p99_ns as f64)
    }),
    ("own_work_bound_ns", |r| {
        r.own_work_bound_ns.map(|v| v as f64)
    }),
    ("cross_core_hop_p50_ns", |r| {
        r.cross_core_hop_p50_ns.map(|v| v as f64)
    }),
    ("miss_ratio", |r| Some(r.miss_ratio)),
];

/// The figures a row's host-state lines print: (key, scale, unit).
const STATE_SHOWN: &[(&str, f64, &str)] = &[
    ("critical_path_p50_ns", 1.0, "ns"),
    ("critical_path_p99_ns", 1.0, "ns"),
    ("busiest_worker_p50_ns", 1.0, "ns"),
];

/// What [`budget_rounds`] gives.
#[derive(Debug, Clone)]
pub struct BudgetRounds {
    /// The rows, one per configuration.
    pub rows: Vec<BudgetRow>,
    /// The rounds' host states.
    pub host_states: HostStates,
    /// Per configuration: critical path p50 over the plain loop's, within rounds (comparisons).
    pub over_plain: BTreeMap<String, RatioStat>,
    /// Per process configuration: over the thread configuration of the same placement, policy and link.
    pub process_over_thread: BTreeMap<String, ProcessOverThread>,
}

/// A row's configuration as it prints: `placement policy link`, with ` process memfd` in process isolation.
pub fn row_label(r: &BudgetRow) -> String {
    format!(
        "{} {} {}{}",
        r.placement,
        r.policy,
        r.link,
        super::probe::isolation_suffix(r.isolation, r.process_link)
    )
}

/// How `budget`'s rounds ran.
#[derive(Debug, Clone, Serialize)]
pub struct BudgetRoundsInfo {
    /// Rounds run.
    pub rounds: usize,
    /// The seed of their orders.
    pub seed: u64,
    /// The coverage of a `_ci95` interval over all rounds.
    pub coverage: f64,
}

impl BudgetRoundsInfo {
    /// For `rounds` rounds of `seed`.
    pub fn new(rounds: usize, seed: u64) -> BudgetRoundsInfo {
        BudgetRoundsInfo {
            rounds,
            seed,
            coverage: median_interval_rank(rounds, CONFIDENCE).map_or(0.0, |r| r.1),
        }
    }
}

fn parts(target: &Target, m: &Measured) -> Vec<PathPart> {
    let node = |n: &str| {
        let p = m.breakdown.nodes.get(n).copied().unwrap_or_default();
        PathPart {
            what: format!("node {n}"),
            p50_ns: p.p50,
            p99_ns: p.p99,
        }
    };
    let link = |l: &str| {
        let p = m.breakdown.links.get(l).copied().unwrap_or_default();
        PathPart {
            what: format!("link {l}"),
            p50_ns: p.p50,
            p99_ns: p.p99,
        }
    };
    match target {
        Target::Plain => ["plant", "encoder", "control", "dac"]
            .iter()
            .map(|n| node(n))
            .collect(),
        Target::Runtime {
            policy: Policy::Chained,
            ..
        } => {
            let mut v = vec![node("plant")];
            for (l, _, to) in &LINKS[..3] {
                v.push(link(l));
                v.push(node(to.name()));
            }
            v
        }
        Target::Runtime {
            policy: Policy::Pipelined,
            ..
        } => {
            // the busiest worker's nodes
            let busiest = m
                .breakdown
                .workers
                .iter()
                .max_by_key(|w| w.1.p99)
                .map(|w| w.0.clone())
                .unwrap_or_default();
            busiest.split('+').map(node).collect()
        }
    }
}

/// What a row's p99s are worth when its rounds missed at least the 1 % of periods a p99 leaves above it
/// (`miss_ratio`: the rounds' median): they can lie among the missed periods, and move with the host's
/// gaps from run to run (on 25 December 2026 io-control chained missed 1.8-2.1 % at 20 us and its
/// busiest worker p99 was 18.9, 9.3 and 16.7 us in three runs, while its own work bound held +-12 %).
/// None below 1 %.
fn p99_caveat(miss_ratio: f64) -> Option<String> {
    (miss_ratio >= 0.01).then(|| {
        format!(
            "  the rounds missed {:.1} % of their periods (median), at least the 1 % above a p99: the p99s can lie among the missed periods and move with the host's gaps from run to run; the own work bound leaves the gap periods out",
            miss_ratio * 100.0
        )
    })
}

/// Ping-pong samples per hop of the floor (each of 10 round trips).
pub const FLOOR_SAMPLES: usize = 5_000;

/// The budget of `target` at `ts_ns`: one run of `cycles` periods as `setup` says (`clock_read`: the
/// cost of one clock read, ns; its histograms into `hlog` if given), and the step probe on the run's
/// cores right after it with `step_nodes` (none: not measured).
///
/// # Errors
/// The configuration cannot be built or run.
pub fn budget_row(
    target: &Target,
    ts_ns: u64,
    cycles: u64,
    setup: &RunSetup,
    clock_read: f64,
    step_nodes: Option<&crate::runtime::Nodes>,
    hlog: Option<&mut crate::export::hlog::Rounds>,
) -> Result<BudgetRow> {
    let m = super::probe::measure_logged(target, ts_ns, cycles, setup, hlog)?;
    // the host's speed right after the run, before the floor's ping-pongs
    let step = step_nodes.and_then(|n| {
        super::work_probe::step_beside(&super::work_probe::step_probe_on(&m.cores, n), &[])
    });
    let load_ns = setup.load_ns;
    let fl = floor(
        target,
        &m,
        clock_read,
        crate::scenario::Scenario::default().timing.link_capacity,
        FLOOR_SAMPLES,
    );
    let ps = parts(target, &m);
    let sum: u64 = ps.iter().map(|p| p.p50_ns).sum();
    let names = ["plant", "encoder", "control", "dac"];
    Ok(BudgetRow {
        placement: target.placement(),
        policy: target.policy(),
        link: target.link(),
        isolation: target.isolation(),
        process_link: target.process_link(),
        ts_ns,
        cycles: m.cycles,
        miss_ratio: m.miss_ratio,
        misses_by_cause: m.misses_by_cause,
        load_ns: names.iter().copied().zip(load_ns).collect(),
        breakdown: m.breakdown.clone(),
        clock_read_ns: clock_read,
        release_jitter_ns: m.release_jitter_ns,
        e2e_latency_ns: m.e2e_latency_ns,
        critical_path_parts: ps,
        parts_p50_sum_ns: sum,
        work: m.work,
        unaccounted_p50_ns: m.work.critical_path_p50_ns as i64 - sum as i64,
        slack_ns: ts_ns as i64 - m.work.work_bound_p99_ns as i64,
        slack_p50_ns: ts_ns as i64 - m.work.work_bound_p50_ns as i64,
        floor_p50_ns: fl.floor_p50_ns,
        floor_p99_ns: fl.floor_p99_ns,
        critical_path_over_floor_p50: ratio(m.work.critical_path_p50_ns, fl.floor_p50_ns),
        critical_path_over_floor_p99: ratio(m.work.critical_path_p99_ns, fl.floor_p99_ns),
        floor: fl,
        critical_path_p50_ns_ci95: None,
        critical_path_p99_ns_ci95: None,
        busiest_worker_p50_ns_ci95: None,
        busiest_worker_p99_ns_ci95: None,
        miss_ratio_ci95: None,
        critical_path_over_floor_p50_ci95: None,
        critical_path_p50_over_compute_probe: None,
        critical_path_p50_over_compute_probe_ci95: None,
        step_probe_ns: step,
        step_probe_ns_ci95: None,
        critical_path_p50_over_step_probe: None,
        critical_path_p50_over_step_probe_ci95: None,
        busiest_worker_p50_over_step_probe: None,
        busiest_worker_p50_over_step_probe_ci95: None,
        own_work_bound_over_step_probe: None,
        own_work_bound_over_step_probe_ci95: None,
        own_work_bound_ns: None,
        own_work_bound_ns_ci95: None,
        rounds: Vec::new(),
        by_host_state: Vec::new(),
        own_work: m.own_work,
    })
}

/// One cell of the load sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepCell {
    /// Placement.
    pub placement: String,
    /// Policy.
    pub policy: String,
    /// Where the workers ran: `thread` or `process`.
    pub isolation: Isolation,
    /// Shortest Ts found, s (null: none up to the search's bound).
    pub min_ts_s: Option<f64>,
    /// Miss ratio there.
    pub miss_ratio: f64,
    /// Work-bound Ts there (the larger of critical path and busiest worker, p99), s.
    pub work_bound_ts_s: f64,
}

/// One row of the load sweep: a load value and each configuration's result.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// The node loaded.
    pub node: String,
    /// Its synthetic load, ns.
    pub load_ns: u64,
    /// One cell per configuration.
    pub cells: Vec<SweepCell>,
    /// The configuration with the shortest Ts.
    pub best: Option<String>,
}

/// The load sweep: for each value of the load on `node_index` (0 plant .. 3 dac), the min-Ts search of every
/// target. `progress` gets a line per search.
///
/// # Errors
/// A configuration cannot be built or run.
#[allow(clippy::too_many_arguments)]
pub fn sweep(
    targets: &[Target],
    node_index: usize,
    values: &[u64],
    spec: &SearchSpec,
    setup: &RunSetup,
    mut progress: impl FnMut(&str),
) -> Result<Vec<SweepRow>> {
    let names = ["plant", "encoder", "control", "dac"];
    let mut rows = Vec::new();
    for &v in values {
        let mut load = [0u64; 4];
        load[node_index] = v;
        let at_load = RunSetup {
            load_ns: load,
            ..setup.clone()
        };
        let mut cells = Vec::new();
        for t in targets {
            // start where a loop with this much work could possibly run
            let s = SearchSpec {
                start_ns: spec.start_ns.max(v + v / 2),
                ..*spec
            };
            let out = search(
                &s,
                |ts, c| measure(t, ts, c, &at_load).map(|m| (m.miss_ratio, m)),
                |_, _, _| {},
            )?;
            let cell = match &out.found {
                Some((ts, m)) => SweepCell {
                    placement: t.placement(),
                    policy: t.policy().to_string(),
                    isolation: t.isolation(),
                    min_ts_s: Some(*ts as f64 * 1e-9),
                    miss_ratio: m.miss_ratio,
                    work_bound_ts_s: m.work.work_bound_p99_ns as f64 * 1e-9,
                },
                None => SweepCell {
                    placement: t.placement(),
                    policy: t.policy().to_string(),
                    isolation: t.isolation(),
                    min_ts_s: None,
                    miss_ratio: 1.0,
                    work_bound_ts_s: 0.0,
                },
            };
            progress(&format!(
                "{}={v} ns: {t}: min Ts {}",
                names[node_index],
                cell.min_ts_s
                    .map_or("none".into(), |x| format!("{:.3} us", x * 1e6))
            ));
            cells.push(cell);
        }
        let best = cells
            .iter()
            .filter_map(|c| {
                c.min_ts_s.map(|t| {
                    (
                        t,
                        format!(
                            "{} {}{}",
                            c.placement,
                            c.policy,
                            if c.isolation == Isolation::Process {
                                " process"
                            } else {
                                ""
                            }
                        ),
                    )
                })
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|b| b.1);
        rows.push(SweepRow {
            node: names[node_index].into(),
            load_ns: v,
            cells,
            best,
        });
    }
    Ok(rows)
}

/// The whole `budget` output.
#[derive(Debug, Clone, Serialize)]
pub struct BudgetReport {
    /// Where the counts came from: `sim` or the replay file (controller-only).
    pub plant: String,
    /// The machine.
    pub machine: super::machine::Machine,
    /// What the binary was built from.
    pub build: super::compare::BuildInfo,
    /// One row per configuration (figure keys: medians over the rounds).
    pub budgets: Vec<BudgetRow>,
    /// How the rounds ran.
    pub rounds: BudgetRoundsInfo,
    /// Each round's floor and the host states the rounds fell into.
    pub host_states: Option<HostStates>,
    /// Per configuration: critical path p50 over the plain loop's, within rounds, with its verdict (sign
    /// test, Holm over these comparisons and those of `process_over_thread`).
    pub critical_path_p50_over_plain: BTreeMap<String, RatioStat>,
    /// With `--isolations thread,process` (absent otherwise): per process configuration, its figures over
    /// the thread configuration of the same placement, policy and link, within rounds (comparisons).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub process_over_thread: BTreeMap<String, ProcessOverThread>,
    /// The load sweep, if asked for.
    pub sweep: Option<Vec<SweepRow>>,
    /// The FLOP table the projection is made from.
    pub flop_table: Vec<super::t800::FlopItem>,
    /// Bytes per period of each link.
    pub link_bytes: Vec<super::t800::LinkBytes>,
    /// The frame each link carries (payload and whole frame, `size_of`), bytes.
    pub frame_sizes: Vec<super::floor::FrameSize>,
    /// The same-size rtrb ping-pong one way at 32, 64, 96 and 120 B frames on the first two cores:
    /// (frame bytes, ns).
    pub pingpong_by_frame_bytes: Vec<(usize, Percentiles)>,
    /// The projection onto T800 boards with 10 and 20 Mbit/s links.
    pub t800: Vec<T800Projection>,
}

/// Builds the report's T800 part.
pub fn t800_projections() -> Vec<T800Projection> {
    vec![
        project(super::t800::T800_MFLOPS, 10.0),
        project(super::t800::T800_MFLOPS, 20.0),
    ]
}

/// The floor's lines for a table: its parts, the floor, and the critical path over it.
pub fn floor_line(f: &Floor, cp50: u64, cp99: u64) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let mut parts: Vec<String> = f
        .hops
        .iter()
        .map(|h| {
            format!(
                "hop {} {} B cores {}->{} {} ({})",
                h.link,
                h.frame_bytes,
                h.from_core,
                h.to_core,
                h.rtrb_one_way_ns.p50,
                h.rtrb_one_way_ns.p99
            )
        })
        .collect();
    parts.extend(f.link_ends.iter().map(|e| {
        format!(
            "{} {} {} B core {} (peer {}) {} ({})",
            e.link, e.end, e.frame_bytes, e.core, e.peer_core, e.ns.p50, e.ns.p99
        )
    }));
    parts.extend(
        f.boards
            .iter()
            .map(|b| format!("{} {} ({})", b.0, b.1, b.2)),
    );
    if f.handover_ns.p50 > 0 {
        parts.push(format!(
            "plant hand-over {} ({})",
            f.handover_ns.p50, f.handover_ns.p99
        ));
    }
    parts.push(format!(
        "{} clock reads {:.0}",
        f.clock_reads,
        f64::from(f.clock_reads) * f.clock_read_ns
    ));
    let _ = writeln!(s, "floor parts, p50 (p99): {}", parts.join(" + "));
    let _ = write!(
        s,
        "floor: p50 {} ns, p99 {} ns; critical path / floor: p50 {:.2}, p99 {:.2}",
        f.floor_p50_ns,
        f.floor_p99_ns,
        ratio(cp50, f.floor_p50_ns),
        ratio(cp99, f.floor_p99_ns)
    );
    for h in &f.hops {
        let _ = write!(
            s,
            "\nhop {}: loop p50 {} ns / same-size rtrb ping-pong p50 {} ns = {:.2} (one cache line: {} ns)",
            h.link, h.loop_hop_p50_ns, h.rtrb_one_way_ns.p50, h.hop_over_pingpong, h.cacheline_one_way_p50_ns
        );
    }
    s
}

impl BudgetReport {
    /// How many comparisons the verdicts were corrected for (Holm): those against the plain loop and
    /// those of process against thread.
    pub fn comparisons(&self) -> usize {
        self.critical_path_p50_over_plain.len()
            + self
                .process_over_thread
                .values()
                .map(|p| p.named().iter().filter(|(_, v)| v.p_holm.is_some()).count())
                .sum::<usize>()
    }

    /// The readable report.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(s, "machine: {}", self.machine.line());
        let _ = writeln!(s, "plant: {}", self.plant);
        if let Some(h) = &self.host_states {
            let _ = writeln!(
                s,
                "rounds: {} (seed {}); each row's figures are medians over the rounds, [intervals] covering the median with {:.1} %",
                self.rounds.rounds,
                self.rounds.seed,
                self.rounds.coverage * 100.0
            );
            let _ = writeln!(s, "{}", h.line());
        }
        for b in &self.budgets {
            let _ = writeln!(
                s,
                "\n== {} at Ts = {:.3} us, {} periods: miss ratio {:.2e} (misses by cause: {}); load {:?}",
                row_label(b),
                b.ts_ns as f64 * 1e-3,
                b.cycles,
                b.miss_ratio,
                b.misses_by_cause.line(),
                b.load_ns
                    .iter()
                    .filter(|(_, v)| **v > 0)
                    .collect::<Vec<_>>()
            );
            let table = PercentileTable { name: 28, max: 9 };
            table.header(&mut s, "");
            for (n, p) in &b.breakdown.nodes {
                table.row(&mut s, &format!("node {n}"), p);
            }
            for (n, p) in &b.breakdown.links {
                let cross = if b.breakdown.cross_core_links.contains(n) {
                    " (x-core)"
                } else {
                    ""
                };
                table.row(&mut s, &format!("link {n}{cross}"), p);
            }
            for (n, p) in &b.breakdown.workers {
                table.row(&mut s, &format!("busy {n}"), p);
            }
            table.row(&mut s, "release jitter", &b.release_jitter_ns);
            table.row(&mut s, "end-to-end (sample->latch)", &b.e2e_latency_ns);
            let _ = writeln!(s, "clock read: {:.1} ns", b.clock_read_ns);
            let path: Vec<String> = b
                .critical_path_parts
                .iter()
                .map(|p| {
                    format!(
                        "{} {}",
                        p.what
                            .trim_start_matches("node ")
                            .trim_start_matches("link "),
                        p.p50_ns
                    )
                })
                .collect();
            if b.e2e_latency_ns.count == 0 {
                // no sample reached the plant as a D/A value: there is no chain to time
                let _ = writeln!(
                    s,
                    "critical path: none: no D/A value reached the plant in {} periods (every sample missed); no work bound, slack or floor to report",
                    b.cycles
                );
                continue;
            }
            let _ = writeln!(
                s,
                "critical path p50 parts: {} = {} ns",
                path.join(" + "),
                b.parts_p50_sum_ns
            );
            let _ = writeln!(
                s,
                "critical path: p50 {} ns (unaccounted {} ns), p99 {} ns; busiest worker: p50 {} ns, p99 {} ns",
                b.work.critical_path_p50_ns, b.unaccounted_p50_ns, b.work.critical_path_p99_ns, b.work.busiest_worker_p50_ns, b.work.busiest_worker_p99_ns
            );
            let iv = |c: Option<[f64; 2]>| {
                c.map_or("-".into(), |c| format!("[{:.0}, {:.0}]", c[0], c[1]))
            };
            let _ = writeln!(
                s,
                "over {} rounds: critical path p50 {} ns {}, p99 {} ns {}; busiest worker p50 {} ns {}; own work bound {}; miss ratio {:.2e}",
                b.rounds.len(),
                b.work.critical_path_p50_ns,
                iv(b.critical_path_p50_ns_ci95),
                b.work.critical_path_p99_ns,
                iv(b.critical_path_p99_ns_ci95),
                b.work.busiest_worker_p50_ns,
                iv(b.busiest_worker_p50_ns_ci95),
                b.own_work_bound_ns.map_or("none (every period touched by a gap)".into(), |v| format!(
                    "{v:.0} ns {}",
                    iv(b.own_work_bound_ns_ci95)
                )),
                b.miss_ratio
            );
            if let Some(l) = p99_caveat(b.miss_ratio) {
                let _ = writeln!(s, "{l}");
            }
            if let Some(step) = b.step_probe_ns {
                let x = super::stats::median_in_interval;
                let _ = writeln!(
                    s,
                    "over the step probe after each run ({step:.0} ns {}, the plain loop's lockstep period on the run's cores; compare these across host speeds): critical path p50 {}, busiest worker p50 {}, own work bound {}",
                    iv(b.step_probe_ns_ci95),
                    x(b.critical_path_p50_over_step_probe, b.critical_path_p50_over_step_probe_ci95),
                    x(b.busiest_worker_p50_over_step_probe, b.busiest_worker_p50_over_step_probe_ci95),
                    x(b.own_work_bound_over_step_probe, b.own_work_bound_over_step_probe_ci95),
                );
            }
            for l in super::rounds::state_lines(&b.by_host_state, STATE_SHOWN) {
                let _ = writeln!(s, "{l}");
            }
            let _ = writeln!(
                s,
                "work bound = max(critical path, busiest worker): p50 {} ns, p99 {} ns ({} binds); slack = Ts - p99 = {} ns (at p50: {} ns)",
                b.work.work_bound_p50_ns, b.work.work_bound_p99_ns, b.work.binds, b.slack_ns, b.slack_p50_ns
            );
            let _ = writeln!(
                s,
                "{}",
                floor_line(
                    &b.floor,
                    b.work.critical_path_p50_ns,
                    b.work.critical_path_p99_ns
                )
            );
        }
        if !self.critical_path_p50_over_plain.is_empty() {
            let _ = writeln!(
                s,
                "\n== critical path p50 / plain sequential, within rounds (sign test, Holm over {}):",
                self.comparisons()
            );
            for (k, v) in &self.critical_path_p50_over_plain {
                let _ = writeln!(s, "  {k}: {}", v.line());
            }
        }
        for (k, p) in &self.process_over_thread {
            let _ = writeln!(
                s,
                "\n== process / thread, same placement, policy and link, within rounds [{k}] (sign test, Holm over {}):",
                self.comparisons()
            );
            for (name, v) in p.named() {
                let _ = writeln!(s, "  {name}: {}", v.line());
            }
        }
        if let Some(sw) = &self.sweep {
            let _ = writeln!(s, "\n== load sweep: shortest Ts (us) per synthetic load");
            if let Some(first) = sw.first() {
                let mut head = format!("{:<14}", format!("{} ns", first.node));
                for c in &first.cells {
                    let _ = write!(head, " {:>22}", format!("{} {}", c.placement, c.policy));
                }
                let _ = writeln!(s, "{head}  best");
            }
            for r in sw {
                let mut line = format!("{:<14}", r.load_ns);
                for c in &r.cells {
                    let _ = write!(
                        line,
                        " {:>22}",
                        c.min_ts_s
                            .map_or("none".into(), |t| format!("{:.3}", t * 1e6))
                    );
                }
                let _ = writeln!(s, "{line}  {}", r.best.clone().unwrap_or_default());
            }
        }
        let _ = writeln!(
            s,
            "\n== projection onto three T800 boards ({} MFLOPS single precision)",
            super::t800::T800_MFLOPS
        );
        let _ = writeln!(
            s,
            "{:<10} {:<40} {:>5} {:>5} {:>5} {:>9}",
            "board", "item", "add", "mul", "div", "FLOPs/Ts"
        );
        for f in &self.flop_table {
            let _ = writeln!(
                s,
                "{:<10} {:<40} {:>5} {:>5} {:>5} {:>9}",
                f.node,
                f.item,
                f.adds,
                f.muls,
                f.divs,
                f.flops_per_period()
            );
        }
        for l in &self.link_bytes {
            let _ = writeln!(
                s,
                "link {:<18} T800 {:>3} B, deltaloop payload {:>3} B (frame {:>3} B){}",
                l.link,
                l.t800_bytes,
                l.deltaloop_payload_bytes,
                l.deltaloop_frame_bytes,
                if l.transputer_link {
                    ""
                } else {
                    "  (board hardware interface, not a transputer link)"
                }
            );
        }
        let _ = writeln!(
            s,
            "frames in the ring (size_of Frame<message>): {}",
            crate::bench::floor::frames_line(&self.frame_sizes)
        );
        let by_size: Vec<String> = self
            .pingpong_by_frame_bytes
            .iter()
            .map(|(b, p)| format!("{b} B {} ({})", p.p50, p.p99))
            .collect();
        let _ = writeln!(
            s,
            "rtrb ping-pong one way by frame size, p50 (p99) ns: {}",
            by_size.join(", ")
        );
        for p in &self.t800 {
            let boards: Vec<String> = p
                .boards
                .iter()
                .map(|b| format!("{} {} FLOPs {:.1} us", b.0, b.1, b.2 * 1e6))
                .collect();
            let links: Vec<String> = p
                .links
                .iter()
                .map(|l| format!("{} {} B {:.1} us", l.0, l.1, l.2 * 1e6))
                .collect();
            let _ = writeln!(
                s,
                "links {:>2} Mbit/s: {}; {}\n  predicted min Ts: pipelined {:.1} us, chained {:.1} us; paper (section V): {:.0} us",
                p.link_mbit_s,
                boards.join(", "),
                links.join(", "),
                p.pipelined_min_ts_s * 1e6,
                p.chained_min_ts_s * 1e6,
                p.paper_min_ts_s * 1e6
            );
        }
        let _ = writeln!(
            s,
            "  the gap: the count holds only the FLOPs of the control algorithms; the paper's 160 us also paid for \
             the encoder-counter and D/A bus I/O, the host-PC link on board 1, process scheduling and timer handling \
             on the transputers, and external-memory wait states (the 1.5 MFLOPS figure assumes on-chip memory)"
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A p99 leaves 1 % of the periods above it: from 1 % missed on, the row's p99s are flagged.
    #[test]
    fn a_rows_p99s_are_flagged_from_one_percent_of_periods_missed() {
        assert_eq!(p99_caveat(0.0), None);
        assert_eq!(p99_caveat(0.0099), None);
        assert_eq!(p99_caveat(f64::NAN), None);
        assert!(p99_caveat(0.01).is_some());
        let l = p99_caveat(0.0214).expect("2.14 % missed");
        assert!(l.contains("missed 2.1 % of their periods"), "{l}");
    }
}
