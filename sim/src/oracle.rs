//! `oracle`: greedy planning with the ground truth, the practical upper bound of greedy
//! next-best-view planning on the 1 m face gain (a benchmark reference).
//!
//! It samples the same candidates as `frontier` (plus the ground-truth unseen-face
//! centroid as a look-at point), scores every (position, look-at) pair by the true face
//! gain estimated against the ground-truth voxels, then re-scores the best few by
//! rendering the real mesh and fusing the image into a copy of the grid: the gain the
//! environment will actually give, up to the reduced resolution.

use std::sync::Arc;

use hestia_core::dda::Origin;
use hestia_core::grid::faces_seen_from;
use hestia_core::planner::{
    Frontier, FrontierConfig, PlanContext, PlanError, Planner, Viewpoint, check_viewpoint,
};
use hestia_core::{CameraPose, DEFAULT_G, Intrinsics, VoxelGrid};

use crate::env::PlacedScene;
use crate::render::{DepthRenderer as _, Image};

const G: usize = DEFAULT_G;

/// Tuning of the oracle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OracleConfig {
    /// Candidate sampling (shared with `frontier`).
    pub candidates: FrontierConfig,
    /// Rays per side of the ground-truth bundle of the first pass.
    pub rays: u32,
    /// Pairs re-scored by rendering.
    pub rerank: usize,
    /// Side of the re-scoring render, pixels (the camera's field of view is kept).
    pub render_size: u32,
}

impl Default for OracleConfig {
    fn default() -> Self {
        Self {
            candidates: FrontierConfig {
                candidates: 64,
                extra_targets: 3,
                ..FrontierConfig::default()
            },
            rays: 20,
            rerank: 16,
            render_size: 120,
        }
    }
}

/// The oracle planner for one placed object.
pub struct Oracle {
    config: OracleConfig,
    sampler: Box<Frontier<G>>,
    placed: Arc<PlacedScene<G>>,
    frame: Image,
    scratch: Box<VoxelGrid<G>>,
}

impl std::fmt::Debug for Oracle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Oracle")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl Oracle {
    /// An oracle that knows the ground truth of `placed` and renders its mesh.
    pub fn new(config: OracleConfig, placed: Arc<PlacedScene<G>>, seed: u64) -> Self {
        let scene = *placed.scene();
        Self {
            config,
            sampler: Box::new(Frontier::new(config.candidates, seed)),
            placed,
            frame: Image::default(),
            scratch: Box::new(VoxelGrid::new(scene)),
        }
    }

    /// True face gain of `pose` against the ground-truth voxels: rays stop at the first
    /// solid voxel, whose unseen visible faces the camera would see count once.
    pub fn voxel_gain(&self, grid: &VoxelGrid<G>, k: &Intrinsics, pose: &CameraPose) -> u32 {
        let scene = *grid.scene();
        let rot = pose.rotation();
        let reach = scene.extent().norm().min(k.max_range);
        let n = self.config.rays.max(1);
        let mut seen = [[[false; G]; G]; G];
        let mut gain = 0;
        // Every ray starts at the camera: its start voxel is worked out once.
        let origin = Origin::new::<G>(&scene.to_grid::<G>(&pose.position));
        for j in 0..n {
            for i in 0..n {
                let u = ((2 * i + 1) * k.width) / (2 * n);
                let v = ((2 * j + 1) * k.height) / (2 * n);
                let end = pose.position + (rot * k.pixel_ray(u, v)).normalize() * reach;
                for c in origin.to::<G>(&scene.to_grid::<G>(&end)) {
                    if !self.placed.truth().is_solid(c) {
                        continue;
                    }
                    if !seen[c[0]][c[1]][c[2]] {
                        seen[c[0]][c[1]][c[2]] = true;
                        let unseen = self.placed.truth().surface().unseen_faces(grid, c);
                        let centre = scene.voxel_centre::<G>(c);
                        gain += (faces_seen_from(&pose.position, &centre) & unseen).count_ones();
                    }
                    break;
                }
            }
        }
        gain
    }

    /// True face gain of `pose` measured by rendering the mesh and fusing the image.
    pub fn rendered_gain(
        &mut self,
        grid: &VoxelGrid<G>,
        k: &Intrinsics,
        pose: &CameraPose,
    ) -> Result<u32, PlanError> {
        let small = k.scaled(self.config.render_size, self.config.render_size);
        self.placed
            .renderer()
            .render_into(&small, pose, &mut self.frame)
            .map_err(PlanError::failed)?;
        self.scratch.as_mut().clone_from(grid);
        self.scratch
            .fuse_depth(&small, pose, &self.frame.depth_image(), 1)
            .map_err(PlanError::failed)?;
        let before = self.placed.truth().surface().coverage(grid).faces_seen;
        let after = self
            .placed
            .truth()
            .surface()
            .coverage(&self.scratch)
            .faces_seen;
        Ok(after.saturating_sub(before))
    }
}

impl Planner<G> for Oracle {
    fn name(&self) -> &'static str {
        "oracle"
    }

    fn reset(&mut self, seed: u64) {
        self.sampler.reset(seed);
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        let mut cands = self.sampler.candidates(ctx)?;
        if let Some(c) = self.placed.truth().surface().unseen_centroid(ctx.grid) {
            // A full target list keeps its sampled points; the centroid then replaces the last.
            if cands.targets.push(c).is_err() {
                let last = cands.targets.len() - 1;
                cands.targets[last] = c;
            }
        }
        // Primary key: the true gain. Secondary: `frontier`'s estimate (unknown space
        // near the object), so that once the true gains run dry the oracle explores like
        // `frontier` instead of taking the nearest candidate. Tertiary: nearer first.
        let region = self.sampler.object_region(ctx.grid);
        let here = ctx.pose.position;
        let mut scored: Vec<(u32, f32, Viewpoint, CameraPose)> = Vec::new();
        for &position in &cands.positions {
            for &look_at in &cands.targets {
                let Ok(pose) = CameraPose::look_at(position, look_at) else {
                    continue;
                };
                let g = self.voxel_gain(ctx.grid, &ctx.intrinsics, &pose);
                let est =
                    self.sampler
                        .estimate_gain(ctx.grid, &ctx.intrinsics, &pose, region.as_ref());
                let e = self.sampler.score(est)
                    - self.sampler.config.distance_cost * (position - here).norm();
                scored.push((g, e, Viewpoint { position, look_at }, pose));
            }
        }
        scored.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| b.1.total_cmp(&a.1)));
        let mut best: Option<(u32, Viewpoint)> = None;
        for &(_, _, vp, pose) in scored.iter().take(self.config.rerank.max(1)) {
            let g = self.rendered_gain(ctx.grid, &ctx.intrinsics, &pose)?;
            if best.is_none_or(|(bg, _)| g > bg) {
                best = Some((g, vp));
            }
        }
        let (_, vp) = best.ok_or(PlanError::NoFlyableViewpoint)?;
        check_viewpoint(ctx, vp)
    }
}
