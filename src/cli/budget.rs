//! `deltaloop budget`: one period broken down (node compute, link hops, clock and spin overhead, slack) per
//! placement and policy at a chosen sampling time; a synthetic-load sweep showing where spreading the
//! boards over cores beats the sequential loop; and the projection onto the paper's T800 boards.

use anyhow::{bail, Context, Result};
use clap::Args;
use deltaloop_channels::LinkKind;
use deltaloop_number::{cut, Bound, OutOfRange};

use crate::bench::budget::{budget_rounds, clock_read_ns, sweep, t800_projections, BudgetReport};
use crate::bench::search::SearchSpec;
use crate::cli::flags::{check_run_length, node_index, parse_ns, LoopArgs};

/// Flags of `deltaloop budget`.
#[derive(Debug, Args, Clone, Default)]
pub struct BudgetArgs {
    /// Sampling period of the breakdown, seconds (default 20e-6).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub ts: Option<f64>,
    /// Periods of each breakdown run, in every round (default 50000: 1 s at the default Ts).
    #[arg(long, value_name = "N")]
    pub cycles: Option<u64>,
    /// The loops measured and how their threads run.
    #[command(flatten)]
    pub loops: LoopArgs,
    /// Thread or process isolation, or both side by side.
    #[command(flatten)]
    pub isolation: crate::cli::bench::IsolationArgs,
    /// Link kind of all links: rtrb, mpsc, crossbeam, arrayqueue, memfd (default rtrb).
    #[arg(long, value_name = "KIND")]
    pub link: Option<LinkKind>,
    /// Load sweep: NODE=NS,NS,... (e.g. control=0,1000,2000,4000,8000): the shortest Ts of every placement
    /// and policy (and the plain loop) at each load, found by the min-Ts search.
    #[arg(long, value_name = "NODE=NS,...")]
    pub sweep_load: Option<String>,
    /// Periods of each sweep search's final run (default 100000; steering probes use a fifth).
    #[arg(long, value_name = "N")]
    pub sweep_cycles: Option<u64>,
    /// Miss-ratio threshold of the sweep's searches, in [0, 1) (default 1e-3).
    #[arg(long, value_name = "RATIO", allow_negative_numbers = true)]
    pub miss_ratio: Option<f64>,
    /// Rounds of the breakdown runs, every configuration once per round in a shuffled order, in [1, 100]
    /// (default 40, about 5.6 s a round for the default five configurations): the figures are medians
    /// over rounds with order-statistic intervals ([14th, 27th] of 40, 96.2 % coverage of the median).
    #[arg(long, value_name = "N")]
    pub rounds: Option<usize>,
    /// The seed of the rounds' orders (default: from the clock).
    #[arg(long, value_name = "SEED")]
    pub seed: Option<u64>,
    /// Compare each figure with a saved `budget --json` run of this machine (change, interval, verdict);
    /// warns when the two runs' host states or host speeds differ (then read the `*_over_step_probe`
    /// figures).
    #[arg(long, value_name = "BASE.json")]
    pub compare: Option<std::path::PathBuf>,
    /// Skip the breakdown runs (only the sweep and the projection).
    #[arg(long)]
    pub no_breakdown: bool,
    /// Write the latency histograms of every breakdown run (end-to-end, each node, each link, each
    /// worker's release jitter) as HdrHistogram's interval log, tags CONFIGURATION_rROUND_HISTOGRAM, an
    /// interval per second (docs/looking-at-a-run.md).
    #[arg(long, value_name = "FILE")]
    pub hlog: Option<std::path::PathBuf>,
    /// `--timeline` of one run (docs/looking-at-a-run.md).
    #[command(flatten)]
    pub timeline: crate::cli::timeline::BudgetTimelineArgs,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
}

/// Parses `--sweep-load NODE=V1,V2,...`.
///
/// # Errors
/// A malformed value, naming it.
pub fn parse_sweep(s: &str) -> Result<(usize, Vec<u64>)> {
    let (node, vals) = s
        .split_once('=')
        .with_context(|| format!("--sweep-load '{}' is not NODE=NS,NS,...", cut(s)))?;
    let i = node_index("--sweep-load", s, node)?;
    let v: Vec<u64> = vals
        .split(',')
        .map(|x| parse_ns("--sweep-load", s, x))
        .collect::<Result<_>>()?;
    if v.is_empty() {
        bail!("--sweep-load '{}' has no values", cut(s));
    }
    Ok((i, v))
}

/// Runs `deltaloop budget`.
pub fn run(a: &BudgetArgs) -> Result<()> {
    let ts = a.ts.unwrap_or(20e-6);
    let ts_ns = crate::cli::flags::seconds_to_ns("--ts", ts)?;
    let cycles = a.cycles.unwrap_or(crate::bench::budget::DEFAULT_CYCLES);
    check_run_length("--cycles", cycles, "--ts", ts_ns)?;
    let miss_ratio = a.miss_ratio.unwrap_or(1e-3);
    OutOfRange::test(
        "--miss-ratio ",
        miss_ratio,
        "",
        Bound::AtLeastBelow(0.0.into(), 1.0.into()),
        "",
    )?;
    let link = a.link.unwrap_or(LinkKind::Rtrb);
    let rounds = a.rounds.unwrap_or(crate::bench::budget::DEFAULT_ROUNDS);
    OutOfRange::test(
        "--rounds ",
        rounds,
        "",
        Bound::Within(1u32.into(), crate::bench::rounds::MAX_ROUNDS.into()),
        "",
    )?;
    let seed = a.seed.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_nanos() as u64)
    });
    let loops = a.loops.check()?;
    let sweep_spec = a.sweep_load.as_deref().map(parse_sweep).transpose()?;
    let sweep_cycles = a.sweep_cycles.unwrap_or(100_000);
    check_run_length("--sweep-cycles", sweep_cycles, "--ts", ts_ns)?;
    let replay = loops.setup.replay.as_ref();
    if let Some(r) = replay {
        r.check_covers(cycles)?;
        if sweep_spec.is_some() {
            r.check_covers(sweep_cycles)?;
        }
    }
    let baseline = match &a.compare {
        Some(p) => Some(crate::bench::compare::load(
            p,
            crate::bench::compare::BUDGET,
            &serde_json::to_value(crate::bench::machine::Machine::detect())?,
        )?),
        None => None,
    };
    let isolations = a.isolation.check()?;
    let targets = crate::cli::bench::with_isolations(loops.targets(&[link]), &isolations);
    if crate::cli::bench::has_process(&isolations) {
        // what a process run's records do not carry yet, refused by name before anything runs
        if let Some(p) = &a.timeline.timeline {
            if !isolations.contains(&(crate::runtime::Isolation::Thread, None)) {
                bail!(
                    "--timeline {} is not with --isolations process yet (give thread among the \
                     isolations: the timeline's run is a thread-isolation run)",
                    p.display()
                );
            }
        }
    }
    let mut outputs = crate::files::OutputSet::new();
    if let Some(p) = &a.hlog {
        if a.no_breakdown {
            bail!(
                "--hlog {}: --no-breakdown runs no breakdown, and the histograms logged are the breakdown \
                 runs'",
                p.display()
            );
        }
        let mut ins = Vec::new();
        if let Some(c) = &a.compare {
            ins.push(("--compare", c.clone()));
        }
        if let Some(crate::runtime::capture::counts_replay::PlantSource::Replay(f)) = &a.loops.plant
        {
            ins.push(("--plant replay:", f.clone()));
        }
        crate::cli::output::check_bench_hlog(p, Vec::new(), &ins)?;
    }
    let timeline = {
        let mut ins = Vec::new();
        if let Some(c) = &a.compare {
            ins.push(("--compare", c.clone()));
        }
        if let Some(crate::runtime::capture::counts_replay::PlantSource::Replay(f)) = &a.loops.plant
        {
            ins.push(("--plant replay:", f.clone()));
        }
        let outs: Vec<_> = a.hlog.iter().map(|p| ("--hlog", p.clone())).collect();
        a.timeline.check(&targets, cycles, outs, &ins)?
    };
    let mut hlog = a.hlog.as_ref().map(|_| crate::export::hlog::Rounds::new());
    let bar = crate::cli::flags::spinner();
    let clock = clock_read_ns(1_000_000);
    let mut budgets = Vec::new();
    let mut states = None;
    let mut over_plain = Default::default();
    let mut process_over_thread = Default::default();
    if !a.no_breakdown {
        let out = budget_rounds(
            &targets,
            ts_ns,
            cycles,
            &loops.setup,
            clock,
            rounds,
            seed,
            200_000_000,
            |l| bar.set_message(l.to_string()),
            hlog.as_mut(),
        )?;
        budgets = out.rows;
        states = Some(out.host_states);
        over_plain = out.over_plain;
        process_over_thread = out.process_over_thread;
    }
    let sweep_rows = match sweep_spec {
        Some((i, values)) => Some(sweep(
            &targets,
            i,
            &values,
            &SearchSpec {
                start_ns: 10_000,
                min_ns: 200,
                max_ns: 1_000_000,
                resolution: 0.05,
                miss_ratio,
                cycles: sweep_cycles,
                coarse_cycles: (sweep_cycles / 5).max(100),
                coarse_max_ns: 500_000_000,
                max_full_runs: crate::bench::search::MAX_FULL_RUNS,
                full_max_ns: u64::MAX,
            },
            &loops.setup,
            |l| bar.set_message(l.to_string()),
        )?),
        None => None,
    };
    if let Some(t) = &timeline {
        bar.set_message("--timeline: one more run");
        a.timeline
            .run_and_stage(t, ts_ns, cycles, &loops.setup, &mut outputs)?;
    }
    bar.finish_and_clear();
    if let (Some(p), Some(h)) = (&a.hlog, &hlog) {
        let what = format!(
            "budget: {} configurations, {rounds} rounds, seed {seed}, Ts = {ts_ns} ns, {cycles} periods",
            targets.len()
        );
        outputs
            .add(p, &crate::cli::output::bench_hlog(h, &what)?)
            .context("--hlog")?;
    }
    outputs.commit()?;
    let report = BudgetReport {
        plant: crate::bench::min_ts::plant_name(replay),
        machine: crate::bench::machine::Machine::detect(),
        build: crate::bench::compare::BuildInfo::detect(),
        budgets,
        rounds: crate::bench::budget::BudgetRoundsInfo::new(rounds, seed),
        host_states: states,
        critical_path_p50_over_plain: over_plain,
        process_over_thread,
        sweep: sweep_rows,
        flop_table: crate::bench::t800::FLOP_TABLE.to_vec(),
        link_bytes: crate::bench::t800::link_bytes().to_vec(),
        frame_sizes: crate::bench::floor::frame_sizes().to_vec(),
        pingpong_by_frame_bytes: {
            let cores = crate::runtime::host::cores::allowed_cores();
            crate::bench::floor::pingpong_by_frame_size(
                crate::bench::budget::FLOOR_SAMPLES,
                (cores[0], *cores.last().unwrap_or(&cores[0])),
            )
        },
        t800: t800_projections(),
    };
    let mut v = serde_json::to_value(&report)?;
    let cmp = baseline
        .as_ref()
        .map(|b| crate::bench::compare::compare(crate::bench::compare::BUDGET, b, &v));
    if a.json {
        if let Some(c) = &cmp {
            v["compare"] = serde_json::to_value(c)?;
        }
        outln!("{}", serde_json::to_string_pretty(&v)?)?;
    } else {
        out!("{}", report.table())?;
        if let Some(c) = &cmp {
            out!("{}", c.table())?;
        }
    }
    Ok(())
}
