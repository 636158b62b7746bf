//! The minimisation phase (METHOD §7.1): a local minimum of the value among feasible points of the box.
//!
//! Projected BFGS in the spirit of the method of feasible directions: the search direction is the
//! quasi-Newton one restricted to the coordinates not held by an active bound, every trial point is
//! projected onto the box, and the backtracking (Armijo) line search treats an infeasible trial point as
//! a failed one, so the iterates stay feasible. Gradients are forward differences (D evaluations).

use super::{
    Bounds, Counted, Flow, Interrupt, Mode, Objective, OptimizeError, Point, Sample, SearchPhase, bfgs_update,
    clamp_unit, dot, fd_gradient, identity, norm_inf,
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

const ARMIJO: f64 = 1e-4;
const MAX_BACKTRACKS: u32 = 16;

/// Coordinates held by a bound: at the lower bound with the gradient pushing down, or at the upper
/// bound with it pushing up (or fixed by a zero-width bound).
pub(crate) fn active_set<const D: usize>(u: &Point<D>, g: &Point<D>, free: &[bool; D]) -> [bool; D] {
    std::array::from_fn(|i| !free[i] || (u[i] <= 0.0 && g[i] > 0.0) || (u[i] >= 1.0 && g[i] < 0.0))
}

/// d = −H·g on the free coordinates, falling back to steepest descent where H's direction does not
/// descend. Returns whether the fallback was taken.
pub(crate) fn quasi_newton_direction<const D: usize>(
    h: &mut [[f64; D]; D],
    g: &Point<D>,
    active: &[bool; D],
) -> (Point<D>, bool) {
    let mut pg = *g;
    for i in 0..D {
        if active[i] {
            pg[i] = 0.0;
        }
    }
    let mut d = [0.0; D];
    for i in 0..D {
        if !active[i] {
            d[i] = -dot(&h[i], &pg);
        }
    }
    if dot(&d, &pg) < 0.0 {
        (d, false)
    } else {
        *h = identity();
        (pg.map(|v| -v), true)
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
    let mut g = fd_gradient(&u, f, opts.fd_step, &free, |t| {
        c.probe(t, mode).map(|st| mode.local_score(&st))
    })?;
    let mut h = identity::<D>();
    let mut scaled = false;
    let mut iteration = 0;
    while iteration < opts.max_iterations {
        iteration += 1;
        let active = active_set(&u, &g, &free);
        let pg: Point<D> = std::array::from_fn(|i| if active[i] { 0.0 } else { g[i] });
        if norm_inf(&pg) <= opts.gradient_tolerance {
            break;
        }
        let (d, reset) = quasi_newton_direction(&mut h, &g, &active);
        let mut alpha = (opts.max_step / norm_inf(&d)).min(1.0);
        let mut accepted = None;
        for _ in 0..MAX_BACKTRACKS {
            let mut t: Point<D> = std::array::from_fn(|i| u[i] + alpha * d[i]);
            clamp_unit(&mut t);
            if t == u {
                break;
            }
            let st = c.probe(&t, mode)?;
            if let Some(ft) = mode.local_score(&st) {
                let step: Point<D> = std::array::from_fn(|i| t[i] - u[i]);
                if ft <= f + ARMIJO * dot(&g, &step) {
                    accepted = Some((t, st, ft));
                    break;
                }
            }
            alpha *= 0.5;
        }
        let Some((t, st, ft)) = accepted else {
            if reset || h == identity() {
                // Along the steepest descent already: nothing has changed, so another iteration would
                // evaluate the very same trial points and fail again.
                break;
            }
            // The curvature model misled the search: retry once along the steepest descent.
            h = identity();
            continue;
        };
        c.accepted(mode, phase);
        let gt = fd_gradient(&t, ft, opts.fd_step, &free, |p| {
            c.probe(p, mode).map(|sp| mode.local_score(&sp))
        })?;
        let step: Point<D> = std::array::from_fn(|i| t[i] - u[i]);
        let dg: Point<D> = std::array::from_fn(|i| gt[i] - g[i]);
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
        (u, s, f, g) = (t, st, ft, gt);
        if decrease <= opts.value_tolerance * (1.0 + f.abs()) {
            break;
        }
    }
    Ok((u, s))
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
