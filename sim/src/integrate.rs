//! Fixed-step explicit integrators for plants whose state is a fixed-size array.
//!
//! Deterministic by construction: the same state, input and step give bit-identical results, because the
//! arithmetic is a fixed sequence of IEEE-754 operations with no data-dependent branching.

/// One classic fourth-order Runge-Kutta step of `dx/dt = f(x)` over `h` seconds.
///
/// Inputs are held constant over the step (zero-order hold): `f` closes over them. `f` writes the
/// derivative of its first argument into its second, so that no allocation happens per step.
#[inline]
pub fn rk4_step<const N: usize>(
    x: &mut [f64; N],
    h: f64,
    mut f: impl FnMut(&[f64; N], &mut [f64; N]),
) {
    let mut k1 = [0.0; N];
    let mut k2 = [0.0; N];
    let mut k3 = [0.0; N];
    let mut k4 = [0.0; N];
    let mut tmp = [0.0; N];
    f(x, &mut k1);
    for i in 0..N {
        tmp[i] = x[i] + 0.5 * h * k1[i];
    }
    f(&tmp, &mut k2);
    for i in 0..N {
        tmp[i] = x[i] + 0.5 * h * k2[i];
    }
    f(&tmp, &mut k3);
    for i in 0..N {
        tmp[i] = x[i] + h * k3[i];
    }
    f(&tmp, &mut k4);
    for i in 0..N {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

/// [`rk4_step`] for a second-order system whose state is split into positions `q` and rates `v`
/// (`N` each): the same IEEE-754 operations on each element as `rk4_step` on the concatenated state
/// `[q, v]`, so the results are bit-identical to it (tested); keeping the halves apart spares the
/// derivative function the unaligned reloads of a joined array. `f(q, v, dq, dv)` writes the derivatives.
#[inline]
pub fn rk4_step_split<const N: usize>(
    q: &mut [f64; N],
    v: &mut [f64; N],
    h: f64,
    mut f: impl FnMut(&[f64; N], &[f64; N], &mut [f64; N], &mut [f64; N]),
) {
    let (mut k1q, mut k1v) = ([0.0; N], [0.0; N]);
    let (mut k2q, mut k2v) = ([0.0; N], [0.0; N]);
    let (mut k3q, mut k3v) = ([0.0; N], [0.0; N]);
    let (mut k4q, mut k4v) = ([0.0; N], [0.0; N]);
    let (mut tq, mut tv) = ([0.0; N], [0.0; N]);
    f(q, v, &mut k1q, &mut k1v);
    for i in 0..N {
        tq[i] = q[i] + 0.5 * h * k1q[i];
        tv[i] = v[i] + 0.5 * h * k1v[i];
    }
    f(&tq, &tv, &mut k2q, &mut k2v);
    for i in 0..N {
        tq[i] = q[i] + 0.5 * h * k2q[i];
        tv[i] = v[i] + 0.5 * h * k2v[i];
    }
    f(&tq, &tv, &mut k3q, &mut k3v);
    for i in 0..N {
        tq[i] = q[i] + h * k3q[i];
        tv[i] = v[i] + h * k3v[i];
    }
    f(&tq, &tv, &mut k4q, &mut k4v);
    for i in 0..N {
        q[i] += h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
        v[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
    }
}

/// One step of the two-stage Runge-Kutta-Nyström rule with nodes 0 and 2/3 (two evaluations) for the
/// second-order system of [`rk4_step_split`], whose `f(q, v, dq, dv)` writes `dq = v` (or 0 for a held
/// coordinate) and `dv = a(q, v)`:
///
/// `a1 = a(q, v)`, `a2 = a(q + 2/3 h v + 2/9 h^2 a1, v + 2/3 h a1)`,
/// `q += h v + h^2 (a1 + a2) / 4`, `v += h (a1 + 3 a2) / 4`.
///
/// Third order in `q` and `v` where `a` does not depend on `v` (its local error is O(h^4)); the part of
/// `a` that depends on `v` (viscous friction, velocity products) leaves an O(h^3) local error in `v` with
/// the small factor `da/dv`. The explicit midpoint rule, the same two evaluations, is second order in
/// both. The plant takes it only for pieces far shorter than its RK4 substep
/// (`DeltaPlant::advance_within`), where it is as close to the exact solution as RK4.
#[inline]
pub fn rkn2_step_split<const N: usize>(
    q: &mut [f64; N],
    v: &mut [f64; N],
    h: f64,
    mut f: impl FnMut(&[f64; N], &[f64; N], &mut [f64; N], &mut [f64; N]),
) {
    let (mut k1q, mut k1v) = ([0.0; N], [0.0; N]);
    let (mut k2q, mut k2v) = ([0.0; N], [0.0; N]);
    let (mut tq, mut tv) = ([0.0; N], [0.0; N]);
    f(q, v, &mut k1q, &mut k1v);
    for i in 0..N {
        tq[i] = q[i] + RKN2_C * h * k1q[i] + RKN2_A * h * h * k1v[i];
        tv[i] = v[i] + RKN2_C * h * k1v[i];
    }
    f(&tq, &tv, &mut k2q, &mut k2v);
    for i in 0..N {
        q[i] += h * k1q[i] + 0.25 * h * h * (k1v[i] + k2v[i]);
        v[i] += 0.25 * h * (k1v[i] + 3.0 * k2v[i]);
    }
}

/// The second node of [`rkn2_step_split`], `c = 2/3`.
pub const RKN2_C: f64 = 2.0 / 3.0;
/// The position coefficient of its second stage, `c^2 / 2 = 2/9`.
pub const RKN2_A: f64 = 2.0 / 9.0;

/// `substeps` RK4 steps covering `period_s` seconds with the inputs held (what a zero-order hold between
/// two sampling instants does to a continuous plant).
#[inline]
pub fn rk4_hold<const N: usize>(
    x: &mut [f64; N],
    period_s: f64,
    substeps: u32,
    mut f: impl FnMut(&[f64; N], &mut [f64; N]),
) {
    let n = substeps.max(1);
    let h = period_s / f64::from(n);
    for _ in 0..n {
        rk4_step(x, h, &mut f);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// x' = -x from 1 over 1 s: RK4's global error is O(h^4); at h = 0.01 it is below 1e-9.
    #[test]
    fn exponential_decay_matches_closed_form() {
        let mut x = [1.0];
        rk4_hold(&mut x, 1.0, 100, |x, dx| dx[0] = -x[0]);
        assert!((x[0] - (-1.0f64).exp()).abs() < 1e-9, "{}", x[0]);
    }

    /// A harmonic oscillator over one period comes back to its start; halving h cuts the error ~16x.
    #[test]
    fn oscillator_error_is_fourth_order() {
        let err = |n: u32| {
            let mut x = [1.0, 0.0];
            rk4_hold(&mut x, 2.0 * std::f64::consts::PI, n, |x, dx| {
                dx[0] = x[1];
                dx[1] = -x[0];
            });
            ((x[0] - 1.0).powi(2) + x[1].powi(2)).sqrt()
        };
        let ratio = err(50) / err(100);
        assert!((13.0..19.0).contains(&ratio), "ratio {ratio}");
    }

    /// The two-stage Nyström rule is third order on x'' = -x (no rate dependence): over one period of the
    /// oscillator, halving h cuts the global error ~8x (RK4's ~16x above); under a constant acceleration it
    /// is exact (`q = q0 + v0 h + a h^2 / 2`, `v = v0 + a h` with dyadic numbers, bit for bit).
    #[test]
    fn two_stage_nystrom_step_is_third_order() {
        let osc = |q: &[f64; 1], v: &[f64; 1], dq: &mut [f64; 1], dv: &mut [f64; 1]| {
            dq[0] = v[0];
            dv[0] = -q[0];
        };
        let err = |n: u32| {
            let (mut q, mut v) = ([1.0], [0.0]);
            let h = 2.0 * std::f64::consts::PI / f64::from(n);
            for _ in 0..n {
                rkn2_step_split(&mut q, &mut v, h, osc);
            }
            ((q[0] - 1.0).powi(2) + v[0].powi(2)).sqrt()
        };
        let ratio = err(200) / err(400);
        assert!((7.0..9.0).contains(&ratio), "ratio {ratio}");
        let (mut q, mut v) = ([1.0], [0.5]);
        rkn2_step_split(&mut q, &mut v, 0.125, |_, v, dq, dv| {
            dq[0] = v[0];
            dv[0] = -2.0;
        });
        assert_eq!(
            (q[0], v[0]),
            (1.0 + 0.5 * 0.125 - 0.125 * 0.125, 0.5 - 0.25)
        );
    }

    /// The split form does the same operations as the joined one: bit-identical on a nonlinear system.
    #[test]
    fn split_step_equals_the_joined_step_bit_for_bit() {
        let field = |q: &[f64; 2], v: &[f64; 2], dq: &mut [f64; 2], dv: &mut [f64; 2]| {
            dq[0] = v[0];
            dq[1] = v[1];
            dv[0] = -q[0].sin() - 0.3 * v[0] * v[1];
            dv[1] = q[0] * q[1] - 0.7 * v[1].cos();
        };
        let (mut q, mut v) = ([0.4, -0.3], [1.1, 0.2]);
        let mut x = [0.4, -0.3, 1.1, 0.2];
        for _ in 0..1000 {
            rk4_step_split(&mut q, &mut v, 1e-3, field);
            rk4_step(&mut x, 1e-3, |s, ds| {
                let (mut dq, mut dv) = ([0.0; 2], [0.0; 2]);
                field(&[s[0], s[1]], &[s[2], s[3]], &mut dq, &mut dv);
                *ds = [dq[0], dq[1], dv[0], dv[1]];
            });
        }
        assert_eq!(
            [q[0], q[1], v[0], v[1]].map(f64::to_bits),
            x.map(f64::to_bits)
        );
        assert!(q.iter().chain(&v).all(|a| a.is_finite() && *a != 0.0));
    }

    #[test]
    fn same_inputs_give_identical_bits() {
        let run = || {
            let mut x = [0.3, -0.2, 0.1];
            rk4_hold(&mut x, 0.001, 7, |x, dx| {
                dx[0] = x[1];
                dx[1] = x[2].sin() - 0.5 * x[1];
                dx[2] = -x[0] * x[1];
            });
            x.map(f64::to_bits)
        };
        assert_eq!(run(), run());
    }
}
