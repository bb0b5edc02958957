//! Speed of the simulated DELTA: one RK4 step of the whole robot (four forward-dynamics evaluations plus
//! the stick/slip decision), moving (`whole_robot`) and held by stiction at rest (`whole_robot_held`:
//! the breakaway decision's evaluation besides), and one forward-dynamics evaluation, each beside the
//! reference formulation it replaced (`*_reference`: nalgebra matrices, the step before the 3x3
//! rewrite), so that one run gives the before and after on the same machine. Target: one RK4 step
//! <= 300 ns.
//!
//! The pipelined loop's interval (`interval_20us/*`): 20 us at one substep per period, the D/A value
//! latched 400 ns in, as the plant worker integrates it: a short piece then the rest of the substep
//! (`latched_400ns`: the short piece by the two-stage rule of `advance_within`; `latched_400ns_rk4`: both
//! pieces by RK4, the schedule before the rule), beside the same interval latched at its start (no cut:
//! one full RK4 substep, as in lockstep).
//!
//! Run: `cargo bench --bench plant`.

use std::hint::black_box;

use criterion::{criterion_group, Criterion};
use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant, Interval, Latch, Model};
use deltaloop_sim::friction::SlipState;

fn plant_benches(c: &mut Criterion) {
    let params = DeltaParams::lirmm();
    let model = Model::new(&params, Configuration::WholeRobot);
    let q = [0.3, 0.1, 0.2];
    let dq = [2.0, -3.0, 1.0];
    let tau = [-0.5, -0.7, -0.6];
    // Correctness before timing: the evaluation succeeds and is finite.
    let acc = model.forward_dynamics(&q, &dq, &tau, [false; 3]).unwrap();
    assert!(acc.ddq.iter().all(|a| a.is_finite()));
    c.bench_function("forward_dynamics/whole_robot", |b| {
        b.iter(|| {
            model.forward_dynamics(black_box(&q), black_box(&dq), black_box(&tau), [false; 3])
        })
    });

    c.bench_function("forward_dynamics_reference/whole_robot", |b| {
        b.iter(|| {
            model.forward_dynamics_reference(
                black_box(&q),
                black_box(&dq),
                black_box(&tau),
                [false; 3],
            )
        })
    });

    // One RK4 step = one `advance` with substeps = 1, moving (slipping) shafts, gravity on.
    let mut plant = DeltaPlant::new(&params, Configuration::WholeRobot, 1).unwrap();
    plant.set_command_volts([-0.5, -0.5, -0.5]);
    plant.set_state(q, dq).unwrap();
    bench_steps(c, "rk4_step/whole_robot", &mut plant, (q, dq), |p, dt| {
        p.advance(dt)
    });
    let mut reference = DeltaPlant::new(&params, Configuration::WholeRobot, 1).unwrap();
    reference.set_command_volts([-0.5, -0.5, -0.5]);
    reference.set_state(q, dq).unwrap();
    bench_steps(
        c,
        "rk4_step_reference/whole_robot",
        &mut reference,
        (q, dq),
        |p, dt| p.advance_reference(dt),
    );

    // The pipelined loop's 20 us interval, latched 400 ns in (short rule, RK4 only) and at its start.
    let interval = Interval::one(0, 20_000);
    let codes = [-102, -102, -102];
    let latch_at = |at_ns: u64| [Latch { at_ns, codes }];
    let mut latched = |name: &str, at_ns: u64, rk4_only: bool| {
        let mut p = DeltaPlant::new(&params, Configuration::WholeRobot, 1).unwrap();
        p.latch_dac_codes(codes);
        p.set_state(q, dq).unwrap();
        let latch = latch_at(at_ns);
        bench_steps(c, name, &mut p, (q, dq), |p, _| {
            let n = if rk4_only {
                p.advance_with_latches_rk4(black_box(interval), black_box(&latch))
            } else {
                p.advance_with_latches(black_box(interval), black_box(&latch))
            };
            black_box(n);
        });
    };
    latched("interval_20us/latched_400ns", 400, false);
    latched("interval_20us/latched_400ns_rk4", 400, true);
    latched("interval_20us/latched_at_start", 0, false);

    // Held: at rest at home with the D/A codes that hold it against gravity (the holding torque below the
    // breakaway level), so every shaft stays stuck and each step also runs the breakaway evaluation.
    let held_plant = |p: &DeltaParams| {
        let mut plant = DeltaPlant::new(p, Configuration::WholeRobot, 1).unwrap();
        let g = plant.gravity_torque().unwrap();
        let ku = plant.drive().torque_per_volt_nm_per_v;
        let n = plant.params().drive.gear_ratio;
        let codes = g.map(|t| plant.dac().code(t / n / ku));
        plant.latch_dac_codes(codes);
        plant
    };
    let mut held = held_plant(&params);
    let mut held_reference = held_plant(&params);
    for p in [&mut held, &mut held_reference] {
        p.advance(1e-3);
        assert_eq!(
            p.slip_states(),
            [SlipState::Stuck; 3],
            "the held bench must stay held"
        );
    }
    let rest = ([0.0; 3], [0.0; 3]);
    bench_steps(c, "rk4_step/whole_robot_held", &mut held, rest, |p, dt| {
        p.advance(dt)
    });
    bench_steps(
        c,
        "rk4_step_reference/whole_robot_held",
        &mut held_reference,
        rest,
        |p, dt| p.advance_reference(dt),
    );

    // Baseline: the sole arm (no kinematics).
    let mut sole = DeltaPlant::new(&params, Configuration::SoleArm, 1).unwrap();
    sole.set_command_volts([0.3, 0.0, 0.0]);
    let home = ([0.0; 3], [1.0, 0.0, 0.0]);
    bench_steps(c, "rk4_step/sole_arm", &mut sole, home, |p, dt| {
        p.advance(dt)
    });
}

/// Benchmarks `step(plant, 5e-5 s)` as `name`. The state is put back to `reset` (q, dq) every 1000 steps
/// (50 ms of motion; 20 ms for the 20 us intervals), before the robot can reach its stops; a fault would make `advance` return early, so
/// the bench counts them and fails if any occurred.
fn bench_steps(
    c: &mut Criterion,
    name: &str,
    plant: &mut DeltaPlant,
    (q, dq): ([f64; 3], [f64; 3]),
    step: impl Fn(&mut DeltaPlant, f64),
) {
    let mut n = 0u32;
    let mut faults = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            n += 1;
            if n == 1000 {
                n = 0;
                faults += u64::from(plant.fault().is_some());
                plant.set_state(q, dq).unwrap();
            }
            step(plant, black_box(5e-5));
        })
    });
    assert_eq!(faults, 0, "{name}: the benchmarked plant faulted");
}

criterion_group!(benches, plant_benches);

#[path = "support/host_state.rs"]
mod host_state;

fn main() {
    host_state::main_with_host_state(benches);
}
