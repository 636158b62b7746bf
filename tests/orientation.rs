//! Tool orientation (docs/method.md §9.15, beyond the paper), black-box on the library: every claim about a
//! reached pose is checked by a forward kinematics written here from the robot document (a chain of
//! nalgebra isometries from the URDF origins and axes, or the DH rows), not by `kinematics::forward` or the
//! IK's own residual.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use serde_json::{Value, json};
use taskplace::domain::kinematics::ManipulabilityKind;
use taskplace::domain::objective::{PlacementProblem, SampleDetail, Workspace};
use taskplace::domain::report::evaluate_report;
use taskplace::domain::robot::{Convention, JointType, Kinematics, Robot};
use taskplace::domain::solve::{NoObserver, solve};
use taskplace::domain::spec::{JobSpec, RobotRef};
use taskplace::domain::task::Placement;
use taskplace::domain::violations::{Violation, ViolationKind};

const GLUE: &str = include_str!("../examples/ur5e-glue-bead.json");

/// The last link's frame at `q`, from the robot document alone.
fn last_frame(robot: &Robot, q: &[f64]) -> Isometry3<f64> {
    let mut t = match robot.base {
        None => Isometry3::identity(),
        Some(m) => {
            let r = Matrix3::from_fn(|i, j| m[i][j]);
            Isometry3::from_parts(
                Translation3::new(m[0][3], m[1][3], m[2][3]),
                UnitQuaternion::from_matrix(&r),
            )
        }
    };
    let rot = |axis: Vector3<f64>, a: f64| {
        Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_scaled_axis(axis * a))
    };
    let shift = |v: Vector3<f64>| Isometry3::from_parts(Translation3::from(v), UnitQuaternion::identity());
    for (j, qi) in robot.joints.iter().zip(q) {
        let prismatic = j.joint_type == JointType::Prismatic;
        match robot.kinematics {
            Kinematics::Urdf => {
                let o = j.origin.unwrap_or_default();
                let c = Isometry3::from_parts(
                    Translation3::from(Vector3::from(o.xyz)),
                    UnitQuaternion::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]),
                );
                let axis = Vector3::from(j.axis.unwrap_or([1.0, 0.0, 0.0])).normalize();
                let motion = if prismatic { shift(axis * *qi) } else { rot(axis, *qi) };
                t = t * c * motion;
            }
            Kinematics::Dh => {
                let (a, alpha, d, theta) = (
                    j.a.unwrap_or(0.0),
                    j.alpha.unwrap_or(0.0),
                    j.d.unwrap_or(0.0),
                    j.theta.unwrap_or(0.0),
                );
                let (theta, d) = if prismatic { (theta, d + qi) } else { (theta + qi, d) };
                let (x, z) = (Vector3::x(), Vector3::z());
                t = match robot.convention.unwrap() {
                    Convention::Standard => t * rot(z, theta) * shift(z * d) * shift(x * a) * rot(x, alpha),
                    Convention::Modified => t * rot(x, alpha) * shift(x * a) * rot(z, theta) * shift(z * d),
                };
            }
        }
    }
    t
}

/// Tool point, tool axis and tool frame (the last frame turned by the smallest rotation taking z onto
/// the tool axis) at `q`.
fn tool(robot: &Robot, q: &[f64]) -> (Vector3<f64>, Vector3<f64>, UnitQuaternion<f64>) {
    let t = last_frame(robot, q);
    let axis = Vector3::from(robot.tool_axis.unwrap_or([0.0, 0.0, 1.0])).normalize();
    let r_t = UnitQuaternion::rotation_between(&Vector3::z(), &axis).unwrap();
    let p = t * nalgebra::Point3::from(Vector3::from(robot.tool.unwrap_or([0.0; 3])));
    (p.coords, t.rotation * axis, t.rotation * r_t)
}

fn job(v: &Value) -> JobSpec {
    JobSpec::from_json(&v.to_string()).unwrap()
}

fn robot_of(spec: &JobSpec) -> Robot {
    match &spec.robot {
        RobotRef::Name(n) => Robot::builtin(n).unwrap(),
        RobotRef::Inline(r) => (**r).clone(),
    }
}

fn max_joint_step(samples: &[SampleDetail]) -> f64 {
    samples
        .windows(2)
        .flat_map(|w| w[0].q.iter().zip(&w[1].q).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max)
}

/// Every sample of a placement checked by the FK above: the tool point within ε of the placed target,
/// the tool axis within the tolerance of Rz(β)·`axis`, and the reported tool axis and angular miss
/// those of the FK. Returns the largest angular miss (rad).
fn check_axis_samples(
    robot: &Robot,
    p: &PlacementProblem,
    x: &Placement,
    samples: &[SampleDetail],
    axis: Vector3<f64>,
    tol_deg: f64,
) -> f64 {
    let required = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), x.beta) * axis.normalize();
    let mut worst: f64 = 0.0;
    for (i, s) in samples.iter().enumerate() {
        let (point, reached, _) = tool(robot, &s.q);
        let target = x.apply(&p.task.points[i]);
        assert!(
            (point - target).norm() < p.epsilon,
            "sample {i}: tool point {point} vs {target}"
        );
        let angle = reached.angle(&required);
        assert!(angle < tol_deg.to_radians(), "sample {i}: tool axis {angle} rad off");
        assert!(
            (Vector3::from(s.tool_axis) - reached).norm() < 1e-12,
            "sample {i}: reported tool axis"
        );
        assert!(
            (s.orientation_error.unwrap() - angle).abs() < 1e-9,
            "sample {i}: reported angular miss"
        );
        let wanted = Vector3::from(s.required_axis.unwrap());
        assert!(
            (wanted - required).norm() < 1e-12,
            "sample {i}: reported required axis {wanted} vs {required}"
        );
        worst = worst.max(angle);
    }
    worst
}

#[test]
fn the_glue_bead_job_solves_with_the_nozzle_down_at_every_sample() {
    let spec = JobSpec::from_json(GLUE).unwrap();
    let robot = robot_of(&spec);
    let p = spec.problem().unwrap();
    assert_eq!(
        p.manipulability,
        ManipulabilityKind::Task,
        "default f1 with an orientation requirement"
    );
    let result = solve(&spec, &NoObserver).unwrap();
    assert_eq!(result.manipulability, ManipulabilityKind::Task);
    let mut ws = Workspace::new(&p);
    for k in &result.per_k {
        assert_eq!(k.s_e, 0.0);
        assert_eq!(k.s_o, 0.0);
        let (e, samples) = p.evaluate_detailed(&k.placement, &mut ws);
        assert!(e.feasible && e.s_o == 0.0 && e.violation() == 0.0);
        let worst = check_axis_samples(&robot, &p, &k.placement, &samples, -Vector3::z(), 2.0);
        // The IK converges to the axis, far inside the tolerance (1e-9 rad where reachable).
        assert!(worst < 1e-8, "k = {}: worst angular miss {worst}", k.k);
        // A smooth joint path: no wrist flips between neighbouring samples (0.4 m in 30 steps).
        let step = max_joint_step(&samples);
        assert!(
            step < 0.1,
            "k = {}: a joint moves {step} rad between neighbouring samples",
            k.k
        );
        // f1 is the axis task's manipulability: the smallest over the path of sqrt(det(Jt·Jtᵀ)), Jt the
        // 5 rows (position, and the tool axis's two tilts) from finite differences of the FK here.
        let i = samples
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.manipulability.total_cmp(&b.1.manipulability))
            .unwrap()
            .0;
        let w = axis_task_manipulability_fd(&robot, &samples[i].q);
        assert!(
            (w - e.f1).abs() < 1e-6 * w,
            "k = {}: f1 {} vs finite differences {w}",
            k.k,
            e.f1
        );
    }
}

/// sqrt(det(Jt·Jtᵀ)) of the axis task by central differences of the FK above: the tool point's
/// derivative, and the tool axis's derivative z' = ω × z turned into the two angular rates about u, v ⊥ z
/// (u·ω = −v·z', v·ω = u·z').
fn axis_task_manipulability_fd(robot: &Robot, q: &[f64]) -> f64 {
    let (_, z, _) = tool(robot, q);
    let helper = if z.x.abs() < 0.5 { Vector3::x() } else { Vector3::y() };
    let u = z.cross(&helper).normalize();
    let v = z.cross(&u);
    let h = 1e-6;
    let n = q.len();
    let mut jt = nalgebra::DMatrix::<f64>::zeros(5, n);
    for i in 0..n {
        let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
        qp[i] += h;
        qm[i] -= h;
        let ((pp, zp, _), (pm, zm, _)) = (tool(robot, &qp), tool(robot, &qm));
        let dp = (pp - pm) / (2.0 * h);
        let dz = (zp - zm) / (2.0 * h);
        for r in 0..3 {
            jt[(r, i)] = dp[r];
        }
        jt[(3, i)] = -v.dot(&dz);
        jt[(4, i)] = u.dot(&dz);
    }
    (&jt * jt.transpose()).determinant().max(0.0).sqrt()
}

#[test]
fn without_the_requirement_the_position_only_optimum_tilts_the_nozzle() {
    // The requirement binds: the paper's position-only IK leaves the tool axis wherever the warm start
    // takes it. Same job without `orientation`: translational f1, no angular miss reported, and the tool
    // axis at the k = 0.5 optimum more than 2° off vertical somewhere along the bead.
    let mut v: Value = serde_json::from_str(GLUE).unwrap();
    v["task"].as_object_mut().unwrap().remove("orientation");
    v["k"] = json!([0.5]);
    let spec = job(&v);
    let robot = robot_of(&spec);
    let p = spec.problem().unwrap();
    assert_eq!(p.manipulability, ManipulabilityKind::Translational);
    let result = solve(&spec, &NoObserver).unwrap();
    let x = result.best.optimum.placement;
    let (e, samples) = p.evaluate_detailed(&x, &mut Workspace::new(&p));
    assert!(e.feasible && e.s_o == 0.0);
    let worst = samples
        .iter()
        .map(|s| {
            assert!(s.orientation_error.is_none() && s.required_axis.is_none());
            let (_, reached, _) = tool(&robot, &s.q);
            assert!((Vector3::from(s.tool_axis) - reached).norm() < 1e-12);
            reached.angle(&-Vector3::z())
        })
        .fold(0.0, f64::max);
    assert!(
        worst > 2f64.to_radians(),
        "position-only optimum's nozzle within {worst} rad of vertical"
    );
}

#[test]
fn a_puma_cannot_point_its_tool_up_under_itself() {
    // A Puma with a 0.4 m tool: the point 0.4 m below the shoulder is in reach with the tool pointing
    // sideways or down, but pointing up would need the wrist 0.8 m below the shoulder, 0.9 m away:
    // beyond the arm's 0.86 m.
    let mut puma = Robot::builtin("puma560").unwrap();
    puma.tool = Some([0.0, 0.0, 0.4]);
    let path = json!([[0.0, 0.4, -0.15, -0.4], [0.5, 0.4, -0.1, -0.4], [1.0, 0.4, -0.05, -0.4]]);
    let mut v = json!({"robot": serde_json::to_value(&puma).unwrap(), "task": {"path": path}, "epsilon": 0.001});
    let free = job(&v).problem().unwrap();
    let e = free.evaluate(&Placement::default(), &mut Workspace::new(&free));
    assert!(e.feasible, "the points themselves are in reach: {e:?}");
    v["task"]["orientation"] = json!({"axis": [0.0, 0.0, 1.0], "tolerance_deg": 5.0});
    let up = job(&v).problem().unwrap();
    let mut ws = Workspace::new(&up);
    let e = up.evaluate(&Placement::default(), &mut ws);
    assert!(!e.feasible && e.s_o > 0.0 && e.s_o.is_finite(), "{e:?}");
    assert_eq!(e.violation(), e.s_e + e.s_o);
    let (_, samples) = up.evaluate_detailed(&Placement::default(), &mut ws);
    // s_O is the sum of the misses of at least the tolerance, each the FK's angle to vertical.
    let mut sum = 0.0;
    for s in &samples {
        let (_, reached, _) = tool(&puma, &s.q);
        let angle = reached.angle(&Vector3::z());
        assert!((angle - s.orientation_error.unwrap()).abs() < 1e-9);
        // The reported required axis is the one the miss is measured from, here where it is large.
        assert_eq!(s.required_axis, Some([0.0, 0.0, 1.0]));
        let between = Vector3::from(s.tool_axis).angle(&Vector3::from(s.required_axis.unwrap()));
        assert!((between - s.orientation_error.unwrap()).abs() < 1e-9);
        if angle >= 5f64.to_radians() {
            sum += angle;
        }
    }
    assert!(sum > 0.0 && (sum - e.s_o).abs() < 1e-9 * sum, "{sum} vs s_O {}", e.s_o);
    let m = up.evaluate_until_miss(&Placement::default(), &mut ws).unwrap_err();
    assert!(m.orientation > 0.0 && m.orientation <= e.s_o && m.violation() <= e.violation());
    // `evaluate` says why, sample by sample: the orientation violations add up to s_O, in rad, each
    // against the tolerance, and the summary counts them.
    let report = evaluate_report(&job(&v), None).unwrap();
    let kinds: Vec<&Violation> = report
        .samples
        .iter()
        .flat_map(|s| &s.violations)
        .filter(|x| x.kind == ViolationKind::Orientation)
        .collect();
    let listed: f64 = kinds.iter().map(|x| x.value).sum();
    assert!((listed - e.s_o).abs() < 1e-9 * e.s_o, "{listed} vs s_O {}", e.s_o);
    assert!(kinds.iter().all(|x| x.limit == 5f64.to_radians() && x.value >= x.limit));
    assert_eq!(report.summary.by_kind.orientation, kinds.len());
    assert_eq!(report.s_o, e.s_o);
}

#[test]
fn a_five_dof_task_leaves_rotation_about_the_tool_axis_free() {
    // Two starts differing only in joint 6 (which turns the flange about the tool axis): both follow the
    // whole bead with the nozzle down, and their tool frames differ by that turn about the tool axis at
    // every sample. Neither solution pins the rotation about the axis.
    let spec = JobSpec::from_json(GLUE).unwrap();
    let robot = robot_of(&spec);
    let x = Placement::from([0.3, 0.0, 0.0, -0.2]);
    let mut paths = Vec::new();
    for turn in [0.0, 1.0] {
        let mut s = spec.clone();
        let mut q0 = robot.home.clone();
        q0[5] += turn;
        s.q0 = Some(q0);
        let p = s.problem().unwrap();
        let (e, samples) = p.evaluate_detailed(&x, &mut Workspace::new(&p));
        assert!(e.feasible, "turn {turn}: {e:?}");
        check_axis_samples(&robot, &p, &x, &samples, -Vector3::z(), 2.0);
        paths.push(samples);
    }
    for (a, b) in paths[0].iter().zip(&paths[1]) {
        let ((_, za, ra), (_, zb, rb)) = (tool(&robot, &a.q), tool(&robot, &b.q));
        assert!(za.angle(&zb) < 1e-8);
        // The relative rotation is a turn of 1 rad about the tool axis.
        let rel = ra.inverse() * rb;
        let (axis, angle) = rel.axis_angle().unwrap();
        assert!((angle - 1.0).abs() < 1e-8, "turned by {angle}");
        assert!(
            (ra * axis.into_inner())
                .angle(&za)
                .min((ra * -axis.into_inner()).angle(&za))
                < 1e-8
        );
    }
}

#[test]
fn a_full_rotation_task_is_reached_within_tolerance() {
    // Nozzle down (Rx(π)) and the tool frame turning about the vertical by 0°, 30°, 60°, 90° at the four
    // reference points (t = 0, 2, 4, 6 s): slerp between them turns it uniformly, γ(t) = 15°·t.
    let mut v: Value = serde_json::from_str(GLUE).unwrap();
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
    let rotations: Vec<[f64; 4]> = (0..4)
        .map(|k| {
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), (30.0 * k as f64).to_radians()) * down;
            [q.w, q.i, q.j, q.k]
        })
        .collect();
    v["task"]["orientation"] = json!({"rotations": rotations, "tolerance_deg": 1.0});
    let spec = job(&v);
    let robot = robot_of(&spec);
    let p = spec.problem().unwrap();
    assert_eq!(p.manipulability, ManipulabilityKind::Task);
    let x = Placement::from([0.4, 0.02, -0.03, -0.25]);
    let (e, samples) = p.evaluate_detailed(&x, &mut Workspace::new(&p));
    assert!(e.feasible, "{e:?}");
    for (i, s) in samples.iter().enumerate() {
        let gamma = (15.0 * s.t).to_radians();
        let required = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), x.beta + gamma) * down;
        let (point, _, frame) = tool(&robot, &s.q);
        assert!((point - x.apply(&p.task.points[i])).norm() < p.epsilon);
        let angle = frame.angle_to(&required);
        assert!(angle < 1e-8, "sample {i} (t = {}): tool frame {angle} rad off", s.t);
        assert!((s.orientation_error.unwrap() - angle).abs() < 1e-9);
        // The required tool frame's z: straight down whatever γ and β turn it by about the vertical.
        let wanted = Vector3::from(s.required_axis.unwrap());
        assert!(
            (wanted - required * Vector3::z()).norm() < 1e-12,
            "sample {i}: {wanted}"
        );
        assert!((wanted + Vector3::z()).norm() < 1e-12, "sample {i}: {wanted}");
    }
    assert!(max_joint_step(&samples) < 0.1);
    // The 6-row manipulability (f1 with `task` here) is the full Jacobian's.
    let mut full = spec.clone();
    full.manipulability = Some(ManipulabilityKind::Full);
    let pf = full.problem().unwrap();
    let ef = pf.evaluate(&x, &mut Workspace::new(&pf));
    assert_eq!(ef.f1.to_bits(), e.f1.to_bits());
}

#[test]
fn a_tool_axis_in_the_robot_model_is_the_one_that_points() {
    // A tool axis along the flange's x: the flange z then lies horizontal while the tool's x points down.
    let mut v: Value = serde_json::from_str(GLUE).unwrap();
    let mut ur = Robot::builtin("ur5e").unwrap();
    ur.tool_axis = Some([2.0, 0.0, 0.0]);
    ur.tool = Some([0.1, 0.0, 0.05]);
    v["robot"] = serde_json::to_value(&ur).unwrap();
    let spec = job(&v);
    let p = spec.problem().unwrap();
    let x = Placement::from([0.3, 0.0, 0.0, -0.2]);
    let (e, samples) = p.evaluate_detailed(&x, &mut Workspace::new(&p));
    assert!(e.feasible, "{e:?}");
    check_axis_samples(&ur, &p, &x, &samples, -Vector3::z(), 2.0);
    for s in &samples {
        let flange_z = last_frame(&ur, &s.q).rotation * Vector3::z();
        assert!(flange_z.z.abs() < 1e-6, "flange z {flange_z}");
    }
}

#[test]
fn axes_per_point_are_followed_along_the_great_circle_and_turn_with_beta() {
    // The nozzle tilted 15° toward −x at the first point, vertical at the second, 15° toward +y at the
    // third, vertical at the last; the placement turns it all by β = 0.7. The required axis of each
    // sample is computed here: nalgebra's slerp of unit vectors by the sample's time fraction between its
    // two reference points (t = 0, 2, 4, 6 s), then Rz(β).
    let mut v: Value = serde_json::from_str(GLUE).unwrap();
    let t15 = 15f64.to_radians().tan();
    let axes = [[-t15, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, t15, -1.0], [0.0, 0.0, -1.0]];
    v["task"]["orientation"] = json!({"axes": axes, "tolerance_deg": 2.0});
    let spec = job(&v);
    let robot = robot_of(&spec);
    let p = spec.problem().unwrap();
    let x = Placement::from([0.7, 0.0, 0.0, -0.2]);
    let (e, samples) = p.evaluate_detailed(&x, &mut Workspace::new(&p));
    assert!(e.feasible, "{e:?}");
    let unit = |a: [f64; 3]| nalgebra::Unit::new_normalize(Vector3::from(a));
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), x.beta);
    let mut largest_tilt: f64 = 0.0;
    for (i, s) in samples.iter().enumerate() {
        let k = ((s.t / 2.0).floor() as usize).min(2);
        let f = (s.t - 2.0 * k as f64) / 2.0;
        let required = turn * unit(axes[k]).slerp(&unit(axes[k + 1]), f).into_inner();
        let (point, reached, _) = tool(&robot, &s.q);
        assert!((point - x.apply(&p.task.points[i])).norm() < p.epsilon);
        let angle = reached.angle(&required);
        assert!(angle < 1e-8, "sample {i} (t = {}): {angle} rad off {required}", s.t);
        let wanted = Vector3::from(s.required_axis.unwrap());
        assert!(
            (wanted - required).norm() < 1e-12,
            "sample {i} (t = {}): reported required axis {wanted} vs {required}",
            s.t
        );
        largest_tilt = largest_tilt.max(reached.angle(&-Vector3::z()));
    }
    assert!((largest_tilt - 15f64.to_radians()).abs() < 1e-8, "{largest_tilt}");
    assert!(max_joint_step(&samples) < 0.1);
}

#[test]
fn bad_orientation_input_names_its_field() {
    let base: Value = serde_json::from_str(GLUE).unwrap();
    let field = |edit: &dyn Fn(&mut Value)| {
        let mut v = base.clone();
        edit(&mut v);
        match JobSpec::from_json(&v.to_string()) {
            Err(e) => e.field,
            Ok(j) => j.problem().unwrap_err().field,
        }
    };
    let o = |v: &mut Value, o: Value| v["task"]["orientation"] = o;
    assert_eq!(
        field(&|v| o(
            v,
            json!({"axes": [[0, 0, -1], [0, 0, -1], [0, 0, -1], [0, 0, 0]], "tolerance_deg": 2})
        )),
        "task.orientation.axes[3]"
    );
    assert_eq!(
        field(&|v| o(v, json!({"axes": [[0, 0, -1]], "tolerance_deg": 2}))),
        "task.orientation.axes"
    );
    assert_eq!(
        field(&|v| o(
            v,
            json!({"rotations": [[0.5, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 0]], "tolerance_deg": 2})
        )),
        "task.orientation.rotations[0]"
    );
    assert_eq!(
        field(&|v| o(v, json!({"axis": [0, 0, -1], "tolerance_deg": 180}))),
        "task.orientation.tolerance_deg"
    );
    assert_eq!(
        field(&|v| o(v, json!({"axis": [0, 0, -1]}))),
        "task.orientation.tolerance_deg"
    );
    assert_eq!(
        field(&|v| o(v, json!({"axis": [0, 0, -1], "tolerance_deg": 2, "spin": 1}))),
        "task.orientation.spin"
    );
    assert_eq!(
        field(&|v| {
            let mut ur = serde_json::to_value(Robot::builtin("ur5e").unwrap()).unwrap();
            ur["tool_axis"] = json!([0.0, 0.0, 0.0]);
            v["robot"] = ur;
        }),
        "robot.tool_axis"
    );
    // `task` f1 asks for as many joints as the task has rows: 5 here, and the SCARA has 4.
    assert_eq!(
        field(&|v| {
            v["robot"] = json!("scara");
            v["manipulability"] = json!("task");
        }),
        "manipulability"
    );
    // Without the request, a 4-joint arm falls back to the translational measure.
    let mut v = base.clone();
    v["robot"] = json!("scara");
    assert_eq!(
        job(&v).problem().unwrap().manipulability,
        ManipulabilityKind::Translational
    );
}

#[test]
fn an_orientation_job_gives_the_same_bits_on_one_thread_and_on_several() {
    let mut v: Value = serde_json::from_str(GLUE).unwrap();
    v["k"] = json!([0.0, 0.5, 1.0]);
    let spec = job(&v);
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| solve(&spec, &NoObserver).unwrap())
    };
    let (a, b) = (run(1), run(3));
    assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
    for (x, y) in a.per_k.iter().zip(&b.per_k) {
        assert_eq!(
            [x.f1, x.f2, x.s_o].map(f64::to_bits),
            [y.f1, y.f2, y.s_o].map(f64::to_bits)
        );
    }
}

#[test]
fn a_seven_joint_arm_keeps_its_null_space_step_under_an_axis_task() {
    // The Panda's pick line with the hand pointing down: the stacked 5-row task leaves the 7-joint arm two
    // free motions, which the step toward `home` settles; every sample checked by the FK above.
    let mut v: Value = serde_json::from_str(include_str!("../examples/panda-pick-line.json")).unwrap();
    v["task"]["orientation"] = json!({"axis": [0.0, 0.0, -1.0], "tolerance_deg": 2.0});
    let spec = job(&v);
    let robot = robot_of(&spec);
    let p = spec.problem().unwrap();
    assert_eq!(p.manipulability, ManipulabilityKind::Task);
    let x = Placement::default();
    let (e, samples) = p.evaluate_detailed(&x, &mut Workspace::new(&p));
    assert!(e.feasible, "{e:?}");
    let worst = check_axis_samples(&robot, &p, &x, &samples, -Vector3::z(), 2.0);
    assert!(worst < 1e-8, "{worst}");
    assert!(max_joint_step(&samples) < 0.1, "{}", max_joint_step(&samples));
}
