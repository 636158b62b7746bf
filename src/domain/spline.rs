//! Cubic interpolating splines in the second-derivative ("moment") form.
//!
//! Two users with different needs: the task path (docs/method.md §2, fitted once per job, may allocate) and the
//! joint trajectories (docs/method.md §5, Eqs. 11–12, fitted for every joint at every evaluation of a placement,
//! so [`clamped_knot_derivatives`] solves with factors computed once for the task's knots and allocates
//! nothing).

use serde::{Deserialize, Serialize};

/// End conditions of a cubic spline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EndCondition {
    /// Third derivative continuous at the second and the last-but-one knot (MATLAB's `spline`);
    /// 3 knots give the parabola through them, 2 a line.
    NotAKnot,
    /// Zero second derivative at both ends.
    Natural,
    /// Given first derivatives at both ends.
    Clamped { start: f64, end: f64 },
}

/// How the task's reference points become a path (docs/method.md §2 and the rest-to-rest option of §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TaskSpline {
    /// The paper's choice: not-a-knot cubic (MATLAB's `spline`).
    #[default]
    NotAKnot,
    /// Natural cubic (zero curvature at the ends).
    Natural,
    /// Clamped cubic with zero end velocities: the Cartesian path itself starts and ends at rest,
    /// consistent with the joints' rest-to-rest splines, so that f2 converges as N grows.
    RestToRest,
}

impl TaskSpline {
    pub fn end_condition(self) -> EndCondition {
        match self {
            TaskSpline::NotAKnot => EndCondition::NotAKnot,
            TaskSpline::Natural => EndCondition::Natural,
            TaskSpline::RestToRest => EndCondition::Clamped { start: 0.0, end: 0.0 },
        }
    }
}

/// A fitted cubic spline through (t_i, y_i).
#[derive(Debug, Clone)]
pub struct CubicSpline {
    t: Vec<f64>,
    y: Vec<f64>,
    /// Second derivative at each knot.
    m: Vec<f64>,
}

impl CubicSpline {
    /// Fit through the knots. `t` must be strictly increasing with at least 2 knots (checked by the caller:
    /// the task validation names the field).
    pub fn fit(t: &[f64], y: &[f64], end: EndCondition) -> CubicSpline {
        assert!(t.len() >= 2 && t.len() == y.len());
        let n = t.len();
        let mut m = vec![0.0; n];
        match end {
            EndCondition::Natural => {
                if n > 2 {
                    let k = n - 2;
                    let (mut sub, mut diag, mut sup, mut rhs) =
                        (vec![0.0; k], vec![0.0; k], vec![0.0; k], vec![0.0; k]);
                    for r in 0..k {
                        let i = r + 1;
                        let (h0, h1) = (t[i] - t[i - 1], t[i + 1] - t[i]);
                        sub[r] = h0;
                        diag[r] = 2.0 * (h0 + h1);
                        sup[r] = h1;
                        rhs[r] = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
                    }
                    Tridiagonal::factor(&sub, &diag, &sup).solve(&mut rhs);
                    m[1..n - 1].copy_from_slice(&rhs);
                }
            }
            EndCondition::Clamped { start, end } => {
                clamped_rhs(t, y, start, end, &mut m);
                Tridiagonal::factor_clamped(t).solve(&mut m);
            }
            EndCondition::NotAKnot => not_a_knot_moments(t, y, &mut m),
        }
        CubicSpline {
            t: t.to_vec(),
            y: y.to_vec(),
            m,
        }
    }

    /// Value and first two derivatives at `x` (clamped to the knot range).
    pub fn eval(&self, x: f64) -> (f64, f64, f64) {
        let n = self.t.len();
        let x = x.clamp(self.t[0], self.t[n - 1]);
        // The interval [t_i, t_{i+1}] holding x.
        let i = match self.t.partition_point(|&tk| tk <= x) {
            0 => 0,
            p => (p - 1).min(n - 2),
        };
        let (t0, t1) = (self.t[i], self.t[i + 1]);
        let h = t1 - t0;
        let (a, b) = (t1 - x, x - t0);
        let (m0, m1, y0, y1) = (self.m[i], self.m[i + 1], self.y[i], self.y[i + 1]);
        let v = m0 * a * a * a / (6.0 * h)
            + m1 * b * b * b / (6.0 * h)
            + (y0 / h - m0 * h / 6.0) * a
            + (y1 / h - m1 * h / 6.0) * b;
        let d = -m0 * a * a / (2.0 * h) + m1 * b * b / (2.0 * h) + (y1 - y0) / h - (m1 - m0) * h / 6.0;
        let dd = (m0 * a + m1 * b) / h;
        (v, d, dd)
    }
}

/// The Thomas algorithm's factors of a tridiagonal matrix (its LU decomposition without pivoting: the
/// systems solved here are strictly diagonally dominant). Factored once where the matrix is fixed (the
/// joint splines' knots are the task's times, the same at every evaluation), solved for each right-hand
/// side; a solve gives, bit for bit, what factoring and solving in one sweep gives.
#[derive(Debug, Clone)]
pub struct Tridiagonal {
    sub: Vec<f64>,
    /// The pivots (U's diagonal).
    pivot: Vec<f64>,
    /// U's superdiagonal over its pivot (`upper[0]` unused).
    upper: Vec<f64>,
}

impl Tridiagonal {
    /// Factors of the matrix with diagonals `sub`, `diag`, `sup` (`sub[0]` and `sup[k-1]` unused).
    pub fn factor(sub: &[f64], diag: &[f64], sup: &[f64]) -> Self {
        let k = diag.len();
        debug_assert!(sub.len() >= k && sup.len() >= k);
        let (mut pivot, mut upper) = (vec![0.0; k], vec![0.0; k]);
        pivot[0] = diag[0];
        for i in 1..k {
            upper[i] = sup[i - 1] / pivot[i - 1];
            pivot[i] = diag[i] - sub[i] * upper[i];
        }
        Self {
            sub: sub[..k].to_vec(),
            pivot,
            upper,
        }
    }

    /// The moment equations of the clamped spline through knots `t` (given end slopes).
    fn factor_clamped(t: &[f64]) -> Self {
        let n = t.len();
        let (mut sub, mut diag, mut sup) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let h_first = t[1] - t[0];
        diag[0] = 2.0 * h_first;
        sup[0] = h_first;
        for i in 1..n - 1 {
            let (h0, h1) = (t[i] - t[i - 1], t[i + 1] - t[i]);
            sub[i] = h0;
            diag[i] = 2.0 * (h0 + h1);
            sup[i] = h1;
        }
        let h_last = t[n - 1] - t[n - 2];
        sub[n - 1] = h_last;
        diag[n - 1] = 2.0 * h_last;
        Self::factor(&sub, &diag, &sup)
    }

    /// Solve in place: `rhs` becomes the solution. Allocates nothing.
    pub fn solve(&self, rhs: &mut [f64]) {
        let k = self.pivot.len();
        rhs[0] /= self.pivot[0];
        for i in 1..k {
            rhs[i] = (rhs[i] - self.sub[i] * rhs[i - 1]) / self.pivot[i];
        }
        for i in (0..k - 1).rev() {
            rhs[i] -= self.upper[i + 1] * rhs[i + 1];
        }
    }
}

/// The right-hand side of the clamped spline's moment equations (s'(t_0) = d0, s'(t_n) = dn) into `m`.
fn clamped_rhs(t: &[f64], y: &[f64], d0: f64, dn: f64, m: &mut [f64]) {
    let n = t.len();
    m[0] = 6.0 * ((y[1] - y[0]) / (t[1] - t[0]) - d0);
    for i in 1..n - 1 {
        let (h0, h1) = (t[i] - t[i - 1], t[i + 1] - t[i]);
        m[i] = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
    }
    m[n - 1] = 6.0 * (dn - (y[n - 1] - y[n - 2]) / (t[n - 1] - t[n - 2]));
}

fn not_a_knot_moments(t: &[f64], y: &[f64], m: &mut [f64]) {
    let n = t.len();
    match n {
        2 => m.fill(0.0),
        3 => {
            // The one parabola through three points: constant second derivative.
            let (h0, h1) = (t[1] - t[0], t[2] - t[1]);
            let c = 2.0 * ((y[2] - y[1]) / h1 - (y[1] - y[0]) / h0) / (h0 + h1);
            m.fill(c);
        }
        _ => {
            // Interior equations for M_1..M_{n-2}, with M_0 and M_{n-1} eliminated through the
            // not-a-knot conditions (M_1−M_0)/h_0 = (M_2−M_1)/h_1 and its mirror at the end.
            let k = n - 2;
            let (mut sub, mut diag, mut sup, mut rhs) = (vec![0.0; k], vec![0.0; k], vec![0.0; k], vec![0.0; k]);
            for r in 0..k {
                let i = r + 1;
                let (h0, h1) = (t[i] - t[i - 1], t[i + 1] - t[i]);
                sub[r] = h0;
                diag[r] = 2.0 * (h0 + h1);
                sup[r] = h1;
                rhs[r] = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
            }
            let (h0, h1) = (t[1] - t[0], t[2] - t[1]);
            diag[0] += h0 * (h0 + h1) / h1;
            sup[0] -= h0 * h0 / h1;
            let (ha, hb) = (t[n - 2] - t[n - 3], t[n - 1] - t[n - 2]);
            diag[k - 1] += hb * (ha + hb) / ha;
            sub[k - 1] -= hb * hb / ha;
            Tridiagonal::factor(&sub, &diag, &sup).solve(&mut rhs);
            m[1..n - 1].copy_from_slice(&rhs);
            m[0] = ((h0 + h1) * m[1] - h0 * m[2]) / h1;
            m[n - 1] = ((ha + hb) * m[n - 2] - hb * m[n - 3]) / ha;
        }
    }
}

/// The joint trajectories' splines at the task's knots, factored once (per workspace: the knots are the
/// same at every evaluation of a placement problem).
#[derive(Debug, Clone)]
pub struct ClampedKnots {
    factors: Tridiagonal,
}

impl ClampedKnots {
    pub fn new(t: &[f64]) -> Self {
        Self {
            factors: Tridiagonal::factor_clamped(t),
        }
    }
}

/// The joint trajectory of Eqs. 11–12: the clamped cubic through (t_i, y_i) with zero end velocities,
/// differentiated at its own knots (`knots`: those `t`, factored). Writes ẏ into `yd` and ÿ into `ydd`;
/// allocates nothing. A joint that does not move along the path (the Puma's wrist on a position-only
/// task) has ẏ = ÿ = 0 without a solve: its equations' right-hand side is zero, and so is, exactly, what
/// the solve would give.
pub fn clamped_knot_derivatives(t: &[f64], y: &[f64], knots: &ClampedKnots, yd: &mut [f64], ydd: &mut [f64]) {
    let n = t.len();
    if y.iter().all(|&v| v == y[0]) {
        yd[..n].fill(0.0);
        ydd[..n].fill(0.0);
        return;
    }
    clamped_rhs(t, y, 0.0, 0.0, ydd);
    knots.factors.solve(&mut ydd[..n]);
    yd[0] = 0.0;
    for i in 1..n - 1 {
        let h = t[i + 1] - t[i];
        yd[i] = (y[i + 1] - y[i]) / h - h * (2.0 * ydd[i] + ydd[i + 1]) / 6.0;
    }
    yd[n - 1] = 0.0;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cubic(x: f64) -> (f64, f64, f64) {
        (
            1.0 - 2.0 * x + 0.5 * x * x + 0.3 * x * x * x,
            -2.0 + x + 0.9 * x * x,
            1.0 + 1.8 * x,
        )
    }

    fn uneven_knots() -> Vec<f64> {
        vec![0.0, 0.3, 1.1, 1.5, 2.6, 3.0, 4.2]
    }

    #[test]
    fn not_a_knot_reproduces_a_cubic_exactly() {
        let t = uneven_knots();
        let y: Vec<f64> = t.iter().map(|&x| cubic(x).0).collect();
        let s = CubicSpline::fit(&t, &y, EndCondition::NotAKnot);
        for i in 0..=100 {
            let x = 4.2 * i as f64 / 100.0;
            let (v, d, dd) = s.eval(x);
            let (ev, ed, edd) = cubic(x);
            assert!(
                (v - ev).abs() < 1e-12 && (d - ed).abs() < 1e-11 && (dd - edd).abs() < 1e-10,
                "x={x}"
            );
        }
        // Four knots: the one cubic through them.
        let t4 = [0.0, 0.7, 1.0, 2.0];
        let y4: Vec<f64> = t4.iter().map(|&x| cubic(x).0).collect();
        let s = CubicSpline::fit(&t4, &y4, EndCondition::NotAKnot);
        assert!((s.eval(1.6).0 - cubic(1.6).0).abs() < 1e-12);
    }

    #[test]
    fn not_a_knot_small_cases_are_line_and_parabola() {
        let s = CubicSpline::fit(&[0.0, 2.0], &[1.0, 5.0], EndCondition::NotAKnot);
        assert!((s.eval(0.5).0 - 2.0).abs() < 1e-15);
        let p = |x: f64| 3.0 - x + 2.0 * x * x;
        let t = [0.0, 0.4, 1.5];
        let s = CubicSpline::fit(&t, &t.map(p), EndCondition::NotAKnot);
        for x in [0.1, 0.9, 1.3] {
            assert!((s.eval(x).0 - p(x)).abs() < 1e-13);
            assert!((s.eval(x).2 - 4.0).abs() < 1e-12);
        }
    }

    #[test]
    fn clamped_reproduces_a_cubic_with_its_end_slopes() {
        let t = uneven_knots();
        let y: Vec<f64> = t.iter().map(|&x| cubic(x).0).collect();
        let s = CubicSpline::fit(
            &t,
            &y,
            EndCondition::Clamped {
                start: cubic(0.0).1,
                end: cubic(4.2).1,
            },
        );
        for x in [0.05, 0.7, 2.0, 3.9] {
            assert!((s.eval(x).0 - cubic(x).0).abs() < 1e-12);
            assert!((s.eval(x).1 - cubic(x).1).abs() < 1e-11);
        }
    }

    #[test]
    fn natural_has_zero_end_curvature_and_interpolates() {
        let t = uneven_knots();
        let y: Vec<f64> = t.iter().map(|&x| (x * 1.3).sin()).collect();
        let s = CubicSpline::fit(&t, &y, EndCondition::Natural);
        assert!(s.eval(0.0).2.abs() < 1e-14 && s.eval(4.2).2.abs() < 1e-12);
        for (tk, yk) in t.iter().zip(&y) {
            assert!((s.eval(*tk).0 - yk).abs() < 1e-14);
        }
        // Continuity of the first derivative across a knot.
        let (_, dl, _) = s.eval(1.1 - 1e-9);
        let (_, dr, _) = s.eval(1.1 + 1e-9);
        assert!((dl - dr).abs() < 1e-7);
    }

    #[test]
    fn a_factored_tridiagonal_solve_satisfies_its_equations() {
        // Checked against the matrix itself, multiplied out: A·x = b to rounding, for two right-hand sides
        // solved with the same factors.
        let (sub, diag, sup) = (
            [0.0, 1.0, -0.5, 2.0, 0.3],
            [4.0, 5.0, 3.0, 6.0, 2.5],
            [1.5, 2.0, 0.7, -1.0, 0.0],
        );
        let a = Tridiagonal::factor(&sub, &diag, &sup);
        for b in [[1.0, -2.0, 0.5, 3.0, -1.0], [0.0, 0.0, 7.0, 0.0, 0.0]] {
            let mut x = b;
            a.solve(&mut x);
            for i in 0..5 {
                let lower = if i > 0 { sub[i] * x[i - 1] } else { 0.0 };
                let upper = if i < 4 { sup[i] * x[i + 1] } else { 0.0 };
                assert!((lower + diag[i] * x[i] + upper - b[i]).abs() < 1e-14, "row {i}");
            }
        }
    }

    #[test]
    fn a_joint_that_does_not_move_has_exactly_the_derivatives_the_solve_gives() {
        let t = uneven_knots();
        let knots = ClampedKnots::new(&t);
        let y = vec![0.37; t.len()];
        let (mut yd, mut ydd) = (vec![1.0; t.len()], vec![1.0; t.len()]);
        clamped_knot_derivatives(&t, &y, &knots, &mut yd, &mut ydd);
        // What the equations give without the shortcut, bit for bit.
        let mut solved = vec![0.0; t.len()];
        clamped_rhs(&t, &y, 0.0, 0.0, &mut solved);
        knots.factors.solve(&mut solved);
        for i in 0..t.len() {
            assert_eq!(ydd[i].to_bits(), solved[i].to_bits(), "i={i}");
            assert_eq!(yd[i].to_bits(), 0.0f64.to_bits(), "i={i}");
        }
    }

    #[test]
    fn knot_derivatives_match_the_fitted_clamped_spline() {
        let t = uneven_knots();
        let y: Vec<f64> = t.iter().map(|&x| (x * 0.8).cos() + 0.1 * x).collect();
        let s = CubicSpline::fit(&t, &y, EndCondition::Clamped { start: 0.0, end: 0.0 });
        let knots = ClampedKnots::new(&t);
        let (mut yd, mut ydd) = (vec![0.0; t.len()], vec![0.0; t.len()]);
        clamped_knot_derivatives(&t, &y, &knots, &mut yd, &mut ydd);
        for i in 0..t.len() {
            let (_, d, dd) = s.eval(t[i]);
            assert!((yd[i] - d).abs() < 1e-12, "i={i}: {} vs {d}", yd[i]);
            assert!((ydd[i] - dd).abs() < 1e-11, "i={i}");
        }
        // Finite differences of the spline's value against its own derivative in the interior.
        let hh = 1e-6;
        for x in [0.2, 1.3, 3.3] {
            let fd = (s.eval(x + hh).0 - s.eval(x - hh).0) / (2.0 * hh);
            assert!((fd - s.eval(x).1).abs() < 1e-8);
        }
    }
}
