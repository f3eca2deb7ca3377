//! A training run on disk: config, curves (CSV and PNG), checkpoints that resume, and
//! the exported model.
//!
//! ```text
//! RUN/config.json         the TrainConfig (incl. the PolicyConfig)
//! RUN/curves.csv          one row per iteration
//! RUN/curves.png          loss and coverage against samples
//! RUN/checkpoint/         model.bpk, optim.bpk, state.json (resume with --resume)
//! RUN/model.onnx          the exported policy (the latest checkpoint)
//! ```

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::config::PolicyConfig;

/// The training algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Listwise ranking of the candidates against their true gains, DAgger-style.
    Rank,
    /// The paper's PPO, over the candidate choice.
    Ppo,
}

impl Algo {
    /// The command-line spelling.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Rank => "rank",
            Algo::Ppo => "ppo",
        }
    }

    /// The algorithm a command-line name spells.
    pub fn parse(name: &str) -> Option<Self> {
        [Algo::Rank, Algo::Ppo]
            .into_iter()
            .find(|a| a.name() == name)
    }
}

/// Everything that defines a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Algorithm.
    pub algo: Algo,
    /// The network.
    pub policy: PolicyConfig,
    /// Environment samples to train on (stops at the first iteration reaching it).
    pub total_steps: u64,
    /// Steps per environment per iteration (PPO's `n_steps`; the ranker's collection length).
    pub rollout: usize,
    /// PPO: passes over the rollout per iteration.
    pub epochs: usize,
    /// Ranker: minibatch updates per iteration are `reuse x new labels / batch`, so each
    /// label is fitted about `reuse` times whatever the replay's size (no quadratic refit).
    pub reuse: f64,
    /// Ranker: temperature of the target distribution over candidates, relative to the
    /// state's best gain.
    pub tau: f32,
    /// Ranker: share of rollout steps that fly a uniformly random candidate.
    pub explore: f32,
    /// Minibatch size.
    pub batch: usize,
    /// Base learning rate (PPO's schedule scales it step-wise).
    pub lr: f64,
    /// Seed of the network, the noise and the scenes.
    pub seed: u64,
    /// Replay capacity (ranker): the most recent labelled states kept.
    pub buffer: usize,
    /// PPO discount.
    pub gamma: f32,
    /// PPO GAE lambda.
    pub gae_lambda: f32,
    /// PPO clip range.
    pub clip: f32,
    /// Checkpoint every this many iterations (and at the end).
    pub checkpoint_every: usize,
}

impl TrainConfig {
    /// The reference's PPO settings (notes §4), sized for a CPU.
    pub fn ppo() -> Self {
        Self {
            algo: Algo::Ppo,
            policy: PolicyConfig::default(),
            total_steps: 20_000,
            rollout: 64,
            epochs: 10,
            reuse: 0.0,
            tau: 0.0,
            explore: 0.0,
            batch: 64,
            lr: 3e-4,
            seed: 42,
            buffer: 0,
            gamma: 0.1,
            gae_lambda: 0.95,
            clip: 0.2,
            checkpoint_every: 5,
        }
    }

    /// Ranker defaults.
    pub fn rank() -> Self {
        Self {
            algo: Algo::Rank,
            total_steps: 1_000_000,
            rollout: 4,
            epochs: 1,
            reuse: 4.0,
            tau: 0.1,
            explore: 0.1,
            batch: 32,
            lr: 1e-3,
            buffer: 20_000,
            ..Self::ppo()
        }
    }

    /// Defaults for an algorithm.
    pub fn for_algo(algo: Algo) -> Self {
        match algo {
            Algo::Ppo => Self::ppo(),
            Algo::Rank => Self::rank(),
        }
    }

    /// PPO's step-wise learning-rate schedule (reference: 3e-4 to 30 % of the run, then
    /// halved at 40, 50 and 60 %), as a function of samples seen.
    pub fn lr_at(&self, samples: u64) -> f64 {
        if self.algo == Algo::Rank {
            return self.lr;
        }
        let f = samples as f64 / self.total_steps.max(1) as f64;
        let halvings = [0.3, 0.4, 0.5, 0.6].iter().filter(|&&t| f >= t).count();
        self.lr / f64::from(1u32 << halvings)
    }
}

/// Progress that a checkpoint records.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Iterations completed.
    pub iteration: usize,
    /// Environment samples consumed.
    pub samples: u64,
    /// Training wall time so far, seconds.
    pub elapsed_s: f64,
    /// Bytes of the replay file the checkpoint covers (a resume cuts the file here).
    #[serde(default)]
    pub replay_bytes: u64,
}

/// One row of the training curves.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    /// Iteration (1-based).
    pub iteration: usize,
    /// Samples so far.
    pub samples: u64,
    /// Wall time so far, seconds.
    pub elapsed_s: f64,
    /// Environment samples per second over this iteration (collection + update).
    pub samples_per_s: f64,
    /// Mean training loss of the iteration.
    pub loss: f64,
    /// Mean reward per step in the iteration's rollouts.
    pub reward: f64,
    /// Mean final coverage of the episodes that ended in the iteration (NaN if none).
    pub coverage: f64,
    /// States labelled per second of the iteration's collection (rollout + labels).
    pub label_per_s: f64,
    /// Samples fitted per second of the iteration's updates (minibatch rows).
    pub update_per_s: f64,
}

const CSV_HEADER: &str =
    "iteration,samples,elapsed_s,samples_per_s,loss,reward,coverage,label_per_s,update_per_s";

/// Why a run directory could not be used.
#[derive(Debug, Error)]
pub enum RunError {
    /// File-system failure.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A file did not parse.
    #[error("{path}: {msg}")]
    Parse {
        /// Path.
        path: PathBuf,
        /// What went wrong.
        msg: String,
    },
}

/// A run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Io {
        path: path.to_owned(),
        source,
    }
}

impl RunDir {
    /// Opens (creating) a run directory.
    pub fn create(root: &Path) -> Result<Self, RunError> {
        fs::create_dir_all(root.join("checkpoint")).map_err(io(root))?;
        Ok(Self {
            root: root.to_owned(),
        })
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// A path inside the run.
    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// Checkpoint file paths: model, optimizer, state.
    pub fn checkpoint_paths(&self) -> [PathBuf; 3] {
        let c = self.root.join("checkpoint");
        [
            c.join("model.bpk"),
            c.join("optim.bpk"),
            c.join("state.json"),
        ]
    }

    /// The append-only replay file.
    pub fn replay_path(&self) -> PathBuf {
        self.root.join("checkpoint").join("replay.bin")
    }

    /// Whether a checkpoint exists.
    pub fn has_checkpoint(&self) -> bool {
        self.checkpoint_paths().iter().all(|p| p.exists())
    }

    /// Writes `config.json`.
    pub fn write_config(&self, cfg: &TrainConfig) -> Result<(), RunError> {
        let p = self.path("config.json");
        let s = serde_json::to_string_pretty(cfg).map_err(|e| RunError::Parse {
            path: p.clone(),
            msg: e.to_string(),
        })?;
        fs::write(&p, s).map_err(io(&p))
    }

    /// Reads `config.json`.
    pub fn read_config(&self) -> Result<TrainConfig, RunError> {
        let p = self.path("config.json");
        let s = fs::read_to_string(&p).map_err(io(&p))?;
        serde_json::from_str(&s).map_err(|e| RunError::Parse {
            path: p.clone(),
            msg: e.to_string(),
        })
    }

    /// Reads the checkpoint's state.
    pub fn read_state(&self) -> Result<TrainState, RunError> {
        let p = &self.checkpoint_paths()[2];
        let s = fs::read_to_string(p).map_err(io(p))?;
        serde_json::from_str(&s).map_err(|e| RunError::Parse {
            path: p.clone(),
            msg: e.to_string(),
        })
    }

    /// Writes the checkpoint's state (after model and optimizer).
    pub fn write_state(&self, st: &TrainState) -> Result<(), RunError> {
        let p = &self.checkpoint_paths()[2];
        let tmp = p.with_extension("json.tmp");
        let s = serde_json::to_string_pretty(st).map_err(|e| RunError::Parse {
            path: p.clone(),
            msg: e.to_string(),
        })?;
        fs::write(&tmp, s).map_err(io(&tmp))?;
        fs::rename(&tmp, p).map_err(io(p))
    }

    /// Reads all curve rows so far.
    pub fn read_curves(&self) -> Result<Vec<CurveRow>, RunError> {
        let p = self.path("curves.csv");
        if !p.exists() {
            return Ok(Vec::new());
        }
        let s = fs::read_to_string(&p).map_err(io(&p))?;
        let mut rows = Vec::new();
        for line in s.lines().skip(1).filter(|l| !l.trim().is_empty()) {
            let f: Vec<&str> = line.split(',').collect();
            let bad = || RunError::Parse {
                path: p.clone(),
                msg: format!("bad row {line:?}"),
            };
            if f.len() != 9 {
                return Err(bad());
            }
            let num = |i: usize| f[i].parse::<f64>().map_err(|_| bad());
            rows.push(CurveRow {
                iteration: f[0].parse().map_err(|_| bad())?,
                samples: f[1].parse().map_err(|_| bad())?,
                elapsed_s: num(2)?,
                samples_per_s: num(3)?,
                loss: num(4)?,
                reward: num(5)?,
                coverage: num(6)?,
                label_per_s: num(7)?,
                update_per_s: num(8)?,
            });
        }
        Ok(rows)
    }

    /// Rewrites the curves with `rows` (drops rows past a resumed checkpoint).
    pub fn write_curves(&self, rows: &[CurveRow]) -> Result<(), RunError> {
        let p = self.path("curves.csv");
        let mut f = fs::File::create(&p).map_err(io(&p))?;
        writeln!(f, "{CSV_HEADER}").map_err(io(&p))?;
        for r in rows {
            writeln!(
                f,
                "{},{},{:.3},{:.3},{:.6},{:.6},{:.6},{:.3},{:.3}",
                r.iteration,
                r.samples,
                r.elapsed_s,
                r.samples_per_s,
                r.loss,
                r.reward,
                r.coverage,
                r.label_per_s,
                r.update_per_s
            )
            .map_err(io(&p))?;
        }
        Ok(())
    }

    /// Draws `curves.png`: loss (top) and coverage (bottom) against samples.
    pub fn plot_curves(&self, rows: &[CurveRow]) -> crate::plot::Drawn {
        let col = |f: fn(&CurveRow) -> f64| rows.iter().map(f).collect::<Vec<_>>();
        crate::plot::plot(
            &self.path("curves.png"),
            &col(|r| r.samples as f64),
            &col(|r| r.loss),
            &col(|r| r.coverage),
        )
    }
}
