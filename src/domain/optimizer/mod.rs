//! Box- and feasibility-constrained global minimisation by the tunneling algorithm (Levy; docs/method.md §7).
//!
//! Generic over the dimension `D`; points are fixed-size arrays, so no evaluation allocates.
//!
//! Why not argmin: argmin 0.11 supports nalgebra only up to 0.34 (we use 0.35), so it would need its
//! `Vec<f64>` backend, which allocates per vector operation; and it has neither box constraints nor a way
//! to reject infeasible points inside a line search. Both phases here need exactly those two things, and a
//! projected BFGS with a backtracking line search is a few dozen lines, so it is written here.
//!
//! All searches run in the unit box u ∈ [0, 1]^D mapped affinely onto the caller's bounds, so that step
//! sizes, finite-difference steps and the tunneling start offset ε mean the same for an angle in [−π, π]
//! and a translation in [−0.5, 0.5] m.

mod bfgs;
pub mod local;
pub mod tunneling;

pub use local::{LocalOptions, local_minimum};
pub use tunneling::{
    CycleReport, SearchEvent, SearchPhase, StepReport, Termination, TunnelingOptions, TunnelingResult,
    auxiliary_function, feasibility_search, tunneling,
};

/// What the objective says about one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// The value to minimise (may be non-finite: such points are never accepted).
    pub value: f64,
    /// Constraint violation, ≥ 0; the point is feasible iff it is exactly 0.
    pub violation: f64,
}

impl Sample {
    #[inline]
    pub fn feasible(&self) -> bool {
        self.violation == 0.0 && self.value.is_finite()
    }
}

/// A function to minimise subject to its violation being zero.
pub trait Objective<const D: usize> {
    fn sample(&mut self, x: &[f64; D]) -> Sample;

    /// A cheaper sample of `x`, a finite-difference neighbour of `base` (a point this objective sampled
    /// before), where the objective has one; `None` (the default) where it has not, and `x` is then
    /// sampled as any point. Its value may differ from [`Self::sample`]'s by the objective's own numerical
    /// noise, so a search uses it for a gradient only, never as a point it found (the placement
    /// problem starts each probe's IK from the base point's joint path).
    fn sample_near(&mut self, _x: &[f64; D], _base: &[f64; D]) -> Option<Sample> {
        None
    }

    /// Where the value is the largest of smooth pieces (f3 is: f1 is the least manipulability over the
    /// path's samples, Eq. 2), the indices of the `index.len()` largest pieces at `x`, largest first,
    /// into `index`, provided `x` is the point this objective evaluated last (sampled or probed) and it
    /// was feasible; how many it wrote. 0 (the default) where the value has no such pieces: a local
    /// phase then models the value as one smooth function.
    fn largest_pieces(&self, _x: &[f64; D], _index: &mut [usize]) -> usize {
        0
    }

    /// The values at `x`, the point this objective evaluated last (as in [`Self::largest_pieces`]), of
    /// the pieces `index` (found there or at another point), into `value`; false where it has none.
    fn piece_values(&self, _x: &[f64; D], _index: &[usize], _value: &mut [f64]) -> bool {
        false
    }
}

impl<const D: usize, F: FnMut(&[f64; D]) -> Sample> Objective<D> for F {
    fn sample(&mut self, x: &[f64; D]) -> Sample {
        self(x)
    }
}

/// The search box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds<const D: usize> {
    pub lower: [f64; D],
    pub upper: [f64; D],
}

impl<const D: usize> Bounds<D> {
    pub fn new(lower: [f64; D], upper: [f64; D]) -> Self {
        Self { lower, upper }
    }
    fn width(&self, i: usize) -> f64 {
        self.upper[i] - self.lower[i]
    }
}

/// Why a search stopped before its own rule said so.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interrupt {
    /// The caller's cancellation flag was raised.
    Cancelled,
    /// The evaluation cap was reached.
    EvaluationCap,
}

/// Errors of a whole optimisation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimizeError {
    #[error("cancelled")]
    Cancelled,
    /// No feasible point was found; `violation` is the smallest one seen, at `point` (in the caller's
    /// coordinates; `None` if nothing was evaluated), so that the caller can say what fails there.
    #[error("no feasible point found (smallest violation {violation})")]
    Infeasible { violation: f64, point: Option<Vec<f64>> },
}

pub(crate) type Point<const D: usize> = [f64; D];

/// The objective seen in unit coordinates, with the evaluation counter, the cancellation poll and the
/// best feasible point ever evaluated (so that no search can lose a point it has already seen).
pub(crate) struct Counted<'a, const D: usize, O: Objective<D>> {
    objective: &'a mut O,
    bounds: Bounds<D>,
    pub evaluations: u64,
    max_evaluations: u64,
    cancelled: &'a dyn Fn() -> bool,
    pub best: Option<(Point<D>, Sample)>,
    /// Smallest violation seen, with its point (for the feasibility search).
    pub least_violation: Option<(Point<D>, Sample)>,
    /// The cycle the search is in (1 for the first; 0 before the first minimisation phase).
    pub cycle: u32,
    /// Events reported so far: their numbers in the search, 1, 2, …
    pub reported: u64,
    on_event: &'a mut dyn FnMut(&SearchEvent<D>),
}

impl<'a, const D: usize, O: Objective<D>> Counted<'a, D, O> {
    pub fn new(
        objective: &'a mut O,
        bounds: Bounds<D>,
        max_evaluations: u64,
        cancelled: &'a dyn Fn() -> bool,
        on_event: &'a mut dyn FnMut(&SearchEvent<D>),
    ) -> Self {
        Self {
            objective,
            bounds,
            evaluations: 0,
            max_evaluations,
            cancelled,
            best: None,
            least_violation: None,
            cycle: 0,
            reported: 0,
            on_event,
        }
    }

    /// Report an event, numbered in the order of the search (deterministic: it depends on nothing but the
    /// search itself).
    pub fn report(&mut self, event: impl FnOnce(u64) -> SearchEvent<D>) {
        self.reported += 1;
        let e = event(self.reported);
        (self.on_event)(&e);
    }

    /// Report an accepted step of a phase on the value (not of the feasibility search, whose steps lower
    /// the violation and have no objective value yet).
    pub fn accepted(&mut self, mode: Mode, phase: SearchPhase) {
        let (Mode::Constrained { .. }, Some((ub, sb))) = (mode, self.best) else {
            return;
        };
        let (cycle, evaluations, x) = (self.cycle, self.evaluations, self.to_user(&ub));
        self.report(|step| {
            SearchEvent::Step(StepReport {
                cycle,
                phase,
                step,
                x,
                value: sb.value,
                evaluations,
            })
        });
    }

    /// Which coordinates can move at all (a zero-width bound fixes one).
    pub fn free(&self) -> [bool; D] {
        std::array::from_fn(|i| self.bounds.width(i) > 0.0)
    }

    /// [`Objective::largest_pieces`] at `u`, the point evaluated last.
    pub fn largest_pieces(&self, u: &Point<D>, index: &mut [usize]) -> usize {
        self.objective.largest_pieces(&self.to_user(u), index)
    }

    /// [`Objective::piece_values`] at `u`, the point evaluated last.
    pub fn piece_values(&self, u: &Point<D>, index: &[usize], value: &mut [f64]) -> bool {
        self.objective.piece_values(&self.to_user(u), index, value)
    }

    /// Evaluate, and end the phase at once where `mode` says the point ends the search.
    #[inline]
    pub fn probe(&mut self, u: &Point<D>, mode: Mode) -> Result<Sample, Flow<D>> {
        let s = self.eval(u)?;
        if mode.done(&s) {
            return Err(Flow::Reached(*u, s));
        }
        Ok(s)
    }

    pub fn to_user(&self, u: &Point<D>) -> Point<D> {
        let mut x = [0.0; D];
        for i in 0..D {
            x[i] = self.bounds.lower[i] + u[i] * self.bounds.width(i);
        }
        x
    }

    pub fn to_unit(&self, x: &Point<D>) -> Point<D> {
        let mut u = [0.0; D];
        for i in 0..D {
            let w = self.bounds.width(i);
            u[i] = if w > 0.0 {
                ((x[i] - self.bounds.lower[i]) / w).clamp(0.0, 1.0)
            } else {
                0.0
            };
        }
        u
    }

    /// A finite-difference probe `u` of `base` ([`Objective::sample_near`]), ending the phase where
    /// `mode` says it ends the search. Counted like any evaluation; an approximate sample never becomes
    /// the best point.
    #[inline]
    pub fn probe_near(&mut self, u: &Point<D>, base: &Point<D>, mode: Mode) -> Result<Sample, Flow<D>> {
        let s = self.eval_near(u, base)?;
        if mode.done(&s) {
            return Err(Flow::Reached(*u, s));
        }
        Ok(s)
    }

    fn admit(&mut self) -> Result<(), Interrupt> {
        if (self.cancelled)() {
            return Err(Interrupt::Cancelled);
        }
        if self.evaluations >= self.max_evaluations {
            return Err(Interrupt::EvaluationCap);
        }
        self.evaluations += 1;
        Ok(())
    }

    fn eval_near(&mut self, u: &Point<D>, base: &Point<D>) -> Result<Sample, Interrupt> {
        self.admit()?;
        let (x, b) = (self.to_user(u), self.to_user(base));
        match self.objective.sample_near(&x, &b) {
            Some(s) => Ok(trusted(s)),
            None => Ok(self.record(u, &x)),
        }
    }

    pub fn eval(&mut self, u: &Point<D>) -> Result<Sample, Interrupt> {
        self.admit()?;
        let x = self.to_user(u);
        Ok(self.record(u, &x))
    }

    /// Sample `x` (= `u` in the caller's coordinates) and keep it if it is the best so far.
    fn record(&mut self, u: &Point<D>, x: &Point<D>) -> Sample {
        let s = trusted(self.objective.sample(x));
        if s.feasible() && self.best.is_none_or(|(_, b)| s.value < b.value) {
            self.best = Some((*u, s));
        }
        if self.least_violation.is_none_or(|(_, b)| s.violation < b.violation) {
            self.least_violation = Some((*u, s));
        }
        s
    }
}

/// A NaN or negative violation cannot be trusted as feasible: it counts as infinite.
#[inline]
fn trusted(mut s: Sample) -> Sample {
    if s.violation.is_nan() || s.violation < 0.0 {
        s.violation = f64::INFINITY;
    }
    s
}

/// What a search minimises: the objective among feasible points, or the violation itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Mode {
    /// Minimise the value; the local phase rejects infeasible points, the tunneling phase sees
    /// value + penalty·violation (the paper's tunneling is unconstrained; an infinite penalty rejects
    /// infeasible points there too) but accepts only feasible points.
    Constrained { penalty: f64 },
    /// Minimise the violation; reaching 0 ends the search (docs/method.md §9.6).
    Violation,
}

impl Mode {
    /// The value a local phase minimises, or None where the point is rejected.
    #[inline]
    pub fn local_score(self, s: &Sample) -> Option<f64> {
        match self {
            Mode::Constrained { .. } => s.feasible().then_some(s.value),
            Mode::Violation => s.violation.is_finite().then_some(s.violation),
        }
    }

    /// The value the tunneling phase's auxiliary function is built on.
    #[inline]
    pub fn tunnel_score(self, s: &Sample) -> Option<f64> {
        match self {
            Mode::Constrained { penalty } => {
                if s.violation > 0.0 && penalty.is_infinite() {
                    return None;
                }
                let h = if s.violation > 0.0 {
                    s.value + penalty * s.violation
                } else {
                    s.value
                };
                h.is_finite().then_some(h)
            }
            Mode::Violation => s.violation.is_finite().then_some(s.violation),
        }
    }

    /// Whether a point ends a tunneling phase started at the level `level`.
    #[inline]
    pub fn tunnels(self, s: &Sample, level: f64) -> bool {
        match self {
            Mode::Constrained { .. } => s.feasible() && s.value <= level,
            Mode::Violation => s.violation < level,
        }
    }

    /// Whether a point ends the whole search at once.
    #[inline]
    pub fn done(self, s: &Sample) -> bool {
        matches!(self, Mode::Violation) && s.violation == 0.0
    }
}

/// How a phase ended early.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Flow<const D: usize> {
    Interrupt(Interrupt),
    /// A point that ends the search (`Mode::done`) or the phase (a tunnel point).
    Reached(Point<D>, Sample),
}

impl<const D: usize> From<Interrupt> for Flow<D> {
    fn from(i: Interrupt) -> Self {
        Flow::Interrupt(i)
    }
}

#[inline]
pub(crate) fn norm_inf<const D: usize>(a: &Point<D>) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

#[inline]
pub(crate) fn clamp_unit<const D: usize>(u: &mut Point<D>) {
    for v in u.iter_mut() {
        *v = v.clamp(0.0, 1.0);
    }
}

#[inline]
pub(crate) fn dot<const D: usize>(a: &Point<D>, b: &Point<D>) -> f64 {
    (0..D).map(|i| a[i] * b[i]).sum()
}

#[inline]
pub(crate) fn dist2<const D: usize>(a: &Point<D>, b: &Point<D>) -> f64 {
    (0..D).map(|i| (a[i] - b[i]) * (a[i] - b[i])).sum()
}

#[cfg(test)]
pub(crate) mod test_functions;
