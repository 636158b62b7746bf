//! The paper's three experiments give the committed fixtures bit for bit: a job without the fields beyond the
//! paper (tool orientation, joint speed and torque limits) must take the same path through the code and give
//! the same numbers, both with the paper's method and with the job defaults.
//!
//! Each fixture holds, per experiment, the reference, every k's optimum (placement, f1, f2, f3, f4, s_E,
//! cycles, evaluations and the cycle history), and digests of the best trajectory and of the detailed
//! evaluation at the initial placement, all compared bit for bit:
//! - `tests/fixtures/paper_results.json`: the paper's method (`optimizer`: 12 start directions, no
//!   restarts, independent k values);
//! - `tests/fixtures/default_results.json`: the job defaults (2 directions, 4 restarts, shared k values).
//!
//! `UPDATE_PAPER_FIXTURE=1 cargo test --test paper_unchanged` writes both fixtures instead of comparing.
//! Regenerate them only for a change that is meant to move the paper's numbers, and add an entry to
//! CHANGELOG.md saying how each experiment's figures moved.

use serde_json::{Value, json};
use taskplace::domain::report::evaluate_report;
use taskplace::domain::solve::{NoObserver, solve};
use taskplace::domain::spec::{JobSpec, OptimizerSpec};
use taskplace::experiments::EXPERIMENTS;

/// The fixture, and whether the experiments run with the paper's method (`OptimizerSpec::paper_method`)
/// rather than the job defaults.
const RUNS: [(&str, bool); 2] = [
    ("tests/fixtures/paper_results.json", true),
    ("tests/fixtures/default_results.json", false),
];

/// FNV-1a over the bits of a sequence of numbers: a digest that changes with any bit of any of them.
fn digest(values: impl IntoIterator<Item = f64>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

fn experiment(index: usize, paper: bool) -> Value {
    let mut job: Value = serde_json::from_str(EXPERIMENTS[index]).unwrap();
    if paper {
        job["optimizer"] = serde_json::to_value(OptimizerSpec::paper_method()).unwrap();
    }
    let spec = JobSpec::from_json(&job.to_string()).unwrap();
    let r = solve(&spec, &NoObserver).unwrap();
    let per_k: Vec<Value> = r
        .per_k
        .iter()
        .map(|k| {
            let mut o = json!({
                "k": k.k,
                "placement": <[f64; 4]>::from(k.placement),
                "f1": k.f1, "f2": k.f2, "f3": k.f3, "f4": k.f4, "s_e": k.s_e,
                "cycles": k.cycles, "evaluations": k.evaluations,
                "history": k.history.iter().map(|c| json!([c.cycle, c.f3, c.f4])).collect::<Vec<_>>(),
            });
            if let Some(from) = k.shared_from {
                o["shared_from"] = json!(from);
            }
            o
        })
        .collect();
    let trajectory = digest(r.best.trajectory.iter().flat_map(|p| {
        std::iter::once(p.t)
            .chain(p.q.iter().copied())
            .chain(p.qd.iter().copied())
            .chain(p.tau.iter().copied())
            .chain(std::iter::once(p.manipulability))
    }));
    let report = evaluate_report(&spec, None).unwrap();
    let samples = digest(report.samples.iter().flat_map(|s| {
        [s.t, s.manipulability, s.ik_error]
            .into_iter()
            .chain(s.target)
            .chain(s.q.iter().copied())
            .chain(s.qd.iter().copied())
            .chain(s.qdd.iter().copied())
            .chain(s.tau.iter().copied())
    }));
    json!({
        "reference": {
            "placement": <[f64; 4]>::from(r.reference.placement),
            "f1": r.reference.f1, "f2": r.reference.f2, "searched": r.reference.searched,
        },
        "per_k": per_k,
        "best_k_index": r.best.optimum.k_index,
        "trajectory_digest": trajectory,
        "evaluate": {"f1": report.f1, "f2": report.f2, "s_e": report.s_e, "samples_digest": samples},
    })
}

/// Every number of `a` and `b` equal to the bit, reporting the first path that differs.
fn same_bits(a: &Value, b: &Value, path: &str) -> Result<(), String> {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if x.to_bits() == y.to_bits() {
                Ok(())
            } else {
                Err(format!("{path}: {x:e} became {y:e}"))
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .try_for_each(|(i, (x, y))| same_bits(x, y, &format!("{path}[{i}]"))),
        (Value::Object(x), Value::Object(y)) if x.len() == y.len() => x.iter().try_for_each(|(k, v)| match y.get(k) {
            Some(w) => same_bits(v, w, &format!("{path}.{k}")),
            None => Err(format!("{path}.{k}: missing")),
        }),
        _ if a == b => Ok(()),
        _ => Err(format!("{path}: {a} became {b}")),
    }
}

#[test]
fn the_three_experiments_give_the_same_bits() {
    for (fixture, paper) in RUNS {
        let now = Value::Array((0..3).map(|i| experiment(i, paper)).collect());
        if std::env::var_os("UPDATE_PAPER_FIXTURE").is_some() {
            std::fs::create_dir_all("tests/fixtures").unwrap();
            std::fs::write(fixture, serde_json::to_string_pretty(&now).unwrap() + "\n").unwrap();
            continue;
        }
        let before: Value = serde_json::from_str(&std::fs::read_to_string(fixture).unwrap()).unwrap();
        // The comparison itself must be able to fail: one bit off in one f3 is caught.
        let mut tampered = before.clone();
        let f3 = tampered[2]["per_k"][5]["f3"].as_f64().unwrap();
        tampered[2]["per_k"][5]["f3"] = json!(f64::from_bits(f3.to_bits() + 1));
        assert!(same_bits(&before, &tampered, "").is_err());
        for (i, (b, n)) in before
            .as_array()
            .unwrap()
            .iter()
            .zip(now.as_array().unwrap())
            .enumerate()
        {
            if let Err(e) = same_bits(b, n, &format!("{fixture}, experiment {}", i + 1)) {
                panic!("the paper's results moved: {e}");
            }
        }
    }
}
