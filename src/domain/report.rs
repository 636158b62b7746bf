//! Evaluation reports: what `taskplace evaluate` and `POST /v1/evaluate` return.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::dynamics::DynamicsModel;
use super::error::SpecError;
use super::objective::{Evaluation, PlacementProblem, SampleDetail, Workspace};
use super::spec::JobSpec;
use super::spline::TaskSpline;
use super::task::Placement;

/// The reference placement's values, when another placement was evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReferenceReport {
    pub placement: Placement,
    pub f1: f64,
    pub f2: f64,
    pub s_e: f64,
    pub feasible: bool,
    /// f4 of the evaluated placement against this reference (Eq. 15); absent if the reference is infeasible.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub f4: Option<f64>,
}

/// One evaluated placement with every sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EvaluateReport {
    pub placement: Placement,
    pub f1: f64,
    pub f2: f64,
    pub s_e: f64,
    pub feasible: bool,
    pub dynamics: DynamicsModel,
    /// How the task was interpolated (absent for a task given as samples).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spline: Option<TaskSpline>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<ReferenceReport>,
    pub samples: Vec<SampleDetail>,
}

/// One line of a placement scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanLine {
    pub placement: Placement,
    pub f1: f64,
    pub f2: f64,
    pub s_e: f64,
    pub feasible: bool,
}

/// Evaluate `placement` (default: the job's initial placement). When a placement other than the initial
/// one is given, the initial one is evaluated too and reported as the reference.
pub fn evaluate_report(spec: &JobSpec, placement: Option<Placement>) -> Result<EvaluateReport, SpecError> {
    let problem = spec.problem()?;
    let (initial, _) = spec.search_box()?;
    let x = placement.unwrap_or(initial);
    check_placement("placement", &x)?;
    let mut ws = Workspace::new(&problem);
    let (e, samples) = problem.evaluate_detailed(&x, &mut ws);
    let reference = (x != initial).then(|| {
        let r = problem.evaluate(&initial, &mut ws);
        ReferenceReport {
            placement: initial,
            f1: r.f1,
            f2: r.f2,
            s_e: r.s_e,
            feasible: r.feasible,
            f4: r
                .feasible
                .then(|| e.f4(&super::objective::Reference { f1: r.f1, f2: r.f2 })),
        }
    });
    Ok(EvaluateReport {
        placement: x,
        f1: e.f1,
        f2: e.f2,
        s_e: e.s_e,
        feasible: e.feasible,
        dynamics: problem.dynamics,
        spline: problem.spline,
        reference,
        samples,
    })
}

/// Reject non-finite design vectors, naming the field.
pub fn check_placement(field: &str, x: &Placement) -> Result<(), SpecError> {
    let v: [f64; 4] = (*x).into();
    for (i, c) in v.iter().enumerate() {
        if !c.is_finite() {
            return Err(SpecError::new(
                format!("{field}[{i}]"),
                format!("{c} is not a finite number"),
            ));
        }
    }
    Ok(())
}

/// Evaluate many placements in parallel on the current rayon pool; results keep the input order.
pub fn scan(problem: &PlacementProblem, placements: &[Placement]) -> Vec<ScanLine> {
    placements
        .par_iter()
        .map_init(
            || Workspace::new(problem),
            |ws, x| {
                let Evaluation { f1, f2, s_e, feasible } = problem.evaluate(x, ws);
                ScanLine {
                    placement: *x,
                    f1,
                    f2,
                    s_e,
                    feasible,
                }
            },
        )
        .collect()
}
