//! PPO over the candidate choice: a categorical policy on the scores, GAE advantages,
//! the clipped surrogate, scored with the look-at each rollout step sampled.

use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use burn::tensor::Distribution;
use burn::tensor::activation::{log_softmax, softmax};
use hestia_core::observation::CANDIDATES;
use hestia_core::rng::SplitMix64;

use super::{Iteration, TrainError, Trainer, lookat_loss, scalar, step_env};
use crate::batch::{inputs, padding_mask, rows3, vec1};
use crate::buffer::CompactObs;
use crate::env::{Obs, VecEnv};
use crate::model::LookAt;
use crate::testing::values;

/// One PPO transition.
#[derive(Debug, Clone)]
struct Transition {
    obs: CompactObs,
    /// The candidate flown.
    choice: usize,
    /// The look-at the rollout sampled (the score branch's features depend on it).
    look_at: [f32; 3],
    /// Log-probability of `choice` under the rollout policy.
    logp: f32,
    adv: f32,
    ret: f32,
}

impl Trainer {
    fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = self.rng.below(i as u64 + 1) as usize;
            v.swap(i, j);
        }
        v
    }

    pub(super) fn ppo_iteration(
        &mut self,
        env: &mut dyn VecEnv,
        obs: &mut [Obs],
    ) -> Result<Iteration, TrainError> {
        let n = obs.len();
        let t_len = self.cfg.rollout;
        let (g, s) = (self.cfg.policy.grid, self.cfg.policy.image_size);
        let eval = self.model.valid();
        let d = self.device.clone().without_autodiff();
        let t0 = Instant::now();
        let mut rollout: Vec<Vec<Transition>> = vec![Vec::with_capacity(t_len); n];
        let mut values_t: Vec<Vec<f32>> = vec![Vec::with_capacity(t_len + 1); n];
        let mut rewards: Vec<Vec<f32>> = vec![Vec::with_capacity(t_len); n];
        let mut dones: Vec<Vec<bool>> = vec![Vec::with_capacity(t_len); n];
        let (mut cov, mut ended) = (0.0f64, 0usize);
        for _ in 0..t_len {
            let compact: Vec<CompactObs> = obs
                .iter()
                .map(|o| self.compact(o))
                .collect::<Result<_, _>>()?;
            let refs: Vec<&CompactObs> = compact.iter().collect();
            let x = inputs(&refs, g, s, &d);
            let noise = Tensor::random([n, 3], Distribution::Normal(0.0, 1.0), &d);
            let out = eval.forward(x.grid, x.image, x.pose, x.candidates, LookAt::Noise(noise));
            let probs = values(softmax(out.scores + padding_mask(&refs, &d), 1));
            let looks = crate::batch::to_rows3(out.look_at);
            let value = values(out.value);
            let mut choices = Vec::with_capacity(n);
            for (i, o) in refs.iter().enumerate() {
                let p = &probs[i * CANDIDATES..(i + 1) * CANDIDATES];
                choices.push(sample_index(&mut self.rng, &p[..o.valid.max(1)]));
            }
            let steps = step_env(env, &choices)?;
            for (i, (c, st)) in compact.into_iter().zip(steps).enumerate() {
                let k = choices[i];
                rollout[i].push(Transition {
                    obs: c,
                    choice: k,
                    look_at: looks[i],
                    logp: probs[i * CANDIDATES + k].max(1e-12).ln(),
                    adv: 0.0,
                    ret: 0.0,
                });
                values_t[i].push(value[i]);
                rewards[i].push(st.reward);
                dones[i].push(st.done);
                if st.done {
                    cov += f64::from(st.coverage);
                    ended += 1;
                }
                obs[i] = st.obs;
            }
        }
        // Bootstrap values of the observations after the rollout.
        let last: Vec<CompactObs> = obs
            .iter()
            .map(|o| self.compact(o))
            .collect::<Result<_, _>>()?;
        let refs: Vec<&CompactObs> = last.iter().collect();
        let x = inputs(&refs, g, s, &d);
        let last_v = values(
            eval.forward(x.grid, x.image, x.pose, x.candidates, LookAt::Mean)
                .value,
        );
        let collect_s = t0.elapsed().as_secs_f64();
        let (gamma, lam) = (self.cfg.gamma, self.cfg.gae_lambda);
        let mut all = Vec::with_capacity(n * t_len);
        let mut reward_sum = 0.0f64;
        for i in 0..n {
            values_t[i].push(last_v[i]);
            let mut adv = 0.0f32;
            for t in (0..t_len).rev() {
                let keep = if dones[i][t] { 0.0 } else { 1.0 };
                let delta = rewards[i][t] + gamma * keep * values_t[i][t + 1] - values_t[i][t];
                adv = delta + gamma * lam * keep * adv;
                rollout[i][t].adv = adv;
                rollout[i][t].ret = adv + values_t[i][t];
                reward_sum += f64::from(rewards[i][t]);
            }
            all.append(&mut rollout[i]);
        }
        let samples = all.len() as u64;
        let t1 = Instant::now();
        let lr = self.cfg.lr_at(self.state.samples);
        let clip = self.cfg.clip;
        let (mut total, mut batches, mut fitted) = (0.0, 0usize, 0u64);
        for _ in 0..self.cfg.epochs {
            let order = self.permutation(all.len());
            for idx in order.chunks(self.cfg.batch) {
                let dv = &self.device;
                let batch: Vec<&Transition> = idx.iter().map(|&i| &all[i]).collect();
                let refs: Vec<&CompactObs> = batch.iter().map(|t| &t.obs).collect();
                let x = inputs(&refs, g, s, dv);
                let one_hot: Vec<f32> = batch
                    .iter()
                    .flat_map(|t| (0..CANDIDATES).map(move |k| f32::from(u8::from(k == t.choice))))
                    .collect();
                let one_hot =
                    Tensor::from_data(TensorData::new(one_hot, [batch.len(), CANDIDATES]), dv);
                let old_logp = vec1(&batch.iter().map(|t| t.logp).collect::<Vec<_>>(), dv);
                let mut adv: Vec<f32> = batch.iter().map(|t| t.adv).collect();
                let m = adv.iter().sum::<f32>() / adv.len() as f32;
                let sd =
                    (adv.iter().map(|v| (v - m).powi(2)).sum::<f32>() / adv.len() as f32).sqrt();
                adv.iter_mut().for_each(|v| *v = (*v - m) / (sd + 1e-8));
                let adv = vec1(&adv, dv);
                let ret = vec1(&batch.iter().map(|t| t.ret).collect::<Vec<_>>(), dv);
                // The look-at the rollout sampled, not fresh noise: the ratio compares the
                // same action under the same features.
                let look = rows3(&batch.iter().map(|t| t.look_at).collect::<Vec<_>>(), dv);
                let out =
                    self.model
                        .forward(x.grid, x.image, x.pose, x.candidates, LookAt::Given(look));
                let logp = (log_softmax(out.scores + padding_mask(&refs, dv), 1) * one_hot)
                    .sum_dim(1)
                    .flatten::<1>(0, 1);
                let ratio = (logp - old_logp).exp();
                let s1 = ratio.clone() * adv.clone();
                let s2 = ratio.clamp(1.0 - clip, 1.0 + clip) * adv;
                // min(s1, s2) = (s1 + s2 - |s1 - s2|) / 2
                let pg = ((s1.clone() + s2.clone() - (s1 - s2).abs()) * 0.5)
                    .mean()
                    .neg();
                let vf = (out.value.flatten::<1>(0, 1) - ret).powi_scalar(2).mean();
                let loss = pg + vf * 0.5 + lookat_loss(out.lookat_mean, &refs, dv);
                total += scalar(&loss);
                batches += 1;
                fitted += batch.len() as u64;
                let grads = GradientsParams::from_grads(loss.backward(), &self.model);
                self.model = self.optim.step(lr, self.model.clone(), grads);
            }
        }
        Ok(Iteration {
            loss: total / batches.max(1) as f64,
            reward: reward_sum / samples.max(1) as f64,
            coverage: if ended > 0 {
                cov / ended as f64
            } else {
                f64::NAN
            },
            samples,
            collect_s,
            update_s: t1.elapsed().as_secs_f64(),
            fitted,
        })
    }
}

fn sample_index(rng: &mut SplitMix64, p: &[f32]) -> usize {
    let total: f32 = p.iter().sum();
    let mut u = rng.next_f32() * total;
    for (i, &x) in p.iter().enumerate() {
        if u < x {
            return i;
        }
        u -= x;
    }
    p.len().saturating_sub(1)
}
