//! No allocation per step: a counting global allocator (per thread) asserts that the three boards and the
//! three control laws allocate nothing once built, over many periods on every path (fresh input, missing
//! input, non-finite values, saturation, the watchdog, start and stop).

use deltaloop_nodes::boards::{ControlBoard, DacBoard, EncoderBoard, JointSetup};
use deltaloop_nodes::design::{MotorModel, Scheme};
use deltaloop_nodes::feedforward::Feedforward;
use deltaloop_nodes::law::JointLaw;
use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::node::{Node, Tick};
use deltaloop_nodes::regulator::Limits;
use deltaloop_nodes::svf::SvfDiscretization;
use deltaloop_nodes::trajectory::QuinticCycle;

#[path = "../../channels/tests/support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocs;

fn boards(ts_s: f64) -> (EncoderBoard, ControlBoard, DacBoard) {
    let model = MotorModel::SECTION_IV;
    let law = |scheme| JointLaw {
        scheme: Some(scheme),
        wn_rad_s: Some(34.0),
        zeta: Some(0.7),
        xr: Some(1000.0),
        ..JointLaw::default()
    };
    // one joint of each law, with tight limits so that saturation happens
    let joints = [Scheme::Pppi, Scheme::Ppi, Scheme::Pid].map(|s| {
        let (controller, _) = law(s)
            .build(
                &model,
                ts_s,
                Limits::symmetric(2.0),
                Feedforward {
                    static_friction: 0.1,
                    ..Feedforward::velocity_acceleration()
                },
            )
            .unwrap();
        JointSetup {
            controller,
            trajectory: QuinticCycle::new(0.0, 1.0, 0.001, 0.01, 0.005).unwrap(),
        }
    });
    (
        EncoderBoard::new(
            10_000,
            16,
            200.0 * std::f64::consts::PI,
            0.5,
            ts_s,
            SvfDiscretization::Zoh,
        )
        .unwrap(),
        ControlBoard::new(joints, 10_000).unwrap(),
        DacBoard::new(12, 10.0, 5).unwrap(),
    )
}

#[test]
fn the_boards_start_step_and_stop_without_allocating() {
    let ts_ns = 100_000u64;
    let (mut enc, mut ctl, mut dac) = boards(ts_ns as f64 * 1e-9);
    let (mut states, mut cmds, mut codes) = (
        JointStates::default(),
        Commands::default(),
        DacCodes::default(),
    );
    let before = allocs();
    enc.start(&CountsSample { counts: [0; 3] });
    let mut raw = 0u32;
    for k in 0..20_000u64 {
        let tick = Tick {
            period: k,
            sample_ns: k * ts_ns,
        };
        raw = raw.wrapping_add(37 + (k % 11) as u32) & 0xffff; // through many 16-bit wraps
                                                               // every 97th period the counts are lost; every 500th one counter jumps by a quarter of its range
        let counts = CountsSample {
            counts: [raw, raw ^ (u32::from(k % 500 == 0) << 14), 0xffff - raw],
        };
        let input = (k % 97 != 0).then_some(&counts);
        let fresh = enc.step(tick, input, &mut states);
        let mut st = states;
        if k % 301 == 0 {
            st.ddq[0] = f64::NAN; // non-finite input: counted by the controller
        }
        let fresh = fresh && ctl.step(tick, Some(&st), &mut cmds);
        // a silent stretch now and then trips the D/A watchdog
        let silent = (k / 1000) % 7 == 3 && k % 1000 < 20;
        dac.step(tick, (fresh && !silent).then_some(&cmds), &mut codes);
    }
    assert!(dac.stop(&mut codes));
    assert_eq!(allocs(), before, "the boards allocated while stepping");
    // the paths were taken
    assert!(enc.stats().missing > 0 && enc.stats().ambiguous_jumps > 0);
    assert!(dac.stats().watchdog_trips > 0);
    let (faults, saturated) = ctl.faults_and_saturations();
    assert!(faults > 0 && saturated > 0, "{faults} {saturated}");
    assert_eq!(codes, DacBoard::ZERO);
}
