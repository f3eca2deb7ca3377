//! Property tests of the core against independent oracles.

mod common;

use std::collections::BTreeSet;

use hestia_core::action::{
    action_to_position, lookat_to_point, point_to_lookat, position_to_action,
};
use hestia_core::camera::{PITCH_MAX, PITCH_MIN, yaw_pitch_towards};
use hestia_core::dda::traverse;
use hestia_core::fusion::DepthImage;
use hestia_core::grid::{LOGODDS_FREE, LOGODDS_HIT};
use hestia_core::limits::FlightLimits;
use hestia_core::scene::voxels;
use hestia_core::snap::{nearest_collision_free, point_flyable};
use hestia_core::{CameraPose, Face, Intrinsics, SceneBox, Vec3, VoxelGrid, VoxelState};
use proptest::prelude::*;

/// Length of the part of segment `a -> b` inside voxel `v` (grid coordinates), or a
/// negative number when it misses.
fn length_inside(a: &Vec3, b: &Vec3, v: [usize; 3]) -> f32 {
    let d = b - a;
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    for ax in 0..3 {
        let (lo, hi) = (v[ax] as f32, v[ax] as f32 + 1.0);
        if d[ax] == 0.0 {
            if a[ax] < lo || a[ax] >= hi {
                return -1.0;
            }
        } else {
            let (mut e, mut x) = ((lo - a[ax]) / d[ax], (hi - a[ax]) / d[ax]);
            if e > x {
                std::mem::swap(&mut e, &mut x);
            }
            t0 = t0.max(e);
            t1 = t1.min(x);
        }
    }
    (t1 - t0) * d.norm()
}

fn coord() -> impl Strategy<Value = f32> {
    -14.0f32..14.0
}

fn zcoord() -> impl Strategy<Value = f32> {
    -4.0f32..24.0
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// The DDA visits every voxel a segment clearly passes through, only voxels it
    /// touches, each once, and agrees with dense sampling.
    #[test]
    fn dda_matches_exact_and_sampled_oracles(
        ax in coord(), ay in coord(), az in zcoord(),
        bx in coord(), by in coord(), bz in zcoord(),
    ) {
        let s = SceneBox::default();
        let (a, b) = (Vec3::new(ax, ay, az), Vec3::new(bx, by, bz));
        let visited: Vec<[usize; 3]> = traverse::<20>(&s, &a, &b).collect();
        let set: BTreeSet<[usize; 3]> = visited.iter().copied().collect();
        prop_assert_eq!(set.len(), visited.len(), "a voxel was visited twice");
        let (ga, gb) = (s.to_grid::<20>(&a), s.to_grid::<20>(&b));
        for v in voxels::<20>() {
            let len = length_inside(&ga, &gb, v);
            if len > 1e-3 {
                prop_assert!(set.contains(&v), "missed {:?} (inside for {})", v, len);
            }
            if set.contains(&v) {
                prop_assert!(len > -1e-3, "visited {:?} the segment misses", v);
            }
        }
        for i in 0..=4000 {
            let p = a + (b - a) * (i as f32 / 4000.0);
            if let Some(v) = s.voxel_of::<20>(&p) {
                // Skip samples within rounding of a voxel boundary.
                let g = s.to_grid::<20>(&p);
                if (0..3).all(|k| (g[k] - g[k].round()).abs() > 1e-3) {
                    prop_assert!(set.contains(&v), "sample at {:?} in {:?} not visited", p, v);
                }
            }
        }
    }

    /// Look-at poses point at their target (when the pitch is not clamped), and the
    /// action maps invert each other.
    #[test]
    fn look_at_and_actions_round_trip(
        px in -9.0f32..9.0, py in -9.0f32..9.0, pz in 0.5f32..19.0,
        tx in -9.0f32..9.0, ty in -9.0f32..9.0, tz in 0.0f32..19.0,
        a in prop::array::uniform3(-1.0f32..1.0),
        l in prop::array::uniform3(0.0f32..1.0),
    ) {
        let (p, t) = (Vec3::new(px, py, pz), Vec3::new(tx, ty, tz));
        prop_assume!((t - p).norm() > 0.5);
        let (_, pitch) = yaw_pitch_towards(&p, &t);
        let pose = CameraPose::look_at(p, t).unwrap();
        let dir = (t - p).normalize();
        if pitch > PITCH_MIN + 1e-3 && pitch < PITCH_MAX - 1e-3 {
            prop_assert!((pose.forward() - dir).norm() < 1e-3, "{:?} vs {:?}", pose.forward(), dir);
        } else {
            prop_assert!(pose.forward().dot(&dir) > 0.0);
        }
        let s = SceneBox::default();
        let back = position_to_action(&s, &action_to_position(&s, &a).unwrap());
        let lb = point_to_lookat(&s, &lookat_to_point(&s, &l).unwrap());
        for i in 0..3 {
            prop_assert!((back[i] - a[i]).abs() < 1e-4);
            prop_assert!((lb[i] - l[i]).abs() < 1e-4);
        }
    }

    /// Adversarial depth never panics, never marks anything from a rejected pixel and
    /// accounts for every pixel.
    #[test]
    fn adversarial_depth_is_harmless(
        values in prop::collection::vec(prop_oneof![
            Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY), Just(0.0f32),
            Just(-1.0f32), Just(1e-9f32), Just(1e30f32), Just(f32::MAX), Just(f32::MIN_POSITIVE),
            0.0f32..80.0,
        ], 64),
        px in -30.0f32..30.0, py in -30.0f32..30.0, pz in -10.0f32..40.0,
        yaw in -10.0f32..10.0, pitch in -3.0f32..3.0, stride in 1u32..4,
    ) {
        let k = Intrinsics { width: 8, height: 8, fx: 6.0, fy: 6.0, cx: 4.0, cy: 4.0, ..Intrinsics::default() };
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        let pose = CameraPose::new(Vec3::new(px, py, pz), yaw, pitch).unwrap();
        let stats = g.fuse_depth(&k, &pose, &DepthImage { width: 8, height: 8, data: &values }, stride).unwrap();
        prop_assert_eq!(stats.pixels_visited, stats.hits + stats.beyond_range + stats.rejected());
        prop_assert!(stats.hits_outside_grid <= stats.hits);
        let occupied = g.count(|s| s == VoxelState::Occupied) as u32;
        prop_assert_eq!(occupied, stats.voxels_newly_occupied);
        prop_assert!(occupied <= stats.hits - stats.hits_outside_grid);
        if stats.hits + stats.beyond_range == 0 {
            prop_assert_eq!(g.count(|s| s != VoxelState::Unknown), 0);
        }
    }

    /// The snapped point is flyable and no flyable point of a fine lattice is nearer.
    #[test]
    fn snapped_point_is_free_and_nearest(
        seed in any::<u64>(),
        tx in -1.0f32..9.0, ty in -1.0f32..9.0, tz in -1.0f32..9.0,
        h in 2.0f32..8.0,
    ) {
        // An 8^3 grid of 1 m voxels with a random mix of free, occupied and unknown.
        let scene = SceneBox::new(Vec3::zeros(), Vec3::new(8.0, 8.0, 8.0)).unwrap();
        let mut g = VoxelGrid::<8>::new(scene);
        let mut r = hestia_core::rng::SplitMix64::new(seed);
        for v in voxels::<8>() {
            match r.below(10) {
                0 => g.set(v, LOGODDS_HIT, 0),
                1 | 2 => {}
                _ => g.set(v, LOGODDS_FREE, 0),
            }
        }
        let limits = FlightLimits::new(scene, h, 0.5).unwrap();
        let target = Vec3::new(tx, ty, tz);
        let snapped = nearest_collision_free(&g, &limits, &target);
        let step = 0.25f32;
        let mut lattice_best = f32::INFINITY;
        for i in 0..32 {
            for j in 0..32 {
                for k in 0..32 {
                    let p = Vec3::new((i as f32 + 0.5) * step, (j as f32 + 0.5) * step, (k as f32 + 0.5) * step);
                    if point_flyable(&g, &limits, &p) {
                        lattice_best = lattice_best.min((p - target).norm());
                    }
                }
            }
        }
        match snapped {
            None => prop_assert!(lattice_best.is_infinite(), "missed a flyable point at {}", lattice_best),
            Some(p) => {
                prop_assert!(point_flyable(&g, &limits, &p), "snapped {:?} is not flyable", p);
                let d = (p - target).norm();
                prop_assert!(d <= lattice_best + 2e-3, "snapped at {} but a lattice point is at {}", d, lattice_best);
            }
        }
    }
}

/// Fusing an analytic depth image of a box marks exactly the voxels and faces the
/// camera can see, carves only in front of it and leaves the rest unknown.
#[test]
fn fusing_a_box_marks_exactly_the_visible_voxels_and_faces() {
    let k = Intrinsics::default();
    let cam = Vec3::new(-6.0, 0.3, 3.2);
    let pose = CameraPose::new(cam, 0.0, 0.0).unwrap();
    let target = SceneBox::new(Vec3::new(1.3, -0.7, 2.2), Vec3::new(3.3, 1.2, 3.6)).unwrap();
    let depth = common::box_depth(&k, &pose, &[target]);
    let mut g = VoxelGrid::<20>::new(SceneBox::default());
    let stats = g
        .fuse_depth(&k, &pose, &DepthImage::new(&k, &depth), 1)
        .unwrap();
    let expected: BTreeSet<[usize; 3]> = [9, 10, 11]
        .iter()
        .flat_map(|&y| [2, 3].map(move |z| [11, y, z]))
        .collect();
    let occupied: BTreeSet<[usize; 3]> = voxels::<20>()
        .filter(|&v| g.state(v) == VoxelState::Occupied)
        .collect();
    assert_eq!(occupied, expected);
    assert_eq!(stats.voxels_newly_occupied as usize, expected.len());
    let s = SceneBox::default();
    for &v in &expected {
        let c = s.voxel_centre::<20>(v);
        let mut faces = 0u8;
        for f in Face::ALL {
            let toward = (cam[f.axis()] - c[f.axis()]) * f.sign() as f32;
            if toward > 0.0 {
                faces |= f.bit();
            }
        }
        assert_eq!(g.faces(v), faces, "faces of {v:?}");
    }
    // Free space only in front of the box, never behind it; nothing else occupied.
    for v in voxels::<20>() {
        match g.state(v) {
            VoxelState::Free => assert!(v[0] <= 11, "carved behind the box at {v:?}"),
            VoxelState::Unknown | VoxelState::Occupied => {}
            VoxelState::Uncertain => panic!("one frame cannot make {v:?} uncertain"),
        }
    }
    assert_eq!(g.state([5, 10, 3]), VoxelState::Free);
    assert_eq!(g.state([14, 10, 3]), VoxelState::Unknown);
    // Fusing the same frame again changes each voxel once more, and sees nothing new.
    let again = g
        .fuse_depth(&k, &pose, &DepthImage::new(&k, &depth), 1)
        .unwrap();
    assert_eq!(again.faces_newly_seen, 0);
    assert_eq!(again.voxels_newly_occupied, 0);
    assert!((g.logodds([11, 10, 2]) - 2.0 * LOGODDS_HIT).abs() < 1e-6);
    assert!((g.logodds([5, 10, 3]) - 2.0 * LOGODDS_FREE).abs() < 1e-6);
}

/// The planners know the camera's range: the candidate scoring (`frontier`'s, and the
/// policy's candidate rows, which call the same estimate) reaches no surface beyond
/// `max_range`.
#[test]
fn a_surface_beyond_the_cameras_range_is_not_reached() {
    use hestia_core::planner::frontier::{Frontier, FrontierConfig};
    let k = Intrinsics::default();
    let target = SceneBox::new(Vec3::new(1.3, -0.7, 2.2), Vec3::new(3.3, 1.2, 3.6)).unwrap();
    let seen_from = CameraPose::new(Vec3::new(-6.0, 0.3, 3.2), 0.0, 0.0).unwrap();
    let depth = common::box_depth(&k, &seen_from, &[target]);
    let mut g = VoxelGrid::<20>::new(SceneBox::default());
    g.fuse_depth(&k, &seen_from, &DepthImage::new(&k, &depth), 1)
        .unwrap();
    // Closer in, in the space the first view carved: the box is 2.3 m away and more.
    let pose = CameraPose::new(Vec3::new(-1.0, 0.3, 3.2), 0.0, 0.0).unwrap();
    let mut frontier = Frontier::<20>::new(FrontierConfig::default(), 1);
    let far = frontier.estimate_gain(&g, &k, &pose, None);
    assert!(far.occupied > 0 && far.range_sum > 0.0, "in range: {far:?}");
    let short = Intrinsics {
        max_range: 2.0,
        ..k
    };
    let near = frontier.estimate_gain(&g, &short, &pose, None);
    assert_eq!((near.occupied, near.faces), (0, 0), "beyond 2 m: {near:?}");
}
