use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant, Model};
use std::hint::black_box;
use std::time::Instant;

fn min_ns(mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..300 {
        let t = Instant::now();
        for _ in 0..2000 {
            f();
        }
        best = best.min(t.elapsed().as_nanos() as f64 / 2000.0);
    }
    best
}

fn main() {
    let params = DeltaParams::lirmm();
    let model = Model::new(&params, Configuration::WholeRobot);
    let q: [f64; 3] = [0.3, 0.1, 0.2];
    let dq = [2.0, -3.0, 1.0];
    let tau = [-0.5, -0.7, -0.6];
    for _ in 0..3 {
        println!(
            "sincos3 {:.1}",
            min_ns(|| {
                let q = black_box(q);
                black_box((q[0].sin_cos(), q[1].sin_cos(), q[2].sin_cos()));
            })
        );
        println!(
            "terms {:.1}",
            min_ns(|| {
                black_box(model.kin.terms(black_box(&q))).ok();
            })
        );
        println!(
            "jacobian {:.1}",
            min_ns(|| {
                black_box(model.kin.jacobian(black_box(&q))).ok();
            })
        );
        println!(
            "fd {:.1}",
            min_ns(|| {
                black_box(model.forward_dynamics(
                    black_box(&q),
                    black_box(&dq),
                    black_box(&tau),
                    [false; 3],
                ))
                .ok();
            })
        );
        let q2: [f64; 3] = [0.31, 0.12, 0.18];
        println!(
            "fd x2 {:.1}",
            min_ns(|| {
                black_box(model.forward_dynamics(
                    black_box(&q),
                    black_box(&dq),
                    black_box(&tau),
                    [false; 3],
                ))
                .ok();
                black_box(model.forward_dynamics(
                    black_box(&q2),
                    black_box(&dq),
                    black_box(&tau),
                    [false; 3],
                ))
                .ok();
            })
        );
        println!(
            "fd_ref {:.1}",
            min_ns(|| {
                black_box(model.forward_dynamics_reference(
                    black_box(&q),
                    black_box(&dq),
                    black_box(&tau),
                    [false; 3],
                ))
                .ok();
            })
        );
        let mut plant = DeltaPlant::new(&params, Configuration::WholeRobot, 1).unwrap();
        plant.set_command_volts([-0.5, -0.5, -0.5]);
        plant.set_state(q, dq).unwrap();
        let mut n = 0;
        println!(
            "rk4 {:.1}",
            min_ns(|| {
                n += 1;
                if n == 1000 {
                    n = 0;
                    plant.set_state(q, dq).unwrap();
                }
                plant.advance(black_box(5e-5));
            })
        );
        let mut n = 0;
        println!(
            "rk4_ref {:.1}",
            min_ns(|| {
                n += 1;
                if n == 1000 {
                    n = 0;
                    plant.set_state(q, dq).unwrap();
                }
                plant.advance_reference(black_box(5e-5));
            })
        );
    }
}
