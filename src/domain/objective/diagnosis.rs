//! Why a placement fails, for a person: what each sample of a detailed evaluation violates, by the same
//! rules (and the same functions) the constraint sums use, and where no placement is feasible, the
//! explanation at the feasibility search's best point. The search never calls these: it pays nothing
//! for the explanations.

use super::{PlacementProblem, SampleDetail, Workspace};
use crate::domain::cell::collides;
use crate::domain::task::Placement;
use crate::domain::violations::{InfeasibleEverywhere, Violation, ViolationKind, closest_constraint, excess, miss};

/// A joint "sits at" a position limit within this (rad or m): the IK clamps a joint to its limit exactly.
const AT_LIMIT: f64 = 1e-9;

impl PlacementProblem {
    /// What one sample of a detailed evaluation violates, by the same rules (and the same functions) the
    /// constraint sums use: reach (Eq. 7), the required orientation (s_O's rule, angles in rad), then, at a
    /// sample missed either way, every joint at a position limit, then each joint's velocity and effort excess
    /// where the job asks for them. Empty for a sample that is fine.
    pub fn sample_violations(&self, s: &SampleDetail) -> Vec<Violation> {
        let mut out = Vec::new();
        if miss(s.ik_error, self.epsilon) > 0.0 {
            out.push(Violation {
                kind: ViolationKind::Reach,
                joint: None,
                link: None,
                other: None,
                value: s.ik_error,
                limit: self.epsilon,
            });
        }
        if let (Some(angle), Some(o)) = (s.orientation_error, &self.task.orientation)
            && miss(angle, o.tolerance) > 0.0
        {
            out.push(Violation {
                kind: ViolationKind::Orientation,
                joint: None,
                link: None,
                other: None,
                value: angle,
                limit: o.tolerance,
            });
        }
        if !out.is_empty() {
            for (j, (q, l)) in s.q.iter().zip(&self.chain.links).enumerate() {
                for bound in [l.lower, l.upper] {
                    if (q - bound).abs() <= AT_LIMIT {
                        out.push(Violation {
                            kind: ViolationKind::JointLimit,
                            joint: Some(j),
                            link: None,
                            other: None,
                            value: *q,
                            limit: bound,
                        });
                    }
                }
            }
        }
        for (kind, limits, values) in [
            (ViolationKind::Velocity, &self.limits.velocity, &s.qd),
            (ViolationKind::Effort, &self.limits.effort, &s.tau),
        ] {
            let Some(limits) = limits else { continue };
            for (j, v) in values.iter().enumerate() {
                if excess(*v, limits[j]) > 0.0 {
                    out.push(Violation {
                        kind,
                        joint: Some(j),
                        link: None,
                        other: None,
                        value: *v,
                        limit: limits[j],
                    });
                }
            }
        }
        if let (Some(cell), Some(d)) = (&self.cell, s.clearance)
            && collides(d, cell.clearance)
        {
            out.push(Violation {
                kind: ViolationKind::Collision,
                joint: None,
                link: s.closest.as_ref().map(|c| c.link.clone()),
                other: s.closest.as_ref().map(|c| c.other.clone()),
                value: d,
                limit: cell.clearance,
            });
        }
        out
    }

    /// What each sample of placement `x`'s detailed evaluation violates ([`Self::sample_violations`]),
    /// with the base region's violation, the placement's own, at the first sample.
    pub fn placement_violations(&self, x: &Placement, samples: &[SampleDetail]) -> Vec<Vec<Violation>> {
        let mut out: Vec<Vec<Violation>> = samples.iter().map(|s| self.sample_violations(s)).collect();
        let outside = self.base_outside(x);
        if outside > 0.0
            && let Some(first) = out.first_mut()
        {
            first.push(Violation {
                kind: ViolationKind::BaseRegion,
                joint: None,
                link: None,
                other: None,
                value: outside,
                limit: 0.0,
            });
        }
        out
    }

    /// Why no placement is feasible, explained at `x`, the feasibility search's best point, from a
    /// detailed evaluation there.
    pub fn infeasible_everywhere(&self, x: Placement) -> InfeasibleEverywhere {
        let mut ws = Workspace::new(self);
        let (e, samples) = self.evaluate_detailed(&x, &mut ws);
        let violations = self.placement_violations(&x, &samples);
        let (s_c, s_b) = self.cell_sums(&e);
        InfeasibleEverywhere {
            placement: x,
            s_e: e.s_e,
            s_o: self.task.orientation.as_ref().map(|_| e.s_o),
            s_v: self.limits.velocity.map(|_| e.s_v),
            s_t: self.limits.effort.map(|_| e.s_t),
            s_c,
            s_b,
            closest: closest_constraint(&violations, &self.task.times),
        }
    }
}
