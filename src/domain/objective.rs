//! One evaluation of a placement: IK along the path, the joint trajectories, the torques, and the paper's
//! objectives f1 (Eq. 2), f2 (Eq. 4), s_E (Eq. 8), f3 (Eq. 10) and f4 (Eq. 15).
//!
//! [`PlacementProblem`] is immutable and shared by all threads; each thread owns a [`Workspace`] sized
//! once, after which [`PlacementProblem::evaluate`] allocates nothing.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::dynamics::{DynamicsModel, inverse_dynamics};
use super::ik::{IkOptions, solve_position};
use super::kinematics::{ManipulabilityKind, manipulability};
use super::robot::{Chain, MAX_JOINTS};
use super::spline::{ClampedScratch, TaskSpline, clamped_knot_derivatives};
use super::task::{Placement, Task};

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
    pub manipulability: ManipulabilityKind,
    /// How the task was interpolated, reported with results.
    pub spline: Option<TaskSpline>,
    pub ik: IkOptions,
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
    targets: Vec<Vector3<f64>>,
    spline: ClampedScratch,
}

impl Workspace {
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
            targets: vec![Vector3::zeros(); s],
            spline: ClampedScratch::new(s),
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
    /// s_E = 0: the robot follows the whole path within ε.
    pub feasible: bool,
}

/// The reference values f1⁰, f2⁰ that normalise Eq. 10.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    pub f1: f64,
    pub f2: f64,
}

impl Evaluation {
    /// f3 = k·f1⁰/f1 + (1 − k)·f2/f2⁰ (Eq. 10). Infinite where f1 = 0 (a singular path) unless k = 0.
    #[inline]
    pub fn f3(&self, k: f64, r: &Reference) -> f64 {
        let manip = if k == 0.0 { 0.0 } else { k * r.f1 / self.f1 };
        let power = if k == 1.0 { 0.0 } else { (1.0 - k) * self.f2 / r.f2 };
        manip + power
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
}

impl PlacementProblem {
    /// Evaluate a placement: allocation-free after the workspace is built, deterministic, and safe to call
    /// from many threads at once (each with its own workspace).
    pub fn evaluate(&self, x: &Placement, ws: &mut Workspace) -> Evaluation {
        self.solve_path(x, ws);
        self.objectives(ws, |_, _, _| {})
    }

    /// Evaluate a placement and return every sample's state.
    pub fn evaluate_detailed(&self, x: &Placement, ws: &mut Workspace) -> (Evaluation, Vec<SampleDetail>) {
        self.solve_path(x, ws);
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
            })
            .collect();
        (eval, details)
    }

    /// IK at every placed sample, warm-started along the path (METHOD §4).
    fn solve_path(&self, x: &Placement, ws: &mut Workspace) {
        let (n, s) = (ws.n, ws.samples);
        let rot = x.rotation();
        let mut q = self.q0;
        for i in 0..s {
            let target = rot * self.task.points[i] + x.delta;
            ws.targets[i] = target;
            let sol = solve_position(&self.chain, &target, &mut q[..n], &self.ik);
            for j in 0..n {
                ws.q[j * s + i] = q[j];
            }
            ws.manip[i] = manipulability(&sol.jacobian, self.manipulability);
            ws.ik_error[i] = sol.error;
        }
    }

    /// Joint splines (Eqs. 11–12), torques (Eq. 3) and the objectives from a solved path.
    fn objectives(&self, ws: &mut Workspace, mut on_sample: impl FnMut(usize, &[f64; MAX_JOINTS], f64)) -> Evaluation {
        let (n, s) = (ws.n, ws.samples);
        let t = &self.task.times;
        let mut s_e = 0.0;
        let mut f1 = f64::INFINITY;
        for i in 0..s {
            if ws.ik_error[i] >= self.epsilon {
                s_e += ws.ik_error[i];
            }
            f1 = f1.min(ws.manip[i]);
        }
        for j in 0..n {
            let r = j * s..(j + 1) * s;
            clamped_knot_derivatives(
                t,
                &ws.q[r.clone()],
                &mut ws.spline,
                &mut ws.qd[r.clone()],
                &mut ws.qdd[r],
            );
        }
        let (mut q, mut qd, mut qdd) = ([0.0; MAX_JOINTS], [0.0; MAX_JOINTS], [0.0; MAX_JOINTS]);
        let mut f2 = 0.0;
        let mut prev_power = 0.0;
        for i in 0..s {
            for j in 0..n {
                q[j] = ws.q[j * s + i];
                qd[j] = ws.qd[j * s + i];
                qdd[j] = ws.qdd[j * s + i];
            }
            let tau = inverse_dynamics(&self.chain, &q[..n], &qd[..n], &qdd[..n], self.dynamics);
            // The integrand of Eq. 4: Σ_j (τ_j·q̇_j)².
            let power: f64 = (0..n).map(|j| (tau[j] * qd[j]) * (tau[j] * qd[j])).sum();
            if i > 0 {
                f2 += 0.5 * (t[i] - t[i - 1]) * (power + prev_power);
            }
            prev_power = power;
            on_sample(i, &tau, power);
        }
        Evaluation {
            f1,
            f2,
            s_e,
            feasible: s_e == 0.0,
        }
    }
}
