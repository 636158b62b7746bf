//! What can go wrong solving a job: its input, its robot, its reference, or no feasible placement.

use thiserror::Error;

use crate::domain::error::SpecError;
use crate::domain::robot::UnknownRobot;
use crate::domain::violations::InfeasibleEverywhere;

/// Everything that can go wrong solving or preparing a job.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DomainError {
    #[error("invalid input: {0}")]
    Spec(#[from] SpecError),
    #[error("{0}")]
    UnknownRobot(#[from] UnknownRobot),
    /// The reference placement gives a value the objective cannot be normalised by (Eq. 10).
    #[error("degenerate reference: {0}")]
    DegenerateReference(String),
    /// No placement inside the bounds lets the robot follow the whole task (s_E > 0 everywhere searched).
    #[error("infeasible task: {0}")]
    Infeasible(String),
    /// No placement inside the bounds meets every constraint (the reference's feasibility search found
    /// none): where it got closest, which constraint was closest to being met there, and its first
    /// failing sample.
    #[error("infeasible everywhere: {0}")]
    InfeasibleEverywhere(Box<InfeasibleEverywhere>),
    #[error("cancelled")]
    Cancelled,
}
