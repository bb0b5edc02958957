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

use super::kinematics::{inverse3, Jacobian, KinError, Kinematics};
use super::lanes::L4;
use super::params::DeltaParams;
use super::trig::sin_cos;

/// The two configurations of section V. Named `sole-arm` and `whole-robot` (alias `whole`) in files, on the
/// command line and in reports ([`Configuration::key`], [`std::str::FromStr`], serde as that text).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(into = "&'static str", try_from = "String")]
pub enum Configuration {
    /// One motor (joint 1) with its upper arm only, through the gear: no coupling. Joints 2 and 3 are
    /// absent (they stay at home and read their home counts).
    SoleArm,
    /// The whole robot: three chains and the traveling plate.
    WholeRobot,
}

impl Configuration {
    /// Both, in the order the studies list them.
    pub const ALL: [Configuration; 2] = [Configuration::SoleArm, Configuration::WholeRobot];

    /// `sole-arm` or `whole-robot`.
    pub fn key(self) -> &'static str {
        match self {
            Configuration::SoleArm => "sole-arm",
            Configuration::WholeRobot => "whole-robot",
        }
    }
}

impl std::fmt::Display for Configuration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.key())
    }
}

/// A name that is not a [`Configuration`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("configuration '{}' is not one of: whole-robot sole-arm", deltaloop_number::cut(.0))]
pub struct UnknownConfiguration(pub String);

impl std::str::FromStr for Configuration {
    type Err = UnknownConfiguration;
    fn from_str(s: &str) -> Result<Configuration, UnknownConfiguration> {
        match s {
            "sole-arm" => Ok(Configuration::SoleArm),
            "whole-robot" | "whole" => Ok(Configuration::WholeRobot),
            other => Err(UnknownConfiguration(other.to_string())),
        }
    }
}

impl TryFrom<String> for Configuration {
    type Error = UnknownConfiguration;
    fn try_from(s: String) -> Result<Configuration, UnknownConfiguration> {
        s.parse()
    }
}

impl From<Configuration> for &'static str {
    fn from(c: Configuration) -> &'static str {
        c.key()
    }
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

/// The part of one whole-robot forward-dynamics evaluation that depends on the joint angles only
/// ([`Model::stage_positions`]), for [`Model::stage_rates`]; per-chain values in lanes ([`L4`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StagePositions {
    /// `sin q_i`.
    pub sin: L4,
    /// `cos q_i`.
    pub cos: L4,
    /// `s_i . b_i`, m^2/rad.
    pub jq: L4,
    /// `s_i . c_i - L_a^2`, m^2/rad^2.
    pub sc_la: L4,
    /// `s_iz`, m.
    pub sz: L4,
    /// The x, y and z coordinates of the adjugate columns of `Jx`, m^2.
    pub adj: [L4; 3],
    /// The columns of the cofactor matrix of the multipliers' matrix `A` (symmetric).
    pub cof: [L4; 3],
    /// `m_P (s_i . b_i)`.
    pub mp_jq: L4,
    /// `(det Jx)^2`, m^6.
    pub det2: f64,
    /// `2 L_a det Jx`.
    pub two_la_det: f64,
    /// `1 / (det A (det Jx)^2)`.
    pub inv: f64,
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
    /// Whole robot: [`Model::forward_dynamics_at`] at `(sin q_i, cos q_i)` (the inlined
    /// [`sin_cos`]). Equal to [`Model::forward_dynamics_reference`] to rounding
    /// (tested to 1e-12 relative).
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
        let sc = [sin_cos(q[0]), sin_cos(q[1]), sin_cos(q[2])];
        self.forward_dynamics_at(&sc, dq, tau, held)
    }

    /// The whole robot's forward dynamics at the joint angles whose `(sin q_i, cos q_i)` are `sc`, written
    /// for 3x3 on plain arrays (nothing allocated), in the loop-closure multipliers rather than through `J`:
    /// with the constraint forces `m_P mu_i s_i` on the plate (along the forearms),
    ///
    /// `m_P (x'' + g e_z) = m_P sum_i mu_i s_i`, `I q_i'' = tau_i + G_a cos q_i - m_P mu_i (s_i . b_i)`,
    /// `s_i . x'' = (s_i . b_i) q_i'' + h_i`,
    ///
    /// so that `(S S^T + m_P diag((s_i . b_i)^2 / I)) mu = h + g s_z + diag(s_i . b_i / I) (tau + G_a cos q)`
    /// (`S = Jx`): one symmetric 3x3 system, solved by its adjugate, for the same `q''`
    /// as `B q'' = tau - n` (eliminating `mu` gives eq. (1)). A held joint drops its `1 / I` terms (its
    /// `q_i'' = 0`); the torque its friction must cancel is `tau_i + G_a cos q_i - m_P mu_i (s_i . b_i)`.
    /// The plate velocity `x'` of `h` is solved from `Jx x' = Jq q'` by Cramer's rule, kept times
    /// `det Jx` (and the right-hand side times `(det Jx)^2`) so that the one division, that of the solve,
    /// is the only one between the rates and the accelerations.
    ///
    /// # Errors
    /// See [`Kinematics::closure`](super::kinematics::Kinematics::closure).
    #[inline(always)]
    pub fn forward_dynamics_at(
        &self,
        sc: &[(f64, f64); 3],
        dq: &[f64; 3],
        tau: &[f64; 3],
        held: [bool; 3],
    ) -> Result<Accel, KinError> {
        let (sin, cos) = L4::sin_cos(sc);
        let (ddq, holding) =
            self.forward_dynamics_lanes(sin, cos, L4::from3(dq), L4::from3(tau), held)?;
        Ok(Accel {
            ddq: Vector3::from(ddq.to3()),
            holding: Vector3::from(holding.to3()),
        })
    }

    /// [`Model::forward_dynamics_at`] with the per-chain values in lanes ([`L4`]: the sines and cosines,
    /// the rates, the applied torques in; the accelerations and the holding torques out):
    /// [`Model::stage_positions`] then [`Model::stage_rates`]. Each `a b + c` of the evaluation is one
    /// fused multiply-add ([`L4::mul_add`], [`f64::mul_add`]): one rounding instead of two, and 4 cycles
    /// instead of 6 on the dependency chain; equal to [`Model::forward_dynamics_reference`] to
    /// rounding (tested).
    ///
    /// # Errors
    /// See [`Kinematics::closure`](super::kinematics::Kinematics::closure).
    #[inline(always)]
    pub fn forward_dynamics_lanes(
        &self,
        sin: L4,
        cos: L4,
        dq: L4,
        tau: L4,
        held: [bool; 3],
    ) -> Result<(L4, L4), KinError> {
        let p = self.stage_positions(sin, cos, held)?;
        Ok(self.stage_rates(&p, dq, tau, held))
    }

    /// The part of [`Model::forward_dynamics_lanes`] that depends on the joint angles only (and on which
    /// joints are held): the loop closure, the multipliers' matrix `A`, its cofactors and the one
    /// division. An RK4 stage's angles are known before the stage before it has its accelerations (they
    /// take that stage's rates, which take the accelerations of the stage before that), so the 3x3 step
    /// computes this part of a stage beside the rate part of the stage before it: the long chain of the
    /// evaluation (the angle sum, the forward kinematics' root, the adjugate, the cofactors and the
    /// division) then runs beside the short one (the rates to the accelerations), not after it.
    ///
    /// # Errors
    /// See [`Kinematics::closure`](super::kinematics::Kinematics::closure).
    #[inline(always)]
    pub fn stage_positions(
        &self,
        sin: L4,
        cos: L4,
        held: [bool; 3],
    ) -> Result<StagePositions, KinError> {
        debug_assert_eq!(self.config, Configuration::WholeRobot);
        let k = self.kin.closure_lanes(sin, cos)?;
        let la = self.kin.la;
        let mp = self.plate_mass;
        let [sx, sy, sz] = k.s;
        let det = k.det;
        let det2 = det * det;
        let m = self.held_inverse_inertia(held);
        // The diagonal of A, and its off-diagonal in lanes (a_01, a_12, a_20).
        let diag =
            (L4::splat(mp) * m * k.jq).mul_add(k.jq, sx.mul_add(sx, sy.mul_add(sy, sz * sz)));
        let off = sx.mul_add(sx.r1(), sy.mul_add(sy.r1(), sz * sz.r1()));
        // The cofactors: diagonal (c_00, c_11, c_22), off-diagonal (c_01, c_12, c_20).
        let cd = off.r1().neg_mul_add(off.r1(), diag.r1() * diag.r2());
        let co = off.neg_mul_add(diag.r2(), off.r2() * off.r1());
        let (a00, a01, a02) = (diag.lane::<0>(), off.lane::<0>(), off.lane::<2>());
        let (c00, c01, c02) = (cd.lane::<0>(), co.lane::<0>(), co.lane::<2>());
        let (c11, c12, c22) = (cd.lane::<1>(), co.lane::<1>(), cd.lane::<2>());
        let inv = 1.0 / (a00.mul_add(c00, a01.mul_add(c01, a02 * c02)) * det2);
        Ok(StagePositions {
            sin,
            cos,
            jq: k.jq,
            sc_la: k.sc - L4::splat(la * la),
            sz,
            adj: k.adj,
            cof: [
                L4::new([c00, c01, c02, 0.0]),
                L4::new([c01, c11, c12, 0.0]),
                L4::new([c02, c12, c22, 0.0]),
            ],
            mp_jq: L4::splat(mp) * k.jq,
            det2,
            two_la_det: 2.0 * la * det,
            inv,
        })
    }

    /// `1 / I` in each free joint's lane, 0 in a held one's (its `q_i'' = 0`).
    #[inline(always)]
    fn held_inverse_inertia(&self, held: [bool; 3]) -> L4 {
        let inv_i = 1.0 / self.arm_inertia;
        L4::new([
            if held[0] { 0.0 } else { inv_i },
            if held[1] { 0.0 } else { inv_i },
            if held[2] { 0.0 } else { inv_i },
            0.0,
        ])
    }

    /// The rest of [`Model::forward_dynamics_lanes`] from the angle-only part `p`: the plate velocity,
    /// the velocity products, the multipliers and the accelerations (and holding torques) for the rates
    /// `dq` and the applied torques `tau`. No division: the one of the solve is in `p`.
    #[inline(always)]
    pub fn stage_rates(&self, p: &StagePositions, dq: L4, tau: L4, held: [bool; 3]) -> (L4, L4) {
        let inv_i = 1.0 / self.arm_inertia;
        let m = self.held_inverse_inertia(held);
        let [ax, ay, az] = p.adj;
        // No division on the way from the rates to the accelerations: the plate velocity times det Jx,
        // X = det Jx x' = sum_k a_k (s_k . b_k) q_k' (Cramer's rule), and the multipliers' right-hand
        // side times (det Jx)^2, the factor folded into the one division of the solve.
        let w = p.jq * dq;
        let (px, py, pz) = (ax * w, ay * w, az * w);
        let xd = [
            px.lane::<0>() + px.lane::<1>() + px.lane::<2>(),
            py.lane::<0>() + py.lane::<1>() + py.lane::<2>(),
            pz.lane::<0>() + pz.lane::<1>() + pz.lane::<2>(),
        ];
        let xx = xd[0].mul_add(xd[0], xd[1].mul_add(xd[1], xd[2] * xd[2]));
        // det^2 h_i, h_i = (s_i . c_i) q_i'^2 - |x' - b_i q_i'|^2 expanded with |b_i| = L_a and
        // x' . b_i = -L_a (sin q_i (x' . u_i) + cos q_i x'_z); chain 1's x' . u_1 is x'_x itself.
        let u = &self.kin.u;
        let xu = L4::first_from(
            L4::splat(xd[0]),
            L4::splat(xd[0]).mul_add(
                L4::new([1.0, u[1].x, u[2].x, 0.0]),
                L4::splat(xd[1]) * L4::new([0.0, u[1].y, u[2].y, 0.0]),
            ),
        );
        let xb = p.sin.mul_add(xu, p.cos * L4::splat(xd[2]));
        let det2 = L4::splat(p.det2);
        let h = dq.mul_add(
            L4::splat(p.two_la_det).neg_mul_add(xb, dq * p.sc_la * det2),
            L4::splat(-xx),
        );
        // The multipliers' system A mu = r, solved as A (det^2 mu) = det^2 r.
        let rhs0 = L4::splat(self.arm_gravity).mul_add(p.cos, tau);
        let r = det2.mul_add(L4::splat(self.g).mul_add(p.sz, p.jq * m * rhs0), h);
        let [r0, r1, r2] = r.to3();
        // det A det^2 mu, times m_P (s_i . b_i): only the last product waits for the division.
        let mu = p.cof[0].mul_add(
            L4::splat(r0),
            p.cof[1].mul_add(L4::splat(r1), p.cof[2] * L4::splat(r2)),
        );
        let net = (p.mp_jq * mu).neg_mul_add(L4::splat(p.inv), rhs0);
        let mask = [held[0], held[1], held[2], true];
        let zero = L4::splat(0.0);
        (
            L4::select(mask, zero, net * L4::splat(inv_i)),
            L4::select(mask, net, zero),
        )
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
            Configuration::SoleArm => Ok(self.sole_arm_dynamics(q, tau, held)),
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

    /// The sole arm's forward dynamics (joint 1 alone, no coupling): `I q_1'' = tau_1 + G_1 cos q_1`.
    #[inline(always)]
    pub(crate) fn sole_arm_dynamics(&self, q: &[f64; 3], tau: &[f64; 3], held: [bool; 3]) -> Accel {
        let net = tau[0] + self.arm_gravity * q[0].cos();
        if held[0] {
            Accel {
                ddq: Vector3::zeros(),
                holding: Vector3::new(net, 0.0, 0.0),
            }
        } else {
            Accel {
                ddq: Vector3::new(net / self.arm_inertia, 0.0, 0.0),
                holding: Vector3::zeros(),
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
