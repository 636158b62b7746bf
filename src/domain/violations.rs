//! Joint speed and torque limits as constraints, and why a placement fails (beyond the paper; docs/method.md §9.16).
//!
//! The paper's only constraint is s_E (Eq. 8). A job may ask for two more: with `limits.velocity`,
//! s_V = Σ_i Σ_j max(0, |q̇_j(t_i)| − v_j) over the samples, q̇ from the joint splines (Eqs. 11–12); with
//! `limits.effort`, s_T = Σ_i Σ_j max(0, |τ_j(t_i)| − e_j), τ from Eq. 3. Both are summed inside
//! [`PlacementProblem::evaluate`](super::objective::PlacementProblem::evaluate)'s loop over the samples (allocation-free); what each sample violates, for a
//! person, is read afterwards from a detailed evaluation
//! ([`PlacementProblem::sample_violations`](super::objective::PlacementProblem::sample_violations), [`summary`]), so that the
//! optimiser pays nothing for the explanations.

use serde::{Deserialize, Serialize};

use super::cell::collision_term;
use super::robot::MAX_JOINTS;
use super::task::Placement;

/// The joint limits a job asks to count as constraints, per joint (indices beyond the robot's joints are
/// unused). `None`: the constraint is off, and its sum is neither computed nor reported.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RateLimits {
    /// |q̇_j| ≤ `velocity[j]` (rad/s, or m/s for a prismatic joint).
    pub velocity: Option<[f64; MAX_JOINTS]>,
    /// |τ_j| ≤ `effort[j]` (N·m, or N for a prismatic joint).
    pub effort: Option<[f64; MAX_JOINTS]>,
}

/// A joint quantity's excess over its limit, max(0, |x| − limit): one term of s_V or s_T. A NaN (a
/// trajectory or a torque that is not a number) is an infinite excess: it must never pass for "within".
#[inline]
pub fn excess(x: f64, limit: f64) -> f64 {
    let a = x.abs();
    if a <= limit {
        0.0
    } else if a.is_nan() {
        f64::INFINITY
    } else {
        a - limit
    }
}

/// A sample's contribution to s_E (Eq. 7): its miss distance when it is ε or more, else 0. A NaN
/// distance (IK that did not produce a number) is a miss too, of infinite size: `NaN >= ε` is false, and
/// it must never pass for "within ε".
#[inline]
pub fn miss(error: f64, epsilon: f64) -> f64 {
    if error < epsilon {
        0.0
    } else if error.is_nan() {
        f64::INFINITY
    } else {
        error
    }
}

/// What a sample violates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ViolationKind {
    /// The tool point misses the target by ε or more (Eq. 7): value = the IK error (m), limit = ε.
    Reach,
    /// At a missed sample, a joint sits at a position limit (the usual cause of a reach miss): value = q,
    /// limit = the bound it sits at. Not a constraint of its own: it adds nothing to any sum.
    JointLimit,
    /// The tool axis misses the task's orientation by its tolerance or more: value = the angle (rad),
    /// limit = the tolerance.
    Orientation,
    /// |q̇_j| > v_j: value = q̇_j (rad/s or m/s, signed), limit = v_j.
    Velocity,
    /// |τ_j| > e_j: value = τ_j (N·m or N, signed), limit = e_j.
    Effort,
    /// Two parts of the robot, or a part and an obstacle, closer than the cell's clearance (or touching):
    /// value = d_i (m, negative when they penetrate), limit = the clearance; `link` and `other` name them.
    Collision,
    /// The base stands outside the cell's base region: value = its distance outside (m), limit = 0.
    /// Reported at the path's first sample (it is the placement's, not a sample's).
    BaseRegion,
}

impl ViolationKind {
    /// The constraint sum this kind adds to, in the result's words.
    pub fn sum_name(self) -> &'static str {
        match self {
            ViolationKind::Reach => "s_E",
            ViolationKind::JointLimit => "(none)",
            ViolationKind::Orientation => "s_O",
            ViolationKind::Velocity => "s_V",
            ViolationKind::Effort => "s_T",
            ViolationKind::Collision => "s_C",
            ViolationKind::BaseRegion => "s_B",
        }
    }

    fn name(self) -> &'static str {
        match self {
            ViolationKind::Reach => "reach",
            ViolationKind::JointLimit => "joint_limit",
            ViolationKind::Orientation => "orientation",
            ViolationKind::Velocity => "velocity",
            ViolationKind::Effort => "effort",
            ViolationKind::Collision => "collision",
            ViolationKind::BaseRegion => "base_region",
        }
    }
}

/// What a collision's or the base region's excess is relative to where their limit is smaller (m): the
/// paper's ε, the length a reach miss is measured against, so that the kinds compare.
pub const LENGTH_SCALE: f64 = 1e-3;

/// One thing a sample violates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Violation {
    pub kind: ViolationKind,
    /// The joint (0-based), for `joint_limit`, `velocity` and `effort`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<usize>,
    /// For `collision`: the robot part (`base` or a link's name) and what it comes too close to (an
    /// obstacle's name, `base` or a link's name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub other: Option<String>,
    /// The quantity (see [`ViolationKind`] for its unit); signed where it is a joint's.
    pub value: f64,
    /// What bounds it (ε, the tolerance, or the joint's limit, which bounds |value|).
    pub limit: f64,
}

impl Violation {
    /// Its term in the constraint sum of its kind: reach and orientation the miss itself (Eq. 8),
    /// velocity and effort the excess |value| − limit; 0 for `joint_limit`.
    pub fn excess(&self) -> f64 {
        match self.kind {
            ViolationKind::Reach | ViolationKind::Orientation => miss(self.value, self.limit),
            ViolationKind::Velocity | ViolationKind::Effort => excess(self.value, self.limit),
            ViolationKind::Collision => collision_term(self.value, self.limit),
            ViolationKind::BaseRegion => self.value,
            ViolationKind::JointLimit => 0.0,
        }
    }

    /// How far beyond its limit, relative to it: (|value| − limit)/limit (∞ for a zero limit or a NaN
    /// value; a collision's or the base region's excess over the larger of its limit and
    /// [`LENGTH_SCALE`]); 0 for `joint_limit`, which is a cause rather than an excess.
    pub fn relative_excess(&self) -> f64 {
        match self.kind {
            ViolationKind::JointLimit => return 0.0,
            // Lengths whose limit may be 0: relative to the limit or to LENGTH_SCALE, whichever is larger.
            ViolationKind::Collision | ViolationKind::BaseRegion => {
                return self.excess() / self.limit.max(LENGTH_SCALE);
            }
            _ => {}
        }
        let a = self.value.abs();
        if a.is_nan() || self.limit <= 0.0 {
            return f64::INFINITY;
        }
        ((a - self.limit) / self.limit).max(0.0)
    }

    /// Whether it is a constraint's (not a `joint_limit`, which only explains a reach miss).
    pub fn is_constraint(&self) -> bool {
        self.kind != ViolationKind::JointLimit
    }
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let joint = self.joint.map(|j| format!(" of joint {j}")).unwrap_or_default();
        match self.kind {
            ViolationKind::Reach => write!(
                f,
                "reach: the tool point misses by {:.6} m (ε = {} m)",
                self.value, self.limit
            ),
            ViolationKind::JointLimit => {
                write!(f, "joint {} sits at its limit {}", self.joint.unwrap_or(0), self.limit)
            }
            ViolationKind::Orientation => write!(
                f,
                "orientation: the tool axis misses by {:.6} rad (tolerance {} rad)",
                self.value, self.limit
            ),
            ViolationKind::Velocity | ViolationKind::Effort => write!(
                f,
                "{}{joint}: |{:.6}| exceeds the limit {} by {:.1} %",
                self.kind.name(),
                self.value,
                self.limit,
                100.0 * self.relative_excess()
            ),
            ViolationKind::Collision => write!(
                f,
                "collision: {} and {} are {:.6} m apart (clearance {} m)",
                self.link.as_deref().unwrap_or("?"),
                self.other.as_deref().unwrap_or("?"),
                self.value,
                self.limit
            ),
            ViolationKind::BaseRegion => write!(f, "base region: the base stands {:.6} m outside it", self.value),
        }
    }
}

/// How many samples fail on each kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ViolationCounts {
    pub reach: usize,
    pub joint_limit: usize,
    pub orientation: usize,
    pub velocity: usize,
    pub effort: usize,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub collision: usize,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub base_region: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl ViolationCounts {
    fn count(&mut self, kind: ViolationKind) {
        *match kind {
            ViolationKind::Reach => &mut self.reach,
            ViolationKind::JointLimit => &mut self.joint_limit,
            ViolationKind::Orientation => &mut self.orientation,
            ViolationKind::Velocity => &mut self.velocity,
            ViolationKind::Effort => &mut self.effort,
            ViolationKind::Collision => &mut self.collision,
            ViolationKind::BaseRegion => &mut self.base_region,
        } += 1;
    }
}

/// The largest violation of a placement, relative to its limit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct WorstViolation {
    /// The sample's index and time (s).
    pub sample: usize,
    pub t: f64,
    pub kind: ViolationKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<usize>,
    /// For `collision`, the two parts (see [`Violation`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub other: Option<String>,
    pub value: f64,
    pub limit: f64,
    /// (|value| − limit)/limit: 0.25 is 25 % beyond the limit.
    pub relative_excess: f64,
}

/// Why a placement fails, in short.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ViolationSummary {
    /// Samples with at least one violation (0: the placement is feasible).
    pub failing_samples: usize,
    /// Samples with at least one violation of each kind.
    pub by_kind: ViolationCounts,
    /// The constraint violation furthest beyond its limit relative to it (the first on a tie).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worst: Option<WorstViolation>,
}

/// The summary of every sample's violations (`times[i]` is sample i's time).
pub fn summary(violations: &[Vec<Violation>], times: &[f64]) -> ViolationSummary {
    let mut out = ViolationSummary::default();
    for (i, vs) in violations.iter().enumerate() {
        if vs.is_empty() {
            continue;
        }
        out.failing_samples += 1;
        let mut seen = [false; 7];
        for v in vs {
            if !std::mem::replace(&mut seen[v.kind as usize], true) {
                out.by_kind.count(v.kind);
            }
            let r = v.relative_excess();
            if v.is_constraint() && out.worst.as_ref().is_none_or(|w| r > w.relative_excess) {
                out.worst = Some(WorstViolation {
                    sample: i,
                    t: times[i],
                    kind: v.kind,
                    joint: v.joint,
                    link: v.link.clone(),
                    other: v.other.clone(),
                    value: v.value,
                    limit: v.limit,
                    relative_excess: r,
                });
            }
        }
    }
    out
}

/// The constraint closest to being met at a placement that fails: the kind whose violations add up to
/// the least relative to their limits (Σ (|value| − limit)/limit over its failing samples and joints),
/// with its first failing sample.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosestConstraint {
    pub kind: ViolationKind,
    /// Σ (|value| − limit)/limit over this kind's violations.
    pub relative_total: f64,
    /// Its first failing sample (index, time) and that sample's violation of this kind.
    pub sample: usize,
    pub t: f64,
    pub first: Violation,
}

/// See [`ClosestConstraint`]; `None` where nothing fails.
pub fn closest_constraint(violations: &[Vec<Violation>], times: &[f64]) -> Option<ClosestConstraint> {
    let mut best: Option<ClosestConstraint> = None;
    for kind in [
        ViolationKind::Reach,
        ViolationKind::Orientation,
        ViolationKind::Velocity,
        ViolationKind::Effort,
        ViolationKind::Collision,
        ViolationKind::BaseRegion,
    ] {
        let mut this: Option<ClosestConstraint> = None;
        for (i, vs) in violations.iter().enumerate() {
            for v in vs.iter().filter(|v| v.kind == kind) {
                let c = this.get_or_insert(ClosestConstraint {
                    kind,
                    relative_total: 0.0,
                    sample: i,
                    t: times[i],
                    first: v.clone(),
                });
                c.relative_total += v.relative_excess();
            }
        }
        if let Some(c) = this {
            if best.as_ref().is_none_or(|b| c.relative_total < b.relative_total) {
                best = Some(c);
            }
        }
    }
    best
}

/// No placement inside the bounds meets every constraint: where the feasibility search got closest, and
/// what fails there.
#[derive(Debug, Clone, PartialEq)]
pub struct InfeasibleEverywhere {
    /// The point of least violation the search evaluated.
    pub placement: Placement,
    pub s_e: f64,
    /// Present with an orientation requirement.
    pub s_o: Option<f64>,
    /// Present where the job asks for the limit.
    pub s_v: Option<f64>,
    pub s_t: Option<f64>,
    /// Present where the job's cell counts them.
    pub s_c: Option<f64>,
    pub s_b: Option<f64>,
    /// `None` only where nothing could be said (no sample violates anything there, e.g. a non-finite
    /// objective).
    pub closest: Option<ClosestConstraint>,
}

impl std::fmt::Display for InfeasibleEverywhere {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let x: [f64; 4] = self.placement.into();
        write!(
            f,
            "no placement inside the bounds meets every constraint; the feasibility search got closest at \
             (β, δx, δy, δz) = ({:.4}, {:.4}, {:.4}, {:.4}), where s_E = {:.6} m",
            x[0], x[1], x[2], x[3], self.s_e
        )?;
        if let Some(o) = self.s_o {
            write!(f, ", s_O = {o:.6} rad")?;
        }
        if let Some(v) = self.s_v {
            write!(f, ", s_V = {v:.6} rad/s")?;
        }
        if let Some(t) = self.s_t {
            write!(f, ", s_T = {t:.6} N·m")?;
        }
        if let Some(c) = self.s_c {
            write!(f, ", s_C = {c:.6} m")?;
        }
        if let Some(b) = self.s_b {
            write!(f, ", s_B = {b:.6} m")?;
        }
        if let Some(c) = &self.closest {
            write!(
                f,
                "; closest to being met: {} (Σ (|value| − limit)/limit = {:.3} over its failing samples, in \
                 {}); first failing sample there: {} (t = {:.4} s), {}",
                c.kind.name(),
                c.relative_total,
                c.kind.sum_name(),
                c.sample,
                c.t,
                c.first
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_ik_error_is_a_miss() {
        assert_eq!(miss(0.0009, 0.001), 0.0);
        assert_eq!(miss(0.001, 0.001), 0.001);
        assert_eq!(miss(0.5, 0.001), 0.5);
        assert_eq!(miss(f64::NAN, 0.001), f64::INFINITY);
        assert_eq!(miss(f64::INFINITY, 0.001), f64::INFINITY);
    }

    #[test]
    fn excess_is_the_part_beyond_the_limit_and_nan_is_infinite() {
        assert_eq!(excess(1.5, 2.0), 0.0);
        assert_eq!(excess(-2.0, 2.0), 0.0);
        assert_eq!(excess(2.5, 2.0), 0.5);
        assert_eq!(excess(-3.0, 2.0), 1.0);
        assert_eq!(excess(f64::NAN, 2.0), f64::INFINITY);
        assert_eq!(excess(f64::INFINITY, 2.0), f64::INFINITY);
        assert_eq!(excess(0.0, 0.0), 0.0);
    }

    fn v(kind: ViolationKind, joint: Option<usize>, value: f64, limit: f64) -> Violation {
        Violation {
            kind,
            joint,
            link: None,
            other: None,
            value,
            limit,
        }
    }

    #[test]
    fn the_summary_counts_samples_per_kind_and_finds_the_worst() {
        use ViolationKind::*;
        let list = vec![
            vec![],
            vec![v(Reach, None, 0.002, 0.001), v(JointLimit, Some(1), 2.5, 2.5)],
            vec![v(Velocity, Some(0), -3.0, 2.0), v(Velocity, Some(2), 2.2, 2.0)],
            vec![v(Effort, Some(1), 120.0, 100.0)],
        ];
        let s = summary(&list, &[0.0, 0.1, 0.2, 0.3]);
        assert_eq!(s.failing_samples, 3);
        assert_eq!(
            s.by_kind,
            ViolationCounts {
                reach: 1,
                joint_limit: 1,
                orientation: 0,
                velocity: 1,
                effort: 1,
                ..Default::default()
            }
        );
        // Reach 100 % beyond ε, velocity 50 %, effort 20 %: reach is the worst.
        let w = s.worst.unwrap();
        assert_eq!((w.sample, w.kind, w.t), (1, Reach, 0.1));
        assert!((w.relative_excess - 1.0).abs() < 1e-12);
        // Closest to being met: effort (0.2) before velocity (0.5 + 0.1) and reach (1.0).
        let c = closest_constraint(&list, &[0.0, 0.1, 0.2, 0.3]).unwrap();
        assert_eq!((c.kind, c.sample), (Effort, 3));
        assert!((c.relative_total - 0.2).abs() < 1e-12);
        assert!(closest_constraint(&[vec![], vec![]], &[0.0, 1.0]).is_none());
        assert_eq!(summary(&[vec![]], &[0.0]), ViolationSummary::default());
    }

    #[test]
    fn relative_excess_of_a_zero_limit_or_nan_is_infinite() {
        use ViolationKind::*;
        assert_eq!(v(Velocity, Some(0), 0.1, 0.0).relative_excess(), f64::INFINITY);
        assert_eq!(v(Reach, None, f64::NAN, 0.001).relative_excess(), f64::INFINITY);
        assert_eq!(v(Reach, None, f64::NAN, 0.001).excess(), f64::INFINITY);
        assert_eq!(v(JointLimit, Some(0), 1.0, 1.0).excess(), 0.0);
        assert_eq!(v(Effort, Some(0), -150.0, 100.0).excess(), 50.0);
    }
}
