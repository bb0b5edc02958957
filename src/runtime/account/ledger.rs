//! Every sample accounted for: after a run, the counters of each board, link and the plant's latch must
//! add up. A board steps each of its periods with its input or without it (missed), and uses each frame it
//! took once; the periods it did not step are its pipeline's fill (its depth) or were skipped over after a
//! stall (the two can overlap: a worker released late at the start skips its fill too). Each frame a board took
//! gives exactly one output (the D/A board adds its watchdog zeros); a link delivers what was sent, loses
//! none it may not lose and duplicates none; every D/A value that reached the plant was latched on time,
//! late, superseded, discarded as stale, or is still pending. `deltaloop soak` checks these after a long run.
//! A step that panicked took its input and gave nothing, and the abort that follows ends every worker: the
//! periods from the panic on are allowed to be missing, and the panicked step may be one input without an
//! output; nothing else is.
//!
//! # What is in flight
//!
//! A link's identity is `sent == received + in_flight + lost_by_design`, each term counted on its own:
//! - `sent`: frames the link accepted from its sender (a refused send is not sent);
//! - `received`: frames its receiver took off it during the run and kept;
//! - `in_flight`: frames still in it when the run ended, counted by *draining* it once every worker has
//!   stopped (the run does so before it reports). It is never `sent - received`: that would make the
//!   identity hold whatever happened to a frame, where a drained count makes a frame that vanished in the
//!   link show as one missing;
//! - `lost_by_design`: frames the link may lose, and did, counted where they are lost. The in-process links
//!   lose none of their own; an injected `drop:` stands for a wire that loses one (the receiving stage takes
//!   it off the ring and discards it unrecorded) and is counted here. A link between processes or hosts
//!   loses frames by design (a datagram the network dropped): its receiver will count them here from the
//!   sequence numbers (the gaps it saw, and the tail between its last frame and the sender's last sequence
//!   number, which the sender reports at the end), and what its drain finds before the link's own timeout
//!   is in flight. A frame in none of the three terms is a loss the ledger reports.
//!
//! Sequence gaps beyond the frames lost by design, and duplicates beyond the copies injected, are reported
//! too: each is a frame the link lost or delivered twice on its own.
//!
//! # Frames that are no sample's
//!
//! A link carries, besides the outputs of its sender's steps, frames that are no sample's: the lockstep
//! *notices* (a board with nothing fresh for a sample sends one, standing for the deadline passing) and the
//! *copies* of an injected `duplicate:` (the same frame again). They count in the link's identity like any
//! frame, and in no board's: the sender counts what it offered (`extras_offered`, sent or refused) and the
//! receiver what it took off and set aside (`notices`, `copies`), so that a board's outputs are
//! `sent + refused - extras_offered` and the frames it used are `received - stale - notices - copies`.
//! Each side counts on its own, so a notice or copy miscounted, or a frame lost, still breaks an identity.

use serde::Serialize;

use crate::runtime::placement::NodeId;
use crate::runtime::{Policy, RunReport};

/// One board's periods and frames.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct BoardLedger {
    /// `encoder`, `control` or `dac`.
    pub node: &'static str,
    /// Periods of the run.
    pub periods: u64,
    /// Periods before its first sample can reach it (pipelined: its place in the chain; chained: 0).
    pub fill: u64,
    /// Periods its worker skipped after stalls (`--overrun skip`).
    pub skipped: u64,
    /// Periods the run's abort may have cut off: from the period of the first step that panicked to the
    /// run's end (0 when no step panicked); a board downstream of the panic does not reach them.
    pub aborted: u64,
    /// Its steps that panicked (0 or 1): such a step took its input, or missed it, and gave no output.
    pub panicked: u64,
    /// Periods it stepped.
    pub steps: u64,
    /// Periods it stepped with its input.
    pub with_input: u64,
    /// ... of which its output went out after the period's deadline.
    pub late: u64,
    /// Periods it stepped without its input (it did not come by the deadline).
    pub missed: u64,
    /// Frames of its input that came after it had given up on them (discarded).
    pub stale: u64,
    /// Samples it never got and jumped over to a newer one.
    pub jumped: u64,
    /// Outputs of its steps it sent or tried to send (refused by a full link included; notices and
    /// injected copies are no step's output and are not counted).
    pub outputs: u64,
}

/// One link's frames.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct LinkLedger {
    /// `plant->encoder`, ...
    pub link: &'static str,
    /// Frames sent.
    pub sent: u64,
    /// Sends refused because it was full.
    pub refused: u64,
    /// Frames received.
    pub received: u64,
    /// Frames left in it at the end, counted by draining it.
    pub in_flight: u64,
    /// Frames it lost by design (see the module's docs).
    pub lost_by_design: u64,
    /// Sequence gaps its receiver saw.
    pub lost: u64,
    /// Sequence numbers seen twice.
    pub duplicated: u64,
    /// Lockstep notices its receiver set aside (see the module's docs).
    pub notices: u64,
    /// Injected duplicate copies its receiver set aside.
    pub copies: u64,
    /// Notices and copies its sender offered, sent or refused.
    pub extras_offered: u64,
}

/// The plant's D/A latch.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct LatchLedger {
    /// D/A values the plant received.
    pub received: u64,
    /// Latched by their deadline.
    pub on_time: u64,
    /// Latched after it.
    pub late: u64,
    /// The D/A board's watchdog zeros.
    pub watchdog_zeros: u64,
    /// Superseded before the plant reached them.
    pub superseded: u64,
    /// Older than the one the plant waited for (lockstep), discarded.
    pub stale: u64,
    /// Still pending at the end.
    pub pending: u64,
}

/// The accounts of one run, and what did not add up.
#[derive(Debug, Clone, Serialize)]
pub struct Ledger {
    /// Per board.
    pub boards: Vec<BoardLedger>,
    /// Per link.
    pub links: Vec<LinkLedger>,
    /// The plant's latch.
    pub latch: LatchLedger,
    /// Each identity that failed, as a sentence with its numbers (empty: every sample is accounted for).
    pub broken: Vec<String>,
}

const BOARDS: [(NodeId, &str, &str); 3] = [
    (NodeId::Encoder, "plant->encoder", "encoder->control"),
    (NodeId::Control, "encoder->control", "control->dac"),
    (NodeId::Dac, "control->dac", "dac->plant"),
];

impl Ledger {
    /// The accounts of `r`.
    pub fn of(r: &RunReport) -> Ledger {
        let mut broken = Vec::new();
        let links: Vec<LinkLedger> = r
            .link_counters
            .iter()
            .map(|(&name, c)| LinkLedger {
                link: name,
                sent: c.sent,
                refused: c.full_events,
                received: c.received,
                in_flight: c.in_flight,
                lost_by_design: c.lost_by_design,
                lost: c.lost,
                duplicated: c.duplicated,
                notices: c.notices,
                copies: c.copies,
                extras_offered: c.extras_offered,
            })
            .collect();
        for l in &links {
            let accounted = l.received + l.in_flight + l.lost_by_design;
            if l.sent != accounted {
                broken.push(format!(
                    "link {}: {} sent but {} received + {} in flight + {} lost by design = {accounted}",
                    l.link, l.sent, l.received, l.in_flight, l.lost_by_design
                ));
            }
            if l.lost > l.lost_by_design || l.duplicated > l.copies {
                broken.push(format!(
                    "link {}: {} frames lost ({} by design) and {} duplicated ({} copies injected) in transit",
                    l.link, l.lost, l.lost_by_design, l.duplicated, l.copies
                ));
            }
            if l.notices + l.copies > l.received {
                broken.push(format!(
                    "link {}: {} notices + {} copies set aside but only {} received",
                    l.link, l.notices, l.copies, l.received
                ));
            }
            if l.extras_offered > l.sent + l.refused {
                broken.push(format!(
                    "link {}: {} notices and copies offered but only {} sent + {} refused",
                    l.link, l.extras_offered, l.sent, l.refused
                ));
            }
        }
        let link = |name: &str| links.iter().find(|l| l.link == name);
        let get = |m: &std::collections::BTreeMap<&'static str, u64>, n: NodeId| {
            m.get(n.name()).copied().unwrap_or(0)
        };
        let mut boards = Vec::new();
        for (id, input, output) in BOARDS {
            let (Some(rx), Some(tx)) = (link(input), link(output)) else {
                broken.push(format!("{}: its links are not in the report", id.name()));
                continue;
            };
            let stale = get(&r.stale_frames, id);
            // the frames it took that were samples, and the ones of those it did not discard (a
            // shortfall is reported below, not hidden by the saturation)
            let samples_in = rx.received.saturating_sub(rx.notices + rx.copies);
            let with_input = samples_in.saturating_sub(stale);
            let skipped = r
                .workers
                .iter()
                .find(|w| w.nodes.contains(&id.name()))
                .map_or(0, |w| w.skipped_periods);
            let panicked = r.panics.iter().filter(|p| p.node == id.name()).count() as u64;
            let aborted = r
                .panics
                .iter()
                .map(|p| p.period)
                .min()
                .map_or(0, |k| r.cycles.saturating_sub(k));
            let fill = match r.policy {
                Policy::Chained => 0,
                Policy::Pipelined => id.index() as u64,
            }
            .min(r.cycles);
            let b = BoardLedger {
                node: id.name(),
                periods: r.cycles,
                fill,
                skipped,
                aborted,
                panicked,
                steps: get(&r.steps, id),
                with_input,
                late: get(&r.overruns, id),
                missed: get(&r.missed_inputs, id),
                stale,
                jumped: get(&r.skipped_samples, id),
                outputs: (tx.sent + tx.refused).saturating_sub(tx.extras_offered),
            };
            if samples_in < stale {
                broken.push(format!(
                    "{}: {} stale frames but only {} samples received",
                    b.node, stale, samples_in
                ));
            }
            if b.with_input + b.missed != b.steps + b.panicked {
                broken.push(format!(
                    "{}: {} periods with input + {} without = {}, not its {} steps{}",
                    b.node,
                    b.with_input,
                    b.missed,
                    b.with_input + b.missed,
                    b.steps,
                    if b.panicked > 0 {
                        format!(" + {} panicked", b.panicked)
                    } else {
                        String::new()
                    }
                ));
            }
            if b.steps > b.periods || b.periods - b.steps > b.fill + b.skipped + b.aborted {
                broken.push(format!(
                    "{}: {} steps in {} periods, with {} of fill, {} skipped and {} cut off by the abort",
                    b.node, b.steps, b.periods, b.fill, b.skipped, b.aborted
                ));
            }
            // (a D/A board whose counts are here reported its trips)
            let zeros = if id == NodeId::Dac {
                r.watchdog_trips.unwrap_or(0)
            } else {
                0
            };
            // a panicked step may have taken its input (then it gave no output for it) or missed it
            let owed = b.with_input + zeros;
            if b.outputs > owed || b.outputs + b.panicked < owed {
                broken.push(format!(
                    "{}: {} outputs for {} inputs taken{}",
                    b.node,
                    b.outputs,
                    b.with_input,
                    if zeros > 0 {
                        format!(" + {zeros} watchdog zeros")
                    } else {
                        String::new()
                    }
                ));
            }
            boards.push(b);
        }
        let c = &r.latch_counters;
        let latch = LatchLedger {
            // the D/A values among the frames: the notices and copies set aside are none
            received: link("dac->plant")
                .map_or(0, |l| l.received.saturating_sub(l.notices + l.copies)),
            on_time: c.on_time,
            late: c.late,
            watchdog_zeros: c.watchdog_zeros,
            superseded: c.pending_overflow,
            stale: get(&r.stale_frames, NodeId::Plant),
            pending: c.pending_at_end,
        };
        let accounted = latch.on_time
            + latch.late
            + latch.watchdog_zeros
            + latch.superseded
            + latch.stale
            + latch.pending;
        if latch.received != accounted {
            broken.push(format!(
                "plant: {} D/A values received but {} on time + {} late + {} watchdog zeros + {} superseded + {} stale + {} pending = {}",
                latch.received,
                latch.on_time,
                latch.late,
                latch.watchdog_zeros,
                latch.superseded,
                latch.stale,
                latch.pending,
                accounted
            ));
        }
        Ledger {
            boards,
            links,
            latch,
            broken,
        }
    }

    /// The readable table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{:<8} {:>11} {:>6} {:>9} {:>7} {:>11} {:>11} {:>9} {:>11} {:>9} {:>9} {:>11}\n",
            "board",
            "periods",
            "fill",
            "skipped",
            "aborted",
            "steps",
            "with input",
            "late",
            "missed",
            "stale",
            "jumped",
            "outputs"
        );
        for b in &self.boards {
            s += &format!(
                "{:<8} {:>11} {:>6} {:>9} {:>7} {:>11} {:>11} {:>9} {:>11} {:>9} {:>9} {:>11}\n",
                b.node,
                b.periods,
                b.fill,
                b.skipped,
                b.aborted,
                b.steps,
                b.with_input,
                b.late,
                b.missed,
                b.stale,
                b.jumped,
                b.outputs
            );
        }
        s += &format!(
            "{:<17} {:>11} {:>9} {:>11} {:>9} {:>9} {:>6} {:>10} {:>9} {:>7} {:>9}\n",
            "link",
            "sent",
            "refused",
            "received",
            "in flight",
            "by design",
            "lost",
            "duplicated",
            "notices",
            "copies",
            "extras"
        );
        for l in &self.links {
            s += &format!(
                "{:<17} {:>11} {:>9} {:>11} {:>9} {:>9} {:>6} {:>10} {:>9} {:>7} {:>9}\n",
                l.link,
                l.sent,
                l.refused,
                l.received,
                l.in_flight,
                l.lost_by_design,
                l.lost,
                l.duplicated,
                l.notices,
                l.copies,
                l.extras_offered
            );
        }
        let l = &self.latch;
        s += &format!(
            "plant latch: {} received = {} on time + {} late + {} watchdog zeros + {} superseded + {} stale + {} pending\n",
            l.received, l.on_time, l.late, l.watchdog_zeros, l.superseded, l.stale, l.pending
        );
        if self.broken.is_empty() {
            s += "every sample accounted for\n";
        } else {
            for b in &self.broken {
                s += &format!("NOT ACCOUNTED: {b}\n");
            }
        }
        s
    }
}
