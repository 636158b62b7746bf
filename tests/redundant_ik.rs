//! Position-only IK of a 7-joint arm (the Panda) along a path: smooth joint paths, the 1e-10 m tolerance
//! kept, and the null-space step toward `home` doing what it is for (docs/method.md §9.14).

use nalgebra::Vector3;
use taskplace::domain::ik::{IkOptions, IkScratch, solve_position};
use taskplace::domain::kinematics::{JointTrig, tool_point};
use taskplace::domain::robot::{Chain, NULL_SPACE_GAIN, Robot};

fn panda() -> Chain {
    Robot::builtin("panda").unwrap().validate().unwrap()
}

/// A pick line at a bench, in the Panda's base frame: across the front at 0.2 m height, then up and
/// back over it (continuous in position; a corner at each end, as a pick-and-place move has).
fn pick_path(samples_per_leg: usize) -> Vec<Vector3<f64>> {
    let corners = [
        Vector3::new(0.45, -0.25, 0.2),
        Vector3::new(0.45, 0.25, 0.2),
        Vector3::new(0.55, 0.25, 0.45),
        Vector3::new(0.55, -0.25, 0.45),
        Vector3::new(0.45, -0.25, 0.2),
    ];
    let mut out = Vec::new();
    for w in corners.windows(2) {
        for i in 0..samples_per_leg {
            let s = i as f64 / samples_per_leg as f64;
            out.push(w[0] + (w[1] - w[0]) * s);
        }
    }
    out.push(corners[4]);
    out
}

/// Solve the path sample by sample, warm-started, from the robot's home (as the objective does).
fn solve_path(chain: &Chain, path: &[Vector3<f64>]) -> Vec<Vec<f64>> {
    let opts = IkOptions::default();
    let (mut trig, mut scratch) = (JointTrig::new(), IkScratch::new());
    let mut q = chain.home.clone();
    let mut out = Vec::with_capacity(path.len());
    for (i, target) in path.iter().enumerate() {
        let s = solve_position(chain, target, &mut q, &opts, &mut trig, &mut scratch);
        assert!(s.error < opts.tolerance, "sample {i}: error {:e}", s.error);
        assert!((tool_point(chain, &q) - target).norm() < opts.tolerance, "sample {i}");
        for (j, (v, l)) in q.iter().zip(&chain.links).enumerate() {
            assert!(
                *v >= l.lower && *v <= l.upper,
                "sample {i} joint {j}: {v} outside its limits"
            );
        }
        out.push(q.clone());
    }
    out
}

fn max_step(qs: &[Vec<f64>]) -> f64 {
    qs.windows(2)
        .flat_map(|w| w[0].iter().zip(&w[1]).map(|(a, b)| (a - b).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn the_panda_is_redundant_and_gets_the_null_space_step() {
    let c = panda();
    assert_eq!(c.dof(), 7);
    assert_eq!(c.null_space_gain, NULL_SPACE_GAIN);
    for name in ["puma560", "scara", "ur3e", "ur5e", "ur10e", "ur16e"] {
        let c = Robot::builtin(name).unwrap().validate().unwrap();
        assert_eq!(c.null_space_gain, 0.0, "{name} keeps the paper's plain iteration");
    }
}

#[test]
fn joint_paths_are_smooth_on_a_dense_path_and_keep_the_tolerance() {
    let c = panda();
    // 1.5 m of path: 200 samples per 0.5 m leg (2.5 mm apart), then twice as dense.
    let (coarse, fine) = (solve_path(&c, &pick_path(200)), solve_path(&c, &pick_path(400)));
    let (dc, df) = (max_step(&coarse), max_step(&fine));
    eprintln!("max |Δq| between neighbours: {dc:e} at 2.5 mm, {df:e} at 1.25 mm");
    // No jump: neighbouring samples 2.5 mm apart differ by a few mrad in every joint (a branch change
    // would be tenths of a radian) …
    assert!(dc < 0.02, "max |Δq| between neighbours {dc}");
    // … and the steps scale with the spacing, as samples of a continuous joint path do: halving the
    // spacing halves the largest step (a jump would stay as large).
    assert!(df < 0.6 * dc, "max |Δq|: {dc} at 2.5 mm, {df} at 1.25 mm");
}

#[test]
fn the_null_space_term_makes_a_repeated_closed_path_repeat_in_joint_space() {
    // The pick path is a closed loop, driven twice. The plain minimum-norm iteration lets the arm's
    // self-motion drift by about the same amount on every lap; with the term toward home the joint path
    // settles onto a cycle, so the second lap ends where the first did.
    let with = panda();
    let mut without = with.clone();
    without.null_space_gain = 0.0;
    let lap = pick_path(100);
    let path: Vec<Vector3<f64>> = lap.iter().chain(&lap[1..]).copied().collect();
    let drift = |c: &Chain| {
        let qs = solve_path(c, &path);
        let (a, b) = (&qs[lap.len() - 1], qs.last().unwrap());
        a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
    };
    let (d_with, d_without) = (drift(&with), drift(&without));
    eprintln!("second lap's drift: {d_with:e} with, {d_without:e} without");
    assert!(d_without > 0.01, "the plain iteration drifts {d_without} rad per lap");
    assert!(
        d_with < 1e-3 * d_without,
        "second lap's drift: {d_with} with, {d_without} without"
    );
}
