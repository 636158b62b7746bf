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
