//! The control board takes any finite angle without panicking (the node contract: no panic on bad data).
//! An absurd but finite angle (1e300 rad) saturates to `i64::MAX` counts and its opposite to `i64::MIN`;
//! the counter-jump check compares the two, whose difference does not fit an `i64`. Run in a debug build
//! (as `cargo test` does), an overflowing subtraction there would panic; the check instead sees a jump
//! past any limit, and trips.

use deltaloop_nodes::boards::{ControlBoard, JointSetup, TripCause, TripLimits};
use deltaloop_nodes::design::{MotorModel, Scheme};
use deltaloop_nodes::feedforward::Feedforward;
use deltaloop_nodes::law::JointLaw;
use deltaloop_nodes::messages::{Commands, JointStates};
use deltaloop_nodes::node::{Node, Tick};
use deltaloop_nodes::regulator::Limits;
use deltaloop_nodes::trajectory::QuinticCycle;

fn board(ts_s: f64, limits: TripLimits) -> ControlBoard {
    let joints = [(); 3].map(|_| {
        let (controller, _) = JointLaw {
            scheme: Some(Scheme::Pppi),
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
    ControlBoard::new(joints, 10_000)
        .unwrap()
        .with_limits(limits)
        .unwrap()
}

#[test]
fn absurd_finite_angles_of_opposite_signs_do_not_overflow_the_jump_check() {
    let ts_ns = 100_000u64;
    let limits = TripLimits {
        max_speed_counts_per_s: 1e6,
        ..TripLimits::NONE
    };
    for limits in [TripLimits::NONE, limits] {
        let mut ctl = board(ts_ns as f64 * 1e-9, limits);
        let mut out = Commands::default();
        for (k, q) in [1e300, -1e300, f64::MAX, f64::MIN, 0.0]
            .into_iter()
            .enumerate()
        {
            let k = k as u64;
            let states = JointStates {
                q: [q, -q, q],
                ..JointStates::default()
            };
            assert!(ctl.step(Tick::new(k, k * ts_ns), Some(&states), &mut out));
        }
        if limits == TripLimits::NONE {
            assert!(ctl.trip().is_none());
        } else {
            let trip = ctl
                .trip()
                .expect("the jump from i64::MAX to i64::MIN counts is past the limit");
            assert_eq!(trip.cause, TripCause::CounterJump);
        }
    }
}
