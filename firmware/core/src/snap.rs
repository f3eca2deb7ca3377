//! The nearest collision-free point.
//!
//! A point is flyable when its voxel is observed free, every voxel in its
//! 26-neighbourhood is observed free too (none occupied, none unknown), it is under the
//! maximum flyable height H, at or above the floor margin and inside the safe box.
//! Unknown voxels are not free: the planner never sends the vehicle into space it has
//! not seen, nor within one voxel of it (an unseen wall may stand there; the reference
//! only kept clear of occupied voxels, and flew into unseen walls' dilation).
//!
//! The flyable set is a union of boxes (each qualifying voxel clipped by the height band
//! and the safe box), so the exact nearest flyable point is the nearest of the points
//! each box clamps the target to. That is a brute-force pass over `G^3` voxels: a few
//! tens of microseconds for G = 20, and it cannot be wrong the way a search can.

use crate::grid::{VoxelGrid, VoxelState};
use crate::limits::FlightLimits;
use crate::route::Reach;
use crate::scene::{SceneBox, Vec3, Voxel, voxels};

/// Snapped points are kept this far (metres) inside their voxel so that rounding can
/// never place them in the neighbouring, non-flyable voxel.
pub const SNAP_INSET: f32 = 1e-3;

/// The flyable set of a grid under some limits, precomputed once so that many points
/// and voxels can be tested cheaply (snapping, candidate sampling).
#[derive(Clone)]
pub struct FlyableSet<'g, const G: usize> {
    grid: &'g VoxelGrid<G>,
    near: [[[bool; G]; G]; G],
    band: Option<SceneBox>,
    /// When set, only voxels the vehicle can reach count.
    reach: Option<&'g Reach<G>>,
}

impl<const G: usize> core::fmt::Debug for FlyableSet<'_, G> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("FlyableSet")
            .field("band", &self.band)
            .finish_non_exhaustive()
    }
}

impl<'g, const G: usize> FlyableSet<'g, G> {
    /// Precomputes the dilation (26-neighbourhood) of every voxel not observed free, and
    /// the height band.
    pub fn new(grid: &'g VoxelGrid<G>, limits: &FlightLimits) -> Self {
        let mut near = [[[false; G]; G]; G];
        for v in voxels::<G>() {
            if grid.state(v) == VoxelState::Free {
                continue;
            }
            let [x, y, z] = v;
            let (x0, x1) = (x.saturating_sub(1), (x + 1).min(G - 1));
            let (y0, y1) = (y.saturating_sub(1), (y + 1).min(G - 1));
            let (z0, z1) = (z.saturating_sub(1), (z + 1).min(G - 1));
            for plane in &mut near[x0..=x1] {
                for row in &mut plane[y0..=y1] {
                    row[z0..=z1].fill(true);
                }
            }
        }
        Self {
            grid,
            near,
            band: limits.band::<G>(grid.scene()),
            reach: None,
        }
    }

    /// The same set cut to what `reach` says the vehicle can get to: what the planners
    /// sample and snap into.
    pub fn reachable(mut self, reach: &'g Reach<G>) -> Self {
        self.reach = Some(reach);
        self
    }

    fn voxel_flyable(&self, v: Voxel) -> bool {
        self.grid.state(v) == VoxelState::Free
            && !self.near[v[0]][v[1]][v[2]]
            && self.reach.is_none_or(|r| r.reaches_voxel(v))
    }

    /// The part of voxel `v` a flyable point may take (inset by [`SNAP_INSET`]), or
    /// `None` when `v` is not flyable.
    pub fn region(&self, v: Voxel) -> Option<SceneBox> {
        let band = self.band.as_ref()?;
        if !self.voxel_flyable(v) {
            return None;
        }
        let mut b = self.grid.scene().voxel_bounds::<G>(v);
        for ax in 0..3 {
            let inset = SNAP_INSET.min((b.max[ax] - b.min[ax]) * 0.25);
            b.min[ax] += inset;
            b.max[ax] -= inset;
        }
        b.intersect(band)
    }

    /// Whether the point `p` itself may be flown to.
    pub fn contains(&self, p: &Vec3) -> bool {
        p.iter().all(|v| v.is_finite())
            && self.band.is_some_and(|b| b.contains(p))
            && self
                .grid
                .scene()
                .voxel_of::<G>(p)
                .is_some_and(|v| self.voxel_flyable(v))
    }

    /// The flyable point nearest to `target`; see [`nearest_collision_free`].
    pub fn nearest(&self, target: &Vec3) -> Option<Vec3> {
        if !target.iter().all(|v| v.is_finite()) {
            return None;
        }
        if self.contains(target) {
            return Some(*target);
        }
        let mut best: Option<(f32, Vec3)> = None;
        for v in voxels::<G>() {
            let Some(region) = self.region(v) else {
                continue;
            };
            let p = region.clamp(target);
            let d2 = (p - target).norm_squared();
            if best.is_none_or(|(bd, _)| d2 < bd) {
                best = Some((d2, p));
            }
        }
        best.map(|(_, p)| p)
    }
}

/// Whether the point `p` itself may be flown to.
pub fn point_flyable<const G: usize>(grid: &VoxelGrid<G>, limits: &FlightLimits, p: &Vec3) -> bool {
    limits.admits::<G>(grid.scene(), p)
        && grid
            .scene()
            .voxel_of::<G>(p)
            .is_some_and(|v| grid.clear_around(v))
}

/// The flyable point nearest to `target` (Euclidean, metres): `target` itself when it is
/// flyable, `None` when nothing is. A non-finite target has no nearest point.
pub fn nearest_collision_free<const G: usize>(
    grid: &VoxelGrid<G>,
    limits: &FlightLimits,
    target: &Vec3,
) -> Option<Vec3> {
    if point_flyable(grid, limits, target) {
        return Some(*target);
    }
    FlyableSet::new(grid, limits).nearest(target)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{LOGODDS_FREE, LOGODDS_HIT};

    fn limits(h: f32) -> FlightLimits {
        FlightLimits::new(SceneBox::default(), h, 1.0).unwrap()
    }

    #[test]
    fn unknown_everywhere_gives_none() {
        let g = VoxelGrid::<20>::new(SceneBox::default());
        assert_eq!(
            nearest_collision_free(&g, &limits(10.0), &Vec3::new(0.0, 0.0, 5.0)),
            None
        );
    }

    #[test]
    fn free_target_is_kept_and_blocked_one_moves() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in voxels::<20>() {
            g.set(v, LOGODDS_FREE, 0);
        }
        let t = Vec3::new(0.3, 0.2, 5.5);
        assert_eq!(nearest_collision_free(&g, &limits(10.0), &t), Some(t));
        g.set([10, 10, 5], LOGODDS_HIT, 0);
        let p = nearest_collision_free(&g, &limits(10.0), &t).unwrap();
        // Two voxels clear of the obstacle's voxel on the nearest side.
        assert!(point_flyable(&g, &limits(10.0), &p));
        assert!((p - t).norm() > 0.9 && (p - t).norm() < 1.8, "{p:?}");
        // Above H: pulled down to the top of H's voxel layer.
        let hi = Vec3::new(-5.5, -5.5, 15.0);
        let p = nearest_collision_free(&g, &limits(10.0), &hi).unwrap();
        let p = p - Vec3::new(0.0, 0.0, 1.0);
        assert!(
            (p.z - 10.0).abs() < 2.0 * SNAP_INSET && (p.x + 5.5).abs() < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn non_finite_target_is_refused() {
        let g = VoxelGrid::<20>::new(SceneBox::default());
        assert_eq!(
            nearest_collision_free(&g, &limits(10.0), &Vec3::new(f32::NAN, 0.0, 1.0)),
            None
        );
    }
}
