//! The simulated DELTA as a plant: conservation laws, M(s) of the sole arm, stiction, devices, determinism,
//! faults, and the `deltaloop plant` command line.

mod common;

use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant, PlantFault, DEFAULT_SUBSTEPS};
use deltaloop_sim::friction::{SlipState, Stiction};

/// The paper's middle sampling time (section V), s.
const TS: f64 = 0.0002;

fn params_with(extra: &str) -> DeltaParams {
    DeltaParams::from_toml_str(extra).unwrap()
}

fn frictionless(plant: &mut DeltaPlant) {
    plant.set_friction(0.0, Stiction::NONE);
}

/// Runs the frictionless, unpowered whole robot from `(q, dq)` for `steps` periods of 0.2 ms at the default
/// substeps; returns (largest |E - E0|, largest kinetic energy).
fn energy_drift(gravity: &str, q: [f64; 3], dq: [f64; 3], steps: usize) -> (f64, f64) {
    let p = params_with(&format!("[mass]\ngravity_m_s2 = {gravity}\n"));
    let mut plant = DeltaPlant::new(&p, Configuration::WholeRobot, DEFAULT_SUBSTEPS).unwrap();
    frictionless(&mut plant);
    plant.set_state(q, dq).unwrap();
    let e0 = plant.energy().unwrap();
    let mut worst: f64 = 0.0;
    let mut scale: f64 = 0.0;
    for _ in 0..steps {
        plant.advance(TS);
        assert_eq!(plant.fault(), None);
        worst = worst.max((plant.energy().unwrap() - e0).abs());
        scale = scale.max(
            plant
                .model()
                .kinetic_energy(&plant.joint_angles(), &plant.joint_rates())
                .unwrap(),
        );
    }
    (worst, scale)
}

#[test]
fn with_no_torque_and_no_friction_energy_is_conserved() {
    // Without gravity, 1 s of coupled motion (the arms exchange kinetic energy through B(q)): relative drift
    // (to the kinetic energy, E being near zero by the choice of origin) below 1e-6.
    let (worst, scale) = energy_drift("0.0", [-0.5, 0.2, 0.0], [1.0, -0.8, 0.5], 5000);
    assert!(scale > 0.02, "{scale}");
    assert!(worst / scale < 1e-6, "drift {worst} J of {scale} J");
    // With gravity the unpowered robot falls onto its stops within about 0.3 s: 0.2 s of that fall, which
    // turns ~1.5 J of potential into kinetic energy.
    let (worst, scale) = energy_drift("9.81", [0.3, 0.1, 0.2], [2.0, -3.0, 1.0], 1000);
    assert!(scale > 1.0, "{scale}");
    assert!(worst / scale < 1e-6, "drift {worst} J of {scale} J");
}

#[test]
fn the_work_of_constant_motor_torques_equals_the_energy_gained() {
    // Friction off, constant command: the work is tau . (q1 - q0) exactly (joint side tau = N tau_m).
    let mut plant = DeltaPlant::new(
        &DeltaParams::lirmm(),
        Configuration::WholeRobot,
        DEFAULT_SUBSTEPS,
    )
    .unwrap();
    frictionless(&mut plant);
    plant.set_command_volts([-0.3, -0.5, -0.2]);
    let tm = plant.motor_torques();
    let n = plant.params().drive.gear_ratio;
    let q0 = plant.joint_angles();
    let e0 = plant.energy().unwrap();
    for _ in 0..1000 {
        plant.advance(TS);
    }
    assert_eq!(plant.fault(), None);
    let q1 = plant.joint_angles();
    let work: f64 = (0..3).map(|i| n * tm[i] * (q1[i] - q0[i])).sum();
    let de = plant.energy().unwrap() - e0;
    assert!(work.abs() > 1e-3, "{work}");
    assert!((de - work).abs() < 1e-6 * work.abs(), "dE {de} work {work}");
}

#[test]
fn power_balance_holds_instantaneously_with_torque_and_viscous_friction() {
    // dE/dt (central difference of E along the integrated motion) = tau . q' with tau the joint-side
    // gear torque minus the reflected viscous friction.
    let mut plant = DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 8).unwrap();
    plant.set_friction(plant.drive().viscous_nm_s_per_rad, Stiction::NONE);
    plant.set_state([0.2, 0.4, -0.1], [3.0, -2.0, 4.0]).unwrap();
    plant.set_command_volts([1.0, -2.0, 0.5]);
    let n = plant.params().drive.gear_ratio;
    let f = plant.drive().viscous_nm_s_per_rad;
    let tm = plant.motor_torques();
    let h = 1e-5;
    for _ in 0..5 {
        plant.advance(0.002);
        let e_before = plant.energy().unwrap();
        let dq = plant.joint_rates();
        let power: f64 = (0..3)
            .map(|i| (n * tm[i] - n * n * f * dq[i]) * dq[i])
            .sum();
        let mut ahead = plant.clone();
        ahead.advance(h);
        // One-sided second-order difference: E(t), E(t + h), E(t + 2h).
        let e1 = ahead.energy().unwrap();
        ahead.advance(h);
        let e2 = ahead.energy().unwrap();
        let de_dt = (-3.0 * e_before + 4.0 * e1 - e2) / (2.0 * h);
        assert!(
            (de_dt - power).abs() < 1e-5 * power.abs().max(1.0),
            "dE/dt {de_dt} power {power}"
        );
    }
}

#[test]
fn holding_torques_keep_the_robot_still_and_match_gravity() {
    // Command the gravity torques (through the amplifier gain): with friction off the robot stays at rest,
    // to within what 1 s of RK4 leaves.
    for q in [[0.0, 0.0, 0.0], [0.3, -0.2, 0.5], [0.8, 0.7, 0.9]] {
        let mut plant =
            DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 2).unwrap();
        frictionless(&mut plant);
        plant.set_state(q, [0.0; 3]).unwrap();
        let g = plant.gravity_torque().unwrap();
        let n = plant.params().drive.gear_ratio;
        let ku = plant.drive().torque_per_volt_nm_per_v;
        plant.set_command_volts(g.map(|t| t / n / ku));
        let acc = plant.joint_accelerations().unwrap();
        for a in acc {
            assert!(a.abs() < 1e-9, "{acc:?}");
        }
        for _ in 0..1000 {
            plant.advance(0.001);
        }
        let q1 = plant.joint_angles();
        for i in 0..3 {
            assert!((q1[i] - q[i]).abs() < 1e-9, "{q:?} drifted to {q1:?}");
        }
        // Statics through the Jacobian transpose, written independently: the plate weight taken by the
        // joints is -J^T (0, 0, m_P g), the arms' own weight adds -G_a cos q.
        let p = plant.params();
        let m = &p.mass;
        let plate = m.plate_mass_kg
            + m.payload_kg
            + 3.0 * (1.0 - m.forearm_elbow_fraction) * m.forearm_mass_kg;
        let ga = (m.upper_arm_mass_kg * m.upper_arm_cg_m
            + m.forearm_elbow_fraction * m.forearm_mass_kg * p.geometry.upper_arm_m)
            * m.gravity_m_s2;
        let jac = plant.model().jacobian(&q).unwrap();
        for i in 0..3 {
            let statics = plate * m.gravity_m_s2 * jac.j[(2, i)] - ga * q[i].cos();
            assert!((g[i] - statics).abs() < 1e-12, "{} vs {statics}", g[i]);
        }
    }
}

/// Sole arm, gravity and dry friction off (the identification fitted a linear model: we take gravity and
/// friction as compensated at the operating point), step of `u` volts: returns (gain km, time constant Tm)
/// measured from the motor-rate response.
fn measure_sole_arm(u: f64) -> (f64, f64) {
    let p = params_with("[mass]\ngravity_m_s2 = 0.0\n");
    let mut plant = DeltaPlant::new(&p, Configuration::SoleArm, 1).unwrap();
    plant.set_friction(plant.drive().viscous_nm_s_per_rad, Stiction::NONE);
    plant.set_command_volts([u, 0.0, 0.0]);
    let dt = 0.0005;
    let mut t = 0.0;
    let mut crossing = None;
    let mut rates = Vec::new();
    // 2 s = 5 Tm. At 0.002 V the joint turns about 0.3 rad, inside its range.
    for _ in 0..4000 {
        plant.advance(dt);
        t += dt;
        let w = plant.motor_rates()[0] * u.signum();
        rates.push((t, w));
    }
    let (_, w_end) = *rates.last().unwrap();
    // Final velocity from 2 s (5 Tm) with the exponential tail removed: w(t) = km u (1 - e^{-t/Tm}).
    // Estimate Tm from the 63.2 % crossing of w_end / (1 - e^{-5}) and then km.
    let w_inf_guess = w_end / (1.0 - (-2.0f64 / 0.4).exp());
    let target = w_inf_guess * (1.0 - (-1.0f64).exp());
    for k in 1..rates.len() {
        let (t0, w0) = rates[k - 1];
        let (t1, w1) = rates[k];
        if w0 < target && w1 >= target {
            crossing = Some(t0 + (target - w0) / (w1 - w0) * (t1 - t0));
            break;
        }
    }
    let tm = crossing.unwrap();
    let km = w_end / (1.0 - (-2.0 / tm).exp()) / u.abs();
    (km, tm)
}

#[test]
fn sole_arm_step_response_matches_the_identified_model() {
    // M(s) = 837.7 / (s (1 + 0.4 s)), input D/A volts, output motor rad (section V).
    for u in [0.002, -0.003] {
        let (km, tm) = measure_sole_arm(u);
        assert!((km / 837.7 - 1.0).abs() < 0.02, "km {km}");
        assert!((tm / 0.4 - 1.0).abs() < 0.02, "Tm {tm}");
    }
}

#[test]
fn sole_arm_position_follows_the_closed_form_ramp() {
    // theta(t) = km u (t - Tm (1 - e^{-t/Tm})), read through the encoder (one count = 2 pi / 10 000 rad).
    let p = params_with("[mass]\ngravity_m_s2 = 0.0\n");
    let mut plant = DeltaPlant::new(&p, Configuration::SoleArm, 1).unwrap();
    plant.set_friction(plant.drive().viscous_nm_s_per_rad, Stiction::NONE);
    let u = 0.005;
    plant.set_command_volts([u, 0.0, 0.0]);
    for k in 1..=1000 {
        plant.advance(0.001);
        let t = 0.001 * f64::from(k);
        let theta = 837.7 * u * (t - 0.4 * (1.0 - (-t / 0.4).exp()));
        let counts = plant.encoder_counts()[0] as i64;
        let expect = (theta * 10_000.0 / std::f64::consts::TAU).floor() as i64;
        assert!(
            (counts - expect).abs() <= 1,
            "t {t}: {counts} counts, closed form {expect}"
        );
    }
}

#[test]
fn stiction_holds_below_005_nm_without_creep_and_breaks_away_above() {
    let p = params_with("[mass]\ngravity_m_s2 = 0.0\n");
    let ku = p.derived_drive().torque_per_volt_nm_per_v;
    let j = p.derived_drive().sole_arm_inertia_kg_m2;
    // Below: 0.049 N m at the motor, for 1 s at 0.2 ms: not one bit of motion.
    let mut plant = DeltaPlant::new(&p, Configuration::SoleArm, DEFAULT_SUBSTEPS).unwrap();
    plant.set_command_volts([0.049 / ku, 0.0, 0.0]);
    let q0 = plant.joint_angles();
    for _ in 0..5000 {
        plant.advance(TS);
        assert_eq!(plant.joint_angles()[0].to_bits(), q0[0].to_bits());
        assert_eq!(plant.joint_rates()[0], 0.0);
    }
    assert_eq!(plant.encoder_counts(), plant.home_counts());
    assert_eq!(plant.slip_states()[0], SlipState::Stuck);
    // Negative too.
    plant.set_command_volts([-0.0499 / ku, 0.0, 0.0]);
    plant.advance(0.1);
    assert_eq!(plant.joint_angles()[0].to_bits(), q0[0].to_bits());
    // Above: 0.051 N m breaks away; the early acceleration is (0.051 - 0.05) / J.
    plant.set_command_volts([0.051 / ku, 0.0, 0.0]);
    plant.advance(0.01);
    assert_eq!(plant.slip_states()[0], SlipState::Forward);
    // Sliding, the shaft sees 0.051 - 0.05 N m against the viscous friction F = J / Tm:
    // w(t) = (0.001 / F) (1 - e^{-t/Tm}).
    let w = plant.motor_rates()[0];
    let f = j / 0.4;
    let expect = 0.001 / f * (1.0 - (-0.01f64 / 0.4).exp());
    assert!(
        (w / expect - 1.0).abs() < 1e-3,
        "rate {w}, closed form {expect}"
    );
    // Remove the command: the shaft stops (viscous + Coulomb) and then stays exactly still.
    plant.set_command_volts([0.0; 3]);
    plant.advance(0.05);
    assert_eq!(plant.slip_states()[0], SlipState::Stuck);
    let held = plant.joint_angles()[0];
    for _ in 0..1000 {
        plant.advance(TS);
        assert_eq!(plant.joint_angles()[0].to_bits(), held.to_bits());
    }
    assert!(held > 0.0, "{held}");
}

#[test]
fn whole_robot_stiction_holds_a_gravity_compensated_pose_with_an_offset() {
    // Gravity at home needs 0.074 N m per motor, above the 0.05 breakaway: with no command it falls.
    let p = DeltaParams::lirmm();
    let mut plant = DeltaPlant::new(&p, Configuration::WholeRobot, DEFAULT_SUBSTEPS).unwrap();
    let g = plant.gravity_torque().unwrap();
    assert!((g[0] / 10.0).abs() > 0.05);
    let home = plant.home_joint_angles();
    assert_eq!(home, plant.joint_angles(), "a new plant starts at home");
    plant.advance(0.05);
    assert!(
        plant.joint_angles()[0] > home[0] + 1e-4,
        "{:?}",
        plant.joint_angles()
    );
    // Gravity compensation plus 0.04 N m on each motor: held exactly.
    plant.reset();
    assert_eq!(
        plant.joint_angles(),
        home,
        "reset goes back to the home pose"
    );
    assert_eq!(plant.encoder_counts(), plant.home_counts());
    let ku = plant.drive().torque_per_volt_nm_per_v;
    plant.set_command_volts(g.map(|t| (t / 10.0 + 0.04) / ku));
    let q0 = plant.joint_angles();
    for _ in 0..2000 {
        plant.advance(TS);
    }
    assert_eq!(plant.joint_angles(), q0);
    assert_eq!(plant.slip_states(), [SlipState::Stuck; 3]);
    // Plus 0.06 on motor 1 only: it breaks away, and moves the others' holding torque with it.
    plant.set_command_volts([
        (g[0] / 10.0 + 0.06) / ku,
        g[1] / 10.0 / ku,
        g[2] / 10.0 / ku,
    ]);
    plant.advance(0.02);
    assert_ne!(plant.slip_states()[0], SlipState::Stuck);
    assert!(plant.joint_angles()[0] > q0[0]);
}

#[test]
fn encoder_counts_are_quantized_and_the_16_bit_counter_wraps() {
    let p = params_with("[encoder]\nwidth_bits = 16\n[mass]\ngravity_m_s2 = 0.0\n");
    let mut plant = DeltaPlant::new(&p, Configuration::SoleArm, 1).unwrap();
    assert_eq!(plant.home_counts(), [0, 0, 0]);
    // Move the sole arm backwards: the counter wraps below 0 to 65535 and down.
    plant.set_command_volts([-1.0, 0.0, 0.0]);
    plant.advance(0.02);
    let theta = plant.motor_angles()[0];
    assert!(theta < -0.01);
    let total = (theta * 10_000.0 / std::f64::consts::TAU).floor() as i64;
    assert_eq!(i64::from(plant.encoder_counts()[0]), 65_536 + total);
    assert_eq!(plant.encoder().delta(0, plant.encoder_counts()[0]), total);
    // Absent joints of the sole arm read their home counts.
    assert_eq!(plant.encoder_counts()[1], 0);
    // A 32-bit counter gives 2^32 + total.
    let mut p32 = DeltaPlant::new(
        &params_with("[mass]\ngravity_m_s2 = 0.0\n"),
        Configuration::SoleArm,
        1,
    )
    .unwrap();
    p32.set_command_volts([-1.0, 0.0, 0.0]);
    p32.advance(0.02);
    assert_eq!(i64::from(p32.encoder_counts()[0]), (1i64 << 32) + total);
}

#[test]
fn dac_codes_latch_as_volts_and_saturate_with_the_current_limit() {
    let mut plant = DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 1).unwrap();
    assert_eq!(plant.params().dac.bits, 12);
    plant.latch_dac_codes([205, -2048, 2047]);
    let u = plant.command_volts();
    assert_eq!(u[0], 205.0 * 10.0 / 2048.0);
    assert_eq!(u[1], -10.0);
    assert_eq!(plant.dac_saturations(), 0);
    plant.latch_dac_codes([9000, 0, -9000]);
    assert_eq!(plant.command_volts(), [2047.0 * 10.0 / 2048.0, 0.0, -10.0]);
    assert_eq!(plant.dac_saturations(), 2);
    // 9.995 V x 0.8377 A/V = 8.37 A > 8 A: the amplifier clips at 8 A x 0.25 N m/A = 2 N m.
    assert_eq!(plant.motor_torques(), [2.0, 0.0, -2.0]);
    plant.latch_dac_codes([100, 0, 0]);
    let t = plant.motor_torques()[0];
    assert!(
        (t - 100.0 * 10.0 / 2048.0 * 837.7 * 2.5e-4).abs() < 1e-12,
        "{t}"
    );
}

#[test]
fn same_inputs_give_bit_identical_outputs() {
    let run = || {
        let mut plant =
            DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 3).unwrap();
        let mut trace = Vec::new();
        for k in 0..2000 {
            let s = (f64::from(k) * 0.01).sin();
            plant.latch_dac_codes([
                (-300.0 + 200.0 * s) as i32,
                (-250.0 - 150.0 * s) as i32,
                -280,
            ]);
            plant.advance(0.0003);
            trace.push((
                plant.joint_angles().map(f64::to_bits),
                plant.encoder_counts(),
            ));
        }
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn faults_are_reported_not_panicked() {
    let mut plant = DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 2).unwrap();
    plant.set_command_volts([f64::NAN, f64::INFINITY, 0.0]);
    assert_eq!(plant.nonfinite_commands(), 2);
    assert_eq!(plant.command_volts(), [0.0; 3]);
    plant.advance(f64::NAN);
    assert!(matches!(plant.fault(), Some(PlantFault::BadStep { .. })));
    plant.reset();
    assert_eq!(plant.fault(), None);
    // Full torque downwards on all three: the arms swing past their range (or the plate leaves the
    // workspace) and the plant stops with a fault and a finite state.
    plant.set_command_volts([10.0; 3]);
    for _ in 0..2000 {
        plant.advance(TS);
    }
    let fault = plant.fault().expect("the robot must leave its workspace");
    assert!(
        matches!(
            fault,
            PlantFault::JointOutOfRange { .. } | PlantFault::LeftWorkspace { .. }
        ),
        "{fault:?}"
    );
    assert!(plant.joint_angles().iter().all(|q| q.is_finite()));
    let frozen = plant.joint_angles();
    plant.advance(TS);
    assert_eq!(plant.joint_angles(), frozen);
    assert!(DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 0).is_err());
}

#[test]
fn coupling_is_what_the_whole_robot_adds() {
    // Same command on motor 1: the sole arm accelerates as u K / J; in the whole robot the plate and the
    // other chains add inertia and react on joints 2 and 3 (coupling, the disturbance of the paper).
    let p = params_with("[mass]\ngravity_m_s2 = 0.0\n");
    let mut sole = DeltaPlant::new(&p, Configuration::SoleArm, 1).unwrap();
    let mut whole = DeltaPlant::new(&p, Configuration::WholeRobot, 1).unwrap();
    for pl in [&mut sole, &mut whole] {
        pl.set_friction(0.0, Stiction::NONE);
        pl.set_command_volts([1.0, 0.0, 0.0]);
    }
    let a_sole = sole.joint_accelerations().unwrap();
    let a_whole = whole.joint_accelerations().unwrap();
    let ku = p.derived_drive().torque_per_volt_nm_per_v;
    assert!((a_sole[0] - 10.0 * ku / 0.01).abs() < 1e-9, "{a_sole:?}");
    assert!(a_whole[0] < 0.6 * a_sole[0], "{a_whole:?}");
    assert!(a_whole[1].abs() > 0.01 * a_whole[0], "{a_whole:?}");
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("deltaloop-plant-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn cli_runs_open_loop_and_matches_the_library() {
    let dir = temp_dir("ok");
    let input = dir.join("commands.csv");
    let mut text = String::from("t_s,u1_v,u2_v,u3_v\n");
    for k in 0..=50 {
        text.push_str(&format!(
            "{},{},{},{}\n",
            f64::from(k) * 0.001,
            -0.3,
            -0.4,
            -0.35
        ));
    }
    std::fs::write(&input, text).unwrap();
    let out = dir.join("trajectory.csv");
    common::output_ok(
        std::process::Command::new(env!("CARGO_BIN_EXE_deltaloop"))
            .args(["plant", "--input"])
            .arg(&input)
            .arg("--out")
            .arg(&out)
            .args(["--substeps", "5"]),
    );
    let body = std::fs::read_to_string(&out).unwrap();
    let mut lines = body.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,q1_rad,q2_rad,q3_rad,dq1_rad_s,dq2_rad_s,dq3_rad_s,x_m,y_m,z_m,counts1,counts2,counts3"
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect();
    assert_eq!(rows.len(), 51);
    // The same run through the library gives the same numbers (the CSV keeps every bit).
    let mut plant = DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 5).unwrap();
    plant.set_command_volts([-0.3, -0.4, -0.35]);
    for _ in 0..50 {
        plant.advance(0.001);
    }
    let last = &rows[50];
    assert_eq!(last[1].parse::<f64>().unwrap(), plant.joint_angles()[0]);
    assert_eq!(last[12].parse::<u32>().unwrap(), plant.encoder_counts()[2]);
    assert_eq!(
        last[9].parse::<f64>().unwrap(),
        plant.tip_position().unwrap()[2]
    );
    // Sole arm: x,y,z is the tip of arm 1, 0.45 m out (R + L_a) at home.
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(["plant", "--sole-arm", "--input"])
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(status.status.success());
    let body = std::fs::read_to_string(&out).unwrap();
    let first: Vec<&str> = body.lines().nth(1).unwrap().split(',').collect();
    assert!((first[7].parse::<f64>().unwrap() - 0.45).abs() < 1e-12);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_names_the_line_and_column_of_a_malformed_csv_and_writes_nothing() {
    let dir = temp_dir("bad");
    let out = dir.join("trajectory.csv");
    let run = |body: &str| {
        let input = dir.join("commands.csv");
        std::fs::write(&input, body).unwrap();
        let o = common::plant_cli(&input, &out, &[]);
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    for (csv, wants) in [
        (
            "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,0,zero,0\n",
            &["line 3", "column u2_v"][..],
        ),
        (
            "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,0,0,0\n0.001,0,0,0\n",
            &["line 4", "column t_s"],
        ),
        ("t_s,u1_v,u2_v\n0,0,0\n", &["line 1", "t_s,u1_v,u2_v,u3_v"]),
        ("t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,0,0\n", &["line 3"]),
        (
            "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,0,0,NaN\n",
            &["line 3", "column u3_v"],
        ),
        // the CSV's own text for a bad number
        (
            "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,1.5e,0,0\n",
            &["\"1.5e\" is not a number"],
        ),
    ] {
        let e = run(csv);
        assert!(wants.iter().all(|w| e.contains(w)), "{csv:?}: {e}");
    }
    // a file with no newline refused before it fills memory
    let e = run(&"0".repeat(100_000));
    assert!(e.contains("a line longer than 4096 bytes"), "{e}");
    assert!(!out.exists());
    // No temporary file left behind either.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(leftovers.len(), 1, "{leftovers:?}");
    // A bad --config value names the key and the bound.
    let cfg = dir.join("robot.toml");
    std::fs::write(&cfg, "[drive]\ngear_ratio = 0.5\n").unwrap();
    std::fs::write(dir.join("commands.csv"), "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n").unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_deltaloop"))
        .args(["plant", "--config"])
        .arg(&cfg)
        .arg("--input")
        .arg(dir.join("commands.csv"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("drive.gear_ratio = 0.5") && e.contains("[1, 1000]"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `plant --input /dev/zero` used to abort on a 2 GB allocation, and `--out /dev/null` replaced the device
/// with a regular file: a device is refused on both sides, and the device stays a device.
#[test]
fn cli_refuses_devices_as_input_and_output() {
    use std::os::unix::fs::FileTypeExt as _;
    let dir = temp_dir("dev");
    let input = dir.join("commands.csv");
    std::fs::write(&input, "t_s,u1_v,u2_v,u3_v\n0,0,0,0\n0.001,0.1,0.1,0.1\n").unwrap();
    let plant = |args: &[&std::ffi::OsStr]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_deltaloop"))
            .arg("plant")
            .args(args)
            .output()
            .unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let e = plant(&[
        "--input".as_ref(),
        "/dev/zero".as_ref(),
        "--out".as_ref(),
        dir.join("o.csv").as_os_str(),
    ]);
    assert!(
        e.contains("/dev/zero") && e.contains("not a regular file"),
        "{e}"
    );
    let e = plant(&[
        "--input".as_ref(),
        input.as_os_str(),
        "--out".as_ref(),
        "/dev/null".as_ref(),
    ]);
    assert!(
        e.contains("--out") && e.contains("a character device"),
        "{e}"
    );
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());
    assert!(!dir.join("o.csv").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
