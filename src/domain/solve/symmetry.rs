//! The rotation symmetry (docs/optimizer.md, The rotation symmetry): which robots have it, the box with β
//! held where it allows that, and each optimum's family of equivalent placements.

use serde::{Deserialize, Serialize};

use crate::domain::kinematics::forward;
use crate::domain::objective::{PlacementProblem, Workspace};
use crate::domain::optimizer::Bounds;
use crate::domain::robot::{Chain, Motion};
use crate::domain::task::Placement;

/// The placements equivalent to an optimum by the rotation symmetry (docs/method.md §9.17): for a robot whose joint 1
/// turns about the base z axis through the origin, with gravity along it, turning the task by γ about
/// that axis, δ with it, only turns joint 1 by γ; f1 and f2 stay the same while joint 1 stays within
/// its limits. For a planner, that freedom is useful.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct RotationFamily {
    /// Every γ in `[gamma[0], gamma[1]]` (rad; 0 is the optimum itself) gives an equivalent placement
    /// (β + γ, Rz(γ)·δ): joint 1 then runs from its lower to its upper limit at most. Turned δ may
    /// leave the δ box.
    pub gamma: [f64; 2],
}

/// Whether turning the task about the base z axis (with δ) only turns joint 1: joint 1
/// revolute about the vertical axis through the base origin, gravity along that axis. Then every
/// sample's joint solution is the unturned one with q1 shifted, and the manipulability (Eq. 2) and the
/// torques (Eq. 3) do not change. Read from the model, in either of its forms (DH rows, URDF joints).
pub fn rotation_symmetric(chain: &Chain) -> bool {
    const TOL: f64 = 1e-12;
    let Some(first) = chain.links.first() else {
        return false;
    };
    if first.motion != Motion::Revolute {
        return false;
    }
    let pose = forward(chain, &chain.home);
    let (axis, origin, g) = (pose.axis[0], pose.origin[0], chain.gravity);
    axis.x.abs() < TOL && axis.y.abs() < TOL && origin.x.abs() < TOL && origin.y.abs() < TOL && g.x == 0.0 && g.y == 0.0
}

/// The k searches' box: the job's `bounds`, with β held at the reference's `beta` where the rotation
/// symmetry allows it.
///
/// Every orbit (β + γ, Rz(γ)·δ) of a full-circle β box has a member at the reference's β, so the k
/// searches may hold β there and search δ alone: the optima are then points, not curves along which a
/// search wanders, and each gradient costs three evaluations, not four. That member's δ must be in the
/// δ box too, for every orbit the box holds: so only where the box's δx and δy are both held at 0 (a
/// turned δ of any other box may leave it, and the held search would then cover less than the box). And
/// only where joint 1 has no limits (a continuous joint): within limits an orbit's member at a fixed β
/// may need joint 1 beyond them while other members do not (experiment 2's optimum for k = 1 lies at
/// β = −3.07 and is infeasible at β = 0), and the Puma's and the SCARA's joint 1 turn ±160°. Elsewhere
/// the 4-D search stays; the family is reported all the same (docs/optimizer.md, The rotation symmetry).
pub(super) fn search_bounds(chain: &Chain, symmetric: bool, bounds: Bounds<4>, beta: f64) -> Bounds<4> {
    let joint1 = &chain.links[0];
    let full_circle = bounds.upper[0] - bounds.lower[0] >= 2.0 * std::f64::consts::PI - 1e-9;
    let unlimited = joint1.lower == f64::NEG_INFINITY && joint1.upper == f64::INFINITY;
    let turns_within = (1..3).all(|i| bounds.lower[i] == 0.0 && bounds.upper[i] == 0.0);
    let fixed_beta = (symmetric && full_circle && unlimited && turns_within).then_some(beta);
    match fixed_beta {
        Some(beta) => {
            let (mut lower, mut upper) = (bounds.lower, bounds.upper);
            (lower[0], upper[0]) = (beta, beta);
            Bounds::new(lower, upper)
        }
        None => bounds,
    }
}

/// The family of an optimum at `placement` of a symmetric robot: the turns γ that keep joint 1 within
/// its limits along the optimum's path.
pub(super) fn rotation_family(problem: &PlacementProblem, placement: &Placement, ws: &mut Workspace) -> RotationFamily {
    let (_, samples) = problem.evaluate_detailed(placement, ws);
    let (lo, hi) = samples.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
        (lo.min(s.q[0]), hi.max(s.q[0]))
    });
    let joint1 = &problem.chain.links[0];
    let pi = std::f64::consts::PI;
    RotationFamily {
        gamma: [(joint1.lower - lo).clamp(-pi, 0.0), (joint1.upper - hi).clamp(0.0, pi)],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::solve::tests::job;
    use crate::domain::solve::{JobSpec, NoObserver, solve};

    #[test]
    fn the_rotation_symmetry_is_read_from_the_model() {
        use crate::domain::robot::Robot;
        for name in ["puma560", "scara", "ur5e", "ur10e"] {
            let robot = Robot::builtin(name).unwrap();
            assert!(rotation_symmetric(&robot.validate().unwrap()), "{name}");
            if let Ok(urdf) = robot.to_urdf_form() {
                assert!(rotation_symmetric(&urdf.validate().unwrap()), "{name} (URDF)");
            }
        }
        let puma = Robot::builtin("puma560").unwrap().validate().unwrap();
        // Joint 1's axis moved off the base origin, or tilted; gravity not along the axis.
        let mut off = puma.clone();
        off.base_frame.pos.x = 0.1;
        let mut tilted = puma.clone();
        tilted.base_frame.rot = nalgebra::Rotation3::from_euler_angles(0.1, 0.0, 0.0).into_inner();
        let mut leaning = puma.clone();
        leaning.gravity = nalgebra::Vector3::new(0.5, 0.0, -9.8);
        for c in [off, tilted, leaning] {
            assert!(!rotation_symmetric(&c));
        }
    }

    #[test]
    fn a_turned_placement_of_the_family_is_equivalent() {
        // The claim behind the fixed β, checked by evaluation: (β + γ, Rz(γ)·δ), IK started from q0 turned
        // by γ too, gives the same f1 and f2, with joint 1 turned by γ.
        let spec = JobSpec::from_json(include_str!("../../../examples/experiment3.json")).unwrap();
        let problem = spec.problem().unwrap();
        let x = Placement::from([0.0, 0.125, 0.209, 0.396]);
        let (e, samples) = problem.evaluate_detailed(&x, &mut Workspace::new(&problem));
        assert!(e.feasible);
        for gamma in [-1.0, -0.3, 0.2, 1.1] {
            let mut turned = problem.clone();
            turned.q0[0] += gamma;
            let rz = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), gamma);
            let y = Placement {
                beta: x.beta + gamma,
                delta: rz * x.delta,
            };
            let (f, turned_samples) = turned.evaluate_detailed(&y, &mut Workspace::new(&turned));
            assert!(f.feasible);
            assert!(
                (f.f1 - e.f1).abs() < 1e-9 * e.f1,
                "γ = {gamma}: f1 {} vs {}",
                f.f1,
                e.f1
            );
            assert!(
                (f.f2 - e.f2).abs() < 1e-6 * e.f2,
                "γ = {gamma}: f2 {} vs {}",
                f.f2,
                e.f2
            );
            for (a, b) in samples.iter().zip(&turned_samples) {
                assert!((b.q[0] - a.q[0] - gamma).abs() < 1e-8);
            }
        }
    }

    #[test]
    fn a_symmetric_robot_reports_the_family_and_holds_beta_only_where_the_box_allows() {
        // The SCARA's joint 1 turns ±160°: the 4-D search, and each optimum's family.
        let spec = job(|_| {});
        let r = solve(&spec, &NoObserver).unwrap();
        assert!(r.per_k.iter().any(|o| o.placement.beta != r.reference.placement.beta));
        let problem = spec.problem().unwrap();
        let joint1 = &problem.chain.links[0];
        for o in &r.per_k {
            let fam = o.rotations.expect("the SCARA is symmetric about its base axis");
            assert!(fam.gamma[0] <= 0.0 && fam.gamma[1] >= 0.0);
            // At either end of the family joint 1 touches a limit somewhere along the path.
            let (_, samples) = problem.evaluate_detailed(&o.placement, &mut Workspace::new(&problem));
            let lo = samples.iter().map(|s| s.q[0]).fold(f64::INFINITY, f64::min);
            let hi = samples.iter().map(|s| s.q[0]).fold(f64::NEG_INFINITY, f64::max);
            assert!((lo + fam.gamma[0] - joint1.lower).abs() < 1e-12 || fam.gamma[0] == -std::f64::consts::PI);
            assert!((hi + fam.gamma[1] - joint1.upper).abs() < 1e-12 || fam.gamma[1] == std::f64::consts::PI);
        }
        // With joint 1 continuous (no limits), each optimum's family is every turn. β is searched as any
        // coordinate wherever δ's box has room in x or y: a turned δ may leave the box.
        let pi = std::f64::consts::PI;
        let full = |v: &mut serde_json::Value| {
            let mut scara = serde_json::to_value(crate::domain::robot::Robot::builtin("scara").unwrap()).unwrap();
            scara["joints"][0]["type"] = serde_json::json!("continuous");
            scara["joints"][0].as_object_mut().unwrap().remove("limits");
            v["robot"] = scara;
        };
        let r = solve(&job(full), &NoObserver).unwrap();
        for o in &r.per_k {
            assert_eq!(o.rotations.unwrap().gamma, [-pi, pi]);
        }
        assert!(r.per_k.iter().any(|o| o.placement.beta != r.reference.placement.beta));
        // Where δ is held at 0 in x and y, every orbit's member at the reference's β is in the box: β is
        // held there and δz alone searched.
        let r = solve(
            &job(|v| {
                full(v);
                v["bounds"] = serde_json::json!({"dx": [0.0, 0.0], "dy": [0.0, 0.0]});
            }),
            &NoObserver,
        )
        .unwrap();
        for o in &r.per_k {
            assert_eq!(o.placement.beta, r.reference.placement.beta);
        }
    }

    #[test]
    fn beta_is_held_only_where_every_turned_placement_stays_in_the_box() {
        let mut scara = crate::domain::robot::Robot::builtin("scara")
            .unwrap()
            .validate()
            .unwrap();
        (scara.links[0].lower, scara.links[0].upper) = (f64::NEG_INFINITY, f64::INFINITY);
        let pi = std::f64::consts::PI;
        let held = |lower: [f64; 4], upper: [f64; 4]| {
            let b = search_bounds(&scara, true, Bounds::new(lower, upper), 0.25);
            b.lower[0] == 0.25 && b.upper[0] == 0.25
        };
        assert!(held([-pi, 0.0, 0.0, -0.2], [pi, 0.0, 0.0, 0.2]));
        // An off-centre δ box: the held search at β = 0.25 would miss every placement whose turned δ
        // leaves it (here, most of them).
        assert!(!held([-pi, 0.2, 0.1, -0.2], [pi, 0.4, 0.3, 0.2]));
        // A box about the origin: its corners turned by 45° leave it.
        assert!(!held([-pi, -0.2, -0.2, -0.2], [pi, 0.2, 0.2, 0.2]));
        // A β box short of the full circle, or joint 1 within limits.
        assert!(!held([-1.0, 0.0, 0.0, -0.2], [1.0, 0.0, 0.0, 0.2]));
        let limited = crate::domain::robot::Robot::builtin("scara")
            .unwrap()
            .validate()
            .unwrap();
        let b = search_bounds(
            &limited,
            true,
            Bounds::new([-pi, 0.0, 0.0, -0.2], [pi, 0.0, 0.0, 0.2]),
            0.25,
        );
        assert_eq!(b.lower[0], -pi);
    }
}
