//! A voxel an object fills in part, carved free by the rays that pass beside the object,
//! is not flown through: the wingnut's wing, reduced to a plate seen end-on.

mod common;

use hestia_core::fusion::DepthImage;
use hestia_core::limits::FlightLimits;
use hestia_core::route::Reach;
use hestia_core::{CameraPose, Grid20, Intrinsics, SceneBox, Vec3, VoxelState};

#[test]
fn a_voxel_a_plate_half_fills_is_carved_free_but_not_seen_clear_nor_passable() {
    let k = Intrinsics::default();
    // The camera looks along +x from inside the plate's y-range, so neither of the
    // plate's long faces is visible: only its end at x = 2 is hit.
    let pose = CameraPose::new(Vec3::new(-9.0, 0.25, 5.5), 0.0, 0.0).unwrap();
    let plate = SceneBox::new(Vec3::new(2.0, 0.0, 0.0), Vec3::new(6.0, 0.5, 8.0)).unwrap();
    let ground = SceneBox::new(Vec3::new(-10.0, -10.0, -1.0), Vec3::new(10.0, 10.0, 0.0)).unwrap();
    let depth: Vec<f32> = common::box_depth(&k, &pose, &[plate, ground])
        .into_iter()
        .map(|d| if d.is_finite() { d } else { f32::MAX })
        .collect();
    let mut grid = Box::new(Grid20::new(SceneBox::default()));
    let stats = grid
        .fuse_depth(&k, &pose, &DepthImage::new(&k, &depth), 1)
        .unwrap();
    assert!(stats.voxels_newly_clear > 0);

    // Voxel [14, 10, 5] is x 4..5, y 0..1, z 5..6: the plate fills its y < 0.5 half.
    let half_full = [14, 10, 5];
    assert_eq!(
        grid.state(half_full),
        VoxelState::Free,
        "the rays beside the plate carve it (the rule that flew into the wing)"
    );
    assert!(!grid.seen_clear(half_full));

    // Beside it, every voxel of [14, 11, 5]'s block is carved free: without the
    // footprint test it would be passable, a centre 0.5 m from the plate's face.
    let beside = [14, 11, 5];
    let block = |v: [usize; 3]| {
        (0..27).map(move |i| [v[0] + i % 3 - 1, v[1] + (i / 3) % 3 - 1, v[2] + i / 9 - 1])
    };
    assert!(block(beside).all(|w| grid.state(w) == VoxelState::Free));
    let limits = FlightLimits::new(SceneBox::default(), 10.0, 1.0).unwrap();
    let reach = Box::new(Reach::<20>::from_grid(&grid, &limits, 1, &pose.position));
    assert!(!reach.passable(beside));

    // In front of the plate, seen whole, the space stays open: [8, 10, 5] (x -2..-1)
    // and its block are seen clear, passable and reached.
    let ahead = [8, 10, 5];
    assert!(block(ahead).all(|w| grid.seen_clear(w)));
    assert!(reach.passable(ahead));
    assert!(reach.reaches_voxel(ahead));
}
