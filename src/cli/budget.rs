//! `deltaloop budget`: one period broken down (node compute, link hops, clock and spin overhead, slack) per
//! placement and policy at a chosen sampling time; a synthetic-load sweep showing where spreading the
//! boards over cores beats the sequential loop; and the projection onto the paper's T800 boards.

use anyhow::{bail, Context, Result};
use clap::Args;
use deltaloop_channels::LinkKind;
use deltaloop_nodes::number::{cut, short};

use crate::bench::budget::{budget_row, clock_read_ns, sweep, t800_projections, BudgetReport};
use crate::bench::search::SearchSpec;
use crate::cli::loops::LoopArgs;

/// Flags of `deltaloop budget`.
#[derive(Debug, Args, Clone, Default)]
pub struct BudgetArgs {
    /// Sampling period of the breakdown, seconds (default 20e-6).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub ts: Option<f64>,
    /// Periods of each breakdown run (default 200000).
    #[arg(long, value_name = "N")]
    pub cycles: Option<u64>,
    /// The loops measured and how their threads run.
    #[command(flatten)]
    pub loops: LoopArgs,
    /// Link kind of all links: rtrb, mpsc, crossbeam, arrayqueue (default rtrb).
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
    /// Skip the breakdown runs (only the sweep and the projection).
    #[arg(long)]
    pub no_breakdown: bool,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    pub json: bool,
}

const NODES: [&str; 4] = ["plant", "encoder", "control", "dac"];

fn node_index(flag: &str, item: &str, name: &str) -> Result<usize> {
    NODES
        .iter()
        .position(|n| *n == name.trim())
        .with_context(|| {
            format!(
                "{flag} '{}': unknown node '{}' (plant, encoder, control, dac)",
                cut(item),
                cut(name.trim())
            )
        })
}

fn parse_ns(flag: &str, item: &str, v: &str) -> Result<u64> {
    let ns = v.trim().parse::<u64>().with_context(|| {
        format!(
            "{flag} '{}': '{}' is not a whole number of ns >= 0",
            cut(item),
            cut(v.trim())
        )
    })?;
    if ns > crate::scenario::MAX_LOAD_NS {
        bail!(
            "{flag} '{}': {ns} ns is out of range: a node's load is at most {} ns (10 ms)",
            cut(item),
            crate::scenario::MAX_LOAD_NS
        );
    }
    Ok(ns)
}

/// Parses `--load-ns` items into per-node loads (plant, encoder, control, dac), ns.
///
/// # Errors
/// An item that is not NODE=NS, naming it.
pub fn parse_loads(items: &[String]) -> Result<[u64; 4]> {
    let mut load = [0u64; 4];
    let mut given: [Option<&str>; 4] = [None; 4];
    for item in items {
        let (node, ns) = item
            .split_once('=')
            .with_context(|| format!("--load-ns '{}' is not NODE=NS", cut(item)))?;
        let i = node_index("--load-ns", item, node)?;
        if let Some(first) = given[i] {
            bail!(
                "--load-ns '{}': {} is already loaded by '{}' (one --load-ns per node)",
                cut(item),
                NODES[i],
                cut(first)
            );
        }
        given[i] = Some(item);
        load[i] = parse_ns("--load-ns", item, ns)?;
    }
    Ok(load)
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

/// A run length flag within [100, [`crate::scenario::MAX_CYCLES`]] periods (`bench min-ts` and `budget`),
/// whose run at `period_ns` (the longest period it runs at) lasts at most [`crate::bench::MAX_RUN_S`]:
/// each flag within its own bound, `--cycles 1e9` at a 50 us period was a run of 14 h.
///
/// # Errors
/// Out of either bound, naming the flags, the values and the bound.
pub fn check_run_length(flag: &str, cycles: u64, period_flag: &str, period_ns: u64) -> Result<()> {
    let max = crate::scenario::MAX_CYCLES;
    if !(100..=max).contains(&cycles) {
        bail!("{flag} {cycles} is out of range: it must be within [100, {max:e}] (periods of one run)");
    }
    let max_s = crate::bench::MAX_RUN_S;
    let run_s = cycles as f64 * period_ns as f64 * 1e-9;
    if run_s > max_s {
        bail!(
            "{flag} {cycles} at {period_flag} {} s is a run of {} s: it must be at most {max_s} s (1 h); \
             fewer periods or a shorter period",
            short(period_ns as f64 * 1e-9),
            short(run_s)
        );
    }
    Ok(())
}

/// Runs `deltaloop budget`.
pub fn run(a: &BudgetArgs) -> Result<()> {
    let ts = a.ts.unwrap_or(20e-6);
    let ts_ns = crate::cli::loops::seconds_to_ns("--ts", ts)?;
    let cycles = a.cycles.unwrap_or(200_000);
    check_run_length("--cycles", cycles, "--ts", ts_ns)?;
    let miss_ratio = a.miss_ratio.unwrap_or(1e-3);
    if !(miss_ratio.is_finite() && (0.0..1.0).contains(&miss_ratio)) {
        bail!(
            "--miss-ratio {} is out of range: it must be within [0, 1)",
            short(miss_ratio)
        );
    }
    let link = a.link.unwrap_or(LinkKind::Rtrb);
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
    let targets = loops.targets(&[link]);
    let bar = super::bench::spinner();
    let clock = clock_read_ns(1_000_000);
    let mut budgets = Vec::new();
    if !a.no_breakdown {
        for t in &targets {
            bar.set_message(format!("budget: {t} at {:.3} us", ts * 1e6));
            budgets.push(budget_row(t, ts_ns, cycles, &loops.setup, clock)?);
        }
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
            },
            &loops.setup,
            |l| bar.set_message(l.to_string()),
        )?),
        None => None,
    };
    bar.finish_and_clear();
    let report = BudgetReport {
        plant: crate::bench::min_ts::plant_name(replay),
        machine: crate::bench::machine::Machine::detect(),
        budgets,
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
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        out!("{}", report.table())?;
    }
    Ok(())
}
