//! Hestia trainer: the hierarchical policy network (burn), its ONNX exporter, and the
//! listwise candidate ranker and PPO trainers.

pub mod batch;
pub mod buffer;
pub mod config;
pub mod env;
pub mod model;
pub mod onnx;
pub mod plot;
pub mod run;
pub mod sim_env;
pub mod testing;
pub mod trainer;

pub use config::PolicyConfig;
pub use model::{PolicyNet, PolicyOutput};
pub use onnx::{ExportInfo, export_policy};
pub use run::{Algo, RunDir, TrainConfig};
pub use trainer::{TrainError, TrainSummary, Trainer, train};

/// The burn version the network is written against, for callers that load checkpoints.
pub use burn;
