//! The joint path of a placement: the IK at every placed sample (Eq. 7), warm-started along the path, from
//! an anchor's path for a probe, or, for the first sample, from more starts than q0.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::PlacementProblem;
use crate::domain::cell::{
    BINDS_WITHIN, CellMargins, CellScratch, ClearanceMargin, Closest, ClosestPair, collision_term,
};
use crate::domain::ik::{IkScratch, PoseSolution, PoseTarget, solve_pose, solve_position, tool_axis};
use crate::domain::kinematics::{
    Frame, Jacobian, JointTrig, ManipulabilityKind, axis_task_manipulability, link_frames, manipulability,
};
use crate::domain::robot::{Chain, MAX_JOINTS};
use crate::domain::spline::ClampedKnots;
use crate::domain::task::{Orientation, Placement, Required};
use crate::domain::violations::miss;

/// Per-thread scratch for [`PlacementProblem::evaluate`].
#[derive(Debug, Clone)]
pub struct Workspace {
    pub(super) n: usize,
    pub(super) samples: usize,
    /// Joint-major: q[j * samples + i] is joint j at sample i.
    pub(super) q: Vec<f64>,
    pub(super) qd: Vec<f64>,
    pub(super) qdd: Vec<f64>,
    pub(super) manip: Vec<f64>,
    pub(super) ik_error: Vec<f64>,
    /// The reached tool axis (world frame) and, with an orientation requirement, the angular miss (rad).
    pub(super) tool_axis: Vec<Vector3<f64>>,
    pub(super) angle_error: Vec<f64>,
    pub(super) targets: Vec<Vector3<f64>>,
    /// The position Jacobian's columns at each sample's IK solution, sample-major (position-only tasks):
    /// what a probe from this path predicts its first step with.
    pub(super) linear_jacobian: Vec<Vector3<f64>>,
    /// Joint trigonometry at each sample's IK solution, reused by the torques.
    pub(super) trig: Vec<JointTrig>,
    /// The joint splines' equations at the task's knots, factored once.
    pub(super) spline: ClampedKnots,
    /// With a cell: d_i per sample (+∞ where a search measured nothing closer than the clearance) and
    /// the pair it was measured between, the obstacles' and parts' poses, and s_B of the placement.
    pub(super) clearance: Vec<f64>,
    pub(super) closest: Vec<Closest>,
    pub(super) cell: Option<CellScratch>,
    pub(super) frames: [Frame; MAX_JOINTS + 1],
    pub(super) s_b: f64,
    /// Set by whoever asked for a report it no longer waits for: the path's IK stops at the next sample
    /// ([`PlacementProblem::evaluate_detailed_until`]). Never set for a search.
    pub(super) stop: Option<Arc<AtomicBool>>,
}

impl Workspace {
    /// The manipulability at each sample of the path evaluated last (the kind f1 takes the least of).
    pub fn manipulability(&self) -> &[f64] {
        &self.manip[..self.samples]
    }

    pub fn new(problem: &PlacementProblem) -> Self {
        let (n, s) = (problem.chain.dof(), problem.task.len());
        Workspace {
            n,
            samples: s,
            q: vec![0.0; n * s],
            qd: vec![0.0; n * s],
            qdd: vec![0.0; n * s],
            manip: vec![0.0; s],
            ik_error: vec![0.0; s],
            tool_axis: vec![Vector3::zeros(); s],
            angle_error: vec![0.0; s],
            targets: vec![Vector3::zeros(); s],
            linear_jacobian: vec![Vector3::zeros(); n * s],
            trig: vec![JointTrig::new(); s],
            spline: ClampedKnots::new(&problem.task.times),
            clearance: vec![f64::INFINITY; s],
            closest: vec![Closest::None; s],
            cell: problem.cell.as_deref().map(CellScratch::new),
            frames: [Frame::identity(); MAX_JOINTS + 1],
            s_b: 0.0,
            stop: None,
        }
    }

    /// Was the evaluation using this workspace told to stop?
    #[inline]
    pub(super) fn stopped(&self) -> bool {
        self.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed))
    }

    /// The joint solution at sample `i` of the path this workspace last solved.
    #[inline]
    fn start_at(&self, i: usize, q: &mut [f64]) {
        for (j, qj) in q.iter_mut().enumerate() {
            *qj = self.q[j * self.samples + i];
        }
    }

    /// The joint solution at sample `i` of the position-only path this workspace last solved, moved by
    /// the least-norm first-order step toward `target`, Jvᵀ(Jv·Jvᵀ)⁻¹·(target − its target): a probe
    /// 1e-6 of the box away then starts within about (1e-6)² of its solution, below the IK tolerance, and
    /// its IK takes no step at all (the step is the one the IK's first Gauss–Newton iteration would take,
    /// with the anchor's Jacobian).
    #[inline]
    fn predict_at(&self, i: usize, target: &Vector3<f64>, q: &mut [f64]) {
        self.start_at(i, q);
        let n = q.len();
        let columns = &self.linear_jacobian[i * n..(i + 1) * n];
        let mut gram = nalgebra::Matrix3::zeros();
        for c in columns {
            gram += c * c.transpose();
        }
        let Some(chol) = gram.cholesky() else {
            return;
        };
        let y = chol.solve(&(target - self.targets[i]));
        for (qj, c) in q.iter_mut().zip(columns) {
            *qj += c.dot(&y);
        }
    }
}

/// Rz(β) of a placement, as the matrix its points are turned by and as the quaternion its rotations are
/// turned by (Eq. 6).
#[derive(Debug, Clone, Copy)]
pub(super) struct Turns {
    rot: Matrix3<f64>,
    turn: UnitQuaternion<f64>,
}

impl Turns {
    #[inline]
    pub(super) fn of(x: &Placement) -> Turns {
        Turns {
            rot: x.rotation(),
            turn: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), x.beta),
        }
    }

    /// What sample `i` requires of the tool's orientation in the world frame: the task's axis (already
    /// interpolated per sample) or rotation there, turned like the points. The pose IK solves for it and
    /// a report gives its axis, so both see the same requirement.
    #[inline]
    pub(super) fn required(&self, o: &Orientation, i: usize) -> PoseTarget {
        match &o.required {
            Required::Axes(a) => PoseTarget::Axis(self.rot * a[i]),
            Required::Rotations(r) => PoseTarget::Rotation(self.turn * r[i]),
        }
    }
}

/// How many times the sample density [`PlacementProblem::clearance_between_samples`] checks an optimum's
/// path at: 8 points per interval, the samples among them.
pub const BETWEEN_SAMPLES: usize = 8;

/// The first sample of a path that misses its target (see [`PlacementProblem::evaluate_until_miss`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Miss {
    /// Index of the sample.
    pub sample: usize,
    /// Its contribution to s_E (m; 0 where only its orientation misses): a lower bound of the path's s_E.
    pub reach: f64,
    /// Its contribution to s_O (rad; 0 without an orientation requirement): a lower bound of the path's s_O.
    pub orientation: f64,
    /// Its contribution to s_C (m; 0 without a cell), at least the clearance less the distance of the
    /// first colliding pair found (0 where they touch or penetrate): a lower bound of the path's s_C.
    pub collision: f64,
    /// s_B of the placement (m; 0 without a base region); a placement whose base stands outside its
    /// region misses at sample 0 before any IK.
    pub base: f64,
}

impl Miss {
    /// Its contribution to the violation s_E + s_O + s_C + s_B (> 0): a lower bound of the whole path's
    /// violation.
    #[inline]
    pub fn violation(&self) -> f64 {
        self.reach + self.orientation + self.collision + self.base
    }
}

/// How many more starts the first sample's IK tries, in order, where it does not reach its target (within
/// ε, and the required orientation within its tolerance) from q0 and the target is within the arm's
/// reach: the first start that reaches begins the path, and where none does the miss from q0 stands
/// (beyond the paper, which starts from q0 alone; docs/method.md §9.13). Later samples start from their predecessor,
/// a few millimetres away, so wherever q0 reaches the first target the evaluation is the same
/// bit for bit.
///
/// From q0 a target far from the arm's posture is a global problem for a local IK: the SCARA of the
/// paper's experiments 1 and 2 drives both arm joints into their limits (±160°) on its way to a point
/// behind it and stops there, 0.3 m short, although the point and the whole path can be reached. Over the
/// 21,296 placements of the whole box (`tests/global_optimality.rs`'s grid) 474 of experiment 1's and 774
/// of experiment 2's (15 % and 19 % more than were feasible) were counted infeasible for that alone, and
/// 54 of experiment 3's (the Puma, 2.5 %); none is lost. Its value: [`docs/performance.md`, measurements behind tuned
/// constants](../../../docs/performance.md#measurements-behind-tuned-constants).
pub const FIRST_SAMPLE_STARTS: usize = 8;

/// Start `s` (1, 2, …) of the first sample's IK after q0: point `s` of the Halton sequence (bases 2, 3,
/// 5, …, one per joint) mapped onto the joints' limits ([−π, π] for a continuous joint): spread over the
/// joint space, deterministic, and the same for every placement.
pub fn first_sample_start(chain: &Chain, s: usize, q: &mut [f64]) {
    const BASES: [usize; MAX_JOINTS] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];
    for ((qj, link), &base) in q.iter_mut().zip(&chain.links).zip(&BASES) {
        let (lower, upper) = if link.lower.is_finite() && link.upper.is_finite() {
            (link.lower, link.upper)
        } else {
            (-std::f64::consts::PI, std::f64::consts::PI)
        };
        let (mut i, mut f, mut h) = (s, 1.0, 0.0);
        while i > 0 {
            f /= base as f64;
            h += f * (i % base) as f64;
            i /= base;
        }
        *qj = lower + (upper - lower) * h;
    }
}

impl PlacementProblem {
    /// IK at every placed sample, warm-started along the path (docs/method.md §4) or, with an `anchor`, from the
    /// anchor's solution at each sample ([`Self::evaluate_near`]); with `stop_at_miss`, only up to the
    /// first sample that misses (returned), leaving the later samples' buffers stale, as a workspace told
    /// to stop ([`Workspace::stopped`]) does.
    pub(super) fn solve_path(
        &self,
        x: &Placement,
        ws: &mut Workspace,
        anchor: Option<&Workspace>,
        stop_at_miss: bool,
    ) -> Option<Miss> {
        if let Some(m) = self.place_cell(x, ws, stop_at_miss) {
            return Some(m);
        }
        if self.task.orientation.is_some() {
            return self.solve_pose_path(x, ws, anchor, stop_at_miss);
        }
        let (n, s) = (ws.n, ws.samples);
        let rot = x.rotation();
        let mut q = self.q0;
        let mut trig = JointTrig::new();
        let mut scratch = IkScratch::new();
        for i in 0..s {
            if ws.stopped() {
                break;
            }
            let target = rot * self.task.points[i] + x.delta;
            if let Some(a) = anchor {
                a.predict_at(i, &target, &mut q[..n]);
            }
            ws.targets[i] = target;
            let mut sol = solve_position(&self.chain, &target, &mut q[..n], &self.ik, &mut trig, &mut scratch);
            if i == 0 && anchor.is_none() && miss(sol.error, self.epsilon) > 0.0 && self.within_reach(&target) {
                let found = self.first_sample_elsewhere(
                    |q, trig, scratch| solve_position(&self.chain, &target, q, &self.ik, trig, scratch),
                    |sol| miss(sol.error, self.epsilon) == 0.0,
                );
                if let Some(found) = found {
                    (q, trig, scratch, sol) = found;
                }
            }
            ws.linear_jacobian[i * n..(i + 1) * n].copy_from_slice(&scratch.jacobian.linear[..n]);
            ws.trig[i] = trig;
            for j in 0..n {
                ws.q[j * s + i] = q[j];
            }
            ws.manip[i] = manipulability(&scratch.jacobian, self.manipulability);
            ws.ik_error[i] = sol.error;
            if stop_at_miss {
                let reach = miss(sol.error, self.epsilon);
                if reach > 0.0 {
                    return Some(Miss {
                        sample: i,
                        reach,
                        orientation: 0.0,
                        collision: 0.0,
                        base: 0.0,
                    });
                }
            }
            if let Some(m) = self.check_clearance(i, &q[..n], ws, stop_at_miss) {
                return Some(m);
            }
        }
        None
    }

    /// With a cell: s_B of the placement (a miss at sample 0 where the search stops at one and the base
    /// stands outside its region), and the obstacles placed with the task (Eq. 6).
    #[inline]
    fn place_cell(&self, x: &Placement, ws: &mut Workspace, stop_at_miss: bool) -> Option<Miss> {
        let (Some(cell), Some(scratch)) = (&self.cell, &mut ws.cell) else {
            return None;
        };
        if cell.base_region.is_some() {
            ws.s_b = self.base_outside(x);
            if stop_at_miss && ws.s_b > 0.0 {
                return Some(Miss {
                    sample: 0,
                    reach: 0.0,
                    orientation: 0.0,
                    collision: 0.0,
                    base: ws.s_b,
                });
            }
        }
        cell.place(x, scratch);
        None
    }

    /// With a cell that checks distances, after a full evaluation in `ws`: the least signed distance over
    /// the checked pairs at [`BETWEEN_SAMPLES`] times the sample density, the joint splines (Eqs. 11–12)
    /// giving the configurations between samples, and the pair it was measured between.
    pub fn clearance_between_samples(&self, ws: &mut Workspace) -> Option<(f64, ClosestPair)> {
        let (Some(cell), Some(scratch)) = (&self.cell, &mut ws.cell) else {
            return None;
        };
        if !cell.checks_distance() {
            return None;
        }
        let (n, s) = (ws.n, ws.samples);
        let t = &self.task.times;
        // The last sample as the full evaluation measured it; the others come first in their intervals.
        let mut best = (ws.clearance[s - 1], ws.closest[s - 1]);
        let mut q = [0.0; MAX_JOINTS];
        let mut trig = JointTrig::new();
        for i in 0..s - 1 {
            let h = t[i + 1] - t[i];
            for step in 0..BETWEEN_SAMPLES {
                let u = step as f64 / BETWEEN_SAMPLES as f64;
                // The cubic between two knots from its values and slopes there (Hermite form).
                let (h00, h10) = (2.0 * u * u * u - 3.0 * u * u + 1.0, u * u * u - 2.0 * u * u + u);
                let (h01, h11) = (-2.0 * u * u * u + 3.0 * u * u, u * u * u - u * u);
                for (j, qj) in q[..n].iter_mut().enumerate() {
                    let (a, b) = (j * s + i, j * s + i + 1);
                    *qj = h00 * ws.q[a] + h10 * h * ws.qd[a] + h01 * ws.q[b] + h11 * h * ws.qd[b];
                }
                link_frames(&self.chain, &q[..n], &mut trig, &mut ws.frames);
                let (d, c) = cell.sample(&ws.frames[..=n], scratch, false);
                if d < best.0 {
                    best = (d, c);
                }
            }
        }
        cell.describe(best.1, best.0).map(|c| (best.0, c))
    }

    /// With a cell, after a full evaluation of `x` in `ws` (before any other use of it): how far `x` is
    /// from each cell constraint's limit, and which bind it.
    pub fn cell_margins(&self, x: &Placement, ws: &Workspace) -> Option<CellMargins> {
        let cell = self.cell.as_ref()?;
        let clearance = cell.checks_distance().then_some(()).and_then(|()| {
            let (i, d) = ws.clearance[..ws.samples]
                .iter()
                .copied()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            let pair = cell.describe(ws.closest[i], d)?;
            Some(ClearanceMargin {
                margin: d - cell.clearance,
                sample: i,
                link: pair.link,
                other: pair.other,
            })
        });
        let base_region = cell.base_region.as_ref().map(|r| {
            let b = x.base_pose_from(self.chain.base.as_ref()).translation;
            r.inside(b)
        });
        let mut binding = Vec::new();
        if clearance.as_ref().is_some_and(|c| c.margin <= BINDS_WITHIN) {
            binding.push("clearance".to_string());
        }
        if base_region.is_some_and(|m| m <= BINDS_WITHIN) {
            binding.push("base_region".to_string());
        }
        Some(CellMargins {
            clearance,
            base_region,
            binding,
        })
    }

    /// With a cell that checks distances: d_i of sample `i` at its joints `q` (ws.trig[i] their
    /// trigonometry), and where the search stops at a miss, the miss of a colliding sample.
    #[inline]
    fn check_clearance(&self, i: usize, q: &[f64], ws: &mut Workspace, stop_at_miss: bool) -> Option<Miss> {
        let (Some(cell), Some(scratch)) = (&self.cell, &mut ws.cell) else {
            return None;
        };
        if !cell.checks_distance() {
            return None;
        }
        link_frames(&self.chain, q, &mut ws.trig[i], &mut ws.frames);
        let (d, closest) = cell.sample(&ws.frames[..=q.len()], scratch, stop_at_miss);
        ws.clearance[i] = d;
        ws.closest[i] = closest;
        let collision = collision_term(d, cell.clearance);
        (stop_at_miss && collision > 0.0).then_some(Miss {
            sample: i,
            reach: 0.0,
            orientation: 0.0,
            collision,
            base: 0.0,
        })
    }

    /// [`Self::solve_path`] for a task with an orientation requirement: the pose IK at every sample, the
    /// required axis or rotation turned by Rz(β) like the points (Eq. 6).
    fn solve_pose_path(
        &self,
        x: &Placement,
        ws: &mut Workspace,
        anchor: Option<&Workspace>,
        stop_at_miss: bool,
    ) -> Option<Miss> {
        let (n, s) = (ws.n, ws.samples);
        let o = self
            .task
            .orientation
            .as_ref()
            .expect("called with an orientation requirement");
        // Angular rows in units of the tolerance, like the position rows in units of ε (ik::solve_pose).
        let weight = self.epsilon / o.tolerance;
        let turns = Turns::of(x);
        let rot = turns.rot;
        let mut q = self.q0;
        let mut trig = JointTrig::new();
        let mut scratch = IkScratch::new();
        for i in 0..s {
            if ws.stopped() {
                break;
            }
            let target = rot * self.task.points[i] + x.delta;
            if let Some(a) = anchor {
                a.start_at(i, &mut q[..n]);
            }
            ws.targets[i] = target;
            let required = turns.required(o, i);
            let mut sol = solve_pose(
                &self.chain,
                &target,
                &required,
                weight,
                &mut q[..n],
                &self.ik,
                &mut trig,
                &mut scratch,
            );
            let reached =
                |sol: &PoseSolution| miss(sol.error, self.epsilon) == 0.0 && miss(sol.angle, o.tolerance) == 0.0;
            if i == 0 && anchor.is_none() && !reached(&sol) && self.within_reach(&target) {
                let found = self.first_sample_elsewhere(
                    |q, trig, scratch| solve_pose(&self.chain, &target, &required, weight, q, &self.ik, trig, scratch),
                    reached,
                );
                if let Some(found) = found {
                    (q, trig, scratch, sol) = found;
                }
            }
            ws.trig[i] = trig;
            for j in 0..n {
                ws.q[j * s + i] = q[j];
            }
            let axis = tool_axis(&self.chain, scratch.pose());
            ws.manip[i] = self.pose_task_manipulability(&scratch.jacobian, &axis, &required);
            ws.ik_error[i] = sol.error;
            ws.angle_error[i] = sol.angle;
            ws.tool_axis[i] = axis;
            if stop_at_miss {
                let (reach, orientation) = (miss(sol.error, self.epsilon), miss(sol.angle, o.tolerance));
                if reach > 0.0 || orientation > 0.0 {
                    return Some(Miss {
                        sample: i,
                        reach,
                        orientation,
                        collision: 0.0,
                        base: 0.0,
                    });
                }
            }
            if let Some(m) = self.check_clearance(i, &q[..n], ws, stop_at_miss) {
                return Some(m);
            }
        }
        None
    }

    /// The first sample's IK from the starts after q0 ([`FIRST_SAMPLE_STARTS`], beyond docs/method.md §4): the
    /// joints, trigonometry, scratch and outcome of the first start whose outcome `reached`, if any.
    fn first_sample_elsewhere<S>(
        &self,
        mut solve: impl FnMut(&mut [f64], &mut JointTrig, &mut IkScratch) -> S,
        reached: impl Fn(&S) -> bool,
    ) -> Option<([f64; MAX_JOINTS], JointTrig, IkScratch, S)> {
        let n = self.chain.dof();
        (1..=FIRST_SAMPLE_STARTS).find_map(|s| {
            let (mut q, mut trig, mut scratch) = ([0.0; MAX_JOINTS], JointTrig::new(), IkScratch::new());
            first_sample_start(&self.chain, s, &mut q[..n]);
            let sol = solve(&mut q[..n], &mut trig, &mut scratch);
            reached(&sol).then_some((q, trig, scratch, sol))
        })
    }

    /// Whether `target` may be reachable at all: within ε of the ball of [`Chain::reach`] about frame 0's
    /// origin. Beyond it no start of the IK can reach it, so the first sample tries no other start there.
    /// The ball is loose (for the SCARA, whose quill only reaches down, a target above the arm is inside
    /// it), so many infeasible placements still try all the starts.
    #[inline]
    fn within_reach(&self, target: &Vector3<f64>) -> bool {
        (target - self.chain.base_frame.pos).norm() <= self.chain.reach() + self.epsilon
    }

    /// f1's measure at one sample of a task with an orientation requirement: `task` is
    /// sqrt(det(Jt·Jtᵀ)) of the task's rows (5 for an axis, 6 for a full rotation).
    #[inline]
    fn pose_task_manipulability(&self, j: &Jacobian, axis: &Vector3<f64>, required: &PoseTarget) -> f64 {
        match (self.manipulability, required) {
            (ManipulabilityKind::Task, PoseTarget::Axis(_)) => axis_task_manipulability(j, axis),
            (ManipulabilityKind::Task, PoseTarget::Rotation(_)) => manipulability(j, ManipulabilityKind::Full),
            (kind, _) => manipulability(j, kind),
        }
    }
}
