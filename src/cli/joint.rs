//! `deltaloop joint`: the paper's single-joint study (section IV, Fig. 6).
//!
//! By default runs all eight runs (P-PI / P-P-PI x feedforward off / on x step / sine), writes one CSV per
//! run and the four Fig. 6 SVGs into `--out`, prints a table and the P-PI / P-P-PI peak-error ratios.
//! `--scheme`, `--disturbance` and `--feedforward` restrict the set of runs.

use crate::joint::{self, DisturbanceKind, RunSpec, StudyConfig, VelocitySource};
use anyhow::Context as _;
use clap::{Args, ValueEnum};
use deltaloop_nodes::design::Scheme;
use deltaloop_nodes::svf::SvfDiscretization;
use std::path::PathBuf;

/// Feedforward setting on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OnOff {
    /// Velocity + acceleration feedforward on.
    On,
    /// No feedforward.
    Off,
}

/// Flags of `deltaloop joint`.
#[derive(Debug, Args)]
pub struct JointArgs {
    /// Output folder for the per-run CSVs and the Fig. 6 SVGs (created if missing; locked while the
    /// study runs: another deltaloop writing into it is refused).
    #[arg(long, default_value = "out/joint")]
    pub out: PathBuf,
    /// Run only this scheme (default: both; ppi = P-PI, label 1; pppi = P-P-PI, label 2).
    #[arg(long, value_parser = crate::cli::joint::paper_scheme())]
    pub scheme: Option<Scheme>,
    /// Run only this disturbance (default: both; step = 1 N·m at 0.2 s, sine = 0.2 N·m at 10 rad/s).
    #[arg(long, value_enum)]
    pub disturbance: Option<DisturbanceKind>,
    /// Run only with (on) or without (off) velocity + acceleration feedforward (default: both).
    #[arg(long, value_enum)]
    pub feedforward: Option<OnOff>,
    /// Sampling time of controller and filter, s (default 0.001, the paper's).
    #[arg(long, default_value_t = 0.001)]
    pub ts: f64,
    /// RK4 substeps of the drive per sampling period (default 10).
    #[arg(long, default_value_t = 10)]
    pub substeps: u32,
    /// Length of each run, s (default 0.5).
    #[arg(long, default_value_t = 0.5)]
    pub duration: f64,
    /// State-variable filter discretization (default zoh; tustin and euler for comparison).
    #[arg(long, value_enum, default_value = "zoh")]
    pub svf: SvfDiscretization,
    /// Velocity fed back: measured (the drive's, default) or filtered (the filter's q'f).
    #[arg(long, value_enum, default_value = "measured")]
    pub velocity: VelocitySource,
    /// Print one JSON array (one object per run) on stdout instead of the table; the file list goes to
    /// stderr.
    #[arg(long)]
    pub json: bool,
}

/// The runs the flags select, in the study's order.
pub fn selected_runs(args: &JointArgs) -> Vec<RunSpec> {
    joint::paper_runs()
        .into_iter()
        .filter(|r| args.scheme.is_none_or(|s| s == r.scheme))
        .filter(|r| args.disturbance.is_none_or(|d| d == r.disturbance))
        .filter(|r| {
            args.feedforward
                .is_none_or(|f| (f == OnOff::On) == r.feedforward)
        })
        .collect()
}

/// Runs `deltaloop joint`.
pub fn run(args: &JointArgs) -> anyhow::Result<()> {
    let cfg = StudyConfig {
        ts_s: args.ts,
        substeps: args.substeps,
        duration_s: args.duration,
        svf: args.svf,
        velocity: args.velocity,
        ..StudyConfig::default()
    };
    cfg.validate().context("bad flag")?;
    let specs = selected_runs(args);
    // every CSV and figure, or none: a failure on one leaves the earlier files as they were; the folder
    // is locked from before the study to the commit
    let mut set = joint::output::OutputSet::new();
    set.lock_folder("--out", &args.out)?;
    let results = joint::run_study(&cfg, &specs).context("running the single-joint study")?;
    let mut files = joint::output::write_csvs(&mut set, &args.out, &results)?;
    files.extend(crate::plot::joint::write_figures(
        &mut set, &args.out, &results,
    )?);
    set.commit().context("--out")?;
    let ratios = joint::peak_ratios(&results);
    let mut where_to = format!("wrote {} files into {}:", files.len(), args.out.display());
    for f in &files {
        where_to.push_str(&format!("\n  {}", f.display()));
    }
    let text = if args.json {
        eprintln!("{where_to}");
        format!(
            "{}\n",
            serde_json::to_string(&joint::output::summary_json(&results))?
        )
    } else {
        format!(
            "single-joint study (section IV): Ts = {} s, {} RK4 substeps, {} s per run, filter {:?}, \
             velocity {:?}\n{}{where_to}\n",
            cfg.ts_s,
            cfg.substeps,
            cfg.duration_s,
            cfg.svf,
            cfg.velocity,
            joint::output::table(&results, &ratios)
        )
    };
    out!("{text}")
}

/// `--scheme` of the commands that study the paper's two schemes (`joint`, `margins`): `ppi` or `pppi`,
/// the help listing both; `pid` is refused as any other name is.
pub fn paper_scheme() -> impl clap::builder::TypedValueParser<Value = Scheme> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(Scheme::PAPER.map(Scheme::key)).map(|key| {
        if key == Scheme::Ppi.key() {
            Scheme::Ppi
        } else {
            Scheme::Pppi
        }
    })
}
