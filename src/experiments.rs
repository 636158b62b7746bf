//! The paper's three experiments (docs/method.md §8) and their comparison tables.

use std::fmt::Write;
use std::time::Duration;

use crate::domain::solve::SolveResult;

/// The job documents of the three experiments.
pub const EXPERIMENTS: [&str; 3] = [
    include_str!("../examples/experiment1.json"),
    include_str!("../examples/experiment2.json"),
    include_str!("../examples/experiment3.json"),
];

/// The paper's reported best k and its values (docs/method.md §8; Tables 1–3).
pub struct PaperResult {
    pub robot: &'static str,
    pub k: f64,
    pub f1: (f64, f64),
    pub f2: (f64, f64),
    pub f4: f64,
    pub placement: [f64; 4],
}

pub const PAPER: [PaperResult; 3] = [
    PaperResult {
        robot: "SCARA",
        k: 0.9,
        f1: (0.067, 0.108),
        f2: (6.451, 5.261),
        f4: 1.436,
        placement: [0.107, -0.013, -0.227, 0.055],
    },
    PaperResult {
        robot: "SCARA",
        k: 0.7,
        f1: (0.065, 0.095),
        f2: (5.989, 5.773),
        f4: 1.650,
        placement: [0.044, 0.084, -0.116, 0.066],
    },
    PaperResult {
        robot: "Puma 560",
        k: 0.5,
        f1: (0.053, 0.087),
        f2: (1461.114, 862.289),
        f4: 1.202,
        placement: [0.391, 0.101, 0.169, 0.418],
    },
];

fn vec4(v: [f64; 4]) -> String {
    format!("({:.3}, {:.3}, {:.3}, {:.3})", v[0], v[1], v[2], v[3])
}

/// A table like the paper's Tables 1–3 for experiment `index` (0-based), then the per-k optima
/// (Figures 2 and 8), both beside the paper's values.
pub fn table(index: usize, r: &SolveResult, elapsed: Duration) -> String {
    let p = &PAPER[index];
    let b = &r.best.optimum;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n## Experiment {} ({}): best k = {} (paper: {}){}\n",
        index + 1,
        p.robot,
        b.k,
        p.k,
        if r.reference.searched {
            " — reference placement searched"
        } else {
            ""
        }
    );
    let _ = writeln!(s, "| | initial | optimal | paper initial | paper optimal |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    let _ = writeln!(
        s,
        "| minimal manipulability f1 | {:.4} | {:.4} | {:.3} | {:.3} |",
        r.reference.f1, b.f1, p.f1.0, p.f1.1
    );
    let _ = writeln!(
        s,
        "| mechanical power f2 | {:.3} | {:.3} | {:.3} | {:.3} |",
        r.reference.f2, b.f2, p.f2.0, p.f2.1
    );
    let _ = writeln!(s, "| overall index f4 | 2.000 | {:.3} | 2.000 | {:.3} |", b.f4, p.f4);
    let _ = writeln!(
        s,
        "| design variables (β, δx, δy, δz) | {} | {} | (0, 0, 0, 0) | {} |",
        vec4(r.reference.placement.into()),
        vec4(b.placement.into()),
        vec4(p.placement)
    );
    let _ = writeln!(
        s,
        "\nPer k (f3 minimised; f4 compares them; \"from k\": continued from a point that k's search saw, \
         `optimizer.share_k`):\n"
    );
    let _ = writeln!(
        s,
        "| k | f1 | f2 | f3 | f4 | (β, δx, δy, δz) | cycles | evaluations | from k |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for o in &r.per_k {
        let _ = writeln!(
            s,
            "| {:.1} | {:.4} | {:.3} | {:.4} | {:.4}{} | {} | {} | {} | {} |",
            o.k,
            o.f1,
            o.f2,
            o.f3,
            o.f4,
            if o.k_index == b.k_index { " ←" } else { "" },
            vec4(o.placement.into()),
            o.cycles,
            o.evaluations,
            o.shared_from.map_or(String::new(), |k| format!("{k:.1}"))
        );
    }
    let total: u64 = r.per_k.iter().map(|o| o.evaluations).sum();
    let _ = writeln!(s, "\n{} evaluations in {:.2} s wall.", total, elapsed.as_secs_f64());
    s
}
