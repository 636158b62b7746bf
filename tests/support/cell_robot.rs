//! A robot with collision geometry for the cell's tests: the Puma 560 of the paper's experiment 3 with
//! capsules between its joint origins (frame i−1's origin to frame i's, in frame i), spheres where two
//! origins coincide (the turret, the wrist, the flange), and a column under the shoulder for its base.

use serde_json::{Value, json};

/// The Puma with collision geometry (see the module's doc).
pub fn puma_with_geometry() -> Value {
    let mut r = serde_json::to_value(taskplace::domain::robot::Robot::builtin("puma560").unwrap()).unwrap();
    let names = ["turret", "upper_arm", "elbow", "forearm", "wrist", "flange"];
    let radii = [0.1, 0.06, 0.06, 0.05, 0.04, 0.04];
    for (i, j) in r["joints"].as_array_mut().unwrap().iter_mut().enumerate() {
        let (a, alpha, d) = (
            j["a"].as_f64().unwrap(),
            j["alpha"].as_f64().unwrap(),
            j["d"].as_f64().unwrap(),
        );
        // Frame i−1's origin in frame i: A_i⁻¹·0 = (−a, −d sin α, −d cos α) (standard DH).
        let from = [-a, -d * alpha.sin(), -d * alpha.cos()];
        let length = (a * a + d * d).sqrt();
        j["link"] = json!(names[i]);
        j["collision"] = if length < 1e-9 {
            json!([{"sphere": {"center": [0.0, 0.0, 0.0], "radius": radii[i]}}])
        } else {
            json!([{"capsule": {"from": from, "to": [0.0, 0.0, 0.0], "radius": radii[i]}}])
        };
    }
    // A column under the shoulder, 0.1 m below it.
    r["base_collision"] = json!([{"cylinder": {"radius": 0.12, "length": 0.6, "center": [0.0, 0.0, -0.4]}}]);
    r
}
