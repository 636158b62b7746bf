//! What a run that did not produce a result ends with: the [`JobFailure`] of a domain error, a panic or
//! an internal fault, and the `timeout` failure with what the job had found.

use std::time::Duration;

use super::record::ProgressTracker;
use crate::domain::DomainError;
use crate::store::model::{JobFailure, Outcome};

pub(super) fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

pub(super) fn failure(e: &DomainError) -> JobFailure {
    let (code, field) = match e {
        DomainError::Spec(s) => ("invalid_input", Some(s.field.clone()).filter(|f| !f.is_empty())),
        DomainError::UnknownRobot(_) => ("unknown_robot", Some("robot".to_string())),
        DomainError::DegenerateReference(_) => ("degenerate_reference", None),
        DomainError::Infeasible(_) => ("infeasible", None),
        DomainError::InfeasibleEverywhere(_) => ("infeasible_everywhere", None),
        DomainError::Cancelled => ("cancelled", None),
    };
    JobFailure {
        field,
        ..JobFailure::new(code, e.to_string())
    }
}

pub(super) fn internal(message: String) -> JobFailure {
    JobFailure::new("internal", message)
}

pub(super) fn timeout_failure(timeout: Option<Duration>, tracker: &ProgressTracker) -> Outcome {
    let secs = timeout.map_or(0.0, |t| t.as_secs_f64());
    Outcome::Failed(JobFailure {
        best_so_far: Some(tracker.best_so_far()),
        ..JobFailure::new(
            "timeout",
            format!(
                "the job ran longer than this server's limit of {secs} s (--job-timeout); best_so_far has what it had found"
            ),
        )
    })
}
