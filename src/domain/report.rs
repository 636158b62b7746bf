//! Evaluation reports: what `taskplace evaluate` and `POST /v1/evaluate` return.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::dynamics::DynamicsModel;
use super::error::SpecError;
use super::kinematics::ManipulabilityKind;
use super::objective::{Evaluation, PlacementProblem, SampleDetail, Workspace};
use super::spec::JobSpec;
use super::spline::TaskSpline;
use super::task::Placement;
use super::violations::{Violation, ViolationKind, ViolationSummary, summary};

/// A placement's objectives and constraint sums, as the evaluation reports give them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct PlacementValues {
    pub placement: Placement,
    pub f1: f64,
    pub f2: f64,
    pub s_e: f64,
    /// The orientation constraint's sum s_O (rad; 0 without an orientation requirement).
    pub s_o: f64,
    /// s_V = Σ_i Σ_j max(0, |q̇_j(t_i)| − v_j), where the job counts velocity limits (`limits.velocity`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_v: Option<f64>,
    /// s_T = Σ_i Σ_j max(0, |τ_j(t_i)| − e_j), where the job counts effort limits (`limits.effort`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_t: Option<f64>,
    /// s_C = Σ_i max(0, clearance − d_i), where the job's cell checks distances.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_c: Option<f64>,
    /// s_B, the base's distance outside the cell's base region, where it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_b: Option<f64>,
    /// s_E = 0 and s_O = 0 (and s_V = s_T = s_C = s_B = 0 where counted).
    pub feasible: bool,
}

impl PlacementValues {
    /// The values of `e`, the evaluation of `placement`, for a problem that counts the limits `limits`
    /// asks for (s_V and s_T are reported only where counted).
    fn of(placement: Placement, e: &Evaluation, problem: &PlacementProblem) -> Self {
        let limits = &problem.limits;
        let (s_c, s_b) = problem.cell_sums(e);
        PlacementValues {
            s_c,
            s_b,
            placement,
            f1: e.f1,
            f2: e.f2,
            s_e: e.s_e,
            s_o: e.s_o,
            s_v: limits.velocity.map(|_| e.s_v),
            s_t: limits.effort.map(|_| e.s_t),
            feasible: e.feasible,
        }
    }
}

/// The reference placement's values, when another placement was evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ReferenceReport {
    #[serde(flatten)]
    pub values: PlacementValues,
    /// f4 of the evaluated placement against this reference (Eq. 15); absent if the reference is infeasible.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub f4: Option<f64>,
}

/// One evaluated placement with every sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EvaluateReport {
    #[serde(flatten)]
    pub values: PlacementValues,
    pub dynamics: DynamicsModel,
    /// The manipulability measure f1 used (the job's, or the default for its task).
    pub manipulability: ManipulabilityKind,
    /// How the task was interpolated (absent for a task given as samples).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spline: Option<TaskSpline>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<ReferenceReport>,
    /// Why the placement fails, in short: failing samples, by kind, and the worst violation.
    pub summary: ViolationSummary,
    pub samples: Vec<EvaluatedSample>,
}

/// One sample of an evaluated placement, with what it violates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct EvaluatedSample {
    #[serde(flatten)]
    pub detail: SampleDetail,
    /// What this sample violates (absent where it is fine): reach, the joints at a position limit where
    /// it misses, and the velocity / effort limits the job counts.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub violations: Vec<Violation>,
    /// Where `closest` is closest: a point on `closest.link`, then one on `closest.other` (m, world
    /// frame, like `target`), their distance the sample's `clearance`; for a pair that penetrates, the
    /// deepest point of each in the other. Found again from the sample's joints for the report alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closest_points: Option<[[f64; 3]; 2]>,
}

/// One line of a placement scan. A scan is for finding where the task can be placed: an infeasible
/// placement's evaluation stops at its first missed sample, so its line says where the path first
/// misses and a lower bound of s_E instead of the whole sum, and has no f1, f2 (the objectives of a path
/// the robot does not follow). `evaluate --placement` gives one placement's whole s_E and every sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanLine {
    pub placement: Placement,
    pub feasible: bool,
    /// f1, f2 and s_E (= 0) of a placement that reaches every sample (feasible, or infeasible only by a
    /// joint limit the job counts: see `fails`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_e: Option<f64>,
    /// An infeasible placement: the index of the first sample that misses by ε or more (or, with an
    /// orientation requirement, by its tolerance)…
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_miss: Option<usize>,
    /// …that sample's miss distance (m; 0 where only its orientation misses), a lower bound of the whole
    /// path's s_E…
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_e_at_least: Option<f64>,
    /// …and its angular miss (rad), a lower bound of s_O, where it misses the required orientation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_o_at_least: Option<f64>,
    /// An infeasible placement: the first constraint found failing (`reach` or `orientation` for a miss,
    /// `reach` where both; `velocity` or `effort` for a path followed beyond a joint limit the job counts).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fails: Option<ViolationKind>,
}

/// The report's values read as its own fields (`report.f1`), as they are in its JSON.
impl std::ops::Deref for EvaluateReport {
    type Target = PlacementValues;
    fn deref(&self) -> &PlacementValues {
        &self.values
    }
}

/// See [`EvaluateReport`]'s.
impl std::ops::Deref for ReferenceReport {
    type Target = PlacementValues;
    fn deref(&self) -> &PlacementValues {
        &self.values
    }
}

impl std::ops::Deref for EvaluatedSample {
    type Target = SampleDetail;
    fn deref(&self) -> &SampleDetail {
        &self.detail
    }
}

/// Evaluate `placement` (default: the job's initial placement). When a placement other than the initial
/// one is given, the initial one is evaluated too and reported as the reference.
pub fn evaluate_report(spec: &JobSpec, placement: Option<Placement>) -> Result<EvaluateReport, SpecError> {
    let never = Arc::new(AtomicBool::new(false));
    Ok(evaluate_report_until(spec, placement, &never)?.expect("an evaluation never told to stop ends"))
}

/// [`evaluate_report`] for a caller that may stop waiting (a dropped request, a passed deadline): once
/// `stop` is set, the evaluation stops at the path's next sample, or before the reference, `None`.
pub fn evaluate_report_until(
    spec: &JobSpec,
    placement: Option<Placement>,
    stop: &Arc<AtomicBool>,
) -> Result<Option<EvaluateReport>, SpecError> {
    let problem = spec.problem()?;
    let (initial, _) = spec.search_box()?;
    let x = placement.unwrap_or(initial);
    check_placement("placement", &x)?;
    let mut ws = Workspace::new(&problem);
    let Some((e, samples)) = problem.evaluate_detailed_until(&x, &mut ws, stop) else {
        return Ok(None);
    };
    let violations = problem.placement_violations(&x, &samples);
    let summary = summary(&violations, &problem.task.times);
    let samples = samples
        .into_iter()
        .zip(violations)
        .enumerate()
        .map(|(i, (detail, violations))| EvaluatedSample {
            closest_points: problem.closest_points(&x, &ws, i),
            detail,
            violations,
        })
        .collect();
    if stop.load(Ordering::Relaxed) {
        return Ok(None);
    }
    let reference = (x != initial).then(|| {
        let r = problem.evaluate(&initial, &mut ws);
        ReferenceReport {
            values: PlacementValues::of(initial, &r, &problem),
            f4: r
                .feasible
                .then(|| e.f4(&super::objective::Reference { f1: r.f1, f2: r.f2 })),
        }
    });
    Ok(Some(EvaluateReport {
        values: PlacementValues::of(x, &e, &problem),
        dynamics: problem.dynamics,
        manipulability: problem.manipulability,
        spline: problem.spline,
        reference,
        summary,
        samples,
    }))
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

/// Evaluate many placements in parallel on the current rayon pool (each [`ScanLine`]); results keep the
/// input order.
pub fn scan(problem: &PlacementProblem, placements: &[Placement]) -> Vec<ScanLine> {
    placements
        .par_iter()
        .map_init(
            || Workspace::new(problem),
            |ws, x| match problem.evaluate_until_miss(x, ws) {
                Ok(Evaluation {
                    f1,
                    f2,
                    s_e,
                    s_v,
                    feasible,
                    ..
                }) => ScanLine {
                    placement: *x,
                    feasible,
                    f1: Some(f1),
                    f2: Some(f2),
                    s_e: Some(s_e),
                    first_miss: None,
                    s_e_at_least: None,
                    s_o_at_least: None,
                    fails: match (feasible, s_v > 0.0) {
                        (true, _) => None,
                        (false, true) => Some(ViolationKind::Velocity),
                        (false, false) => Some(ViolationKind::Effort),
                    },
                },
                Err(m) => ScanLine {
                    placement: *x,
                    feasible: false,
                    f1: None,
                    f2: None,
                    s_e: None,
                    first_miss: Some(m.sample),
                    s_e_at_least: Some(m.reach),
                    s_o_at_least: (m.orientation > 0.0).then_some(m.orientation),
                    fails: Some(if m.reach > 0.0 {
                        ViolationKind::Reach
                    } else {
                        ViolationKind::Orientation
                    }),
                },
            },
        )
        .collect()
}
