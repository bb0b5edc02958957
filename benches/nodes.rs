//! Per-sample cost of the loop's nodes: one P-P-PI step, one state-variable-filter step (ZOH and, as the
//! baseline, forward Euler), one quintic sample.

use criterion::{criterion_group, Criterion};
use deltaloop_nodes::design::{design_pppi, DesignSpec, MotorModel};
use deltaloop_nodes::feedforward::Feedforward;
use deltaloop_nodes::regulator::{Limits, PppiController};
use deltaloop_nodes::signals::{JointMeasurement, JointReference};
use deltaloop_nodes::svf::{Svf, SvfDiscretization};
use deltaloop_nodes::trajectory::Quintic;
use std::hint::black_box;

fn pppi_step(c: &mut Criterion) {
    let model = MotorModel::SECTION_IV;
    let spec = DesignSpec::SECTION_IV;
    let g = design_pppi(&model, &spec, 1000.0, None).unwrap().gains;
    let mut ctl = PppiController::new(
        g,
        model.km,
        1e-3,
        Limits::symmetric(100.0),
        Feedforward::velocity_acceleration(),
    )
    .unwrap();
    let r = JointReference {
        q: 0.01,
        dq: 1.0,
        ddq: 10.0,
    };
    let y = JointMeasurement::default();
    // Correctness before timing (on a copy, so the timed one starts at rest): a finite, non-zero command.
    let u = ctl.clone().step(&r, &y);
    assert!(u.is_finite() && u != 0.0);
    c.bench_function("pppi_controller_step", |b| {
        b.iter(|| ctl.step(black_box(&r), black_box(&y)))
    });
}

fn svf_step(c: &mut Criterion) {
    for (name, m) in [
        ("svf_step_zoh", SvfDiscretization::Zoh),
        ("svf_step_euler", SvfDiscretization::ForwardEuler),
    ] {
        let mut f = Svf::new(200.0 * std::f64::consts::PI, 0.5, 1e-3, m).unwrap();
        f.reset(1.0);
        let o = f.step(1.0);
        assert!((o.q - 1.0).abs() < 1e-9);
        let mut q = 1.0;
        c.bench_function(name, |b| {
            b.iter(|| {
                q += 1e-6;
                f.step(black_box(q))
            })
        });
    }
}

fn quintic_sample(c: &mut Criterion) {
    let traj = Quintic::new(0.0, std::f64::consts::PI, 0.0, 0.1).unwrap();
    assert!((traj.sample(0.05).dq - traj.peak_velocity()).abs() < 1e-9);
    let mut t = 0.0;
    c.bench_function("quintic_sample", |b| {
        b.iter(|| {
            t = (t + 1e-4) % 0.12;
            traj.sample(black_box(t))
        })
    });
}

criterion_group!(benches, pppi_step, svf_step, quintic_sample);

#[path = "support/host_state.rs"]
mod host_state;

fn main() {
    host_state::main_with_host_state(benches);
}
