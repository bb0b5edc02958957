//! No allocation in a stage's period: a counting global allocator (per thread, `counting_alloc`) asserts
//! that the plant's step and each board stage's period allocate nothing once the stages are built, in
//! lockstep and in real time (chained: every stage on this one thread, in data-flow order, as the
//! sequential placement steps them, through the ring of [`Stages::ring`] as a worker does), with the
//! drive's watchdog, the control stage's trace and a streamed trace's taps on.

use deltaloop_channels::{link, LinkKind};
use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard, JointSetup};
use deltaloop_nodes::design::{MotorModel, Scheme};
use deltaloop_nodes::feedforward::Feedforward;
use deltaloop_nodes::law::JointLaw;
use deltaloop_nodes::regulator::Limits;
use deltaloop_nodes::svf::SvfDiscretization;
use deltaloop_nodes::trajectory::QuinticCycle;
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant};
use deltaloop_sim::drive_watchdog::DriveWatchdog;

use super::counting_alloc::allocs;
use crate::runtime::account::trace::Trace;
use crate::runtime::placement::NodeId;
use crate::runtime::stage::board::BoardStage;
use crate::runtime::stage::control::ControlStage;
use crate::runtime::stage::plant::PlantStage;
use crate::runtime::stage::ring::{padded, Stages};
use crate::runtime::time::clock::Clock;
use crate::runtime::time::timing::Timing;
use crate::runtime::time::wait::Wait;
use crate::runtime::{Mode, Overrun, Policy};

const TS_NS: u64 = 100_000;
const PERIODS: u64 = 2_000;

fn control(ts_s: f64) -> ControlBoard {
    let joints = [Scheme::Pppi, Scheme::Ppi, Scheme::Pid].map(|scheme| {
        let (controller, _) = JointLaw {
            scheme: Some(scheme),
            wn_rad_s: Some(34.0),
            zeta: Some(0.7),
            xr: Some(1000.0),
            ..JointLaw::default()
        }
        .build(
            &MotorModel::SECTION_IV,
            ts_s,
            Limits::symmetric(2.0),
            Feedforward::velocity_acceleration(),
        )
        .unwrap();
        JointSetup {
            controller,
            trajectory: QuinticCycle::new(0.0, 1.0, 0.001, 0.01, 0.005).unwrap(),
        }
    });
    ControlBoard::new(joints, 10_000).unwrap()
}

/// Runs `PERIODS` periods of the four stages in `mode` (chained), counting this thread's allocations
/// from the second period on (the first one starts the boards).
fn allocations_in(mode: Mode) -> u64 {
    let ts_s = TS_NS as f64 * 1e-9;
    let cap = 8;
    let (counts_tx, counts_rx) = link(LinkKind::Rtrb, cap, "plant->encoder");
    let (states_tx, states_rx) = link(LinkKind::Rtrb, cap, "encoder->control");
    let (cmd_tx, cmd_rx) = link(LinkKind::Rtrb, cap, "control->dac");
    let (codes_tx, codes_rx) = link(LinkKind::Rtrb, cap, "dac->plant");
    let plant = DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 4).unwrap();
    let plant = PlantStage::new(plant, codes_rx, counts_tx, 0)
        .with_sample_log(PERIODS)
        .with_drive_watchdog(DriveWatchdog::new(3 * TS_NS).unwrap());
    let encoder = EncoderBoard::new(
        10_000,
        16,
        200.0 * std::f64::consts::PI,
        0.5,
        ts_s,
        SvfDiscretization::Zoh,
    )
    .unwrap();
    let encoder = BoardStage::new(NodeId::Encoder, encoder, counts_rx, states_tx, 0);
    let ctl = BoardStage::new(NodeId::Control, control(ts_s), states_rx, cmd_tx, 0);
    let dac = BoardStage::new(
        NodeId::Dac,
        DacBoard::new(12, 10.0, 5).unwrap(),
        cmd_rx,
        codes_tx,
        0,
    );
    let trace = Box::new(Trace::with_capacity(PERIODS as usize));
    let clock = Clock::start();
    let t = Timing {
        mode,
        policy: Policy::Chained,
        ts_ns: TS_NS,
        clock,
        // real time: every release already passed, so that nothing waits (the periods are late, which
        // is a path of its own)
        t0_ns: 0,
        overrun: Overrun::CatchUp,
        wait: Wait::Spin,
    };
    // the run's stages, stepped through the ring as a worker steps them (`&mut dyn Stage`)
    let mut stages = Stages {
        plant: padded(plant),
        encoder: padded(encoder),
        control: padded(ControlStage::new(ctl, Some(trace))),
        dac: padded(dac),
    };
    // the taps of a streamed trace, which take each step's times and each frame's hop
    let (taps, mut drain) = crate::runtime::stage::tap::timed_taps(false);
    stages.tap(taps);
    let mut ring = stages.ring();
    let mut before = 0;
    for k in 0..PERIODS {
        if k == 1 {
            before = allocs();
        }
        let begin = t.clock.now_ns();
        for s in ring.iter_mut() {
            s.period(k, &t, begin).unwrap();
            s.idle(&t, t.clock.now_ns());
        }
    }
    let n = allocs() - before;
    // the paths were taken: every board stepped on its input, the plant latched D/A values
    assert_eq!(stages.control.board.counters.steps, PERIODS);
    let latches = stages.plant.latches;
    assert!(latches.on_time + latches.late > PERIODS / 2);
    let rows = stages.control.trace.as_ref().map_or(0, |t| t.rows.len());
    assert_eq!(rows as u64, PERIODS);
    // the encoder's tap got a hop per frame it took and a step per period, each step timed
    let (mut hops, mut timed) = (0, 0);
    while let Ok(ev) = drain.rx[1].pop() {
        match ev {
            crate::runtime::stage::tap::Ev::Hop { .. } => hops += 1,
            crate::runtime::stage::tap::Ev::Step {
                hop_ns: Some(_), ..
            } => timed += 1,
            _ => {}
        }
    }
    assert!(
        hops >= PERIODS - 1 && timed >= PERIODS - 1,
        "{hops} hops, {timed} steps with a hop"
    );
    n
}

#[test]
fn a_lockstep_period_of_every_stage_allocates_nothing() {
    assert_eq!(allocations_in(Mode::Lockstep), 0);
}

#[test]
fn a_real_time_period_of_every_stage_allocates_nothing() {
    assert_eq!(allocations_in(Mode::Realtime), 0);
}
