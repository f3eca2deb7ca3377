//! The learned policy's action space: flyable candidate viewpoints with their features.
//!
//! The policy does not regress a position (a regression averages the modes of a
//! multimodal expert and can land inside the object); its head scores these candidates
//! and the best flyable one wins. Candidates are `frontier`'s (positions in observed
//! free space x look-at points), so a scored candidate is always flyable. The sampler is
//! the one code path for training and flight: the rows the network sees in training are
//! byte-for-byte the rows it sees on the vehicle.

use heapless::Vec as HVec;

use super::frontier::{Frontier, FrontierConfig, MAX_CANDIDATES};
use super::history::ViewHistory;
use super::{PlanContext, PlanError, Viewpoint};
use crate::camera::CameraPose;
use crate::observation::{CANDIDATE_FEATURES, CANDIDATES, CandidateStats, write_candidate};

/// Candidate positions per call: with [`TARGETS`] look-at points each, the contract's
/// [`CANDIDATES`] rows.
pub const POSITIONS: usize = 32;
/// Look-at points per position: the object seen so far and two open surface voxels.
pub const TARGETS: usize = 3;
/// Rays per side of each candidate's estimating bundle.
pub const RAYS: usize = 8;

const _: () = assert!(POSITIONS * TARGETS == CANDIDATES && CANDIDATES <= MAX_CANDIDATES);

/// One planning call's candidates: viewpoints and their contract rows (padding after
/// `views.len()` rows is zero).
#[derive(Debug, Clone)]
pub struct CandidateSet {
    /// The viewpoints, all flyable under the call's limits.
    pub views: HVec<Viewpoint, CANDIDATES>,
    /// Row `i` describes `views[i]`.
    pub rows: [[f32; CANDIDATE_FEATURES]; CANDIDATES],
}

impl Default for CandidateSet {
    fn default() -> Self {
        Self {
            views: HVec::new(),
            rows: [[0.0; CANDIDATE_FEATURES]; CANDIDATES],
        }
    }
}

impl CandidateSet {
    /// The rows as one flat slice (`CANDIDATES * CANDIDATE_FEATURES`), the tensor's layout.
    pub fn flat(&self) -> &[f32] {
        self.rows.as_flattened()
    }
}

/// Samples and describes candidates, and remembers the mission's captures.
#[derive(Clone, Debug)]
pub struct CandidateSampler<const G: usize> {
    frontier: Frontier<G>,
    history: ViewHistory,
}

impl<const G: usize> CandidateSampler<G> {
    /// A sampler seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        let config = FrontierConfig {
            candidates: POSITIONS,
            extra_targets: TARGETS - 1,
            rays: RAYS,
            ..FrontierConfig::default()
        };
        Self {
            frontier: Frontier::new(config, seed),
            history: ViewHistory::default(),
        }
    }

    /// A new mission: reseeds and forgets the captures.
    pub fn reset(&mut self, seed: u64) {
        self.frontier = Frontier::new(self.frontier.config, seed);
        self.history.clear();
    }

    /// The captures so far (recorded by [`Self::sample`]).
    pub fn history(&self) -> &ViewHistory {
        &self.history
    }

    /// Records the capture at `ctx.pose`, then samples and describes this call's
    /// candidates into `out`.
    pub fn sample(
        &mut self,
        ctx: &PlanContext<'_, G>,
        out: &mut CandidateSet,
    ) -> Result<(), PlanError> {
        self.history.record(&ctx.pose, ctx.views_taken, ctx.grid);
        let cands = self.frontier.candidates(ctx)?;
        let region = self.frontier.object_region(ctx.grid);
        let scene = *ctx.grid.scene();
        let rays = (RAYS * RAYS) as u32;
        out.views.clear();
        out.rows = [[0.0; CANDIDATE_FEATURES]; CANDIDATES];
        for &position in &cands.positions {
            for &look_at in &cands.targets {
                let Ok(pose) = CameraPose::look_at(position, look_at) else {
                    continue;
                };
                let g =
                    self.frontier
                        .estimate_gain(ctx.grid, &ctx.intrinsics, &pose, region.as_ref());
                let (nearest_view, nearest_angle) =
                    self.history.nearest(&position, &pose.forward());
                let stats = CandidateStats {
                    position,
                    look_at,
                    current: ctx.pose.position,
                    rays,
                    faces: g.faces,
                    unknown: g.unknown,
                    occupied: g.occupied,
                    range_sum: g.range_sum,
                    nearest_view,
                    nearest_angle,
                    views_taken: ctx.views_taken,
                    budget: ctx.budget,
                };
                let i = out.views.len();
                if out.views.push(Viewpoint { position, look_at }).is_err() {
                    return Ok(());
                }
                write_candidate(&scene, &stats, &mut out.rows[i]);
            }
        }
        if out.views.is_empty() {
            return Err(PlanError::NoFlyableViewpoint);
        }
        Ok(())
    }

    /// The best-scored candidate that is not a repeat of an earlier capture, and after a
    /// view that added nothing, not within twice the repeat distance of the last one
    /// either. `scores[i]` scores `set.views[i]`; non-finite scores never win. `None`:
    /// every candidate is refused (the caller falls back).
    pub fn choose(&self, set: &CandidateSet, scores: &[f32]) -> Option<Choice> {
        let stuck = self.history.last_added_nothing();
        let last = self.history.last().map(|p| p.position);
        let mut best: Option<(f32, usize)> = None;
        let mut top: Option<(f32, usize)> = None;
        for (i, (vp, &s)) in set.views.iter().zip(scores).enumerate() {
            if !s.is_finite() {
                continue;
            }
            if top.is_none_or(|(t, _)| s > t) {
                top = Some((s, i));
            }
            let Ok(pose) = vp.pose() else { continue };
            let near_last = stuck
                && last.is_some_and(|l| {
                    (l - vp.position).norm() <= 2.0 * super::history::REPEAT_DISTANCE_M
                });
            if near_last || self.history.is_repeat(&vp.position, &pose.forward()) {
                continue;
            }
            if best.is_none_or(|(b, _)| s > b) {
                best = Some((s, i));
            }
        }
        let (_, index) = best?;
        Some(Choice {
            view: set.views[index],
            index,
            guarded: top.is_some_and(|(_, t)| t != index),
        })
    }
}

/// The candidate a planner takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// The viewpoint.
    pub view: Viewpoint,
    /// Its row.
    pub index: usize,
    /// The guard refused the best-scored candidate (a repeat) and took this one.
    pub guarded: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::grid::VoxelGrid;
    use crate::limits::FlightLimits;
    use crate::route::Reach;
    use crate::scene::{SceneBox, Vec3};

    fn carved() -> VoxelGrid<20> {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        for v in crate::scene::voxels::<20>() {
            let solid = (9..11).contains(&v[0]) && (9..11).contains(&v[1]) && v[2] < 4;
            let l = if solid {
                crate::grid::LOGODDS_HIT
            } else {
                crate::grid::LOGODDS_FREE
            };
            g.set(v, l, 0);
        }
        g
    }

    fn limits() -> FlightLimits {
        FlightLimits::new(SceneBox::default(), 10.0, 0.0).unwrap()
    }

    fn start() -> CameraPose {
        CameraPose::look_at(Vec3::new(0.0, -6.0, 5.0), Vec3::new(0.0, 0.0, 2.0)).unwrap()
    }

    fn reach(g: &VoxelGrid<20>) -> Reach<20> {
        Reach::from_grid(g, &limits(), 1, &start().position)
    }

    fn ctx<'a>(g: &'a VoxelGrid<20>, reach: &'a Reach<20>, views: usize) -> PlanContext<'a, 20> {
        PlanContext {
            grid: g,
            pose: start(),
            limits: limits(),
            intrinsics: Intrinsics::default(),
            views_taken: views,
            budget: 10,
            image: None,
            reach,
        }
    }

    #[test]
    fn rows_describe_flyable_candidates_and_padding_is_zero() {
        let g = carved();
        let r = reach(&g);
        let mut s = CandidateSampler::<20>::new(7);
        let mut set = CandidateSet::default();
        s.sample(&ctx(&g, &r, 1), &mut set).unwrap();
        assert_eq!(set.views.len(), CANDIDATES);
        for (vp, row) in set.views.iter().zip(&set.rows) {
            assert!(crate::snap::point_flyable(
                &g,
                &ctx(&g, &r, 1).limits,
                &vp.position
            ));
            assert_eq!(row[0], 1.0);
            assert!(row.iter().all(|v| v.is_finite()));
            assert!((row[14] - 0.1).abs() < 1e-6, "views taken / budget");
        }
        assert!(
            set.rows.iter().any(|r| r[8] > 0.0),
            "some candidate sees unseen faces"
        );
        // Same seed, same rows: the trainer and the vehicle see the same candidates.
        let mut again = CandidateSet::default();
        CandidateSampler::<20>::new(7)
            .sample(&ctx(&g, &r, 1), &mut again)
            .unwrap();
        assert_eq!(set.flat(), again.flat());
    }

    #[test]
    fn choose_skips_repeats_and_non_finite_scores() {
        let g = carved();
        let r = reach(&g);
        let mut s = CandidateSampler::<20>::new(3);
        let mut set = CandidateSet::default();
        s.sample(&ctx(&g, &r, 1), &mut set).unwrap();
        let mut scores = [0.0f32; CANDIDATES];
        scores[5] = 10.0;
        scores[6] = 5.0;
        let c = s.choose(&set, &scores).unwrap();
        assert_eq!((c.index, c.guarded), (5, false));
        // Capture at candidate 5: planning again refuses it, and notes the refusal.
        let mut c2 = ctx(&g, &r, 2);
        c2.pose = set.views[5].pose().unwrap();
        s.sample(&c2, &mut set).unwrap();
        let mut scores = [0.0f32; CANDIDATES];
        scores[0] = f32::NAN;
        for (i, vp) in set.views.iter().enumerate() {
            if (vp.position - c2.pose.position).norm() < 0.1 {
                scores[i] = 100.0;
            }
        }
        scores[1] = 1.0;
        let c = s.choose(&set, &scores).unwrap();
        assert_ne!(c.index, 0);
        assert!(
            !s.history()
                .is_repeat(&c.view.position, &c.view.pose().unwrap().forward())
        );
        assert!(s.choose(&set, &[f32::NAN; CANDIDATES]).is_none());
    }
}
