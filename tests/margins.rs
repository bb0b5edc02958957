//! Frequency analysis and sampled-loop stability (paper Fig. 5, section IV), checked against closed forms,
//! the paper's printed numbers, an independent time-domain simulation, and through the CLI.

mod common;

use std::f64::consts::PI;
use std::process::Command;

use num_complex::Complex64;

use deltaloop::analysis::loops::{
    BreakPoint, Controller, LoopConfig, LoopParts, Measurements, PlantModel, SvfParams,
};
use deltaloop::analysis::margins::margins;
use deltaloop::analysis::sampled::{analyse_sampled, zoh};
use deltaloop::analysis::tf::Tf;
use deltaloop::paper::number;
use deltaloop_nodes::design::{design_ppi, design_pppi, DesignSpec, MotorModel};
use deltaloop_nodes::svf::{Svf, SvfDiscretization};

fn m_of(l: &Tf) -> deltaloop::analysis::margins::Margins {
    margins(&|w| l.freq(w), 1e-2, 1e6, 4000)
}

fn paper_model() -> MotorModel {
    MotorModel {
        km: number("section_iv.motor.km").unwrap(),
        tm_s: number("section_iv.motor.tm_s").unwrap(),
    }
}

fn paper_pppi() -> Controller {
    Controller::Pppi {
        kp: number("section_iv.design.pppi.kp").unwrap(),
        kv: number("section_iv.design.pppi.kv").unwrap(),
        ka: number("section_iv.design.pppi.ka").unwrap(),
        ta_s: number("section_iv.design.pppi.ta_s").unwrap(),
    }
}

fn paper_svf() -> SvfParams {
    SvfParams {
        wn_rad_s: number("section_iv.design.svf.wn_rad_s").unwrap(),
        zeta: number("section_iv.design.svf.zeta").unwrap(),
    }
}

/// The configuration that reproduces Fig. 5: paper gains, amplifier in, q from the encoder, dq and ddq
/// from the filter, loop opened at the plant input.
fn fig5_config(with_filter: bool) -> LoopConfig {
    let m = paper_model();
    LoopConfig {
        plant: PlantModel {
            km: m.km,
            tm_s: m.tm_s,
            amp_tau_s: number("section_iv.motor.amplifier_tau_s"),
        },
        controller: paper_pppi(),
        svf: with_filter.then(paper_svf),
        measurements: if with_filter {
            Measurements::PAPER
        } else {
            Measurements::IDEAL
        },
        break_point: BreakPoint::PlantInput,
    }
}

#[test]
fn integrator_k_over_s_crosses_at_k_with_90_degrees_and_infinite_gain_margin() {
    for k in [0.5, 24.3, 1000.0] {
        let m = m_of(&Tf::s(&[k], &[0.0, 1.0]));
        assert!((m.crossover_rad_s.unwrap() - k).abs() < 1e-9 * k);
        assert!((m.phase_margin_deg.unwrap() - 90.0).abs() < 1e-9);
        assert_eq!(m.gain_margin, None);
        assert!((m.delay_margin_s.unwrap() - PI / (2.0 * k)).abs() < 1e-9 / k);
    }
}

#[test]
fn k_over_s_one_plus_st_matches_the_closed_form() {
    // |L(jw)| = 1  <=>  T^2 w^4 + w^2 - K^2 = 0;  PM = 90° - atan(w_c T)
    for (k, t) in [(10.0_f64, 0.1_f64), (234.0, 0.0172), (5.0, 2.0)] {
        let wc = ((-1.0 + (1.0 + 4.0 * k * k * t * t).sqrt()) / (2.0 * t * t)).sqrt();
        let pm = 90.0 - (wc * t).atan().to_degrees();
        let m = m_of(&Tf::s(&[k], &[0.0, 1.0, t]));
        assert!(
            (m.crossover_rad_s.unwrap() - wc).abs() < 1e-9 * wc,
            "{k} {t}"
        );
        assert!((m.phase_margin_deg.unwrap() - pm).abs() < 1e-7, "{k} {t}");
        assert_eq!(m.gain_margin, None, "phase stays above -180°");
    }
}

#[test]
fn third_order_gain_margin_matches_the_closed_form() {
    // K/(s+1)^3: phase -180° at w = sqrt(3), |L| = K/8 there, GM = 8/K.
    let k = 2.0;
    let m = m_of(&Tf::s(&[k], &[1.0, 3.0, 3.0, 1.0]));
    assert!((m.phase_crossover_rad_s.unwrap() - 3f64.sqrt()).abs() < 1e-9);
    assert!((m.gain_margin.unwrap() - 8.0 / k).abs() < 1e-9);
}

#[test]
fn delay_margin_of_k_over_s_is_the_stability_boundary_pi_over_2k() {
    let k = 24.3;
    let tau = PI / (2.0 * k);
    let dm = m_of(&Tf::s(&[k], &[0.0, 1.0])).delay_margin_s.unwrap();
    assert!((dm - tau).abs() < 1e-12);
    // At tau the characteristic equation s + K e^{-s tau} = 0 has the root s = jK (the boundary) ...
    let s = Complex64::new(0.0, k);
    assert!((s + k * (-s * tau).exp()).norm() < 1e-12);
    // ... and the loop with that delay has zero phase margin; a bit less delay leaves a positive one.
    let at = m_of(&Tf::s(&[k], &[0.0, 1.0]).with_delay(tau));
    assert!(at.phase_margin_deg.unwrap().abs() < 1e-9);
    let below = m_of(&Tf::s(&[k], &[0.0, 1.0]).with_delay(0.9 * tau));
    assert!(below.phase_margin_deg.unwrap() > 0.0);
}

#[test]
fn zoh_of_one_over_s_plus_a_is_the_closed_form() {
    let (a, ts) = (200.0, 0.001);
    let g = zoh(&Tf::s(&[1.0], &[a, 1.0]), ts).unwrap();
    let e = (-a * ts).exp();
    for w in [3.0, 300.0, 3000.0] {
        let z = Complex64::from_polar(1.0, w * ts);
        let want = (1.0 - e) / a / (z - e);
        assert!((g.freq(w) - want).norm() < 1e-12 * want.norm());
    }
}

#[test]
fn paper_fig5_phase_margin_36_deg_and_time_lag_1_23_ms() {
    let want_pm = number("section_iv.frequency_analysis.phase_margin_deg").unwrap();
    let want_lag = number("section_iv.frequency_analysis.max_time_lag_s").unwrap();
    let parts = LoopParts::continuous(&fig5_config(true)).unwrap();
    let m = m_of(&parts.plant_input_loop().unwrap());
    let pm = m.phase_margin_deg.unwrap();
    let dm = m.delay_margin_s.unwrap();
    assert!((pm - want_pm).abs() < 1.5, "PM {pm}");
    assert!((dm - want_lag).abs() < 0.05e-3, "delay margin {dm}");
    // the crossover the two printed numbers imply, PM/lag = 511 rad/s
    let wc = m.crossover_rad_s.unwrap();
    assert!(
        (wc - want_pm.to_radians() / want_lag).abs() < 15.0,
        "wc {wc}"
    );
    // Without the filter the margins are larger (and the closed loops agree below 34 rad/s).
    let ideal = LoopParts::continuous(&fig5_config(false)).unwrap();
    let mi = m_of(&ideal.plant_input_loop().unwrap());
    assert!(mi.phase_margin_deg.unwrap() > pm + 30.0);
    assert!(mi.delay_margin_s.unwrap() > 2.0 * dm);
    assert!(mi.gain_margin.is_none() && m.gain_margin.unwrap() > 1.0);
    let (tf, ti) = (parts.closed_loop().unwrap(), ideal.closed_loop().unwrap());
    for w in [1.0, 10.0, 34.0] {
        let (a, b) = (tf.freq(w), ti.freq(w));
        let db = 20.0 * (a.norm() / b.norm()).log10();
        let deg = (a / b).arg().to_degrees();
        println!("w {w}: {db:.3} dB, {deg:.3} deg");
        assert!(
            db.abs() < 0.5 && deg.abs() < 5.0,
            "closed loops differ at {w}: {db} dB {deg} deg"
        );
    }
}

#[test]
fn nominal_closed_loops_equal_eqs_8_and_14() {
    let model = paper_model();
    let spec = DesignSpec {
        wn_rad_s: number("section_iv.design.wn_rad_s").unwrap(),
        zeta: number("section_iv.design.zeta").unwrap(),
    };
    let plant = PlantModel {
        km: model.km,
        tm_s: model.tm_s,
        amp_tau_s: None,
    };
    let ppi = design_ppi(&model, &spec).unwrap().gains;
    let pppi = design_pppi(&model, &spec, 1000.0, None).unwrap().gains;
    let km = model.km;
    for (controller, eq) in [
        (
            Controller::from(ppi),
            // (8): 1/(1 + s/Kp + s^2/(km Kp Kv))
            Box::new(move |s: Complex64| 1.0 / (1.0 + s / ppi.kp + s * s / (km * ppi.kp * ppi.kv)))
                as Box<dyn Fn(Complex64) -> Complex64>,
        ),
        (
            Controller::from(pppi),
            // (14): 1/(1 + s/Kp + s^2 (1 + km KA)/(km Kp Kv KA))
            Box::new(move |s: Complex64| {
                1.0 / (1.0
                    + s / pppi.kp
                    + s * s * (1.0 + km * pppi.ka) / (km * pppi.kp * pppi.kv * pppi.ka))
            }),
        ),
    ] {
        let cfg = LoopConfig {
            plant,
            controller,
            svf: None,
            measurements: Measurements::IDEAL,
            break_point: BreakPoint::PlantInput,
        };
        let t = LoopParts::continuous(&cfg).unwrap().closed_loop().unwrap();
        for w in [0.1, 5.0, 34.0, 300.0, 5000.0] {
            let (got, want) = (t.freq(w), eq(Complex64::new(0.0, w)));
            assert!(
                (got - want).norm() < 1e-9 * want.norm(),
                "{w}: {got} vs {want}"
            );
        }
    }
}

#[test]
fn sampled_loop_converges_to_the_continuous_one_as_ts_shrinks() {
    let cfg = fig5_config(true);
    let cont = m_of(
        &LoopParts::continuous(&cfg)
            .unwrap()
            .plant_input_loop()
            .unwrap(),
    );
    let r = analyse_sampled(&cfg, 1e-5, SvfDiscretization::Tustin, 0).unwrap();
    let (pc, ps) = (
        cont.phase_margin_deg.unwrap(),
        r.margins.phase_margin_deg.unwrap(),
    );
    // the ZOH adds about w Ts/2 of lag: 0.15° here
    assert!((pc - ps).abs() < 0.5, "{pc} vs {ps}");
    assert!(r.stable);
}

/// The sampled loop simulated in the time domain, independently of the transfer-function algebra: the
/// plant integrated by RK4 between samples with the command held, the filter stepped by `Svf::step`, the
/// Tustin PI written out. Returns |q| per sample.
fn simulate(cfg: &LoopConfig, ts: f64, method: SvfDiscretization, n: usize) -> Vec<f64> {
    let (km, tm, tau) = (cfg.plant.km, cfg.plant.tm_s, cfg.plant.amp_tau_s.unwrap());
    let Controller::Pppi { kp, kv, ka, ta_s } = cfg.controller else {
        panic!("P-P-PI only")
    };
    let f = cfg.svf.unwrap();
    let mut svf = Svf::new(f.wn_rad_s, f.zeta, ts, method).unwrap();
    let (b0, b1) = (ka * (ta_s + ts / 2.0), ka * (ts / 2.0 - ta_s));
    // state: q, dq, amplifier output x; tm dq' = km x - dq; tau x' = u - x
    let mut x = [1e-3, 0.0, 0.0];
    let (mut u, mut e_prev) = (0.0, 0.0);
    let mut out = Vec::with_capacity(n);
    let sub = 40;
    let h = ts / sub as f64;
    for _ in 0..n {
        let y = svf.step(x[0]);
        let e = kv * kp * (0.0 - x[0]) - kv * y.dq - y.ddq;
        u += b0 * e + b1 * e_prev;
        e_prev = e;
        let d = |s: [f64; 3]| [s[1], (km * s[2] - s[1]) / tm, (u - s[2]) / tau];
        for _ in 0..sub {
            let k1 = d(x);
            let k2 = d([0, 1, 2].map(|i| x[i] + 0.5 * h * k1[i]));
            let k3 = d([0, 1, 2].map(|i| x[i] + 0.5 * h * k2[i]));
            let k4 = d([0, 1, 2].map(|i| x[i] + h * k3[i]));
            x = [0, 1, 2].map(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        }
        out.push(x[0].abs());
    }
    out
}

fn peak(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

#[test]
fn sampled_pole_modulus_matches_a_time_domain_simulation() {
    let cfg = fig5_config(true);
    let ts = number("section_iv.design.ts_s").unwrap();
    for method in [SvfDiscretization::Tustin, SvfDiscretization::Zoh] {
        let r = analyse_sampled(&cfg, ts, method, 0).unwrap();
        let q = simulate(&cfg, ts, method, 700);
        // envelope decay/growth per sample between two windows 300 samples apart
        let rate = (peak(&q[600..700]) / peak(&q[300..400])).powf(1.0 / 300.0);
        assert!(
            (rate - r.max_pole_modulus).abs() < 2e-3,
            "{method:?}: simulated {rate}, poles {}",
            r.max_pole_modulus
        );
        assert_eq!(rate < 1.0, r.stable, "{method:?}");
    }
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_deltaloop"))
}

const PAPER_ARGS: [&str; 17] = [
    "margins",
    "--scheme",
    "pppi",
    "--km",
    "4.03",
    "--tm",
    "0.0172",
    "--kp",
    "24.3",
    "--kv",
    "68.6",
    "--ka",
    "0.6",
    "--ta",
    "0.017",
    "--amp-tau",
    "0.005",
];

/// The paper's arguments with one flag's value replaced.
fn with_value(flag: &str, value: &'static str) -> Vec<&'static str> {
    let mut args = PAPER_ARGS.to_vec();
    let i = args
        .iter()
        .position(|a| *a == flag)
        .expect("a flag of PAPER_ARGS");
    args[i + 1] = value;
    args
}

fn run_json(extra: &[&str]) -> serde_json::Value {
    let out = common::output_ok(
        bin()
            .args(PAPER_ARGS)
            .args(extra)
            .args(["--json", "--no-plots"]),
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn cli_json_reports_the_paper_margins() {
    let v = run_json(&["--svf-wn", "628.3185307179587", "--svf-zeta", "0.5"]);
    for key in [
        "phase_margin_deg",
        "gain_margin",
        "crossover_rad_s",
        "delay_margin_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert!((v["phase_margin_deg"].as_f64().unwrap() - 36.0).abs() < 1.5);
    assert!((v["delay_margin_s"].as_f64().unwrap() - 1.23e-3).abs() < 0.05e-3);
    assert!(v["gain_margin"].as_f64().unwrap() > 1.0);
    assert!(v.get("stable").is_none(), "stable only with --ts");
    let ideal = run_json(&[]);
    assert!(
        ideal["gain_margin"].is_null(),
        "infinite gain margin is null"
    );
    assert!(ideal["phase_margin_deg"].as_f64().unwrap() > 90.0);
}

#[test]
fn cli_sampled_loop_at_1ms_is_stable_with_the_default_filter_and_unstable_with_a_big_gain() {
    let v = run_json(&["--svf-wn", "628.3185307179587", "--ts", "0.001"]);
    assert_eq!(v["stable"], serde_json::Value::Bool(true));
    let rho = v["max_pole_modulus"].as_f64().unwrap();
    assert!(rho < 1.0 && rho > 0.9, "{rho}");
    assert!(v["phase_margin_deg"].as_f64().unwrap() > 0.0);
    // ten times KA: far past the limit
    let out = bin()
        .args(with_value("--ka", "6"))
        .args(["--svf-wn", "628.3185307179587", "--ts", "0.001"])
        .args(["--json", "--no-plots"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["stable"], serde_json::Value::Bool(false));
    assert!(v["max_pole_modulus"].as_f64().unwrap() > 1.0);
}

#[test]
fn cli_bad_values_fail_naming_the_value() {
    let cases: [(Vec<&str>, &str); 5] = [
        (with_value("--km", "-2.5"), "-2.5"),
        (with_value("--km", "abc"), "abc"),
        (with_value("--ka", "0"), "ka = 0"),
        (vec!["--ts", "-0.001"], "-0.001"),
        (vec!["--svf-method", "rk4"], "rk4"),
    ];
    for (extra, needle) in cases {
        let base: &[&str] = if extra[0] == "margins" {
            &[]
        } else {
            &PAPER_ARGS
        };
        let out = bin()
            .args(base)
            .args(&extra)
            .args(["--no-plots"])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{extra:?} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{extra:?}: {err}");
    }
    // P-P-PI without KA
    let out = bin()
        .args([
            "margins", "--scheme", "pppi", "--km", "4.03", "--tm", "0.0172",
        ])
        .args([
            "--kp",
            "24.3",
            "--kv",
            "68.6",
            "--ta",
            "0.017",
            "--no-plots",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--ka"));
}

#[test]
fn cli_writes_the_three_fig5_svgs() {
    let dir = std::env::temp_dir().join(format!("deltaloop-margins-{}", std::process::id()));
    let out = bin()
        .args(PAPER_ARGS)
        .args(["--svf-wn", "628.3185307179587", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success());
    for name in [
        "fig5-a-nichols.svg",
        "fig5-b-closed-loop-magnitude.svg",
        "fig5-c-closed-loop-phase.svg",
    ] {
        let text = std::fs::read_to_string(dir.join(name)).unwrap();
        assert!(
            text.starts_with("<svg") && text.contains("with filter"),
            "{name}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `margins --ts 1e-300` and `--delay-samples 1000000` used to run for ever: both are refused with the
/// bound before any work.
#[test]
fn sampled_analysis_sizes_are_bounded() {
    for (extra, want) in [
        (
            &["--ts", "1e-300"][..],
            "--ts 1e-300 s is out of range: it must be within [1e-9, 10] s",
        ),
        (
            &["--ts", "1e-3", "--delay-samples", "1000000"][..],
            "--delay-samples 1000000 is out of range: at most 1000",
        ),
    ] {
        let out = bin()
            .args(PAPER_ARGS)
            .arg("--no-plots")
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(want), "{err}");
    }
}

/// `margins` with 1e300 gains used to print "closed loop UNSTABLE (poles: NaN)" and exit 0.
#[test]
fn gains_beyond_what_f64_can_analyse_are_refused() {
    let out = bin()
        .args(with_value("--kp", "1e300"))
        .arg("--no-plots")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("kp = 1e300 is out of range: it must be within [1e-12, 1e9]"),
        "{err}"
    );
}
