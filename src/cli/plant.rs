//! `deltaloop plant`: drive the simulated DELTA open loop from a CSV of amplifier command voltages.
//!
//! Input CSV: a header and the columns `t_s,u1_v,u2_v,u3_v` (seconds; volts at the amplifier inputs, i.e.
//! what the D/A outputs), times strictly increasing. The command of a row is held until the next row's time.
//! Output CSV: one row per input time, the state at that instant (before the row's command acts):
//! `t_s,q1_rad,q2_rad,q3_rad,dq1_rad_s,dq2_rad_s,dq3_rad_s,x_m,y_m,z_m,counts1,counts2,counts3`
//! (joint side angles and rates; plate position, or the tip of arm 1 with `--sole-arm`; raw motor-side
//! encoder counters). The file is written to a temporary name beside `--out` and renamed when complete.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant, DEFAULT_SUBSTEPS};
use serde::{Deserialize, Serialize};

/// Flags of `deltaloop plant`.
#[derive(Debug, Args)]
pub struct PlantArgs {
    /// DELTA parameter file (TOML; keys it omits take the LIRMM values of data/delta-lirmm.toml).
    /// Default: the embedded LIRMM parameter set.
    #[arg(long, value_name = "ROBOT.TOML")]
    pub config: Option<PathBuf>,
    /// Input CSV with header `t_s,u1_v,u2_v,u3_v`: time (s, strictly increasing) and the three amplifier
    /// command voltages (V), each held until the next row.
    #[arg(long, value_name = "COMMANDS.CSV")]
    pub input: PathBuf,
    /// Output CSV (written atomically: temporary file, then rename).
    #[arg(long, value_name = "TRAJECTORY.CSV")]
    pub out: PathBuf,
    /// RK4 substeps between two consecutive input rows (1 to 100000; default 4).
    #[arg(long, default_value_t = DEFAULT_SUBSTEPS, value_name = "N")]
    pub substeps: u32,
    /// Simulate the sole arm (motor 1 with its upper arm only, no coupling; u2_v and u3_v are ignored and
    /// x_m,y_m,z_m is the tip of arm 1) instead of the whole robot.
    #[arg(long)]
    pub sole_arm: bool,
}

/// One input row.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct CommandRow {
    t_s: f64,
    u1_v: f64,
    u2_v: f64,
    u3_v: f64,
}

/// One output row.
#[derive(Debug, Clone, Copy, Serialize)]
struct StateRow {
    t_s: f64,
    q1_rad: f64,
    q2_rad: f64,
    q3_rad: f64,
    dq1_rad_s: f64,
    dq2_rad_s: f64,
    dq3_rad_s: f64,
    x_m: f64,
    y_m: f64,
    z_m: f64,
    counts1: u32,
    counts2: u32,
    counts3: u32,
}

/// The input columns, in order.
pub const INPUT_COLUMNS: [&str; 4] = ["t_s", "u1_v", "u2_v", "u3_v"];

/// Reads and checks the command CSV. Errors name the line (1-based, the header is line 1) and the column.
pub fn read_commands(path: &Path) -> anyhow::Result<Vec<(f64, [f64; 3])>> {
    let file = std::fs::File::open(path)
        .with_context(|| format!("cannot open input CSV {}", path.display()))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(file);
    let headers = reader
        .headers()
        .with_context(|| format!("{}: cannot read the header line", path.display()))?
        .clone();
    let got: Vec<&str> = headers.iter().collect();
    if got != INPUT_COLUMNS {
        bail!(
            "{}: line 1: the header must be `{}`, found `{}`",
            path.display(),
            INPUT_COLUMNS.join(","),
            got.join(",")
        );
    }
    let mut rows: Vec<(f64, [f64; 3])> = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| describe_csv_error(path, &e))?;
        let line = record.position().map_or(0, |p| p.line());
        let row: CommandRow = record.deserialize(Some(&headers)).map_err(|e| {
            let column = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err
                    .field()
                    .and_then(|f| INPUT_COLUMNS.get(f as usize))
                    .copied(),
                _ => None,
            };
            match column {
                Some(c) => anyhow::anyhow!(
                    "{}: line {line}, column {c}: not a number ({:?})",
                    path.display(),
                    record
                        .get(INPUT_COLUMNS.iter().position(|x| *x == c).unwrap_or(0))
                        .unwrap_or("")
                ),
                None => anyhow::anyhow!("{}: line {line}: {e}", path.display()),
            }
        })?;
        let values = [row.t_s, row.u1_v, row.u2_v, row.u3_v];
        for (k, v) in values.iter().enumerate() {
            if !v.is_finite() {
                bail!(
                    "{}: line {line}, column {}: {v} is not finite",
                    path.display(),
                    INPUT_COLUMNS[k]
                );
            }
        }
        if let Some(&(prev, _)) = rows.last() {
            if row.t_s <= prev {
                bail!(
                    "{}: line {line}, column t_s: time {} s is not after the previous row's {} s (times must \
                     strictly increase)",
                    path.display(),
                    row.t_s,
                    prev
                );
            }
        }
        rows.push((row.t_s, [row.u1_v, row.u2_v, row.u3_v]));
    }
    if rows.is_empty() {
        bail!("{}: no data rows after the header", path.display());
    }
    Ok(rows)
}

fn describe_csv_error(path: &Path, e: &csv::Error) -> anyhow::Error {
    match e.kind() {
        csv::ErrorKind::UnequalLengths {
            pos,
            expected_len,
            len,
        } => anyhow::anyhow!(
            "{}: line {}: {len} columns where the header has {expected_len} (columns {})",
            path.display(),
            pos.as_ref().map_or(0, |p| p.line()),
            INPUT_COLUMNS.join(",")
        ),
        _ => anyhow::anyhow!("{}: {e}", path.display()),
    }
}

/// Runs the plant over the commands; returns the output rows.
fn simulate(plant: &mut DeltaPlant, rows: &[(f64, [f64; 3])]) -> anyhow::Result<Vec<StateRow>> {
    let mut out = Vec::with_capacity(rows.len());
    for (k, &(t, u)) in rows.iter().enumerate() {
        if k > 0 {
            plant.advance(t - rows[k - 1].0);
            if let Some(fault) = plant.fault() {
                bail!(
                    "the plant faulted between t = {} s and t = {t} s: {fault}",
                    rows[k - 1].0
                );
            }
        }
        let q = plant.joint_angles();
        let dq = plant.joint_rates();
        let x = plant
            .tip_position()
            .context("the plate position is undefined")?;
        let c = plant.encoder_counts();
        out.push(StateRow {
            t_s: t,
            q1_rad: q[0],
            q2_rad: q[1],
            q3_rad: q[2],
            dq1_rad_s: dq[0],
            dq2_rad_s: dq[1],
            dq3_rad_s: dq[2],
            x_m: x[0],
            y_m: x[1],
            z_m: x[2],
            counts1: c[0],
            counts2: c[1],
            counts3: c[2],
        });
        plant.set_command_volts(u);
    }
    Ok(out)
}

/// Writes `rows` to `path` as CSV, atomically (`crate::report::write_atomic`): a failed run never leaves a
/// half-written file, nor touches an earlier one.
fn write_atomically(path: &Path, rows: &[StateRow]) -> anyhow::Result<()> {
    let mut writer = csv::Writer::from_writer(Vec::with_capacity(rows.len() * 200));
    for r in rows {
        writer.serialize(r)?;
    }
    let bytes = writer.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(crate::report::write_atomic(path, &bytes)?)
}

/// Runs `deltaloop plant`.
pub fn run(args: &PlantArgs) -> anyhow::Result<()> {
    let params = match &args.config {
        Some(path) => {
            DeltaParams::from_file(path).with_context(|| format!("--config {}", path.display()))?
        }
        None => DeltaParams::lirmm(),
    };
    let config = if args.sole_arm {
        Configuration::SoleArm
    } else {
        Configuration::WholeRobot
    };
    let mut plant =
        DeltaPlant::new(&params, config, args.substeps).context("cannot build the plant")?;
    let rows = read_commands(&args.input)?;
    let out = simulate(&mut plant, &rows)?;
    write_atomically(&args.out, &out).with_context(|| format!("writing {}", args.out.display()))?;
    Ok(())
}
