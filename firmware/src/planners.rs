//! Planners by name. `frontier`, `orbit` and `random` come from the core; `policy` (the
//! learned planner, an ONNX model run by tract) plugs in through [`load_policy`].

use std::path::Path;

use hestia_core::planner::{
    Frontier, FrontierConfig, Orbit, PlanContext, PlanError, Planner, RandomViews, Viewpoint,
};
use thiserror::Error;

use crate::config::{Config, PlannerName};
use crate::mission::G;
use crate::policy::PolicyPlanner;

/// A boxed planner the mission can own.
pub type BoxedPlanner = Box<dyn Planner<G> + Send>;

/// Why a planner could not be built (the caller falls back to `frontier`).
#[derive(Debug, Error)]
pub enum PlannerBuildError {
    /// `policy` without a model.
    #[error("planner `policy` needs a model (planner.model or --model)")]
    NoModel,
    /// The model could not be loaded or does not fit the observation contract.
    #[error("policy model {path}: {reason}")]
    Policy {
        /// The model file.
        path: String,
        /// What was wrong.
        reason: String,
    },
}

/// The fallback planner, seeded.
pub fn frontier(seed: u64) -> Frontier<G> {
    Frontier::new(FrontierConfig::default(), seed)
}

/// Builds the planner `name` for the configuration.
pub fn build(name: PlannerName, config: &Config) -> Result<BoxedPlanner, PlannerBuildError> {
    let seed = config.mission.seed;
    Ok(match name {
        PlannerName::Frontier => Box::new(frontier(seed)),
        PlannerName::Orbit => Box::new(Orbit::default()),
        PlannerName::Random => Box::new(RandomViews::new(seed)),
        PlannerName::Fail => Box::new(Failing),
        PlannerName::Policy => {
            let model = config
                .planner
                .model
                .as_deref()
                .ok_or(PlannerBuildError::NoModel)?;
            load_policy(model)?
        }
    })
}

/// A planner that always errors (`fail`): exercises the fallback to `frontier` end to end.
#[derive(Debug, Clone, Copy, Default)]
pub struct Failing;

impl Planner<G> for Failing {
    fn name(&self) -> &'static str {
        "fail"
    }

    fn plan(&mut self, _ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        Err(PlanError::failed("the `fail` test planner always fails"))
    }
}

/// Loads the learned planner: `model` is read, checked against the core's observation
/// contract (metadata, input shapes) and optimised by tract. A refused model is an error
/// here; the caller logs it and flies `frontier`.
pub fn load_policy(model: &Path) -> Result<BoxedPlanner, PlannerBuildError> {
    let p = PolicyPlanner::<G>::load(model).map_err(|e| PlannerBuildError::Policy {
        path: model.display().to_string(),
        reason: e.to_string(),
    })?;
    log::info!(
        "policy {}: {}",
        model.display(),
        p.model()
            .info()
            .metadata
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    Ok(Box::new(p))
}
