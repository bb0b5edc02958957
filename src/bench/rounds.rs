//! What every round of a benchmark measures besides the loops (its host floor: the cache-line ping-pong,
//! the share of time lost in gaps, a fixed-work compute probe), how the rounds fall into host states, and
//! ratios taken within rounds with their intervals and verdicts (`docs/benchmarks.md`, "Rounds").

use serde::Serialize;

use super::noise::NoiseFloor;
use super::stats::{holm_adjust, sign_test_p, Stat, CONFIDENCE};
use super::work_probe::{self, compute_probe_ns};

/// The most rounds a benchmark runs (`--rounds`).
pub const MAX_ROUNDS: usize = 100;

/// Two rounds are in different host states when their ping-pong p50s differ by this factor or more with no
/// round in between (see [`host_states`]).
pub const STATE_JUMP: f64 = 1.5;

/// The rule of [`host_states`], as the JSON states it.
pub const STATE_RULE: &str = "rounds sorted by their cache-line ping-pong p50; a new state starts wherever \
     one round's p50 is at least 1.5 times the previous one's (the host's two states of issue 22 differ by \
     2-3x; the spread within one state is below 1.3x)";

/// The host's floor in one round, measured just before the round's runs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RoundFloor {
    /// The round, from 0.
    pub round: usize,
    /// The configurations in the order this round ran them (labels).
    pub order: Vec<String>,
    /// One cache line bounced between the first two allowed cores, one way, p50, ns.
    pub pingpong_p50_ns: f64,
    /// Per core, the share of the round's noise recording lost in gaps longer than 10 us.
    pub lost_share: Vec<f64>,
    /// The largest of them.
    pub lost_share_max: f64,
    /// A fixed amount of work (2000 dependent multiply-adds) on the first allowed core, median, ns: the
    /// yardstick of the round's work figures.
    pub compute_probe_ns: f64,
    /// The same probe on each core of the noise recording, in their order, ns: a core the host slowed
    /// (a busy sibling thread on the host, say) shows here, where the first core's probe cannot see it.
    pub compute_probe_ns_by_core: Vec<f64>,
    /// Eight independent chains of the same multiply-adds on each core of the noise recording
    /// ([`work_probe::throughput_probe_ns`]), ns: a sibling thread competing for the core's arithmetic
    /// units slows these, not the dependent chain.
    pub throughput_probe_ns_by_core: Vec<f64>,
    /// 2 000 dependent loads through a 512 KiB buffer on each core ([`work_probe::memory_probe_ns`]), ns:
    /// whatever evicts the core's second-level cache slows these.
    pub memory_probe_ns_by_core: Vec<f64>,
    /// The plain loop's four stages stepped in lockstep on each core ([`work_probe::step_probe_ns`]), ns a
    /// period: the loop's own work, timed with no clock to meet.
    pub step_probe_ns_by_core: Vec<f64>,
    /// How long the round's noise recording spun on each core, s.
    pub noise_s: f64,
}

/// Measures a round's floor: the noise recording on `cores` for `noise_ns` (returned too, for the
/// do-nothing loop's miss ratio), the ping-pong and the compute probe.
pub fn measure_round_floor(
    round: usize,
    order: Vec<String>,
    cores: &[usize],
    noise_ns: u64,
    harden: Option<i32>,
    pingpong_samples: usize,
) -> (RoundFloor, NoiseFloor) {
    let noise = NoiseFloor::measure(cores, noise_ns, harden);
    let (pp, _) = pingpong(pingpong_samples);
    let lost = noise.summary(1.0).lost_time_fraction;
    let probes = work_probe::by_core(cores);
    let by_core = probes.compute;
    // the first allowed core's probe, already taken when the recording covers that core
    let first = crate::runtime::host::cores::allowed_cores()
        .first()
        .copied();
    let probe = match cores.iter().position(|&c| Some(c) == first) {
        Some(i) => by_core[i],
        None => compute_probe_ns(first),
    };
    (
        RoundFloor {
            round,
            order,
            pingpong_p50_ns: pp,
            lost_share_max: lost.iter().copied().fold(0.0, f64::max),
            lost_share: lost,
            compute_probe_ns: probe,
            compute_probe_ns_by_core: by_core,
            throughput_probe_ns_by_core: probes.throughput,
            memory_probe_ns_by_core: probes.memory,
            step_probe_ns_by_core: probes.step,
            noise_s: noise_ns as f64 * 1e-9,
        },
        noise,
    )
}

/// Measures the core-to-core ping-pong on the first two allowed cores: (median, min) one-way, ns.
pub fn pingpong(samples: usize) -> (f64, f64) {
    let cores = crate::runtime::host::cores::allowed_cores();
    let pin = (cores.len() >= 2).then(|| (cores[0], cores[1]));
    let clock = crate::runtime::time::clock::Clock::start();
    match deltaloop_channels::pingpong_one_way_ns(samples.max(1), 100, pin, move || clock.now_ns())
    {
        Ok(p) => {
            let v: Vec<f64> = p.one_way_ns.iter().map(|&x| x as f64).collect();
            let min = v.iter().copied().fold(f64::INFINITY, f64::min);
            (super::stats::median(&v).unwrap_or(f64::NAN), min)
        }
        Err(_) => (f64::NAN, f64::NAN),
    }
}

/// Cache-line ping-pong samples taken on each side of a run ([`between_pingpongs`]).
pub const RUN_PINGPONG_SAMPLES: usize = 200;

/// Runs `f` (one configuration's run) between two cache-line ping-pongs on the first two allowed cores
/// and returns what it returned and the larger of the two p50s, ns: the host state the run ran in (a run
/// during which the host moved to its slower state counts in that state; NaN on one core). The round's
/// own ping-pong, taken before all its runs, is not enough: on 24 December 2026 the host changed state
/// between one round's runs (docs/benchmarks.md, "Measured: what the round's probes see, and each run's
/// own host state").
pub fn between_pingpongs<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let before = pingpong(RUN_PINGPONG_SAMPLES).0;
    let out = f();
    let after = pingpong(RUN_PINGPONG_SAMPLES).0;
    (out, before.max(after))
}

/// One host state: rounds whose floors are alike.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HostState {
    /// The ping-pong p50 range of its rounds, ns.
    pub pingpong_p50_ns: [f64; 2],
    /// The range of their largest lost share.
    pub lost_share_max: [f64; 2],
    /// Its rounds.
    pub rounds: Vec<usize>,
    /// How many.
    pub count: usize,
}

/// The rounds' host states ([`STATE_RULE`]).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HostStates {
    /// The rule that told them apart.
    pub rule: &'static str,
    /// Whether the rounds fell into more than one state.
    pub distinct: bool,
    /// The states, the fastest floor first.
    pub states: Vec<HostState>,
    /// Each round's floor.
    pub rounds: Vec<RoundFloor>,
}

/// One round's (or one run's) place among the host states: `(round, ping-pong p50 ns, lost share max)`.
type StatePoint = (usize, f64, f64);

/// Groups `points` by [`STATE_RULE`] over their ping-pong p50s (a point without one is in no state).
fn group_states(points: &[StatePoint]) -> Vec<HostState> {
    let mut sorted: Vec<StatePoint> = points.iter().copied().filter(|p| p.1.is_finite()).collect();
    sorted.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut groups: Vec<Vec<StatePoint>> = Vec::new();
    for p in sorted {
        match groups.last_mut() {
            Some(g) if p.1 < STATE_JUMP * g[g.len() - 1].1.max(1e-9) => g.push(p),
            _ => groups.push(vec![p]),
        }
    }
    let range = |g: &[StatePoint], f: fn(&StatePoint) -> f64| {
        [
            g.iter().map(f).fold(f64::INFINITY, f64::min),
            g.iter().map(f).fold(f64::NEG_INFINITY, f64::max),
        ]
    };
    groups
        .iter()
        .map(|g| {
            let mut rounds: Vec<usize> = g.iter().map(|p| p.0).collect();
            rounds.sort_unstable();
            HostState {
                pingpong_p50_ns: range(g, |p| p.1),
                lost_share_max: range(g, |p| p.2),
                count: rounds.len(),
                rounds,
            }
        })
        .collect()
}

/// Groups `floors` into host states by [`STATE_RULE`].
pub fn host_states(floors: &[RoundFloor]) -> HostStates {
    let points: Vec<StatePoint> = floors
        .iter()
        .map(|f| (f.round, f.pingpong_p50_ns, f.lost_share_max))
        .collect();
    let states = group_states(&points);
    HostStates {
        rule: STATE_RULE,
        distinct: states.len() > 1,
        states,
        rounds: floors.to_vec(),
    }
}

/// The host states of one configuration's runs, by [`STATE_RULE`] over each run's own ping-pong
/// ([`between_pingpongs`]; `runs`: `(round, that p50)`) instead of the round's: the states its
/// [`StateFigures`] split its figures by. A round's lost share is its floor's (from `floors`).
pub fn run_states(
    floors: &[RoundFloor],
    runs: impl IntoIterator<Item = (usize, f64)>,
) -> Vec<HostState> {
    let points: Vec<StatePoint> = runs
        .into_iter()
        .map(|(round, pp)| {
            let lost = floors
                .iter()
                .find(|f| f.round == round)
                .map_or(0.0, |f| f.lost_share_max);
            (round, pp, lost)
        })
        .collect();
    group_states(&points)
}

impl HostStates {
    /// `host states: 1 (rounds 0-5: ping-pong 180-200 ns, lost 0.5-1.2 %)`.
    pub fn line(&self) -> String {
        let parts: Vec<String> = self
            .states
            .iter()
            .map(|s| {
                format!(
                    "rounds {:?}: ping-pong p50 {:.0}-{:.0} ns, lost in gaps > 10 us {:.2}-{:.2} %",
                    s.rounds,
                    s.pingpong_p50_ns[0],
                    s.pingpong_p50_ns[1],
                    s.lost_share_max[0] * 100.0,
                    s.lost_share_max[1] * 100.0
                )
            })
            .collect();
        format!(
            "host states: {}{} ({})",
            self.states.len(),
            if self.distinct {
                ": DISTINCT, raw figures of different states are not comparable; read the floor-normalised ones"
            } else {
                ""
            },
            parts.join("; ")
        )
    }
}

/// One host state's figures of one configuration: the medians over that configuration's runs that ran
/// in the state (by the ping-pong taken around each run, [`between_pingpongs`]). Raw figures of two
/// runs are comparable state by state: the host's two states move a chained critical path p50 by
/// 1.5-2x (two cross-core hops), so a median over all rounds moves with the share of rounds each run
/// caught in each state (docs/benchmarks.md, "Host states").
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StateFigures {
    /// The state's index among this configuration's states (0: the fastest).
    pub state: usize,
    /// That state's range of the runs' own ping-pong p50s, ns.
    pub pingpong_p50_ns: [f64; 2],
    /// This configuration's rounds in the state.
    pub rounds: Vec<usize>,
    /// Each figure over those rounds (a round without the figure is left out: `n` says how many
    /// measured it), by the figure's key in the result.
    pub figures: std::collections::BTreeMap<&'static str, Stat>,
}

/// A figure of a round, by its key in the result: `(key, its value in round R, if measured)`.
pub type RoundFigure<R> = (&'static str, fn(&R) -> Option<f64>);

/// A configuration's figures split by host states (its runs' own, [`run_states`]): for each state with at
/// least one of its `rounds`, the [`Stat`] of each of `figures` (`(key, value of a round)`) over the
/// rounds in that state. `round_of` gives a round's index.
pub fn by_host_state<R>(
    states: &[HostState],
    rounds: &[R],
    round_of: impl Fn(&R) -> usize,
    figures: &[RoundFigure<R>],
) -> Vec<StateFigures> {
    states
        .iter()
        .enumerate()
        .filter_map(|(i, st)| {
            let mine: Vec<&R> = rounds
                .iter()
                .filter(|r| st.rounds.contains(&round_of(r)))
                .collect();
            if mine.is_empty() {
                return None;
            }
            let figures = figures
                .iter()
                .filter_map(|(key, f)| {
                    let v: Vec<f64> = mine.iter().filter_map(|r| f(r)).collect();
                    Some((*key, Stat::of(&v)?))
                })
                .collect();
            Some(StateFigures {
                state: i,
                pingpong_p50_ns: st.pingpong_p50_ns,
                rounds: mine.iter().map(|r| round_of(r)).collect(),
                figures,
            })
        })
        .collect()
}

/// The lines a summary prints under a configuration whose rounds fell in more than one state:
/// `  host state 0 (ping-pong 35-41 ns, rounds [2, 4]): critical_path_p50_ns 810 [787, 855] ns (2); ...`
/// (the rounds that measured it in brackets), each
/// figure scaled by its `(key, scale, unit)` of `show` (absent keys skipped). Nothing for one state.
pub fn state_lines(by: &[StateFigures], show: &[(&str, f64, &str)]) -> Vec<String> {
    if by.len() < 2 {
        return Vec::new();
    }
    by.iter()
        .map(|s| {
            let parts: Vec<String> = show
                .iter()
                .filter_map(|(key, scale, unit)| {
                    let st = s.figures.get(key)?;
                    let p = if *unit == "ns" { 0 } else { 2 };
                    Some(format!(
                        "{key} {:.p$} [{:.p$}, {:.p$}] {unit} ({})",
                        st.median * scale,
                        st.ci95[0] * scale,
                        st.ci95[1] * scale,
                        st.n
                    ))
                })
                .collect();
            format!(
                "  host state {} (ping-pong p50 {:.0}-{:.0} ns, rounds {:?}): {}",
                s.state,
                s.pingpong_p50_ns[0],
                s.pingpong_p50_ns[1],
                s.rounds,
                parts.join("; ")
            )
        })
        .collect()
}

/// A ratio taken within each round: its median, interval, the per-round values, and, for comparisons, the
/// sign test against 1, its Holm-adjusted p-value over the report's comparisons, and the verdict.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RatioStat {
    /// The median over rounds (for a ratio of two search answers: the one value).
    pub median: f64,
    /// The order-statistic interval of the median (null: a single value, no interval).
    pub ci95: Option<[f64; 2]>,
    /// Its coverage.
    pub coverage: Option<f64>,
    /// The per-round values (empty for a ratio of two search answers).
    pub rounds: Vec<f64>,
    /// The two-sided sign test of "the median is 1" (comparisons only).
    pub p_sign: Option<f64>,
    /// Its Holm-adjusted p-value over all the report's comparisons.
    pub p_holm: Option<f64>,
    /// `faster`, `slower` or `no difference measurable here` (comparisons only): the numerator against the
    /// denominator, at family-wise level 0.05.
    pub verdict: Option<String>,
}

impl RatioStat {
    /// The statistic of per-round ratios (non-finite values left out); `None` when none is left.
    pub fn of_rounds(v: &[f64]) -> Option<RatioStat> {
        let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        let s = Stat::of(&v)?;
        Some(RatioStat {
            median: s.median,
            ci95: Some(s.ci95),
            coverage: Some(s.coverage),
            rounds: v,
            p_sign: None,
            p_holm: None,
            verdict: None,
        })
    }

    /// A ratio of two single search answers: no rounds, no interval.
    pub fn single(v: f64) -> RatioStat {
        RatioStat {
            median: v,
            ci95: None,
            coverage: None,
            rounds: Vec::new(),
            p_sign: None,
            p_holm: None,
            verdict: None,
        }
    }

    /// `1.23 [1.10, 1.40] (6 rounds): slower (Holm p 0.03)`.
    pub fn line(&self) -> String {
        let ci = self
            .ci95
            .map_or(" (one search each: no interval)".into(), |c| {
                format!(" [{:.2}, {:.2}] ({} rounds)", c[0], c[1], self.rounds.len())
            });
        let v = match (&self.verdict, self.p_holm) {
            (Some(v), Some(p)) => format!(": {v} (sign test, Holm-adjusted p {p:.3})"),
            _ => String::new(),
        };
        format!("{:.2}{ci}{v}", self.median)
    }
}

/// Process isolation against thread isolation of the same placement, policy and link: each figure's ratio
/// process / thread taken within each round (same round, same host state), with its interval; the first
/// six are comparisons (sign test, Holm over all of a report's comparisons, verdict). `None`: the figure
/// was not measured in both (a pipelined loop has no cross-core hop on its path; `budget` searches no
/// answer; a search answer without `--round-answers` is one value each, no interval and no verdict).
#[derive(Debug, Clone, Serialize, PartialEq, Default)]
pub struct ProcessOverThread {
    /// The cross-core hop p50 (chained).
    pub cross_core_hop_p50: Option<RatioStat>,
    /// The cross-core hop p99 (chained).
    pub cross_core_hop_p99: Option<RatioStat>,
    /// The critical path p50.
    pub critical_path_p50: Option<RatioStat>,
    /// The busiest worker's busy time per period, p50.
    pub busiest_worker_p50: Option<RatioStat>,
    /// The own work bound (the p99 of the per-period work over the gap-free periods).
    pub own_work_bound: Option<RatioStat>,
    /// `min_ts_over_floor_s` (`bench min-ts`; within rounds with `--round-answers`, else one search each).
    pub min_ts_over_floor: Option<RatioStat>,
    /// Not a comparison: the process run's cross-core hop p50 over the same round's same-size ping-pong
    /// over memfd links between the same cores (its own floor), median over the hops.
    pub process_hop_over_memfd_pingpong: Option<RatioStat>,
    /// Not a comparison: that memfd ping-pong over the same-size rtrb ping-pong between the same cores,
    /// same round.
    pub memfd_over_rtrb_pingpong: Option<RatioStat>,
}

impl ProcessOverThread {
    /// The comparisons among its ratios (those that have rounds).
    pub fn comparisons_mut(&mut self) -> Vec<&mut RatioStat> {
        [
            &mut self.cross_core_hop_p50,
            &mut self.cross_core_hop_p99,
            &mut self.critical_path_p50,
            &mut self.busiest_worker_p50,
            &mut self.own_work_bound,
            &mut self.min_ts_over_floor,
        ]
        .into_iter()
        .filter_map(Option::as_mut)
        .filter(|r| !r.rounds.is_empty())
        .collect()
    }

    /// Its ratios with their names, as the text prints them.
    pub fn named(&self) -> Vec<(&'static str, &RatioStat)> {
        [
            ("hop p50", &self.cross_core_hop_p50),
            ("hop p99", &self.cross_core_hop_p99),
            ("critical path p50", &self.critical_path_p50),
            ("busiest worker p50", &self.busiest_worker_p50),
            ("own work bound", &self.own_work_bound),
            ("min Ts over floor", &self.min_ts_over_floor),
            (
                "process hop / same-size memfd ping-pong",
                &self.process_hop_over_memfd_pingpong,
            ),
            (
                "memfd ping-pong / rtrb ping-pong",
                &self.memfd_over_rtrb_pingpong,
            ),
        ]
        .into_iter()
        .filter_map(|(n, r)| r.as_ref().map(|r| (n, r)))
        .collect()
    }
}

/// Per-round ratios `f(process round) / f(thread round)` of two configurations' rounds, paired by round
/// number; `None` when no round has both.
pub fn paired_by_round<R>(
    process: &[R],
    thread: &[R],
    round: impl Fn(&R) -> usize,
    f: impl Fn(&R) -> Option<f64>,
) -> Option<RatioStat> {
    let v: Vec<f64> = process
        .iter()
        .filter_map(|p| {
            let t = thread.iter().find(|t| round(t) == round(p))?;
            Some(f(p)? / f(t)?)
        })
        .collect();
    RatioStat::of_rounds(&v)
}

/// Marks every ratio of `cmp` as a comparison: the sign test against 1, Holm over all of them at family-wise
/// level `1 - CONFIDENCE`, and the verdict (a ratio of times: below 1 the numerator is faster).
pub fn judge(cmp: &mut [&mut RatioStat]) {
    let p: Vec<f64> = cmp.iter().map(|r| sign_test_p(&r.rounds, 1.0)).collect();
    let adj = holm_adjust(&p);
    let alpha = 1.0 - CONFIDENCE;
    for ((r, p), a) in cmp.iter_mut().zip(p).zip(adj) {
        r.p_sign = Some(p);
        r.p_holm = Some(a);
        r.verdict = Some(
            if a <= alpha && r.median < 1.0 {
                "faster"
            } else if a <= alpha && r.median > 1.0 {
                "slower"
            } else {
                "no difference measurable here"
            }
            .into(),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn floor(round: usize, pp: f64) -> RoundFloor {
        RoundFloor {
            round,
            order: Vec::new(),
            pingpong_p50_ns: pp,
            lost_share: vec![0.01],
            lost_share_max: 0.01,
            compute_probe_ns: 1000.0,
            compute_probe_ns_by_core: vec![1000.0],
            throughput_probe_ns_by_core: vec![400.0],
            memory_probe_ns_by_core: vec![2000.0],
            step_probe_ns_by_core: vec![900.0],
            noise_s: 0.1,
        }
    }

    /// A round's figure, and one it did not measure in round 3.
    struct R(usize, f64);

    #[test]
    fn a_configurations_states_are_its_runs_own() {
        // the round's floors all in the fast state; two of the configuration's runs met the slow one
        let f = [
            floor(0, 35.0),
            floor(1, 36.0),
            floor(2, 34.0),
            floor(3, 37.0),
        ];
        assert_eq!(host_states(&f).states.len(), 1);
        let own = run_states(&f, [(0, 36.0), (1, 210.0), (2, 33.0), (3, 230.0)]);
        assert_eq!(own.len(), 2, "{own:?}");
        assert_eq!(own[0].rounds, [0, 2]);
        assert_eq!(own[0].pingpong_p50_ns, [33.0, 36.0]);
        assert_eq!(own[1].rounds, [1, 3]);
        assert_eq!(
            own[1].lost_share_max,
            [0.01, 0.01],
            "the round's lost share"
        );
        // a run with no ping-pong of its own (one core) is in no state
        let one_core = run_states(&f, [(0, f64::NAN), (1, 35.0)]);
        assert_eq!(one_core.len(), 1);
        assert_eq!(one_core[0].rounds, [1]);
    }

    /// The ping-pongs around a run are taken, and the run's result comes back.
    #[test]
    fn a_run_between_pingpongs_returns_its_result() {
        let (v, pp) = between_pingpongs(|| 7);
        assert_eq!(v, 7);
        if crate::runtime::host::cores::allowed_cores().len() >= 2 {
            assert!(pp.is_finite() && pp > 0.0, "{pp}");
        }
    }

    #[test]
    fn figures_split_by_host_state_are_each_states_own_medians() {
        let f = [
            floor(0, 40.0),
            floor(1, 220.0),
            floor(2, 38.0),
            floor(3, 230.0),
            floor(4, 36.0),
            floor(5, 225.0),
        ];
        let h = host_states(&f);
        // a chained path: about 800 ns in the fast state, 1400 in the slow one
        let rounds = [
            R(0, 810.0),
            R(1, 1390.0),
            R(2, 790.0),
            R(3, f64::NAN),
            R(4, 800.0),
            R(5, 1420.0),
        ];
        let figs: &[RoundFigure<R>] = &[
            ("cp", |r| (!r.1.is_nan()).then_some(r.1)),
            ("never", |_| None),
        ];
        let by = by_host_state(&h.states, &rounds, |r| r.0, figs);
        assert_eq!(by.len(), 2);
        assert_eq!((by[0].state, by[0].rounds.clone()), (0, vec![0, 2, 4]));
        assert_eq!(by[1].rounds, [1, 3, 5]);
        let fast = by[0].figures["cp"];
        assert_eq!((fast.median, fast.ci95, fast.n), (800.0, [790.0, 810.0], 3));
        // round 3 did not measure it: the slow state's median is over rounds 1 and 5
        let slow = by[1].figures["cp"];
        assert_eq!((slow.median, slow.n), (1405.0, 2));
        assert!(!by[0].figures.contains_key("never"));
        let lines = state_lines(&by, &[("cp", 1.0, "ns")]);
        assert_eq!(lines.len(), 2);
        assert!(lines[0].contains("cp 800 [790, 810] ns (3)"), "{lines:?}");
        // one state: nothing to split, no lines
        let one = host_states(&f[..1]);
        assert!(state_lines(&by_host_state(&one.states, &rounds, |r| r.0, figs), &[]).is_empty());
    }

    #[test]
    fn two_host_states_are_told_apart_and_one_is_not_split() {
        let f = [
            floor(0, 180.0),
            floor(1, 450.0),
            floor(2, 200.0),
            floor(3, 640.0),
            floor(4, 170.0),
            floor(5, 500.0),
        ];
        let h = host_states(&f);
        assert!(h.distinct);
        assert_eq!(h.states.len(), 2);
        assert_eq!(h.states[0].rounds, [0, 2, 4]);
        assert_eq!(h.states[1].rounds, [1, 3, 5]);
        assert_eq!(h.states[1].pingpong_p50_ns, [450.0, 640.0]);
        let one = host_states(&[floor(0, 180.0), floor(1, 200.0), floor(2, 230.0)]);
        assert!(!one.distinct);
        assert_eq!(one.states[0].count, 3);
    }

    /// Six rounds all above 1: p 2/64 for one comparison is significant; for two, Holm needs 0.025 at the
    /// first step, so neither is.
    #[test]
    fn verdicts_follow_holm() {
        let mut a = RatioStat::of_rounds(&[1.2, 1.3, 1.1, 1.4, 1.2, 1.5]).unwrap();
        judge(&mut [&mut a]);
        assert_eq!(a.verdict.as_deref(), Some("slower"));
        let mut b = RatioStat::of_rounds(&[0.8, 0.7, 0.9, 0.85, 0.6, 0.9]).unwrap();
        judge(&mut [&mut b]);
        assert_eq!(b.verdict.as_deref(), Some("faster"));
        let mut c = a.clone();
        let mut d = b.clone();
        judge(&mut [&mut c, &mut d]);
        assert_eq!(c.verdict.as_deref(), Some("no difference measurable here"));
        assert_eq!(d.verdict.as_deref(), Some("no difference measurable here"));
    }

    /// A round's floor has the probe on each core of its noise recording, in their order.
    #[test]
    fn a_rounds_floor_probes_every_core_it_records() {
        let cores = crate::runtime::host::cores::allowed_cores();
        let (f, _) = measure_round_floor(0, Vec::new(), &cores, 5_000_000, None, 50);
        assert_eq!(f.compute_probe_ns_by_core.len(), cores.len(), "{f:?}");
        for by in [
            &f.compute_probe_ns_by_core,
            &f.throughput_probe_ns_by_core,
            &f.memory_probe_ns_by_core,
            &f.step_probe_ns_by_core,
        ] {
            assert_eq!(by.len(), cores.len(), "{f:?}");
            assert!(by.iter().all(|&p| p > 0.0), "{f:?}");
        }
        assert_eq!(f.lost_share.len(), cores.len(), "{f:?}");
    }
}
