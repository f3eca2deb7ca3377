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

mod ppo;
mod rank;
mod replay;

use std::time::Instant;

use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::prelude::*;
use hestia_core::rng::SplitMix64;
use indicatif::{ProgressBar, ProgressStyle};
use thiserror::Error;

use crate::batch::{rows3, vec1};
use crate::buffer::{CompactObs, Compactor};
use crate::env::{Obs, Step, VecEnv};
use crate::model::PolicyNet;
use crate::onnx::{ExportError, ExportInfo, export_policy, utc_now};
use crate::run::{Algo, CurveRow, RunDir, RunError, TrainConfig, TrainState};
use crate::testing::values;
use replay::Replay;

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
    replay: Replay,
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
        let mut compactor = Compactor::with_grid(cfg.policy.grid);
        if !resuming {
            state.replay_bytes = 0;
        }
        let replay = Replay::open(
            run.replay_path(),
            cfg.buffer,
            resuming.then_some(state.replay_bytes),
            &mut compactor,
        )?;
        let tr = Self {
            compactor,
            cfg,
            model,
            optim,
            state,
            curves,
            run,
            device,
            rng,
            replay,
            pending: 0,
        };
        Ok(tr)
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

    /// Labelled states in the replay.
    pub fn replay_len(&self) -> usize {
        self.replay.len()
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
