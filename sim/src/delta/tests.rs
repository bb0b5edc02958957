//! Unit tests of the DELTA model (the integration tests are in the root `tests/delta_plant.rs`).

use super::*;

#[test]
fn sanity_print() {
    let p = DeltaParams::lirmm();
    let plant = DeltaPlant::new(&p, Configuration::WholeRobot, 2).unwrap();
    println!("home tip {:?}", plant.tip_position());
    println!("drive {:?}", plant.drive());
    let m = plant.model();
    println!("B home {}", m.inertia(&[0.0; 3]).unwrap());
    println!("grav home {:?}", plant.gravity_torque());
    println!("model {:?}", m);
}
