//! One evaluation of a placement: IK along the path, the joint trajectories, the torques, and the paper's
//! objectives f1 (Eq. 2), f2 (Eq. 4), s_E (Eq. 8), f3 (Eq. 10) and f4 (Eq. 15); with a tool-orientation
//! requirement (beyond the paper) the pose IK and the orientation constraint's sum s_O.
//!
//! [`PlacementProblem`] is immutable and shared by all threads; each thread owns a [`Workspace`] sized
//! once, after which [`PlacementProblem::evaluate`] allocates nothing.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::dynamics::{DynamicsModel, inverse_dynamics_trig};
use super::ik::{IkOptions, IkScratch, PoseSolution, PoseTarget, solve_pose, solve_position, tool_axis};
use super::kinematics::{Jacobian, JointTrig, ManipulabilityKind, axis_task_manipulability, forward, manipulability};
use super::robot::{Chain, MAX_JOINTS};
use super::spline::{ClampedKnots, TaskSpline, clamped_knot_derivatives};
use super::task::{Placement, Required, Task};
use super::violations::{RateLimits, excess};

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
}

/// Per-thread scratch for [`PlacementProblem::evaluate`].
#[derive(Debug, Clone)]
pub struct Workspace {
    n: usize,
    samples: usize,
    /// Joint-major: q[j * samples + i] is joint j at sample i.
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    manip: Vec<f64>,
    ik_error: Vec<f64>,
    /// The reached tool axis (world frame) and, with an orientation requirement, the angular miss (rad).
    tool_axis: Vec<Vector3<f64>>,
    angle_error: Vec<f64>,
    targets: Vec<Vector3<f64>>,
    /// The position Jacobian's columns at each sample's IK solution, sample-major (position-only tasks):
    /// what a probe from this path predicts its first step with.
    linear_jacobian: Vec<Vector3<f64>>,
    /// Joint trigonometry at each sample's IK solution, reused by the torques.
    trig: Vec<JointTrig>,
    /// The joint splines' equations at the task's knots, factored once.
    spline: ClampedKnots,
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
        }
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

/// The objectives of one placement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Minimal manipulability along the path (Eq. 2; METHOD §6).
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
    /// s_E = s_O = s_V = s_T = 0: the robot follows the whole path within ε, the required orientation
    /// within its tolerance, and the joint limits the job counts.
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
    /// The constraint violation the optimiser drives to zero, s_E + s_O + s_V + s_T: zero iff the
    /// placement is feasible (s_E alone for the paper's tasks, bit for bit, the others being 0). It adds
    /// metres to radians, rad/s and N·m; with the default infinite penalty only whether it is zero
    /// matters (and, in the feasibility search for a reference, that it decreases toward zero).
    #[inline]
    pub fn violation(&self) -> f64 {
        self.s_e + self.s_o + self.s_v + self.s_t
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
    /// The angular miss (rad) of a task with an orientation requirement: between the reached and the
    /// required tool axis, or the rotation angle between the reached and the required tool frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation_error: Option<f64>,
}

/// The first sample of a path that misses its target (see [`PlacementProblem::evaluate_until_miss`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Miss {
    /// Index of the sample.
    pub sample: usize,
    /// Its contribution to s_E (m; 0 where only its orientation misses): a lower bound of the path's s_E.
    pub reach: f64,
    /// Its contribution to s_O (rad; 0 without an orientation requirement): a lower bound of the path's s_O.
    pub orientation: f64,
}

impl Miss {
    /// Its contribution to the violation s_E + s_O (> 0): a lower bound of the whole path's violation.
    #[inline]
    pub fn violation(&self) -> f64 {
        self.reach + self.orientation
    }
}

/// How many more starts the first sample's IK tries, in order, where it does not reach its target (within
/// ε, and the required orientation within its tolerance) from q0 and the target is within the arm's
/// reach: the first start that reaches begins the path, and where none does the miss from q0 stands
/// (beyond METHOD §4, which starts from q0 alone; issue 12). Later samples start from their predecessor,
/// a few millimetres away, as before, so wherever q0 reaches the first target the evaluation is the same
/// bit for bit.
///
/// From q0 a target far from the arm's posture is a global problem for a local IK: the SCARA of the
/// paper's experiments 1 and 2 drives both arm joints into their limits (±160°) on its way to a point
/// behind it and stops there, 0.3 m short, although the point and the whole path can be reached. Over the
/// 21,296 placements of the whole box (`tests/global_optimality.rs`'s grid) 474 of experiment 1's and 774
/// of experiment 2's (15 % and 19 % more than were feasible) were counted infeasible for that alone, and
/// 54 of experiment 3's (the Puma, 2.5 %); none is lost. Eight is not tuned: it is the count those figures
/// were measured with.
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

impl PlacementProblem {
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
    /// finite-difference probe needs (issue 12). For a position-only task the start is moved by the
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
        self.solve_path(x, ws, None, false);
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
        let col = |v: &[f64], i: usize| (0..n).map(|j| v[j * s + i]).collect::<Vec<_>>();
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
                orientation_error: self.task.orientation.as_ref().map(|_| ws.angle_error[i]),
            })
            .collect();
        (eval, details)
    }

    /// IK at every placed sample, warm-started along the path (METHOD §4) or, with an `anchor`, from the
    /// anchor's solution at each sample ([`Self::evaluate_near`]); with `stop_at_miss`, only up to the
    /// first sample that misses (returned), leaving the later samples' buffers stale.
    fn solve_path(
        &self,
        x: &Placement,
        ws: &mut Workspace,
        anchor: Option<&Workspace>,
        stop_at_miss: bool,
    ) -> Option<Miss> {
        if self.task.orientation.is_some() {
            return self.solve_pose_path(x, ws, anchor, stop_at_miss);
        }
        let (n, s) = (ws.n, ws.samples);
        let rot = x.rotation();
        let mut q = self.q0;
        let mut trig = JointTrig::new();
        let mut scratch = IkScratch::new();
        for i in 0..s {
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
                    });
                }
            }
        }
        None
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
        let rot = x.rotation();
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), x.beta);
        let mut q = self.q0;
        let mut trig = JointTrig::new();
        let mut scratch = IkScratch::new();
        for i in 0..s {
            let target = rot * self.task.points[i] + x.delta;
            if let Some(a) = anchor {
                a.start_at(i, &mut q[..n]);
            }
            ws.targets[i] = target;
            let required = match &o.required {
                Required::Axes(a) => PoseTarget::Axis(rot * a[i]),
                Required::Rotations(r) => PoseTarget::Rotation(turn * r[i]),
            };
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
                    });
                }
            }
        }
        None
    }

    /// The first sample's IK from the starts after q0 ([`FIRST_SAMPLE_STARTS`], beyond METHOD §4): the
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

    /// Joint splines (Eqs. 11–12), torques (Eq. 3) and the objectives from a solved path.
    fn objectives(&self, ws: &mut Workspace, mut on_sample: impl FnMut(usize, &[f64; MAX_JOINTS], f64)) -> Evaluation {
        let (n, s) = (ws.n, ws.samples);
        let t = &self.task.times;
        let mut s_e = 0.0;
        let mut s_o = 0.0;
        let mut f1 = f64::INFINITY;
        for i in 0..s {
            s_e += miss(ws.ik_error[i], self.epsilon);
            f1 = f1.min(ws.manip[i]);
        }
        if let Some(o) = &self.task.orientation {
            for i in 0..s {
                s_o += miss(ws.angle_error[i], o.tolerance);
            }
        }
        for j in 0..n {
            let r = j * s..(j + 1) * s;
            clamped_knot_derivatives(t, &ws.q[r.clone()], &ws.spline, &mut ws.qd[r.clone()], &mut ws.qdd[r]);
        }
        let (mut q, mut qd, mut qdd) = ([0.0; MAX_JOINTS], [0.0; MAX_JOINTS], [0.0; MAX_JOINTS]);
        let mut f2 = 0.0;
        let (mut s_v, mut s_t) = (0.0, 0.0);
        let mut prev_power = 0.0;
        for i in 0..s {
            for j in 0..n {
                q[j] = ws.q[j * s + i];
                qd[j] = ws.qd[j * s + i];
                qdd[j] = ws.qdd[j * s + i];
            }
            let tau = inverse_dynamics_trig(
                &self.chain,
                &q[..n],
                &qd[..n],
                &qdd[..n],
                self.dynamics,
                &mut ws.trig[i],
            );
            // The integrand of Eq. 4: Σ_j (τ_j·q̇_j)².
            let power: f64 = (0..n).map(|j| (tau[j] * qd[j]) * (tau[j] * qd[j])).sum();
            if i > 0 {
                f2 += 0.5 * (t[i] - t[i - 1]) * (power + prev_power);
            }
            prev_power = power;
            // The joint limits the job counts (skipped entirely where it counts none, as in the paper).
            if let Some(v) = &self.limits.velocity {
                for j in 0..n {
                    s_v += excess(qd[j], v[j]);
                }
            }
            if let Some(e) = &self.limits.effort {
                for j in 0..n {
                    s_t += excess(tau[j], e[j]);
                }
            }
            on_sample(i, &tau, power);
        }
        Evaluation {
            f1,
            f2,
            s_e,
            s_o,
            s_v,
            s_t,
            feasible: s_e == 0.0 && s_o == 0.0 && s_v == 0.0 && s_t == 0.0,
        }
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_nan_ik_error_is_a_miss() {
        assert_eq!(miss(0.0009, 0.001), 0.0);
        assert_eq!(miss(0.001, 0.001), 0.001);
        assert_eq!(miss(0.5, 0.001), 0.5);
        assert_eq!(miss(f64::NAN, 0.001), f64::INFINITY);
        assert_eq!(miss(f64::INFINITY, 0.001), f64::INFINITY);
    }

    use super::*;
    use crate::domain::spec::JobSpec;
    use rayon::prelude::*;

    fn experiment(text: &str, samples: usize, spline: TaskSpline) -> PlacementProblem {
        let mut job = JobSpec::from_json(text).unwrap();
        job.task.samples = Some(samples);
        job.task.spline = spline;
        job.problem().unwrap()
    }

    const EXP3: &str = include_str!("../../examples/experiment3.json");

    fn at_initial(p: &PlacementProblem) -> Evaluation {
        p.evaluate(&Placement::default(), &mut Workspace::new(p))
    }

    #[test]
    fn the_first_sample_tries_other_starts_where_q0_stops_short() {
        // Experiment 2's SCARA at a placement behind it (found by the search): from q0 the first sample's
        // IK drives both arm joints into their limits and stops 0.3 m short, although the point, and the
        // whole path, can be reached. The evaluation is feasible, and that is checked on forward
        // kinematics of the joints it reports, not on the IK's own residuals.
        let p = JobSpec::from_json(include_str!("../../examples/experiment2.json"))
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
        // METHOD §1 and §5: f1⁰ = 0.0537 (paper: 0.053) and, with the paper's end conditions, f2 grows with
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
            include_str!("../../examples/experiment1.json"),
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
        let ur5e: serde_json::Value = serde_json::from_str(include_str!("../../examples/ur5e-glue-bead.json")).unwrap();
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
                include_str!("../../examples/experiment1.json").to_string(),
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
