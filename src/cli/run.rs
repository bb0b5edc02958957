//! `deltaloop run`: the partitioned loop against the simulated DELTA robot.

use crate::cli::flags::WaitArgs;
use std::path::PathBuf;

use crate::cli::output::{check_trace_and_out, interrupt_flag, stage_trace_and_out, OutputPaths};

use anyhow::{bail, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use deltaloop_channels::LinkKind;
use deltaloop_nodes::design::Scheme;
use deltaloop_sim::delta::Configuration;

use crate::runtime::{Mode, Overrun, Policy, RunReport};
use crate::scenario::Scenario;

/// The SCHED_FIFO priority the main job asks for (as `--harden` does by default).
pub const MAIN_JOB_FIFO_PRIORITY: i32 = 50;

/// Flags of `deltaloop run`. Flags override the scenario file; the scenario's defaults are the main job.
#[derive(Debug, Args, Default, Clone)]
pub struct RunArgs {
    /// Scenario file (TOML; see scenarios/). Without it: the built-in main-job scenario.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// lockstep (virtual time, deterministic) or realtime (wall clock; the workers wait as --wait says).
    #[arg(long, value_name = "MODE")]
    pub mode: Option<Mode>,
    /// Real-time policy: chained (encoder -> control -> dac inside one period) or pipelined (one period per board).
    #[arg(long, value_name = "POLICY")]
    pub policy: Option<Policy>,
    /// After a stall (the OS or the host took a core away): catch-up runs every late period back to back
    /// (default), skip goes straight to the current period and counts the skipped ones as misses.
    #[arg(long, value_name = "OVERRUN")]
    pub overrun: Option<Overrun>,
    /// How the released workers wait.
    #[command(flatten)]
    pub wait: WaitArgs,
    /// Placement: sequential, io-control, split, or a spec such as plant+encoder+dac/control@1. With
    /// --isolation process, a worker on another host takes %host=ADDR:PORT after its core
    /// (control@1%host=10.0.0.2:7000), served there by `deltaloop worker --listen ADDR:PORT`.
    #[arg(long, value_name = "P")]
    pub placement: Option<String>,
    /// Sampling period, seconds (default 50e-6).
    #[arg(long, value_name = "SECONDS")]
    pub ts: Option<f64>,
    /// Periods to run (default: 2 s of loop time).
    #[arg(long, value_name = "N", conflicts_with = "duration")]
    pub cycles: Option<u64>,
    /// Run length in seconds of loop time, instead of --cycles (default 2).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Link kind: rtrb (lock-free SPSC ring), mpsc (std::sync::mpsc), crossbeam, arrayqueue, memfd (an
    /// SPSC ring with rtrb's protocol in a memfd_create mapping: the link between processes, here between
    /// threads).
    #[arg(long, value_name = "KIND")]
    pub link: Option<LinkKind>,
    /// Capacity of each link, frames (default 64).
    #[arg(long, value_name = "FRAMES")]
    pub link_capacity: Option<usize>,
    /// Where the workers run: thread (every worker a thread of this process, the default) or process
    /// (every worker a process of its own, deltaloop started again; a sequential placement is one worker
    /// process).
    #[arg(long, value_name = "ISOLATION")]
    pub isolation: Option<crate::runtime::Isolation>,
    /// The links between worker processes: memfd (an SPSC ring in a memfd_create mapping the workers
    /// inherit, the default) or udp (one frame per datagram on 127.0.0.1, the sockets bound by this
    /// process and inherited; real time only, with --wait hybrid or sleep; what the network lost is
    /// counted and a missed sample). iceoryx2, measured beside them in channels/, allocates on every
    /// send and is refused here. With --isolation process only: --link names the kind inside a process.
    #[arg(long, value_name = "KIND")]
    pub process_link: Option<deltaloop_channels::ProcessLinkKind>,
    /// The bound on every wait for a worker on another host (a placement entry NODES@CORE%host=ADDR:PORT,
    /// served by `deltaloop worker --listen ADDR:PORT` there): the connection, the handshake, each message
    /// of the control channel during the run, seconds (default 5; loop.peer_timeout_s).
    #[arg(long, value_name = "S")]
    pub peer_timeout: Option<f64>,
    /// DELTA parameter file overriding the built-in LIRMM set.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The sole-arm configuration (one motor with its arm, no coupling) instead of the whole robot.
    #[arg(long)]
    pub sole_arm: bool,
    /// Control scheme of all joints: pppi, ppi or pid (designed for the scenario's wn and zeta).
    #[arg(long, value_name = "SCHEME")]
    pub scheme: Option<Scheme>,
    /// Disturbance rejection factor XR of the P-P-PI design (paper: 10 at 0.3 ms, 15 at 0.2 ms, 18 at 0.16 ms).
    #[arg(long, value_name = "XR")]
    pub xr: Option<f64>,
    /// Feedforward: none, friction, velocity (velocity + acceleration), all (both), as the paper's labels 1-4.
    #[arg(long, value_name = "FF")]
    pub feedforward: Option<FeedforwardSet>,
    /// RK4 substeps of the plant per period (default 1).
    #[arg(long, value_name = "N")]
    pub substeps: Option<u32>,
    /// Time without a fresh command before the D/A board writes zero, ms (default 20).
    #[arg(long, value_name = "MS")]
    pub watchdog_ms: Option<f64>,
    /// The D/A board's watchdog as a count of periods instead (the older form; replaces --watchdog-ms).
    #[arg(long, value_name = "PERIODS")]
    pub watchdog: Option<u32>,
    /// Time without a new D/A value before the simulated drive disables its output, ms (default 100; 0: none).
    #[arg(long, value_name = "MS")]
    pub drive_watchdog_ms: Option<f64>,
    /// Inject a fault: KIND:NODE@PERIOD, then :ARG where the kind takes one, e.g. stall:control@1000:5ms,
    /// panic:dac@500, nan:encoder@800, drop:control@300, duplicate:plant@300, freeze:encoder@2000 (or
    /// freeze:encoder@2000:10ms), bitflip:encoder@2000:12, and with --isolation process in real time
    /// kill:control@20000 (SIGKILL) or hang:control@20000 (SIGSTOP) to the worker process that runs the
    /// node; repeatable, added to the scenario's faults.inject (docs/faults.md).
    #[arg(long = "inject", value_name = "KIND:NODE@PERIOD[:ARG]")]
    pub inject: Vec<String>,
    /// Following error allowed per unit of reference velocity, s (LinuxCNC's FERROR / max velocity;
    /// default 0.1): the trip limit is clamp(ferror * |v_ref|, min-ferror, max-ferror).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub ferror: Option<f64>,
    /// The following-error limit at standstill, counts (LinuxCNC's MIN_FERROR; default 2000).
    #[arg(long, value_name = "COUNTS", allow_negative_numbers = true)]
    pub min_ferror: Option<f64>,
    /// The largest following-error limit, counts (default 20000).
    #[arg(long, value_name = "COUNTS", allow_negative_numbers = true)]
    pub max_ferror: Option<f64>,
    /// The motor's top speed for the counter-jump check, rad/s (default: the drive's current-limited
    /// torque over its viscous friction).
    #[arg(long, value_name = "RAD_S", allow_negative_numbers = true)]
    pub max_motor_speed: Option<f64>,
    /// Synthetic load added to a node's step, e.g. control=2000 (ns); repeatable.
    #[arg(long = "load-ns", value_name = "NODE=NS")]
    pub load_ns: Vec<String>,
    /// Write the per-period trace (references, positions, commands): CSV, or MCAP for a FILE.mcap
    /// (Foxglove, PlotJuggler; docs/looking-at-a-run.md).
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
    /// The trace's format whatever its extension: csv or mcap (default: by the extension, .csv or .mcap).
    #[arg(long, value_name = "FORMAT", requires = "trace")]
    pub trace_format: Option<crate::cli::output::TraceFormat>,
    /// Write the run's latency histograms (end-to-end, each node, each link, each worker's release
    /// jitter) as HdrHistogram's interval log, for HistogramLogAnalyzer or hdr-plot: an interval per second.
    #[arg(long, value_name = "FILE")]
    pub hlog: Option<PathBuf>,
    /// `--timeline` and the flight recorder's `--break-*` (docs/looking-at-a-run.md).
    #[command(flatten)]
    pub timeline: crate::cli::timeline::TimelineArgs,
    /// Where the encoder counts come from: sim (the simulated robot, default) or replay:FILE, the counts of a
    /// recorded lockstep trace (a --trace CSV) at each release: controller-only.
    #[arg(long, value_name = "sim|replay:FILE")]
    pub plant: Option<crate::runtime::capture::counts_replay::PlantSource>,
    /// Write report.json, trace.csv and tracking.svg (tracking error against time) into this folder
    /// (created if needed). The folder is locked (flock) while the run lasts: another deltaloop writing
    /// into it is refused. The main job (no subcommand) writes into out/run.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Try mlockall and SCHED_FIFO (priority 1-99, default 50) and report what took effect.
    #[arg(long, value_name = "PRIO", num_args = 0..=1, default_missing_value = "50")]
    pub harden: Option<i32>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// A live view in the terminal while the loop runs (tracking and following error, step times of the
    /// last second, misses); where standard output is not a terminal, the progress line as without it.
    #[arg(long)]
    pub monitor: bool,
    /// Record what real time decided (latch instants, missed and skipped samples, watchdog zeros) with
    /// the scenario and flags into FILE, for `--replay` (docs/runtime.md, "Record and replay").
    #[arg(long, value_name = "FILE", conflicts_with = "replay")]
    pub record: Option<PathBuf>,
    /// Replay a record in virtual time, bit for bit; takes only --trace, --trace-format, --out and --json
    /// besides.
    #[arg(long, value_name = "FILE")]
    pub replay: Option<PathBuf>,
}

/// Which feedforward terms `--feedforward` turns on (the paper's labels 1-4 of section V).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FeedforwardSet {
    /// No feedforward.
    None,
    /// Static-friction compensation only.
    Friction,
    /// Velocity and acceleration feedforward.
    Velocity,
    /// Both.
    All,
}

/// Applies the flags over a scenario.
pub fn apply(args: &RunArgs, s: &mut Scenario) -> Result<()> {
    if let Some(m) = args.mode {
        s.timing.mode = m;
    }
    if let Some(p) = args.policy {
        s.timing.policy = p;
    }
    if let Some(o) = args.overrun {
        s.timing.overrun = o;
    }
    if let Some(p) = &args.placement {
        s.timing.placement = p.parse()?;
    }
    if let Some(ts) = args.ts {
        s.timing.ts_s = ts;
    }
    if let Some(c) = args.cycles {
        deltaloop_number::OutOfRange::test(
            "--cycles ",
            c,
            "",
            deltaloop_number::Bound::AtLeast(1u32.into()),
            "",
        )?;
        s.timing.cycles = c;
    }
    if let Some(d) = args.duration {
        s.timing.duration_s = d;
        if args.cycles.is_none() {
            s.timing.cycles = 0;
        }
    }
    if let Some(l) = args.link {
        s.timing.link = l;
    }
    if let Some(c) = args.link_capacity {
        s.timing.link_capacity = c;
    }
    if let Some(i) = args.isolation {
        s.timing.isolation = i;
    }
    if let Some(k) = args.process_link {
        if s.timing.isolation != crate::runtime::Isolation::Process {
            bail!(
                "--process-link {k} is for --isolation process: this run's isolation is {} (the links \
                 inside a process are --link's)",
                s.timing.isolation
            );
        }
        s.timing.process_link = k;
    }
    if let Some(c) = &args.config {
        s.robot.params_file = Some(c.clone());
    }
    if args.sole_arm {
        s.robot.configuration = Configuration::SoleArm;
    }
    if let Some(sch) = args.scheme {
        s.control.law.scheme = Some(sch);
        for j in &mut s.control.joints {
            j.scheme = None;
        }
    }
    if let Some(xr) = args.xr {
        s.control.law.xr = Some(xr);
    }
    if let Some(ff) = args.feedforward {
        let (fr, vel) = match ff {
            FeedforwardSet::None => (false, false),
            FeedforwardSet::Friction => (true, false),
            FeedforwardSet::Velocity => (false, true),
            FeedforwardSet::All => (true, true),
        };
        s.control.feedforward_friction = fr;
        s.control.feedforward_velocity = vel;
        s.control.feedforward_acceleration = vel;
    }
    if let Some(n) = args.substeps {
        s.robot.substeps = n;
    }
    if let Some(w) = args.wait.wait {
        s.timing.wait = w;
    }
    if args.wait.wait_margin_us.is_some() {
        s.timing.wait_margin_us = args.wait.wait_margin_us;
    }
    if args.peer_timeout.is_some() {
        s.timing.peer_timeout_s = args.peer_timeout;
    }
    if let Some(ms) = args.watchdog_ms {
        s.timing.watchdog_ms = ms;
        s.timing.watchdog_periods = None;
    }
    if let Some(w) = args.watchdog {
        s.timing.watchdog_periods = Some(w);
    }
    if let Some(ms) = args.drive_watchdog_ms {
        s.timing.drive_watchdog_ms = ms;
    }
    if !args.load_ns.is_empty() {
        let [plant, encoder, control, dac] = crate::cli::flags::parse_loads(&args.load_ns)?;
        s.load_ns = crate::scenario::LoadSection {
            plant,
            encoder,
            control,
            dac,
        };
    }
    for text in &args.inject {
        s.faults.inject.push(
            crate::runtime::faults::inject::Injection::parse(text)
                .map_err(|e| anyhow::anyhow!("--inject {e}"))?,
        );
    }
    if let Some(v) = args.ferror {
        s.faults.ferror_s = v;
    }
    if let Some(v) = args.min_ferror {
        s.faults.min_ferror_counts = v;
    }
    if let Some(v) = args.max_ferror {
        s.faults.max_ferror_counts = v;
    }
    if args.max_motor_speed.is_some() {
        s.faults.max_motor_speed_rad_s = args.max_motor_speed;
    }
    crate::cli::flags::check_harden(args.harden)?;
    Ok(())
}

impl RunArgs {
    /// The paths this run reads and writes, for the output checks that `run --replay` shares.
    pub(crate) fn output_paths(&self) -> OutputPaths {
        OutputPaths {
            scenario: self.scenario.clone(),
            config: self.config.clone(),
            replay: self.replay.clone(),
            plant_replay: match &self.plant {
                Some(crate::runtime::capture::counts_replay::PlantSource::Replay(p)) => {
                    Some(p.clone())
                }
                _ => None,
            },
            record: self.record.clone(),
            trace: self.trace.clone(),
            trace_format: self.trace_format,
            out: self.out.clone(),
            hlog: self.hlog.clone(),
        }
    }

    /// The main job's real-time setup wherever these flags leave it open (the main job and `soak`):
    /// SCHED_FIFO at [`MAIN_JOB_FIFO_PRIORITY`] and mlockall (unless `harden` is false), `--overrun skip`,
    /// and `--wait hybrid` with its margin measured at the start. The hybrid wait keeps SCHED_FIFO workers
    /// under the 95 % of their cores past which the kernel's RT throttling pauses them for 50 ms; where
    /// the measured margin is not below the period (as without SCHED_FIFO on a VM) it only spins.
    pub fn with_main_job_setup(mut self, harden: bool) -> RunArgs {
        if harden && self.harden.is_none() {
            self.harden = Some(MAIN_JOB_FIFO_PRIORITY);
        }
        if self.overrun.is_none() {
            self.overrun = Some(Overrun::Skip);
        }
        if self.wait.wait.is_none() {
            self.wait.wait = Some(crate::runtime::time::wait::WaitMode::Hybrid);
        }
        self
    }
}

/// The flag that set a scenario key (`"--ts "`), if one did, else the key (`"loop.ts_s = "`): errors say
/// what the user wrote.
fn flag_or_key(args: &RunArgs, key: &'static str) -> String {
    let flag = match key {
        "loop.ts_s" => args.ts.map(|_| "--ts"),
        "loop.cycles" => args.cycles.map(|_| "--cycles"),
        "loop.duration_s" => args.duration.map(|_| "--duration"),
        "loop.link_capacity" => args.link_capacity.map(|_| "--link-capacity"),
        "robot.substeps" => args.substeps.map(|_| "--substeps"),
        "faults.ferror_s" => args.ferror.map(|_| "--ferror"),
        "faults.min_ferror_counts" => args.min_ferror.map(|_| "--min-ferror"),
        "faults.max_ferror_counts" => args.max_ferror.map(|_| "--max-ferror"),
        "faults.max_motor_speed_rad_s" => args.max_motor_speed.map(|_| "--max-motor-speed"),
        "faults.inject" => (!args.inject.is_empty()).then_some("--inject"),
        "loop.watchdog_ms" => args.watchdog_ms.map(|_| "--watchdog-ms"),
        "loop.watchdog_periods" => args.watchdog.map(|_| "--watchdog"),
        "loop.drive_watchdog_ms" => args.drive_watchdog_ms.map(|_| "--drive-watchdog-ms"),
        "loop.wait_margin_us" => args.wait.wait_margin_us.map(|_| "--wait-margin-us"),
        "loop.peer_timeout_s" => args.peer_timeout.map(|_| "--peer-timeout"),
        _ => None,
    };
    flag.map_or_else(|| format!("{key} = "), |f| format!("{f} "))
}

/// A run the user interrupted (Ctrl-C, SIGINT: [`interrupt_flag`]) before its last period: it did not do
/// what was asked. Its report, of the periods that ran, is printed and written all the same; the command
/// then ends with this error, and deltaloop with [`Interrupted::EXIT_CODE`] rather than 0.
#[derive(Debug, thiserror::Error)]
#[error(
    "{what} was interrupted after {done} of {requested} periods (its report is of those){}",
    also.as_ref().map_or(String::new(), |a| format!("; {a}"))
)]
pub struct Interrupted {
    /// What was interrupted: `the run`, `the soak`.
    pub what: &'static str,
    /// Periods run.
    pub done: u64,
    /// Periods asked for.
    pub requested: u64,
    /// What else went wrong, if anything (the run's [`failure`], the soak's failed checks).
    pub also: Option<String>,
}

impl Interrupted {
    /// 128 + SIGINT: the shell's exit status of a command that Ctrl-C ended.
    pub const EXIT_CODE: u8 = 130;

    /// The interruption of the run `report` tells of, if it was interrupted; `also` as its field.
    pub fn of(what: &'static str, report: &RunReport, also: Option<String>) -> Option<Interrupted> {
        report.interrupted.then_some(Interrupted {
            what,
            done: report.cycles,
            requested: report.cycles_requested,
            also,
        })
    }
}

/// Runs a scenario with flags applied, showing progress; returns the report and the scenario's joint laws.
pub fn execute(args: &RunArgs) -> Result<(RunReport, Vec<String>)> {
    execute_watching(args, |_| {})
}

/// [`execute`], calling `watch(periods_done)` from this thread a few times a second while the loop runs.
pub fn execute_watching(
    args: &RunArgs,
    watch: impl FnMut(u64) + Send,
) -> Result<(RunReport, Vec<String>)> {
    execute_scenario(args, scenario_of(args)?, watch)
}

/// The effective scenario of `args`: its `--scenario` file (or the main job's) with the flags applied.
///
/// # Errors
/// The file cannot be read or parsed, or a flag does not apply.
pub fn scenario_of(args: &RunArgs) -> Result<Scenario> {
    let mut s = match &args.scenario {
        Some(p) => Scenario::from_file(p)?,
        None => Scenario::default(),
    };
    apply(args, &mut s)?;
    Ok(s)
}

/// [`execute_watching`] on `s`, the effective scenario of `args` ([`scenario_of`]), for a command that
/// looked at it first.
///
/// # Errors
/// As [`execute`].
pub fn execute_scenario(
    args: &RunArgs,
    s: Scenario,
    watch: impl FnMut(u64) + Send,
) -> Result<(RunReport, Vec<String>)> {
    execute_streaming(args, s, watch, None)
}

/// [`execute_scenario`], `--trace` streamed while the loop runs when `stream` is given (`soak --trace`,
/// [`crate::cli::stream::StreamedTrace`]) instead of kept in memory.
///
/// # Errors
/// As [`execute`].
pub(crate) fn execute_streaming(
    args: &RunArgs,
    mut s: Scenario,
    mut watch: impl FnMut(u64) + Send,
    stream: Option<&mut crate::cli::stream::StreamedTrace>,
) -> Result<(RunReport, Vec<String>)> {
    // every output path is checked before the run: a bad one costs nothing; all outputs or none (a
    // failure on one leaves every earlier file as it was), the --out folder locked till they are in
    let params = s.robot.params_file.clone();
    let mut outputs = check_trace_and_out(&args.output_paths(), params.as_deref())?;
    // a run with a worker on another host writes its clock's round trips into --out too: checked now
    let clock_csv = args
        .out
        .as_ref()
        .filter(|_| s.timing.placement.remote_workers().next().is_some())
        .map(|dir| dir.join(CLOCK_SAMPLES_CSV));
    if let Some(p) = &clock_csv {
        crate::files::check_output_path(p).map_err(|e| e.under("--out"))?;
    }
    // `run --trace FILE.mcap` (not beside --record, which takes the stages' taps): streamed while the
    // loop runs, with the stages' per-period decisions
    let mut own_stream = None;
    let bounded_elsewhere = stream.is_some(); // a soak's trace: bounded by its --trace-max-mb
    let stream = match (stream, &args.trace, &args.record) {
        (Some(st), _, _) => Some(st),
        (None, Some(p), None)
            if crate::cli::output::TraceFormat::of(p, args.trace_format)?
                == crate::cli::output::TraceFormat::Mcap =>
        {
            own_stream = Some(crate::cli::stream::StreamedTrace::new(
                p.clone(),
                u64::MAX / 4,
                true,
            ));
            own_stream.as_mut()
        }
        _ => None,
    };
    let streamed = stream.is_some();
    if let (Some(_), Some(crate::runtime::capture::counts_replay::PlantSource::Replay(p))) =
        (&args.record, &args.plant)
    {
        bail!(
            "--record with --plant replay:{}: a record holds the scenario and the flags, not the replayed \
             counts, so it could not be replayed; record with the simulated plant (--plant sim)",
            p.display()
        );
    }
    let header = match &args.record {
        Some(_) => Some(crate::cli::replay::header(&mut s)?),
        None => None,
    };
    let trace = (args.trace.is_some() && !streamed) || args.out.is_some();
    // a run's trace, in memory or streamed, holds at most `trace::MAX_ROWS` rows
    let rows_bounded = (args.trace.is_some() && !bounded_elsewhere) || args.out.is_some();
    s.check_sizes(rows_bounded, &|key| flag_or_key(args, key))?;
    let mut built = s.build(trace, args.harden)?;
    let stamps = args
        .timeline
        .check(&built.spec, &args.output_paths(), params.as_deref())?;
    let process = built.spec.isolation == crate::runtime::Isolation::Process;
    if process {
        // what a process run's records do not carry yet, refused by name before anything runs
        let not_yet = [(
            built.spec.process_link == deltaloop_channels::ProcessLinkKind::Iceoryx2,
            "--process-link iceoryx2 (the worker processes' links are memfd rings; the iceoryx2 link \
             is measured beside them in channels/, docs/links.md)",
        )];
        if let Some((_, what)) = not_yet.iter().find(|n| n.0) {
            bail!("{what} is not with --isolation process yet");
        }
    }
    if let Some(src) = &args.plant {
        if let Some(r) = src.load(built.nodes.plant.params())? {
            r.check_covers(built.spec.cycles)?;
            built.spec.replay = Some(r.counts);
        }
    }
    let scale = crate::export::mcap::Scale {
        counts_per_rad: f64::from(built.nodes.plant.params().encoder.counts_per_rev)
            / std::f64::consts::TAU,
        dac: deltaloop_sim::dac::Dac::new(built.nodes.plant.params().dac)?,
    };
    for w in &built.warnings {
        eprintln!("warning: {w}");
    }
    let cycles = built.spec.cycles;
    let title = format!(
        "{}: {} {} {}, Ts = {:.1} us",
        s.name,
        built.spec.placement.name,
        built.spec.mode,
        built.spec.policy,
        built.spec.ts_ns as f64 * 1e-3
    );
    let mut monitor = if args.monitor && std::io::IsTerminal::is_terminal(&std::io::stdout()) {
        let depth = match built.spec.policy {
            Policy::Chained => 0,
            Policy::Pipelined => 3,
        };
        if process {
            // the workers store into the parent's snapshot: one mapping they all map
            anyhow::Context::context(crate::runtime::process::live_map::share(), "--monitor")?;
        }
        Some(crate::cli::monitor::Monitor::start(
            title,
            cycles,
            depth,
            scale.counts_per_rad,
        )?)
    } else {
        None
    };
    let bar = if monitor.is_some() {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(cycles)
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {pos}/{len} periods ({eta} left)")
            .expect("constant template")
            .progress_chars("=> "),
    );
    bar.set_message(format!(
        "{} {} {}",
        s.name, built.spec.mode, built.spec.placement.name
    ));
    // `--hlog`: the histograms cut about once a second, between the progress calls
    if args.hlog.is_some() && process {
        // the workers count into the parent's mirror: one mapping they all map
        anyhow::Context::context(crate::runtime::process::seconds_map::share(), "--hlog")?;
    }
    let mut seconds = args
        .hlog
        .as_ref()
        .map(|_| crate::export::hlog::Seconds::start());
    let progress = |k| {
        if let Some(s) = seconds.as_mut() {
            s.tick();
        }
        bar.set_position(k);
        if let Some(m) = monitor.as_mut() {
            m.tick(k);
        }
        watch(k);
    };
    let started = std::time::SystemTime::now();
    let (report, figures, recorded) = match (&args.record, header, stream) {
        (_, _, Some(st)) => {
            let (r, stamped) = crate::cli::stream::stream_run(
                st,
                &mut outputs,
                &built.spec,
                built.nodes,
                scale,
                progress,
                crate::cli::stream::RunWith {
                    stamps: stamps.as_ref(),
                    process: process.then_some(&s),
                },
            )?;
            (r, None, stamped)
        }
        (Some(path), Some(header), None) => {
            let (report, figures, stamped) = crate::cli::replay::record_run(
                path,
                &mut outputs,
                &header,
                &built.spec,
                built.nodes,
                progress,
                crate::cli::stream::RunWith {
                    stamps: stamps.as_ref(),
                    process: process.then_some(&s),
                },
            )?;
            (report, Some(figures), stamped)
        }
        _ if process => {
            let (report, stamped) = crate::runtime::process::run_processes_tapped(
                std::path::Path::new("/proc/self/exe"),
                &s,
                &built.spec,
                progress,
                interrupt_flag(),
                crate::runtime::process::taps::ProcessTaps::none(),
                stamps.as_ref(),
            )?;
            (report, None, stamped)
        }
        _ => {
            let (report, stamped) = crate::runtime::run::run_loop_stamped(
                &built.spec,
                built.nodes,
                progress,
                interrupt_flag(),
                crate::runtime::run::Taps::default(),
                stamps.as_ref(),
            )?;
            (report, None, stamped)
        }
    };
    // the terminal back before anything is printed
    drop(monitor);
    bar.finish_and_clear();
    if let Some(figures) = figures {
        eprintln!("{figures}");
    }
    // a remote worker's releases that moved against this run's by more than a tenth of the period
    let ts_ns = deltaloop_number::seconds_to_ns(report.ts_s);
    for r in &report.remote_workers {
        if let Some(w) = r.phase_warning(ts_ns, report.policy == Policy::Pipelined) {
            eprintln!("warning: {w}");
        }
    }
    if let Some(t) = own_stream.as_ref().and_then(|s| s.done.as_ref()) {
        if t.rows_lost_ring_full + t.events_lost_ring_full > 0 {
            eprintln!("note: {}", crate::cli::stream::trace_line(t));
        }
    }
    let mut paths = args.output_paths();
    if streamed {
        paths.trace = None; // written while the loop ran
    }
    if let Some(trace) = &report.trace {
        stage_trace_and_out(&paths, &mut outputs, trace, &report, || {
            let title = crate::cli::output::plot_title(
                &s.name,
                &report.placement,
                report.mode,
                report.policy,
                report.ts_s,
            );
            Ok((scale, title))
        })?;
    } else if let Some(f) = &report.process_fault {
        // the trace is the control board's: lost with its process; the report is still written
        eprintln!(
            "note: no trace (--trace, --out's trace.csv and tracking.svg): the control board's process \
             was lost with its trace (stages {})",
            f.missing_stages.join(", ")
        );
        if let Some(dir) = &paths.out {
            outputs.add(
                &dir.join("report.json"),
                serde_json::to_string_pretty(&report)?.as_bytes(),
            )?;
        }
    }
    if let Some(path) = &args.hlog {
        crate::cli::output::stage_hlog(path, &mut outputs, &report, started, "run", seconds)?;
    }
    let staged = match (&stamps, &recorded) {
        (Some(spec), Some(rec)) => {
            let title = crate::cli::output::plot_title(
                &s.name,
                &report.placement,
                report.mode,
                report.policy,
                report.ts_s,
            );
            let paths = args.output_paths();
            let staged = crate::cli::timeline::stage(
                &args.timeline,
                spec,
                rec,
                &title,
                &mut outputs,
                &paths,
                params.as_deref(),
            )?;
            Some(staged)
        }
        _ => None,
    };
    if let Some(path) = &clock_csv {
        if !report.remote_workers.is_empty() {
            let csv: String = report
                .remote_workers
                .iter()
                .enumerate()
                .map(|(i, r)| {
                    let c = r.samples_csv();
                    match i {
                        0 => c,
                        // one header
                        _ => c
                            .split_once('\n')
                            .map_or(String::new(), |(_, rows)| rows.into()),
                    }
                })
                .collect();
            outputs.add(path, csv.as_bytes())?;
        }
    }
    outputs.commit()?;
    if let Some(staged) = staged {
        staged.announce();
    }
    Ok((report, built.laws))
}

/// The file of `run --out DIR` that holds the round trips a run with a worker on another host followed
/// its clock with (`RemoteWorkerReport::samples_csv`).
pub const CLOCK_SAMPLES_CSV: &str = "clock_samples.csv";

/// Why a finished run counts as failed, if it does (the first cause): a worker process died or hung, a
/// worker panicked, no period met
/// its deadline (every one checked missed it: no D/A value reached the plant, or every one that did
/// came late), the loop tripped, the plant faulted, a tracking error is not a number, or every
/// joint-sample faulted. Misses in some periods only are the run's miss ratio, not a failure. The
/// report is printed and written all the same.
pub fn failure(report: &RunReport) -> Option<String> {
    // a worker process that died or hung (--isolation process): the report and outputs are written, the
    // exit code is 2, as for a panic
    if let Some(f) = &report.process_fault {
        return Some(f.line());
    }
    if let Some(p) = report.panics.first() {
        return Some(format!(
            "worker {} panicked ({} at period {}: {}); every worker stopped, the D/A output is at zero",
            p.worker, p.node, p.period, p.message
        ));
    }
    // before a trip or a plant fault: a loop that never ran in time is their cause (the arm falls, the
    // following error grows), never their consequence (a tripped loop still latches its zeros in time)
    let (missed, checked) = (report.deadline_misses, report.deadlines_checked);
    if checked > 0 && missed >= checked {
        return Some(if report.e2e_latency_ns.count == 0 {
            format!(
                "no D/A value reached the plant: {missed} of {checked} periods checked missed their \
                 deadline, the loop never closed"
            )
        } else {
            format!(
                "no period met its deadline: {missed} of {checked} periods checked missed it (the {} D/A \
                 values latched came late), the loop never ran in time",
                report.late_latches
            )
        });
    }
    if let Some(t) = report.trip() {
        // the first of the two is the cause: a trip makes the unbraked arm fall onto a stop later, a
        // plant that faulted first stops moving and trips the loop after
        let fault_first = report.plant_fault_t_s.is_some_and(|f| f <= t.t_s);
        if !fault_first {
            return Some(format!("the loop tripped to its safe state: {}", t.line()));
        }
    }
    if let Some(f) = &report.plant_fault {
        return Some(format!("the plant faulted: {f}"));
    }
    if let Some(e) = report
        .tracking()
        .and_then(|t| t.max_abs_error_counts.iter().find(|e| !e.is_finite()))
    {
        return Some(format!("a tracking error is {e}, not a number"));
    }
    let samples = report.cycles.saturating_mul(3);
    if let Some(faults) = report.faults.filter(|&f| samples > 0 && f >= samples) {
        return Some(format!(
            "every sample faulted ({faults} faults in {samples} joint-samples)"
        ));
    }
    None
}

/// Runs `deltaloop run`.
pub fn run(args: &RunArgs) -> Result<()> {
    if let Some(path) = &args.replay {
        let bare = RunArgs {
            replay: args.replay.clone(),
            trace: args.trace.clone(),
            trace_format: args.trace_format,
            out: args.out.clone(),
            json: args.json,
            ..RunArgs::default()
        };
        if format!("{bare:?}") != format!("{args:?}") {
            bail!("--replay takes only --trace, --trace-format, --out and --json: the record holds the scenario and the flags");
        }
        return crate::cli::replay::run(&args.output_paths(), args.json, path);
    }
    let (report, laws) = execute(args)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        for l in &laws {
            outln!("{l}")?;
        }
        out!("{}", report.table())?;
        if let Some(p) = &args.trace {
            outln!("trace written to {}", p.display())?;
        }
        if let Some(d) = &args.out {
            outln!(
                "report.json, trace.csv and tracking.svg written to {}",
                d.display()
            )?;
        }
    }
    let failed = failure(&report).map(|why| format!("the run failed: {why}"));
    if let Some(interrupted) = Interrupted::of("the run", &report, failed.clone()) {
        return Err(interrupted.into());
    }
    if let Some(broke) = crate::cli::timeline::take_stopped() {
        return Err(broke.into());
    }
    if let Some(failed) = failed {
        bail!("{failed}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::time::wait::WaitMode;

    /// A run fails when no period met its deadline, whether no D/A value came (the old rule) or every
    /// one came late (a real-time run at Ts = 1 us, which exited 0); misses in some periods only do not
    /// fail it, nor does a run too short to check any deadline. The rule is on the report's counters, so
    /// they are set here on the report of a short lockstep run (which meets every deadline).
    #[test]
    fn a_run_fails_when_no_period_met_its_deadline_and_only_then() {
        let mut s = Scenario::default();
        s.timing.mode = Mode::Lockstep;
        s.timing.cycles = 200;
        let built = s.build(false, None).unwrap();
        let ok = crate::runtime::run_loop(
            &built.spec,
            built.nodes,
            |_| {},
            &std::sync::atomic::AtomicBool::new(false),
        )
        .unwrap();
        assert!(ok.deadlines_checked > 0 && ok.deadline_misses == 0);
        assert_eq!(failure(&ok), None);
        let with = |checked: u64, missed: u64, latched: u64| {
            let mut r = ok.clone();
            r.deadlines_checked = checked;
            r.deadline_misses = missed;
            r.late_latches = latched;
            r.e2e_latency_ns.count = latched;
            failure(&r)
        };
        assert_eq!(
            with(19_999, 19_999, 745).as_deref(),
            Some(
                "no period met its deadline: 19999 of 19999 periods checked missed it (the 745 D/A \
                 values latched came late), the loop never ran in time"
            )
        );
        let none_came = with(100, 100, 0).unwrap();
        assert!(
            none_came.starts_with("no D/A value reached the plant: 100 of 100 periods"),
            "{none_came}"
        );
        // one period in time, or nothing checked: not a failure
        assert_eq!(with(19_999, 19_998, 745), None);
        assert_eq!(with(0, 0, 0), None);
    }

    /// The main job's setup fills only what the flags leave open.
    #[test]
    fn the_main_job_setup_fills_only_what_the_flags_leave_open() {
        let a = RunArgs::default().with_main_job_setup(true);
        assert_eq!(a.harden, Some(MAIN_JOB_FIFO_PRIORITY));
        assert_eq!(a.overrun, Some(Overrun::Skip));
        assert_eq!(a.wait.wait, Some(WaitMode::Hybrid));
        let mut given = RunArgs {
            harden: Some(7),
            overrun: Some(Overrun::CatchUp),
            ..RunArgs::default()
        };
        given.wait.wait = Some(WaitMode::Spin);
        let b = given.with_main_job_setup(true);
        assert_eq!(
            (b.harden, b.overrun, b.wait.wait),
            (Some(7), Some(Overrun::CatchUp), Some(WaitMode::Spin))
        );
        assert_eq!(RunArgs::default().with_main_job_setup(false).harden, None);
    }
}
