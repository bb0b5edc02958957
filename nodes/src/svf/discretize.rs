//! The discretization mathematics of the state-variable filter: the closed-form matrix exponential (ZOH),
//! the bilinear transform (Tustin), forward Euler, and the 2x2 matrix algebra they need (module docs of
//! [`super`] for the formulas).

use super::{SvfDiscretization, SvfError};

/// A 2x2 matrix, rows first.
pub type M2 = [[f64; 2]; 2];

/// The discrete system `y[k] = C w[k] + D q[k]`, `w[k+1] = Ad w[k] + Bd q[k]` of one discretization:
/// `(Ad, Bd, C, D)`, with the output rows of `q_f`, `v_f`, `a_f`.
pub type Discrete = (M2, [f64; 2], [[f64; 2]; 3], [f64; 3]);

/// The inverse of a 2x2 matrix (the caller ensures it is invertible).
pub fn inv2(m: &M2) -> M2 {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    [
        [m[1][1] / det, -m[0][1] / det],
        [-m[1][0] / det, m[0][0] / det],
    ]
}

/// The product of two 2x2 matrices.
pub fn mul2(a: &M2, b: &M2) -> M2 {
    let mut r = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            r[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j];
        }
    }
    r
}

/// A 2x2 matrix times a vector.
pub fn mulv(a: &M2, v: &[f64; 2]) -> [f64; 2] {
    [
        a[0][0] * v[0] + a[0][1] * v[1],
        a[1][0] * v[0] + a[1][1] * v[1],
    ]
}

/// `exp(A t)` for `A = [[0, 1], [-wn^2, -2 zeta wn]]` in closed form:
/// `exp(A t) = e^{-sigma t} [(C + sigma S) I + S A]`, `sigma = zeta wn`, with `C = cos(wd t)`,
/// `S = sin(wd t)/wd` (under-damped), `C = 1, S = t` (critical), `C = cosh(wh t)`, `S = sinh(wh t)/wh` (over-damped).
pub fn expm_svf(wn: f64, zeta: f64, t: f64) -> M2 {
    let sigma = zeta * wn;
    let disc = 1.0 - zeta * zeta;
    let (c, s) = if disc.abs() < 1e-12 {
        (1.0, t)
    } else if disc > 0.0 {
        let wd = wn * disc.sqrt();
        ((wd * t).cos(), (wd * t).sin() / wd)
    } else {
        let wh = wn * (-disc).sqrt();
        ((wh * t).cosh(), (wh * t).sinh() / wh)
    };
    let e = (-sigma * t).exp();
    let a = [[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]];
    let diag = c + sigma * s;
    [
        [e * (diag + s * a[0][0]), e * (s * a[0][1])],
        [e * (s * a[1][0]), e * (diag + s * a[1][1])],
    ]
}

/// The discrete system of the filter of natural frequency `wn` (rad/s) and damping `zeta`, sampled at `ts`
/// (s), by `method` (parameters already checked finite and > 0, `wn ts < pi`).
///
/// # Errors
/// [`SvfError::UnstableEuler`] for `ForwardEuler` with `wn ts >= 2 zeta`.
pub fn discretize(
    wn: f64,
    zeta: f64,
    ts: f64,
    method: SvfDiscretization,
) -> Result<Discrete, SvfError> {
    let a: M2 = [[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]];
    let b = [0.0, wn * wn];
    let c_x: [[f64; 2]; 3] = [[1.0, 0.0], [0.0, 1.0], a[1]];
    let d_x = [0.0, 0.0, wn * wn];
    Ok(match method {
        SvfDiscretization::Zoh => {
            let ad = expm_svf(wn, zeta, ts);
            let bd = [1.0 - ad[0][0], -ad[1][0]];
            // v_f[k] = (x1[k+1] - x1[k])/Ts, a_f[k] = (x2[k+1] - x2[k])/Ts: the exact mean velocity and
            // acceleration over the hold interval that starts at k (module docs: why not x2 and the jump value).
            let c = [
                c_x[0],
                [(ad[0][0] - 1.0) / ts, ad[0][1] / ts],
                [ad[1][0] / ts, (ad[1][1] - 1.0) / ts],
            ];
            (ad, bd, c, [0.0, bd[0] / ts, bd[1] / ts])
        }
        SvfDiscretization::ForwardEuler => {
            if wn * ts >= 2.0 * zeta {
                return Err(SvfError::UnstableEuler {
                    wn_ts: wn * ts,
                    bound: 2.0 * zeta,
                });
            }
            let ad = [
                [1.0 + ts * a[0][0], ts * a[0][1]],
                [ts * a[1][0], 1.0 + ts * a[1][1]],
            ];
            (ad, [ts * b[0], ts * b[1]], c_x, d_x)
        }
        SvfDiscretization::Tustin => {
            let h = 0.5 * ts;
            let m = [
                [1.0 - h * a[0][0], -h * a[0][1]],
                [-h * a[1][0], 1.0 - h * a[1][1]],
            ];
            let p = [
                [1.0 + h * a[0][0], h * a[0][1]],
                [h * a[1][0], 1.0 + h * a[1][1]],
            ];
            let mi = inv2(&m);
            let ad = mul2(&mi, &p);
            let mib = mulv(&mi, &b);
            let bd = [ts * mib[0], ts * mib[1]];
            let mut c = [[0.0; 2]; 3];
            let mut d = [0.0; 3];
            for i in 0..3 {
                for j in 0..2 {
                    c[i][j] = c_x[i][0] * mi[0][j] + c_x[i][1] * mi[1][j];
                }
                d[i] = d_x[i] + h * (c_x[i][0] * mib[0] + c_x[i][1] * mib[1]);
            }
            (ad, bd, c, d)
        }
    })
}
