//! The whole method for one job (METHOD §6–§7): the reference placement, one global tunneling
//! optimisation of f3 per k, and the optimum with the lowest f4. [`solve`] runs the k values in parallel on
//! the current rayon pool; a scheduler runs the same steps ([`prepare`], [`Prepared::run_k`] per k,
//! [`Prepared::finish`]) as separate units of work.
//!
//! The types below are the contract shared by the optimiser, the job layer and the transports.

use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::dynamics::DynamicsModel;
use super::error::DomainError;
use super::kinematics::{ManipulabilityKind, forward};
use super::objective::{Evaluation, Miss, PlacementProblem, Reference, Workspace};
use super::optimizer::{
    self, Bounds, Objective, OptimizeError, Sample, SearchEvent, SearchPhase, TunnelingOptions, feasibility_search,
    tunneling,
};
use super::robot::{Chain, Motion};
use super::spec::{JobSpec, OptimizerSettings, ValidJob};
use super::spline::TaskSpline;
use super::task::{BasePose, Placement};
use super::violations::InfeasibleEverywhere;

/// Which phase of a tunneling cycle an event comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Looking for a feasible reference placement (only when the initial one is infeasible).
    Feasibility,
    Minimization,
    /// The tunneling phase, and the restarts that continue it where it found nothing (issue 12).
    Tunneling,
}

/// Progress of one k's search: an accepted step of a minimisation or tunneling phase, or the end of a
/// tunneling cycle (`cycle_end`: one "iteration" of the paper's Figures 3, 9 and 14).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct IterationEvent {
    /// Position of this k in the job's k list.
    pub k_index: usize,
    pub k: f64,
    /// The cycle (1, 2, …): a minimisation step belongs to the cycle it ends, a tunneling step to the
    /// cycle whose minimum it leaves; 0 for the feasibility search.
    pub cycle: u32,
    pub phase: Phase,
    /// Number of this event in its k's search, 1, 2, … over steps and cycle ends (0 for the feasibility
    /// search): the same job reports the same numbers, whatever the thread count or attempt. A stream may
    /// skip step events (they are rate-limited), never a cycle end.
    pub step: u64,
    /// The end of a cycle's minimisation phase (one per cycle), rather than a step within it.
    pub cycle_end: bool,
    /// f3 and f4 of the best placement so far of this k.
    pub f3: f64,
    pub f4: f64,
    /// Lowest f4 over every k so far in this job.
    pub best_f4: f64,
    pub placement: Placement,
    /// Objective evaluations of this k so far.
    pub evaluations: u64,
}

/// Progress of a job, in the order it happens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
// KDone carries a whole optimum (with its rotation family), once per k; boxing it would change every
// consumer of the events for a few bytes per iteration event.
#[allow(clippy::large_enum_variant)]
pub enum Progress {
    Iteration(IterationEvent),
    /// A k finished with its optimum.
    KDone(KOptimum),
}

/// Receives progress and can stop the run. Called from rayon worker threads.
pub trait Observer: Sync {
    fn on_progress(&self, event: &Progress);
    /// Polled between objective evaluations: returning true stops the run within milliseconds. A
    /// scheduler may also pause the calling thread here, to lend its worker to another job; nothing
    /// computed depends on when or for how long.
    fn cancelled(&self) -> bool {
        false
    }
}

/// An observer that ignores everything.
pub struct NoObserver;
impl Observer for NoObserver {
    fn on_progress(&self, _: &Progress) {}
}

/// The reference values f1⁰, f2⁰ of Eq. 10 and where they come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReferenceResult {
    pub placement: Placement,
    pub f1: f64,
    pub f2: f64,
    /// True when the initial placement was infeasible and this reference had to be searched for (METHOD §6).
    pub searched: bool,
}

/// One tunneling cycle's best values, for the history plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CycleRecord {
    pub cycle: u32,
    pub f3: f64,
    pub f4: f64,
}

/// The global optimum of f3 for one k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct KOptimum {
    pub k_index: usize,
    pub k: f64,
    pub placement: Placement,
    pub f1: f64,
    pub f2: f64,
    pub f3: f64,
    pub f4: f64,
    pub s_e: f64,
    /// The orientation constraint's sum s_O (rad; 0 without an orientation requirement; absent from
    /// results stored before it existed).
    #[serde(default)]
    pub s_o: f64,
    /// s_V (0 at an optimum), present where the job counts velocity limits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_v: Option<f64>,
    /// s_T (0 at an optimum), present where the job counts effort limits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_t: Option<f64>,
    pub cycles: u32,
    pub evaluations: u64,
    /// Why this k's search stopped (`stopped` before issue 14: stored results keep reading).
    #[serde(alias = "stopped")]
    pub termination: Termination,
    pub history: Vec<CycleRecord>,
    /// The equivalent robot-base pose for a task that cannot move.
    pub base_pose: BasePose,
    /// Where the robot is symmetric about its base axis, the family of placements equivalent to this one
    /// (and, where β's box is the full circle and joint 1 has no limits, β was held at the reference's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotations: Option<RotationFamily>,
    /// With `optimizer.share_k`, the k whose search saw the point this optimum was refined from, where
    /// that beat this k's own search (which ended higher, as `cycles`, `termination` and `history` say;
    /// `evaluations` counts the refinement too).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shared_from: Option<f64>,
}

/// The placements equivalent to an optimum by the rotation symmetry (issue 12): for a robot whose joint 1
/// turns about the base z axis through the origin, with gravity along it, turning the task by γ about
/// that axis, δ with it, only turns joint 1 by γ; f1 and f2 stay the same while joint 1 stays within
/// its limits. For a planner, that freedom is useful.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct RotationFamily {
    /// Every γ in [gamma[0], gamma[1]] (rad; 0 is the optimum itself) gives an equivalent placement
    /// (β + γ, Rz(γ)·δ): joint 1 then runs from its lower to its upper limit at most. Turned δ may
    /// leave the δ box.
    pub gamma: [f64; 2],
}

/// Why a k's tunneling search stopped (METHOD §7): its own rules, a cap, or the job stopped around it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// `optimizer.patience` cycles in a row without improvement (the paper's rule).
    Patience,
    /// No tunneling start direction led to a point at least as good as the last minimum, and no restart
    /// (`optimizer.restarts`) to a lower one.
    NoTunnelPoint,
    /// `optimizer.max_cycles` reached.
    #[serde(alias = "cycle_cap")]
    MaxCycles,
    /// `optimizer.max_evaluations` reached.
    #[serde(alias = "evaluation_cap")]
    MaxEvaluations,
    /// The job was cancelled while this k ran: the optimum is the best placement found until then.
    Cancelled,
    /// The job reached its wall-clock limit while this k ran: the best placement found until then.
    Timeout,
}

impl From<optimizer::Termination> for Termination {
    fn from(t: optimizer::Termination) -> Self {
        match t {
            optimizer::Termination::Patience => Termination::Patience,
            optimizer::Termination::NoTunnelPoint => Termination::NoTunnelPoint,
            optimizer::Termination::CycleCap => Termination::MaxCycles,
            optimizer::Termination::EvaluationCap => Termination::MaxEvaluations,
        }
    }
}

/// One sample of the best placement's trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TrajectoryPoint {
    pub t: f64,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub tau: Vec<f64>,
    pub manipulability: f64,
}

/// The optimum with the lowest f4, with its trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct BestResult {
    #[serde(flatten)]
    pub optimum: KOptimum,
    pub trajectory: Vec<TrajectoryPoint>,
}

/// The result of a job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SolveResult {
    pub reference: ReferenceResult,
    pub per_k: Vec<KOptimum>,
    pub best: BestResult,
    /// The model options the numbers were computed with.
    pub dynamics: DynamicsModel,
    /// The manipulability measure f1 used (the job's, or the default for its task; results stored
    /// before it was reported used the translational one).
    #[serde(default)]
    pub manipulability: ManipulabilityKind,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spline: Option<TaskSpline>,
}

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

/// The first unit of work of a job: validation and the reference placement f1⁰, f2⁰ (METHOD §6), searched
/// for when the initial placement is infeasible. What follows are independent units, one per k.
pub fn prepare(spec: &JobSpec, observer: &dyn Observer) -> Result<Prepared, DomainError> {
    let ValidJob {
        problem,
        k: ks,
        initial,
        bounds,
        optimizer: settings,
    } = spec.validate()?;
    let bounds = Bounds::new(bounds.lower(), bounds.upper());
    let reference = reference(&problem, initial, bounds, &settings, observer, ks[0])?;
    // The rotation symmetry (issue 12): every orbit (β + γ, Rz(γ)·δ) of a full-circle β box has a member
    // at the reference's β, so the k searches may hold β there and search δ alone: the optima are then
    // points, not curves along which a search wanders, and each gradient costs three evaluations, not
    // four. Only where joint 1 has no limits (a continuous joint), though: within limits an orbit's member
    // at a fixed β may need joint 1 beyond them while other members do not (measured: experiment 2's
    // optimum for k = 1 lies at β = −3.07 and is infeasible at β = 0; held at 0, k = 1 ends 3.9 % worse),
    // and the Puma's and the SCARA's joint 1 turn ±160°. Their 4-D search stays; the family is reported
    // all the same.
    let symmetric = rotation_symmetric(&problem.chain);
    let joint1 = &problem.chain.links[0];
    let full_circle = bounds.upper[0] - bounds.lower[0] >= 2.0 * std::f64::consts::PI - 1e-9;
    let unlimited = joint1.lower == f64::NEG_INFINITY && joint1.upper == f64::INFINITY;
    let fixed_beta = (symmetric && full_circle && unlimited).then_some(reference.placement.beta);
    let bounds = match fixed_beta {
        Some(beta) => {
            let (mut lower, mut upper) = (bounds.lower, bounds.upper);
            (lower[0], upper[0]) = (beta, beta);
            Bounds::new(lower, upper)
        }
        None => bounds,
    };
    Ok(Prepared {
        problem,
        ks,
        bounds,
        symmetric,
        settings,
        reference,
        best_f4: AtomicU64::new(f64::INFINITY.to_bits()),
    })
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

/// Whether turning the task about the base z axis (with δ) only turns joint 1 (issue 12): joint 1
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

impl Prepared {
    /// How many k values (units of [`Prepared::run_k`]) the job has.
    pub fn k_count(&self) -> usize {
        self.ks.len()
    }

    pub fn reference(&self) -> &ReferenceResult {
        &self.reference
    }

    /// The global optimum of f3 for the k at `k_index` (Eq. 10, METHOD §7); reports its cycles and then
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

    /// `optimizer.share_k` (beyond the paper; issue 12) for the k at `k_index`: the best point, by this k's
    /// f3 (Eq. 10), that any k's search evaluated, where it is lower than this k's own optimum by more than
    /// the optimiser's `improvement` (the first k's on a tie), refined by a minimisation phase from there
    /// within what is left of this k's evaluation cap. f1 and f2 depend on the placement alone, so every
    /// search's evaluations score every k at no cost. The k keeps its own search's record (cycles,
    /// termination, history) and counts the refinement's evaluations; `shared_from` names the k whose
    /// search found the start.
    fn share(&self, k_index: usize, per_k: &[KOutcome]) -> KOptimum {
        let own = &per_k[k_index].optimum;
        let k = self.ks[k_index];
        let threshold = own.f3 - self.settings.options.improvement * (1.0 + own.f3.abs());
        let r = self.normalisation();
        let start = per_k
            .iter()
            .filter_map(|o| o.seen(k_index, k, &r).map(|a| (a, o.optimum.k)))
            .filter(|(a, _)| a.f3 < threshold)
            .min_by(|a, b| a.0.f3.total_cmp(&b.0.f3));
        let Some((start, from)) = start else {
            return own.clone();
        };
        let run = self.k_run(&NoObserver);
        let mut objective = run.objective(k, |_, _, _| {});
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
            ..run.optimum(k_index, k, found, &mut objective.ws)
        }
    }

    /// The job's result from every k's outcome (in k order): the optimum with the lowest f4 (Eq. 15), with
    /// its trajectory; with `optimizer.share_k`, each k's optimum first refined from the best point any
    /// k's search saw for it ([`Prepared::share`]).
    pub fn finish(&self, per_k: Vec<KOutcome>) -> Result<SolveResult, DomainError> {
        let per_k: Vec<KOptimum> = if self.settings.share_k {
            (0..per_k.len()).map(|i| self.share(i, &per_k)).collect()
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

/// The random stream of one search: the job's seed, and a stream number per search (0 for the reference,
/// k's index + 1 for k), so that a k's result does not depend on which thread runs it or when.
fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

fn optimize_error(e: OptimizeError, what: &str) -> DomainError {
    match e {
        OptimizeError::Cancelled => DomainError::Cancelled,
        OptimizeError::Infeasible { violation, .. } => DomainError::Infeasible(format!(
            "{what}: no placement inside the bounds lets the robot follow the whole task \
             (smallest violation found {violation:.6})"
        )),
    }
}

/// f1⁰, f2⁰ at the initial placement, or at a feasible placement searched for from it (METHOD §6).
fn reference(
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
                OptimizeError::Infeasible { point: Some(p), .. } if p.len() == 4 => {
                    DomainError::InfeasibleEverywhere(Box::new(InfeasibleEverywhere::at(
                        problem,
                        Placement::from([p[0], p[1], p[2], p[3]]),
                    )))
                }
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

/// What one k's global search needs.
struct KRun<'a> {
    /// Every k of the job (for what a search sees with `optimizer.share_k`).
    ks: &'a [f64],
    problem: &'a PlacementProblem,
    reference: &'a ReferenceResult,
    r: Reference,
    bounds: Bounds<4>,
    symmetric: bool,
    settings: &'a OptimizerSettings,
    observer: &'a dyn Observer,
    best_f4: &'a AtomicU64,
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
    fn objective<F: FnMut(&Placement, &Evaluation, f64)>(&self, k: f64, feasible: F) -> SearchObjective<'_, F> {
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

    fn optimise(&self, k_index: usize, k: f64, cancelled: &dyn Fn() -> bool) -> Result<KOutcome, DomainError> {
        // With share_k, the best feasible point seen for each k of the job (allocated here, once: the
        // objective below only overwrites its slots).
        let mut seen: Vec<Option<Seen>> = if self.settings.share_k {
            vec![None; self.ks.len()]
        } else {
            Vec::new()
        };
        let r = self.r;
        // f4 of the best feasible point so far, kept beside the optimiser's own record of that point
        // (same rule: feasible, strictly lower f3) so that each cycle's event can carry it.
        let best = Cell::new((f64::INFINITY, f64::NAN));
        let mut obj = self.objective(k, |x, e, f3| {
            if f3 < best.get().0 {
                best.set((f3, e.f4(&r)));
            }
            for (slot, &kj) in seen.iter_mut().zip(self.ks) {
                let f3 = e.f3(kj, &r);
                if slot.is_none_or(|s| f3 < s.f3) {
                    *slot = Some(Seen { placement: *x, f3 });
                }
            }
        });
        let mut history = Vec::new();
        // One iteration event per accepted step and per cycle end, carrying the best placement so far.
        let mut on_event = |e: &SearchEvent<4>| {
            let (cycle, phase, step, x, value, evaluations, cycle_end) = match e {
                SearchEvent::Step(s) => {
                    let phase = match s.phase {
                        SearchPhase::Minimization => Phase::Minimization,
                        SearchPhase::Tunneling => Phase::Tunneling,
                    };
                    (s.cycle, phase, s.step, s.x, s.value, s.evaluations, false)
                }
                SearchEvent::CycleEnd(c) => (c.cycle, Phase::Minimization, c.step, c.x, c.value, c.evaluations, true),
            };
            let f4 = best.get().1;
            let seen = self.best_f4.fetch_min(f4.to_bits(), Ordering::Relaxed);
            if cycle_end {
                history.push(CycleRecord { cycle, f3: value, f4 });
            }
            self.observer.on_progress(&Progress::Iteration(IterationEvent {
                k_index,
                k,
                cycle,
                phase,
                step,
                cycle_end,
                f3: value,
                f4,
                best_f4: f64::from_bits(seen).min(f4),
                placement: Placement::from(x),
                evaluations,
            }));
        };
        let mut rng = stream(self.settings.seed, k_index as u64 + 1);
        let result = tunneling(
            &mut obj,
            self.reference.placement.into(),
            self.bounds,
            &self.settings.options,
            &mut rng,
            cancelled,
            &mut on_event,
        )
        .map_err(|e| optimize_error(e, &format!("k = {k}")))?;
        let found = Found {
            placement: Placement::from(result.x),
            cycles: result.cycles,
            evaluations: result.evaluations,
            termination: result.termination.into(),
            history,
        };
        let mut ws = obj.ws;
        Ok(KOutcome {
            optimum: self.optimum(k_index, k, found, &mut ws),
            seen,
        })
    }

    /// A k's optimum from the best placement its search found: its objectives, base pose and rotation
    /// family.
    fn optimum(&self, k_index: usize, k: f64, found: Found, ws: &mut Workspace) -> KOptimum {
        let r = self.r;
        let placement = found.placement;
        let e = self.problem.evaluate(&placement, ws);
        let rotations = self.symmetric.then(|| {
            // Joint 1 along the optimum's path: the turns that keep it within its limits.
            let (_, samples) = self.problem.evaluate_detailed(&placement, ws);
            let (lo, hi) = samples.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                (lo.min(s.q[0]), hi.max(s.q[0]))
            });
            let joint1 = &self.problem.chain.links[0];
            let pi = std::f64::consts::PI;
            RotationFamily {
                gamma: [(joint1.lower - lo).clamp(-pi, 0.0), (joint1.upper - hi).clamp(0.0, pi)],
            }
        });
        KOptimum {
            k_index,
            k,
            placement,
            f1: e.f1,
            f2: e.f2,
            f3: e.f3(k, &r),
            f4: e.f4(&r),
            s_e: e.s_e,
            s_o: e.s_o,
            s_v: self.problem.limits.velocity.map(|_| e.s_v),
            s_t: self.problem.limits.effort.map(|_| e.s_t),
            cycles: found.cycles,
            evaluations: found.evaluations,
            termination: found.termination,
            history: found.history,
            base_pose: placement.base_pose_from(self.problem.chain.base.as_ref()),
            rotations,
            shared_from: None,
        }
    }
}

/// A k's search objective: f3 subject to the violation, with the finite-difference probes of a feasible
/// placement evaluated from its solved path ([`PlacementProblem::evaluate_near`]).
struct SearchObjective<'a, F> {
    run: &'a KRun<'a>,
    k: f64,
    stop_at_miss: bool,
    /// The workspace of every placement sampled in full: after a feasible one, its solved path.
    ws: Workspace,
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

/// One k's unit of work as the job layer keeps it: the k's optimum and, with `optimizer.share_k`, the
/// best feasible point its search evaluated for each k of the job (by k index), which
/// [`Prepared::finish`] shares. Stored as JSON; an outcome stored as a bare `KOptimum` (before issue 12's
/// sharing) reads with nothing seen.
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

/// What a k's search found, and how it ended.
struct Found {
    placement: Placement,
    cycles: u32,
    evaluations: u64,
    termination: Termination,
    history: Vec<CycleRecord>,
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicUsize;

    use super::*;
    use crate::domain::error::from_json_value;

    const EXP1: &str = include_str!("../../examples/experiment1.json");

    fn job(edit: impl FnOnce(&mut serde_json::Value)) -> JobSpec {
        let mut v: serde_json::Value = serde_json::from_str(EXP1).unwrap();
        v["k"] = serde_json::json!([0.2, 0.9, 0.5]);
        edit(&mut v);
        from_json_value(v).unwrap()
    }

    struct Recorder {
        events: std::sync::Mutex<Vec<Progress>>,
        cancel_after: Option<usize>,
        polls: AtomicUsize,
    }

    impl Recorder {
        fn new(cancel_after: Option<usize>) -> Self {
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
    fn results_stored_before_the_termination_rename_still_read() {
        let r = solve(&job(|v| v["k"] = serde_json::json!([0.5])), &NoObserver).unwrap();
        let mut v = serde_json::to_value(&r.per_k[0]).unwrap();
        v.as_object_mut().unwrap().remove("termination").unwrap();
        for (old, new) in [
            ("patience", Termination::Patience),
            ("no_tunnel_point", Termination::NoTunnelPoint),
            ("cycle_cap", Termination::MaxCycles),
            ("evaluation_cap", Termination::MaxEvaluations),
        ] {
            v["stopped"] = serde_json::json!(old);
            let k: KOptimum = serde_json::from_value(v.clone()).unwrap();
            assert_eq!(k.termination, new);
        }
    }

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
        let spec = JobSpec::from_json(include_str!("../../examples/experiment3.json")).unwrap();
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
    fn a_symmetric_robot_reports_the_family_and_keeps_beta_where_joint_1_turns_a_full_circle() {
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
        // With joint 1 continuous (no limits), β is held at the reference's and δ alone is searched; each
        // optimum's family is then every turn.
        let pi = std::f64::consts::PI;
        let full = |v: &mut serde_json::Value| {
            let mut scara = serde_json::to_value(crate::domain::robot::Robot::builtin("scara").unwrap()).unwrap();
            scara["joints"][0]["type"] = serde_json::json!("continuous");
            scara["joints"][0].as_object_mut().unwrap().remove("limits");
            v["robot"] = scara;
        };
        let r = solve(&job(full), &NoObserver).unwrap();
        for o in &r.per_k {
            assert_eq!(o.placement.beta, r.reference.placement.beta);
            assert_eq!(o.rotations.unwrap().gamma, [-pi, pi]);
        }
        // …but not with a β box short of the full circle.
        let r = solve(
            &job(|v| {
                full(v);
                v["bounds"] = serde_json::json!({"beta": [-1.0, 1.0]});
            }),
            &NoObserver,
        )
        .unwrap();
        assert!(r.per_k.iter().any(|o| o.placement.beta != 0.0));
    }

    #[test]
    fn shared_optima_are_never_worse_and_say_where_they_come_from() {
        // Experiment 2 at seed 4 with the paper's method otherwise (12 start directions, no restarts): k = 0.6
        // and 0.9 end their own searches 0.9 % and 1.7 % above what k = 0.7's search saw, scored with their
        // own f3 (issue 12, `examples/seeds.rs`).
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
        // A bare KOptimum (a unit stored before issue 12's sharing) is an outcome that saw only its optimum.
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

    #[test]
    fn restarts_find_the_k0_basin_the_tunneling_misses_and_only_extend_the_search() {
        // Experiment 1, k = 0, two start directions: the tunneling phase alone ends at 0.1896 (f1 = 0.086);
        // a local search from a random feasible placement reaches the near-singular basin at 0.1454
        // (f1 = 0.010) 39 times in 100 (issue 12).
        let run = |restarts: u32| {
            let mut v: serde_json::Value = serde_json::from_str(crate::experiments::EXPERIMENTS[0]).unwrap();
            v["k"] = serde_json::json!([0.0]);
            v["optimizer"] = serde_json::json!({"directions": 2, "restarts": restarts, "share_k": false});
            solve(&from_json_value(v).unwrap(), &NoObserver)
                .unwrap()
                .per_k
                .remove(0)
        };
        let (alone, restarted) = (run(0), run(4));
        assert!(alone.f3 > 0.18, "{}", alone.f3);
        assert!(restarted.f3 < 0.1455, "{}", restarted.f3);
        // Restarts run only where the search would have stopped: until then it is the same search.
        assert_eq!(alone.termination, Termination::NoTunnelPoint);
        assert!(restarted.history.len() > alone.history.len());
        assert_eq!(restarted.history[..alone.history.len()], alone.history[..]);
        assert!(restarted.evaluations > alone.evaluations);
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
        // Each k's events follow the cycles of METHOD §7: steps of cycle c's minimisation phase, its end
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
        // …which the job's failure says, with where the search got closest (issue 14).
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
