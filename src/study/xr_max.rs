//! `deltaloop study xr-max`: for each sampling time, policy (or command delay) and configuration, the
//! largest XR at which the simulated loop stays stable in the time domain (the criterion of
//! [`super::instability`]), to 2 %, beside the linear prediction and the paper's value.
//!
//! The search of one point: P-P-PI with every feedforward term, joint 1 moving 5000 counts in 0.075 s (the
//! section V move), 0.3 s of loop time. Start at XR 5 (just above the design minimum `wn^2/km` = 4.71);
//! scan upward by factors of 1.25 until a run is unstable; bisect the bracket geometrically until
//! `hi/lo <= 1 + tolerance`; when the two ends' envelope rates straddle the growth threshold, one secant
//! step between them places the crossing inside the bracket (else the stable end is the answer).

use deltaloop_nodes::design::{design_pppi, DesignSpec, MotorModel};
use deltaloop_nodes::svf::SvfDiscretization;
use deltaloop_sim::delta::Configuration;
use deltaloop_sim::delta::DeltaParams;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::CaseError;
use super::instability::{Criterion, Verdict};
use super::lockstep::Misses;
use super::{home_inertia_ratio, paper_xr, run_case, Case, PlantChange};
use crate::analysis::loops::{BreakPoint, LoopConfig, Measurements, PlantModel, SvfParams};
use crate::analysis::sampled::is_stable_sampled;

type Result<T> = std::result::Result<T, CaseError>;

/// The XR the searches start at (above the design minimum `wn^2/km` = 4.71 of section V).
pub const XR_START: f64 = 5.0;
/// Relative width of the final bracket (the 2 %).
pub const TOLERANCE: f64 = 0.02;
/// Loop time of one search run, s: the move (10 ms to 85 ms) and 215 ms after it.
pub const RUN_S: f64 = 0.3;

/// One point of a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// Sampling period, s.
    pub ts_s: f64,
    /// `chained` or `pipelined` (the policy whose delay is used, or `custom` with `--delay-periods`).
    pub policy: &'static str,
    /// Command delay, periods.
    pub delay_periods: f64,
    /// Sole arm or whole robot.
    pub arm: Configuration,
}

/// The search's settings.
#[derive(Debug, Clone, Copy)]
pub struct Search {
    /// Relative bracket width.
    pub tolerance: f64,
    /// Largest XR tried.
    pub xr_cap: f64,
    /// Loop time of each run, s.
    pub run_s: f64,
    /// The criterion.
    pub criterion: Criterion,
    /// State-variable filter, rad/s.
    pub svf_wn_rad_s: f64,
    /// Changes to the robot.
    pub plant: PlantChange,
    /// Drop every n-th D/A value (0: none), as a real-time run's deadline misses.
    pub miss_every: u64,
}

impl Search {
    /// The dropped D/A values of a run of `cycles` periods.
    pub fn misses(&self, cycles: u64) -> Misses {
        Misses {
            periods: cycles
                .checked_div(self.miss_every)
                .map_or_else(Vec::new, |n| (1..=n).map(|i| i * self.miss_every).collect()),
        }
    }
}

impl Default for Search {
    fn default() -> Self {
        Search {
            tolerance: TOLERANCE,
            xr_cap: 5000.0,
            run_s: RUN_S,
            criterion: Criterion::default(),
            svf_wn_rad_s: super::PAPER_SVF_WN_RAD_S,
            plant: PlantChange::default(),
            miss_every: 0,
        }
    }
}

/// What the search of one point found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Found {
    /// The largest stable XR (None: unstable or faulted already at [`XR_START`]).
    pub xr_max: Option<f64>,
    /// The final bracket (stable, unstable); the unstable end is None when the cap was stable.
    pub bracket: (f64, Option<f64>),
    /// Envelope rates at the bracket's ends, 1/s (None: not measurable there, e.g. a fault).
    pub rates_per_s: (Option<f64>, Option<f64>),
    /// Why the unstable end is unstable (`grows`, `saturated`, `plant-fault`, `non-finite`).
    pub unstable_reason: Option<String>,
    /// Runs made.
    pub runs: u32,
    /// Runs that faulted (plant fault or non-finite command).
    pub faulted_runs: u32,
    /// The stable end hunted (small friction/quantization oscillation after the first died out).
    pub hunting_at_xr_max: bool,
}

/// One row of the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct XrMaxRow {
    /// Position in the whole sweep (shards keep it, merge sorts by it).
    pub index: usize,
    /// Sampling period, s.
    pub ts_s: f64,
    /// `chained`, `pipelined` or `custom`.
    pub policy: String,
    /// `sole-arm` or `whole-robot`.
    pub configuration: String,
    /// Command delay, periods.
    pub delay_periods: f64,
    /// The time-domain answer (null: unstable or faulted at XR 5).
    pub xr_max_time_domain: Option<f64>,
    /// The linear prediction (null for a fractional delay, which the sampled analysis does not take).
    pub xr_max_linear: Option<f64>,
    /// The paper's value at this Ts (null where it has none).
    pub paper_xr: Option<f64>,
    /// `ok`, `faulted` (every run of the search faulted), `unstable-at-start` or `stable-at-cap`.
    pub status: String,
    /// The search's details.
    pub search: Found,
    /// Ablations, where time domain and linear disagree by more than 15 %.
    pub ablations: Vec<Ablation>,
}

/// One ablation run of a point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ablation {
    /// What was changed.
    pub change: String,
    /// The time-domain answer with it.
    pub xr_max_time_domain: Option<f64>,
}

/// Runs one case at `xr` and judges it.
///
/// # Errors
/// The case cannot be built.
pub fn judge_at(point: &Point, xr: f64, search: &Search) -> Result<Verdict> {
    let mut case = Case::section_v(xr, point.ts_s, point.arm);
    case.delay_periods = point.delay_periods;
    case.duration_s = search.run_s;
    case.svf_wn_rad_s = search.svf_wn_rad_s;
    case.plant = search.plant;
    let run = run_case(&case, &search.misses(case.cycles()))?;
    Ok(search.criterion.judge(&run, case.move_end_s()))
}

/// Searches one point; `on_run` is called after every run.
///
/// # Errors
/// A case cannot be built.
pub fn search_point(point: &Point, search: &Search, on_run: &(dyn Fn() + Sync)) -> Result<Found> {
    let mut runs = 0u32;
    let mut faulted = 0u32;
    let mut judge = |xr: f64| -> Result<Verdict> {
        let v = judge_at(point, xr, search)?;
        runs += 1;
        if matches!(
            v.reason,
            super::instability::Reason::PlantFault | super::instability::Reason::NonFinite
        ) {
            faulted += 1;
        }
        on_run();
        Ok(v)
    };
    let first = judge(XR_START)?;
    if !first.stable {
        return Ok(Found {
            xr_max: None,
            bracket: (XR_START, Some(XR_START)),
            rates_per_s: (None, first.rate_per_s),
            unstable_reason: Some(reason_key(&first)),
            runs,
            faulted_runs: faulted,
            hunting_at_xr_max: false,
        });
    }
    let (mut lo, mut v_lo) = (XR_START, first);
    let mut hi: Option<(f64, Verdict)> = None;
    while lo < search.xr_cap {
        let next = (lo * 1.25).min(search.xr_cap);
        let v = judge(next)?;
        if v.stable {
            (lo, v_lo) = (next, v);
        } else {
            hi = Some((next, v));
            break;
        }
    }
    let Some((mut hi, mut v_hi)) = hi else {
        return Ok(Found {
            xr_max: Some(lo),
            bracket: (lo, None),
            rates_per_s: (v_lo.rate_per_s, None),
            unstable_reason: None,
            runs,
            faulted_runs: faulted,
            hunting_at_xr_max: v_lo.hunting,
        });
    };
    while hi / lo > 1.0 + search.tolerance {
        let mid = (lo * hi).sqrt();
        let v = judge(mid)?;
        if v.stable {
            (lo, v_lo) = (mid, v);
        } else {
            (hi, v_hi) = (mid, v);
        }
    }
    // one secant step on the rate over its threshold, when the two ends straddle it
    let over = |v: &Verdict| match (v.rate_per_s, v.threshold_per_s) {
        (Some(r), Some(t)) if r.is_finite() => Some(r - t),
        _ => None,
    };
    let xr = match (over(&v_lo), over(&v_hi)) {
        (Some(a), Some(b)) if a < 0.0 && b > 0.0 => lo + (hi - lo) * (-a) / (b - a),
        _ => lo,
    };
    Ok(Found {
        xr_max: Some(xr),
        bracket: (lo, Some(hi)),
        rates_per_s: (v_lo.rate_per_s, v_hi.rate_per_s),
        unstable_reason: Some(reason_key(&v_hi)),
        runs,
        faulted_runs: faulted,
        hunting_at_xr_max: v_lo.hunting,
    })
}

fn reason_key(v: &Verdict) -> String {
    serde_json::to_value(v.reason)
        .ok()
        .and_then(|x| x.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// The linear prediction: the sampled loop of `analysis::sampled` (ZOH plant, Tustin PI, the ZOH-discretized
/// filter, `delay` samples of command delay) with the gains designed on the identified sole-arm model (as
/// the boards do) and the plant's time constant scaled by the configuration's inertia at the home pose.
/// None for a fractional delay, or when even [`XR_START`] is unstable. Bisected to a relative 1e-4.
///
/// # Errors
/// A design or analysis error.
pub fn linear_xr_max(
    ts_s: f64,
    delay_periods: f64,
    arm: Configuration,
    svf_wn_rad_s: f64,
) -> Result<Option<f64>> {
    if delay_periods.fract() != 0.0 {
        return Ok(None);
    }
    let delay = delay_periods as usize;
    let p = DeltaParams::lirmm();
    let model = MotorModel {
        km: p.drive.identified_km,
        tm_s: p.drive.identified_tm_s,
    };
    let ratio = home_inertia_ratio(&p, arm)?;
    let spec = DesignSpec {
        wn_rad_s: 62.8,
        zeta: 0.7,
    };
    let svf = SvfParams {
        wn_rad_s: svf_wn_rad_s,
        zeta: 0.5,
    };
    let stable_at = |xr: f64| -> Result<bool> {
        let d = design_pppi(&model, &spec, xr, None)
            .map_err(|source| CaseError::Design { xr, source })?;
        let cfg = LoopConfig {
            plant: PlantModel {
                km: model.km,
                tm_s: model.tm_s * ratio,
                amp_tau_s: None,
            },
            controller: d.gains.into(),
            svf: Some(svf),
            measurements: Measurements::PAPER,
            break_point: BreakPoint::PlantInput,
        };
        Ok(is_stable_sampled(
            &cfg,
            ts_s,
            SvfDiscretization::Zoh,
            delay,
        )?)
    };
    crate::analysis::sampled::largest_passing(XR_START, 1e6, stable_at)
}

/// The sweep's points in their canonical order (Ts, then policy, then configuration).
pub fn points(ts: &[f64], policies: &[(&'static str, f64)], arms: &[Configuration]) -> Vec<Point> {
    let mut out = Vec::new();
    for &ts_s in ts {
        for &(policy, delay_periods) in policies {
            for &arm in arms {
                out.push(Point {
                    ts_s,
                    policy,
                    delay_periods,
                    arm,
                });
            }
        }
    }
    out
}

/// Searches the points `(index, point)` in parallel; `on_run` after every run.
///
/// # Errors
/// A case cannot be built, or the linear analysis fails.
pub fn run(
    points: &[(usize, Point)],
    search: &Search,
    ablate: bool,
    on_run: &(dyn Fn() + Sync),
) -> Result<Vec<XrMaxRow>> {
    let mut rows: Vec<XrMaxRow> = points
        .par_iter()
        .map(|(index, p)| -> Result<XrMaxRow> {
            let found = search_point(p, search, on_run)?;
            let linear = linear_xr_max(p.ts_s, p.delay_periods, p.arm, search.svf_wn_rad_s)?;
            let status = if found.runs > 0 && found.faulted_runs == found.runs {
                "faulted"
            } else if found.xr_max.is_none() {
                "unstable-at-start"
            } else if found.bracket.1.is_none() {
                "stable-at-cap"
            } else {
                "ok"
            };
            let mut ablations = Vec::new();
            if let (true, Some(td), Some(lin)) = (ablate, found.xr_max, linear) {
                if (td / lin - 1.0).abs() > 0.15 {
                    let no_friction = Search {
                        plant: PlantChange {
                            friction_off: true,
                            ..search.plant
                        },
                        ..*search
                    };
                    ablations.push(Ablation {
                        change: "friction-off".into(),
                        xr_max_time_domain: search_point(p, &no_friction, on_run)?.xr_max,
                    });
                    let fine = Search {
                        plant: PlantChange {
                            fine_encoder: true,
                            ..search.plant
                        },
                        ..*search
                    };
                    ablations.push(Ablation {
                        change: "quantization-off".into(),
                        xr_max_time_domain: search_point(p, &fine, on_run)?.xr_max,
                    });
                    if p.arm == Configuration::WholeRobot {
                        let sole = Point {
                            arm: Configuration::SoleArm,
                            ..*p
                        };
                        ablations.push(Ablation {
                            change: "sole-arm-inertia".into(),
                            xr_max_time_domain: search_point(&sole, search, on_run)?.xr_max,
                        });
                    }
                }
            }
            Ok(XrMaxRow {
                index: *index,
                ts_s: p.ts_s,
                policy: p.policy.into(),
                configuration: p.arm.key().into(),
                delay_periods: p.delay_periods,
                xr_max_time_domain: if status == "faulted" {
                    None
                } else {
                    found.xr_max
                },
                xr_max_linear: linear,
                paper_xr: paper_xr(p.ts_s),
                status: status.into(),
                search: found,
                ablations,
            })
        })
        .collect::<Result<_>>()?;
    rows.sort_by_key(|r| r.index);
    Ok(rows)
}

/// The readable table.
pub fn table(rows: &[XrMaxRow]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "largest stable XR (P-P-PI, section V move of joint 1, time domain to {:.0} %, linear with the same delay)",
        TOLERANCE * 100.0
    );
    let _ = writeln!(
        s,
        "  Ts (ms)  policy     delay  configuration  time domain  linear   paper  status       runs  limit"
    );
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2}"));
    for r in rows {
        let _ = writeln!(
            s,
            "  {:7.4}  {:9}  {:5.2}  {:13}  {:>11}  {:>6}  {:>6}  {:11}  {:4}  {}{}",
            r.ts_s * 1e3,
            r.policy,
            r.delay_periods,
            r.configuration,
            f(r.xr_max_time_domain),
            f(r.xr_max_linear),
            f(r.paper_xr),
            r.status,
            r.search.runs,
            r.search.unstable_reason.as_deref().unwrap_or("-"),
            if r.search.hunting_at_xr_max {
                " (hunts at XR max)"
            } else {
                ""
            }
        );
        for a in &r.ablations {
            let _ = writeln!(
                s,
                "      ablation {:18} {}",
                a.change,
                f(a.xr_max_time_domain)
            );
        }
    }
    s
}
