//! Fusion, snapping, planning and observation packing never touch the heap.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use hestia_core::fusion::DepthImage;
use hestia_core::limits::FlightLimits;
use hestia_core::planner::{Frontier, FrontierConfig, Orbit, Planner, RandomViews};
use hestia_core::route::Reach;
use hestia_core::snap::nearest_collision_free;
use hestia_core::{CameraPose, Grid20, Intrinsics, SceneBox, Vec3};

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn allocations_in(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    COUNT.with(Cell::get)
}

#[test]
fn core_hot_paths_do_not_allocate() {
    // Inputs are prepared outside the counted regions.
    let k = Intrinsics::default();
    let pose = CameraPose::look_at(Vec3::new(0.0, -9.0, 6.0), Vec3::new(0.0, 0.0, 0.0)).unwrap();
    let boxes = [
        SceneBox::new(Vec3::new(-2.0, -2.0, 0.0), Vec3::new(2.0, 2.0, 4.0)).unwrap(),
        SceneBox::new(Vec3::new(-10.0, -10.0, -1.0), Vec3::new(10.0, 10.0, 0.0)).unwrap(),
    ];
    // No hit as the simulator renders it (beyond the range: carved to it), so that the
    // first frame leaves room to plan in.
    let depth: Vec<f32> = common::box_depth(&k, &pose, &boxes)
        .into_iter()
        .map(|d| if d.is_finite() { d } else { f32::MAX })
        .collect();
    let gray = vec![0.5f32; k.pixels()];
    let mut obs = common::Observation::new();
    let mut grid = Box::new(Grid20::new(SceneBox::default()));
    let limits = FlightLimits::new(SceneBox::default(), 10.0, 1.0).unwrap();
    let mut frontier = Box::new(Frontier::<20>::new(FrontierConfig::default(), 1));
    let mut orbit = Orbit::default();
    let mut random = RandomViews::new(1);

    let n = allocations_in(|| {
        grid.fuse_depth(&k, &pose, &DepthImage::new(&k, &depth), 1)
            .unwrap();
    });
    assert_eq!(n, 0, "fusion allocated");

    let n = allocations_in(|| {
        let p = nearest_collision_free(&grid, &limits, &Vec3::new(0.0, 0.0, 2.0));
        assert!(p.is_some());
    });
    assert_eq!(n, 0, "snapping allocated");

    let n = allocations_in(|| {
        obs.write(&grid, &pose, &gray);
    });
    assert_eq!(n, 0, "observation packing allocated");

    let mut reach = Box::new(Reach::<20>::new(SceneBox::default()));
    let n = allocations_in(|| {
        reach.compute(&grid, &limits, 1, &pose.position);
    });
    assert_eq!(n, 0, "the route search allocated");

    let ctx = common::first_view(&grid, pose, limits, k, &reach);
    let mut goal = None;
    let n = allocations_in(|| {
        frontier.plan(&ctx).unwrap();
        orbit.plan(&ctx).unwrap();
        goal = Some(random.plan(&ctx).unwrap().position);
    });
    assert_eq!(n, 0, "planning allocated");

    let goal = goal.unwrap();
    let n = allocations_in(|| {
        let route = reach.route(&goal).unwrap();
        assert!(route.length() >= (goal - pose.position).norm() - 1e-4);
    });
    assert_eq!(n, 0, "routing allocated");
}
