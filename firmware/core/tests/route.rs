//! Property tests of the route planner against independent oracles: a naive passability
//! rule and a face-connected flood fill for existence, dense sampling of every leg for
//! clearance.

use std::collections::VecDeque;

use hestia_core::grid::{LOGODDS_FREE, LOGODDS_HIT};
use hestia_core::limits::FlightLimits;
use hestia_core::route::{Reach, RouteError, transit_box};
use hestia_core::scene::voxels;
use hestia_core::{SceneBox, Vec3, VoxelGrid, VoxelState};
use proptest::prelude::*;

const G: usize = 20;

/// A box of voxels: min corner and size per axis.
type Block = ([usize; 3], [usize; 3]);

fn block() -> impl Strategy<Value = Block> {
    (
        [0usize..G, 0usize..G, 0usize..G],
        [1usize..8, 1usize..8, 1usize..12],
    )
}

fn inside(b: &Block, v: [usize; 3]) -> bool {
    (0..3).all(|a| v[a] >= b.0[a] && v[a] < b.0[a] + b.1[a])
}

/// Observed free everywhere, but occupied `solid` blocks and never-observed `unseen` ones.
fn world(solid: &[Block], unseen: &[Block]) -> VoxelGrid<G> {
    let mut g = VoxelGrid::<G>::new(SceneBox::default());
    for v in voxels::<G>() {
        if unseen.iter().any(|b| inside(b, v)) {
            continue;
        }
        let occupied = solid.iter().any(|b| inside(b, v));
        g.set(v, if occupied { LOGODDS_HIT } else { LOGODDS_FREE }, 0);
    }
    g
}

fn limits(h: f32) -> FlightLimits {
    FlightLimits::new(SceneBox::default(), h, 1.0).unwrap()
}

/// The rule written out plainly: centre in the transit box, and every voxel within `k` (inside
/// the grid) seen clear.
fn naive_passable(g: &VoxelGrid<G>, lim: &FlightLimits, k: usize, v: [usize; 3]) -> bool {
    let band = transit_box(lim, g.scene());
    let centre = g.scene().voxel_centre::<G>(v);
    if !band.is_some_and(|b| b.contains(&centre)) {
        return false;
    }
    let r = |c: usize| c.saturating_sub(k)..=(c + k).min(G - 1);
    r(v[0]).all(|x| r(v[1]).all(|y| r(v[2]).all(|z| g.seen_clear([x, y, z]))))
}

/// Face-connected flood fill over naive-passable voxels from `from`.
fn flood(g: &VoxelGrid<G>, lim: &FlightLimits, k: usize, from: [usize; 3]) -> Vec<bool> {
    let idx = |v: [usize; 3]| (v[0] * G + v[1]) * G + v[2];
    let mut seen = vec![false; G * G * G];
    if !naive_passable(g, lim, k, from) {
        return seen;
    }
    let mut q = VecDeque::from([from]);
    seen[idx(from)] = true;
    while let Some(v) = q.pop_front() {
        for ax in 0..3 {
            for d in [-1isize, 1] {
                let c = v[ax] as isize + d;
                if c < 0 || c >= G as isize {
                    continue;
                }
                let mut w = v;
                w[ax] = c as usize;
                if !seen[idx(w)] && naive_passable(g, lim, k, w) {
                    seen[idx(w)] = true;
                    q.push_back(w);
                }
            }
        }
    }
    seen
}

/// Distance from `p` to the nearest voxel (as a closed box) that is not observed free.
fn clearance(g: &VoxelGrid<G>, p: &Vec3) -> f32 {
    let mut best = f32::INFINITY;
    for v in voxels::<G>() {
        if g.state(v) != VoxelState::Free {
            let b = g.scene().voxel_bounds::<G>(v);
            best = best.min((b.clamp(p) - p).norm());
        }
    }
    best
}

fn point() -> impl Strategy<Value = Vec3> {
    (-9.9f32..9.9, -9.9f32..9.9, 1.0f32..11.0).prop_map(|(x, y, z)| Vec3::new(x, y, z))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(120))]

    /// A route exists exactly when the goal's voxel is face-connected to the vehicle's
    /// through passable voxels; every leg keeps the clearance (sampled every 5 cm); the
    /// same inputs give the same route.
    #[test]
    fn routes_exist_exactly_when_a_corridor_does_and_keep_clear(
        solid in proptest::collection::vec(block(), 0..5),
        unseen in proptest::collection::vec(block(), 0..3),
        from in point(),
        goal in point(),
        k in 1usize..3,
        h in 3.0f32..12.0,
    ) {
        let g = world(&solid, &unseen);
        let lim = limits(h);
        let reach = Reach::<G>::from_grid(&g, &lim, k, &from);
        let route = reach.route(&goal);
        let s = g.scene();
        let start = s.voxel_of::<G>(&from).unwrap();
        let end = s.voxel_of::<G>(&goal).unwrap();
        let band = transit_box(&lim, s).unwrap();
        if naive_passable(&g, &lim, k, start) && band.contains(&from) {
            prop_assert!(!reach.escaped());
            let connected = flood(&g, &lim, k, start)[(end[0] * G + end[1]) * G + end[2]]
                && band.contains(&goal);
            prop_assert_eq!(route.is_ok(), connected, "{:?}", route);
        }
        let Ok(route) = route else {
            prop_assert_eq!(route, Err(RouteError::Unreachable));
            return Ok(());
        };
        prop_assert_eq!(route.points()[0], from);
        prop_assert_eq!(route.goal(), goal);
        prop_assert!(route.length() <= reach.distance(&goal).unwrap() + 1e-3);
        let need = k as f32 * s.voxel_size::<G>().min() - 2e-3;
        for (leg, w) in route.points().windows(2).enumerate() {
            let n = ((w[1] - w[0]).norm() / 0.05).ceil().max(1.0) as usize;
            for i in 0..=n {
                let p = w[0] + (w[1] - w[0]) * (i as f32 / n as f32);
                if leg == 0 && reach.escaped() {
                    // The way out: observed-free voxels, or the one the vehicle is in.
                    let v = s.voxel_of::<G>(&p).unwrap();
                    prop_assert!(v == start || g.state(v) == VoxelState::Free, "{p:?}");
                } else {
                    prop_assert!(clearance(&g, &p) >= need, "{p:?} on leg {leg}");
                    prop_assert!(band.contains(&p));
                }
            }
        }
        let again = Reach::<G>::from_grid(&g, &lim, k, &from).route(&goal);
        prop_assert_eq!(Ok(route), again);
    }
}
