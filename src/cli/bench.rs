//! `deltaloop bench min-ts`: the shortest sampling time each placement and policy sustains on this machine,
//! with the baselines (plain sequential loop, mpsc and crossbeam links, noise floor, ping-pong) measured in
//! the same run. Method and results: `docs/benchmarks.md`.

use std::path::PathBuf;

use anyhow::{bail, Context as _, Result};
use clap::{Args, Subcommand};
use deltaloop_channels::LinkKind;
use deltaloop_number::{Bound, OutOfRange};

use crate::bench::min_ts::MinTsOptions;
use crate::bench::probe::Target;
use crate::bench::search::SearchSpec;
use crate::cli::flags::{check_harden, seconds_to_ns, spinner, LoopArgs};
use crate::runtime::Isolation;
use deltaloop_channels::ProcessLinkKind;

/// `deltaloop bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Which benchmark.
    #[command(subcommand)]
    pub command: BenchCommand,
}

/// The benchmarks.
#[derive(Debug, Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once per process
pub enum BenchCommand {
    /// Shortest sampling time at which the deadline-miss ratio stays at or below a threshold, per placement,
    /// policy and link kind, with the plain loop, the noise floor and the ping-pong beside it.
    MinTs(MinTsArgs),
    /// Wake-up lateness per wait mode (spin, sleep, hybrid), cyclictest style: what `--wait` costs here.
    Wakeup(WakeupArgs),
    /// The boards on two network namespaces over UDP (root): the I/O worker in one, the control worker
    /// in the other, a seeded delay on each link; the paper's delay law checked against the lockstep
    /// study at the measured delay (docs/sampling-study.md, "The law against a network").
    Network(NetworkArgs),
}

/// Flags of `deltaloop bench network`.
#[derive(Debug, Args, Clone, Default)]
pub struct NetworkArgs {
    /// One-way delays per direction, us, comma-separated, each in [0, 1e6] (default 0,50,200).
    #[arg(
        long,
        value_name = "US,...",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    pub delay_us: Vec<f64>,
    /// Jitter, us, at most the smallest delay (default 0: the law is checked jitter off).
    #[arg(long, value_name = "US", allow_negative_numbers = true)]
    pub jitter_us: Option<f64>,
    /// Loss per link, a fraction in [0, 0.5] (default 0).
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true)]
    pub loss: Option<f64>,
    /// Runs per setting and XR, in [1, 100] (default 5).
    #[arg(long, value_name = "N")]
    pub runs: Option<usize>,
    /// Periods per run (default: the study case's 0.3 s).
    #[arg(long, value_name = "N")]
    pub cycles: Option<u64>,
    /// Sampling period, seconds, in [50e-6, 10e-3] (default 1e-3).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub ts: Option<f64>,
    /// The scenario's XR (default 18, the paper's).
    #[arg(long, value_name = "XR", allow_negative_numbers = true)]
    pub xr: Option<f64>,
    /// The delay stages' seed (default 1).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write network.json, network.csv, network-error.svg and network-xr.svg into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Runs `deltaloop bench network`.
fn network(a: &NetworkArgs) -> Result<()> {
    use crate::bench::network as net;
    let o = net::NetworkOptions {
        delays_us: if a.delay_us.is_empty() {
            net::DEFAULT_DELAYS_US.to_vec()
        } else {
            a.delay_us.clone()
        },
        jitter_us: a.jitter_us.unwrap_or(0.0),
        loss: a.loss.unwrap_or(0.0),
        runs: a.runs.unwrap_or(net::DEFAULT_RUNS),
        ts_s: a.ts.unwrap_or(net::DEFAULT_TS_S),
        cycles: a.cycles.unwrap_or(0),
        xr: a.xr.unwrap_or(18.0),
        seed: a.seed.unwrap_or(1),
        wait_margin_us: net::DEFAULT_WAIT_MARGIN_US,
        exe: std::env::current_exe().context("this executable's path")?,
    };
    net::check(&o)?;
    let mut set = crate::files::OutputSet::new();
    if let Some(dir) = &a.out {
        set.lock_folder("--out", dir)?;
    }
    let interrupt = crate::cli::output::interrupt_flag();
    let r = match net::run(&o, interrupt, |what| eprintln!("bench network: {what}")) {
        Err(net::NetworkError::Interrupted) => {
            eprintln!(
                "bench network: interrupted: the namespaces were removed, nothing was written"
            );
            std::process::exit(130);
        }
        r => r?,
    };
    for n in &r.removed_stale_namespaces {
        eprintln!("warning: removed the network namespace {n} a dead run left");
    }
    let json = serde_json::to_string_pretty(&r)?;
    if let Some(dir) = &a.out {
        let (error_svg, xr_svg) = net::svgs(&r)?;
        for (f, bytes) in net::OUT_FILES.iter().zip([
            json.as_bytes(),
            net::csv(&r).as_bytes(),
            error_svg.as_bytes(),
            xr_svg.as_bytes(),
        ]) {
            set.add(&dir.join(f), bytes)?;
        }
        set.commit()?;
    }
    if a.json {
        println!("{json}");
    } else {
        print!("{}", net::table(&r));
    }
    Ok(())
}

/// Flags of `deltaloop bench wakeup`.
#[derive(Debug, Args, Clone, Default)]
pub struct WakeupArgs {
    /// Wake-ups per mode (default 10000).
    #[arg(long, value_name = "N")]
    pub samples: Option<usize>,
    /// Interval between the instants, seconds (default 200e-6).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub period: Option<f64>,
    /// The core to pin to (default: the last allowed core).
    #[arg(long, value_name = "CORE")]
    pub core: Option<usize>,
    /// Ask for SCHED_FIFO at this priority (1-99, default 50) for the probe thread.
    #[arg(long, value_name = "PRIO", num_args = 0..=1, default_missing_value = "50")]
    pub harden: Option<i32>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write the wake-ups in cyclictest's JSON layout (`cyclictest --json`) into FILE.
    #[arg(long, value_name = "FILE")]
    pub cyclictest_json: Option<std::path::PathBuf>,
}

/// Flags of `deltaloop bench min-ts`.
#[derive(Debug, Args, Clone, Default)]
pub struct MinTsArgs {
    /// Largest acceptable deadline-miss ratio, misses per period, in [0, 1) (default 1e-3).
    #[arg(long, value_name = "RATIO", allow_negative_numbers = true)]
    pub miss_ratio: Option<f64>,
    /// Periods of each reported (final, full-length) run and of each round's run (default 200000; --quick:
    /// 20000). A final run is cut to about a second of loop time (--quick: 0.2 s) but never below
    /// --coarse-cycles; a round's run to 0.3 s (--quick: 0.2 s) but never below 1000.
    #[arg(long, value_name = "N")]
    pub cycles: Option<u64>,
    /// Periods of the steering probes of the search (default: cycles/10, at least 20000 and at most cycles;
    /// --quick: cycles/4).
    #[arg(long, value_name = "N")]
    pub coarse_cycles: Option<u64>,
    /// Relative resolution of the search, in [1e-3, 1] (default 0.05: within 5 %).
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true)]
    pub resolution: Option<f64>,
    /// First sampling time probed, seconds (default 20e-6).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub start_ts: Option<f64>,
    /// Longest sampling time considered, seconds (default 50e-6: a full run there already takes 50 s).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub max_ts: Option<f64>,
    /// The loops measured and how their threads run.
    #[command(flatten)]
    pub loops: LoopArgs,
    /// Thread or process isolation, or both side by side.
    #[command(flatten)]
    pub isolation: IsolationArgs,
    /// Link kinds, comma-separated: rtrb, mpsc, crossbeam, arrayqueue, memfd (rtrb's protocol in a memfd
    /// mapping, as between processes) (default rtrb: in every measured run here the three kinds' hops and
    /// answers were indistinguishable, no comparison significant, so the default spends its five minutes on
    /// rounds of the design's link; `--links rtrb,mpsc,crossbeam` compares them, about 2.5x the time).
    #[arg(long, value_name = "KIND,...", value_delimiter = ',')]
    pub links: Vec<LinkKind>,
    /// Cores the noise floor spins on at the same time, comma-separated (default: all allowed cores, as a
    /// 2-core loop uses them).
    #[arg(long, value_name = "CORE,...", value_delimiter = ',')]
    pub noise_cores: Vec<usize>,
    /// Only the baselines of the machine: the noise floor and the ping-pong (no loop is searched).
    #[arg(long)]
    pub noise_only: bool,
    /// Seconds each core spins recording the noise floor (default 3; --quick: 0.3).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub noise_s: Option<f64>,
    /// A short run: 20000-cycle final runs, 0.3 s of noise recording (explicit flags still win).
    #[arg(long)]
    pub quick: bool,
    /// Write probes.csv, noise.csv (noise-model curves), noise-gaps.csv (raw gaps) and `bench-min-ts-<policy>.svg` into this folder
    /// (locked while they are written: another deltaloop writing into it is refused).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replaced by --rounds (refused, with a pointer to it).
    #[arg(long, value_name = "K", hide = true)]
    pub work_repeats: Option<usize>,
    /// Rounds of fixed-Ts runs after the searches, every configuration once per round in a shuffled order,
    /// each round with its own noise floor and ping-pong; figures are medians over the rounds with
    /// order-statistic intervals, in [1, 100] (default 40: [14th, 27th of 40] covers the median with
    /// 96.2 %; --quick: 6, [min, max], 96.9 %). A round costs about 4.5 s for the default five
    /// configurations. Three quiet back-to-back runs of 40 rounds repeated every answer and work figure
    /// within +-15 % over the step probe, of 20 rounds the answers within +-4-24 % (docs/benchmarks.md).
    #[arg(long, value_name = "N")]
    pub rounds: Option<usize>,
    /// The sampling time of every configuration's runs in the rounds: seconds, in [2e-6, 1e-2] (default
    /// 20e-6, `budget`'s default Ts, so that rounds of two runs, and of two configurations, are measured at
    /// the same Ts), or `search` for each configuration's own search answer (as before this flag; the
    /// answers move 2-5x from run to run here, and the figures with them).
    #[arg(long, value_name = "SECONDS|search", allow_negative_numbers = true)]
    pub rounds_ts: Option<String>,
    /// The seed of the rounds' shuffled orders (default: from the clock; the JSON's `rounds.seed` runs the
    /// same orders again).
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
    /// Threshold of `min_ts_over_floor_s`: the loop's miss ratio less the do-nothing loop's on the same
    /// cores, in [0, 1) (default 1e-2).
    #[arg(long, value_name = "RATIO", allow_negative_numbers = true)]
    pub miss_ratio_over_floor: Option<f64>,
    /// Also search `sustained_min_ts_s`: the shortest Ts at which the loop runs N periods in one go
    /// without a trip and within --miss-ratio-over-floor over the floor, N in [1000, 1e7] (opt-in: each
    /// confirmation runs N periods, 20 s at 20 us for N = 1e6).
    #[arg(long, value_name = "N")]
    pub sustain: Option<u64>,
    /// Accepted for scripts of before: the round answers are the default now (hidden).
    #[arg(long, hide = true)]
    pub round_answers: bool,
    /// Give the loop-bound and over-floor answers from the searches alone, one value each, no interval
    /// (faster: by default each round also bisects a grid of sampling times 12 % apart, 2.5x either way
    /// of each search answer, 5 short runs per answer per configuration per round, and the answers are
    /// the rounds' medians with intervals; `round_loop_bound_min_ts` and `round_min_ts_over_floor` in the
    /// JSON hold every round's value).
    #[arg(long, conflicts_with = "round_answers")]
    pub no_round_answers: bool,
    /// Compare each shared figure with a saved `bench min-ts --json` run of this machine (change, interval,
    /// verdict improved / regressed / no change measurable); warns when the two runs' host states or host
    /// speeds differ (then read the `*_over_step_probe` and other floor-normalised figures).
    #[arg(long, value_name = "BASE.json")]
    pub compare: Option<PathBuf>,
    /// Write the latency histograms of every round's run (end-to-end, each node, each link, each worker's
    /// release jitter) as HdrHistogram's interval log, tags CONFIGURATION_rROUND_HISTOGRAM, an interval
    /// per second (docs/looking-at-a-run.md).
    #[arg(long, value_name = "FILE")]
    pub hlog: Option<PathBuf>,
    /// A live view in the terminal while the benchmark runs (the configuration and round running, its Ts,
    /// the run's misses by cause, the progress through the searches and rounds); where standard output
    /// is not a terminal, the progress line as without it.
    #[arg(long)]
    pub monitor: bool,
    /// Print every figure of every configuration, the ratios and the noise floor above the summary.
    #[arg(long)]
    pub verbose: bool,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `--isolations` and `--process-link` of `bench min-ts` and `budget`: where the measured workers run.
#[derive(Debug, Args, Clone, Default)]
pub struct IsolationArgs {
    /// Where the workers run, comma-separated: thread (every worker a thread of this process; the default)
    /// and process (every worker a process of its own, deltaloop started again; a sequential placement is
    /// one worker process). Both isolations of a configuration run in the same rounds, and process is
    /// compared with thread within each round (the plain loop is a thread only).
    #[arg(long, value_name = "ISOLATION,...", value_delimiter = ',')]
    pub isolations: Vec<Isolation>,
    /// The links between worker processes: memfd (an SPSC ring with rtrb's protocol in a memfd_create
    /// mapping; the default). With --isolations process only; iceoryx2 is not a process link of the
    /// runtime yet and is refused.
    #[arg(long, value_name = "KIND")]
    pub process_link: Option<ProcessLinkKind>,
}

/// The isolations to measure, each with its process link (`None` in thread isolation): thread first, each
/// once.
pub type Isolations = Vec<(Isolation, Option<ProcessLinkKind>)>;

impl IsolationArgs {
    /// The isolations asked for (default: thread only).
    ///
    /// # Errors
    /// `--process-link` without process isolation, or `--process-link iceoryx2`: the message names the
    /// value.
    pub fn check(&self) -> Result<Isolations> {
        // thread first, whatever the order given (budget's --timeline runs the first runtime target)
        let mut isolations: Vec<Isolation> = [Isolation::Thread, Isolation::Process]
            .into_iter()
            .filter(|i| self.isolations.contains(i))
            .collect();
        if isolations.is_empty() {
            isolations.push(Isolation::Thread);
        }
        let process = isolations.contains(&Isolation::Process);
        let link = match self.process_link {
            Some(k) if !process => bail!(
                "--process-link {k} is for --isolations process: the isolations measured are {} (the \
                 links inside a process are --link's)",
                isolations
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join(",")
            ),
            Some(ProcessLinkKind::Iceoryx2) => bail!(
                "--process-link iceoryx2 is not a process link of the runtime yet (its worker processes' \
                 links are memfd rings; iceoryx2 is measured beside them by the channels crate's `hops` \
                 example, docs/links.md): use --process-link memfd"
            ),
            Some(ProcessLinkKind::Udp) => bail!(
                "--process-link udp is not measured by the benchmarks: their probes spin (--wait spin), \
                 and a UDP link needs the kernel's network softirqs to run on the workers' cores (`run \
                 --isolation process --process-link udp --wait hybrid` runs it; `deltaloop bench network` \
                 measures it across two network namespaces): use --process-link memfd"
            ),
            Some(k) => k,
            None => ProcessLinkKind::Memfd,
        };
        Ok(isolations
            .into_iter()
            .map(|i| (i, (i == Isolation::Process).then_some(link)))
            .collect())
    }
}

/// Whether any of `isolations` is process isolation.
pub fn has_process(isolations: &Isolations) -> bool {
    isolations.iter().any(|i| i.0 == Isolation::Process)
}

/// Each runtime target of `targets` once per isolation (innermost, thread first), the plain loop as it is: with thread isolation only, `targets` unchanged.
pub fn with_isolations(targets: Vec<Target>, isolations: &Isolations) -> Vec<Target> {
    let mut out = Vec::new();
    for t in targets {
        match t {
            Target::Runtime {
                placement,
                policy,
                link,
                ..
            } => {
                for &(isolation, process_link) in isolations {
                    out.push(Target::Runtime {
                        placement: placement.clone(),
                        policy,
                        link,
                        isolation,
                        process_link,
                    });
                }
            }
            Target::Plain => out.push(Target::Plain),
        }
    }
    out
}

/// The finest relative resolution `bench min-ts` searches to (0.1 %).
pub const MIN_RESOLUTION: f64 = 1e-3;

/// The options the flags ask for, checked.
///
/// # Errors
/// A flag out of its range, an unknown placement or link kind; the message names the value and the bound.
pub fn options(a: &MinTsArgs) -> Result<MinTsOptions> {
    let miss_ratio = a.miss_ratio.unwrap_or(1e-3);
    OutOfRange::test(
        "--miss-ratio ",
        miss_ratio,
        "",
        Bound::AtLeastBelow(0.0.into(), 1.0.into()),
        "",
    )?;
    let start_ns = seconds_to_ns("--start-ts", a.start_ts.unwrap_or(20e-6))?;
    let max_ns = seconds_to_ns("--max-ts", a.max_ts.unwrap_or(50e-6))?;
    if max_ns < start_ns {
        bail!("--max-ts {max_ns} ns is below --start-ts {start_ns} ns");
    }
    if let Some(k) = a.work_repeats {
        bail!(
            "--work-repeats {k} is gone: the work bound is now measured once per round, use --rounds N \
             (default {}) for its median and interval",
            crate::bench::min_ts::DEFAULT_ROUNDS
        );
    }
    let rounds = a.rounds.unwrap_or(if a.quick {
        6
    } else {
        crate::bench::min_ts::DEFAULT_ROUNDS
    });
    OutOfRange::test(
        "--rounds ",
        rounds,
        "",
        Bound::Within(1u32.into(), crate::bench::rounds::MAX_ROUNDS.into()),
        "",
    )?;
    let over_floor = a.miss_ratio_over_floor.unwrap_or(1e-2);
    OutOfRange::test(
        "--miss-ratio-over-floor ",
        over_floor,
        "",
        Bound::AtLeastBelow(0.0.into(), 1.0.into()),
        "",
    )?;
    if let Some(n) = a.sustain {
        OutOfRange::test(
            "--sustain ",
            n,
            "",
            Bound::Within(
                crate::bench::min_ts::MIN_SUSTAIN_PERIODS.into(),
                crate::bench::min_ts::MAX_SUSTAIN_PERIODS.into(),
            ),
            " periods",
        )?;
    }
    let cycles = a.cycles.unwrap_or(if a.quick { 20_000 } else { 200_000 });
    crate::cli::flags::check_run_length("--cycles", cycles, "--max-ts", max_ns)?;
    let coarse = a.coarse_cycles.unwrap_or(if a.quick {
        (cycles / 4).max(100)
    } else {
        (cycles / 10).max(20_000).min(cycles)
    });
    OutOfRange::test(
        "--coarse-cycles ",
        coarse,
        "",
        Bound::Within(100u32.into(), cycles.into()),
        " (at most --cycles)",
    )?;
    let resolution = a.resolution.unwrap_or(0.05);
    // Below 1e-3 the search only adds probes: the host moves a sampling time by more between runs
    // (docs/benchmarks.md), and 1e-300 would bisect to the last bit of a nanosecond
    OutOfRange::test(
        "--resolution ",
        resolution,
        "",
        Bound::Within(MIN_RESOLUTION.into(), 1.0.into()),
        "",
    )?;
    let noise_s = a.noise_s.unwrap_or(if a.quick { 0.3 } else { 3.0 });
    OutOfRange::test(
        "--noise-s ",
        noise_s,
        "",
        Bound::Within(0.001.into(), 600.0.into()),
        " s",
    )?;
    let links: Vec<LinkKind> = if a.links.is_empty() {
        vec![LinkKind::Rtrb]
    } else {
        a.links.clone()
    };
    let loops = a.loops.check()?;
    if let Some(r) = &loops.setup.replay {
        r.check_covers(cycles.max(coarse))?;
    }
    let isolations = a.isolation.check()?;
    let mut targets = with_isolations(loops.targets(&links), &isolations);
    if a.noise_only {
        targets.clear();
    }
    Ok(MinTsOptions {
        targets,
        search: SearchSpec {
            start_ns,
            min_ns: 200,
            max_ns,
            resolution,
            miss_ratio,
            cycles,
            coarse_cycles: coarse,
            coarse_max_ns: if a.quick { 200_000_000 } else { 1_000_000_000 },
            max_full_runs: crate::bench::search::MAX_FULL_RUNS,
            // a full run at most about a second of loop time, as a round's run (0.2 s with --quick)
            full_max_ns: if a.quick { 200_000_000 } else { 1_000_000_000 },
        },
        noise_ns: deltaloop_number::seconds_to_ns(noise_s),
        pingpong_samples: if a.quick { 200 } else { 2_000 },
        setup: loops.setup,
        rounds,
        seed: a.seed.unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(1, |d| d.as_nanos() as u64)
        }),
        // each round's own noise recording: at most half a second per core
        round_noise_ns: deltaloop_number::seconds_to_ns(noise_s).min(500_000_000),
        round_run_max_ns: if a.quick { 200_000_000 } else { 300_000_000 },
        miss_ratio_over_floor: over_floor,
        rounds_ts_ns: rounds_ts(a.rounds_ts.as_deref())?,
        sustain: a.sustain,
        round_answers: !a.no_round_answers,
        noise_cores: {
            let allowed = crate::runtime::host::cores::allowed_cores();
            if let Some(c) = a.noise_cores.iter().find(|c| !allowed.contains(c)) {
                bail!("--noise-cores {c} is not a core this process may run on (allowed: {allowed:?})");
            }
            a.noise_cores.clone()
        },
    })
}

/// The shortest and the longest `--rounds-ts`, seconds: below 2 us no runtime configuration runs its
/// period here (the plain loop's own work is about 1 us); above 10 ms a round's second of loop time holds
/// fewer than 100 periods.
pub const ROUNDS_TS_S: (f64, f64) = (2e-6, 1e-2);

/// `--rounds-ts`: the rounds' fixed Ts in ns (default 20 us), or `None` for `search`.
fn rounds_ts(flag: Option<&str>) -> Result<Option<u64>> {
    let s = match flag {
        None => return Ok(Some(20_000)),
        Some("search") => return Ok(None),
        Some(s) => s,
    };
    let Ok(ts) = s.trim().parse::<f64>() else {
        bail!("--rounds-ts {s:?} is neither a sampling time in seconds nor `search`");
    };
    OutOfRange::test(
        "--rounds-ts ",
        ts,
        "",
        Bound::Within(ROUNDS_TS_S.0.into(), ROUNDS_TS_S.1.into()),
        " s",
    )?;
    Ok(Some(seconds_to_ns("--rounds-ts", ts)?))
}

/// Runs `deltaloop bench`.
pub fn run(args: &BenchArgs) -> Result<()> {
    match &args.command {
        BenchCommand::Network(a) => network(a),
        BenchCommand::MinTs(a) => {
            let opts = options(a)?;
            let process = opts
                .targets
                .iter()
                .any(|t| t.isolation() == Isolation::Process);
            // the --out folder locked before the search: another deltaloop writing it is refused now,
            // not after minutes of probes
            let mut set = crate::files::OutputSet::new();
            if let Some(dir) = &a.out {
                set.lock_folder("--out", dir)?;
            }
            if let Some(p) = &a.hlog {
                if opts.targets.is_empty() {
                    bail!(
                        "--hlog {}: --noise-only runs no loop, so there is no latency to log",
                        p.display()
                    );
                }
                let mut outs = Vec::new();
                if let Some(dir) = &a.out {
                    for f in crate::plot::bench::OUT_FILES {
                        outs.push(("--out", dir.join(f)));
                    }
                }
                let mut ins = Vec::new();
                if let Some(c) = &a.compare {
                    ins.push(("--compare", c.clone()));
                }
                if let Some(crate::runtime::capture::counts_replay::PlantSource::Replay(f)) =
                    &a.loops.plant
                {
                    ins.push(("--plant replay:", f.clone()));
                }
                crate::cli::output::check_bench_hlog(p, outs, &ins)?;
            }
            let baseline = match &a.compare {
                Some(p) => Some(crate::bench::compare::load(
                    p,
                    crate::bench::compare::MIN_TS,
                    &serde_json::to_value(crate::bench::machine::Machine::detect())?,
                )?),
                None => None,
            };
            let monitor = if a.monitor && std::io::IsTerminal::is_terminal(&std::io::stdout()) {
                if process {
                    // the worker processes store into this process's snapshot: one mapping they all map
                    anyhow::Context::context(
                        crate::runtime::process::live_map::share(),
                        "--monitor",
                    )?;
                }
                Some(crate::cli::monitor::BenchMonitor::start(
                    crate::cli::monitor::BenchPlan {
                        title: format!(
                            "bench min-ts: {} configurations, {} rounds",
                            opts.targets.len(),
                            opts.rounds
                        ),
                        labels: opts.targets.iter().map(ToString::to_string).collect(),
                        depths: opts
                            .targets
                            .iter()
                            .map(|t| match t.policy() {
                                crate::runtime::Policy::Chained => 0,
                                crate::runtime::Policy::Pipelined => 3,
                            })
                            .collect(),
                        rounds: opts.rounds,
                    },
                )?)
            } else {
                None
            };
            let bar = match monitor {
                Some(_) => indicatif::ProgressBar::hidden(),
                None => spinner(),
            };
            let mut hlog = a.hlog.as_ref().map(|_| crate::export::hlog::Rounds::new());
            let report = crate::bench::min_ts::run_min_ts_logged(
                &opts,
                |line| {
                    bar.set_message(line.to_string());
                    if let Some(m) = &monitor {
                        m.line(line);
                    }
                },
                hlog.as_mut(),
            );
            // the terminal back before anything is printed
            drop(monitor);
            let report = report?;
            bar.finish_and_clear();
            if let (Some(p), Some(h)) = (&a.hlog, &hlog) {
                let what = format!(
                    "bench min-ts: {} configurations, {} rounds, seed {}",
                    opts.targets.len(),
                    opts.rounds,
                    report.rounds.seed
                );
                set.add(p, &crate::cli::output::bench_hlog(h, &what)?)
                    .context("--hlog")?;
            }
            match &a.out {
                Some(dir) => {
                    let files = crate::plot::bench::write_outputs(&report, dir, set)?;
                    for f in files {
                        eprintln!("wrote {}", f.display());
                    }
                }
                None => set.commit()?,
            }
            let mut v = serde_json::to_value(&report)?;
            let cmp = baseline
                .as_ref()
                .map(|b| crate::bench::compare::compare(crate::bench::compare::MIN_TS, b, &v));
            if a.json {
                if let Some(c) = &cmp {
                    v["compare"] = serde_json::to_value(c)?;
                }
                outln!("{}", serde_json::to_string_pretty(&v)?)?;
            } else {
                out!("{}", report.table(a.verbose))?;
                if let Some(c) = &cmp {
                    out!("{}", c.table())?;
                }
            }
            Ok(())
        }
        BenchCommand::Wakeup(a) => {
            let samples = a.samples.unwrap_or(10_000);
            OutOfRange::test(
                "--samples ",
                samples,
                "",
                Bound::Within(10u32.into(), 10_000_000u32.into()),
                "",
            )?;
            let period_s = a.period.unwrap_or(200e-6);
            let period_ns = seconds_to_ns("--period", period_s)?;
            crate::bench::wakeup::check_run_length(samples, period_s)?;
            let allowed = crate::runtime::host::cores::allowed_cores();
            let core = match a.core {
                Some(c) if !allowed.contains(&c) => {
                    bail!("--core {c} is not a core this process may run on (allowed: {allowed:?})")
                }
                Some(c) => c,
                None => *allowed.last().expect("at least one allowed core"),
            };
            let fifo = check_harden(a.harden)?;
            let r = crate::bench::wakeup::run_with_cyclictest_json(
                a.cyclictest_json.as_deref(),
                samples,
                period_ns,
                Some(core),
                fifo,
            )?;
            if a.json {
                outln!("{}", serde_json::to_string_pretty(&r)?)?;
            } else {
                out!("{}", r.table())?;
            }
            Ok(())
        }
    }
}
