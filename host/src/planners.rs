//! Planners by name, as the command line spells them.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context as _, Result, bail};
use hestia_core::DEFAULT_G;
use hestia_core::planner::{Frontier, FrontierConfig, Orbit, Planner, RandomViews};
use hestia_firmware::policy::{PolicyModel, PolicyOrFallback, PolicyPlanner};
use hestia_sim::env::PlacedScene;
use hestia_sim::oracle::{Oracle, OracleConfig};

/// Names `--planner` accepts.
pub const NAMES: &[&str] = &["orbit", "random", "frontier", "oracle", "policy"];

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
        if !names.iter().any(|n| n == "policy") {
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

/// A planner for one episode on `placed` (simulator planners read its ground truth).
pub fn build(
    name: &str,
    placed: &Arc<PlacedScene<DEFAULT_G>>,
    seed: u64,
    opts: &PlannerOptions,
) -> Result<Box<dyn Planner<DEFAULT_G> + Send>> {
    Ok(match name {
        "orbit" => Box::new(Orbit::default()),
        "random" => Box::new(RandomViews::new(seed)),
        "frontier" => Box::new(Frontier::<DEFAULT_G>::new(FrontierConfig::default(), seed)),
        "oracle" => Box::new(Oracle::new(OracleConfig::default(), placed.clone(), seed)),
        // As on the vehicle: a failed inference plans that view with `frontier`.
        "policy" => {
            let model = opts
                .policy
                .clone()
                .context("planner `policy` was not prepared with a model")?;
            let mut p = PolicyOrFallback::new(Some(PolicyPlanner::<DEFAULT_G>::new(model)?));
            p.reset(seed);
            Box::new(p)
        }
        other => bail!("unknown planner {other:?}; known: {}", NAMES.join(", ")),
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
        if !NAMES.contains(&n.as_str()) {
            bail!("unknown planner {n:?}; known: {}", NAMES.join(", "));
        }
    }
    Ok(names)
}
