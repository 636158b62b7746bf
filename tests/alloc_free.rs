//! The hot path allocates nothing once its workspace exists: counted with a global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use taskplace::domain::objective::Workspace;
use taskplace::domain::spec::JobSpec;
use taskplace::domain::task::Placement;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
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

#[test]
fn evaluating_a_placement_allocates_nothing() {
    for text in [
        include_str!("../examples/experiment1.json").to_string(),
        include_str!("../examples/experiment3.json").to_string(),
        experiment3_urdf(),
    ] {
        let problem = JobSpec::from_json(&text).unwrap().problem().unwrap();
        let mut ws = Workspace::new(&problem);
        // Feasible and infeasible placements both.
        let xs = [
            Placement::from([0.2, 0.05, -0.1, 0.1]),
            Placement::from([0.0, 0.5, 0.5, 0.5]),
        ];
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let mut sum = 0.0;
        for x in &xs {
            sum += problem.evaluate(x, &mut ws).f2;
            // The optimiser's form, stopped at the first miss.
            sum += problem.evaluate_until_miss(x, &mut ws).map_or(0.0, |e| e.f2);
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert!(sum.is_finite());
        assert_eq!(after - before, 0, "evaluate allocated {} times", after - before);
    }
}
