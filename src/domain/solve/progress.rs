//! What a job reports while it runs (iteration events, each k's optimum) and how its caller stops it
//! (an [`Observer`]).

use serde::{Deserialize, Serialize};

use crate::domain::task::Placement;

use super::result::KOptimum;

/// Which phase of a tunneling cycle an event comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Looking for a feasible reference placement (only when the initial one is infeasible).
    Feasibility,
    Minimization,
    /// The tunneling phase, and the restarts that continue it where it found nothing.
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
