//! The listwise candidate ranker: DAgger rollouts labelled with every candidate's true
//! gain, and minibatch fits of the scores to the gains.

use std::time::Instant;

use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use hestia_core::observation::CANDIDATES;
use hestia_core::rng::SplitMix64;

use super::replay::{Labelled, Replay};
use super::{Iteration, TrainError, Trainer, lookat_loss, scalar, step_env};
use crate::batch::{inputs, padding_mask, vec1};
use crate::buffer::{CompactObs, Compactor};
use crate::env::{Label, Obs, VecEnv};
use crate::model::{LookAt, PolicyNet};
use crate::run::TrainConfig;
use crate::testing::values;

/// Listwise targets `[B, K]` and per-state weights `[B]` (0: nothing left to gain).
fn rank_targets(samples: &[&Labelled], tau: f32, device: &Device) -> (Tensor<2>, Tensor<1>) {
    let mut q = vec![0.0f32; samples.len() * CANDIDATES];
    let mut w = vec![0.0f32; samples.len()];
    for (b, s) in samples.iter().enumerate() {
        let best = s.gains.iter().copied().fold(0.0f32, f32::max);
        if best <= 0.0 {
            continue;
        }
        w[b] = 1.0;
        let row = &mut q[b * CANDIDATES..(b + 1) * CANDIDATES];
        let t = tau.max(1e-3) * best;
        let mut sum = 0.0;
        for (i, g) in s.gains.iter().enumerate().take(CANDIDATES) {
            row[i] = ((g - best) / t).exp();
            sum += row[i];
        }
        row.iter_mut().for_each(|v| *v /= sum);
    }
    (
        Tensor::from_data(TensorData::new(q, [samples.len(), CANDIDATES]), device),
        vec1(&w, device),
    )
}

/// The ranker's loss on a minibatch: listwise cross-entropy plus the look-at term.
fn rank_loss(
    model: &PolicyNet,
    batch: &[&Labelled],
    cfg: &TrainConfig,
    device: &Device,
) -> Tensor<1> {
    let obs: Vec<&CompactObs> = batch.iter().map(|s| &s.obs).collect();
    let x = inputs(&obs, cfg.policy.grid, cfg.policy.image_size, device);
    let out = model.forward(x.grid, x.image, x.pose, x.candidates, LookAt::Mean);
    let logp = log_softmax(out.scores + padding_mask(&obs, device), 1);
    let (q, w) = rank_targets(batch, cfg.tau, device);
    let ce = (q * logp).sum_dim(1).flatten::<1>(0, 1).neg() * w.clone();
    let ce = ce.sum() / (w.sum() + 1e-6);
    ce + lookat_loss(out.lookat_mean, &obs, device)
}

#[derive(Default)]
struct Fit {
    total: f64,
    batches: usize,
    seconds: f64,
}

/// `updates` minibatch updates of `model` on batches drawn from `replay`.
fn fit(
    (model, optim): (&mut PolicyNet, &mut ModuleOptimizer),
    replay: &Replay,
    rng: &mut SplitMix64,
    updates: usize,
    (cfg, lr, device): (&TrainConfig, f64, &Device),
) -> Fit {
    let mut out = Fit::default();
    if replay.is_empty() {
        return out;
    }
    let mut m = model.clone();
    for _ in 0..updates {
        let batch = replay.draw(rng, cfg.batch);
        let loss = rank_loss(&m, &batch, cfg, device);
        out.total += scalar(&loss);
        out.batches += 1;
        let grads = GradientsParams::from_grads(loss.backward(), &m);
        m = optim.step(lr, m, grads);
    }
    *model = m;
    out
}

impl Trainer {
    pub(super) fn rank_iteration(
        &mut self,
        env: &mut dyn VecEnv,
        obs: &mut [Obs],
    ) -> Result<Iteration, TrainError> {
        // DAgger's mixing: the expert flies half the steps of the first iteration, then a
        // share that halves every 8 iterations down to 10 %.
        let beta = (0.5f32 * 0.5f32.powf(self.state.iteration as f32 / 8.0)).max(0.1);
        let eval = self.model.valid();
        let updates =
            (self.pending as f64 * self.cfg.reuse / self.cfg.batch as f64).ceil() as usize;
        let seed = self.rng.next_u64();
        let (cfg, g, s) = (
            self.cfg.clone(),
            self.cfg.policy.grid,
            self.cfg.policy.image_size,
        );
        let lr = self.cfg.lr_at(self.state.samples);
        let mut fit_rng = SplitMix64::new(self.rng.next_u64());
        // Collect the next rollout with the snapshot while the updates fit the labels
        // collected so far.
        let (collected, fitted) = std::thread::scope(|scope| {
            let collector = scope.spawn(|| {
                let t = Instant::now();
                collect(env, obs, &eval, &cfg, beta, seed, (g, s))
                    .map(|c| (c, t.elapsed().as_secs_f64()))
            });
            let t = Instant::now();
            let mut fit = fit(
                (&mut self.model, &mut self.optim),
                &self.replay,
                &mut fit_rng,
                updates,
                (&cfg, lr, &self.device),
            );
            fit.seconds = t.elapsed().as_secs_f64();
            let collected = collector
                .join()
                .map_err(|_| TrainError::Env("collector thread panicked".into()))?;
            Ok::<_, TrainError>((collected?, fit))
        })?;
        let ((rollout, collect_s), fit) = (collected, fitted);
        if fit.batches > 0 {
            self.pending = 0;
        }
        let samples = rollout.labelled.len() as u64;
        self.state.replay_bytes += self.replay.append(rollout.labelled)?;
        self.pending += samples as usize;
        Ok(Iteration {
            loss: if fit.batches > 0 {
                fit.total / fit.batches as f64
            } else {
                f64::NAN
            },
            reward: rollout.reward / samples.max(1) as f64,
            coverage: rollout.coverage,
            samples,
            collect_s,
            update_s: fit.seconds,
            fitted: (fit.batches * self.cfg.batch) as u64,
        })
    }

    /// The ranker's mean loss over the replay (evaluation mode), for monitoring.
    pub fn replay_loss(&self) -> f64 {
        let eval = self.model.valid();
        let d = self.device.clone().without_autodiff();
        let (mut total, mut n) = (0.0, 0usize);
        for chunk in self.replay.items().chunks(self.cfg.batch.max(1)) {
            let refs: Vec<&Labelled> = chunk.iter().collect();
            total += scalar(&rank_loss(&eval, &refs, &self.cfg, &d)) * chunk.len() as f64;
            n += chunk.len();
        }
        total / n.max(1) as f64
    }

    /// `updates` minibatch updates on the replay; the mean loss.
    pub fn fit_replay(&mut self, updates: usize) -> f64 {
        let lr = self.cfg.lr_at(self.state.samples);
        let f = fit(
            (&mut self.model, &mut self.optim),
            &self.replay,
            &mut self.rng,
            updates,
            (&self.cfg, lr, &self.device),
        );
        f.total / f.batches.max(1) as f64
    }
}

/// One ranker rollout: labelled states, reward, mean final coverage of ended episodes.
struct Rollout {
    labelled: Vec<Labelled>,
    reward: f64,
    coverage: f64,
}

fn argmax(v: &[f32]) -> usize {
    v.iter()
        .enumerate()
        .fold(
            (0, f32::NEG_INFINITY),
            |b, (i, &x)| if x > b.1 { (i, x) } else { b },
        )
        .0
}

/// Flies `cfg.rollout` steps of every environment: the expert (best true gain) with
/// probability `beta`, a random candidate with `cfg.explore`, else the learner's best
/// score; labels every visited state.
fn collect(
    env: &mut dyn VecEnv,
    obs: &mut [Obs],
    eval: &PolicyNet,
    cfg: &TrainConfig,
    beta: f32,
    seed: u64,
    (g, s): (usize, usize),
) -> Result<Rollout, TrainError> {
    let mut rng = SplitMix64::new(seed);
    let d = Device::flex();
    let mut compactor = Compactor::with_grid(g);
    let mut out = Rollout {
        labelled: Vec::new(),
        reward: 0.0,
        coverage: f64::NAN,
    };
    let (mut cov, mut ended) = (0.0f64, 0usize);
    for _ in 0..cfg.rollout {
        let labels: Vec<Label> = env.labels().map_err(TrainError::Env)?;
        if labels.len() != obs.len() {
            return Err(TrainError::Env(format!(
                "{} labels for {} environments",
                labels.len(),
                obs.len()
            )));
        }
        let compact: Vec<CompactObs> = obs
            .iter()
            .map(|o| compactor.compact(o))
            .collect::<Option<_>>()
            .ok_or_else(|| TrainError::Env("observation does not follow the contract".into()))?;
        let refs: Vec<&CompactObs> = compact.iter().collect();
        let x = inputs(&refs, g, s, &d);
        let scores = values(
            eval.forward(x.grid, x.image, x.pose, x.candidates, LookAt::Mean)
                .scores,
        );
        let mut choices = Vec::with_capacity(obs.len());
        for (i, (o, l)) in obs.iter().zip(&labels).enumerate() {
            let valid = o.valid.min(l.gains.len()).max(1);
            let u = rng.next_f32();
            choices.push(if u < cfg.explore {
                rng.below(valid as u64) as usize
            } else if u < cfg.explore + beta {
                argmax(&l.gains[..valid.min(l.gains.len())])
            } else {
                argmax(&scores[i * CANDIDATES..i * CANDIDATES + valid])
            });
        }
        // The rollout's compact observations go to the replay as they are.
        for (obs, l) in compact.into_iter().zip(labels) {
            out.labelled.push(Labelled {
                obs,
                gains: l.gains,
            });
        }
        let steps = step_env(env, &choices)?;
        for (o, st) in obs.iter_mut().zip(steps) {
            out.reward += f64::from(st.reward);
            if st.done {
                cov += f64::from(st.coverage);
                ended += 1;
            }
            *o = st.obs;
        }
    }
    if ended > 0 {
        out.coverage = cov / ended as f64;
    }
    Ok(out)
}
