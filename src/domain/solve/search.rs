//! The objective a k's search hands to the optimiser: f3 (Eq. 10) subject to the violation, the
//! finite-difference probes evaluated from an anchor's solved path, and f3's pieces for minimax steps.

use std::sync::atomic::AtomicU64;

use crate::domain::objective::{Evaluation, Miss, PlacementProblem, Reference, Workspace};
use crate::domain::optimizer::{Bounds, Objective, Sample};
use crate::domain::spec::OptimizerSettings;
use crate::domain::task::Placement;

use super::progress::Observer;
use super::result::{CycleRecord, ReferenceResult, Termination};

/// What a k's search found, and how it ended.
pub(super) struct Found {
    pub(super) placement: Placement,
    pub(super) cycles: u32,
    pub(super) evaluations: u64,
    pub(super) termination: Termination,
    pub(super) history: Vec<CycleRecord>,
}

/// What one k's global search needs.
pub(super) struct KRun<'a> {
    /// Every k of the job (for what a search sees with `optimizer.share_k`).
    pub(super) ks: &'a [f64],
    pub(super) problem: &'a PlacementProblem,
    pub(super) reference: &'a ReferenceResult,
    pub(super) r: Reference,
    pub(super) bounds: Bounds<4>,
    pub(super) symmetric: bool,
    pub(super) settings: &'a OptimizerSettings,
    pub(super) observer: &'a dyn Observer,
    pub(super) best_f4: &'a AtomicU64,
}

impl KRun<'_> {
    /// A placement's sample for the search of `k`, with its evaluation where it is feasible. With
    /// `stop_at_miss`, an infeasible placement's evaluation stops at its first missed sample.
    fn sample(&self, x: &Placement, k: f64, ws: &mut Workspace, stop_at_miss: bool) -> (Sample, Option<Evaluation>) {
        let e = if stop_at_miss {
            self.problem.evaluate_until_miss(x, ws)
        } else {
            Ok(self.problem.evaluate(x, ws))
        };
        self.score(e, k)
    }

    /// The sample for the search of `k` of an evaluation, or of a path's first miss, with the evaluation
    /// where it is feasible.
    fn score(&self, e: Result<Evaluation, Miss>, k: f64) -> (Sample, Option<Evaluation>) {
        let e = match e {
            Ok(e) => e,
            Err(m) => {
                let miss = Sample {
                    value: f64::INFINITY,
                    violation: m.violation(),
                };
                return (miss, None);
            }
        };
        let f3 = e.f3(k, &self.r);
        let sample = Sample {
            value: f3,
            violation: e.violation(),
        };
        (sample, (e.feasible && f3.is_finite()).then_some(e))
    }

    /// The search objective of `k`, which calls `feasible` with every feasible placement it samples (not
    /// with the finite-difference probes it evaluates from a base point's path).
    pub(super) fn objective<F: FnMut(&Placement, &Evaluation, f64)>(
        &self,
        k: f64,
        feasible: F,
    ) -> SearchObjective<'_, F> {
        SearchObjective {
            run: self,
            k,
            // With the default infinite penalty the search only asks of an infeasible point that it is
            // infeasible (its value and the size of its violation are never used), so its evaluation stops
            // at the first missed sample. The searches start from feasible points (the reference, or a
            // point a search saw), so they never run the violation-minimising phase that would need the
            // whole s_E.
            stop_at_miss: self.settings.options.penalty == f64::INFINITY,
            ws: Workspace::new(self.problem),
            probe_ws: Workspace::new(self.problem),
            anchor: None,
            last: None,
            feasible,
        }
    }
}

/// A k's search objective: f3 subject to the violation, with the finite-difference probes of a feasible
/// placement evaluated from its solved path ([`PlacementProblem::evaluate_near`]).
pub(super) struct SearchObjective<'a, F> {
    run: &'a KRun<'a>,
    k: f64,
    stop_at_miss: bool,
    /// The workspace of every placement sampled in full: after a feasible one, its solved path.
    pub(super) ws: Workspace,
    probe_ws: Workspace,
    /// The placement whose solved path `ws` holds, where it was feasible.
    anchor: Option<[f64; 4]>,
    /// The point evaluated last, where it was feasible: its f3's pieces.
    last: Option<Last>,
    feasible: F,
}

/// A feasible point a search objective evaluated last, whose samples' manipulabilities are in `ws` (a
/// sample) or `probe_ws` (a probe).
#[derive(Debug, Clone, Copy)]
struct Last {
    x: [f64; 4],
    probe: bool,
    f2: f64,
}

impl<F> SearchObjective<'_, F> {
    /// The samples' manipulabilities and f2 at `x` where it is the feasible point evaluated last.
    fn last_at(&self, x: &[f64; 4]) -> Option<(&[f64], f64)> {
        let last = self.last.filter(|l| l.x == *x)?;
        let ws = if last.probe { &self.probe_ws } else { &self.ws };
        Some((ws.manipulability(), last.f2))
    }
}

impl<F: FnMut(&Placement, &Evaluation, f64)> Objective<4> for SearchObjective<'_, F> {
    fn sample(&mut self, x: &[f64; 4]) -> Sample {
        let p = Placement::from(*x);
        let (sample, feasible) = self.run.sample(&p, self.k, &mut self.ws, self.stop_at_miss);
        self.anchor = (feasible.is_some() && self.run.problem.can_anchor(&self.ws)).then_some(*x);
        self.last = feasible.map(|e| Last {
            x: *x,
            probe: false,
            f2: e.f2,
        });
        if let Some(e) = feasible {
            (self.feasible)(&p, &e, sample.value);
        }
        sample
    }

    fn sample_near(&mut self, x: &[f64; 4], base: &[f64; 4]) -> Option<Sample> {
        if self.anchor != Some(*base) || !self.stop_at_miss {
            return None;
        }
        let e = self
            .run
            .problem
            .evaluate_near(&Placement::from(*x), &self.ws, &mut self.probe_ws);
        let (sample, feasible) = self.run.score(e, self.k);
        self.last = feasible.map(|e| Last {
            x: *x,
            probe: true,
            f2: e.f2,
        });
        Some(sample)
    }

    /// f3's pieces are the samples' (Eq. 2 and 10), the largest those of least manipulability; none for
    /// k = 0, where f3 is f2's alone and smooth.
    fn largest_pieces(&self, x: &[f64; 4], index: &mut [usize]) -> usize {
        let Some((manip, _)) = self.last_at(x).filter(|_| self.k > 0.0) else {
            return 0;
        };
        // Insertion into the sorted `index[..n]`, least manipulability first (ties by sample order).
        let mut n = 0;
        for (i, &m) in manip.iter().enumerate() {
            let at = (0..n).find(|&a| m < manip[index[a]]).unwrap_or(n);
            if at == index.len() {
                continue;
            }
            n = (n + 1).min(index.len());
            for a in (at + 1..n).rev() {
                index[a] = index[a - 1];
            }
            index[at] = i;
        }
        n
    }

    fn piece_values(&self, x: &[f64; 4], index: &[usize], value: &mut [f64]) -> bool {
        let Some((manip, f2)) = self.last_at(x) else {
            return false;
        };
        for (v, &i) in value.iter_mut().zip(index) {
            let Some(&m) = manip.get(i) else {
                return false;
            };
            *v = self.run.r.f3(self.k, m, f2);
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::solve::tests::job;
    use crate::domain::solve::{NoObserver, prepare};

    #[test]
    fn f3s_pieces_are_the_samples_least_manipulability_first_and_the_largest_is_f3() {
        let p = prepare(&job(|_| {}), &NoObserver).unwrap();
        let run = p.k_run(&NoObserver);
        let x = <[f64; 4]>::from(p.reference.placement);
        let probe = [x[0], x[1] + 1e-6, x[2], x[3]];
        // k = 0: f3 is f2's alone, one smooth piece.
        let mut o = run.objective(0.0, |_, _, _| {});
        assert!(o.sample(&x).feasible());
        assert_eq!(o.largest_pieces(&x, &mut [0; 5]), 0);
        let mut o = run.objective(0.5, |_, _, _| {});
        let s = o.sample(&x);
        assert!(s.feasible());
        // Against a sort of the samples' manipulabilities (stable: ties by sample order).
        let manip = o.ws.manipulability().to_vec();
        let mut order: Vec<usize> = (0..manip.len()).collect();
        order.sort_by(|&a, &b| manip[a].total_cmp(&manip[b]));
        let mut index = [0; 5];
        assert_eq!(o.largest_pieces(&x, &mut index), 5);
        assert_eq!(index[..], order[..5]);
        let mut value = [0.0; 5];
        assert!(o.piece_values(&x, &index, &mut value));
        assert_eq!(value[0], s.value, "the largest piece is f3, bit for bit");
        assert!(value.windows(2).all(|w| w[0] >= w[1]), "{value:?}");
        // Of a point not evaluated last, nothing.
        assert_eq!(o.largest_pieces(&probe, &mut index), 0);
        assert!(!o.piece_values(&probe, &index, &mut value));
        // A probe's pieces are its own path's: 1e-6 away the least manipulability is at one of the same
        // five samples, so the largest of these pieces is the probe's value. The sample's are gone.
        let sp = o.sample_near(&probe, &x).expect("a probe from the anchor's path");
        let mut at_probe = [0.0; 5];
        assert!(o.piece_values(&probe, &index, &mut at_probe));
        assert_eq!(at_probe.iter().copied().fold(f64::NEG_INFINITY, f64::max), sp.value);
        assert_ne!(at_probe, value);
        assert!(!o.piece_values(&x, &index, &mut value));
    }
}
