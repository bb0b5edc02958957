//! The `deltaloop` command line.

use clap::{Parser, Subcommand};
use deltaloop::cli;
use deltaloop_number as number;

/// deltaloop: run, time and budget the partitioned P-P-PI joint-control loop of the DELTA robot
/// (Chiacchio, Pierrot, Sciavicco, Siciliano, 1993).
#[derive(Debug, Parser)]
#[command(name = "deltaloop", version, about, long_about = None)]
struct Cli {
    /// The loop's timebase, for releasing, stamping and sleeping: auto (the TSC where it is invariant and
    /// the cores' counters agree, checked at start, else Instant), tsc (refused where it is not sound) or
    /// instant (clock_gettime(CLOCK_MONOTONIC) through the vDSO).
    #[arg(long, global = true, value_name = "CLOCK", default_value = "auto")]
    clock: deltaloop::runtime::time::clock::ClockSource,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Compute P-PI or P-P-PI gains from km, Tm, wn, zeta (eqs. 9-10, 12-13, 16-20).
    Design(cli::design::DesignArgs),
    /// Run the paper's single-joint study (section IV, Fig. 6): P-PI against P-P-PI under disturbances.
    Joint(cli::joint::JointArgs),
    /// Loop margins, closed-loop response and sampled-loop stability of a joint loop (Fig. 5).
    Margins(cli::margins::MarginsArgs),
    /// Drive the simulated DELTA robot open loop from a CSV of amplifier commands.
    Plant(cli::plant::PlantArgs),
    /// Run the partitioned loop (plant, encoder, control and D/A boards on pinned workers) against the
    /// simulated DELTA robot. With no subcommand at all, deltaloop runs this on the main-job scenario.
    /// Ctrl-C stops it cleanly: the report of the periods that ran is printed and written, and it exits
    /// 130.
    Run(cli::run::RunArgs),
    /// Benchmarks: `bench min-ts` finds the shortest sampling time each placement and policy sustains.
    Bench(cli::bench::BenchArgs),
    /// Where one period's time goes (nodes, links, clock, slack), a load sweep, and the T800 projection.
    Budget(cli::budget::BudgetArgs),
    /// What the cycle time buys: largest stable XR, tracking error against Ts, section V, robustness.
    Study(cli::study::StudyArgs),
    /// A long real-time run (1e8 periods by default, the main job's setup): every sample accounted for,
    /// every miss by cause, resident memory flat; exits non-zero if any of it fails (130 if Ctrl-C
    /// stopped it).
    Soak(cli::soak::SoakArgs),
    /// Internal: one worker process of a run with `--isolation process`, started by deltaloop itself
    /// (its job on stdin, its records on stdout). Not for use by hand.
    #[command(name = "__worker", hide = true)]
    Worker,
    /// Run workers of runs whose parent is on another host: `deltaloop worker --listen ADDR:PORT` serves
    /// the placement entry `NODES@CORE%host=ADDR:PORT` of a `run --isolation process` there, one run at a
    /// time, until killed (docs/runtime.md, "Across hosts").
    #[command(name = "worker")]
    Listen(cli::worker::ListenArgs),
    /// Internal: the local proxy of a worker on another host, started by deltaloop itself in the
    /// worker's place. Not for use by hand.
    #[command(name = "__proxy", hide = true)]
    Proxy,
}

fn main() -> std::process::ExitCode {
    // A closed standard output (`deltaloop ... --json | head`) ends the program quietly, as it ends any
    // Unix filter, instead of an error on EPIPE. Rust's runtime ignores SIGPIPE by default; this puts
    // back the default action. (Any other failed write, a full disk, is an error: `cli::write_stdout`.)
    // SAFETY: `signal` with SIG_DFL only changes this process's disposition of SIGPIPE; it runs first in
    // `main`, before any thread exists, and no handler code is installed.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version (on stdout) and usage errors (on stderr) as clap prints them; a failed
        // write of the help is an error like any other write's (a full disk), not a silent exit 0
        Err(e) => {
            let e = shorten(e);
            return match e.print() {
                Ok(()) => std::process::ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2)),
                Err(io) => fail(&anyhow::anyhow!("writing standard output: {io}")),
            };
        }
    };
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => fail(&e),
    }
}

/// `e` with every value it echoes cut to [`number::cut`]'s length: clap's own errors (`invalid value
/// '...' for '--wait <WAIT>'`) echo the value in full, 100 kB of it for a 100 kB argument.
fn shorten(e: clap::Error) -> clap::Error {
    use clap::error::ContextValue;
    let long = |v: &ContextValue| match v {
        ContextValue::String(s) => s.len() > number::MAX_ECHO_BYTES,
        ContextValue::Strings(v) => v.iter().any(|s| s.len() > number::MAX_ECHO_BYTES),
        _ => false,
    };
    if !e.context().any(|(_, v)| long(v)) {
        return e;
    }
    let mut cut = clap::Error::new(e.kind()).with_cmd(&<Cli as clap::CommandFactory>::command());
    for (kind, value) in e.context() {
        let value = match value {
            ContextValue::String(s) => ContextValue::String(number::cut(s)),
            ContextValue::Strings(v) => {
                ContextValue::Strings(v.iter().map(|s| number::cut(s)).collect())
            }
            other => other.clone(),
        };
        cut.insert(kind, value);
    }
    cut
}

/// The longest run without a space that an error line prints whole, bytes: a long path or value (a 100 kB
/// `--out` path) is cut to [`number::cut`]'s form, the words around it, which say what is wrong, are kept.
const MAX_ERROR_WORD_BYTES: usize = 512;

/// The longest error line printed whole, bytes; past it the line is cut as [`number::cut`] cuts a value.
const MAX_ERROR_LINE_BYTES: usize = 4096;

/// One line of an error as it is printed: every word longer than [`MAX_ERROR_WORD_BYTES`] cut, then the
/// line if still longer than [`MAX_ERROR_LINE_BYTES`]. The messages cut the values they echo themselves
/// (`number::cut`); this is the bound for what reaches the terminal from anywhere else (paths in
/// the operating system's errors).
fn error_line(message: &str) -> String {
    let words: Vec<String> = message
        .split(' ')
        .map(|w| number::cut_to(w, MAX_ERROR_WORD_BYTES))
        .collect();
    number::cut_to(&words.join(" "), MAX_ERROR_LINE_BYTES)
}

/// Prints `e` and the whole chain of its causes, one line each, without a backtrace (errors here are
/// about input, or a write that failed), and gives exit code 2, or 130 for a run the user interrupted
/// (`cli::run::Interrupted`). A standard error that cannot be written either (a full disk) leaves the
/// exit code to say it.
fn fail(e: &anyhow::Error) -> std::process::ExitCode {
    use std::io::Write as _;
    let mut stderr = std::io::stderr().lock();
    let _ = writeln!(stderr, "error: {}", error_line(&e.to_string()));
    for cause in e.chain().skip(1) {
        let _ = writeln!(stderr, "  caused by: {}", error_line(&cause.to_string()));
    }
    if e.downcast_ref::<cli::run::Interrupted>().is_some() {
        return std::process::ExitCode::from(cli::run::Interrupted::EXIT_CODE);
    }
    if e.downcast_ref::<cli::timeline::Broke>().is_some() {
        return std::process::ExitCode::from(cli::timeline::Broke::EXIT_CODE);
    }
    std::process::ExitCode::from(2)
}

fn run(cli: Cli) -> anyhow::Result<()> {
    if cli.clock != deltaloop::runtime::time::clock::ClockSource::Auto {
        // auto is chosen at the first clock a command starts (commands with no loop never check the TSC)
        deltaloop::runtime::time::clock::select(cli.clock)?;
    }
    match cli.command {
        Some(Command::Design(args)) => cli::design::run(&args),
        Some(Command::Joint(args)) => cli::joint::run(&args),
        Some(Command::Margins(args)) => cli::margins::run(&args),
        Some(Command::Plant(args)) => cli::plant::run(&args),
        Some(Command::Run(args)) => cli::run::run(&args),
        Some(Command::Worker) => cli::worker::run(),
        Some(Command::Listen(args)) => cli::worker::listen(&args),
        Some(Command::Proxy) => cli::worker::proxy(),
        Some(Command::Bench(args)) => cli::bench::run(&args),
        Some(Command::Budget(args)) => cli::budget::run(&args),
        Some(Command::Study(args)) => cli::study::run(&args),
        Some(Command::Soak(args)) => cli::soak::run(&args),
        // The main job: the whole DELTA robot, P-P-PI on all joints, real time on 2 cores, with the
        // setup that keeps it on its path on a shared machine: SCHED_FIFO and mlockall where granted,
        // skip after a stall, and the hybrid wait that keeps the kernel's RT throttling from pausing the
        // workers (docs/runtime.md, "The main job under load").
        None => cli::run::run(
            &cli::run::RunArgs {
                out: Some("out/run".into()),
                ..cli::run::RunArgs::default()
            }
            .with_main_job_setup(true),
        ),
    }
}
