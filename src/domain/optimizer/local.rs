//! The minimisation phase (METHOD §7.1): a local minimum of the value among feasible points of the box.
//!
//! Projected BFGS in the spirit of the method of feasible directions: the search direction is the
//! quasi-Newton one restricted to the coordinates not held by an active bound, every trial point is
//! projected onto the box, and the backtracking (Armijo) line search treats an infeasible trial point as
//! a failed one, so the iterates stay feasible. Gradients are forward differences (D evaluations), their
//! probes sampled with [`Objective::sample_near`]. Beyond plain BFGS (issue 12): where the steepest
//! descent fails at once on a kink, a step along the kink from the gradients of its two sides
//! (`kink_step`).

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
        c.probe_near(t, &u, mode).map(|st| mode.local_score(&st))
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
                // evaluate the very same trial points and fail again. Unless u sits on a kink.
                let Some((t, st, ft)) = kink_step(c, &u, f, &pg, mode, opts)? else {
                    break;
                };
                c.accepted(mode, phase);
                let gt = fd_gradient(&t, ft, opts.fd_step, &free, |p| {
                    c.probe_near(p, &t, mode).map(|sp| mode.local_score(&sp))
                })?;
                let decrease = f - ft;
                (u, s, f, g) = (t, st, ft, gt);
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
        let gt = fd_gradient(&t, ft, opts.fd_step, &free, |p| {
            c.probe_near(p, &t, mode).map(|sp| mode.local_score(&sp))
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
    let mut alpha = (opts.max_step / norm_inf(&m)).min(1.0);
    for _ in 0..MAX_BACKTRACKS {
        let mut t: Point<D> = std::array::from_fn(|i| u[i] - alpha * m[i]);
        clamp_unit(&mut t);
        if t == *u {
            break;
        }
        let st = c.probe(&t, mode)?;
        if let Some(ft) = mode.local_score(&st) {
            if ft <= f - ARMIJO * alpha * mm {
                return Ok(Some((t, st, ft)));
            }
        }
        alpha *= 0.5;
    }
    Ok(None)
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
