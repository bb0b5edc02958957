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
fn dot3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0].mul_add(b[0], a[1].mul_add(b[1], a[2] * b[2]))
}

/// `a x b` by fused multiply-adds.
#[inline(always)]
fn cross3(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1].mul_add(b[2], -(a[2] * b[1])),
        a[2].mul_add(b[0], -(a[0] * b[2])),
        a[0].mul_add(b[1], -(a[1] * b[0])),
    ]
}

#[inline(always)]
fn sub3(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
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

/// Three per-chain values in the lanes of one vector, chain `i` in lane `i` (lane 3 is padding and is
/// never read as a result): the layout the 3x3 step computes its per-chain quantities in, so that one
/// vector operation does the work of the three chains. Every operation is lane-wise IEEE arithmetic
/// (`+`, `-`, `*` and the fused [`L4::mul_add`], [`L4::neg_mul_add`], each rounded once as IEEE 754
/// defines it), so the results do not depend on how the lanes are implemented: one 256-bit instruction
/// each where AVX2 and FMA are enabled at compile time, plain arrays and [`f64::mul_add`] elsewhere
/// (a correctly rounded fused multiply-add in software where the CPU has none: slower, the same bits).
/// The cross-chain terms (the adjugate, the Gram matrix of the forearms, the cofactors) take the chains
/// in rotated order ([`L4::r1`], [`L4::r2`]), one shuffle each.
#[derive(Clone, Copy)]
pub struct L4(lanes::V);

impl std::fmt::Debug for L4 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.to4().fmt(f)
    }
}

impl PartialEq for L4 {
    fn eq(&self, o: &L4) -> bool {
        self.to4() == o.to4()
    }
}

impl L4 {
    /// Lanes `a`.
    #[inline(always)]
    pub fn new(a: [f64; 4]) -> L4 {
        L4(lanes::new(a))
    }

    /// All lanes `v`.
    #[inline(always)]
    pub fn splat(v: f64) -> L4 {
        L4(lanes::splat(v))
    }

    /// Lanes `a`, padding 0.
    #[inline(always)]
    pub fn from3(a: &[f64; 3]) -> L4 {
        L4::new([a[0], a[1], a[2], 0.0])
    }

    /// The sines and the cosines of three `(sin, cos)` pairs, each in lanes (padding 0).
    #[inline(always)]
    pub fn sin_cos(sc: &[(f64, f64); 3]) -> (L4, L4) {
        (
            L4::new([sc[0].0, sc[1].0, sc[2].0, 0.0]),
            L4::new([sc[0].1, sc[1].1, sc[2].1, 0.0]),
        )
    }

    /// Lane `I`.
    #[inline(always)]
    pub fn lane<const I: usize>(self) -> f64 {
        lanes::lane::<I>(self.0)
    }

    /// The three chains' lanes.
    #[inline(always)]
    pub fn to3(self) -> [f64; 3] {
        [self.lane::<0>(), self.lane::<1>(), self.lane::<2>()]
    }

    /// All four lanes.
    #[inline(always)]
    pub fn to4(self) -> [f64; 4] {
        [
            self.lane::<0>(),
            self.lane::<1>(),
            self.lane::<2>(),
            self.lane::<3>(),
        ]
    }

    /// The chains rotated by one: lane `i` holds chain `i + 1` (mod 3).
    #[inline(always)]
    pub fn r1(self) -> L4 {
        L4(lanes::r1(self.0))
    }

    /// The chains rotated by two: lane `i` holds chain `i + 2` (mod 3).
    #[inline(always)]
    pub fn r2(self) -> L4 {
        L4(lanes::r2(self.0))
    }

    /// Lane 0 from `a`, the others from `b`.
    #[inline(always)]
    pub fn first_from(a: L4, b: L4) -> L4 {
        L4(lanes::first_from(a.0, b.0))
    }

    /// Lane-wise `if mask { a } else { b }`.
    #[inline(always)]
    pub fn select(mask: [bool; 4], a: L4, b: L4) -> L4 {
        L4(lanes::select(mask, a.0, b.0))
    }

    /// `self * b + c`, fused (one rounding), lane-wise.
    #[inline(always)]
    pub fn mul_add(self, b: L4, c: L4) -> L4 {
        L4(lanes::mul_add(self.0, b.0, c.0))
    }

    /// `c - self * b`, fused (one rounding), lane-wise.
    #[inline(always)]
    pub fn neg_mul_add(self, b: L4, c: L4) -> L4 {
        L4(lanes::neg_mul_add(self.0, b.0, c.0))
    }

    /// Whether `|lane| <= bound` in each of lanes 0, 1 and 2 (false for NaN).
    #[inline(always)]
    pub fn abs_at_most(self, bound: f64) -> bool {
        lanes::abs_at_most(self.0, bound)
    }

    /// Whether `|lane| >= bound` in each of lanes 0, 1 and 2 (false for NaN).
    #[inline(always)]
    pub fn abs_at_least(self, bound: f64) -> bool {
        lanes::abs_at_least(self.0, bound)
    }
}

impl std::ops::Add for L4 {
    type Output = L4;
    #[inline(always)]
    fn add(self, o: L4) -> L4 {
        L4(lanes::add(self.0, o.0))
    }
}

impl std::ops::Sub for L4 {
    type Output = L4;
    #[inline(always)]
    fn sub(self, o: L4) -> L4 {
        L4(lanes::sub(self.0, o.0))
    }
}

impl std::ops::Mul for L4 {
    type Output = L4;
    #[inline(always)]
    fn mul(self, o: L4) -> L4 {
        L4(lanes::mul(self.0, o.0))
    }
}

/// [`L4`]'s operations where AVX2 and FMA are enabled at compile time (`.cargo/config.toml`'s
/// `target-cpu=native` on the development machine): one 256-bit instruction each. LLVM does not
/// vectorize the plain-array form by itself (it scalarizes the arrays and finds no stores to start
/// from: the evaluation stayed scalar, 232 `vmulsd`), so the intrinsics are written out.
#[cfg(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
))]
mod lanes {
    use std::arch::x86_64::*;

    pub(super) type V = __m256d;

    // SAFETY (every block below): each intrinsic needs AVX, AVX2 or FMA, which this module is only
    // compiled with (`cfg(target_feature = ...)` above, a compile-time property of the whole binary:
    // such a binary does not start on a CPU without them); the intrinsics take and return values, no
    // pointers.

    #[inline(always)]
    pub(super) fn new(a: [f64; 4]) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_setr_pd(a[0], a[1], a[2], a[3]) }
    }

    #[inline(always)]
    pub(super) fn splat(v: f64) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_set1_pd(v) }
    }

    #[inline(always)]
    pub(super) fn lane<const I: usize>(a: V) -> f64 {
        // SAFETY: see the module.
        unsafe {
            match I {
                0 => _mm256_cvtsd_f64(a),
                1 => _mm256_cvtsd_f64(_mm256_permute_pd::<0b0101>(a)),
                2 => _mm_cvtsd_f64(_mm256_extractf128_pd::<1>(a)),
                _ => _mm_cvtsd_f64(_mm_permute_pd::<0b01>(_mm256_extractf128_pd::<1>(a))),
            }
        }
    }

    #[inline(always)]
    pub(super) fn r1(a: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_permute4x64_pd::<0b11_00_10_01>(a) }
    }

    #[inline(always)]
    pub(super) fn r2(a: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_permute4x64_pd::<0b11_01_00_10>(a) }
    }

    #[inline(always)]
    pub(super) fn first_from(a: V, b: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_blend_pd::<0b0001>(b, a) }
    }

    #[inline(always)]
    pub(super) fn select(mask: [bool; 4], a: V, b: V) -> V {
        let m = |i: usize| -i64::from(mask[i]);
        // SAFETY: see the module.
        unsafe {
            let m = _mm256_castsi256_pd(_mm256_setr_epi64x(m(0), m(1), m(2), m(3)));
            _mm256_blendv_pd(b, a, m)
        }
    }

    #[inline(always)]
    pub(super) fn abs_at_most(a: V, bound: f64) -> bool {
        // SAFETY: see the module.
        unsafe {
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), a);
            let le = _mm256_cmp_pd::<_CMP_LE_OQ>(abs, _mm256_set1_pd(bound));
            _mm256_movemask_pd(le) & 0b0111 == 0b0111
        }
    }

    #[inline(always)]
    pub(super) fn abs_at_least(a: V, bound: f64) -> bool {
        // SAFETY: see the module.
        unsafe {
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), a);
            let ge = _mm256_cmp_pd::<_CMP_GE_OQ>(abs, _mm256_set1_pd(bound));
            _mm256_movemask_pd(ge) & 0b0111 == 0b0111
        }
    }

    #[inline(always)]
    pub(super) fn add(a: V, b: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_add_pd(a, b) }
    }

    #[inline(always)]
    pub(super) fn sub(a: V, b: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_sub_pd(a, b) }
    }

    #[inline(always)]
    pub(super) fn mul(a: V, b: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_mul_pd(a, b) }
    }

    #[inline(always)]
    pub(super) fn mul_add(a: V, b: V, c: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_fmadd_pd(a, b, c) }
    }

    #[inline(always)]
    pub(super) fn neg_mul_add(a: V, b: V, c: V) -> V {
        // SAFETY: see the module.
        unsafe { _mm256_fnmadd_pd(a, b, c) }
    }
}

/// [`L4`]'s operations elsewhere: plain arrays, the same lane-wise IEEE operations (so the same bits;
/// `f64::mul_add` is the correctly rounded fused operation on every target).
#[cfg(not(all(
    target_arch = "x86_64",
    target_feature = "avx2",
    target_feature = "fma"
)))]
mod lanes {
    pub(super) type V = [f64; 4];

    #[inline(always)]
    pub(super) fn new(a: [f64; 4]) -> V {
        a
    }

    #[inline(always)]
    pub(super) fn splat(v: f64) -> V {
        [v; 4]
    }

    #[inline(always)]
    pub(super) fn lane<const I: usize>(a: V) -> f64 {
        a[I]
    }

    #[inline(always)]
    pub(super) fn r1(a: V) -> V {
        [a[1], a[2], a[0], a[3]]
    }

    #[inline(always)]
    pub(super) fn r2(a: V) -> V {
        [a[2], a[0], a[1], a[3]]
    }

    #[inline(always)]
    pub(super) fn first_from(a: V, b: V) -> V {
        [a[0], b[1], b[2], b[3]]
    }

    #[inline(always)]
    pub(super) fn select(mask: [bool; 4], a: V, b: V) -> V {
        std::array::from_fn(|i| if mask[i] { a[i] } else { b[i] })
    }

    #[inline(always)]
    pub(super) fn abs_at_most(a: V, bound: f64) -> bool {
        a[0].abs() <= bound && a[1].abs() <= bound && a[2].abs() <= bound
    }

    #[inline(always)]
    pub(super) fn abs_at_least(a: V, bound: f64) -> bool {
        a[0].abs() >= bound && a[1].abs() >= bound && a[2].abs() >= bound
    }

    #[inline(always)]
    pub(super) fn add(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] + b[i])
    }

    #[inline(always)]
    pub(super) fn sub(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] - b[i])
    }

    #[inline(always)]
    pub(super) fn mul(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] * b[i])
    }

    #[inline(always)]
    pub(super) fn mul_add(a: V, b: V, c: V) -> V {
        std::array::from_fn(|i| a[i].mul_add(b[i], c[i]))
    }

    #[inline(always)]
    pub(super) fn neg_mul_add(a: V, b: V, c: V) -> V {
        std::array::from_fn(|i| (-a[i]).mul_add(b[i], c[i]))
    }
}

/// The loop-closure quantities in lanes ([`Kinematics::closure_lanes`]): those of [`Closure`], the
/// per-chain ones one lane per chain and the forearm vectors and adjugate columns by coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosureLanes {
    /// Plate position, m.
    pub x: [f64; 3],
    /// The x, y and z coordinates of the forearm vectors `s_i`, m.
    pub s: [L4; 3],
    /// `s_i . b_i`, m^2/rad.
    pub jq: L4,
    /// `s_i . c_i`, m^2/rad^2.
    pub sc: L4,
    /// The x, y and z coordinates of the adjugate columns `a_i` of `Jx`, m^2.
    pub adj: [L4; 3],
    /// `det Jx = s_0 . a_0`, m^3.
    pub det: f64,
}

impl Kinematics {
    /// The loop-closure quantities at the joint angles whose `(sin q_i, cos q_i)` are `sc`, written for
    /// 3x3 (no matrix type, one division and one square root, side by side): [`Kinematics::closure_lanes`]
    /// with the results by chain.
    ///
    /// # Errors
    /// As [`Kinematics::jacobian`].
    #[inline(always)]
    pub fn closure(&self, sc: &[(f64, f64); 3]) -> Result<Closure, KinError> {
        let (sin, cos) = L4::sin_cos(sc);
        let k = self.closure_lanes(sin, cos)?;
        let by_chain = |v: &[L4; 3]| -> [[f64; 3]; 3] {
            let v = v.map(L4::to3);
            std::array::from_fn(|i| [v[0][i], v[1][i], v[2][i]])
        };
        Ok(Closure {
            x: k.x,
            s: by_chain(&k.s),
            jq: k.jq.to3(),
            sc: k.sc.to3(),
            adj: by_chain(&k.adj),
            det: k.det,
        })
    }

    /// The loop-closure quantities at the joint angles whose sines and cosines are the lanes of `sin`
    /// and `cos`, the per-chain work one lane per chain ([`L4`]). The forward kinematics is the
    /// intersection of spheres of [`Kinematics::forward`], rearranged so that neither the root nor the
    /// division waits for the other: with `d = C_2 - C_1`, `e = C_3 - C_1`, `n = d x e`,
    /// `w = |e|^2 - d.e`,
    /// `x = C_1 + d / 2 + (w (|d|^2 e - (d.e) d) / 2 - sgn(n_z) sqrt(Z) n) / |n|^2` with
    /// `Z = |n|^2 (L_b^2 - |d|^2 / 4) - w^2 |d|^2 / 4` (`Z / |n|^4` is the squared out-of-plane
    /// distance over `|n|^2`). The same errors as [`Kinematics::jacobian`], checked in the same order.
    ///
    /// # Errors
    /// As [`Kinematics::jacobian`].
    #[inline(always)]
    pub fn closure_lanes(&self, sin: L4, cos: L4) -> Result<ClosureLanes, KinError> {
        let la = self.la;
        let radial = L4::splat(la).mul_add(cos, L4::splat(self.offset_m));
        // Chain 1 lies along x: u_1 = (1, 0) exactly (see `Kinematics::new`), so its centre's x is
        // `radial` itself and its y is 0.
        let ux = L4::new([1.0, self.u[1].x, self.u[2].x, 0.0]);
        let uy = L4::new([0.0, self.u[1].y, self.u[2].y, 0.0]);
        let cx = radial * ux;
        let cy = L4::first_from(L4::splat(0.0), radial * uy);
        let cz = L4::splat(-la) * sin;
        let (c0, c1, c2) = (
            [cx.lane::<0>(), 0.0, cz.lane::<0>()],
            [cx.lane::<1>(), cy.lane::<1>(), cz.lane::<1>()],
            [cx.lane::<2>(), cy.lane::<2>(), cz.lane::<2>()],
        );
        // Forward kinematics.
        let d = sub3(&c1, &c0);
        let e = sub3(&c2, &c0);
        let dd = dot3(&d, &d);
        if !(dd > 1e-24) {
            return Err(KinError::Unreachable { chain: 2 });
        }
        let de = dot3(&d, &e);
        let ee = dot3(&e, &e);
        let n = cross3(&d, &e);
        let nn = dot3(&n, &n);
        // j^2 = |n|^2 / |d|^2 > 1e-24, without the division.
        if !(nn > 1e-24 * dd) {
            return Err(KinError::Unreachable { chain: 3 });
        }
        let w = ee - de;
        let z = nn.mul_add(
            (-0.25f64).mul_add(dd, self.lb * self.lb),
            -(0.25 * w * w * dd),
        );
        if !(z >= 0.0) {
            return Err(KinError::Unreachable { chain: 1 });
        }
        let inv_nn = 1.0 / nn;
        let root = z.sqrt();
        // The in-plane point and the unit-free normal n / |n|^2 (pointing down) while the root is taken:
        // only one product and one sum wait for it.
        let hw = 0.5 * w * inv_nn;
        let down = if n[2] > 0.0 { -inv_nn } else { inv_nn };
        let mut x = [0.0; 3];
        for a in 0..3 {
            let in_plane = hw.mul_add(dd.mul_add(e[a], -(de * d[a])), 0.5f64.mul_add(d[a], c0[a]));
            x[a] = root.mul_add(n[a] * down, in_plane);
        }
        // Jacobian terms, one lane per chain.
        let (sx, sy, sz) = (
            L4::splat(x[0]) - cx,
            L4::splat(x[1]) - cy,
            L4::splat(x[2]) - cz,
        );
        // s_i . u_i; chain 1's is s_x itself (u_1 = (1, 0)).
        let su = L4::first_from(sx, sx.mul_add(ux, sy * uy));
        let jq = L4::splat(-la) * sin.mul_add(su, cos * sz);
        let s_c = L4::splat(la) * cos.neg_mul_add(su, sin * sz);
        let bound = self.singular_bound;
        // measure = |jq_i| / (L_b L_a) >= bound, without the division.
        let serial = bound * (self.lb * la);
        if !jq.abs_at_least(serial) {
            let jq = jq.to3();
            for i in 0..3 {
                if !(jq[i].abs() >= serial) {
                    return Err(KinError::SerialSingular {
                        chain: i + 1,
                        measure: jq[i].abs() / (self.lb * la),
                        bound,
                    });
                }
            }
        }
        // a_i = s_(i+1) x s_(i+2).
        let adj = [
            sz.r1().neg_mul_add(sy.r2(), sy.r1() * sz.r2()),
            sx.r1().neg_mul_add(sz.r2(), sz.r1() * sx.r2()),
            sy.r1().neg_mul_add(sx.r2(), sx.r1() * sy.r2()),
        ];
        let det = sx.lane::<0>().mul_add(
            adj[0].lane::<0>(),
            sy.lane::<0>()
                .mul_add(adj[1].lane::<0>(), sz.lane::<0>() * adj[2].lane::<0>()),
        );
        let lb3 = self.lb * self.lb * self.lb;
        if !(det.abs() >= bound * lb3) {
            return Err(KinError::ParallelSingular {
                measure: det.abs() / lb3,
                bound,
            });
        }
        Ok(ClosureLanes {
            x,
            s: [sx, sy, sz],
            jq,
            sc: s_c,
            adj,
            det,
        })
    }

    /// The Jacobian terms at `q`, written for 3x3: [`Kinematics::closure`] at `(sin q_i, cos q_i)`
    /// (the inlined [`sin_cos`]) with `b_i`, `c_i`, `1 / det Jx` and `J` added. Equal to
    /// [`Kinematics::jacobian`] to rounding (tested); the same errors, checked in the same order.
    ///
    /// # Errors
    /// As [`Kinematics::jacobian`].
    #[inline]
    pub fn terms(&self, q: &[f64; 3]) -> Result<Terms, KinError> {
        let la = self.la;
        let sin_cos = [sin_cos(q[0]), sin_cos(q[1]), sin_cos(q[2])];
        let k = self.closure(&sin_cos)?;
        let mut b = [[0.0; 3]; 3];
        let mut c = [[0.0; 3]; 3];
        for i in 0..3 {
            let (sq, cq) = sin_cos[i];
            b[i] = [-la * sq * self.u[i].x, -la * sq * self.u[i].y, -la * cq];
            c[i] = [-la * cq * self.u[i].x, -la * cq * self.u[i].y, la * sq];
        }
        let inv_det = 1.0 / k.det;
        let mut j = [[0.0; 3]; 3];
        for i in 0..3 {
            let f = k.jq[i] * inv_det;
            j[i] = [k.adj[i][0] * f, k.adj[i][1] * f, k.adj[i][2] * f];
        }
        Ok(Terms {
            sin_cos,
            x: k.x,
            s: k.s,
            b,
            c,
            adj: k.adj,
            inv_det,
            j,
        })
    }
}

/// `(sin x, cos x)`, inlined, within about 1 ulp of the correctly rounded values (tested against the
/// standard library): fdlibm's kernels (as in musl's `__sin`/`__cos`) after a Cody-Waite reduction by
/// `pi/2` in two parts (33 + 53 bits, exact products for `|x| < 2^20`). The standard `sin_cos` call (a
/// library call that also saves and restores the floating-point environment) was a third of the
/// whole-robot step; this is the same arithmetic on every machine (no FMA, no table). `|x| >= 1e5`, NaN
/// and infinities go to the standard library, through a call the compiler cannot hoist
/// ([`sin_cos_far`]).
// The constants are fdlibm's, digit for digit.
#[allow(clippy::excessive_precision)]
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if !(x.abs() < 1.0e5) {
        return sin_cos_far(x);
    }
    const TOINT: f64 = 1.5 / f64::EPSILON;
    const INV_PIO2: f64 = std::f64::consts::FRAC_2_PI;
    const PIO2_1: f64 = 1.570_796_326_734_125_614_17;
    const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11;
    const S1: f64 = -1.666_666_666_666_663_243_48e-1;
    const S2: f64 = 8.333_333_333_322_489_461_24e-3;
    const S3: f64 = -1.984_126_982_985_794_931_34e-4;
    const S4: f64 = 2.755_731_370_707_006_767_89e-6;
    const S5: f64 = -2.505_076_025_340_686_341_95e-8;
    const S6: f64 = 1.589_690_995_211_550_102_21e-10;
    const C1: f64 = 4.166_666_666_666_660_190_37e-2;
    const C2: f64 = -1.388_888_888_887_410_957_49e-3;
    const C3: f64 = 2.480_158_728_947_672_941_78e-5;
    const C4: f64 = -2.755_731_435_139_066_330_35e-7;
    const C5: f64 = 2.087_572_321_298_174_827_90e-9;
    const C6: f64 = -1.135_964_755_778_819_482_65e-11;
    // Reduction: x = n pi/2 + (y0 + y1), |y0| <= pi/4.
    let f = (x * INV_PIO2 + TOINT) - TOINT;
    let n = f as i64;
    let r = x - f * PIO2_1;
    let w = f * PIO2_1T;
    let y0 = r - w;
    let y1 = (r - y0) - w;
    // Kernels on [-pi/4, pi/4].
    let z = y0 * y0;
    let zz = z * z;
    let v = z * y0;
    let rs = S2 + z * (S3 + z * S4) + z * zz * (S5 + z * S6);
    let sin = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * S1);
    let rc = z * (C1 + z * (C2 + z * C3)) + zz * zz * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let one_hz = 1.0 - hz;
    let cos = one_hz + (((1.0 - one_hz) - hz) + (z * rc - y0 * y1));
    match n & 3 {
        0 => (sin, cos),
        1 => (cos, -sin),
        2 => (-sin, -cos),
        _ => (-cos, sin),
    }
}

/// The standard library's `sin_cos`, for the angles [`sin_cos`] leaves to it, kept out of line. Inlined,
/// it is the `llvm.sin`/`llvm.cos` intrinsics, which LLVM may execute speculatively: it hoisted them out
/// of the breakaway decision's loop and above its "is any shaft held" test, so that every substep paid
/// three library calls (317 of the 5257 instructions of an RK4 step under callgrind) for a branch it
/// never took. A call to a function that is not inlined is never speculated.
#[cold]
#[inline(never)]
pub fn sin_cos_far(x: f64) -> (f64, f64) {
    x.sin_cos()
}

/// The largest `|x - base|` [`sin_cos_near`] rotates by; beyond it, it calls [`sin_cos`].
pub const NEAR_SPAN_RAD: f64 = 1.0 / 1024.0;

/// `(sin x, cos x)` from `(sin base, cos base)` = `sc_base` of a nearby angle, by the angle sum with
/// `delta = x - base`: `sin x = s - (s (1 - cos delta) - c sin delta)`, `cos x = c - (c (1 - cos delta) +
/// s sin delta)`, the two short series `sin delta = delta - delta^3 (1/6 - delta^2/120)` and
/// `1 - cos delta = delta^2 (1/2 - delta^2/24)` exact to far below an ulp for
/// `|delta| <= NEAR_SPAN_RAD` (the first omitted terms are `delta^7/5040` and `delta^6/720`, below
/// 1e-21). Within an ulp or two of the correctly rounded values (tested) when `sc_base` is; an RK4
/// stage's angles are within `h q'` of the step's start (5e-4 rad at 10 rad/s and 50 us). Farther (or
/// non-finite) it is [`sin_cos`]`(x)`. `delta = 0` gives `sc_base` exactly. Each `a b + c` is one fused
/// multiply-add ([`f64::mul_add`]: one rounding, 4 cycles where a product and a sum took 6 on the
/// step's dependency chain); [`sin_cos_near_lanes`] does the same operations for three chains.
#[inline(always)]
pub fn sin_cos_near(x: f64, base: f64, sc_base: (f64, f64)) -> (f64, f64) {
    let delta = x - base;
    if !(delta.abs() <= NEAR_SPAN_RAD) {
        return sin_cos(x);
    }
    let z = delta * delta;
    // Short dependency chains: the products by z and delta side by side.
    let sin_d = (-(delta * z)).mul_add((-z).mul_add(1.0 / 120.0, 1.0 / 6.0), delta);
    let one_minus_cos_d = z * (-z).mul_add(1.0 / 24.0, 0.5);
    let (s, c) = sc_base;
    (
        s - (-c).mul_add(sin_d, s * one_minus_cos_d),
        c - c.mul_add(one_minus_cos_d, s * sin_d),
    )
}

/// [`sin_cos_near`] for the three chains at once, in lanes ([`L4`]): `(sin x_i, cos x_i)` from
/// `(sin base_i, cos base_i)`, the same operations lane-wise, so the same bits as [`sin_cos_near`]
/// chain by chain. When a lane is farther
/// than [`NEAR_SPAN_RAD`] from its base (or not finite), every chain takes the per-chain
/// [`sin_cos_near`] (which calls [`sin_cos`] for that one).
#[inline(always)]
pub fn sin_cos_near_lanes(x: L4, base: L4, sin_base: L4, cos_base: L4) -> (L4, L4) {
    let delta = x - base;
    if !delta.abs_at_most(NEAR_SPAN_RAD) {
        return sin_cos_near_apart(x, base, sin_base, cos_base);
    }
    let z = delta * delta;
    // Short dependency chains: the products by z and delta side by side.
    let sin_d = (delta * z).neg_mul_add(
        z.neg_mul_add(L4::splat(1.0 / 120.0), L4::splat(1.0 / 6.0)),
        delta,
    );
    let one_minus_cos_d = z * z.neg_mul_add(L4::splat(1.0 / 24.0), L4::splat(0.5));
    (
        sin_base - cos_base.neg_mul_add(sin_d, sin_base * one_minus_cos_d),
        cos_base - cos_base.mul_add(one_minus_cos_d, sin_base * sin_d),
    )
}

/// [`sin_cos_near_lanes`] chain by chain, out of line (the rare path: a lane beyond the span).
#[cold]
#[inline(never)]
fn sin_cos_near_apart(x: L4, base: L4, sin_base: L4, cos_base: L4) -> (L4, L4) {
    let (x, base, s, c) = (x.to3(), base.to3(), sin_base.to3(), cos_base.to3());
    L4::sin_cos(&std::array::from_fn(|i| {
        sin_cos_near(x[i], base[i], (s[i], c[i]))
    }))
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
