//! `hestia scan`: one episode in-process, printing each view as it goes.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::Args;
use hestia_sim::dataset::SceneArgs;
use hestia_sim::env::{EnvConfig, EvalEnv, PlacedScene};
use hestia_sim::episode::{EpisodeOutcome, ViewRecord, run_episode};
use hestia_sim::placement::Placement;
use hestia_sim::truth::TruthOptions;

use crate::bench::parse_positions;
use crate::planner_arg::{self, PlannerOptions};

/// Arguments of `hestia scan`.
#[derive(Debug, Args)]
pub struct ScanArgs {
    /// The scene.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Planner name.
    #[arg(long, default_value = "frontier")]
    pub planner: String,
    /// Views, the first included.
    #[arg(long, default_value_t = 30)]
    pub views: usize,
    /// Object position `tx,ty`.
    #[arg(long, default_value = "0,0")]
    pub position: String,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// ONNX model for `--planner policy`.
    #[arg(long)]
    pub model: Option<PathBuf>,
}

/// Runs the scan, printing as it goes.
pub fn run(args: &ScanArgs) -> Result<()> {
    if args.views == 0 {
        bail!("--views must be at least 1");
    }
    let source = args.scene.source()?;
    let placement: Placement = parse_positions(&args.position)?[0];
    let mesh = source
        .load_placed(&placement)
        .with_context(|| format!("loading {}", source.name()))?;
    let topts = TruthOptions {
        seed: args.seed,
        ..TruthOptions::default()
    };
    let placed = Arc::new(
        PlacedScene::new(&mesh, &hestia_core::SceneBox::default(), &topts)
            .context("building ground truth")?,
    );
    let mut planner = planner_arg::build(
        &args.planner,
        &placed,
        args.seed,
        &PlannerOptions::prepare(std::slice::from_ref(&args.planner), args.model.as_deref())?,
    )?;
    let mut env = EvalEnv::new(EnvConfig::default(), args.views)?;
    env.reset_eval(placed.clone());
    println!(
        "scanning {} ({} triangles) at ({}, {}) with {}, {} views",
        source.name(),
        mesh.len(),
        placement.tx,
        placement.ty,
        args.planner,
        args.views
    );
    println!(
        "{:>4}  {:>7} {:>7} {:>6} {:>6}  {:>7} {:>6} {:>7} {:>7} {:>8}",
        "view", "x", "y", "z", "yaw", "pitch", "CR%", "CR1m%", "faceCR%", "pointCR%"
    );
    let outcome = run_episode(&mut env, planner.as_mut(), args.seed, print_view);
    print_final(&outcome);
    if let Some(e) = outcome.error {
        bail!("episode stopped early: {e}");
    }
    Ok(())
}

/// One view's line.
fn print_view(v: &ViewRecord) {
    let p = v.pose;
    println!(
        "{:>4}  {:>7.2} {:>7.2} {:>6.2} {:>6.1}  {:>7.1} {:>6} {:>7.1} {:>7.1} {:>8.1}  ({:.1} ms{}{}{})",
        v.view,
        p[0],
        p[1],
        p[2],
        p[3].to_degrees(),
        p[4].to_degrees(),
        pct(v.cr),
        v.cr_1m,
        v.face_cr,
        v.point_cr,
        v.plan_ms,
        if v.repeat { ", repeat" } else { "" },
        if v.crossings > 0 {
            ", the route crosses the object"
        } else {
            ""
        },
        if v.crash { ", crash" } else { "" }
    );
}

/// The episode's last line: every metric at its last view.
fn print_final(outcome: &EpisodeOutcome) {
    if let Some(last) = outcome.views.last() {
        let cd = outcome.chamfer.map(|(_, c)| c);
        let auc = hestia_sim::metrics::auc_percent(
            &outcome
                .views
                .iter()
                .map(|v| v.cr.unwrap_or(0.0) / 100.0)
                .collect::<Vec<_>>(),
        );
        println!(
            "final: CR {}%  CR at 1 m {:.1}%  face CR {:.1}%  point CR {:.1}%  CD {} (accuracy {}, completeness {})  AUC {:.1}%",
            pct(last.cr),
            last.cr_1m,
            last.face_cr,
            last.point_cr,
            cm(cd.map(|c| c.total_cm())),
            cm(cd.map(|c| c.accuracy_cm)),
            cm(cd.map(|c| c.completeness_cm)),
            auc
        );
    }
}

fn pct(x: Option<f32>) -> String {
    x.map_or_else(|| "-".into(), |c| format!("{c:.1}"))
}

fn cm(x: Option<f32>) -> String {
    x.map_or_else(|| "-".into(), |c| format!("{c:.1} cm"))
}
