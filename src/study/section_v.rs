//! `deltaloop study section-v`: every case of the paper's Figs. 8, 9 and 10 — P-PI and P-P-PI, sole arm
//! and whole robot, the four feedforward labels 1-4 (none, static friction, velocity and acceleration,
//! both), at 0.3, 0.2 and 0.16 ms — with the paper's move: joint 1 alone, 5000 counts in 0.075 s, the
//! pipelined boards (3 periods of command delay), lockstep.

use deltaloop_nodes::design::{design_ppi, DesignSpec, MotorModel, Scheme};
use deltaloop_sim::delta::Configuration;
use deltaloop_sim::delta::DeltaParams;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::CaseError;
use super::instability::Criterion;
use super::lockstep::{LoopRun, Misses};
use super::{run_case, Case, Feedforward};

type Result<T> = std::result::Result<T, CaseError>;

/// Loop time of each run, s: the move (10 to 85 ms) and 215 ms of settling.
pub const RUN_S: f64 = 0.3;

/// One panel of the paper's figures: one scheme, XR, Ts and configuration, four feedforward labels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Panel {
    /// File stem and name, as the scenarios in `scenarios/`.
    pub name: &'static str,
    /// The figure's caption, short.
    pub caption: &'static str,
    /// The scheme.
    pub scheme: Scheme,
    /// XR (P-P-PI; P-PI's follows from its design).
    pub xr: f64,
    /// Sampling time, s.
    pub ts_s: f64,
    /// Configuration.
    pub arm: Configuration,
}

/// The panels of Figs. 8, 9 and 10.
pub const PANELS: [Panel; 6] = [
    Panel {
        name: "fig8-ppi-sole-arm",
        caption: "Fig. 8 (a, b): P-PI, sole arm, 0.3 ms",
        scheme: Scheme::Ppi,
        xr: 0.0,
        ts_s: 0.3e-3,
        arm: Configuration::SoleArm,
    },
    Panel {
        name: "fig8-ppi-whole-robot",
        caption: "Fig. 8 (c, d): P-PI, whole robot, 0.3 ms",
        scheme: Scheme::Ppi,
        xr: 0.0,
        ts_s: 0.3e-3,
        arm: Configuration::WholeRobot,
    },
    Panel {
        name: "fig9-pppi-xr10-sole-arm",
        caption: "Fig. 9 (a): P-P-PI XR 10, sole arm, 0.3 ms",
        scheme: Scheme::Pppi,
        xr: 10.0,
        ts_s: 0.3e-3,
        arm: Configuration::SoleArm,
    },
    Panel {
        name: "fig9-pppi-xr10-whole-robot",
        caption: "Fig. 9 (b): P-P-PI XR 10, whole robot, 0.3 ms",
        scheme: Scheme::Pppi,
        xr: 10.0,
        ts_s: 0.3e-3,
        arm: Configuration::WholeRobot,
    },
    Panel {
        name: "fig10a-pppi-xr15-0.2ms",
        caption: "Fig. 10 (a): P-P-PI XR 15, whole robot, 0.2 ms",
        scheme: Scheme::Pppi,
        xr: 15.0,
        ts_s: 0.2e-3,
        arm: Configuration::WholeRobot,
    },
    Panel {
        name: "fig10b-pppi-xr18-0.16ms",
        caption: "Fig. 10 (b): P-P-PI XR 18, whole robot, 0.16 ms",
        scheme: Scheme::Pppi,
        xr: 18.0,
        ts_s: 0.16e-3,
        arm: Configuration::WholeRobot,
    },
];

/// One row of the JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SectionVRow {
    /// `<panel>-ff<label>`.
    pub name: String,
    /// `ppi` or `pppi`.
    pub scheme: String,
    /// The rejection factor of the design (P-PI's follows from its design: 4.7).
    pub xr: f64,
    /// Sampling time, s.
    pub ts_s: f64,
    /// `sole-arm` or `whole-robot`.
    pub configuration: String,
    /// The paper's feedforward label 1-4.
    pub feedforward: u8,
    /// What the run did (its fields are the row's in the JSON).
    #[serde(flatten)]
    pub outcome: SectionVOutcome,
}

/// What one section V run did: the joints' largest errors and the verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SectionVOutcome {
    /// Largest |error| of joint 1 over the run, counts (null when the run faulted).
    pub max_abs_error_counts: Option<f64>,
    /// Largest |error| of joints 2 and 3 (held at home against the coupling), counts.
    pub max_abs_error_held_counts: Option<f64>,
    /// `ok`, `unstable` (by the criterion of `xr-max`) or `faulted: <why>`.
    pub status: String,
}

/// The P-PI design's rejection factor (section III with the identified model), for the table.
pub fn ppi_xr() -> f64 {
    let p = DeltaParams::lirmm();
    design_ppi(
        &MotorModel {
            km: p.drive.identified_km,
            tm_s: p.drive.identified_tm_s,
        },
        &DesignSpec {
            wn_rad_s: 62.8,
            zeta: 0.7,
        },
    )
    .map(|d| d.gains.xr())
    .unwrap_or(f64::NAN)
}

/// The case of one panel and label.
pub fn case(panel: &Panel, ff: Feedforward) -> Case {
    Case {
        scheme: panel.scheme,
        feedforward: ff,
        duration_s: RUN_S,
        ..Case::section_v(panel.xr, panel.ts_s, panel.arm)
    }
}

/// Runs every case (in parallel); returns the rows and the runs, panel-major, labels 1-4 within a panel.
///
/// # Errors
/// A case cannot be built.
pub fn run(on_run: &(dyn Fn() + Sync)) -> Result<(Vec<SectionVRow>, Vec<LoopRun>)> {
    let cases: Vec<(Panel, Feedforward)> = PANELS
        .iter()
        .flat_map(|p| Feedforward::ALL.map(|f| (*p, f)))
        .collect();
    let xr_ppi = ppi_xr();
    let out: Vec<(SectionVRow, LoopRun)> = cases
        .par_iter()
        .map(|(panel, ff)| -> Result<(SectionVRow, LoopRun)> {
            let c = case(panel, *ff);
            let r = run_case(&c, &Misses::default())?;
            on_run();
            let verdict = Criterion::default().judge(&r, c.move_end_s());
            let faulted = r.plant_fault.clone().or_else(|| {
                (r.non_finite > 0).then(|| format!("{} non-finite commands", r.non_finite))
            });
            let status = match (&faulted, verdict.stable) {
                (Some(f), _) => format!("faulted: {f}"),
                (None, false) => "unstable".to_string(),
                (None, true) => "ok".to_string(),
            };
            let ok = faulted.is_none();
            let row = SectionVRow {
                name: format!("{}-ff{}", panel.name, ff.label()),
                scheme: panel.scheme.key().into(),
                xr: match panel.scheme {
                    Scheme::Ppi => (xr_ppi * 100.0).round() / 100.0,
                    Scheme::Pppi | Scheme::Pid => panel.xr,
                },
                ts_s: panel.ts_s,
                configuration: panel.arm.key().into(),
                feedforward: ff.label(),
                outcome: SectionVOutcome {
                    max_abs_error_counts: ok.then_some(r.max_abs_error_counts[0]),
                    max_abs_error_held_counts: ok
                        .then_some(r.max_abs_error_counts[1].max(r.max_abs_error_counts[2])),
                    status,
                },
            };
            Ok((row, r))
        })
        .collect::<Result<_>>()?;
    Ok(out.into_iter().unzip())
}

/// The readable table: one line per panel, the four labels' largest error of joint 1.
pub fn table(rows: &[SectionVRow]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "section V, joint 1 moving 5000 counts in 0.075 s, pipelined, lockstep: largest |error| of joint 1 (counts) by feedforward label"
    );
    let _ = writeln!(
        s,
        "  1 none, 2 static friction, 3 velocity + acceleration, 4 both"
    );
    let _ = writeln!(
        s,
        "  {:28} {:>6} {:>8} {:>8} {:>8} {:>8}",
        "panel", "XR", "1", "2", "3", "4"
    );
    for chunk in rows.chunks(4) {
        let name = chunk[0]
            .name
            .rsplit_once("-ff")
            .map_or(chunk[0].name.as_str(), |(n, _)| n);
        let cells: Vec<String> = chunk
            .iter()
            .map(
                |r| match (r.outcome.max_abs_error_counts, r.outcome.status.as_str()) {
                    (Some(e), "ok") => format!("{e:8.0}"),
                    (Some(e), _) => format!("{e:7.0}*"),
                    (None, _) => format!("{:>8}", "faulted"),
                },
            )
            .collect();
        let _ = writeln!(s, "  {:28} {:6.2} {}", name, chunk[0].xr, cells.join(" "));
    }
    if rows.iter().any(|r| r.outcome.status == "unstable") {
        let _ = writeln!(s, "  * unstable by the xr-max criterion");
    }
    s
}
