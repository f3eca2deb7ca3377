//! The simulator's evaluation environment as the trainers' [`VecEnv`].
//!
//! Each episode draws a fresh object and placement, so the training distribution covers
//! what the benchmark flies: the evaluation placements (the centre and the four corners,
//! random yaw) in a share of episodes, random training offsets in the others; the
//! evaluation start pose and H schedule in a share of episodes, the reference's random
//! start and a constant H in the others; every episode to its full view budget. Fusion
//! runs on the vehicle's camera (300 px by default). Candidates come from the core's
//! sampler, the one the vehicle runs. A candidate's label is its true gain: the
//! evaluation cells (the headline CR's) a render from it would newly hit.

use std::sync::Arc;

use hestia_core::action::point_to_lookat;
use hestia_core::observation::grid_tensor_len;
use hestia_core::planner::{CandidateSampler, CandidateSet, PlanContext};
use hestia_core::route::Reach;
use hestia_core::schedule::HSchedule;
use hestia_core::{CameraPose, DEFAULT_G, SceneBox};
use hestia_sim::dataset::MeshSource;
use hestia_sim::env::{EnvConfig, EvalEnv, PlacedScene, training_start};
use hestia_sim::mesh::{TriMesh, UpAxis};
use hestia_sim::placement::{Placement, place};
use hestia_sim::procedural::Kind;
use hestia_sim::render::{DepthRenderer as _, Image};
use hestia_sim::truth::TruthOptions;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::env::{Label, Obs, Step, VecEnv};

const G: usize = DEFAULT_G;

/// Procedural training sources: houses and objects alternating, seeds from `seed`.
pub fn procedural_sources(n: usize, seed: u64) -> Vec<MeshSource> {
    (0..n)
        .map(|i| MeshSource::Procedural {
            kind: if i % 2 == 0 {
                Kind::House
            } else {
                Kind::Object
            },
            seed: seed.wrapping_add(i as u64),
        })
        .collect()
}

/// Side of the label renders, pixels, by default. The shipped model was trained so: the
/// best candidate by a 200 px label gains 0.95 of the best by a 900 px one, by 100 px 0.89.
pub const DEFAULT_LABEL_SIZE: u32 = 200;

/// How episodes are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeMix {
    /// Views per episode (the first included).
    pub budget: usize,
    /// Share of episodes placed at one of the evaluation positions (else a random offset).
    pub eval_placement: f32,
    /// Share of episodes with the evaluation start pose and H schedule.
    pub eval_protocol: f32,
    /// Side of the label renders, pixels (the camera's field of view is kept).
    pub label_size: u32,
}

impl Default for EpisodeMix {
    fn default() -> Self {
        Self {
            budget: 30,
            eval_placement: 0.5,
            eval_protocol: 0.7,
            label_size: DEFAULT_LABEL_SIZE,
        }
    }
}

struct Slot {
    env: EvalEnv<G>,
    sampler: CandidateSampler<G>,
    set: Box<CandidateSet>,
    /// Where the vehicle can fly from its pose (its candidates are the reachable ones).
    reach: Box<Reach<G>>,
    rng: ChaCha8Rng,
    frame: Image,
}

/// The simulator's environments behind the trainers' interface.
pub struct SimTrainEnv {
    cfg: EnvConfig,
    mix: EpisodeMix,
    meshes: Arc<Vec<(String, TriMesh)>>,
    slots: Vec<Slot>,
    n: usize,
    description: String,
}

impl std::fmt::Debug for SimTrainEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimTrainEnv")
            .field("n", &self.n)
            .field("mix", &self.mix)
            .field("data", &self.description)
            .finish_non_exhaustive()
    }
}

impl SimTrainEnv {
    /// `n` environments drawing objects from `sources` (loaded once here).
    pub fn new(
        cfg: EnvConfig,
        mix: EpisodeMix,
        n: usize,
        sources: &[MeshSource],
        description: String,
    ) -> Result<Self, String> {
        if sources.is_empty() || n == 0 {
            return Err("no training scenes or no environments".into());
        }
        EvalEnv::<G>::new(cfg, mix.budget).map_err(|e| e.to_string())?;
        let meshes = sources
            .par_iter()
            .map(|s| {
                s.load()
                    .map(|m| (s.name(), m))
                    .map_err(|e| format!("{}: {e}", s.name()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            cfg,
            mix,
            meshes: Arc::new(meshes),
            slots: Vec::new(),
            n,
            description,
        })
    }

    fn label_camera(&self) -> hestia_core::Intrinsics {
        self.cfg
            .camera
            .scaled(self.mix.label_size, self.mix.label_size)
    }
}

/// Starts a fresh episode in `slot`: object, placement, start, schedule, first capture.
fn new_episode(
    slot: &mut Slot,
    meshes: &[(String, TriMesh)],
    mix: &EpisodeMix,
) -> Result<(), String> {
    let rng = &mut slot.rng;
    let (name, mesh) = &meshes[rng.random_range(0..meshes.len())];
    let mut p = if rng.random::<f32>() < mix.eval_placement {
        Placement::evaluation()[rng.random_range(0..5)]
    } else {
        Placement::random_training(rng, false)
    };
    p.yaw = rng.random_range(0.0..std::f32::consts::TAU);
    let placed = place(mesh, UpAxis::Z, &p);
    // Few truth points: training needs the evaluation grid, not the point CR.
    let opts = TruthOptions {
        points: 2_000,
        seed: rng.random(),
        ..TruthOptions::default()
    };
    let placed = Arc::new(
        PlacedScene::new(&placed, &SceneBox::default(), &opts)
            .map_err(|e| format!("{name}: {e}"))?,
    );
    let scene = *placed.scene();
    let (start, schedule) = if rng.random::<f32>() < mix.eval_protocol {
        (None, HSchedule::evaluation(mix.budget))
    } else {
        let start = training_start(rng, placed.truth(), &scene).map_err(|e| e.to_string())?;
        let h = scene.min.z + rng.random_range(6..=10) as f32;
        (Some(start), HSchedule::constant(h))
    };
    slot.env.reset_with_schedule(placed, schedule);
    let start = match start {
        Some(s) => s,
        None => slot.env.start_pose().map_err(|e| e.to_string())?,
    };
    slot.sampler.reset(rng.random());
    slot.env.capture(&start).map_err(|e| e.to_string())?;
    Ok(())
}

/// The observation of `slot`'s current state; samples its candidates. `None`: nothing
/// is flyable (the episode cannot go on).
fn observe(slot: &mut Slot, cfg: &EnvConfig) -> Result<Option<Obs>, String> {
    let env = &slot.env;
    let pose = env.pose().ok_or("no capture yet")?;
    let limits = env.limits().map_err(|e| e.to_string())?;
    slot.reach
        .compute(env.grid(), &limits, env.inflation(), &pose.position);
    let limits = hestia_core::planner::reachable_limits(env.grid(), &limits, &slot.reach);
    let ctx = PlanContext {
        grid: env.grid(),
        pose,
        limits,
        intrinsics: cfg.camera,
        views_taken: env.views(),
        budget: env.budget(),
        image: None,
        reach: &slot.reach,
    };
    if slot.sampler.sample(&ctx, &mut slot.set).is_err() {
        return Ok(None);
    }
    let il = cfg.image_width * cfg.image_height;
    let mut grid = vec![0.0; grid_tensor_len::<G>()];
    let mut pose_v = [0.0; 6];
    let mut image = vec![0.0; il];
    env.observe(&mut grid, &mut pose_v, &mut image)
        .map_err(|e| e.to_string())?;
    let truth = env.truth().ok_or("no truth")?;
    Ok(Some(Obs {
        grid,
        image,
        pose: pose_v,
        candidates: slot.set.flat().to_vec(),
        valid: slot.set.views.len(),
        gt_look_at: truth
            .surface()
            .unseen_centroid(env.grid())
            .map(|p| point_to_lookat(env.grid().scene(), &p)),
    }))
}

/// Episodes until one has something to fly.
fn fresh(
    slot: &mut Slot,
    meshes: &[(String, TriMesh)],
    mix: &EpisodeMix,
    cfg: &EnvConfig,
) -> Result<Obs, String> {
    for _ in 0..8 {
        new_episode(slot, meshes, mix)?;
        if let Some(o) = observe(slot, cfg)? {
            return Ok(o);
        }
    }
    Err("eight episodes in a row had no flyable candidate".into())
}

fn coverage(env: &EvalEnv<G>) -> f32 {
    env.history()
        .last()
        .and_then(|f| f.cr)
        .map_or(0.0, |cr| cr / 100.0)
}

impl VecEnv for SimTrainEnv {
    fn num_envs(&self) -> usize {
        self.n
    }

    fn image_size(&self) -> usize {
        self.cfg.image_width
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<Obs>, String> {
        let (cfg, budget) = (self.cfg, self.mix.budget);
        self.slots = (0..self.n)
            .map(|i| {
                Ok(Slot {
                    env: EvalEnv::new(cfg, budget).map_err(|e| e.to_string())?,
                    sampler: CandidateSampler::new(0),
                    set: Box::default(),
                    reach: Box::new(Reach::new(hestia_core::SceneBox::default())),
                    rng: ChaCha8Rng::seed_from_u64(
                        seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                    ),
                    frame: Image::default(),
                })
            })
            .collect::<Result<_, String>>()?;
        let (meshes, mix) = (self.meshes.clone(), self.mix);
        self.slots
            .par_iter_mut()
            .map(|s| fresh(s, &meshes, &mix, &cfg))
            .collect()
    }

    fn step(&mut self, choices: &[usize]) -> Result<Vec<Step>, String> {
        if choices.len() != self.slots.len() {
            return Err(format!(
                "{} choices for {} environments",
                choices.len(),
                self.slots.len()
            ));
        }
        let (meshes, mix, cfg) = (self.meshes.clone(), self.mix, self.cfg);
        self.slots
            .par_iter_mut()
            .zip(choices)
            .map(|(slot, &i)| {
                let vp = *slot
                    .set
                    .views
                    .get(i)
                    .ok_or_else(|| format!("candidate {i} of {}", slot.set.views.len()))?;
                let pose = vp.pose().map_err(|e| e.to_string())?;
                let before = coverage(&slot.env);
                slot.env.capture(&pose).map_err(|e| e.to_string())?;
                let after = coverage(&slot.env);
                // The close-greedy reward on the headline CR (in tenths of the object).
                let reward = 10.0 * (after - before);
                let next = if slot.env.done() {
                    None
                } else {
                    observe(slot, &cfg)?
                };
                let (obs, done) = match next {
                    Some(o) => (o, false),
                    None => (fresh(slot, &meshes, &mix, &cfg)?, true),
                };
                Ok(Step {
                    obs,
                    reward,
                    done,
                    coverage: after,
                })
            })
            .collect()
    }

    fn labels(&mut self) -> Result<Vec<Label>, String> {
        let k = self.label_camera();
        self.slots
            .par_iter_mut()
            .map(|slot| {
                let placed = slot.env.placed_scene().ok_or("no scene")?.clone();
                let mut gains = Vec::with_capacity(slot.set.views.len());
                for vp in &slot.set.views {
                    let pose: CameraPose = vp.pose().map_err(|e| e.to_string())?;
                    placed
                        .renderer()
                        .render_into(&k, &pose, &mut slot.frame)
                        .map_err(|e| e.to_string())?;
                    gains.push(slot.env.new_cells(&slot.frame, &k, &pose) as f32);
                }
                Ok(Label { gains })
            })
            .collect()
    }

    fn describe(&self) -> String {
        self.description.clone()
    }
}
