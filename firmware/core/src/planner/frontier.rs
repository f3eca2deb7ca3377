//! `frontier`: a classical next-best-view planner on the voxel-face grid, no learning.
//!
//! Candidates are sampled in observed free space; each is scored by how many
//! not-yet-seen voxel faces (and unknown voxels near the object) it would reveal,
//! estimated by casting a coarse bundle of rays through the grid that stop at occupied
//! and unknown voxels. The best candidate wins, with a small cost per metre flown.
//!
//! No allocation and a fixed bound on work per call: at most `MAX_CANDIDATES` candidates
//! x `MAX_TARGETS` look-at points x `MAX_RAYS^2` rays x `3G + 1` voxel steps.
//! Deterministic for a seed. It is the onboard fallback, so it must be good on its own.

use heapless::Vec as HVec;

use super::{PlanContext, PlanError, Planner, Viewpoint, check_viewpoint};
use crate::camera::CameraPose;
use crate::dda::{LANES, Origin, Traversal, find_each, voxel_of};
use crate::grid::{Face, VoxelGrid, VoxelState, faces_seen_from};
use crate::rng::SplitMix64;
use crate::scene::{SceneBox, Vec3, Voxel, voxels};
use crate::snap::FlyableSet;

/// Most candidates per call.
pub const MAX_CANDIDATES: usize = 96;
/// Most look-at points per candidate.
pub const MAX_TARGETS: usize = 8;
/// Most rays per side of the ray bundle.
pub const MAX_RAYS: usize = 24;

/// Tuning of the frontier planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontierConfig {
    /// Candidate positions sampled per call (clamped to `MAX_CANDIDATES`).
    pub candidates: usize,
    /// Look-at points per candidate besides the object centroid (clamped).
    pub extra_targets: usize,
    /// Rays per side of the bundle (clamped to `MAX_RAYS`).
    pub rays: usize,
    /// Score of an unknown voxel near the object relative to one unseen face.
    pub unknown_weight: f32,
    /// Score lost per metre between the current position and the candidate.
    pub distance_cost: f32,
    /// Layers that are the ground: never scored.
    pub floor_layers: usize,
    /// Margin (voxels) around the seen object inside which unknown voxels score.
    pub object_margin: usize,
}

impl Default for FrontierConfig {
    fn default() -> Self {
        Self {
            candidates: 48,
            extra_targets: 3,
            rays: 12,
            unknown_weight: 0.25,
            distance_cost: 0.02,
            floor_layers: 1,
            object_margin: 2,
        }
    }
}

/// The frontier planner. Holds its scratch space inline (about `2 * G^3` bytes).
#[derive(Clone)]
pub struct Frontier<const G: usize> {
    /// Tuning.
    pub config: FrontierConfig,
    rng: SplitMix64,
    stamp: [[[u16; G]; G]; G],
    epoch: u16,
}

impl<const G: usize> core::fmt::Debug for Frontier<G> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Frontier")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

/// A candidate's estimated gain.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Gain {
    /// Unseen, exposed faces on occupied voxels the bundle reaches.
    pub faces: u32,
    /// Unknown voxels near the object the bundle reaches.
    pub unknown: u32,
    /// Occupied voxels above the floor the bundle reaches, seen or not.
    pub occupied: u32,
    /// Sum of the camera-to-centre ranges of those occupied voxels (m).
    pub range_sum: f32,
}

impl<const G: usize> Frontier<G> {
    /// A frontier planner with `config`, seeded with `seed`.
    pub fn new(config: FrontierConfig, seed: u64) -> Self {
        Self {
            config,
            rng: SplitMix64::new(seed),
            stamp: [[[0; G]; G]; G],
            epoch: 0,
        }
    }

    fn next_epoch(&mut self) -> u16 {
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.stamp = [[[0; G]; G]; G];
            self.epoch = 1;
        }
        self.epoch
    }

    /// Estimated gain of capturing from `pose`: a bundle of `rays x rays` rays over the
    /// camera's field of view, each stopping at the first occupied or unknown voxel.
    pub fn estimate_gain(
        &mut self,
        grid: &VoxelGrid<G>,
        k: &crate::Intrinsics,
        pose: &CameraPose,
        region: Option<&SceneBox>,
    ) -> Gain {
        let epoch = self.next_epoch();
        let n = self.config.rays.clamp(1, MAX_RAYS) as u32;
        let rot = pose.rotation();
        let scene = *grid.scene();
        let reach = scene.extent().norm().min(k.max_range);
        let mut gain = Gain::default();
        let origin = Origin::new::<G>(&scene.to_grid::<G>(&pose.position));
        let blocks = |i| !matches!(grid.state_at(i), VoxelState::Free | VoxelState::Uncertain);
        // The rays in bundles, each stopping at its first occupied or unknown voxel; what
        // they stopped at is scored in the rays' order (the sum of ranges is a float's).
        let mut rays = (0..n).flat_map(|j| (0..n).map(move |i| (i, j))).peekable();
        while rays.peek().is_some() {
            let walks: heapless::Vec<Traversal<G>, LANES> = rays
                .by_ref()
                .take(LANES)
                .map(|(i, j)| {
                    let u = ((2 * i + 1) * k.width) / (2 * n);
                    let v = ((2 * j + 1) * k.height) / (2 * n);
                    let dir = (rot * k.pixel_ray(u, v)).normalize();
                    origin.to::<G>(&scene.to_grid::<G>(&(pose.position + dir * reach)))
                })
                .collect();
            for i in find_each(&walks, blocks)
                .into_iter()
                .take(walks.len())
                .flatten()
            {
                let stamp = &mut self.stamp.as_flattened_mut().as_flattened_mut()[i];
                let fresh = *stamp != epoch;
                *stamp = epoch;
                let c = voxel_of::<G>(i);
                if fresh && c[2] >= self.config.floor_layers {
                    if grid.state_at(i) == VoxelState::Occupied {
                        let centre = scene.voxel_centre::<G>(c);
                        let new = faces_seen_from(&pose.position, &centre)
                            & !grid.faces(c)
                            & exposed(grid, c);
                        gain.faces += new.count_ones();
                        gain.occupied += 1;
                        gain.range_sum += (centre - pose.position).norm();
                    } else if region.is_none_or(|r| r.contains(&scene.voxel_centre::<G>(c))) {
                        gain.unknown += 1;
                    }
                }
            }
        }
        gain
    }

    /// The region around the object seen so far in which unknown voxels score
    /// (`None` before anything is seen: then every unknown voxel scores).
    pub fn object_region(&self, grid: &VoxelGrid<G>) -> Option<SceneBox> {
        object_region(grid, self.config.floor_layers, self.config.object_margin)
    }

    /// The score of an estimated gain (before the distance cost).
    pub fn score(&self, g: Gain) -> f32 {
        g.faces as f32 + self.config.unknown_weight * g.unknown as f32
    }
}

/// Faces of `v` whose neighbour is not occupied (the others can never be seen).
fn exposed<const G: usize>(grid: &VoxelGrid<G>, v: Voxel) -> u8 {
    let mut mask = 0;
    for f in Face::ALL {
        let open = f
            .neighbour::<G>(v)
            .is_none_or(|n| grid.state(n) != VoxelState::Occupied);
        if open {
            mask |= f.bit();
        }
    }
    mask
}

/// Bounds of the occupied voxels above the floor, grown by `margin` voxels.
fn object_region<const G: usize>(
    grid: &VoxelGrid<G>,
    floor: usize,
    margin: usize,
) -> Option<SceneBox> {
    let mut lo = [usize::MAX; 3];
    let mut hi = [0usize; 3];
    let mut any = false;
    for v in voxels::<G>() {
        if v[2] >= floor && grid.state(v) == VoxelState::Occupied {
            any = true;
            for a in 0..3 {
                lo[a] = lo[a].min(v[a]);
                hi[a] = hi[a].max(v[a]);
            }
        }
    }
    if !any {
        return None;
    }
    let s = grid.scene();
    let a = s.voxel_bounds::<G>(core::array::from_fn(|i| lo[i].saturating_sub(margin)));
    let b = s.voxel_bounds::<G>(core::array::from_fn(|i| (hi[i] + margin).min(G - 1)));
    Some(SceneBox {
        min: a.min,
        max: b.max,
    })
}

/// Reservoir sampling of up to `N` items (Algorithm R).
fn reservoir<T: Copy, const N: usize>(
    rng: &mut SplitMix64,
    want: usize,
    items: impl Iterator<Item = T>,
) -> HVec<T, N> {
    let want = want.min(N);
    let mut out = HVec::new();
    for (seen, item) in items.enumerate() {
        if out.len() < want {
            // Capacity is N >= want: cannot fail.
            let _ = out.push(item);
        } else {
            let j = rng.below(seen as u64 + 1) as usize;
            if j < want {
                out[j] = item;
            }
        }
    }
    out
}

/// The candidate set of one planning call: positions in observed free space and the
/// look-at points each is tried with. Shared with the simulator's `oracle`, which scores
/// the same candidates by their true gain.
#[derive(Debug, Clone, Default)]
pub struct Candidates {
    /// Candidate camera positions, all flyable.
    pub positions: HVec<Vec3, MAX_CANDIDATES>,
    /// Look-at points; the first is the object seen so far (or the scene centre).
    pub targets: HVec<Vec3, MAX_TARGETS>,
}

impl<const G: usize> Frontier<G> {
    /// Samples this call's candidates (deterministic for the planner's seed).
    pub fn candidates(&mut self, ctx: &PlanContext<'_, G>) -> Result<Candidates, PlanError> {
        let grid = ctx.grid;
        let cfg = self.config;
        let fly = FlyableSet::new(grid, &ctx.limits).reachable(ctx.reach);
        let regions: HVec<SceneBox, MAX_CANDIDATES> = reservoir(
            &mut self.rng,
            cfg.candidates,
            voxels::<G>().filter_map(|v| fly.region(v)),
        );
        if regions.is_empty() {
            let all = FlyableSet::new(grid, &ctx.limits);
            let flyable = voxels::<G>().any(|v| all.region(v).is_some());
            return Err(if flyable {
                PlanError::Unreachable
            } else {
                PlanError::NoFlyableViewpoint
            });
        }
        let mut out = Candidates::default();
        for r in &regions {
            let p = Vec3::new(
                self.rng.range(r.min.x, r.max.x),
                self.rng.range(r.min.y, r.max.y),
                self.rng.range(r.min.z, r.max.z),
            );
            // Same capacity as `regions`: cannot fail.
            let _ = out.positions.push(p);
        }
        // Look-at points: the object seen so far, and a few surface voxels with faces left.
        let centroid = super::object_centroid(grid, cfg.floor_layers);
        let _ = out.targets.push(centroid.unwrap_or_else(|| {
            let s = grid.scene();
            Vec3::new(s.centre().x, s.centre().y, s.min.z + 2.0)
        }));
        let open_surface = voxels::<G>().filter(|&v| {
            v[2] >= cfg.floor_layers
                && grid.state(v) == VoxelState::Occupied
                && exposed(grid, v) & !grid.faces(v) != 0
        });
        let picks: HVec<Voxel, MAX_TARGETS> = reservoir(
            &mut self.rng,
            cfg.extra_targets.min(MAX_TARGETS - 1),
            open_surface,
        );
        for v in picks {
            let _ = out.targets.push(grid.scene().voxel_centre::<G>(v));
        }
        Ok(out)
    }
}

impl<const G: usize> Planner<G> for Frontier<G> {
    fn name(&self) -> &'static str {
        "frontier"
    }

    fn reset(&mut self, seed: u64) {
        self.rng = SplitMix64::new(seed);
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        let cands = self.candidates(ctx)?;
        let region = object_region(
            ctx.grid,
            self.config.floor_layers,
            self.config.object_margin,
        );
        let mut best: Option<(f32, Viewpoint)> = None;
        for &position in &cands.positions {
            for &look_at in &cands.targets {
                let Ok(pose) = CameraPose::look_at(position, look_at) else {
                    continue;
                };
                let g = self.estimate_gain(ctx.grid, &ctx.intrinsics, &pose, region.as_ref());
                // The route's length, not the straight line: what will be flown.
                let flown = ctx.reach.distance(&position).unwrap_or(f32::INFINITY);
                let s = self.score(g) - self.config.distance_cost * flown;
                if best.is_none_or(|(bs, _)| s > bs) {
                    best = Some((s, Viewpoint { position, look_at }));
                }
            }
        }
        let (_, vp) = best.ok_or(PlanError::Unreachable)?;
        check_viewpoint(ctx, vp)
    }
}
