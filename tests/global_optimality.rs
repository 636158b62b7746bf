//! The tunneling optimum of each k is the global one: compared with a dense exhaustive grid over the
//! bounds followed by local refinement of the best grid points (issue 3, "Proof that it finds the global
//! optimum").

use rayon::prelude::*;

use taskplace::domain::objective::{Reference, Workspace};
use taskplace::domain::optimizer::{Bounds, LocalOptions, Sample, local_minimum};
use taskplace::domain::report::scan;
use taskplace::domain::solve::{NoObserver, solve};
use taskplace::domain::spec::JobSpec;
use taskplace::domain::task::Placement;
use taskplace::experiments::EXPERIMENTS;

/// Grid points per design variable (β, δx, δy, δz).
const GRID: [usize; 4] = [12, 9, 9, 9];
/// Best grid points refined per k.
const REFINED: usize = 4;

fn check(index: usize) {
    let spec = JobSpec::from_json(EXPERIMENTS[index]).unwrap();
    let problem = spec.problem().unwrap();
    let (_, b) = spec.search_box().unwrap();
    let (lo, hi) = (b.lower(), b.upper());
    let result = solve(&spec, &NoObserver).unwrap();
    let r = Reference {
        f1: result.reference.f1,
        f2: result.reference.f2,
    };

    let mut grid = Vec::new();
    for i in 0..GRID[0] {
        for j in 0..GRID[1] {
            for k in 0..GRID[2] {
                for l in 0..GRID[3] {
                    let at = |d: usize, n: usize| lo[d] + (hi[d] - lo[d]) * n as f64 / (GRID[d] - 1) as f64;
                    grid.push(Placement::from([at(0, i), at(1, j), at(2, k), at(3, l)]));
                }
            }
        }
    }
    // f1 and f2 do not depend on k: one scan serves every k.
    let lines = scan(&problem, &grid);
    let bounds = Bounds::new(lo, hi);
    let refined: Vec<(f64, [f64; 4])> = result
        .per_k
        .par_iter()
        .map(|o| {
            let k = o.k;
            let mut ranked: Vec<(f64, [f64; 4])> = lines
                .iter()
                .filter(|l| l.feasible)
                .map(|l| {
                    let e = taskplace::domain::objective::Evaluation {
                        f1: l.f1,
                        f2: l.f2,
                        s_e: l.s_e,
                        feasible: l.feasible,
                    };
                    (e.f3(k, &r), l.placement.into())
                })
                .filter(|(f, _)| f.is_finite())
                .collect();
            ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut ws = Workspace::new(&problem);
            let mut obj = |x: &[f64; 4]| {
                let e = problem.evaluate(&Placement::from(*x), &mut ws);
                Sample {
                    value: e.f3(k, &r),
                    violation: e.s_e,
                }
            };
            ranked
                .iter()
                .take(REFINED)
                .map(|(_, x)| {
                    let (x, s, _) =
                        local_minimum(&mut obj, *x, bounds, &LocalOptions::default(), 100_000, &|| false).unwrap();
                    (s.value, x)
                })
                .fold((f64::INFINITY, [0.0; 4]), |a, b| if b.0 < a.0 { b } else { a })
        })
        .collect();
    let mut worst = 0.0f64;
    for (o, (g, gx)) in result.per_k.iter().zip(&refined) {
        eprintln!(
            "experiment {} k = {:.1}: tunneling f3 = {:.6} at {:.3?} ({} cycles, {} evaluations), grid + refinement {:.6} at {:.3?}",
            index + 1,
            o.k,
            o.f3,
            <[f64; 4]>::from(o.placement),
            o.cycles,
            o.evaluations,
            g,
            gx
        );
        worst = worst.max(o.f3 / g - 1.0);
    }
    for (o, (g, _)) in result.per_k.iter().zip(&refined) {
        assert!(
            o.f3 <= g * 1.005,
            "experiment {} k = {}: tunneling f3 {} is worse than the grid's {}",
            index + 1,
            o.k,
            o.f3,
            g
        );
    }
    eprintln!("experiment {}: worst excess {:.3} %", index + 1, 100.0 * worst);
}

#[test]
fn experiment_1_is_global() {
    check(0);
}

#[test]
fn experiment_2_is_global() {
    check(1);
}

#[test]
fn experiment_3_is_global() {
    check(2);
}
