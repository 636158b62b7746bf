//! The whole 11-k job of the paper's third experiment (Puma 560, N = 54) on the default rayon pool: with
//! the job defaults (restarts and sharing across k) and with the paper's method (12 tunneling
//! start directions, no restarts, independent k values).

use criterion::{Criterion, criterion_group, criterion_main};

use taskplace::domain::solve::{NoObserver, solve};
use taskplace::domain::spec::{JobSpec, OptimizerSpec};

fn experiment3(c: &mut Criterion) {
    let text = include_str!("../examples/experiment3.json");
    let defaults = JobSpec::from_json(text).expect("experiment 3 parses");
    let mut paper: serde_json::Value = serde_json::from_str(text).expect("experiment 3 is JSON");
    paper["optimizer"] = serde_json::to_value(OptimizerSpec::paper_method()).expect("settings are JSON");
    let paper = JobSpec::from_json(&paper.to_string()).expect("the paper's method parses");
    let mut g = c.benchmark_group("solve");
    g.sample_size(10);
    for (name, spec) in [("experiment3_11k", &defaults), ("experiment3_11k_paper_method", &paper)] {
        g.bench_function(name, |b| {
            b.iter(|| solve(std::hint::black_box(spec), &NoObserver).expect("experiment 3 solves"))
        });
    }
    g.finish();
}

criterion_group!(benches, experiment3);
criterion_main!(benches);
