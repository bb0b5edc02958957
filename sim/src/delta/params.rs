//! The DELTA parameter set: `data/delta-lirmm.toml` embedded as the default, user files merged over it.
//!
//! Every key of the file is documented there (unit, source: PAPER, DERIVED or ASSUMED, and the reason).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::dac::DacParams;
use crate::encoder::EncoderParams;
use deltaloop_number::OutOfRange;

/// The text of `data/delta-lirmm.toml`, the LIRMM DELTA parameter set.
pub const LIRMM_TOML: &str = include_str!("../../../data/delta-lirmm.toml");

/// Errors reading or checking a parameter set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// The text is not valid TOML, has an unknown key, or a value of the wrong type.
    #[error("parameter file: {0}")]
    Toml(String),
    /// A file could not be read.
    #[error("cannot read parameter file {path}: {message}")]
    Io {
        /// The path that was read.
        path: String,
        /// The operating system's message.
        message: String,
    },
    /// A value is outside its allowed interval.
    #[error(transparent)]
    OutOfRange(#[from] OutOfRange),
    /// Two values that must satisfy a relation do not.
    #[error("{what} does not hold: {lhs} against {rhs}")]
    Inconsistent {
        /// The relation, e.g. `mass.upper_arm_inertia_kg_m2 >= upper_arm_mass_kg * upper_arm_cg_m^2`.
        what: &'static str,
        /// Left-hand side value.
        lhs: f64,
        /// Right-hand side value (the bound).
        rhs: f64,
    },
}

impl From<crate::encoder::EncoderError> for ParamError {
    fn from(e: crate::encoder::EncoderError) -> Self {
        ParamError::OutOfRange(e.0)
    }
}

impl From<crate::dac::DacError> for ParamError {
    fn from(e: crate::dac::DacError) -> Self {
        ParamError::OutOfRange(e.0)
    }
}

/// Geometry of the DELTA (section `[geometry]`), metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryParams {
    /// Distance from the base centre to each upper-arm joint axis, m (default 0.20).
    pub base_radius_m: f64,
    /// Distance from the plate centre to each forearm attachment, m (default 0.05).
    pub plate_radius_m: f64,
    /// Upper-arm length, joint axis to elbow, m (default 0.25).
    pub upper_arm_m: f64,
    /// Forearm length, elbow to plate, m (default 0.55).
    pub forearm_m: f64,
}

/// Masses and inertias (section `[mass]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassParams {
    /// Mass of one upper arm, kg (default 0.2).
    pub upper_arm_mass_kg: f64,
    /// Distance of the upper arm's centre of mass from its joint axis, m (default 0.15).
    pub upper_arm_cg_m: f64,
    /// Inertia of one upper arm about its joint axis, kg m^2 (default 6e-3).
    pub upper_arm_inertia_kg_m2: f64,
    /// Mass of one forearm (parallelogram), kg (default 0.1).
    pub forearm_mass_kg: f64,
    /// Fraction of the forearm mass lumped at the elbow; the rest goes to the plate (default 0.5).
    pub forearm_elbow_fraction: f64,
    /// Traveling-plate mass, kg (default 0.25).
    pub plate_mass_kg: f64,
    /// Payload on the plate, kg (default 0).
    pub payload_kg: f64,
    /// Gravity along -z, m/s^2 (default 9.81).
    pub gravity_m_s2: f64,
}

/// Drives: gear, motor, amplifier, friction (section `[drive]`), motor side.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveParams {
    /// Gear reduction: motor angle = ratio x joint angle (eq. 2), default 10.
    pub gear_ratio: f64,
    /// Motor rotor inertia, kg m^2 (default 4e-5).
    pub rotor_inertia_kg_m2: f64,
    /// Motor torque constant, N m/A (default 0.25).
    pub torque_constant_nm_per_a: f64,
    /// Amplifier current limit, A (default 8).
    pub current_limit_a: f64,
    /// Identified sole-arm gain km of eq. 7, motor rad per (V s) (paper: 837.7).
    pub identified_km: f64,
    /// Identified sole-arm time constant Tm of eq. 7, s (paper: 0.4).
    pub identified_tm_s: f64,
    /// Static (breakaway) friction on the motor shaft, N m (paper: 0.05).
    pub static_friction_nm: f64,
    /// Sliding (Coulomb) friction on the motor shaft once moving, N m (default 0.05).
    pub coulomb_friction_nm: f64,
}

/// The home pose (section `[pose]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseParams {
    /// Joint angles at home, rad (joint side), default all 0 (upper arms horizontal).
    pub home_joint_rad: [f64; 3],
}

/// Workspace guard (section `[limits]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitParams {
    /// Lowest joint angle, rad (default -1.0).
    pub joint_min_rad: f64,
    /// Highest joint angle, rad (default 1.5).
    pub joint_max_rad: f64,
    /// Angle margin to a serial or parallel singularity, rad (default 0.02).
    pub singularity_margin_rad: f64,
}

/// One complete DELTA parameter set (the sections of `data/delta-lirmm.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeltaParams {
    /// Geometry.
    pub geometry: GeometryParams,
    /// Masses and inertias.
    pub mass: MassParams,
    /// Gear, motor, amplifier, friction.
    pub drive: DriveParams,
    /// Incremental encoder on each motor shaft.
    pub encoder: EncoderParams,
    /// D/A converter feeding each amplifier.
    pub dac: DacParams,
    /// Home pose.
    pub pose: PoseParams,
    /// Workspace guard.
    pub limits: LimitParams,
}

/// Constants derived from a parameter set (motor side unless named).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DerivedDrive {
    /// Sole-arm motor-side inertia J = Jm + I_arm / N^2, kg m^2.
    pub sole_arm_inertia_kg_m2: f64,
    /// Viscous friction F = J / Tm, N m s/rad.
    pub viscous_nm_s_per_rad: f64,
    /// Motor torque per command volt K_amp kt = km F, N m/V.
    pub torque_per_volt_nm_per_v: f64,
    /// Amplifier transconductance K_amp = km F / kt, A/V.
    pub amplifier_gain_a_per_v: f64,
    /// Largest motor torque, current limit x kt, N m.
    pub max_torque_nm: f64,
}

impl DerivedDrive {
    /// The motor's top speed, rad/s: the largest torque over the viscous friction, the speed no command
    /// can hold above.
    pub fn top_speed_rad_s(&self) -> f64 {
        self.max_torque_nm / self.viscous_nm_s_per_rad
    }

    /// The command that makes the motor torque `torque_nm` (N m), V.
    pub fn volts_for_torque(&self, torque_nm: f64) -> f64 {
        torque_nm / self.torque_per_volt_nm_per_v
    }
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn check(key: &'static str, value: f64, min: f64, max: f64) -> Result<(), ParamError> {
    Ok(OutOfRange::check(key, value, min, max)?)
}

/// The longest parameter file read, bytes (the LIRMM file is under 10 kB).
pub const MAX_FILE_BYTES: u64 = 1 << 20;

impl DeltaParams {
    /// The LIRMM DELTA set embedded from `data/delta-lirmm.toml`.
    pub fn lirmm() -> DeltaParams {
        Self::from_toml_str("").expect("data/delta-lirmm.toml is valid (checked by a test)")
    }

    /// Parses a (possibly partial) parameter file: its keys override the LIRMM defaults.
    ///
    /// # Errors
    /// [`ParamError::Toml`] for bad TOML, unknown keys or wrong types; [`ParamError::OutOfRange`] and
    /// [`ParamError::Inconsistent`] from [`DeltaParams::validate`].
    pub fn from_toml_str(text: &str) -> Result<DeltaParams, ParamError> {
        let mut base: toml::Table = LIRMM_TOML
            .parse()
            .map_err(|e: toml::de::Error| ParamError::Toml(e.to_string()))?;
        let over: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ParamError::Toml(e.to_string()))?;
        merge(&mut base, over);
        let params: DeltaParams = toml::Value::Table(base)
            .try_into()
            .map_err(|e: toml::de::Error| ParamError::Toml(e.to_string()))?;
        params.validate()?;
        Ok(params)
    }

    /// Reads a parameter file (see [`DeltaParams::from_toml_str`]).
    ///
    /// # Errors
    /// [`ParamError::Io`] when the file cannot be read, else as [`DeltaParams::from_toml_str`].
    pub fn from_file(path: impl AsRef<Path>) -> Result<DeltaParams, ParamError> {
        use std::io::Read as _;
        let path = path.as_ref();
        let io = |message: String| ParamError::Io {
            path: path.display().to_string(),
            message,
        };
        // look before opening: opening a FIFO blocks until a writer comes, a device never ends
        if !std::fs::metadata(path)
            .map_err(|e| io(e.to_string()))?
            .is_file()
        {
            return Err(io("not a regular file".into()));
        }
        let file = std::fs::File::open(path).map_err(|e| io(e.to_string()))?;
        if !file.metadata().map_err(|e| io(e.to_string()))?.is_file() {
            return Err(io("not a regular file".into()));
        }
        // a parameter file is a page of text: read at most MAX_FILE_BYTES (+1 to see it is longer)
        let mut text = String::new();
        file.take(MAX_FILE_BYTES + 1)
            .read_to_string(&mut text)
            .map_err(|e| io(e.to_string()))?;
        if text.len() as u64 > MAX_FILE_BYTES {
            return Err(io(format!(
                "longer than {MAX_FILE_BYTES} bytes: not a parameter file"
            )));
        }
        Self::from_toml_str(&text)
    }

    /// Checks every value against its bounds.
    ///
    /// # Errors
    /// The first value out of range, with its key and bound.
    pub fn validate(&self) -> Result<(), ParamError> {
        let g = &self.geometry;
        check("geometry.base_radius_m", g.base_radius_m, 1e-3, 10.0)?;
        check("geometry.plate_radius_m", g.plate_radius_m, 0.0, 10.0)?;
        // a plate wider than the base turns the parallelograms outwards: not a DELTA this model covers
        if g.plate_radius_m >= g.base_radius_m {
            return Err(ParamError::Inconsistent {
                what: "geometry.plate_radius_m < geometry.base_radius_m",
                lhs: g.plate_radius_m,
                rhs: g.base_radius_m,
            });
        }
        check("geometry.upper_arm_m", g.upper_arm_m, 1e-3, 10.0)?;
        check("geometry.forearm_m", g.forearm_m, 1e-3, 10.0)?;
        let m = &self.mass;
        check("mass.upper_arm_mass_kg", m.upper_arm_mass_kg, 0.0, 1e3)?;
        check("mass.upper_arm_cg_m", m.upper_arm_cg_m, 0.0, 10.0)?;
        // the centre of gravity lies on the arm; either key may be the one the user set, so name both
        if m.upper_arm_cg_m > g.upper_arm_m {
            return Err(ParamError::Inconsistent {
                what: "mass.upper_arm_cg_m <= geometry.upper_arm_m",
                lhs: m.upper_arm_cg_m,
                rhs: g.upper_arm_m,
            });
        }
        check(
            "mass.upper_arm_inertia_kg_m2",
            m.upper_arm_inertia_kg_m2,
            0.0,
            1e3,
        )?;
        let min_inertia = m.upper_arm_mass_kg * m.upper_arm_cg_m * m.upper_arm_cg_m;
        if m.upper_arm_inertia_kg_m2 < min_inertia * (1.0 - 1e-12) {
            return Err(ParamError::Inconsistent {
                what: "mass.upper_arm_inertia_kg_m2 >= upper_arm_mass_kg * upper_arm_cg_m^2",
                lhs: m.upper_arm_inertia_kg_m2,
                rhs: min_inertia,
            });
        }
        check("mass.forearm_mass_kg", m.forearm_mass_kg, 0.0, 1e3)?;
        check(
            "mass.forearm_elbow_fraction",
            m.forearm_elbow_fraction,
            0.0,
            1.0,
        )?;
        check("mass.plate_mass_kg", m.plate_mass_kg, 0.0, 1e3)?;
        check("mass.payload_kg", m.payload_kg, 0.0, 1e3)?;
        check("mass.gravity_m_s2", m.gravity_m_s2, 0.0, 100.0)?;
        let d = &self.drive;
        check("drive.gear_ratio", d.gear_ratio, 1.0, 1e3)?;
        check(
            "drive.rotor_inertia_kg_m2",
            d.rotor_inertia_kg_m2,
            1e-9,
            1.0,
        )?;
        check(
            "drive.torque_constant_nm_per_a",
            d.torque_constant_nm_per_a,
            1e-4,
            100.0,
        )?;
        check("drive.current_limit_a", d.current_limit_a, 1e-3, 1e3)?;
        check("drive.identified_km", d.identified_km, 1e-3, 1e7)?;
        check("drive.identified_tm_s", d.identified_tm_s, 1e-5, 1e3)?;
        check("drive.static_friction_nm", d.static_friction_nm, 0.0, 100.0)?;
        check(
            "drive.coulomb_friction_nm",
            d.coulomb_friction_nm,
            0.0,
            d.static_friction_nm,
        )?;
        self.encoder.validate()?;
        self.dac.validate()?;
        let l = &self.limits;
        check(
            "limits.joint_min_rad",
            l.joint_min_rad,
            -std::f64::consts::PI,
            0.0,
        )?;
        check(
            "limits.joint_max_rad",
            l.joint_max_rad,
            0.0,
            std::f64::consts::PI,
        )?;
        check(
            "limits.singularity_margin_rad",
            l.singularity_margin_rad,
            0.0,
            0.5,
        )?;
        for &q in &self.pose.home_joint_rad {
            check("pose.home_joint_rad", q, l.joint_min_rad, l.joint_max_rad)?;
        }
        Ok(())
    }

    /// The drive constants that follow from the identified M(s) (see `data/delta-lirmm.toml`, `[drive]`).
    pub fn derived_drive(&self) -> DerivedDrive {
        let d = &self.drive;
        let n = d.gear_ratio;
        let j = d.rotor_inertia_kg_m2 + self.mass.upper_arm_inertia_kg_m2 / (n * n);
        let f = j / d.identified_tm_s;
        let ku = d.identified_km * f;
        DerivedDrive {
            sole_arm_inertia_kg_m2: j,
            viscous_nm_s_per_rad: f,
            torque_per_volt_nm_per_v: ku,
            amplifier_gain_a_per_v: ku / d.torque_constant_nm_per_a,
            max_torque_nm: d.current_limit_a * d.torque_constant_nm_per_a,
        }
    }
}
