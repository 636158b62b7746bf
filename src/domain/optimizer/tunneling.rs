//! The tunneling algorithm (Levy; docs/method.md §7): cycles of a minimisation phase and a tunneling phase.
//!
//! The tunneling phase looks for a point other than the last minimum x* that is at least as good, by
//! minimising the auxiliary function of Eq. 14 with BFGS from x* + ε·r̂ for several unit directions r̂.
//! Its gradient is obtained from the finite-difference gradient of f by the chain rule, so raising the
//! pole strength η or adding a movable pole costs no evaluation.

use rand::Rng;

use super::bfgs::{ARMIJO, active_set, backtrack, bfgs_update, fd_gradient, identity, quasi_newton_direction};
use super::local::{LocalOptions, minimize};
use super::{
    Bounds, Counted, Flow, Interrupt, Mode, Objective, OptimizeError, Point, Sample, clamp_unit, dist2, dot, norm_inf,
};

/// The phase of a cycle a step belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchPhase {
    Minimization,
    Tunneling,
}

/// An accepted step of a line search in a minimisation or tunneling phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport<const D: usize> {
    /// The cycle whose minimisation phase this is, or whose minimum this tunneling phase leaves.
    pub cycle: u32,
    pub phase: SearchPhase,
    /// This event's number among the search's events (steps and cycle ends), 1, 2, …
    pub step: u64,
    /// Best feasible point so far and its value.
    pub x: [f64; D],
    pub value: f64,
    pub evaluations: u64,
}

/// What a search reports as it goes, in order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SearchEvent<const D: usize> {
    Step(StepReport<D>),
    /// A cycle's minimisation phase ended (once per cycle).
    CycleEnd(CycleReport<D>),
}

/// Knobs of the tunneling algorithm. Lengths are fractions of the search box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TunnelingOptions {
    /// Stop after this many consecutive cycles without improvement of the best value (the paper: 5).
    pub patience: u32,
    pub max_cycles: u32,
    pub max_evaluations: u64,
    /// Initial pole strength η of Eq. 14; > 1 makes x* a pole.
    pub eta: f64,
    /// η is raised by 1 up to this while the step away from x* does not descend.
    pub max_eta: f64,
    /// Start directions per tunneling phase (0: 3·D, as ± pairs). 2·D pairs miss the far basins of the
    /// paper's experiments (the global-optimality test finds them with 3·D).
    pub directions: usize,
    /// ε: distance of the tunneling start points from x*.
    pub start_step: f64,
    /// Largest step of the tunneling BFGS in any coordinate: far from x* the pole makes F small and flat
    /// everywhere, so long steps only run to the box; short ones keep the search where f is informative.
    pub tunnel_step: f64,
    /// BFGS iterations per start direction (and per movable pole).
    pub max_tunnel_iterations: u32,
    /// Movable poles per start direction.
    pub movable_poles: u32,
    /// Local searches from random feasible points once a tunneling phase finds nothing (0: the paper's
    /// tunneling alone). See `restart`.
    pub restarts: u32,
    /// Weight of the violation in the tunneling phase; infinite (the default) rejects infeasible points
    /// there as the minimisation phase does. For the placement problem an infeasible point costs about ten
    /// feasible ones (the IK runs to its iteration cap at every unreachable sample), so a search that
    /// wanders through the infeasible region spends most of its budget there.
    pub penalty: f64,
    /// A cycle improves when it lowers the best value by more than this, relative to 1 + |best|.
    pub improvement: f64,
    pub local: LocalOptions,
}

impl Default for TunnelingOptions {
    fn default() -> Self {
        Self {
            patience: 5,
            max_cycles: 50,
            max_evaluations: 20_000,
            eta: 2.0,
            max_eta: 8.0,
            directions: 0,
            start_step: 0.05,
            tunnel_step: 0.05,
            max_tunnel_iterations: 10,
            movable_poles: 1,
            restarts: 0,
            penalty: f64::INFINITY,
            improvement: 1e-6,
            local: LocalOptions::default(),
        }
    }
}

/// The state after one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleReport<const D: usize> {
    /// 1 for the first cycle.
    pub cycle: u32,
    /// Best feasible point so far and its value.
    pub x: [f64; D],
    pub value: f64,
    pub evaluations: u64,
    /// Whether this cycle lowered the best value (by more than `improvement`).
    pub improved: bool,
    /// This event's number among the search's events (steps and cycle ends), 1, 2, …
    pub step: u64,
}

/// Why a run stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// `patience` consecutive cycles without improvement.
    Patience,
    /// No start direction led to a point at least as good as x*, and no restart to a lower minimum.
    NoTunnelPoint,
    CycleCap,
    EvaluationCap,
}

/// The best point found.
#[derive(Debug, Clone, PartialEq)]
pub struct TunnelingResult<const D: usize> {
    pub x: [f64; D],
    pub sample: Sample,
    pub cycles: u32,
    pub evaluations: u64,
    pub termination: Termination,
    pub history: Vec<CycleReport<D>>,
}

/// The auxiliary function of Eq. 14, F(x) = (f(x) − f(x*)) / [(x − x*)ᵀ(x − x*)]^η, divided further by
/// [(x − x_m)ᵀ(x − x_m)]^η for each movable pole x_m; with its gradient from ∇f:
/// ∇F = (∇f − (f − f*)·Σ_j 2η (x − x_j)/|x − x_j|²) / denominator.
pub fn auxiliary_function<const D: usize>(
    x: &[f64; D],
    f: f64,
    grad_f: &[f64; D],
    x_star: &[f64; D],
    f_star: f64,
    poles: &[[f64; D]],
    eta: f64,
) -> (f64, [f64; D]) {
    let mut log_den = 0.0;
    let mut pull = [0.0; D];
    for p in std::iter::once(x_star).chain(poles) {
        let r2 = dist2(x, p).max(1e-300);
        log_den += eta * r2.ln();
        for i in 0..D {
            pull[i] += 2.0 * eta * (x[i] - p[i]) / r2;
        }
    }
    let den = log_den.exp();
    let excess = f - f_star;
    let value = excess / den;
    let grad = std::array::from_fn(|i| (grad_f[i] - excess * pull[i]) / den);
    (value, grad)
}

/// A random unit vector on the free coordinates.
fn unit_direction<const D: usize, R: Rng + ?Sized>(rng: &mut R, free: &[bool; D]) -> Point<D> {
    for _ in 0..64 {
        let mut r: Point<D> = std::array::from_fn(|i| if free[i] { rng.random::<f64>() * 2.0 - 1.0 } else { 0.0 });
        let n2 = dot(&r, &r);
        if n2 > 1e-4 && n2 <= 1.0 {
            let n = n2.sqrt();
            r.iter_mut().for_each(|v| *v /= n);
            return r;
        }
    }
    // Practically unreachable; the first free axis is still a valid direction.
    std::array::from_fn(|i| {
        if Some(i) == free.iter().position(|&f| f) {
            1.0
        } else {
            0.0
        }
    })
}

/// Most trial points of one line search on F: half the minimisation phase's, since a tunneling descent
/// that needs more is better given up for the next start point.
const TUNNEL_BACKTRACKS: u32 = 8;

/// How far a start direction leans off its coordinate axis.
const AXIS_TILT: f64 = 0.3;

struct Tunnel<'o, const D: usize> {
    u_star: Point<D>,
    level: f64,
    mode: Mode,
    opts: &'o TunnelingOptions,
}

impl<const D: usize> Tunnel<'_, D> {
    /// Evaluate and stop the phase at the first point that tunnels (far enough from x* that it is not the
    /// same minimum seen through finite-difference noise).
    fn probe<O: Objective<D>>(&self, c: &mut Counted<'_, D, O>, u: &Point<D>) -> Result<Option<f64>, Flow<D>> {
        let s = c.probe(u, self.mode)?;
        self.score(u, s)
    }

    /// [`Self::probe`] for a finite-difference probe `u` of `base`.
    fn probe_near<O: Objective<D>>(
        &self,
        c: &mut Counted<'_, D, O>,
        u: &Point<D>,
        base: &Point<D>,
    ) -> Result<Option<f64>, Flow<D>> {
        let s = c.probe_near(u, base, self.mode)?;
        self.score(u, s)
    }

    fn score(&self, u: &Point<D>, s: Sample) -> Result<Option<f64>, Flow<D>> {
        let min_r = 0.5 * self.opts.start_step;
        if self.mode.tunnels(&s, self.level) && dist2(u, &self.u_star) >= min_r * min_r {
            return Err(Flow::Reached(*u, s));
        }
        Ok(self.mode.tunnel_score(&s))
    }

    /// BFGS on F from `u0` (already evaluated at h0); Ok(()) when it stalls without a tunnel point.
    fn descend<O: Objective<D>>(&self, c: &mut Counted<'_, D, O>, u0: Point<D>, h0: f64) -> Result<(), Flow<D>> {
        let free = c.free();
        let opts = self.opts;
        let mut poles: [Point<D>; 4] = [[0.0; D]; 4];
        let mut n_poles = 0usize;
        let max_poles = (opts.movable_poles as usize).min(poles.len());
        let (mut u, mut h) = (u0, h0);
        let mut gh = fd_gradient(&u, h, opts.local.fd_step, &free, |t| self.probe_near(c, t, &u))?;
        let mut eta = opts.eta;
        loop {
            // Raise η until moving away from x* descends: otherwise the search slides back into x*.
            let (mut fv, mut gf) = auxiliary_function(&u, h, &gh, &self.u_star, self.level, &poles[..n_poles], eta);
            let away: Point<D> = std::array::from_fn(|i| u[i] - self.u_star[i]);
            while dot(&gf, &away) >= 0.0 && eta + 1.0 <= opts.max_eta {
                eta += 1.0;
                (fv, gf) = auxiliary_function(&u, h, &gh, &self.u_star, self.level, &poles[..n_poles], eta);
            }
            let mut hess = identity::<D>();
            for _ in 0..opts.max_tunnel_iterations {
                let active = active_set(&u, &gf, &free);
                let (d, reset) = quasi_newton_direction(&mut hess, &gf, &active);
                if norm_inf(&d) == 0.0 {
                    break;
                }
                // F is a power law in r = |x − x*|: steps that grow with r cross far basins in a few iterations.
                let cap = opts.tunnel_step.max(0.5 * dist2(&u, &self.u_star).sqrt());
                let alpha = (cap / norm_inf(&d)).min(if reset { f64::INFINITY } else { 1.0 });
                let accepted = backtrack(&u, &d, alpha, TUNNEL_BACKTRACKS, |t, step, _| {
                    let Some(ht) = self.probe(c, t)? else {
                        return Ok::<_, Flow<D>>(None);
                    };
                    let (ft, _) = auxiliary_function(t, ht, &gh, &self.u_star, self.level, &poles[..n_poles], eta);
                    Ok((ft <= fv + ARMIJO * dot(&gf, step)).then_some((*t, ht)))
                })?;
                let Some((t, ht)) = accepted else {
                    if reset || hess == identity() {
                        // Along the steepest descent already: a repeat would fail on the same points.
                        break;
                    }
                    hess = identity();
                    continue;
                };
                c.accepted(self.mode, SearchPhase::Tunneling);
                let ght = fd_gradient(&t, ht, opts.local.fd_step, &free, |p| self.probe_near(c, p, &t))?;
                let (ft, gft) = auxiliary_function(&t, ht, &ght, &self.u_star, self.level, &poles[..n_poles], eta);
                let step: Point<D> = std::array::from_fn(|i| t[i] - u[i]);
                let dg: Point<D> = std::array::from_fn(|i| gft[i] - gf[i]);
                bfgs_update(&mut hess, &step, &dg);
                (u, gh, fv, gf) = (t, ght, ft, gft);
            }
            // Where the search stalls (a local minimum of F with F > 0, or the box), a movable pole there
            // pushes the next search away from it.
            if n_poles >= max_poles {
                return Ok(());
            }
            poles[n_poles] = u;
            n_poles += 1;
            let away: Point<D> = std::array::from_fn(|i| u[i] - self.u_star[i]);
            let na = dot(&away, &away).sqrt().max(1e-12);
            let mut next: Point<D> = std::array::from_fn(|i| u[i] + opts.start_step * away[i] / na);
            clamp_unit(&mut next);
            if next == u {
                return Ok(());
            }
            let Some(hn) = self.probe(c, &next)? else {
                return Ok(());
            };
            u = next;
            h = hn;
            gh = fd_gradient(&u, h, opts.local.fd_step, &free, |t| self.probe_near(c, t, &u))?;
        }
    }

    /// The whole phase: the start points x* + ρ·r̂ (ρ = ε, 4ε, 12ε) first, one evaluation each since often
    /// one of them already tunnels; then BFGS on F from the most promising ones, as many as directions.
    /// The first point found ends the phase: the budget per k is a few thousand evaluations.
    fn run<O: Objective<D>, R: Rng + ?Sized>(&self, c: &mut Counted<'_, D, O>, rng: &mut R) -> Result<(), Flow<D>> {
        let free = c.free();
        let n_free = free.iter().filter(|&&f| f).count();
        if n_free == 0 {
            return Ok(());
        }
        let n = if self.opts.directions == 0 {
            3 * n_free
        } else {
            self.opts.directions
        };
        let mut starts = Vec::with_capacity(n);
        let axes: Vec<usize> = (0..D).filter(|&i| free[i]).collect();
        let mut order = axes.clone();
        let mut r = [0.0; D];
        for k in 0..n {
            // Pairs ±r̂ probe both sides of x* along each line. The lines are the coordinate axes in a
            // random order, each tilted by a random vector: along an axis is where separable and nearly
            // separable landscapes keep their neighbouring minima, the tilt covers the rest.
            let pair = k / 2;
            if k % 2 == 0 {
                if pair % order.len() == 0 {
                    order.clone_from(&axes);
                    for i in (1..order.len()).rev() {
                        order.swap(i, rng.random_range(0..=i));
                    }
                }
                let axis = order[pair % order.len()];
                let tilt = unit_direction(rng, &free);
                let mut v: Point<D> = std::array::from_fn(|i| AXIS_TILT * tilt[i]);
                v[axis] += 1.0;
                let nv = dot(&v, &v).sqrt();
                r = v.map(|c| c / nv);
            } else {
                r = r.map(|v| -v);
            }
            // Beside x* + ε·r̂, the same line further out: one evaluation each, and a minimum in another
            // region of the box (the task on the other side of the robot) is often found at once.
            for (ring, &scale) in RINGS.iter().enumerate() {
                let step = self.opts.start_step * scale;
                let mut u: Point<D> = std::array::from_fn(|i| self.u_star[i] + step * r[i]);
                clamp_unit(&mut u);
                let d2 = dist2(&u, &self.u_star);
                if d2 < 0.25 * self.opts.start_step * self.opts.start_step || (ring > 0 && d2 < 0.25 * step * step) {
                    // Against the box: this direction leaves the domain at once.
                    continue;
                }
                if let Some(h) = self.probe(c, &u)? {
                    let f = (h - self.level) / d2.powf(self.opts.eta);
                    starts.push((f, ring, u, h));
                }
            }
        }
        // Descend from the most promising starts first, near (Levy's x* + ε·r̂) and far in turn: ranked
        // together, the far ones would always win, since F falls off as r^(−2η).
        starts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (near, far): (Vec<_>, Vec<_>) = starts.into_iter().partition(|s| s.1 == 0);
        let mut order = Vec::with_capacity(near.len() + far.len());
        for i in 0..near.len().max(far.len()) {
            order.extend(near.get(i));
            order.extend(far.get(i));
        }
        for &(_, _, u, h) in order.iter().take(n) {
            self.descend(c, u, h)?;
        }
        Ok(())
    }
}

/// Distances of the tunneling start points from x*, in units of ε.
const RINGS: [f64; 3] = [1.0, 4.0, 12.0];

/// Continue after a phase: a reached point or a normal end, or stop.
enum Next<const D: usize> {
    Done,
    Reached(Point<D>, Sample),
    Stop(Interrupt),
}

fn next<const D: usize>(r: Result<(), Flow<D>>) -> Next<D> {
    match r {
        Ok(()) => Next::Done,
        Err(Flow::Reached(u, s)) => Next::Reached(u, s),
        Err(Flow::Interrupt(i)) => Next::Stop(i),
    }
}

/// Minimise the violation from `u0` until it is zero: a local phase, then tunneling on the violation
/// (any point with a smaller violation starts the next local phase). Ok(Some) with a feasible point.
fn feasibility<const D: usize, O: Objective<D>, R: Rng + ?Sized>(
    c: &mut Counted<'_, D, O>,
    u0: Point<D>,
    s0: Sample,
    opts: &TunnelingOptions,
    rng: &mut R,
) -> Result<Option<(Point<D>, Sample)>, Interrupt> {
    let mode = Mode::Violation;
    let (mut u, mut s) = (u0, s0);
    for _ in 0..opts.max_cycles.max(1) {
        if s.feasible() {
            return Ok(Some((u, s)));
        }
        match minimize(c, u, s, mode, &opts.local, SearchPhase::Minimization) {
            Ok((ul, sl)) => (u, s) = (ul, sl),
            Err(Flow::Reached(ur, sr)) => (u, s) = (ur, sr),
            Err(Flow::Interrupt(i)) => return Err(i),
        }
        if s.feasible() {
            return Ok(Some((u, s)));
        }
        let tunnel = Tunnel {
            u_star: u,
            level: s.violation,
            mode,
            opts,
        };
        match next(tunnel.run(c, rng)) {
            Next::Done => return Ok(None),
            Next::Reached(ur, sr) => (u, s) = (ur, sr),
            Next::Stop(i) => return Err(i),
        }
    }
    Ok(s.feasible().then_some((u, s)))
}

/// The restart stage (beyond the paper; docs/method.md §9.9): once a tunneling phase has found nothing, local
/// minimisations from `opts.restarts` random feasible points of the box, one after another; the first
/// that ends lower than `level` (by more than `improvement`) starts the next cycle. Ok(None) when none
/// does: the search then ends as the paper's does. The local searches' steps are reported as steps of the
/// tunneling phase whose work they continue (the cycle whose minimum they try to leave).
///
/// Why: the tunneling phase only looks for points at least as good as x*, from x*'s neighbourhood
/// outwards, so a basin that is narrow at x*'s level but wide above it (the paper's k = 0 optima lie at
/// near-singular placements) is found only by chance. A local search from anywhere in its wide part
/// slides into it: from uniform random feasible starts, 39 of 100 local searches reach experiment 1's
/// k = 0 optimum, which the paper's tunneling finds at 17 of 32 seeds. Random starts beat the best of
/// several random points by value, which lean away from such basins (docs/optimizer.md,
/// "Restarts").
fn restart<const D: usize, O: Objective<D>, R: Rng + ?Sized>(
    c: &mut Counted<'_, D, O>,
    mode: Mode,
    level: f64,
    opts: &TunnelingOptions,
    rng: &mut R,
) -> Result<Option<(Point<D>, Sample)>, Interrupt> {
    let free = c.free();
    let threshold = level - opts.improvement * (1.0 + level.abs());
    let local = LocalOptions {
        max_iterations: opts.local.max_iterations.min(RESTART_ITERATIONS),
        ..opts.local
    };
    let mut started = 0;
    // Most of the box may be infeasible (experiment 1: 85 % of it); an infeasible point costs one
    // evaluation that stops at its first missed sample.
    for _ in 0..RESTART_DRAWS * opts.restarts {
        if started >= opts.restarts {
            break;
        }
        let u0: Point<D> = std::array::from_fn(|i| if free[i] { rng.random::<f64>() } else { 0.0 });
        let s0 = match c.probe(&u0, mode) {
            Ok(s) => s,
            Err(Flow::Interrupt(i)) => return Err(i),
            Err(Flow::Reached(u, s)) => return Ok(Some((u, s))),
        };
        if mode.local_score(&s0).is_none() {
            continue;
        }
        started += 1;
        let (u, s) = match minimize(c, u0, s0, mode, &local, SearchPhase::Tunneling) {
            Ok(end) => end,
            Err(Flow::Reached(u, s)) => (u, s),
            Err(Flow::Interrupt(i)) => return Err(i),
        };
        if mode.local_score(&s).is_some_and(|v| v < threshold) {
            return Ok(Some((u, s)));
        }
    }
    // A point below x* by less than `improvement` starts no cycle, but it is the search's best now: the
    // stream says so.
    if c.best.is_some_and(|(_, b)| b.value < level) {
        c.accepted(mode, SearchPhase::Tunneling);
    }
    Ok(None)
}

/// Random points drawn per restart at most, feasible or not.
const RESTART_DRAWS: u32 = 64;

/// Iteration cap of a restart's local search: a restart only has to get below the best so far, and the
/// next cycle's minimisation phase converges from there. Its value: docs/performance.md, "Measurements
/// behind tuned constants".
const RESTART_ITERATIONS: u32 = 20;

fn interrupt_error<const D: usize, O: Objective<D>>(c: &Counted<'_, D, O>, i: Interrupt) -> OptimizeError {
    match i {
        Interrupt::Cancelled => OptimizeError::Cancelled,
        Interrupt::EvaluationCap => OptimizeError::Infeasible {
            violation: c.least_violation.map_or(f64::INFINITY, |(_, s)| s.violation),
            point: c.least_violation.map(|(u, _)| c.to_user(&u).to_vec()),
        },
    }
}

/// Find a feasible point from `start` by minimising the violation (docs/method.md §9.6). Returns it with
/// its sample and the evaluations used.
pub fn feasibility_search<const D: usize, O: Objective<D>, R: Rng + ?Sized>(
    objective: &mut O,
    start: [f64; D],
    bounds: Bounds<D>,
    opts: &TunnelingOptions,
    rng: &mut R,
    cancelled: &dyn Fn() -> bool,
) -> Result<([f64; D], Sample, u64), OptimizeError> {
    let mut ignore = |_: &_| {};
    let mut c = Counted::new(objective, bounds, opts.max_evaluations, cancelled, &mut ignore);
    let u0 = c.to_unit(&start);
    let found = c.eval(&u0).and_then(|s0| feasibility(&mut c, u0, s0, opts, rng));
    match found {
        Ok(Some((u, s))) => Ok((c.to_user(&u), s, c.evaluations)),
        Ok(None) => Err(interrupt_error(&c, Interrupt::EvaluationCap)),
        Err(i) => Err(interrupt_error(&c, i)),
    }
}

/// Global minimisation of the value subject to violation = 0 inside `bounds` by the tunneling algorithm,
/// from `start` (searched for first if infeasible). `on_event` sees every accepted step of the
/// minimisation and tunneling phases and every cycle's end with its best point.
/// `cancelled` is polled before every evaluation.
pub fn tunneling<const D: usize, O: Objective<D>, R: Rng + ?Sized>(
    objective: &mut O,
    start: [f64; D],
    bounds: Bounds<D>,
    opts: &TunnelingOptions,
    rng: &mut R,
    cancelled: &dyn Fn() -> bool,
    on_event: &mut dyn FnMut(&SearchEvent<D>),
) -> Result<TunnelingResult<D>, OptimizeError> {
    let mut c = Counted::new(objective, bounds, opts.max_evaluations, cancelled, on_event);
    let mode = Mode::Constrained { penalty: opts.penalty };
    let u0 = c.to_unit(&start);
    let s0 = c.eval(&u0).map_err(|i| interrupt_error(&c, i))?;
    let (mut u, mut s) = if s0.feasible() {
        (u0, s0)
    } else {
        match feasibility(&mut c, u0, s0, opts, rng) {
            Ok(Some(p)) => p,
            Ok(None) => return Err(interrupt_error(&c, Interrupt::EvaluationCap)),
            Err(i) => return Err(interrupt_error(&c, i)),
        }
    };
    let mut history = Vec::new();
    let mut stale = 0u32;
    let mut cycle = 0u32;
    let mut best_value = s.value;
    let termination = loop {
        cycle += 1;
        c.cycle = cycle;
        let flow = minimize(&mut c, u, s, mode, &opts.local, SearchPhase::Minimization).map(|_| ());
        let interrupted = match flow {
            // A cancelled phase ends no cycle: its end would not be the one an uninterrupted run reports
            // (and a rerun after a restart must find only events the uninterrupted run reports too).
            Err(Flow::Interrupt(Interrupt::Cancelled)) => return Err(OptimizeError::Cancelled),
            Err(Flow::Interrupt(i)) => Some(i),
            _ => None,
        };
        // The best feasible point ever evaluated: never worse than the phase's own end point.
        let Some((ub, sb)) = c.best else {
            return Err(interrupt_error(&c, Interrupt::EvaluationCap));
        };
        let improved = sb.value < best_value - opts.improvement * (1.0 + best_value.abs());
        best_value = best_value.min(sb.value);
        stale = if improved { 0 } else { stale + 1 };
        let mut report = CycleReport {
            cycle,
            x: c.to_user(&ub),
            value: sb.value,
            evaluations: c.evaluations,
            improved,
            step: 0,
        };
        c.report(|step| {
            report.step = step;
            SearchEvent::CycleEnd(report)
        });
        history.push(report);
        if interrupted == Some(Interrupt::EvaluationCap) {
            break Termination::EvaluationCap;
        }
        if stale >= opts.patience {
            break Termination::Patience;
        }
        if cycle >= opts.max_cycles {
            break Termination::CycleCap;
        }
        let tunnel = Tunnel {
            u_star: ub,
            level: sb.value,
            mode,
            opts,
        };
        match next(tunnel.run(&mut c, rng)) {
            Next::Done => match restart(&mut c, mode, sb.value, opts, rng) {
                Ok(Some((ur, sr))) => (u, s) = (ur, sr),
                Ok(None) => break Termination::NoTunnelPoint,
                Err(Interrupt::Cancelled) => return Err(OptimizeError::Cancelled),
                Err(Interrupt::EvaluationCap) => break Termination::EvaluationCap,
            },
            Next::Reached(ur, sr) => (u, s) = (ur, sr),
            Next::Stop(Interrupt::Cancelled) => return Err(OptimizeError::Cancelled),
            Next::Stop(Interrupt::EvaluationCap) => break Termination::EvaluationCap,
        }
    };
    let Some((ub, sb)) = c.best else {
        return Err(interrupt_error(&c, Interrupt::EvaluationCap));
    };
    Ok(TunnelingResult {
        x: c.to_user(&ub),
        sample: sb,
        cycles: cycle,
        evaluations: c.evaluations,
        termination,
        history,
    })
}

#[cfg(test)]
mod tests;
