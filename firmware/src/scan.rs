//! What a mission knows of the object: the fused grid, the pose and image of the last
//! capture, and the planner that chooses the views.
//!
//! On the vehicle the view cycle drives a [`Scan`]; `hestia replay` drives one from a
//! recording. Both make the same calls with the same values, so a replayed plan is bit
//! for bit the flown one (the copper-rs way: the source is swapped, the task is not).

use std::sync::Arc;
use std::time::Duration;

use hestia_core::fusion::{DepthFusion, DepthImage, FusionError, FusionStats};
use hestia_core::planner::{ApproachScratch, ImageView, PlanContext};
use hestia_core::route::{Reach, Route, RouteError};
use hestia_core::{CameraPose, Vec3, VoxelGrid, VoxelState};

use crate::mount::Posed;

use crate::camera_source::DepthFrame;
use crate::clock::Clock;
use crate::config::{Config, Transit};
use crate::fallback::{Begun, Planned, PlannerWithFallback};
use crate::planners::G;

/// One planning round.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRound {
    /// The pose it planned from (`None`: there was none, nothing was planned).
    pub from: Option<CameraPose>,
    /// The plan, or why no planner gave a viewpoint.
    pub result: Result<Planned, String>,
}

/// The grid, the last capture and the planner.
pub struct Scan {
    grid: Box<VoxelGrid<G>>,
    /// Where the vehicle can fly, from where the last round (or route) was planned.
    reach: Box<Reach<G>>,
    /// `reach` was searched on the grid as it is now (no frame fused since).
    reach_fresh: bool,
    /// The optimistic search's storage for approaches (`planner::approach`).
    approach: Box<ApproachScratch<G>>,
    planner: PlannerWithFallback,
    last_pose: Option<CameraPose>,
    /// Every capture's pose, oldest first (a look-around does not look again where one
    /// looked).
    taken: Vec<CameraPose>,
    /// The last frame's gray image in [0, 1], and its size (shared with a planner thread).
    image: Arc<[f32]>,
    image_size: (usize, usize),
    views: usize,
    /// A frame being fused a slice at a time (see [`Self::begin_fuse`]).
    fusing: Option<Fusing>,
}

/// A frame whose fusion is under way.
struct Fusing {
    fusion: DepthFusion,
    pose: Posed,
    frame: DepthFrame,
}

/// A frame fused: view number [`Scan::views`].
#[derive(Debug)]
pub struct Fused {
    pub pose: Posed,
    pub frame: DepthFrame,
    pub stats: FusionStats,
}

/// Image rows walked between two looks at the clock while fusing in slices.
const ROWS_PER_LOOK: u32 = 4;

fn depth_of(frame: &DepthFrame) -> DepthImage<'_> {
    DepthImage {
        width: frame.width,
        height: frame.height,
        data: &frame.depth,
    }
}

impl std::fmt::Debug for Scan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scan")
            .field("views", &self.views)
            .field("planner", &self.planner)
            .finish_non_exhaustive()
    }
}

impl Scan {
    /// Nothing seen yet, over the configured scene.
    pub fn new(cfg: &Config, planner: PlannerWithFallback) -> Self {
        let grid = Box::new(VoxelGrid::new(cfg.scene.bounds));
        Self {
            approach: Box::new(ApproachScratch::new(&grid)),
            grid,
            reach: Box::new(Reach::new(cfg.scene.bounds)),
            reach_fresh: false,
            planner,
            last_pose: None,
            taken: Vec::new(),
            image: Arc::from([]),
            image_size: (0, 0),
            views: 0,
            fusing: None,
        }
    }

    /// Fuses `frame` taken at `pose` (its full frame; the planners read its view); on
    /// success it is view number [`Self::views`]. A refused frame changes nothing.
    pub fn fuse(
        &mut self,
        cfg: &Config,
        pose: &Posed,
        frame: &DepthFrame,
    ) -> Result<FusionStats, FusionError> {
        let stats = self.grid.fuse_depth(
            &cfg.camera.intrinsics,
            pose.frame,
            &depth_of(frame),
            cfg.mission.fusion_stride,
        )?;
        self.took(&pose.view, frame);
        Ok(stats)
    }

    /// Begins fusing `frame` taken at `pose`, to be carried on by [`Self::fuse_for`]
    /// (the grid ends bit for bit as [`Self::fuse`] leaves it). A refused frame changes
    /// nothing; a fusion still under way is dropped.
    pub fn begin_fuse(
        &mut self,
        cfg: &Config,
        pose: Posed,
        frame: DepthFrame,
    ) -> Result<(), FusionError> {
        if let Some(old) = self.fusing.take() {
            self.grid.cancel_fusion(old.fusion);
        }
        let fusion = self.grid.begin_fusion(
            &cfg.camera.intrinsics,
            pose.frame,
            &depth_of(&frame),
            cfg.mission.fusion_stride,
        )?;
        self.fusing = Some(Fusing {
            fusion,
            pose,
            frame,
        });
        Ok(())
    }

    /// Carries the fusion begun by [`Self::begin_fuse`] on for about `slice` on `clock`:
    /// the fused frame once it is done, `None` while rows are left (or nothing is under
    /// way). A clock that does not move fuses the whole frame in one call.
    pub fn fuse_for<C: Clock + ?Sized>(
        &mut self,
        cfg: &Config,
        clock: &C,
        slice: Duration,
    ) -> Option<Fused> {
        let f = self.fusing.as_mut()?;
        let started = clock.now();
        let k = &cfg.camera.intrinsics;
        while !self
            .grid
            .fuse_rows(&mut f.fusion, k, &depth_of(&f.frame), ROWS_PER_LOOK)
        {
            if clock.now().saturating_sub(started) >= slice {
                return None;
            }
        }
        let Fusing {
            fusion,
            pose,
            frame,
        } = self.fusing.take()?;
        let stats = self.grid.finish_fusion(fusion);
        self.took(&pose.view, &frame);
        Some(Fused { pose, frame, stats })
    }

    /// A frame is in the grid: it is the last capture.
    fn took(&mut self, pose: &CameraPose, frame: &DepthFrame) {
        self.views += 1;
        self.reach_fresh = false;
        self.last_pose = Some(*pose);
        self.taken.push(*pose);
        self.image = frame.image().into();
        self.image_size = (frame.width as usize, frame.height as usize);
    }

    /// Plans the next view from the last capture's pose (or `current`, before any
    /// capture), within the configured time budget timed on `clock`.
    pub fn plan<C: Clock + ?Sized>(
        &mut self,
        cfg: &Config,
        current: Option<CameraPose>,
        clock: &C,
    ) -> PlanRound {
        self.round(cfg, current, |planner, ctx, _, budget| {
            Some(planner.plan_within(ctx, clock, budget))
        })
        .unwrap_or_else(no_round)
    }

    /// Plans the next view with the fallback alone, saying `why` (a replay of a round
    /// the primary sat out).
    pub fn plan_without_primary<C: Clock + ?Sized>(
        &mut self,
        cfg: &Config,
        current: Option<CameraPose>,
        clock: &C,
        why: &str,
    ) -> PlanRound {
        self.round(cfg, current, |planner, ctx, _, budget| {
            Some(planner.fall_back(why.to_string(), ctx, clock, budget))
        })
        .unwrap_or_else(no_round)
    }

    /// Begins planning the next view as [`Self::plan`] would, on the planner's thread
    /// when it has one: `None` means ask [`Self::poll_plan`] until it answers. The grid
    /// must not change in between (the view cycle captures nothing while it plans).
    pub fn begin_plan<C: Clock + ?Sized>(
        &mut self,
        cfg: &Config,
        current: Option<CameraPose>,
        clock: &C,
    ) -> Option<PlanRound> {
        self.round(cfg, current, |planner, ctx, image, budget| {
            match planner.begin(ctx, Some(image), clock, budget) {
                Begun::Done(r) => Some(r),
                Begun::Waiting => None,
            }
        })
    }

    /// The round [`Self::begin_plan`] began: the primary's plan once it is back, the
    /// fallback's after the primary's deadline, `None` until then.
    pub fn poll_plan<C: Clock + ?Sized>(
        &mut self,
        current: Option<CameraPose>,
        clock: &C,
    ) -> Option<PlanRound> {
        let from = self.last_pose.or(current);
        let result = self.planner.poll(clock)?;
        Some(PlanRound { from, result })
    }

    /// Builds this round's context (the one place it is built) and runs `f` on it; a
    /// round without a pose to plan from fails.
    fn round(
        &mut self,
        cfg: &Config,
        current: Option<CameraPose>,
        f: impl FnOnce(
            &mut PlannerWithFallback,
            &PlanContext<'_, G>,
            Arc<[f32]>,
            Option<Duration>,
        ) -> Option<Result<Planned, String>>,
    ) -> Option<PlanRound> {
        let Some(pose) = self.last_pose.or(current) else {
            return Some(no_round());
        };
        // The planner looks from the last capture, but the route starts where the
        // vehicle is now (wind, a hold, a push may have moved it since).
        let from = current.map_or(pose.position, |c| c.position);
        // Reused when fresh: the boxed-in check searched from here on this grid already.
        self.search_from(cfg, &from);
        let limits = hestia_core::planner::reachable_limits(
            &self.grid,
            &cfg.limits_for(self.views),
            &self.reach,
        );
        let image = (!self.image.is_empty()).then(|| ImageView {
            width: self.image_size.0,
            height: self.image_size.1,
            data: &self.image,
        });
        let ctx = PlanContext {
            grid: &self.grid,
            pose,
            limits,
            intrinsics: cfg.camera.intrinsics,
            views_taken: self.views,
            budget: cfg.mission.views,
            image,
            reach: &self.reach,
        };
        let budget = Duration::from_secs_f64(cfg.planner.time_budget_s);
        let result = f(&mut self.planner, &ctx, self.image.clone(), Some(budget))?;
        Some(PlanRound {
            from: Some(pose),
            result,
        })
    }

    /// The collision-free route from `from` to `goal` on the grid as it is now (searched
    /// again only when `from` is not where the last search started: after a plan, the
    /// route to its view reuses the plan's search). A goal that is not itself passable,
    /// such as the point over the takeoff (the first capture saw little around the
    /// camera), may still be where the vehicle came from by an escape leg: searched from
    /// `goal`, the route to `from` is found and flown the other way.
    pub fn route(&mut self, cfg: &Config, from: &Vec3, goal: &Vec3) -> Result<Route, RouteError> {
        self.search_from(cfg, from);
        self.reach.route(goal).or_else(|e| {
            self.search_from(cfg, goal);
            self.reach.route(from).map(|r| r.reversed()).map_err(|_| e)
        })
    }

    /// The look-around to take from `here` instead of planning, when the vehicle is boxed
    /// in there (`planner::boxed_in`, the simulator's rule too).
    pub fn boxed_in(
        &mut self,
        cfg: &Config,
        here: &Vec3,
    ) -> Option<hestia_core::planner::Viewpoint> {
        self.search_from(cfg, here);
        hestia_core::planner::boxed_in(
            &self.grid,
            &self.reach,
            here,
            &cfg.camera.intrinsics,
            &self.taken,
        )
    }

    /// The view toward `goal` from `here` when no route reaches `goal`
    /// (`planner::approach`).
    pub fn approach(
        &mut self,
        cfg: &Config,
        here: &Vec3,
        goal: &Vec3,
    ) -> Option<hestia_core::planner::Viewpoint> {
        self.search_from(cfg, here);
        hestia_core::planner::approach(
            &self.grid,
            &self.reach,
            &mut self.approach,
            &cfg.limits_for(self.views),
            cfg.safety.route_inflation,
            here,
            goal,
        )
    }

    /// The route search from `from`, reused when it is fresh.
    fn search_from(&mut self, cfg: &Config, from: &Vec3) {
        if !self.reach_fresh || self.reach.from() != *from {
            let limits = cfg.limits_for(self.views);
            match cfg.planner.transit {
                Transit::Route => {
                    self.reach
                        .compute(&self.grid, &limits, cfg.safety.route_inflation, from)
                }
                Transit::Straight => self.reach.compute_straight(&self.grid, &limits, from),
            }
            self.reach_fresh = true;
        }
    }

    /// Views fused so far.
    pub fn views(&self) -> usize {
        self.views
    }

    /// The fused grid.
    pub fn grid(&self) -> &VoxelGrid<G> {
        &self.grid
    }

    /// Every capture's pose so far, oldest first.
    pub fn taken(&self) -> &[CameraPose] {
        &self.taken
    }

    /// The planner (with its fallback).
    pub fn planner(&self) -> &PlannerWithFallback {
        &self.planner
    }

    /// Share of the grid's voxels observed: the onboard coverage estimate (no ground
    /// truth onboard; it rises with every view and is 1 only when nothing is unknown).
    pub fn coverage_estimate(&self) -> f32 {
        let known = self.grid.count(|s| s != VoxelState::Unknown);
        known as f32 / (G * G * G) as f32
    }
}

/// A round with no pose to plan from: nothing was planned.
fn no_round() -> PlanRound {
    PlanRound {
        from: None,
        result: Err("no camera pose to plan from".into()),
    }
}
