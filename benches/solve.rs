//! The whole 11-k job of the paper's third experiment (Puma 560, N = 54) on the default rayon pool.

use criterion::{Criterion, criterion_group, criterion_main};

use taskplace::domain::solve::{NoObserver, solve};
use taskplace::domain::spec::JobSpec;

fn experiment3(c: &mut Criterion) {
    let spec = JobSpec::from_json(include_str!("../examples/experiment3.json")).expect("experiment 3 parses");
    let mut g = c.benchmark_group("solve");
    g.sample_size(10);
    g.bench_function("experiment3_11k", |b| {
        b.iter(|| solve(std::hint::black_box(&spec), &NoObserver).expect("experiment 3 solves"))
    });
    g.finish();
}

criterion_group!(benches, experiment3);
criterion_main!(benches);
