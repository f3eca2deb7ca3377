//! The evaluation protocol (reference notes §7) and the evaluation environment.
//!
//! The first image is taken from (0, -9, 6) looking at the object's base centre
//! (tx, ty, 0). The planner then picks each next view under the H schedule of
//! [`HSchedule::evaluation`] (10 / 5 / 2 m for 30 views, scaled for other budgets). No
//! collision check stops the camera at evaluation (as in the reference);
//! [`ViewStats::collided`] reports it.
//!
//! Two cameras, as in the reference: the planner's (300 x 300, fused into its 1 m grid
//! and shown to the policy) and the metric camera (900 x 900, fx = 517.5, the same 82°
//! field of view), whose frames feed the evaluation grid, point coverage and Chamfer
//! distance. Each view is rendered once, with the metric camera; when the planner's
//! camera is the metric camera with every pixel split 3 x 3 (the default), the
//! planner's frame is the metric frame's centre samples ([`Image::subsample_from`]):
//! the same rays, so the same depths up to float rounding. Otherwise both are rendered.
//!
//! An episode runner drives [`EvalEnv`]: `reset_eval`, `capture(start)`, then for each
//! view: ask the planner (with `grid()`, `limits()`), check the route flown to its choice
//! (`check_transit`), `capture(pose)`; finally `chamfer()`. With
//! [`EnvConfig::recon`], each capture's planner frame is fused into a TSDF too, and
//! `recon_score()` meshes and scores it ([`crate::recon`]).

use std::sync::Arc;
use std::time::Instant;

use hestia_core::coverage::Coverage;
use hestia_core::fusion::FusionStats;
use hestia_core::limits::FlightLimits;
use hestia_core::observation::POSE_LEN;
use hestia_core::schedule::HSchedule;
use hestia_core::{CameraPose, DEFAULT_G, Intrinsics, Vec3, VoxelGrid};

use super::{EnvConfig, EnvError, PlacedScene, write_observation};
use crate::evalgrid::EXACT_VIEWS;
use crate::metrics::{Chamfer, CoverageFigures, EpisodeMetrics};
use crate::recon::{EpisodeRecon, ReconScore};
use crate::render::{DepthRenderer as _, Image, subsample_factor};
use crate::transit::TransitCheck;
use crate::truth::GroundTruth;

/// Where the first evaluation image is taken (world frame).
pub const EVAL_START: [f32; 3] = [0.0, -9.0, 6.0];
/// Views in the evaluation episode.
pub const EVAL_VIEWS: usize = 30;

/// The first evaluation pose: at [`EVAL_START`], looking at `(base.x, base.y, 0)`.
pub fn eval_start_pose(base_centre: &Vec3) -> Result<CameraPose, EnvError> {
    let target = Vec3::new(base_centre.x, base_centre.y, 0.0);
    Ok(CameraPose::look_at(
        Vec3::new(EVAL_START[0], EVAL_START[1], EVAL_START[2]),
        target,
    )?)
}

/// Where one view's time went, ms.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ViewCost {
    /// Rendering (the metric frame, and the planner's frame from it).
    pub render_ms: f64,
    /// Fusing the planner's frame into its grid.
    pub fusion_ms: f64,
    /// Updating the metrics (evaluation grid, captured cloud, point coverage).
    pub metrics_ms: f64,
    /// The reconstruction ([`crate::recon`]; 0 without one): fusing the planner's frame
    /// into its TSDF, and at a checkpoint meshing and scoring it.
    #[serde(default)]
    pub recon_ms: f64,
}

/// What one captured view did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewStats {
    /// 1-based number of this view.
    pub view: usize,
    /// The core's fusion statistics.
    pub fusion: FusionStats,
    /// The core's coverage counts after the view.
    pub coverage: Coverage,
    /// Every coverage figure after the view, percent.
    pub figures: CoverageFigures,
    /// The pose was inside the ground-truth collision set (reported, not enforced).
    pub collided: bool,
    /// Where the time went.
    pub cost: ViewCost,
}

/// The evaluation environment: renders, fuses and tracks metrics for poses a planner picks.
#[derive(Debug)]
pub struct EvalEnv<const G: usize = DEFAULT_G> {
    cfg: EnvConfig,
    budget: usize,
    schedule: HSchedule,
    placed: Option<Arc<PlacedScene<G>>>,
    grid: Box<VoxelGrid<G>>,
    metrics: Option<EpisodeMetrics>,
    recon: Option<EpisodeRecon>,
    history: Vec<CoverageFigures>,
    pose: Option<CameraPose>,
    frame: Image,
    metric_frame: Image,
    /// `Some(f)`: the planner's frame is the metric frame subsampled by `f`.
    derive: Option<u32>,
}

impl<const G: usize> EvalEnv<G> {
    /// An evaluation environment with `budget` views (at most [`EXACT_VIEWS`], for which
    /// the evaluation grid's occupancy is exact). Uses `cfg`'s cameras, fusion stride
    /// and floor margin.
    pub fn new(cfg: EnvConfig, budget: usize) -> Result<Self, EnvError> {
        cfg.validate()?;
        if budget == 0 {
            return Err(EnvError::Config("budget must be at least 1"));
        }
        if budget > EXACT_VIEWS {
            return Err(EnvError::Config(
                "budget above 60 views: the evaluation grid's hit rule is exact up to 60",
            ));
        }
        Ok(Self {
            cfg,
            budget,
            schedule: HSchedule::evaluation(budget),
            placed: None,
            grid: Box::new(VoxelGrid::new(hestia_core::SceneBox::default())),
            metrics: None,
            recon: None,
            history: Vec::new(),
            pose: None,
            frame: Image::default(),
            metric_frame: Image::default(),
            derive: subsample_factor(&cfg.eval_camera, &cfg.camera),
        })
    }

    /// Starts an episode on a placed object. Nothing is captured yet: call
    /// `capture(&env.start_pose()?)` for the first image.
    pub fn reset_eval(&mut self, placed: Arc<PlacedScene<G>>) {
        self.reset_with_schedule(placed, HSchedule::evaluation(self.budget));
    }

    /// [`Self::reset_eval`] with another H schedule (training varies it).
    pub fn reset_with_schedule(&mut self, placed: Arc<PlacedScene<G>>, schedule: HSchedule) {
        self.schedule = schedule;
        *self.grid = VoxelGrid::new(*placed.scene());
        self.metrics = Some(EpisodeMetrics::new(placed.truth()));
        self.recon = self
            .cfg
            .recon
            .map(|r| EpisodeRecon::new(&r, placed.truth()));
        self.placed = Some(placed);
        self.history.clear();
        self.pose = None;
    }

    fn placed(&self) -> Result<&Arc<PlacedScene<G>>, EnvError> {
        self.placed
            .as_ref()
            .ok_or(EnvError::Config("reset_eval before use"))
    }

    /// The protocol's first pose for the current object.
    pub fn start_pose(&self) -> Result<CameraPose, EnvError> {
        eval_start_pose(&self.placed()?.truth().base_centre())
    }

    /// Renders from `pose`, fuses the planner's frame and updates the metrics from the
    /// metric frame.
    pub fn capture(&mut self, pose: &CameraPose) -> Result<ViewStats, EnvError> {
        let placed = self.placed()?.clone();
        let t = Instant::now();
        let renderer = placed.renderer();
        renderer.render_into(&self.cfg.eval_camera, pose, &mut self.metric_frame)?;
        match self.derive {
            Some(f) => self.frame.subsample_from(&self.metric_frame, f),
            None => renderer.render_into(&self.cfg.camera, pose, &mut self.frame)?,
        }
        self.cfg
            .profile
            .degrade(&mut self.frame.depth, crate::profile::frame_seed(pose));
        let render_ms = ms(t);
        let t = Instant::now();
        let fusion = self.grid.fuse_depth(
            &self.cfg.camera,
            pose,
            &self.frame.depth_image(),
            self.cfg.fusion_stride,
        )?;
        let fusion_ms = ms(t);
        let t = Instant::now();
        let truth = placed.truth();
        let metrics = self
            .metrics
            .as_mut()
            .ok_or(EnvError::Config("reset_eval before use"))?;
        metrics.add_frame(truth, &self.metric_frame, &self.cfg.eval_camera, pose);
        let figures = metrics.figures(truth, &self.grid);
        let metrics_ms = ms(t);
        let t = Instant::now();
        if let Some(r) = self.recon.as_mut() {
            r.add_frame(&self.frame, &self.cfg.camera, pose);
        }
        let recon_ms = ms(t);
        self.history.push(figures);
        self.pose = Some(*pose);
        Ok(ViewStats {
            view: self.history.len(),
            fusion,
            coverage: truth.surface().coverage(&self.grid),
            figures,
            collided: truth.collides(&pose.position),
            cost: ViewCost {
                render_ms,
                fusion_ms,
                metrics_ms,
                recon_ms,
            },
        })
    }

    /// Evaluation cells a frame taken with `k` from `pose` would newly hit (a candidate's
    /// true gain; nothing is recorded). 0 before `reset_eval`.
    pub fn new_cells(&self, frame: &Image, k: &Intrinsics, pose: &CameraPose) -> usize {
        match (&self.metrics, &self.placed) {
            (Some(m), Some(p)) => m.new_cells(p.truth(), frame, k, pose),
            _ => 0,
        }
    }

    /// H for the next action.
    pub fn max_height(&self) -> f32 {
        self.schedule.max_height(self.views())
    }

    /// Flight limits for the next action (scene box, H of the schedule, floor margin).
    pub fn limits(&self) -> Result<FlightLimits, EnvError> {
        let scene = *self.placed()?.scene();
        Ok(FlightLimits::new(
            scene,
            self.max_height(),
            self.cfg.floor_margin,
        )?)
    }

    /// Voxels of clearance routes keep ([`EnvConfig::clearance_m`] on this grid).
    pub fn inflation(&self) -> usize {
        // Validated with the config: a finite clearance of at least 0.
        hestia_core::route::inflation_voxels(
            self.cfg.clearance_m,
            &self.grid.scene().voxel_size::<G>(),
        )
        .unwrap_or(1)
    }

    /// Checks the route through `points` (start first, scene frame) against the current
    /// object's mesh for a body of [`EnvConfig::vehicle_radius_m`]
    /// ([`crate::transit`]).
    pub fn check_transit(&self, points: &[Vec3]) -> Result<TransitCheck, EnvError> {
        Ok(crate::transit::check(
            self.placed()?.surface(),
            points,
            self.cfg.vehicle_radius_m,
        ))
    }

    /// Views captured so far.
    pub fn views(&self) -> usize {
        self.history.len()
    }

    /// The view budget.
    pub fn budget(&self) -> usize {
        self.budget
    }

    /// Whether the budget is used up.
    pub fn done(&self) -> bool {
        self.views() >= self.budget
    }

    /// The coverage figures after each view.
    pub fn history(&self) -> &[CoverageFigures] {
        &self.history
    }

    /// Chamfer distance of what was captured so far (a nearest-neighbour pass over
    /// both clouds: call it once per episode). `None` before any object point.
    pub fn chamfer(&self) -> Option<Chamfer> {
        let placed = self.placed.as_ref()?;
        self.metrics.as_ref()?.chamfer(placed.truth())
    }

    /// The reconstruction's score now (meshing and a nearest-point pass each way: call
    /// it at the checkpoints). `None` without a reconstruction ([`EnvConfig::recon`]).
    pub fn recon_score(&self) -> Option<ReconScore> {
        let placed = self.placed.as_ref()?;
        Some(self.recon.as_ref()?.score(placed.truth(), placed.surface()))
    }

    /// Writes the policy observation (same contract as training) for the current pose.
    pub fn observe(
        &self,
        grid: &mut [f32],
        pose: &mut [f32; POSE_LEN],
        image: &mut [f32],
    ) -> Result<(), EnvError> {
        let p = self
            .pose
            .ok_or(EnvError::Config("capture before observing"))?;
        write_observation(
            &self.cfg,
            &self.grid,
            &p,
            self.max_height(),
            &self.frame,
            grid,
            pose,
            image,
        )
    }

    /// The observed grid.
    pub fn grid(&self) -> &VoxelGrid<G> {
        &self.grid
    }

    /// Ground truth of the current object.
    pub fn truth(&self) -> Option<&GroundTruth<G>> {
        self.placed.as_ref().map(|p| p.truth())
    }

    /// The current placed object.
    pub fn placed_scene(&self) -> Option<&Arc<PlacedScene<G>>> {
        self.placed.as_ref()
    }

    /// The last pose captured.
    pub fn pose(&self) -> Option<CameraPose> {
        self.pose
    }

    /// The last frame the planner sees.
    pub fn frame(&self) -> &Image {
        &self.frame
    }

    /// The config.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
