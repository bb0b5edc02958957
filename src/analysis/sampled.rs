//! The joint loop sampled at `Ts`, as it runs: the plant (with its amplifier) seen through a zero-order
//! hold and the sampler, the PI discretized with the Tustin integrator of
//! `deltaloop_nodes::regulator::pi_tustin_coefficients`, and the state-variable filter discretized by
//! `deltaloop_nodes::svf::Svf::transfer()` (the same code the control loop runs: one source of truth).
//!
//! Assumptions:
//! - the command computed at sample `k` is applied at `k` through the ZOH (no extra computation delay),
//!   unless `delay_samples` > 0: then it is applied at `k + delay_samples` (`z^-N` in the loop, e.g. the
//!   pipelined three-board ring, where each board works on what it received one period earlier);
//! - an *ideal* measurement in the sampled loop means: `q[k]` sampled exactly, `dq[k] = (q[k] -
//!   q[k-1])/Ts` and `ddq[k] = (q[k] - 2 q[k-1] + q[k-2])/Ts^2` (backward differences of the samples);
//!   exact samples of the true derivatives are not a function of the `q` samples and would need the
//!   plant's states;
//! - the reference does not enter the margins or the poles.

use nalgebra::DMatrix;
use num_complex::Complex64;

use deltaloop_nodes::svf::{Biquad, Svf, SvfDiscretization};

use super::loops::{LoopConfig, LoopParts, Measure};
use super::margins::{margins, Margins};
use super::tf::{Domain, Tf};
use super::AnalysisError;

/// `A(s) M(s)` (or any strictly proper `g`) discretized exactly with a zero-order hold at `ts_s`:
/// `G(z) = C (zI - Phi)^{-1} Gamma` with `Phi = e^{A Ts}`, `Gamma = int_0^Ts e^{A t} dt B` for the
/// controllable canonical realization `(A, B, C)` of `g`. Computed in the delta operator
/// (`G = C (dI - Phi_d)^{-1} Gamma_d`, `Phi_d = (Phi - I)/Ts = A Psi`, `Gamma_d = Psi B`,
/// `Psi = (1/Ts) int_0^Ts e^{A t} dt`, from the exponential of `[A I; 0 0] Ts`), which keeps its digits
/// when `Ts` is short.
///
/// # Errors
/// [`AnalysisError::OutOfRange`] when `ts_s <= 0`, [`AnalysisError::BadParameter`] when `g` is not
/// strictly proper or not continuous.
pub fn zoh(g: &Tf, ts_s: f64) -> Result<Tf, AnalysisError> {
    deltaloop_number::OutOfRange::test(
        "ts_s = ",
        ts_s,
        "",
        deltaloop_number::Bound::FinitePositive,
        "",
    )?;
    if g.domain != Domain::Continuous || g.num.degree() >= g.den.degree() || g.delay_s != 0.0 {
        return Err(AnalysisError::BadParameter {
            name: "plant relative degree",
            value: g.den.degree() as f64 - g.num.degree() as f64,
            bound: ">= 1, continuous, without delay",
        });
    }
    let n = g.den.degree();
    let lead = g.den.leading();
    let a_c: Vec<f64> = g.den.coefficients().iter().map(|v| v / lead).collect();
    let b_c: Vec<f64> = g.num.coefficients().iter().map(|v| v / lead).collect();
    // Controllable canonical form: A = companion, B = e_n, C = numerator coefficients.
    let mut a = DMatrix::<f64>::zeros(n, n);
    for i in 0..n - 1 {
        a[(i, i + 1)] = 1.0;
    }
    for j in 0..n {
        a[(n - 1, j)] = -a_c[j];
    }
    let mut b = DMatrix::<f64>::zeros(n, 1);
    b[(n - 1, 0)] = 1.0;
    let c = DMatrix::from_fn(1, n, |_, j| b_c.get(j).copied().unwrap_or(0.0));
    // exp([A I; 0 0] Ts) = [Phi, int_0^Ts e^{At} dt; 0, I]
    let mut m = DMatrix::<f64>::zeros(2 * n, 2 * n);
    m.view_mut((0, 0), (n, n)).copy_from(&(&a * ts_s));
    for i in 0..n {
        m[(i, n + i)] = ts_s;
    }
    let e = m.exp();
    let psi = e.view((0, n), (n, n)).into_owned() / ts_s;
    let phi_d = &a * &psi;
    let gamma_d = &psi * &b;
    // Faddeev-LeVerrier: det(dI - Phi_d) = sum c_k d^k and adj(dI - Phi_d) = sum_{k=1..n} M_k d^{n-k}, so
    // the numerator C adj(dI - Phi_d) Gamma_d has the coefficient C M_k Gamma_d on d^{n-k}.
    let mut den = vec![0.0; n + 1];
    den[n] = 1.0;
    let mut num = vec![0.0; n];
    let identity = DMatrix::<f64>::identity(n, n);
    let mut mk = DMatrix::<f64>::zeros(n, n);
    for k in 1..=n {
        mk = &phi_d * &mk + &identity * den[n - k + 1];
        num[n - k] = (&c * &mk * &gamma_d)[(0, 0)];
        den[n - k] = -(&phi_d * &mk).trace() / k as f64;
    }
    Ok(Tf::delta(&num, &den, ts_s))
}

/// A [`Biquad`] `(b0 + b1 z^-1 + b2 z^-2)/(a0 + a1 z^-1 + a2 z^-2)` as a transfer function in `z`.
pub fn biquad_tf(b: &Biquad, ts_s: f64) -> Tf {
    Tf::z(&[b.b[2], b.b[1], b.b[0]], &[b.a[2], b.a[1], b.a[0]], ts_s)
}

/// The sampled loop's parts: ZOH plant (behind `delay_samples` samples of delay), Tustin PI, discretized
/// filter (`method`) or backward differences.
///
/// # Errors
/// Bad parameters, or a filter the nodes crate refuses ([`AnalysisError::Filter`]).
pub fn sampled_parts(
    cfg: &LoopConfig,
    ts_s: f64,
    method: SvfDiscretization,
    delay_samples: usize,
) -> Result<LoopParts, AnalysisError> {
    cfg.validate()?;
    let mut p = zoh(&cfg.plant.tf(), ts_s)?;
    // z^-1 = 1/(1 + Ts d), once per sample of delay
    for _ in 0..delay_samples {
        p = p.mul(&Tf::delta(&[1.0], &[1.0, ts_s], ts_s))?;
    }
    let (k, t) = cfg.controller.pi();
    let (b0, b1) = deltaloop_nodes::regulator::pi_tustin_coefficients(k, t, ts_s);
    // (b0 z + b1)/(z - 1) with z = 1 + Ts d: (b0 + b1 + b0 Ts d)/(Ts d)
    let c = Tf::delta(&[b0 + b1, b0 * ts_s], &[0.0, ts_s], ts_s);
    let filtered = match cfg.svf {
        Some(f) => {
            let svf = Svf::new(f.wn_rad_s, f.zeta, ts_s, method)
                .map_err(|e| AnalysisError::Filter(e.to_string()))?;
            let tr = svf.transfer();
            Some([
                biquad_tf(&tr.q, ts_s),
                biquad_tf(&tr.v, ts_s),
                biquad_tf(&tr.a, ts_s),
            ])
        }
        None => None,
    };
    let ideal = [
        Tf::z(&[1.0], &[1.0], ts_s),
        // (z - 1)/(Ts z)
        Tf::z(&[-1.0 / ts_s, 1.0 / ts_s], &[0.0, 1.0], ts_s),
        // (z - 1)^2/(Ts^2 z^2)
        Tf::z(
            &[
                1.0 / (ts_s * ts_s),
                -2.0 / (ts_s * ts_s),
                1.0 / (ts_s * ts_s),
            ],
            &[0.0, 0.0, 1.0],
            ts_s,
        ),
    ];
    let m = cfg.measurements;
    let pick = |which: Measure, i: usize| -> Result<Tf, AnalysisError> {
        match which {
            Measure::Ideal => Ok(ideal[i].clone()),
            Measure::Filtered => filtered
                .as_ref()
                .map(|f| f[i].clone())
                .ok_or(AnalysisError::FilterMissing),
        }
    };
    LoopParts::assemble(cfg, c, p, pick(m.q, 0)?, pick(m.dq, 1)?, pick(m.ddq, 2)?)
}

/// What the sampled analysis reports.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledReport {
    /// Sampling time (s).
    pub ts_s: f64,
    /// Margins of the sampled loop at the configuration's break point, frequencies up to Nyquist `pi/Ts`.
    pub margins: Margins,
    /// Closed-loop poles in `z`.
    pub poles: Vec<Complex64>,
    /// Largest pole modulus.
    pub max_pole_modulus: f64,
    /// All poles strictly inside the unit circle.
    pub stable: bool,
}

/// Margins and closed-loop poles of the loop sampled at `ts_s` with the filter discretized by `method`
/// and `delay_samples` samples between computing a command and applying it.
///
/// # Errors
/// As [`sampled_parts`].
pub fn analyse_sampled(
    cfg: &LoopConfig,
    ts_s: f64,
    method: SvfDiscretization,
    delay_samples: usize,
) -> Result<SampledReport, AnalysisError> {
    let parts = sampled_parts(cfg, ts_s, method, delay_samples)?;
    let l = parts.open_loop(cfg.break_point)?;
    let nyquist = std::f64::consts::PI / ts_s;
    let m = margins(&|w| l.freq(w), 1e-2, nyquist, 4000);
    let poles = parts.closed_loop_z_poles()?;
    let max_pole_modulus = poles.iter().map(|p| p.norm()).fold(0.0, f64::max);
    Ok(SampledReport {
        ts_s,
        margins: m,
        stable: max_pole_modulus < 1.0 && poles.iter().all(|p| p.re.is_finite()),
        max_pole_modulus,
        poles,
    })
}

/// Whether the sampled loop is stable (all closed-loop poles inside the unit circle).
///
/// # Errors
/// As [`sampled_parts`].
pub fn is_stable_sampled(
    cfg: &LoopConfig,
    ts_s: f64,
    method: SvfDiscretization,
    delay_samples: usize,
) -> Result<bool, AnalysisError> {
    let parts = sampled_parts(cfg, ts_s, method, delay_samples)?;
    Ok(parts.closed_loop_z_poles()?.iter().all(|p| p.norm() < 1.0))
}

/// The largest disturbance rejection factor `XR` of a P-P-PI design (eqs. 18-20, `TA = Tm`, through
/// `deltaloop_nodes::design::design_pppi`) whose loop sampled at `ts_s` is stable, with q measured
/// directly and dq, ddq from the filter `svf` discretized by `method`, no amplifier, `delay_samples`
/// samples of command delay. Scans `XR` upward by
/// factors of 1.25 from just above the design minimum `wn^2/km` up to `xr_max`, then bisects the first
/// stable/unstable bracket to a relative 1e-4. `None` when even the smallest `XR` is unstable; `xr_max`
/// when all scanned values are stable.
///
/// # Errors
/// Bad parameters ([`AnalysisError::BadParameter`]) or a filter the nodes crate refuses.
pub fn max_stable_xr(
    model: &deltaloop_nodes::design::MotorModel,
    spec: &deltaloop_nodes::design::DesignSpec,
    svf: super::loops::SvfParams,
    ts_s: f64,
    method: SvfDiscretization,
    delay_samples: usize,
    xr_max: f64,
) -> Result<Option<f64>, AnalysisError> {
    let stable_at = |xr: f64| -> Result<bool, AnalysisError> {
        let d = deltaloop_nodes::design::design_pppi(model, spec, xr, None)
            .map_err(|e| AnalysisError::Design(format!("XR = {xr}: {e}")))?;
        let cfg = LoopConfig {
            plant: super::loops::PlantModel {
                km: model.km,
                tm_s: model.tm_s,
                amp_tau_s: None,
            },
            controller: d.gains.into(),
            svf: Some(svf),
            measurements: super::loops::Measurements::PAPER,
            break_point: super::loops::BreakPoint::PlantInput,
        };
        is_stable_sampled(&cfg, ts_s, method, delay_samples)
    };
    let xr_min = spec.wn_rad_s * spec.wn_rad_s / model.km * 1.001;
    largest_passing(xr_min, xr_max, stable_at)
}

/// The largest value in `[start, cap]` for which `pass` holds, assuming it holds up to a bound and fails
/// beyond: scans upward by factors of 1.25 from `start` (capped at `cap`), then bisects the first
/// passing/failing bracket to a relative 1e-4. `None` when `start` already fails; `cap` when every scanned
/// value passes.
///
/// # Errors
/// The first error of `pass`.
pub fn largest_passing<E>(
    start: f64,
    cap: f64,
    pass: impl FnMut(f64) -> Result<bool, E>,
) -> Result<Option<f64>, E> {
    largest_passing_by(
        start,
        cap,
        |v| (v * 1.25).min(cap),
        |lo, hi| (hi / lo - 1.0 > 1e-4).then_some(0.5 * (lo + hi)),
        pass,
    )
}

/// The search of [`largest_passing`] over any ordered values: from `start`, step up by `grow` (which
/// stops at `cap`) while `pass` holds, then bisect the passing/failing bracket `(lo, hi)` at
/// `split(lo, hi)` until it says the bracket is narrow enough (`None`). `None` when `start` already
/// fails; the last value scanned when every one passes.
///
/// # Errors
/// The first error of `pass`.
pub fn largest_passing_by<T: Copy + PartialOrd, E>(
    start: T,
    cap: T,
    grow: impl Fn(T) -> T,
    split: impl Fn(T, T) -> Option<T>,
    mut pass: impl FnMut(T) -> Result<bool, E>,
) -> Result<Option<T>, E> {
    if !pass(start)? {
        return Ok(None);
    }
    let mut lo = start;
    let mut hi = None;
    while lo < cap {
        let next = grow(lo);
        if pass(next)? {
            lo = next;
        } else {
            hi = Some(next);
            break;
        }
    }
    let Some(mut hi) = hi else {
        return Ok(Some(lo));
    };
    while let Some(mid) = split(lo, hi) {
        if pass(mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Some(lo))
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_complex::Complex64;

    #[test]
    fn zoh_of_a_first_order_lag_is_the_closed_form() {
        // 1/(s + a) -> (1 - e^{-a Ts})/(a (z - e^{-a Ts}))
        let (a, ts) = (37.0, 0.001);
        let g = zoh(&Tf::s(&[1.0], &[a, 1.0]), ts).unwrap();
        let e = (-a * ts).exp();
        let want = Tf::z(&[(1.0 - e) / a], &[-e, 1.0], ts);
        for w in [1.0, 100.0, 2000.0, 3141.0] {
            let (x, y) = (g.freq(w), want.freq(w));
            assert!((x - y).norm() < 1e-12 * y.norm(), "{w}: {x} vs {y}");
        }
    }

    #[test]
    fn zoh_of_the_motor_is_the_closed_form() {
        // km/(s (1 + s Tm)) = K/(s (s + a)), K = km/Tm, a = 1/Tm:
        // G(z) = K/a^2 [(a Ts - 1 + e) z + (1 - e - a Ts e)] / ((z - 1)(z - e)), e = e^{-a Ts}
        let (km, tm, ts) = (4.03, 0.0172, 0.001);
        let g = zoh(&Tf::s(&[km], &[0.0, 1.0, tm]), ts).unwrap();
        let (k, a) = (km / tm, 1.0 / tm);
        let e = (-a * ts).exp();
        let num = [
            k / (a * a) * (1.0 - e - a * ts * e),
            k / (a * a) * (a * ts - 1.0 + e),
        ];
        let den = [e, -(1.0 + e), 1.0];
        let want = Tf::z(&num, &den, ts);
        for w in [0.5, 30.0, 500.0, 3000.0] {
            let (x, y) = (g.freq(w), want.freq(w));
            assert!((x - y).norm() < 1e-9 * y.norm(), "{w}: {x} vs {y}");
        }
    }

    #[test]
    fn zoh_of_a_double_integrator() {
        // 1/s^2 -> Ts^2 (z + 1)/(2 (z - 1)^2)
        let ts = 0.01;
        let g = zoh(&Tf::s(&[1.0], &[0.0, 0.0, 1.0]), ts).unwrap();
        for w in [0.01, 10.0, 300.0] {
            let z = Complex64::from_polar(1.0, w * ts);
            let want = ts * ts * (z + 1.0) / (2.0 * (z - 1.0) * (z - 1.0));
            assert!((g.freq(w) - want).norm() < 1e-10 * want.norm(), "{w}");
        }
        let mut p: Vec<f64> = g.z_poles().iter().map(|p| (p - 1.0).norm()).collect();
        p.sort_by(f64::total_cmp);
        assert!(p[1] < 1e-12, "two poles at z = 1");
    }

    #[test]
    fn zoh_refuses_improper_plants_and_bad_ts() {
        assert!(zoh(&Tf::s(&[1.0, 1.0], &[1.0, 1.0]), 0.001).is_err());
        assert!(zoh(&Tf::s(&[1.0], &[1.0, 1.0]), 0.0).is_err());
    }
}
