//! The two trainers over one network and one loop: the listwise candidate ranker
//! (default) and PPO over the candidate choice.
//!
//! burn autodiff on the CPU (`flex`) backend. Rollouts run the network in evaluation
//! mode (batch-norm running statistics, as on the vehicle); updates run it in training
//! mode. The score branch sees the look-at detached, so the proposal net learns only
//! from its own look-at loss (L_gt: the centroid of the surface left unseen).
//!
//! The ranker is DAgger over candidate lists: the expert (the candidate of best true
//! gain) or the learner flies, every visited state is labelled with the true gain of
//! all its candidates, and a fixed number of minibatch updates per new label fits the
//! scores to `softmax(gain / (tau * best gain))` (listwise cross-entropy). The next
//! rollout is collected on the environments' threads while the updates run on another:
//! both cores work.

use std::io::{BufReader, BufWriter, Write as _};
use std::time::Instant;

use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::Distribution;
use burn::tensor::activation::{log_softmax, softmax};
use hestia_core::observation::{CANDIDATE_FEATURES, CANDIDATES};
use hestia_core::rng::SplitMix64;
use indicatif::{ProgressBar, ProgressStyle};
use thiserror::Error;

use crate::batch::{Inputs, rows3, vec1};
use crate::buffer::{CompactObs, Compactor};
use crate::env::{Label, Obs, Step, VecEnv};
use crate::model::{LookAt, PolicyNet};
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

/// One labelled state of the ranker's replay.
#[derive(Debug, Clone)]
struct Labelled {
    obs: CompactObs,
    /// True gain per real candidate.
    gains: Vec<f32>,
}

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

fn scalar(t: &Tensor<1>) -> f64 {
    f64::from(values(t.clone())[0])
}

fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| {
        TrainError::Run(RunError::Io {
            path: path.to_owned(),
            source,
        })
    }
}

/// Batched inputs of `obs` on `device`.
fn inputs(obs: &[&CompactObs], g: usize, s: usize, device: &Device) -> Inputs {
    let b = obs.len();
    let mut grid = Vec::with_capacity(b * 10 * g * g * g);
    let mut image = Vec::with_capacity(b * s * s);
    let mut pose = Vec::with_capacity(b * 6);
    let mut cands = Vec::with_capacity(b * CANDIDATES * CANDIDATE_FEATURES);
    for o in obs {
        o.expand_grid_into(&mut grid);
        image.extend_from_slice(&o.image);
        pose.extend_from_slice(&o.pose);
        cands.extend_from_slice(&o.candidates);
    }
    Inputs {
        grid: Tensor::from_data(TensorData::new(grid, [b, 10, g, g, g]), device),
        image: Tensor::from_data(TensorData::new(image, [b, 1, s, s]), device),
        pose: Tensor::from_data(TensorData::new(pose, [b, 6]), device),
        candidates: Tensor::from_data(
            TensorData::new(cands, [b, CANDIDATES, CANDIDATE_FEATURES]),
            device,
        ),
    }
}

/// `[B, K]`: 0 on real candidates, -1e4 on padding (added to scores before a softmax).
fn padding_mask(obs: &[&CompactObs], device: &Device) -> Tensor<2> {
    let m: Vec<f32> = obs
        .iter()
        .flat_map(|o| (0..CANDIDATES).map(move |i| if i < o.valid { 0.0 } else { -1e4 }))
        .collect();
    Tensor::from_data(TensorData::new(m, [obs.len(), CANDIDATES]), device)
}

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

/// Weighted mean squared error of the proposal's look-at mean against L_gt.
fn lookat_loss(mean: Tensor<2>, obs: &[&CompactObs], device: &Device) -> Tensor<1> {
    let gt: Vec<([f32; 3], f32)> = obs
        .iter()
        .map(|o| o.gt_look_at.map_or(([0.5; 3], 0.0), |g| (g, 1.0)))
        .collect();
    let t = rows3(&gt.iter().map(|g| g.0).collect::<Vec<_>>(), device);
    let w = vec1(&gt.iter().map(|g| g.1).collect::<Vec<_>>(), device).unsqueeze_dim::<2>(1);
    let sq = (burn::tensor::activation::sigmoid(mean) - t).powi_scalar(2) * w.clone();
    sq.sum() / (w.sum() * 3.0 + 1e-6)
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
    replay: Vec<Labelled>,
    replay_next: usize,
    /// Labels collected since the last update, waiting for their updates.
    pending: usize,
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
    /// A new run in `run` (or the checkpoint there, replay included, when `resume`).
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
        let resuming = resume && run.has_checkpoint();
        if resuming {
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
        let mut tr = Self {
            compactor: Compactor::with_grid(cfg.policy.grid),
            cfg,
            model,
            optim,
            state,
            curves,
            run,
            device,
            rng,
            replay: Vec::new(),
            replay_next: 0,
            pending: 0,
        };
        tr.open_replay(resuming)?;
        Ok(tr)
    }

    /// Reads the replay a checkpoint covers (cutting what was appended after it), or
    /// starts an empty file.
    fn open_replay(&mut self, resuming: bool) -> Result<(), TrainError> {
        let path = self.run.replay_path();
        if !resuming {
            std::fs::File::create(&path).map_err(io_err(&path))?;
            self.state.replay_bytes = 0;
            return Ok(());
        }
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_err(&path))?;
        f.set_len(self.state.replay_bytes).map_err(io_err(&path))?;
        let mut r = BufReader::new(f);
        let mut read = 0u64;
        while read < self.state.replay_bytes {
            let obs = self
                .compactor
                .read(&mut r)
                .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))?;
            let gains = {
                let mut b = [0u8; 4];
                std::io::Read::read_exact(&mut r, &mut b).map_err(io_err(&path))?;
                let n = u32::from_le_bytes(b) as usize;
                let mut v = vec![0u8; 4 * n.min(CANDIDATES)];
                std::io::Read::read_exact(&mut r, &mut v).map_err(io_err(&path))?;
                v.chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect::<Vec<f32>>()
            };
            read += record_len(&obs, gains.len());
            self.push_replay(Labelled { obs, gains });
        }
        Ok(())
    }

    fn push_replay(&mut self, s: Labelled) {
        let cap = self.cfg.buffer.max(1);
        if self.replay.len() < cap {
            self.replay.push(s);
        } else {
            self.replay[self.replay_next] = s;
        }
        self.replay_next = (self.replay_next + 1) % cap;
    }

    /// Appends new labels to the replay and its file.
    fn append(&mut self, new: Vec<Labelled>) -> Result<(), TrainError> {
        let path = self.run.replay_path();
        let f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        let mut w = BufWriter::new(f);
        for s in new {
            s.obs.write(&mut w).map_err(io_err(&path))?;
            w.write_all(&(s.gains.len() as u32).to_le_bytes())
                .map_err(io_err(&path))?;
            let bytes: Vec<u8> = s.gains.iter().flat_map(|g| g.to_le_bytes()).collect();
            w.write_all(&bytes).map_err(io_err(&path))?;
            self.state.replay_bytes += record_len(&s.obs, s.gains.len());
            self.pending += 1;
            self.push_replay(s);
        }
        w.flush().map_err(io_err(&path))
    }

    /// Saves model, optimizer, state and curves, and exports the model. The replay file
    /// is already on disk; the state records how much of it this checkpoint covers.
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
        let path = self.run.path("model.onnx");
        std::fs::write(&path, self.export(data)?).map_err(io_err(&path))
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

    fn compact(&mut self, o: &Obs) -> Result<CompactObs, TrainError> {
        self.compactor.compact(o).ok_or_else(|| {
            TrainError::Env("observation does not follow the contract layout".into())
        })
    }

    /// One iteration of the configured algorithm; `obs` carries the current observations.
    pub fn iterate(
        &mut self,
        env: &mut dyn VecEnv,
        obs: &mut [Obs],
    ) -> Result<CurveRow, TrainError> {
        let t0 = Instant::now();
        let it = match self.cfg.algo {
            Algo::Rank => self.rank_iteration(env, obs)?,
            Algo::Ppo => self.ppo_iteration(env, obs)?,
        };
        // An iteration without updates (the first: nothing labelled yet) has no loss.
        if it.fitted > 0 && !it.loss.is_finite() {
            return Err(TrainError::Diverged(self.state.iteration + 1));
        }
        let dt = t0.elapsed().as_secs_f64();
        self.state.iteration += 1;
        self.state.samples += it.samples;
        self.state.elapsed_s += dt;
        let row = CurveRow {
            iteration: self.state.iteration,
            samples: self.state.samples,
            elapsed_s: self.state.elapsed_s,
            samples_per_s: it.samples as f64 / dt.max(1e-9),
            loss: it.loss,
            reward: it.reward,
            coverage: it.coverage,
            label_per_s: it.samples as f64 / it.collect_s.max(1e-9),
            update_per_s: it.fitted as f64 / it.update_s.max(1e-9),
        };
        self.curves.push(row.clone());
        Ok(row)
    }

    fn rank_iteration(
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
            let (model, optim, replay) = (&mut self.model, &mut self.optim, &self.replay);
            let mut fit = Fit::default();
            let mut m = model.clone();
            for _ in 0..updates.min(if replay.is_empty() { 0 } else { usize::MAX }) {
                let batch: Vec<&Labelled> = (0..cfg.batch)
                    .map(|_| &replay[fit_rng.below(replay.len() as u64) as usize])
                    .collect();
                let loss = rank_loss(&m, &batch, &cfg, &self.device);
                fit.total += scalar(&loss);
                fit.batches += 1;
                let grads = GradientsParams::from_grads(loss.backward(), &m);
                m = optim.step(lr, m, grads);
            }
            *model = m;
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
        let mut new = Vec::with_capacity(rollout.labelled.len());
        for (o, gains) in rollout.labelled {
            new.push(Labelled {
                obs: self.compact(&o)?,
                gains,
            });
        }
        self.append(new)?;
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
        for chunk in self.replay.chunks(self.cfg.batch.max(1)) {
            let refs: Vec<&Labelled> = chunk.iter().collect();
            total += scalar(&rank_loss(&eval, &refs, &self.cfg, &d)) * chunk.len() as f64;
            n += chunk.len();
        }
        total / n.max(1) as f64
    }

    /// `updates` minibatch updates on the replay; the mean loss.
    pub fn fit_replay(&mut self, updates: usize) -> f64 {
        let (mut total, mut n) = (0.0, 0usize);
        let lr = self.cfg.lr_at(self.state.samples);
        for _ in 0..updates {
            if self.replay.is_empty() {
                break;
            }
            let idx: Vec<usize> = (0..self.cfg.batch)
                .map(|_| self.rng.below(self.replay.len() as u64) as usize)
                .collect();
            let batch: Vec<&Labelled> = idx.iter().map(|&i| &self.replay[i]).collect();
            let loss = rank_loss(&self.model, &batch, &self.cfg, &self.device);
            total += scalar(&loss);
            n += 1;
            let grads = GradientsParams::from_grads(loss.backward(), &self.model);
            self.model = self.optim.step(lr, self.model.clone(), grads);
        }
        total / n.max(1) as f64
    }

    /// Labelled states in the replay.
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

/// What one iteration did.
struct Iteration {
    loss: f64,
    reward: f64,
    coverage: f64,
    samples: u64,
    collect_s: f64,
    update_s: f64,
    fitted: u64,
}

#[derive(Default)]
struct Fit {
    total: f64,
    batches: usize,
    seconds: f64,
}

/// One ranker rollout: labelled states, reward, mean final coverage of ended episodes.
struct Rollout {
    labelled: Vec<(Obs, Vec<f32>)>,
    reward: f64,
    coverage: f64,
}

/// Bytes of one replay record.
fn record_len(obs: &CompactObs, gains: usize) -> u64 {
    let mut n = Vec::new();
    // Records are small next to the time to label them; measuring the encoding keeps
    // this in step with `CompactObs::write` by construction.
    let _ = obs.write(&mut n);
    (n.len() + 4 + 4 * gains) as u64
}

fn step_env(env: &mut dyn VecEnv, choices: &[usize]) -> Result<Vec<Step>, TrainError> {
    let steps = env.step(choices).map_err(TrainError::Env)?;
    if steps.len() != choices.len() {
        return Err(TrainError::Env(format!(
            "{} steps for {} choices",
            steps.len(),
            choices.len()
        )));
    }
    Ok(steps)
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
        for (o, l) in obs.iter().zip(labels) {
            out.labelled.push((o.clone(), l.gains));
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
            "{:.1} samples/s (labels {:.1}/s, updates {:.1}/s)  loss {:.4}  reward {:+.4}  coverage {:.3}",
            row.samples_per_s,
            row.label_per_s,
            row.update_per_s,
            row.loss,
            row.reward,
            row.coverage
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
