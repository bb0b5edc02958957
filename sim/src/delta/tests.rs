//! Unit tests of the DELTA model (the plant-level tests are in the root `tests/delta_plant.rs`).
#![allow(clippy::needless_range_loop)]

use nalgebra::Vector3;

use super::*;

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
        ParamError::OutOfRange(crate::range::OutOfRange {
            key: "drive.gear_ratio",
            value: 0.5,
            min: 1.0,
            max: 1e3
        })
    );
    assert!(
        e.to_string().contains("0.5") && e.to_string().contains("[1, 1000]"),
        "{e}"
    );
    let e = DeltaParams::from_toml_str("[encoder]\nwidth_bits = 48\n").unwrap_err();
    assert!(
        matches!(
            e,
            ParamError::OutOfRange(crate::range::OutOfRange {
                key: "encoder.width_bits",
                ..
            })
        ),
        "{e}"
    );
    // a plate wider than the base, and a one-count encoder, used to be accepted
    let e = DeltaParams::from_toml_str("[geometry]\nplate_radius_m = 0.3\n").unwrap_err();
    assert!(
        e.to_string().contains(
            "geometry.plate_radius_m < geometry.base_radius_m does not hold: 0.3 against 0.2"
        ),
        "{e}"
    );
    let e = DeltaParams::from_toml_str("[encoder]\ncounts_per_rev = 1\n").unwrap_err();
    assert!(
        matches!(
            e,
            ParamError::OutOfRange(crate::range::OutOfRange {
                key: "encoder.counts_per_rev",
                min: 4.0,
                ..
            })
        ),
        "{e}"
    );
    let e = DeltaParams::from_toml_str("[mass]\nupper_arm_inertia_kg_m2 = 1e-3\n").unwrap_err();
    assert!(matches!(e, ParamError::Inconsistent { .. }), "{e}");
    let e = DeltaParams::from_toml_str("[drive]\ncoulomb_friction_nm = 0.06\n").unwrap_err();
    assert!(
        matches!(e, ParamError::OutOfRange(crate::range::OutOfRange { key: "drive.coulomb_friction_nm", max, .. }) if max == 0.05)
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
            source: KinError::Unreachable { .. },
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
