//! Analysis only (not used in the loop): the filter's exact discrete transfer functions as biquads, their
//! impulse and frequency responses.

use super::Svf;

/// A discrete transfer function `(b0 + b1 z^-1 + b2 z^-2)/(a0 + a1 z^-1 + a2 z^-2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    /// Numerator coefficients `b0, b1, b2`.
    pub b: [f64; 3],
    /// Denominator coefficients `a0, a1, a2` (`a0 = 1` here).
    pub a: [f64; 3],
}

impl Biquad {
    /// The first `out.len()` samples of the impulse response (direct form I). Allocation-free.
    pub fn impulse_response(&self, out: &mut [f64]) {
        let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
        for (k, o) in out.iter_mut().enumerate() {
            let x = if k == 0 { 1.0 } else { 0.0 };
            let y =
                (self.b[0] * x + self.b[1] * x1 + self.b[2] * x2 - self.a[1] * y1 - self.a[2] * y2)
                    / self.a[0];
            *o = y;
            x2 = x1;
            x1 = x;
            y2 = y1;
            y1 = y;
        }
    }

    /// The frequency response at `z = exp(j w Ts)` as `(re, im)`.
    pub fn frequency_response(&self, w_rad_s: f64, ts_s: f64) -> (f64, f64) {
        let th = w_rad_s * ts_s;
        // z^-1 = cos th - j sin th, z^-2 = cos 2th - j sin 2th
        let poly = |c: &[f64; 3]| {
            (
                c[0] + c[1] * th.cos() + c[2] * (2.0 * th).cos(),
                -c[1] * th.sin() - c[2] * (2.0 * th).sin(),
            )
        };
        let (nr, ni) = poly(&self.b);
        let (dr, di) = poly(&self.a);
        let d = dr * dr + di * di;
        ((nr * dr + ni * di) / d, (ni * dr - nr * di) / d)
    }
}

/// The discrete transfer functions from `q[k]` to the three outputs at `k`, exactly as [`Svf::step`] computes them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvfTransfer {
    /// `Q_f(z)/Q(z)`.
    pub q: Biquad,
    /// `V_f(z)/Q(z)`.
    pub v: Biquad,
    /// `A_f(z)/Q(z)`.
    pub a: Biquad,
}

impl Svf {
    /// The exact discrete transfer functions from `q[k]` to each output at `k`:
    /// `H_i(z) = C_i adj(zI - Ad) Bd / det(zI - Ad) + D_i`.
    pub fn transfer(&self) -> SvfTransfer {
        let ad = &self.ad;
        let bd = &self.bd;
        let tr = ad[0][0] + ad[1][1];
        let det = ad[0][0] * ad[1][1] - ad[0][1] * ad[1][0];
        let a = [1.0, -tr, det];
        // adj(zI - Ad) Bd = z Bd + r
        let r = [
            ad[0][1] * bd[1] - ad[1][1] * bd[0],
            ad[1][0] * bd[0] - ad[0][0] * bd[1],
        ];
        let bq = |i: usize| {
            let c = &self.c[i];
            let d = self.d[i];
            Biquad {
                b: [
                    d,
                    c[0] * bd[0] + c[1] * bd[1] - d * tr,
                    c[0] * r[0] + c[1] * r[1] + d * det,
                ],
                a,
            }
        };
        SvfTransfer {
            q: bq(0),
            v: bq(1),
            a: bq(2),
        }
    }
}
