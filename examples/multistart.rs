//! Where local searches from random feasible placements end, for one of the paper's experiments and one k:
//! the measurement behind the optimiser's restarts. It draws uniform random placements in the
//! job's box until `--starts` of them are feasible, runs one minimisation phase (the solver's own,
//! `optimizer::local_minimum`, to convergence) from each, and prints the distinct end values, lowest first,
//! with how many starts ended there (within 1e-4, relative) and one placement that did.
//!
//! ```sh
//! cargo run --release --example multistart -- --experiment 1 --k 0 --starts 100
//! ```

use anyhow::{Context, Result};
use clap::Parser;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use taskplace::domain::objective::{Reference, Workspace};
use taskplace::domain::optimizer::{Bounds, LocalOptions, Sample, local_minimum};
use taskplace::domain::spec::JobSpec;
use taskplace::domain::task::Placement;
use taskplace::experiments::EXPERIMENTS;

#[derive(Parser)]
struct Args {
    /// The paper's experiment: 1, 2 or 3.
    #[arg(long, default_value_t = 1)]
    experiment: usize,
    /// The weight k of Eq. 10.
    #[arg(long, default_value_t = 0.0)]
    k: f64,
    /// Feasible starts.
    #[arg(long, default_value_t = 100)]
    starts: usize,
    /// Seed of the random placements.
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let text = EXPERIMENTS
        .get(args.experiment.wrapping_sub(1))
        .context("--experiment is 1, 2 or 3")?;
    let job = JobSpec::from_json(text)?.validate()?;
    let problem = job.problem;
    let mut ws = Workspace::new(&problem);
    // The reference f1⁰, f2⁰ (the experiments' initial placements are feasible).
    let e0 = problem.evaluate(&job.initial, &mut ws);
    let r = Reference { f1: e0.f1, f2: e0.f2 };
    let bounds = Bounds::new(job.bounds.lower(), job.bounds.upper());
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let (mut ends, mut drawn, mut evaluations) = (Vec::new(), 0u64, 0u64);
    while ends.len() < args.starts {
        drawn += 1;
        let x: [f64; 4] =
            std::array::from_fn(|i| bounds.lower[i] + rng.random::<f64>() * (bounds.upper[i] - bounds.lower[i]));
        let e = problem.evaluate(&Placement::from(x), &mut ws);
        evaluations += 1;
        if !(e.feasible && e.f3(args.k, &r).is_finite()) {
            continue;
        }
        let mut objective = |x: &[f64; 4]| {
            let e = problem.evaluate(&Placement::from(*x), &mut ws);
            Sample {
                value: e.f3(args.k, &r),
                violation: e.violation(),
            }
        };
        let (end, s, used) = local_minimum(&mut objective, x, bounds, &LocalOptions::default(), u64::MAX, &|| false)?;
        evaluations += used;
        ends.push((s.value, end));
    }
    ends.sort_by(|a, b| a.0.total_cmp(&b.0));
    println!(
        "experiment {}, k = {}: {} feasible starts of {drawn} random placements, {evaluations} evaluations",
        args.experiment, args.k, args.starts
    );
    println!("| f3 | starts ending there | one of their placements (β, δx, δy, δz) |");
    println!("|---|---|---|");
    let mut i = 0;
    while i < ends.len() {
        let (v, x) = ends[i];
        let n = ends[i..].iter().take_while(|(w, _)| (w - v) <= 1e-4 * v.abs()).count();
        println!(
            "| {v:.5} | {n} | ({:.3}, {:.3}, {:.3}, {:.3}) |",
            x[0], x[1], x[2], x[3]
        );
        i += n;
    }
    Ok(())
}
