//! The Hestia MDP (training environment), the evaluation protocol and the vectorised
//! form.
//!
//! One step: the position action (raw, in `[-1, 1]^3`) is mapped onto the scene by the
//! core and snapped to the nearest collision-free point of the grid the policy saw
//! (`nearest_collision_free`; when nothing is flyable the vehicle stays where it is and
//! the step is penalised); the camera looks at the look-at output (`[0, 1]^3`) via
//! `CameraPose::look_at`; when the snapped position is inside the ground-truth collision
//! set nothing is fused; otherwise the frame is rendered and fused. Reward:
//! `0.3 * face_cr_gain * [no collision] - 0.01 * [collision or no face gain or raw target
//! not free in the grid the policy saw or raw z above H or no flyable point]`.
//! An episode ends at 50 images (the first one included) or face CR >= 0.9.
//!
//! Training start (reference notes §1): integer x, y in [-9, 9] and z in [1, 6] (scene
//! frame), rejected within 5.5 m of the object's base centre or inside the collision
//! set, looking at the base centre. H is fixed per episode: `randint(z0, 10)`, replaced
//! with probability 0.9 by `randint(9, 10)` (both inclusive here; the notes do not say
//! which `randint`, and inclusive keeps H = 10 reachable).

pub mod cache;
pub mod protocol;
pub mod vec;

use std::sync::Arc;

use hestia_core::action::{ActionError, action_to_position, lookat_to_point};
use hestia_core::camera::PoseError;
use hestia_core::coverage::Coverage;
use hestia_core::fusion::{FusionError, FusionStats};
use hestia_core::limits::{FlightLimits, LimitsError};
use hestia_core::observation::{ObservationBuffers, ObservationError, POSE_LEN, grid_tensor_len};
use hestia_core::planner::ImageView;
use hestia_core::schedule::HSchedule;
use hestia_core::snap::nearest_collision_free;
use hestia_core::{CameraPose, DEFAULT_G, Intrinsics, SceneBox, Vec3, VoxelGrid};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use crate::mesh::TriMesh;
use crate::profile::{CameraProfile, frame_seed};
use crate::render::{DepthRenderer as _, Image, RenderError, Renderer};
use crate::surface::Surface;
use crate::truth::{GroundTruth, TruthError, TruthOptions};

pub use cache::{SceneCache, SceneKey};
pub use protocol::{EvalEnv, ViewCost, ViewStats, eval_start_pose};
pub use vec::{SceneSource, VecEnv};

/// Why the environment refused a call.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum EnvError {
    /// A configuration value is out of range.
    #[error("bad environment config: {0}")]
    Config(&'static str),
    /// The action holds NaN or infinity.
    #[error("action: {0}")]
    Action(#[from] ActionError),
    /// A pose could not be built.
    #[error("pose: {0}")]
    Pose(#[from] PoseError),
    /// Rendering failed.
    #[error("render: {0}")]
    Render(#[from] RenderError),
    /// Fusion failed.
    #[error("fusion: {0}")]
    Fusion(#[from] FusionError),
    /// The flight limits are invalid.
    #[error("flight limits: {0}")]
    Limits(#[from] LimitsError),
    /// An observation buffer has the wrong size.
    #[error("observation: {0}")]
    Observation(#[from] ObservationError),
    /// `step` after the episode ended (call `reset`).
    #[error("the episode is over; reset first")]
    EpisodeOver,
}

/// One placed object with everything built once per placement: renderer, ground truth
/// and the surface transits are checked against. Share it (`Arc`) between episodes and
/// environments.
#[derive(Debug)]
pub struct PlacedScene<const G: usize = DEFAULT_G> {
    scene: SceneBox,
    renderer: Renderer,
    truth: GroundTruth<G>,
    surface: Surface,
}

impl<const G: usize> PlacedScene<G> {
    /// Builds the renderer, the ground truth and the surface of a placed (world-frame)
    /// mesh.
    pub fn new(mesh: &TriMesh, scene: &SceneBox, opts: &TruthOptions) -> Result<Self, TruthError> {
        let truth = GroundTruth::build(mesh, scene, opts)?;
        Ok(Self {
            scene: *scene,
            renderer: Renderer::new(mesh, scene),
            truth,
            surface: Surface::new(mesh, scene.min.z)?,
        })
    }

    /// The object's surface, ground left out, that transits are checked against
    /// ([`crate::transit`]).
    pub fn surface(&self) -> &Surface {
        &self.surface
    }

    /// The scene box.
    pub fn scene(&self) -> &SceneBox {
        &self.scene
    }

    /// The renderer of this object.
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// The ground truth of this object.
    pub fn truth(&self) -> &GroundTruth<G> {
        &self.truth
    }
}

/// Environment settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvConfig {
    /// The planner's camera: its depth is fused, its image observed. Default: the
    /// paper's 300 x 300.
    pub camera: Intrinsics,
    /// The evaluation's metric camera (benchmark metrics only; no planner sees it).
    /// Default: the reference's 900 x 900, fx = 517.5, range 0.01..60 m.
    pub eval_camera: Intrinsics,
    /// Width of the observation image (resized from the camera image).
    pub image_width: usize,
    /// Height of the observation image.
    pub image_height: usize,
    /// Fusion visits every `fusion_stride`-th pixel in both directions.
    pub fusion_stride: u32,
    /// Images per episode, the first included.
    pub max_images: usize,
    /// The episode ends once face CR reaches this.
    pub done_face_cr: f32,
    /// Lowest flyable height (world z).
    pub floor_margin: f32,
    /// Highest H drawn in training (world z).
    pub train_max_height: f32,
    /// Reward per unit of face-CR gain.
    pub gain_weight: f32,
    /// Penalty of a bad step.
    pub penalty: f32,
    /// What routes keep between the vehicle's centre and anything not seen free: its
    /// body radius and a margin (metres; rounded up to whole voxels, at least one).
    pub clearance_m: f32,
    /// The vehicle's body radius (m): the evaluation counts a transit whose route comes
    /// closer than this to the object's surface as a crash.
    pub vehicle_radius_m: f32,
    /// The evaluation's reconstruction (a TSDF of the planner's frames, scored against
    /// the truth mesh, [`crate::recon`]); `None`: none (training, the default).
    pub recon: Option<crate::recon::ReconConfig>,
    /// The simulated camera whose errors the planner's frames carry (`camera` is its
    /// intrinsics: [`EnvConfig::with_camera`]); the metric frames stay exact.
    pub profile: CameraProfile,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            camera: Intrinsics::default(),
            eval_camera: Intrinsics {
                min_range: 0.01,
                ..Intrinsics::default().scaled(900, 900)
            },
            image_width: 300,
            image_height: 300,
            fusion_stride: 1,
            max_images: 50,
            done_face_cr: 0.9,
            floor_margin: 0.0,
            train_max_height: 10.0,
            gain_weight: 0.3,
            penalty: 0.01,
            clearance_m: hestia_core::route::DEFAULT_VEHICLE_RADIUS_M
                + hestia_core::route::DEFAULT_CLEARANCE_MARGIN_M,
            vehicle_radius_m: hestia_core::route::DEFAULT_VEHICLE_RADIUS_M,
            recon: None,
            profile: CameraProfile::Paper,
        }
    }
}

impl EnvConfig {
    /// This config with the planner's frames taken by `profile`'s camera.
    pub fn with_camera(self, profile: CameraProfile) -> Self {
        Self {
            camera: profile.intrinsics(),
            profile,
            ..self
        }
    }

    /// A config rendering at `render` pixels square and observing `image` pixels square;
    /// the metric camera is the planner's (cheap, for tests and training).
    pub fn with_sizes(render: u32, image: usize) -> Self {
        let d = Self::default();
        let camera = d.camera.scaled(render, render);
        Self {
            camera,
            eval_camera: camera,
            image_width: image,
            image_height: image,
            ..d
        }
    }

    fn validate(&self) -> Result<(), EnvError> {
        self.camera
            .validate()
            .map_err(|_| EnvError::Config("camera intrinsics are invalid"))?;
        self.eval_camera
            .validate()
            .map_err(|_| EnvError::Config("metric camera intrinsics are invalid"))?;
        if self.image_width == 0 || self.image_height == 0 {
            return Err(EnvError::Config("observation image must be non-empty"));
        }
        if self.fusion_stride == 0 {
            return Err(EnvError::Config("fusion stride must be at least 1"));
        }
        if self.max_images == 0 {
            return Err(EnvError::Config("max_images must be at least 1"));
        }
        let finite = [
            self.done_face_cr,
            self.floor_margin,
            self.train_max_height,
            self.gain_weight,
            self.penalty,
        ];
        if !finite.iter().all(|v| v.is_finite()) {
            return Err(EnvError::Config("config values must be finite"));
        }
        if !(self.clearance_m.is_finite() && self.clearance_m >= 0.0) {
            return Err(EnvError::Config(
                "route clearance must be finite and at least 0 m",
            ));
        }
        if !(self.vehicle_radius_m.is_finite() && self.vehicle_radius_m >= 0.0) {
            return Err(EnvError::Config(
                "vehicle radius must be finite and at least 0 m",
            ));
        }
        if self.recon.is_some_and(|r| !r.is_valid()) {
            return Err(EnvError::Config(
                "reconstruction voxel must be at least 5 mm and its truncation at least one voxel",
            ));
        }
        Ok(())
    }
}

/// A policy action: look-at in `[0, 1]^3` and raw position in `[-1, 1]^3` (clipped).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Action {
    /// Look-at output.
    pub lookat: [f32; 3],
    /// Raw position output.
    pub position: [f32; 3],
}

/// What happened in one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// The raw target in the world frame (before snapping).
    pub raw_target: Vec3,
    /// The camera position taken (snapped target, or the old position when snapping failed).
    pub position: Vec3,
    /// The look-at point in the world frame.
    pub lookat: Vec3,
    /// No flyable point existed: the vehicle stayed.
    pub snap_failed: bool,
    /// The position is in the ground-truth collision set: nothing was fused.
    pub collision: bool,
    /// The raw target's voxel was not free (p >= 0.5 or outside) in the grid the policy saw.
    pub not_free: bool,
    /// The raw target was above H.
    pub above_height: bool,
    /// Face-CR gain of this step (fraction).
    pub face_gain: f32,
    /// The core's counts after the step.
    pub coverage: Coverage,
    /// Fusion statistics, when the frame was fused.
    pub fusion: Option<FusionStats>,
}

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Reward of the step.
    pub reward: f32,
    /// The episode ended (50 images or face CR reached).
    pub done: bool,
    /// Details.
    pub info: StepInfo,
}

/// An observation, owned (see [`HestiaEnv::observe`] for writing into batch buffers).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Grid tensor `[10, G, G, G]`.
    pub grid: Vec<f32>,
    /// Pose vector `M_t`.
    pub pose: [f32; POSE_LEN],
    /// Image `[1, h, w]`.
    pub image: Vec<f32>,
}

/// Writes the core's observation of `grid`, `pose`, `h` and `frame` into the buffers.
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_observation<const G: usize>(
    cfg: &EnvConfig,
    grid: &VoxelGrid<G>,
    pose: &CameraPose,
    h: f32,
    frame: &Image,
    grid_out: &mut [f32],
    pose_out: &mut [f32; POSE_LEN],
    image_out: &mut [f32],
) -> Result<(), EnvError> {
    let gray = ImageView {
        width: frame.width as usize,
        height: frame.height as usize,
        data: &frame.gray,
    };
    let out = ObservationBuffers {
        grid: grid_out,
        pose: pose_out,
        image: image_out,
        image_width: cfg.image_width,
        image_height: cfg.image_height,
    };
    hestia_core::observation::write_observation(grid, pose, h, &cfg.camera, Some(gray), out)?;
    Ok(())
}

/// The Hestia training environment over one placed object at a time.
#[derive(Debug)]
pub struct HestiaEnv<const G: usize = DEFAULT_G> {
    cfg: EnvConfig,
    placed: Arc<PlacedScene<G>>,
    grid: Box<VoxelGrid<G>>,
    pose: CameraPose,
    schedule: HSchedule,
    images: usize,
    coverage: Coverage,
    frame: Image,
    rng: ChaCha8Rng,
    done: bool,
}

impl<const G: usize> HestiaEnv<G> {
    /// An environment seeded with `seed`, reset on `placed` (training start and H).
    pub fn new(cfg: EnvConfig, placed: Arc<PlacedScene<G>>, seed: u64) -> Result<Self, EnvError> {
        cfg.validate()?;
        let scene = *placed.scene();
        let pose = protocol::eval_start_pose(&placed.truth().base_centre())?;
        let mut env = Self {
            cfg,
            placed,
            grid: Box::new(VoxelGrid::new(scene)),
            pose,
            schedule: HSchedule::constant(cfg.train_max_height),
            images: 0,
            coverage: Coverage::default(),
            frame: Image::default(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            done: false,
        };
        let p = env.placed.clone();
        env.reset(p)?;
        Ok(env)
    }

    /// Starts a training episode on `placed`: start pose and H drawn from the env's RNG,
    /// first image captured and fused.
    pub fn reset(&mut self, placed: Arc<PlacedScene<G>>) -> Result<(), EnvError> {
        let start = training_start(&mut self.rng, placed.truth(), placed.scene())?;
        let z0 = (start.position.z - placed.scene().min.z).round() as i32;
        let top = self.cfg.train_max_height.round() as i32;
        let mut h = self.rng.random_range(z0.min(top)..=top);
        if self.rng.random::<f32>() < 0.9 {
            h = self.rng.random_range((top - 1)..=top);
        }
        let h = h as f32 + placed.scene().min.z;
        self.reset_with(placed, start, HSchedule::constant(h))
    }

    /// Starts an episode from an explicit pose and H schedule (tests, curricula; the
    /// evaluation's is `HSchedule::evaluation`).
    pub fn reset_with(
        &mut self,
        placed: Arc<PlacedScene<G>>,
        start: CameraPose,
        schedule: HSchedule,
    ) -> Result<(), EnvError> {
        *self.grid = VoxelGrid::new(*placed.scene());
        self.placed = placed;
        self.pose = start;
        self.schedule = schedule;
        self.images = 0;
        self.done = false;
        self.capture()?;
        self.images = 1;
        self.coverage = self.placed.truth().surface().coverage(&self.grid);
        self.done = self.finished();
        Ok(())
    }

    fn capture(&mut self) -> Result<FusionStats, EnvError> {
        self.placed
            .renderer()
            .render_into(&self.cfg.camera, &self.pose, &mut self.frame)?;
        self.cfg
            .profile
            .degrade(&mut self.frame.depth, frame_seed(&self.pose));
        let depth = self.frame.depth_image();
        Ok(self
            .grid
            .fuse_depth(&self.cfg.camera, &self.pose, &depth, self.cfg.fusion_stride)?)
    }

    fn finished(&self) -> bool {
        self.images >= self.cfg.max_images || self.coverage.face_ratio() >= self.cfg.done_face_cr
    }

    /// The flight limits of the current episode (scene box, H, floor margin).
    pub fn limits(&self) -> Result<FlightLimits, EnvError> {
        Ok(FlightLimits::new(
            *self.placed.scene(),
            self.max_height(),
            self.cfg.floor_margin,
        )?)
    }

    /// One MDP step (see the module doc).
    pub fn step(&mut self, a: &Action) -> Result<Step, EnvError> {
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        let scene = *self.placed.scene();
        let raw = action_to_position(&scene, &a.position)?;
        let lookat = lookat_to_point(&scene, &a.lookat)?;
        let limits = self.limits()?;
        let not_free = scene
            .voxel_of::<G>(&raw)
            .is_none_or(|v| self.grid.probability(v) >= 0.5);
        let above_height = raw.z > self.max_height();
        let snapped = nearest_collision_free(&self.grid, &limits, &raw);
        let snap_failed = snapped.is_none();
        let position = snapped.unwrap_or(self.pose.position);
        self.pose = CameraPose::look_at(position, lookat)?;
        let collision = self.placed.truth().collides(&position);

        let before = self.coverage;
        let fusion = if collision {
            // The camera still sees (the observation image), but nothing is fused.
            self.placed
                .renderer()
                .render_into(&self.cfg.camera, &self.pose, &mut self.frame)?;
            None
        } else {
            Some(self.capture()?)
        };
        self.images += 1;
        self.coverage = self.placed.truth().surface().coverage(&self.grid);
        let face_gain = self.coverage.face_ratio() - before.face_ratio();
        let no_gain = self.coverage.faces_seen == before.faces_seen;
        let bad = collision || no_gain || not_free || above_height || snap_failed;
        let reward = self.cfg.gain_weight * face_gain * f32::from(u8::from(!collision))
            - self.cfg.penalty * f32::from(u8::from(bad));
        self.done = self.finished();
        Ok(Step {
            reward,
            done: self.done,
            info: StepInfo {
                raw_target: raw,
                position,
                lookat,
                snap_failed,
                collision,
                not_free,
                above_height,
                face_gain,
                coverage: self.coverage,
                fusion,
            },
        })
    }

    /// Writes the observation into caller buffers: grid `[10, G, G, G]`
    /// (`grid_tensor_len::<G>()`), pose `[6]`, image `image_width * image_height`.
    pub fn observe(
        &self,
        grid: &mut [f32],
        pose: &mut [f32; POSE_LEN],
        image: &mut [f32],
    ) -> Result<(), EnvError> {
        write_observation(
            &self.cfg,
            &self.grid,
            &self.pose,
            self.max_height(),
            &self.frame,
            grid,
            pose,
            image,
        )
    }

    /// The observation, allocated.
    pub fn observation(&self) -> Result<Observation, EnvError> {
        let mut o = Observation {
            grid: vec![0.0; grid_tensor_len::<G>()],
            pose: [0.0; POSE_LEN],
            image: vec![0.0; self.cfg.image_width * self.cfg.image_height],
        };
        self.observe(&mut o.grid, &mut o.pose, &mut o.image)?;
        Ok(o)
    }

    /// The config.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// Ground truth of the current object (privileged).
    pub fn truth(&self) -> &GroundTruth<G> {
        self.placed.truth()
    }

    /// The current camera pose.
    pub fn pose(&self) -> &CameraPose {
        &self.pose
    }

    /// H for the next action (world z).
    pub fn max_height(&self) -> f32 {
        self.schedule.max_height(self.images)
    }

    /// The core's coverage counts now.
    pub fn coverage(&self) -> Coverage {
        self.coverage
    }

    /// Images taken in this episode (the first included).
    pub fn images(&self) -> usize {
        self.images
    }

    /// The env's RNG (scene sources draw from it so that runs are reproducible).
    pub fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }
}

/// The reference's training start pose (see the module doc); falls back to the
/// evaluation start when no sample is accepted in 1000 draws.
/// A training start pose: a random free point 5.5 m or more from the object's base,
/// looking at it (the reference's training start).
pub fn training_start<const G: usize>(
    rng: &mut ChaCha8Rng,
    truth: &GroundTruth<G>,
    scene: &SceneBox,
) -> Result<CameraPose, EnvError> {
    let base = truth.base_centre();
    let target = Vec3::new(base.x, base.y, scene.min.z);
    let c = scene.centre();
    for _ in 0..1000 {
        let p = Vec3::new(
            c.x + rng.random_range(-9..=9) as f32,
            c.y + rng.random_range(-9..=9) as f32,
            scene.min.z + rng.random_range(1..=6) as f32,
        );
        if (p - target).norm() < 5.5 || truth.collides(&p) || !scene.contains(&p) {
            continue;
        }
        return Ok(CameraPose::look_at(p, target)?);
    }
    protocol::eval_start_pose(&base)
}

#[cfg(test)]
mod tests;
