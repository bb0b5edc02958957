//! Stability margins of an open-loop frequency response: phase margin, gain margin, gain crossover and
//! delay margin, found on a log-spaced grid and refined by bisection.
//!
//! Conventions (negative feedback, `1 + L = 0` at the stability limit):
//! - a *gain crossover* is a frequency where `|L(jw)| = 1`; its phase margin is `180° + arg L` wrapped to
//!   (-180°, 180°]; its delay margin is `PM [rad] / w`, the pure delay that brings `L` onto -1 there;
//! - a *phase crossover* is a frequency where `L(jw)` is real and negative; its gain margin is `1/|L|`;
//! - with several crossovers the worst is reported: the smallest phase margin (and its crossover), the
//!   smallest delay margin over all gain crossovers, and the gain margin whose `|log GM|` is smallest
//!   (nearest to 1, from above or below).

use num_complex::Complex64;

/// One gain crossover `|L| = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainCrossing {
    /// Frequency (rad/s).
    pub w_rad_s: f64,
    /// Phase margin there (deg), in (-180, 180].
    pub phase_margin_deg: f64,
    /// Delay margin there, `PM/w` (s); negative when the phase margin is.
    pub delay_margin_s: f64,
}

/// One phase crossover (`L` real and negative).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseCrossing {
    /// Frequency (rad/s).
    pub w_rad_s: f64,
    /// Gain margin there, `1/|L|` (ratio, not dB).
    pub gain_margin: f64,
}

/// The margins of one loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Margins {
    /// Worst phase margin (deg); `None` when `|L|` never crosses 1 on the grid (infinite).
    pub phase_margin_deg: Option<f64>,
    /// Gain-crossover frequency of the worst phase margin (rad/s).
    pub crossover_rad_s: Option<f64>,
    /// Smallest delay margin over the gain crossovers (s); `None` when there is no crossover.
    pub delay_margin_s: Option<f64>,
    /// Gain margin nearest to 1 (ratio); `None` when the phase never reaches -180° (infinite).
    pub gain_margin: Option<f64>,
    /// Phase-crossover frequency of that gain margin (rad/s).
    pub phase_crossover_rad_s: Option<f64>,
    /// Every gain crossover found, by increasing frequency.
    pub gain_crossings: Vec<GainCrossing>,
    /// Every phase crossover found, by increasing frequency.
    pub phase_crossings: Vec<PhaseCrossing>,
}

impl Margins {
    /// Gain margin in dB (`None` when infinite).
    pub fn gain_margin_db(&self) -> Option<f64> {
        self.gain_margin.map(|g| 20.0 * g.log10())
    }
}

/// `n` log-spaced frequencies from `w_min` to `w_max` inclusive (rad/s).
pub fn log_grid(w_min: f64, w_max: f64, n: usize) -> Vec<f64> {
    let (a, b) = (w_min.ln(), w_max.ln());
    (0..n)
        .map(|i| (a + (b - a) * i as f64 / (n - 1) as f64).exp())
        .collect()
}

/// Bisection on `f` over `[lo, hi]` where `f(lo)` and `f(hi)` have opposite signs, in log frequency.
fn bisect(f: &dyn Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let mut flo = f(lo);
    for _ in 0..80 {
        let mid = (lo * hi).sqrt();
        let fm = f(mid);
        if fm == 0.0 {
            return mid;
        }
        if (fm < 0.0) == (flo < 0.0) {
            lo = mid;
            flo = fm;
        } else {
            hi = mid;
        }
        if hi / lo - 1.0 < 1e-14 {
            break;
        }
    }
    (lo * hi).sqrt()
}

/// Margins of the open-loop response `l(w)` over `[w_min, w_max]` (rad/s) with `n` grid points (at least 2).
/// For a sampled loop pass `w_max = pi/ts` (Nyquist): a response real and negative there counts as a
/// phase crossover.
pub fn margins(l: &dyn Fn(f64) -> Complex64, w_min: f64, w_max: f64, n: usize) -> Margins {
    let grid = log_grid(w_min, w_max, n.max(2));
    let values: Vec<Complex64> = grid.iter().map(|w| l(*w)).collect();
    let log_gain = |w: f64| l(w).norm().ln();
    let imag = |w: f64| {
        let v = l(w);
        v.im / v.norm()
    };
    let mut gain_crossings = Vec::new();
    let mut phase_crossings = Vec::new();
    let tol = 1e-12;
    for i in 0..grid.len() {
        let (w0, v0) = (grid[i], values[i]);
        if !(v0.re.is_finite() && v0.im.is_finite()) {
            continue;
        }
        // Points exactly on a crossing (e.g. Nyquist for a sampled loop).
        if (v0.norm() - 1.0).abs() < tol {
            gain_crossings.push(gain_crossing(w0, v0));
        }
        if v0.re < 0.0 && (v0.im / v0.norm()).abs() < tol {
            phase_crossings.push(PhaseCrossing {
                w_rad_s: w0,
                gain_margin: 1.0 / v0.norm(),
            });
        }
        if i + 1 == grid.len() {
            break;
        }
        let (w1, v1) = (grid[i + 1], values[i + 1]);
        if !(v1.re.is_finite() && v1.im.is_finite()) {
            continue;
        }
        let (g0, g1) = (v0.norm() - 1.0, v1.norm() - 1.0);
        if g0.abs() >= tol && g1.abs() >= tol && (g0 < 0.0) != (g1 < 0.0) {
            let w = bisect(&log_gain, w0, w1);
            gain_crossings.push(gain_crossing(w, l(w)));
        }
        let (i0, i1) = (v0.im / v0.norm(), v1.im / v1.norm());
        if i0.abs() >= tol && i1.abs() >= tol && (i0 < 0.0) != (i1 < 0.0) {
            let w = bisect(&imag, w0, w1);
            let v = l(w);
            if v.re < 0.0 {
                phase_crossings.push(PhaseCrossing {
                    w_rad_s: w,
                    gain_margin: 1.0 / v.norm(),
                });
            }
        }
    }
    let worst_pm = gain_crossings
        .iter()
        .min_by(|a, b| a.phase_margin_deg.total_cmp(&b.phase_margin_deg));
    let worst_dm = gain_crossings
        .iter()
        .map(|c| c.delay_margin_s)
        .min_by(f64::total_cmp);
    let worst_gm = phase_crossings.iter().min_by(|a, b| {
        a.gain_margin
            .ln()
            .abs()
            .total_cmp(&b.gain_margin.ln().abs())
    });
    Margins {
        phase_margin_deg: worst_pm.map(|c| c.phase_margin_deg),
        crossover_rad_s: worst_pm.map(|c| c.w_rad_s),
        delay_margin_s: worst_dm,
        gain_margin: worst_gm.map(|c| c.gain_margin),
        phase_crossover_rad_s: worst_gm.map(|c| c.w_rad_s),
        gain_crossings,
        phase_crossings,
    }
}

fn gain_crossing(w: f64, v: Complex64) -> GainCrossing {
    let mut pm = 180.0 + v.arg().to_degrees();
    if pm > 180.0 {
        pm -= 360.0;
    }
    GainCrossing {
        w_rad_s: w,
        phase_margin_deg: pm,
        delay_margin_s: pm.to_radians() / w,
    }
}

/// Phase of `values` in degrees, unwrapped along the sequence (continuous from the first value, whose
/// phase is taken in (-360°, 0°] so that lagging loops start negative).
pub fn unwrapped_phase_deg(values: &[Complex64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(values.len());
    let mut prev: Option<f64> = None;
    for v in values {
        let mut p = v.arg().to_degrees();
        match prev {
            None => {
                if p > 0.0 {
                    p -= 360.0;
                }
            }
            Some(q) => {
                while p - q > 180.0 {
                    p -= 360.0;
                }
                while p - q < -180.0 {
                    p += 360.0;
                }
            }
        }
        out.push(p);
        prev = Some(p);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::tf::Tf;

    #[test]
    fn integrator_has_crossover_k_and_90_degrees() {
        let k = 37.0;
        let l = Tf::s(&[k], &[0.0, 1.0]);
        let m = margins(&|w| l.freq(w), 1e-2, 1e6, 2000);
        assert!((m.crossover_rad_s.unwrap() - k).abs() < 1e-9 * k);
        assert!((m.phase_margin_deg.unwrap() - 90.0).abs() < 1e-9);
        assert_eq!(m.gain_margin, None);
    }

    #[test]
    fn unwrapping_is_continuous() {
        let l = Tf::s(&[1.0], &[1.0, 3.0, 3.0, 1.0]).with_delay(0.01);
        let g = log_grid(0.1, 1000.0, 3000);
        let v: Vec<_> = g.iter().map(|w| l.freq(*w)).collect();
        let p = unwrapped_phase_deg(&v);
        for (w, ph) in g.iter().zip(&p) {
            let want = -3.0 * w.atan().to_degrees() - (w * 0.01).to_degrees();
            assert!((ph - want).abs() < 1e-9, "{w}: {ph} vs {want}");
        }
    }
}
