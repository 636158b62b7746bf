//! The hot path allocates nothing once its workspace exists: counted with a global allocator, per
//! thread (an evaluation runs on its caller's thread; the test harness's own threads allocate at times
//! of their own, which a process-wide count picked up now and then).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use taskplace::domain::objective::Workspace;
use taskplace::domain::spec::JobSpec;
use taskplace::domain::task::Placement;

struct Counting;

thread_local! {
    // Const-initialised and without a destructor: touching it from the allocator allocates nothing.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Experiment 3 with its Puma written as URDF joints.
fn experiment3_urdf() -> String {
    let mut v: serde_json::Value = serde_json::from_str(include_str!("../examples/experiment3.json")).unwrap();
    let puma = taskplace::domain::robot::Robot::builtin("puma560").unwrap();
    v["robot"] = serde_json::to_value(puma.to_urdf_form().unwrap()).unwrap();
    v.to_string()
}

/// The glue bead with a full tool-frame rotation per reference point, turning about the vertical.
fn ur5e_glue_bead_with_rotations() -> String {
    let mut v: serde_json::Value = serde_json::from_str(include_str!("../examples/ur5e-glue-bead.json")).unwrap();
    let c = std::f64::consts::FRAC_1_SQRT_2;
    v["task"]["orientation"] = serde_json::json!({
        "rotations": [[0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, c, c, 0.0], [0.0, c, c, 0.0]],
        "tolerance_deg": 1.0
    });
    v.to_string()
}

/// Experiment 3 in a cell: the Puma's upper arm and forearm as capsules on a column, the floor, a
/// clearance and a base region, and `obstacle`.
fn experiment3_in_a_cell(obstacle: serde_json::Value) -> String {
    let mut v: serde_json::Value = serde_json::from_str(include_str!("../examples/experiment3.json")).unwrap();
    let mut puma = serde_json::to_value(taskplace::domain::robot::Robot::builtin("puma560").unwrap()).unwrap();
    puma["joints"][1]["collision"] =
        serde_json::json!([{"capsule": {"from": [-0.4318, 0, 0], "to": [0, 0, 0], "radius": 0.06}}]);
    puma["joints"][3]["collision"] =
        serde_json::json!([{"capsule": {"from": [0, -0.4318, 0], "to": [0, 0, 0], "radius": 0.05}}]);
    puma["joints"][5]["collision"] = serde_json::json!([{"sphere": {"center": [0, 0, 0], "radius": 0.04}}]);
    puma["base_collision"] = serde_json::json!([{"cylinder": {"radius": 0.12, "length": 0.6, "center": [0, 0, -0.4]}}]);
    v["robot"] = puma;
    v["cell"] = serde_json::json!({
        "obstacles": [obstacle, {"name": "floor", "halfspace": {"normal": [0, 0, 1], "offset": -0.9}}],
        "clearance": 0.01,
        "base_region": {"polygon": [[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]]}
    });
    v.to_string()
}

#[test]
fn evaluating_a_placement_in_a_cell_allocates_nothing() {
    let problem = |obstacle| {
        JobSpec::from_json(&experiment3_in_a_cell(obstacle))
            .unwrap()
            .problem()
            .unwrap()
    };
    // A post away from the arm, and a box enclosing the whole task, which the tool is always inside.
    let post =
        problem(serde_json::json!({"name": "post", "box": {"size": [0.1, 0.1, 0.6], "center": [0.6, 0.3, -0.2]}}));
    let enclosed = problem(
        serde_json::json!({"name": "enclosure", "box": {"size": [2.0, 2.0, 2.0], "center": [0.4, -0.2, -0.2]}}),
    );
    let (mut ws, mut ws_enclosed) = (Workspace::new(&post), Workspace::new(&enclosed));
    let clear = Placement::from([0.2, 0.05, -0.1, 0.1]);
    let outside = Placement::from([0.0, 0.45, 0.0, 0.0]);
    assert!(post.evaluate(&clear, &mut ws).feasible);
    assert!(post.evaluate(&outside, &mut ws).s_b > 0.0);
    let miss = enclosed.evaluate_until_miss(&clear, &mut ws_enclosed).unwrap_err();
    assert!(miss.collision > 0.0 && miss.sample == 0, "{miss:?}");
    let before = allocations();
    let mut sum = post.evaluate(&clear, &mut ws).f2;
    // The search's form, stopped at the first miss: none, at the base before any IK, at a collision.
    for x in [&clear, &outside] {
        sum += post.evaluate_until_miss(x, &mut ws).map_or(0.0, |e| e.f2);
    }
    sum += enclosed
        .evaluate_until_miss(&clear, &mut ws_enclosed)
        .map_or(0.0, |e| e.f2);
    let after = allocations();
    assert!(sum.is_finite());
    assert_eq!(after - before, 0, "evaluate allocated {} times", after - before);
    // A full evaluation measures how deep penetrating shapes overlap, which allocates (parry's EPA); a
    // search with the default infinite penalty never asks for it.
}

#[test]
fn evaluating_a_placement_allocates_nothing() {
    // The counter sees this thread's allocations.
    let b = allocations();
    let v = std::hint::black_box(vec![1u8; 16]);
    assert_eq!(allocations() - b, 1);
    drop(v);
    for text in [
        include_str!("../examples/experiment1.json").to_string(),
        include_str!("../examples/experiment3.json").to_string(),
        experiment3_urdf(),
        // A 7-joint arm: the IK's null-space term toward home.
        include_str!("../examples/panda-pick-line.json").to_string(),
        // Tool orientation: the pose IK with a tool axis (5 rows) and with full rotations (6 rows).
        include_str!("../examples/ur5e-glue-bead.json").to_string(),
        ur5e_glue_bead_with_rotations(),
    ] {
        let problem = JobSpec::from_json(&text).unwrap().problem().unwrap();
        let mut ws = Workspace::new(&problem);
        // Feasible and infeasible placements both.
        let xs = [
            Placement::from([0.2, 0.05, -0.1, 0.1]),
            Placement::from([0.0, 0.5, 0.5, 0.5]),
        ];
        let before = allocations();
        let mut sum = 0.0;
        for x in &xs {
            sum += problem.evaluate(x, &mut ws).f2;
            // The optimiser's form, stopped at the first miss.
            sum += problem.evaluate_until_miss(x, &mut ws).map_or(0.0, |e| e.f2);
        }
        let after = allocations();
        assert!(sum.is_finite());
        assert_eq!(after - before, 0, "evaluate allocated {} times", after - before);
    }
}
