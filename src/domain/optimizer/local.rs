//! The minimisation phase (docs/method.md §7): a local minimum of the value among feasible points of the box.
//!
//! Projected BFGS in the spirit of the method of feasible directions: the search direction is the
//! quasi-Newton one restricted to the coordinates not held by an active bound, every trial point is
//! projected onto the box, and the backtracking (Armijo) line search treats an infeasible trial point as
//! a failed one, so the iterates stay feasible. Gradients are forward differences (D evaluations), their
//! probes sampled with [`Objective::sample_near`]. Beyond plain BFGS (docs/method.md §9.8):
//! - where the objective says its value is the largest of smooth pieces ([`Objective::largest_pieces`]:
//!   f3 for k > 0, one piece per sample of the path), the same probes give each piece's gradient, and the
//!   step is the minimax one (`minimax_direction`): the least of the largest piece's linearisation plus
//!   the quasi-Newton model, whose BFGS update learns the curvature of the pieces' Lagrangian. Plain BFGS
//!   on such a value zigzags across the kinks where the largest piece changes, and the optima of k > 0
//!   lie on them; the minimax step runs along them (halving a solve's evaluations; docs/optimizer.md,
//!   "Minimax steps on f3's pieces");
//! - elsewhere, where the steepest descent fails at once on a kink, a step along the kink from the
//!   gradients of its two sides (`kink_step`).

use super::bfgs::{ARMIJO, active_set, backtrack, bfgs_update, fd_gradient, identity, quasi_newton_direction};
use super::{
    Bounds, Counted, Flow, Interrupt, Mode, Objective, OptimizeError, Point, Sample, SearchPhase, clamp_unit, dot,
    norm_inf,
};

/// Knobs of the minimisation phase (all in unit-box coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalOptions {
    /// Iteration cap: at the budget of a few thousand evaluations per global run, a phase that has not
    /// converged in this many quasi-Newton steps is better handed to the tunneling phase.
    pub max_iterations: u32,
    /// Forward-difference step.
    pub fd_step: f64,
    /// Stop where the projected gradient's largest component is below this.
    pub gradient_tolerance: f64,
    /// Stop where one step lowers the value by less than this, relative to 1 + |value|.
    pub value_tolerance: f64,
    /// Largest step in any coordinate, as a fraction of the box.
    pub max_step: f64,
}

/// Most trial points of one line search of the minimisation phase: 16 halvings reach 1.5e-5 of the first
/// trial step, far below the finite-difference noise of a step that still descends.
const MAX_BACKTRACKS: u32 = 16;

impl Default for LocalOptions {
    fn default() -> Self {
        Self {
            max_iterations: 40,
            fd_step: 1e-6,
            gradient_tolerance: 1e-7,
            value_tolerance: 1e-10,
            max_step: 0.25,
        }
    }
}

/// The phase on already-counted evaluations. `u0` must be acceptable to `mode` (feasible for
/// `Constrained`). Its accepted steps are reported as steps of `phase`: a restart's local search belongs
/// to the tunneling phase it continues.
pub(crate) fn minimize<const D: usize, O: Objective<D>>(
    c: &mut Counted<'_, D, O>,
    u0: Point<D>,
    s0: Sample,
    mode: Mode,
    opts: &LocalOptions,
    phase: SearchPhase,
) -> Result<(Point<D>, Sample), Flow<D>> {
    let Some(mut f) = mode.local_score(&s0) else {
        return Ok((u0, s0));
    };
    let free = c.free();
    let (mut u, mut s) = (u0, s0);
    let (mut g, mut pieces) = gradient(c, &u, f, mode, opts, &[])?;
    let mut h = identity::<D>();
    let mut scaled = false;
    let mut iteration = 0;
    while iteration < opts.max_iterations {
        iteration += 1;
        // The direction, the gradient it follows (a combination of the pieces' where the value has
        // them), and the pieces' multipliers.
        let (d, lagrangian, lambda, reset) = match &pieces {
            Some(p) => {
                let (d, lagrangian, lambda) = minimax_direction(&h, p, &u, &free);
                if norm_inf(&lagrangian) <= opts.gradient_tolerance {
                    break;
                }
                (d, lagrangian, Some(lambda), false)
            }
            None => {
                let active = active_set(&u, &g, &free);
                let pg: Point<D> = std::array::from_fn(|i| if active[i] { 0.0 } else { g[i] });
                if norm_inf(&pg) <= opts.gradient_tolerance {
                    break;
                }
                let (d, reset) = quasi_newton_direction(&mut h, &g, &active);
                (d, pg, None, reset)
            }
        };
        // The decrease the linear model predicts for a step (the Armijo condition's slope term).
        let predicted = |step: &Point<D>| match &pieces {
            Some(p) => p.linear_model(step) - f,
            None => dot(&g, step),
        };
        let alpha = (opts.max_step / norm_inf(&d)).min(1.0);
        let accepted = backtrack(&u, &d, alpha, MAX_BACKTRACKS, |t, step, _| {
            let st = c.probe(t, mode)?;
            Ok::<_, Flow<D>>(
                mode.local_score(&st)
                    .filter(|&ft| ft <= f + ARMIJO * predicted(step))
                    .map(|ft| (*t, st, ft)),
            )
        })?;
        let Some((t, st, ft)) = accepted else {
            if pieces.is_some() {
                if h == identity() {
                    // The model of every piece's gradient already says where the kinks run: a step along
                    // its steepest descent that fails is the end of the phase.
                    break;
                }
                h = identity();
                continue;
            }
            if reset || h == identity() {
                // Along the steepest descent already: nothing has changed, so another iteration would
                // evaluate the very same trial points and fail again. Unless u sits on a kink.
                let Some((t, st, ft)) = kink_step(c, &u, f, &lagrangian, mode, opts)? else {
                    break;
                };
                c.accepted(mode, phase);
                let (gt, pt) = gradient(c, &t, ft, mode, opts, &[])?;
                let decrease = f - ft;
                (u, s, f, g, pieces) = (t, st, ft, gt, pt);
                (h, scaled) = (identity(), false);
                if decrease <= opts.value_tolerance * (1.0 + f.abs()) {
                    break;
                }
                continue;
            }
            // The curvature model misled the search: retry once along the steepest descent.
            h = identity();
            continue;
        };
        c.accepted(mode, phase);
        // The pieces the step's model leant on are modelled at t too, so that the change of their
        // combined gradient is the curvature BFGS learns (the Lagrangian's, Nocedal & Wright §18.3).
        let support = pieces.as_ref().zip(lambda.as_ref()).map(|(p, l)| p.support(l));
        let keep = support.as_ref().map_or(&[][..], |(index, n)| &index[..*n]);
        let (gt, pt) = gradient(c, &t, ft, mode, opts, keep)?;
        let step: Point<D> = std::array::from_fn(|i| t[i] - u[i]);
        let dg: Point<D> = match (&pieces, &lambda, &pt) {
            (Some(p), Some(l), Some(q)) => {
                lagrangian_change(p, l, q).unwrap_or_else(|| std::array::from_fn(|i| gt[i] - g[i]))
            }
            _ => std::array::from_fn(|i| gt[i] - g[i]),
        };
        if !scaled {
            // Scale the first inverse Hessian to the observed curvature (Nocedal & Wright, Eq. 6.20),
            // so that the next trial step has about the right length.
            let (sy, yy) = (dot(&step, &dg), dot(&dg, &dg));
            if sy > 0.0 && yy > 0.0 {
                h = identity();
                for (i, row) in h.iter_mut().enumerate() {
                    row[i] = sy / yy;
                }
                scaled = true;
            }
        }
        bfgs_update(&mut h, &step, &dg);
        let decrease = f - ft;
        (u, s, f, g, pieces) = (t, st, ft, gt, pt);
        if decrease <= opts.value_tolerance * (1.0 + f.abs()) {
            break;
        }
    }
    Ok((u, s))
}

/// Most pieces a local phase models at a point: [`NEW_PIECES`] found there and those the step that led
/// there leant on, which are one to three on the paper's experiments (docs/performance.md, "Measurements
/// behind tuned constants").
const MAX_PIECES: usize = 8;

/// The largest pieces a local phase picks at each point: f3's pieces of least manipulability. Its value:
/// docs/performance.md, "Measurements behind tuned constants".
const NEW_PIECES: usize = 5;

/// The smooth pieces of a value that is their maximum (f3: f1 is the least manipulability over the path,
/// Eq. 2), at a point: which they are, their values, and their forward-difference gradients from the
/// probes of the value's own gradient. The largest piece is the value itself.
#[derive(Debug, Clone, Copy)]
struct Pieces<const D: usize> {
    n: usize,
    index: [usize; MAX_PIECES],
    value: [f64; MAX_PIECES],
    gradient: [Point<D>; MAX_PIECES],
}

impl<const D: usize> Pieces<D> {
    /// The linear model's value after `step`: the largest piece's linearisation.
    fn linear_model(&self, step: &Point<D>) -> f64 {
        (0..self.n).fold(f64::NEG_INFINITY, |m, p| {
            m.max(self.value[p] + dot(&self.gradient[p], step))
        })
    }

    /// The pieces of positive multiplier.
    fn support(&self, lambda: &[f64; MAX_PIECES]) -> ([usize; MAX_PIECES], usize) {
        let mut index = [0; MAX_PIECES];
        let mut n = 0;
        for p in 0..self.n {
            if lambda[p] > 0.0 {
                index[n] = self.index[p];
                n += 1;
            }
        }
        (index, n)
    }
}

/// The change of the Lagrangian's gradient Σ λ_p ∇φ_p from the pieces `p` at the step's start to the
/// same pieces `q` at its end; None where `q` lacks one of positive multiplier.
fn lagrangian_change<const D: usize>(p: &Pieces<D>, lambda: &[f64; MAX_PIECES], q: &Pieces<D>) -> Option<Point<D>> {
    let mut y = [0.0; D];
    for a in 0..p.n {
        if lambda[a] <= 0.0 {
            continue;
        }
        let b = (0..q.n).find(|&b| q.index[b] == p.index[a])?;
        for i in 0..D {
            y[i] += lambda[a] * (q.gradient[b][i] - p.gradient[a][i]);
        }
    }
    Some(y)
}

/// The forward-difference gradient of the value at `u` (value `f`), and, where the objective says the
/// value is the largest of smooth pieces (in `Constrained` mode only), the pieces `keep` and the
/// largest ones at `u` with their gradients from the same probes (no evaluation more). `u` must be the
/// point evaluated last.
fn gradient<const D: usize, O: Objective<D>>(
    c: &mut Counted<'_, D, O>,
    u: &Point<D>,
    f: f64,
    mode: Mode,
    opts: &LocalOptions,
    keep: &[usize],
) -> Result<(Point<D>, Option<Pieces<D>>), Flow<D>> {
    let mut pieces = None;
    if let Mode::Constrained { .. } = mode {
        let mut largest = [0; NEW_PIECES];
        let found = c.largest_pieces(u, &mut largest);
        let mut index = [0; MAX_PIECES];
        let mut n = 0;
        for &i in keep.iter().chain(&largest[..found]) {
            if n < MAX_PIECES && !index[..n].contains(&i) {
                index[n] = i;
                n += 1;
            }
        }
        let mut value = [0.0; MAX_PIECES];
        if found > 0 && c.piece_values(u, &index[..n], &mut value[..n]) {
            pieces = Some(Pieces {
                n,
                index,
                value,
                gradient: [[0.0; D]; MAX_PIECES],
            });
        }
    }
    let free = c.free();
    // Each coordinate's probe that the difference quotient used: its direction (0 where none did) and
    // the pieces' values there.
    let mut sign = [0.0; D];
    let mut at_probe = [[0.0; MAX_PIECES]; D];
    let mut read = true;
    let g = fd_gradient(u, f, opts.fd_step, &free, |t| {
        let v = c.probe_near(t, u, mode).map(|st| mode.local_score(&st))?;
        if let (Some(_), Some(p)) = (v, &pieces) {
            if let Some(i) = (0..D).find(|&i| t[i] != u[i]) {
                sign[i] = if t[i] > u[i] { 1.0 } else { -1.0 };
                read &= c.piece_values(t, &p.index[..p.n], &mut at_probe[i][..p.n]);
            }
        }
        Ok::<_, Flow<D>>(v)
    })?;
    if let Some(p) = &mut pieces {
        if !read {
            return Ok((g, None));
        }
        for a in 0..p.n {
            for i in 0..D {
                // As `fd_gradient` forms the value's quotient.
                p.gradient[a][i] = if sign[i] == 0.0 {
                    0.0
                } else {
                    sign[i] * (at_probe[i][a] - p.value[a]) / opts.fd_step
                };
            }
        }
    }
    Ok((g, pieces))
}

/// The minimax step: the step d that minimises the largest piece's linearisation plus
/// ½·dᵀBd (B the inverse of the quasi-Newton model `h`) on the coordinates not held by a bound, from
/// its dual (a concave quadratic over the simplex of the pieces' multipliers λ): d = −H·Σ λ_p ∇φ_p.
/// Where the value is one smooth piece this is the quasi-Newton step; on a kink it runs along it
/// instead of across, which plain BFGS on the value does (its gradient jumps there). Returns d, the
/// Lagrangian's gradient Σ λ_p ∇φ_p on the free coordinates, and λ. A coordinate is held where it is at
/// a bound that the multipliers found with every coordinate free would push it out of.
fn minimax_direction<const D: usize>(
    h: &[[f64; D]; D],
    p: &Pieces<D>,
    u: &Point<D>,
    free: &[bool; D],
) -> (Point<D>, Point<D>, [f64; MAX_PIECES]) {
    let fixed: [bool; D] = std::array::from_fn(|i| !free[i]);
    let unbounded = minimax_on(h, p, &fixed);
    let active = active_set(u, &unbounded.1, free);
    if active == fixed {
        return unbounded;
    }
    minimax_on(h, p, &active)
}

/// [`minimax_direction`] with the coordinates `held` fixed.
fn minimax_on<const D: usize>(
    h: &[[f64; D]; D],
    p: &Pieces<D>,
    held: &[bool; D],
) -> (Point<D>, Point<D>, [f64; MAX_PIECES]) {
    let n = p.n;
    let g: [Point<D>; MAX_PIECES] =
        std::array::from_fn(|a| std::array::from_fn(|i| if held[i] { 0.0 } else { p.gradient[a][i] }));
    // H·∇φ_b on the free coordinates, and Q_ab = ∇φ_aᵀ·H·∇φ_b.
    let hg: [Point<D>; MAX_PIECES] =
        std::array::from_fn(|b| std::array::from_fn(|i| if held[i] || b >= n { 0.0 } else { dot(&h[i], &g[b]) }));
    let mut q = [[0.0; MAX_PIECES]; MAX_PIECES];
    for a in 0..n {
        for b in 0..n {
            q[a][b] = dot(&g[a], &hg[b]);
        }
    }
    let lambda = simplex_multipliers(&q, &p.value, n);
    let mut lagrangian = [0.0; D];
    let mut d = [0.0; D];
    for a in 0..n {
        for i in 0..D {
            lagrangian[i] += lambda[a] * g[a][i];
            d[i] -= lambda[a] * hg[a][i];
        }
    }
    (d, lagrangian, lambda)
}

/// The maximiser over the simplex (λ ≥ 0, Σλ = 1) of λᵀφ − ½·λᵀQλ, Q positive semi-definite, n ≤
/// [`MAX_PIECES`]: by its support, trying supports from the smallest up (one to three pieces at the
/// paper's experiments, [`MAX_PIECES`]) and taking the first whose equality-constrained solution is non-negative and leaves no
/// piece outside it above the model's level (the KKT conditions, sufficient for a concave problem). A
/// ridge of 1e-12 of Q's largest diagonal makes every support's system regular (Q's rank is at most the
/// dimension, below the number of pieces).
fn simplex_multipliers(q: &[[f64; MAX_PIECES]; MAX_PIECES], phi: &[f64; MAX_PIECES], n: usize) -> [f64; MAX_PIECES] {
    let scale = (0..n).fold(0.0, |m: f64, a| m.max(q[a][a]));
    let ridge = 1e-12 * scale.max(f64::MIN_POSITIVE);
    let tolerance = 1e-12 * (1.0 + phi[..n].iter().fold(0.0, |m: f64, v| m.max(v.abs())));
    for size in 1..=n {
        for mask in 1u32..(1 << n) {
            if mask.count_ones() as usize != size {
                continue;
            }
            let support: [usize; MAX_PIECES] = {
                let mut s = [0; MAX_PIECES];
                let mut m = 0;
                for a in 0..n {
                    if mask & (1 << a) != 0 {
                        s[m] = a;
                        m += 1;
                    }
                }
                s
            };
            // [Q_SS + ridge·I, 1; 1ᵀ, 0]·[λ_S; t] = [φ_S; 1]: every piece of the support at the level t.
            let m = size + 1;
            let mut a = [[0.0; MAX_PIECES + 2]; MAX_PIECES + 1];
            for r in 0..size {
                for col in 0..size {
                    a[r][col] = q[support[r]][support[col]] + if r == col { ridge } else { 0.0 };
                }
                a[r][size] = 1.0;
                a[r][m] = phi[support[r]];
            }
            for col in 0..size {
                a[size][col] = 1.0;
            }
            a[size][m] = 1.0;
            let Some(x) = solve_small(&mut a, m) else {
                continue;
            };
            if x[..size].iter().any(|&l| l < -1e-14) {
                continue;
            }
            let mut lambda = [0.0; MAX_PIECES];
            for r in 0..size {
                lambda[support[r]] = x[r].max(0.0);
            }
            let level = x[size];
            // A piece outside the support: φ_j − (Qλ)_j is its linearisation at the step.
            let above = (0..n).any(|j| {
                mask & (1 << j) == 0 && phi[j] - (0..n).map(|b| q[j][b] * lambda[b]).sum::<f64>() > level + tolerance
            });
            if !above {
                return lambda;
            }
        }
    }
    // Not reached in exact arithmetic; the largest piece alone is the smooth step.
    let largest = (0..n).fold(0, |best, a| if phi[a] > phi[best] { a } else { best });
    let mut lambda = [0.0; MAX_PIECES];
    lambda[largest] = 1.0;
    lambda
}

/// Gaussian elimination with partial pivoting of the m×m system whose right-hand side is column m of
/// `a`; None where it is singular.
fn solve_small(a: &mut [[f64; MAX_PIECES + 2]; MAX_PIECES + 1], m: usize) -> Option<[f64; MAX_PIECES + 1]> {
    for col in 0..m {
        let pivot = (col..m).fold(
            col,
            |best, r| if a[r][col].abs() > a[best][col].abs() { r } else { best },
        );
        if a[pivot][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, pivot);
        for r in col + 1..m {
            let factor = a[r][col] / a[col][col];
            for c in col..=m {
                a[r][c] -= factor * a[col][c];
            }
        }
    }
    let mut x = [0.0; MAX_PIECES + 1];
    for r in (0..m).rev() {
        let tail: f64 = (r + 1..m).map(|c| a[r][c] * x[c]).sum();
        x[r] = (a[r][m] - tail) / a[r][r];
    }
    Some(x)
}

/// Length (unit box) of the step along the steepest descent to the far side of a kink.
const KINK_STEP: f64 = 1e-4;

/// A step along a kink, where the steepest descent `-pg` (the projected gradient at `u`, value `f`) fails
/// at once although the gradient is far from zero: f3 is not smooth where the sample of least
/// manipulability changes (f1 is a minimum over the path, Eq. 2), and the optima of k > 0 often lie on
/// such a kink. The gradient at a point `KINK_STEP` along the steepest descent is that of the kink's
/// other side; the least-norm point m of the segment between the two gradients is the steepest
/// descent of the two sides together (a bundle of two subgradients), and −m runs along the kink. None
/// where m vanishes (the kink's own minimum) or no step along −m descends.
fn kink_step<const D: usize, O: Objective<D>>(
    c: &mut Counted<'_, D, O>,
    u: &Point<D>,
    f: f64,
    pg: &Point<D>,
    mode: Mode,
    opts: &LocalOptions,
) -> Result<Option<(Point<D>, Sample, f64)>, Flow<D>> {
    let norm = dot(pg, pg).sqrt();
    let mut across: Point<D> = std::array::from_fn(|i| u[i] - KINK_STEP * pg[i] / norm);
    clamp_unit(&mut across);
    if across == *u {
        return Ok(None);
    }
    let Some(fa) = mode.local_score(&c.probe(&across, mode)?) else {
        return Ok(None);
    };
    let free = c.free();
    let ga = fd_gradient(&across, fa, opts.fd_step, &free, |p| {
        c.probe_near(p, &across, mode).map(|sp| mode.local_score(&sp))
    })?;
    // The other side's gradient on the coordinates free at u.
    let ga: Point<D> = std::array::from_fn(|i| if pg[i] == 0.0 { 0.0 } else { ga[i] });
    let diff: Point<D> = std::array::from_fn(|i| pg[i] - ga[i]);
    let dd = dot(&diff, &diff);
    let lambda = if dd > 0.0 {
        (-dot(&ga, &diff) / dd).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let m: Point<D> = std::array::from_fn(|i| ga[i] + lambda * diff[i]);
    let mm = dot(&m, &m);
    if norm_inf(&m) <= opts.gradient_tolerance || dot(&m, pg) <= 0.0 {
        return Ok(None);
    }
    let alpha = (opts.max_step / norm_inf(&m)).min(1.0);
    let down: Point<D> = m.map(|v| -v);
    backtrack(u, &down, alpha, MAX_BACKTRACKS, |t, _, alpha| {
        let st = c.probe(t, mode)?;
        Ok(mode
            .local_score(&st)
            .filter(|&ft| ft <= f - ARMIJO * alpha * mm)
            .map(|ft| (*t, st, ft)))
    })
}

/// One minimisation phase from `start` on its own: a local minimum of the value subject to
/// violation = 0 inside `bounds`. Returns the point, its sample and the evaluations used.
pub fn local_minimum<const D: usize, O: Objective<D>>(
    objective: &mut O,
    start: [f64; D],
    bounds: Bounds<D>,
    opts: &LocalOptions,
    max_evaluations: u64,
    cancelled: &dyn Fn() -> bool,
) -> Result<([f64; D], Sample, u64), OptimizeError> {
    let mut ignore = |_: &_| {};
    let mut c = Counted::new(objective, bounds, max_evaluations, cancelled, &mut ignore);
    let u0 = c.to_unit(&start);
    let run = (|| -> Result<(Point<D>, Sample), Flow<D>> {
        let s0 = c.probe(&u0, Mode::Constrained { penalty: 0.0 })?;
        if !s0.feasible() {
            return Err(Flow::Interrupt(Interrupt::EvaluationCap));
        }
        minimize(
            &mut c,
            u0,
            s0,
            Mode::Constrained { penalty: 0.0 },
            opts,
            SearchPhase::Minimization,
        )
    })();
    match run {
        Err(Flow::Interrupt(Interrupt::Cancelled)) => Err(OptimizeError::Cancelled),
        _ => match c.best {
            Some((u, s)) => Ok((c.to_user(&u), s, c.evaluations)),
            None => Err(OptimizeError::Infeasible {
                violation: c.least_violation.map_or(f64::INFINITY, |(_, s)| s.violation),
                point: c.least_violation.map(|(u, _)| c.to_user(&u).to_vec()),
            }),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::optimizer::Bounds;

    #[test]
    fn a_kink_does_not_stop_the_phase() {
        // f = 10·|x − 0.5| + (y − 0.2)², started on the kink x = 0.5 at y = 0.9: the steepest descent of
        // either side crosses the kink and climbs at once (10 against 1.4), so without the kink step the
        // phase ends where it started. Along the kink it runs down to the minimum (0.5, 0.2).
        let evaluations = std::cell::Cell::new(0);
        let mut f = |x: &[f64; 2]| {
            evaluations.set(evaluations.get() + 1);
            Sample {
                value: 10.0 * (x[0] - 0.5).abs() + (x[1] - 0.2) * (x[1] - 0.2),
                violation: 0.0,
            }
        };
        let bounds = Bounds::new([0.0, 0.0], [1.0, 1.0]);
        let (x, s, used) =
            local_minimum(&mut f, [0.5, 0.9], bounds, &LocalOptions::default(), 10_000, &|| false).unwrap();
        assert!((x[0] - 0.5).abs() < 1e-6 && (x[1] - 0.2).abs() < 1e-3, "{x:?}");
        assert!(s.value < 1e-5, "{}", s.value);
        assert_eq!(used, evaluations.get());
    }

    /// Charalambous and Conn's minimax problem CB2 (1978): the largest of three smooth pieces, whose
    /// minimum (1.1390360, 0.8995936), f = 1.9522245, lies on the kink of two of them, as f3's optima
    /// do. With `pieces`, it says what they are.
    struct Cb2 {
        pieces: bool,
        last: Option<[f64; 2]>,
        evaluations: u64,
    }

    impl Cb2 {
        fn piece(x: &[f64; 2], p: usize) -> f64 {
            match p {
                0 => x[0].powi(2) + x[1].powi(4),
                1 => (2.0 - x[0]).powi(2) + (2.0 - x[1]).powi(2),
                _ => 2.0 * (x[1] - x[0]).exp(),
            }
        }
    }

    impl Objective<2> for Cb2 {
        fn sample(&mut self, x: &[f64; 2]) -> Sample {
            self.evaluations += 1;
            self.last = Some(*x);
            Sample {
                value: (0..3).map(|p| Self::piece(x, p)).fold(f64::NEG_INFINITY, f64::max),
                violation: 0.0,
            }
        }
        fn largest_pieces(&self, x: &[f64; 2], index: &mut [usize]) -> usize {
            if !self.pieces || self.last != Some(*x) {
                return 0;
            }
            let mut order = [0, 1, 2];
            order.sort_by(|&a, &b| Self::piece(x, b).total_cmp(&Self::piece(x, a)));
            let n = index.len().min(3);
            index[..n].copy_from_slice(&order[..n]);
            n
        }
        fn piece_values(&self, x: &[f64; 2], index: &[usize], value: &mut [f64]) -> bool {
            if self.last != Some(*x) {
                return false;
            }
            for (v, &p) in value.iter_mut().zip(index) {
                *v = Self::piece(x, p);
            }
            true
        }
    }

    fn cb2(pieces: bool) -> ([f64; 2], Sample, u64) {
        let mut f = Cb2 {
            pieces,
            last: None,
            evaluations: 0,
        };
        let bounds = Bounds::new([-1.0, -1.0], [3.0, 3.0]);
        let (x, s, used) =
            local_minimum(&mut f, [2.0, 0.0], bounds, &LocalOptions::default(), 10_000, &|| false).unwrap();
        assert_eq!(used, f.evaluations);
        (x, s, used)
    }

    #[test]
    fn the_pieces_model_runs_down_a_kink_to_the_minimax_optimum() {
        let (x, s, used) = cb2(true);
        assert!(
            (s.value - 1.9522245).abs() < 1e-6,
            "{} after {used} evaluations",
            s.value
        );
        assert!(
            (x[0] - 1.1390360).abs() < 1e-4 && (x[1] - 0.8995936).abs() < 1e-4,
            "{x:?}"
        );
        // The premise: the same phase on the value alone ends next to its start (measured: 3.99998 after
        // 22 evaluations; 21 with pieces), on the kink of the first two pieces (both 4 at (2, 0)).
        let (_, plain, plain_used) = cb2(false);
        println!(
            "CB2: with pieces {} in {used} evaluations, without {} in {plain_used}",
            s.value, plain.value
        );
        assert!(plain.value > s.value + 1.0, "without pieces {}", plain.value);
    }

    #[test]
    fn the_simplex_multipliers_are_the_two_piece_closed_form_and_meet_the_kkt_conditions() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for _ in 0..500 {
            // Q = GᵀG of random 4-D gradients: positive semi-definite, of rank ≤ 4.
            let n = rng.random_range(2..=MAX_PIECES);
            let g: Vec<[f64; 4]> = (0..n)
                .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)))
                .collect();
            let mut q = [[0.0; MAX_PIECES]; MAX_PIECES];
            for a in 0..n {
                for b in 0..n {
                    q[a][b] = dot(&g[a], &g[b]);
                }
            }
            let phi: [f64; MAX_PIECES] = std::array::from_fn(|a| if a < n { rng.random_range(-0.3..0.0) } else { 0.0 });
            let lambda = simplex_multipliers(&q, &phi, n);
            assert!(lambda.iter().all(|&l| l >= 0.0) && (lambda.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            // Each piece's linearisation at the step, φ_a − (Qλ)_a: the largest at the support's level.
            let c: Vec<f64> = (0..n)
                .map(|a| phi[a] - (0..n).map(|b| q[a][b] * lambda[b]).sum::<f64>())
                .collect();
            let level = c.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            for a in 0..n {
                if lambda[a] > 1e-9 {
                    assert!((c[a] - level).abs() < 1e-8, "{c:?} {lambda:?}");
                }
            }
            if n == 2 {
                let (a, b, m) = (q[0][0], q[1][1], q[0][1]);
                let closed = ((phi[0] - phi[1] + b - m) / (a + b - 2.0 * m)).clamp(0.0, 1.0);
                assert!((lambda[0] - closed).abs() < 1e-8, "{} against {closed}", lambda[0]);
            }
        }
    }

    /// A bowl whose probes (`sample_near`) read 0.01 low: a probe's value may be off by the objective's
    /// noise, so it steers the gradient but is never a point found.
    struct LowProbes;
    impl Objective<2> for LowProbes {
        fn sample(&mut self, x: &[f64; 2]) -> Sample {
            Sample {
                value: (x[0] - 0.3).powi(2) + (x[1] - 0.6).powi(2),
                violation: 0.0,
            }
        }
        fn sample_near(&mut self, x: &[f64; 2], _base: &[f64; 2]) -> Option<Sample> {
            let s = self.sample(x);
            Some(Sample {
                value: s.value - 0.01,
                ..s
            })
        }
    }

    #[test]
    fn a_probe_is_never_the_point_found() {
        let bounds = Bounds::new([0.0, 0.0], [1.0, 1.0]);
        let (x, s, _) = local_minimum(
            &mut LowProbes,
            [0.9, 0.1],
            bounds,
            &LocalOptions::default(),
            10_000,
            &|| false,
        )
        .unwrap();
        assert_eq!(s, LowProbes.sample(&x), "the point found is one sampled as itself");
    }
}
