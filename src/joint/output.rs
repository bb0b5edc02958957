//! Files and text of the study: per-run CSV time histories, the JSON summary and the printed table.
//! Every file is written atomically (a temporary name in the same folder, then a rename), so that a failed
//! run never leaves a half-written result behind.

use super::{PeakRatio, RunResult};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

pub use crate::files::{write_atomic, OutputSet};

/// The CSV text of a run's history: `t_s,reference_rad,position_rad,error_rad,command_v,disturbance_nm,
/// saturated` (one row per sampling instant; floats in Rust's shortest round-trip form).
pub fn history_csv(run: &RunResult) -> Result<Vec<u8>, csv::Error> {
    let h = &run.history;
    let mut w = csv::Writer::from_writer(Vec::with_capacity(h.t_s.len() * 80));
    w.write_record([
        "t_s",
        "reference_rad",
        "position_rad",
        "error_rad",
        "command_v",
        "disturbance_nm",
        "saturated",
    ])?;
    for k in 0..h.t_s.len() {
        w.write_record([
            h.t_s[k].to_string(),
            h.reference_rad[k].to_string(),
            h.position_rad[k].to_string(),
            h.error_rad[k].to_string(),
            h.command_v[k].to_string(),
            h.disturbance_nm[k].to_string(),
            u8::from(h.saturated[k]).to_string(),
        ])?;
    }
    w.into_inner().map_err(|e| e.into_error().into())
}

/// Why the runs' CSV files cannot be staged ([`write_csvs`]).
#[derive(Debug, thiserror::Error)]
pub enum HistoryCsvError {
    /// A run's history cannot be formatted as CSV; `path` is the file it was for.
    #[error("formatting {}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: csv::Error,
    },
    /// The file cannot be staged.
    #[error(transparent)]
    Output(#[from] crate::files::OutputError),
}

/// Stages `<dir>/<stem>.csv` for every run in `set` (written when the set is committed); returns the paths.
///
/// # Errors
/// The first CSV or I/O error.
pub fn write_csvs(
    set: &mut OutputSet,
    dir: &Path,
    runs: &[RunResult],
) -> Result<Vec<PathBuf>, HistoryCsvError> {
    let mut paths = Vec::with_capacity(runs.len());
    for run in runs {
        let path = dir.join(format!("{}.csv", run.spec.stem()));
        let bytes = history_csv(run).map_err(|source| HistoryCsvError::Format {
            path: path.clone(),
            source,
        })?;
        set.add(&path, &bytes)?;
        paths.push(path);
    }
    Ok(paths)
}

/// The `--json` summary: one object per run with `scheme`, `disturbance`, `feedforward`,
/// `max_abs_error_rad`, `rms_error_rad`, `peak_disturbance_error_rad`, `recovery_time_s` (number or null),
/// and the extra keys `disturbance_only_peak_rad`, `peak_disturbance_time_s`, `move_settle_time_s`, `saturated_samples`,
/// `nonfinite_samples`.
pub fn summary_json(runs: &[RunResult]) -> serde_json::Value {
    serde_json::Value::Array(
        runs.iter()
            .map(|r| {
                let m = &r.metrics;
                serde_json::json!({
                    "scheme": r.spec.scheme.key(),
                    "disturbance": r.spec.disturbance.key(),
                    "feedforward": r.spec.feedforward,
                    "max_abs_error_rad": m.max_abs_error_rad,
                    "rms_error_rad": m.rms_error_rad,
                    "peak_disturbance_error_rad": m.disturbance.peak_disturbance_error_rad,
                    "recovery_time_s": m.disturbance.recovery_time_s,
                    "disturbance_only_peak_rad": m.disturbance.disturbance_only_peak_rad,
                    "peak_disturbance_time_s": m.disturbance.peak_disturbance_time_s,
                    "move_settle_time_s": m.move_settle_time_s,
                    "saturated_samples": m.saturated_samples,
                    "nonfinite_samples": m.nonfinite_samples,
                })
            })
            .collect(),
    )
}

fn opt_ms(x: Option<f64>) -> String {
    x.map_or_else(|| "-".to_string(), |v| format!("{:.1}", v * 1e3))
}

/// The human-readable table: one row per run, then the P-PI / P-P-PI peak-error ratios.
pub fn table(runs: &[RunResult], ratios: &[PeakRatio]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<9} {:<5} {:<3} {:>11} {:>10} {:>14} {:>9} {:>14} {:>11} {:>10} {:>5}",
        "scheme",
        "dist",
        "ff",
        "max|e| mrad",
        "rms e mrad",
        "peak dist mrad",
        "peak at s",
        "dist-only mrad",
        "recovery ms",
        "settle ms",
        "sat"
    );
    for r in runs {
        let m = &r.metrics;
        let _ = writeln!(
            s,
            "{:<9} {:<5} {:<3} {:>11.3} {:>10.3} {:>14.3} {:>9.3} {:>14.3} {:>11} {:>10} {:>5}",
            r.spec.scheme.label(),
            r.spec.disturbance.key(),
            if r.spec.feedforward { "on" } else { "off" },
            m.max_abs_error_rad * 1e3,
            m.rms_error_rad * 1e3,
            m.disturbance.peak_disturbance_error_rad * 1e3,
            m.disturbance.peak_disturbance_time_s,
            m.disturbance.disturbance_only_peak_rad * 1e3,
            opt_ms(m.disturbance.recovery_time_s),
            opt_ms(m.move_settle_time_s),
            m.saturated_samples,
        );
        if m.nonfinite_samples > 0 {
            let _ = writeln!(
                s,
                "  ^ {} non-finite samples in this run",
                m.nonfinite_samples
            );
        }
    }
    if !ratios.is_empty() {
        let _ = writeln!(
            s,
            "\npeak disturbance error ratio P-PI / P-P-PI (XR ratio 1000/289.17 = {:.2}):",
            1000.0 / 289.17
        );
        for q in ratios {
            let _ = writeln!(
                s,
                "  {:<4} ff {:<3}: peak {:8.3} / {:7.3} mrad = {:.2}   disturbance-only {:8.3} / {:7.3} mrad = {:.2}",
                q.disturbance.key(),
                if q.feedforward { "on" } else { "off" },
                q.ppi_rad * 1e3,
                q.pppi_rad * 1e3,
                q.ratio,
                q.ppi_only_rad * 1e3,
                q.pppi_only_rad * 1e3,
                q.ratio_only
            );
        }
    }
    s
}
