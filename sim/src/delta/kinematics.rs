//! DELTA kinematics: closed-form inverse kinematics, forward kinematics by the intersection of three
//! spheres, the loop-closure Jacobian `Jx x' = Jq q'` and the velocity-product term of the accelerations.
//!
//! Frame: base plane z = 0, z up, plate below. Chain i sits at azimuth `phi_i = (i-1) 120 deg`, with the
//! radial unit vector `u_i = (cos phi_i, sin phi_i, 0)`. Joint angle `q_i` is the upper arm's angle below
//! the horizontal. Elbow `E_i = (R + L_a cos q_i) u_i - L_a sin q_i e_z`; plate attachment
//! `P_i = x + r u_i`; the loop closes when `|P_i - E_i| = L_b`. With `C_i(q_i) = E_i - r u_i`
//! (the elbow shifted by the plate radius) the constraint reads `|x - C_i(q_i)|^2 = L_b^2`.
//!
//! Differentiating it gives, with `s_i = x - C_i` (the forearm vector) and `b_i = dC_i/dq_i`:
//! `s_i . x' = (s_i . b_i) q_i'`, i.e. `Jx x' = Jq q'` with rows `Jx_i = s_i^T` and `Jq = diag(s_i . b_i)`.
//! Differentiating once more: `s_i . x'' = (s_i . b_i) q_i'' + (s_i . c_i) q_i'^2 - |x' - b_i q_i'|^2`
//! with `c_i = d b_i / d q_i`, i.e. `x'' = J q'' + Jx^-1 h(q, q')`.

// NaN must fail every range check, hence the negated comparisons; the 3-chain loops index several arrays.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

use nalgebra::{Matrix3, Vector3};

use super::params::GeometryParams;

/// Why a pose has no valid kinematics.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum KinError {
    /// The point (or joint set) is outside the workspace: the chain cannot close.
    #[error("outside the workspace: chain {chain} cannot close")]
    Unreachable {
        /// Chain 1, 2 or 3.
        chain: usize,
    },
    /// A forearm is (nearly) aligned with its upper arm: the plate cannot move along it (serial singularity).
    #[error("serial singularity at chain {chain}: |cos(forearm, elbow velocity)| = {measure} below {bound}")]
    SerialSingular {
        /// Chain 1, 2 or 3.
        chain: usize,
        /// `|s_i . b_i| / (|s_i| |b_i|)`.
        measure: f64,
        /// The bound, sin(singularity margin).
        bound: f64,
    },
    /// The three forearms are (nearly) coplanar (parallel singularity): `Jx` is not invertible.
    #[error("parallel singularity: |det of unit forearm vectors| = {measure} below {bound}")]
    ParallelSingular {
        /// `|det [s_1 s_2 s_3] / (|s_1| |s_2| |s_3|)|`.
        measure: f64,
        /// The bound, sin(singularity margin).
        bound: f64,
    },
}

/// The geometry with its constants precomputed (allocation-free, `Copy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Base radius minus plate radius `R - r`, m.
    pub offset_m: f64,
    /// Upper arm `L_a`, m.
    pub la: f64,
    /// Forearm `L_b`, m.
    pub lb: f64,
    /// Radial unit vectors `u_i` of the three chains.
    pub u: [Vector3<f64>; 3],
    /// Tangential unit vectors `v_i = e_z x u_i`.
    pub v: [Vector3<f64>; 3],
    /// sin(singularity margin): bound for the singularity measures.
    pub singular_bound: f64,
}

/// Everything the dynamics needs at one configuration `q`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jacobian {
    /// Plate position, m.
    pub x: Vector3<f64>,
    /// Forearm vectors `s_i = x - C_i(q_i)` (rows of `Jx`), m.
    pub s: [Vector3<f64>; 3],
    /// `b_i = dC_i/dq_i = L_a (-sin q_i u_i - cos q_i e_z)`, m/rad.
    pub b: [Vector3<f64>; 3],
    /// `c_i = db_i/dq_i = L_a (-cos q_i u_i + sin q_i e_z)`, m/rad^2.
    pub c: [Vector3<f64>; 3],
    /// `Jx` (rows `s_i^T`).
    pub jx: Matrix3<f64>,
    /// Inverse of `Jx`.
    pub jx_inv: Matrix3<f64>,
    /// Diagonal of `Jq`, `s_i . b_i`.
    pub jq: Vector3<f64>,
    /// `J = Jx^-1 Jq`: plate velocity per joint rate, `x' = J q'` (m/rad).
    pub j: Matrix3<f64>,
}

impl Jacobian {
    /// The velocity-product vector `h` with `Jx x'' = Jq q'' + h`: `h_i = (s_i . c_i) q_i'^2 - |x' - b_i q_i'|^2`.
    #[inline]
    pub fn h(&self, dq: &Vector3<f64>) -> Vector3<f64> {
        let xd = self.j * dq;
        let mut h = Vector3::zeros();
        for i in 0..3 {
            let sd = xd - self.b[i] * dq[i];
            h[i] = self.s[i].dot(&self.c[i]) * dq[i] * dq[i] - sd.norm_squared();
        }
        h
    }

    /// Plate acceleration `x'' = J q'' + Jx^-1 h(q, q')`, m/s^2.
    #[inline]
    pub fn plate_acceleration(&self, dq: &Vector3<f64>, ddq: &Vector3<f64>) -> Vector3<f64> {
        self.j * ddq + self.jx_inv * self.h(dq)
    }
}

impl Kinematics {
    /// Precomputes the geometry. `singularity_margin_rad` sets how close to a singularity a pose may be.
    pub fn new(g: &GeometryParams, singularity_margin_rad: f64) -> Kinematics {
        let mut u = [Vector3::zeros(); 3];
        let mut v = [Vector3::zeros(); 3];
        for i in 0..3 {
            let phi = (i as f64) * 2.0 * std::f64::consts::FRAC_PI_3;
            let (s, c) = phi.sin_cos();
            u[i] = Vector3::new(c, s, 0.0);
            v[i] = Vector3::new(-s, c, 0.0);
        }
        Kinematics {
            offset_m: g.base_radius_m - g.plate_radius_m,
            la: g.upper_arm_m,
            lb: g.forearm_m,
            u,
            v,
            singular_bound: singularity_margin_rad.sin(),
        }
    }

    /// The shifted elbow `C_i(q_i) = (R - r + L_a cos q_i) u_i - L_a sin q_i e_z`, m.
    #[inline]
    pub fn shifted_elbow(&self, i: usize, sin_q: f64, cos_q: f64) -> Vector3<f64> {
        let radial = self.offset_m + self.la * cos_q;
        Vector3::new(radial * self.u[i].x, radial * self.u[i].y, -self.la * sin_q)
    }

    /// The elbow (arm tip) of chain `i` (0-based) at joint angle `q`, m.
    pub fn elbow(&self, i: usize, q: f64, base_radius_m: f64) -> Vector3<f64> {
        let (s, c) = q.sin_cos();
        let radial = base_radius_m + self.la * c;
        Vector3::new(radial * self.u[i].x, radial * self.u[i].y, -self.la * s)
    }

    /// Inverse kinematics in closed form: the joint angles (rad, in (-pi, pi]) that put the plate at `x`,
    /// elbows out. Chain i solves `A cos q + B sin q = C` with `A = -2 a L_a`, `B = 2 z L_a`,
    /// `C = L_b^2 - a^2 - y^2 - z^2 - L_a^2` (`a`, `y`: x along `u_i` minus `R - r`, and along `v_i`), so
    /// `q = atan2(B, A) + acos(C / sqrt(A^2 + B^2))`.
    ///
    /// # Errors
    /// [`KinError::Unreachable`] when `|C| > sqrt(A^2 + B^2)` (or `x` is not finite).
    pub fn inverse(&self, x: &Vector3<f64>) -> Result<[f64; 3], KinError> {
        let mut q = [0.0; 3];
        for (i, qi) in q.iter_mut().enumerate() {
            let a = x.dot(&self.u[i]) - self.offset_m;
            let y = x.dot(&self.v[i]);
            let z = x.z;
            let aa = -2.0 * a * self.la;
            let bb = 2.0 * z * self.la;
            let cc = self.lb * self.lb - a * a - y * y - z * z - self.la * self.la;
            let rho = aa.hypot(bb);
            let ratio = cc / rho;
            if !(ratio.abs() <= 1.0) {
                return Err(KinError::Unreachable { chain: i + 1 });
            }
            let mut angle = bb.atan2(aa) + ratio.acos();
            if angle > std::f64::consts::PI {
                angle -= std::f64::consts::TAU;
            }
            *qi = angle;
        }
        Ok(q)
    }

    /// Forward kinematics: the plate position for joint angles `q`, the lower of the two intersections of
    /// the spheres of radius `L_b` about `C_1, C_2, C_3` (trilateration).
    ///
    /// # Errors
    /// [`KinError::Unreachable`] when the spheres do not meet (or the centres are degenerate).
    #[inline]
    pub fn forward(&self, q: &[f64; 3]) -> Result<Vector3<f64>, KinError> {
        let (s0, c0) = q[0].sin_cos();
        let (s1, c1) = q[1].sin_cos();
        let (s2, c2) = q[2].sin_cos();
        let p = [
            self.shifted_elbow(0, s0, c0),
            self.shifted_elbow(1, s1, c1),
            self.shifted_elbow(2, s2, c2),
        ];
        self.forward_from_centres(&p)
    }

    #[inline]
    fn forward_from_centres(&self, p: &[Vector3<f64>; 3]) -> Result<Vector3<f64>, KinError> {
        let d12 = p[1] - p[0];
        let d = d12.norm();
        if !(d > 1e-12) {
            return Err(KinError::Unreachable { chain: 2 });
        }
        let ex = d12 / d;
        let d13 = p[2] - p[0];
        let i = ex.dot(&d13);
        let ey_raw = d13 - ex * i;
        let j = ey_raw.norm();
        if !(j > 1e-12) {
            return Err(KinError::Unreachable { chain: 3 });
        }
        let ey = ey_raw / j;
        let mut ez = ex.cross(&ey);
        // Equal radii: x = d/2, y = (i^2 + j^2 - 2 i x) / (2 j).
        let xx = 0.5 * d;
        let yy = (i * i + j * j - 2.0 * i * xx) / (2.0 * j);
        let z2 = self.lb * self.lb - xx * xx - yy * yy;
        if !(z2 >= 0.0) {
            return Err(KinError::Unreachable { chain: 1 });
        }
        if ez.z > 0.0 {
            ez = -ez;
        }
        Ok(p[0] + ex * xx + ey * yy + ez * z2.sqrt())
    }

    /// The Jacobian terms at `q` (forward kinematics included).
    ///
    /// # Errors
    /// [`KinError::Unreachable`] outside the workspace; [`KinError::SerialSingular`] or
    /// [`KinError::ParallelSingular`] within the singularity margin.
    #[inline]
    pub fn jacobian(&self, q: &[f64; 3]) -> Result<Jacobian, KinError> {
        let mut sc = [(0.0, 0.0); 3];
        for k in 0..3 {
            sc[k] = q[k].sin_cos();
        }
        let centres = [
            self.shifted_elbow(0, sc[0].0, sc[0].1),
            self.shifted_elbow(1, sc[1].0, sc[1].1),
            self.shifted_elbow(2, sc[2].0, sc[2].1),
        ];
        let x = self.forward_from_centres(&centres)?;
        let mut s = [Vector3::zeros(); 3];
        let mut b = [Vector3::zeros(); 3];
        let mut c = [Vector3::zeros(); 3];
        let mut jq = Vector3::zeros();
        for i in 0..3 {
            let (sq, cq) = sc[i];
            s[i] = x - centres[i];
            b[i] = Vector3::new(
                -self.la * sq * self.u[i].x,
                -self.la * sq * self.u[i].y,
                -self.la * cq,
            );
            c[i] = Vector3::new(
                -self.la * cq * self.u[i].x,
                -self.la * cq * self.u[i].y,
                self.la * sq,
            );
            jq[i] = s[i].dot(&b[i]);
            // |s_i| = L_b on the constraint, |b_i| = L_a.
            let measure = jq[i].abs() / (self.lb * self.la);
            if !(measure >= self.singular_bound) {
                return Err(KinError::SerialSingular {
                    chain: i + 1,
                    measure,
                    bound: self.singular_bound,
                });
            }
        }
        let jx = Matrix3::from_rows(&[s[0].transpose(), s[1].transpose(), s[2].transpose()]);
        let det = jx.determinant();
        let measure = det.abs() / (self.lb * self.lb * self.lb);
        if !(measure >= self.singular_bound) {
            return Err(KinError::ParallelSingular {
                measure,
                bound: self.singular_bound,
            });
        }
        let jx_inv = inverse3(&jx, det);
        let j = Matrix3::from_fn(|r, k| jx_inv[(r, k)] * jq[k]);
        Ok(Jacobian {
            x,
            s,
            b,
            c,
            jx,
            jx_inv,
            jq,
            j,
        })
    }
}

/// The Jacobian terms the forward dynamics needs at one configuration `q`, written for 3x3 with plain
/// arrays (see [`Kinematics::terms`]); the same quantities as [`Jacobian`], with `Jx^-1` kept as its
/// adjugate columns and `1 / det Jx`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Terms {
    /// `(sin q_i, cos q_i)`.
    pub sin_cos: [(f64, f64); 3],
    /// Plate position, m.
    pub x: [f64; 3],
    /// Forearm vectors `s_i = x - C_i(q_i)` (rows of `Jx`), m.
    pub s: [[f64; 3]; 3],
    /// `b_i = dC_i/dq_i`, m/rad.
    pub b: [[f64; 3]; 3],
    /// `c_i = db_i/dq_i`, m/rad^2.
    pub c: [[f64; 3]; 3],
    /// Columns of the adjugate of `Jx`: `a_0 = s_1 x s_2`, `a_1 = s_2 x s_0`, `a_2 = s_0 x s_1`, so that
    /// `Jx^-1 = [a_0 a_1 a_2] / det Jx`, m^2.
    pub adj: [[f64; 3]; 3],
    /// `1 / det Jx`, m^-3.
    pub inv_det: f64,
    /// Columns of `J = Jx^-1 Jq`: `j_k = a_k (s_k . b_k) / det Jx` (m/rad).
    pub j: [[f64; 3]; 3],
}

/// `a . b` by fused multiply-adds.
#[inline(always)]
pub(super) fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0].mul_add(b[0], a[1].mul_add(b[1], a[2] * b[2]))
}

/// `a x b` by fused multiply-adds.
#[inline(always)]
pub(super) fn cross3(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1].mul_add(b[2], -(a[2] * b[1])),
        a[2].mul_add(b[0], -(a[0] * b[2])),
        a[0].mul_add(b[1], -(a[1] * b[0])),
    ]
}

#[inline(always)]
pub(super) fn sub3(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The loop-closure quantities at one configuration, all the forward dynamics needs (see
/// [`Kinematics::closure`]): the plate position, the forearm vectors, `Jq`, `s_i . c_i` and the adjugate
/// and determinant of `Jx`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closure {
    /// Plate position, m.
    pub x: [f64; 3],
    /// Forearm vectors `s_i = x - C_i(q_i)` (rows of `Jx`), m.
    pub s: [[f64; 3]; 3],
    /// Diagonal of `Jq`, `s_i . b_i = -L_a (sin q_i (s_i . u_i) + cos q_i s_iz)`, m^2/rad.
    pub jq: [f64; 3],
    /// `s_i . c_i = L_a (sin q_i s_iz - cos q_i (s_i . u_i))`, m^2/rad^2.
    pub sc: [f64; 3],
    /// Columns of the adjugate of `Jx`: `a_0 = s_1 x s_2`, `a_1 = s_2 x s_0`, `a_2 = s_0 x s_1`, m^2.
    pub adj: [[f64; 3]; 3],
    /// `det Jx = s_0 . a_0`, m^3.
    pub det: f64,
}

/// Inverse of a 3x3 matrix by its adjugate, given its (non-zero) determinant.
#[inline]
pub fn inverse3(m: &Matrix3<f64>, det: f64) -> Matrix3<f64> {
    let inv_det = 1.0 / det;
    let a = |r: usize, c: usize| m[(r, c)];
    Matrix3::new(
        (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1)) * inv_det,
        (a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2)) * inv_det,
        (a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1)) * inv_det,
        (a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2)) * inv_det,
        (a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0)) * inv_det,
        (a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2)) * inv_det,
        (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0)) * inv_det,
        (a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1)) * inv_det,
        (a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0)) * inv_det,
    )
}
