//! The simulator's vectorised environment as the trainers' [`VecEnv`], with the
//! `oracle` planner as the expert and the ground-truth unseen centroid as the look-at
//! target. Scenes: a pool of procedural houses and objects (default) or a mesh list,
//! each placed at a random training offset and yaw, built once and shared.

use std::sync::Arc;

use hestia_core::action::{point_to_lookat, position_to_action};
use hestia_core::observation::grid_tensor_len;
use hestia_core::planner::{PlanContext, Planner};
use hestia_core::{DEFAULT_G, SceneBox};
use hestia_sim::dataset::MeshSource;
use hestia_sim::env::{Action, EnvConfig, HestiaEnv, PlacedScene, SceneSource, VecEnv as SimVec};
use hestia_sim::oracle::{Oracle, OracleConfig};
use hestia_sim::placement::{Placement, place};
use hestia_sim::procedural::Kind;
use hestia_sim::truth::TruthOptions;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::env::{Label, Obs, Step, VecEnv};

const G: usize = DEFAULT_G;

/// Builds `n` placed scenes from `sources` (cycled), each at a random training placement.
pub fn scene_pool(
    sources: &[MeshSource],
    n: usize,
    seed: u64,
) -> Result<Vec<Arc<PlacedScene<G>>>, String> {
    if sources.is_empty() || n == 0 {
        return Err("no training scenes".into());
    }
    (0..n)
        .into_par_iter()
        .map(|i| {
            let src = &sources[i % sources.len()];
            let mesh = src.load().map_err(|e| format!("{}: {e}", src.name()))?;
            let mut rng =
                ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let placed = place(
                &mesh,
                hestia_sim::mesh::UpAxis::Z,
                &Placement::random_training(&mut rng, true),
            );
            // Few GT points: training never computes the Chamfer distance.
            let opts = TruthOptions {
                points: 2_000,
                ..TruthOptions::default()
            };
            PlacedScene::new(&placed, &SceneBox::default(), &opts)
                .map(Arc::new)
                .map_err(|e| format!("{}: {e}", src.name()))
        })
        .collect()
}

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

struct Pool(Vec<Arc<PlacedScene<G>>>);

impl SceneSource<G> for Pool {
    fn draw(&self, rng: &mut ChaCha8Rng) -> Arc<PlacedScene<G>> {
        self.0[rng.random_range(0..self.0.len())].clone()
    }
}

/// The simulator's environments behind the trainers' interface.
pub struct SimTrainEnv {
    cfg: EnvConfig,
    n: usize,
    pool: Arc<Pool>,
    inner: Option<SimVec<G>>,
    oracles: Vec<Option<(Arc<PlacedScene<G>>, Oracle)>>,
    oracle_cfg: OracleConfig,
    description: String,
    seed: u64,
}

impl std::fmt::Debug for SimTrainEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimTrainEnv")
            .field("n", &self.n)
            .field("data", &self.description)
            .finish_non_exhaustive()
    }
}

impl SimTrainEnv {
    /// `n` environments over `pool`, rendering `cfg`.
    pub fn new(
        cfg: EnvConfig,
        n: usize,
        pool: Vec<Arc<PlacedScene<G>>>,
        description: String,
    ) -> Self {
        Self {
            cfg,
            n,
            pool: Arc::new(Pool(pool)),
            inner: None,
            oracles: (0..n).map(|_| None).collect(),
            oracle_cfg: OracleConfig::default(),
            description,
            seed: 0,
        }
    }

    fn envs(&self) -> Result<&SimVec<G>, String> {
        self.inner
            .as_ref()
            .ok_or_else(|| "environment used before reset".to_string())
    }

    fn observe_all(&self) -> Result<Vec<Obs>, String> {
        let v = self.envs()?;
        let gl = grid_tensor_len::<G>();
        let il = self.cfg.image_width * self.cfg.image_height;
        let n = v.len();
        let (mut grid, mut pose, mut image) =
            (vec![0.0; n * gl], vec![0.0; n * 6], vec![0.0; n * il]);
        v.observe(&mut grid, &mut pose, &mut image)
            .map_err(|e| e.to_string())?;
        Ok(v.envs()
            .iter()
            .enumerate()
            .map(|(i, env)| Obs {
                grid: grid[i * gl..(i + 1) * gl].to_vec(),
                image: image[i * il..(i + 1) * il].to_vec(),
                pose: core::array::from_fn(|k| pose[i * 6 + k]),
                gt_look_at: env
                    .lookat_target()
                    .map(|p| point_to_lookat(env.grid().scene(), &p)),
            })
            .collect())
    }
}

fn label(env: &HestiaEnv<G>, oracle: &mut Oracle) -> Result<Label, String> {
    let scene = *env.grid().scene();
    let limits = env.limits().map_err(|e| e.to_string())?;
    let ctx = PlanContext {
        grid: env.grid(),
        pose: *env.pose(),
        limits,
        intrinsics: env.config().camera,
        views_taken: env.images(),
        budget: env.config().max_images,
        image: None,
    };
    match oracle.plan(&ctx) {
        Ok(vp) => Ok(Label {
            action: position_to_action(&scene, &vp.position),
            look_at: point_to_lookat(&scene, &vp.look_at),
        }),
        // Nothing flyable: the expert stays and looks at what is left to see.
        Err(_) => {
            let target = env.lookat_target().unwrap_or(env.truth().base_centre());
            Ok(Label {
                action: position_to_action(&scene, &env.pose().position),
                look_at: point_to_lookat(&scene, &target),
            })
        }
    }
}

impl VecEnv for SimTrainEnv {
    fn num_envs(&self) -> usize {
        self.n
    }

    fn image_size(&self) -> usize {
        self.cfg.image_width
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<Obs>, String> {
        self.seed = seed;
        let source: Arc<dyn SceneSource<G>> = self.pool.clone();
        self.inner = Some(SimVec::new(self.cfg, self.n, seed, source).map_err(|e| e.to_string())?);
        self.oracles.iter_mut().for_each(|o| *o = None);
        self.observe_all()
    }

    fn step(&mut self, actions: &[([f32; 3], [f32; 3])]) -> Result<Vec<Step>, String> {
        let acts: Vec<Action> = actions
            .iter()
            .map(|(l, p)| Action {
                lookat: *l,
                position: *p,
            })
            .collect();
        let inner = self.inner.as_mut().ok_or("environment used before reset")?;
        let steps = inner.step(&acts).map_err(|e| e.to_string())?;
        let obs = self.observe_all()?;
        let scene = SceneBox::default();
        Ok(steps
            .into_iter()
            .zip(obs)
            .map(|(s, o)| Step {
                obs: o,
                reward: s.reward,
                done: s.done,
                snapped_action: position_to_action(&scene, &s.info.position),
                coverage: s.info.coverage.face_ratio(),
            })
            .collect())
    }

    fn labels(&mut self) -> Result<Vec<Label>, String> {
        let inner = self.inner.as_ref().ok_or("environment used before reset")?;
        let (cfg, seed) = (self.oracle_cfg, self.seed);
        self.oracles
            .par_iter_mut()
            .zip(inner.envs().par_iter())
            .enumerate()
            .map(|(i, (slot, env))| {
                let fresh = !matches!(slot, Some((p, _)) if Arc::ptr_eq(p, env.placed()));
                if fresh {
                    let o = Oracle::new(cfg, env.placed().clone(), seed ^ i as u64);
                    *slot = Some((env.placed().clone(), o));
                }
                let (_, o) = slot.as_mut().ok_or("oracle missing")?;
                label(env, o)
            })
            .collect()
    }

    fn describe(&self) -> String {
        self.description.clone()
    }
}
