//! `--timeline` and the flight recorder (`--break-*`) in a process run: each worker process keeps the
//! stamps of the stages it holds and of its own periods (a `StampSet` of its own, in rings allocated
//! before the run, as a threaded run's), and hands them back with its records ([`StampsBack`], plain
//! numbers); the parent puts the windows of every worker together ([`merge`]) and cuts the timeline's
//! periods from the whole run's span, as `StampSet::into_windows` does.
//!
//! The break state (`stamps::Watch`: the thresholds, the breaks announced, each worker's last gaps, the
//! stop the last break asks for) is shared by every stage while the run lasts: in a process run it is
//! one memfd mapping the parent makes for the run (`watch_mapping`) and every worker process maps
//! from its inherited fd ([`BreaksJob::fd`]), so the plant's worker announces a break and every other
//! worker's rings freeze its window and stop where a threaded run's would. Each worker hands back the
//! windows its rings froze, and the plant's worker the breaks; the parent merges each break's windows
//! as the timeline's.

use std::os::fd::RawFd;
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::control::ControlError;
use super::mapping::Mapping;
use crate::runtime::placement::NodeId;
use crate::runtime::stage::stamps::{
    Break, BreakKind, BreakSpec, Cause, Latch, Period, StampSet, StampSpec, Step, TimelineWindow,
    Watch, WatchRef, Window,
};

/// What a worker's job says of the timeline: its periods and its first period (none: the last ones).
pub type TimelineJob = Option<(u64, Option<u64>)>;

/// The job's form of `spec`'s timeline (none without one).
pub fn job_of(spec: Option<&StampSpec>) -> TimelineJob {
    spec.and_then(|s| s.timeline).map(|t| (t.periods, t.from))
}

/// What a worker's job says of the breaks (`--break-*`): the spec's values (the rings' lengths come
/// from them) and the inherited fd of the run's break state.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BreaksJob {
    /// The inherited fd of the break state's mapping (`watch_mapping`).
    pub fd: RawFd,
    /// `BreakSpec::latency_ns`.
    pub latency_ns: Option<u64>,
    /// `BreakSpec::on_miss`, by the causes' names.
    pub on_miss: Option<Vec<String>>,
    /// `BreakSpec::periods`.
    pub periods: u64,
    /// `BreakSpec::count`.
    pub count: u64,
}

impl BreaksJob {
    /// The job's form of `spec`, the mapping's fd `fd` in the worker.
    pub fn of(spec: &BreakSpec, fd: RawFd) -> BreaksJob {
        BreaksJob {
            fd,
            latency_ns: spec.latency_ns,
            on_miss: spec
                .on_miss
                .as_ref()
                .map(|c| c.iter().map(|c| c.name().to_string()).collect()),
            periods: spec.periods,
            count: spec.count,
        }
    }

    /// The spec again (an unknown cause name is dropped: the parent wrote them).
    pub fn spec(&self) -> BreakSpec {
        BreakSpec {
            latency_ns: self.latency_ns,
            on_miss: self
                .on_miss
                .as_ref()
                .map(|c| c.iter().filter_map(|n| Cause::parse(n)).collect()),
            periods: self.periods,
            count: self.count,
        }
    }
}

/// The break state of a process run asking for `spec`'s breaks, whose D/A board is `depth` periods
/// behind, of period `ts_ns`, its stops landing `stop_margin` periods ahead: in a mapping for the run,
/// to hand to every worker ([`Mapping::hand_to`]).
///
/// # Errors
/// [`ControlError::Os`] when the mapping cannot be made.
pub(super) fn watch_mapping(
    spec: &BreakSpec,
    depth: u64,
    ts_ns: u64,
    stop_margin: u64,
) -> Result<Mapping<Watch>, ControlError> {
    Mapping::with(
        c"deltaloop:breaks",
        Watch::new(spec, depth, ts_ns, stop_margin),
    )
}

/// Hands the break state `m` to the worker `cmd` will start: the job's form of `spec` with its fd.
pub(super) fn hand_to(m: &Mapping<Watch>, spec: &BreakSpec, cmd: &mut Command) -> BreaksJob {
    BreaksJob::of(spec, m.hand_to(cmd))
}

/// A worker process's stamp set for the job's `timeline` and `breaks` (none: neither asked), in a run
/// of `workers` workers whose D/A board is `depth` periods behind, of period `ts_ns`: as a threaded
/// run's, the break state the parent's mapping (mapped here for the process's life).
///
/// # Errors
/// [`ControlError`] when the break state's fd is no mapping of it.
pub fn set(
    timeline: TimelineJob,
    breaks: Option<&BreaksJob>,
    workers: usize,
    depth: u64,
    ts_ns: u64,
) -> Result<Option<StampSet>, ControlError> {
    if timeline.is_none() && breaks.is_none() {
        return Ok(None);
    }
    let spec = StampSpec {
        timeline: timeline.map(|(periods, from)| TimelineWindow { periods, from }),
        breaks: breaks.map(BreaksJob::spec),
    };
    let watch = match breaks {
        Some(b) => Some(WatchRef::Mapped(super::mapping::open_for_life::<Watch>(
            b.fd,
        )?)),
        None => None,
    };
    Ok(Some(StampSet::with_watch(
        &spec, workers, depth, ts_ns, watch,
    )))
}

/// Entries of a ring: (period or sample, the fields as `N` numbers).
pub type Entries<const N: usize> = Vec<(u64, [u64; N])>;

/// Some periods of a worker's stamps: its periods, the steps of each stage it holds, the plant's D/A
/// values if it holds the plant. Each entry is (period or sample, the fields as numbers).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Part {
    /// Its periods: release, begin, end, gap tag, data period.
    pub periods: Entries<5>,
    /// Each stage's steps (plant, encoder, control, dac), for the stages it holds.
    pub steps: [Option<Entries<6>>; 4],
    /// The D/A values by sample (with the plant).
    pub latches: Option<Entries<3>>,
}

/// One break as the plant's worker hands it back: sample, detected, kind (0 a miss, 1 a latency), the
/// latency in ns if latched, the cause seen (its index in `Cause::ALL`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BreakBack {
    /// `Break::sample`.
    pub sample: u64,
    /// `Break::detected`.
    pub detected: u64,
    /// 0: a miss; 1: a latency.
    pub kind: u8,
    /// The latency, ns (a latency break that latched).
    pub latency_ns: Option<u64>,
    /// The cause seen, its index in `Cause::ALL`.
    pub seen: Option<u8>,
}

impl BreakBack {
    fn of(b: &Break) -> BreakBack {
        let (kind, latency_ns) = match b.kind {
            BreakKind::Miss => (0, None),
            BreakKind::Latency(l) => (1, l),
        };
        BreakBack {
            sample: b.sample,
            detected: b.detected,
            kind,
            latency_ns,
            seen: b.seen.map(|c| c as u8),
        }
    }

    fn brk(&self) -> Break {
        Break {
            sample: self.sample,
            detected: self.detected,
            kind: match self.kind {
                0 => BreakKind::Miss,
                _ => BreakKind::Latency(self.latency_ns),
            },
            seen: self
                .seen
                .and_then(|i| Cause::ALL.get(usize::from(i)).copied()),
        }
    }
}

/// A worker's stamps, handed back: the periods its rings hold, each break's window they froze, and (the
/// plant's worker) the breaks.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StampsBack {
    /// What its rings hold at the end (the timeline's periods among them).
    pub whole: Part,
    /// Each break's window, as its rings froze it.
    pub frozen: Vec<Part>,
    /// The breaks (the plant's worker only: its stage announces them).
    pub breaks: Vec<BreakBack>,
}

fn period_nums(p: &Period) -> [u64; 5] {
    [
        p.release_ns,
        p.begin_ns,
        p.end_ns,
        u64::from(p.gap),
        p.data_period,
    ]
}

fn step_nums(s: &Step) -> [u64; 6] {
    [
        s.start_ns,
        s.end_ns,
        s.input_sample_ns,
        s.taken_ns,
        s.sent_sample_ns,
        s.from_period,
    ]
}

fn nums<T, const N: usize>(v: Vec<(u64, T)>, f: impl Fn(&T) -> [u64; N]) -> Entries<N> {
    v.iter().map(|(k, t)| (*k, f(t))).collect()
}

/// After the run, every worker ended (the stages' stamps taken back): worker `me`'s stamps, of the
/// stages `held`.
pub fn pack(set: StampSet, me: usize, held: &[NodeId]) -> StampsBack {
    let latch_nums = |l: &Latch| [l.sent_ns, l.received_ns, l.latched_ns];
    let mut back = StampsBack::default();
    let mut frozen: Vec<Part> = Vec::new();
    if let Some(mut w) = set.workers.into_iter().nth(me) {
        w.ring.finish();
        back.whole.periods = nums(w.ring.entries(), period_nums);
        for b in 0..w.ring.frozen_count() {
            part_at(&mut frozen, b).periods = nums(w.ring.frozen(b), period_nums);
        }
    }
    if let Some(mut plant) = set.plant {
        if held.contains(&NodeId::Plant) {
            plant.finish();
            back.whole.steps[0] = Some(nums(plant.steps.entries(), step_nums));
            back.whole.latches = Some(nums(plant.latches.entries(), latch_nums));
            for b in 0..plant.steps.frozen_count() {
                let f = part_at(&mut frozen, b);
                f.steps[0] = Some(nums(plant.steps.frozen(b), step_nums));
                f.latches = Some(nums(plant.latches.frozen(b), latch_nums));
            }
            back.breaks = plant.breaks.iter().map(BreakBack::of).collect();
        }
    }
    for (b, ring) in set.boards.into_iter().enumerate() {
        if let Some(mut ring) = ring {
            if held.contains(&NodeId::ALL[b + 1]) {
                ring.finish();
                back.whole.steps[b + 1] = Some(nums(ring.entries(), step_nums));
                for f in 0..ring.frozen_count() {
                    part_at(&mut frozen, f).steps[b + 1] = Some(nums(ring.frozen(f), step_nums));
                }
            }
        }
    }
    back.frozen = frozen;
    back
}

/// Break `b`'s part in `frozen`, made (empty) with those before it if missing.
fn part_at(frozen: &mut Vec<Part>, b: usize) -> &mut Part {
    if frozen.len() <= b {
        frozen.resize_with(b + 1, Part::default);
    }
    &mut frozen[b]
}

/// One window from each worker's part of it (`parts[w]`: worker `w`'s).
fn window_of<'a>(parts: impl Iterator<Item = &'a Part>) -> Window {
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
    for b in parts {
        all.workers
            .push(b.periods.iter().map(|(k, p)| (*k, period(p))).collect());
        for (i, s) in b.steps.iter().enumerate() {
            if let Some(s) = s {
                all.steps[i] = s.iter().map(|(k, a)| (*k, step(a))).collect();
            }
        }
        if let Some(l) = &b.latches {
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
    all
}

/// The timeline and the breaks of a process run from each worker's stamps (`backs[w]`: worker `w`'s):
/// the timeline's periods cut as `timeline` says from the whole run's span (as
/// `StampSet::into_windows` cuts a threaded run's; none without one), each break with its window put
/// together from every worker's frozen part.
pub fn merge(
    backs: Vec<StampsBack>,
    timeline: Option<TimelineWindow>,
) -> (Option<Window>, Vec<(Break, Window)>) {
    let none = Part::default();
    let breaks: Vec<BreakBack> = backs
        .iter()
        .map(|b| b.breaks.clone())
        .max_by_key(Vec::len)
        .unwrap_or_default();
    let windows = breaks
        .iter()
        .enumerate()
        .map(|(i, brk)| {
            let parts = backs.iter().map(|b| b.frozen.get(i).unwrap_or(&none));
            (brk.brk(), window_of(parts))
        })
        .collect();
    let timeline = timeline.map(|t| t.cut(window_of(backs.iter().map(|b| &b.whole))));
    (timeline, windows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two workers' stamps, packed in their processes and merged in the parent, give the window the one
    /// stamp set of a threaded run gives: the same periods, steps and D/A values, cut to the same span.
    #[test]
    fn two_workers_stamps_merge_into_the_threaded_runs_window() {
        let job = Some((5, None));
        let set = |job, w, d, ts| set(job, None, w, d, ts).unwrap().unwrap();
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
        let (Some(got), no_breaks) = merge(backs, spec.timeline) else {
            panic!("a timeline")
        };
        assert!(no_breaks.is_empty());
        assert_eq!(got.workers, want.workers);
        assert_eq!(got.steps, want.steps);
        assert_eq!(got.latches, want.latches);
        assert_eq!(got.span(), Some((4, 8)));
    }
}
