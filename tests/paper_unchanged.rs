//! The paper's three experiments stay bit for bit what they were: a job without the fields of issue 14
//! (tool orientation, joint speed and torque limits) must take the same path through the code and give the
//! same numbers, both with the paper's method and with the job defaults.
//!
//! The fixtures were written by this test (`UPDATE_PAPER_FIXTURE=1 cargo test --test paper_unchanged`) and
//! are compared bit for bit: the reference, every k's optimum (placement, f1, f2, f3, f4, s_E, cycles,
//! evaluations and the cycle history), and digests of the best trajectory and of the detailed evaluation at
//! the initial placement.
//! - `tests/fixtures/paper_results.json`: the paper's method (`optimizer`: 12 start directions, no
//!   restarts, independent k values), written on main at 6384f2f before issue 14, regenerated at 4058e69
//!   for the per-k evaluation counts only (a failed line search is no longer repeated), and again when
//!   the minimisation phase got its step along kinks and the gradient probes their IK start from the
//!   base point's path (issue 12): every k's f3 moved by −4.4e-4 to +3.8e-5 (relative); and again when
//!   the first sample's IK got more starts where q0 does not reach (issue 12): experiment 2's k = 0.4 to
//!   0.9 moved by −5.9e-2 to −2.0e-2, every other k's f3 is bit for bit what it was; and again when the
//!   minimisation phase modelled f3's pieces (issue 12): k = 0 bit for bit (f3 is smooth there), every
//!   other k by −1.5e-2 to +4.6e-2, experiment 2's k = 0.4, 0.6 and 0.7 ending higher (+2.6e-2, +7.4e-3,
//!   +4.6e-2: other basins at this seed; over 16 seeds the method ends as far above the best as before)
//!   and every k of experiments 1 and 3 lower or within 2e-13; experiment 2's best k moved from 0.4 to
//!   0.5; 19 % fewer evaluations.
//! - `tests/fixtures/default_results.json`: the job defaults (2 directions, 4 restarts, shared k values;
//!   issue 12), written when they became the defaults, regenerated with the paper's fixture (f3 moved by
//!   −1.1e-5 to +1.9e-5; with the first sample's starts, experiment 2's k = 0 to 0.9 by −2.3e-1 to
//!   −1.8e-2, experiment 1's k = 0.3 by +1.0e-6, the others not at all; with f3's pieces, every k > 0 by
//!   −3.9e-4 to +1.6e-11, k = 0 within 2.4e-11, experiment 2's best k from 0.4 to 0.5, and half the
//!   evaluations).
//!
//! Regenerate them only for a change that is meant to move the paper's numbers, and say so.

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
