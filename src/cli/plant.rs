//! `deltaloop plant`: drive the simulated DELTA open loop from a CSV of amplifier command voltages.
//!
//! Input CSV: a header and the columns `t_s,u1_v,u2_v,u3_v` (seconds; volts at the amplifier inputs, i.e.
//! what the D/A outputs), times strictly increasing. The command of a row is held until the next row's time.
//! Output CSV: one row per input time, the state at that instant (before the row's command acts):
//! `t_s,q1_rad,q2_rad,q3_rad,dq1_rad_s,dq2_rad_s,dq3_rad_s,x_m,y_m,z_m,counts1,counts2,counts3`
//! (joint side angles and rates; plate position, or the tip of arm 1 with `--sole-arm`; raw motor-side
//! encoder counters). The file is written to a temporary name beside `--out` and renamed when complete.
//!
//! Integration: each gap between two rows is `max(--substeps, ceil(gap / MAX_STEP_S))` equal RK4
//! substeps, so that no substep is longer than [`MAX_STEP_S`] (250 us) however far apart the rows are. A
//! gap longer than [`MAX_GAP_S`] or a file spanning more than [`MAX_SPAN_S`] of simulated time is refused
//! (naming the line), so that a file cannot make the command run for hours.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;
use deltaloop_number::{cut, short};
use deltaloop_sim::delta::plant::MAX_SUBSTEPS;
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
    /// RK4 substeps between two consecutive input rows at least (1 to 100000; default 4); a gap longer
    /// than N x 250 us takes more, so that no substep is longer than 250 us.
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

/// The longest RK4 substep `plant` takes, s: a gap between two rows is integrated with as many substeps as
/// this needs (and `--substeps` at least). 250 us is the step of the usual 1 ms grid at the default 4
/// substeps (whose results it leaves as they were); against a 1 us reference it is at RK4's rounding
/// (7.6e-15 rad after a 0.3 s fall from rest at 0 V) and 6.9e-7 rad (0.011 encoder counts) after 0.2 s driven
/// at 1, -0.5, 0.3 V with stiction, whose error is first order in the step (docs/delta-robot.md, "What the
/// substep costs"). Steps of 1 ms err 13 times more there; a gap taken in 4 steps of 25 000 s printed
/// the state at rest.
pub const MAX_STEP_S: f64 = 250e-6;

/// Relative slack on [`MAX_STEP_S`]: a 1 ms grid written in decimal has gaps a few ulps over 1 ms (0.003 -
/// 0.002 = 0.0010000000000000002), which must stay 4 substeps and not become 5.
const STEP_SLACK: f64 = 1e-9;

/// The longest gap between two consecutive rows, s: `MAX_SUBSTEPS` (100 000, the sim's bound on the
/// substeps of one `advance`) steps of [`MAX_STEP_S`], some 40 ms of computation. Under gravity at 0 V
/// the arms leave their range within 0.6 s.
pub const MAX_GAP_S: f64 = 25.0;

/// The longest simulated time from the first row to the last, s (one hour: 1.44e7 substeps of
/// [`MAX_STEP_S`], seconds of computation, on top of `--substeps` per row).
pub const MAX_SPAN_S: f64 = 3600.0;

/// The input columns, in order.
pub const INPUT_COLUMNS: [&str; 4] = ["t_s", "u1_v", "u2_v", "u3_v"];

/// The longest line the command CSV may have, bytes (a row of four numbers is under 100), so that a
/// file with no newlines cannot make the CSV reader buffer without bound.
pub const MAX_LINE_BYTES: u64 = 4096;

/// The largest command CSV, bytes (1 GiB: some 2e7 rows, an hour at 1 ms rows is 3.6e6), so that a file
/// of many rows close together cannot make the command run for hours within [`MAX_SPAN_S`].
pub const MAX_CSV_BYTES: u64 = 1 << 30;

/// The command CSV, read a row at a time (memory flat in the row count). Errors name the line (1-based,
/// the header is line 1), the column and the text found there.
pub struct CommandReader {
    path: PathBuf,
    reader: csv::Reader<crate::input::Bounded<std::fs::File>>,
    headers: csv::StringRecord,
    record: csv::StringRecord,
    previous_t_s: Option<f64>,
    first_t_s: Option<f64>,
    line: u64,
}

impl CommandReader {
    /// Opens the CSV and checks its header.
    ///
    /// # Errors
    /// The file is not a regular file, cannot be opened, or its header is not `t_s,u1_v,u2_v,u3_v`.
    pub fn open(path: &Path) -> anyhow::Result<CommandReader> {
        let file = crate::input::open_regular(path, "--input", Some(MAX_CSV_BYTES))?;
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(crate::input::Bounded::new(
                file,
                path,
                "--input",
                MAX_CSV_BYTES,
                Some(MAX_LINE_BYTES),
            ));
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
                cut(&got.join(","))
            );
        }
        Ok(CommandReader {
            path: path.to_path_buf(),
            reader,
            headers,
            record: csv::StringRecord::new(),
            previous_t_s: None,
            first_t_s: None,
            line: 1,
        })
    }

    /// The next row: time (s) and the three commands (V); `None` at the end of the file.
    ///
    /// # Errors
    /// A malformed row, a value that is not a finite number, a time not after the previous row's, more
    /// than [`MAX_GAP_S`] after it, or more than [`MAX_SPAN_S`] after the first row's.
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
                    cut(record.get(c).unwrap_or(""))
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
                    cut(record.get(k).unwrap_or(""))
                );
            }
        }
        if let Some(prev) = self.previous_t_s {
            if row.t_s <= prev {
                bail!(
                    "{}: line {line}, column t_s: time {:?} s is not after the previous row's {} s (times must \
                     strictly increase)",
                    path.display(),
                    cut(record.get(0).unwrap_or("")),
                    short(prev)
                );
            }
            let gap = row.t_s - prev;
            // finite times: the difference is a number (inf past f64::MAX, refused too)
            if gap > MAX_GAP_S {
                bail!(
                    "{}: line {line}, column t_s: time {} s is {} s after the previous row's {} s: a gap \
                     between two rows is {} s at most (it is integrated in steps of {} us at most)",
                    path.display(),
                    short(row.t_s),
                    short(gap),
                    short(prev),
                    short(MAX_GAP_S),
                    short(MAX_STEP_S * 1e6)
                );
            }
        }
        let first = *self.first_t_s.get_or_insert(row.t_s);
        let span = row.t_s - first;
        if span > MAX_SPAN_S {
            bail!(
                "{}: line {line}, column t_s: time {} s is {} s after the first row's {} s: a command CSV \
                 spans {} s of simulated time at most",
                path.display(),
                short(row.t_s),
                short(span),
                short(first),
                short(MAX_SPAN_S)
            );
        }
        self.previous_t_s = Some(row.t_s);
        self.line = line;
        Ok(Some((row.t_s, [row.u1_v, row.u2_v, row.u3_v])))
    }
}

impl CommandReader {
    /// The line (1-based, the header is line 1) of the last row read.
    #[must_use]
    pub fn line(&self) -> u64 {
        self.line
    }
}

/// The RK4 substeps of a gap of `gap_s` seconds (`gap_s` in `(0, MAX_GAP_S]`): `substeps` at least, and
/// as many as keep each one at most [`MAX_STEP_S`] long (to `STEP_SLACK`).
#[must_use]
pub fn substeps_for_gap(gap_s: f64, substeps: u32) -> u32 {
    let needed = (gap_s / MAX_STEP_S * (1.0 - STEP_SLACK)).ceil();
    // MAX_GAP_S / MAX_STEP_S is 100 000: the cast cannot overflow for a gap the reader accepts
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let needed = needed.clamp(1.0, f64::from(u32::MAX)) as u32;
    needed.max(substeps)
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
/// flat in the row count. `plant` takes one RK4 substep per `advance` (built with 1 substep); each gap
/// gets [`substeps_for_gap`] of them. A fault in a gap fails the run, naming the row that ends the gap.
fn simulate(
    plant: &mut DeltaPlant,
    substeps: u32,
    input: &mut CommandReader,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<u64> {
    let mut writer = csv::Writer::from_writer(out);
    let mut previous: Option<f64> = None;
    let mut rows = 0u64;
    while let Some((t, u)) = input.next_row()? {
        if let Some(t0) = previous {
            let gap = t - t0;
            let n = substeps_for_gap(gap, substeps);
            // n steps of gap / n, each one `advance` of one substep: with n = substeps, bit for bit the
            // `advance(gap)` of a plant of `substeps` substeps (the same h, the same sequence of steps)
            let h = gap / f64::from(n);
            for _ in 0..n {
                plant.advance(h);
                if plant.fault().is_some() {
                    break;
                }
            }
            if let Some(fault) = plant.fault() {
                bail!(
                    "{}: line {}: the plant faulted between t = {} s and t = {} s ({n} RK4 substeps of {} us): \
                     {fault}",
                    input.path.display(),
                    input.line(),
                    short(t0),
                    short(t),
                    short(h * 1e6)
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
    deltaloop_number::OutOfRange::test(
        "--substeps ",
        args.substeps,
        "",
        deltaloop_number::Bound::Within(1u32.into(), MAX_SUBSTEPS.into()),
        "",
    )?;
    // one substep per `advance`: `simulate` takes as many as each gap needs
    let mut plant = DeltaPlant::new(&params, config, 1).context("cannot build the plant")?;
    let mut inputs = vec![("--input", args.input.clone())];
    if let Some(c) = &args.config {
        inputs.push(("--config", c.clone()));
    }
    crate::files::check_output_paths(&[("--out", args.out.clone())], &inputs)?;
    let mut input = CommandReader::open(&args.input)?;
    // streamed into a temporary beside --out, renamed over it only when every row is written
    let mut outputs = crate::files::OutputSet::new();
    outputs.add_streamed(&args.out, |w| {
        simulate(&mut plant, args.substeps, &mut input, w).map(|_| ())
    })?;
    outputs.commit().context("--out")?;
    Ok(())
}
