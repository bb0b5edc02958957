//! The plain single-threaded loop over the same nodes: no links, no workers, no clock. It is the reference
//! the lockstep runtime must equal bit for bit under every placement, and the sequential baseline of the
//! benchmarks.

use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::node::{Node, Tick};

use super::run::Nodes;
use super::stage::{Trace, TraceRow};
use super::Policy;

/// What the plain loop produced.
#[derive(Debug, Clone)]
pub struct PlainResult {
    /// One row per period in which the control board produced commands.
    pub trace: Vec<TraceRow>,
    /// The plant's joint angles at the end, rad.
    pub final_joint_angles: [f64; 3],
    /// Largest tracking error of each joint, counts.
    pub max_abs_error_counts: [f64; 3],
    /// The nodes, handed back.
    pub nodes: Nodes,
}

/// Runs `cycles` periods of `ts_ns` with the semantics of the lockstep runtime under `policy` (see
/// `stage.rs`): chained, each sample goes through encoder, control and D/A in its own period and its D/A value
/// drives the interval that follows; pipelined, each board takes its upstream's output of the previous period.
pub fn run_plain(
    mut nodes: Nodes,
    policy: Policy,
    ts_ns: u64,
    cycles: u64,
    trace: bool,
) -> PlainResult {
    let mut tr = Trace::with_capacity(if trace { cycles as usize } else { 0 });
    let dt_s = ts_ns as f64 * 1e-9;
    let t = |k: u64| k * ts_ns;
    match policy {
        Policy::Chained => {
            let mut codes: Option<DacCodes> = None;
            let (mut states, mut cmds, mut out_codes) = (
                JointStates::default(),
                Commands::default(),
                DacCodes::default(),
            );
            for k in 0..cycles {
                if k > 0 {
                    if let Some(c) = codes {
                        nodes.plant.latch_dac_codes(c.codes);
                    }
                    nodes.plant.advance(dt_s);
                }
                let counts = CountsSample {
                    counts: nodes.plant.encoder_counts(),
                };
                let tick = Tick {
                    period: k,
                    sample_ns: t(k),
                };
                nodes.encoder.step(tick, Some(&counts), &mut states);
                if nodes.control.step(tick, Some(&states), &mut cmds) && trace {
                    tr.record(k, t(k), &cmds);
                }
                codes = nodes
                    .dac
                    .step(tick, Some(&cmds), &mut out_codes)
                    .then_some(out_codes);
            }
        }
        Policy::Pipelined => {
            // What each link holds at the start of a period: the upstream's output of the previous one.
            let mut counts_prev: Option<(u64, CountsSample)> = None;
            let mut states_prev: Option<(u64, JointStates)> = None;
            let mut cmds_prev: Option<(u64, Commands)> = None;
            let mut codes_prev: Option<DacCodes> = None;
            let (mut states, mut cmds, mut codes) = (
                JointStates::default(),
                Commands::default(),
                DacCodes::default(),
            );
            for k in 0..cycles {
                if k > 0 {
                    if let Some(c) = codes_prev {
                        nodes.plant.latch_dac_codes(c.codes);
                    }
                    nodes.plant.advance(dt_s);
                }
                let counts_now = (
                    t(k),
                    CountsSample {
                        counts: nodes.plant.encoder_counts(),
                    },
                );
                let mut states_now = None;
                if let Some((s, c)) = counts_prev {
                    nodes.encoder.step(
                        Tick {
                            period: k,
                            sample_ns: s,
                        },
                        Some(&c),
                        &mut states,
                    );
                    states_now = Some((s, states));
                }
                let mut cmds_now = None;
                if let Some((s, st)) = states_prev {
                    if nodes.control.step(
                        Tick {
                            period: k,
                            sample_ns: s,
                        },
                        Some(&st),
                        &mut cmds,
                    ) {
                        if trace {
                            tr.record(k, s, &cmds);
                        }
                        cmds_now = Some((s, cmds));
                    }
                }
                let mut codes_now = None;
                if let Some((s, c)) = cmds_prev {
                    if nodes.dac.step(
                        Tick {
                            period: k,
                            sample_ns: s,
                        },
                        Some(&c),
                        &mut codes,
                    ) {
                        codes_now = Some(codes);
                    }
                }
                counts_prev = Some(counts_now);
                states_prev = states_now;
                cmds_prev = cmds_now;
                codes_prev = codes_now;
            }
        }
    }
    PlainResult {
        trace: tr.rows,
        final_joint_angles: nodes.plant.joint_angles(),
        max_abs_error_counts: nodes.control.max_abs_error_counts(),
        nodes,
    }
}

// ---------------------------------------------------------------------------------------------------------
// The real-time plain loop: the sequential no-links baseline of `deltaloop bench min-ts` and `budget`.
// Added for the benchmarks; the lockstep reference above is untouched.
// ---------------------------------------------------------------------------------------------------------

use super::clock::Clock;
use super::metrics::LatencyHist;

/// What [`run_plain_realtime`] measured.
#[derive(Debug, Clone)]
pub struct PlainRtReport {
    /// Periods run.
    pub cycles: u64,
    /// Periods whose D/A value was latched after the period's end (the next release).
    pub deadline_misses: u64,
    /// `deadline_misses / cycles`.
    pub miss_ratio: f64,
    /// Release instant to D/A latch, ns (includes the lateness of periods started late).
    pub e2e: LatencyHist,
    /// Busy time of each period: from its start (the spin seeing the release, or the end of the previous
    /// period when late) to the D/A latch, ns: the period's work.
    pub busy: LatencyHist,
    /// Lateness of each period's start against its release, ns.
    pub release_jitter: LatencyHist,
    /// Compute time of each node's step, ns, in data-flow order (plant, encoder, control, dac).
    pub compute: [LatencyHist; 4],
    /// The core the loop was pinned to, if pinning worked.
    pub core: Option<usize>,
    /// Largest tracking error of each joint, counts.
    pub max_abs_error_counts: [f64; 3],
    /// Plant fault at the end, if any.
    pub plant_fault: Option<String>,
    /// What the `SCHED_FIFO` request did, if one was made.
    pub sched_fifo: Option<String>,
}

/// The sequential loop in real time on one pinned core, with no links: each period `k` is released at
/// `t0 + k Ts` by spinning; then the plant integrates the interval that ended at the release (applying the
/// previous period's D/A value from the instant it was latched), samples its encoders, and the encoder,
/// control and D/A boards step in order; the D/A value is latched when the D/A board returns. A period
/// misses its deadline when that latch comes after the next release (`e2e > Ts`); a late period is not
/// skipped (the next one starts late), as in the runtime. A latch that falls beyond the interval it
/// belongs to is applied at the interval's end (the physics of late periods is approximate; their timing
/// is exact). `load_ns` spins after each node's step (plant, encoder, control, dac), as the runtime's
/// synthetic load. Nothing in the loop allocates: histograms are built before period 0.
///
/// The loop runs on a spawned thread pinned to `core` (the caller's affinity is untouched), at
/// `SCHED_FIFO` priority `fifo` if given (what that request did is in [`PlainRtReport::sched_fifo`]).
pub fn run_plain_realtime(
    nodes: Nodes,
    ts_ns: u64,
    cycles: u64,
    core: Option<usize>,
    load_ns: [u64; 4],
    fifo: Option<i32>,
) -> PlainRtReport {
    std::thread::scope(|s| {
        s.spawn(move || {
            let rt = fifo.map(super::harden::set_fifo_current);
            let mut r = plain_realtime_on_this_thread(nodes, ts_ns.max(1), cycles, core, load_ns);
            r.sched_fifo = rt.map(|r| r.to_string());
            r
        })
        .join()
        .expect("the real-time plain loop panicked")
    })
}

fn plain_realtime_on_this_thread(
    mut nodes: Nodes,
    ts_ns: u64,
    cycles: u64,
    core: Option<usize>,
    load_ns: [u64; 4],
) -> PlainRtReport {
    let pinned = core.filter(|&c| core_affinity::set_for_current(core_affinity::CoreId { id: c }));
    let clock = Clock::start();
    let mut e2e = LatencyHist::new();
    let mut jitter = LatencyHist::new();
    let mut busy = LatencyHist::new();
    let mut compute: [LatencyHist; 4] = std::array::from_fn(|_| LatencyHist::new());
    let (mut states, mut cmds, mut out_codes) = (
        JointStates::default(),
        Commands::default(),
        DacCodes::default(),
    );
    // The D/A value of the previous period and its latch instant (run time base, ns).
    let mut pending: Option<(u64, DacCodes)> = None;
    let mut misses = 0u64;
    let t0 = clock.now_ns() + 2_000_000;
    for k in 0..cycles {
        let release = t0 + k * ts_ns;
        let begin = clock.spin_until(release);
        jitter.record(begin - release);
        // plant: integrate [t_{k-1}, t_k], then sample
        let start = begin;
        if k > 0 {
            let from = (k - 1) * ts_ns;
            let to = k * ts_ns;
            match pending.take() {
                Some((latch, c)) => {
                    let at = latch.clamp(from, to);
                    if at > from {
                        nodes.plant.advance((at - from) as f64 * 1e-9);
                    }
                    nodes.plant.latch_dac_codes(c.codes);
                    if to > at {
                        nodes.plant.advance((to - at) as f64 * 1e-9);
                    }
                }
                None => nodes.plant.advance(ts_ns as f64 * 1e-9),
            }
        }
        let counts = CountsSample {
            counts: nodes.plant.encoder_counts(),
        };
        let mut end = spin_load(&clock, start, load_ns[0]);
        compute[0].record(end - start);
        let tick = Tick {
            period: k,
            sample_ns: k * ts_ns,
        };
        let start = end;
        nodes.encoder.step(tick, Some(&counts), &mut states);
        end = spin_load(&clock, start, load_ns[1]);
        compute[1].record(end - start);
        let start = end;
        let fresh = nodes.control.step(tick, Some(&states), &mut cmds);
        end = spin_load(&clock, start, load_ns[2]);
        compute[2].record(end - start);
        let start = end;
        let fresh = fresh && nodes.dac.step(tick, Some(&cmds), &mut out_codes);
        end = spin_load(&clock, start, load_ns[3]);
        compute[3].record(end - start);
        // latch
        let latency = end - release;
        e2e.record(latency);
        busy.record(end - begin);
        if latency > ts_ns {
            misses += 1;
        }
        if fresh {
            pending = Some((end - t0, out_codes));
        }
    }
    PlainRtReport {
        cycles,
        deadline_misses: misses,
        miss_ratio: if cycles > 0 {
            misses as f64 / cycles as f64
        } else {
            0.0
        },
        e2e,
        busy,
        release_jitter: jitter,
        compute,
        core: pinned,
        max_abs_error_counts: nodes.control.max_abs_error_counts(),
        plant_fault: nodes.plant.fault().map(|f| f.to_string()),
        sched_fifo: None,
    }
}

/// Spins until `start + load_ns` when a load is given; returns the clock reading at the end.
#[inline]
fn spin_load(clock: &Clock, start: u64, load_ns: u64) -> u64 {
    if load_ns > 0 {
        clock.spin_until(start + load_ns)
    } else {
        clock.now_ns()
    }
}
