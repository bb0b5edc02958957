//! Controller-only mode (`--plant replay:FILE`): the boards get the encoder counts of a recorded run at each
//! release instead of a live plant, so a run measures the three boards, their links and the runtime as they
//! would run against real hardware. The same counts give the same commands, bit for bit (`tests/controller_only.rs`).
//!
//! The file is the trace CSV that `deltaloop run --trace FILE` (or `--out DIR`: `DIR/trace.csv`) writes: a
//! header naming `t_s`, `q1_rad`, `q2_rad` and `q3_rad` (other columns are ignored), then one row per sample.
//! Row `k` (the `k`-th data row) is sample `k`; the `t_s` of the rows must be `k` times that of the second row
//! (no sample missing: a lockstep trace, chained, as `deltaloop run --mode lockstep` records). Each angle is
//! turned back into the encoder's unwrapped count (`q / rad_per_count`, which must be a whole number within
//! 0.01 count) and wrapped to the counter's width: the raw counter value the plant's encoder gave.
//!
//! A file with fewer samples than the run's periods is refused before the run starts; a longer one is used
//! from its start. Sizes are bounded: at most [`MAX_REPLAY_SAMPLES`] rows, [`MAX_REPLAY_BYTES`] bytes and
//! lines of [`MAX_REPLAY_LINE_BYTES`]; anything but a regular file (a FIFO, `/dev/zero`) is refused before
//! it is opened ([`crate::input`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The most samples a replay file may hold (10^7: 50 s at 5 us; 120 MB of counts in memory).
pub const MAX_REPLAY_SAMPLES: usize = 10_000_000;

/// The largest replay file read, bytes (4 GiB).
pub const MAX_REPLAY_BYTES: u64 = 4 << 30;

/// The longest line of a replay file, bytes (a trace row is a few hundred).
pub const MAX_REPLAY_LINE_BYTES: u64 = 64 << 10;

/// The flag that names a replay file, in errors.
const FLAG: &str = "--plant replay:";

/// How far an angle may be from a whole number of counts, counts.
const COUNT_TOLERANCE: f64 = 0.01;

/// The recorded counts a controller-only run replays.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The file they came from.
    pub path: PathBuf,
    /// The raw counter value of each joint at each sample (index: sample).
    pub counts: Arc<[[u32; 3]]>,
    /// The sampling time of the recording, ns (the step of its `t_s` column; 0 with one row).
    pub recorded_ts_ns: u64,
}

/// A replay file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file cannot be opened, is not a regular file, or is longer than [`MAX_REPLAY_BYTES`]
    /// ([`crate::input`]).
    #[error(transparent)]
    Input(#[from] crate::input::InputError),
    /// Too large: its rows (or bytes), with the bound.
    #[error("replay file {path}: {range}")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// What it has and the bound (`rows 5000001 is out of range: at most 5000000`).
        range: Box<deltaloop_number::OutOfRange>,
    },
    /// A column the replay needs is missing from the header.
    #[error("replay file {path}, line 1: no column '{column}' in the header (a trace CSV of `deltaloop run --trace` has t_s, q1_rad, q2_rad, q3_rad)")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// A bad value.
    #[error("replay file {path}, line {line}, column {column}: '{}' {why}", deltaloop_number::cut(.value))]
    BadValue {
        /// The file.
        path: PathBuf,
        /// Line number, from 1 (the header).
        line: u64,
        /// Column name.
        column: &'static str,
        /// The value as written.
        value: String,
        /// What is wrong with it.
        why: String,
    },
    /// Fewer samples than the run's periods.
    #[error("replay file {path} has {samples} samples, the run needs {needed} (one per period): record a run at least as long (deltaloop run --mode lockstep --cycles {needed} --trace FILE) or run fewer cycles")]
    TooShort {
        /// The file.
        path: PathBuf,
        /// Samples in it.
        samples: usize,
        /// Periods of the run.
        needed: u64,
    },
}

impl Replay {
    /// Reads the counts of `path`, a trace CSV (see the module), for an encoder of `counts_per_rev` counts
    /// per motor revolution and a counter `width_bits` wide (8..=32).
    ///
    /// # Errors
    /// [`ReplayError`] naming the file, and the line, column and value where one is bad.
    pub fn from_trace_csv(
        path: &Path,
        counts_per_rev: u32,
        width_bits: u32,
    ) -> Result<Replay, ReplayError> {
        // a regular file, checked before it is opened (a FIFO would block, /dev/zero has no length)
        let file = crate::input::open_regular(path, FLAG, Some(MAX_REPLAY_BYTES))?;
        // and bounded as it streams: the metadata length of some files is not what they hold
        let file = crate::input::Bounded::new(
            file,
            path,
            FLAG,
            MAX_REPLAY_BYTES,
            Some(MAX_REPLAY_LINE_BYTES),
        );
        Self::from_reader(
            path,
            std::io::BufReader::new(file),
            counts_per_rev,
            width_bits,
        )
    }

    /// [`Replay::from_trace_csv`] on any reader; `path` names it in errors.
    ///
    /// # Errors
    /// As [`Replay::from_trace_csv`].
    pub fn from_reader(
        path: &Path,
        reader: impl std::io::Read,
        counts_per_rev: u32,
        width_bits: u32,
    ) -> Result<Replay, ReplayError> {
        let p = || path.to_path_buf();
        let mut rd = csv::ReaderBuilder::new()
            .has_headers(true)
            .from_reader(reader);
        let header = rd
            .headers()
            .map_err(|e| ReplayError::BadValue {
                path: p(),
                line: 1,
                column: "header",
                value: String::new(),
                why: format!("cannot be read: {e}"),
            })?
            .clone();
        const COLS: [&str; 4] = ["t_s", "q1_rad", "q2_rad", "q3_rad"];
        let mut idx = [0usize; 4];
        for (i, c) in COLS.iter().enumerate() {
            idx[i] = header
                .iter()
                .position(|h| h == *c)
                .ok_or(ReplayError::MissingColumn {
                    path: p(),
                    column: c,
                })?;
        }
        let counts_per_rad = f64::from(counts_per_rev.max(1)) / std::f64::consts::TAU;
        let width = width_bits.clamp(8, 32);
        let mask: u64 = if width == 32 {
            u64::from(u32::MAX)
        } else {
            (1u64 << width) - 1
        };
        let mut counts: Vec<[u32; 3]> = Vec::new();
        let mut ts_ns = 0u64;
        for (row, rec) in rd.records().enumerate() {
            let line = row as u64 + 2;
            let rec = rec.map_err(|e| ReplayError::BadValue {
                path: p(),
                line,
                column: "row",
                value: String::new(),
                why: format!("cannot be read: {e}"),
            })?;
            if counts.len() == MAX_REPLAY_SAMPLES {
                return Err(ReplayError::TooLarge {
                    path: p(),
                    range: Box::new(deltaloop_number::OutOfRange::new(
                        "rows ",
                        MAX_REPLAY_SAMPLES + 1,
                        deltaloop_number::Bound::AtMost(MAX_REPLAY_SAMPLES.into()),
                    )),
                });
            }
            let field = |i: usize| rec.get(idx[i]).unwrap_or("");
            let bad = |i: usize, why: String| ReplayError::BadValue {
                path: p(),
                line,
                column: COLS[i],
                value: field(i).to_string(),
                why,
            };
            let number = |i: usize| -> Result<f64, ReplayError> {
                field(i)
                    .trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| bad(i, "is not a finite number".into()))
            };
            let t = number(0)?;
            if t < 0.0 {
                return Err(bad(0, "is negative".into()));
            }
            let t_ns = deltaloop_number::seconds_to_ns(t);
            let k = counts.len() as u64;
            if k == 1 {
                ts_ns = t_ns;
                if ts_ns == 0 {
                    return Err(bad(0, "repeats the first row's instant".into()));
                }
            }
            if t_ns != k * ts_ns {
                return Err(bad(
                    0,
                    format!(
                        "is not sample {k} ({} s at the recording's Ts of {} ns): a sample is missing (replay a lockstep trace, chained)",
                        k as f64 * ts_ns as f64 * 1e-9,
                        ts_ns
                    ),
                ));
            }
            let mut c = [0u32; 3];
            for (j, cj) in c.iter_mut().enumerate() {
                let q = number(1 + j)?;
                let total = q * counts_per_rad;
                let whole = total.round();
                if whole.abs() > 9.0e15 {
                    let range = deltaloop_number::OutOfRange::new(
                        "gives ",
                        total,
                        deltaloop_number::Bound::Within((-9.0e15).into(), 9.0e15.into()),
                    )
                    .unit(" counts")
                    .note(" counts (a joint's total count, whole counts exact in an f64)");
                    return Err(bad(1 + j, range.to_string()));
                }
                if (total - whole).abs() > COUNT_TOLERANCE {
                    return Err(bad(
                        1 + j,
                        format!(
                            "is {total} counts ({counts_per_rev} counts/rev): not a whole number within {COUNT_TOLERANCE} count"
                        ),
                    ));
                }
                *cj = ((whole as i64 as u64) & mask) as u32;
            }
            counts.push(c);
        }
        Ok(Replay {
            path: p(),
            counts: counts.into(),
            recorded_ts_ns: ts_ns,
        })
    }

    /// Checks that the file covers `cycles` periods (one sample each).
    ///
    /// # Errors
    /// [`ReplayError::TooShort`].
    pub fn check_covers(&self, cycles: u64) -> Result<(), ReplayError> {
        if (self.counts.len() as u64) < cycles {
            return Err(ReplayError::TooShort {
                path: self.path.clone(),
                samples: self.counts.len(),
                needed: cycles,
            });
        }
        Ok(())
    }
}

/// Where the plant's counts come from: the simulated robot or a replay file. Written `sim` or
/// `replay:FILE` on the command line.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum PlantSource {
    /// The simulated robot, integrated in the loop.
    #[default]
    Sim,
    /// The counts of a recorded trace (controller-only).
    Replay(PathBuf),
}

/// A `--plant` value that is neither `sim` nor `replay:FILE`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--plant '{}' is not a plant: it must be 'sim' or 'replay:FILE' (a trace CSV of deltaloop run --trace)", deltaloop_number::cut(.text))]
pub struct UnknownPlant {
    /// The value as given.
    pub text: String,
}

impl std::str::FromStr for PlantSource {
    type Err = UnknownPlant;
    fn from_str(s: &str) -> Result<Self, UnknownPlant> {
        match s {
            "sim" => Ok(PlantSource::Sim),
            _ => match s.strip_prefix("replay:") {
                Some(f) if !f.is_empty() => Ok(PlantSource::Replay(PathBuf::from(f))),
                _ => Err(UnknownPlant {
                    text: s.to_string(),
                }),
            },
        }
    }
}

impl PlantSource {
    /// Loads the replay, if any, for the encoder of `params`.
    ///
    /// # Errors
    /// The file cannot be used ([`ReplayError`]).
    pub fn load(
        &self,
        params: &deltaloop_sim::delta::DeltaParams,
    ) -> Result<Option<Replay>, ReplayError> {
        match self {
            PlantSource::Sim => Ok(None),
            PlantSource::Replay(path) => Replay::from_trace_csv(
                path,
                params.encoder.counts_per_rev,
                params.encoder.width_bits,
            )
            .map(Some),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Result<Replay, ReplayError> {
        Replay::from_reader(Path::new("t.csv"), text.as_bytes(), 10_000, 16)
    }

    const LSB: f64 = std::f64::consts::TAU / 10_000.0;

    #[test]
    fn angles_become_the_raw_counter_values() {
        let text = format!(
            "period,t_s,q1_rad,q2_rad,q3_rad\n0,0.000000000,{:.9e},{:.9e},{:.9e}\n1,0.000050000,{:.9e},0,0\n",
            3.0 * LSB,
            -LSB,
            70_000.0 * LSB,
            4.0 * LSB
        );
        let r = read(&text).unwrap();
        assert_eq!(r.recorded_ts_ns, 50_000);
        // -1 count wraps to 0xffff in a 16-bit counter, 70 000 to 70 000 - 65 536
        assert_eq!(&r.counts[..], &[[3, 0xffff, 70_000 - 65_536], [4, 0, 0]]);
        assert!(r.check_covers(2).is_ok());
        let e = r.check_covers(3).unwrap_err().to_string();
        assert!(e.contains("has 2 samples, the run needs 3"), "{e}");
    }

    #[test]
    fn bad_files_name_line_column_and_value() {
        let e = read("t_s,q1_rad,q2_rad\n").unwrap_err().to_string();
        assert!(e.contains("no column 'q3_rad'"), "{e}");
        let e = read("t_s,q1_rad,q2_rad,q3_rad\n0,0,0,0\n0.00005,0,x,0\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 3, column q2_rad: 'x' is not a finite number"),
            "{e}"
        );
        let half = format!("t_s,q1_rad,q2_rad,q3_rad\n0,{:e},0,0\n", 0.5 * LSB);
        let e = read(&half).unwrap_err().to_string();
        assert!(
            e.contains("line 2, column q1_rad") && e.contains("not a whole number"),
            "{e}"
        );
        // a count too large for a trace: said as a short number with its bound, not 300 digits
        let e = read("t_s,q1_rad,q2_rad,q3_rad\n0,1e300,0,0\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2, column q1_rad: '1e300' gives 1.59")
                && e.contains("out of range: it must be within [-9e15, 9e15] counts"),
            "{e}"
        );
        assert!(e.len() < 300, "{e}");
        let gap = "t_s,q1_rad,q2_rad,q3_rad\n0,0,0,0\n0.00005,0,0,0\n0.00015,0,0,0\n";
        let e = read(gap).unwrap_err().to_string();
        assert!(
            e.contains("line 4, column t_s: '0.00015' is not sample 2"),
            "{e}"
        );
    }

    #[test]
    fn plant_source_parses_sim_and_replay() {
        assert_eq!("sim".parse::<PlantSource>(), Ok(PlantSource::Sim));
        assert_eq!(
            "replay:a/b.csv".parse::<PlantSource>(),
            Ok(PlantSource::Replay("a/b.csv".into()))
        );
        assert_eq!(
            "replay:".parse::<PlantSource>().unwrap_err().to_string(),
            "--plant 'replay:' is not a plant: it must be 'sim' or 'replay:FILE' (a trace CSV of deltaloop run --trace)"
        );
        assert_eq!(
            "live".parse::<PlantSource>(),
            Err(super::UnknownPlant {
                text: "live".into()
            })
        );
    }
}
