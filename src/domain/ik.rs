//! Position-only numerical inverse kinematics (docs/method.md §4, Eqs. 7–8).
//!
//! Levenberg–Marquardt on the tool point: Δq = Jvᵀ (Jv·Jvᵀ + λ²I)⁻¹ e, projected onto the joint limits.
//! Joints that do not move the tool point have zero columns and keep their start values, so a 6-joint
//! arm solving for 3 coordinates stays on the branch it starts on. The iteration count is bounded and the
//! output is always finite, so an unreachable target costs a bounded time and gives its residual error.
//!
//! Redundant arms (7 joints or more, [`Chain::null_space_gain`] > 0; a departure from docs/method.md §4, which
//! has only the minimum-norm steps) add a secondary term toward `home` in the null space of Jv, the
//! classic damped-least-squares form Δq = d + Jvᵀ(Jv·Jvᵀ + λ²I)⁻¹(e − Jv·d) with d = k·(home − q): to
//! first order d moves the arm along its self-motion manifold without moving the tool point, and the
//! iteration still stops only at the same tolerance. The fraction k = min(1, g·|e|) follows the distance
//! still to go, so over one solve the arm relaxes toward `home` by about g·|Δp| of the way for a tool
//! displacement |Δp| (a jump from far away: all the way), whatever the sample spacing: the joint path is
//! a continuous function of the Cartesian path (its steps shrink with the spacing), and a closed path
//! driven again repeats in joint space instead of drifting lap after lap; near convergence k → 0, which
//! leaves the Gauss–Newton convergence as it was. Arms with fewer joints (the Puma, the SCARA, the URs, even though
//! position-only IK is redundant for them too) skip it and give the same bits as before.

use nalgebra::{Cholesky, Const, Matrix3, Rotation3, SMatrix, SVector, UnitQuaternion, Vector3};

use super::geometry::perpendicular_basis;
use super::kinematics::{Jacobian, JointTrig, Pose, forward_into};
use super::robot::{Chain, MAX_JOINTS};

/// Stopping rules of the IK iteration.
#[derive(Debug, Clone, Copy)]
pub struct IkOptions {
    /// Converged when the tool point is this close to the target (m). Far below any useful ε, so that the
    /// joint splines and their second derivatives see the exact path, not IK noise.
    pub tolerance: f64,
    /// Iteration cap per sample.
    pub max_iterations: usize,
    /// Give up once the error stalls above this distance (m): the sample is out of reach and only its
    /// residual matters. Set to ε so that infeasible placements cost about as much as feasible ones.
    pub stall_above: f64,
    /// [`solve_pose`]: converged when, besides the position, the angular miss is this small (rad).
    pub angle_tolerance: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            max_iterations: 64,
            stall_above: 0.0,
            angle_tolerance: 1e-9,
        }
    }
}

/// Buffers of one IK solve, kept by the caller so that solving allocates and copies nothing.
#[derive(Debug, Clone)]
pub struct IkScratch {
    poses: [Pose; 2],
    current: usize,
    /// Jacobian at the configuration the last solve returned.
    pub jacobian: Jacobian,
}

impl Default for IkScratch {
    fn default() -> Self {
        Self::new()
    }
}

impl IkScratch {
    pub fn new() -> Self {
        Self {
            poses: [Pose::new(), Pose::new()],
            current: 0,
            jacobian: Jacobian::new(0),
        }
    }

    /// Pose at the configuration the last solve returned.
    pub fn pose(&self) -> &Pose {
        &self.poses[self.current]
    }
}

/// The outcome of one IK sample.
#[derive(Debug, Clone, Copy)]
pub struct IkSolution {
    /// Distance from the reached tool point to the target (m).
    pub error: f64,
    pub iterations: usize,
}

const LAMBDA_MIN: f64 = 1e-12;
const LAMBDA_MAX: f64 = 1e8;

/// The damping schedule and the stall rule of both IK iterations ([`solve_position`], [`solve_pose`]):
/// λ starts small (Gauss–Newton), shrinks tenfold after an accepted step and grows tenfold after a
/// rejected one.
struct Damping {
    lambda: f64,
    /// Accepted steps in a row that gained less than 1 % each.
    stalled: u32,
}

impl Damping {
    fn new() -> Self {
        Damping {
            lambda: 1e-6,
            stalled: 0,
        }
    }

    /// A step that could not be taken (a singular damped Gram matrix): more damping.
    fn singular(&mut self) {
        self.lambda = (self.lambda * 10.0).min(LAMBDA_MAX);
    }

    /// A step from `err` to the lower `trial_err` was accepted. True where the iteration should stop:
    /// three accepted steps in a row that gain less than 1 % each converge to a point short of the
    /// target, not to the target (which Gauss–Newton approaches quadratically), and the error is still
    /// above `stall_above` (nothing below it needs the last digits).
    fn accepted(&mut self, err: f64, trial_err: f64, stall_above: f64) -> bool {
        self.stalled = if trial_err > 0.99 * err { self.stalled + 1 } else { 0 };
        self.lambda = (self.lambda * 0.1).max(LAMBDA_MIN);
        self.stalled >= 3 && trial_err > stall_above
    }

    /// A step that did not lower the error was rejected. True where the damping is already at its cap:
    /// stalled, the target out of reach (or against a limit), the closest point kept.
    fn rejected(&mut self) -> bool {
        if self.lambda >= LAMBDA_MAX {
            return true;
        }
        self.lambda = (self.lambda * 10.0).min(LAMBDA_MAX);
        false
    }
}

/// The damped least-squares (Levenberg–Marquardt) step of both IK iterations from `q` into `trial`, for
/// the residual `e` (norm `err`) of R rows whose Jacobian has the columns `cols`, `chol` the Cholesky
/// factor of J·Jᵀ + λ²I: Δq = Jᵀ(J·Jᵀ + λ²I)⁻¹e. For a redundant arm ([`Chain::null_space_gain`] > 0),
/// Δq = d + Jᵀ(J·Jᵀ + λ²I)⁻¹(e − J·d): the step toward the target plus d = k·(home − q), k growing with
/// the miss up to 1, less its component that would move the task's rows.
#[inline]
fn damped_step<const R: usize>(
    chain: &Chain,
    q: &[f64],
    cols: &[SVector<f64, R>],
    chol: &Cholesky<f64, Const<R>>,
    e: &SVector<f64, R>,
    err: f64,
    trial: &mut [f64],
) {
    let n = q.len();
    if chain.null_space_gain > 0.0 {
        let k = (chain.null_space_gain * err).min(1.0);
        let mut toward_home = [0.0; MAX_JOINTS];
        let mut jd = SVector::<f64, R>::zeros();
        for i in 0..n {
            toward_home[i] = k * (chain.home[i] - q[i]);
            jd += cols[i] * toward_home[i];
        }
        let y = chol.solve(&(e - jd));
        for i in 0..n {
            trial[i] = q[i] + toward_home[i] + cols[i].dot(&y);
        }
    } else {
        let y = chol.solve(e);
        for i in 0..n {
            trial[i] = q[i] + cols[i].dot(&y);
        }
    }
}

#[inline]
fn clamp_to_limits(chain: &Chain, q: &mut [f64]) {
    for (qi, l) in q.iter_mut().zip(&chain.links) {
        *qi = qi.clamp(l.lower, l.upper);
    }
}

/// Solve for `target`, starting from (and overwriting) `q`. Deterministic: the result depends only on the
/// chain, the target, the start and the options. Afterwards `trig` holds the trigonometry of the returned
/// `q`, and `scratch` its pose and Jacobian.
pub fn solve_position(
    chain: &Chain,
    target: &Vector3<f64>,
    q: &mut [f64],
    opts: &IkOptions,
    trig: &mut JointTrig,
    scratch: &mut IkScratch,
) -> IkSolution {
    let (poses, current, jacobian) = begin(chain, q, trig, scratch);
    let e = target - poses[*current].tool;
    let mut rows = PositionRows {
        target,
        tolerance: opts.tolerance,
        jacobian,
        err: e.norm(),
        e,
        trial_e: Vector3::zeros(),
    };
    let iterations = iterate(chain, q, opts, trig, poses, current, &mut rows);
    IkSolution {
        error: rows.err,
        iterations,
    }
}

/// The rows of [`solve_position`]: the tool point's miss e = target − p(q), with the linear Jacobian's
/// columns. The Jacobian is refreshed only where a step is accepted.
struct PositionRows<'a> {
    target: &'a Vector3<f64>,
    tolerance: f64,
    jacobian: &'a mut Jacobian,
    e: Vector3<f64>,
    err: f64,
    trial_e: Vector3<f64>,
}

impl Rows<3> for PositionRows<'_> {
    fn residual(&self) -> (&Vector3<f64>, f64) {
        (&self.e, self.err)
    }
    fn columns(&self) -> &[Vector3<f64>] {
        &self.jacobian.linear[..self.jacobian.n]
    }
    fn gram(&self) -> Matrix3<f64> {
        self.jacobian.linear_gram()
    }
    fn converged(&self) -> bool {
        // A NaN error ends the iteration too: no step can lower it.
        self.err <= self.tolerance || self.err.is_nan()
    }
    fn trial(&mut self, _chain: &Chain, pose: &Pose) -> f64 {
        self.trial_e = self.target - pose.tool;
        self.trial_e.norm()
    }
    fn accept(&mut self, chain: &Chain, pose: &Pose, trial_err: f64) {
        self.jacobian.fill(chain, pose);
        self.e = self.trial_e;
        self.err = trial_err;
    }
}

/// The start of both IK solvers: `q` clamped to the joint limits, its trigonometry in `trig` and its pose
/// and Jacobian in `scratch`, whose parts [`iterate`] and the rows work on are returned.
fn begin<'s>(
    chain: &Chain,
    q: &mut [f64],
    trig: &mut JointTrig,
    scratch: &'s mut IkScratch,
) -> (&'s mut [Pose; 2], &'s mut usize, &'s mut Jacobian) {
    let n = chain.dof();
    clamp_to_limits(chain, &mut q[..n]);
    let IkScratch {
        poses,
        current,
        jacobian,
    } = scratch;
    forward_into(chain, q, trig, &mut poses[*current]);
    jacobian.fill(chain, &poses[*current]);
    (poses, current, jacobian)
}

/// A least-squares IK problem of R residual rows as the damped iteration ([`iterate`]) sees it: the
/// current point's residual and Jacobian columns, and a trial point's residual.
trait Rows<const R: usize> {
    /// The current point's residual e and its norm.
    fn residual(&self) -> (&SVector<f64, R>, f64);
    /// The rows' Jacobian columns at the current point, one per joint.
    fn columns(&self) -> &[SVector<f64, R>];
    /// J·Jᵀ at the current point.
    fn gram(&self) -> SMatrix<f64, R, R>;
    /// Whether the current point meets the tolerances.
    fn converged(&self) -> bool;
    /// Evaluate the rows at a trial configuration whose pose is `pose`; the norm of its residual.
    fn trial(&mut self, chain: &Chain, pose: &Pose) -> f64;
    /// The trial evaluated last becomes the current point.
    fn accept(&mut self, chain: &Chain, pose: &Pose, trial_err: f64);
}

/// The damped least-squares (Levenberg–Marquardt) iteration of both IK solvers from `q` (overwritten),
/// the pose of `q` in `poses[*current]` and `rows` evaluated there: steps by [`damped_step`], clamped to
/// the joint limits, accepted where they lower the residual's norm, under the [`Damping`] schedule and
/// its stall rule, until `rows` converge or `opts.max_iterations`. The two poses alternate so that the
/// accepted one needs no copy; afterwards `poses[*current]` and `trig` are those of the returned `q`.
/// Returns the iterations taken.
fn iterate<const R: usize>(
    chain: &Chain,
    q: &mut [f64],
    opts: &IkOptions,
    trig: &mut JointTrig,
    poses: &mut [Pose; 2],
    current: &mut usize,
    rows: &mut impl Rows<R>,
) -> usize {
    let n = chain.dof();
    // λ² is scaled by the Jacobian's size so that the damping means the same for a 0.3 m SCARA and a
    // 3 m arm; it starts small (Gauss–Newton) and only grows when a step fails to reduce the error.
    let scale = rows.gram().trace().max(1e-12);
    let mut damping = Damping::new();
    let mut iterations = 0;
    let mut trial = [0.0; MAX_JOINTS];
    let mut trial_is_current = true;
    while !rows.converged() && iterations < opts.max_iterations {
        iterations += 1;
        let gram = rows.gram() + SMatrix::<f64, R, R>::identity() * (damping.lambda * scale);
        let Some(chol) = Cholesky::new(gram) else {
            damping.singular();
            continue;
        };
        let (e, err) = rows.residual();
        damped_step(chain, &q[..n], rows.columns(), &chol, e, err, &mut trial[..n]);
        clamp_to_limits(chain, &mut trial[..n]);
        let other = 1 - *current;
        forward_into(chain, &trial[..n], trig, &mut poses[other]);
        let trial_err = rows.trial(chain, &poses[other]);
        if trial_err < err {
            let stop = damping.accepted(err, trial_err, opts.stall_above);
            q[..n].copy_from_slice(&trial[..n]);
            *current = other;
            rows.accept(chain, &poses[other], trial_err);
            trial_is_current = true;
            if stop {
                break;
            }
        } else {
            trial_is_current = false;
            if damping.rejected() {
                break;
            }
        }
    }
    if !trial_is_current {
        trig.update(chain, q);
    }
    iterations
}

/// What [`solve_pose`] requires of the tool's orientation, in the world frame.
#[derive(Debug, Clone, Copy)]
pub enum PoseTarget {
    /// The tool axis (`end_rot · tool_axis`) along this unit direction; rotation about it is free.
    Axis(Vector3<f64>),
    /// The tool frame (`end_rot · R_t`) equal to this rotation.
    Rotation(UnitQuaternion<f64>),
}

impl PoseTarget {
    /// The tool axis this target requires, in the world frame: the axis itself, or the z axis of the
    /// required tool frame (the tool frame is `end_rot · R_t`, and R_t takes z onto the tool axis).
    #[inline]
    pub fn axis(&self) -> Vector3<f64> {
        match self {
            PoseTarget::Axis(a) => *a,
            PoseTarget::Rotation(r) => r * Vector3::z(),
        }
    }
}

/// The outcome of one [`solve_pose`] sample.
#[derive(Debug, Clone, Copy)]
pub struct PoseSolution {
    /// Distance from the reached tool point to the target (m).
    pub error: f64,
    /// Angular miss (rad): between the reached and the required tool axis, or the rotation angle between
    /// the reached and the required tool frame.
    pub angle: f64,
    pub iterations: usize,
}

/// The reached tool axis in the world frame.
#[inline]
pub fn tool_axis(chain: &Chain, pose: &Pose) -> Vector3<f64> {
    pose.end_rot * chain.tool_axis
}

/// The stacked residual and Jacobian of a pose task at one configuration, angular rows weighed by `w`.
/// R = 5 (axis): position, then u·e_ω, v·e_ω with rows u·Jω, v·Jω, where u, v ⊥ z_t and e_ω is the
/// rotation vector taking z_t onto the target axis (the direction of z_t × a, its length the angle: the
/// same as z_t × a to first order, and still pointing the right way beyond 90°); the component of Jω
/// along z_t is left out, so rotation about the tool axis is free. R = 6 (rotation): position, then
/// e_ω = log(R_target·R_toolᵀ) as a world-frame rotation vector with rows Jω.
/// Returns (position miss, angular miss).
#[inline]
#[allow(clippy::too_many_arguments)]
fn pose_residual<const R: usize>(
    chain: &Chain,
    pose: &Pose,
    jac: &Jacobian,
    target: &Vector3<f64>,
    orientation: &PoseTarget,
    w: f64,
    e: &mut SVector<f64, R>,
    cols: &mut [SVector<f64, R>; MAX_JOINTS],
) -> (f64, f64) {
    let n = chain.dof();
    let ep = target - pose.tool;
    e.fixed_rows_mut::<3>(0).copy_from(&ep);
    for i in 0..n {
        cols[i].fixed_rows_mut::<3>(0).copy_from(&jac.linear[i]);
    }
    let angle = match orientation {
        PoseTarget::Axis(a) => {
            let z = tool_axis(chain, pose);
            let (u, v) = perpendicular_basis(&z);
            let c = z.cross(a);
            let s = c.norm();
            let angle = s.atan2(z.dot(a));
            // At exactly π any perpendicular axis turns z onto a; u is one.
            let r = if s > 1e-300 { c * (angle / s) } else { u * angle };
            e[3] = w * u.dot(&r);
            e[4] = w * v.dot(&r);
            for i in 0..n {
                cols[i][3] = w * u.dot(&jac.angular[i]);
                cols[i][4] = w * v.dot(&jac.angular[i]);
            }
            angle
        }
        PoseTarget::Rotation(rt) => {
            let tool = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                pose.end_rot * chain.tool_rotation,
            ));
            let r = (rt * tool.inverse()).scaled_axis();
            for k in 0..3 {
                e[3 + k] = w * r[k];
            }
            for i in 0..n {
                for k in 0..3 {
                    cols[i][3 + k] = w * jac.angular[i][k];
                }
            }
            r.norm()
        }
    };
    (ep.norm(), angle)
}

/// Solve for the tool point at `target` and the tool orientation `orientation` at once (beyond the
/// paper: a task with an orientation requirement), starting from (and overwriting) `q`. Damped least
/// squares on the stacked residual as in [`solve_position`] (same limit clamp, λ schedule and stall
/// rule), with R = 5 rows for an axis and 6 for a full rotation. The angular rows are weighed by the
/// length `weight` = ε / tolerance (m/rad) so that both parts of the residual are measured in units of
/// their tolerance: a miss of ε in position weighs as much as a miss of the tolerance in angle, and the
/// stall rule's `stall_above` (ε) means "at least one tolerance off" for both. Converged when the
/// position is within `opts.tolerance` (m) and the angle within `opts.angle_tolerance` (rad); bounded
/// iterations; finite output. Fixed-size matrices only: no allocation. Afterwards `trig`, `scratch`
/// hold the returned `q`'s trigonometry, pose and Jacobian, as after [`solve_position`].
#[allow(clippy::too_many_arguments)]
pub fn solve_pose(
    chain: &Chain,
    target: &Vector3<f64>,
    orientation: &PoseTarget,
    weight: f64,
    q: &mut [f64],
    opts: &IkOptions,
    trig: &mut JointTrig,
    scratch: &mut IkScratch,
) -> PoseSolution {
    match orientation {
        PoseTarget::Axis(_) => solve_pose_rows::<5>(chain, target, orientation, weight, q, opts, trig, scratch),
        PoseTarget::Rotation(_) => solve_pose_rows::<6>(chain, target, orientation, weight, q, opts, trig, scratch),
    }
}

#[allow(clippy::too_many_arguments)]
fn solve_pose_rows<const R: usize>(
    chain: &Chain,
    target: &Vector3<f64>,
    orientation: &PoseTarget,
    weight: f64,
    q: &mut [f64],
    opts: &IkOptions,
    trig: &mut JointTrig,
    scratch: &mut IkScratch,
) -> PoseSolution {
    let n = chain.dof();
    let (poses, current, jacobian) = begin(chain, q, trig, scratch);
    let mut rows = PoseRows::<R> {
        target,
        orientation,
        weight,
        opts,
        jacobian,
        e: SVector::zeros(),
        cols: [SVector::zeros(); MAX_JOINTS],
        err: 0.0,
        pos: 0.0,
        angle: 0.0,
        trial_jacobian: Jacobian::new(n),
        trial_e: SVector::zeros(),
        trial_cols: [SVector::zeros(); MAX_JOINTS],
        trial_pos: 0.0,
        trial_angle: 0.0,
    };
    (rows.pos, rows.angle) = pose_residual(
        chain,
        &poses[*current],
        rows.jacobian,
        target,
        orientation,
        weight,
        &mut rows.e,
        &mut rows.cols,
    );
    rows.err = rows.e.norm();
    let iterations = iterate(chain, q, opts, trig, poses, current, &mut rows);
    PoseSolution {
        error: rows.pos,
        angle: rows.angle,
        iterations,
    }
}

/// The rows of [`solve_pose`]: the position miss and the weighted angular miss stacked (R = 5 or 6), with
/// the stacked Jacobian's columns, evaluated with the Jacobian at every trial.
struct PoseRows<'a, const R: usize> {
    target: &'a Vector3<f64>,
    orientation: &'a PoseTarget,
    weight: f64,
    opts: &'a IkOptions,
    jacobian: &'a mut Jacobian,
    e: SVector<f64, R>,
    cols: [SVector<f64, R>; MAX_JOINTS],
    err: f64,
    pos: f64,
    angle: f64,
    trial_jacobian: Jacobian,
    trial_e: SVector<f64, R>,
    trial_cols: [SVector<f64, R>; MAX_JOINTS],
    trial_pos: f64,
    trial_angle: f64,
}

impl<const R: usize> Rows<R> for PoseRows<'_, R> {
    fn residual(&self) -> (&SVector<f64, R>, f64) {
        (&self.e, self.err)
    }
    fn columns(&self) -> &[SVector<f64, R>] {
        &self.cols[..self.jacobian.n]
    }
    fn gram(&self) -> SMatrix<f64, R, R> {
        let mut g = SMatrix::<f64, R, R>::zeros();
        for c in self.columns() {
            g += c * c.transpose();
        }
        g
    }
    fn converged(&self) -> bool {
        self.pos <= self.opts.tolerance && self.angle <= self.opts.angle_tolerance
    }
    fn trial(&mut self, chain: &Chain, pose: &Pose) -> f64 {
        self.trial_jacobian.fill(chain, pose);
        (self.trial_pos, self.trial_angle) = pose_residual(
            chain,
            pose,
            &self.trial_jacobian,
            self.target,
            self.orientation,
            self.weight,
            &mut self.trial_e,
            &mut self.trial_cols,
        );
        self.trial_e.norm()
    }
    fn accept(&mut self, _chain: &Chain, _pose: &Pose, trial_err: f64) {
        *self.jacobian = self.trial_jacobian;
        self.e = self.trial_e;
        self.cols = self.trial_cols;
        (self.err, self.pos, self.angle) = (trial_err, self.trial_pos, self.trial_angle);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::kinematics::{JointTrig, tool_point};
    use crate::domain::robot::Robot;

    #[test]
    fn reaches_reachable_targets_to_tolerance() {
        let c = Robot::builtin("puma560").unwrap().validate().unwrap();
        let q_true = [0.2, 0.9, -2.5, 0.0, 0.7, 0.0];
        let target = tool_point(&c, &q_true);
        let mut q = c.home.clone();
        let s = solve_position(
            &c,
            &target,
            &mut q,
            &IkOptions::default(),
            &mut JointTrig::new(),
            &mut IkScratch::new(),
        );
        assert!(s.error < 1e-10, "error {}", s.error);
        assert!((tool_point(&c, &q) - target).norm() < 1e-10);
        for (qi, l) in q.iter().zip(&c.links) {
            assert!(*qi >= l.lower && *qi <= l.upper);
        }
        // Wrist joints do not move the wrist centre and keep their start values.
        for j in 3..6 {
            assert!((q[j] - c.home[j]).abs() < 1e-12, "joint {j} moved");
        }
    }

    #[test]
    fn unreachable_target_is_bounded_and_finite() {
        let c = Robot::builtin("scara").unwrap().validate().unwrap();
        let target = Vector3::new(5.0, 0.0, -0.3);
        let opts = IkOptions {
            stall_above: 1e-3,
            ..Default::default()
        };
        let mut q = c.home.clone();
        let s = solve_position(&c, &target, &mut q, &opts, &mut JointTrig::new(), &mut IkScratch::new());
        assert!(s.error.is_finite() && q.iter().all(|v| v.is_finite()));
        // Full stretch (0.7 m) is the best a 0.4 + 0.3 m arm can do; a stalled search stops within 1 %.
        assert!(s.error >= 4.3 - 1e-9 && s.error < 4.3 * 1.01, "error {}", s.error);
        assert!(
            s.iterations < opts.max_iterations / 2,
            "stalled search ran {} iterations",
            s.iterations
        );
    }

    #[test]
    fn near_misses_below_epsilon_are_still_solved_to_tolerance() {
        // A reachable target: the stall rule must not stop it short, whatever stall_above says.
        let c = Robot::builtin("puma560").unwrap().validate().unwrap();
        let target = tool_point(&c, &[0.1, 0.5, -2.0, 0.0, 0.3, 0.0]);
        let opts = IkOptions {
            stall_above: 1e-3,
            ..Default::default()
        };
        let mut q = c.home.clone();
        let s = solve_position(&c, &target, &mut q, &opts, &mut JointTrig::new(), &mut IkScratch::new());
        assert!(s.error < opts.tolerance, "error {}", s.error);
    }

    #[test]
    fn deterministic() {
        let c = Robot::builtin("puma560").unwrap().validate().unwrap();
        let target = Vector3::new(0.4, -0.2, -0.1);
        let mut a = c.home.clone();
        let mut b = c.home.clone();
        let sa = solve_position(
            &c,
            &target,
            &mut a,
            &IkOptions::default(),
            &mut JointTrig::new(),
            &mut IkScratch::new(),
        );
        let sb = solve_position(
            &c,
            &target,
            &mut b,
            &IkOptions::default(),
            &mut JointTrig::new(),
            &mut IkScratch::new(),
        );
        assert_eq!(a, b);
        assert_eq!(sa.error.to_bits(), sb.error.to_bits());
    }

    fn ur5e_with_tool(tool_axis: Option<[f64; 3]>) -> Chain {
        let mut r = Robot::builtin("ur5e").unwrap();
        r.tool = Some([0.01, -0.02, 0.12]);
        r.tool_axis = tool_axis;
        r.validate().unwrap()
    }

    fn tool_quaternion(c: &Chain, pose: &Pose) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(pose.end_rot * c.tool_rotation))
    }

    #[test]
    fn pose_ik_converges_to_1e10_m_and_1e9_rad_from_a_nearby_start() {
        use crate::domain::kinematics::forward;
        for (c, q_true) in [
            (ur5e_with_tool(None), [0.3, -1.2, 1.4, -1.7, -1.4, 0.4]),
            (
                ur5e_with_tool(Some([0.3, 0.0, 1.0])),
                [-0.5, -1.9, 1.1, -0.9, -1.7, 2.0],
            ),
            (
                Robot::builtin("puma560").unwrap().validate().unwrap(),
                [0.2, 0.9, -2.5, 0.3, 0.7, -0.4],
            ),
        ] {
            let pose = forward(&c, &q_true);
            for target in [
                PoseTarget::Axis(tool_axis(&c, &pose)),
                PoseTarget::Rotation(tool_quaternion(&c, &pose)),
            ] {
                let mut q: Vec<f64> = q_true
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v + 0.05 * (1.0 + i as f64 * 0.3))
                    .collect();
                let s = solve_pose(
                    &c,
                    &pose.tool,
                    &target,
                    0.001 / 2f64.to_radians(),
                    &mut q,
                    &IkOptions::default(),
                    &mut JointTrig::new(),
                    &mut IkScratch::new(),
                );
                assert!(s.error < 1e-10 && s.angle < 1e-9, "{}: {s:?}", c.name);
                // Checked on a fresh FK, not on the solver's own residual.
                let reached = forward(&c, &q);
                assert!((reached.tool - pose.tool).norm() < 1e-10);
                match target {
                    PoseTarget::Axis(a) => assert!(tool_axis(&c, &reached).angle(&a) < 1e-8),
                    PoseTarget::Rotation(r) => assert!(tool_quaternion(&c, &reached).angle_to(&r) < 1e-8),
                }
            }
        }
    }

    #[test]
    fn pose_jacobian_rows_equal_finite_differences_of_the_residual() {
        // At the target the residual's derivative is −J exactly (away from it the rows are the
        // Gauss–Newton model): d(target − p) = −Jv·dq, and the rotation vector to the target axis or
        // frame changes by −ω (projected on u, v ⊥ z_t for an axis).
        use crate::domain::kinematics::forward;
        let mut tilted = crate::domain::robot::urdf_tests::tilted_arm();
        tilted.tool_axis = Some([0.2, -0.5, 0.7]);
        let mut puma = Robot::builtin("puma560").unwrap();
        puma.tool = Some([0.0, 0.03, 0.1]);
        puma.tool_axis = Some([1.0, 0.0, 0.0]);
        for (c, q0) in [
            (
                ur5e_with_tool(Some([0.3, 0.2, 1.0])),
                vec![0.3, -1.2, 1.4, -1.7, -1.4, 0.4],
            ),
            (puma.validate().unwrap(), vec![0.2, 0.9, -2.5, 0.3, 0.7, -0.4]),
            (tilted.validate().unwrap(), vec![0.4, -1.1, 0.12, 2.3]),
        ] {
            let n = c.dof();
            let pose = forward(&c, &q0);
            let w = 0.37;
            let targets = [
                PoseTarget::Axis(tool_axis(&c, &pose)),
                PoseTarget::Rotation(tool_quaternion(&c, &pose)),
            ];
            for target in &targets {
                let residual = |q: &[f64], e5: &mut SVector<f64, 5>, e6: &mut SVector<f64, 6>| {
                    let p = forward(&c, q);
                    let j = Jacobian::from_pose(&c, &p);
                    match target {
                        PoseTarget::Axis(_) => {
                            pose_residual::<5>(
                                &c,
                                &p,
                                &j,
                                &pose.tool,
                                target,
                                w,
                                e5,
                                &mut [SVector::zeros(); MAX_JOINTS],
                            );
                        }
                        PoseTarget::Rotation(_) => {
                            pose_residual::<6>(
                                &c,
                                &p,
                                &j,
                                &pose.tool,
                                target,
                                w,
                                e6,
                                &mut [SVector::zeros(); MAX_JOINTS],
                            );
                        }
                    }
                };
                let j = Jacobian::from_pose(&c, &pose);
                let (mut c5, mut c6) = (
                    [SVector::<f64, 5>::zeros(); MAX_JOINTS],
                    [SVector::<f64, 6>::zeros(); MAX_JOINTS],
                );
                let (mut e5, mut e6) = (SVector::zeros(), SVector::zeros());
                pose_residual::<5>(&c, &pose, &j, &pose.tool, &targets[0], w, &mut e5, &mut c5);
                pose_residual::<6>(&c, &pose, &j, &pose.tool, &targets[1], w, &mut e6, &mut c6);
                let h = 1e-6;
                for i in 0..n {
                    let (mut qp, mut qm) = (q0.clone(), q0.clone());
                    qp[i] += h;
                    qm[i] -= h;
                    let (mut p5, mut p6, mut m5, mut m6) =
                        (SVector::zeros(), SVector::zeros(), SVector::zeros(), SVector::zeros());
                    residual(&qp, &mut p5, &mut p6);
                    residual(&qm, &mut m5, &mut m6);
                    match target {
                        PoseTarget::Axis(_) => {
                            let d = (p5 - m5) / (2.0 * h);
                            assert!((d + c5[i]).norm() < 1e-8, "{} joint {i}: {d} vs {}", c.name, -c5[i]);
                        }
                        PoseTarget::Rotation(_) => {
                            let d = (p6 - m6) / (2.0 * h);
                            assert!((d + c6[i]).norm() < 1e-8, "{} joint {i}: {d} vs {}", c.name, -c6[i]);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn an_unreachable_pose_is_bounded_and_finite() {
        let c = ur5e_with_tool(None);
        let opts = IkOptions {
            stall_above: 1e-3,
            ..Default::default()
        };
        for target in [
            PoseTarget::Axis(Vector3::new(0.0, 0.0, 1.0)),
            PoseTarget::Rotation(UnitQuaternion::from_euler_angles(0.3, 2.0, -1.0)),
        ] {
            let mut q = c.home.clone();
            let s = solve_pose(
                &c,
                &Vector3::new(2.0, 0.5, 0.3),
                &target,
                0.03,
                &mut q,
                &opts,
                &mut JointTrig::new(),
                &mut IkScratch::new(),
            );
            assert!(s.error.is_finite() && s.angle.is_finite() && q.iter().all(|v| v.is_finite()));
            assert!(s.error > 0.9 && s.iterations <= opts.max_iterations);
        }
    }
}
