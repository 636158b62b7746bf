//! `optimizer.share_k` (docs/optimizer.md, Sharing across k): what each k's search saw for every k of the
//! job, and each k's optimum refined from the best of it.

use serde::{Deserialize, Serialize};

use crate::domain::objective::{Evaluation, Reference};
use crate::domain::optimizer;
use crate::domain::task::Placement;

use super::result::KOptimum;
use super::search::{Found, KRun};

/// One k's unit of work as the job layer keeps it: the k's optimum and, with `optimizer.share_k`, the
/// best feasible point its search evaluated for each k of the job (by k index), which
/// [`Prepared::finish`](super::Prepared::finish) shares. Stored as JSON; an outcome stored as a bare `KOptimum` (a unit row of
/// schema version 1) reads with nothing seen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KOutcome {
    #[serde(flatten)]
    pub optimum: KOptimum,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub seen: Vec<Option<Seen>>,
}

impl KOutcome {
    /// The best point this search saw for the k at `k_index`: from its record, or, where it kept none
    /// (stored before it did), its own optimum scored with that k's f3.
    fn seen(&self, k_index: usize, k: f64, r: &Reference) -> Option<Seen> {
        if !self.seen.is_empty() {
            return self.seen.get(k_index).copied().flatten();
        }
        let o = &self.optimum;
        let e = Evaluation {
            f1: o.f1,
            f2: o.f2,
            s_e: o.s_e,
            s_o: o.s_o,
            s_v: o.s_v.unwrap_or(0.0),
            s_t: o.s_t.unwrap_or(0.0),
            s_c: o.s_c.unwrap_or(0.0),
            s_b: o.s_b.unwrap_or(0.0),
            feasible: true,
        };
        Some(Seen {
            placement: o.placement,
            f3: e.f3(k, r),
        })
    }
}

/// A feasible placement a search evaluated, with its f3 for one k.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Seen {
    pub placement: Placement,
    pub f3: f64,
}

impl KRun<'_> {
    /// `optimizer.share_k` (beyond the paper; docs/method.md §9.10) for the k at `k_index`: the best point, by this k's
    /// f3 (Eq. 10), that any k's search evaluated, where it is lower than this k's own optimum by more than
    /// the optimiser's `improvement` (the first k's on a tie), refined by a minimisation phase from there
    /// within what is left of this k's evaluation cap. f1 and f2 depend on the placement alone, so every
    /// search's evaluations score every k at no cost. The k keeps its own search's record (cycles,
    /// termination, history) and counts the refinement's evaluations; `shared_from` names the k whose
    /// search found the start.
    pub(super) fn share(&self, k_index: usize, per_k: &[KOutcome]) -> KOptimum {
        let own = &per_k[k_index].optimum;
        let k = self.ks[k_index];
        let threshold = own.f3 - self.settings.options.improvement * (1.0 + own.f3.abs());
        let r = self.r;
        let start = per_k
            .iter()
            .filter_map(|o| o.seen(k_index, k, &r).map(|a| (a, o.optimum.k)))
            .filter(|(a, _)| a.f3 < threshold)
            .min_by(|a, b| a.0.f3.total_cmp(&b.0.f3));
        let Some((start, from)) = start else {
            return own.clone();
        };
        let mut objective = self.objective(k, |_, _, _| {});
        let budget = self.settings.options.max_evaluations.saturating_sub(own.evaluations);
        // The start was evaluated (feasible) by its search: with no budget left it stands as it is.
        let (placement, evaluations) = match optimizer::local_minimum(
            &mut objective,
            start.placement.into(),
            self.bounds,
            &self.settings.options.local,
            budget,
            &|| false,
        ) {
            Ok((x, _, used)) => (Placement::from(x), used),
            Err(_) => (start.placement, 0),
        };
        let found = Found {
            placement,
            cycles: own.cycles,
            evaluations: own.evaluations + evaluations,
            termination: own.termination,
            history: own.history.clone(),
        };
        KOptimum {
            shared_from: Some(from),
            ..self.optimum(k_index, k, found, &mut objective.ws)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::error::from_json_value;
    use crate::domain::objective::Workspace;
    use crate::domain::solve::tests::job;
    use crate::domain::solve::{JobSpec, NoObserver, prepare, solve};

    #[test]
    fn shared_optima_are_never_worse_and_say_where_they_come_from() {
        // Experiment 2 at seed 4 with the paper's method otherwise (12 start directions, no restarts): k = 0.6
        // and 0.9 end their own searches 0.9 % and 1.7 % above what k = 0.7's search saw, scored with their
        // own f3 (`examples/seeds.rs` finds such seeds).
        let mut v: serde_json::Value = serde_json::from_str(crate::experiments::EXPERIMENTS[1]).unwrap();
        v["optimizer"] = serde_json::to_value(crate::domain::spec::OptimizerSpec::paper_method()).unwrap();
        v["optimizer"]["seed"] = 4.into();
        let own = solve(&from_json_value(v.clone()).unwrap(), &NoObserver).unwrap();
        v["optimizer"]["share_k"] = true.into();
        let spec: JobSpec = from_json_value(v).unwrap();
        let shared = solve(&spec, &NoObserver).unwrap();
        let problem = spec.problem().unwrap();
        let options = spec.optimizer_settings().unwrap().options;
        let (cap, improvement) = (options.max_evaluations, options.improvement);
        let mut ws = Workspace::new(&problem);
        let r = Reference {
            f1: shared.reference.f1,
            f2: shared.reference.f2,
        };
        let mut moved = 0;
        for (a, b) in own.per_k.iter().zip(&shared.per_k) {
            let Some(from) = b.shared_from else {
                assert_eq!(a, b, "a k left as it was is its own search's optimum, bit for bit");
                continue;
            };
            assert_ne!(from, a.k);
            // Refined only where the point it starts from beats the k's own optimum by more than the
            // optimiser's `improvement`; the refinement only descends from there.
            assert!(
                b.f3 < a.f3 - improvement * (1.0 + a.f3),
                "k = {}: {} is not below its own {}",
                a.k,
                b.f3,
                a.f3
            );
            if b.f3 < a.f3 * (1.0 - 1e-4) {
                moved += 1;
            }
            // The refined placement evaluated afresh, with this k's weights.
            let e = problem.evaluate(&b.placement, &mut ws);
            assert!(e.feasible);
            assert_eq!((e.f1, e.f2, e.f3(b.k, &r), e.f4(&r)), (b.f1, b.f2, b.f3, b.f4));
            // The k's own search is still what its record says; the refinement adds its evaluations.
            assert_eq!(
                (b.k_index, b.cycles, b.termination, &b.history),
                (a.k_index, a.cycles, a.termination, &a.history)
            );
            assert!(b.evaluations > a.evaluations && b.evaluations <= cap, "k = {}", b.k);
        }
        assert!(
            moved >= 2,
            "only {moved} k values took another k's find and moved by 1e-4"
        );
        // No k's optimum is beaten, by its own f3, by another k's by more than the `improvement` that
        // starts a refinement: each search saw its own optimum, and the refinement only descends.
        for b in &shared.per_k {
            for o in &own.per_k {
                let e = problem.evaluate(&o.placement, &mut ws);
                assert!(
                    e.f3(b.k, &r) >= b.f3 - improvement * (1.0 + b.f3),
                    "k = {}: k = {}'s optimum scores lower, {} < {}",
                    b.k,
                    o.k,
                    e.f3(b.k, &r),
                    b.f3
                );
            }
        }
        assert!(shared.best.optimum.f4 <= own.best.optimum.f4);
    }

    #[test]
    fn a_k_outcome_stored_before_sharing_still_reads_and_shares() {
        let p = prepare(
            &job(|v| v["optimizer"] = serde_json::json!({"share_k": true})),
            &NoObserver,
        )
        .unwrap();
        let outcome = p.run_k(1, &NoObserver).unwrap();
        assert_eq!(outcome.seen.len(), 3, "one slot per k of the job");
        // What the store keeps reads back bit for bit.
        let back: KOutcome = serde_json::from_value(serde_json::to_value(&outcome).unwrap()).unwrap();
        assert_eq!(back, outcome);
        // A bare KOptimum (a unit row of schema version 1) is an outcome that saw only its optimum.
        let bare: KOutcome = serde_json::from_value(serde_json::to_value(&outcome.optimum).unwrap()).unwrap();
        assert_eq!((&bare.optimum, bare.seen.len()), (&outcome.optimum, 0));
        let r = p.normalisation();
        for (i, &k) in p.ks.iter().enumerate() {
            let from_bare = bare.seen(i, k, &r).unwrap();
            assert_eq!(from_bare.placement, outcome.optimum.placement);
            // The optimum is among what the search saw: its record is never worse for any k.
            assert!(outcome.seen(i, k, &r).unwrap().f3 <= from_bare.f3, "k = {k}");
        }
    }
}
