//! Planners by name, as the command line spells them.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use std::fmt;
use std::str::FromStr;

use anyhow::{Context as _, Result, bail};
use hestia_core::DEFAULT_G;
use hestia_core::planner::Planner;
use hestia_firmware::fallback::PlannerWithFallback;
use hestia_firmware::planners::PlannerName;
use hestia_firmware::policy::{PolicyModel, PolicyPlanner};
use hestia_sim::env::PlacedScene;
use hestia_sim::oracle::{Oracle, OracleConfig};

/// A planner the host can run: every onboard planner (the firmware's names, flown through
/// the firmware's one fallback path, as on the vehicle), and the oracle, which reads the
/// simulator's ground truth and so cannot fly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum HostPlanner {
    /// A planner the vehicle can fly.
    Onboard(PlannerName),
    /// The ground-truth greedy oracle (simulation only).
    Oracle,
}

impl HostPlanner {
    /// Every planner, in the order help texts list them.
    pub const ALL: [HostPlanner; 6] = [
        Self::Onboard(PlannerName::Orbit),
        Self::Onboard(PlannerName::Random),
        Self::Onboard(PlannerName::Frontier),
        Self::Oracle,
        Self::Onboard(PlannerName::Policy),
        Self::Onboard(PlannerName::Fail),
    ];

    /// The name as the command line spells it.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Onboard(n) => n.as_str(),
            Self::Oracle => "oracle",
        }
    }

    fn known() -> String {
        Self::ALL.map(|p| p.as_str()).join(", ")
    }
}

impl fmt::Display for HostPlanner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for HostPlanner {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self> {
        match Self::ALL.into_iter().find(|p| p.as_str() == s) {
            Some(p) => Ok(p),
            None => bail!("unknown planner {s:?}; known: {}", Self::known()),
        }
    }
}

/// The shipped model, relative to the repository root.
pub const DEFAULT_MODEL: &str = "models/hestia-default.onnx";

/// The shipped model if it can be found: under the working directory, else under an
/// ancestor of this executable (`target/release/hestia` sits two levels below the root).
pub fn default_model() -> Option<PathBuf> {
    let cwd = Path::new(DEFAULT_MODEL);
    if cwd.is_file() {
        return Some(cwd.to_path_buf());
    }
    let exe = std::env::current_exe().ok()?;
    exe.ancestors()
        .skip(1)
        .take(4)
        .map(|d| d.join(DEFAULT_MODEL))
        .find(|p| p.is_file())
}

/// What a planner may need besides its name, prepared once for many episodes.
#[derive(Debug, Clone, Default)]
pub struct PlannerOptions {
    /// The checked, optimised model for `policy` (loaded once, shared by episodes).
    policy: Option<PolicyModel>,
}

impl PlannerOptions {
    /// Loads what `names` need: for `policy`, `model` or else the shipped default model.
    /// A model that fails its checks is an error here, before any episode runs.
    pub fn prepare(names: &[String], model: Option<&Path>) -> Result<Self> {
        let policy = HostPlanner::Onboard(PlannerName::Policy).as_str();
        if !names.iter().any(|n| n == policy) {
            return Ok(Self::default());
        }
        let path = match model {
            Some(p) => p.to_path_buf(),
            None => default_model().with_context(|| {
                format!("planner `policy` needs --model FILE ({DEFAULT_MODEL} was not found)")
            })?,
        };
        let m = PolicyModel::load(&path, DEFAULT_G)
            .with_context(|| format!("loading policy {}", path.display()))?;
        Ok(Self { policy: Some(m) })
    }
}

/// A planner for one episode on `placed` (the oracle reads its ground truth).
pub fn build(
    name: &str,
    placed: &Arc<PlacedScene<DEFAULT_G>>,
    seed: u64,
    opts: &PlannerOptions,
) -> Result<Box<dyn Planner<DEFAULT_G> + Send>> {
    Ok(match name.parse::<HostPlanner>()? {
        HostPlanner::Oracle => Box::new(Oracle::new(OracleConfig::default(), placed.clone(), seed)),
        HostPlanner::Onboard(PlannerName::Policy) => {
            let model = opts
                .policy
                .clone()
                .context("planner `policy` was not prepared with a model")?;
            let policy = Box::new(PolicyPlanner::<DEFAULT_G>::new(model)?);
            Box::new(PlannerWithFallback::new(PlannerName::Policy, policy, seed))
        }
        HostPlanner::Onboard(n) => {
            let p = hestia_firmware::planners::build(n, seed, None)?;
            Box::new(PlannerWithFallback::new(n, p, seed))
        }
    })
}

/// Splits and checks a comma-separated planner list.
pub fn parse_list(list: &str) -> Result<Vec<String>> {
    let names: Vec<String> = list
        .split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect();
    if names.is_empty() {
        bail!("no planner given");
    }
    for n in &names {
        n.parse::<HostPlanner>()?;
    }
    Ok(names)
}
