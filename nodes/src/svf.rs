//! The state-variable filter of Fig. 4: reconstructs velocity and acceleration from the measured position.
//!
//! Continuous filter: `a_f = k1 (k2 (q - q_f) - v_f)`, `v_f' = a_f`, `q_f' = v_f`, so that
//! `wn_f = sqrt(k1 k2)`, `zeta_f = 0.5 sqrt(k1/k2)` (`k1 = 2 zeta_f wn_f`, `k2 = wn_f/(2 zeta_f)`), and
//! `Q_f/Q = H(s) = wn_f^2/(s^2 + 2 zeta_f wn_f s + wn_f^2)`, `V_f/Q = s H(s)`, `A_f/Q = s^2 H(s)`.
//!
//! Discretizations ([`SvfDiscretization`]), all written as a two-state system
//! `y[k] = C w[k] + D q[k]`, `w[k+1] = Ad w[k] + Bd q[k]` (outputs at `k` use the sample `q[k]`):
//! - `Zoh`: exact zero-order hold of `x = [q_f, v_f]`, `A = [[0, 1], [-wn^2, -2 zeta wn]]`, `B = [0, wn^2]`,
//!   `Ad = exp(A Ts)` in closed form (under-, critically and over-damped), `Bd = (I - Ad) [1, 0]`; outputs
//!   `q_f = x1[k]`, and the **exact means over the hold interval that starts at k**:
//!   `v_f = (x1[k+1] - x1[k])/Ts`, `a_f = (x2[k+1] - x2[k])/Ts` (both depend only on `x[k]` and `q[k]`).
//!   Why not `v_f = x2[k]`, `a_f = -wn^2 x1 - 2 zeta wn x2 + wn^2 q[k]`: with a held input the filter's
//!   acceleration jumps by `wn^2 (q[k] - q[k-1])` at every sample; at the paper's `wn_f Ts = 0.63` that jump
//!   value is about `wn_f^2 Ts/(2 w)` (~10x at 20 rad/s) larger than the true acceleration, and `x2[k]` lags half
//!   a sample. The interval means cancel the half-sample lag of the hold (measured: 4.6 % instead of ~1000 %
//!   acceleration error on a 20 rad/s sine, see the tests). For `ForwardEuler` the mean acceleration is exactly
//!   `-wn^2 x1 - 2 zeta wn x2 + wn^2 q[k]`.
//! - `Tustin`: trapezoidal integration of the state equation, i.e. each output is the bilinear image of
//!   `H`, `s H`, `s^2 H` (`s = (2/Ts)(z-1)/(z+1)`), written with the state `w = M x - (Ts/2) B q`, `M = I - A Ts/2`.
//! - `ForwardEuler`: `x[k+1] = x[k] + Ts (A x[k] + B q[k])`, outputs `q_f = x1`, `v_f = x2`,
//!   `a_f = -wn^2 x1 - 2 zeta wn x2 + wn^2 q[k]`: the naive one, kept as the bad example (stable only for
//!   `wn_f Ts < 2 zeta_f`; its response near `wn_f` is far from `H(jw)`).
//!
//! The running filter is here; the discretization mathematics (closed-form matrix exponential, Tustin) in
//! [`discretize`]; the analysis-only transfer functions ([`Biquad`], [`Svf::transfer`]) in [`analysis`].
//!
//! Bounds: [`Svf::new`] refuses `wn_f Ts >= pi` (the filter frequency beyond Nyquist) and an unstable Euler
//! filter. [`Svf::warning`] warns when the sampling frequency `2 pi/Ts` is below `10 wn_f` (the paper's choice,
//! exactly 10x, does not warn), and for `ForwardEuler` also when `wn_f Ts > zeta_f` (past half its stability bound).

use deltaloop_number::short;
use std::f64::consts::PI;

pub mod analysis;
pub mod discretize;

pub use analysis::{Biquad, SvfTransfer};
use discretize::{inv2, mulv, M2};

/// How the continuous filter is turned into a discrete one. Named `zoh`, `tustin`, `euler` in files and on
/// the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum SvfDiscretization {
    /// Exact zero-order-hold discretization of the state space (exact for a held input): the default.
    Zoh,
    /// Bilinear (trapezoidal, Tustin) transform.
    Tustin,
    /// Forward Euler (the bad example).
    #[serde(rename = "euler")]
    #[cfg_attr(feature = "clap", value(name = "euler"))]
    ForwardEuler,
}

/// Why a filter was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SvfError {
    /// A parameter that must be finite and > 0 is not.
    #[error("{name} = {} is invalid: it must be finite and > 0", short(*value))]
    NotPositive {
        /// Parameter name (`wn_f`, `zeta_f`, `ts`, `k1`, `k2`).
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// `wn_f Ts >= pi`: the filter's natural frequency is at or beyond the Nyquist frequency `pi/Ts`.
    #[error(
        "wn_f = {} rad/s is at or beyond the Nyquist frequency pi/ts = {} rad/s", short(*wn_f), short(*nyquist_rad_s)
    )]
    BeyondNyquist {
        /// Filter natural frequency, rad/s.
        wn_f: f64,
        /// `pi/Ts`, rad/s.
        nyquist_rad_s: f64,
    },
    /// The forward-Euler filter would be unstable: `wn_f Ts >= 2 zeta_f`.
    #[error("forward Euler is unstable for wn_f ts = {} >= 2 zeta_f = {}", short(*wn_ts), short(*bound))]
    UnstableEuler {
        /// `wn_f Ts`.
        wn_ts: f64,
        /// `2 zeta_f`.
        bound: f64,
    },
}

/// The three outputs of one filter step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FilterOutput {
    /// Filtered position `q_f`, rad.
    pub q: f64,
    /// Reconstructed velocity `v_f = dq_f`, rad/s.
    pub dq: f64,
    /// Reconstructed acceleration `a_f = ddq_f`, rad/s^2.
    pub ddq: f64,
}

/// Why a filter that was built may still not do what its continuous model does ([`Svf::warning`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SvfWarning {
    /// The sampling frequency `2 pi/Ts` is below `10 wn_f`.
    #[error(
        "sampling frequency 2 pi/ts = {ws_rad_s:.1} rad/s is below 10 wn_f = {:.1} rad/s: \
         the discrete filter departs from the continuous one",
        10.0 * wn_f
    )]
    CoarseSampling {
        /// `2 pi/Ts`, rad/s.
        ws_rad_s: f64,
        /// Filter natural frequency, rad/s.
        wn_f: f64,
    },
    /// Forward Euler past half its stability bound: `wn_f Ts > zeta_f`.
    #[error(
        "forward Euler with wn_f ts = {wn_ts:.3} > zeta_f = {zeta_f:.3}: past half its stability bound 2 zeta_f"
    )]
    EulerPastHalfStability {
        /// `wn_f Ts`.
        wn_ts: f64,
        /// Damping ratio.
        zeta_f: f64,
    },
}

/// The discrete state-variable filter. `step` does not allocate and never panics.
#[derive(Debug, Clone, PartialEq)]
pub struct Svf {
    wn: f64,
    zeta: f64,
    ts: f64,
    method: SvfDiscretization,
    ad: M2,
    bd: [f64; 2],
    /// Output rows for q_f, v_f, a_f.
    c: [[f64; 2]; 3],
    d: [f64; 3],
    w: [f64; 2],
    last: FilterOutput,
    faults: u64,
}

fn pos(name: &'static str, value: f64) -> Result<f64, SvfError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(SvfError::NotPositive { name, value })
    }
}

/// The sampling time from which a filter of natural frequency `wn_f` (rad/s) is at or beyond the Nyquist
/// frequency, s: `pi/wn_f` (5 ms for the paper's 200 pi rad/s). [`Svf::new`] refuses a `ts` at or above it
/// ([`Svf::check_nyquist`]); a study can refuse such a `ts` before it builds anything.
pub fn nyquist_ts_s(wn_f: f64) -> f64 {
    PI / wn_f
}

impl Svf {
    /// The rule [`Svf::new`] applies: `wn_f ts < pi`, the filter's natural frequency below the Nyquist
    /// frequency `pi/ts` (that is, `ts` below [`nyquist_ts_s`]).
    ///
    /// # Errors
    /// [`SvfError::BeyondNyquist`].
    pub fn check_nyquist(wn_f: f64, ts_s: f64) -> Result<(), SvfError> {
        if wn_f * ts_s >= PI {
            return Err(SvfError::BeyondNyquist {
                wn_f,
                nyquist_rad_s: PI / ts_s,
            });
        }
        Ok(())
    }

    /// A filter of natural frequency `wn_f` (rad/s) and damping `zeta_f`, sampled at `ts_s` (s), starting at
    /// rest at 0 (use [`Svf::reset`] to start elsewhere).
    ///
    /// # Errors
    /// [`SvfError::NotPositive`], [`SvfError::BeyondNyquist`] (`wn_f Ts >= pi`),
    /// [`SvfError::UnstableEuler`] (`ForwardEuler` with `wn_f Ts >= 2 zeta_f`).
    pub fn new(
        wn_f: f64,
        zeta_f: f64,
        ts_s: f64,
        method: SvfDiscretization,
    ) -> Result<Self, SvfError> {
        let wn = pos("wn_f", wn_f)?;
        let zeta = pos("zeta_f", zeta_f)?;
        let ts = pos("ts", ts_s)?;
        Svf::check_nyquist(wn, ts)?;
        let (ad, bd, c, d) = discretize::discretize(wn, zeta, ts, method)?;
        Ok(Self {
            wn,
            zeta,
            ts,
            method,
            ad,
            bd,
            c,
            d,
            w: [0.0; 2],
            last: FilterOutput::default(),
            faults: 0,
        })
    }

    /// A filter from the gains of Fig. 4: `wn_f = sqrt(k1 k2)`, `zeta_f = 0.5 sqrt(k1/k2)`.
    ///
    /// # Errors
    /// As [`Svf::new`] (`k1`, `k2` must be finite and > 0).
    pub fn from_gains(
        k1: f64,
        k2: f64,
        ts_s: f64,
        method: SvfDiscretization,
    ) -> Result<Self, SvfError> {
        let k1 = pos("k1", k1)?;
        let k2 = pos("k2", k2)?;
        Self::new((k1 * k2).sqrt(), 0.5 * (k1 / k2).sqrt(), ts_s, method)
    }

    /// Natural frequency `wn_f`, rad/s.
    pub fn wn_rad_s(&self) -> f64 {
        self.wn
    }

    /// Damping ratio `zeta_f`.
    pub fn zeta(&self) -> f64 {
        self.zeta
    }

    /// Gains of Fig. 4: `(k1, k2) = (2 zeta_f wn_f, wn_f/(2 zeta_f))`.
    pub fn gains(&self) -> (f64, f64) {
        (2.0 * self.zeta * self.wn, self.wn / (2.0 * self.zeta))
    }

    /// Sampling time, s.
    pub fn ts_s(&self) -> f64 {
        self.ts
    }

    /// The discretization.
    pub fn method(&self) -> SvfDiscretization {
        self.method
    }

    /// A warning when the sampling is coarse for this filter: `2 pi/Ts < 10 wn_f` (relative tolerance 1e-9,
    /// so the paper's exact 10x does not warn), or, for `ForwardEuler`, `wn_f Ts > zeta_f`.
    pub fn warning(&self) -> Option<SvfWarning> {
        let ws = 2.0 * PI / self.ts;
        if ws < 10.0 * self.wn * (1.0 - 1e-9) {
            return Some(SvfWarning::CoarseSampling {
                ws_rad_s: ws,
                wn_f: self.wn,
            });
        }
        if self.method == SvfDiscretization::ForwardEuler && self.wn * self.ts > self.zeta {
            return Some(SvfWarning::EulerPastHalfStability {
                wn_ts: self.wn * self.ts,
                zeta_f: self.zeta,
            });
        }
        None
    }

    /// One sample: the filter outputs at `k` from the position sample `q[k]` (rad). A non-finite `q` leaves the
    /// state untouched, returns the last output and counts a fault.
    #[inline]
    pub fn step(&mut self, q: f64) -> FilterOutput {
        if !q.is_finite() {
            self.faults += 1;
            return self.last;
        }
        let w = self.w;
        let row = |i: usize| self.c[i][0] * w[0] + self.c[i][1] * w[1] + self.d[i] * q;
        let out = FilterOutput {
            q: row(0),
            dq: row(1),
            ddq: row(2),
        };
        self.w = [
            self.ad[0][0] * w[0] + self.ad[0][1] * w[1] + self.bd[0] * q,
            self.ad[1][0] * w[0] + self.ad[1][1] * w[1] + self.bd[1] * q,
        ];
        self.last = out;
        out
    }

    /// Starts at rest at `q0`: the state is the discrete equilibrium for the constant input `q0`, so a constant
    /// `q0` gives outputs `(q0, 0, 0)` from the first step.
    pub fn reset(&mut self, q0: f64) {
        let q0 = if q0.is_finite() { q0 } else { 0.0 };
        // w* = (I - Ad)^-1 Bd q0
        let m = [
            [1.0 - self.ad[0][0], -self.ad[0][1]],
            [-self.ad[1][0], 1.0 - self.ad[1][1]],
        ];
        let ws = mulv(&inv2(&m), &self.bd);
        self.w = [ws[0] * q0, ws[1] * q0];
        self.last = FilterOutput {
            q: q0,
            dq: 0.0,
            ddq: 0.0,
        };
    }

    /// Non-finite samples seen.
    pub fn faults(&self) -> u64 {
        self.faults
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const METHODS: [SvfDiscretization; 3] = [
        SvfDiscretization::Zoh,
        SvfDiscretization::Tustin,
        SvfDiscretization::ForwardEuler,
    ];
    /// The paper's filter: 200 pi rad/s, zeta 0.5, at 1 ms.
    fn paper(method: SvfDiscretization) -> Svf {
        Svf::new(200.0 * PI, 0.5, 1e-3, method).unwrap()
    }

    #[test]
    fn biquad_impulse_response_equals_the_filter() {
        for m in METHODS {
            for zeta in [0.5, 1.0, 1.7] {
                let mut f = Svf::new(300.0, zeta, 1e-3, m).unwrap();
                let tf = f.transfer();
                let n = 200;
                let (mut hq, mut hv, mut ha) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
                tf.q.impulse_response(&mut hq);
                tf.v.impulse_response(&mut hv);
                tf.a.impulse_response(&mut ha);
                for k in 0..n {
                    let o = f.step(if k == 0 { 1.0 } else { 0.0 });
                    let scale = 1.0 + ha[k].abs();
                    assert!((o.q - hq[k]).abs() < 1e-12, "{m:?} z{zeta} q k{k}");
                    assert!((o.dq - hv[k]).abs() < 1e-9 * scale, "{m:?} z{zeta} v k{k}");
                    assert!((o.ddq - ha[k]).abs() < 1e-9 * scale, "{m:?} z{zeta} a k{k}");
                }
            }
        }
    }

    /// ZOH is exact for a step: the sampled continuous unit-step response of H (closed form) at t = k Ts;
    /// the velocity and acceleration outputs are the exact means over [k Ts, (k+1) Ts].
    #[test]
    fn zoh_step_response_is_exact_at_the_samples() {
        let (wn, zeta, ts) = (200.0 * PI, 0.5, 1e-3);
        let mut f = Svf::new(wn, zeta, ts, SvfDiscretization::Zoh).unwrap();
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let sigma = zeta * wn;
        let y = |t: f64| 1.0 - (-sigma * t).exp() * ((wd * t).cos() + sigma / wd * (wd * t).sin());
        let v = |t: f64| (-sigma * t).exp() * wn * wn / wd * (wd * t).sin();
        for k in 0..50 {
            let t = k as f64 * ts;
            let o = f.step(1.0);
            assert!((o.q - y(t)).abs() < 1e-12, "k{k}");
            assert!((o.dq - (y(t + ts) - y(t)) / ts).abs() < 1e-9 * wn, "k{k}");
            assert!(
                (o.ddq - (v(t + ts) - v(t)) / ts).abs() < 1e-9 * wn * wn,
                "k{k}"
            );
        }
        // Over- and critically damped closed forms agree with a fine RK4 of the continuous filter.
        for zeta in [1.0, 2.0] {
            let mut f = Svf::new(300.0, zeta, 1e-3, SvfDiscretization::Zoh).unwrap();
            let (mut x1, mut x2) = (0.0f64, 0.0f64);
            let h = 1e-6;
            for _ in 0..20 {
                let o = f.step(1.0);
                assert!((o.q - x1).abs() < 1e-9, "zeta {zeta}");
                for _ in 0..1000 {
                    let d =
                        |a: f64, b: f64| (b, 300.0f64 * 300.0 * (1.0 - a) - 2.0 * zeta * 300.0 * b);
                    let k1 = d(x1, x2);
                    let k2 = d(x1 + h / 2.0 * k1.0, x2 + h / 2.0 * k1.1);
                    let k3 = d(x1 + h / 2.0 * k2.0, x2 + h / 2.0 * k2.1);
                    let k4 = d(x1 + h * k3.0, x2 + h * k3.1);
                    x1 += h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
                    x2 += h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
                }
            }
        }
    }

    /// Reconstruction of a 20 rad/s sine (amplitude 1 rad) at the paper's 1 ms with the paper's filter, after
    /// the transient (t > 50 ms = 15 filter time constants): errors relative to the analytic derivatives.
    /// Continuous filter alone: |s H(jw) - jw| / w = |H(jw) - 1| ~ 2 zeta w/wn = 3.2 %.
    #[test]
    fn reconstructs_velocity_and_acceleration_of_a_sine() {
        let w = 20.0;
        let mut worst = [[0.0f64; 2]; 3];
        for (i, m) in METHODS.into_iter().enumerate() {
            let mut f = paper(m);
            for k in 0..400 {
                let t = k as f64 * 1e-3;
                let o = f.step((w * t).sin());
                if t > 0.05 {
                    worst[i][0] = worst[i][0].max((o.dq - w * (w * t).cos()).abs() / w);
                    worst[i][1] = worst[i][1].max((o.ddq + w * w * (w * t).sin()).abs() / (w * w));
                }
            }
        }
        // ZOH: continuous lag plus discretization: <= 6 %. Tustin: <= 4 %.
        assert!(
            worst[0][0] < 0.06 && worst[0][1] < 0.06,
            "zoh {:?}",
            worst[0]
        );
        assert!(
            worst[1][0] < 0.04 && worst[1][1] < 0.04,
            "tustin {:?}",
            worst[1]
        );
        // The continuous lag itself is a lower bound: none can be much better than 3 %.
        assert!(worst[1][0] > 0.025, "tustin {:?}", worst[1]);
        // Euler stays bounded at this low frequency (its flaws show near wn_f: see the frequency test).
        assert!(
            worst[2][0] < 0.06 && worst[2][1] < 0.06,
            "euler {:?}",
            worst[2]
        );
    }

    /// Quintic of the section IV move (pi rad in 0.1 s), at 1 ms, after the first 10 ms. Bounds from the
    /// continuous filter: at low frequency H(s) ~ 1/(1 + s 2 zeta/wn), a lag of `2 zeta/wn` s, so the velocity
    /// error is about `(2 zeta/wn) max|ddq|` and the acceleration error `(2 zeta/wn) max|dddq|`
    /// (peak jerk `60 D/T^3`); the discrete filters must stay within 1.3 times these.
    #[test]
    fn reconstructs_the_quintic() {
        let d = PI;
        let tt = 0.1;
        let traj = |t: f64| {
            let s = (t / tt).clamp(0.0, 1.0);
            let v = if t > 0.0 && t < tt {
                d / tt * 30.0 * s * s * (1.0 - s) * (1.0 - s)
            } else {
                0.0
            };
            let a = if t > 0.0 && t < tt {
                d / (tt * tt) * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
            } else {
                0.0
            };
            (d * s * s * s * (10.0 - 15.0 * s + 6.0 * s * s), v, a)
        };
        let (vpk, apk) = (1.875 * d / tt, 10.0 / 3f64.sqrt() * d / (tt * tt));
        for m in [SvfDiscretization::Zoh, SvfDiscretization::Tustin] {
            let mut f = paper(m);
            let (mut ev, mut ea) = (0.0f64, 0.0f64);
            for k in 0..200 {
                let t = k as f64 * 1e-3;
                let (q, v, a) = traj(t);
                let o = f.step(q);
                if t > 0.01 {
                    ev = ev.max((o.dq - v).abs());
                    ea = ea.max((o.ddq - a).abs());
                }
            }
            let lag = 2.0 * 0.5 / (200.0 * PI);
            let (bv, ba) = (lag * apk, lag * 60.0 * d / (tt * tt * tt));
            assert!(
                ev < 1.3 * bv && ea < 1.3 * ba,
                "{m:?}: {} {}",
                ev / bv,
                ea / ba
            );
            // and the bounds are meaningful: a few % of the peaks
            assert!(bv < 0.05 * vpk && ba < 0.17 * apk);
        }
    }

    /// Steady-state gain and phase: a simulated sine through the filter, projected on sin/cos over whole
    /// periods, equals the Biquad's response (consistency) and is close to the continuous H(jw), s H, s^2 H.
    #[test]
    fn steady_state_response_matches_h_of_jw() {
        let (wn, zeta, ts) = (200.0 * PI, 0.5, 1e-3);
        for (m, tol) in [
            (SvfDiscretization::Zoh, 0.06f64),
            (SvfDiscretization::Tustin, 0.01f64),
        ] {
            for w in [10.0, 100.0, 300.0] {
                let mut f = Svf::new(wn, zeta, ts, m).unwrap();
                // Warm up 0.1 s then project over an integer number of periods (as close as sampling allows).
                let period_samples = (2.0 * PI / (w * ts)).round() as usize;
                let n_periods = (2000 / period_samples).max(1);
                let n = n_periods * period_samples;
                let w_eff = 2.0 * PI / (period_samples as f64 * ts);
                let mut acc = [[0.0f64; 2]; 3];
                for k in 0..(100 + n) {
                    let t = k as f64 * ts;
                    let o = f.step((w_eff * t).sin());
                    if k >= 100 {
                        for (j, y) in [o.q, o.dq, o.ddq].into_iter().enumerate() {
                            acc[j][0] += y * (w_eff * t).sin() * 2.0 / n as f64;
                            acc[j][1] += y * (w_eff * t).cos() * 2.0 / n as f64;
                        }
                    }
                }
                let tf = f.transfer();
                // continuous H(jw) = wn^2 / (wn^2 - w^2 + j 2 zeta wn w)
                let (dr, di) = (wn * wn - w_eff * w_eff, 2.0 * zeta * wn * w_eff);
                let den = dr * dr + di * di;
                let h = (wn * wn * dr / den, -wn * wn * di / den);
                let hs = [
                    h,
                    (-w_eff * h.1, w_eff * h.0),
                    (-w_eff * w_eff * h.0, -w_eff * w_eff * h.1),
                ];
                for (j, bq) in [tf.q, tf.v, tf.a].into_iter().enumerate() {
                    // y = |G| sin(wt + phi) => sin-coefficient Re G, cos-coefficient Im G.
                    let g = bq.frequency_response(w_eff, ts);
                    let scale = (g.0 * g.0 + g.1 * g.1).sqrt();
                    assert!(
                        (acc[j][0] - g.0).abs() < 1e-3 * scale
                            && (acc[j][1] - g.1).abs() < 1e-3 * scale,
                        "{m:?} w{w} out{j}: sim {:?} vs biquad {g:?}",
                        acc[j]
                    );
                    let hc = hs[j];
                    let hm = (hc.0 * hc.0 + hc.1 * hc.1).sqrt();
                    let err = ((g.0 - hc.0).powi(2) + (g.1 - hc.1).powi(2)).sqrt() / hm;
                    let bound = if m == SvfDiscretization::Zoh {
                        tol.max(w * ts * 0.6)
                    } else {
                        tol.max((w * ts).powi(2))
                    };
                    assert!(err < bound, "{m:?} w{w} out{j}: |Gd - H|/|H| = {err}");
                }
            }
        }
    }

    #[test]
    fn bounds_warnings_and_errors() {
        // The paper's exact 10x does not warn; 11x slower sampling does; wn Ts >= pi refused.
        for m in [SvfDiscretization::Zoh, SvfDiscretization::Tustin] {
            assert_eq!(paper(m).warning(), None);
            let f = Svf::new(200.0 * PI, 0.5, 1.1e-3, m).unwrap();
            assert!(matches!(
                f.warning(),
                Some(SvfWarning::CoarseSampling { .. })
            ));
            assert!(f.warning().unwrap().to_string().contains("below 10 wn_f"));
            assert!(matches!(
                Svf::new(1000.0, 0.5, PI / 1000.0, m),
                Err(SvfError::BeyondNyquist { .. })
            ));
            assert!(Svf::new(1000.0, 0.5, 0.999 * PI / 1000.0, m).is_ok());
        }
        // Euler at the paper's point (wn Ts = 0.63 > zeta = 0.5) warns; unstable beyond 2 zeta.
        assert!(matches!(
            paper(SvfDiscretization::ForwardEuler).warning(),
            Some(SvfWarning::EulerPastHalfStability { .. })
        ));
        assert!(matches!(
            Svf::new(1000.0, 0.5, 1.0e-3, SvfDiscretization::ForwardEuler),
            Err(SvfError::UnstableEuler { .. })
        ));
        assert!(matches!(
            Svf::new(0.0, 0.5, 1e-3, SvfDiscretization::Zoh),
            Err(SvfError::NotPositive { name: "wn_f", .. })
        ));
        assert!(matches!(
            Svf::new(100.0, f64::NAN, 1e-3, SvfDiscretization::Zoh),
            Err(SvfError::NotPositive { name: "zeta_f", .. })
        ));
        let msg = Svf::new(1000.0, 0.5, 0.01, SvfDiscretization::Zoh)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("pi/ts = 314.1"), "{msg}");
    }

    #[test]
    fn gains_reset_and_faults() {
        let f = Svf::from_gains(
            2.0 * 0.5 * 600.0,
            600.0 / (2.0 * 0.5),
            1e-3,
            SvfDiscretization::Zoh,
        )
        .unwrap();
        assert!((f.wn_rad_s() - 600.0).abs() < 1e-9 && (f.zeta() - 0.5).abs() < 1e-12);
        let (k1, k2) = f.gains();
        assert!((k1 - 600.0).abs() < 1e-9 && (k2 - 600.0).abs() < 1e-9);
        for m in METHODS {
            let mut f = paper(m);
            f.reset(2.5);
            for _ in 0..20 {
                let o = f.step(2.5);
                assert!(
                    (o.q - 2.5).abs() < 1e-12 && o.dq.abs() < 1e-9 && o.ddq.abs() < 1e-6,
                    "{m:?} {o:?}"
                );
            }
            let before = f.step(2.5);
            let held = f.step(f64::NAN);
            assert_eq!(held, before);
            assert_eq!(f.faults(), 1);
            assert!(f.step(2.5).q.is_finite());
        }
    }
}

#[cfg(test)]
mod euler_tests {
    use super::*;

    /// Near the filter frequency the naive Euler filter departs from H(jw) far more than ZOH or Tustin.
    #[test]
    fn euler_is_the_bad_example_near_wn_f() {
        let (wn, zeta, ts) = (200.0 * PI, 0.5, 1e-3);
        let rel_err = |m: SvfDiscretization, w: f64| {
            let g = Svf::new(wn, zeta, ts, m)
                .unwrap()
                .transfer()
                .q
                .frequency_response(w, ts);
            let (dr, di) = (wn * wn - w * w, 2.0 * zeta * wn * w);
            let den = dr * dr + di * di;
            let h = (wn * wn * dr / den, -wn * wn * di / den);
            ((g.0 - h.0).powi(2) + (g.1 - h.1).powi(2)).sqrt() / (h.0 * h.0 + h.1 * h.1).sqrt()
        };
        let w = wn;
        let (e_zoh, e_tus, e_eul) = (
            rel_err(SvfDiscretization::Zoh, w),
            rel_err(SvfDiscretization::Tustin, w),
            rel_err(SvfDiscretization::ForwardEuler, w),
        );
        assert!(
            e_eul > 2.0 * e_zoh && e_eul > 2.0 * e_tus,
            "zoh {e_zoh} tustin {e_tus} euler {e_eul}"
        );
    }
}
