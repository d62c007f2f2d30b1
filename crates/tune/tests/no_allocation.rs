//! The hot path allocates nothing per step: a rollout scored by the metric
//! observer makes no heap allocation at all, whatever its length.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use quadtune_sim::{Draw, RolloutSpec, paper_scenario, run};
use quadtune_tune::evaluate::CaseObserver;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_scored_rollout_allocates_nothing() {
    let mut scenario = paper_scenario();
    // Noise and a gust exercise every branch of the step loop.
    scenario.cases[0].noise.roll_rad = 0.001;
    scenario.cases[0]
        .disturbances
        .push(quadtune_sim::Disturbance {
            kind: quadtune_sim::DisturbanceKind::Torque,
            axis: quadtune_sim::DisturbanceAxis::Roll,
            start_s: 5.0,
            duration_s: Some(0.5),
            magnitude: 0.1,
        });
    // The first rollout of a process asks the CPU once which vector
    // instructions it has (std's feature detection may allocate for that).
    let warm_up = RolloutSpec::new(&scenario, 0, scenario.gains, Draw::Nominal, 0);
    run(&warm_up, &mut ());
    for case in 0..scenario.cases.len() {
        let spec = RolloutSpec::new(&scenario, case, scenario.gains, Draw::Nominal, 0);
        let mut observer = CaseObserver::new(spec.case, &spec.sim);
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let report = run(&spec, &mut observer);
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(report.samples, 10_001);
        assert_eq!(
            after - before,
            0,
            "case {case}: {} allocations",
            after - before
        );
    }
}
