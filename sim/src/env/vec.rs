//! N training environments stepped in parallel with rayon.
//!
//! Determinism: environment `i` owns a ChaCha8 RNG seeded from `(seed, i)`; it draws its
//! scenes (through the [`SceneSource`]), start poses and H from that RNG only, and every
//! env is stepped independently, so results do not depend on the number of threads or
//! on scheduling. A finished episode is reset at once (auto-reset): the step reports
//! `done` and the env already holds the next episode's first observation.

use std::sync::Arc;

use hestia_core::DEFAULT_G;
use hestia_core::observation::{POSE_LEN, grid_tensor_len};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::{Action, EnvConfig, EnvError, HestiaEnv, PlacedScene, Step};

/// Where training scenes come from (an object pool, a procedural generator, a cache).
/// It must draw only from the RNG it is given.
pub trait SceneSource<const G: usize = DEFAULT_G>: Send + Sync {
    /// The next placed object for an env whose RNG is `rng`.
    fn draw(&self, rng: &mut ChaCha8Rng) -> Arc<PlacedScene<G>>;
}

impl<const G: usize, F> SceneSource<G> for F
where
    F: Fn(&mut ChaCha8Rng) -> Arc<PlacedScene<G>> + Send + Sync,
{
    fn draw(&self, rng: &mut ChaCha8Rng) -> Arc<PlacedScene<G>> {
        self(rng)
    }
}

/// The seed of env `i` of a vector seeded `seed` (SplitMix64 of both).
pub fn env_seed(seed: u64, i: usize) -> u64 {
    let mut z = seed
        ^ (i as u64)
            .wrapping_add(1)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// N environments over one scene source.
pub struct VecEnv<const G: usize = DEFAULT_G> {
    envs: Vec<HestiaEnv<G>>,
    source: Arc<dyn SceneSource<G>>,
}

impl<const G: usize> std::fmt::Debug for VecEnv<G> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VecEnv")
            .field("envs", &self.envs.len())
            .finish()
    }
}

impl<const G: usize> VecEnv<G> {
    /// `n` environments; env `i` is seeded with [`env_seed`]`(seed, i)` and reset on a
    /// scene drawn from `source` with its own RNG.
    pub fn new(
        cfg: EnvConfig,
        n: usize,
        seed: u64,
        source: Arc<dyn SceneSource<G>>,
    ) -> Result<Self, EnvError> {
        if n == 0 {
            return Err(EnvError::Config(
                "a vector of environments needs at least one",
            ));
        }
        let envs = (0..n)
            .into_par_iter()
            .map(|i| HestiaEnv::new_from_source(cfg, &*source, env_seed(seed, i)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { envs, source })
    }

    /// Steps every env with its action, in parallel; finished episodes are reset.
    pub fn step(&mut self, actions: &[Action]) -> Result<Vec<Step>, EnvError> {
        if actions.len() != self.envs.len() {
            return Err(EnvError::Config("one action per environment"));
        }
        let source = &*self.source;
        self.envs
            .par_iter_mut()
            .zip(actions.par_iter())
            .map(|(env, a)| {
                let s = env.step(a)?;
                if s.done {
                    let next = source.draw(env.rng());
                    env.reset(next)?;
                }
                Ok(s)
            })
            .collect()
    }

    /// Writes every env's observation into batch buffers: `n * grid_tensor_len`,
    /// `n * 6` and `n * image_width * image_height` values, env-major.
    pub fn observe(
        &self,
        grid: &mut [f32],
        pose: &mut [f32],
        image: &mut [f32],
    ) -> Result<(), EnvError> {
        let n = self.envs.len();
        let gl = grid_tensor_len::<G>();
        let cfg = self.envs[0].config();
        let il = cfg.image_width * cfg.image_height;
        if grid.len() != n * gl || pose.len() != n * POSE_LEN || image.len() != n * il {
            return Err(EnvError::Config(
                "observation batch buffers have the wrong size",
            ));
        }
        self.envs
            .par_iter()
            .zip(grid.par_chunks_mut(gl))
            .zip(pose.par_chunks_mut(POSE_LEN))
            .zip(image.par_chunks_mut(il))
            .try_for_each(|(((env, g), p), im)| {
                let mut pv = [0.0; POSE_LEN];
                env.observe(g, &mut pv, im)?;
                p.copy_from_slice(&pv);
                Ok(())
            })
    }
}

impl<const G: usize> HestiaEnv<G> {
    /// An env seeded `seed` whose first scene is drawn from `source` with its own RNG.
    pub fn new_from_source(
        cfg: EnvConfig,
        source: &dyn SceneSource<G>,
        seed: u64,
    ) -> Result<Self, EnvError> {
        use rand::SeedableRng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let first = source.draw(&mut rng);
        let mut env = HestiaEnv::new(cfg, first.clone(), seed)?;
        // Continue from the RNG that drew the scene, then redo the reset with it so the
        // whole history of the env comes from one stream.
        *env.rng() = rng;
        env.reset(first)?;
        Ok(env)
    }
}
