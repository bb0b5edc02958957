//! `--timeline` in a process run: each worker process keeps the stamps of the stages it holds and of its
//! own periods (a `StampSet` of its own, in rings allocated before the run, as a threaded run's), and
//! hands them back with its records ([`StampsBack`], plain numbers); the parent puts the windows of
//! every worker together ([`merge`]) and cuts the timeline's periods from the whole run's span, as
//! `StampSet::into_windows` does. The flight recorder (`--break-*`) is not here: its break state is
//! shared by every stage while the run lasts (`stamps::Watch`), which across processes would need a
//! mapping of its own.

use serde::{Deserialize, Serialize};

use crate::runtime::placement::NodeId;
use crate::runtime::stage::stamps::{
    Latch, Period, StampSet, StampSpec, Step, TimelineWindow, Window,
};

/// What a worker's job says of the timeline: its periods and its first period (none: the last ones).
pub type TimelineJob = Option<(u64, Option<u64>)>;

/// The job's form of `spec`'s timeline (none without one; breaks are refused before a process run).
pub fn job_of(spec: Option<&StampSpec>) -> TimelineJob {
    spec.and_then(|s| s.timeline).map(|t| (t.periods, t.from))
}

/// Entries of a ring: (period or sample, the fields as `N` numbers).
pub type Entries<const N: usize> = Vec<(u64, [u64; N])>;

/// A worker's stamps, handed back: its periods, the steps of each stage it holds, the plant's D/A
/// values if it holds the plant. Each entry is (period or sample, the fields as numbers).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StampsBack {
    /// Its periods: release, begin, end, gap tag, data period.
    pub periods: Entries<5>,
    /// Each stage's steps (plant, encoder, control, dac), for the stages it holds.
    pub steps: [Option<Entries<6>>; 4],
    /// The D/A values by sample (with the plant).
    pub latches: Option<Entries<3>>,
}

/// The stamp set of a worker process of a run of `workers` workers, whose D/A board is `depth` periods
/// behind, of period `ts_ns`: as a threaded run's, with no break state.
pub fn set(job: (u64, Option<u64>), workers: usize, depth: u64, ts_ns: u64) -> StampSet {
    let spec = StampSpec {
        timeline: Some(TimelineWindow {
            periods: job.0,
            from: job.1,
        }),
        breaks: None,
    };
    StampSet::new(&spec, workers, depth, ts_ns, 0)
}

/// After the run (the stages' stamps taken back): worker `me`'s stamps, of the stages `held`.
pub fn pack(set: StampSet, me: usize, held: &[NodeId]) -> StampsBack {
    let mut back = StampsBack::default();
    let period = |p: &Period| {
        [
            p.release_ns,
            p.begin_ns,
            p.end_ns,
            u64::from(p.gap),
            p.data_period,
        ]
    };
    let step = |s: &Step| {
        [
            s.start_ns,
            s.end_ns,
            s.input_sample_ns,
            s.taken_ns,
            s.sent_sample_ns,
            s.from_period,
        ]
    };
    let steps = |v: Vec<(u64, Step)>| v.iter().map(|(k, s)| (*k, step(s))).collect::<Vec<_>>();
    if let Some(mut w) = set.workers.into_iter().nth(me) {
        w.ring.finish();
        back.periods = w
            .ring
            .entries()
            .iter()
            .map(|(k, p)| (*k, period(p)))
            .collect();
    }
    if let Some(mut plant) = set.plant {
        if held.contains(&NodeId::Plant) {
            plant.finish();
            back.steps[0] = Some(steps(plant.steps.entries()));
            back.latches = Some(
                plant
                    .latches
                    .entries()
                    .iter()
                    .map(|(k, l)| (*k, [l.sent_ns, l.received_ns, l.latched_ns]))
                    .collect(),
            );
        }
    }
    for (b, ring) in set.boards.into_iter().enumerate() {
        if let Some(mut ring) = ring {
            if held.contains(&NodeId::ALL[b + 1]) {
                ring.finish();
                back.steps[b + 1] = Some(steps(ring.entries()));
            }
        }
    }
    back
}

/// The timeline of a process run from each worker's stamps (`backs[w]`: worker `w`'s), its periods cut
/// as `timeline` says from the whole run's span (as `StampSet::into_windows` cuts a threaded run's).
pub fn merge(backs: Vec<StampsBack>, timeline: TimelineWindow) -> Window {
    let period = |a: &[u64; 5]| Period {
        release_ns: a[0],
        begin_ns: a[1],
        end_ns: a[2],
        gap: a[3] as u8,
        data_period: a[4],
    };
    let step = |a: &[u64; 6]| Step {
        start_ns: a[0],
        end_ns: a[1],
        input_sample_ns: a[2],
        taken_ns: a[3],
        sent_sample_ns: a[4],
        from_period: a[5],
    };
    let mut all = Window::default();
    for b in backs {
        all.workers
            .push(b.periods.iter().map(|(k, p)| (*k, period(p))).collect());
        for (i, s) in b.steps.into_iter().enumerate() {
            if let Some(s) = s {
                all.steps[i] = s.iter().map(|(k, a)| (*k, step(a))).collect();
            }
        }
        if let Some(l) = b.latches {
            all.latches = l
                .iter()
                .map(|(k, a)| {
                    (
                        *k,
                        Latch {
                            sent_ns: a[0],
                            received_ns: a[1],
                            latched_ns: a[2],
                        },
                    )
                })
                .collect();
        }
    }
    match (timeline.from, all.span()) {
        (Some(f), _) => all.between(f, f + timeline.periods - 1),
        (None, Some((_, hi))) => {
            let lo = (hi + 1).saturating_sub(timeline.periods);
            all.between(lo, hi)
        }
        (None, None) => all,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two workers' stamps, packed in their processes and merged in the parent, give the window the one
    /// stamp set of a threaded run gives: the same periods, steps and D/A values, cut to the same span.
    #[test]
    fn two_workers_stamps_merge_into_the_threaded_runs_window() {
        let job = (5, None);
        let mut whole = set(job, 2, 0, 1000);
        let mut parts = [set(job, 2, 0, 1000), set(job, 2, 0, 1000)];
        // worker 0 holds the plant, encoder and dac; worker 1 the control board
        let held: [&[NodeId]; 2] = [
            &[NodeId::Plant, NodeId::Encoder, NodeId::Dac],
            &[NodeId::Control],
        ];
        for k in 0..9u64 {
            for (w, part) in parts.iter_mut().enumerate() {
                let p = Period {
                    release_ns: k * 1000,
                    begin_ns: k * 1000 + 1,
                    end_ns: k * 1000 + 2 + w as u64,
                    gap: 0,
                    data_period: k,
                };
                for s in [&mut whole, part] {
                    *s.workers[w].ring.slot(k).unwrap() = p;
                }
            }
            for (b, owner) in [(0usize, 0usize), (1, 1), (2, 0)] {
                let st = Step {
                    start_ns: k * 1000 + 10 * b as u64,
                    end_ns: k * 1000 + 10 * b as u64 + 5,
                    ..Step::default()
                };
                for s in [&mut whole, &mut parts[owner]] {
                    *s.boards[b].as_mut().unwrap().slot(k).unwrap() = st;
                }
            }
            let l = Latch {
                sent_ns: k,
                received_ns: k + 1,
                latched_ns: k + 2,
            };
            for s in [&mut whole, &mut parts[0]] {
                let plant = s.plant.as_mut().unwrap();
                *plant.latches.slot(k).unwrap() = l;
                plant.steps.slot(k).unwrap().start_ns = k;
            }
        }
        let spec = StampSpec {
            timeline: Some(TimelineWindow {
                periods: 5,
                from: None,
            }),
            breaks: None,
        };
        let (Some(want), _) = whole.into_windows(&spec) else {
            panic!("a timeline")
        };
        let [a, b] = parts;
        let backs = vec![pack(a, 0, held[0]), pack(b, 1, held[1])];
        let got = merge(backs, spec.timeline.unwrap());
        assert_eq!(got.workers, want.workers);
        assert_eq!(got.steps, want.steps);
        assert_eq!(got.latches, want.latches);
        assert_eq!(got.span(), Some((4, 8)));
    }
}
