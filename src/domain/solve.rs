//! The whole method for one job (METHOD §6–§7): the reference placement, one global tunneling
//! optimisation of f3 per k (in parallel on the current rayon pool), and the optimum with the lowest f4.
//!
//! INTERFACE DRAFT — the types below are the contract shared by the optimiser, the job layer and the
//! transports. `solve` is implemented by the optimiser work.

use serde::{Deserialize, Serialize};

use super::dynamics::DynamicsModel;
use super::error::DomainError;
use super::spec::JobSpec;
use super::spline::TaskSpline;
use super::task::{BasePose, Placement};

/// Which phase of a tunneling cycle an event comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Looking for a feasible reference placement (only when the initial one is infeasible).
    Feasibility,
    Minimization,
    Tunneling,
}

/// One tunneling cycle of one k: one "iteration" of the paper's Figures 3, 9 and 14.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct IterationEvent {
    /// Position of this k in the job's k list.
    pub k_index: usize,
    pub k: f64,
    pub cycle: u32,
    pub phase: Phase,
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
pub enum Progress {
    Iteration(IterationEvent),
    /// A k finished with its optimum.
    KDone(KOptimum),
}

/// Receives progress and can stop the run. Called from rayon worker threads.
pub trait Observer: Sync {
    fn on_progress(&self, event: &Progress);
    /// Polled between objective evaluations: returning true stops the run within milliseconds.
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
    pub cycles: u32,
    pub evaluations: u64,
    pub history: Vec<CycleRecord>,
    /// The equivalent robot-base pose for a task that cannot move.
    pub base_pose: BasePose,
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
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spline: Option<TaskSpline>,
}

/// Run a job on the current rayon pool. Same job (including `optimizer.seed`) ⇒ bit-identical result,
/// whatever the number of threads.
pub fn solve(spec: &JobSpec, observer: &dyn Observer) -> Result<SolveResult, DomainError> {
    let _ = (spec, observer);
    Err(DomainError::Infeasible("the optimiser is not built yet".into()))
}
