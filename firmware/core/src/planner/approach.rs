//! Flying toward a goal no route reaches yet: an operator's configured view behind the
//! object, say.
//!
//! The planners choose views for coverage, not to open a way to one place, so a view that
//! waits for a route may wait the whole scan. The approach plans the way *optimistically*
//! (unknown space taken as free, occupied and uncertain still blocking, with the same
//! clearance), follows it as far as the real route search reaches, and looks on along it:
//! what that capture sees is the unseen part of the way, which is what a real route needs.
//! Nothing is flown on the optimistic search; the view is flown by the real route, and it
//! is only taken when it gets the vehicle at least a voxel's width along the way.

use crate::grid::{LOGODDS_FREE, VoxelGrid, VoxelState};
use crate::limits::FlightLimits;
use crate::planner::Viewpoint;
use crate::route::Reach;
use crate::scene::{Vec3, voxels};

/// How far past the last reachable point of the way the approach looks (metres along
/// it): a few voxels of the unseen part.
const LOOK_AHEAD_M: f32 = 3.0;

/// Scratch for [`approach`]: the optimistic grid and its search (about 190 kB for
/// G = 20; the caller keeps it, nothing is allocated).
#[derive(Clone)]
pub struct ApproachScratch<const G: usize> {
    open: VoxelGrid<G>,
    reach: Reach<G>,
}

impl<const G: usize> core::fmt::Debug for ApproachScratch<G> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ApproachScratch").finish_non_exhaustive()
    }
}

impl<const G: usize> ApproachScratch<G> {
    /// Scratch over `grid`'s scene.
    pub fn new(grid: &VoxelGrid<G>) -> Self {
        Self {
            open: grid.clone(),
            reach: Reach::new(*grid.scene()),
        }
    }
}

/// The approach toward `goal` from `here`: `reach` is the real search from `here` over
/// `grid` under `limits` with `inflation` (the one routes are flown on). `None` when no
/// way reaches `goal` even through unknown space, or the real search reaches no point a
/// voxel's width along it.
pub fn approach<const G: usize>(
    grid: &VoxelGrid<G>,
    reach: &Reach<G>,
    scratch: &mut ApproachScratch<G>,
    limits: &FlightLimits,
    inflation: usize,
    here: &Vec3,
    goal: &Vec3,
) -> Option<Viewpoint> {
    scratch.open.clone_from(grid);
    for v in voxels::<G>() {
        if grid.state(v) == VoxelState::Unknown {
            scratch.open.set(v, LOGODDS_FREE, 0);
        }
    }
    scratch
        .reach
        .compute(&scratch.open, limits, inflation, here);
    let way = scratch.reach.route(goal).ok()?;
    let step = 0.5 * grid.scene().voxel_size::<G>().min();
    // Along the way in half-voxel steps: the last point the real search reaches before
    // the first it does not, and the point `LOOK_AHEAD_M` past that end.
    let mut along = 0.0f32;
    let mut last: Option<(f32, Vec3)> = None;
    let mut ended: Option<f32> = None;
    let mut ahead: Option<Vec3> = None;
    'walk: for leg in way.points().windows(2) {
        let (a, b) = (leg[0], leg[1]);
        let len = (b - a).norm();
        let n = libm::ceilf(len / step).max(1.0) as usize;
        for i in 0..=n {
            let t = i as f32 / n as f32;
            let (p, s) = (a + (b - a) * t, along + len * t);
            match ended {
                None if reach.reaches(&p) => last = Some((s, p)),
                None => ended = Some(s),
                Some(e) if s >= e + LOOK_AHEAD_M => {
                    ahead = Some(p);
                    break 'walk;
                }
                Some(_) => {}
            }
        }
        along += len;
    }
    let (at, position) = last?;
    (at >= 2.0 * step).then(|| Viewpoint {
        position,
        look_at: ahead.unwrap_or(*goal),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::LOGODDS_HIT;
    use crate::scene::SceneBox;

    /// Seen free for y < -2 (voxels 0..8), unknown beyond, with a wall of occupied voxels
    /// at y voxel 8 spanning x voxels 4..16: the goal at y = 6 is behind it, the way
    /// round it goes by x < -6 or x > 6.
    fn walled() -> VoxelGrid<20> {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            if v[1] < 8 {
                g.set(v, LOGODDS_FREE, 0);
            } else if v[1] == 8 && (4..16).contains(&v[0]) {
                g.set(v, LOGODDS_HIT, 0);
            }
        }
        g
    }

    fn run(g: &VoxelGrid<20>, here: Vec3, goal: Vec3) -> (Reach<20>, Option<Viewpoint>) {
        let limits = FlightLimits::new(SceneBox::default(), 20.0, 1.0).unwrap();
        let reach = Reach::<20>::from_grid(g, &limits, 1, &here);
        let mut scratch = ApproachScratch::new(g);
        let vp = approach(g, &reach, &mut scratch, &limits, 1, &here, &goal);
        (reach, vp)
    }

    #[test]
    fn it_flies_as_far_along_the_way_as_is_seen_and_looks_on_along_it() {
        let g = walled();
        let (here, goal) = (Vec3::new(0.5, -6.5, 5.5), Vec3::new(0.5, 6.5, 5.5));
        let (reach, vp) = run(&g, here, goal);
        assert!(!reach.reaches(&goal));
        let vp = vp.expect("an approach");
        assert!(reach.reaches(&vp.position));
        // Round the end of the wall (|x| > 6), at the edge of the seen space (y < -2).
        assert!(vp.position.x.abs() > 5.0, "{vp:?}");
        assert!(vp.position.y > -4.5, "{vp:?}");
        // Looking on along the way, into the unseen space beyond y = -2.
        assert!(vp.look_at.y > vp.position.y + 1.0, "{vp:?}");
        // The same inputs, the same view.
        assert_eq!(run(&g, here, goal).1, Some(vp));
    }

    #[test]
    fn no_way_even_through_unknown_space_gives_nothing() {
        let mut g = walled();
        // The goal walled in on every side.
        for v in voxels::<20>() {
            if (8..=12).contains(&v[1]) {
                g.set(v, LOGODDS_HIT, 0);
            }
        }
        let (_, vp) = run(&g, Vec3::new(0.5, -6.5, 5.5), Vec3::new(0.5, 6.5, 5.5));
        assert_eq!(vp, None);
        // Nothing reachable at all: nothing either.
        let empty = VoxelGrid::<20>::new(SceneBox::default());
        let (_, vp) = run(&empty, Vec3::new(0.5, 0.5, 5.5), Vec3::new(6.0, 0.5, 5.5));
        assert_eq!(vp, None);
    }
}
