//! The report of a process run in which worker processes died or hung (not the plant's: without the
//! plant there is nothing to report). The survivors' records are all the report is made of: the lost
//! workers' stages are absent from the records `collect` reads (`Gathered::assemble`'s `absent`), so
//! their figures (their nodes, histograms, and the links with an end in a lost process) are absent from
//! the report; each lost worker gets a `process_faults` entry saying which stages are missing and why,
//! with the fault, its detection and the time to the safe state read from the surviving plant's log,
//! and a `workers[]` entry marked `lost`.

use super::watch::Seen;
use crate::runtime::account::process_fault::ProcessFault;
use crate::runtime::account::run_report::{RunReport, WorkerReport};
use crate::runtime::faults::inject::{first_safe_state, Event};
use crate::runtime::placement::NodeId;
use crate::runtime::stage::handback::{PlantBack, StageBack, LINK_NAMES};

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

/// The `workers[]` entries of the lost workers `faults` (worker `w` pinned to `cores[w]`, running
/// `nodes(w)`), by their index in the placement: their pid, the periods they had stepped when lost, no
/// values of their own (they handed nothing back).
pub(super) fn workers(
    faults: &[Seen],
    cores: &[usize],
    nodes: &dyn Fn(usize) -> Vec<NodeId>,
) -> Vec<(usize, WorkerReport)> {
    faults
        .iter()
        .map(|f| {
            (
                f.worker,
                WorkerReport {
                    nodes: nodes(f.worker).iter().map(|n| n.name()).collect(),
                    core: cores.get(f.worker).copied(),
                    pid: f.pid,
                    periods: f.period,
                    release_jitter_ns: Default::default(),
                    busy_ns: Default::default(),
                    skipped_periods: 0,
                    sched_fifo: None,
                    lost: true,
                },
            )
        })
        .collect()
}

/// Puts the lost workers into `report` (computed from the survivors' records): every fault in
/// `process_faults`, the first also in `process_fault` (where the readers of a single fault find it),
/// and each lost worker in `workers[]` at its place in the placement.
pub(super) fn add(
    report: &mut RunReport,
    faults: Vec<ProcessFault>,
    mut lost: Vec<(usize, WorkerReport)>,
) {
    report.process_fault = faults.first().cloned();
    report.process_faults = faults;
    lost.sort_by_key(|l| l.0);
    for (w, entry) in lost {
        let at = w.min(report.workers.len());
        report.workers.insert(at, entry);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;

    fn fault(worker: usize, pid: u32, nodes: &'static str, period: u64) -> ProcessFault {
        ProcessFault {
            worker,
            pid,
            nodes: nodes.to_string(),
            what: "killed by signal 9 (SIGKILL)".into(),
            hung: false,
            injected: None,
            period,
            at_ns: period * 1_000_000,
            detected_by: "its exit".into(),
            detected_at_ns: period * 1_000_000 + 500_000,
            hang_bound_ms: 1_000.0,
            missing_stages: vec![nodes],
            lost_links: Vec::new(),
            safe_state: "not reached before the run's end".into(),
            safe_state_at_ns: None,
            time_to_safe_state_ms: None,
        }
    }

    /// Two workers lost out of three (a placement of three processes, which needs three cores to run):
    /// the report made of the survivor's records lists both faults, the first also as `process_fault`,
    /// and `workers[]` holds all three in the placement's order, the two lost ones marked with their pid
    /// and the periods they had stepped.
    #[test]
    fn two_lost_workers_are_each_in_the_report() {
        let mut s = crate::scenario::Scenario::default();
        s.timing.cycles = 200;
        s.timing.ts_s = 1e-3;
        let built = s.build(false, None).expect("the default scenario builds");
        let mut report = crate::runtime::run::run_loop(
            &built.spec,
            built.nodes,
            |_| {},
            &AtomicBool::new(false),
        )
        .expect("the run");
        // the survivor: the plant's worker alone
        report.workers.truncate(1);
        let seen = |worker: usize, pid: u32, period: u64| Seen {
            worker,
            pid,
            what: "killed by signal 9 (SIGKILL)".into(),
            hung: false,
            injected: None,
            period,
            at_ns: 0,
            detected_by: "its exit".into(),
            detected_at_ns: 0,
        };
        let seens = [seen(2, 4002, 90), seen(1, 4001, 120)];
        let nodes = |w: usize| match w {
            1 => vec![NodeId::Control],
            _ => vec![NodeId::Dac],
        };
        let lost = workers(&seens, &[0, 1, 2], &nodes);
        let faults = vec![fault(2, 4002, "dac", 90), fault(1, 4001, "control", 120)];
        add(&mut report, faults.clone(), lost);
        assert_eq!(
            report.process_fault.as_ref(),
            Some(&faults[0]),
            "the first seen"
        );
        assert_eq!(report.process_faults, faults);
        let v = serde_json::to_value(&report).unwrap();
        let ws = v["workers"].as_array().unwrap();
        assert_eq!(ws.len(), 3);
        assert!(ws[0].get("lost").is_none());
        for (w, pid, node, periods) in [(1, 4001, "control", 120), (2, 4002, "dac", 90)] {
            assert_eq!(ws[w]["lost"], true, "{}", ws[w]);
            assert_eq!(ws[w]["pid"], pid);
            assert_eq!(ws[w]["nodes"], serde_json::json!([node]));
            assert_eq!(ws[w]["periods"], periods);
            assert_eq!(ws[w]["core"], w);
        }
        assert_eq!(v["process_faults"].as_array().unwrap().len(), 2);
        let text = report.table();
        assert_eq!(text.matches("PROCESS FAULT:").count(), 2, "{text}");
    }
}
