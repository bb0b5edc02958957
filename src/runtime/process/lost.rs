//! The report of a process run in which a worker process died or hung (not the plant's: without the
//! plant there is nothing to report). The survivors' records are all the report is made of: the lost
//! worker's stages stand in as records of stages that never ran (built from the scenario, never
//! stepped) only so that the one `collect` can run; every figure of theirs is then taken out of the
//! report (their nodes, histograms, and the links with an end in the lost process), and its
//! `process_fault` says which stages are missing and why, with the fault, its detection and the time to
//! the safe state read from the surviving plant's log.

use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};

use super::watch::Seen;
use super::ProcessError;
use crate::runtime::account::process_fault::ProcessFault;
use crate::runtime::account::run_report::RunReport;
use crate::runtime::faults::inject::{first_safe_state, Event};
use crate::runtime::placement::NodeId;
use crate::runtime::run::{local_link, stages_of, LoopSpec};
use crate::runtime::stage::handback::{records, PlantBack, StageBack, LINK_NAMES};
use crate::scenario::Scenario;

/// Records of `missing`'s stages as they stand before a run: the scenario's nodes built and never
/// stepped, behind links of this process (no counter counts anything).
///
/// # Errors
/// [`ProcessError::Job`] when the scenario does not build (it built in every worker already).
pub(super) fn stand_ins(
    scenario: &Scenario,
    spec: &LoopSpec,
    missing: &[NodeId],
) -> Result<Vec<StageBack>, ProcessError> {
    let built = scenario
        .build(false, None)
        .map_err(|e| ProcessError::Job(format!("the scenario does not build: {e}")))?;
    let spec = LoopSpec {
        trace: false,
        keep_period_work: false,
        faults: Vec::new(),
        ..spec.clone()
    };
    let (kind, cap) = (spec.link, spec.link_capacity);
    let links = crate::runtime::run::Links {
        counts: local_link::<CountsSample>(kind, cap, LINK_NAMES[0], 0)?,
        states: local_link::<JointStates>(kind, cap, LINK_NAMES[1], 1)?,
        commands: local_link::<Commands>(kind, cap, LINK_NAMES[2], 2)?,
        codes: local_link::<DacCodes>(kind, cap, LINK_NAMES[3], 3)?,
    };
    let mut stages = stages_of(&spec, built.nodes, links)?;
    Ok(records(&mut stages, missing, None))
}

/// The safe state the surviving plant's record shows after `from_ns` (ns of run time): in words, and its
/// instant when logged (a run with `--inject` logs the plant's events, the first 64 of them).
fn safe_state(plant: &PlantBack, stage: &StageBack, from_ns: u64) -> (String, Option<u64>) {
    let events = stage.faults.as_deref().map_or(&[][..], |f| f.events());
    let why_not = match stage.faults.as_deref() {
        None => "its instant is logged only in a run with --inject",
        Some(f) if f.log_overflow > 0 => {
            "its instant is not logged: the plant's log of 64 events was full before it"
        }
        Some(_) => "its instant is not logged",
    };
    match first_safe_state(events, from_ns) {
        Some(e) => {
            let what = match e.event {
                Event::WatchdogZero => "the D/A board's watchdog wrote zero volts",
                Event::DriveTrip => "the drive's watchdog cut the motor (zero volts on it)",
                _ => "zero codes latched",
            };
            (what.to_string(), Some(e.at_ns))
        }
        None => {
            let mut seen = Vec::new();
            if plant.latches.watchdog_zeros > 0 {
                seen.push("the D/A board's watchdog wrote zero volts");
            }
            if plant.drive_watchdog_trips > 0 {
                seen.push("the drive's watchdog cut the motor");
            }
            if seen.is_empty() {
                ("not reached before the run's end".to_string(), None)
            } else {
                (format!("{} ({why_not})", seen.join("; ")), None)
            }
        }
    }
}

/// The `process_fault` of `seen`, the worker that ran `missing`, from the surviving plant's records.
pub(super) fn fault(
    seen: &Seen,
    nodes: &str,
    missing: &[NodeId],
    plant_stage: &StageBack,
    plant: &PlantBack,
    hang_bound_ns: u64,
) -> ProcessFault {
    let (safe, at) = safe_state(plant, plant_stage, seen.at_ns);
    let lost_links = (0..4)
        .filter(|&i| {
            missing.contains(&NodeId::ALL[i]) || missing.contains(&NodeId::ALL[(i + 1) % 4])
        })
        .map(|i| LINK_NAMES[i])
        .collect();
    ProcessFault {
        worker: seen.worker,
        pid: seen.pid,
        nodes: nodes.to_string(),
        what: seen.what.clone(),
        hung: seen.hung,
        injected: seen.injected.map(|i| i.to_string()),
        period: seen.period,
        at_ns: seen.at_ns,
        detected_by: seen.detected_by.clone(),
        detected_at_ns: seen.detected_at_ns,
        hang_bound_ms: hang_bound_ns as f64 * 1e-6,
        missing_stages: missing.iter().map(|n| n.name()).collect(),
        lost_links,
        safe_state: safe,
        safe_state_at_ns: at,
        time_to_safe_state_ms: at.map(|a| a.saturating_sub(seen.at_ns) as f64 * 1e-6),
    }
}

/// Takes the stand-ins' figures out of `report` (computed with them): the missing nodes' entries, their
/// histograms, and the links with an end in the lost process.
pub(super) fn cut(report: &mut RunReport, missing: &[NodeId], lost_links: &[&'static str]) {
    for n in missing {
        let name = n.name();
        report.nodes.remove(name);
        report.missed_inputs.remove(name);
        report.overruns.remove(name);
        report.stale_frames.remove(name);
        report.skipped_samples.remove(name);
        report.steps.remove(name);
        report.cores.remove(name);
    }
    for l in lost_links {
        report.links.remove(l);
        report.link_counters.remove(l);
    }
    let node_tags: Vec<String> = missing
        .iter()
        .map(|n| format!("node_{}", n.name()))
        .collect();
    let link_tags: Vec<String> = lost_links
        .iter()
        .map(|l| format!("link_{}", l.replace("->", "_")))
        .collect();
    report
        .histograms
        .retain(|(tag, _)| !node_tags.contains(tag) && !link_tags.contains(tag));
}
