//! The designed discrete controllers give the closed loops (8) and (14) on the nominal model, and the
//! `deltaloop design` command prints the paper's gains.

use deltaloop_nodes::design::{design_ppi, design_pppi, DesignSpec, MotorModel};
use deltaloop_nodes::feedforward::Feedforward;
use deltaloop_nodes::regulator::{JointController, Limits, PpiController, PppiController};
use deltaloop_nodes::signals::{JointMeasurement, JointReference};
use std::process::Command;

const MODEL: MotorModel = MotorModel::SECTION_IV;
const SPEC: DesignSpec = DesignSpec::SECTION_IV;
const TS: f64 = 1e-4;

/// Unit step of the reference through the discrete controller on the nominal `M(s)`, integrated exactly over
/// each zero-order-hold interval. Measurements are ideal: `q`, `dq` exact; `ddq` the acceleration right after
/// the command is applied (`(km u - dq)/Tm`), the continuous scheme's algebraic loop solved exactly using that
/// the command is affine in the measured acceleration (probed on clones of the controller).
/// Returns (overshoot fraction, peak time s).
fn step_response(mut c: JointController) -> (f64, f64) {
    let (km, tm) = (MODEL.km, MODEL.tm_s);
    let (mut q, mut dq) = (0.0f64, 0.0f64);
    let r = JointReference {
        q: 1.0,
        dq: 0.0,
        ddq: 0.0,
    };
    let (mut peak, mut t_peak) = (0.0f64, 0.0f64);
    for k in 0..6000 {
        let y0 = JointMeasurement { q, dq, ddq: 0.0 };
        let ddq = if matches!(c, JointController::Pppi(_)) {
            let u0 = c.clone().step(&r, &y0);
            let u1 = c.clone().step(&r, &JointMeasurement { ddq: 1.0, ..y0 });
            (km * u0 - dq) / (tm - km * (u1 - u0))
        } else {
            0.0
        };
        let u = c.step(&r, &JointMeasurement { ddq, ..y0 });
        let e = (-TS / tm).exp();
        let dv = dq - km * u;
        q += km * u * TS + dv * tm * (1.0 - e);
        dq = km * u + dv * e;
        if q > peak {
            peak = q;
            t_peak = (k + 1) as f64 * TS;
        }
    }
    assert!((q - 1.0).abs() < 1e-3, "settles at 1: {q}");
    (peak - 1.0, t_peak)
}

/// zeta and wn from overshoot and peak time of a second-order step response.
fn zeta_wn(overshoot: f64, t_peak: f64) -> (f64, f64) {
    let l = overshoot.ln();
    let zeta = -l / (std::f64::consts::PI.powi(2) + l * l).sqrt();
    (
        zeta,
        std::f64::consts::PI / (t_peak * (1.0 - zeta * zeta).sqrt()),
    )
}

#[test]
fn ppi_step_response_has_the_designed_wn_and_zeta() {
    let g = design_ppi(&MODEL, &SPEC).unwrap().gains;
    let c = PpiController::new(g, MODEL.km, TS, Limits::none(), Feedforward::none()).unwrap();
    assert_designed_step_response(c.into());
}

/// The closed loop (8) or (14) with zeta 0.7: overshoot `exp(-pi zeta/sqrt(1 - zeta^2))` = 4.60 %, peak time
/// `pi/(wn sqrt(1 - zeta^2))` = 0.1294 s; the wn and zeta read back from them are the designed ones.
fn assert_designed_step_response(c: JointController) {
    let (os, tp) = step_response(c);
    assert!((os - 0.0460).abs() < 0.003, "overshoot {os}");
    let (zeta, wn) = zeta_wn(os, tp);
    eprintln!("overshoot {os:.5}, peak time {tp:.5} s -> zeta {zeta:.4}, wn {wn:.3} rad/s");
    assert!((zeta - 0.7).abs() < 0.02, "zeta {zeta}");
    assert!((wn - 34.0).abs() < 0.03 * 34.0, "wn {wn} (tp {tp})");
}

#[test]
fn pppi_step_response_has_the_designed_wn_and_zeta() {
    let g = design_pppi(&MODEL, &SPEC, 1000.0, None).unwrap().gains;
    let c = PppiController::new(g, MODEL.km, TS, Limits::none(), Feedforward::none()).unwrap();
    assert_designed_step_response(c.into());
}

fn design_cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .arg("design")
        .args(args)
        .output()
        .expect("runs the deltaloop binary")
}

fn json_of(args: &[&str]) -> serde_json::Value {
    let out = design_cli(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

const SEC4: [&str; 8] = [
    "--km", "4.03", "--tm", "0.0172", "--wn", "34", "--zeta", "0.7",
];

#[test]
fn cli_prints_the_paper_gains_as_json() {
    let mut a = vec!["pppi"];
    a.extend(SEC4);
    a.extend(["--xr", "1000", "--json"]);
    let v = json_of(&a);
    let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("key {k} in {v}"));
    assert!((f("kp") - 24.29).abs() < 0.01);
    assert!((f("ka") - 0.617).abs() < 0.001);
    assert!((f("kv") - 66.7).abs() < 0.05);
    assert!((f("xr") - 1000.0).abs() < 1e-9);
    assert!((f("ta") - 0.0172).abs() < 1e-12);
    assert!((f("tr_s") - 1.0 / 23.8).abs() < 1e-9);

    let mut a = vec!["ppi"];
    a.extend(SEC4);
    a.push("--json");
    let v = json_of(&a);
    assert!((v["kv"].as_f64().unwrap() - 11.81).abs() < 0.005);
    assert!((v["xr"].as_f64().unwrap() - 286.8).abs() < 0.05);
    assert!((v["tv"].as_f64().unwrap() - 0.0172).abs() < 1e-12);
    assert!(v.get("ka").is_none());

    let mut a = vec!["pid"];
    a.extend(SEC4);
    a.push("--json");
    let v = json_of(&a);
    for k in ["kp", "ki", "kd"] {
        assert!(v[k].as_f64().unwrap() > 0.0, "{k} in {v}");
    }
}

#[test]
fn cli_rejects_bad_specs_naming_the_bound() {
    let mut a = vec!["pppi"];
    a.extend(SEC4);
    a.extend(["--xr", "200"]);
    let out = design_cli(&a);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("xr = 200") && err.contains("wn^2/km = 286.8"),
        "{err}"
    );

    // --xr missing for pppi.
    let mut a = vec!["pppi"];
    a.extend(SEC4);
    let out = design_cli(&a);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--xr"));

    // Negative zeta.
    let out = design_cli(&[
        "ppi", "--km", "4.03", "--tm", "0.0172", "--wn", "34", "--zeta", "-0.7",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("zeta = -0.7"));
}
