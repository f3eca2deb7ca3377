//! What the trainers need from an environment: a batch of scenes stepped together, the
//! observation contract's tensors (candidate rows included), rewards, and the true gain
//! of every candidate for the listwise trainer.
//!
//! The simulator's environments are adapted to this trait in [`crate::sim_env`]; the
//! trainers depend only on this interface.

/// One observation, laid out by the core's observation contract (v2).
#[derive(Debug, Clone, PartialEq)]
pub struct Obs {
    /// Grid tensor `[10, G, G, G]` (`hestia_core::observation::write_grid_tensor`).
    pub grid: Vec<f32>,
    /// Image `[1, s, s]` (`hestia_core::observation::write_image`).
    pub image: Vec<f32>,
    /// Pose vector `M_t`.
    pub pose: [f32; 6],
    /// Candidate rows `[CANDIDATES, CANDIDATE_FEATURES]` (`planner::candidates`).
    pub candidates: Vec<f32>,
    /// Real candidates (the first rows; the rest is padding).
    pub valid: usize,
    /// Ground-truth look-at target in [0, 1]^3 (L_gt: the centroid of the surface left
    /// unseen), when anything is; the proposal net's supervision.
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
    /// Headline coverage after the step, in [0, 1] (of the episode that just ended when
    /// `done`).
    pub coverage: f32,
}

/// The ground truth's answer for one environment's current state.
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    /// True gain of each real candidate: evaluation cells its view would newly hit.
    pub gains: Vec<f32>,
}

/// A batch of environments stepped in lock-step.
pub trait VecEnv: Send {
    /// Number of environments.
    fn num_envs(&self) -> usize;
    /// Side of the square image in the observations.
    fn image_size(&self) -> usize;
    /// Starts fresh episodes everywhere and returns the first observations.
    fn reset(&mut self, seed: u64) -> Result<Vec<Obs>, String>;
    /// Flies one candidate per environment (an index below that observation's `valid`).
    fn step(&mut self, choices: &[usize]) -> Result<Vec<Step>, String>;
    /// The true gains of every environment's current candidates.
    fn labels(&mut self) -> Result<Vec<Label>, String>;
    /// Short description of the scenes, for the model's metadata.
    fn describe(&self) -> String;
}
