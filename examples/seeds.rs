//! How much each k's optimum of the paper's three experiments depends on the seed of the tunneling start
//! directions: every experiment is solved with the default seed and with seeds 1, 2, …; per k
//! it prints the best f3 any seed found, how far above it the default seed's result lies (relative), how
//! many seeds end more than 1e-4 above it, and the worst seed's excess.
//!
//! A k whose seeds disagree is one where the tunneling phase finds the best basin only sometimes; a
//! speed-up that changes the search's path (not only its cost) moves such a k to another seed's basin.
//!
//! ```sh
//! cargo run --release --example seeds -- --seeds 8 [--paper] [--set restarts=2 …] [--json runs.json]
//! ```

use anyhow::{Context, Result};
use clap::Parser;
use serde_json::Value;

use taskplace::domain::solve::{NoObserver, solve};
use taskplace::domain::spec::{DEFAULT_SEED, JobSpec, OptimizerSpec};
use taskplace::experiments::EXPERIMENTS;

#[derive(Parser)]
struct Args {
    /// Seeds per experiment: the default one, then 1, 2, …
    #[arg(long, default_value_t = 8)]
    seeds: u64,
    /// The paper's method rather than the job defaults: 12 start directions, no restarts, independent k
    /// values (`optimizer.directions` 12, `restarts` 0, `share_k` false).
    #[arg(long)]
    paper: bool,
    /// Only these experiments (1, 2, 3; default: all).
    #[arg(long, value_delimiter = ',')]
    experiments: Vec<usize>,
    /// Only these k values (default: each experiment's own grid).
    #[arg(long, value_delimiter = ',')]
    k: Vec<f64>,
    /// Any other optimizer field, as `name=value` (JSON), e.g. `--set patience=3`; may be repeated.
    #[arg(long = "set")]
    set: Vec<String>,
    /// Also write every seed's per-k f3 and evaluations as JSON to this file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let seeds: Vec<u64> = std::iter::once(DEFAULT_SEED).chain(1..args.seeds).collect();
    let mut dump = Vec::new();
    for (e, text) in EXPERIMENTS.iter().enumerate() {
        if !args.experiments.is_empty() && !args.experiments.contains(&(e + 1)) {
            continue;
        }
        let mut job: Value = serde_json::from_str(text)?;
        if !args.k.is_empty() {
            job["k"] = serde_json::json!(args.k);
        }
        // f3[seed][k]
        let mut f3: Vec<Vec<f64>> = Vec::new();
        let mut ks = Vec::new();
        let mut evaluations = 0;
        for &seed in &seeds {
            if args.paper {
                job["optimizer"] = serde_json::to_value(OptimizerSpec::paper_method())?;
            }
            job["optimizer"]["seed"] = seed.into();
            for kv in &args.set {
                let (name, value) = kv.split_once('=').context("--set takes name=value")?;
                job["optimizer"][name] = serde_json::from_str(value).with_context(|| format!("--set {kv}"))?;
            }
            let spec = JobSpec::from_json(&job.to_string())?;
            let result = solve(&spec, &NoObserver).with_context(|| format!("experiment {}, seed {seed}", e + 1))?;
            ks = result.per_k.iter().map(|o| o.k).collect();
            dump.push(serde_json::json!({
                "experiment": e + 1,
                "seed": seed,
                "f3": result.per_k.iter().map(|o| o.f3).collect::<Vec<_>>(),
                "evaluations": result.per_k.iter().map(|o| o.evaluations).collect::<Vec<_>>(),
            }));
            f3.push(result.per_k.iter().map(|o| o.f3).collect());
            evaluations += result.per_k.iter().map(|o| o.evaluations).sum::<u64>();
        }
        println!(
            "experiment {}: {} seeds (the default {DEFAULT_SEED}, then 1, 2, …), {evaluations} evaluations in all",
            e + 1,
            seeds.len()
        );
        println!("| k | best f3 | default seed | seeds > 1e-4 above | worst seed |");
        println!("|---|---|---|---|---|");
        for (i, k) in ks.iter().enumerate() {
            let best = f3.iter().map(|r| r[i]).fold(f64::INFINITY, f64::min);
            let excess: Vec<f64> = f3.iter().map(|r| (r[i] - best) / best.abs()).collect();
            let above = excess.iter().filter(|&&x| x > 1e-4).count();
            let worst = excess.iter().copied().fold(0.0, f64::max);
            println!(
                "| {k:.1} | {best:.5} | {:+.1e} | {above} of {} | {worst:+.1e} |",
                excess[0],
                seeds.len()
            );
        }
        println!();
    }
    if let Some(path) = args.json {
        std::fs::write(&path, serde_json::to_string(&dump)?).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
