//! What the cycle time buys: section V's law (sampling time -> largest stable XR -> tracking error) pushed
//! to its limit in the nonlinear loop (the real boards and the simulated DELTA robot, in lockstep), down to
//! this machine's cycle time. See `docs/sampling-study.md`.
//!
//! * [`lockstep`]: the single-threaded lockstep loop with a command delay of any (fractional) number of
//!   periods; 0 and 3 periods are, bit for bit, the runtime's chained and pipelined lockstep.
//! * [`instability`]: the instability criterion (decay or growth rate of the command's oscillation envelope).
//! * [`xr_max`]: the largest stable XR in the time domain, beside the linear prediction and the paper.
//! * [`ts_curve`]: tracking error against the sampling time.
//! * [`section_v`]: every case of the paper's Figs. 8, 9, 10.
//! * [`robustness`]: payload and drive inertia against the paper's designs.
//! * [`shard`]: `--shard K/N` and `study merge`.
//! * [`error`]: [`CaseError`], why a case or its linear prediction cannot be made.
//! * the SVGs are drawn in [`crate::plot::study`].
//!
//! Every place where a study sets fields of a [`Scenario`] is [`scenario_for`].

pub mod error;
pub mod instability;
pub mod lockstep;
pub mod robustness;
pub mod section_v;
pub mod shard;
pub mod ts_curve;
pub mod xr_max;

pub use error::CaseError;

type Result<T> = std::result::Result<T, CaseError>;

use deltaloop_nodes::design::Scheme;
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant, Model};
use deltaloop_sim::friction::Stiction;
use serde::{Deserialize, Serialize};

use crate::runtime::{Mode, Placement, Policy};
use crate::scenario::Scenario;

/// The paper's feedforward labels 1-4 of Figs. 8-10.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Feedforward {
    /// 1: none.
    None,
    /// 2: static friction only.
    StaticFriction,
    /// 3: velocity and acceleration.
    Velocity,
    /// 4: both.
    Both,
}

impl Feedforward {
    /// All four, in the paper's order.
    pub const ALL: [Feedforward; 4] = [
        Feedforward::None,
        Feedforward::StaticFriction,
        Feedforward::Velocity,
        Feedforward::Both,
    ];

    /// The paper's label, 1-4.
    pub fn label(self) -> u8 {
        match self {
            Feedforward::None => 1,
            Feedforward::StaticFriction => 2,
            Feedforward::Velocity => 3,
            Feedforward::Both => 4,
        }
    }

    /// (velocity and acceleration, static friction).
    pub fn terms(self) -> (bool, bool) {
        match self {
            Feedforward::None => (false, false),
            Feedforward::StaticFriction => (false, true),
            Feedforward::Velocity => (true, false),
            Feedforward::Both => (true, true),
        }
    }
}

/// Changes to the simulated robot against the identified one (robustness and ablations); the controller
/// keeps its design from the identified model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantChange {
    /// Payload on the plate, kg (whole robot only).
    pub payload_kg: f64,
    /// Motor-side drive inertia (rotor and upper arm) over the identified one; viscous friction and torque per
    /// volt are kept, so the motor's time constant scales with it.
    pub inertia_scale: f64,
    /// Dry (static and Coulomb) friction removed.
    pub friction_off: bool,
    /// Encoder quantization practically removed: [`FINE_COUNTS_PER_REV`] counts per revolution instead of
    /// 10 000, on the plant and the encoder board (errors are still reported in 10 000-count units).
    pub fine_encoder: bool,
}

/// The finest encoder the simulator takes, counts per motor revolution (2^24, 1678 times the paper's).
pub const FINE_COUNTS_PER_REV: u32 = 1 << 24;

impl Default for PlantChange {
    fn default() -> Self {
        PlantChange {
            payload_kg: 0.0,
            inertia_scale: 1.0,
            friction_off: false,
            fine_encoder: false,
        }
    }
}

/// The sampling times of the paper's section V, s, with the rejection factor the boards reached at each.
pub const PAPER_XR_BY_TS: [(f64, f64); 3] = [(0.3e-3, 10.0), (0.2e-3, 15.0), (0.16e-3, 18.0)];

/// The paper's XR at `ts_s` (within 0.5 %), if it has one.
pub fn paper_xr(ts_s: f64) -> Option<f64> {
    PAPER_XR_BY_TS
        .iter()
        .find(|(t, _)| (ts_s / t - 1.0).abs() < 5e-3)
        .map(|&(_, xr)| xr)
}

/// One lockstep run of a study: what to run, all of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Case {
    /// The scheme.
    pub scheme: Scheme,
    /// Disturbance rejection factor (P-P-PI; ignored by P-PI, whose design fixes it).
    pub xr: f64,
    /// Sampling period, s.
    pub ts_s: f64,
    /// Periods between a sample and the latch of the D/A value computed from it, beyond the chained
    /// policy's: 0 chained, 3 pipelined; fractional values allowed.
    pub delay_periods: f64,
    /// Sole arm or whole robot.
    pub arm: Configuration,
    /// Feedforward label.
    pub feedforward: Feedforward,
    /// Which joints move (the paper: joint 1 alone).
    pub moving: [bool; 3],
    /// Run length, s of loop time.
    pub duration_s: f64,
    /// State-variable filter natural frequency, rad/s (paper: 200 pi).
    pub svf_wn_rad_s: f64,
    /// The robot against the identified one.
    pub plant: PlantChange,
}

/// The paper's state-variable filter frequency, rad/s ("200 pi rad/s").
pub const PAPER_SVF_WN_RAD_S: f64 = 200.0 * std::f64::consts::PI;

/// Start of the section V move, s (the scenarios' default).
pub const MOVE_START_S: f64 = 0.01;
/// Duration of the section V move, s.
pub const MOVE_S: f64 = 0.075;

impl Case {
    /// The paper's section V move of joint 1 under P-P-PI with every feedforward term, pipelined.
    pub fn section_v(xr: f64, ts_s: f64, arm: Configuration) -> Case {
        Case {
            scheme: Scheme::Pppi,
            xr,
            ts_s,
            delay_periods: 3.0,
            arm,
            feedforward: Feedforward::Both,
            moving: [true, false, false],
            duration_s: 0.3,
            svf_wn_rad_s: PAPER_SVF_WN_RAD_S,
            plant: PlantChange::default(),
        }
    }

    /// The end of the move, s.
    pub fn move_end_s(&self) -> f64 {
        MOVE_START_S + MOVE_S
    }

    /// Periods of a run of the whole case: `duration_s / ts_s`, rounded.
    pub fn cycles(&self) -> u64 {
        (self.duration_s / self.ts_s).round() as u64
    }
}

/// Runs `case` in lockstep for its whole duration ([`Case::cycles`] periods of `ts_s`, its command delay)
/// with the samples `misses` lost.
///
/// # Errors
/// The case's nodes cannot be built ([`build_nodes`]).
pub fn run_case(case: &Case, misses: &lockstep::Misses) -> Result<lockstep::LoopRun> {
    Ok(lockstep::run(
        build_nodes(case)?,
        case.ts_s,
        case.cycles(),
        case.delay_periods,
        misses,
    ))
}

/// The command delay of a policy, periods (what `--delay-periods` overrides): the sequential loop's, 0
/// chained and 3 pipelined.
pub use crate::runtime::sequential::policy_delay_periods;

/// The scenario of a case: the ONE place where the studies set fields of [`Scenario`]. Lockstep, chained
/// (the delay is applied by [`lockstep::run`]), one move.
pub fn scenario_for(case: &Case) -> Scenario {
    let mut s = Scenario {
        name: format!(
            "study-{}-xr{}-{}us-{}",
            case.scheme.key(),
            case.xr,
            case.ts_s * 1e6,
            case.arm.key()
        ),
        ..Scenario::default()
    };
    s.robot.configuration = case.arm;
    s.timing.mode = Mode::Lockstep;
    s.timing.policy = Policy::Chained;
    s.timing.placement = Placement::sequential();
    // the studies look for where the loop goes unstable: the safe-state trips would hide it
    s.faults.trips = false;
    s.timing.ts_s = case.ts_s;
    s.timing.duration_s = case.duration_s;
    s.timing.cycles = 0;
    s.control.law.scheme = Some(case.scheme);
    s.control.law.xr = Some(case.xr);
    let (vel, fric) = case.feedforward.terms();
    s.control.feedforward_velocity = vel;
    s.control.feedforward_acceleration = vel;
    s.control.feedforward_friction = fric;
    s.control.svf_wn_rad_s = case.svf_wn_rad_s;
    s.trajectory.moving = case.moving;
    s.trajectory.start_s = MOVE_START_S;
    s.trajectory.move_s = MOVE_S;
    // one move in the run: the dwell after it outlasts every study run
    s.trajectory.dwell_s = case.duration_s.max(1.0);
    s
}

/// The identified parameter set with a [`PlantChange`] applied.
///
/// # Errors
/// A change the parameter set cannot take (e.g. an inertia below the upper arm's own `m cg^2`), named.
pub fn changed_params(change: &PlantChange) -> Result<DeltaParams> {
    let mut p = DeltaParams::lirmm();
    p.mass.payload_kg = change.payload_kg;
    if change.fine_encoder {
        p.encoder.counts_per_rev = FINE_COUNTS_PER_REV;
    }
    let s = change.inertia_scale;
    deltaloop_number::OutOfRange::test(
        "inertia scale ",
        s,
        "",
        deltaloop_number::Bound::Within(0.45.into(), 3.0.into()),
        "",
    )?;
    if s != 1.0 {
        let n2 = p.drive.gear_ratio * p.drive.gear_ratio;
        let j = p.drive.rotor_inertia_kg_m2 + p.mass.upper_arm_inertia_kg_m2 / n2;
        let min_arm = p.mass.upper_arm_mass_kg * p.mass.upper_arm_cg_m * p.mass.upper_arm_cg_m;
        let arm = (p.mass.upper_arm_inertia_kg_m2 * s).max(min_arm);
        let rotor = s * j - arm / n2;
        if rotor <= 0.0 {
            return Err(CaseError::InertiaBelowArm {
                scale: s,
                drive: s * j,
                arm: arm / n2,
            });
        }
        p.mass.upper_arm_inertia_kg_m2 = arm;
        p.drive.rotor_inertia_kg_m2 = rotor;
        // keep f = J/Tm and ku = km f: the same motor and amplifier driving a different inertia
        p.drive.identified_tm_s *= s;
    }
    p.validate()
        .map_err(|e| CaseError::ChangedParams(Box::new(e)))?;
    Ok(p)
}

/// The motor-side inertia of joint 1 at the home pose over the sole arm's (the factor by which the whole
/// robot's plate and forearms lengthen the motor's time constant there), from the simulator's mass matrix.
pub fn home_inertia_ratio(params: &DeltaParams, arm: Configuration) -> Result<f64> {
    let q = params.pose.home_joint_rad;
    let b = |c: Configuration| -> Result<f64> {
        let m = Model::new(params, c);
        Ok(m.inertia(&q).map_err(CaseError::Inertia)?[(0, 0)])
    };
    Ok(b(arm)? / b(Configuration::SoleArm)?)
}

/// Builds the nodes of a case (the scenario's, with the plant rebuilt when the case changes it).
///
/// # Errors
/// The scenario or the changed plant cannot be built.
pub fn build_nodes(case: &Case) -> Result<crate::runtime::Nodes> {
    let scenario = scenario_for(case);
    let built = scenario
        .build(false, None)
        .map_err(|e| CaseError::Scenario {
            name: scenario.name.clone(),
            source: Box::new(e),
        })?;
    let mut nodes = built.nodes;
    if case.plant != PlantChange::default() {
        let p = changed_params(&case.plant)?;
        let substeps = nodes.plant.substeps();
        let mut plant = DeltaPlant::new(&p, case.arm, substeps)
            .map_err(|e| CaseError::ChangedPlant(Box::new(e)))?;
        if case.plant.friction_off {
            let f = plant.drive().viscous_nm_s_per_rad;
            plant.set_friction(f, Stiction::NONE);
        }
        nodes.plant = plant;
        if case.plant.fine_encoder {
            nodes.encoder = deltaloop_nodes::boards::EncoderBoard::new(
                FINE_COUNTS_PER_REV,
                p.encoder.width_bits,
                scenario.control.svf_wn_rad_s,
                scenario.control.svf_zeta,
                case.ts_s,
                deltaloop_nodes::svf::SvfDiscretization::Zoh,
            )
            .map_err(|e| CaseError::FineEncoder(Box::new(e)))?;
        }
    }
    Ok(nodes)
}

/// Encoder counts per motor radian of the identified set.
pub fn counts_per_rad() -> f64 {
    f64::from(DeltaParams::lirmm().encoder.counts_per_rev) / std::f64::consts::TAU
}
