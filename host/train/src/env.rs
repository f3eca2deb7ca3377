//! What the trainers need from an environment: a batch of scenes stepped together, the
//! observation contract's tensors, rewards, and the expert labels for distillation.
//!
//! The simulator's vectorised environment is adapted to this trait in [`crate::sim_env`];
//! the trainers depend only on this interface.

/// One observation, laid out by the core's observation contract.
#[derive(Debug, Clone, PartialEq)]
pub struct Obs {
    /// Grid tensor `[10, G, G, G]` (`hestia_core::observation::write_grid_tensor`).
    pub grid: Vec<f32>,
    /// Image `[1, s, s]` (`hestia_core::observation::write_image`).
    pub image: Vec<f32>,
    /// Pose vector `M_t`.
    pub pose: [f32; 6],
    /// Ground-truth look-at target in [0, 1]^3 (the unseen-face-weighted centroid), when
    /// anything is left unseen; the proposal net's supervision.
    pub gt_look_at: Option<[f32; 3]>,
}

/// One environment's transition.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Next observation (after an automatic reset when `done`).
    pub obs: Obs,
    /// Reward of the transition.
    pub reward: f32,
    /// Whether the episode ended with this step.
    pub done: bool,
    /// The executed position as an action in [-1, 1]^3 (after snapping).
    pub snapped_action: [f32; 3],
    /// Face coverage after the step (of the episode that just ended when `done`).
    pub coverage: f32,
}

/// The expert's choice for one environment's current state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Label {
    /// Position action in [-1, 1]^3 (`action::position_to_action` of the oracle position).
    pub action: [f32; 3],
    /// Look-at in [0, 1]^3 (`action::point_to_lookat` of the oracle's look-at point).
    pub look_at: [f32; 3],
}

/// A batch of environments stepped in lock-step.
pub trait VecEnv {
    /// Number of environments.
    fn num_envs(&self) -> usize;
    /// Side of the square image in the observations.
    fn image_size(&self) -> usize;
    /// Starts fresh episodes everywhere and returns the first observations.
    fn reset(&mut self, seed: u64) -> Result<Vec<Obs>, String>;
    /// Applies one `(look_at in [0,1]^3, position action in [-1,1]^3)` per environment.
    fn step(&mut self, actions: &[([f32; 3], [f32; 3])]) -> Result<Vec<Step>, String>;
    /// The expert's labels for every environment's current state.
    fn labels(&mut self) -> Result<Vec<Label>, String>;
    /// Short description of the scenes, for the model's metadata.
    fn describe(&self) -> String;
}
