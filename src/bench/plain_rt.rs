//! The real-time plain loop: the sequential, no-links baseline of `deltaloop bench min-ts` and `budget`,
//! beside the partitioned runtime. It is the one sequential loop ([`crate::runtime::sequential`]) that
//! [`crate::runtime::plain::run_plain`] (the lockstep reference) runs too, with a real-time pace: released
//! by the monotonic clock on one pinned core.

use deltaloop_sim::delta::{DeltaPlant, IntegrateAhead, Interval, Latch};

use crate::runtime::account::causes::{attribute, GapLog, MissesByCause, PeriodTimes, Tag};
use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::host::harden;
use crate::runtime::sequential::{self, Pace, Step, Unwatched};
use crate::runtime::time::clock::Clock;
use crate::runtime::time::wait::Wait;
use crate::runtime::{Nodes, Policy};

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
    /// The control board's trip to its safe state, if it tripped (cause, joint, instant).
    pub trip: Option<String>,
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
    let mut pace = RealTime {
        e2e: LatencyHist::new(),
        jitter: LatencyHist::new(),
        busy: LatencyHist::new(),
        path: LatencyHist::new(),
        busy_untouched: LatencyHist::new(),
        compute: std::array::from_fn(|_| LatencyHist::new()),
        late: None,
        ahead: None,
        misses: 0,
        gaps: GapLog::new(cycles, ts_ns),
        missed_bits: vec![0u64; cycles.div_ceil(64) as usize],
        ts_ns,
        load_ns,
        wait,
        release: 0,
        begin: 0,
        mark: 0,
        sampling: 0,
        // the first release, 2 ms from now (time to reach the loop)
        t0: clock.now_ns() + 2_000_000,
        clock,
    };
    sequential::run(
        &mut nodes,
        Policy::Chained,
        ts_ns,
        cycles,
        &mut pace,
        &mut Unwatched,
    );
    let missed_bits = &pace.missed_bits;
    let misses_by_cause = attribute(
        (0..cycles).filter(|&k| missed_bits[(k / 64) as usize] >> (k % 64) & 1 == 1),
        0,
        &[&pace.gaps],
    );
    let misses = pace.misses;
    PlainRtReport {
        cycles,
        misses_by_cause,
        deadline_misses: misses,
        miss_ratio: if cycles > 0 {
            misses as f64 / cycles as f64
        } else {
            0.0
        },
        e2e: pace.e2e,
        busy: pace.busy,
        path: pace.path,
        busy_untouched: pace.busy_untouched,
        release_jitter: pace.jitter,
        compute: pace.compute,
        core: pinned,
        max_abs_error_counts: nodes.control.max_abs_error_counts(),
        plant_fault: nodes.plant.fault().map(|f| f.to_string()),
        sched_fifo: None,
        trip: nodes.control.trip().map(|t| {
            format!(
                "{} on joint {} at {:.3} s",
                t.cause.name(),
                t.joint + 1,
                t.sample_ns as f64 * 1e-9
            )
        }),
    }
}

/// The real-time pace of the sequential loop: each period `k` released at `t0 + k Ts` by `wait`, the
/// D/A value latched at the instant the D/A board returns, the interval after the sample integrated
/// ahead from it; every step timed, `load_ns` spun after each. Its histograms are built before period 0.
struct RealTime {
    clock: Clock,
    wait: Wait,
    ts_ns: u64,
    load_ns: [u64; 4],
    /// The first release, ns on `clock`.
    t0: u64,
    e2e: LatencyHist,
    jitter: LatencyHist,
    busy: LatencyHist,
    path: LatencyHist,
    busy_untouched: LatencyHist,
    compute: [LatencyHist; 4],
    /// A D/A value latched after the end of its interval, for the next one.
    late: Option<Latch>,
    /// The interval after the last sample, integrated ahead once its D/A value is latched.
    ahead: Option<IntegrateAhead>,
    misses: u64,
    gaps: GapLog,
    missed_bits: Vec<u64>,
    /// This period's release and start, ns on `clock`.
    release: u64,
    begin: u64,
    /// The end of the last step, ns on `clock`.
    mark: u64,
    /// The plant's sampling time of this period, ns.
    sampling: u64,
}

impl Pace for RealTime {
    #[inline(always)]
    fn to_sample(&mut self, k: u64, plant: &mut DeltaPlant) -> bool {
        self.release = self.t0 + k * self.ts_ns;
        self.begin = self.wait.until(&self.clock, self.release);
        self.jitter.record(self.begin - self.release);
        // plant: bring it to t_k (already there when the interval was integrated ahead), then sample
        self.mark = self.begin;
        if let Some(mut a) = self.ahead.take() {
            a.finish(plant);
        }
        true
    }

    // always: called four times a period with a constant step, the match folds away only when inlined
    // (a plain `#[inline]` was not taken, and the call cost ~10 ns a step on the timed path)
    #[inline(always)]
    fn stepped(&mut self, step: Step) {
        let i = match step {
            Step::Sample => 0,
            Step::Encoder => 1,
            Step::Control => 2,
            Step::Dac => 3,
        };
        let end = spin_load(&self.clock, self.mark, self.load_ns[i]);
        if i == 0 {
            self.sampling = end - self.mark;
        } else {
            self.compute[i].record(end - self.mark);
        }
        self.mark = end;
    }

    #[inline]
    fn latch(&mut self, k: u64, codes: Option<[i32; 3]>, plant: &mut DeltaPlant) {
        let (ts_ns, end, begin, release) = (self.ts_ns, self.mark, self.begin, self.release);
        // latch
        let latency = end - release;
        self.e2e.record(latency);
        self.path.record(end - begin);
        if latency > ts_ns {
            self.misses += 1;
            self.missed_bits[(k / 64) as usize] |= 1 << (k % 64);
        }
        // plant: the interval [t_k, t_{k+1}] integrated ahead from the latch (the sim's schedule)
        let mut a = IntegrateAhead::begin(plant, Interval::one(k * ts_ns, ts_ns));
        if let Some(l) = self.late.take() {
            if a.latch(plant, l).is_none() {
                self.late = Some(l);
            }
        }
        if let Some(codes) = codes {
            let l = Latch {
                at_ns: end - self.t0,
                codes,
            };
            if a.latch(plant, l).is_none() {
                self.late = Some(l);
            }
        }
        self.ahead = Some(a);
        let done = self.clock.now_ns();
        self.compute[0].record(self.sampling + (done - end));
        self.busy.record(done - begin);
        let clock = &self.clock;
        self.gaps.observe_read(
            k,
            PeriodTimes {
                released: true,
                release_ns: release,
                deadline_ns: release + ts_ns,
                start_ns: begin,
                end_ns: done,
                work_ns: done - begin,
                full_link: false,
                input_sent_ns: None,
            },
            // the next period is late only from the end of the log's own reading
            || Some(clock.now_ns()),
        );
        if self.gaps.tag(k) == Tag::None {
            self.busy_untouched.record(done - begin);
        }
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
