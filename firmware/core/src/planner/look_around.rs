//! Looking around from where the vehicle is, when no planner can give a view.
//!
//! A vehicle whose surroundings are unseen cannot fly anywhere: passable space must be
//! observed empty with clearance, and a first view that looks past the vehicle (down at
//! the object, or up at a roof) leaves the voxels beside it unknown. Turning in place is
//! always safe (no translation), so before holding the vehicle captures from where it is,
//! looking where the most unknown space near it can be seen. Every platform (the
//! simulator's episode and the companion's view cycle) calls the same rule, at most
//! [`LOOK_AROUNDS_IN_ROW`] times before a view is flown.

use crate::camera::{CameraPose, Intrinsics};
use crate::dda::{index_of, traverse};
use crate::grid::{VoxelGrid, VoxelState};
use crate::planner::Viewpoint;
use crate::scene::Vec3;

/// Look-arounds in a row before the platform holds instead (each is a capture).
pub const LOOK_AROUNDS_IN_ROW: usize = 4;

/// Chebyshev radius, in voxels, of the neighbourhood whose unknown voxels a look-around
/// tries to see: the route search's escape reaches this far.
pub const RADIUS: usize = crate::route::ESCAPE_RADIUS;

/// Yaw steps (45 degrees) and pitches (degrees, positive down) tried.
const YAWS: usize = 8;
const PITCHES_DEG: [f32; 4] = [0.0, 30.0, 60.0, -30.0];

/// Metres from the camera to the look-at point of the answer (any positive distance
/// gives the same pose).
const LOOK_DISTANCE: f32 = 5.0;

/// The look direction from `position` (the vehicle's camera) that sees the most unknown
/// voxels within [`RADIUS`] of it, in the largest cone inside the camera's field of view,
/// each by a line of sight that crosses nothing occupied or uncertain. `None` when no
/// direction sees any (looking around would learn nothing), or `position` is outside
/// the grid. Deterministic: ties go to the first direction tried (level first).
pub fn look_around<const G: usize>(
    grid: &VoxelGrid<G>,
    position: &Vec3,
    camera: &Intrinsics,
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
        let vp = look_around(&g, &from, &camera()).unwrap();
        assert_eq!(vp.position, from);
        let dir = (vp.look_at - from).normalize();
        assert!(dir.x > 0.8, "{dir:?}");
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
        let dir = (look_around(&g, &from, &camera()).unwrap().look_at - from).normalize();
        assert!(dir.x > 0.5, "{dir:?}");
    }

    #[test]
    fn nothing_unknown_nearby_gives_nothing() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            g.set(v, LOGODDS_FREE, 0);
        }
        assert_eq!(look_around(&g, &Vec3::new(0.5, 0.5, 5.5), &camera()), None);
        assert_eq!(look_around(&g, &Vec3::new(50.0, 0.5, 5.5), &camera()), None);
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
            look_around(&g, &from, &camera()),
            look_around(&g, &from, &camera())
        );
    }
}
