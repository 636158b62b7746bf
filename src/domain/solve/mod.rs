//! The whole method for one job (docs/method.md §6–§7): the reference placement, one global tunneling
//! optimisation of f3 per k, and the optimum with the lowest f4. [`solve`] runs the k values in parallel on
//! the current rayon pool; a scheduler runs the same steps ([`prepare`], [`Prepared::run_k`] per k,
//! [`Prepared::finish`]) as separate units of work.
//!
//! The types re-exported here are the contract shared by the optimiser, the job layer and the transports.
//!
//! # Layout
//!
//! - `mod.rs`: the entry points [`solve`] and [`prepare`], and [`Prepared`], the job as units of work.
//! - `result.rs`: what a job returns ([`SolveResult`], [`KOptimum`], [`CycleRecord`], [`Termination`]).
//! - `progress.rs`: what a job reports while it runs ([`Progress`], [`IterationEvent`]) and [`Observer`].
//! - `reference.rs`: the reference f1⁰, f2⁰ that normalise Eq. 10, searched for where infeasible.
//! - `search.rs`: the objective a k's search hands to the optimiser, with f3's pieces.
//! - `run.rs`: one k's tunneling search, its events and its optimum.
//! - `figures.rs`: the figures of a path that compare across robots ([`PathFigures`]).
//! - `share.rs`: sharing across k ([`KOutcome`], [`Seen`]).
//! - `error.rs`: what can go wrong ([`DomainError`]).
//! - `symmetry.rs`: the rotation symmetry ([`rotation_symmetric`], [`RotationFamily`], holding β).

use std::sync::atomic::AtomicU64;

use rayon::prelude::*;

use super::objective::{PlacementProblem, Reference, Workspace};
use super::optimizer::Bounds;
use super::spec::{JobSpec, OptimizerSettings, ValidJob};
use super::task::Placement;

mod error;
mod figures;
mod progress;
mod reference;
mod result;
mod run;
mod search;
mod share;
mod symmetry;

pub use error::DomainError;
pub use figures::PathFigures;
pub use progress::{IterationEvent, NoObserver, Observer, Phase, Progress};
pub use result::{BestResult, CycleRecord, KOptimum, ReferenceResult, SolveResult, Termination, TrajectoryPoint};
pub use share::{KOutcome, Seen};
pub use symmetry::{RotationFamily, rotation_symmetric};

use search::{Found, KRun};

/// Run a job on the current rayon pool: [`prepare`], then [`Prepared::run_k`] for every k in parallel,
/// then [`Prepared::finish`]. Same job (including `optimizer.seed`) ⇒ bit-identical result, whatever the
/// number of threads.
pub fn solve(spec: &JobSpec, observer: &dyn Observer) -> Result<SolveResult, DomainError> {
    let prepared = prepare(spec, observer)?;
    let per_k: Vec<Result<KOutcome, DomainError>> = (0..prepared.k_count())
        .into_par_iter()
        .map(|k_index| prepared.run_k(k_index, observer))
        .collect();
    let per_k = per_k.into_iter().collect::<Result<Vec<_>, _>>()?;
    prepared.finish(per_k)
}

/// The first unit of work of a job: validation and the reference placement f1⁰, f2⁰ (docs/method.md §6), searched
/// for when the initial placement is infeasible. What follows are independent units, one per k.
pub fn prepare(spec: &JobSpec, observer: &dyn Observer) -> Result<Prepared, DomainError> {
    let job = spec.validate()?;
    let bounds = Bounds::new(job.bounds.lower(), job.bounds.upper());
    let reference = reference::reference(&job.problem, job.initial, bounds, &job.optimizer, observer, job.k[0])?;
    Ok(Prepared::new(job, reference))
}

/// The job prepared with the reference that [`prepare`] computed for it earlier, perhaps in another
/// process: its k values then run exactly as after [`prepare`], without computing the reference again.
pub fn prepare_with(spec: &JobSpec, reference: ReferenceResult) -> Result<Prepared, DomainError> {
    Ok(Prepared::new(spec.validate()?, reference))
}

/// A validated job with its reference: each k is then a unit of work of its own.
///
/// A k's result depends only on the job document and the k's index (its own random stream, the
/// reference placement), never on which k ran before it, where, or on how many threads, so a scheduler
/// may run the k values in any order, at any concurrency, or on another process.
pub struct Prepared {
    problem: PlacementProblem,
    ks: Vec<f64>,
    /// The k searches' box: the job's, β held at the reference's where the rotation symmetry allows it
    /// (see [`prepare`]).
    bounds: Bounds<4>,
    /// The robot is symmetric about its base axis ([`rotation_symmetric`]): the optima report their family.
    symmetric: bool,
    settings: OptimizerSettings,
    reference: ReferenceResult,
    /// Lowest f4 reported so far by any k of this job in this process: only for the `best_f4` of the
    /// progress events, never for a result.
    best_f4: AtomicU64,
}

impl Prepared {
    fn new(job: ValidJob, reference: ReferenceResult) -> Prepared {
        let ValidJob {
            problem,
            k: ks,
            bounds,
            optimizer: settings,
            ..
        } = job;
        let bounds = Bounds::new(bounds.lower(), bounds.upper());
        // In a cell, turning the task turns its obstacles and its base position about the base axis while
        // the base's own shapes stay: the turned placements are not equivalent (docs/method.md §9.19).
        let symmetric = problem.cell.is_none() && rotation_symmetric(&problem.chain);
        let bounds = symmetry::search_bounds(&problem.chain, symmetric, bounds, reference.placement.beta);
        Prepared {
            problem,
            ks,
            bounds,
            symmetric,
            settings,
            reference,
            best_f4: AtomicU64::new(f64::INFINITY.to_bits()),
        }
    }

    /// How many k values (units of [`Prepared::run_k`]) the job has.
    pub fn k_count(&self) -> usize {
        self.ks.len()
    }

    pub fn reference(&self) -> &ReferenceResult {
        &self.reference
    }

    /// The global optimum of f3 for the k at `k_index` (Eq. 10, docs/method.md §7); reports its cycles and then
    /// its `KDone` to the observer. With `optimizer.share_k`, the outcome also carries what the search saw
    /// for every other k.
    pub fn run_k(&self, k_index: usize, observer: &dyn Observer) -> Result<KOutcome, DomainError> {
        let outcome = self
            .k_run(observer)
            .optimise(k_index, self.ks[k_index], &|| observer.cancelled())?;
        observer.on_progress(&Progress::KDone(outcome.optimum.clone()));
        Ok(outcome)
    }

    /// The optimum of a k whose search did not end (the job was cancelled or timed out while it ran),
    /// from what its progress events had reached: `best`, the best placement they carry, evaluated
    /// again here, and the cycles they recorded.
    pub fn interrupted_optimum(
        &self,
        k_index: usize,
        best: Placement,
        history: Vec<CycleRecord>,
        evaluations: u64,
        termination: Termination,
    ) -> KOptimum {
        let cycles = history.len() as u32;
        let mut ws = Workspace::new(&self.problem);
        let found = Found {
            placement: best,
            cycles,
            evaluations,
            termination,
            history,
        };
        self.k_run(&NoObserver)
            .optimum(k_index, self.ks[k_index], found, &mut ws)
    }

    /// f1⁰ and f2⁰, which normalise Eq. 10 and Eq. 15.
    fn normalisation(&self) -> Reference {
        Reference {
            f1: self.reference.f1,
            f2: self.reference.f2,
        }
    }

    fn k_run<'a>(&'a self, observer: &'a dyn Observer) -> KRun<'a> {
        KRun {
            ks: &self.ks,
            problem: &self.problem,
            reference: &self.reference,
            r: self.normalisation(),
            bounds: self.bounds,
            symmetric: self.symmetric,
            settings: &self.settings,
            observer,
            best_f4: &self.best_f4,
        }
    }

    /// The job's result from every k's outcome (in k order): the optimum with the lowest f4 (Eq. 15), with
    /// its trajectory; with `optimizer.share_k`, each k's optimum first refined from the best point any
    /// k's search saw for it.
    pub fn finish(&self, per_k: Vec<KOutcome>) -> Result<SolveResult, DomainError> {
        let per_k: Vec<KOptimum> = if self.settings.share_k {
            let run = self.k_run(&NoObserver);
            (0..per_k.len()).map(|i| run.share(i, &per_k)).collect()
        } else {
            per_k.into_iter().map(|o| o.optimum).collect()
        };
        // Lowest f4; the first such k on a tie, so that the choice does not depend on the schedule.
        let best = per_k
            .iter()
            .fold(None::<&KOptimum>, |b, o| match b {
                Some(b) if b.f4 <= o.f4 => Some(b),
                _ => Some(o),
            })
            .cloned()
            .ok_or_else(|| DomainError::Infeasible("no k value to optimise".into()))?;
        let mut ws = Workspace::new(&self.problem);
        let (_, details) = self.problem.evaluate_detailed(&best.placement, &mut ws);
        let trajectory = details
            .into_iter()
            .map(|d| TrajectoryPoint {
                t: d.t,
                q: d.q,
                qd: d.qd,
                tau: d.tau,
                manipulability: d.manipulability,
            })
            .collect();
        Ok(SolveResult {
            reference: self.reference.clone(),
            per_k,
            best: BestResult {
                optimum: best,
                trajectory,
            },
            dynamics: self.problem.dynamics,
            manipulability: self.problem.manipulability,
            spline: self.problem.spline,
        })
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use super::*;
    use crate::domain::error::from_json_value;

    const EXP1: &str = include_str!("../../../examples/experiment1.json");

    pub(super) fn job(edit: impl FnOnce(&mut serde_json::Value)) -> JobSpec {
        let mut v: serde_json::Value = serde_json::from_str(EXP1).unwrap();
        v["k"] = serde_json::json!([0.2, 0.9, 0.5]);
        edit(&mut v);
        from_json_value(v).unwrap()
    }

    pub(super) struct Recorder {
        pub(super) events: std::sync::Mutex<Vec<Progress>>,
        cancel_after: Option<usize>,
        polls: AtomicUsize,
    }

    impl Recorder {
        pub(super) fn new(cancel_after: Option<usize>) -> Self {
            Self {
                events: Default::default(),
                cancel_after,
                polls: AtomicUsize::new(0),
            }
        }
    }

    impl Observer for Recorder {
        fn on_progress(&self, event: &Progress) {
            self.events.lock().unwrap().push(event.clone());
        }
        fn cancelled(&self) -> bool {
            let n = self.polls.fetch_add(1, Ordering::Relaxed);
            self.cancel_after.is_some_and(|c| n >= c)
        }
    }

    #[test]
    fn an_interrupted_k_is_its_best_placement_evaluated_again() {
        let p = prepare(&job(|_| {}), &NoObserver).unwrap();
        let full = p.run_k(1, &NoObserver).unwrap().optimum;
        // What the job layer hands over for a k its events show at the optimum's placement: the same
        // numbers, bit for bit, with the termination that stopped it.
        let cut = p.interrupted_optimum(
            1,
            full.placement,
            full.history.clone(),
            full.evaluations,
            Termination::Timeout,
        );
        assert_eq!(
            cut,
            KOptimum {
                termination: Termination::Timeout,
                ..full.clone()
            }
        );
        // Earlier in the search: the reference placement, no cycle ended yet.
        let early = p.interrupted_optimum(1, p.reference().placement, vec![], 7, Termination::Cancelled);
        assert_eq!((early.cycles, early.evaluations, early.s_e), (0, 7, 0.0));
        assert!(early.f3 >= full.f3 && early.f3.is_finite());
    }

    #[test]
    fn a_stored_reference_runs_the_k_values_as_the_computed_one() {
        let spec = job(|_| {});
        let p = prepare(&spec, &NoObserver).unwrap();
        // The reference as a store keeps it: a JSON document, read back.
        let text = serde_json::to_string(p.reference()).unwrap();
        let stored: ReferenceResult = serde_json::from_str(&text).unwrap();
        assert_eq!(&stored, p.reference());
        let q = prepare_with(&spec, stored.clone()).unwrap();
        for k in 0..p.k_count() {
            assert_eq!(
                q.run_k(k, &NoObserver).unwrap(),
                p.run_k(k, &NoObserver).unwrap(),
                "k index {k}"
            );
        }
        // It is the stored reference that normalises f3, not one computed again: another f1⁰ gives another f3.
        let other = prepare_with(
            &spec,
            ReferenceResult {
                f1: stored.f1 * 2.0,
                ..stored
            },
        )
        .unwrap();
        let (a, b) = (p.run_k(0, &NoObserver).unwrap(), other.run_k(0, &NoObserver).unwrap());
        assert_ne!(a.optimum.f3, b.optimum.f3);
    }

    #[test]
    fn bit_identical_whatever_the_thread_count() {
        let spec = job(|_| {});
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let r = pool.install(|| solve(&spec, &NoObserver)).unwrap();
            serde_json::to_string(&r).unwrap()
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(one, two);
        // A different seed is a different random stream (and so, in general, a different search).
        let other = job(|v| v["optimizer"] = serde_json::json!({"seed": 77}));
        let r1: SolveResult = serde_json::from_str(&one).unwrap();
        let r2 = solve(&other, &NoObserver).unwrap();
        assert_ne!(
            r1.per_k.iter().map(|o| o.evaluations).collect::<Vec<_>>(),
            r2.per_k.iter().map(|o| o.evaluations).collect::<Vec<_>>()
        );
    }

    /// The events of each k are the same whatever the thread count (all but `best_f4`, which is the
    /// lowest over the k values so far and so depends on their schedule).
    #[test]
    fn iteration_events_are_deterministic_per_k() {
        let spec = job(|_| {});
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let rec = Recorder::new(None);
            pool.install(|| solve(&spec, &rec)).unwrap();
            let mut its: Vec<IterationEvent> = rec
                .events
                .into_inner()
                .unwrap()
                .into_iter()
                .filter_map(|e| match e {
                    Progress::Iteration(i) => Some(IterationEvent { best_f4: 0.0, ..i }),
                    _ => None,
                })
                .collect();
            its.sort_by_key(|i| (i.k_index, i.step));
            its
        };
        let one = run(1);
        assert!(one.len() > 3 * 2);
        assert_eq!(one, run(2));
    }

    #[test]
    fn iteration_events_say_the_phase_they_come_from() {
        // Each k's events follow the cycles of docs/method.md §7: steps of cycle c's minimisation phase, its end
        // (cycle_end, phase minimization), then the steps of the tunneling phase that leaves c's minimum
        // (still numbered c), then the minimisation phase of cycle c + 1. A step put in the wrong phase
        // (or cycle) breaks this order.
        let rec = Recorder::new(None);
        let r = solve(&job(|_| {}), &rec).unwrap();
        let events = rec.events.into_inner().unwrap();
        let mut tunneling_steps = 0;
        for o in &r.per_k {
            let mut its: Vec<&IterationEvent> = events
                .iter()
                .filter_map(|e| match e {
                    Progress::Iteration(i) if i.k_index == o.k_index => Some(i),
                    _ => None,
                })
                .collect();
            its.sort_by_key(|i| i.step);
            // (cycle, whether its minimisation phase has ended)
            let mut at = (1, false);
            for i in &its {
                match (i.phase, i.cycle_end) {
                    (Phase::Minimization, true) => {
                        // A minimisation phase may end without an accepted step of its own.
                        let cycle = if at.1 { at.0 + 1 } else { at.0 };
                        assert_eq!(i.cycle, cycle, "k = {}: {i:?}", o.k);
                        at = (cycle, true);
                    }
                    (Phase::Minimization, false) if at.1 => {
                        assert_eq!(i.cycle, at.0 + 1, "k = {}: {i:?}", o.k);
                        at = (i.cycle, false);
                    }
                    (Phase::Minimization, false) => assert_eq!(i.cycle, at.0, "k = {}: {i:?}", o.k),
                    (Phase::Tunneling, false) => {
                        assert!(
                            at.1 && i.cycle == at.0,
                            "k = {}: a tunneling step inside a minimisation: {i:?}",
                            o.k
                        );
                        tunneling_steps += 1;
                    }
                    other => panic!("k = {}: unexpected {other:?} in {i:?}", o.k),
                }
            }
            assert_eq!(its.iter().filter(|i| i.cycle_end).count() as u32, o.cycles);
        }
        assert!(tunneling_steps > 0, "no tunneling step was reported");
    }

    #[test]
    fn result_is_consistent_and_streams_progress() {
        let spec = job(|_| {});
        let rec = Recorder::new(None);
        let r = solve(&spec, &rec).unwrap();
        assert!(!r.reference.searched);
        assert_eq!(r.per_k.len(), 3);
        let best = r.per_k.iter().map(|o| o.f4).fold(f64::INFINITY, f64::min);
        assert_eq!(r.best.optimum.f4, best);
        assert_eq!(r.best.trajectory.len(), 27);
        let refr = Reference {
            f1: r.reference.f1,
            f2: r.reference.f2,
        };
        for (i, o) in r.per_k.iter().enumerate() {
            assert_eq!(o.k_index, i);
            assert_eq!(o.s_e, 0.0);
            assert!(
                o.f4 < 2.0,
                "k = {}: the optimum must beat the reference, f4 = {}",
                o.k,
                o.f4
            );
            assert_eq!(o.history.len() as u32, o.cycles);
            // The k's own search ends at the best point it evaluated: its last cycle's, or a restart's that
            // is lower by less than the optimiser's `improvement` (which starts no cycle). A k that
            // continued from a point another k's search saw (share_k, the default) may end lower still.
            let last = o.history.last().unwrap().f3;
            assert!(o.f3 <= last, "k = {}", o.k);
            if o.shared_from.is_none() {
                assert!(o.f3 >= last - 1e-6 * (1.0 + last), "k = {}: {} below {last}", o.k, o.f3);
            }
            assert!(o.history.windows(2).all(|w| w[1].f3 <= w[0].f3));
            // f3 of the optimum is no worse than at the reference (where it is exactly 1).
            assert!(o.f3 <= 1.0);
            let mut ws = Workspace::new(&spec.problem().unwrap());
            let e = spec.problem().unwrap().evaluate(&o.placement, &mut ws);
            assert_eq!(e.f4(&refr), o.f4);
        }
        let events = rec.events.into_inner().unwrap();
        let done: Vec<usize> = events
            .iter()
            .filter_map(|e| match e {
                Progress::KDone(o) => Some(o.k_index),
                _ => None,
            })
            .collect();
        assert_eq!(done.len(), 3);
        for o in &r.per_k {
            let its: Vec<&IterationEvent> = events
                .iter()
                .filter_map(|e| match e {
                    Progress::Iteration(i) if i.k_index == o.k_index => Some(i),
                    _ => None,
                })
                .collect();
            let ends: Vec<&&IterationEvent> = its.iter().filter(|i| i.cycle_end).collect();
            assert_eq!(ends.len() as u32, o.cycles);
            assert!(ends.iter().all(|i| i.phase == Phase::Minimization));
            assert!(its.iter().all(|i| i.best_f4 <= i.f4));
            // Every accepted step is reported, numbered with the cycle ends in the order of the search.
            assert!(its.len() > ends.len(), "{} events for {} cycles", its.len(), ends.len());
            assert!(its.iter().enumerate().all(|(n, i)| i.step == n as u64 + 1));
            // The best f4 so far of this k reaches its own search's optimum by its last event: the last cycle
            // end, or a restart's step after it.
            if o.shared_from.is_none() {
                assert_eq!(its.last().unwrap().f4, o.f4, "k = {}", o.k);
            }
        }
    }

    #[test]
    fn cancellation_stops_the_job() {
        let spec = job(|_| {});
        let rec = Recorder::new(Some(200));
        assert_eq!(solve(&spec, &rec), Err(DomainError::Cancelled));
        // Polled at every evaluation: only the threads' in-flight evaluations follow the flag.
        let polls = rec.polls.load(Ordering::Relaxed);
        assert!(polls < 200 + 3 * 4, "{polls} polls");
    }
}
