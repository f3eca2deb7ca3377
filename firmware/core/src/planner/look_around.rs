//! Looking around from where the vehicle is, when no planner can give a view.
//!
//! A vehicle whose surroundings are unseen cannot fly anywhere: passable space must be
//! observed empty with clearance, and a first view that looks past the vehicle (down at
//! the object, or up at a roof) leaves the voxels beside it unknown. Turning in place is
//! always safe (no translation), so before holding the vehicle captures from where it is,
//! looking where the most unknown space near it can be seen. It does so too when it is
//! *boxed in* ([`boxed_in`]): planners would give views, but only from about where it is.
//! Every platform (the simulator's episode and the companion's view cycle) calls the same
//! rules, at most [`LOOK_AROUNDS_IN_ROW`] times before a view is flown.

use crate::camera::{CameraPose, Intrinsics};
use crate::dda::{index_of, traverse};
use crate::grid::{VoxelGrid, VoxelState};
use crate::planner::{Viewpoint, repeats};
use crate::route::Reach;
use crate::scene::{Vec3, voxels};

/// Look-arounds in a row before the platform holds instead (each is a capture).
pub const LOOK_AROUNDS_IN_ROW: usize = 4;

/// Chebyshev radius, in voxels, of the neighbourhood whose unknown voxels a look-around
/// tries to see: the route search's escape reaches this far.
pub const RADIUS: usize = crate::route::ESCAPE_RADIUS;

/// Fewest voxels the vehicle must be able to reach for a planner to be asked: with fewer
/// (a 4 x 4 x 4 block), every view a planner can give is taken from about where the
/// vehicle already is. Seen on PX4 missions round the default house: views near the edge
/// of the carved space left 4 (or 24) voxels reachable, and the policy, then `frontier`,
/// took every later view from them (28 to 35 % face coverage against 98 % and more).
pub const MIN_ROOM_VOXELS: usize = 64;

/// Yaw steps (45 degrees) and pitches (degrees, positive down) tried.
const YAWS: usize = 8;
const PITCHES_DEG: [f32; 4] = [0.0, 30.0, 60.0, -30.0];

/// Metres from the camera to the look-at point of the answer (any positive distance
/// gives the same pose).
const LOOK_DISTANCE: f32 = 5.0;

/// The look direction from `position` (the vehicle's camera) that sees the most unknown
/// voxels within [`RADIUS`] of it, in the largest cone inside the camera's field of view,
/// each by a line of sight that crosses nothing occupied or uncertain, and that is none of
/// the views `taken` already ([`repeats`]: a real camera's view of the sky returns
/// nothing, so looking there again would learn nothing again). `None` when no direction
/// sees any (looking around would learn nothing), or `position` is outside the grid.
/// Deterministic: ties go to the first direction tried (level first).
pub fn look_around<const G: usize>(
    grid: &VoxelGrid<G>,
    position: &Vec3,
    camera: &Intrinsics,
    taken: &[CameraPose],
) -> Option<Viewpoint> {
    let scene = grid.scene();
    let home = scene.voxel_of::<G>(position)?;
    let half = 0.5 * camera.hfov().min(vfov(camera));
    let cos_half = libm::cosf(half);
    let mut best: Option<(usize, Vec3)> = None;
    for pitch in PITCHES_DEG {
        for y in 0..YAWS {
            let yaw = y as f32 * core::f32::consts::TAU / YAWS as f32;
            let Ok(pose) = CameraPose::new(*position, yaw, pitch.to_radians()) else {
                continue;
            };
            let dir = pose.forward();
            if repeats(taken, position, &dir) {
                continue;
            }
            let seen = visible_unknown(grid, position, home, |to| {
                let d = to - position;
                let n = d.norm();
                n > 1e-6 && dir.dot(&d) >= cos_half * n
            });
            // Among equals, the first tried (level first).
            if seen > best.map_or(0, |b| b.0) {
                best = Some((seen, dir));
            }
        }
    }
    best.map(|(_, dir)| Viewpoint {
        position: *position,
        look_at: position + dir * LOOK_DISTANCE,
    })
}

/// The look-around to take instead of asking a planner, when the vehicle is boxed in: in
/// passable space, but with fewer than [`MIN_ROOM_VOXELS`] voxels reachable from
/// `position` (the vehicle, where `reach` was searched from), and a look-around from there
/// would see something. `None`: ask the planner. A vehicle outside passable space (over
/// the takeoff point, before much is seen) is not boxed in: its routes leave by an escape
/// leg, and the first planned view is what takes it out.
pub fn boxed_in<const G: usize>(
    grid: &VoxelGrid<G>,
    reach: &Reach<G>,
    position: &Vec3,
    camera: &Intrinsics,
    taken: &[CameraPose],
) -> Option<Viewpoint> {
    let room = voxels::<G>()
        .filter(|v| reach.reaches_voxel(*v))
        .take(MIN_ROOM_VOXELS)
        .count();
    (!reach.escaped() && room < MIN_ROOM_VOXELS)
        .then(|| look_around(grid, position, camera, taken))
        .flatten()
}

/// Vertical field of view, radians.
fn vfov(k: &Intrinsics) -> f32 {
    2.0 * libm::atanf(k.height as f32 * 0.5 / k.fy)
}

/// Unknown voxels within [`RADIUS`] of `home` whose centre `in_view` accepts and that a
/// straight line from `from` reaches without crossing an occupied or uncertain voxel.
fn visible_unknown<const G: usize>(
    grid: &VoxelGrid<G>,
    from: &Vec3,
    home: [usize; 3],
    in_view: impl Fn(&Vec3) -> bool,
) -> usize {
    let scene = grid.scene();
    let lo = |c: usize| c.saturating_sub(RADIUS);
    let hi = |c: usize| (c + RADIUS).min(G - 1);
    let mut n = 0;
    for x in lo(home[0])..=hi(home[0]) {
        for y in lo(home[1])..=hi(home[1]) {
            for z in lo(home[2])..=hi(home[2]) {
                let v = [x, y, z];
                if grid.state(v) != VoxelState::Unknown {
                    continue;
                }
                let c = scene.voxel_centre::<G>(v);
                if !in_view(&c) {
                    continue;
                }
                let target = index_of::<G>(v);
                let blocked = traverse::<G>(scene, from, &c).find_index(|i| {
                    i != target
                        && matches!(
                            grid.state_at(i),
                            VoxelState::Occupied | VoxelState::Uncertain
                        )
                });
                if blocked.is_none() {
                    n += 1;
                }
            }
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{LOGODDS_FREE, LOGODDS_HIT};
    use crate::scene::{SceneBox, voxels};

    fn camera() -> Intrinsics {
        Intrinsics::default()
    }

    /// A vehicle in a free box of 3 x 3 x 3 voxels: one passable voxel (its own) with
    /// an inflation of one, unknown all round.
    #[test]
    fn a_vehicle_with_room_is_not_boxed_in_and_one_without_is() {
        let limits = crate::limits::FlightLimits::new(SceneBox::default(), 20.0, 0.0).unwrap();
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        let home = [10usize, 10, 5];
        let within = |v: [usize; 3], r: usize| (0..3).all(|i| v[i].abs_diff(home[i]) <= r);
        for v in voxels::<20>() {
            if within(v, 1) {
                g.set(v, LOGODDS_FREE, 0);
            }
        }
        let at = g.scene().voxel_centre::<20>(home);
        let reach = Reach::from_grid(&g, &limits, 1, &at);
        let vp = boxed_in(&g, &reach, &at, &camera(), &[]).expect("boxed in");
        assert_eq!(vp.position, at, "a turn in place");
        // A free box of 9 x 9 x 9: 343 passable voxels, room to plan in.
        for v in voxels::<20>() {
            if within(v, 4) {
                g.set(v, LOGODDS_FREE, 0);
            }
        }
        let reach = Reach::from_grid(&g, &limits, 1, &at);
        assert_eq!(boxed_in(&g, &reach, &at, &camera(), &[]), None);
        // Boxed in, but nothing unknown near to look at: planning goes on as usual.
        let mut seen = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            let l = if within(v, 1) {
                LOGODDS_FREE
            } else {
                LOGODDS_HIT
            };
            seen.set(v, l, 0);
        }
        let reach = Reach::from_grid(&seen, &limits, 1, &at);
        assert_eq!(boxed_in(&seen, &reach, &at, &camera(), &[]), None);
    }

    #[test]
    fn it_looks_toward_the_unknown_side() {
        // Everything seen free but the half-space x > 2 (voxels 12..).
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            if v[0] < 12 {
                g.set(v, LOGODDS_FREE, 0);
            }
        }
        let from = Vec3::new(0.5, 0.5, 5.5);
        let vp = look_around(&g, &from, &camera(), &[]).unwrap();
        assert_eq!(vp.position, from);
        let dir = (vp.look_at - from).normalize();
        assert!(dir.x > 0.8, "{dir:?}");
    }

    /// A direction already looked in from here is not chosen again: the next best is.
    #[test]
    fn a_view_taken_is_not_taken_again() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            if v[0] < 12 {
                g.set(v, LOGODDS_FREE, 0);
            }
        }
        let from = Vec3::new(0.5, 0.5, 5.5);
        let first = look_around(&g, &from, &camera(), &[]).unwrap();
        let taken = CameraPose::look_at(from, first.look_at).unwrap();
        let second = look_around(&g, &from, &camera(), &[taken]).unwrap();
        let (a, b) = (first.look_at - from, second.look_at - from);
        assert!(a.normalize().dot(&b.normalize()) < 0.98, "{a:?} again");
        assert!(
            b.normalize().x > 0.3,
            "still toward the unknown side: {b:?}"
        );
    }

    #[test]
    fn a_wall_hides_what_is_behind_it() {
        // Unknown on both sides along x; a wall of occupied voxels just past the vehicle
        // on the -x side: the +x side is what can be seen.
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            if v[0] == 9 {
                g.set(v, LOGODDS_HIT, 0);
            } else if (10..=10).contains(&v[0]) {
                g.set(v, LOGODDS_FREE, 0);
            }
        }
        let from = Vec3::new(0.5, 0.5, 5.5);
        let dir = (look_around(&g, &from, &camera(), &[]).unwrap().look_at - from).normalize();
        assert!(dir.x > 0.5, "{dir:?}");
    }

    #[test]
    fn nothing_unknown_nearby_gives_nothing() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            g.set(v, LOGODDS_FREE, 0);
        }
        assert_eq!(
            look_around(&g, &Vec3::new(0.5, 0.5, 5.5), &camera(), &[]),
            None
        );
        assert_eq!(
            look_around(&g, &Vec3::new(50.0, 0.5, 5.5), &camera(), &[]),
            None
        );
    }

    #[test]
    fn the_same_grid_gives_the_same_answer() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            if (v[0] + v[1] + v[2]) % 3 == 0 {
                g.set(v, LOGODDS_FREE, 0);
            }
        }
        let from = Vec3::new(-3.2, 1.7, 4.1);
        assert_eq!(
            look_around(&g, &from, &camera(), &[]),
            look_around(&g, &from, &camera(), &[])
        );
    }
}
