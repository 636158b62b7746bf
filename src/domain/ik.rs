//! Position-only numerical inverse kinematics (METHOD §4, Eqs. 7–8).
//!
//! Levenberg–Marquardt on the tool point: Δq = Jvᵀ (Jv·Jvᵀ + λ²I)⁻¹ e, projected onto the joint limits.
//! Joints that do not move the tool point have zero columns and keep their start values, so a 6-joint
//! arm solving for 3 coordinates stays on the branch it starts on. The iteration count is bounded and the
//! output is always finite, so an unreachable target costs a bounded time and gives its residual error.
//!
//! Redundant arms (7 joints or more, [`Chain::null_space_gain`] > 0; a departure from METHOD §4, which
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

use nalgebra::{Matrix3, Vector3};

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
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            max_iterations: 64,
            stall_above: 0.0,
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
    let n = chain.dof();
    clamp_to_limits(chain, &mut q[..n]);
    let mut cur = scratch.current;
    forward_into(chain, q, trig, &mut scratch.poses[cur]);
    let jac = &mut scratch.jacobian;
    jac.fill(chain, &scratch.poses[cur]);
    let mut e = target - scratch.poses[cur].tool;
    let mut err = e.norm();
    // λ² is scaled by the Jacobian's size so that the damping means the same for a 0.3 m SCARA and a
    // 3 m arm; it starts small (Gauss–Newton) and only grows when a step fails to reduce the error.
    let scale = jac.linear_gram().trace().max(1e-12);
    let mut lambda = 1e-6;
    let mut iterations = 0;
    let mut trial = [0.0; MAX_JOINTS];
    let mut toward_home = [0.0; MAX_JOINTS];
    let mut trial_is_current = true;
    let mut stalled = 0;
    while err > opts.tolerance && iterations < opts.max_iterations {
        iterations += 1;
        let gram = jac.linear_gram() + Matrix3::identity() * (lambda * scale);
        let Some(chol) = gram.cholesky() else {
            lambda = (lambda * 10.0).min(LAMBDA_MAX);
            continue;
        };
        if chain.null_space_gain > 0.0 {
            // Δq = d + Jvᵀ(Jv·Jvᵀ + λ²I)⁻¹(e − Jv·d): the step toward the target plus d = k·(home − q)
            // less its component that would move the tool point.
            let k = (chain.null_space_gain * err).min(1.0);
            let mut jd = Vector3::zeros();
            for i in 0..n {
                toward_home[i] = k * (chain.home[i] - q[i]);
                jd += jac.linear[i] * toward_home[i];
            }
            let y = chol.solve(&(e - jd));
            for i in 0..n {
                trial[i] = q[i] + toward_home[i] + jac.linear[i].dot(&y);
            }
        } else {
            let y = chol.solve(&e);
            for i in 0..n {
                trial[i] = q[i] + jac.linear[i].dot(&y);
            }
        }
        clamp_to_limits(chain, &mut trial[..n]);
        let other = 1 - cur;
        forward_into(chain, &trial[..n], trig, &mut scratch.poses[other]);
        let trial_e = target - scratch.poses[other].tool;
        let trial_err = trial_e.norm();
        if trial_err < err {
            // Three accepted steps in a row that gain less than 1 % each: converging to a point short of
            // the target, not to the target (which Gauss–Newton approaches quadratically).
            stalled = if trial_err > 0.99 * err { stalled + 1 } else { 0 };
            q[..n].copy_from_slice(&trial[..n]);
            cur = other;
            jac.fill(chain, &scratch.poses[cur]);
            e = trial_e;
            err = trial_err;
            lambda = (lambda * 0.1).max(LAMBDA_MIN);
            trial_is_current = true;
            if stalled >= 3 && err > opts.stall_above {
                break;
            }
        } else {
            trial_is_current = false;
            if lambda >= LAMBDA_MAX {
                // Stalled: the target is out of reach (or against a limit); keep the closest point.
                break;
            }
            lambda = (lambda * 10.0).min(LAMBDA_MAX);
        }
    }
    scratch.current = cur;
    if !trial_is_current {
        trig.update(chain, q);
    }
    IkSolution { error: err, iterations }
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
}
