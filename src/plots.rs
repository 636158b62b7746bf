//! SVG plots of a solved job: f4 along the tunneling cycles per k (the paper's Figures 3, 9, 14) and the
//! task path before and after placement in top and side views (Figures 5, 11, 16), its failing samples
//! marked.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::domain::objective::{PlacementProblem, Workspace};
use crate::domain::report::EvaluateReport;
use crate::domain::solve::SolveResult;
use crate::domain::task::Placement;

fn err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("plotting: {e}")
}

/// Write `history.svg` and `path.svg` into `dir` (created if needed); returns their paths.
pub fn write_all(dir: &Path, problem: &PlacementProblem, r: &SolveResult) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)?;
    let h = dir.join("history.svg");
    history(&h, r)?;
    let p = dir.join("path.svg");
    // The best optimum is feasible, so it marks nothing; the rule is the evaluate report's all the same.
    let x = r.best.optimum.placement;
    let (_, samples) = problem.evaluate_detailed(&x, &mut Workspace::new(problem));
    let failing: Vec<usize> = (0..samples.len())
        .filter(|&i| !problem.sample_violations(&samples[i]).is_empty())
        .collect();
    paths(&p, problem, x, "optimal", &failing)?;
    Ok(vec![h, p])
}

/// The path plot of an evaluated placement (`taskplace evaluate --svg`), its failing samples marked.
pub fn evaluated_path(file: &Path, problem: &PlacementProblem, report: &EvaluateReport) -> anyhow::Result<()> {
    let failing: Vec<usize> = (0..report.samples.len())
        .filter(|&i| !report.samples[i].violations.is_empty())
        .collect();
    paths(file, problem, report.placement, "placed", &failing)
}

/// f4 of each k's best placement after every tunneling cycle.
pub fn history(file: &Path, r: &SolveResult) -> anyhow::Result<()> {
    let root = SVGBackend::new(file, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let max_cycle = r.per_k.iter().map(|o| o.history.len()).max().unwrap_or(1).max(2) as u32;
    let vals = r
        .per_k
        .iter()
        .flat_map(|o| o.history.iter().map(|h| h.f4))
        .filter(|v| v.is_finite());
    let (lo, hi) = vals.fold((2.0f64, 2.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let pad = 0.05 * (hi - lo).max(1e-3);
    let mut chart = ChartBuilder::on(&root)
        .caption("f4 along the tunneling cycles", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0u32..max_cycle, (lo - pad)..(hi + pad))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("cycle")
        .y_desc("f4 = f1⁰/f1 + f2/f2⁰")
        .draw()
        .map_err(err)?;
    let n = r.per_k.len().max(1);
    for (i, o) in r.per_k.iter().enumerate() {
        let color = HSLColor(i as f64 / n as f64 * 0.85, 0.8, 0.45);
        // Cycle 0 is the reference, where f4 = 2 by definition (Eq. 15).
        let pts = std::iter::once((0u32, 2.0)).chain(o.history.iter().map(|h| (h.cycle, h.f4)));
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(err)?
            .label(format!("k = {:.2}", o.k))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// The task path as given (dashed in the paper; here grey) and as placed by `x` (`label`: the best
/// optimum, or an evaluated placement), seen from above (x, y) and from the side (y, z), with the robot
/// base at the origin; the samples in `failing` (indices) are marked with a cross.
pub fn paths(
    file: &Path,
    problem: &PlacementProblem,
    x: Placement,
    label: &str,
    failing: &[usize],
) -> anyhow::Result<()> {
    let root = SVGBackend::new(file, (1100, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let before: Vec<[f64; 3]> = problem.task.points.iter().map(|p| [p.x, p.y, p.z]).collect();
    let after: Vec<[f64; 3]> = problem
        .task
        .points
        .iter()
        .map(|p| {
            let q = x.apply(p);
            [q.x, q.y, q.z]
        })
        .collect();
    let panels = root.split_evenly((1, 2));
    for (panel, (a, b, title)) in panels
        .iter()
        .zip([(0, 1, "top view (x, y)"), (1, 2, "side view (y, z)")])
    {
        let all = before.iter().chain(&after).chain(std::iter::once(&[0.0; 3]));
        let (mut lo_a, mut hi_a, mut lo_b, mut hi_b) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in all {
            lo_a = lo_a.min(p[a]);
            hi_a = hi_a.max(p[a]);
            lo_b = lo_b.min(p[b]);
            hi_b = hi_b.max(p[b]);
        }
        // Equal scales on both axes, so the path keeps its shape.
        let span = (hi_a - lo_a).max(hi_b - lo_b).max(1e-3) * 1.1;
        let (ca, cb) = (0.5 * (lo_a + hi_a), 0.5 * (lo_b + hi_b));
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(
                (ca - span / 2.0)..(ca + span / 2.0),
                (cb - span / 2.0)..(cb + span / 2.0),
            )
            .map_err(err)?;
        let names = ["x (m)", "y (m)", "z (m)"];
        chart
            .configure_mesh()
            .x_desc(names[a])
            .y_desc(names[b])
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                before.iter().map(|p| (p[a], p[b])),
                BLACK.mix(0.45).stroke_width(2),
            ))
            .map_err(err)?
            .label("proposed")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.45).stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                after.iter().map(|p| (p[a], p[b])),
                BLUE.stroke_width(2),
            ))
            .map_err(err)?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLUE.stroke_width(2)));
        if !failing.is_empty() {
            let marker = MAGENTA.stroke_width(2);
            chart
                .draw_series(
                    failing
                        .iter()
                        .map(|&i| Cross::new((after[i][a], after[i][b]), 5, marker)),
                )
                .map_err(err)?
                .label(format!("failing sample ({} of {})", failing.len(), after.len()))
                .legend(move |(x, y)| Cross::new((x + 9, y), 5, marker));
        }
        chart
            .draw_series(std::iter::once(Circle::new((0.0, 0.0), 5, RED.filled())))
            .map_err(err)?
            .label("robot base")
            .legend(|(x, y)| Circle::new((x + 9, y), 4, RED.filled()));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
