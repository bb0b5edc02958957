//! The taps of a process run (`--record`, a streamed trace): each stage's ring is a memfd ring
//! (`deltaloop_channels::MemfdLink`, the links' own protocol) that the parent creates before it starts
//! the workers, whose receiving half the parent's drain holds (the recorder, the streamed MCAP writer:
//! the same `Drain` and `TapRx` as a threaded run's), and whose sending half the worker that holds
//! the stage opens from the inherited fd (its job's [`TapFds`]). The values cross in their plain wire
//! form (`TapValue`: an `Ev` as seven words, a trace row as its eleven).
//!
//! The drain learns the run is over as in a threaded run, by the taps being gone: a worker drops its
//! stages (and with them the sending halves, which marks them dropped in the mapping) when it has written
//! its records; and [`ProcessTaps`], dropped when the parent's run returns (every worker reaped by then),
//! declares every sending half lost, so a worker that died or never started cannot keep the drain
//! waiting. What a worker's taps lost to a full ring is counted in the worker and handed back with its
//! records (`TapLost::counts`), then added to the drain's counters.

use std::os::fd::{BorrowedFd, RawFd};
use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use deltaloop_channels::{memfd_tx, MemfdError, MemfdLink, Side};
use serde::{Deserialize, Serialize};

use super::ProcessError;
use crate::runtime::account::trace::TraceRow;
use crate::runtime::placement::NodeId;
use crate::runtime::stage::ring::Stages;
use crate::runtime::stage::tap::{Drain, Ev, EvWire, Tap, TapRx, TapValue, RING_EVENTS};

/// Rows a worker's row tap holds (as the threaded streamed trace's ring, `export::mcap_stream::RING_ROWS`).
pub const RING_ROWS: usize = crate::export::mcap_stream::RING_ROWS;

const EVENT_NAMES: [&str; 4] = ["tap plant", "tap encoder", "tap control", "tap dac"];
const ROWS_NAME: &str = "tap rows";

/// What a worker's job says of its taps: for each stage it holds whose decisions are tapped, the fd of
/// that stage's memfd ring (inherited); the control stage's rows' fd when it holds it and they are
/// tapped; and how the taps behave.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TapFds {
    /// Each stage's (plant, encoder, control, dac), `None` when not tapped or not this worker's.
    pub events: [Option<RawFd>; 4],
    /// The control stage's rows.
    pub rows: Option<RawFd>,
    /// A full ring waits for room (lockstep) instead of losing the value.
    pub wait_for_room: bool,
    /// The event taps also take each frame's hop (a streamed trace's, `tap::timed_taps`).
    pub timed: bool,
}

/// The taps of a process run, as the parent holds them: the memfd rings it made, whose receiving halves
/// its drain holds. Dropped, it declares every sending half lost (see the module's doc).
#[derive(Default)]
pub struct ProcessTaps {
    events: Option<[MemfdLink<EvWire>; 4]>,
    rows: Option<MemfdLink<<TraceRow as TapValue>::Wire>>,
    events_lost: Option<Arc<AtomicU64>>,
    rows_lost: Option<Arc<AtomicU64>>,
    wait_for_room: bool,
    timed: bool,
}

impl ProcessTaps {
    /// No taps.
    pub fn none() -> ProcessTaps {
        ProcessTaps::default()
    }

    /// The four stages' taps (as `tap::taps`, or `tap::timed_taps` with `timed`) and their drain. Each
    /// ring holds [`RING_EVENTS`] events; its memory is reserved and mapped here, before the run.
    ///
    /// # Errors
    /// [`MemfdError`] when a ring cannot be made or its receiving half opened (too little memory).
    pub fn events(wait_for_room: bool, timed: bool) -> Result<(ProcessTaps, Drain), MemfdError> {
        let mk = |i: usize| MemfdLink::<EvWire>::create(RING_EVENTS, EVENT_NAMES[i]);
        let links = [mk(0)?, mk(1)?, mk(2)?, mk(3)?];
        let rx = [
            TapRx::Memfd(Box::new(links[0].rx(EVENT_NAMES[0])?), None),
            TapRx::Memfd(Box::new(links[1].rx(EVENT_NAMES[1])?), None),
            TapRx::Memfd(Box::new(links[2].rx(EVENT_NAMES[2])?), None),
            TapRx::Memfd(Box::new(links[3].rx(EVENT_NAMES[3])?), None),
        ];
        let lost = Arc::new(AtomicU64::new(0));
        Ok((
            ProcessTaps {
                events: Some(links),
                rows: None,
                events_lost: Some(lost.clone()),
                rows_lost: None,
                wait_for_room,
                timed,
            },
            Drain { rx, lost },
        ))
    }

    /// Adds the control stage's rows' tap (a streamed trace's, as `tap::ring` of [`RING_ROWS`] rows);
    /// gives its receiving half and the counter of rows lost to a full ring.
    ///
    /// # Errors
    /// As [`ProcessTaps::events`].
    pub fn with_rows(
        &mut self,
        wait_for_room: bool,
    ) -> Result<(TapRx<TraceRow>, Arc<AtomicU64>), MemfdError> {
        let link = MemfdLink::create(RING_ROWS, ROWS_NAME)?;
        let rx = TapRx::Memfd(Box::new(link.rx(ROWS_NAME)?), None);
        let lost = Arc::new(AtomicU64::new(0));
        self.rows = Some(link);
        self.rows_lost = Some(lost.clone());
        self.wait_for_room = wait_for_room;
        Ok((rx, lost))
    }

    /// Whether any stage is tapped.
    pub fn any(&self) -> bool {
        self.events.is_some() || self.rows.is_some()
    }

    /// Arranges for `cmd`'s worker, which holds the stages `holds(i)` says it does (`i`:
    /// [`NodeId::index`]), to inherit their rings, and gives what its job says of them.
    pub(crate) fn hand_to(&self, cmd: &mut Command, holds: impl Fn(usize) -> bool) -> TapFds {
        let mut fds = TapFds {
            wait_for_room: self.wait_for_room,
            timed: self.timed,
            ..TapFds::default()
        };
        if let Some(links) = &self.events {
            for (i, l) in links.iter().enumerate() {
                if holds(i) {
                    fds.events[i] = Some(l.hand_to(cmd));
                }
            }
        }
        if let Some(l) = &self.rows {
            if holds(NodeId::Control.index()) {
                fds.rows = Some(l.hand_to(cmd));
            }
        }
        fds
    }

    /// Adds what a worker's taps lost to a full ring (its `TapLost::counts`: events, rows) to the
    /// drain's counters.
    pub(crate) fn add_lost(&self, counts: [u64; 2]) {
        if let Some(l) = &self.events_lost {
            l.fetch_add(counts[0], Ordering::Relaxed);
        }
        if let Some(l) = &self.rows_lost {
            l.fetch_add(counts[1], Ordering::Relaxed);
        }
    }
}

impl Drop for ProcessTaps {
    fn drop(&mut self) {
        // every worker is reaped by now: nothing sends any more, and a half its worker never opened or
        // could not drop (killed) would keep the drain waiting for ever
        if let Some(links) = &self.events {
            for l in links {
                let _ = l.mark_lost(Side::Tx);
            }
        }
        if let Some(l) = &self.rows {
            let _ = l.mark_lost(Side::Tx);
        }
    }
}

/// What a worker's taps lost to a full ring (counted in the worker, handed back with its records).
#[derive(Default)]
pub(crate) struct TapLost {
    events: Arc<AtomicU64>,
    rows: Arc<AtomicU64>,
}

impl TapLost {
    /// Events and rows lost.
    pub(crate) fn counts(&self) -> [u64; 2] {
        [
            self.events.load(Ordering::Relaxed),
            self.rows.load(Ordering::Relaxed),
        ]
    }
}

/// Opens the sending half of the tap ring `fd` (inherited) and closes the fd (the half maps the memory
/// itself).
fn open_tx<W: deltaloop_channels::Plain>(
    fd: RawFd,
    cap: usize,
    name: &'static str,
) -> Result<deltaloop_channels::Tx<W>, MemfdError> {
    // SAFETY: an fd the parent handed this process for this tap (inherited at exec), open until closed
    // below; borrowed only for the open.
    let tx = memfd_tx(unsafe { BorrowedFd::borrow_raw(fd) }, cap, name);
    // SAFETY: the inherited fd is this process's alone and is not used after the open.
    unsafe { libc::close(fd) };
    tx
}

/// In a worker process: opens the sending half of each ring `fds` names and gives it to its stage of
/// `stages` (a stage this worker does not hold gets a tap of its own that nothing drains: it never
/// steps). The inherited fds are closed after (the halves map the memory themselves).
///
/// # Errors
/// [`ProcessError::Memfd`] for a ring that cannot be opened.
pub(crate) fn open(fds: &TapFds, stages: &mut Stages) -> Result<TapLost, ProcessError> {
    let lost = TapLost::default();
    if fds.events.iter().any(Option::is_some) {
        let mut taps: [Tap; 4] =
            [(); 4].map(|()| crate::runtime::stage::tap::ring(1, Ev::End, false).0);
        for (i, fd) in fds.events.iter().enumerate() {
            if let Some(fd) = fd {
                taps[i] = Tap::over_memfd(
                    open_tx(*fd, RING_EVENTS, EVENT_NAMES[i])?,
                    lost.events.clone(),
                    fds.wait_for_room,
                    fds.timed,
                );
            }
        }
        stages.tap(taps);
    }
    if let Some(fd) = fds.rows {
        stages.control.rows = Some(Tap::over_memfd(
            open_tx(fd, RING_ROWS, ROWS_NAME)?,
            lost.rows.clone(),
            fds.wait_for_room,
            false,
        ));
    }
    Ok(lost)
}
