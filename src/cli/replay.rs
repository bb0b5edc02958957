//! `run --record FILE` and `run --replay FILE` (the format and the replay are in
//! [`crate::runtime::capture::record`] and `crate::runtime::capture::replay`).

use std::io::Write;
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};

use crate::files::OutputSet;
use crate::runtime::capture::record::{self, Header, Outcome, Reader, Recorder};
use crate::runtime::faults::inject::FaultKind;
use crate::runtime::run::{run_loop_recording, LoopSpec};
use crate::runtime::Nodes;
use crate::runtime::{Mode, RunReport};
use crate::scenario::Scenario;

use crate::cli::output::{check_trace_and_out, interrupt_flag, stage_trace_and_out, OutputPaths};

/// The record's header for the effective scenario `s` (flags applied). A robot parameter file is named by
/// its absolute path (the replay reads it again). Refuses faults a replay cannot reproduce: those that
/// change a message's value or panic (stalls, drops and duplicates only change what real time decided).
///
/// # Errors
/// A fault that cannot be replayed, or a scenario that does not survive its TOML round trip.
pub fn header(s: &mut Scenario) -> Result<Header> {
    for i in &s.faults.inject {
        if !matches!(
            i.kind,
            FaultKind::Stall | FaultKind::Drop | FaultKind::Duplicate
        ) {
            bail!("--record with --inject {i}: a replay reproduces stall, drop and duplicate faults only (this one changes a value or panics)");
        }
    }
    let mut robot_toml = None;
    if let Some(p) = &s.robot.params_file {
        let p = std::fs::canonicalize(p)
            .with_context(|| format!("robot parameters {}", p.display()))?;
        robot_toml = Some(crate::input::read_text(
            &p,
            "--config (robot.params_file)",
            deltaloop_sim::delta::params::MAX_FILE_BYTES,
        )?);
        s.robot.params_file = Some(p);
    }
    let toml = toml::to_string(&*s).context("--record: the scenario as TOML")?;
    let back = Scenario::from_toml_str(&toml, Path::new("/"))
        .context("--record: the scenario's TOML does not read back")?;
    if back != *s {
        bail!("--record: the effective scenario does not survive its TOML round trip; it cannot be recorded");
    }
    let t = &s.timing;
    Ok(Header {
        deltaloop: env!("CARGO_PKG_VERSION").to_string(),
        scenario_toml: toml,
        argv: std::env::args().collect(),
        ts_ns: (t.ts_s * 1e9).round() as u64,
        cycles: t.cycles,
        policy: t.policy.to_string(),
        placement: t.placement.to_string(),
        mode: t.mode.to_string(),
        robot_toml,
    })
}

/// What the recorded run reported, for the trailer.
pub fn outcome(r: &RunReport) -> Outcome {
    Outcome {
        max_abs_error_counts: r.tracking.max_abs_error_counts.map(f64::to_bits),
        final_joint_angles: r.final_joint_angles.map(f64::to_bits),
        final_dac_codes: r.final_dac_codes,
        periods: r.cycles,
        watchdog_trips: r.watchdog_trips,
    }
}

/// Counts the bytes written through it.
struct Counting<'a> {
    w: &'a mut dyn Write,
    n: u64,
}

impl Write for Counting<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.w.write(buf)?;
        self.n += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }
}

/// Runs the loop with its taps, the recorder draining them on this thread (normal priority, not pinned)
/// into `path` (staged in `outputs`, written with the rest or not at all). Returns the report and a line
/// of figures (events, bytes per period raw and compressed).
///
/// # Errors
/// The run's error, or the record's I/O error.
pub fn record_run(
    path: &Path,
    outputs: &mut OutputSet,
    header: &Header,
    spec: &LoopSpec,
    nodes: Nodes,
    progress: impl FnMut(u64) + Send,
) -> Result<(RunReport, String)> {
    let (taps, mut drain) = record::taps(spec.mode == Mode::Lockstep);
    let mut done = None;
    outputs
        .add_streamed(path, |w| -> Result<()> {
            let mut counting = Counting { w, n: 0 };
            let mut rec = Recorder::new(&mut counting, header)?;
            let report = std::thread::scope(|sc| {
                let h = std::thread::Builder::new()
                    .name("deltaloop-run".into())
                    .spawn_scoped(sc, move || {
                        run_loop_recording(spec, nodes, progress, interrupt_flag(), Some(taps))
                    })
                    .context("spawning the run's thread");
                rec.drain_until_done(&mut drain);
                h.and_then(|h| h.join().map_err(|_| anyhow!("the run's thread panicked")))
            })??;
            let (trailer, counting) = rec.finish(&drain, outcome(&report))?;
            done = Some((report, trailer, counting.n));
            Ok(())
        })
        .context("--record")?;
    let (report, trailer, file_bytes) = done.expect("set by the recording");
    let periods = report.cycles.max(1) as f64;
    let figures = format!(
        "record {}: {} events (plant/encoder/control/dac {:?}), {} lost; {} bytes raw ({:.2} B/period), {} bytes in the file ({:.2} B/period)",
        path.display(),
        trailer.events.iter().sum::<u64>(),
        trailer.events,
        trailer.lost,
        trailer.raw_bytes,
        trailer.raw_bytes as f64 / periods,
        file_bytes,
        file_bytes as f64 / periods,
    );
    Ok((report, figures))
}

/// The replayed report, the trace and the scenario's name.
pub struct Replayed {
    /// What the replay reproduced.
    pub report: crate::runtime::capture::replay::ReplayReport,
    /// The control board's trace (when asked for).
    pub trace: Option<crate::runtime::account::trace::Trace>,
    /// The record's header.
    pub header: Header,
}

/// Replays the record at `path` (refusing a corrupt, truncated or incomplete one, or one of another
/// version).
///
/// # Errors
/// As [`Reader::open`], [`Reader::validate`] and `crate::runtime::capture::replay::replay`.
pub fn replay_file(path: &Path, trace: bool) -> Result<Replayed> {
    let trailer = Reader::open(path)?.validate()?;
    let rd = Reader::open(path)?;
    let header = rd.header.clone();
    let mut s = Scenario::from_toml_str(&header.scenario_toml, Path::new("/"))
        .with_context(|| format!("--replay {}: the recorded scenario", path.display()))?;
    s.robot.params_text = header.robot_toml.clone();
    let built = s.build(trace, None).with_context(|| {
        format!(
            "--replay {}: building the recorded scenario",
            path.display()
        )
    })?;
    if built.spec.ts_ns != header.ts_ns {
        bail!(
            "--replay {}: the scenario's Ts is {} ns, the record's {} ns",
            path.display(),
            built.spec.ts_ns,
            header.ts_ns
        );
    }
    // the scenario's own run length, bounded by its check_sizes when a trace is kept
    let rows = trace.then(|| {
        usize::try_from(built.spec.cycles)
            .unwrap_or(usize::MAX)
            .min(50_000_000)
    });
    let (report, trace) = crate::runtime::capture::replay::replay(rd, &trailer, built.nodes, rows)
        .with_context(|| format!("--replay {}", path.display()))?;
    Ok(Replayed {
        report,
        trace,
        header,
    })
}

/// `deltaloop run --replay FILE [--trace F] [--out DIR] [--json]`: `args` are the paths of `--replay`,
/// `--trace` and `--out` (`run` has refused every other flag), `json` is `--json`.
///
/// # Errors
/// A bad output path, a record refused, or a replay that differs from the record.
pub(crate) fn run(args: &OutputPaths, json: bool, path: &Path) -> Result<()> {
    let mut outputs = check_trace_and_out(args, None)?;
    let r = replay_file(path, args.trace.is_some() || args.out.is_some())?;
    if let Some(trace) = &r.trace {
        stage_trace_and_out(args, &mut outputs, trace, &r.report, || {
            let mut s = Scenario::from_toml_str(&r.header.scenario_toml, Path::new("/"))?;
            s.robot.params_text = r.header.robot_toml.clone();
            let params = s.robot.params()?;
            let counts_per_rad = f64::from(params.encoder.counts_per_rev) / std::f64::consts::TAU;
            let title = format!(
                "{}: replay of {} {} {}",
                s.name, r.header.placement, r.header.mode, r.header.policy
            );
            Ok((counts_per_rad, title))
        })?;
    }
    outputs.commit()?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&r.report)?)?;
    } else {
        outln!(
            "replay of {} ({} {} {}, Ts = {} ns, recorded by deltaloop {})",
            path.display(),
            r.header.placement,
            r.header.mode,
            r.header.policy,
            r.header.ts_ns,
            r.header.deltaloop
        )?;
        out!("{}", r.report.table())?;
    }
    if !r.report.matches_record {
        bail!(
            "the replay differs from the recorded run: replayed {:?}, recorded {:?}",
            r.report.outcome(),
            r.report.recorded
        );
    }
    Ok(())
}
