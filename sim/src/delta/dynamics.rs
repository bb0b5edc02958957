//! The reduced rigid-body model of the DELTA used for computed-torque control, in joint coordinates.
//!
//! Bodies: three upper arms (inertia `I_a` about their joint axes, mass `m_a` at `l_g`), each driven through
//! the gear by a motor whose rotor inertia `J_m` reflects as `N^2 J_m`; each forearm's mass `m_f` split into
//! a point mass `f m_f` at the elbow and `(1 - f) m_f` on the plate; the plate `m_p` plus payload. The
//! plate's mass is `m_P = m_p + m_load + 3 (1 - f) m_f` and moves with `x' = J q'` (see [`super::kinematics`]).
//!
//! Energy: `T = 1/2 sum_i I_i q_i'^2 + 1/2 m_P |x'|^2` with `I_i = I_a + N^2 J_m + f m_f L_a^2`, and
//! `V = m_P g z - sum_i G_a sin q_i` with `G_a = (m_a l_g + f m_f L_a) g`. Lagrange with the loop-closure
//! constraints (virtual work through `J`) gives, on the joint side,
//!
//! `B(q) q'' + n(q, q') = tau`, `B = diag(I_i) + m_P J^T J`,
//! `n = m_P J^T (Jx^-1 h(q, q') + g e_z) - G_a cos q`,
//!
//! which is eq. (1) of the paper; `tau` is the gear output torque `N (tau_motor - friction)` minus the
//! reflected viscous friction `N^2 F q'`, so that on the motor side this is eq. (3) with `K_r = N`.
//!
//! The sole-arm configuration (section V, first set of tests) has one motor with its upper arm only: no
//! forearm, no plate, no coupling: `(I_a + N^2 J_m) q_1'' - G_1 cos q_1 = tau_1`, `G_1 = m_a l_g g`.

// The per-joint loops index several arrays in step.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Matrix3, Vector3};

use super::kinematics::{dot3, inverse3, Jacobian, KinError, Kinematics};
use super::params::DeltaParams;

/// The two configurations of section V.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Configuration {
    /// One motor (joint 1) with its upper arm only, through the gear: no coupling. Joints 2 and 3 are
    /// absent (they stay at home and read their home counts).
    SoleArm,
    /// The whole robot: three chains and the traveling plate.
    WholeRobot,
}

/// Precomputed constants of the reduced model (joint side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    /// The kinematics.
    pub kin: Kinematics,
    /// The configuration.
    pub config: Configuration,
    /// Gear ratio `N`.
    pub gear: f64,
    /// Diagonal inertia `I_i` of each actuated arm, joint side, kg m^2 (rotor included).
    pub arm_inertia: f64,
    /// Arm gravity coefficient `G_a`, N m (gravity torque on the arm `G_a cos q`, pulling it down).
    pub arm_gravity: f64,
    /// Plate mass `m_P` (0 for the sole arm), kg.
    pub plate_mass: f64,
    /// Gravity, m/s^2.
    pub g: f64,
    /// Base radius `R`, m (for the elbow position).
    pub base_radius_m: f64,
}

/// The result of one forward-dynamics evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accel {
    /// Joint accelerations, rad/s^2 (0 for held joints).
    pub ddq: Vector3<f64>,
    /// For each held joint, the joint-side torque the holding friction must cancel, N m (0 otherwise).
    pub holding: Vector3<f64>,
}

impl Model {
    /// Builds the model of `config` from a parameter set.
    pub fn new(p: &DeltaParams, config: Configuration) -> Model {
        let kin = Kinematics::new(&p.geometry, p.limits.singularity_margin_rad);
        let m = &p.mass;
        let n = p.drive.gear_ratio;
        let g = m.gravity_m_s2;
        let la = p.geometry.upper_arm_m;
        let (elbow_mass, plate_mass) = match config {
            Configuration::SoleArm => (0.0, 0.0),
            Configuration::WholeRobot => (
                m.forearm_elbow_fraction * m.forearm_mass_kg,
                m.plate_mass_kg
                    + m.payload_kg
                    + 3.0 * (1.0 - m.forearm_elbow_fraction) * m.forearm_mass_kg,
            ),
        };
        Model {
            kin,
            config,
            gear: n,
            arm_inertia: m.upper_arm_inertia_kg_m2
                + n * n * p.drive.rotor_inertia_kg_m2
                + elbow_mass * la * la,
            arm_gravity: (m.upper_arm_mass_kg * m.upper_arm_cg_m + elbow_mass * la) * g,
            plate_mass,
            g,
            base_radius_m: p.geometry.base_radius_m,
        }
    }

    /// The Jacobian terms at `q` (whole robot).
    ///
    /// # Errors
    /// See [`Kinematics::jacobian`].
    #[inline]
    pub fn jacobian(&self, q: &[f64; 3]) -> Result<Jacobian, KinError> {
        self.kin.jacobian(q)
    }

    /// Inertia matrix `B(q)` (joint side), kg m^2. Sole arm: `diag(I, 0, 0)`.
    pub fn inertia(&self, q: &[f64; 3]) -> Result<Matrix3<f64>, KinError> {
        match self.config {
            Configuration::SoleArm => Ok(Matrix3::new(
                self.arm_inertia,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )),
            Configuration::WholeRobot => {
                let jac = self.kin.jacobian(q)?;
                Ok(Matrix3::from_diagonal_element(self.arm_inertia)
                    + jac.j.transpose() * jac.j * self.plate_mass)
            }
        }
    }

    /// `n(q, q')` of eq. (1): velocity-product and gravity torques, joint side, N m.
    pub fn bias(&self, q: &[f64; 3], dq: &[f64; 3]) -> Result<Vector3<f64>, KinError> {
        let dqv = Vector3::from(*dq);
        match self.config {
            Configuration::SoleArm => Ok(Vector3::new(-self.arm_gravity * q[0].cos(), 0.0, 0.0)),
            Configuration::WholeRobot => {
                let jac = self.kin.jacobian(q)?;
                Ok(self.bias_with(&jac, q, &dqv))
            }
        }
    }

    #[inline]
    fn bias_with(&self, jac: &Jacobian, q: &[f64; 3], dq: &Vector3<f64>) -> Vector3<f64> {
        let mut f = jac.jx_inv * jac.h(dq);
        f.z += self.g;
        let mut n = jac.j.tr_mul(&f) * self.plate_mass;
        for i in 0..3 {
            n[i] -= self.arm_gravity * q[i].cos();
        }
        n
    }

    /// The joint torques that hold the robot at rest at `q` against gravity, N m (joint side): `n(q, 0)`.
    ///
    /// # Errors
    /// See [`Kinematics::jacobian`].
    pub fn gravity_torque(&self, q: &[f64; 3]) -> Result<Vector3<f64>, KinError> {
        self.bias(q, &[0.0; 3])
    }

    /// Inverse dynamics `tau = B(q) q'' + n(q, q')` (joint side, no friction), N m.
    ///
    /// # Errors
    /// See [`Kinematics::jacobian`].
    pub fn inverse_dynamics(
        &self,
        q: &[f64; 3],
        dq: &[f64; 3],
        ddq: &[f64; 3],
    ) -> Result<Vector3<f64>, KinError> {
        Ok(self.inertia(q)? * Vector3::from(*ddq) + self.bias(q, dq)?)
    }

    /// Forward dynamics `q'' = B^-1 (tau - n)` of eq. (1), with some joints held at rest: a held joint has
    /// `q_i'' = 0` and the torque its friction must cancel is returned in `holding`. `tau` is the joint-side
    /// applied torque (gear output minus reflected viscous friction), N m.
    ///
    /// Written for 3x3 on plain arrays (no matrix type, nothing allocated): the Jacobian terms of
    /// [`Kinematics::terms`](super::kinematics::Kinematics::terms), `B = diag(I_i) + m_P J^T J` as six dot
    /// products of the columns of `J`, and the symmetric system solved by its adjugate. Equal to
    /// [`Model::forward_dynamics_reference`] to rounding (tested to 1e-12 relative).
    ///
    /// # Errors
    /// See [`Kinematics::jacobian`] (whole robot only; the sole arm never fails).
    #[inline]
    pub fn forward_dynamics(
        &self,
        q: &[f64; 3],
        dq: &[f64; 3],
        tau: &[f64; 3],
        held: [bool; 3],
    ) -> Result<Accel, KinError> {
        if self.config == Configuration::SoleArm {
            return self.forward_dynamics_reference(q, dq, tau, held);
        }
        let t = self.kin.terms(q)?;
        let mp = self.plate_mass;
        // Plate velocity x' = J q', then h_i = (s_i . c_i) q_i'^2 - |x' - b_i q_i'|^2.
        let mut xd = [0.0; 3];
        for a in 0..3 {
            xd[a] = t.j[0][a] * dq[0] + t.j[1][a] * dq[1] + t.j[2][a] * dq[2];
        }
        let mut h = [0.0; 3];
        for i in 0..3 {
            let sd = [
                xd[0] - t.b[i][0] * dq[i],
                xd[1] - t.b[i][1] * dq[i],
                xd[2] - t.b[i][2] * dq[i],
            ];
            h[i] = dot3(&t.s[i], &t.c[i]) * dq[i] * dq[i] - dot3(&sd, &sd);
        }
        // f = Jx^-1 h + g e_z; n = m_P J^T f - G_a cos q; rhs = tau - n.
        let mut f = [0.0; 3];
        for a in 0..3 {
            f[a] = (t.adj[0][a] * h[0] + t.adj[1][a] * h[1] + t.adj[2][a] * h[2]) * t.inv_det;
        }
        f[2] += self.g;
        let mut rhs = [0.0; 3];
        for k in 0..3 {
            let n = dot3(&t.j[k], &f) * mp - self.arm_gravity * t.sin_cos[k].1;
            rhs[k] = tau[k] - n;
        }
        // B = diag(I) + m_P J^T J (symmetric).
        let ia = self.arm_inertia;
        let b00 = ia + mp * dot3(&t.j[0], &t.j[0]);
        let b11 = ia + mp * dot3(&t.j[1], &t.j[1]);
        let b22 = ia + mp * dot3(&t.j[2], &t.j[2]);
        let b01 = mp * dot3(&t.j[0], &t.j[1]);
        let b02 = mp * dot3(&t.j[0], &t.j[2]);
        let b12 = mp * dot3(&t.j[1], &t.j[2]);
        // A held joint: its row and column replaced by the identity's, its right-hand side by 0.
        let (mut a00, mut a11, mut a22, mut a01, mut a02, mut a12) = (b00, b11, b22, b01, b02, b12);
        let mut r = rhs;
        if held[0] {
            (a00, a01, a02, r[0]) = (1.0, 0.0, 0.0, 0.0);
        }
        if held[1] {
            (a11, a01, a12, r[1]) = (1.0, 0.0, 0.0, 0.0);
        }
        if held[2] {
            (a22, a02, a12, r[2]) = (1.0, 0.0, 0.0, 0.0);
        }
        let c00 = a11 * a22 - a12 * a12;
        let c01 = a02 * a12 - a01 * a22;
        let c02 = a01 * a12 - a02 * a11;
        let c11 = a00 * a22 - a02 * a02;
        let c12 = a01 * a02 - a00 * a12;
        let c22 = a00 * a11 - a01 * a01;
        let inv = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02);
        let ddq = Vector3::new(
            (c00 * r[0] + c01 * r[1] + c02 * r[2]) * inv,
            (c01 * r[0] + c11 * r[1] + c12 * r[2]) * inv,
            (c02 * r[0] + c12 * r[1] + c22 * r[2]) * inv,
        );
        let mut holding = Vector3::zeros();
        if held[0] || held[1] || held[2] {
            let bq = [
                b00 * ddq[0] + b01 * ddq[1] + b02 * ddq[2],
                b01 * ddq[0] + b11 * ddq[1] + b12 * ddq[2],
                b02 * ddq[0] + b12 * ddq[1] + b22 * ddq[2],
            ];
            for i in 0..3 {
                if held[i] {
                    holding[i] = rhs[i] - bq[i];
                }
            }
        }
        Ok(Accel { ddq, holding })
    }

    /// The general formulation of [`Model::forward_dynamics`], through nalgebra matrices and
    /// [`Kinematics::jacobian`](super::kinematics::Kinematics::jacobian): the step of the plant before the
    /// 3x3 rewrite, kept as the independent reference the fast one is tested against (and benchmarked
    /// beside it, `cargo bench --bench plant`). Forward dynamics by solving the 3x3 system, with some joints
    /// held at rest:
    /// a held joint has `q_i'' = 0` and the torque its friction must cancel is returned in `holding`.
    /// `tau` is the joint-side applied torque (gear output minus reflected viscous friction), N m.
    ///
    /// # Errors
    /// See [`Kinematics::jacobian`] (whole robot only; the sole arm never fails).
    #[inline]
    pub fn forward_dynamics_reference(
        &self,
        q: &[f64; 3],
        dq: &[f64; 3],
        tau: &[f64; 3],
        held: [bool; 3],
    ) -> Result<Accel, KinError> {
        match self.config {
            Configuration::SoleArm => {
                let net = tau[0] + self.arm_gravity * q[0].cos();
                if held[0] {
                    Ok(Accel {
                        ddq: Vector3::zeros(),
                        holding: Vector3::new(net, 0.0, 0.0),
                    })
                } else {
                    Ok(Accel {
                        ddq: Vector3::new(net / self.arm_inertia, 0.0, 0.0),
                        holding: Vector3::zeros(),
                    })
                }
            }
            Configuration::WholeRobot => {
                let dqv = Vector3::from(*dq);
                let jac = self.kin.jacobian(q)?;
                let rhs = Vector3::from(*tau) - self.bias_with(&jac, q, &dqv);
                let b = Matrix3::from_diagonal_element(self.arm_inertia)
                    + jac.j.tr_mul(&jac.j) * self.plate_mass;
                let mut a = b;
                let mut r = rhs;
                for i in 0..3 {
                    if held[i] {
                        for k in 0..3 {
                            a[(i, k)] = 0.0;
                            a[(k, i)] = 0.0;
                        }
                        a[(i, i)] = 1.0;
                        r[i] = 0.0;
                    }
                }
                let det = a.determinant();
                let ddq = inverse3(&a, det) * r;
                let mut holding = Vector3::zeros();
                if held.iter().any(|&h| h) {
                    let bq = b * ddq;
                    for i in 0..3 {
                        if held[i] {
                            holding[i] = rhs[i] - bq[i];
                        }
                    }
                }
                Ok(Accel { ddq, holding })
            }
        }
    }

    /// Kinetic energy `T`, J.
    ///
    /// # Errors
    /// See [`Kinematics::jacobian`].
    pub fn kinetic_energy(&self, q: &[f64; 3], dq: &[f64; 3]) -> Result<f64, KinError> {
        let dqv = Vector3::from(*dq);
        let arms = match self.config {
            Configuration::SoleArm => dq[0] * dq[0],
            Configuration::WholeRobot => dqv.norm_squared(),
        };
        let plate = match self.config {
            Configuration::SoleArm => 0.0,
            Configuration::WholeRobot => {
                (self.kin.jacobian(q)?.j * dqv).norm_squared() * self.plate_mass
            }
        };
        Ok(0.5 * (self.arm_inertia * arms + plate))
    }

    /// Potential energy `V` (zero with the arms horizontal and the plate at z = 0), J.
    ///
    /// # Errors
    /// [`KinError::Unreachable`] outside the workspace.
    pub fn potential_energy(&self, q: &[f64; 3]) -> Result<f64, KinError> {
        match self.config {
            Configuration::SoleArm => Ok(-self.arm_gravity * q[0].sin()),
            Configuration::WholeRobot => {
                let x = self.kin.forward(q)?;
                Ok(self.plate_mass * self.g * x.z
                    - self.arm_gravity * (q[0].sin() + q[1].sin() + q[2].sin()))
            }
        }
    }
}
