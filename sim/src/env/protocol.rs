//! The evaluation protocol (reference notes §7) and the evaluation environment.
//!
//! The first image is taken from (0, -9, 6) looking at the object's base centre
//! (tx, ty, 0). The planner then picks each next view; H follows the 10 / 5 / 2
//! schedule: the action chosen after image `i` (0-based) uses H = 10 for `i <= 20`,
//! 5 for `21..=25` and 2 after, for the 30-view budget. For another budget `B` the
//! thresholds scale proportionally: H = 10 while `30 i <= 20 B`, 5 while
//! `30 i <= 25 B`, then 2. No collision check stops the camera at evaluation (as in
//! the reference); [`FrameStats::collided`] reports it.
//!
//! An episode runner drives [`EvalEnv`]: `reset_eval`, `capture(start)`, then for each
//! view: ask the planner (with `grid()`, `limits()`), `capture(pose)`; finally `metrics()`.

use std::sync::Arc;

use hestia_core::coverage::Coverage;
use hestia_core::fusion::FusionStats;
use hestia_core::observation::POSE_LEN;
use hestia_core::snap::FlightLimits;
use hestia_core::{CameraPose, DEFAULT_G, Vec3, VoxelGrid};

use super::{EnvConfig, EnvError, PlacedScene, write_observation};
use crate::metrics::{self, Metrics, OBSERVED_CAP, ObservedCloud, PointCoverage};
use crate::render::{DepthRenderer as _, Frame};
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

/// H (world z, metres) for the action chosen after image `index` (0-based) in an
/// episode of `budget` views (see the module doc).
pub fn eval_max_height(index: usize, budget: usize) -> f32 {
    if index * EVAL_VIEWS <= 20 * budget {
        10.0
    } else if index * EVAL_VIEWS <= 25 * budget {
        5.0
    } else {
        2.0
    }
}

/// What one captured view did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameStats {
    /// 1-based number of this view.
    pub view: usize,
    /// The core's fusion statistics.
    pub fusion: FusionStats,
    /// The core's coverage counts after the view.
    pub coverage: Coverage,
    /// Voxel CR after the view (fraction).
    pub voxel_cr: f32,
    /// Face CR after the view (fraction).
    pub face_cr: f32,
    /// The pose was inside the ground-truth collision set (reported, not enforced).
    pub collided: bool,
}

/// The evaluation environment: renders, fuses and tracks metrics for poses a planner picks.
#[derive(Debug)]
pub struct EvalEnv<const G: usize = DEFAULT_G> {
    cfg: EnvConfig,
    budget: usize,
    seed: u64,
    placed: Option<Arc<PlacedScene<G>>>,
    grid: Box<VoxelGrid<G>>,
    cloud: ObservedCloud,
    points: PointCoverage,
    voxel_history: Vec<f32>,
    face_history: Vec<f32>,
    pose: Option<CameraPose>,
    frame: Frame,
}

impl<const G: usize> EvalEnv<G> {
    /// An evaluation environment with `budget` views; `seed` seeds the observed-cloud
    /// subsampling. Uses `cfg`'s camera, fusion stride and floor margin.
    pub fn new(cfg: EnvConfig, budget: usize, seed: u64) -> Result<Self, EnvError> {
        cfg.validate()?;
        if budget == 0 {
            return Err(EnvError::Config("budget must be at least 1"));
        }
        Ok(Self {
            cfg,
            budget,
            seed,
            placed: None,
            grid: Box::new(VoxelGrid::new(hestia_core::SceneBox::default())),
            cloud: ObservedCloud::new(OBSERVED_CAP, seed),
            points: PointCoverage::default(),
            voxel_history: Vec::new(),
            face_history: Vec::new(),
            pose: None,
            frame: Frame::default(),
        })
    }

    /// Starts an episode on a placed object. Nothing is captured yet: call
    /// `capture(&env.start_pose()?)` for the first image.
    pub fn reset_eval(&mut self, placed: Arc<PlacedScene<G>>) {
        *self.grid = VoxelGrid::new(*placed.scene());
        self.placed = Some(placed);
        self.cloud.reset(self.seed);
        self.points = PointCoverage::new(placed_points(&self.placed));
        self.voxel_history.clear();
        self.face_history.clear();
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

    /// Renders from `pose`, fuses, collects object points and updates the metrics.
    pub fn capture(&mut self, pose: &CameraPose) -> Result<FrameStats, EnvError> {
        let placed = self.placed()?.clone();
        placed
            .renderer()
            .render_into(&self.cfg.camera, pose, &mut self.frame)?;
        let fusion = self.grid.fuse_depth(
            &self.cfg.camera,
            pose,
            &self.frame.depth_image(),
            self.cfg.fusion_stride,
        )?;
        let tree = placed.truth().points_tree();
        for p in metrics::object_points(&self.frame, &self.cfg.camera, pose, 1) {
            self.cloud.push(p);
            self.points.add(tree, &p);
        }
        let coverage = placed.truth().surface().coverage(&self.grid);
        self.voxel_history.push(coverage.voxel_ratio());
        self.face_history.push(coverage.face_ratio());
        self.pose = Some(*pose);
        Ok(FrameStats {
            view: self.voxel_history.len(),
            fusion,
            coverage,
            voxel_cr: coverage.voxel_ratio(),
            face_cr: coverage.face_ratio(),
            collided: placed.truth().collides(&pose.position),
        })
    }

    /// H for the next action.
    pub fn max_height(&self) -> f32 {
        eval_max_height(self.views().saturating_sub(1), self.budget)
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

    /// Views captured so far.
    pub fn views(&self) -> usize {
        self.voxel_history.len()
    }

    /// The view budget.
    pub fn budget(&self) -> usize {
        self.budget
    }

    /// Whether the budget is used up.
    pub fn done(&self) -> bool {
        self.views() >= self.budget
    }

    /// The core's coverage counts now (zeros before `reset_eval`).
    pub fn coverage(&self) -> Coverage {
        self.placed
            .as_ref()
            .map(|p| p.truth().surface().coverage(&self.grid))
            .unwrap_or_default()
    }

    /// Voxel CR after each view (fractions).
    pub fn voxel_cr_history(&self) -> &[f32] {
        &self.voxel_history
    }

    /// Face CR after each view (fractions).
    pub fn face_cr_history(&self) -> &[f32] {
        &self.face_history
    }

    /// Point CR now (fraction), over every object point observed so far; cheap.
    pub fn point_cr(&self) -> f32 {
        self.points.ratio()
    }

    /// All metrics now (CD costs a nearest-neighbour pass: tens of ms).
    pub fn metrics(&self) -> Result<Metrics, EnvError> {
        let obs = metrics::KdTree::new(self.cloud.points());
        Ok(metrics::compute_with(
            self.placed()?.truth(),
            &self.grid,
            &obs,
            self.points.ratio(),
            &self.voxel_history,
        ))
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

    /// The last frame.
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// The observed object points kept for CD.
    pub fn cloud(&self) -> &ObservedCloud {
        &self.cloud
    }

    /// The config.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }
}

fn placed_points<const G: usize>(placed: &Option<Arc<PlacedScene<G>>>) -> usize {
    placed.as_ref().map_or(0, |p| p.truth().points_tree().len())
}
