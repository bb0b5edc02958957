//! `deltaloop bench min-ts`: for each placement, policy and link kind, the shortest sampling time whose
//! deadline-miss ratio stays at or below a threshold, beside its baselines measured in the same run: the
//! sequential plain loop on one core, the machine's noise floor, and the core-to-core ping-pong.

use std::collections::BTreeMap;

use anyhow::Result;
use serde::Serialize;

use super::floor::{floor, ratio, Floor};
use super::machine::Machine;
use super::noise::{NoiseFloor, NoiseSummary};
use super::probe::{measure, Links, Measured, RunSetup, Target};
use super::search::{search, ProbePoint, SearchSpec};
use crate::runtime::account::causes::MissesByCause;
use crate::runtime::account::run_report::Percentiles;
use crate::runtime::Policy;
use deltaloop_channels::LinkKind;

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
    /// How many times the work bound is measured (its spread: median and range).
    pub work_repeats: usize,
}

/// The work bound measured `k` times at one sampling time: how far to trust it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct WorkSpread {
    /// Runs that measured a work bound.
    pub k: usize,
    /// Runs in which no D/A value latched at all (no work measured; left out).
    pub runs_without_work: usize,
    /// Where they ran, s.
    pub ts_s: f64,
    /// Cycles of each.
    pub cycles: u64,
    /// The work bound (critical-path p99) of each run, s.
    pub values_s: Vec<f64>,
    /// Their median, s.
    pub median_s: f64,
    /// Their smallest, s.
    pub min_s: f64,
    /// Their largest, s.
    pub max_s: f64,
}

/// One configuration's answer.
#[derive(Debug, Clone, Serialize)]
pub struct MinTsResult {
    /// Placement preset or spec (`plain-sequential`: the plain loop).
    pub placement: String,
    /// `chained` or `pipelined`.
    pub policy: Policy,
    /// Link kind (`none` for the plain loop).
    pub link: Links,
    /// The shortest sampling time found, s (null when even the longest probed period failed).
    pub min_ts_s: Option<f64>,
    /// The loop-bound shortest sampling time: the smallest Ts at which the misses the loop causes itself
    /// (`own`) stay at or below the threshold, host- and OS-caused ones counted beside it, s (null: even
    /// the longest probed period failed, i.e. the loop's own work is longer than it).
    pub loop_bound_min_ts_s: Option<f64>,
    /// The misses by cause of the full-length run at `loop_bound_min_ts_s`.
    pub loop_bound_misses_by_cause: Option<MissesByCause>,
    /// The miss ratio (all causes) of that run.
    pub loop_bound_miss_ratio: Option<f64>,
    /// The work bound measured `k` times at the reported Ts (`min_ts_s`, else `loop_bound_min_ts_s`, else the
    /// best probe's).
    pub work_bound_spread: Option<WorkSpread>,
    /// Miss ratio of the full-length run at `min_ts_s` (when none was found: of the last full-length run,
    /// or else of the probe with the lowest miss ratio; the work bound and latencies below come from that
    /// same run).
    pub miss_ratio: f64,
    /// Cycles of that run.
    pub cycles: u64,
    /// The misses of that run by cause (`host`, `os`, `own`, `unexplained`).
    pub misses_by_cause: MissesByCause,
    /// The work-bound sampling time at `min_ts_s`, s: the p99 of the larger of the critical path of one
    /// period (chained: sample-to-latch latency; pipelined: the busiest worker) and the busiest worker's
    /// busy time per period.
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

/// The ratios the report prints.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Ratios {
    /// Per placement/policy: min Ts with mpsc links over min Ts with rtrb links.
    pub mpsc_over_rtrb_min_ts: BTreeMap<String, f64>,
    /// Per placement/policy: min Ts with crossbeam links over min Ts with rtrb links.
    pub crossbeam_over_rtrb_min_ts: BTreeMap<String, f64>,
    /// Per placement/policy (chained): cross-core hop p50 with mpsc over rtrb.
    pub mpsc_over_rtrb_hop_p50: BTreeMap<String, f64>,
    /// Per placement/policy (chained): cross-core hop p50 with crossbeam over rtrb.
    pub crossbeam_over_rtrb_hop_p50: BTreeMap<String, f64>,
    /// Per configuration: min Ts over what the noise floor alone allows for its work.
    pub min_ts_over_noise: BTreeMap<String, f64>,
    /// Per chained configuration: cross-core hop p50 over the ping-pong one-way median.
    pub hop_over_pingpong: BTreeMap<String, f64>,
    /// Per chained configuration and cross-core link: the loop's hop p50 over the same-size rtrb
    /// ping-pong's one way p50 between the same cores, measured in the same run.
    pub hop_over_same_size_pingpong: BTreeMap<String, f64>,
    /// Per configuration: critical path p50 over the floor p50.
    pub critical_path_over_floor_p50: BTreeMap<String, f64>,
    /// Per configuration: min Ts over the plain sequential loop's min Ts.
    pub min_ts_over_plain: BTreeMap<String, f64>,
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
    /// The machine.
    pub machine: Machine,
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
    /// Runs of the work bound's spread.
    pub work_repeats: usize,
    /// Where the counts came from: `sim` or the replay file (controller-only).
    pub plant: String,
}

fn median(v: &mut [u64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_unstable();
    v[v.len() / 2] as f64
}

/// Measures the core-to-core ping-pong on the first two allowed cores: (median, min) one-way, ns.
pub fn pingpong(samples: usize) -> (f64, f64) {
    let cores = crate::runtime::host::cores::allowed_cores();
    let pin = (cores.len() >= 2).then(|| (cores[0], cores[1]));
    let clock = crate::runtime::time::clock::Clock::start();
    match deltaloop_channels::pingpong_one_way_ns(samples.max(1), 100, pin, move || clock.now_ns())
    {
        Ok(p) => {
            let mut v = p.one_way_ns;
            let min = v.iter().copied().min().unwrap_or(0) as f64;
            (median(&mut v), min)
        }
        Err(_) => (f64::NAN, f64::NAN),
    }
}

/// `sim`, or `replay:FILE` (controller-only).
pub fn plant_name(replay: Option<&crate::runtime::capture::counts_replay::Replay>) -> String {
    replay.map_or("sim".into(), |r| format!("replay:{}", r.path.display()))
}

fn key(r: &MinTsResult) -> String {
    format!("{} {}", r.placement, r.policy)
}

/// Runs the benchmark. `progress(line)` gets a line per probe and per phase.
///
/// # Errors
/// A configuration that cannot be built or run.
pub fn run_min_ts(opts: &MinTsOptions, mut progress: impl FnMut(&str)) -> Result<MinTsReport> {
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
    let mut results = Vec::new();
    for (i, target) in opts.targets.iter().enumerate() {
        let n = opts.targets.len();
        // One full-length or probe run of this target at `ts` for `cycles` periods.
        let run_at = |ts, cycles| measure(target, ts, cycles, &opts.setup);
        let out = search(
            &opts.search,
            |ts, cycles| run_at(ts, cycles).map(|m| (m.miss_ratio, m)),
            |p, lo, hi| {
                progress(&format!(
                    "[{}/{n}] {target}: Ts {:.3} us x {} cycles -> miss {:.2e} {}  (bracket {} .. {})",
                    i + 1,
                    p.ts_ns as f64 * 1e-3,
                    p.cycles,
                    p.miss_ratio,
                    if p.pass { "pass" } else { "fail" },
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
        let hop = m.as_ref().and_then(|m| {
            if target.policy() != Policy::Chained {
                return None;
            }
            let mut v: Vec<u64> = m
                .breakdown
                .cross_core_links
                .iter()
                // the plant takes the D/A codes at its next release by design: that hop waits a period
                .filter(|l| **l != "dac->plant")
                .filter_map(|l| m.breakdown.links.get(l).map(|p| p.p50))
                .collect();
            (!v.is_empty()).then(|| median(&mut v) as u64)
        });
        // The loop-bound search: the same search on the own-caused miss ratio, from the work bound up.
        let lb_start = m
            .as_ref()
            .map_or(opts.search.start_ns, |m| m.work.critical_path_p99_ns)
            .clamp(opts.search.min_ns.max(1), opts.search.max_ns);
        let lb = search(
            &SearchSpec {
                start_ns: lb_start,
                ..opts.search
            },
            |ts, cycles| run_at(ts, cycles).map(|m| (m.own_miss_ratio, m)),
            |p, _, _| {
                progress(&format!(
                    "[{}/{n}] {target} loop-bound: Ts {:.3} us -> own-caused miss {:.2e} {}",
                    i + 1,
                    p.ts_ns as f64 * 1e-3,
                    p.miss_ratio,
                    if p.pass { "pass" } else { "fail" },
                ))
            },
        )?;
        let lb_m = lb.found.as_ref().map(|f| f.1.clone());
        let lb_ts = lb.found.as_ref().map(|f| f.0);
        // The work bound's spread: k runs where the answer is.
        let spread_ts = out
            .found
            .as_ref()
            .map(|f| f.0)
            .or(lb_ts)
            .or_else(|| m.as_ref().map(|m| m.ts_ns));
        let spread = match spread_ts {
            Some(ts) if opts.work_repeats > 0 => {
                let cycles = opts.search.coarse_at(ts);
                let mut v = Vec::with_capacity(opts.work_repeats);
                for r in 0..opts.work_repeats {
                    progress(&format!(
                        "[{}/{n}] {target} work bound {}/{} at {:.3} us",
                        i + 1,
                        r + 1,
                        opts.work_repeats,
                        ts as f64 * 1e-3
                    ));
                    let mm = run_at(ts, cycles)?;
                    // a run in which no D/A value latched at all measured no work: left out, counted
                    if mm.work.critical_path_p99_ns > 0 {
                        v.push(mm.work.critical_path_p99_ns);
                    }
                }
                let mut sorted = v.clone();
                let med = median(&mut sorted);
                (!v.is_empty()).then(|| WorkSpread {
                    k: v.len(),
                    runs_without_work: opts.work_repeats - v.len(),
                    ts_s: ts as f64 * 1e-9,
                    cycles,
                    values_s: v.iter().map(|&x| x as f64 * 1e-9).collect(),
                    median_s: med * 1e-9,
                    min_s: sorted[0] as f64 * 1e-9,
                    max_s: sorted[sorted.len() - 1] as f64 * 1e-9,
                })
            }
            _ => None,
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
            min_ts_s: min_ts,
            loop_bound_min_ts_s: lb_ts.map(|t| t as f64 * 1e-9),
            loop_bound_misses_by_cause: lb_m.as_ref().map(|m| m.misses_by_cause),
            loop_bound_miss_ratio: lb_m.as_ref().map(|m| m.miss_ratio),
            work_bound_spread: spread,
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
    let ratios = ratios(&results, pp_med);
    let noise_curves = noise_curves(&noise, &results);
    Ok(MinTsReport {
        results,
        noise_floor: noise.summary(thr),
        pingpong_one_way_ns: pp_med,
        pingpong_one_way_min_ns: pp_min,
        clock_read_ns: clock_read,
        frame_sizes: super::floor::frame_sizes().to_vec(),
        ratios,
        machine,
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
            work_repeats: opts.work_repeats,
            plant: plant_name(opts.setup.replay.as_ref()),
        },
        noise_curves,
        noise,
    })
}

fn ratios(results: &[MinTsResult], pp: f64) -> Ratios {
    let mut r = Ratios::default();
    let find = |k: &str, link: LinkKind| {
        results
            .iter()
            .find(|x| key(x) == k && x.link == Links::Kind(link))
    };
    let plain = results
        .iter()
        .find(|x| x.link == Links::None)
        .and_then(|x| x.min_ts_s);
    for x in results {
        let k = key(x);
        let label = format!("{k} {}", x.link);
        if let Some(v) = x.vs_noise {
            r.min_ts_over_noise.insert(label.clone(), v);
        }
        if let (Some(a), Some(p)) = (x.min_ts_s, plain) {
            r.min_ts_over_plain.insert(label.clone(), a / p);
        }
        if let Some(f) = &x.floor {
            if let Some(v) = x.critical_path_over_floor_p50.filter(|v| v.is_finite()) {
                r.critical_path_over_floor_p50.insert(label.clone(), v);
            }
            for h in f.hops.iter().filter(|h| h.hop_over_pingpong.is_finite()) {
                r.hop_over_same_size_pingpong
                    .insert(format!("{label} {}", h.link), h.hop_over_pingpong);
            }
        }
        if let Some(h) = x.cross_core_hop_p50_ns {
            if pp.is_finite() && pp > 0.0 {
                r.hop_over_pingpong.insert(label, h as f64 / pp);
            }
        }
        if x.link != Links::Kind(LinkKind::Rtrb) {
            continue;
        }
        for (other, ts_map, hop_map) in [
            (
                LinkKind::Mpsc,
                &mut r.mpsc_over_rtrb_min_ts,
                &mut r.mpsc_over_rtrb_hop_p50,
            ),
            (
                LinkKind::Crossbeam,
                &mut r.crossbeam_over_rtrb_min_ts,
                &mut r.crossbeam_over_rtrb_hop_p50,
            ),
        ] {
            if let Some(o) = find(&k, other) {
                if let (Some(a), Some(b)) = (o.min_ts_s, x.min_ts_s) {
                    ts_map.insert(k.clone(), a / b);
                }
                if let (Some(a), Some(b)) = (o.cross_core_hop_p50_ns, x.cross_core_hop_p50_ns) {
                    if b > 0 {
                        hop_map.insert(k.clone(), a as f64 / b as f64);
                    }
                }
            }
        }
    }
    r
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
            (r.work_p50_s * 1e9).round() as u64,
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
    /// The readable report.
    pub fn table(&self) -> String {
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
        let _ = writeln!(
            s,
            "{:<18} {:<9} {:<9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>9} {:>10} {:>9} {:>7}",
            "placement",
            "policy",
            "link",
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
                "{:<18} {:<9} {:<9} {:>9} {:>9.2e} {:>9.3} {:>9} {:>8} {:>8} {:>9} {:>10} {:>9} {:>7}",
                r.placement,
                r.policy,
                r.link,
                r.min_ts_s.map_or("none".into(), |t| format!("{:.3}", t * 1e6)),
                r.miss_ratio,
                r.work_bound_ts_s * 1e6,
                r.e2e_latency_ns.p50,
                r.e2e_latency_ns.p99,
                r.e2e_latency_ns.p999,
                r.e2e_latency_ns.max,
                r.noise_min_ts_s.map_or("none".into(), |t| format!("{:.3}", t * 1e6)),
                r.vs_noise.map_or("-".into(), |v| format!("{v:.2}x")),
                r.cross_core_hop_p50_ns.map_or("-".into(), |v| v.to_string()),
            );
        }
        let _ = writeln!(
            s,
            "(times in us except e2e and hop in ns; work p99 = work-bound Ts)"
        );
        for r in &self.results {
            let _ = writeln!(
                s,
                "{} {} {}: loop-bound min Ts {} (own-caused misses <= {:.0e}{}); work bound {}",
                r.placement,
                r.policy,
                r.link,
                r.loop_bound_min_ts_s
                    .map_or("none".into(), |t| format!("{:.3} us", t * 1e6)),
                self.settings.miss_ratio,
                match (r.loop_bound_miss_ratio, r.loop_bound_misses_by_cause) {
                    (Some(x), Some(c)) => format!("; all causes {x:.2e}: {}", c.line()),
                    _ => String::new(),
                },
                r.work_bound_spread.as_ref().map_or("-".into(), |w| format!(
                    "median {:.3} us, range {:.3} .. {:.3} us over {} runs of {} cycles at {:.3} us",
                    w.median_s * 1e6,
                    w.min_s * 1e6,
                    w.max_s * 1e6,
                    w.k,
                    w.cycles,
                    w.ts_s * 1e6
                ))
            );
            if let Some(f) = &r.floor {
                let _ = writeln!(
                    s,
                    "{} {} {}: critical path p50 {} ns, p99 {} ns; busiest worker p50 {} ns\n  {}",
                    r.placement,
                    r.policy,
                    r.link,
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
                    "{} {} {}: misses by cause at {:.3} us: {}",
                    r.placement,
                    r.policy,
                    r.link,
                    m.ts_ns as f64 * 1e-3,
                    m.misses_by_cause.line()
                );
            }
        }
        for r in self.results.iter().filter(|r| r.min_ts_s.is_none()) {
            if let Some(best) = r
                .probes
                .iter()
                .min_by(|a, b| a.miss_ratio.total_cmp(&b.miss_ratio))
            {
                let _ = writeln!(
                    s,
                    "{} {} {}: none found; lowest miss ratio of its {} probes {:.2e} at {:.3} us ({} cycles)",
                    r.placement,
                    r.policy,
                    r.link,
                    r.probes.len(),
                    best.miss_ratio,
                    best.ts_ns as f64 * 1e-3,
                    best.cycles
                );
            }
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
        let ratio_block = |s: &mut String, name: &str, m: &BTreeMap<String, f64>| {
            for (k, v) in m {
                let _ = writeln!(s, "  {name} [{k}]: {v:.2}");
            }
        };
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
