//! Figures of merit of one run of the Fig. 6 study.
//!
//! Definitions (on the sampled error `e_k = q_d(t_k) - q(t_k)`, rad, and on `e0_k`, the error of the same
//! run without disturbance, so that `e_k - e0_k` is the disturbance's own contribution: exactly so in the
//! linear regime, by superposition):
//! - `max_abs_error_rad`: `max |e_k|` over the whole run (dominated by the move when there is no
//!   feedforward).
//! - `rms_error_rad`: `sqrt(mean e_k²)` over the whole run.
//! - `peak_disturbance_error_rad`:
//!   - step: `max |e_k|` over `t_k >=` the onset (0.2 s; the move ended at 0.1 s), as the brief asks. Without
//!     feedforward the move's tail is still tens of mrad at 0.2 s and is included;
//!   - sine: `max |e_k - e0_k|` over `t_k >=` the onset (0 s): the sinusoid acts during the move too, and
//!     without feedforward the move's own error (up to 2 rad) would otherwise swamp its tens of mrad.
//! - `disturbance_only_peak_rad`: `max |e_k - e0_k|` over `t_k >=` the onset, for both tests (the step's
//!   peak without the move's tail).
//! - `recovery_time_s`: step only: from the onset until `|e_k - e0_k|` stays within `recovery_fraction`
//!   (5 %) of `disturbance_only_peak_rad`, i.e. `t_{j+1} - t_onset` with `j` the last sample above the band;
//!   `None` if still above at the end of the run, and `None` for the sine. The disturbance-only error is
//!   used so that the move's tail does not count as "recovery".
//! - `move_settle_time_s`: time after the end of the move until `|e|` stays below 1 % of the move size
//!   (for every run; `None` if never).
//! - `saturated_samples`: sampling periods with the drive's voltage or current limit active.

use super::{DisturbanceKind, RunHistory, RunSpec, StudyConfig};
use serde::Serialize;

/// Figures of merit of one run (see the module docs for the definitions).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RunMetrics {
    /// `max |e|` over the run, rad.
    pub max_abs_error_rad: f64,
    /// RMS error over the run, rad.
    pub rms_error_rad: f64,
    /// The response to the disturbance, after its onset.
    #[serde(flatten)]
    pub disturbance: DisturbanceResponse,
    /// Time after the move's end until `|e|` stays within 1 % of the move size, s.
    pub move_settle_time_s: Option<f64>,
    /// Sampling periods with a drive limit (100 V or 10 A) active.
    pub saturated_samples: u64,
    /// Non-finite commands or drive states met during the run (0 in a healthy run).
    pub nonfinite_samples: u64,
}

/// The error a run's disturbance causes after its onset (see the module docs for the definitions).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DisturbanceResponse {
    /// Step: `max |e|` after the onset; sine: `max |e - e0|` after the onset, rad.
    pub peak_disturbance_error_rad: f64,
    /// Time at which that peak occurs, s.
    pub peak_disturbance_time_s: f64,
    /// `max |e - e0|` after the onset (the disturbance's own error), rad.
    pub disturbance_only_peak_rad: f64,
    /// Step: time from onset until `|e - e0|` stays within the recovery band, s; sine: `None`.
    pub recovery_time_s: Option<f64>,
}

/// Index of the first sample at or after `t_s` (`len` if none).
fn first_at(t: &[f64], t_s: f64) -> usize {
    // A sample time is k Ts; allow for its rounding so that 0.2 s counts as "at 0.2".
    let eps = 1e-9;
    t.iter().position(|&x| x >= t_s - eps).unwrap_or(t.len())
}

/// Time from `t0` until `|e|` stays within `band` over `[from, len)`: `t_{j+1} - t0` with `j` the last
/// sample above the band; `Some(0)` if none is above; `None` if the last sample is above.
fn stays_within(t: &[f64], e: &[f64], from: usize, band: f64, t0: f64) -> Option<f64> {
    match (from..e.len()).rev().find(|&k| e[k].abs() > band) {
        None => Some(0.0),
        Some(j) if j + 1 < e.len() => Some(t[j + 1] - t0),
        Some(_) => None,
    }
}

/// `(max |x_k|, t at the max)` over `k >= from` (`(0, t0)` if empty).
fn peak_of(t: &[f64], x: &[f64], from: usize, t0: f64) -> (f64, f64) {
    let (mut peak, mut at) = (0.0_f64, t0);
    for k in from..x.len() {
        if x[k].abs() > peak {
            peak = x[k].abs();
            at = t[k];
        }
    }
    (peak, at)
}

/// Computes the metrics of a finished run; `undisturbed` is the error history `e0` of the same run without
/// disturbance (when `None` or of another length, `e0 = 0` is used).
pub fn measure(
    cfg: &StudyConfig,
    spec: RunSpec,
    h: &RunHistory,
    undisturbed: Option<&[f64]>,
    nonfinite: u64,
) -> RunMetrics {
    let e = &h.error_rad;
    let t = &h.t_s;
    let n = e.len().max(1) as f64;
    let max_abs = e.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    let de: Vec<f64> = match undisturbed {
        Some(e0) if e0.len() == e.len() => e.iter().zip(e0).map(|(a, b)| a - b).collect(),
        _ => e.clone(),
    };
    let onset = cfg.disturbance(spec.disturbance).onset_s().unwrap_or(0.0);
    let from = first_at(t, onset);
    let (only_peak, only_at) = peak_of(t, &de, from, onset);
    let (peak, peak_t, recovery) = match spec.disturbance {
        DisturbanceKind::Step => {
            let (p, at) = peak_of(t, e, from, onset);
            let rec = stays_within(t, &de, from, cfg.recovery_fraction * only_peak, onset);
            (p, at, rec)
        }
        DisturbanceKind::Sine => (only_peak, only_at, None),
    };
    let move_end = cfg.move_end_s();
    let settle = stays_within(
        t,
        e,
        first_at(t, move_end),
        0.01 * cfg.move_distance_rad.abs(),
        move_end,
    );
    RunMetrics {
        max_abs_error_rad: max_abs,
        rms_error_rad: rms,
        disturbance: DisturbanceResponse {
            peak_disturbance_error_rad: peak,
            peak_disturbance_time_s: peak_t,
            disturbance_only_peak_rad: only_peak,
            recovery_time_s: recovery,
        },
        move_settle_time_s: settle,
        saturated_samples: h.saturated.iter().filter(|&&s| s).count() as u64,
        nonfinite_samples: nonfinite,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deltaloop_nodes::design::Scheme;

    /// A hand-made error history: a decaying pulse after 0.2 s.
    #[test]
    fn metrics_of_a_known_history() {
        let cfg = StudyConfig::default();
        let ts = 0.001;
        let t: Vec<f64> = (0..=500).map(|k| k as f64 * ts).collect();
        let e: Vec<f64> = t
            .iter()
            .map(|&x| {
                if x >= 0.2 - 1e-9 {
                    0.1 * (-(x - 0.2) / 0.02).exp()
                } else {
                    0.0
                }
            })
            .collect();
        let h = RunHistory {
            t_s: t.clone(),
            error_rad: e,
            saturated: vec![false; t.len()],
            ..Default::default()
        };
        let spec = RunSpec {
            scheme: Scheme::Ppi,
            disturbance: DisturbanceKind::Step,
            feedforward: false,
        };
        let m = measure(&cfg, spec, &h, None, 0);
        assert!((m.disturbance.peak_disturbance_error_rad - 0.1).abs() < 1e-12);
        assert!((m.disturbance.peak_disturbance_time_s - 0.2).abs() < 1e-9);
        // 0.1 e^{-x/0.02} <= 0.005 from x = 0.02 ln 20 = 59.9 ms: the first sample inside is at 60 ms.
        let rec = m.disturbance.recovery_time_s.unwrap();
        assert!((rec - 0.060).abs() < 1e-9, "{rec}");
        assert_eq!(m.max_abs_error_rad, 0.1);
        let sine = measure(
            &cfg,
            RunSpec {
                disturbance: DisturbanceKind::Sine,
                ..spec
            },
            &h,
            Some(&vec![0.01; h.t_s.len()]),
            0,
        );
        assert_eq!(sine.disturbance.recovery_time_s, None);
        // The undisturbed error is subtracted: the peak of |e - 0.01| is at the pulse's top.
        assert!((sine.disturbance.peak_disturbance_error_rad - 0.09).abs() < 1e-12);
        // The step's raw peak keeps a tail the disturbance-only one drops.
        let mut tail = h.clone();
        tail.error_rad[200] += 0.5;
        let m = measure(&cfg, spec, &tail, Some(&h.error_rad), 0);
        assert!((m.disturbance.peak_disturbance_error_rad - 0.6).abs() < 1e-12);
        assert!((m.disturbance.disturbance_only_peak_rad - 0.5).abs() < 1e-12);
    }
}
