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
use deltaloop_nodes::number::short;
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

/// The longest line the command CSV may have, bytes (a row of four numbers is under 100).
pub const MAX_LINE_BYTES: usize = 4096;

/// A reader that refuses a line longer than [`MAX_LINE_BYTES`], so that a file with no newlines (or
/// `/dev/zero`) cannot make the CSV reader buffer without bound.
struct LineBounded<R> {
    inner: R,
    since_newline: usize,
}

impl<R: std::io::Read> std::io::Read for LineBounded<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            if b == b'\n' {
                self.since_newline = 0;
            } else {
                self.since_newline += 1;
                if self.since_newline > MAX_LINE_BYTES {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        format!("a line longer than {MAX_LINE_BYTES} bytes: not a command CSV"),
                    ));
                }
            }
        }
        Ok(n)
    }
}

/// The command CSV, read a row at a time (memory flat in the row count). Errors name the line (1-based,
/// the header is line 1), the column and the text found there.
pub struct CommandReader {
    path: PathBuf,
    reader: csv::Reader<LineBounded<std::fs::File>>,
    headers: csv::StringRecord,
    record: csv::StringRecord,
    previous_t_s: Option<f64>,
}

impl CommandReader {
    /// Opens the CSV and checks its header.
    ///
    /// # Errors
    /// The file is not a regular file, cannot be opened, or its header is not `t_s,u1_v,u2_v,u3_v`.
    pub fn open(path: &Path) -> anyhow::Result<CommandReader> {
        let meta = std::fs::metadata(path)
            .with_context(|| format!("cannot open input CSV {}", path.display()))?;
        if !meta.is_file() {
            bail!(
                "--input {}: not a regular file (a command CSV is read from a file)",
                path.display()
            );
        }
        let file = std::fs::File::open(path)
            .with_context(|| format!("cannot open input CSV {}", path.display()))?;
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(LineBounded {
                inner: file,
                since_newline: 0,
            });
        let headers = reader
            .headers()
            .map_err(|e| describe_csv_error(path, &e))?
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
        Ok(CommandReader {
            path: path.to_path_buf(),
            reader,
            headers,
            record: csv::StringRecord::new(),
            previous_t_s: None,
        })
    }

    /// The next row: time (s) and the three commands (V); `None` at the end of the file.
    ///
    /// # Errors
    /// A malformed row, a value that is not a finite number, or a time not after the previous row's.
    pub fn next_row(&mut self) -> anyhow::Result<Option<(f64, [f64; 3])>> {
        let path = self.path.as_path();
        if !self
            .reader
            .read_record(&mut self.record)
            .map_err(|e| describe_csv_error(path, &e))?
        {
            return Ok(None);
        }
        let record = &self.record;
        let line = record.position().map_or(0, |p| p.line());
        let row: CommandRow = record.deserialize(Some(&self.headers)).map_err(|e| {
            let column = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err.field().map(|f| f as usize),
                _ => None,
            };
            match column.and_then(|c| INPUT_COLUMNS.get(c).map(|name| (c, name))) {
                Some((c, name)) => anyhow::anyhow!(
                    "{}: line {line}, column {name}: {:?} is not a number",
                    path.display(),
                    record.get(c).unwrap_or("")
                ),
                None => anyhow::anyhow!("{}: line {line}: {e}", path.display()),
            }
        })?;
        let values = [row.t_s, row.u1_v, row.u2_v, row.u3_v];
        for (k, v) in values.iter().enumerate() {
            if !v.is_finite() {
                bail!(
                    "{}: line {line}, column {}: {:?} is not finite",
                    path.display(),
                    INPUT_COLUMNS[k],
                    record.get(k).unwrap_or("")
                );
            }
        }
        if let Some(prev) = self.previous_t_s {
            if row.t_s <= prev {
                bail!(
                    "{}: line {line}, column t_s: time {:?} s is not after the previous row's {} s (times must \
                     strictly increase)",
                    path.display(),
                    record.get(0).unwrap_or(""),
                    short(prev)
                );
            }
        }
        self.previous_t_s = Some(row.t_s);
        Ok(Some((row.t_s, [row.u1_v, row.u2_v, row.u3_v])))
    }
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

/// The plant's state at this instant, as an output row.
fn state_row(plant: &DeltaPlant, t: f64) -> anyhow::Result<StateRow> {
    let q = plant.joint_angles();
    let dq = plant.joint_rates();
    let x = plant
        .tip_position()
        .context("the plate position is undefined")?;
    let c = plant.encoder_counts();
    Ok(StateRow {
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
    })
}

/// Runs the plant over the commands as they are read, writing each state row as it is made: memory is
/// flat in the row count.
fn simulate(
    plant: &mut DeltaPlant,
    input: &mut CommandReader,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<u64> {
    let mut writer = csv::Writer::from_writer(out);
    let mut previous: Option<f64> = None;
    let mut rows = 0u64;
    while let Some((t, u)) = input.next_row()? {
        if let Some(t0) = previous {
            plant.advance(t - t0);
            if let Some(fault) = plant.fault() {
                bail!(
                    "the plant faulted between t = {} s and t = {} s: {fault}",
                    short(t0),
                    short(t)
                );
            }
        }
        writer.serialize(state_row(plant, t)?)?;
        plant.set_command_volts(u);
        previous = Some(t);
        rows += 1;
    }
    writer.flush()?;
    if rows == 0 {
        bail!("{}: no data rows after the header", input.path.display());
    }
    Ok(rows)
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
    crate::report::check_output_path(&args.out).context("--out")?;
    let mut input = CommandReader::open(&args.input)?;
    // streamed into a temporary beside --out, renamed over it only when every row is written
    let mut outputs = crate::report::OutputSet::new();
    outputs.add_streamed(&args.out, |w| {
        simulate(&mut plant, &mut input, w).map(|_| ())
    })?;
    outputs.commit().context("--out")?;
    Ok(())
}
