//! The two trainers, PPO and DAgger distillation, over one network and one loop.
//!
//! burn autodiff on the CPU (`flex`) backend. Rollouts run the network in evaluation
//! mode (batch-norm running statistics, as on the vehicle); updates run it in training
//! mode. The position branch sees the look-at detached, so the proposal net learns only
//! from its own look-at loss.

use std::time::Instant;

use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::Distribution;
use hestia_core::rng::SplitMix64;
use indicatif::{ProgressBar, ProgressStyle};
use thiserror::Error;

use crate::batch::{Inputs, rows3, to_rows3, vec1};
use crate::buffer::{CompactObs, Compactor};
use crate::env::{Label, Obs, Step, VecEnv};
use crate::model::PolicyNet;
use crate::onnx::{ExportError, ExportInfo, export_policy, utc_now};
use crate::run::{Algo, CurveRow, RunDir, RunError, TrainConfig, TrainState};
use crate::testing::values;

/// Why training stopped.
#[derive(Debug, Error)]
pub enum TrainError {
    /// The environment failed.
    #[error("environment: {0}")]
    Env(String),
    /// The run directory failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// Export failed.
    #[error(transparent)]
    Export(#[from] ExportError),
    /// A checkpoint could not be saved or loaded.
    #[error("checkpoint {0}")]
    Checkpoint(String),
    /// The configuration is unusable.
    #[error("config: {0}")]
    Config(String),
    /// The loss became NaN or infinite.
    #[error("loss diverged (non-finite) at iteration {0}")]
    Diverged(usize),
}

/// One stored transition.
#[derive(Debug, Clone)]
struct Sample {
    obs: CompactObs,
    /// Distill: the expert action; PPO: the sampled raw action.
    action: [f32; 3],
    /// Distill: the expert look-at.
    look_at: [f32; 3],
    /// PPO: log-probability of `action` under the rollout policy.
    logp: f32,
    /// PPO: advantage and return.
    adv: f32,
    ret: f32,
    /// PPO: snapped minus clipped action (auxiliary target).
    offset: [f32; 3],
}

const LN_2PI: f32 = 1.837_877_1;

/// Log-density of `a` under N(mu, exp(log_std)^2), summed over the 3 components: `[B]`.
fn log_prob(mu: Tensor<2>, log_std: Tensor<1>, a: Tensor<2>) -> Tensor<1> {
    let ls = log_std.unsqueeze_dim::<2>(0);
    let z = (a - mu) / ls.clone().exp();
    let per = z.powi_scalar(2) * (-0.5) - ls - 0.5 * LN_2PI;
    per.sum_dim(1).flatten::<1>(0, 1)
}

fn mse(a: Tensor<2>, b: Tensor<2>) -> Tensor<1> {
    (a - b).powi_scalar(2).mean()
}

fn scalar(t: &Tensor<1>) -> f64 {
    f64::from(values(t.clone())[0])
}

/// A trainer: network, optimizer, progress and the run directory.
pub struct Trainer {
    /// The configuration.
    pub cfg: TrainConfig,
    /// The network (autodiff device).
    pub model: PolicyNet,
    optim: ModuleOptimizer,
    /// Progress.
    pub state: TrainState,
    /// Curves so far.
    pub curves: Vec<CurveRow>,
    run: RunDir,
    device: Device,
    rng: SplitMix64,
    compactor: Compactor,
    replay: Vec<Sample>,
    replay_next: usize,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("cfg", &self.cfg)
            .field("state", &self.state)
            .finish_non_exhaustive()
    }
}

impl Trainer {
    /// A new run in `run` (or the checkpoint there when `resume`).
    pub fn new(cfg: TrainConfig, run: RunDir, resume: bool) -> Result<Self, TrainError> {
        cfg.policy.validate().map_err(TrainError::Config)?;
        if cfg.batch == 0 || cfg.rollout == 0 || cfg.epochs == 0 {
            return Err(TrainError::Config(
                "batch, rollout and epochs must be non-zero".into(),
            ));
        }
        let device = Device::flex().autodiff();
        device.seed(cfg.seed);
        let mut model = PolicyNet::new(&cfg.policy, &device);
        let mut optim = AdamConfig::new()
            .with_epsilon(1e-5)
            .with_grad_clipping(Some(GradientClippingConfig::Norm(0.5)))
            .init();
        let mut state = TrainState::default();
        let mut curves = Vec::new();
        if resume && run.has_checkpoint() {
            let saved = run.read_config()?;
            if saved.policy != cfg.policy || saved.algo != cfg.algo {
                return Err(TrainError::Config(format!(
                    "--resume: {} was trained with {:?} / {:?}",
                    run.root().display(),
                    saved.algo,
                    saved.policy
                )));
            }
            let [m, o, _] = run.checkpoint_paths();
            model = model
                .try_load_file(&m)
                .map_err(|e| TrainError::Checkpoint(format!("{}: {e:?}", m.display())))?;
            optim = optim
                .load(&o)
                .map_err(|e| TrainError::Checkpoint(format!("{}: {e:?}", o.display())))?;
            state = run.read_state()?;
            curves = run.read_curves()?;
            curves.retain(|r| r.iteration <= state.iteration);
        }
        run.write_config(&cfg)?;
        let rng = SplitMix64::new(
            cfg.seed ^ (state.iteration as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        Ok(Self {
            cfg,
            model,
            optim,
            state,
            curves,
            run,
            device,
            rng,
            compactor: Compactor::default(),
            replay: Vec::new(),
            replay_next: 0,
        })
    }

    /// Saves model, optimizer, state and curves, and exports the model.
    pub fn checkpoint(&self, data: &str) -> Result<(), TrainError> {
        let [m, o, _] = self.run.checkpoint_paths();
        self.model
            .clone()
            .save_file(&m)
            .map_err(|e| TrainError::Checkpoint(format!("{}: {e:?}", m.display())))?;
        self.optim
            .save(&o)
            .map_err(|e| TrainError::Checkpoint(format!("{}: {e:?}", o.display())))?;
        self.run.write_state(&self.state)?;
        self.run.write_curves(&self.curves)?;
        // The picture is a convenience; a plotting failure does not stop training.
        if let Err(e) = self.run.plot_curves(&self.curves) {
            eprintln!("warning: curves.png not drawn: {e}");
        }
        std::fs::write(self.run.path("model.onnx"), self.export(data)?).map_err(|e| {
            TrainError::Run(RunError::Io {
                path: self.run.path("model.onnx"),
                source: e,
            })
        })?;
        Ok(())
    }

    /// The current network as ONNX bytes.
    pub fn export(&self, data: &str) -> Result<Vec<u8>, TrainError> {
        let info = ExportInfo {
            algorithm: self.cfg.algo.name().into(),
            data: data.into(),
            steps: self.state.samples,
            date: utc_now(),
        };
        Ok(export_policy(&self.model.valid(), &self.cfg.policy, &info)?)
    }

    fn inputs(&self, obs: &[&CompactObs], device: &Device) -> Inputs {
        let g = self.cfg.policy.grid;
        let s = self.cfg.policy.image_size;
        let b = obs.len();
        let mut grid = Vec::with_capacity(b * 10 * g * g * g);
        let mut image = Vec::with_capacity(b * s * s);
        let mut pose = Vec::with_capacity(b * 6);
        for o in obs {
            o.expand_grid_into(&mut grid);
            image.extend_from_slice(&o.image);
            pose.extend_from_slice(&o.pose);
        }
        Inputs {
            grid: Tensor::from_data(TensorData::new(grid, [b, 10, g, g, g]), device),
            image: Tensor::from_data(TensorData::new(image, [b, 1, s, s]), device),
            pose: Tensor::from_data(TensorData::new(pose, [b, 6]), device),
        }
    }

    fn compact(&mut self, o: &Obs) -> Result<CompactObs, TrainError> {
        self.compactor.compact(o).ok_or_else(|| {
            TrainError::Env("observation does not follow the contract layout".into())
        })
    }

    /// Rollout-policy outputs for the current observations: (look-at mean or sample,
    /// action mean, value).
    fn act(
        &self,
        eval: &PolicyNet,
        obs: &[CompactObs],
        sample_lookat: bool,
    ) -> (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<f32>) {
        let d = self.device.clone().without_autodiff();
        let refs: Vec<&CompactObs> = obs.iter().collect();
        let x = self.inputs(&refs, &d);
        let noise = sample_lookat
            .then(|| Tensor::random([obs.len(), 3], Distribution::Normal(0.0, 1.0), &d));
        let out = eval.forward(x.grid, x.image, x.pose, noise);
        (
            to_rows3(out.look_at),
            to_rows3(out.action_mean),
            values(out.value),
        )
    }

    fn gaussian(&mut self) -> f32 {
        // Box-Muller from the trainer's own generator, so rollouts are repeatable per seed.
        let u1 = self.rng.next_f32().max(1e-7);
        let u2 = self.rng.next_f32();
        (-2.0 * u1.ln()).sqrt() * (core::f32::consts::TAU * u2).cos()
    }

    /// One iteration of the configured algorithm; `obs` carries the current observations.
    pub fn iterate(
        &mut self,
        env: &mut dyn VecEnv,
        obs: &mut [Obs],
    ) -> Result<CurveRow, TrainError> {
        let t0 = Instant::now();
        let (loss, reward, coverage, samples) = match self.cfg.algo {
            Algo::Distill => self.distill_iteration(env, obs)?,
            Algo::Ppo => self.ppo_iteration(env, obs)?,
        };
        if !loss.is_finite() {
            return Err(TrainError::Diverged(self.state.iteration + 1));
        }
        let dt = t0.elapsed().as_secs_f64();
        self.state.iteration += 1;
        self.state.samples += samples;
        self.state.elapsed_s += dt;
        let row = CurveRow {
            iteration: self.state.iteration,
            samples: self.state.samples,
            elapsed_s: self.state.elapsed_s,
            samples_per_s: samples as f64 / dt.max(1e-9),
            loss,
            reward,
            coverage,
        };
        self.curves.push(row.clone());
        Ok(row)
    }

    fn step_env(
        env: &mut dyn VecEnv,
        actions: &[([f32; 3], [f32; 3])],
    ) -> Result<Vec<Step>, TrainError> {
        let steps = env.step(actions).map_err(TrainError::Env)?;
        if steps.len() != actions.len() {
            return Err(TrainError::Env(format!(
                "{} steps for {} actions",
                steps.len(),
                actions.len()
            )));
        }
        Ok(steps)
    }

    fn distill_iteration(
        &mut self,
        env: &mut dyn VecEnv,
        obs: &mut [Obs],
    ) -> Result<(f64, f64, f64, u64), TrainError> {
        let n = obs.len();
        let eval = self.model.valid();
        // DAgger's mixing: the expert flies the first iteration, then a vanishing share.
        let beta = 0.5f32.powi(self.state.iteration as i32);
        let (mut reward, mut cov, mut ended) = (0.0f64, 0.0f64, 0usize);
        for _ in 0..self.cfg.rollout {
            let labels: Vec<Label> = env.labels().map_err(TrainError::Env)?;
            if labels.len() != n {
                return Err(TrainError::Env(format!(
                    "{} labels for {n} environments",
                    labels.len()
                )));
            }
            let compact: Vec<CompactObs> = obs
                .iter()
                .map(|o| self.compact(o))
                .collect::<Result<_, _>>()?;
            let (look, act, _) = self.act(&eval, &compact, false);
            let mut actions = Vec::with_capacity(n);
            for (i, (c, l)) in compact.into_iter().zip(&labels).enumerate() {
                let expert = self.rng.next_f32() < beta;
                actions.push(if expert {
                    (l.look_at, l.action)
                } else {
                    (look[i], act[i])
                });
                let s = Sample {
                    obs: c,
                    action: l.action,
                    look_at: l.look_at,
                    logp: 0.0,
                    adv: 0.0,
                    ret: 0.0,
                    offset: [0.0; 3],
                };
                if self.replay.len() < self.cfg.buffer.max(1) {
                    self.replay.push(s);
                } else {
                    self.replay[self.replay_next] = s;
                }
                self.replay_next = (self.replay_next + 1) % self.cfg.buffer.max(1);
            }
            let steps = Self::step_env(env, &actions)?;
            for (o, s) in obs.iter_mut().zip(steps) {
                reward += f64::from(s.reward);
                if s.done {
                    cov += f64::from(s.coverage);
                    ended += 1;
                }
                *o = s.obs;
            }
        }
        let samples = (n * self.cfg.rollout) as u64;
        // Regress both outputs on the replay: the expert's action and look-at.
        let loss = self.fit_replay(self.cfg.epochs);
        let cov = if ended > 0 {
            cov / ended as f64
        } else {
            f64::NAN
        };
        Ok((loss, reward / samples as f64, cov, samples))
    }

    fn distill_loss(&self, model: &PolicyNet, idx: &[usize], device: &Device) -> Tensor<1> {
        let refs: Vec<&CompactObs> = idx.iter().map(|&i| &self.replay[i].obs).collect();
        let x = self.inputs(&refs, device);
        let target_a = rows3(
            &idx.iter()
                .map(|&i| self.replay[i].action)
                .collect::<Vec<_>>(),
            device,
        );
        let target_l = rows3(
            &idx.iter()
                .map(|&i| self.replay[i].look_at)
                .collect::<Vec<_>>(),
            device,
        );
        // Regression on the look-at mean: the exported model flies the mean, and the
        // Gaussian's noise (std e at initialisation) would only blur the target.
        let out = model.forward(x.grid, x.image, x.pose, None);
        mse(out.action_mean, target_a) + mse(out.look_at, target_l)
    }

    /// `epochs` passes of Adam over the DAgger replay; the mean minibatch loss.
    pub fn fit_replay(&mut self, epochs: usize) -> f64 {
        let (mut total, mut batches) = (0.0, 0usize);
        let lr = self.cfg.lr_at(self.state.samples);
        for _ in 0..epochs {
            let order = self.permutation(self.replay.len());
            for idx in order.chunks(self.cfg.batch) {
                let loss = self.distill_loss(&self.model, idx, &self.device);
                total += scalar(&loss);
                batches += 1;
                let grads = GradientsParams::from_grads(loss.backward(), &self.model);
                self.model = self.optim.step(lr, self.model.clone(), grads);
            }
        }
        total / batches.max(1) as f64
    }

    /// The distillation loss over the whole replay with the network in evaluation mode
    /// (the look-at term at its mean), for monitoring.
    pub fn replay_loss(&self) -> f64 {
        let eval = self.model.valid();
        let d = self.device.clone().without_autodiff();
        let idx: Vec<usize> = (0..self.replay.len()).collect();
        let (mut total, mut n) = (0.0, 0usize);
        for chunk in idx.chunks(self.cfg.batch.max(1)) {
            let refs: Vec<&CompactObs> = chunk.iter().map(|&i| &self.replay[i].obs).collect();
            let x = self.inputs(&refs, &d);
            let ta = rows3(
                &chunk
                    .iter()
                    .map(|&i| self.replay[i].action)
                    .collect::<Vec<_>>(),
                &d,
            );
            let tl = rows3(
                &chunk
                    .iter()
                    .map(|&i| self.replay[i].look_at)
                    .collect::<Vec<_>>(),
                &d,
            );
            let out = eval.forward(x.grid, x.image, x.pose, None);
            total +=
                scalar(&(mse(out.action_mean, ta) + mse(out.look_at, tl))) * chunk.len() as f64;
            n += chunk.len();
        }
        total / n.max(1) as f64
    }

    /// Labelled states in the DAgger replay.
    pub fn replay_len(&self) -> usize {
        self.replay.len()
    }

    fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut v: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = self.rng.below(i as u64 + 1) as usize;
            v.swap(i, j);
        }
        v
    }

    fn ppo_iteration(
        &mut self,
        env: &mut dyn VecEnv,
        obs: &mut [Obs],
    ) -> Result<(f64, f64, f64, u64), TrainError> {
        let n = obs.len();
        let t_len = self.cfg.rollout;
        let eval = self.model.valid();
        let std: Vec<f32> = values(eval.action_log_std.val())
            .iter()
            .map(|l| l.exp())
            .collect();
        let mut rollout: Vec<Vec<Sample>> = vec![Vec::with_capacity(t_len); n];
        let mut values_t: Vec<Vec<f32>> = vec![Vec::with_capacity(t_len + 1); n];
        let mut rewards: Vec<Vec<f32>> = vec![Vec::with_capacity(t_len); n];
        let mut dones: Vec<Vec<bool>> = vec![Vec::with_capacity(t_len); n];
        let (mut cov, mut ended) = (0.0f64, 0usize);
        for _ in 0..t_len {
            let compact: Vec<CompactObs> = obs
                .iter()
                .map(|o| self.compact(o))
                .collect::<Result<_, _>>()?;
            let (look, mean, value) = self.act(&eval, &compact, true);
            let mut actions = Vec::with_capacity(n);
            let mut raw = Vec::with_capacity(n);
            for (i, m) in mean.iter().enumerate() {
                let a: [f32; 3] = core::array::from_fn(|k| m[k] + std[k] * self.gaussian());
                actions.push((look[i], a));
                raw.push(a);
            }
            let d = self.device.clone().without_autodiff();
            let logp = values(log_prob(
                rows3(&mean, &d),
                eval.action_log_std.val(),
                rows3(&raw, &d),
            ));
            let steps = Self::step_env(env, &actions)?;
            for (i, (c, s)) in compact.into_iter().zip(steps).enumerate() {
                let clipped = raw[i].map(|v| v.clamp(-1.0, 1.0));
                rollout[i].push(Sample {
                    obs: c,
                    action: raw[i],
                    look_at: look[i],
                    logp: logp[i],
                    adv: 0.0,
                    ret: 0.0,
                    offset: core::array::from_fn(|k| s.snapped_action[k] - clipped[k]),
                });
                values_t[i].push(value[i]);
                rewards[i].push(s.reward);
                dones[i].push(s.done);
                if s.done {
                    cov += f64::from(s.coverage);
                    ended += 1;
                }
                obs[i] = s.obs;
            }
        }
        // Bootstrap values of the observations after the rollout.
        let last: Vec<CompactObs> = obs
            .iter()
            .map(|o| self.compact(o))
            .collect::<Result<_, _>>()?;
        let (_, _, last_v) = self.act(&eval, &last, true);
        let (g, lam) = (self.cfg.gamma, self.cfg.gae_lambda);
        let mut all = Vec::with_capacity(n * t_len);
        let mut reward_sum = 0.0f64;
        for i in 0..n {
            values_t[i].push(last_v[i]);
            let mut adv = 0.0f32;
            for t in (0..t_len).rev() {
                let keep = if dones[i][t] { 0.0 } else { 1.0 };
                let delta = rewards[i][t] + g * keep * values_t[i][t + 1] - values_t[i][t];
                adv = delta + g * lam * keep * adv;
                rollout[i][t].adv = adv;
                rollout[i][t].ret = adv + values_t[i][t];
                reward_sum += f64::from(rewards[i][t]);
            }
            all.append(&mut rollout[i]);
        }
        let samples = all.len() as u64;
        let lr = self.cfg.lr_at(self.state.samples);
        let clip = self.cfg.clip;
        let (mut total, mut batches) = (0.0, 0usize);
        for _ in 0..self.cfg.epochs {
            let order = self.permutation(all.len());
            for idx in order.chunks(self.cfg.batch) {
                let d = &self.device;
                let refs: Vec<&CompactObs> = idx.iter().map(|&i| &all[i].obs).collect();
                let x = self.inputs(&refs, d);
                let pick3 = |f: fn(&Sample) -> [f32; 3]| {
                    rows3(&idx.iter().map(|&i| f(&all[i])).collect::<Vec<_>>(), d)
                };
                let pick1 =
                    |f: fn(&Sample) -> f32| idx.iter().map(|&i| f(&all[i])).collect::<Vec<f32>>();
                let a = pick3(|s| s.action);
                let offset_t = pick3(|s| s.offset);
                let old_logp = vec1(&pick1(|s| s.logp), d);
                let mut adv = pick1(|s| s.adv);
                let m = adv.iter().sum::<f32>() / adv.len() as f32;
                let sd =
                    (adv.iter().map(|v| (v - m).powi(2)).sum::<f32>() / adv.len() as f32).sqrt();
                adv.iter_mut().for_each(|v| *v = (*v - m) / (sd + 1e-8));
                let adv = vec1(&adv, d);
                let ret = vec1(&pick1(|s| s.ret), d);
                let gt: Vec<([f32; 3], f32)> = idx
                    .iter()
                    .map(|&i| all[i].obs.gt_look_at.map_or(([0.5; 3], 0.0), |g| (g, 1.0)))
                    .collect();
                let gt_t = rows3(&gt.iter().map(|g| g.0).collect::<Vec<_>>(), d);
                let gt_w =
                    vec1(&gt.iter().map(|g| g.1).collect::<Vec<_>>(), d).unsqueeze_dim::<2>(1);

                let noise = Tensor::random([idx.len(), 3], Distribution::Normal(0.0, 1.0), d);
                let out = self.model.forward(x.grid, x.image, x.pose, Some(noise));
                let logp = log_prob(
                    out.action_mean.clone(),
                    self.model.action_log_std.val(),
                    a.clone(),
                );
                let ratio = (logp - old_logp).exp();
                let s1 = ratio.clone() * adv.clone();
                let s2 = ratio.clamp(1.0 - clip, 1.0 + clip) * adv;
                // min(s1, s2) = (s1 + s2 - |s1 - s2|) / 2
                let pg = ((s1.clone() + s2.clone() - (s1 - s2).abs()) * 0.5)
                    .mean()
                    .neg();
                let vf = (out.value.flatten::<1>(0, 1) - ret).powi_scalar(2).mean();
                let aux = mse(out.offset, offset_t);
                let prop = ((out.look_at - gt_t).powi_scalar(2) * gt_w.clone()).sum()
                    / (gt_w.sum() * 3.0 + 1e-6);
                let loss = pg + vf * 0.5 + aux * 0.5 + prop;
                total += scalar(&loss);
                batches += 1;
                let grads = GradientsParams::from_grads(loss.backward(), &self.model);
                self.model = self.optim.step(lr, self.model.clone(), grads);
            }
        }
        let cov = if ended > 0 {
            cov / ended as f64
        } else {
            f64::NAN
        };
        Ok((
            total / batches.max(1) as f64,
            reward_sum / samples.max(1) as f64,
            cov,
            samples,
        ))
    }
}

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Final progress.
    pub state: TrainState,
    /// All curve rows.
    pub curves: Vec<CurveRow>,
}

/// Trains until `cfg.total_steps` samples (or `time_limit` of wall time, checked after
/// each iteration), checkpointing and exporting into `run`.
pub fn train(
    cfg: TrainConfig,
    env: &mut dyn VecEnv,
    run: RunDir,
    resume: bool,
    show_progress: bool,
    time_limit: Option<std::time::Duration>,
) -> Result<TrainSummary, TrainError> {
    let started = Instant::now();
    if env.image_size() != cfg.policy.image_size {
        return Err(TrainError::Config(format!(
            "environment renders {} px images, the network reads {} px",
            env.image_size(),
            cfg.policy.image_size
        )));
    }
    let data = env.describe();
    let mut tr = Trainer::new(cfg, run, resume)?;
    let mut obs = env
        .reset(tr.cfg.seed.wrapping_add(tr.state.iteration as u64))
        .map_err(TrainError::Env)?;
    let bar = if show_progress {
        ProgressBar::new(tr.cfg.total_steps)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} samples {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(tr.state.samples);
    while tr.state.samples < tr.cfg.total_steps {
        let row = tr.iterate(env, &mut obs)?;
        bar.set_position(row.samples);
        let msg = format!(
            "{:.1} samples/s  loss {:.4}  reward {:+.4}  coverage {:.3}",
            row.samples_per_s, row.loss, row.reward, row.coverage
        );
        if !show_progress {
            eprintln!("iteration {} samples {} {msg}", row.iteration, row.samples);
        }
        bar.set_message(msg);
        if row.iteration % tr.cfg.checkpoint_every.max(1) == 0 {
            tr.checkpoint(&data)?;
        }
        if time_limit.is_some_and(|t| started.elapsed() >= t) {
            eprintln!("time limit reached after {} samples", tr.state.samples);
            break;
        }
    }
    tr.checkpoint(&data)?;
    bar.finish();
    Ok(TrainSummary {
        state: tr.state.clone(),
        curves: tr.curves.clone(),
    })
}
