//! The quasi-Newton machinery both phases of the search share (the minimisation phase on the value, the
//! tunneling phase on the auxiliary function of Eq. 14): forward-difference gradients, the projected
//! quasi-Newton direction on the coordinates no bound holds, the inverse-Hessian BFGS update, and the
//! backtracking line search with the Armijo condition.

use super::{Point, clamp_unit, dot};

/// The Armijo condition's sufficient-decrease constant c₁: the customary 1e-4 (Nocedal & Wright, §3.1).
pub(crate) const ARMIJO: f64 = 1e-4;

/// Forward-difference gradient of `h` at `u` (value `h0`), stepping backwards at the upper bound or where
/// the forward point is rejected (`None`, e.g. infeasible). D evaluations: the cheapest gradient there is,
/// which matters because the whole budget per k is a few thousand evaluations.
pub(crate) fn fd_gradient<const D: usize, E>(
    u: &Point<D>,
    h0: f64,
    step: f64,
    free: &[bool; D],
    mut h: impl FnMut(&Point<D>) -> Result<Option<f64>, E>,
) -> Result<Point<D>, E> {
    let mut g = [0.0; D];
    for i in 0..D {
        if !free[i] {
            continue;
        }
        let forward_first = u[i] + step <= 1.0;
        let mut done = false;
        for &sign in if forward_first { &[1.0, -1.0] } else { &[-1.0, 1.0] } {
            let mut t = *u;
            t[i] += sign * step;
            if !(0.0..=1.0).contains(&t[i]) {
                continue;
            }
            if let Some(v) = h(&t)? {
                g[i] = sign * (v - h0) / step;
                done = true;
                break;
            }
        }
        if !done {
            // Both neighbours rejected: this coordinate cannot be moved, so it does not pull.
            g[i] = 0.0;
        }
    }
    Ok(g)
}

/// Inverse-Hessian BFGS update H ← (I − ρ s yᵀ) H (I − ρ y sᵀ) + ρ s sᵀ, skipped unless sᵀy > 0.
pub(crate) fn bfgs_update<const D: usize>(h: &mut [[f64; D]; D], s: &Point<D>, y: &Point<D>) {
    let sy = dot(s, y);
    if sy.is_nan() || sy <= 1e-14 {
        return;
    }
    let rho = 1.0 / sy;
    let mut hy = [0.0; D];
    for i in 0..D {
        hy[i] = dot(&h[i], y);
    }
    let yhy = dot(y, &hy);
    for i in 0..D {
        for j in 0..D {
            h[i][j] += -rho * (hy[i] * s[j] + s[i] * hy[j]) + (rho * rho * yhy + rho) * s[i] * s[j];
        }
    }
}

pub(crate) fn identity<const D: usize>() -> [[f64; D]; D] {
    let mut h = [[0.0; D]; D];
    for (i, row) in h.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    h
}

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

/// The backtracking line search: trial points u + α·d projected onto the box, α halved after each trial
/// `accept` refuses, at most `max_trials` of them; stops early where the projection no longer moves
/// (t = u). `accept` gets the trial point, its step t − u and α, and returns what the caller keeps of an
/// accepted trial.
pub(crate) fn backtrack<const D: usize, T, E>(
    u: &Point<D>,
    d: &Point<D>,
    alpha0: f64,
    max_trials: u32,
    mut accept: impl FnMut(&Point<D>, &Point<D>, f64) -> Result<Option<T>, E>,
) -> Result<Option<T>, E> {
    let mut alpha = alpha0;
    for _ in 0..max_trials {
        let mut t: Point<D> = std::array::from_fn(|i| u[i] + alpha * d[i]);
        clamp_unit(&mut t);
        if t == *u {
            break;
        }
        let step: Point<D> = std::array::from_fn(|i| t[i] - u[i]);
        if let Some(kept) = accept(&t, &step, alpha)? {
            return Ok(Some(kept));
        }
        alpha *= 0.5;
    }
    Ok(None)
}
