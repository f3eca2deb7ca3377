//! Planners by name. `frontier`, `orbit` and `random` come from the core; `policy` (the
//! learned planner, an ONNX model run by tract) plugs in through [`load_policy`]. The one
//! fallback path around whichever flies is [`crate::fallback`].

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use hestia_core::DEFAULT_G;
use hestia_core::planner::{
    Frontier, FrontierConfig, Orbit, PlanContext, PlanError, Planner, RandomViews, Viewpoint,
};
use serde::Deserialize;
use thiserror::Error;

use crate::policy::PolicyPlanner;

/// Grid resolution flown onboard (the paper's, and the default model's).
pub const G: usize = DEFAULT_G;

/// A boxed planner the mission can own.
pub type BoxedPlanner = Box<dyn Planner<G> + Send>;

/// The onboard planners, as the configuration and every command line spell them.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Hash)]
#[serde(rename_all = "lowercase")]
pub enum PlannerName {
    /// The classical next-best-view planner (also the fallback).
    Frontier,
    /// Rings around the scene.
    Orbit,
    /// Random flyable views.
    Random,
    /// The learned policy (an ONNX model).
    Policy,
    /// A planner that always errors: the fallback path, for tests (`fail`).
    Fail,
    /// `frontier`, two seconds late: the planning deadline, for tests (`slow`).
    Slow,
}

impl PlannerName {
    /// Every name, in the order help texts list them.
    pub const ALL: [PlannerName; 6] = [
        Self::Frontier,
        Self::Orbit,
        Self::Random,
        Self::Policy,
        Self::Fail,
        Self::Slow,
    ];

    /// The name as the command line spells it.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Frontier => "frontier",
            Self::Orbit => "orbit",
            Self::Random => "random",
            Self::Policy => "policy",
            Self::Fail => "fail",
            Self::Slow => "slow",
        }
    }
}

impl fmt::Display for PlannerName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name no onboard planner has.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown planner {0:?}; known: {known}", known = PlannerName::ALL.map(|n| n.as_str()).join(", "))]
pub struct UnknownPlanner(pub String);

impl FromStr for PlannerName {
    type Err = UnknownPlanner;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|n| n.as_str() == s)
            .ok_or_else(|| UnknownPlanner(s.into()))
    }
}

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

/// The classical planner, seeded (what flies when another planner cannot).
pub fn frontier(seed: u64) -> Frontier<G> {
    Frontier::new(FrontierConfig::default(), seed)
}

/// Builds the planner `name`, seeded; `policy` loads `model`.
pub fn build(
    name: PlannerName,
    seed: u64,
    model: Option<&Path>,
) -> Result<BoxedPlanner, PlannerBuildError> {
    Ok(match name {
        PlannerName::Frontier => Box::new(frontier(seed)),
        PlannerName::Orbit => Box::new(Orbit::default()),
        PlannerName::Random => Box::new(RandomViews::new(seed)),
        PlannerName::Fail => Box::new(Failing),
        PlannerName::Slow => Box::new(Slow(frontier(seed))),
        PlannerName::Policy => load_policy(model.ok_or(PlannerBuildError::NoModel)?)?,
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

/// How long the `slow` test planner takes over each plan.
pub const SLOW_PLAN: std::time::Duration = std::time::Duration::from_secs(2);

/// `frontier`, [`SLOW_PLAN`] late (`slow`): a planner that overruns any sane deadline,
/// as a huge model or a wedged one would. It really sleeps: on the flight loop it would
/// hold the setpoint stream, which is what the planner thread is for.
#[derive(Debug, Clone)]
pub struct Slow(pub Frontier<G>);

impl Planner<G> for Slow {
    fn name(&self) -> &'static str {
        "slow"
    }

    fn plan(&mut self, ctx: &PlanContext<'_, G>) -> Result<Viewpoint, PlanError> {
        std::thread::sleep(SLOW_PLAN);
        self.0.plan(ctx)
    }

    fn reset(&mut self, seed: u64) {
        self.0.reset(seed);
    }

    fn considered(&self) -> &[Viewpoint] {
        self.0.considered()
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
