//! A board stage: one board (encoder, control or D/A) with its links, metrics and lifecycle, and what one
//! period of it does in each time mode and policy (the rules are in [`crate::runtime::time::timing`]).

use deltaloop_channels::{Frame, RecvError, Rx, RxStats, Tx, TxStats};
use deltaloop_nodes::node::{Node, Tick};

use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::faults::inject::{Alarms, Message, StageFaults, NOTICE_NS};
use crate::runtime::placement::NodeId;
use crate::runtime::stage::contract::Stage;
use crate::runtime::stage::shared::{
    act_due, screen, send_counted, spin_recv_lockstep, Abort, Screened, StageCounters, StageStop,
};
use crate::runtime::stage::tap::{Ev, Sent, Tap};
use crate::runtime::time::timing::Timing;
use crate::runtime::{Mode, Policy};

/// A board with its input and output links.
pub struct BoardStage<N: Node> {
    /// Which node.
    pub id: NodeId,
    /// The board.
    pub node: N,
    /// Its input link.
    pub rx: Rx<N::In>,
    /// Its output link.
    pub tx: Tx<N::Out>,
    out: N::Out,
    /// Compute time of each step, ns.
    pub compute: LatencyHist,
    /// Compute time of the last period's step, ns (0 when it did not step).
    pub last_compute_ns: u64,
    /// When the last period's step began (its input taken, or its wait given up), clock ns; `None` when
    /// the last period did not step.
    pub last_start_ns: Option<u64>,
    /// The send instant and the take instant (clock ns) of the first frame the last period took off its
    /// input link, stale ones included; `None` when it took none (no input, or one held from an earlier
    /// period).
    pub first_input_ns: Option<(u64, u64)>,
    /// Counters.
    pub counters: StageCounters,
    /// Synthetic load added to each step, ns (0: none).
    pub load_ns: u64,
    /// How many periods the data this chained board processes is ahead of its own period count: samples it
    /// never got (lost upstream) are skipped over, and from then on it wants, and is timed by, the newer ones.
    ahead: u64,
    /// A pipelined board's frame of a later sample than the one it wanted, kept for its own period: its
    /// sample instant, its payload and its hop (ns).
    held: Option<(u64, N::In, u64)>,
    /// Where the board is in its lifecycle.
    phase: Phase,
    /// Set when a worker's step panicked: ends the lockstep waits.
    pub abort: Abort,
    /// The faults injected into it or checked by it (none: nothing is checked).
    pub faults: Option<Box<StageFaults>>,
    /// Its tap of `run --record` (none: nothing recorded).
    pub rec: Option<Tap>,
    /// Its stamps of `--timeline` and `--break-*` (none: nothing stamped).
    pub stamps: Option<Box<crate::runtime::stage::stamps::BoardStamps>>,
}

/// A frame a board's receive gave it: its sample instant, its payload, the instant it was taken off its
/// link in this period (clock ns; none for a frame held from an earlier period), and its hop as the link's
/// histogram recorded it (ns).
struct Received<T> {
    sample_ns: u64,
    payload: T,
    taken_ns: Option<u64>,
    hop_ns: u64,
}

impl<T: Copy> Received<T> {
    fn taken(frame: &Frame<T>, now_ns: u64, hop_ns: u64) -> Self {
        Received {
            sample_ns: frame.sample_ns,
            payload: frame.payload,
            taken_ns: Some(now_ns),
            hop_ns,
        }
    }
}

/// Where a board is in its lifecycle ([`Node`]: start, step, stop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Phase {
    /// No input has come yet: the board has not been started.
    Waiting,
    /// Started on its first input, stepping.
    Running,
    /// Stopped after the last period.
    Stopped,
}

impl Phase {
    /// Steps `node` at `tick`, starting it first when `input` is the first it gets (the lifecycle of a
    /// board, here and in [`crate::runtime::capture::replay`]); returns whether its output is fresh.
    pub(crate) fn step<N: Node>(
        &mut self,
        node: &mut N,
        tick: Tick,
        input: Option<&N::In>,
        out: &mut N::Out,
    ) -> bool {
        if let (Phase::Waiting, Some(first)) = (*self, input) {
            node.start(first);
            *self = Phase::Running;
        }
        node.step(tick, input, out)
    }
}

impl<N: Node + Alarms> BoardStage<N>
where
    N::In: Send + Message + 'static,
    N::Out: Send + Message + 'static,
{
    /// A stage around `node`.
    pub fn new(id: NodeId, node: N, rx: Rx<N::In>, tx: Tx<N::Out>, load_ns: u64) -> Self {
        Self {
            id,
            node,
            rx,
            tx,
            out: N::Out::default(),
            compute: LatencyHist::new(),
            last_compute_ns: 0,
            last_start_ns: None,
            first_input_ns: None,
            counters: StageCounters::default(),
            load_ns,
            ahead: 0,
            held: None,
            phase: Phase::Waiting,
            abort: Abort::default(),
            faults: None,
            rec: None,
            stamps: None,
        }
    }

    /// Waits for the frame of sample instant `want_ns`, by the rules of the mode and policy. Older frames are
    /// stale (late arrivals of samples already given up on) and are discarded and counted. Returns the
    /// sample instant, the payload, and the instant the frame was taken off its link in this call (none for
    /// a frame held from an earlier period): the step's start.
    fn receive(
        &mut self,
        k: u64,
        want_ns: u64,
        t: &Timing,
    ) -> Result<Option<Received<N::In>>, StageStop> {
        if let Some((held_ns, payload, hop_ns)) = self.held {
            if held_ns > want_ns {
                return Ok(None); // still early: the wanted sample never came
            }
            self.held = None;
            if held_ns == want_ns {
                return Ok(Some(Received {
                    sample_ns: held_ns,
                    payload,
                    taken_ns: None,
                    hop_ns,
                }));
            }
            // older than wanted (the worker skipped past its period): given up on, like any stale frame
            self.counters.stale += 1;
        }
        loop {
            let frame = match t.mode {
                Mode::Lockstep => match spin_recv_lockstep(&mut self.rx, &self.abort) {
                    Some(f) => f,
                    None => return Err(StageStop::PeerGone),
                },
                Mode::Realtime => {
                    let got = match t.policy {
                        // chained: the input may come any time before the next release, and none
                        // before this one (its sample is taken there): a board still ahead of it (first
                        // on its worker) waits for it as --wait says, then spins for the input
                        Policy::Chained => {
                            t.wait.sleep_before(&t.clock, t.release_ns(k));
                            self.rx
                                .recv_spin_until(t.release_ns(k + 1), || t.clock.now_ns())
                        }
                        // pipelined: it must already be there at this period's release, so one poll
                        // decides, and no clock reading is needed for it (any reading is past deadline 0)
                        Policy::Pipelined => self.rx.recv_spin_until(0, || 0),
                    };
                    match got {
                        Ok(f) => f,
                        Err(RecvError::Timeout { .. }) => return Ok(None),
                        Err(RecvError::Disconnected) => {
                            self.counters.disconnected += 1;
                            return Ok(None);
                        }
                    }
                }
            };
            match screen(&mut self.faults, &mut self.counters, &frame, k) {
                // lockstep: the upstream had nothing for this sample (see NOTICE_NS)
                Screened::Notice => return Ok(None),
                // Lost on the wire. In lockstep its coming is the upstream's end of period: the
                // stand-in for the deadline a real board waits to.
                Screened::Dropped => match t.mode {
                    Mode::Lockstep => return Ok(None),
                    Mode::Realtime => continue,
                },
                Screened::Duplicate => {
                    let hop = self.rx.record(&frame, t.clock.now_ns());
                    if let Some(r) = self.rec.as_mut() {
                        r.hop(frame.seq, frame.sample_ns, hop);
                    }
                    continue;
                }
                Screened::Take => {}
            }
            // one reading for the hop's arrival and the step's start (the next thing the period does)
            let now = t.clock.now_ns();
            let hop = self.rx.record(&frame, now);
            if let Some(r) = self.rec.as_mut() {
                r.hop(frame.seq, frame.sample_ns, hop);
            }
            if self.first_input_ns.is_none() && t.mode == Mode::Realtime {
                // how long the first frame of the period waited on the link (a stale one too: a worker
                // back from a stall discards what queued meanwhile, and that wait is its gap)
                self.first_input_ns = Some((frame.sent_ns, now));
            }
            if frame.sample_ns == want_ns {
                return Ok(Some(Received::taken(&frame, now, hop)));
            }
            if frame.sample_ns < want_ns {
                self.counters.stale += 1;
                continue;
            }
            // A frame of a later sample than wanted: ours was never sent (lost upstream). A chained board
            // processes the newer one rather than wait (it is the freshest data there is) and the caller
            // re-phases on it; a pipelined board keeps it for the period it belongs to.
            if t.policy == Policy::Pipelined && t.mode == Mode::Realtime {
                self.held = Some((frame.sample_ns, frame.payload, hop));
                return Ok(None);
            }
            return Ok(Some(Received::taken(&frame, now, hop)));
        }
    }

    /// The period of the data it works on in its own period `k`: `k` plus the samples it skipped over (a
    /// chained board re-phased on a newer sample counts its own periods behind the samples).
    pub fn data_period(&self, k: u64) -> u64 {
        k + self.ahead
    }

    /// The last output it produced.
    pub fn last_out(&self) -> &N::Out {
        &self.out
    }

    /// One period `k`. Returns the sample instant of a fresh output it sent (or tried to send), if any.
    pub fn period(&mut self, k: u64, t: &Timing) -> Result<Option<u64>, StageStop> {
        let depth = t.depth(self.id);
        self.last_compute_ns = 0;
        self.last_start_ns = None;
        self.first_input_ns = None;
        if k < depth {
            return Ok(None); // the pipeline is still filling: no sample has reached this board yet
        }
        // The board's effective period: its own count plus the samples it skipped over.
        let ke = k + self.ahead;
        let want_ns = t.sample_ns(ke - depth);
        let due = match self.faults.as_mut() {
            Some(f) => f.due(k),
            None => Default::default(),
        };
        let (sample_ns, mut input, input_ns, taken_ns, hop_ns) =
            match self.receive(ke, want_ns, t)? {
                Some(Received {
                    sample_ns: got_ns,
                    payload,
                    taken_ns,
                    hop_ns,
                }) => {
                    if got_ns > want_ns {
                        let skipped = (got_ns - want_ns) / t.ts_ns;
                        self.counters.skipped_samples += skipped;
                        // A chained board is timed by its data, so it re-phases on the newer sample; a
                        // pipelined one is released by the clock and keeps its period.
                        if t.policy == Policy::Chained {
                            self.ahead += skipped;
                        }
                    }
                    (got_ns, Some(payload), Some(got_ns), taken_ns, Some(hop_ns))
                }
                None => {
                    self.counters.missed_inputs += 1;
                    (want_ns, None, None, None, None)
                }
            };
        let ke = k + self.ahead;
        let start = taken_ns.unwrap_or_else(|| t.clock.now_ns());
        self.last_start_ns = Some(start);
        if let (Some(f), Some(msg)) = (self.faults.as_mut(), input.as_mut()) {
            f.on_input(msg, k, sample_ns);
        }
        act_due(due, self.id, k, &t.clock, start);
        let tick = Tick::new(ke, sample_ns);
        let fresh = self
            .phase
            .step(&mut self.node, tick, input.as_ref(), &mut self.out);
        if self.load_ns > 0 {
            t.clock.spin_until(start + self.load_ns);
        }
        if let Some(f) = self.faults.as_mut() {
            f.after_step(&self.node, k, sample_ns);
        }
        let end = t.clock.now_ns();
        self.compute.record(end - start);
        crate::runtime::account::live::step(self.id, end - start);
        self.last_compute_ns = end - start;
        self.counters.steps += 1;
        if let Some(s) = self.stamps.as_deref_mut() {
            s.step(
                k,
                start,
                end,
                input_ns,
                taken_ns,
                fresh.then_some(sample_ns),
            );
        }
        let mut step = Ev::Step {
            k,
            ke,
            sample_ns,
            input_ns,
            out: Sent::Held,
            step_ns: end - start,
            hop_ns,
        };
        if fresh {
            let mut payload = self.out;
            let twice = match self.faults.as_mut() {
                Some(f) => f.on_send(&mut payload, k),
                None => false,
            };
            let sent = send_counted(
                &mut self.tx,
                &mut self.counters,
                payload,
                sample_ns,
                end,
                twice,
            );
            if let (Some(r), Ev::Step { out, .. }) = (self.rec.as_mut(), &mut step) {
                *out = sent;
                r.push(step);
            }
            if t.mode == Mode::Realtime && end > t.release_ns(ke + 1) {
                self.counters.overruns += 1;
            }
            return Ok(Some(sample_ns));
        }
        if let Some(r) = self.rec.as_mut() {
            r.push(step);
        }
        if t.mode == Mode::Lockstep && self.faults.is_some() {
            // nothing fresh for this sample: the notice that stands for the deadline passing (no
            // step's output: counted apart, for the ledger)
            self.counters.extras_out += 1;
            let notice = Frame {
                seq: self.tx.next_seq().wrapping_sub(1),
                sample_ns,
                sent_ns: NOTICE_NS,
                payload: self.out,
            };
            if self.tx.try_send(notice).is_err() {
                self.counters.full += 1;
            }
        }
        Ok(None)
    }

    /// Stops the board after the last period (once; later calls do nothing): the output it leaves behind,
    /// if any (the D/A board's zero volts).
    pub fn stop(&mut self) -> Option<N::Out> {
        if self.phase == Phase::Stopped {
            return None;
        }
        self.phase = Phase::Stopped;
        if self.held.take().is_some() {
            // held for a period the run did not reach: discarded unused, like a stale frame
            self.counters.stale += 1;
        }
        self.node.stop(&mut self.out).then_some(self.out)
    }
}

impl<N: Node + Alarms + Send> Stage for BoardStage<N>
where
    N::In: Send + Message + 'static,
    N::Out: Send + Message + 'static,
{
    #[inline]
    fn id(&self) -> NodeId {
        self.id
    }

    #[inline]
    fn period(&mut self, k: u64, t: &Timing, _begin_ns: u64) -> Result<(), StageStop> {
        BoardStage::period(self, k, t).map(drop)
    }

    #[inline]
    fn last_compute_ns(&self) -> u64 {
        self.last_compute_ns
    }

    #[inline]
    fn last_start_ns(&self) -> Option<u64> {
        self.last_start_ns
    }

    #[inline]
    fn first_input_ns(&self) -> Option<(u64, u64)> {
        self.first_input_ns
    }

    #[inline]
    fn data_period(&self, k: u64) -> u64 {
        BoardStage::data_period(self, k)
    }

    #[inline]
    fn counters(&self) -> StageCounters {
        self.counters
    }

    #[inline]
    fn full_sends(&self) -> u64 {
        self.counters.full
    }

    fn compute(&self) -> &LatencyHist {
        &self.compute
    }

    fn arm(&mut self, abort: &Abort, faults: Option<Box<StageFaults>>) {
        self.abort = abort.clone();
        self.faults = faults;
    }

    fn faults(&self) -> Option<&StageFaults> {
        self.faults.as_deref()
    }

    #[inline]
    fn released(&self, policy: Policy) -> bool {
        policy == Policy::Pipelined
    }

    fn set_tap(&mut self, tap: Tap) {
        self.rec = Some(tap);
    }

    fn output_stats(&self) -> TxStats {
        self.tx.stats()
    }

    fn input_stats(&self) -> &RxStats {
        self.rx.stats()
    }

    fn input_udp(&self) -> Option<deltaloop_channels::UdpRxStats> {
        self.rx.udp_stats()
    }

    fn drain_input(&mut self) -> u64 {
        self.rx.drain()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::time::clock::Clock;
    use crate::runtime::Overrun;
    use deltaloop_channels::{link, LinkKind};
    use deltaloop_nodes::boards::DacBoard;
    use deltaloop_nodes::messages::{Commands, DacCodes};

    /// Real time with 1 s periods (no deadline passes during a test), released now.
    fn realtime(policy: Policy) -> (Timing, Clock, u64) {
        let clock = Clock::start();
        let ts_ns = 1_000_000_000;
        let t = Timing {
            mode: Mode::Realtime,
            policy,
            ts_ns,
            clock,
            t0_ns: clock.now_ns(),
            overrun: Overrun::CatchUp,
            wait: crate::runtime::time::wait::Wait::Spin,
        };
        (t, clock, ts_ns)
    }

    /// A D/A board stage with its command link's sender and its codes link's receiver.
    fn dac_stage() -> (Tx<Commands>, BoardStage<DacBoard>, Rx<DacCodes>) {
        let (cmd_tx, cmd_rx) = link::<Commands>(LinkKind::Rtrb, 8, "control->dac");
        let (codes_tx, codes_rx) = link::<DacCodes>(LinkKind::Rtrb, 8, "dac->plant");
        let dac = DacBoard::new(12, 10.0, 10).unwrap();
        let stage = BoardStage::new(NodeId::Dac, dac, cmd_rx, codes_tx, 0);
        (cmd_tx, stage, codes_rx)
    }

    /// A board that never got the sample it wanted but a newer one labels its output with the newer sample's
    /// instant (it used to label it with the wanted, older one), and a chained board re-phases on it.
    #[test]
    fn newer_sample_is_labelled_as_itself_and_a_chained_board_rephases() {
        let (mut cmd_tx, mut stage, mut codes_rx) = dac_stage();
        let (t, clock, ts_ns) = realtime(Policy::Chained);
        // samples 0 and 1 were lost upstream; sample 2 and 3 come
        for s in [2u64, 3] {
            cmd_tx
                .send_payload(Commands { u_v: [1.0; 3] }, s * ts_ns, clock.now_ns())
                .unwrap();
        }
        assert_eq!(stage.period(0, &t).unwrap(), Some(2 * ts_ns));
        assert_eq!(codes_rx.try_recv().unwrap().sample_ns, 2 * ts_ns);
        assert_eq!(stage.counters.skipped_samples, 2);
        // its period 1 works on the data of period 3: its gaps are logged there
        assert_eq!(stage.data_period(1), 3);
        // period 1 of its own count is now sample 3: it is taken at once, not discarded as stale
        assert_eq!(stage.period(1, &t).unwrap(), Some(3 * ts_ns));
        assert_eq!(codes_rx.try_recv().unwrap().sample_ns, 3 * ts_ns);
        assert_eq!((stage.counters.stale, stage.counters.missed_inputs), (0, 0));
    }

    /// A pipelined board given a later sample than the one it wants keeps it for the period it belongs to,
    /// instead of running ahead of its pipeline slot for the rest of the run.
    #[test]
    fn pipelined_board_holds_a_later_sample_for_its_own_period() {
        let (mut cmd_tx, mut stage, mut codes_rx) = dac_stage();
        let (t, clock, ts_ns) = realtime(Policy::Pipelined);
        // the D/A board (depth 3) wants sample 0 in period 3, but only sample 1 ever came
        cmd_tx
            .send_payload(Commands::default(), ts_ns, clock.now_ns())
            .unwrap();
        assert_eq!(stage.period(3, &t).unwrap(), None);
        assert_eq!(stage.counters.missed_inputs, 1);
        assert!(codes_rx.try_recv().is_none());
        assert_eq!(
            stage.period(4, &t).unwrap(),
            Some(ts_ns),
            "sample 1 in its own period 4"
        );
        assert_eq!(codes_rx.try_recv().unwrap().sample_ns, ts_ns);
    }

    /// A node that records its lifecycle: the input it was started on, its steps before and after.
    #[derive(Default)]
    struct Recorder {
        started_on: Option<u64>,
        starts: u32,
        steps_before_start: u32,
        stops: u32,
    }

    impl Alarms for Recorder {
        fn alarms(&self) -> [u64; 2] {
            [0; 2]
        }
        fn alarm_names(&self) -> [&'static str; 2] {
            ["", ""]
        }
    }

    impl Node for Recorder {
        type In = u64;
        type Out = u64;
        fn start(&mut self, first: &u64) {
            self.started_on = Some(*first);
            self.starts += 1;
        }
        fn step(&mut self, _tick: Tick, input: Option<&u64>, out: &mut u64) -> bool {
            if self.starts == 0 {
                self.steps_before_start += 1;
                assert!(input.is_none(), "stepped on an input before start");
            }
            *out = input.copied().unwrap_or(0);
            input.is_some()
        }
        fn stop(&mut self, out: &mut u64) -> bool {
            self.stops += 1;
            *out = 99;
            true
        }
    }

    /// The stage starts its board once, on the first input that comes (not on the periods before it, which
    /// it steps with no input), and stops it once, handing back what it leaves behind.
    #[test]
    fn a_board_is_started_on_its_first_input_and_stopped_once() {
        let (mut in_tx, in_rx) = link::<u64>(LinkKind::Rtrb, 8, "in");
        let (out_tx, _out_rx) = link::<u64>(LinkKind::Rtrb, 8, "out");
        let mut stage = BoardStage::new(NodeId::Encoder, Recorder::default(), in_rx, out_tx, 0);
        let (t, clock, ts_ns) = realtime(Policy::Pipelined);
        // the encoder (depth 1) wants sample 0 in period 1: nothing came, it steps without input
        assert_eq!(stage.period(1, &t).unwrap(), None);
        // sample 1 comes, with 41, for period 2; then sample 2 with 42
        in_tx.send_payload(41, ts_ns, clock.now_ns()).unwrap();
        assert_eq!(stage.period(2, &t).unwrap(), Some(ts_ns));
        in_tx.send_payload(42, 2 * ts_ns, clock.now_ns()).unwrap();
        assert_eq!(stage.period(3, &t).unwrap(), Some(2 * ts_ns));
        let r = &stage.node;
        assert_eq!(
            (r.started_on, r.starts, r.steps_before_start),
            (Some(41), 1, 1)
        );
        assert_eq!(stage.stop(), Some(99));
        assert_eq!(stage.stop(), None, "a second stop does nothing");
        assert_eq!(stage.node.stops, 1);
    }
}
