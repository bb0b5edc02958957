//! Rational transfer functions with real coefficients, in `s` (continuous time) or in `z` (sampled, with a
//! sampling time), with an optional pure delay kept apart as a phase term `e^{-s tau}`.
//!
//! Polynomials store their coefficients in ascending powers: `c[0] + c[1] x + c[2] x^2 + ...`.
//!
//! Sampled transfer functions are held in the *delta operator* `d = (z - 1)/Ts` rather than in `z`: at
//! short sampling times every pole of a sampled servo crowds towards `z = 1`, and a polynomial expanded in
//! `z` loses most of its digits there (at Ts = 10 us, eight poles within 0.01 of 1), while in `d` the poles
//! stay near the continuous ones (`d -> s` as `Ts -> 0`). [`Tf::z`] takes coefficients in `z` and converts
//! them; [`Tf::z_poles`] gives the poles back in `z` (`z = 1 + Ts d`).

use nalgebra::DMatrix;
use num_complex::Complex64;

use super::AnalysisError;

/// A polynomial with real coefficients, ascending powers (`c[0] + c[1] x + ...`), trailing zeros trimmed.
#[derive(Debug, Clone, PartialEq)]
pub struct Poly {
    c: Vec<f64>,
}

impl Poly {
    /// A polynomial from its coefficients in ascending powers; trailing exact zeros are dropped.
    pub fn new(coefficients: &[f64]) -> Self {
        let mut c = coefficients.to_vec();
        while c.len() > 1 && c[c.len() - 1] == 0.0 {
            c.pop();
        }
        if c.is_empty() {
            c.push(0.0);
        }
        Self { c }
    }

    /// The constant polynomial `k`.
    pub fn constant(k: f64) -> Self {
        Self::new(&[k])
    }

    /// The polynomial `x`.
    pub fn x() -> Self {
        Self::new(&[0.0, 1.0])
    }

    /// The real polynomial `lead * prod (x - r_i)`; complex roots must come in conjugate pairs (the
    /// imaginary part of the expanded coefficients is discarded).
    pub fn from_roots(roots: &[Complex64], lead: f64) -> Self {
        let mut c = vec![Complex64::new(lead, 0.0)];
        for r in roots {
            let mut next = vec![Complex64::new(0.0, 0.0); c.len() + 1];
            for (i, ci) in c.iter().enumerate() {
                next[i + 1] += ci;
                next[i] -= ci * r;
            }
            c = next;
        }
        Self::new(&c.iter().map(|v| v.re).collect::<Vec<_>>())
    }

    /// The coefficients, ascending powers.
    pub fn coefficients(&self) -> &[f64] {
        &self.c
    }

    /// The degree (0 for a constant, including the zero polynomial).
    pub fn degree(&self) -> usize {
        self.c.len() - 1
    }

    /// True for the zero polynomial.
    pub fn is_zero(&self) -> bool {
        self.c.iter().all(|v| *v == 0.0)
    }

    /// The coefficient of the highest power.
    pub fn leading(&self) -> f64 {
        self.c[self.c.len() - 1]
    }

    /// Value at a complex point (Horner).
    pub fn eval(&self, x: Complex64) -> Complex64 {
        self.c
            .iter()
            .rev()
            .fold(Complex64::new(0.0, 0.0), |acc, ci| acc * x + ci)
    }

    /// Value at a real point (Horner).
    pub fn eval_real(&self, x: f64) -> f64 {
        self.c.iter().rev().fold(0.0, |acc, ci| acc * x + ci)
    }

    /// Product of two polynomials.
    pub fn mul(&self, other: &Poly) -> Poly {
        let mut c = vec![0.0; self.c.len() + other.c.len() - 1];
        for (i, a) in self.c.iter().enumerate() {
            for (j, b) in other.c.iter().enumerate() {
                c[i + j] += a * b;
            }
        }
        Poly::new(&c)
    }

    /// Sum of two polynomials.
    pub fn add(&self, other: &Poly) -> Poly {
        let n = self.c.len().max(other.c.len());
        let c: Vec<f64> = (0..n)
            .map(|i| self.c.get(i).copied().unwrap_or(0.0) + other.c.get(i).copied().unwrap_or(0.0))
            .collect();
        Poly::new(&c)
    }

    /// The polynomial times a constant.
    pub fn scale(&self, k: f64) -> Poly {
        Poly::new(&self.c.iter().map(|v| v * k).collect::<Vec<_>>())
    }

    /// The roots, as the eigenvalues of the companion matrix (nalgebra's real Schur form). A constant has
    /// no roots.
    pub fn roots(&self) -> Vec<Complex64> {
        let n = self.degree();
        if n == 0 {
            return Vec::new();
        }
        // Roots at the origin are exact: strip them before the eigenvalue problem.
        let zeros_at_origin = self.c.iter().take_while(|v| **v == 0.0).count();
        let c = &self.c[zeros_at_origin..];
        let m = c.len() - 1;
        let mut roots = vec![Complex64::new(0.0, 0.0); zeros_at_origin];
        if m == 0 {
            return roots;
        }
        let lead = c[m];
        let mut companion = DMatrix::<f64>::zeros(m, m);
        for i in 1..m {
            companion[(i, i - 1)] = 1.0;
        }
        for i in 0..m {
            companion[(i, m - 1)] = -c[i] / lead;
        }
        roots.extend(companion.complex_eigenvalues().iter().copied());
        roots
    }

    /// The characteristic polynomial `det(x I - M)` of a square matrix (Faddeev-LeVerrier), ascending
    /// powers, monic.
    pub fn characteristic(m: &DMatrix<f64>) -> Poly {
        let n = m.nrows();
        let mut coeff = vec![0.0; n + 1];
        coeff[n] = 1.0;
        let mut mk = DMatrix::<f64>::zeros(n, n);
        let identity = DMatrix::<f64>::identity(n, n);
        for k in 1..=n {
            mk = m * &mk + &identity * coeff[n - k + 1];
            let am = m * &mk;
            coeff[n - k] = -am.trace() / k as f64;
        }
        Poly::new(&coeff)
    }
}

/// Where a transfer function lives: in `s`, or in `z` with its sampling time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Domain {
    /// Continuous time, variable `s`, evaluated at `s = j w`.
    Continuous,
    /// Sampled, variable `d = (z - 1)/Ts` (delta operator), evaluated at `d = (e^{j w Ts} - 1)/Ts`.
    Discrete {
        /// Sampling time (s).
        ts_s: f64,
    },
}

/// A rational transfer function `num(x)/den(x) * e^{-s delay_s}` in `s` or `z`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tf {
    /// Numerator polynomial.
    pub num: Poly,
    /// Denominator polynomial.
    pub den: Poly,
    /// Continuous or sampled.
    pub domain: Domain,
    /// Pure delay (s), applied as the phase term `e^{-j w delay_s}` on evaluation (0 for none).
    pub delay_s: f64,
}

impl Tf {
    /// A continuous-time transfer function from coefficient lists (ascending powers of `s`).
    pub fn s(num: &[f64], den: &[f64]) -> Self {
        Self::from_polys(Poly::new(num), Poly::new(den), Domain::Continuous)
    }

    /// A sampled transfer function from coefficient lists (ascending powers of `z`) and the sampling time
    /// (s); stored in the delta operator.
    pub fn z(num: &[f64], den: &[f64], ts_s: f64) -> Self {
        Self::from_polys(
            z_to_delta(&Poly::new(num), ts_s),
            z_to_delta(&Poly::new(den), ts_s),
            Domain::Discrete { ts_s },
        )
    }

    /// A sampled transfer function from coefficient lists in ascending powers of `d = (z - 1)/Ts`.
    pub fn delta(num: &[f64], den: &[f64], ts_s: f64) -> Self {
        Self::from_polys(Poly::new(num), Poly::new(den), Domain::Discrete { ts_s })
    }

    /// A transfer function from its polynomials.
    pub fn from_polys(num: Poly, den: Poly, domain: Domain) -> Self {
        Self {
            num,
            den,
            domain,
            delay_s: 0.0,
        }
    }

    /// The constant gain `k` in a domain.
    pub fn gain(k: f64, domain: Domain) -> Self {
        Self::from_polys(Poly::constant(k), Poly::constant(1.0), domain)
    }

    /// This transfer function with a pure delay `e^{-s tau_s}` added (s).
    pub fn with_delay(mut self, tau_s: f64) -> Self {
        self.delay_s += tau_s;
        self
    }

    fn same_domain(&self, other: &Tf) -> Result<(), AnalysisError> {
        if self.domain == other.domain {
            Ok(())
        } else {
            Err(AnalysisError::DomainMismatch)
        }
    }

    /// Series connection `self * other`.
    pub fn mul(&self, other: &Tf) -> Result<Tf, AnalysisError> {
        self.same_domain(other)?;
        Ok(Tf {
            num: self.num.mul(&other.num),
            den: self.den.mul(&other.den),
            domain: self.domain,
            delay_s: self.delay_s + other.delay_s,
        })
    }

    /// The transfer function times a constant.
    pub fn scale(&self, k: f64) -> Tf {
        Tf {
            num: self.num.scale(k),
            ..self.clone()
        }
    }

    /// Parallel connection `self + other`. Terms with the same denominator (up to a constant factor) keep
    /// it once, so that the outputs of one filter summed together do not duplicate its poles. Both terms
    /// must carry the same delay.
    pub fn add(&self, other: &Tf) -> Result<Tf, AnalysisError> {
        self.same_domain(other)?;
        if self.delay_s != other.delay_s {
            return Err(AnalysisError::DelayInSum {
                left_s: self.delay_s,
                right_s: other.delay_s,
            });
        }
        if let Some(ratio) = proportional(&other.den, &self.den) {
            // other.den = ratio * self.den
            return Ok(Tf {
                num: self.num.add(&other.num.scale(1.0 / ratio)),
                den: self.den.clone(),
                domain: self.domain,
                delay_s: self.delay_s,
            });
        }
        Ok(Tf {
            num: self.num.mul(&other.den).add(&other.num.mul(&self.den)),
            den: self.den.mul(&other.den),
            domain: self.domain,
            delay_s: self.delay_s,
        })
    }

    /// Negative-feedback connection `self / (1 + self * feedback)` (delays not allowed: the result would
    /// not be rational).
    pub fn feedback(&self, feedback: &Tf) -> Result<Tf, AnalysisError> {
        self.same_domain(feedback)?;
        if self.delay_s != 0.0 || feedback.delay_s != 0.0 {
            return Err(AnalysisError::DelayInFeedback);
        }
        let num = self.num.mul(&feedback.den);
        let den = self
            .den
            .mul(&feedback.den)
            .add(&self.num.mul(&feedback.num));
        Ok(Tf::from_polys(num, den, self.domain))
    }

    /// Value at the complex point `x` of the variable (`s` or `z`), without the delay term.
    pub fn eval_rational(&self, x: Complex64) -> Complex64 {
        self.num.eval(x) / self.den.eval(x)
    }

    /// Frequency response at `w_rad_s`: `s = j w` or `z = e^{j w ts}`, times `e^{-j w delay}`.
    pub fn freq(&self, w_rad_s: f64) -> Complex64 {
        let x = match self.domain {
            Domain::Continuous => Complex64::new(0.0, w_rad_s),
            // (e^{j w Ts} - 1)/Ts = (2j/Ts) sin(w Ts/2) e^{j w Ts/2}, without cancellation
            Domain::Discrete { ts_s } => {
                let h = 0.5 * w_rad_s * ts_s;
                Complex64::new(0.0, 2.0 * h.sin() / ts_s) * Complex64::from_polar(1.0, h)
            }
        };
        let r = self.eval_rational(x);
        if self.delay_s == 0.0 {
            r
        } else {
            r * Complex64::from_polar(1.0, -w_rad_s * self.delay_s)
        }
    }

    /// Poles: roots of the denominator.
    pub fn poles(&self) -> Vec<Complex64> {
        self.den.roots()
    }

    /// Zeros: roots of the numerator.
    pub fn zeros(&self) -> Vec<Complex64> {
        self.num.roots()
    }

    /// Poles of the unity negative-feedback loop closed around `self` as an open-loop transfer function:
    /// roots of `den + num` (the delay, if any, is ignored: a rational closed loop needs none).
    pub fn closed_loop_poles(&self) -> Vec<Complex64> {
        self.den.add(&self.num).roots()
    }

    /// Poles as points of the `z` plane (`z = 1 + Ts d` for a sampled transfer function; the `s`-plane
    /// poles for a continuous one).
    pub fn z_poles(&self) -> Vec<Complex64> {
        to_z(self.poles(), self.domain)
    }

    /// [`Tf::closed_loop_poles`] as points of the `z` plane for a sampled transfer function.
    pub fn closed_loop_z_poles(&self) -> Vec<Complex64> {
        to_z(self.closed_loop_poles(), self.domain)
    }
}

fn to_z(p: Vec<Complex64>, domain: Domain) -> Vec<Complex64> {
    match domain {
        Domain::Continuous => p,
        Domain::Discrete { ts_s } => p.into_iter().map(|d| 1.0 + d * ts_s).collect(),
    }
}

/// `p(z)` rewritten in `d = (z - 1)/Ts`: `p(1 + Ts d)`.
pub fn z_to_delta(p: &Poly, ts_s: f64) -> Poly {
    let z = Poly::new(&[1.0, ts_s]);
    p.coefficients()
        .iter()
        .rev()
        .fold(Poly::constant(0.0), |acc, c| {
            acc.mul(&z).add(&Poly::constant(*c))
        })
}

/// `Some(r)` when `a = r * b` to rounding (same degree), else `None`.
fn proportional(a: &Poly, b: &Poly) -> Option<f64> {
    if a.degree() != b.degree() || b.is_zero() {
        return None;
    }
    let r = a.leading() / b.leading();
    let scale = a.c.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let same =
        a.c.iter()
            .zip(&b.c)
            .all(|(x, y)| (x - r * y).abs() <= 1e-12 * scale);
    same.then_some(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roots_of_a_known_cubic() {
        // (x - 1)(x + 2)(x - 3) = x^3 - 2x^2 - 5x + 6
        let p = Poly::new(&[6.0, -5.0, -2.0, 1.0]);
        let mut r: Vec<f64> = p.roots().iter().map(|z| z.re).collect();
        r.sort_by(|a, b| a.partial_cmp(b).unwrap());
        for (got, want) in r.iter().zip([-2.0, 1.0, 3.0]) {
            assert!((got - want).abs() < 1e-10, "{got} vs {want}");
        }
        let back = Poly::from_roots(&p.roots(), 1.0);
        for (a, b) in back.coefficients().iter().zip(p.coefficients()) {
            assert!((a - b).abs() < 1e-9);
        }
    }

    #[test]
    fn complex_roots_and_roots_at_origin() {
        // x^2 (x^2 + 2x + 5): roots 0, 0, -1 +- 2j
        let p = Poly::new(&[0.0, 0.0, 5.0, 2.0, 1.0]);
        let r = p.roots();
        assert_eq!(r.len(), 4);
        assert_eq!(r.iter().filter(|z| z.norm() == 0.0).count(), 2);
        assert!(r
            .iter()
            .any(|z| (z - Complex64::new(-1.0, 2.0)).norm() < 1e-12));
    }

    #[test]
    fn characteristic_polynomial_matches_eigenvalues() {
        let m = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, -6.0, -11.0, -6.0]);
        let p = Poly::characteristic(&m);
        for (a, b) in p.coefficients().iter().zip([6.0, 11.0, 6.0, 1.0]) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn first_order_lag_gain_and_phase() {
        // 1/(1 + s T): |G| = 1/sqrt(1 + (wT)^2), arg G = -atan(wT)
        let t = 0.005;
        let g = Tf::s(&[1.0], &[1.0, t]);
        for w in [1.0, 200.0, 1000.0, 1e5] {
            let v = g.freq(w);
            assert!((v.norm() - 1.0 / (1.0 + (w * t).powi(2)).sqrt()).abs() < 1e-14);
            assert!((v.arg() + (w * t).atan()).abs() < 1e-14);
        }
    }

    #[test]
    fn pure_delay_phase_is_minus_w_tau() {
        let g = Tf::gain(1.0, Domain::Continuous).with_delay(0.00123);
        for w in [10.0, 511.0, 2000.0] {
            let v = g.freq(w);
            assert!((v.norm() - 1.0).abs() < 1e-14);
            let want = Complex64::from_polar(1.0, -w * 0.00123);
            assert!((v - want).norm() < 1e-14);
        }
    }

    #[test]
    fn feedback_and_sum_agree_with_pointwise_algebra() {
        let g = Tf::s(&[3.0, 1.0], &[0.0, 2.0, 1.0, 0.1]);
        let h = Tf::s(&[1.0], &[1.0, 0.01]);
        let cl = g.feedback(&h).unwrap();
        let sum = g.add(&h).unwrap();
        for w in [0.3, 7.0, 90.0] {
            let (gv, hv) = (g.freq(w), h.freq(w));
            assert!((cl.freq(w) - gv / (1.0 + gv * hv)).norm() < 1e-12 * gv.norm());
            assert!((sum.freq(w) - (gv + hv)).norm() < 1e-12 * (gv + hv).norm());
        }
    }

    #[test]
    fn sum_over_a_shared_denominator_keeps_it_once() {
        let d = [4.0, 2.0, 1.0];
        let a = Tf::s(&[4.0], &d);
        let b = Tf::s(&[0.0, 4.0], &d);
        let s = a.add(&b).unwrap();
        assert_eq!(s.den.degree(), 2);
        assert!(a.add(&Tf::z(&[1.0], &[1.0], 0.001)).is_err());
    }

    #[test]
    fn z_and_delta_forms_agree() {
        // (z - 0.5)/(z^2 - 1.2 z + 0.52) evaluated directly in z and through the delta form
        let ts = 0.001;
        let g = Tf::z(&[-0.5, 1.0], &[0.52, -1.2, 1.0], ts);
        for w in [1.0, 700.0, 3141.0] {
            let z = Complex64::from_polar(1.0, w * ts);
            let want = (z - 0.5) / (z * z - 1.2 * z + 0.52);
            assert!((g.freq(w) - want).norm() < 1e-12 * want.norm());
        }
        let mut p: Vec<f64> = g.z_poles().iter().map(|p| p.norm()).collect();
        p.sort_by(f64::total_cmp);
        assert!((p[0] - 0.52f64.sqrt()).abs() < 1e-12 && (p[1] - 0.52f64.sqrt()).abs() < 1e-12);
    }
}
