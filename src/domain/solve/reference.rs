//! The reference placement f1⁰, f2⁰ that normalises Eq. 10 and Eq. 15 (docs/method.md §6): the initial
//! placement, or a feasible one searched for from it.

use super::DomainError;
use crate::domain::objective::{PlacementProblem, Workspace};
use crate::domain::optimizer::{Bounds, OptimizeError, Sample, TunnelingOptions, feasibility_search};
use crate::domain::spec::OptimizerSettings;
use crate::domain::task::Placement;

use super::progress::{IterationEvent, Observer, Phase, Progress};
use super::result::ReferenceResult;
use super::run::{optimize_error, stream};

/// f1⁰, f2⁰ at the initial placement, or at a feasible placement searched for from it (docs/method.md §6).
pub(super) fn reference(
    problem: &PlacementProblem,
    initial: Placement,
    bounds: Bounds<4>,
    settings: &OptimizerSettings,
    observer: &dyn Observer,
    first_k: f64,
) -> Result<ReferenceResult, DomainError> {
    let mut ws = Workspace::new(problem);
    let e0 = problem.evaluate(&initial, &mut ws);
    let (placement, e, searched) = if e0.feasible {
        (initial, e0, false)
    } else {
        let mut rng = stream(settings.seed, 0);
        // The reference must meet every constraint the job counts: the search minimises their sum.
        let mut obj = |x: &[f64; 4]| {
            let e = problem.evaluate(&Placement::from(*x), &mut ws);
            Sample {
                value: e.violation(),
                violation: e.violation(),
            }
        };
        let cancelled = || observer.cancelled();
        // Its own start directions (3 per coordinate), whatever the k searches use: it has no restarts.
        let opts = TunnelingOptions {
            directions: TunnelingOptions::default().directions,
            ..settings.options
        };
        let (x, _, evaluations) = feasibility_search(&mut obj, initial.into(), bounds, &opts, &mut rng, &cancelled)
            .map_err(|e| match e {
                // Nowhere feasible: say where the search got closest and what fails there.
                OptimizeError::Infeasible { point: Some(p), .. } if p.len() == 4 => DomainError::InfeasibleEverywhere(
                    Box::new(problem.infeasible_everywhere(Placement::from([p[0], p[1], p[2], p[3]]))),
                ),
                e => optimize_error(e, "reference"),
            })?;
        let placement = Placement::from(x);
        let e = problem.evaluate(&placement, &mut ws);
        // One event for the whole search, before any k runs: f3 carries the violation reached (0), and f4 the
        // reference's own value 2 (Eq. 15), since there is no optimum yet.
        observer.on_progress(&Progress::Iteration(IterationEvent {
            k_index: 0,
            k: first_k,
            cycle: 0,
            phase: Phase::Feasibility,
            step: 0,
            cycle_end: true,
            f3: e.violation(),
            f4: 2.0,
            best_f4: 2.0,
            placement,
            evaluations,
        }));
        (placement, e, true)
    };
    for (name, v) in [("f1", e.f1), ("f2", e.f2)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(DomainError::DegenerateReference(format!(
                "{name}⁰ = {v} at the reference placement {:?}: Eq. 10 cannot be normalised by it",
                <[f64; 4]>::from(placement)
            )));
        }
    }
    Ok(ReferenceResult {
        placement,
        f1: e.f1,
        f2: e.f2,
        searched,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::solve::tests::{Recorder, job};
    use crate::domain::solve::{NoObserver, solve};

    #[test]
    fn infeasible_initial_placement_is_searched_for() {
        // Shifted 0.45 m out, the task leaves the SCARA's 0.7 m reach.
        let spec = job(|v| {
            v["initial"] = serde_json::json!([0.0, 0.45, 0.0, 0.0]);
            v["k"] = serde_json::json!([0.5]);
        });
        let problem = spec.problem().unwrap();
        let mut ws = Workspace::new(&problem);
        assert!(
            !problem
                .evaluate(&Placement::from([0.0, 0.45, 0.0, 0.0]), &mut ws)
                .feasible
        );
        let rec = Recorder::new(None);
        let r = solve(&spec, &rec).unwrap();
        assert!(r.reference.searched);
        assert!(problem.evaluate(&r.reference.placement, &mut ws).feasible);
        assert!(rec.events.into_inner().unwrap().iter().any(|e| matches!(
            e,
            Progress::Iteration(IterationEvent {
                phase: Phase::Feasibility,
                ..
            })
        )));
        // Nowhere feasible: the task is far out of reach inside the whole box.
        let spec = job(|v| {
            v["task"]["points"] = serde_json::json!([[0.0, 3.0, 0.0, -0.3], [1.0, 3.1, 0.0, -0.3]]);
            v["k"] = serde_json::json!([0.5]);
            v["optimizer"] = serde_json::json!({"max_evaluations": 300});
        });
        // …which the job's failure says, with where the search got closest.
        let r = solve(&spec, &NoObserver);
        assert!(matches!(r, Err(DomainError::InfeasibleEverywhere(_))), "{r:?}");
    }

    #[test]
    fn degenerate_reference_and_bad_options_are_errors() {
        // A path along the SCARA's singular stretched pose: f1⁰ = 0 cannot normalise Eq. 10.
        let spec = job(|v| {
            v["task"]["points"] = serde_json::json!([[0.0, 0.7, 0.0, -0.3], [1.0, 0.7, 0.0, -0.3]]);
            v["k"] = serde_json::json!([0.5]);
        });
        let r = solve(&spec, &NoObserver);
        assert!(matches!(r, Err(DomainError::DegenerateReference(_))), "{r:?}");
        let spec = job(|v| v["optimizer"] = serde_json::json!({"patience": 0}));
        match solve(&spec, &NoObserver) {
            Err(DomainError::Spec(e)) => assert_eq!(e.field, "optimizer.patience"),
            other => panic!("{other:?}"),
        }
    }
}
