use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::super::test_functions::*;
use super::super::{Bounds, LocalOptions, OptimizeError, Sample, local_minimum};
use super::*;

fn never() -> bool {
    false
}

struct Run<const D: usize> {
    local: f64,
    global: TunnelingResult<D>,
}

fn both<const D: usize>(
    f: impl Fn(&[f64; D]) -> Sample,
    start: [f64; D],
    bounds: Bounds<D>,
    opts: TunnelingOptions,
    seed: u64,
) -> Run<D> {
    let mut obj = |x: &[f64; D]| f(x);
    let (_, local, _) = local_minimum(&mut obj, start, bounds, &opts.local, 100_000, &never).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let global = tunneling(&mut obj, start, bounds, &opts, &mut rng, &never, &mut |_| {}).unwrap();
    Run {
        local: local.value,
        global,
    }
}

fn assert_near<const D: usize>(x: &[f64; D], want: &[f64; D], tol: f64) {
    for i in 0..D {
        assert!((x[i] - want[i]).abs() < tol, "x = {x:?}, want {want:?}");
    }
}

#[test]
fn six_hump_camel_from_a_poor_basin() {
    let b = Bounds::new([-3.0, -2.0], [3.0, 2.0]);
    let r = both(
        |x| free(six_hump_camel(x)),
        [1.5, 0.6],
        b,
        TunnelingOptions::default(),
        1,
    );
    assert!(
        r.local > 2.0,
        "the local run should stay in the (1.607, 0.569) basin: {}",
        r.local
    );
    assert!((r.global.sample.value - CAMEL_MIN).abs() < 1e-6, "{:?}", r.global);
    let x = r.global.x;
    assert!(
        (x[0].abs() - 0.089842).abs() < 1e-3 && (x[1].abs() - 0.712656).abs() < 1e-3,
        "{x:?}"
    );
    assert!(r.global.cycles >= 2);
}

#[test]
fn levy_in_two_to_four_dimensions() {
    fn check<const D: usize>(start: [f64; D], seed: u64) {
        let b = Bounds::new([-10.0; D], [10.0; D]);
        let opts = TunnelingOptions {
            max_evaluations: 200_000,
            ..Default::default()
        };
        let r = both(|x| free(levy(x)), start, b, opts, seed);
        assert!(
            r.local > 0.1,
            "D = {D}: local run should stop in a poor minimum: {}",
            r.local
        );
        assert!(r.global.sample.value < 1e-6, "D = {D}: {:?}", r.global);
        assert_near(&r.global.x, &[1.0; D], 1e-3);
    }
    check([-6.3, 4.7], 2);
    check([-6.3, 4.7, -3.1], 3);
    check([-6.3, 4.7, -3.1, 7.9], 4);
}

#[test]
fn rastrigin_in_two_and_three_dimensions() {
    fn check<const D: usize>(start: [f64; D], seed: u64) {
        let b = Bounds::new([-5.12; D], [5.12; D]);
        let opts = TunnelingOptions {
            max_evaluations: 200_000,
            max_cycles: 200,
            ..Default::default()
        };
        let r = both(|x| free(rastrigin(x)), start, b, opts, seed);
        assert!(
            r.local > 1.0,
            "D = {D}: local run should stop near its start: {}",
            r.local
        );
        assert!(r.global.sample.value < 1e-6, "D = {D}: {:?}", r.global);
        assert_near(&r.global.x, &[0.0; D], 1e-3);
    }
    check([3.1, -2.2], 3);
    check([3.1, -2.2, 1.9], 4);
}

#[test]
fn minimum_on_a_bound() {
    let b = Bounds::new([-2.5; 3], [5.0; 3]);
    let r = both(
        |x| free(styblinski_tang(x)),
        [3.0, 3.2, 2.9],
        b,
        TunnelingOptions::default(),
        5,
    );
    assert!(r.local > -76.0, "local run should end at (2.75, …): {}", r.local);
    assert!((r.global.sample.value - 3.0 * -36.71875).abs() < 1e-9, "{:?}", r.global);
    assert_eq!(
        r.global.x, [-2.5; 3],
        "the minimum is the corner, exactly on the bounds"
    );
}

/// The six-hump camel with a disc around one of its global minima and another around the local minimum
/// (1.7036, −0.7961) declared infeasible: a local run from beside the second disc ends on its rim, and the
/// constrained global minimum is the remaining global minimum (−0.0898, 0.7126).
fn camel_with_holes(x: &[f64; 2]) -> Sample {
    let hole = |cx: f64, cy: f64, r: f64| (r - ((x[0] - cx).powi(2) + (x[1] - cy).powi(2)).sqrt()).max(0.0);
    Sample {
        value: six_hump_camel(x),
        violation: hole(0.0898, -0.7126, 0.3) + hole(1.7036, -0.7961, 0.3),
    }
}

#[test]
fn infeasible_regions_block_the_local_run() {
    let b = Bounds::new([-3.0, -2.0], [3.0, 2.0]);
    let r = both(camel_with_holes, [1.75, -1.15], b, TunnelingOptions::default(), 6);
    assert!(
        r.local > -0.2,
        "local run should stop on the rim of the disc at (1.70, −0.80): {}",
        r.local
    );
    assert!(r.global.sample.feasible());
    assert!((r.global.sample.value - CAMEL_MIN).abs() < 1e-6, "{:?}", r.global);
    assert_near(&r.global.x, &[-0.089842, 0.712656], 1e-3);
}

#[test]
fn infeasible_start_is_searched_first() {
    let b = Bounds::new([-3.0, -2.0], [3.0, 2.0]);
    let mut obj = camel_with_holes;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let opts = TunnelingOptions::default();
    let (x, s, _) = feasibility_search(&mut obj, [0.0898, -0.7126], b, &opts, &mut rng, &never).unwrap();
    assert!(s.feasible(), "{x:?} {s:?}");
    // A start with no feasible point anywhere is an error, not a panic or a loop.
    let mut nowhere = |_: &[f64; 2]| Sample {
        value: 0.0,
        violation: 1.0,
    };
    let e = tunneling(&mut nowhere, [0.0, 0.0], b, &opts, &mut rng, &never, &mut |_| {}).unwrap_err();
    assert!(
        matches!(e, OptimizeError::Infeasible { violation, point: Some(ref p) } if violation == 1.0 && p.len() == 2),
        "{e:?}"
    );
}

#[test]
fn same_seed_same_result_and_cancellation_is_immediate() {
    let b = Bounds::new([-10.0; 3], [10.0; 3]);
    let opts = TunnelingOptions::default();
    let run = |seed| {
        let mut obj = |x: &[f64; 3]| free(levy(x));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        tunneling(&mut obj, [-6.0, 4.0, 3.0], b, &opts, &mut rng, &never, &mut |_| {}).unwrap()
    };
    let (a, a2) = (run(9), run(9));
    assert_eq!(a, a2);
    assert_eq!(a.history.len() as u32, a.cycles);
    let count = std::cell::Cell::new(0u64);
    let mut obj = |x: &[f64; 3]| {
        count.set(count.get() + 1);
        free(levy(x))
    };
    let cancel = || count.get() >= 37;
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let e = tunneling(&mut obj, [-6.0, 4.0, 3.0], b, &opts, &mut rng, &cancel, &mut |_| {}).unwrap_err();
    assert_eq!(e, OptimizeError::Cancelled);
    assert_eq!(count.get(), 37, "no evaluation after the flag is raised");
}

#[test]
fn evaluation_cap_and_cycle_reports() {
    let b = Bounds::new([-10.0; 4], [10.0; 4]);
    let opts = TunnelingOptions {
        max_evaluations: 500,
        ..Default::default()
    };
    let mut obj = |x: &[f64; 4]| free(levy(x));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut seen = Vec::new();
    let r = tunneling(&mut obj, [-6.3, 4.7, -3.1, 7.9], b, &opts, &mut rng, &never, &mut |e| {
        if let SearchEvent::CycleEnd(c) = e {
            seen.push(*c)
        }
    })
    .unwrap();
    assert_eq!(r.termination, Termination::EvaluationCap);
    assert_eq!(r.evaluations, 500);
    assert_eq!(seen, r.history);
    assert!(
        seen.windows(2)
            .all(|w| w[1].value <= w[0].value && w[1].cycle == w[0].cycle + 1)
    );
    assert_eq!(r.sample.value, seen.last().unwrap().value);
}

#[test]
fn auxiliary_function_gradient_matches_differences() {
    let (xs, fs) = ([0.3, 0.4], 1.0);
    let f = |x: &[f64; 2]| 1.0 + (x[0] - 0.3).powi(2) + 3.0 * (x[1] - 0.4).powi(2) + x[0] * x[1] - 0.12;
    let grad = |x: &[f64; 2]| [2.0 * (x[0] - 0.3) + x[1], 6.0 * (x[1] - 0.4) + x[0]];
    let poles = [[0.6, 0.1]];
    let x = [0.45, 0.33];
    let (v, g) = auxiliary_function(&x, f(&x), &grad(&x), &xs, fs, &poles, 2.5);
    for i in 0..2 {
        let mut t = x;
        t[i] += 1e-7;
        let (vt, _) = auxiliary_function(&t, f(&t), &grad(&t), &xs, fs, &poles, 2.5);
        assert!(
            ((vt - v) / 1e-7 - g[i]).abs() < 1e-4 * (1.0 + g[i].abs()),
            "{i}: {} vs {}",
            (vt - v) / 1e-7,
            g[i]
        );
    }
    // A pole at x*: F grows without bound towards it when f − f* > 0.
    let near = [0.3 + 1e-4, 0.4];
    assert!(auxiliary_function(&near, f(&near), &grad(&near), &xs, fs, &[], 2.0).0 > 1e6);
}

#[test]
fn local_phase_alone_respects_the_box() {
    let b = Bounds::new([-2.5; 2], [5.0; 2]);
    let mut obj = |x: &[f64; 2]| free(styblinski_tang(x));
    let (x, s, _) = local_minimum(&mut obj, [-1.0, -1.0], b, &LocalOptions::default(), 10_000, &never).unwrap();
    assert_eq!(x, [-2.5, -2.5]);
    assert!((s.value + 2.0 * 36.71875).abs() < 1e-12);
}

/// Every accepted step of both phases is reported, numbered 1, 2, … with the cycle ends, in the order of
/// the search; the best value they carry never rises, and re-running the same search reports the same
/// events (what a job's rerun relies on to recognise the events it already recorded).
#[test]
fn step_events_number_the_search_and_repeat_exactly() {
    let b = Bounds::new([-10.0; 4], [10.0; 4]);
    let opts = TunnelingOptions {
        max_evaluations: 4000,
        ..Default::default()
    };
    let run = || {
        let mut obj = |x: &[f64; 4]| free(levy(x));
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut events = Vec::new();
        let r = tunneling(&mut obj, [-6.3, 4.7, -3.1, 7.9], b, &opts, &mut rng, &never, &mut |e| {
            events.push(*e)
        })
        .unwrap();
        (r, events)
    };
    let (r, events) = run();
    let number = |e: &SearchEvent<4>| match e {
        SearchEvent::Step(s) => s.step,
        SearchEvent::CycleEnd(c) => c.step,
    };
    assert!(events.iter().enumerate().all(|(i, e)| number(e) == i as u64 + 1));
    let steps: Vec<&StepReport<4>> = events
        .iter()
        .filter_map(|e| match e {
            SearchEvent::Step(s) => Some(s),
            _ => None,
        })
        .collect();
    let phases = |p| steps.iter().filter(|s| s.phase == p).count();
    assert!(
        phases(SearchPhase::Minimization) > r.cycles as usize,
        "{} steps",
        steps.len()
    );
    assert!(phases(SearchPhase::Tunneling) > 0);
    // The value is the best so far: it never rises, and the last one is no better than the result.
    let values: Vec<f64> = events
        .iter()
        .map(|e| match e {
            SearchEvent::Step(s) => s.value,
            SearchEvent::CycleEnd(c) => c.value,
        })
        .collect();
    assert!(values.windows(2).all(|w| w[1] <= w[0]));
    assert!(*values.last().unwrap() >= r.sample.value);
    // Cycle numbers: minimisation steps of cycle c come before its end, tunneling steps after it.
    let mut cycle_ended = 0;
    for e in &events {
        match e {
            SearchEvent::CycleEnd(c) => cycle_ended = c.cycle,
            SearchEvent::Step(s) if s.phase == SearchPhase::Minimization => assert_eq!(s.cycle, cycle_ended + 1),
            SearchEvent::Step(s) => assert_eq!(s.cycle, cycle_ended),
        }
    }
    let ends: Vec<CycleReport<4>> = events
        .iter()
        .filter_map(|e| match e {
            SearchEvent::CycleEnd(c) => Some(*c),
            _ => None,
        })
        .collect();
    assert_eq!(ends, r.history);
    assert_eq!(run().1, events);
}

/// A run cancelled part-way reports a prefix of what the uninterrupted run reports, and no cycle end of
/// its own: a job rerun after a restart then finds nothing recorded that it would not report itself.
#[test]
fn a_cancelled_run_reports_a_prefix_of_the_uninterrupted_one() {
    let b = Bounds::new([-10.0; 4], [10.0; 4]);
    let opts = TunnelingOptions {
        max_evaluations: 3000,
        ..Default::default()
    };
    let run = |cancel_after: u64| {
        let mut obj = |x: &[f64; 4]| free(levy(x));
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let polls = std::cell::Cell::new(0u64);
        let cancel = || {
            polls.set(polls.get() + 1);
            polls.get() > cancel_after
        };
        let mut events = Vec::new();
        let r = tunneling(
            &mut obj,
            [-6.3, 4.7, -3.1, 7.9],
            b,
            &opts,
            &mut rng,
            &cancel,
            &mut |e| events.push(*e),
        );
        (r, events)
    };
    let (full, all) = run(u64::MAX);
    let full = full.unwrap();
    assert!(full.cycles >= 2, "{} cycles", full.cycles);
    let mut shorter = 0;
    for cut in [10, 150, 700, full.evaluations / 2, full.evaluations - 3] {
        let (r, events) = run(cut);
        assert_eq!(r.unwrap_err(), OptimizeError::Cancelled);
        assert!(events.len() <= all.len());
        assert_eq!(events[..], all[..events.len()], "cancelled after {cut} evaluations");
        shorter += usize::from(events.len() < all.len());
    }
    assert!(shorter >= 4);
}

/// How many evaluations a search makes on the box [−2, 2]², and how many points inside it are evaluated
/// more than once: the search is deterministic, so such a repeat is an evaluation wasted.
fn repeats<const D: usize>(run: impl FnOnce(&mut dyn FnMut(&[f64; D]) -> Sample)) -> (u64, u64) {
    let mut seen = std::collections::HashMap::<[u64; D], u32>::new();
    let mut record = |x: &[f64; D]| {
        *seen.entry(x.map(f64::to_bits)).or_default() += 1;
    };
    run(&mut |x| {
        record(x);
        // A kink at the minimum: forward-difference gradients never vanish there, so the line search
        // ends by failing, along the quasi-Newton direction and then along the steepest descent.
        free((x[0] - 0.3).abs() + 2.0 * (x[1] + 0.2).abs() + 0.1 * levy(x))
    });
    let total = seen.values().map(|&n| n as u64).sum();
    // Descents of the tunneling phase that run into the same corner of the box probe it again, each
    // from its own start; inside the box nothing is evaluated twice.
    let inside = |x: &[u64; D]| x.iter().all(|&v| f64::from_bits(v).abs() < 1.9);
    (total, seen.iter().filter(|&(x, &n)| n > 1 && inside(x)).count() as u64)
}

#[test]
fn a_failed_line_search_is_not_repeated() {
    let b = Bounds::new([-2.0, -2.0], [2.0, 2.0]);
    let opts = TunnelingOptions::default();
    let (local_total, local_repeated) = repeats::<2>(|f| {
        let mut obj = |x: &[f64; 2]| f(x);
        local_minimum(&mut obj, [1.1, 0.9], b, &opts.local, 100_000, &never).unwrap();
    });
    assert!(local_total > 20, "{local_total}");
    assert_eq!(local_repeated, 0, "of {local_total} evaluations");
    let (total, repeated) = repeats::<2>(|f| {
        let mut obj = |x: &[f64; 2]| f(x);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        tunneling(&mut obj, [1.1, 0.9], b, &opts, &mut rng, &never, &mut |_| {}).unwrap();
    });
    assert!(total > 200, "{total}");
    assert_eq!(repeated, 0, "of {total} evaluations");
}
