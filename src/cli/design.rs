//! `deltaloop design`: P-PI, P-P-PI or PID gains from the motor model and the closed-loop spec.

use anyhow::Context;
use clap::Args;
use deltaloop_nodes::design::{
    design_pid, design_ppi, design_pppi, DesignSpec, MotorModel, Scheme,
};
use deltaloop_number::{fixed, short};

/// Flags of `deltaloop design`.
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// Scheme: ppi, pppi or pid.
    #[arg(value_enum)]
    pub scheme: Scheme,
    /// Motor gain km of M(s) = km/(s (1 + s Tm)), eq. (7), in rad/(V s^2) (or rad/(A s^2)). Section IV: 4.03.
    #[arg(long, allow_negative_numbers = true)]
    pub km: f64,
    /// Motor time constant Tm, s. Section IV: 0.0172.
    #[arg(long, allow_negative_numbers = true)]
    pub tm: f64,
    /// Closed-loop natural frequency wn, rad/s. Section IV: 34.
    #[arg(long, allow_negative_numbers = true)]
    pub wn: f64,
    /// Closed-loop damping ratio zeta (dimensionless). Section IV: 0.7.
    #[arg(long, allow_negative_numbers = true)]
    pub zeta: f64,
    /// Disturbance rejection factor XR = Kp Kv KA (eq. 16), required for pppi, must exceed wn^2/km.
    #[arg(long, allow_negative_numbers = true)]
    pub xr: Option<f64>,
    /// P-P-PI zero time constant TA, s (pppi only). Default: TA = Tm; accepted range
    /// Tm/(1 + 0.1 (1 + km KA)) <= TA <= Tm.
    #[arg(long, allow_negative_numbers = true)]
    pub ta: Option<f64>,
    /// PID third closed-loop pole p, rad/s (pid only). Default: p = wn.
    #[arg(long, allow_negative_numbers = true)]
    pub third_pole: Option<f64>,
    /// Print one JSON object instead of the readable text.
    #[arg(long)]
    pub json: bool,
}

/// Runs `deltaloop design`.
pub fn run(args: &DesignArgs) -> anyhow::Result<()> {
    let model = MotorModel {
        km: args.km,
        tm_s: args.tm,
    };
    let spec = DesignSpec {
        wn_rad_s: args.wn,
        zeta: args.zeta,
    };
    let only = |flag: &str, given: bool, scheme: &str| -> anyhow::Result<()> {
        if given {
            anyhow::bail!("--{flag} applies only to `design {scheme}`");
        }
        Ok(())
    };
    let context = || {
        format!(
            "design {:?} with km = {}, tm = {} s, wn = {} rad/s, zeta = {}",
            args.scheme,
            short(args.km),
            short(args.tm),
            short(args.wn),
            short(args.zeta)
        )
        .to_lowercase()
    };
    match args.scheme {
        Scheme::Ppi => {
            only("xr", args.xr.is_some(), "pppi")?;
            only("ta", args.ta.is_some(), "pppi")?;
            only("third-pole", args.third_pole.is_some(), "pid")?;
            let d = design_ppi(&model, &spec).with_context(context)?;
            if args.json {
                let v = serde_json::json!({
                    "scheme": "ppi", "kp": d.gains.kp, "kv": d.gains.kv, "tv": d.gains.tv_s,
                    "xr": d.xr, "tr_s": d.tr_s,
                });
                outln!("{v}")?;
            } else {
                outln!("P-PI design (eqs. 9, 10, 12, 13) for M(s) = {}/(s (1 + {} s)), wn = {} rad/s, zeta = {}", args.km, args.tm, args.wn, args.zeta)?;
                outln!("  Kp = {} 1/s", fixed(d.gains.kp, 4))?;
                outln!("  Kv = {}", fixed(d.gains.kv, 4))?;
                outln!("  Tv = {} s (= Tm)", fixed(d.gains.tv_s, 6))?;
                outln!(
                    "  XR = Kp Kv = {} (disturbance rejection factor)",
                    fixed(d.xr, 4)
                )?;
                outln!(
                    "  TR = max(Tm, 1/(zeta wn)) = {} s (recovery time)",
                    fixed(d.tr_s, 6)
                )?;
            }
        }
        Scheme::Pppi => {
            only("third-pole", args.third_pole.is_some(), "pid")?;
            let xr = args.xr.context(
                "`design pppi` needs --xr (the disturbance rejection factor, > wn^2/km)",
            )?;
            let d = design_pppi(&model, &spec, xr, args.ta).with_context(context)?;
            if args.json {
                let v = serde_json::json!({
                    "scheme": "pppi", "kp": d.gains.kp, "kv": d.gains.kv, "ka": d.gains.ka,
                    "ta": d.gains.ta_s, "xr": d.xr, "tr_s": d.tr_s,
                });
                outln!("{v}")?;
            } else {
                outln!("P-P-PI design (eqs. 16-20) for M(s) = {}/(s (1 + {} s)), wn = {} rad/s, zeta = {}, XR = {}", args.km, args.tm, args.wn, args.zeta, xr)?;
                outln!("  Kp = {} 1/s (= wn/(2 zeta))", fixed(d.gains.kp, 4))?;
                outln!("  KA = {} (= (km XR/wn^2 - 1)/km)", fixed(d.gains.ka, 4))?;
                outln!("  Kv = {} 1/s (= XR/(Kp KA))", fixed(d.gains.kv, 4))?;
                outln!("  TA = {} s", fixed(d.gains.ta_s, 6))?;
                outln!("  XR = Kp Kv KA = {}", fixed(d.xr, 4))?;
                outln!("  TR = max(TA, 1/(zeta wn)) = {} s", fixed(d.tr_s, 6))?;
            }
        }
        Scheme::Pid => {
            only("xr", args.xr.is_some(), "pppi")?;
            only("ta", args.ta.is_some(), "pppi")?;
            let g = design_pid(&model, &spec, args.third_pole).with_context(context)?;
            let p = args.third_pole.unwrap_or(args.wn);
            if args.json {
                let v = serde_json::json!({
                    "scheme": "pid", "kp": g.kp, "ki": g.ki, "kd": g.kd, "third_pole_rad_s": p,
                });
                outln!("{v}")?;
            } else {
                outln!("PID pole placement for M(s) = {}/(s (1 + {} s)): poles of s^2 + 2 {} {} s + {}^2 and s = -{}", args.km, args.tm, args.zeta, args.wn, args.wn, p)?;
                outln!("  kp = {} V/rad", fixed(g.kp, 4))?;
                outln!("  ki = {} V/(rad s)", fixed(g.ki, 4))?;
                outln!("  kd = {} V s/rad", fixed(g.kd, 6))?;
            }
        }
    }
    Ok(())
}
