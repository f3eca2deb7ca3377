//! Planners by name, as the command line spells them.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Result, bail};
use hestia_core::DEFAULT_G;
use hestia_core::planner::{Frontier, FrontierConfig, Orbit, Planner, RandomViews};
use hestia_sim::env::PlacedScene;
use hestia_sim::oracle::{Oracle, OracleConfig};

/// Names `--planner` accepts.
pub const NAMES: &[&str] = &["orbit", "random", "frontier", "oracle"];

/// What a planner may need besides its name.
#[derive(Debug, Clone, Default)]
pub struct PlannerOptions {
    /// ONNX model for `policy`.
    pub model: Option<PathBuf>,
}

/// A planner for one episode on `placed` (simulator planners read its ground truth).
pub fn build(
    name: &str,
    placed: &Arc<PlacedScene<DEFAULT_G>>,
    seed: u64,
    _opts: &PlannerOptions,
) -> Result<Box<dyn Planner<DEFAULT_G> + Send>> {
    Ok(match name {
        "orbit" => Box::new(Orbit::default()),
        "random" => Box::new(RandomViews::new(seed)),
        "frontier" => Box::new(Frontier::<DEFAULT_G>::new(FrontierConfig::default(), seed)),
        "oracle" => Box::new(Oracle::new(OracleConfig::default(), placed.clone(), seed)),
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
        if !NAMES.contains(&n.as_str()) && n != "policy" {
            bail!("unknown planner {n:?}; known: {}", NAMES.join(", "));
        }
    }
    Ok(names)
}
