//! `random`: uniformly random collision-free viewpoints looking at the centroid of what
//! has been seen. The floor of any comparison.

use super::{PlanContext, PlanError, Planner, Viewpoint, check_viewpoint, object_centroid};
use crate::rng::SplitMix64;
use crate::scene::voxels;
use crate::snap::FlyableSet;

/// The random planner.
#[derive(Debug, Clone)]
pub struct RandomViews {
    rng: SplitMix64,
    /// Layers excluded from the centroid (the ground).
    pub floor_layers: usize,
}

impl RandomViews {
    /// A random planner seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: SplitMix64::new(seed),
            floor_layers: 1,
        }
    }
}

impl<const G: usize> Planner<G> for RandomViews {
    fn name(&self) -> &'static str {
        "random"
    }

    fn reset(&mut self, seed: u64) {
        self.rng = SplitMix64::new(seed);
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        let fly = FlyableSet::new(ctx.grid, &ctx.limits).reachable(ctx.reach);
        // Reservoir-sample one flyable voxel, weighted by its flyable volume, so that
        // positions are uniform over the flyable set.
        let mut chosen = None;
        let mut total = 0.0f32;
        for v in voxels::<G>() {
            let Some(r) = fly.region(v) else { continue };
            let e = r.extent();
            let vol = e.x * e.y * e.z;
            if vol <= 0.0 {
                continue;
            }
            total += vol;
            if self.rng.next_f32() * total < vol {
                chosen = Some(r);
            }
        }
        let region = chosen.ok_or(PlanError::Unreachable)?;
        let position = crate::Vec3::new(
            self.rng.range(region.min.x, region.max.x),
            self.rng.range(region.min.y, region.max.y),
            self.rng.range(region.min.z, region.max.z),
        );
        let look_at = object_centroid(ctx.grid, self.floor_layers)
            .unwrap_or_else(|| ctx.grid.scene().centre());
        check_viewpoint(ctx, Viewpoint { position, look_at })
    }
}
