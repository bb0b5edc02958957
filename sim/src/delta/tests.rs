//! Unit tests of the DELTA model (the plant-level tests are in the root `tests/delta_plant.rs`).
#![allow(clippy::needless_range_loop)]

use nalgebra::Vector3;

use super::*;
use deltaloop_number::Bound;

fn lirmm() -> DeltaParams {
    DeltaParams::lirmm()
}

fn whole() -> Model {
    Model::new(&lirmm(), Configuration::WholeRobot)
}

/// A spread of joint poses inside the workspace (rad).
const POSES: [[f64; 3]; 6] = [
    [0.0, 0.0, 0.0],
    [0.3, -0.2, 0.5],
    [-0.4, 0.1, 0.2],
    [0.8, 0.7, 0.9],
    [1.0, 0.2, -0.3],
    [-0.6, -0.5, -0.7],
];

#[test]
fn the_paper_facts_are_in_the_parameter_set() {
    let p = lirmm();
    assert_eq!(p.drive.gear_ratio, 10.0);
    assert_eq!(p.encoder.counts_per_rev, 10_000);
    assert_eq!(p.drive.static_friction_nm, 0.05);
    assert_eq!(p.dac.bits, 12);
    assert_eq!(p.dac.range_v, 10.0);
    let d = p.derived_drive();
    // M(s) = km / (s (1 + Tm s)): Tm = J / F and km = K_u / F (motor rad per V s).
    assert!((d.sole_arm_inertia_kg_m2 / d.viscous_nm_s_per_rad - 0.4).abs() < 1e-12);
    assert!((d.torque_per_volt_nm_per_v / d.viscous_nm_s_per_rad - 837.7).abs() < 1e-9);
    // The P-PI design of section V: XR = wn^2 / km = 62.8^2 / 837.7 = 4.7 (eq. 10, 12).
    assert!((62.8f64.powi(2) / 837.7 - 4.7).abs() < 0.01);
    // Upper arm from the section V move: 2 m/s / 8 rad/s and 88 m/s^2 / 340 rad/s^2.
    assert!((p.geometry.upper_arm_m - 2.0 / 8.0).abs() < 1e-12);
    assert!((p.geometry.upper_arm_m - 88.0 / 340.0).abs() < 0.01);
}

#[test]
fn the_section_v_move_has_the_printed_peaks() {
    // Quintic 5000 counts at the motor = 0.5 rev = pi rad -> 0.1 pi at the joint, in 0.075 s:
    // peak velocity 15/8 D/T, peak acceleration 10/sqrt(3) D/T^2.
    let counts = 5000.0;
    let joint = counts / 10_000.0 * std::f64::consts::TAU / lirmm().drive.gear_ratio;
    assert!((joint - 0.1 * std::f64::consts::PI).abs() < 1e-12);
    let t = 0.075;
    let v = 15.0 / 8.0 * joint / t;
    let a = 10.0 / 3f64.sqrt() * joint / (t * t);
    assert!((v - 8.0).abs() < 0.2, "{v}");
    assert!((a - 340.0).abs() < 20.0, "{a}");
    let la = lirmm().geometry.upper_arm_m;
    assert!((la * v - 2.0).abs() < 0.05);
    assert!((la * a - 88.0).abs() < 8.0);
}

/// The out-of-range error a parameter file gets (any other outcome fails the test).
fn out_of_range(toml: &str) -> deltaloop_number::OutOfRange {
    match DeltaParams::from_toml_str(toml) {
        Err(ParamError::OutOfRange(r)) => r,
        other => panic!("{toml:?}: expected an out-of-range error, got {other:?}"),
    }
}

#[test]
fn partial_user_file_overrides_and_bad_keys_are_errors() {
    let p = DeltaParams::from_toml_str("[mass]\npayload_kg = 0.5\n").unwrap();
    assert_eq!(p.mass.payload_kg, 0.5);
    assert_eq!(p.geometry, lirmm().geometry);
    let e = DeltaParams::from_toml_str("[mass]\npayload = 0.5\n").unwrap_err();
    assert!(
        matches!(e, ParamError::Toml(ref m) if m.contains("payload")),
        "{e}"
    );
    let e = DeltaParams::from_toml_str("[drive]\ngear_ratio = 0.5\n").unwrap_err();
    assert_eq!(
        e,
        ParamError::OutOfRange(
            deltaloop_number::OutOfRange::check("drive.gear_ratio", 0.5, 1.0, 1e3).unwrap_err()
        )
    );
    assert!(
        e.to_string().contains("0.5") && e.to_string().contains("[1, 1000]"),
        "{e}"
    );
    assert_eq!(
        out_of_range("[encoder]\nwidth_bits = 48\n").name,
        "encoder.width_bits = "
    );
    // a plate wider than the base, and a one-count encoder, used to be accepted
    let e = DeltaParams::from_toml_str("[geometry]\nplate_radius_m = 0.3\n").unwrap_err();
    assert!(
        e.to_string().contains(
            "geometry.plate_radius_m < geometry.base_radius_m does not hold: 0.3 against 0.2"
        ),
        "{e}"
    );
    let r = out_of_range("[encoder]\ncounts_per_rev = 1\n");
    assert_eq!(r.name, "encoder.counts_per_rev = ");
    assert!(
        matches!(r.bound, Bound::Within(lo, _) if lo == 4.0.into()),
        "{r}"
    );
    // an upper arm shorter than its default centre of gravity (0.15 m) is refused naming the arm's key,
    // the one set (found by tests/hostile_inputs.rs's proptest: the error named only the other key)
    let e = DeltaParams::from_toml_str("[geometry]\nupper_arm_m = 0.0688\n").unwrap_err();
    assert!(
        e.to_string().contains(
            "mass.upper_arm_cg_m <= geometry.upper_arm_m does not hold: 0.15 against 0.0688"
        ),
        "{e}"
    );
    let e = DeltaParams::from_toml_str("[mass]\nupper_arm_inertia_kg_m2 = 1e-3\n").unwrap_err();
    assert!(matches!(e, ParamError::Inconsistent { .. }), "{e}");
    let r = out_of_range("[drive]\ncoulomb_friction_nm = 0.06\n");
    assert_eq!(r.name, "drive.coulomb_friction_nm = ");
    assert!(
        matches!(r.bound, Bound::Within(_, hi) if hi == 0.05.into()),
        "{r}"
    );
    assert!(DeltaParams::from_toml_str("[pose]\nhome_joint_rad = [0.0, 0.0]\n").is_err());
    assert!(DeltaParams::from_file("/no/such/file.toml").is_err());
}

#[test]
fn inverse_then_forward_kinematics_returns_the_point() {
    let m = whole();
    let mut worst: f64 = 0.0;
    for ix in -4..=4 {
        for iy in -4..=4 {
            for iz in 0..5 {
                let x = Vector3::new(
                    0.04 * f64::from(ix),
                    0.04 * f64::from(iy),
                    -0.30 - 0.04 * f64::from(iz),
                );
                let q = m.kin.inverse(&x).unwrap();
                let back = m.kin.forward(&q).unwrap();
                worst = worst.max((back - x).norm());
                // And the constraint holds for each chain.
                for i in 0..3 {
                    let (s, c) = q[i].sin_cos();
                    let r = (x - m.kin.shifted_elbow(i, s, c)).norm();
                    assert!((r - m.kin.lb).abs() < 1e-12);
                }
            }
        }
    }
    assert!(worst < 1e-12, "worst round-trip error {worst} m");
    for q in POSES {
        let x = m.kin.forward(&q).unwrap();
        let q2 = m.kin.inverse(&x).unwrap();
        for i in 0..3 {
            assert!((q2[i] - q[i]).abs() < 1e-10, "{q:?} -> {q2:?}");
        }
    }
}

#[test]
fn outside_the_workspace_is_an_error_never_nan() {
    let m = whole();
    assert!(matches!(
        m.kin.inverse(&Vector3::new(0.0, 0.0, -2.0)),
        Err(KinError::Unreachable { .. })
    ));
    assert!(matches!(
        m.kin.inverse(&Vector3::new(1.5, 0.0, -0.3)),
        Err(KinError::Unreachable { .. })
    ));
    assert!(m.kin.inverse(&Vector3::new(f64::NAN, 0.0, -0.3)).is_err());
    assert!(m.kin.forward(&[f64::NAN, 0.0, 0.0]).is_err());
    // Forearms (0.3 m) shorter than the elbow circle radius R - r + L_a = 0.4 m at q = 0: the three
    // spheres do not meet, and a plant cannot be built at that home pose.
    let short = DeltaParams::from_toml_str("[geometry]\nforearm_m = 0.3\n").unwrap();
    let ms = Model::new(&short, Configuration::WholeRobot);
    assert!(matches!(
        ms.kin.forward(&[0.0; 3]),
        Err(KinError::Unreachable { .. })
    ));
    assert!(ms.kin.forward(&[1.0, 1.0, 1.0]).is_ok());
    assert!(matches!(
        DeltaPlant::new(&short, Configuration::WholeRobot, 1),
        Err(SimError::HomePose {
            cause: KinError::Unreachable { .. },
            ..
        })
    ));
    assert!(DeltaPlant::new(&short, Configuration::SoleArm, 1).is_ok());
    // Forearm aligned with the upper arm (chain 1 at full stretch, the plate at L_a + L_b from its shifted
    // joint axis): serial singularity, flagged.
    let dir = Vector3::new(-0.5f64.sin(), 0.0, -0.5f64.cos());
    let x = m.kin.u[0] * m.kin.offset_m + dir * ((m.kin.la + m.kin.lb) * (1.0 - 1e-7));
    let q = m.kin.inverse(&x).unwrap();
    assert!(
        matches!(
            m.kin.jacobian(&q),
            Err(KinError::SerialSingular { chain: 1, .. })
        ),
        "{:?}",
        m.kin.jacobian(&q)
    );
    let x_out = m.kin.u[0] * m.kin.offset_m + dir * ((m.kin.la + m.kin.lb) * (1.0 + 1e-7));
    assert!(matches!(
        m.kin.inverse(&x_out),
        Err(KinError::Unreachable { chain: 1 })
    ));
}

#[test]
fn jacobian_matches_finite_differences() {
    let m = whole();
    let h = 1e-6;
    for q in POSES {
        let jac = m.kin.jacobian(&q).unwrap();
        for k in 0..3 {
            let mut qp = q;
            let mut qm = q;
            qp[k] += h;
            qm[k] -= h;
            let col = (m.kin.forward(&qp).unwrap() - m.kin.forward(&qm).unwrap()) / (2.0 * h);
            for r in 0..3 {
                assert!(
                    (jac.j[(r, k)] - col[r]).abs() < 1e-8,
                    "q {q:?} J[{r},{k}] {} fd {}",
                    jac.j[(r, k)],
                    col[r]
                );
            }
        }
        // The loop closure: Jx J = Jq.
        let prod = jac.jx * jac.j;
        for r in 0..3 {
            for k in 0..3 {
                let want = if r == k { jac.jq[r] } else { 0.0 };
                assert!((prod[(r, k)] - want).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn velocity_product_term_matches_second_differences() {
    // Along q(t) = q0 + v t + a t^2 / 2, x''(0) = J a + Jx^-1 h(q0, v): compare with a central second
    // difference of the forward kinematics.
    let m = whole();
    let v = Vector3::new(6.0, -4.0, 3.0);
    let a = Vector3::new(100.0, 250.0, -300.0);
    let h = 1e-4;
    for q in POSES {
        let at = |t: f64| {
            let qt = Vector3::from(q) + v * t + a * (0.5 * t * t);
            m.kin.forward(&[qt[0], qt[1], qt[2]]).unwrap()
        };
        let fd = (at(h) - 2.0 * at(0.0) + at(-h)) / (h * h);
        let jac = m.kin.jacobian(&q).unwrap();
        let xdd = jac.plate_acceleration(&v, &a);
        assert!(
            (xdd - fd).norm() < 1e-5 * (1.0 + xdd.norm()),
            "q {q:?}: {xdd} vs {fd}"
        );
    }
}

/// Potential energy written out again from the parameters (not through the model), for virtual work.
fn potential(p: &DeltaParams, m: &Model, q: &[f64; 3]) -> f64 {
    let mm = &p.mass;
    let plate = mm.plate_mass_kg
        + mm.payload_kg
        + 3.0 * (1.0 - mm.forearm_elbow_fraction) * mm.forearm_mass_kg;
    let g = mm.gravity_m_s2;
    let z = m.kin.forward(q).unwrap().z;
    let mut v = plate * g * z;
    for &qi in q {
        // Arm centre of mass and elbow point mass, both at height -l sin q.
        v -= g * mm.upper_arm_mass_kg * mm.upper_arm_cg_m * qi.sin();
        v -= g * mm.forearm_elbow_fraction * mm.forearm_mass_kg * p.geometry.upper_arm_m * qi.sin();
    }
    v
}

#[test]
fn static_holding_torque_is_the_gradient_of_the_potential() {
    let p = lirmm();
    let m = whole();
    let h = 1e-6;
    for q in POSES {
        let tau = m.gravity_torque(&q).unwrap();
        for k in 0..3 {
            let mut qp = q;
            let mut qm = q;
            qp[k] += h;
            qm[k] -= h;
            let dv = (potential(&p, &m, &qp) - potential(&p, &m, &qm)) / (2.0 * h);
            assert!(
                (tau[k] - dv).abs() < 1e-7,
                "q {q:?} joint {k}: {} vs {dv}",
                tau[k]
            );
        }
    }
    // Home, by symmetry all three equal: arms G_a = (0.2 * 0.15 + 0.05 * 0.25) g, plus a third of the plate
    // weight through dz/dq.
    let t = m.gravity_torque(&[0.0; 3]).unwrap();
    assert!((t[0] - t[1]).abs() < 1e-12 && (t[0] - t[2]).abs() < 1e-12);
    let sole = Model::new(&p, Configuration::SoleArm);
    let ts = sole.gravity_torque(&[0.0; 3]).unwrap();
    assert!((ts[0] + 0.2 * 0.15 * 9.81).abs() < 1e-12, "{}", ts[0]);
}

#[test]
fn inertia_matrix_is_the_kinetic_energy_hessian_and_positive() {
    let m = whole();
    for q in POSES {
        let b = m.inertia(&q).unwrap();
        assert!((b - b.transpose()).norm() < 1e-15);
        assert!(b.cholesky().is_some());
        let dq = [0.7, -1.1, 0.4];
        let t = m.kinetic_energy(&q, &dq).unwrap();
        let v = Vector3::from(dq);
        assert!((t - 0.5 * v.dot(&(b * v))).abs() < 1e-14);
    }
}

#[test]
fn whole_robot_reaches_10_g_within_its_current_limit() {
    // From rest, the motor torque to accelerate the plate at 10 g in any of six directions, at poses over
    // the workspace, plus the static friction, stays within kt * current limit.
    let p = lirmm();
    let m = whole();
    let d = p.derived_drive();
    let a = 10.0 * 9.81;
    let mut worst: f64 = 0.0;
    for x in [
        Vector3::new(0.0, 0.0, -0.38),
        Vector3::new(0.1, 0.0, -0.4),
        Vector3::new(-0.05, 0.08, -0.35),
    ] {
        let q = m.kin.inverse(&x).unwrap();
        let jac = m.kin.jacobian(&q).unwrap();
        for dir in [
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
            Vector3::z(),
            -Vector3::z(),
        ] {
            // At rest h = 0: Jx x'' = Jq q''.
            let xdd = dir * a;
            let jx_xdd = jac.jx * xdd;
            let ddq = [
                jx_xdd[0] / jac.jq[0],
                jx_xdd[1] / jac.jq[1],
                jx_xdd[2] / jac.jq[2],
            ];
            let tau = m.inverse_dynamics(&q, &[0.0; 3], &ddq).unwrap();
            for t in tau.iter() {
                worst = worst.max(t.abs() / p.drive.gear_ratio + p.drive.static_friction_nm);
            }
        }
    }
    assert!(
        worst < d.max_torque_nm,
        "needs {worst} N m at the motor, limit {}",
        d.max_torque_nm
    );
    // ... and it is a real demand, not a trivial one: more than a quarter of the limit.
    assert!(worst > 0.25 * d.max_torque_nm, "{worst}");
}

/// A grid of joint poses over the working range (rad), some of them outside the workspace or near a
/// singularity, for comparing two formulations of the same quantities.
fn pose_grid() -> Vec<[f64; 3]> {
    let mut v = Vec::new();
    for a in -8..=11 {
        for b in -8..=11 {
            for c in -8..=11 {
                v.push([0.2 * f64::from(a), 0.19 * f64::from(b), 0.21 * f64::from(c)]);
            }
        }
    }
    v
}

fn close(a: f64, b: f64, scale: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * scale.max(1.0)
}

/// `Kinematics::closure` and the 3x3 dynamics drop chain 1's `u_1 = (1, 0)` products: exact only if
/// `Kinematics::new` gives exactly that.
#[test]
fn chain_1_lies_exactly_along_x() {
    let k = whole().kin;
    assert_eq!((k.u[0].x, k.u[0].y, k.u[0].z), (1.0, 0.0, 0.0));
}

#[test]
fn the_3x3_jacobian_terms_equal_the_matrix_formulation() {
    let m = whole();
    let (mut ok, mut errs) = (0, 0);
    for q in pose_grid() {
        match (m.kin.terms(&q), m.kin.jacobian(&q)) {
            (Ok(t), Ok(jac)) => {
                ok += 1;
                for a in 0..3 {
                    assert!(close(t.x[a], jac.x[a], 1.0, 1e-14), "{q:?} x");
                    for i in 0..3 {
                        assert!(close(t.s[i][a], jac.s[i][a], 1.0, 1e-14), "{q:?} s");
                        assert!(close(t.b[i][a], jac.b[i][a], 1.0, 1e-15));
                        assert!(close(t.c[i][a], jac.c[i][a], 1.0, 1e-15));
                    }
                }
                let scale = jac.j.abs().max();
                for r in 0..3 {
                    for k in 0..3 {
                        assert!(
                            close(t.j[k][r], jac.j[(r, k)], scale, 1e-12),
                            "{q:?} J[{r},{k}] {} vs {}",
                            t.j[k][r],
                            jac.j[(r, k)]
                        );
                        let inv = t.adj[k][r] * t.inv_det;
                        assert!(close(
                            inv,
                            jac.jx_inv[(r, k)],
                            jac.jx_inv.abs().max(),
                            1e-12
                        ));
                    }
                }
            }
            (Err(e), Err(f)) => {
                errs += 1;
                assert_eq!(
                    std::mem::discriminant(&e),
                    std::mem::discriminant(&f),
                    "{q:?}: {e} vs {f}"
                );
            }
            (a, b) => panic!("{q:?}: the two formulations disagree: {a:?} vs {b:?}"),
        }
    }
    // The grid covers both the workspace and its outside.
    assert!(ok > 500 && errs > 100, "ok {ok} errors {errs}");
}

#[test]
fn the_3x3_forward_dynamics_equals_the_reference_with_any_joints_held() {
    let m = whole();
    let mut n = 0;
    for (p, q) in pose_grid().into_iter().enumerate() {
        let pf = p as f64;
        let dq = [
            6.0 * (pf * 0.7).sin(),
            -5.0 * (pf * 1.3).cos(),
            4.0 * (pf * 0.3).sin(),
        ];
        let tau = [3.0 * (pf * 0.2).cos(), -2.0, 4.0 * (pf * 0.9).sin()];
        for mask in 0..8u32 {
            let held = [mask & 1 != 0, mask & 2 != 0, mask & 4 != 0];
            let (Ok(a), Ok(b)) = (
                m.forward_dynamics(&q, &dq, &tau, held),
                m.forward_dynamics_reference(&q, &dq, &tau, held),
            ) else {
                assert_eq!(
                    m.forward_dynamics(&q, &dq, &tau, held).is_ok(),
                    m.forward_dynamics_reference(&q, &dq, &tau, held).is_ok()
                );
                continue;
            };
            n += 1;
            let scale = b.ddq.abs().max() + b.holding.abs().max();
            for i in 0..3 {
                assert!(
                    close(a.ddq[i], b.ddq[i], scale, 1e-12),
                    "{q:?} {held:?} ddq {} vs {}",
                    a.ddq,
                    b.ddq
                );
                assert!(close(a.holding[i], b.holding[i], scale, 1e-12));
                if held[i] {
                    assert_eq!(a.ddq[i], 0.0);
                } else {
                    assert_eq!(a.holding[i], 0.0);
                }
            }
        }
    }
    assert!(n > 4000, "{n} evaluations compared");
}

#[test]
fn the_inlined_sin_cos_is_within_an_ulp_or_two_of_the_standard_library() {
    use super::trig::sin_cos;
    let mut worst: f64 = 0.0;
    let mut k = 0u64;
    // Dense over the joint range and its neighbourhood, then sparse out to 1e5, then the edge cases.
    let mut check = |x: f64| {
        let (s, c) = sin_cos(x);
        let (s0, c0) = x.sin_cos();
        // In units of the spacing of doubles near 1 (the results are at most 1 in size).
        let e = ((s - s0).abs().max((c - c0).abs())) / f64::EPSILON;
        worst = worst.max(e);
        k += 1;
        assert!(e <= 1.0, "x = {x}: ({s}, {c}) vs ({s0}, {c0})");
    };
    for i in -400_000..=400_000 {
        check(f64::from(i) * 1e-5);
    }
    for i in -100_000..=100_000 {
        check(f64::from(i) * 0.999_9);
    }
    for x in [
        0.0,
        -0.0,
        1e-300,
        f64::MIN_POSITIVE,
        std::f64::consts::FRAC_PI_4,
        std::f64::consts::FRAC_PI_2,
    ] {
        check(x);
        check(-x);
    }
    assert!(
        k > 1_000_000 && worst > 0.0,
        "{k} points, worst {worst} eps"
    );
    let (s, c) = sin_cos(f64::NAN);
    assert!(s.is_nan() && c.is_nan());
    assert_eq!(sin_cos(2e5), 2e5f64.sin_cos());
    assert_eq!(sin_cos(-0.0).0.to_bits(), (-0.0f64).to_bits());
}

#[test]
fn the_angle_sum_from_a_nearby_angle_is_within_two_ulps_of_the_standard_library() {
    use super::trig::{sin_cos, sin_cos_near, NEAR_SPAN_RAD};
    let mut worst: f64 = 0.0;
    let mut k = 0u64;
    for b in -3000..=3000 {
        let base = f64::from(b) * 1.3e-3;
        let sc = sin_cos(base);
        // delta = 0 gives the base's values exactly.
        assert_eq!(sin_cos_near(base, base, sc), sc);
        for j in -40..=40 {
            // Out to 1.25 times the span: the far ones go to sin_cos.
            let x = base + f64::from(j) * (NEAR_SPAN_RAD / 32.0) + 1e-9 * f64::from(b % 7);
            let (s, c) = sin_cos_near(x, base, sc);
            let (s0, c0) = x.sin_cos();
            let e = ((s - s0).abs().max((c - c0).abs())) / f64::EPSILON;
            assert!(e <= 2.0, "x = {x} from {base}: ({s}, {c}) vs ({s0}, {c0})");
            if (x - base).abs() > NEAR_SPAN_RAD {
                assert_eq!((s, c), sin_cos(x));
            }
            worst = worst.max(e);
            k += 1;
        }
    }
    assert!(k > 400_000 && worst > 0.0, "{k} points, worst {worst} eps");
    let (s, c) = sin_cos_near(f64::NAN, 0.0, (0.0, 1.0));
    assert!(s.is_nan() && c.is_nan());
}

/// The three-chain angle sum in lanes is the per-chain one bit for bit, lane by lane, on the fast path
/// (every lane within the span) and on the per-chain one (a lane beyond it, or NaN); the lanes' rotations
/// and selections put each chain where the 3x3 code expects it.
#[test]
fn the_angle_sum_in_lanes_is_the_per_chain_one_bit_for_bit() {
    use super::lanes::L4;
    use super::trig::{sin_cos, sin_cos_near, sin_cos_near_lanes, NEAR_SPAN_RAD};
    let bits = |sc: (f64, f64)| (sc.0.to_bits(), sc.1.to_bits());
    let mut k = 0;
    for b in -300..=300 {
        let base = [
            f64::from(b) * 1.1e-2,
            0.3 - f64::from(b) * 7e-3,
            f64::from(b % 17) * 0.1,
        ];
        let sc = base.map(sin_cos);
        for j in -12..=12 {
            let step = f64::from(j) * NEAR_SPAN_RAD / 10.0;
            // Lane 2 goes beyond the span for |j| > 10, and is NaN at j = 12: the per-chain path.
            let x = [
                base[0] + step,
                base[1] - 0.5 * step,
                if j == 12 { f64::NAN } else { base[2] + step },
            ];
            let (s, c) = sin_cos_near_lanes(
                L4::from3(&x),
                L4::from3(&base),
                L4::new([sc[0].0, sc[1].0, sc[2].0, 0.0]),
                L4::new([sc[0].1, sc[1].1, sc[2].1, 0.0]),
            );
            let (s, c) = (s.to3(), c.to3());
            for i in 0..2 {
                assert_eq!(
                    bits((s[i], c[i])),
                    bits(sin_cos_near(x[i], base[i], sc[i])),
                    "{x:?} from {base:?}, lane {i}"
                );
            }
            let expected = sin_cos_near(x[2], base[2], sc[2]);
            if j == 12 {
                assert!(s[2].is_nan() && c[2].is_nan() && expected.0.is_nan());
            } else {
                assert_eq!(
                    bits((s[2], c[2])),
                    bits(expected),
                    "{x:?} from {base:?}, lane 2"
                );
            }
            k += 1;
        }
    }
    assert!(k > 15_000);
    let v = L4::new([1.0, 2.0, 3.0, 4.0]);
    assert_eq!(v.r1().to4(), [2.0, 3.0, 1.0, 4.0]);
    assert_eq!(v.r2().to4(), [3.0, 1.0, 2.0, 4.0]);
    assert_eq!(
        L4::first_from(L4::splat(9.0), v).to4(),
        [9.0, 2.0, 3.0, 4.0]
    );
    assert_eq!(
        L4::select([true, false, true, false], L4::splat(0.0), v).to4(),
        [0.0, 2.0, 0.0, 4.0]
    );
    assert!(v.abs_at_least(1.0) && !v.abs_at_least(1.5) && v.abs_at_most(3.0));
    assert!(!L4::new([0.0, f64::NAN, 0.0, 0.0]).abs_at_most(1.0));
}

// ---- The 3x3 step against the reference step, and the schedule of integration pieces ----

use super::interval::{Interval, Latch};
use super::schedule::IntegrateAhead;
use crate::friction::{SlipState, Stiction};

/// Runs `periods` periods of `ts` on two copies of `plant` (the 3x3 step and the reference step), calling
/// `drive(k, plant)` before each period on both; returns the largest joint-angle difference seen, rad.
fn step_deviation(
    plant: &DeltaPlant,
    ts: f64,
    periods: usize,
    mut drive: impl FnMut(usize, &mut DeltaPlant),
) -> f64 {
    let (mut fast, mut reference) = (plant.clone(), plant.clone());
    let mut worst: f64 = 0.0;
    for k in 0..periods {
        drive(k, &mut fast);
        drive(k, &mut reference);
        fast.advance(ts);
        reference.advance_reference(ts);
        assert_eq!(
            fast.fault().is_some(),
            reference.fault().is_some(),
            "period {k}"
        );
        assert_eq!(fast.slip_states(), reference.slip_states(), "period {k}");
        for i in 0..3 {
            worst = worst.max((fast.joint_angles()[i] - reference.joint_angles()[i]).abs());
        }
    }
    assert!(fast.fault().is_none(), "{:?}", fast.fault());
    worst
}

#[test]
fn the_3x3_step_follows_the_reference_step_within_1e_12_rad() {
    let ts = 0.0002;
    let mut worst: f64 = 0.0;
    let mut cases = 0;
    let mut record = |name: &str, w: f64| {
        eprintln!("{name}: largest |q - q_reference| = {w:e} rad");
        assert!(w <= 1e-12, "{name}: {w} rad");
        worst = worst.max(w);
        cases += 1;
    };
    // Free coupled motion without gravity and friction, 1 s (the energy test).
    let p0 = DeltaParams::from_toml_str("[mass]\ngravity_m_s2 = 0.0\n").unwrap();
    let mut free = DeltaPlant::new(&p0, Configuration::WholeRobot, DEFAULT_SUBSTEPS).unwrap();
    free.set_friction(0.0, Stiction::NONE);
    free.set_state([-0.5, 0.2, 0.0], [1.0, -0.8, 0.5]).unwrap();
    record("free motion", step_deviation(&free, ts, 5000, |_, _| {}));
    // The unpowered fall with gravity, 0.2 s.
    let p = lirmm();
    let mut fall = DeltaPlant::new(&p, Configuration::WholeRobot, DEFAULT_SUBSTEPS).unwrap();
    fall.set_friction(0.0, Stiction::NONE);
    fall.set_state([0.3, 0.1, 0.2], [2.0, -3.0, 1.0]).unwrap();
    record("fall", step_deviation(&fall, ts, 1000, |_, _| {}));
    // With friction: a varying D/A command that starts, reverses and stops the shafts (stick and slip).
    let plant = DeltaPlant::new(&p, Configuration::WholeRobot, DEFAULT_SUBSTEPS).unwrap();
    let g = plant.gravity_torque().unwrap();
    let ku = plant.drive().torque_per_volt_nm_per_v;
    let codes_per_volt = 2048.0 / 10.0;
    record(
        "stick-slip under D/A codes",
        step_deviation(&plant, ts, 3000, |k, pl| {
            let t = k as f64 * ts;
            let u: [f64; 3] = std::array::from_fn(|i| {
                let wave =
                    0.08 * (6.0 * t + i as f64).sin() * if k % 700 < 500 { 1.0 } else { 0.0 };
                (g[i] / 10.0 + wave) / ku
            });
            pl.latch_dac_codes(u.map(|v| (v * codes_per_volt).round() as i32));
        }),
    );
    // Gravity compensation with an offset below breakaway, then one motor above it.
    record(
        "held, then breakaway",
        step_deviation(&plant, ts, 2000, |k, pl| {
            let extra = if k < 1000 { 0.04 } else { 0.06 };
            pl.set_command_volts([
                (g[0] / 10.0 + extra) / ku,
                (g[1] / 10.0 + 0.04) / ku,
                (g[2] / 10.0 + 0.04) / ku,
            ]);
        }),
    );
    assert_eq!(cases, 4);
    eprintln!("largest deviation over all cases: {worst:e} rad");
}

fn moving_plant(substeps: u32) -> DeltaPlant {
    let mut plant = DeltaPlant::new(&lirmm(), Configuration::WholeRobot, substeps).unwrap();
    plant.set_state([0.3, 0.1, 0.2], [2.0, -3.0, 1.0]).unwrap();
    plant.latch_dac_codes([-300, 200, -100]);
    plant
}

fn bits(p: &DeltaPlant) -> Vec<u64> {
    let mut v: Vec<u64> = p
        .joint_angles()
        .iter()
        .chain(&p.joint_rates())
        .map(|x| x.to_bits())
        .collect();
    v.push(p.time_s().to_bits());
    v
}

#[test]
fn a_latch_at_the_interval_start_is_latch_then_advance_bit_for_bit() {
    let ts_ns = 200_000;
    let (mut a, mut b) = (moving_plant(4), moving_plant(4));
    for k in 0..400u64 {
        let codes = [(k as i32 * 7) % 600 - 300, 150 - (k as i32 * 3) % 300, -50];
        let iv = Interval::one(k * ts_ns, ts_ns);
        assert_eq!(
            a.advance_with_latches(
                iv,
                &[Latch {
                    at_ns: k * ts_ns,
                    codes
                }]
            ),
            1
        );
        b.latch_dac_codes(codes);
        b.advance(ts_ns as f64 * 1e-9);
        assert_eq!(bits(&a), bits(&b), "period {k}");
    }
    assert!(a.fault().is_none());
}

#[test]
fn integrate_ahead_with_redo_gives_the_straight_schedule_bit_for_bit() {
    let ts_ns = 200_000u64;
    let iv = Interval {
        start_ns: 1_000_000,
        periods: 1,
        period_ns: ts_ns,
    };
    let base = moving_plant(4);
    // Latch sets: inside a substep, on a grid point (50 us), before the start (applied at the start),
    // out of order (applied at the previous latch), and one at the end (not this interval's).
    let sets: [&[u64]; 8] = [
        &[1_013_777],
        &[1_050_000, 1_120_001],
        &[999_000, 1_030_000, 1_199_999],
        &[1_100_000, 1_040_000],
        &[1_060_000, 1_200_000],
        // Short pieces (two-stage rule): 400 ns, then 500 ns, then the rest of the substep by RK4.
        &[1_000_400, 1_000_900],
        // A short piece, then a redo from a later latch that restores the state the piece left.
        &[1_000_400, 1_100_000],
        // Two short pieces at the end of a substep, then the next substep.
        &[1_049_700, 1_049_900],
    ];
    for set in sets {
        let latches: Vec<Latch> = set
            .iter()
            .enumerate()
            .map(|(i, &at_ns)| Latch {
                at_ns,
                codes: [100 * i as i32 - 400, 250, -30 * i as i32],
            })
            .collect();
        let mut straight = base.clone();
        let n = straight.advance_with_latches(iv, &latches);
        let mut ahead = base.clone();
        let mut run = IntegrateAhead::begin(&ahead, iv);
        let mut applied = 0;
        for l in &latches {
            if run.latch(&mut ahead, *l).is_some() {
                applied += 1;
                assert!(run.is_integrated());
            }
        }
        run.finish(&mut ahead);
        assert_eq!(applied, n, "{set:?}");
        assert_eq!(bits(&ahead), bits(&straight), "{set:?}");
        assert_eq!(ahead.command_volts(), straight.command_volts());
        // And the latches did something: the end state differs from the held value's.
        let mut held = base.clone();
        held.advance_with_latches(iv, &[]);
        assert_ne!(bits(&held), bits(&straight), "{set:?}");
        assert!((straight.time_s() - base.time_s() - 2e-4).abs() < 1e-15);
    }
    // A latch at the end is left for the next interval.
    let mut p = base.clone();
    let mut run = IntegrateAhead::begin(&p, iv);
    assert_eq!(
        run.latch(
            &mut p,
            Latch {
                at_ns: iv.end_ns(),
                codes: [1, 2, 3]
            }
        ),
        None
    );
    assert!(!run.is_integrated());
}

#[test]
fn a_gap_of_n_periods_integrates_with_n_times_the_substeps() {
    // Three periods of 0.2 ms at 4 substeps per period are the grid of one 0.6 ms period at 12 substeps.
    let gap = Interval {
        start_ns: 0,
        periods: 3,
        period_ns: 200_000,
    };
    let long = Interval::one(0, 600_000);
    let (mut a, mut b) = (moving_plant(4), moving_plant(12));
    let latch = [Latch {
        at_ns: 333_333,
        codes: [400, -400, 0],
    }];
    a.advance_with_latches(gap, &latch);
    b.advance_with_latches(long, &latch);
    assert_eq!(bits(&a), bits(&b));
    // Whereas 4 substeps over the whole gap is a different (coarser) integration.
    let mut c = moving_plant(4);
    c.advance_with_latches(Interval::one(0, 600_000), &latch);
    assert_ne!(bits(&a), bits(&c));
}

// ---- The short-piece rule: a cut piece <= 1/SHORT_PIECE_DIVISOR of a substep by the two-stage Nyström rule ----

use super::plant::SHORT_PIECE_DIVISOR;

/// One 20 us period at one substep per period, as in the pipelined main job.
const TS_NS: u64 = 20_000;

/// The bound on a piece's joint-angle deviation from the fine reference, rad: the rounding level, which
/// RK4 pieces and full RK4 substeps reach too (measured up to 3.9e-16 rad).
const PIECE_BOUND_RAD: f64 = 5e-16;
/// The same for the joint rates, rad/s (measured up to 6.2e-15 rad/s, the reference's own rounding over
/// 64 substeps).
const PIECE_BOUND_RAD_S: f64 = 8e-15;

/// States met on the main job's kind of trajectory, with their D/A codes: moving fast (the section V
/// move's 7.9 rad/s peak joint rate), accelerating at the current limit (~10 g), one shaft slowing towards
/// a stiction stop (2 mrad/s, stuck after the first 20 us substep), and one shaft stuck while the others
/// move (the breakaway decision's evaluation reused as the first stage).
fn short_piece_states() -> Vec<(&'static str, DeltaPlant)> {
    let state = |q: [f64; 3], dq: [f64; 3], codes: [i32; 3]| {
        let mut p = DeltaPlant::new(&lirmm(), Configuration::WholeRobot, 1).unwrap();
        p.set_state(q, dq).unwrap();
        p.latch_dac_codes(codes);
        p
    };
    vec![
        (
            "moving fast",
            state([0.3, 0.1, 0.2], [7.9, -7.0, 5.0], [-300, 200, -100]),
        ),
        (
            "accelerating at the current limit",
            state([0.1, -0.2, 0.3], [1.0, -1.0, 0.5], [2047, -2048, 2047]),
        ),
        (
            "near a stiction stop",
            state([0.2, 0.0, -0.1], [2e-3, -3.0, 1.0], [-300, 100, 50]),
        ),
        (
            "one shaft stuck",
            state([0.3, 0.1, 0.2], [0.0, -3.0, 1.0], [80, 200, -100]),
        ),
    ]
}

/// `plant` integrated over `len_ns` by `fine` RK4 substeps (the reference).
fn fine_piece(plant: &DeltaPlant, len_ns: u64, fine: u32) -> DeltaPlant {
    let mut f = DeltaPlant::new(&lirmm(), Configuration::WholeRobot, fine).unwrap();
    f.restore(&plant.checkpoint());
    f.advance(len_ns as f64 * 1e-9);
    f
}

/// The largest joint-angle (rad) and joint-rate (rad/s) differences of two plants.
fn gap(a: &DeltaPlant, b: &DeltaPlant) -> (f64, f64) {
    let (qa, qb, va, vb) = (
        a.joint_angles(),
        b.joint_angles(),
        a.joint_rates(),
        b.joint_rates(),
    );
    (0..3).fold((0.0f64, 0.0f64), |(q, v), i| {
        (q.max((qa[i] - qb[i]).abs()), v.max((va[i] - vb[i]).abs()))
    })
}

fn within_piece_bound((q, v): (f64, f64)) -> bool {
    q <= PIECE_BOUND_RAD && v <= PIECE_BOUND_RAD_S
}

/// Pieces of 20 ns up to the threshold (625 ns of a 20 us substep), through `advance_within`, on four
/// states of the main job's kind: the two-stage Nyström piece and an RK4 piece of the same length both
/// end within 5e-16 rad and 8e-15 rad/s of 64 RK4 substeps over the piece; so does a full 20 us RK4
/// substep against 64 over it (measured: 0.3-3.9e-16 rad, 0.9-3.6e-15 rad/s), i.e. all three are at
/// rounding. Measured on 17 December 2026, largest over the states and lengths: Nyström piece 1.9e-16 rad
/// and 6.2e-15 rad/s, RK4 piece the same (the reference's rounding).
///
/// That the fine reference resolves the rule's own error is checked beyond the threshold: 5 and 10 us
/// pieces by the Nyström rule deviate by 3.7e-15 to 6.2e-14 and 2.9e-14 to 5.0e-13 rad/s (the cubic law:
/// a ratio of 8.0-8.2 between them), which extrapolates to at most 1.2e-16 rad/s at 625 ns, an eighth of
/// the rounding above (and to 1e-15 rad/s at 1/16 of the substep: that is why the threshold is 1/32). The
/// explicit midpoint rule, the brief's first candidate with the same two evaluations, measured 7.1e-14
/// rad/s at 1.25 us under the current limit (second order in the rates): not kept.
#[test]
fn short_pieces_by_the_two_stage_rule_are_as_close_to_a_fine_reference_as_rk4_pieces() {
    let iv = Interval::one(0, TS_NS);
    let threshold_ns = TS_NS / u64::from(SHORT_PIECE_DIVISOR);
    assert_eq!(threshold_ns, 625);
    for (name, p) in short_piece_states() {
        let mut full = p.clone();
        full.advance_within(&iv, 0, TS_NS);
        let full_gap = gap(&full, &fine_piece(&p, TS_NS, 64));
        eprintln!("{name}: full 20 us RK4 substep: {full_gap:?} (rad, rad/s)");
        assert!(within_piece_bound(full_gap), "{name}: {full_gap:?}");
        for len in [20, 100, 300, 400, 500, threshold_ns] {
            let reference = fine_piece(&p, len, 64);
            let (mut short, mut rk4) = (p.clone(), p.clone());
            short.advance_within(&iv, 0, len);
            rk4.advance_within_by::<false>(&iv, 0, len);
            assert_eq!(
                short.slip_states(),
                reference.slip_states(),
                "{name} {len} ns"
            );
            assert_eq!(
                rk4.slip_states(),
                reference.slip_states(),
                "{name} {len} ns"
            );
            assert_eq!(short.time_s(), rk4.time_s());
            let (gs, gr) = (gap(&short, &reference), gap(&rk4, &reference));
            eprintln!("{name}: {len} ns: two-stage {gs:?}, rk4 {gr:?}");
            assert!(within_piece_bound(gs), "{name} {len} ns: {gs:?}");
            assert!(within_piece_bound(gr), "{name} {len} ns: {gr:?}");
        }
        // Beyond the threshold the rule's error is resolved and cubic in the length.
        let long = |len_ns: u64| {
            let mut s = p.clone();
            assert!(s.short_substep(len_ns as f64 * 1e-9));
            gap(&s, &fine_piece(&p, len_ns, 64)).1
        };
        let (e5, e10) = (long(5_000), long(10_000));
        eprintln!("{name}: two-stage rule over 5 us {e5:e} rad/s, 10 us {e10:e} rad/s");
        assert!(e10 > 3.0 * PIECE_BOUND_RAD_S, "{name}: {e10}");
        assert!((6.0..10.0).contains(&(e10 / e5)), "{name}: {}", e10 / e5);
        let at_threshold = e10 * (threshold_ns as f64 / 10_000.0).powi(3);
        assert!(
            at_threshold <= PIECE_BOUND_RAD_S / 8.0,
            "{name}: {at_threshold}"
        );
    }
    // The stiction state is near a stop indeed: shaft 1 slips through the first substep, is stuck after
    // the second.
    let (_, mut near) = short_piece_states().remove(2);
    near.advance_within(&iv, 0, TS_NS);
    assert_ne!(near.slip_states()[0], SlipState::Stuck);
    near.advance_within(&Interval::one(TS_NS, TS_NS), TS_NS, 2 * TS_NS);
    assert_eq!(near.slip_states()[0], SlipState::Stuck);
}

/// The D/A codes of interval `k` (20 us each) of a command that starts, reverses and stops the shafts: a
/// tenth of the gravity torque `g` (N m, joint side) plus a 0.3 N m wave at 300 rad/s, on for 700 intervals
/// of each 1000; `ku` is the drive's torque per volt, and 204.8 codes make a volt.
fn wave_codes(k: u64, g: &[f64; 3], ku: f64) -> [i32; 3] {
    let t = k as f64 * 20e-6;
    std::array::from_fn(|i| {
        let wave = 0.3 * (300.0 * t + i as f64).sin() * if k % 1000 < 700 { 1.0 } else { 0.0 };
        ((g[i] / 10.0 + wave) / ku * 204.8).round() as i32
    })
}

/// An interval with a latch 400 ns in, by `advance_with_latches` (a two-stage piece, then RK4), ends
/// within the piece bound of the same interval with every piece by RK4 (measured: 0 rad and at most
/// 3.9e-18 rad/s over the four states: bit for bit in two of them; the sole arm, through its one-joint
/// dynamics, 0 rad and 0 rad/s); and 2500 such intervals (50 ms) under
/// a D/A command that starts, reverses and stops the shafts (nine stops) stay within 1e-12 rad of the
/// RK4-only schedule (measured 1.0e-17 rad), with the same stick/slip states throughout.
#[test]
fn an_interval_latched_400_ns_in_matches_the_rk4_only_schedule() {
    for (name, p) in short_piece_states() {
        let latch = [Latch {
            at_ns: 400,
            codes: [500, -700, 300],
        }];
        let (mut short, mut rk4) = (p.clone(), p.clone());
        assert_eq!(
            short.advance_with_latches(Interval::one(0, TS_NS), &latch),
            1
        );
        assert_eq!(
            rk4.advance_with_latches_rk4(Interval::one(0, TS_NS), &latch),
            1
        );
        let g = gap(&short, &rk4);
        eprintln!("{name}: latched at 400 ns: {g:?} (rad, rad/s)");
        assert!(within_piece_bound(g), "{name}: {g:?}");
        assert_eq!(short.slip_states(), rk4.slip_states());
    }
    // The sole arm takes the same rule through its one-joint dynamics.
    let mut sole = DeltaPlant::new(&lirmm(), Configuration::SoleArm, 1).unwrap();
    sole.set_state([0.2, 0.0, 0.0], [3.0, 0.0, 0.0]).unwrap();
    sole.latch_dac_codes([-400, 0, 0]);
    let (mut short, mut rk4) = (sole.clone(), sole.clone());
    let latch = [Latch {
        at_ns: 400,
        codes: [600, 0, 0],
    }];
    short.advance_with_latches(Interval::one(0, TS_NS), &latch);
    rk4.advance_with_latches_rk4(Interval::one(0, TS_NS), &latch);
    let g = gap(&short, &rk4);
    eprintln!("sole arm: latched at 400 ns: {g:?} (rad, rad/s)");
    assert!(within_piece_bound(g), "sole arm: {g:?}");
    assert!(short.joint_angles()[0] > 0.2);
    let mut short = DeltaPlant::new(&lirmm(), Configuration::WholeRobot, 1).unwrap();
    let g = short.gravity_torque().unwrap();
    let ku = short.drive().torque_per_volt_nm_per_v;
    let mut rk4 = short.clone();
    let mut worst: f64 = 0.0;
    let mut stops = 0;
    for k in 0..2500u64 {
        let codes = wave_codes(k, &g, ku);
        let iv = Interval::one(k * TS_NS, TS_NS);
        let latch = [Latch {
            at_ns: k * TS_NS + 400,
            codes,
        }];
        let before = short.slip_states();
        short.advance_with_latches(iv, &latch);
        rk4.advance_with_latches_rk4(iv, &latch);
        assert_eq!(short.slip_states(), rk4.slip_states(), "interval {k}");
        stops += (0..3)
            .filter(|&i| {
                before[i] != SlipState::Stuck && short.slip_states()[i] == SlipState::Stuck
            })
            .count();
        worst = worst.max(gap(&short, &rk4).0);
    }
    assert!(short.fault().is_none(), "{:?}", short.fault());
    eprintln!(
        "2500 intervals latched 400 ns in: largest |q - q_rk4| = {worst:e} rad; {stops} stops"
    );
    assert!(worst <= 1e-12, "{worst}");
    // The command stopped the shafts (and restarted them) several times.
    assert!(stops >= 3, "{stops}");
}

/// At the threshold's edge: a piece of exactly 1/32 of the substep takes the two-stage rule, one
/// nanosecond longer takes RK4, at the start of the interval and at its end. Seen through the result: the
/// RK4 piece gives bit for bit the RK4-only schedule, the two-stage piece differs from it. On the 20 us
/// grid the two rules round alike as often as not (both are at rounding there), so the edge is checked
/// on a coarse grid where the rule's own error shows: one substep of 320 us (threshold 10 us), and four
/// substeps of 320.016 us (threshold 10 000.5 ns, between two nanoseconds); the sole arm's step too.
#[test]
fn a_piece_just_above_the_threshold_takes_rk4_and_one_at_it_the_two_stage_rule() {
    let latched = |substeps: u32, period_ns: u64, at_ns: u64| {
        let base = moving_plant(substeps);
        let latch = [Latch {
            at_ns,
            codes: [400, -400, 100],
        }];
        let (mut short, mut rk4) = (base.clone(), base.clone());
        let iv = Interval::one(0, period_ns);
        short.advance_with_latches(iv, &latch);
        rk4.advance_with_latches_rk4(iv, &latch);
        assert!(short.fault().is_none());
        bits(&short) == bits(&rk4)
    };
    // One substep of 320 us: the threshold is 10 us.
    assert!(!latched(1, 320_000, 10_000));
    assert!(latched(1, 320_000, 10_001));
    assert!(!latched(1, 320_000, 320_000 - 10_000));
    assert!(latched(1, 320_000, 320_000 - 10_001));
    // Four substeps of 320.016 us: 10 000 ns is below 10 000.5, 10 001 above; in the first substep, at
    // the end of the second, at the start of the third.
    let (s, p) = (320_016, 4 * 320_016);
    assert!(!latched(4, p, 10_000));
    assert!(latched(4, p, 10_001));
    assert!(!latched(4, p, 2 * s - 10_000));
    assert!(latched(4, p, 2 * s - 10_001));
    assert!(!latched(4, p, 2 * s + 10_000));
    assert!(latched(4, p, 2 * s + 10_001));
    // A latch at the start or on a grid point cuts nothing: RK4 throughout.
    assert!(latched(4, p, 0));
    assert!(latched(4, p, s));
    // The sole arm's step (its one-joint dynamics) takes the rule at the same place.
    let sole = |at_ns: u64| {
        let mut base = DeltaPlant::new(&lirmm(), Configuration::SoleArm, 1).unwrap();
        base.set_state([0.2, 0.0, 0.0], [3.0, 0.0, 0.0]).unwrap();
        let latch = [Latch {
            at_ns,
            codes: [600, 0, 0],
        }];
        let (mut short, mut rk4) = (base.clone(), base.clone());
        short.advance_with_latches(Interval::one(0, 320_000), &latch);
        rk4.advance_with_latches_rk4(Interval::one(0, 320_000), &latch);
        assert!(short.fault().is_none());
        bits(&short) == bits(&rk4)
    };
    assert!(!sole(10_000));
    assert!(sole(10_001));
}

/// A driven trajectory of the whole robot at Ts = 20 us, `periods` periods, `substeps` steps each (the
/// two-stage rule for every step when `two_stage`): the joint angles after each period. The drive holds
/// the arms against gravity with a light proportional-derivative pull home and three sines on top, enough
/// to break stiction and stop again many times (the sines reverse the shafts).
fn driven_angles(p: &DeltaParams, periods: usize, substeps: u32, two_stage: bool) -> Vec<[f64; 3]> {
    let ts = 20e-6;
    let mut pl = DeltaPlant::new(p, Configuration::WholeRobot, substeps).unwrap();
    let ku = pl.drive().torque_per_volt_nm_per_v;
    let n = pl.params().drive.gear_ratio;
    let mut out = Vec::with_capacity(periods);
    for k in 0..periods {
        let t = k as f64 * ts;
        let sines = [
            0.8 * (7.0 * t).sin(),
            -0.7 * (5.0 * t + 0.3).sin(),
            0.6 * (9.0 * t + 1.0).sin(),
        ];
        let g = pl.gravity_torque().unwrap();
        let (q, dq) = (pl.joint_angles(), pl.joint_rates());
        pl.set_command_volts(std::array::from_fn(|j| {
            g[j] / n / ku + sines[j] - 8.0 * q[j] - 0.3 * dq[j]
        }));
        if two_stage {
            for _ in 0..substeps {
                assert!(
                    pl.short_substep(ts / f64::from(substeps)),
                    "{:?}",
                    pl.fault()
                );
            }
        } else {
            pl.advance(ts);
        }
        assert!(pl.fault().is_none(), "{:?}", pl.fault());
        out.push(pl.joint_angles());
    }
    out
}

fn largest_gap(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |j| (x[j] - y[j]).abs()))
        .fold(0.0, f64::max)
}

/// What the loop's substep costs in accuracy, against the same trajectory 16 times finer. Without friction
/// RK4 at 20 us is at rounding (fourth order) and the two-stage rule, taken for every step, is not
/// (second order globally: its rate error is third order locally where the acceleration depends on the
/// rate); with the LIRMM shafts' stiction the error is first order in the step, from deciding stick and
/// slip on the substep grid, some 1e5 times the two rules' difference and still a small fraction of an
/// encoder count (15 915 counts per joint radian). Measured 17 December 2026 over 1 s: RK4 4.0e-15 rad and
/// the two-stage rule 2.5e-12 rad without friction; 3.8e-7 rad for both with it (1.7e-7 at 10 us), the
/// two rules 1.7e-12 rad apart (docs/delta-robot.md, "What the substep costs").
#[test]
fn the_substeps_error_is_rounding_without_friction_and_first_order_with_stiction() {
    let periods = 25_000; // 0.5 s
    let mut smooth = lirmm();
    smooth.drive.static_friction_nm = 0.0;
    smooth.drive.coulomb_friction_nm = 0.0;
    let fine = driven_angles(&smooth, periods, 16, false);
    let rk4 = largest_gap(&driven_angles(&smooth, periods, 1, false), &fine);
    let two_20 = largest_gap(&driven_angles(&smooth, periods, 1, true), &fine);
    let two_10 = largest_gap(&driven_angles(&smooth, periods, 2, true), &fine);
    assert!(rk4 < 1e-13, "RK4 without friction: {rk4:e} rad");
    assert!(
        two_20 > 10.0 * rk4,
        "the two-stage rule: {two_20:e} rad, RK4 {rk4:e}"
    );
    let order = (two_20 / two_10).log2();
    assert!(
        (1.5..=2.6).contains(&order),
        "two-stage order {order}: {two_20:e}, {two_10:e}"
    );

    let p = lirmm();
    let fine = driven_angles(&p, periods, 16, false);
    let at_20 = driven_angles(&p, periods, 1, false);
    let e20 = largest_gap(&at_20, &fine);
    let e10 = largest_gap(&driven_angles(&p, periods, 2, false), &fine);
    let order = (e20 / e10).log2();
    assert!(
        (0.6..=1.5).contains(&order),
        "with stiction, order {order}: {e20:e}, {e10:e}"
    );
    let counts_per_rad = 15_915.0;
    assert!(e20 * counts_per_rad < 0.05, "{e20:e} rad at 20 us");
    let rules = largest_gap(&at_20, &driven_angles(&p, periods, 1, true));
    assert!(
        rules < 1e-4 * e20,
        "the two rules differ by {rules:e} rad, the step by {e20:e}"
    );
}

/// FNV-1a, 64 bit, over the little-endian bytes of the words.
fn fnv1a(words: impl IntoIterator<Item = u64>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for w in words {
        for b in w.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// The bits of the whole robot's trajectory do not depend on the instruction set the plant is built for:
/// the 3x3 step computes in the lanes of 256-bit vectors where AVX2 is enabled at compile time and in plain
/// arrays elsewhere, and its fused multiply-adds are one instruction where the CPU has FMA and a correctly
/// rounded library call where it has not; every one of those gives the same IEEE result. 4000 intervals of
/// 20 us (80 ms) latched 400 ns in (short pieces and full substeps) under a D/A command that starts,
/// reverses and stops the shafts, and one period of 1 ms at 10 substeps, hashed state by state: the hash
/// recorded here from the native build (AVX2, FMA) is what `.ci/run` also checks in a build for plain
/// x86-64 (no AVX, no FMA). A change meant to move the plant's numbers re-records it, with the reason.
#[test]
fn the_trajectory_is_the_same_bits_on_every_instruction_set() {
    let mut plant = DeltaPlant::new(&lirmm(), Configuration::WholeRobot, 1).unwrap();
    let g = plant.gravity_torque().unwrap();
    let ku = plant.drive().torque_per_volt_nm_per_v;
    let mut words = Vec::new();
    let mut stops = 0;
    for k in 0..4000u64 {
        let codes = wave_codes(k, &g, ku);
        let before = plant.slip_states();
        plant.advance_with_latches(
            Interval::one(k * TS_NS, TS_NS),
            &[Latch {
                at_ns: k * TS_NS + 400,
                codes,
            }],
        );
        stops += (0..3)
            .filter(|&i| {
                before[i] != SlipState::Stuck && plant.slip_states()[i] == SlipState::Stuck
            })
            .count();
        words.extend(plant.state_bits());
    }
    let mut substeps = DeltaPlant::new(&lirmm(), Configuration::WholeRobot, 10).unwrap();
    substeps
        .set_state([0.3, 0.1, 0.2], [2.0, -3.0, 1.0])
        .unwrap();
    substeps.set_command_volts([-0.5, 0.4, -0.3]);
    substeps.advance(1e-3);
    words.extend(substeps.state_bits());
    assert!(plant.fault().is_none() && substeps.fault().is_none());
    assert!(stops >= 3, "{stops}");
    let hash = fnv1a(words);
    assert_eq!(hash, 0x687e_8bb6_5074_0dbd, "trajectory hash {hash:#018x}");
}

/// The drive's watchdog composed with integrate-ahead (what the runtime's real-time plant stage does with
/// each D/A value and at each interval's end): the value feeds the watchdog, the watchdog's zero volts
/// are latched one timeout later inside the interval when nothing new came, and the result is the
/// straight schedule with both latches, bit for bit.
#[test]
fn integrate_ahead_behind_the_drive_watchdog_is_the_straight_schedule_with_its_zero() {
    use crate::drive_watchdog::DriveWatchdog;
    let iv = Interval::one(0, 10_000_000);
    let timeout_ns = 3_500_000;
    let value = Latch {
        at_ns: 1_000_000,
        codes: [400, -300, 200],
    };
    let base = moving_plant(4);
    let mut ahead = base.clone();
    let mut w = DriveWatchdog::new(timeout_ns).unwrap();
    let mut run = IntegrateAhead::begin(&ahead, iv);
    let done = run.latch_watched(&mut ahead, Some(&mut w), value);
    assert_eq!((done.tripped_ns, done.latched_ns), (None, Some(1_000_000)));
    assert!(w.enabled(), "the value fed the watchdog");
    assert_eq!(
        run.finish_watched(&mut ahead, Some(&mut w)),
        Some(4_500_000),
        "one timeout after the value"
    );
    assert_eq!((w.trips(), w.enabled()), (1, false));
    let mut straight = base.clone();
    let zero = Latch {
        at_ns: 4_500_000,
        codes: [0; 3],
    };
    assert_eq!(straight.advance_with_latches(iv, &[value, zero]), 2);
    assert_eq!(bits(&ahead), bits(&straight));
    assert_eq!(ahead.command_volts(), [0.0; 3]);
    // No watchdog: the value is held to the end.
    let mut held = base.clone();
    let mut run = IntegrateAhead::begin(&held, iv);
    run.latch_watched(&mut held, None, value);
    assert_eq!(run.finish_watched(&mut held, None), None);
    let mut straight = base.clone();
    straight.advance_with_latches(iv, &[value]);
    assert_eq!(bits(&held), bits(&straight));
}

/// Lockstep's composition: a value latched at the interval's start feeds the watchdog, whose zero comes
/// one timeout later when that falls inside the interval, and never while values come every period
/// within the timeout; an interval with no value after a trip has nothing more to latch.
#[test]
fn lockstep_latches_behind_the_drive_watchdog_feed_it_and_trip_it_inside_the_interval() {
    use super::schedule::watched_latches;
    use crate::drive_watchdog::DriveWatchdog;
    let ts_ns = 1_000_000;
    let value = |k: u64| Latch {
        at_ns: k * ts_ns,
        codes: [100, 200, 300],
    };
    // a timeout of 1.5 periods: values every period never trip it
    let mut w = DriveWatchdog::new(1_500_000).unwrap();
    for k in 0..5 {
        let (l, n) = watched_latches(
            Interval::one(k * ts_ns, ts_ns),
            Some(value(k)),
            Some(&mut w),
        );
        assert_eq!((n, l[0]), (1, value(k)), "period {k}");
    }
    // no value in period 5: the zero at 4 ms + 1.5 ms, inside it
    let (l, n) = watched_latches(Interval::one(5 * ts_ns, ts_ns), None, Some(&mut w));
    assert_eq!((n, l[0].at_ns, l[0].codes), (1, 5_500_000, [0; 3]));
    assert_eq!(w.trips(), 1);
    let (_, n) = watched_latches(Interval::one(6 * ts_ns, ts_ns), None, Some(&mut w));
    assert_eq!(n, 0, "tripped already");
    // a timeout shorter than the period: the value, then its zero in the same interval
    let mut w = DriveWatchdog::new(400_000).unwrap();
    let (l, n) = watched_latches(Interval::one(0, ts_ns), Some(value(0)), Some(&mut w));
    assert_eq!((n, l[1].at_ns, l[1].codes), (2, 400_000, [0; 3]));
    // no watchdog: the value alone
    let (_, n) = watched_latches(Interval::one(0, ts_ns), Some(value(0)), None);
    assert_eq!(n, 1);
}
