//! Arbitrary job documents never panic the validator or the engine: they are refused with a field, or
//! evaluated to finite (or flagged infeasible) numbers.

use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use serde_json::{Value, json};

use taskplace::domain::objective::Workspace;
use taskplace::domain::report::evaluate_report;
use taskplace::domain::spec::JobSpec;
use taskplace::domain::task::Placement;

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
        3 => (prop::collection::vec(joint(), 0..8), prop::collection::vec(number(), 0..8), any::<bool>(), any::<bool>())
            .prop_map(|(joints, home, modified, strict)| json!({
                "name": "fuzz", "convention": if modified { "modified" } else { "standard" },
                "home": home, "joints": joints, "enforce_triangle_inequality": strict,
            })),
        // Mostly plausible robots, so that the engine itself runs on odd but valid models.
        3 => (prop::collection::vec(joint(), 1..8), any::<bool>()).prop_map(|(mut joints, modified)| {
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
        any::<bool>(),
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

fn job() -> impl Strategy<Value = Value> {
    (
        robot(),
        task(),
        number(),
        proptest::option::of(prop::collection::vec(number(), 0..8)),
        any::<bool>(),
    )
        .prop_map(|(robot, task, eps, q0, actuated)| {
            let mut j = json!({"robot": robot, "task": task, "epsilon": eps.abs().min(0.5),
                "dynamics": if actuated { "actuated" } else { "rigid" }});
            if let Some(q0) = q0 {
                j["q0"] = json!(q0);
            }
            j
        })
}

static EVALUATED: AtomicUsize = AtomicUsize::new(0);

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_jobs_never_panic(doc in job(), x in prop::array::uniform4(-1.0f64..1.0)) {
        let Ok(spec) = serde_json::from_value::<JobSpec>(doc) else { return Ok(()) };
        match spec.problem() {
            Err(e) => prop_assert!(!e.message.is_empty()),
            Ok(problem) => {
                EVALUATED.fetch_add(1, Ordering::Relaxed);
                let mut ws = Workspace::new(&problem);
                let e = problem.evaluate(&Placement::from(x), &mut ws);
                prop_assert!(!e.s_e.is_nan());
                prop_assert_eq!(e.feasible, e.s_e == 0.0);
                let _ = evaluate_report(&spec, Some(Placement::from(x)));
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
    assert!(
        EVALUATED.load(Ordering::Relaxed) >= 20,
        "only {} jobs reached the engine",
        EVALUATED.load(Ordering::Relaxed)
    );
}
