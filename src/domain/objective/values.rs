//! From a solved joint path to the objectives: the joint trajectories (Eqs. 11–12), the torques (Eq. 3),
//! f1 (Eq. 2), f2 (Eq. 4), s_E (Eq. 8), s_O, the limits' sums s_V and s_T, and the cell's s_C and s_B.

use super::{Evaluation, PlacementProblem, Workspace};
use crate::domain::cell::collision_term;
use crate::domain::dynamics::inverse_dynamics_trig;
use crate::domain::robot::MAX_JOINTS;
use crate::domain::spline::clamped_knot_derivatives;
use crate::domain::violations::{excess, miss};

impl PlacementProblem {
    /// Joint splines (Eqs. 11–12), torques (Eq. 3) and the objectives from a solved path.
    pub(super) fn objectives(
        &self,
        ws: &mut Workspace,
        mut on_sample: impl FnMut(usize, &[f64; MAX_JOINTS], f64),
    ) -> Evaluation {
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
        let (mut s_c, mut s_b) = (0.0, 0.0);
        if let Some(cell) = &self.cell {
            if cell.checks_distance() {
                s_c = ws.clearance[..s]
                    .iter()
                    .map(|&d| collision_term(d, cell.clearance))
                    .sum();
            }
            s_b = ws.s_b;
        }
        Evaluation {
            f1,
            f2,
            s_e,
            s_o,
            s_v,
            s_t,
            s_c,
            s_b,
            feasible: s_e == 0.0 && s_o == 0.0 && s_v == 0.0 && s_t == 0.0 && s_c == 0.0 && s_b == 0.0,
        }
    }
}
