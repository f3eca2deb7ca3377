//! `orbit`: the preplanned baseline flown today. Views evenly spaced on rings around
//! the scene centre at several heights (under H), looking at the scene centre; each
//! ring point is snapped to the nearest collision-free point, as every planner's is.

use core::f32::consts::TAU;

use super::{PlanContext, PlanError, Planner, Viewpoint, check_viewpoint};
use crate::Vec3;
use crate::snap::FlyableSet;

/// The orbit planner.
#[derive(Debug, Clone)]
pub struct Orbit {
    /// Number of rings (heights).
    pub rings: usize,
    /// Ring radius as a share of the scene's half-width.
    pub radius_share: f32,
    /// Height of the look-at point above the scene floor (metres).
    pub look_height: f32,
}

impl Default for Orbit {
    fn default() -> Self {
        Self {
            rings: 3,
            radius_share: 0.85,
            look_height: 2.0,
        }
    }
}

impl<const G: usize> Planner<G> for Orbit {
    fn name(&self) -> &'static str {
        "orbit"
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        let scene = ctx.grid.scene();
        let c = scene.centre();
        let radius = 0.5 * scene.extent().x.min(scene.extent().y) * self.radius_share;
        let rings = self.rings.max(1);
        let remaining = ctx.budget.saturating_sub(1).max(1);
        let per_ring = remaining.div_ceil(rings).max(1);
        let k = ctx.views_taken.saturating_sub(1);
        let ring = (k / per_ring).min(rings - 1);
        // Start where the first view was taken from and go round; stagger the rings.
        let start = libm::atan2f(ctx.pose.position.y - c.y, ctx.pose.position.x - c.x);
        let angle =
            start + TAU * ((k % per_ring) as f32 + 1.0 + 0.5 * ring as f32) / per_ring as f32;
        let floor = ctx.limits.floor_margin.max(scene.min.z);
        let top = ctx.limits.max_height.min(scene.max.z);
        let z = floor + (top - floor) * (ring as f32 + 1.0) / (rings as f32 + 1.0);
        let (s, co) = libm::sincosf(angle);
        let raw = Vec3::new(c.x + radius * co, c.y + radius * s, z);
        // The nearest flyable point the vehicle can reach.
        let position = FlyableSet::new(ctx.grid, &ctx.limits)
            .reachable(ctx.reach)
            .nearest(&raw)
            .ok_or(PlanError::Unreachable)?;
        let look_at = Vec3::new(c.x, c.y, scene.min.z + self.look_height);
        check_viewpoint(ctx, Viewpoint { position, look_at })
    }
}
