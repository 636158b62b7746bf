//! Arbitrary job documents never panic the validator, the server's limits or the engine: they are
//! refused with a field, or evaluated to finite (or flagged infeasible) numbers and solved. The same
//! for arbitrary protobuf job messages through the gRPC converter.

use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use serde_json::{Value, json};

use taskplace::api::grpc::{convert, pb};
use taskplace::domain::objective::{Evaluation, Workspace};
use taskplace::domain::report::{EvaluateReport, evaluate_report};
use taskplace::domain::solve::{NoObserver, solve};
use taskplace::domain::spec::JobSpec;
use taskplace::domain::task::Placement;
use taskplace::jobs::Limits;

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -2.0f64..2.0,
        1 => prop::num::f64::NORMAL,
        1 => Just(0.0),
        1 => Just(1e-300),
        1 => Just(-1e300),
    ]
}

fn joint() -> impl Strategy<Value = Value> {
    (
        prop_oneof![Just("revolute"), Just("prismatic")],
        prop::array::uniform4(number()),
        (number(), number()),
        number(),
        prop::array::uniform3(number()),
        prop::array::uniform6(number()),
        proptest::option::of((number(), number(), number(), number(), number())),
    )
        .prop_map(|(ty, [a, alpha, d, theta], (lo, hi), mass, com, inertia, act)| {
            let mut j = json!({"type": ty, "a": a, "alpha": alpha, "d": d, "theta": theta,
                "limits": [lo, hi], "mass": mass, "com": com, "inertia": inertia});
            if let Some((jm, g, b, tp, tm)) = act {
                j["actuator"] = json!({"jm": jm, "g": g, "b": b, "tc": [tp, tm]});
            }
            j
        })
}

fn robot() -> impl Strategy<Value = Value> {
    prop_oneof![
        2 => prop_oneof![Just(json!("puma560")), Just(json!("scara")), Just(json!("nope")), Just(json!(3))],
        2 => (prop::collection::vec(joint(), 0..8), prop::collection::vec(number(), 0..8), any::<bool>(), any::<bool>())
            .prop_map(|(joints, home, modified, strict)| json!({
                "name": "fuzz", "convention": if modified { "modified" } else { "standard" },
                "home": home, "joints": joints, "enforce_triangle_inequality": strict,
            })),
        // Mostly plausible robots, so that the engine itself runs on odd but valid models.
        6 => (prop::collection::vec(joint(), 1..8), any::<bool>()).prop_map(|(mut joints, modified)| {
            let mut home = Vec::new();
            for j in &mut joints {
                let (a, b) = (j["limits"][0].as_f64().unwrap(), j["limits"][1].as_f64().unwrap());
                let (lo, hi) = (a.min(b).max(-6.0), a.max(b).min(6.0).max(a.min(b).max(-6.0)));
                j["limits"] = json!([lo, hi]);
                home.push(0.5 * (lo + hi));
                j["mass"] = json!(j["mass"].as_f64().unwrap().abs().min(1e6));
                let i: Vec<f64> = (0..3).map(|k| j["inertia"][k].as_f64().unwrap().abs().min(1e3)).collect();
                j["inertia"] = json!([i[0], i[1], i[2], 0.0, 0.0, 0.0]);
                if let Some(act) = j.get_mut("actuator") {
                    act["jm"] = json!(act["jm"].as_f64().unwrap().abs());
                    act["b"] = json!(act["b"].as_f64().unwrap().abs());
                    act["tc"] = json!([act["tc"][0].as_f64().unwrap().abs(), -act["tc"][1].as_f64().unwrap().abs()]);
                }
            }
            json!({"name": "plausible", "convention": if modified { "modified" } else { "standard" },
                "home": home, "joints": joints, "enforce_triangle_inequality": false})
        }),
    ]
}

fn task() -> impl Strategy<Value = Value> {
    (
        prop::collection::vec(prop::array::uniform4(number()), 0..9),
        0usize..40,
        prop_oneof![Just("not_a_knot"), Just("natural"), Just("rest_to_rest")],
        prop::bool::weighted(0.8),
    )
        .prop_map(|(mut pts, n, spline, sorted)| {
            if sorted {
                for (i, p) in pts.iter_mut().enumerate() {
                    p[0] = i as f64 * 0.5;
                }
            }
            if n % 7 == 0 {
                json!({"path": pts})
            } else {
                json!({"points": pts, "samples": n, "spline": spline})
            }
        })
}

/// The optional k grid, initial placement and bounds of a job.
type Search = (Option<Vec<f64>>, Option<[f64; 4]>, Option<[[f64; 2]; 4]>);

fn search() -> impl Strategy<Value = Search> {
    (
        proptest::option::of(prop::collection::vec(
            prop_oneof![6 => 0.0f64..1.0, 1 => number()],
            0..4,
        )),
        proptest::option::of(prop::array::uniform4(prop_oneof![6 => -0.1f64..0.1, 1 => number()])),
        proptest::option::of(prop::array::uniform4(prop_oneof![
            8 => (-1.0f64..0.0, 0.0f64..1.0).prop_map(|(a, b)| [a, b]),
            1 => prop::array::uniform2(number()),
        ])),
    )
}

fn job() -> impl Strategy<Value = Value> {
    (
        robot(),
        task(),
        number(),
        proptest::option::of(prop::collection::vec(number(), 0..8)),
        any::<bool>(),
        search(),
        (
            proptest::option::of(0u32..4),
            proptest::option::of(0u64..80),
            any::<u64>(),
        ),
    )
        .prop_map(
            |(robot, task, eps, q0, actuated, (k, initial, bounds), (cycles, evals, seed))| {
                let mut j = json!({"robot": robot, "task": task, "epsilon": eps.abs().min(0.5),
                "dynamics": if actuated { "actuated" } else { "rigid" }});
                if let Some(q0) = q0 {
                    j["q0"] = json!(q0);
                }
                if let Some(k) = k {
                    j["k"] = json!(k);
                }
                if let Some(x) = initial {
                    j["initial"] = json!(x);
                }
                if let Some([b, x, y, z]) = bounds {
                    j["bounds"] = json!({"beta": b, "dx": x, "dy": y, "dz": z});
                }
                // The engine runs on every document that validates: keep each run short.
                j["optimizer"] = json!({"max_cycles": cycles.unwrap_or(1), "max_evaluations": evals.unwrap_or(60),
                "patience": 1, "seed": seed});
                j
            },
        )
}

/// The tool point of a DH robot document (no base, no tool offset: as the generator makes them) at joint
/// values `q`, by the textbook products of 4×4 matrices, independent of `domain::kinematics`. `None` where
/// the numbers overflow.
fn dh_tool_point(robot: &Value, q: &[f64]) -> Option<[f64; 3]> {
    use nalgebra::{Matrix4, Vector3};
    if robot.get("base").is_some() || robot.get("tool").is_some() {
        return None;
    }
    let modified = robot["convention"] == "modified";
    let rot_z = |t: f64| Matrix4::new_rotation(Vector3::new(0.0, 0.0, t));
    let rot_x = |t: f64| Matrix4::new_rotation(Vector3::new(t, 0.0, 0.0));
    let tr = |x: f64, z: f64| Matrix4::new_translation(&Vector3::new(x, 0.0, z));
    let mut t = Matrix4::<f64>::identity();
    for (j, qj) in robot["joints"].as_array()?.iter().zip(q) {
        let (a, alpha, d, theta) = (
            j["a"].as_f64()?,
            j["alpha"].as_f64()?,
            j["d"].as_f64()?,
            j["theta"].as_f64()?,
        );
        let (theta, d) = if j["type"] == "prismatic" {
            (theta, d + qj)
        } else {
            (theta + qj, d)
        };
        t *= if modified {
            tr(a, 0.0) * rot_x(alpha) * rot_z(theta) * tr(0.0, d)
        } else {
            rot_z(theta) * tr(0.0, d) * tr(a, 0.0) * rot_x(alpha)
        };
    }
    let p = [t[(0, 3)], t[(1, 3)], t[(2, 3)]];
    p.iter().all(|v| v.is_finite() && v.abs() < 1e6).then_some(p)
}

/// The report of a placement agrees with its evaluation (`e`), and every sample's miss with forward
/// kinematics written here from the DH table (inline DH robots only).
fn check_report(
    report: &EvaluateReport,
    e: &Evaluation,
    robot: &Value,
    report_epsilon: f64,
) -> Result<(), TestCaseError> {
    prop_assert_eq!(report.s_e.to_bits(), e.s_e.to_bits());
    prop_assert_eq!(report.feasible, e.feasible);
    if robot.is_object() && robot["kinematics"] != "urdf" {
        let (mut misses, mut all_checked) = (0.0, true);
        for smp in &report.samples {
            let Some(tool) = dh_tool_point(robot, &smp.q).filter(|_| smp.target.iter().all(|v| v.abs() < 1e6)) else {
                all_checked = false;
                continue;
            };
            FK_CHECKED.fetch_add(1, Ordering::Relaxed);
            let miss = (0..3).map(|d| (tool[d] - smp.target[d]).powi(2)).sum::<f64>().sqrt();
            let scale = 1.0 + tool.iter().chain(&smp.target).map(|v| v.abs()).fold(0.0, f64::max);
            prop_assert!(
                (miss - smp.ik_error).abs() <= 1e-9 * scale,
                "sample at t = {}: FK misses by {} but IK reports {}",
                smp.t,
                miss,
                smp.ik_error
            );
            if miss >= report_epsilon {
                misses += miss;
            }
        }
        prop_assert!(
            !all_checked || (misses - e.s_e).abs() <= 1e-9 * (1.0 + e.s_e.abs()),
            "s_E {} but the FK misses sum to {}",
            e.s_e,
            misses
        );
    }
    Ok(())
}

/// Samples whose miss was checked against the independent forward kinematics.
static FK_CHECKED: AtomicUsize = AtomicUsize::new(0);

static SOLVED: AtomicUsize = AtomicUsize::new(0);

static EVALUATED: AtomicUsize = AtomicUsize::new(0);

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_jobs_never_panic(doc in job(), x in prop::array::uniform4(-1.0f64..1.0)) {
        // The robot as a DH document: inline, or a built-in's data file.
        let doc_robot = match doc["robot"].as_str() {
            Some("puma560") => serde_json::from_str(include_str!("../src/domain/robot/catalogue/puma560.json")).unwrap(),
            Some("scara") => serde_json::from_str(include_str!("../src/domain/robot/catalogue/scara.json")).unwrap(),
            _ => doc["robot"].clone(),
        };
        let report_epsilon = doc["epsilon"].as_f64().unwrap_or(f64::NAN);
        let Ok(spec) = serde_json::from_value::<JobSpec>(doc) else { return Ok(()) };
        match spec.problem() {
            Err(e) => prop_assert!(!e.message.is_empty()),
            Ok(problem) => {
                EVALUATED.fetch_add(1, Ordering::Relaxed);
                let mut ws = Workspace::new(&problem);
                let e = problem.evaluate(&Placement::from(x), &mut ws);
                prop_assert!(!e.s_e.is_nan());
                // The report computes the same placement through the detailed path.
                match evaluate_report(&spec, Some(Placement::from(x))) {
                    Ok(report) => check_report(&report, &e, &doc_robot, report_epsilon)?,
                    // Only the search box (checked by the report, not by the problem) may still refuse it.
                    Err(err) => prop_assert!(err.field.starts_with("bounds") || err.field.starts_with("initial"),
                        "a problem that builds must evaluate: {:?}", err),
                }
            }
        }
        // The whole job: validation, the server's limits, and the optimiser itself.
        if let Ok(valid) = spec.validate() {
            let mut admitted = spec.clone();
            if Limits::default().admit(&mut admitted, &valid).is_ok() {
                SOLVED.fetch_add(1, Ordering::Relaxed);
                if let Ok(r) = solve(&admitted, &NoObserver) {
                    prop_assert!(r.per_k.iter().all(|k| !k.f4.is_nan()));
                }
            }
        }
    }

    /// The gRPC converter on arbitrary messages: typed fields, but any numbers and enum values.
    #[test]
    fn arbitrary_grpc_jobs_never_panic(
        doc in job(),
        convention in -1i32..4,
        joint_type in -1i32..4,
        spline in -1i32..5,
        dynamics in -1i32..4,
        base in prop::collection::vec(number(), 0..18),
    ) {
        let Ok(spec) = serde_json::from_value::<JobSpec>(doc) else { return Ok(()) };
        let mut m = convert::pb_job_spec(&spec);
        m.dynamics = dynamics;
        if let Some(t) = m.task.as_mut() {
            t.spline = spline;
        }
        if let Some(pb::job_spec::Robot::RobotModel(r)) = m.robot.as_mut() {
            r.convention = convention;
            r.base = base;
            if let Some(j) = r.joints.first_mut() {
                j.r#type = joint_type;
            }
        }
        match convert::job_spec(Some(&m)) {
            Err(e) => prop_assert!(!e.message.is_empty()),
            Ok(back) => {
                let _ = back.validate();
            }
        }
    }

    #[test]
    fn arbitrary_text_never_panics_the_parser(text in ".{0,200}") {
        let _ = JobSpec::from_json(&text);
    }
}

#[test]
fn the_generator_reaches_the_engine() {
    // Guard against a generator whose documents are all refused, which would make the property vacuous.
    arbitrary_jobs_never_panic();
    eprintln!(
        "{} evaluated, {} solved",
        EVALUATED.load(Ordering::Relaxed),
        SOLVED.load(Ordering::Relaxed)
    );
    assert!(
        EVALUATED.load(Ordering::Relaxed) >= 20,
        "only {} jobs reached the engine",
        EVALUATED.load(Ordering::Relaxed)
    );
    let fk = FK_CHECKED.load(Ordering::Relaxed);
    eprintln!("{fk} samples checked against independent forward kinematics");
    // Most generated tasks lie far out of any reach (6 to 76 samples checked in 6 runs): at least one.
    assert!(fk >= 1, "no sample checked against forward kinematics");
    assert!(
        SOLVED.load(Ordering::Relaxed) >= 10,
        "only {} jobs reached the optimiser",
        SOLVED.load(Ordering::Relaxed)
    );
}
