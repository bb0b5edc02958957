//! `run --record FILE` and `run --replay FILE` (the format and the replay are in
//! [`crate::runtime::capture::record`] and `crate::runtime::capture::replay`).

use std::io::Write;
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};

use crate::cli::stream::run_tapped;
use crate::export::ordered::Ordered;
use crate::files::OutputSet;
use crate::runtime::capture::record::{self, Header, Outcome, Reader, Recorder};
use crate::runtime::faults::inject::FaultKind;
use crate::runtime::run::{LoopSpec, Taps};
use crate::runtime::stage::stamps::Recorded;
use crate::runtime::Nodes;
use crate::runtime::{Mode, RunReport};
use crate::scenario::Scenario;

use crate::cli::output::{check_trace_and_out, plot_title, stage_trace_and_out, OutputPaths};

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
        ts_ns: deltaloop_number::seconds_to_ns(t.ts_s),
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
        // a record's trailer has no "absent": a lost control board's tracking is NaN there (what the
        // replay computes never matches it), a lost D/A board's trips 0
        max_abs_error_counts: r
            .tracking()
            .map_or([f64::NAN; 3], |t| t.max_abs_error_counts)
            .map(f64::to_bits),
        final_joint_angles: r.final_joint_angles.map(f64::to_bits),
        final_dac_codes: r.final_dac_codes,
        periods: r.cycles,
        watchdog_trips: r.watchdog_trips.unwrap_or(0),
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
/// into `path` (staged in `outputs`, written with the rest or not at all), keeping the stamps `stamps`
/// asks for (`--timeline`, `--break-*`: rings of their own, beside the taps). Returns the report, a line
/// of figures (events, bytes per period raw and compressed) and the stamps' windows.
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
    with: crate::cli::stream::RunWith<'_>,
) -> Result<(RunReport, String, Option<Recorded>)> {
    let crate::cli::stream::RunWith { stamps, process } = with;
    let lockstep = spec.mode == Mode::Lockstep;
    // a process run's taps are memfd rings its workers push into (`runtime::process::taps`)
    let (taps, process_taps, mut drain) = match process {
        None => {
            let (t, d) = record::taps(lockstep);
            (Some(t), None, d)
        }
        Some(_) => {
            let (p, d) = crate::runtime::process::taps::ProcessTaps::events(lockstep, false)
                .context("--record: the taps of the worker processes")?;
            (None, Some(p), d)
        }
    };
    let mut done = None;
    outputs
        .add_streamed(path, |w| -> Result<()> {
            let mut counting = Counting { w, n: 0 };
            let mut rec = Recorder::new(&mut counting, header)?;
            let report = std::thread::scope(|sc| {
                let taps = Taps {
                    events: taps,
                    rows: None,
                };
                let h = std::thread::Builder::new()
                    .name("deltaloop-run".into())
                    .spawn_scoped(sc, move || -> Result<(RunReport, Option<Recorded>)> {
                        run_tapped(
                            spec,
                            nodes,
                            progress,
                            taps,
                            process.zip(process_taps),
                            stamps,
                        )
                    })
                    .context("spawning the run's thread");
                rec.drain_until_done(&mut drain);
                h.and_then(|h| h.join().map_err(|_| anyhow!("the run's thread panicked")))
            })??;
            let (report, stamped) = report;
            let (trailer, counting) = rec.finish(&drain, outcome(&report))?;
            done = Some((report, trailer, counting.n, stamped));
            Ok(())
        })
        .context("--record")?;
    let (report, trailer, file_bytes, stamped) = done.expect("set by the recording");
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
    Ok((report, figures, stamped))
}

/// The replayed report, the trace and the scenario's name.
pub struct Replayed {
    /// What the replay reproduced.
    pub report: crate::runtime::capture::replay::ReplayReport,
    /// The control board's trace (when asked for).
    pub trace: Option<crate::runtime::account::trace::Trace>,
    /// The record's header.
    pub header: Header,
    /// How the recorded scenario runs (its placement, mode, policy, wait, Ts, faults).
    pub spec: LoopSpec,
    /// The recorded scenario's name.
    pub name: String,
    /// Encoder counts per motor radian and the D/A converter (the tracking plot's and the MCAP trace's
    /// scale).
    pub scale: crate::export::mcap::Scale,
    /// Whether the hybrid wait's margin was measured at the start of the recorded run (then the replay's
    /// is another measurement, not the run's).
    pub wait_measured: bool,
}

/// The fields of the run's report a replay cannot give, by path (`missed_inputs.plant`: one key of a
/// map), when the recorded run was in `mode`, with `faults` injected and the wait's margin `measured`:
/// what real time measured rather than decided (timing histograms, noise, the causes of misses, link
/// counters), facts of the host the run was on, and a few counters the record does not hold.
pub fn not_replayed(mode: Mode, faults: bool, measured: bool) -> Vec<&'static str> {
    let mut v = vec!["clock"];
    if measured {
        v.extend(["wait", "wait_margin_ns"]);
    }
    if mode == Mode::Realtime {
        v.extend(["misses_by_cause", "noise", "dropped_latches"]);
    }
    v.extend(["nodes", "links", "link_counters"]);
    if faults {
        v.push("injected");
    }
    v.extend([
        "cores",
        "workers",
        "missed_inputs.plant",
        "overruns",
        "stale_frames",
        "skipped_samples",
        "mlockall",
        "locked_kb",
        "host_rt",
    ]);
    v
}

/// The fields a replay gives from the latches' instants in the record, unless it could not keep them
/// ([`crate::runtime::capture::replay::Deadlines`]).
const DEADLINE_FIELDS: [&str; 5] = [
    "deadlines_checked",
    "deadline_misses",
    "miss_ratio",
    "late_latches",
    "e2e_latency_ns",
];

impl Replayed {
    /// The replay as the recorded run's report (`report.json`, `--json`): the schema of `run`'s, every
    /// field the replay reproduces equal to the recorded run's, the others null and named in a
    /// `not_replayed` list ([`not_replayed`]); a `replay` object tells whether it matched the record.
    ///
    /// # Errors
    /// Only on a bug (the report does not serialize).
    pub fn run_report(&self) -> Result<Ordered> {
        use crate::runtime::account::run_report::{ControlFigures, Percentiles, Tracking};
        use std::collections::BTreeMap;
        let (rep, spec) = (&self.report, &self.spec);
        let names = ["plant", "encoder", "control", "dac"];
        let depth = match spec.policy {
            crate::runtime::Policy::Chained => 0,
            crate::runtime::Policy::Pipelined => 3,
        };
        let checkable = rep.periods.saturating_sub(1 + depth);
        let deadlines = rep.deadlines.clone().unwrap_or_default();
        let missed = (0..checkable).filter(|&s| !deadlines.sample_on_time(s));
        let misses_by_cause = crate::runtime::account::causes::attribute(missed, depth, &[]);
        let misses = misses_by_cause.total();
        let mut steps = BTreeMap::new();
        let mut missed_inputs = BTreeMap::new();
        for (i, n) in names.into_iter().enumerate() {
            steps.insert(n, rep.steps[i]);
            missed_inputs.insert(n, if i == 0 { 0 } else { rep.missed_inputs[i - 1] });
        }
        let report = RunReport {
            placement: spec.placement.name.clone(),
            placement_spec: spec.placement.spec(),
            isolation: spec.isolation,
            process_link: None,
            mode: spec.mode,
            policy: spec.policy,
            overrun: spec.overrun,
            wait: spec.wait.to_string(),
            wait_mode: spec.wait.mode(),
            wait_margin_ns: match spec.wait {
                crate::runtime::time::wait::Wait::Hybrid { margin_ns } => Some(margin_ns),
                _ => None,
            },
            clock: crate::runtime::time::clock::Timebase::Instant,
            ts_s: spec.ts_ns as f64 * 1e-9,
            cycles: rep.periods,
            cycles_requested: spec.cycles,
            // a record refuses panics, and a trip does not end the run: only Ctrl-C ends it early
            interrupted: rep.periods < spec.cycles,
            deadlines_checked: checkable,
            deadline_misses: misses,
            misses_by_cause,
            first_misses: Vec::new(),
            own_work: None,
            noise: Vec::new(),
            miss_ratio: if checkable > 0 {
                misses as f64 / checkable as f64
            } else {
                0.0
            },
            late_latches: deadlines.late,
            full_links: rep.full_sends.iter().sum(),
            watchdog_trips: Some(rep.watchdog_trips),
            drive_watchdog_trips: rep.drive_watchdog_zeros,
            dropped_latches: 0,
            e2e_latency_ns: Percentiles::from(deadlines.e2e.summary()),
            nodes: BTreeMap::new(),
            links: BTreeMap::new(),
            link_counters: BTreeMap::new(),
            control: Some(ControlFigures {
                tracking: Tracking {
                    max_abs_error_counts: rep.max_abs_error_counts,
                    following_error_of_limit: rep.following_error_of_limit,
                },
                trip: rep.trip_report.clone(),
            }),
            panics: Vec::new(),
            injected: Vec::new(),
            process_fault: None,
            remote_workers: Vec::new(),
            process_faults: Vec::new(),
            cores: BTreeMap::new(),
            workers: Vec::new(),
            missed_inputs,
            overruns: BTreeMap::new(),
            stale_frames: BTreeMap::new(),
            steps,
            skipped_samples: BTreeMap::new(),
            dac_saturated: Some(rep.dac_saturated),
            faults: Some(rep.faults),
            plant_fault: rep.plant_fault.as_ref().map(|f| f.0.clone()),
            plant_fault_t_s: rep.plant_fault.as_ref().and_then(|f| f.1),
            final_dac_codes: rep.final_dac_codes,
            mlockall: None,
            locked_kb: None,
            host_rt: None,
            trace: None,
            encoder_stats: Default::default(),
            dac_stats: Default::default(),
            latch_counters: Default::default(),
            final_joint_angles: rep.final_joint_angles,
            histograms: Vec::new(),
        };
        let mut v = Ordered::of(&report)?;
        let mut gone = not_replayed(spec.mode, !spec.faults.is_empty(), self.wait_measured);
        if rep.deadlines.is_none() {
            gone.extend(DEADLINE_FIELDS);
            gone.push("misses_by_cause");
        }
        gone.sort_unstable();
        gone.dedup();
        for path in &gone {
            if let Some(at) = v.at_mut(path) {
                *at = Ordered::Leaf(serde_json::Value::Null);
            }
        }
        v.push("not_replayed", Ordered::of(&gone)?);
        v.push(
            "replay",
            Ordered::of(&serde_json::json!({
                "recorded_by": self.header.deltaloop,
                "matches_record": rep.matches_record,
                "intervals": rep.intervals,
                "latches": rep.latches,
            }))?,
        );
        Ok(v)
    }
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
    let wait_measured = s.timing.wait == crate::runtime::time::wait::WaitMode::Hybrid
        && s.timing.wait_margin_us.is_none();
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
    // the scenario's own run length, bounded by its check_sizes when a trace is kept (and by the
    // trace's own cap, trace::MAX_ROWS, when it is made)
    let rows = trace.then(|| usize::try_from(built.spec.cycles).unwrap_or(usize::MAX));
    let scale = crate::export::mcap::Scale {
        counts_per_rad: f64::from(built.nodes.plant.params().encoder.counts_per_rev)
            / std::f64::consts::TAU,
        dac: deltaloop_sim::dac::Dac::new(built.nodes.plant.params().dac)?,
    };
    let depth = match built.spec.policy {
        crate::runtime::Policy::Chained => 0,
        crate::runtime::Policy::Pipelined => 3,
    };
    let (report, trace) =
        crate::runtime::capture::replay::replay(rd, &trailer, built.nodes, rows, depth)
            .with_context(|| format!("--replay {}", path.display()))?;
    Ok(Replayed {
        report,
        trace,
        header,
        spec: built.spec,
        name: s.name,
        scale,
        wait_measured,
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
    let report = r.run_report()?;
    if let Some(trace) = &r.trace {
        stage_trace_and_out(args, &mut outputs, trace, &report, || {
            let spec = &r.spec;
            let title = plot_title(
                &r.name,
                &spec.placement.name,
                spec.mode,
                spec.policy,
                spec.ts_ns as f64 * 1e-9,
            );
            Ok((r.scale, title))
        })?;
    }
    outputs.commit()?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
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
