//! `deltaloop study robustness`: the paper's designs (P-PI at 0.3 ms, P-P-PI XR 10 at 0.3 ms and XR 18 at
//! 0.16 ms, all designed on the identified sole-arm model) on a robot that is not the identified one: a
//! payload on the plate (0 to 1 kg) and a drive inertia from -50 % to +100 % of the identified one (viscous
//! friction and torque per volt kept, so the motor's time constant scales with it). The section V move of
//! joint 1 on the whole robot, every feedforward term: the tracking error, and whether the loop stays
//! stable (the criterion of `xr-max`).

use deltaloop_sim::delta::Configuration;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::CaseError;
use super::instability::Criterion;
use super::lockstep::Misses;
use super::{run_case, Case, PlantChange};
use deltaloop_nodes::design::Scheme;

type Result<T> = std::result::Result<T, CaseError>;

/// Payloads tried, kg.
pub const PAYLOADS_KG: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];
/// Drive inertia over the identified one.
pub const INERTIA_SCALES: [f64; 6] = [0.5, 0.75, 1.0, 1.25, 1.5, 2.0];

/// One of the paper's designs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Design {
    /// Short name.
    pub name: &'static str,
    /// The scheme.
    pub scheme: Scheme,
    /// XR (P-P-PI).
    pub xr: f64,
    /// Sampling time, s.
    pub ts_s: f64,
}

/// The designs of section V.
pub const DESIGNS: [Design; 3] = [
    Design {
        name: "P-PI 0.3 ms",
        scheme: Scheme::Ppi,
        xr: 0.0,
        ts_s: 0.3e-3,
    },
    Design {
        name: "P-P-PI XR 10 0.3 ms",
        scheme: Scheme::Pppi,
        xr: 10.0,
        ts_s: 0.3e-3,
    },
    Design {
        name: "P-P-PI XR 18 0.16 ms",
        scheme: Scheme::Pppi,
        xr: 18.0,
        ts_s: 0.16e-3,
    },
];

/// One row of the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustRow {
    /// The design.
    pub design: String,
    /// `ppi` or `pppi`.
    pub scheme: String,
    /// Sampling time, s.
    pub ts_s: f64,
    /// `payload` or `inertia`: which is varied.
    pub varied: String,
    /// Payload, kg.
    pub payload_kg: f64,
    /// Drive inertia over the identified one.
    pub inertia_scale: f64,
    /// Largest |error| of joint 1, counts (null when the run faulted).
    pub max_abs_error_counts: Option<f64>,
    /// Stable by the criterion.
    pub stable: bool,
    /// `ok`, `unstable (<reason>)` or `faulted: <why>`.
    pub status: String,
}

/// Runs every design against every payload and inertia (in parallel).
///
/// # Errors
/// A case cannot be built.
pub fn run(on_run: &(dyn Fn() + Sync)) -> Result<Vec<RobustRow>> {
    let mut jobs = Vec::new();
    for d in DESIGNS {
        for p in PAYLOADS_KG {
            jobs.push((d, "payload", p, 1.0));
        }
        for s in INERTIA_SCALES {
            jobs.push((d, "inertia", 0.0, s));
        }
    }
    jobs.par_iter()
        .map(
            |&(d, varied, payload_kg, inertia_scale)| -> Result<RobustRow> {
                let case = Case {
                    scheme: d.scheme,
                    plant: PlantChange {
                        payload_kg,
                        inertia_scale,
                        ..PlantChange::default()
                    },
                    ..Case::section_v(d.xr, d.ts_s, Configuration::WholeRobot)
                };
                let r = run_case(&case, &Misses::default())?;
                on_run();
                let v = Criterion::default().judge(&r, case.move_end_s());
                let fault = r.plant_fault.clone();
                let status = match (&fault, v.stable) {
                    (Some(f), _) => format!("faulted: {f}"),
                    (None, true) => "ok".into(),
                    (None, false) => format!(
                        "unstable ({})",
                        serde_json::to_value(v.reason)
                            .ok()
                            .and_then(|x| x.as_str().map(str::to_string))
                            .unwrap_or_default()
                    ),
                };
                Ok(RobustRow {
                    design: d.name.into(),
                    scheme: d.scheme.key().into(),
                    ts_s: d.ts_s,
                    varied: varied.into(),
                    payload_kg,
                    inertia_scale,
                    max_abs_error_counts: fault.is_none().then_some(r.max_abs_error_counts[0]),
                    stable: v.stable,
                    status,
                })
            },
        )
        .collect()
}

/// The readable table.
pub fn table(rows: &[RobustRow]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "robustness: section V move of joint 1, whole robot, feedforward; largest |error| of joint 1 (counts), * unstable"
    );
    for varied in ["payload", "inertia"] {
        let xs: Vec<f64> = if varied == "payload" {
            PAYLOADS_KG.to_vec()
        } else {
            INERTIA_SCALES.to_vec()
        };
        let head: Vec<String> = xs
            .iter()
            .map(|x| {
                if varied == "payload" {
                    format!("{x:.2} kg")
                } else {
                    format!("{:+.0} %", (x - 1.0) * 100.0)
                }
            })
            .collect();
        let _ = writeln!(
            s,
            "  {:22} {}",
            format!("{varied}:"),
            head.iter().map(|h| format!("{h:>9}")).collect::<String>()
        );
        for d in DESIGNS {
            let cells: String = rows
                .iter()
                .filter(|r| r.design == d.name && r.varied == varied)
                .map(|r| match r.max_abs_error_counts {
                    None => format!("{:>9}", "faulted"),
                    Some(e) if r.stable => format!("{e:9.0}"),
                    Some(e) => format!("{:>9}", format!("{e:.0}*")),
                })
                .collect();
            let _ = writeln!(s, "  {:22} {}", d.name, cells);
        }
    }
    s
}
