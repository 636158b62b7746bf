//! One evaluation of a placement: IK along the path, the joint trajectories, the torques, and the paper's
//! objectives f1 (Eq. 2), f2 (Eq. 4), s_E (Eq. 8), f3 (Eq. 10) and f4 (Eq. 15); with a tool-orientation
//! requirement (beyond the paper) the pose IK and the orientation constraint's sum s_O.
//!
//! [`PlacementProblem`] is immutable and shared by all threads; each thread owns a [`Workspace`] sized
//! once, after which [`PlacementProblem::evaluate`] allocates nothing.
//!
//! The parts: `path` solves the IK along the placed path (the joint path, reused by probes and the
//! torques), `values` turns a solved path into the joint trajectories, torques and objectives, and
//! `diagnosis` says, for a person, what each sample of a placement violates.

mod diagnosis;
mod path;
mod values;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use serde::{Deserialize, Serialize};

use super::cell::{Cell, Closest, ClosestPair};
use super::dynamics::DynamicsModel;
use super::ik::{IkOptions, tool_axis};
use super::kinematics::{Frame, JointTrig, ManipulabilityKind, forward, link_frames};
use super::robot::{Chain, MAX_JOINTS};
use super::spline::TaskSpline;
use super::task::{Placement, Required, Task};
use super::violations::RateLimits;

use path::Turns;
pub use path::{BETWEEN_SAMPLES, FIRST_SAMPLE_STARTS, Miss, Workspace, first_sample_start};

/// Everything fixed about a placement problem: robot, task, tolerance and model options.
#[derive(Debug, Clone)]
pub struct PlacementProblem {
    pub chain: Chain,
    pub task: Task,
    /// IK tolerance ε of Eq. 7 (m).
    pub epsilon: f64,
    /// Start configuration of the first sample's IK.
    pub q0: [f64; MAX_JOINTS],
    pub dynamics: DynamicsModel,
    /// The manipulability measure f1 uses (resolved: the job's, or the default for its task).
    pub manipulability: ManipulabilityKind,
    /// How the task was interpolated, reported with results.
    pub spline: Option<TaskSpline>,
    pub ik: IkOptions,
    /// The joint speed and torque limits the job asks to count (beyond the paper; none by default).
    pub limits: RateLimits,
    /// The robot's own limits, for each kind every joint has one of, whether or not the job counts them:
    /// what a path's utilisation figures are measured against ([`crate::domain::solve::PathFigures`]).
    pub rated: RateLimits,
    /// The robot's cell: obstacles, clearance, base region (beyond the paper; none by default).
    pub cell: Option<Arc<Cell>>,
}

/// The objectives of one placement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Minimal manipulability along the path (Eq. 2; docs/method.md §6).
    pub f1: f64,
    /// Σ_j ∫ (τ_j·q̇_j)² dt, composite trapezoid over the samples (Eq. 4).
    pub f2: f64,
    /// Sum of the IK errors beyond ε (Eq. 8).
    pub s_e: f64,
    /// Sum of the angular misses (rad) of at least the orientation tolerance (beyond the paper; 0 for a
    /// task without an orientation requirement).
    pub s_o: f64,
    /// s_V = Σ_i Σ_j max(0, |q̇_j(t_i)| − v_j) where the job counts velocity limits, else 0 (not computed).
    pub s_v: f64,
    /// s_T = Σ_i Σ_j max(0, |τ_j(t_i)| − e_j) where the job counts effort limits, else 0 (not computed).
    pub s_t: f64,
    /// s_C = Σ_i max(0, clearance − d_i) over the samples where the job has a cell (docs/method.md §9.19),
    /// else 0.
    #[serde(default)]
    pub s_c: f64,
    /// s_B, the distance of the base outside the cell's base region, else 0.
    #[serde(default)]
    pub s_b: f64,
    /// s_E = s_O = s_V = s_T = s_C = s_B = 0: the robot follows the whole path within ε, the required
    /// orientation within its tolerance, and the joint limits the job counts, clear of its cell.
    pub feasible: bool,
}

/// The reference values f1⁰, f2⁰ that normalise Eq. 10.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    pub f1: f64,
    pub f2: f64,
}

impl Reference {
    /// f3 = k·f1⁰/f1 + (1 − k)·f2/f2⁰ (Eq. 10) of a path's f1 and f2, or of one sample's manipulability
    /// in place of f1: f3 is the largest of these pieces, one per sample, since f1 is their least
    /// manipulability (Eq. 2).
    #[inline]
    pub fn f3(&self, k: f64, f1: f64, f2: f64) -> f64 {
        let manip = if k == 0.0 { 0.0 } else { k * self.f1 / f1 };
        let power = if k == 1.0 { 0.0 } else { (1.0 - k) * f2 / self.f2 };
        manip + power
    }
}

impl Evaluation {
    /// The constraint violation the optimiser drives to zero, s_E + s_O + s_V + s_T + s_C + s_B: zero iff the
    /// placement is feasible (s_E alone for the paper's tasks, bit for bit, the others being 0). It adds
    /// metres to radians, rad/s and N·m; with the default infinite penalty only whether it is zero
    /// matters (and, in the feasibility search for a reference, that it decreases toward zero).
    #[inline]
    pub fn violation(&self) -> f64 {
        self.s_e + self.s_o + self.s_v + self.s_t + self.s_c + self.s_b
    }

    /// f3 = k·f1⁰/f1 + (1 − k)·f2/f2⁰ (Eq. 10). Infinite where f1 = 0 (a singular path) unless k = 0.
    #[inline]
    pub fn f3(&self, k: f64, r: &Reference) -> f64 {
        r.f3(k, self.f1, self.f2)
    }

    /// f4 = f1⁰/f1 + f2/f2⁰ (Eq. 15): 2 at the reference; compares optima across k.
    #[inline]
    pub fn f4(&self, r: &Reference) -> f64 {
        r.f1 / self.f1 + self.f2 / r.f2
    }
}

/// One sample of a detailed evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SampleDetail {
    pub t: f64,
    /// The placed target point (m).
    pub target: [f64; 3],
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
    pub tau: Vec<f64>,
    pub manipulability: f64,
    /// Distance from the reached tool point to the target (m).
    pub ik_error: f64,
    /// The reached tool axis, a unit vector in the world frame.
    pub tool_axis: [f64; 3],
    /// The tool axis a task with an orientation requirement asks for at this sample, a unit vector in
    /// the world frame (turned by the placement like the target): its `axis`, its `axes` interpolated
    /// along the great circle, or the z axis of its `rotations` slerped. The one the IK solved for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub required_axis: Option<[f64; 3]>,
    /// The angular miss (rad) of a task with an orientation requirement: between the reached and the
    /// required tool axis, or the rotation angle between the reached and the required tool frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation_error: Option<f64>,
    /// With a cell that checks distances: d_i, the least signed distance over the checked pairs (m,
    /// negative when they penetrate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clearance: Option<f64>,
    /// The pair d_i was measured between.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub closest: Option<ClosestPair>,
}

impl PlacementProblem {
    /// s_C and s_B of `e` as results report them: each present where the job's cell counts it (a cell
    /// that checks distances; a base region).
    pub fn cell_sums(&self, e: &Evaluation) -> (Option<f64>, Option<f64>) {
        match &self.cell {
            None => (None, None),
            Some(c) => (
                c.checks_distance().then_some(e.s_c),
                c.base_region.as_ref().map(|_| e.s_b),
            ),
        }
    }

    /// s_B of placement `x`: how far its base position (the equivalent base pose's translation, task
    /// frame) stands outside the cell's base region; 0 without one.
    #[inline]
    pub fn base_outside(&self, x: &Placement) -> f64 {
        match &self.cell {
            Some(c) if c.base_region.is_some() => {
                let b = x.base_pose_from(self.chain.base.as_ref()).translation;
                c.base_outside(&nalgebra::Vector3::from(b))
            }
            _ => 0.0,
        }
    }

    /// Evaluate a placement: allocation-free after the workspace is built, deterministic, and safe to call
    /// from many threads at once (each with its own workspace).
    pub fn evaluate(&self, x: &Placement, ws: &mut Workspace) -> Evaluation {
        self.solve_path(x, ws, None, false);
        self.objectives(ws, |_, _, _| {})
    }

    /// Evaluate a placement, stopping at the first sample that misses its target by ε or more: the
    /// placement is then infeasible whatever the rest of the path does (Eq. 8), which is all a search with
    /// an infinite penalty needs to know. A placement that reaches every sample gives exactly
    /// [`Self::evaluate`]'s evaluation, bit for bit (infeasible still where it breaks a joint limit the job
    /// counts); one that misses only its first [`Miss`], so that it costs the IK up to that sample rather
    /// than the whole path and the torques.
    pub fn evaluate_until_miss(&self, x: &Placement, ws: &mut Workspace) -> Result<Evaluation, Miss> {
        if let Some(m) = self.solve_path(x, ws, None, true) {
            return Err(m);
        }
        Ok(self.objectives(ws, |_, _, _| {}))
    }

    /// Whether the path `ws` solved last reached every target to the IK tolerance (and, with an
    /// orientation requirement, every required orientation to its angular tolerance), so that it can
    /// anchor [`Self::evaluate_near`]. A sample reached only within ε (against a joint limit, say) is not:
    /// where the IK stalls there depends on where it starts, so a probe started from the anchor's
    /// solution would not see the stall a full evaluation sees (measured: 1 to 2 % of the probes of random
    /// feasible placements of the paper's experiments, f2 off by up to 0.5 %, f1 at near-singular ones by
    /// more).
    ///
    /// Nor can a path whose IK is redundant (more joints move the tool than the task has rows: a 6-joint
    /// UR on a position-only task, any arm on an axis task with 6 joints or more). Its solution depends
    /// on where the IK starts (the minimum-norm steps keep the self-motion where it was), so a probe
    /// started from the anchor's joints misses how the full evaluation's joints drift along the
    /// self-motion with the placement, and its difference quotient is not the objective's derivative
    /// (measured: 0.7 % off for the UR5e glue bead). The Puma's wrist and the SCARA's last joint do not
    /// move the tool point (zero Jacobian columns), so their position tasks are not redundant.
    pub fn can_anchor(&self, ws: &Workspace) -> bool {
        let exact = ws.ik_error.iter().all(|&e| e <= self.ik.tolerance);
        exact
            && match &self.task.orientation {
                None => ws.linear_jacobian.chunks_exact(ws.n).all(|columns| {
                    let scale = columns.iter().map(|c| c.norm()).fold(0.0, f64::max);
                    columns.iter().filter(|c| c.norm() > 1e-9 * scale).count() <= 3
                }),
                Some(o) => {
                    let rows = match o.required {
                        Required::Axes(_) => 5,
                        Required::Rotations(_) => 6,
                    };
                    ws.n <= rows && ws.angle_error.iter().all(|&a| a <= self.ik.angle_tolerance)
                }
            }
    }

    /// [`Self::evaluate_until_miss`] for a placement `x` next to one whose whole path `anchor` holds
    /// solved (its last evaluation, feasible, [`Self::can_anchor`]): each sample's IK starts from the
    /// anchor's solution at that sample instead of the previous sample's, which is what a
    /// finite-difference probe needs (docs/method.md §9.12). For a position-only task the start is moved by the
    /// first-order step toward the probe's target, so the IK takes no step where the path's warm start
    /// takes three or four; with an orientation requirement the anchor's solution, 1e-6 of the box from the
    /// probe's, takes one. The IK stops at the same tolerance either way, so the evaluation agrees with
    /// [`Self::evaluate`]'s to that tolerance but not bit for bit: a search uses it for gradients only.
    pub fn evaluate_near(&self, x: &Placement, anchor: &Workspace, ws: &mut Workspace) -> Result<Evaluation, Miss> {
        if let Some(m) = self.solve_path(x, ws, Some(anchor), true) {
            return Err(m);
        }
        Ok(self.objectives(ws, |_, _, _| {}))
    }

    /// Evaluate a placement and return every sample's state.
    pub fn evaluate_detailed(&self, x: &Placement, ws: &mut Workspace) -> (Evaluation, Vec<SampleDetail>) {
        ws.stop = None;
        self.detailed(x, ws)
            .expect("a workspace without a stop flag is never stopped")
    }

    /// [`Self::evaluate_detailed`] for a caller that may stop waiting: once `stop` is set, the path's IK
    /// stops at its next sample and the evaluation ends there, `None`.
    pub fn evaluate_detailed_until(
        &self,
        x: &Placement,
        ws: &mut Workspace,
        stop: &Arc<AtomicBool>,
    ) -> Option<(Evaluation, Vec<SampleDetail>)> {
        ws.stop = Some(stop.clone());
        let r = self.detailed(x, ws);
        ws.stop = None;
        r
    }

    /// Where sample `i` of the path `ws` solved last (at placement `x`) has its closest pair closest: a
    /// point on the pair's `link`, then one on its `other` ([`ClosestPair`]), in the world frame. Found
    /// again from the sample's joints, for a report: the search only measures distances.
    pub fn closest_points(&self, x: &Placement, ws: &Workspace, i: usize) -> Option<[[f64; 3]; 2]> {
        let cell = self.cell.as_deref().filter(|c| c.checks_distance())?;
        let (n, s) = (ws.n, ws.samples);
        let q: Vec<f64> = (0..n).map(|j| ws.q[j * s + i]).collect();
        let mut frames = [Frame::identity(); MAX_JOINTS + 1];
        link_frames(&self.chain, &q, &mut JointTrig::new(), &mut frames);
        let closest = ws.closest[i];
        let [a, b] = cell.closest_points(&frames[..=n], x, closest)?;
        // `describe` names a self pair's second part as its `link`.
        Some(match closest {
            Closest::SelfPair(..) => [b, a],
            _ => [a, b],
        })
    }

    fn detailed(&self, x: &Placement, ws: &mut Workspace) -> Option<(Evaluation, Vec<SampleDetail>)> {
        self.solve_path(x, ws, None, false);
        if ws.stopped() {
            return None;
        }
        if self.task.orientation.is_none() {
            // The reached tool axes of a position-only path, for the report alone: the search never needs
            // them, so its IK loop does not compute them.
            let (n, s) = (ws.n, ws.samples);
            let mut q = [0.0; MAX_JOINTS];
            for i in 0..s {
                for j in 0..n {
                    q[j] = ws.q[j * s + i];
                }
                ws.tool_axis[i] = tool_axis(&self.chain, &forward(&self.chain, &q[..n]));
            }
        }
        let mut taus = vec![[0.0; MAX_JOINTS]; ws.samples];
        let eval = self.objectives(ws, |i, tau, _| taus[i] = *tau);
        let (n, s) = (ws.n, ws.samples);
        let cell = self.cell.as_deref().filter(|c| c.checks_distance());
        let col = |v: &[f64], i: usize| (0..n).map(|j| v[j * s + i]).collect::<Vec<_>>();
        let turns = Turns::of(x);
        let details = (0..s)
            .map(|i| SampleDetail {
                t: self.task.times[i],
                target: ws.targets[i].into(),
                q: col(&ws.q, i),
                qd: col(&ws.qd, i),
                qdd: col(&ws.qdd, i),
                tau: taus[i][..n].to_vec(),
                manipulability: ws.manip[i],
                ik_error: ws.ik_error[i],
                tool_axis: ws.tool_axis[i].into(),
                required_axis: self
                    .task
                    .orientation
                    .as_ref()
                    .map(|o| turns.required(o, i).axis().into()),
                orientation_error: self.task.orientation.as_ref().map(|_| ws.angle_error[i]),
                clearance: cell.map(|_| ws.clearance[i]),
                closest: cell.and_then(|c| c.describe(ws.closest[i], ws.clearance[i])),
            })
            .collect();
        Some((eval, details))
    }
}

#[cfg(test)]
mod tests {

    use super::*;
    use crate::domain::ik::{IkScratch, solve_position};
    use crate::domain::kinematics::JointTrig;
    use crate::domain::spec::JobSpec;
    use nalgebra::Vector3;
    use rayon::prelude::*;

    fn experiment(text: &str, samples: usize, spline: TaskSpline) -> PlacementProblem {
        let mut job = JobSpec::from_json(text).unwrap();
        job.task.samples = Some(samples);
        job.task.spline = spline;
        job.problem().unwrap()
    }

    const EXP3: &str = include_str!("../../../examples/experiment3.json");

    fn at_initial(p: &PlacementProblem) -> Evaluation {
        p.evaluate(&Placement::default(), &mut Workspace::new(p))
    }

    #[test]
    fn the_first_sample_tries_other_starts_where_q0_stops_short() {
        // Experiment 2's SCARA at a placement behind it (found by the search): from q0 the first sample's
        // IK drives both arm joints into their limits and stops 0.3 m short, although the point, and the
        // whole path, can be reached. The evaluation is feasible, and that is checked on forward
        // kinematics of the joints it reports, not on the IK's own residuals.
        let p = JobSpec::from_json(include_str!("../../../examples/experiment2.json"))
            .unwrap()
            .problem()
            .unwrap();
        let x = Placement::from([
            2.0980784040333074,
            -0.4257164345671996,
            -0.35104266439366183,
            0.09187901356127404,
        ]);
        let n = p.chain.dof();
        // The first target's IK from the start `q`, on its own.
        let first = |q: &mut [f64]| {
            let target = x.apply(&p.task.points[0]);
            solve_position(
                &p.chain,
                &target,
                q,
                &p.ik,
                &mut JointTrig::new(),
                &mut IkScratch::new(),
            )
        };
        let mut q = p.q0;
        let from_q0 = first(&mut q[..n]);
        assert!(from_q0.error > 0.1, "from q0: {}", from_q0.error);
        let (e, details) = p.evaluate_detailed(&x, &mut Workspace::new(&p));
        assert!(e.feasible && e.s_e == 0.0, "{e:?}");
        for (i, d) in details.iter().enumerate() {
            let reached = crate::domain::kinematics::tool_point(&p.chain, &d.q);
            assert!((reached - Vector3::from(d.target)).norm() < p.epsilon, "sample {i}");
            for (qj, l) in d.q.iter().zip(&p.chain.links) {
                assert!(*qj >= l.lower && *qj <= l.upper, "sample {i}");
            }
        }
        // The first start of the list that reaches the first target is the one the path starts from.
        let reaching = (1..=FIRST_SAMPLE_STARTS)
            .find_map(|s| {
                let mut start = [0.0; MAX_JOINTS];
                first_sample_start(&p.chain, s, &mut start[..n]);
                (first(&mut start[..n]).error < p.epsilon).then_some(start)
            })
            .unwrap();
        assert_eq!(details[0].q, reaching[..n]);
        // Evaluated again, bit for bit the same (a function of the placement alone).
        assert_eq!(p.evaluate(&x, &mut Workspace::new(&p)), e);
    }

    #[test]
    fn the_first_sample_starts_lie_within_the_limits_and_spread() {
        for name in ["scara", "puma560", "ur5e", "panda"] {
            let mut chain = crate::domain::robot::Robot::builtin(name).unwrap().validate().unwrap();
            // A continuous joint has no limits: its starts lie in [−π, π].
            chain.links[0].lower = f64::NEG_INFINITY;
            chain.links[0].upper = f64::INFINITY;
            let n = chain.dof();
            let starts: Vec<Vec<f64>> = (1..=FIRST_SAMPLE_STARTS)
                .map(|s| {
                    let mut q = vec![0.0; n];
                    first_sample_start(&chain, s, &mut q);
                    q
                })
                .collect();
            for q in &starts {
                assert!(q[0].abs() <= std::f64::consts::PI, "{name}: {q:?}");
                for (qj, l) in q.iter().zip(&chain.links).skip(1) {
                    assert!(*qj >= l.lower && *qj <= l.upper, "{name}: {q:?}");
                }
            }
            // Every joint takes FIRST_SAMPLE_STARTS different values, none at a limit; the first six (Halton
            // bases 2 to 13, the joints that place the tool point) in both halves of their range.
            for j in 0..n {
                let (lo, hi) = if j == 0 {
                    (-std::f64::consts::PI, std::f64::consts::PI)
                } else {
                    (chain.links[j].lower, chain.links[j].upper)
                };
                let mut v: Vec<f64> = starts.iter().map(|q| q[j]).collect();
                v.sort_by(f64::total_cmp);
                v.dedup();
                assert_eq!(v.len(), FIRST_SAMPLE_STARTS, "{name} joint {j}");
                assert!(v[0] > lo && v[v.len() - 1] < hi, "{name} joint {j}: {v:?}");
                let mid = 0.5 * (lo + hi);
                assert!(
                    j >= 6 || (v[0] < mid && v[v.len() - 1] > mid),
                    "{name} joint {j}: {v:?}"
                );
            }
        }
    }

    #[test]
    fn experiment3_reference_matches_the_independent_computation() {
        // docs/method.md §1 and §5: f1⁰ = 0.0537 (paper: 0.053) and, with the paper's end conditions, f2 grows with
        // N as 3.05e3, 3.16e3, 3.48e3, 4.11e3 for N = 27, 54, 108, 200 (measured independently).
        for (n, f2_want) in [(27, 3.05e3), (54, 3.16e3), (108, 3.48e3), (200, 4.11e3)] {
            let e = at_initial(&experiment(EXP3, n, TaskSpline::NotAKnot));
            assert!(e.feasible, "N={n}");
            assert!((e.f1 - 0.0537).abs() < 2e-4, "N={n}: f1 = {}", e.f1);
            assert!(
                (e.f2 - f2_want).abs() < 0.01 * f2_want,
                "N={n}: f2 = {} vs {f2_want}",
                e.f2
            );
        }
    }

    #[test]
    fn rest_to_rest_task_makes_f2_converge_with_n() {
        let f2 = |n| at_initial(&experiment(EXP3, n, TaskSpline::RestToRest)).f2;
        let (a, b, c) = (f2(200), f2(400), f2(1000));
        assert!((a - c).abs() < 0.01 * c && (b - c).abs() < 0.003 * c, "{a} {b} {c}");
        // …while the paper's definition does not converge.
        let g = |n| at_initial(&experiment(EXP3, n, TaskSpline::NotAKnot)).f2;
        assert!(g(1000) > 2.0 * g(200));
    }

    #[test]
    fn reference_gives_f3_one_and_f4_two() {
        let e = at_initial(&experiment(EXP3, 54, TaskSpline::NotAKnot));
        let r = Reference { f1: e.f1, f2: e.f2 };
        for k in [0.0, 0.3, 1.0] {
            assert!((e.f3(k, &r) - 1.0).abs() < 1e-15);
        }
        assert!((e.f4(&r) - 2.0).abs() < 1e-15);
    }

    #[test]
    fn a_task_out_of_reach_is_infeasible_with_its_error_sum() {
        let p = experiment(
            include_str!("../../../examples/experiment1.json"),
            27,
            TaskSpline::NotAKnot,
        );
        let mut ws = Workspace::new(&p);
        // 0.5 m further out puts the far samples beyond the SCARA's 0.7 m reach.
        let e = p.evaluate(&Placement::from([0.0, 0.5, 0.0, 0.0]), &mut ws);
        assert!(!e.feasible && e.s_e > 0.1 && e.s_e.is_finite());
        let (_, samples) = p.evaluate_detailed(&Placement::from([0.0, 0.5, 0.0, 0.0]), &mut ws);
        let sum: f64 = samples.iter().map(|s| s.ik_error).filter(|&x| x >= p.epsilon).sum();
        assert!((sum - e.s_e).abs() < 1e-12);
        assert!(samples.iter().all(|s| s.q.iter().chain(&s.tau).all(|v| v.is_finite())));
    }

    #[test]
    fn the_joint_trajectories_are_rest_to_rest_and_follow_the_path() {
        let p = experiment(EXP3, 54, TaskSpline::NotAKnot);
        let (e, samples) = p.evaluate_detailed(&Placement::from([0.2, 0.05, 0.1, 0.2]), &mut Workspace::new(&p));
        assert!(e.feasible);
        assert!(samples[0].qd.iter().chain(&samples[53].qd).all(|v| *v == 0.0));
        for s in &samples {
            let reached = crate::domain::kinematics::tool_point(&p.chain, &s.q);
            assert!((reached - Vector3::from(s.target)).norm() < p.epsilon);
        }
        let min_w = samples.iter().map(|s| s.manipulability).fold(f64::INFINITY, f64::min);
        assert_eq!(min_w, e.f1);
    }

    #[test]
    fn a_probe_from_the_anchor_path_agrees_with_the_full_evaluation() {
        // Forward-difference probes of feasible placements, one coordinate at a time, 1e-6 of the search
        // box away (the optimiser's step): started from the anchor's path (with the first-order step for a
        // position-only task), each must give the full evaluation's f1 and f2 to the IK tolerance, and the
        // same feasibility; their differences from the anchor, the gradient, must match a central
        // difference of the full evaluation 100 times wider. (An anchor whose path is not exactly solved
        // is never used: `can_anchor`.)
        let ur5e: serde_json::Value =
            serde_json::from_str(include_str!("../../../examples/ur5e-glue-bead.json")).unwrap();
        let with_orientation = |o: Option<serde_json::Value>| {
            let mut v = ur5e.clone();
            match o {
                Some(o) => v["task"]["orientation"] = o,
                None => drop(v["task"].as_object_mut().unwrap().remove("orientation")),
            }
            v.to_string()
        };
        let points = ur5e["task"]["points"].as_array().unwrap().len();
        // The tool frame turned half a turn about x (its axis pointing down), the same at every point.
        let down = serde_json::json!({"rotations": vec![[0.0, 1.0, 0.0, 0.0]; points], "tolerance_deg": 2.0});
        let ur5e_x = [0.3, 0.02, -0.03, 0.01];
        // (job, anchor placement, whether the task is not redundant for the arm)
        let cases = [
            (
                include_str!("../../../examples/experiment1.json").to_string(),
                [0.0, 0.0, 0.0, 0.0],
                true,
            ),
            (EXP3.to_string(), [0.2, 0.05, 0.1, 0.2], true),
            (with_orientation(Some(down)), ur5e_x, true),
            (with_orientation(None), ur5e_x, false),
            (
                with_orientation(Some(ur5e["task"]["orientation"].clone())),
                ur5e_x,
                false,
            ),
        ];
        let width = [2.0 * std::f64::consts::PI, 1.0, 1.0, 1.0];
        for (text, x, anchors) in cases {
            let p = JobSpec::from_json(&text).unwrap().problem().unwrap();
            let (mut anchor, mut ws) = (Workspace::new(&p), Workspace::new(&p));
            let base = Placement::from(x);
            let e0 = p.evaluate_until_miss(&base, &mut anchor).expect("a feasible anchor");
            assert_eq!(p.can_anchor(&anchor), anchors, "{}", p.chain.name);
            if !anchors {
                continue;
            }
            for i in 0..4 {
                let at = |h: f64| {
                    let mut y = x;
                    y[i] += h * width[i];
                    Placement::from(y)
                };
                let near = p.evaluate_near(&at(1e-6), &anchor, &mut ws).expect("a feasible probe");
                let full = p.evaluate(&at(1e-6), &mut ws);
                assert!(full.feasible, "{}: coordinate {i}", p.chain.name);
                for (a, b) in [(near.f1, full.f1), (near.f2, full.f2)] {
                    assert!(
                        (a - b).abs() <= 1e-8 * b.abs(),
                        "{}: coordinate {i}: {a} vs {b}",
                        p.chain.name
                    );
                }
                let (plus, minus) = (p.evaluate(&at(1e-4), &mut ws), p.evaluate(&at(-1e-4), &mut ws));
                for (d, fp, fm, f) in [
                    ((near.f2 - e0.f2) / 1e-6, plus.f2, minus.f2, e0.f2),
                    ((near.f1 - e0.f1) / 1e-6, plus.f1, minus.f1, e0.f1),
                ] {
                    // The forward difference's own error: its truncation, and the IK tolerance (1e-10
                    // relative) over the step (1e-6), 1e-4 of the value.
                    let central = (fp - fm) / 2e-4;
                    assert!(
                        (d - central).abs() <= 1e-3 * central.abs() + 1e-4 * f,
                        "{}: coordinate {i}: {d} vs {central}",
                        p.chain.name
                    );
                }
            }
        }
    }

    #[test]
    fn stopping_at_the_first_miss_decides_feasibility_as_the_full_path_does() {
        let p = experiment(EXP3, 54, TaskSpline::NotAKnot);
        let mut ws = Workspace::new(&p);
        let (mut feasible, mut infeasible) = (0, 0);
        for i in 0..81 {
            let f = |d: usize| ((i / 3usize.pow(d as u32)) % 3) as f64 - 1.0;
            let x = Placement::from([0.9 * f(0), 0.45 * f(1), 0.45 * f(2), 0.45 * f(3)]);
            let (full, samples) = p.evaluate_detailed(&x, &mut ws);
            match p.evaluate_until_miss(&x, &mut ws) {
                Ok(e) => {
                    feasible += 1;
                    assert!(full.feasible, "{x:?}");
                    assert_eq!(
                        [e.f1, e.f2, e.s_e].map(f64::to_bits),
                        [full.f1, full.f2, full.s_e].map(f64::to_bits)
                    );
                }
                Err(m) => {
                    infeasible += 1;
                    assert!(!full.feasible, "{x:?}");
                    // The first sample of the full path beyond ε, and its error, which bounds s_E below.
                    let first = samples
                        .iter()
                        .position(|s| s.ik_error >= p.epsilon || s.ik_error.is_nan())
                        .unwrap();
                    assert_eq!(m.sample, first);
                    assert_eq!(m.reach, samples[first].ik_error);
                    assert!(m.reach > 0.0 && m.reach <= full.s_e && m.orientation == 0.0);
                }
            }
        }
        assert!(
            feasible > 5 && infeasible > 5,
            "{feasible} feasible, {infeasible} infeasible"
        );
    }

    #[test]
    fn parallel_evaluation_is_bit_identical_to_serial() {
        let p = experiment(EXP3, 54, TaskSpline::NotAKnot);
        let xs: Vec<Placement> = (0..64)
            .map(|i| {
                let f = i as f64 / 64.0;
                Placement::from([f - 0.5, 0.3 * f - 0.1, 0.2 - 0.3 * f, 0.4 * f])
            })
            .collect();
        let mut ws = Workspace::new(&p);
        let serial: Vec<Evaluation> = xs.iter().map(|x| p.evaluate(x, &mut ws)).collect();
        let parallel: Vec<Evaluation> = xs
            .par_iter()
            .map_init(|| Workspace::new(&p), |ws, x| p.evaluate(x, ws))
            .collect();
        for (a, b) in serial.iter().zip(&parallel) {
            assert_eq!(a.f1.to_bits(), b.f1.to_bits());
            assert_eq!(a.f2.to_bits(), b.f2.to_bits());
            assert_eq!(a.s_e.to_bits(), b.s_e.to_bits());
        }
    }
}
