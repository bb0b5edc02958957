//! Per-period cost of each board's step through the `Node` trait, built exactly as the main job builds them
//! (`Scenario::default()`: whole DELTA robot, P-P-PI XR 18 with all feedforward, ZOH filter, Ts 50 us).
//! Inputs move every period (a joint turning, a reference in mid-move), so no branch short-cuts the work.
//! The plant's RK4 step and the link hops are in `benches/plant.rs` and `benches/links.rs`.

use std::hint::black_box;

use criterion::{criterion_group, Criterion};
use deltaloop::scenario::Scenario;
use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates};
use deltaloop_nodes::node::{Node, Tick};

fn boards(c: &mut Criterion) {
    let built = Scenario::default()
        .build(false, None)
        .expect("the main-job scenario builds");
    let ts_ns = built.spec.ts_ns;
    let mut nodes = built.nodes;

    // Encoder board: counters advancing 7 counts a period on each joint.
    let mut counts = CountsSample {
        counts: [1_000, 2_000, 3_000],
    };
    let mut states = JointStates::default();
    let mut k = 0u64;
    assert!(nodes
        .encoder
        .step(Tick::default(), Some(&counts), &mut states));
    c.bench_function("encoder_board_step", |b| {
        b.iter(|| {
            k += 1;
            for v in &mut counts.counts {
                *v = v.wrapping_add(7);
            }
            let tick = Tick {
                period: k,
                sample_ns: k * ts_ns,
            };
            nodes
                .encoder
                .step(black_box(tick), Some(black_box(&counts)), &mut states)
        })
    });
    assert!(
        states.dq.iter().all(|v| v.is_finite() && *v > 0.0),
        "{states:?}"
    );

    // Control board: states at the home angles, sample instants cycling through the first move (10 ms to
    // 85 ms after the start), so the reference is always mid-move.
    let home = nodes.plant.motor_angles();
    let mut cmds = Commands::default();
    let input = JointStates {
        q: home,
        dq: [1.0; 3],
        ddq: [10.0; 3],
    };
    let mut t_ns = 10_000_000u64;
    c.bench_function("control_board_step", |b| {
        b.iter(|| {
            t_ns = if t_ns >= 84_000_000 {
                10_000_000
            } else {
                t_ns + ts_ns
            };
            let tick = Tick {
                period: t_ns / ts_ns,
                sample_ns: t_ns,
            };
            nodes
                .control
                .step(black_box(tick), Some(black_box(&input)), &mut cmds)
        })
    });
    assert!(cmds.u_v.iter().all(|u| u.is_finite()), "{cmds:?}");
    assert!(nodes.control.last_angles().0 != home, "the reference moved");

    // D/A board: commands changing each period, within the converter's range.
    let mut codes = DacCodes::default();
    let mut u = Commands {
        u_v: [0.1, -0.2, 0.3],
    };
    c.bench_function("dac_board_step", |b| {
        b.iter(|| {
            for v in &mut u.u_v {
                *v = if *v > 5.0 { -5.0 } else { *v + 1e-3 };
            }
            nodes
                .dac
                .step(Tick::default(), Some(black_box(&u)), &mut codes)
        })
    });
    assert!(codes.codes.iter().any(|c| *c != 0));
}

criterion_group!(benches, boards);

#[path = "support/host_state.rs"]
mod host_state;

fn main() {
    host_state::main_with_host_state(benches);
}
