//! The paper's single-joint study (section IV, Fig. 6), run in-process and through the CLI.
//!
//! Independent facts checked: the continuous-time disturbance responses (11) and (15) of the paper, the
//! XR ratio 1000/289.17, feedforward's effect on the move, determinism, and the CLI's files and JSON.

use deltaloop::joint::{
    self, run_one, run_study, DisturbanceKind, RunResult, RunSpec, StudyConfig,
};
use deltaloop_nodes::design::Scheme;
use deltaloop_sim::integrate::rk4_hold;
use num_complex::Complex64;
use std::sync::OnceLock;

/// The eight paper runs, computed once for all tests of this file.
fn paper_results() -> &'static [RunResult] {
    static R: OnceLock<Vec<RunResult>> = OnceLock::new();
    R.get_or_init(|| run_study(&StudyConfig::default(), &joint::paper_runs()).expect("study runs"))
}

fn find(
    results: &[RunResult],
    scheme: Scheme,
    disturbance: DisturbanceKind,
    feedforward: bool,
) -> &RunResult {
    let spec = RunSpec {
        scheme,
        disturbance,
        feedforward,
    };
    results
        .iter()
        .find(|r| r.spec == spec)
        .expect("run present")
}

/// Continuous design model of a disturbance response, eqs. (11) and (15):
/// `Q/D' = -s / (XR (1 + s T) (1 + s/Kp + s²/wn²))`, with `wn² = km XR` (P-PI, (8)) or
/// `km XR/(1 + km KA)` (P-P-PI, (14)). `d'` is the torque as a voltage at the input of M(s): `Ra/kt` V/(N·m).
struct Response {
    xr: f64,
    t: f64,
    kp: f64,
    wn2: f64,
}

impl Response {
    fn of(cfg: &StudyConfig, scheme: Scheme) -> Self {
        let km = cfg.design_km;
        match scheme {
            Scheme::Ppi => {
                let g = cfg.ppi;
                let xr = g.kp * g.kv;
                Response {
                    xr,
                    t: g.tv_s,
                    kp: g.kp,
                    wn2: km * xr,
                }
            }
            Scheme::Pppi => {
                let g = cfg.pppi;
                let xr = g.kp * g.kv * g.ka;
                Response {
                    xr,
                    t: g.ta_s,
                    kp: g.kp,
                    wn2: km * xr / (1.0 + km * g.ka),
                }
            }
            Scheme::Pid => unreachable!("the study runs the paper's two schemes"),
        }
    }

    /// Peak |q| after a step of `d_v` volts: `d_v/XR` times the peak of the impulse response of
    /// `1/((1 + sT)(1 + s/Kp + s²/wn²))` (the `s` of (11) cancels the step's `1/s`), integrated with RK4.
    fn step_peak(&self, d_v: f64) -> f64 {
        // x = [z, y, y']: z' = -z/T (impulse: z(0) = 1/T), y'' = wn² (z - y - y'/Kp).
        let mut x = [1.0 / self.t, 0.0, 0.0];
        let mut peak: f64 = 0.0;
        for _ in 0..3000 {
            rk4_hold(&mut x, 1e-4, 1, |x, dx| {
                dx[0] = -x[0] / self.t;
                dx[1] = x[2];
                dx[2] = self.wn2 * (x[0] - x[1] - x[2] / self.kp);
            });
            peak = peak.max(x[1].abs());
        }
        d_v / self.xr * peak
    }

    /// Steady-state amplitude of q under a sinusoid of `d_v` volts at `w` rad/s: `d_v |Q/D'(jw)|`.
    fn sine_amplitude(&self, d_v: f64, w: f64) -> f64 {
        let s = Complex64::new(0.0, w);
        let den = self.xr * (1.0 + s * self.t) * (1.0 + s / self.kp + s * s / self.wn2);
        d_v * (s / den).norm()
    }
}

/// The paper's conclusion in numbers: P-P-PI's peak disturbance error is several times smaller than
/// P-PI's under both disturbances, with and without feedforward. The design-model ratio is the XR ratio
/// 1000/289.17 = 3.46 (eqs. (11) and (15) differ only in XR when the closed loops (8) and (14) coincide,
/// as they do here to 1 %); 2.5 leaves room for the move's tail in the step's raw peak, the 10 % inertia
/// mismatch and the amplifier, which the design model ignores.
#[test]
fn pppi_rejects_both_disturbances_several_times_better() {
    let ratios = joint::peak_ratios(paper_results());
    assert_eq!(ratios.len(), 4);
    for r in &ratios {
        assert!(
            r.ratio > 2.5,
            "{:?} ff {}: P-PI {} rad / P-P-PI {} rad = {}",
            r.disturbance,
            r.feedforward,
            r.ppi_rad,
            r.pppi_rad,
            r.ratio
        );
        // Without the move's tail the ratio is at least the XR ratio (mismatch hurts P-PI more) and not
        // wildly above it.
        let xr_ratio = 1000.0 / 289.17;
        assert!(
            r.ratio_only > 0.95 * xr_ratio && r.ratio_only < 1.3 * xr_ratio,
            "{:?} ff {}: disturbance-only ratio {}",
            r.disturbance,
            r.feedforward,
            r.ratio_only
        );
    }
    // No run saturated the drive nor met a non-finite value (the comparison is of linear loops).
    for r in paper_results() {
        assert_eq!(r.metrics.saturated_samples, 0, "{:?}", r.spec);
        assert_eq!(r.metrics.nonfinite_samples, 0, "{:?}", r.spec);
    }
}

/// The simulated disturbance errors against the paper's continuous design model (11), (15). The sine's
/// steady amplitude at 10 rad/s matches within 3 %; the step's peak within 10 % for P-P-PI (robust to
/// the mismatch and the amplifier) and within 25 % for P-PI (which they degrade; never better than the model).
#[test]
fn disturbance_errors_match_design_model() {
    let cfg = StudyConfig::default();
    let volts_per_nm = cfg.drive.volts_per_nm();
    let results = paper_results();
    for scheme in [Scheme::Ppi, Scheme::Pppi] {
        let model = Response::of(&cfg, scheme);
        let step = find(results, scheme, DisturbanceKind::Step, true)
            .metrics
            .disturbance
            .disturbance_only_peak_rad;
        let step_model = model.step_peak(volts_per_nm * 1.0);
        let tol = if scheme == Scheme::Pppi { 0.10 } else { 0.25 };
        assert!(
            (step / step_model - 1.0).abs() < tol,
            "{scheme:?} step: sim {step} rad vs model {step_model} rad"
        );
        let sine = find(results, scheme, DisturbanceKind::Sine, true)
            .metrics
            .disturbance
            .disturbance_only_peak_rad;
        let sine_model = model.sine_amplitude(volts_per_nm * 0.2, 10.0);
        assert!(
            (sine / sine_model - 1.0).abs() < 0.03,
            "{scheme:?} sine: sim {sine} rad vs model {sine_model} rad"
        );
    }
    let ppi = find(results, Scheme::Ppi, DisturbanceKind::Step, true)
        .metrics
        .disturbance
        .disturbance_only_peak_rad;
    assert!(ppi > Response::of(&cfg, Scheme::Ppi).step_peak(volts_per_nm));
}

/// Feedforward cuts the tracking error during the move (0 to 0.1 s) by far: without it the closed loop's
/// lag 2 zeta/wn = 41 ms at a peak speed of 59 rad/s leaves ~2 rad; with it, only the inertia mismatch and
/// the amplifier lag remain.
#[test]
fn feedforward_reduces_move_error() {
    let cfg = StudyConfig::default();
    let move_error = |r: &RunResult| {
        r.history
            .t_s
            .iter()
            .zip(&r.history.error_rad)
            .filter(|(t, _)| **t <= cfg.move_end_s() + 1e-9)
            .fold(0.0_f64, |m, (_, e)| m.max(e.abs()))
    };
    for scheme in [Scheme::Ppi, Scheme::Pppi] {
        for disturbance in [DisturbanceKind::Step, DisturbanceKind::Sine] {
            let off = move_error(find(paper_results(), scheme, disturbance, false));
            let on = move_error(find(paper_results(), scheme, disturbance, true));
            assert!(
                off > 1.0,
                "{scheme:?} {disturbance:?}: no-ff move error {off} rad"
            );
            assert!(
                on < 0.2 * off,
                "{scheme:?} {disturbance:?}: ff {on} rad vs no ff {off} rad"
            );
        }
    }
    // "the P-P-PI scheme performs still better" on the mismatch-caused tracking error with feedforward.
    let ppi = move_error(find(
        paper_results(),
        Scheme::Ppi,
        DisturbanceKind::Step,
        true,
    ));
    let pppi = move_error(find(
        paper_results(),
        Scheme::Pppi,
        DisturbanceKind::Step,
        true,
    ));
    assert!(pppi < 0.5 * ppi, "P-P-PI {pppi} rad vs P-PI {ppi} rad");
}

/// Two runs of the same scenario are bit-identical.
#[test]
fn runs_are_deterministic() {
    let cfg = StudyConfig::default();
    let spec = RunSpec {
        scheme: Scheme::Pppi,
        disturbance: DisturbanceKind::Sine,
        feedforward: true,
    };
    let bits = |r: &RunResult| {
        let h = &r.history;
        [&h.position_rad, &h.command_v, &h.error_rad]
            .iter()
            .flat_map(|v| v.iter().map(|x| x.to_bits()))
            .collect::<Vec<u64>>()
    };
    let a = run_one(&cfg, spec).unwrap();
    let b = run_one(&cfg, spec).unwrap();
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.metrics, b.metrics);
    assert_eq!(a.history.t_s.len(), 501);
}

/// The filter's discretization matters: ZOH (the default) keeps the P-P-PI loop linear, forward Euler's
/// extra phase lag drives it into saturation and loses its advantage under the sine.
#[test]
fn euler_filter_spoils_the_acceleration_loop() {
    let spec = RunSpec {
        scheme: Scheme::Pppi,
        disturbance: DisturbanceKind::Sine,
        feedforward: true,
    };
    let zoh = run_one(&StudyConfig::default(), spec).unwrap();
    let euler = run_one(
        &StudyConfig {
            svf: deltaloop_nodes::svf::SvfDiscretization::ForwardEuler,
            ..StudyConfig::default()
        },
        spec,
    )
    .unwrap();
    assert_eq!(zoh.metrics.saturated_samples, 0);
    assert!(
        euler.metrics.saturated_samples > 50,
        "{}",
        euler.metrics.saturated_samples
    );
    assert!(
        euler.metrics.disturbance.peak_disturbance_error_rad
            > 2.0 * zoh.metrics.disturbance.peak_disturbance_error_rad
    );
}

#[test]
fn bad_configuration_is_refused_with_the_bound() {
    let cfg = StudyConfig {
        ts_s: -0.001,
        ..StudyConfig::default()
    };
    let spec = joint::paper_runs()[0];
    let err = run_one(&cfg, spec).unwrap_err().to_string();
    assert!(err.contains("ts_s") && err.contains("-0.001"), "{err}");
}

/// The CLI with `--json` for one run: one JSON array with the agreed keys, and the CSV and the two step
/// SVGs on disk.
#[test]
fn cli_json_one_run_writes_files() {
    let dir = std::env::temp_dir().join(format!("deltaloop-joint-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args([
            "joint",
            "--json",
            "--scheme",
            "pppi",
            "--disturbance",
            "step",
            "--feedforward",
            "on",
        ])
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("run deltaloop");
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("stdout is one JSON value");
    let runs = v.as_array().expect("an array");
    assert_eq!(runs.len(), 1);
    let r = &runs[0];
    assert_eq!(r["scheme"], "pppi");
    assert_eq!(r["disturbance"], "step");
    assert_eq!(r["feedforward"], true);
    for key in [
        "max_abs_error_rad",
        "rms_error_rad",
        "peak_disturbance_error_rad",
    ] {
        let x = r[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} is a number: {r}"));
        assert!(x > 0.0 && x < 1.0, "{key} = {x}");
    }
    assert!(r["recovery_time_s"].is_number(), "{r}");
    let csv = std::fs::read_to_string(dir.join("pppi_step_ff.csv")).expect("CSV written");
    assert!(csv.starts_with("t_s,reference_rad,position_rad,error_rad,command_v,disturbance_nm"));
    assert_eq!(csv.lines().count(), 502);
    for svg in ["fig6a_step_trajectories.svg", "fig6b_step_errors.svg"] {
        let text = std::fs::read_to_string(dir.join(svg)).expect("SVG written");
        assert!(text.contains("<svg") && text.contains("P-P-PI"), "{svg}");
    }
    // No temporary file is left behind.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// An output folder that cannot be created is a clear error naming it.
#[test]
fn cli_unwritable_out_is_a_clear_error() {
    let file = std::env::temp_dir().join(format!("deltaloop-joint-notadir-{}", std::process::id()));
    std::fs::write(&file, b"x").unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args([
            "joint",
            "--scheme",
            "ppi",
            "--disturbance",
            "step",
            "--feedforward",
            "off",
            "--out",
        ])
        .arg(file.join("sub"))
        .output()
        .expect("run deltaloop");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--out: creating the output folder") && err.contains("sub"),
        "{err}"
    );
    std::fs::remove_file(&file).unwrap();
}
