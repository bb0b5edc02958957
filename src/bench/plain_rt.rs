//! The real-time plain loop: the sequential, no-links baseline of `deltaloop bench min-ts` and `budget`,
//! beside the partitioned runtime. It steps the same nodes as [`crate::runtime::plain::run_plain`] (the
//! lockstep reference), but released by the monotonic clock on one pinned core.

use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::node::{Node, Tick};
use deltaloop_sim::delta::{IntegrateAhead, Interval, Latch};

use crate::runtime::account::causes::{attribute, GapLog, MissesByCause, PeriodTimes, Tag};
use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::host::harden;
use crate::runtime::time::clock::Clock;
use crate::runtime::time::wait::Wait;
use crate::runtime::Nodes;

/// What [`run_plain_realtime`] measured.
#[derive(Debug, Clone)]
pub struct PlainRtReport {
    /// Periods run.
    pub cycles: u64,
    /// Periods whose D/A value was latched after the period's end (the next release).
    pub deadline_misses: u64,
    /// The misses by cause (see `crate::runtime::account::causes`).
    pub misses_by_cause: MissesByCause,
    /// `deadline_misses / cycles`.
    pub miss_ratio: f64,
    /// Release instant to D/A latch, ns (includes the lateness of periods started late).
    pub e2e: LatencyHist,
    /// Busy time of each period: from its start (the spin seeing the release, or the end of the previous
    /// period when late) to the end of the plant's integration ahead, ns: the period's work.
    pub busy: LatencyHist,
    /// Each period's start to its D/A latch, ns: the period's critical path.
    pub path: LatencyHist,
    /// The busy time of the periods no detected gap touched (tagged none by the gap log), ns: the loop's
    /// own work with the host's and the OS's interference left out.
    pub busy_untouched: LatencyHist,
    /// Lateness of each period's start against its release, ns.
    pub release_jitter: LatencyHist,
    /// Compute time of each node's step, ns, in data-flow order (plant, encoder, control, dac); the plant's
    /// is its sampling plus its integration ahead after the latch.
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
/// `t0 + k Ts` by spinning; the plant samples its encoders (its state at `t_k` is ready), the encoder,
/// control and D/A boards step in order, and the D/A value is latched when the D/A board returns; then the
/// plant integrates the rest of the interval `[t_k, t_{k+1}]` with it (integrate-ahead, the sim's
/// schedule), off the sample-to-latch path. A period misses its deadline when that latch comes after the
/// next release (`e2e > Ts`); a late period is not skipped (the next one starts late), as in the runtime. A
/// latch that falls beyond its interval is applied at its instant in the next one (a later one, of a
/// stalled run, supersedes it). `load_ns` spins after each node's step (plant, encoder, control, dac), as the runtime's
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
    wait: Wait,
) -> PlainRtReport {
    std::thread::scope(|s| {
        s.spawn(move || {
            let rt = fifo.map(harden::set_fifo_current);
            let mut r =
                plain_realtime_on_this_thread(nodes, ts_ns.max(1), cycles, core, load_ns, wait);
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
    wait: Wait,
) -> PlainRtReport {
    let pinned = core.filter(|&c| core_affinity::set_for_current(core_affinity::CoreId { id: c }));
    let clock = Clock::start();
    let mut e2e = LatencyHist::new();
    let mut jitter = LatencyHist::new();
    let mut busy = LatencyHist::new();
    let mut path = LatencyHist::new();
    let mut busy_untouched = LatencyHist::new();
    let mut compute: [LatencyHist; 4] = std::array::from_fn(|_| LatencyHist::new());
    let (mut states, mut cmds, mut out_codes) = (
        JointStates::default(),
        Commands::default(),
        DacCodes::default(),
    );
    // A D/A value latched after the end of its interval, for the next one.
    let mut late: Option<Latch> = None;
    // The interval after the last sample, integrated ahead once its D/A value is latched.
    let mut ahead: Option<IntegrateAhead> = None;
    let mut misses = 0u64;
    let mut gaps = GapLog::new(cycles, ts_ns);
    let mut missed_bits = vec![0u64; cycles.div_ceil(64) as usize];
    // The encoder board's first input is sample 0: it starts on it.
    nodes.encoder.start(&CountsSample {
        counts: nodes.plant.encoder_counts(),
    });
    let t0 = clock.now_ns() + 2_000_000;
    for k in 0..cycles {
        let release = t0 + k * ts_ns;
        let begin = wait.until(&clock, release);
        jitter.record(begin - release);
        // plant: bring it to t_k (already there when the interval was integrated ahead), then sample
        let start = begin;
        if let Some(mut a) = ahead.take() {
            a.finish(&mut nodes.plant);
        }
        let counts = CountsSample {
            counts: nodes.plant.encoder_counts(),
        };
        let mut end = spin_load(&clock, start, load_ns[0]);
        let sampling = end - start;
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
        path.record(end - begin);
        if latency > ts_ns {
            misses += 1;
            missed_bits[(k / 64) as usize] |= 1 << (k % 64);
        }
        // plant: the interval [t_k, t_{k+1}] integrated ahead from the latch (the sim's schedule)
        let mut a = IntegrateAhead::begin(&nodes.plant, Interval::one(k * ts_ns, ts_ns));
        if let Some(l) = late.take() {
            if a.latch(&mut nodes.plant, l).is_none() {
                late = Some(l);
            }
        }
        if fresh {
            let l = Latch {
                at_ns: end - t0,
                codes: out_codes.codes,
            };
            if a.latch(&mut nodes.plant, l).is_none() {
                late = Some(l);
            }
        }
        ahead = Some(a);
        let done = clock.now_ns();
        compute[0].record(sampling + (done - end));
        busy.record(done - begin);
        gaps.observe(
            k,
            PeriodTimes {
                released: true,
                release_ns: release,
                deadline_ns: release + ts_ns,
                start_ns: begin,
                end_ns: done,
                work_ns: done - begin,
                full_link: false,
            },
        );
        if gaps.tag(k) == Tag::None {
            busy_untouched.record(done - begin);
        }
    }
    let misses_by_cause = attribute(
        (0..cycles).filter(|&k| missed_bits[(k / 64) as usize] >> (k % 64) & 1 == 1),
        0,
        &[&gaps],
    );
    PlainRtReport {
        cycles,
        misses_by_cause,
        deadline_misses: misses,
        miss_ratio: if cycles > 0 {
            misses as f64 / cycles as f64
        } else {
            0.0
        },
        e2e,
        busy,
        path,
        busy_untouched,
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
