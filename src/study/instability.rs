//! The instability criterion of the time-domain studies.
//!
//! Near the stability boundary the growth rate of the loop's oscillation tends to zero, so a sign test on
//! the amplitude at the end of a fixed-length run cannot resolve it. Instead, after the move:
//!
//! 1. the signal is joint 1's command `u` (V) after the move;
//! 2. it is cut into consecutive windows of at least [`Criterion::window_periods`] samples and
//!    [`Criterion::window_min_s`] seconds; the envelope of window `i` is the RMS of `u` about its
//!    least-squares quadratic there (which takes out the slow, well-damped position-loop transient, 10 Hz,
//!    and keeps the fast oscillation of the acceleration loop, whose period is a few sampling periods of
//!    delay), `a_i`, at the window's centre `t_i`;
//! 3. windows whose envelope is below the noise floor [`Criterion::floor_v`] (one D/A step: an oscillation
//!    smaller than that does not reach the plant) end the fit: the oscillation has died out;
//! 4. the rate `sigma` (1/s) is the least-squares slope of `ln a_i` against `t_i` over the windows kept.
//!    For `a e^(sigma t) sin(w t)` it is `sigma` exactly (up to the window's sampling of the sine: see the
//!    tests); for a loop it is the real part of the dominant closed-loop pole, `ln|z|/Ts`;
//! 5. the run is unstable if the fitted envelope at least doubles over the fitted span `T`
//!    (`sigma > ln 2 / T`: while the shaft moves slowly after the move, encoder quantization keeps a
//!    broadband chatter of a few tens of mV in the command whose envelope is flat, and a flat envelope's
//!    slope has no sign to trust; the threshold biases the boundary by less than the 2 % of the search,
//!    see the docs), if the D/A clipped after the move (a saturation limit cycle), if
//!    a command was not finite, or if the plant faulted; stable otherwise. A run whose envelope never rises
//!    above the floor after the move is stable with `sigma = -inf` (nothing oscillates).
//!
//! A small oscillation that comes back once the first one has died out (the envelope rises again above
//! [`RESTART_FACTOR`] floors: dry friction stopped the shaft, the integrators wound up, and it hunts around
//! the encoder count) is reported as `hunting`, not as instability: it is the quantization and friction
//! limit, not the delay's, and its amplitude stays a few D/A steps.
//!
//! The largest stable XR is then the zero crossing of `sigma(XR)`: bracketed, bisected, and refined by
//! one secant step between the bracket's two rates (see `xr_max`).

use serde::Serialize;

use super::lockstep::LoopRun;

/// The criterion's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Criterion {
    /// Samples per envelope window, at least.
    pub window_periods: usize,
    /// Envelope window, s, at least.
    pub window_min_s: f64,
    /// Noise floor of the envelope, V (RMS of the detrended command).
    pub floor_v: f64,
    /// Which joint's command.
    pub joint: usize,
}

/// How many floors the envelope must climb back above, once it has fallen below the floor, to count as a
/// restarted (limit-cycle) oscillation.
pub const RESTART_FACTOR: f64 = 4.0;

/// One D/A step of the 12-bit, +-10 V converter, V.
pub const DAC_LSB_V: f64 = 20.0 / 4096.0;

impl Default for Criterion {
    fn default() -> Self {
        Criterion {
            window_periods: 48,
            window_min_s: 4e-3,
            floor_v: DAC_LSB_V,
            joint: 0,
        }
    }
}

/// The envelope and its rate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Envelope {
    /// Window centres, s.
    pub t_s: Vec<f64>,
    /// Window envelopes (RMS), in the signal's unit.
    pub rms: Vec<f64>,
    /// Windows used in the fit (from the first).
    pub used: usize,
    /// Least-squares growth rate of the envelope, 1/s (negative: decaying; -inf: nothing above the floor).
    pub rate_per_s: f64,
    /// After falling below the floor, the envelope rose above [`RESTART_FACTOR`] floors again.
    pub restarted: bool,
    /// The rate above which the envelope counts as growing: `ln 2` over the fitted span, 1/s.
    pub threshold_per_s: f64,
}

/// Why a run was judged as it was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reason {
    /// The envelope decays, stays flat, or grows by less than twice over the fit (or nothing oscillates).
    Decays,
    /// The envelope grows.
    Grows,
    /// The D/A clipped after the move: a saturation limit cycle.
    Saturated,
    /// A command was not finite.
    NonFinite,
    /// The plant faulted.
    PlantFault,
}

/// The verdict on one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    /// Stable by the criterion.
    pub stable: bool,
    /// Why.
    pub reason: Reason,
    /// The envelope's rate, 1/s (None when the run faulted before it could be measured).
    pub rate_per_s: Option<f64>,
    /// The rate above which it counts as growing, 1/s.
    pub threshold_per_s: Option<f64>,
    /// A small oscillation came back after the first died out (friction and quantization hunting).
    pub hunting: bool,
}

/// The envelope of `x` (sampled every `ts_s`, first sample at `t0_s`), cut into windows of `window`
/// samples, each detrended by its least-squares quadratic, fitted while above `floor`.
pub fn envelope(x: &[f64], ts_s: f64, t0_s: f64, window: usize, floor: f64) -> Envelope {
    let window = window.max(4);
    let mut t_s = Vec::new();
    let mut rms = Vec::new();
    for (i, w) in x.chunks_exact(window).enumerate() {
        rms.push(detrended_rms(w));
        t_s.push(t0_s + ts_s * ((i * window) as f64 + 0.5 * (window - 1) as f64));
    }
    let used = rms.iter().take_while(|&&a| a > floor).count();
    let rate_per_s = match used {
        0 => f64::NEG_INFINITY,
        // one window above the floor, the next below it: at least that fast
        1 if rms.len() > 1 => (rms[1].max(f64::MIN_POSITIVE) / rms[0]).ln() / (t_s[1] - t_s[0]),
        1 => 0.0,
        n => slope(
            &t_s[..n],
            &rms[..n].iter().map(|a| a.ln()).collect::<Vec<_>>(),
        ),
    };
    let restarted = rms[used.min(rms.len())..]
        .iter()
        .any(|&a| a > RESTART_FACTOR * floor);
    let span = if used >= 2 {
        t_s[used - 1] - t_s[0]
    } else {
        ts_s * window as f64
    };
    Envelope {
        t_s,
        rms,
        used,
        rate_per_s,
        restarted,
        threshold_per_s: std::f64::consts::LN_2 / span,
    }
}

/// RMS of `w` about its least-squares quadratic in the sample index (what is left of a slow transient is
/// its third derivative times the window's length cubed; the fast oscillation passes whole).
fn detrended_rms(w: &[f64]) -> f64 {
    let n = w.len();
    // centred, scaled abscissa in [-1, 1] for conditioning
    let h = 0.5 * (n - 1) as f64;
    let xs: Vec<f64> = (0..n).map(|i| (i as f64 - h) / h).collect();
    let (mut s0, mut s1, mut s2, mut s3, mut s4) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut t0, mut t1, mut t2) = (0.0, 0.0, 0.0);
    for (&x, &y) in xs.iter().zip(w) {
        let x2 = x * x;
        s0 += 1.0;
        s1 += x;
        s2 += x2;
        s3 += x2 * x;
        s4 += x2 * x2;
        t0 += y;
        t1 += x * y;
        t2 += x2 * y;
    }
    let m = nalgebra::Matrix3::new(s0, s1, s2, s1, s2, s3, s2, s3, s4);
    let c = m
        .lu()
        .solve(&nalgebra::Vector3::new(t0, t1, t2))
        .unwrap_or_else(|| nalgebra::Vector3::new(t0 / s0, 0.0, 0.0));
    let ss: f64 = xs
        .iter()
        .zip(w)
        .map(|(&x, &y)| {
            let r = y - (c[0] + c[1] * x + c[2] * x * x);
            r * r
        })
        .sum();
    (ss / n as f64).sqrt()
}

/// Least-squares slope of `y` against `x`.
fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    sxy / sxx
}

impl Criterion {
    /// Joint `joint`'s command from `from_s` on, and the instant of its first sample.
    pub fn signal(&self, run: &LoopRun, from_s: f64) -> (Vec<f64>, f64) {
        let i = run.t_s.partition_point(|&t| t < from_s);
        let u = run.u_v[i..].iter().map(|u| u[self.joint]).collect();
        (u, run.t_s.get(i).copied().unwrap_or(from_s))
    }

    /// Samples per window at `ts_s`.
    pub fn window_samples(&self, ts_s: f64) -> usize {
        self.window_periods
            .max((self.window_min_s / ts_s).ceil() as usize)
    }

    /// The envelope of a run's command after `from_s`.
    pub fn envelope(&self, run: &LoopRun, from_s: f64) -> Envelope {
        let (u, t0) = self.signal(run, from_s);
        envelope(
            &u,
            run.ts_s,
            t0,
            self.window_samples(run.ts_s),
            self.floor_v,
        )
    }

    /// Judges a run after `from_s` (the end of the move).
    pub fn judge(&self, run: &LoopRun, from_s: f64) -> Verdict {
        if run.plant_fault.is_some() {
            return Verdict {
                stable: false,
                reason: Reason::PlantFault,
                rate_per_s: None,
                threshold_per_s: None,
                hunting: false,
            };
        }
        if run.non_finite > 0 {
            return Verdict {
                stable: false,
                reason: Reason::NonFinite,
                rate_per_s: None,
                threshold_per_s: None,
                hunting: false,
            };
        }
        let env = self.envelope(run, from_s);
        let rate = env.rate_per_s;
        if run.saturated_after(from_s) > 0 {
            return Verdict {
                stable: false,
                reason: Reason::Saturated,
                rate_per_s: rate.is_finite().then_some(rate),
                threshold_per_s: Some(env.threshold_per_s),
                hunting: false,
            };
        }
        let stable = rate <= env.threshold_per_s;
        Verdict {
            stable,
            reason: if stable {
                Reason::Decays
            } else {
                Reason::Grows
            },
            rate_per_s: Some(rate),
            threshold_per_s: Some(env.threshold_per_s),
            hunting: env.restarted,
        }
    }
}
