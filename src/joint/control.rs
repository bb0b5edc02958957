//! The loop-side nodes of one study run, built from `deltaloop-nodes`: the quintic reference, the
//! state-variable filter and the P-PI or P-P-PI controller with its feedforward.

use super::{RunSpec, StudyConfig, StudyError};
use deltaloop_nodes::design::Scheme;
use deltaloop_nodes::feedforward::Feedforward;
use deltaloop_nodes::regulator::{JointController, Limits, PpiController, PppiController};
use deltaloop_nodes::signals::JointMeasurement;
use deltaloop_nodes::svf::Svf;
use deltaloop_nodes::trajectory::Quintic;
use serde::Serialize;

/// Which velocity the controllers feed back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum VelocitySource {
    /// The drive's velocity, sampled exactly (a tachometer; the paper's reading of section III).
    Measured,
    /// The state-variable filter's `q'f`.
    Filtered,
}

/// The nodes of one run. `step` allocates nothing.
#[derive(Debug)]
pub struct Nodes {
    reference: Quintic,
    svf: Svf,
    controller: JointController,
    velocity: VelocitySource,
}

impl Nodes {
    /// Builds the reference, filter and controller of `spec` under `cfg`.
    ///
    /// # Errors
    /// [`StudyError::Trajectory`], [`StudyError::Filter`] or [`StudyError::Controller`], with the node
    /// crate's error and its numbers.
    pub fn new(cfg: &StudyConfig, spec: RunSpec) -> Result<Self, StudyError> {
        let reference = Quintic::new(
            0.0,
            cfg.move_distance_rad,
            cfg.move_start_s,
            cfg.move_duration_s,
        )?;
        let mut svf = Svf::new(cfg.svf_wn_rad_s, cfg.svf_zeta, cfg.ts_s, cfg.svf)?;
        svf.reset(0.0);
        let limits = Limits {
            u_min: -cfg.drive.voltage_limit_v,
            u_max: cfg.drive.voltage_limit_v,
        };
        let ff = Feedforward {
            velocity: spec.feedforward,
            acceleration: spec.feedforward,
            static_friction: 0.0,
        };
        let (km, ts) = (cfg.design_km, cfg.ts_s);
        let (what, built) = match spec.scheme {
            Scheme::Ppi => (
                "P-PI controller",
                PpiController::new(cfg.ppi, km, ts, limits, ff).map(JointController::Ppi),
            ),
            Scheme::Pppi => (
                "P-P-PI controller",
                PppiController::new(cfg.pppi, km, ts, limits, ff).map(JointController::Pppi),
            ),
            scheme @ Scheme::Pid => return Err(StudyError::Scheme { scheme }),
        };
        let controller = built.map_err(|cause| StudyError::Controller { what, cause })?;
        Ok(Nodes {
            reference,
            svf,
            controller,
            velocity: cfg.velocity,
        })
    }

    /// One sampling instant `t_s` with the measured angle `q` and velocity `dq`: returns the reference
    /// angle and the voltage command (V) to hold until the next instant.
    pub fn step(&mut self, t_s: f64, q: f64, dq: f64) -> (f64, f64) {
        let r = self.reference.sample(t_s);
        let f = self.svf.step(q);
        let m = JointMeasurement {
            q,
            dq: match self.velocity {
                VelocitySource::Measured => dq,
                VelocitySource::Filtered => f.dq,
            },
            ddq: f.ddq,
        };
        let u = self.controller.step(&r, &m);
        (r.q, u)
    }
}
