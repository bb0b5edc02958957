//! `deltaloop margins`: loop margins, closed-loop response and sampled-loop stability of a joint loop
//! (paper Fig. 5), and an optional sweep of the largest stable XR against the sampling time (section V).

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use deltaloop_number::{short, Bound, OutOfRange};
use num_complex::Complex64;
use serde_json::{json, Value};

use deltaloop_nodes::design::{DesignSpec, MotorModel, Scheme};
use deltaloop_nodes::svf::SvfDiscretization;

use crate::analysis::loops::{
    BreakPoint, Controller, LoopConfig, LoopParts, Measure, Measurements, PlantModel, SvfParams,
};
use crate::analysis::margins::{log_grid, margins, unwrapped_phase_deg, Margins};
use crate::analysis::sampled::{analyse_sampled, max_stable_xr, SampledReport};
use crate::files::OutputSet;
use crate::plot::frequency::{bode_svg, nichols_svg, Curve};

/// A fed-back signal that may pass through the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SignalArg {
    /// Position.
    Q,
    /// Velocity.
    Dq,
    /// Acceleration.
    Ddq,
}

/// Flags of `deltaloop margins`.
#[derive(Debug, Args)]
pub struct MarginsArgs {
    /// Control scheme.
    #[arg(long, value_parser = crate::cli::joint::paper_scheme(), default_value = "pppi")]
    pub scheme: Scheme,
    /// Plant gain km of M(s) = km/(s(1 + s Tm)), eq. (7) (rad/(V s^2)). Section IV: 4.03.
    #[arg(long, allow_negative_numbers = true)]
    pub km: Option<f64>,
    /// Plant time constant Tm (s). Section IV: 0.0172.
    #[arg(long, allow_negative_numbers = true)]
    pub tm: Option<f64>,
    /// Position gain Kp (1/s).
    #[arg(long, allow_negative_numbers = true)]
    pub kp: Option<f64>,
    /// Velocity gain Kv (P-PI: PI gain; P-P-PI: 1/s).
    #[arg(long, allow_negative_numbers = true)]
    pub kv: Option<f64>,
    /// Acceleration PI gain KA (P-P-PI only).
    #[arg(long, allow_negative_numbers = true)]
    pub ka: Option<f64>,
    /// Acceleration PI zero time constant TA (s, P-P-PI only).
    #[arg(long, allow_negative_numbers = true)]
    pub ta: Option<f64>,
    /// Velocity PI zero time constant Tv (s, P-PI only).
    #[arg(long, allow_negative_numbers = true)]
    pub tv: Option<f64>,
    /// State-variable filter natural frequency wn_f (rad/s); leave out for ideal measurements (no filter).
    /// Paper: 628.3185 (200 pi).
    #[arg(long, allow_negative_numbers = true)]
    pub svf_wn: Option<f64>,
    /// State-variable filter damping zeta_f (default 0.5, the paper's; used only with --svf-wn).
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub svf_zeta: f64,
    /// Which signals come from the filter when --svf-wn is given, comma separated (default dq,ddq: q from
    /// the encoder directly, the configuration that reproduces Fig. 5).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "dq,ddq")]
    pub filtered: Vec<SignalArg>,
    /// Amplifier time constant tau of A(s) = 1/(1 + s tau) (s); 0 or left out: no amplifier. Paper: 0.005.
    #[arg(long, allow_negative_numbers = true)]
    pub amp_tau: Option<f64>,
    /// Where the loop is opened.
    #[arg(long = "break-at", value_enum, default_value = "plant-input")]
    pub break_at: BreakPoint,
    /// Sampling time Ts (s): also analyse the sampled loop (ZOH plant, Tustin PI, discretized filter).
    #[arg(long, allow_negative_numbers = true)]
    pub ts: Option<f64>,
    /// Samples of delay between computing a command and applying it in the sampled loop (default 0: the
    /// command computed at sample k is applied at k; 1 or more: e.g. the pipelined board ring).
    #[arg(long, default_value_t = 0)]
    pub delay_samples: usize,
    /// Filter discretization in the sampled loop (default zoh: of the three, the largest margins for the
    /// paper's P-P-PI loop at Ts = 1 ms, and forward Euler is unstable there; see
    /// docs/frequency-analysis.md).
    #[arg(long, value_enum, default_value = "zoh")]
    pub svf_method: SvfDiscretization,
    /// Folder for the Fig. 5 SVGs (fig5-a-nichols.svg, fig5-b-closed-loop-magnitude.svg,
    /// fig5-c-closed-loop-phase.svg; locked while they are written: another deltaloop writing into it is
    /// refused).
    #[arg(long, default_value = "out/margins")]
    pub out: PathBuf,
    /// Do not draw the SVGs.
    #[arg(long)]
    pub no_plots: bool,
    /// Print one JSON object instead of the readable report.
    #[arg(long)]
    pub json: bool,
    /// Instead of the margins: print the largest stable XR of a P-P-PI design (eqs. 18-20, TA = Tm, no
    /// amplifier, q direct, dq and ddq filtered) for each --sweep-ts; needs --km, --tm, --wn, --zeta,
    /// --svf-wn.
    #[arg(long)]
    pub sweep_xr: bool,
    /// Sampling times of the XR sweep (s), comma separated (default: the paper's section V, 0.0003,
    /// 0.0002, 0.00016, and 0.001).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.001,0.0003,0.0002,0.00016"
    )]
    pub sweep_ts: Vec<f64>,
    /// Design natural frequency wn (rad/s) for --sweep-xr. Section V: 62.8.
    #[arg(long, allow_negative_numbers = true)]
    pub wn: Option<f64>,
    /// Design damping zeta for --sweep-xr. Section V: 0.7.
    #[arg(long, allow_negative_numbers = true)]
    pub zeta: Option<f64>,
}

fn need(v: Option<f64>, flag: &str, scheme: &str) -> anyhow::Result<f64> {
    v.with_context(|| format!("{scheme} needs {flag}"))
}

/// The loop configuration the flags describe.
///
/// # Errors
/// A missing gain for the scheme, or a value out of range (named, with its bound).
pub fn config_from_args(args: &MarginsArgs) -> anyhow::Result<LoopConfig> {
    let km = need(args.km, "--km", "margins")?;
    let tm = need(args.tm, "--tm", "margins")?;
    let controller = match args.scheme {
        Scheme::Ppi => Controller::Ppi {
            kp: need(args.kp, "--kp", "--scheme ppi")?,
            kv: need(args.kv, "--kv", "--scheme ppi")?,
            tv_s: need(args.tv, "--tv", "--scheme ppi")?,
        },
        Scheme::Pppi => Controller::Pppi {
            kp: need(args.kp, "--kp", "--scheme pppi")?,
            kv: need(args.kv, "--kv", "--scheme pppi")?,
            ka: need(args.ka, "--ka", "--scheme pppi")?,
            ta_s: need(args.ta, "--ta", "--scheme pppi")?,
        },
        Scheme::Pid => {
            bail!("--scheme pid: margins analyses the paper's two schemes, ppi and pppi")
        }
    };
    let amp_tau_s = match args.amp_tau {
        Some(0.0) => None,
        other => other,
    };
    let svf = args.svf_wn.map(|wn| SvfParams {
        wn_rad_s: wn,
        zeta: args.svf_zeta,
    });
    let measurements = if svf.is_some() {
        let f = |s: SignalArg| {
            if args.filtered.contains(&s) {
                Measure::Filtered
            } else {
                Measure::Ideal
            }
        };
        Measurements {
            q: f(SignalArg::Q),
            dq: f(SignalArg::Dq),
            ddq: f(SignalArg::Ddq),
        }
    } else {
        Measurements::IDEAL
    };
    let cfg = LoopConfig {
        plant: PlantModel {
            km,
            tm_s: tm,
            amp_tau_s,
        },
        controller,
        svf,
        measurements,
        break_point: args.break_at,
    };
    cfg.validate().context("invalid loop")?;
    Ok(cfg)
}

/// Checks the sizes the sampled analysis takes from the user (Ts, the sweep, the delay) before any work.
fn check_sizes(args: &MarginsArgs) -> anyhow::Result<()> {
    if let Some(ts) = args.ts {
        check_ts("--ts", ts)?;
    }
    for &ts in &args.sweep_ts {
        check_ts("--sweep-ts", ts)?;
    }
    if args.sweep_ts.len() > MAX_SWEEP_TS {
        bail!(
            "--sweep-ts has {} values: at most {MAX_SWEEP_TS}",
            args.sweep_ts.len()
        );
    }
    if let Some(tau) = args.amp_tau {
        check_seconds("--amp-tau", tau, AMP_TAU_RANGE_S, " (0: no amplifier)")?;
    }
    OutOfRange::test(
        "--delay-samples ",
        args.delay_samples,
        "",
        Bound::AtMost(MAX_DELAY_SAMPLES.into()),
        " (each sample of delay adds a state)",
    )?;
    Ok(())
}

/// The most sampling times one `--sweep-xr` takes.
const MAX_SWEEP_TS: usize = 64;

/// The sampled analysis' range of Ts, s: 1 ns to 10 s.
const TS_RANGE_S: (f64, f64) = (1e-9, 10.0);
/// The amplifier time constants the analysis takes, s: none (0) to 10 s, far beyond a current amplifier's
/// (the paper's is a fraction of a millisecond) and the motor's Tm.
const AMP_TAU_RANGE_S: (f64, f64) = (0.0, 10.0);
/// The most samples of delay the sampled analysis takes.
const MAX_DELAY_SAMPLES: usize = 1000;

fn check_ts(flag: &str, ts: f64) -> anyhow::Result<()> {
    check_seconds(flag, ts, TS_RANGE_S, "")
}

/// `v` (s) within `[lo, hi]`, or an error naming `flag`, the value and the range (then `note`).
fn check_seconds(flag: &str, v: f64, (lo, hi): (f64, f64), note: &str) -> anyhow::Result<()> {
    OutOfRange::test(
        format!("{flag} "),
        v,
        " s",
        Bound::Within(lo.into(), hi.into()),
        format!(" s{note}"),
    )?;
    Ok(())
}

/// Margins of the continuous-time loop of a configuration at its break point (grid 1e-2 .. 1e6 rad/s).
///
/// # Errors
/// As [`LoopParts::continuous`].
pub fn continuous_margins(cfg: &LoopConfig) -> anyhow::Result<Margins> {
    let parts = LoopParts::continuous(cfg)?;
    let l = parts.open_loop(cfg.break_point)?;
    Ok(margins(&|w| l.freq(w), 1e-2, 1e6, 4000))
}

fn opt(v: Option<f64>) -> Value {
    v.filter(|x| x.is_finite())
        .map_or(Value::Null, |x| json!(x))
}

fn margins_json(m: &Margins) -> Value {
    json!({
        "phase_margin_deg": opt(m.phase_margin_deg),
        "gain_margin": opt(m.gain_margin),
        "gain_margin_db": opt(m.gain_margin_db()),
        "crossover_rad_s": opt(m.crossover_rad_s),
        "delay_margin_s": opt(m.delay_margin_s),
        "phase_crossover_rad_s": opt(m.phase_crossover_rad_s),
    })
}

fn fmt_opt(v: Option<f64>, unit: &str, scale: f64, digits: usize) -> String {
    match v {
        Some(x) => format!("{:.*} {unit}", digits, x * scale),
        None => "infinite (no crossing)".to_string(),
    }
}

fn print_margins(m: &Margins) -> anyhow::Result<()> {
    outln!(
        "  phase margin   {}",
        fmt_opt(m.phase_margin_deg, "deg", 1.0, 2)
    )?;
    outln!(
        "  crossover      {}",
        fmt_opt(m.crossover_rad_s, "rad/s", 1.0, 1)
    )?;
    outln!(
        "  delay margin   {}",
        fmt_opt(m.delay_margin_s, "ms", 1e3, 3)
    )?;
    match (m.gain_margin, m.phase_crossover_rad_s) {
        (Some(g), Some(w)) => outln!(
            "  gain margin    {:.3} ({:.2} dB) at {:.1} rad/s",
            g,
            20.0 * g.log10(),
            w
        )?,
        _ => outln!("  gain margin    infinite (phase never reaches -180 deg)")?,
    }
    if m.gain_crossings.len() > 1 {
        for c in &m.gain_crossings {
            outln!(
                "    crossing at {:.1} rad/s: PM {:.2} deg, delay margin {:.3} ms",
                c.w_rad_s,
                c.phase_margin_deg,
                c.delay_margin_s * 1e3
            )?;
        }
    }
    Ok(())
}

fn describe(cfg: &LoopConfig) -> String {
    let c = match cfg.controller {
        Controller::Ppi { kp, kv, tv_s } => format!("P-PI Kp {kp} Kv {kv} Tv {tv_s} s"),
        Controller::Pppi { kp, kv, ka, ta_s } => {
            format!("P-P-PI Kp {kp} Kv {kv} KA {ka} TA {ta_s} s")
        }
    };
    let p = format!(
        "plant km {} Tm {} s, amplifier {}",
        cfg.plant.km,
        cfg.plant.tm_s,
        cfg.plant
            .amp_tau_s
            .map_or("none".to_string(), |t| format!("tau {t} s"))
    );
    let m = cfg.measurements;
    let sig = |x: Measure| match x {
        Measure::Ideal => "ideal",
        Measure::Filtered => "filtered",
    };
    let f = match cfg.svf {
        Some(s) => format!(
            "filter wn_f {:.4} rad/s zeta_f {}: q {}, dq {}, ddq {}",
            s.wn_rad_s,
            s.zeta,
            sig(m.q),
            sig(m.dq),
            sig(m.ddq)
        ),
        None => "no filter (ideal q, dq, ddq)".to_string(),
    };
    format!("{c}; {p}; {f}; loop opened at {:?}", cfg.break_point)
}

fn poles_text(poles: &[Complex64]) -> String {
    let mut v: Vec<String> = poles
        .iter()
        .filter(|p| p.im >= 0.0)
        .map(|p| {
            if p.im.abs() < 1e-9 * p.norm().max(1.0) {
                format!("{:.5}", p.re)
            } else {
                format!("{:.5} ± {:.5}j", p.re, p.im)
            }
        })
        .collect();
    v.sort();
    v.join(", ")
}

/// Draws Fig. 5 for `cfg` (and its no-filter twin) into `out`; returns the files written.
///
/// # Errors
/// Drawing or I/O errors.
pub fn draw_fig5(cfg: &LoopConfig, out: &std::path::Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut configs = vec![(
        "without filter".to_string(),
        LoopConfig {
            svf: None,
            measurements: Measurements::IDEAL,
            ..*cfg
        },
    )];
    if cfg.svf.is_some() {
        configs.push(("with filter".to_string(), *cfg));
    }
    let w_ol = log_grid(10.0, 2e4, 1500);
    let w_cl = log_grid(1.0, 1e4, 1500);
    let (mut nichols, mut mag, mut phase) = (Vec::new(), Vec::new(), Vec::new());
    for (label, c) in &configs {
        let parts = LoopParts::continuous(c)?;
        let l = parts.open_loop(c.break_point)?;
        let v: Vec<Complex64> = w_ol.iter().map(|w| l.freq(*w)).collect();
        nichols.push(Curve {
            label: label.clone(),
            x: unwrapped_phase_deg(&v),
            y: v.iter().map(|z| 20.0 * z.norm().log10()).collect(),
        });
        let t = parts.closed_loop()?;
        let v: Vec<Complex64> = w_cl.iter().map(|w| t.freq(*w)).collect();
        mag.push(Curve {
            label: label.clone(),
            x: w_cl.clone(),
            y: v.iter().map(|z| 20.0 * z.norm().log10()).collect(),
        });
        phase.push(Curve {
            label: label.clone(),
            x: w_cl.clone(),
            y: unwrapped_phase_deg(&v),
        });
    }
    let files = [
        (
            "fig5-a-nichols.svg",
            nichols_svg("Fig. 5(a) Nichols plot of the open loop", &nichols)?,
        ),
        (
            "fig5-b-closed-loop-magnitude.svg",
            bode_svg("Fig. 5(b) closed loop Q/Qd, magnitude", "|Q/Qd| (dB)", &mag)?,
        ),
        (
            "fig5-c-closed-loop-phase.svg",
            bode_svg(
                "Fig. 5(c) closed loop Q/Qd, phase",
                "arg Q/Qd (deg)",
                &phase,
            )?,
        ),
    ];
    // the three panels or none: a failure on one leaves the earlier files as they were
    let mut set = OutputSet::new();
    set.lock_folder("--out", out)?;
    let mut written = Vec::new();
    for (name, svg) in files {
        let path = out.join(name);
        set.add(&path, svg.as_bytes()).context("--out")?;
        written.push(path);
    }
    set.commit().context("--out")?;
    Ok(written)
}

fn run_sweep(args: &MarginsArgs) -> anyhow::Result<()> {
    let model = MotorModel {
        km: need(args.km, "--km", "--sweep-xr")?,
        tm_s: need(args.tm, "--tm", "--sweep-xr")?,
    };
    let spec = DesignSpec {
        wn_rad_s: need(args.wn, "--wn", "--sweep-xr")?,
        zeta: need(args.zeta, "--zeta", "--sweep-xr")?,
    };
    let svf = SvfParams {
        wn_rad_s: need(args.svf_wn, "--svf-wn", "--sweep-xr")?,
        zeta: args.svf_zeta,
    };
    let method = args.svf_method;
    let mut rows = Vec::new();
    for &ts in &args.sweep_ts {
        let xr = max_stable_xr(&model, &spec, svf, ts, method, args.delay_samples, 1e6)
            .with_context(|| format!("sweep at Ts = {} s", short(ts)))?;
        rows.push((ts, xr));
    }
    if args.json {
        let v: Vec<Value> = rows
            .iter()
            .map(|(ts, xr)| json!({"ts_s": ts, "max_stable_xr": opt(*xr)}))
            .collect();
        outln!(
            "{}",
            json!({ "svf_method": format!("{method:?}"), "sweep": v })
        )?;
    } else {
        outln!(
            "largest stable XR (P-P-PI, km {}, Tm {} s, wn {} rad/s, zeta {}, filter wn_f {:.2} zeta_f {} {:?}; TA = Tm, no amplifier, {} samples of command delay)",
            model.km, model.tm_s, spec.wn_rad_s, spec.zeta, svf.wn_rad_s, svf.zeta, method, args.delay_samples
        )?;
        outln!("  Ts (ms)   max stable XR")?;
        for (ts, xr) in rows {
            outln!(
                "  {:7.3}   {}",
                ts * 1e3,
                xr.map_or(
                    "none (unstable at the minimum XR)".to_string(),
                    |x| format!("{x:.2}")
                )
            )?;
        }
    }
    Ok(())
}

/// Runs `deltaloop margins`.
///
/// # Errors
/// Missing or out-of-range flags, or failure to write the SVGs.
pub fn run(args: &MarginsArgs) -> anyhow::Result<()> {
    check_sizes(args)?;
    if args.sweep_xr {
        return run_sweep(args);
    }
    let cfg = config_from_args(args)?;
    let parts = LoopParts::continuous(&cfg)?;
    let cont = continuous_margins(&cfg)?;
    let cont_poles = parts.closed_loop_poles()?;
    let cont_stable = cont_poles.iter().all(|p| p.re < 0.0);
    let sampled: Option<SampledReport> = match args.ts {
        Some(ts) => Some(
            analyse_sampled(&cfg, ts, args.svf_method, args.delay_samples)
                .with_context(|| format!("sampled loop at Ts = {} s", short(ts)))?,
        ),
        None => None,
    };
    let files = if args.no_plots {
        Vec::new()
    } else {
        draw_fig5(&cfg, &args.out)?
    };
    if args.json {
        let top = sampled.as_ref().map_or(&cont, |s| &s.margins);
        let mut obj = margins_json(top);
        let map = obj.as_object_mut().expect("an object");
        map.insert(
            "analysed".into(),
            json!(if sampled.is_some() {
                "sampled"
            } else {
                "continuous"
            }),
        );
        map.insert("continuous".into(), margins_json(&cont));
        map.insert("continuous_stable".into(), json!(cont_stable));
        map.insert("config".into(), json!(describe(&cfg)));
        if let Some(s) = &sampled {
            map.insert("stable".into(), json!(s.stable));
            map.insert("max_pole_modulus".into(), json!(s.max_pole_modulus));
            map.insert("ts_s".into(), json!(s.ts_s));
            let method = args.svf_method;
            map.insert("svf_method".into(), json!(format!("{method:?}")));
            map.insert("delay_samples".into(), json!(args.delay_samples));
        }
        map.insert(
            "files".into(),
            json!(files
                .iter()
                .map(|f| f.display().to_string())
                .collect::<Vec<_>>()),
        );
        outln!("{obj}")?;
        return Ok(());
    }
    outln!("{}", describe(&cfg))?;
    outln!("continuous-time loop:")?;
    print_margins(&cont)?;
    outln!(
        "  closed loop    {} (poles: {})",
        if cont_stable { "stable" } else { "UNSTABLE" },
        poles_text(&cont_poles)
    )?;
    if let Some(s) = &sampled {
        let method = args.svf_method;
        outln!(
            "sampled loop, Ts = {} ms (ZOH plant, Tustin PI, filter {:?}, {} samples of command delay, frequencies up to Nyquist {:.0} rad/s):",
            s.ts_s * 1e3,
            method,
            args.delay_samples,
            std::f64::consts::PI / s.ts_s
        )?;
        print_margins(&s.margins)?;
        outln!(
            "  closed loop    {} (max |z| = {:.5})",
            if s.stable { "stable" } else { "UNSTABLE" },
            s.max_pole_modulus
        )?;
    }
    for f in files {
        outln!("wrote {}", f.display())?;
    }
    Ok(())
}
