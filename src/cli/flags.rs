//! The flags `deltaloop bench min-ts` and `deltaloop budget` share: which loops they measure (placements,
//! policies, the plain baseline, where the encoder counts come from) and how the measured threads run
//! (synthetic load, SCHED_FIFO, the wait); and the checks of flags that several commands take (`--load-ns`,
//! `--harden`, run lengths, seconds to nanoseconds) and their progress spinner.

use anyhow::{bail, Context, Result};
use clap::Args;
use deltaloop_channels::LinkKind;
use deltaloop_number::{cut, short, Bound, Number, OutOfRange};
use indicatif::{ProgressBar, ProgressStyle};

use crate::bench::probe::{RunSetup, Target};
use crate::runtime::capture::counts_replay::{PlantSource, Replay};
use crate::runtime::time::wait::{Wait, WaitMode};
use crate::runtime::{Placement, Policy};

/// The loops to measure and how their threads run (flattened into `bench min-ts` and `budget`).
#[derive(Debug, Args, Clone, Default)]
pub struct LoopArgs {
    /// Placements, comma-separated presets or specs (default io-control,split).
    #[arg(long, value_name = "P,...", value_delimiter = ',')]
    pub placements: Vec<String>,
    /// Real-time policies, comma-separated: chained, pipelined (default both).
    #[arg(long, value_name = "POLICY,...", value_delimiter = ',')]
    pub policies: Vec<Policy>,
    /// Leave out the sequential plain-loop baseline (one pinned core, no links).
    #[arg(long)]
    pub no_plain: bool,
    /// Synthetic load added to a node's step, NODE=NS (plant, encoder, control, dac; e.g. control=2000),
    /// ns; repeatable.
    #[arg(long = "load-ns", value_name = "NODE=NS")]
    pub load_ns: Vec<String>,
    /// Try mlockall and SCHED_FIFO (priority 1-99, default 50) for every spinning thread. Note: spinning
    /// FIFO threads on all cores starve other work, and the kernel's RT throttling
    /// (/proc/sys/kernel/sched_rt_runtime_us) pauses them for the rest of each second after 0.95 s.
    #[arg(long, value_name = "PRIO", num_args = 0..=1, default_missing_value = "50")]
    pub harden: Option<i32>,
    /// How released threads wait.
    #[command(flatten)]
    pub wait: WaitArgs,
    /// Where the encoder counts come from: sim (the simulated robot, default) or replay:FILE, the counts of a
    /// recorded lockstep trace (`deltaloop run --mode lockstep --trace FILE`) at each release: controller-only
    /// (the runtime's placements only; the plain loop is left out).
    #[arg(long, value_name = "sim|replay:FILE")]
    pub plant: Option<PlantSource>,
}

/// `--wait` and `--wait-margin-us`: how released threads wait for their releases (flattened into `run` and
/// [`LoopArgs`]).
#[derive(Debug, Args, Clone, Default)]
pub struct WaitArgs {
    /// How the workers wait between periods: spin (default), sleep (absolute clock_nanosleep) or hybrid
    /// (sleep to a margin before the instant, spin the rest). Every worker waits so: for its release, the
    /// plant's once its D/A values are latched, a chained board before its period's release. A sleeping
    /// wait keeps SCHED_FIFO workers from the kernel's RT throttling (the main job waits hybrid).
    #[arg(long, value_name = "MODE")]
    pub wait: Option<WaitMode>,
    /// The hybrid wait's margin, us (default: measured at the start, the p99 wake-up lateness of sleeps one
    /// period apart plus 5 us, on a thread scheduled as the workers will be).
    #[arg(long, value_name = "US", allow_negative_numbers = true)]
    pub wait_margin_us: Option<f64>,
}

/// [`LoopArgs`] checked.
#[derive(Debug)]
pub struct Loops {
    /// Placements (presets or specs), each of which parses.
    pub placements: Vec<String>,
    /// Real-time policies.
    pub policies: Vec<Policy>,
    /// How they run: synthetic load, SCHED_FIFO priority (1..=99) if asked for, the wait, and the recorded
    /// counts of `--plant replay:FILE` if given.
    pub setup: RunSetup,
    /// Whether the sequential plain loop is measured too (not with `--no-plain`, nor with a replay).
    pub plain: bool,
}

impl LoopArgs {
    /// The flags checked; a hybrid wait with no margin given measures it now.
    ///
    /// # Errors
    /// A placement that does not parse, a bad `--load-ns` item, a `--harden` priority outside 1..=99, a wait
    /// margin outside [0, 1e6] us, or a replay file that cannot be used: the message names the value.
    pub fn check(&self) -> Result<Loops> {
        let (placements, policies) = two_core_targets(&self.placements, &self.policies)?;
        let load_ns = parse_loads(&self.load_ns)?;
        let replay = load_replay(self.plant.as_ref())?;
        let harden = check_harden(self.harden)?;
        let wait = wait_from_flags(self.wait.wait, self.wait.wait_margin_us, harden)?;
        Ok(Loops {
            plain: !self.no_plain && replay.is_none(),
            placements,
            policies,
            setup: RunSetup {
                load_ns,
                harden,
                wait,
                replay,
                worker_exe: None,
            },
        })
    }
}

impl Loops {
    /// Every placement, policy and link kind (in that nesting order), then the plain loop if measured.
    pub fn targets(&self, links: &[LinkKind]) -> Vec<Target> {
        let mut targets = Vec::new();
        for p in &self.placements {
            for &policy in &self.policies {
                for &link in links {
                    targets.push(Target::threaded(p, policy, link));
                }
            }
        }
        if self.plain {
            targets.push(Target::Plain);
        }
        targets
    }
}

/// The placements and policies to measure: the 2-core presets and both real-time policies unless given;
/// every placement is checked.
///
/// # Errors
/// A placement that does not parse, naming it.
pub fn two_core_targets(
    placements: &[String],
    policies: &[Policy],
) -> Result<(Vec<String>, Vec<Policy>)> {
    let placements = if placements.is_empty() {
        vec!["io-control".to_string(), "split".to_string()]
    } else {
        placements.to_vec()
    };
    for p in &placements {
        // the placement's error echoes the spec (cut)
        Placement::parse(p).context("--placements")?;
    }
    let policies = if policies.is_empty() {
        vec![Policy::Chained, Policy::Pipelined]
    } else {
        policies.to_vec()
    };
    Ok((placements, policies))
}

/// Loads a `--plant replay:FILE` for the benchmarks (the main job's robot and encoder).
///
/// # Errors
/// The file cannot be used: the message names it, and the line, column and value.
pub fn load_replay(src: Option<&PlantSource>) -> Result<Option<Replay>> {
    let Some(src) = src else {
        return Ok(None);
    };
    let built = crate::scenario::Scenario::default().build(false, None)?;
    src.load(built.nodes.plant.params()).context("--plant")
}

/// The wait the `--wait` and `--wait-margin-us` flags ask for; a hybrid wait with no margin given measures
/// it now (the p99 lateness of absolute sleeps 50 us apart plus 5 us, on a thread at SCHED_FIFO `fifo`
/// when the measured threads will run so).
///
/// # Errors
/// A margin that is not finite or outside [0, 1e6] us.
pub fn wait_from_flags(
    mode: Option<WaitMode>,
    margin_us: Option<f64>,
    fifo: Option<i32>,
) -> Result<Wait> {
    let l = crate::scenario::LoopSection {
        wait: mode.unwrap_or_default(),
        wait_margin_us: margin_us,
        ..crate::scenario::LoopSection::default()
    };
    l.check_wait_margin(&|_| "--wait-margin-us ".to_string())?;
    // the margin is measured at the default scenario's 50 us: these commands sweep or set their own
    // periods, and the wake-up lateness is the machine's more than the period's
    Ok(l.wait(50_000, fifo)?)
}

/// A time flag in seconds as whole ns, checked against [1e-7, 1] s.
///
/// # Errors
/// A value that is not finite or outside the range, naming the flag, the value and the bound.
pub fn seconds_to_ns(flag: &str, v: f64) -> Result<u64> {
    OutOfRange::test(
        format!("{flag} "),
        v,
        " s",
        Bound::Within(1e-7.into(), 1.0.into()),
        " s",
    )?;
    Ok(deltaloop_number::seconds_to_ns(v))
}

pub(crate) const NODES: [&str; 4] = ["plant", "encoder", "control", "dac"];

pub(crate) fn node_index(flag: &str, item: &str, name: &str) -> Result<usize> {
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

pub(crate) fn parse_ns(flag: &str, item: &str, v: &str) -> Result<u64> {
    let ns = v.trim().parse::<u64>().with_context(|| {
        format!(
            "{flag} '{}': '{}' is not a whole number of ns >= 0",
            cut(item),
            cut(v.trim())
        )
    })?;
    OutOfRange::test(
        format!("{flag} '{}': a node's load of ", cut(item)),
        ns,
        " ns",
        Bound::AtMost(crate::scenario::MAX_LOAD_NS.into()),
        " ns (10 ms)",
    )?;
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

/// A run length flag within [100, [`crate::scenario::MAX_CYCLES`]] periods (`bench min-ts` and `budget`),
/// whose run at `period_ns` (the longest period it runs at) lasts at most [`crate::bench::MAX_RUN_S`]:
/// each flag within its own bound, `--cycles 1e9` at a 50 us period was a run of 14 h.
///
/// # Errors
/// Out of either bound, naming the flags, the values and the bound.
pub fn check_run_length(flag: &str, cycles: u64, period_flag: &str, period_ns: u64) -> Result<()> {
    let max = crate::scenario::MAX_CYCLES;
    // the bound in exponent form (1e9): the cycles as written
    OutOfRange::test(
        format!("{flag} "),
        cycles,
        "",
        Bound::Within(100u32.into(), Number::Real(max as f64)),
        " (periods of one run)",
    )?;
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

/// Checks a `--harden` priority.
///
/// # Errors
/// A priority outside 1..=99.
pub fn check_harden(p: Option<i32>) -> Result<Option<i32>> {
    if let Some(p) = p {
        OutOfRange::test(
            "--harden ",
            p,
            "",
            Bound::Within(1i32.into(), 99i32.into()),
            " (the SCHED_FIFO priorities)",
        )?;
    }
    Ok(p)
}

/// A spinner showing the latest line.
pub fn spinner() -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}")
            .expect("constant template"),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    bar
}
