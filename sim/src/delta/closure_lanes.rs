//! The loop-closure quantities of the three chains computed in lanes ([`L4`]), the form the plant's step
//! uses.

// NaN must fail every range check, hence the negated comparisons; the 3-chain loops index several arrays.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

use super::kinematics::*;
use super::lanes::L4;
use super::trig::*;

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
