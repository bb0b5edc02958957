//! Every sample accounted for: after a run, the counters of each board, link and the plant's latch must
//! add up. A board steps each of its periods with its input or without it (missed), and uses each frame it
//! took once; the periods it did not step are its pipeline's fill (its depth) or were skipped over after a
//! stall (the two can overlap: a worker released late at the start skips its fill too). Each frame a board took
//! gives exactly one output (the D/A board adds its watchdog zeros); a link delivers what was sent, loses
//! none it may not lose and duplicates none; every D/A value that reached the plant was latched on time,
//! late, superseded, discarded as stale, or is still pending. `deltaloop soak` checks these after a long run.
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
//! Sequence gaps beyond the frames lost by design, and duplicates, are reported too: each is a frame the
//! link lost or delivered twice on its own.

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
    /// Outputs it sent or tried to send (refused by a full link included).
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
            if l.lost > l.lost_by_design || l.duplicated > 0 {
                broken.push(format!(
                    "link {}: {} frames lost ({} by design) and {} duplicated in transit",
                    l.link, l.lost, l.lost_by_design, l.duplicated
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
            let with_input = rx.received.saturating_sub(stale);
            let skipped = r
                .workers
                .iter()
                .find(|w| w.nodes.contains(&id.name()))
                .map_or(0, |w| w.skipped_periods);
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
                steps: get(&r.steps, id),
                with_input,
                late: get(&r.overruns, id),
                missed: get(&r.missed_inputs, id),
                stale,
                jumped: get(&r.skipped_samples, id),
                outputs: tx.sent + tx.refused,
            };
            if rx.received < stale {
                broken.push(format!(
                    "{}: {} stale frames but only {} received",
                    b.node, stale, rx.received
                ));
            }
            if b.with_input + b.missed != b.steps {
                broken.push(format!(
                    "{}: {} periods with input + {} without = {}, not its {} steps",
                    b.node,
                    b.with_input,
                    b.missed,
                    b.with_input + b.missed,
                    b.steps
                ));
            }
            if b.steps > b.periods || b.periods - b.steps > b.fill + b.skipped {
                broken.push(format!(
                    "{}: {} steps in {} periods, with {} of fill and {} skipped",
                    b.node, b.steps, b.periods, b.fill, b.skipped
                ));
            }
            let zeros = if id == NodeId::Dac {
                r.watchdog_trips
            } else {
                0
            };
            if b.outputs != b.with_input + zeros {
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
            received: link("dac->plant").map_or(0, |l| l.received),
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
            "{:<8} {:>11} {:>6} {:>9} {:>11} {:>11} {:>9} {:>11} {:>9} {:>9} {:>11}\n",
            "board",
            "periods",
            "fill",
            "skipped",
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
                "{:<8} {:>11} {:>6} {:>9} {:>11} {:>11} {:>9} {:>11} {:>9} {:>9} {:>11}\n",
                b.node,
                b.periods,
                b.fill,
                b.skipped,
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
            "{:<17} {:>11} {:>9} {:>11} {:>9} {:>9} {:>6} {:>10}\n",
            "link", "sent", "refused", "received", "in flight", "by design", "lost", "duplicated"
        );
        for l in &self.links {
            s += &format!(
                "{:<17} {:>11} {:>9} {:>11} {:>9} {:>9} {:>6} {:>10}\n",
                l.link,
                l.sent,
                l.refused,
                l.received,
                l.in_flight,
                l.lost_by_design,
                l.lost,
                l.duplicated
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
