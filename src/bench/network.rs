//! `deltaloop bench network` (issue 26 section 2): the boards on two "hosts" of one machine, two network
//! namespaces joined by a veth (`network::netns`), and the paper's delay law checked against them.
//!
//! The I/O worker (plant, encoder, D/A: placement `io-control`) runs in namespace `a`, the control
//! worker in `b`; their two links (encoder -> control, control -> D/A) are UDP datagrams across the veth
//! (`--process-link udp`), with a seeded delay stage on each link's receiving side (this kernel has no
//! netem): `delay_us` one way, per direction, `jitter_us`, `loss`. The namespaces only split the
//! network: the two workers still share the kernel, so the run's control mapping, taps and mirrors stay
//! memfds, inherited as in every process run (across real hosts that is a TCP control channel instead).
//!
//! Per delay setting, `runs` real-time runs of the paper's section V move (P-P-PI, every feedforward
//! term, joint 1 moving 5000 counts in 0.075 s) at the scenario's XR, then:
//! - measured: the one-way delay (both namespaces read one clock, so a frame's hop, its receive instant
//!   less its send instant, is exact here), the mean sample-to-latch delay in periods;
//! - estimated: the clock offset between the two ends and the one-way delay from the loop's own round
//!   trip (the median hops of the two directions as NTP's four instants, `channels::offset`): what two
//!   real hosts would have to use, checked against the measured figure (the true offset is 0);
//! - the study (issue 8): the lockstep run of the same case at the measured delay `D` (fractional
//!   periods): its tracking error, its stability at the scenario's XR, and its XR limit for `D`
//!   (`study::xr_max`); the network runs again at 0.8x and 1.25x that limit, judged by the same criterion
//!   (`study::instability`) from their traces.
//!
//! Medians over the runs with order-statistic intervals (`bench::stats::Stat`). Root only: elsewhere
//! [`NetworkError::Netns`] before anything is touched. The namespaces are removed at the end, after an
//! error and after an interrupt (the guard's drop).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use deltaloop_channels::netdelay::NetDelay;
use deltaloop_channels::offset::{estimate_offset, RoundTrip};
use deltaloop_channels::ProcessLinkKind;
use deltaloop_sim::delta::Configuration;
use serde::Serialize;

use super::stats::Stat;
use crate::network::netns::{End, NetnsError, NetnsPair};
use crate::runtime::account::run_report::RunReport;
use crate::runtime::placement::{NodeId, Placement};
use crate::runtime::process::{run_processes_net, NetHost, NetPlan, ProcessError};
use crate::runtime::time::wait::WaitMode;
use crate::runtime::{Isolation, Mode, Policy};
use crate::study::instability::Criterion;
use crate::study::lockstep::{LoopRun, Misses};
use crate::study::xr_max::{search_point, Point, Search};
use crate::study::{run_case, scenario_for, Case};

/// The delays measured by default, us one way per direction.
pub const DEFAULT_DELAYS_US: [f64; 3] = [0.0, 50.0, 200.0];
/// Runs per setting by default (the issue: at least 5).
pub const DEFAULT_RUNS: usize = 5;
/// The most runs per setting.
pub const MAX_RUNS: usize = 100;
/// The sampling period by default, s: long enough for a 200 us delay each way and a control step
/// inside one period (the chained policy latches within the period).
pub const DEFAULT_TS_S: f64 = 1e-3;
/// The longest one-way delay, us (the delay stage's own bound is 10 s; the watchdogs bound it first).
pub const MAX_DELAY_US: f64 = 1e6;
/// The largest loss fraction: more and the law has nothing left to check.
pub const MAX_LOSS: f64 = 0.5;
/// The hybrid wait's margin of the network runs by default, us (the measured one, milliseconds on a
/// loaded VM, would make every wait a spin, which keeps the network's softirqs off the cores).
pub const DEFAULT_WAIT_MARGIN_US: f64 = 200.0;
/// Frames each delay stage holds at most.
pub const DELAY_CAPACITY: usize = 4096;
/// The factors of the study's XR limit the network runs are judged at.
pub const XR_FACTORS: [f64; 2] = [0.8, 1.25];
/// The agreement the law asks of the tracking errors (network against study), fraction.
pub const ERROR_AGREEMENT: f64 = 0.10;

/// What `bench network` runs.
#[derive(Debug, Clone)]
pub struct NetworkOptions {
    /// One-way delays per direction, us.
    pub delays_us: Vec<f64>,
    /// Jitter, us (at most the smallest delay).
    pub jitter_us: f64,
    /// Loss fraction per link.
    pub loss: f64,
    /// Runs per setting.
    pub runs: usize,
    /// Sampling period, s.
    pub ts_s: f64,
    /// Periods per run (0: the study case's 0.3 s).
    pub cycles: u64,
    /// The scenario's XR (P-P-PI).
    pub xr: f64,
    /// The delay stages' seed.
    pub seed: u64,
    /// The hybrid wait's margin, us.
    pub wait_margin_us: f64,
    /// The deltaloop executable the workers are started from (`ip netns exec` cannot take
    /// `/proc/self/exe`).
    pub exe: PathBuf,
}

/// Why `bench network` could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    /// A flag out of its bound, named with the value and the bound.
    #[error("{0}")]
    Bad(String),
    /// The namespaces could not be made (not root, no `ip`: nothing touched).
    #[error(transparent)]
    Netns(#[from] NetnsError),
    /// A run failed.
    #[error("the network run (delay {delay_us} us, XR {xr}): {source}")]
    Run {
        /// Its delay.
        delay_us: f64,
        /// Its XR.
        xr: f64,
        /// Why.
        #[source]
        source: Box<ProcessError>,
    },
    /// The scenario or a study case does not build.
    #[error("{0}")]
    Build(String),
    /// Interrupted (Ctrl-C): the namespaces were removed.
    #[error("interrupted: the namespaces were removed, nothing was written")]
    Interrupted,
}

/// One network run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct RunFigures {
    /// XR it ran at.
    pub xr: f64,
    /// Joint 1's tracking error, the control board's largest |reference - measured|, counts.
    pub error_counts: f64,
    /// Mean sample-to-latch delay, periods (measured).
    pub delay_periods: f64,
    /// Mean one-way hop of the two UDP links, us (measured: one clock).
    pub measured_one_way_us: f64,
    /// Mean hop encoder -> control (a to b), us.
    pub hop_a_to_b_us: f64,
    /// Mean hop control -> D/A (b to a), us.
    pub hop_b_to_a_us: f64,
    /// The one-way delay as two hosts would estimate it: half the round trip of the median hops, us.
    pub estimated_one_way_us: f64,
    /// The clock offset estimate (b minus a) from the same round trip, ns (the true offset is 0).
    pub estimated_offset_ns: i64,
    /// Its uncertainty (half the round trip), ns.
    pub estimated_offset_uncertainty_ns: u64,
    /// Deadline misses over deadlines checked.
    pub miss_ratio: f64,
    /// Frames the two UDP links lost (the network, the delay stage, the kernel), from the sequence
    /// numbers.
    pub udp_lost: u64,
    /// Stable by the study's criterion (judged from the run's trace).
    pub stable: bool,
    /// Why (`decays`, `grows`, `plant-fault`, ...).
    pub reason: crate::study::instability::Reason,
    /// The plant's fault, if it faulted.
    pub plant_fault: Option<String>,
}

/// One delay setting.
#[derive(Debug, Clone, Serialize)]
pub struct Setting {
    /// The delay stage's one-way delay per direction, us.
    pub delay_us: f64,
    /// Median measured one-way delay, us.
    pub measured_one_way_us: f64,
    /// Its interval.
    pub measured_one_way_us_ci95: [f64; 2],
    /// Median estimated one-way delay (round trip / 2), us: an estimate.
    pub estimated_one_way_us: f64,
    /// Median estimated clock offset, ns: an estimate (the true offset is 0 here).
    pub estimated_offset_ns: f64,
    /// Median mean sample-to-latch delay, periods (the `D` the study runs at).
    pub delay_periods: f64,
    /// Its interval.
    pub delay_periods_ci95: [f64; 2],
    /// Median tracking error of the network runs at the scenario's XR, counts.
    pub error_network_counts: f64,
    /// Its interval.
    pub error_network_counts_ci95: [f64; 2],
    /// The lockstep study run's tracking error at `D`, counts.
    pub error_study_counts: f64,
    /// `error_network_counts / error_study_counts`.
    pub error_ratio: f64,
    /// Whether that ratio is within 1 +- [`ERROR_AGREEMENT`].
    pub error_within_10_percent: bool,
    /// The study's XR limit for `D` (null: unstable already at the search's start).
    pub xr_limit_study: Option<f64>,
    /// The network runs' verdict (majority) at 0.8x the limit (null: no limit).
    pub stable_network_at_0_8: Option<bool>,
    /// The network runs' verdict (majority) at 1.25x the limit (null: no limit).
    pub stable_network_at_1_25: Option<bool>,
    /// The network runs' verdict (majority) at the scenario's XR.
    pub stable_network: bool,
    /// The study's verdict at the scenario's XR and `D`.
    pub stable_study: bool,
    /// Whether the verdicts agree with the law: stable at 0.8x, unstable at 1.25x, and the same at the
    /// scenario's XR.
    pub verdicts_agree: bool,
    /// Every run.
    pub runs: Vec<RunFigures>,
}

/// What `bench network` found.
#[derive(Debug, Clone, Serialize)]
pub struct NetworkReport {
    /// Sampling period, s.
    pub ts_s: f64,
    /// Periods per run.
    pub cycles: u64,
    /// The scenario's XR.
    pub xr: f64,
    /// Runs per setting.
    pub runs: usize,
    /// Jitter, us.
    pub jitter_us: f64,
    /// Loss fraction.
    pub loss: f64,
    /// Seed.
    pub seed: u64,
    /// The namespaces a dead run left and this one removed first.
    pub removed_stale_namespaces: Vec<String>,
    /// The zero-delay setting's error ratio (network / study), when one was measured: the agreement real
    /// time has with lockstep before any network delay.
    pub zero_delay_error_ratio: Option<f64>,
    /// The medians' intervals: what they cover (order statistics of the runs).
    pub interval_note: String,
    /// The median deadline-miss ratio of every network run.
    pub median_miss_ratio: f64,
    /// Set when that is above [`BUSY_MISS_RATIO`]: the runs did not keep their deadlines, so the
    /// comparison with the lockstep study is not a test of the law on this machine now.
    pub busy_note: Option<String>,
    /// Per delay setting.
    pub settings: Vec<Setting>,
}

/// Checks the options against their bounds and the watchdogs, before anything runs.
///
/// # Errors
/// [`NetworkError::Bad`] naming the value and its bound.
pub fn check(o: &NetworkOptions) -> Result<(), NetworkError> {
    let bad = |m: String| Err(NetworkError::Bad(m));
    if o.delays_us.is_empty() {
        return bad("--delay-us: no delay given".into());
    }
    for &d in &o.delays_us {
        if !d.is_finite() || !(0.0..=MAX_DELAY_US).contains(&d) {
            return bad(format!(
                "--delay-us {d}: out of range: each delay must be in [0, {MAX_DELAY_US}] us"
            ));
        }
    }
    let min_delay = o.delays_us.iter().copied().fold(f64::INFINITY, f64::min);
    if !o.jitter_us.is_finite() || o.jitter_us < 0.0 || o.jitter_us > min_delay {
        return bad(format!(
            "--jitter-us {}: out of range: the jitter must be in [0, {min_delay}] us (the smallest \
             --delay-us: a jittered delay is never negative)",
            o.jitter_us
        ));
    }
    if !o.loss.is_finite() || !(0.0..=MAX_LOSS).contains(&o.loss) {
        return bad(format!(
            "--loss {}: out of range: the loss must be a fraction in [0, {MAX_LOSS}]",
            o.loss
        ));
    }
    if o.runs == 0 || o.runs > MAX_RUNS {
        return bad(format!(
            "--runs {}: out of range: it must be in [1, {MAX_RUNS}]",
            o.runs
        ));
    }
    if !o.ts_s.is_finite() || !(50e-6..=10e-3).contains(&o.ts_s) {
        return bad(format!(
            "--ts {}: out of range: it must be in [50e-6, 10e-3] s",
            o.ts_s
        ));
    }
    if !o.xr.is_finite() || o.xr <= 0.0 {
        return bad(format!("--xr {}: out of range: it must be above 0", o.xr));
    }
    let case = Case::section_v(o.xr, o.ts_s, Configuration::WholeRobot);
    let min_cycles = ((case.move_end_s() + 0.02) / o.ts_s).ceil() as u64;
    if o.cycles != 0 && o.cycles < min_cycles {
        return bad(format!(
            "--cycles {}: too few: a run must outlast the move by 20 ms, at least {min_cycles} periods \
             of {} s",
            o.cycles, o.ts_s
        ));
    }
    // the round trip a sample takes must fit the watchdogs: else the D/A board or the drive zeroes
    // every command before it lands
    let s = network_scenario(o, o.xr);
    let ts_ns = deltaloop_number::seconds_to_ns(o.ts_s);
    let dac_ns = s
        .timing
        .watchdog_periods()
        .map(|p| u64::from(p) * ts_ns)
        .map_err(|e| NetworkError::Build(e.to_string()))?;
    let drive_ns = s
        .timing
        .drive_watchdog_ns()
        .map_err(|e| NetworkError::Build(e.to_string()))?;
    let max_delay = o.delays_us.iter().copied().fold(0.0, f64::max);
    let round_trip_ns = (2.0 * (max_delay + o.jitter_us) * 1e3) as u64;
    for (what, w) in [("D/A watchdog", Some(dac_ns)), ("drive watchdog", drive_ns)] {
        if let Some(w) = w.filter(|&w| w > 0) {
            if round_trip_ns >= w {
                return bad(format!(
                    "--delay-us {max_delay} with --jitter-us {}: a round trip of up to {:.1} us does not \
                     fit the {what}'s {:.1} us: every command would land after it",
                    o.jitter_us,
                    round_trip_ns as f64 / 1e3,
                    w as f64 / 1e3
                ));
            }
        }
    }
    Ok(())
}

/// The network runs' scenario at `xr`: the study's section V case, in real time on the two workers.
fn network_scenario(o: &NetworkOptions, xr: f64) -> crate::scenario::Scenario {
    let mut case = Case::section_v(xr, o.ts_s, Configuration::WholeRobot);
    case.delay_periods = 0.0;
    if o.cycles != 0 {
        case.duration_s = o.cycles as f64 * o.ts_s;
    }
    let mut s = scenario_for(&case);
    s.timing.mode = Mode::Realtime;
    s.timing.policy = Policy::Chained;
    s.timing.placement = Placement::io_control();
    s.timing.isolation = Isolation::Process;
    s.timing.process_link = ProcessLinkKind::Udp;
    s.timing.wait = WaitMode::Hybrid;
    s.timing.wait_margin_us = Some(o.wait_margin_us);
    s
}

/// The study case of the network runs at `xr` and delay `d` periods.
fn study_case(o: &NetworkOptions, xr: f64, d: f64) -> Case {
    let mut case = Case::section_v(xr, o.ts_s, Configuration::WholeRobot);
    case.delay_periods = d;
    if o.cycles != 0 {
        case.duration_s = o.cycles as f64 * o.ts_s;
    }
    case
}

fn hist_mean_ns(r: &RunReport, name: &str) -> f64 {
    r.histograms
        .iter()
        .find(|(n, _)| n == name)
        .map_or(
            f64::NAN,
            |(_, h)| if h.is_empty() { f64::NAN } else { h.mean() },
        )
}

fn hist_p50_ns(r: &RunReport, name: &str) -> u64 {
    r.histograms
        .iter()
        .find(|(n, _)| n == name)
        .map_or(0, |(_, h)| h.value_at_quantile(0.5))
}

/// The network run's trace as a study's [`LoopRun`], for the study's criterion. The D/A clips are not
/// per row in a report: they are counted from the trace's commands (a joint-sample whose code, rounded
/// at the converter's step `lsb_v`, falls outside its range `codes`), as the D/A board counts them.
fn loop_run_of(r: &RunReport, ts_s: f64, lsb_v: f64, codes: (i32, i32)) -> LoopRun {
    let rows = r.trace.as_ref().map_or(&[][..], |t| &t.rows[..]);
    let clipped = |u: f64| {
        let c = (u / lsb_v).round();
        u.is_finite() && (c < f64::from(codes.0) || c > f64::from(codes.1))
    };
    let saturated_cum = rows
        .iter()
        .scan(0u64, |n, w| {
            *n += w.u_v.iter().filter(|&&u| clipped(u)).count() as u64;
            Some(*n)
        })
        .collect();
    LoopRun {
        ts_s,
        t_s: rows.iter().map(|w| w.period as f64 * ts_s).collect(),
        q_ref: rows.iter().map(|w| w.q_ref).collect(),
        q_meas: rows.iter().map(|w| w.q_meas).collect(),
        u_v: rows.iter().map(|w| w.u_v).collect(),
        saturated_cum,
        // (a lost control board's errors are not numbers)
        max_abs_error_counts: r
            .tracking()
            .map_or([f64::NAN; 3], |t| t.max_abs_error_counts),
        plant_fault: r.plant_fault.clone(),
        non_finite: r.dac_stats.non_finite,
    }
}

/// One network run at `xr` with the delay `delay_us`.
fn network_run(
    o: &NetworkOptions,
    pair: &NetnsPair,
    delay_us: f64,
    xr: f64,
    seed: u64,
    interrupt: &AtomicBool,
) -> Result<RunFigures, NetworkError> {
    let s = network_scenario(o, xr);
    let built = s
        .build(true, None)
        .map_err(|e| NetworkError::Build(e.to_string()))?;
    let dac = deltaloop_sim::dac::Dac::new(built.nodes.plant.params().dac)
        .map_err(|e| NetworkError::Build(e.to_string()))?;
    let placement = &built.spec.placement;
    let io = placement.worker_of(NodeId::Plant);
    let hosts = (0..placement.workers.len())
        .map(|w| {
            let end = if Some(w) == io { End::A } else { End::B };
            Some(NetHost {
                netns: pair.name(end).to_string(),
                addr: pair.addr(end),
            })
        })
        .collect();
    let plan = NetPlan {
        hosts,
        delay: Some(NetDelay {
            delay_ns: (delay_us * 1e3).round() as u64,
            jitter_ns: (o.jitter_us * 1e3).round() as u64,
            loss: o.loss,
            seed,
            capacity: DELAY_CAPACITY,
        }),
    };
    let (r, _) = run_processes_net(
        &o.exe,
        &s,
        &built.spec,
        |_| {},
        interrupt,
        crate::runtime::process::taps::ProcessTaps::none(),
        None,
        &plan,
    )
    .map_err(|e| NetworkError::Run {
        delay_us,
        xr,
        source: Box::new(e),
    })?;
    if interrupt.load(Ordering::Relaxed) {
        return Err(NetworkError::Interrupted);
    }
    let ts_ns = o.ts_s * 1e9;
    let a = hist_mean_ns(&r, "link_encoder_control");
    let b = hist_mean_ns(&r, "link_control_dac");
    let trip = RoundTrip {
        t0_ns: 0,
        t1_ns: hist_p50_ns(&r, "link_encoder_control"),
        t2_ns: hist_p50_ns(&r, "link_encoder_control"),
        t3_ns: hist_p50_ns(&r, "link_encoder_control") + hist_p50_ns(&r, "link_control_dac"),
    };
    let est = estimate_offset(&[trip]).ok();
    let case = study_case(o, xr, 0.0);
    let verdict = Criterion::default().judge(
        &loop_run_of(&r, o.ts_s, dac.lsb_v(), dac.code_range()),
        case.move_end_s(),
    );
    let udp_lost = r
        .link_counters
        .values()
        .filter_map(|c| c.udp.map(|u| u.lost(c.sent)))
        .sum();
    Ok(RunFigures {
        xr,
        error_counts: r.tracking().map_or(f64::NAN, |t| t.max_abs_error_counts[0]),
        delay_periods: hist_mean_ns(&r, "e2e") / ts_ns,
        measured_one_way_us: (a + b) / 2.0 / 1e3,
        hop_a_to_b_us: a / 1e3,
        hop_b_to_a_us: b / 1e3,
        estimated_one_way_us: est.map_or(f64::NAN, |e| e.delay_ns as f64 / 2.0 / 1e3),
        estimated_offset_ns: est.map_or(0, |e| e.offset_ns),
        estimated_offset_uncertainty_ns: est.map_or(0, |e| e.uncertainty_ns),
        miss_ratio: r.miss_ratio,
        udp_lost,
        stable: verdict.stable,
        reason: verdict.reason,
        plant_fault: r.plant_fault.clone(),
    })
}

fn stat(v: impl Iterator<Item = f64>) -> (f64, [f64; 2]) {
    let v: Vec<f64> = v.collect();
    Stat::of(&v).map_or((f64::NAN, [f64::NAN; 2]), |s| (s.median, s.ci95))
}

/// The majority verdict of `runs` (a tie is unstable: the law's side of caution). A run in which no D/A
/// value reached the plant (no sample-to-latch delay measured) judged nothing and is left out; none
/// left: unstable.
fn majority(runs: &[RunFigures]) -> bool {
    let judged: Vec<&RunFigures> = runs
        .iter()
        .filter(|r| r.delay_periods.is_finite())
        .collect();
    2 * judged.iter().filter(|r| r.stable).count() > judged.len()
}

/// The miss ratio above which the runs did not keep their deadlines: a comparison with lockstep then
/// tests the machine, not the law.
pub const BUSY_MISS_RATIO: f64 = 0.1;

/// Runs the bench: makes the namespaces, runs every setting, removes them (also on an error or an
/// interrupt). `progress` is told what runs next.
///
/// # Errors
/// [`NetworkError`]: a bad option (before anything), the namespaces (not root, no `ip`: nothing
/// touched), a run, an interrupt.
pub fn run(
    o: &NetworkOptions,
    interrupt: &AtomicBool,
    mut progress: impl FnMut(&str),
) -> Result<NetworkReport, NetworkError> {
    check(o)?;
    let pair = NetnsPair::create()?;
    let mut settings = Vec::with_capacity(o.delays_us.len());
    let mut seed = o.seed;
    let mut next_seed = || {
        seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        seed
    };
    for &delay_us in &o.delays_us {
        let mut at_xr = Vec::with_capacity(o.runs);
        for i in 0..o.runs {
            progress(&format!(
                "delay {delay_us} us: run {} of {} at XR {}",
                i + 1,
                o.runs,
                o.xr
            ));
            at_xr.push(network_run(
                o,
                &pair,
                delay_us,
                o.xr,
                next_seed(),
                interrupt,
            )?);
        }
        let (measured, measured_ci) = stat(at_xr.iter().map(|r| r.measured_one_way_us));
        let (d, d_ci) = stat(at_xr.iter().map(|r| r.delay_periods));
        let (err, err_ci) = stat(at_xr.iter().map(|r| r.error_counts));
        let d_study = if d.is_finite() { d.max(0.0) } else { 0.0 };
        progress(&format!(
            "delay {delay_us} us: the study at D = {d_study:.3} periods"
        ));
        let case = study_case(o, o.xr, d_study);
        let study =
            run_case(&case, &Misses::default()).map_err(|e| NetworkError::Build(e.to_string()))?;
        let stable_study = Criterion::default().judge(&study, case.move_end_s()).stable;
        let search = Search {
            run_s: case.duration_s,
            ..Search::default()
        };
        let point = Point {
            ts_s: o.ts_s,
            policy: "custom",
            delay_periods: d_study,
            arm: Configuration::WholeRobot,
        };
        let found = search_point(&point, &search, &|| {})
            .map_err(|e| NetworkError::Build(e.to_string()))?;
        let mut verdicts = [None, None];
        let mut more = Vec::new();
        if let Some(limit) = found.xr_max {
            for (k, f) in XR_FACTORS.iter().enumerate() {
                let xr = limit * f;
                let mut these = Vec::with_capacity(o.runs);
                for i in 0..o.runs {
                    progress(&format!(
                        "delay {delay_us} us: run {} of {} at {f}x the limit (XR {xr:.2})",
                        i + 1,
                        o.runs
                    ));
                    these.push(network_run(o, &pair, delay_us, xr, next_seed(), interrupt)?);
                }
                verdicts[k] = Some(majority(&these));
                more.extend(these);
            }
        }
        let error_study = study.max_abs_error_counts[0];
        let ratio = err / error_study;
        let stable_network = majority(&at_xr);
        let verdicts_agree = verdicts[0] != Some(false)
            && verdicts[1] != Some(true)
            && stable_network == stable_study;
        settings.push(Setting {
            delay_us,
            measured_one_way_us: measured,
            measured_one_way_us_ci95: measured_ci,
            estimated_one_way_us: stat(at_xr.iter().map(|r| r.estimated_one_way_us)).0,
            estimated_offset_ns: stat(at_xr.iter().map(|r| r.estimated_offset_ns as f64)).0,
            delay_periods: d,
            delay_periods_ci95: d_ci,
            error_network_counts: err,
            error_network_counts_ci95: err_ci,
            error_study_counts: error_study,
            error_ratio: ratio,
            error_within_10_percent: (ratio - 1.0).abs() <= ERROR_AGREEMENT,
            xr_limit_study: found.xr_max,
            stable_network_at_0_8: verdicts[0],
            stable_network_at_1_25: verdicts[1],
            stable_network,
            stable_study,
            verdicts_agree,
            runs: at_xr.into_iter().chain(more).collect(),
        });
    }
    let removed = pair.removed_stale().to_vec();
    drop(pair);
    let zero = settings
        .iter()
        .find(|s| s.delay_us == 0.0)
        .map(|s| s.error_ratio);
    let coverage = super::stats::median_interval_rank(o.runs, 0.95).map_or(0.0, |(_, c)| c);
    let misses: Vec<f64> = settings
        .iter()
        .flat_map(|s| s.runs.iter().map(|r| r.miss_ratio))
        .collect();
    let median_miss_ratio = super::stats::median(&misses).unwrap_or(f64::NAN);
    let busy_note = (median_miss_ratio > BUSY_MISS_RATIO).then(|| {
        format!(
            "the network runs missed {:.1} % of their deadlines (median): the machine did not give \
             them their cores, so the comparison with the lockstep study is not a test of the law here",
            median_miss_ratio * 100.0
        )
    });
    Ok(NetworkReport {
        ts_s: o.ts_s,
        cycles: if o.cycles == 0 {
            study_case(o, o.xr, 0.0).cycles()
        } else {
            o.cycles
        },
        xr: o.xr,
        runs: o.runs,
        jitter_us: o.jitter_us,
        loss: o.loss,
        seed: o.seed,
        removed_stale_namespaces: removed,
        zero_delay_error_ratio: zero,
        interval_note: format!(
            "*_ci95: the order-statistic interval of the median over the {} runs at the scenario's XR \
             (coverage {:.1} %)",
            o.runs,
            coverage * 100.0
        ),
        median_miss_ratio,
        busy_note,
        settings,
    })
}

/// The table `bench network` prints.
pub fn table(r: &NetworkReport) -> String {
    let mut out = format!(
        "bench network: Ts = {} us, {} periods, XR {}, {} runs per setting, jitter {} us, loss {}\n\
         delay_us  one-way us (measured)  est. us  D (periods)  error net  error study  ratio  XR limit  @0.8  @1.25  net  study\n",
        r.ts_s * 1e6,
        r.cycles,
        r.xr,
        r.runs,
        r.jitter_us,
        r.loss
    );
    let b = |v: Option<bool>| v.map_or("-", |s| if s { "stable" } else { "unstable" });
    for s in &r.settings {
        out.push_str(&format!(
            "{:>8.1}  {:>8.2} [{:.2}, {:.2}]  {:>7.2}  {:>6.3} [{:.3}, {:.3}]  {:>9.1}  {:>11.1}  {:>5.3}  {:>8}  {}  {}  {}  {}\n",
            s.delay_us,
            s.measured_one_way_us,
            s.measured_one_way_us_ci95[0],
            s.measured_one_way_us_ci95[1],
            s.estimated_one_way_us,
            s.delay_periods,
            s.delay_periods_ci95[0],
            s.delay_periods_ci95[1],
            s.error_network_counts,
            s.error_study_counts,
            s.error_ratio,
            s.xr_limit_study.map_or("-".into(), |x| format!("{x:.2}")),
            b(s.stable_network_at_0_8),
            b(s.stable_network_at_1_25),
            b(Some(s.stable_network)),
            b(Some(s.stable_study)),
        ));
    }
    if let Some(z) = r.zero_delay_error_ratio {
        out.push_str(&format!(
            "zero-delay agreement (network / study error): {z:.3}\n"
        ));
    }
    if let Some(n) = &r.busy_note {
        out.push_str(&format!("note: {n}\n"));
    }
    out.push_str("(one-way delays measured on the namespaces' shared clock; \"est.\" is the estimate two hosts would make from the round trip)\n");
    out
}

/// The CSV: one row per delay setting.
pub fn csv(r: &NetworkReport) -> String {
    let mut out = String::from(
        "delay_us,measured_one_way_us,estimated_one_way_us,delay_periods,error_network_counts,error_network_low,error_network_high,error_study_counts,xr_limit_study,stable_network_at_0_8,stable_network_at_1_25,stable_network,stable_study\n",
    );
    let o = |v: Option<bool>| v.map_or(String::new(), |b| b.to_string());
    for s in &r.settings {
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            s.delay_us,
            s.measured_one_way_us,
            s.estimated_one_way_us,
            s.delay_periods,
            s.error_network_counts,
            s.error_network_counts_ci95[0],
            s.error_network_counts_ci95[1],
            s.error_study_counts,
            s.xr_limit_study.map_or(String::new(), |x| x.to_string()),
            o(s.stable_network_at_0_8),
            o(s.stable_network_at_1_25),
            s.stable_network,
            s.stable_study
        ));
    }
    out
}

/// The two SVGs: `(error against delay, XR limit against delay)`.
///
/// # Errors
/// Nothing to plot, or a plotters failure.
pub fn svgs(r: &NetworkReport) -> Result<(String, String), crate::plot::error::PlotError> {
    use crate::plot::study::lines_svg;
    let pts = |f: &dyn Fn(&Setting) -> Option<f64>| {
        r.settings
            .iter()
            .map(|s| (s.delay_us, f(s)))
            .collect::<Vec<_>>()
    };
    let error = lines_svg(
        "Tracking error against the network's one-way delay",
        "one-way delay per direction (us)",
        "joint 1 tracking error (counts)",
        &[
            (
                "network (median of the runs)".into(),
                pts(&|s| Some(s.error_network_counts).filter(|v| v.is_finite())),
            ),
            (
                "lockstep study at the measured D".into(),
                pts(&|s| Some(s.error_study_counts)),
            ),
        ],
    )?;
    let mark = |k: usize, want: bool| {
        move |s: &Setting| {
            let v = [s.stable_network_at_0_8, s.stable_network_at_1_25][k];
            let f = XR_FACTORS[k];
            (v == Some(want))
                .then_some(s.xr_limit_study.map(|x| x * f))
                .flatten()
        }
    };
    let xr = lines_svg(
        "Study XR limit against the delay, network verdicts marked",
        "one-way delay per direction (us)",
        "XR",
        &[
            ("study XR limit".into(), pts(&|s| s.xr_limit_study)),
            ("network stable at 0.8x".into(), pts(&mark(0, true))),
            ("network UNSTABLE at 0.8x".into(), pts(&mark(0, false))),
            ("network stable at 1.25x".into(), pts(&mark(1, true))),
            ("network unstable at 1.25x".into(), pts(&mark(1, false))),
        ],
    )?;
    Ok((error, xr))
}

/// The files `--out DIR` writes.
pub const OUT_FILES: [&str; 4] = [
    "network.json",
    "network.csv",
    "network-error.svg",
    "network-xr.svg",
];

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> NetworkOptions {
        NetworkOptions {
            delays_us: vec![0.0, 100.0],
            jitter_us: 0.0,
            loss: 0.0,
            runs: 1,
            ts_s: DEFAULT_TS_S,
            cycles: 0,
            xr: 18.0,
            seed: 1,
            wait_margin_us: DEFAULT_WAIT_MARGIN_US,
            exe: PathBuf::from("/bin/false"),
        }
    }

    #[test]
    fn bad_options_are_named_with_their_bounds() {
        assert!(check(&opts()).is_ok());
        let e = |f: &dyn Fn(&mut NetworkOptions)| {
            let mut o = opts();
            f(&mut o);
            check(&o).unwrap_err().to_string()
        };
        assert!(e(&|o| o.delays_us = vec![-1.0]).contains("--delay-us -1"));
        assert!(e(&|o| o.loss = 0.9).contains("--loss 0.9"));
        assert!(e(&|o| o.loss = f64::NAN).contains("--loss NaN"));
        assert!(e(&|o| o.runs = 0).contains("--runs 0"));
        assert!(e(&|o| o.jitter_us = 5.0).contains("--jitter-us 5"));
        assert!(e(&|o| o.cycles = 10).contains("--cycles 10"));
        // a round trip longer than the D/A watchdog: both named
        let w = e(&|o| o.delays_us = vec![500_000.0]);
        assert!(
            w.contains("--delay-us 500000") && w.contains("watchdog"),
            "{w}"
        );
    }
}
