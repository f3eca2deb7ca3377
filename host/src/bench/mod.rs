//! `hestia bench`: every (mesh, position, planner) episode of the evaluation protocol,
//! in parallel, written to `results.json`, `results.csv`, `summary.md` and
//! `cr_curves.png`. Same seed, same numbers: each episode's seed derives from the run
//! seed and the episode's indices, never from scheduling.

pub mod plot;
pub mod report;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use hestia_sim::dataset::{MeshSource, open_sources};
use hestia_sim::env::{EnvConfig, EvalEnv, PlacedScene};
use hestia_sim::episode::run_episode;
use hestia_sim::placement::{EVAL_POSITIONS, Placement};
use hestia_sim::truth::TruthOptions;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::planners::{self, PlannerOptions};
use report::{EpisodeRecord, Results};

/// Arguments of `hestia bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// A mesh manifest (.tsv), a folder of meshes, or `procedural:houses` / `procedural:objects`.
    #[arg(long)]
    pub meshes: String,
    /// Comma-separated planners.
    #[arg(long, default_value = "orbit,frontier,oracle")]
    pub planners: String,
    /// Views per episode, the first included.
    #[arg(long, default_value_t = 30)]
    pub views: usize,
    /// `all` (the five evaluation positions), `centre`, or `tx,ty[;tx,ty...]`.
    #[arg(long, default_value = "all")]
    pub positions: String,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Use only the first N meshes.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Number of scenes for `procedural:*`.
    #[arg(long, default_value_t = 8)]
    pub count: usize,
    /// ONNX model for the `policy` planner (default: models/hestia-default.onnx).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Fusion pixel stride (1 = every pixel, as in the paper).
    #[arg(long, default_value_t = 1)]
    pub stride: u32,
}

/// Parses `--positions`.
pub fn parse_positions(s: &str) -> Result<Vec<Placement>> {
    match s {
        "all" => Ok(EVAL_POSITIONS
            .iter()
            .map(|&(x, y)| Placement::at(x, y))
            .collect()),
        "centre" | "center" => Ok(vec![Placement::at(0.0, 0.0)]),
        list => list
            .split(';')
            .map(|p| {
                let (x, y) = p
                    .split_once(',')
                    .with_context(|| format!("position {p:?} is not tx,ty"))?;
                let (x, y): (f32, f32) = (x.trim().parse()?, y.trim().parse()?);
                if !(x.is_finite() && y.is_finite() && x.abs() <= 6.0 && y.abs() <= 6.0) {
                    bail!("position {p:?} must be finite and within 6 m of the centre");
                }
                Ok(Placement::at(x, y))
            })
            .collect(),
    }
}

/// A stable seed for one episode (splitmix of the indices).
fn episode_seed(run: u64, mesh: usize, pos: usize, planner: usize) -> u64 {
    let mut r = hestia_core::rng::SplitMix64::new(
        run ^ ((mesh as u64) << 32) ^ ((pos as u64) << 16) ^ planner as u64,
    );
    r.next_u64()
}

struct Job {
    mesh_index: usize,
    source: MeshSource,
    pos_index: usize,
    placement: Placement,
}

/// Runs the benchmark; returns the results it wrote.
pub fn run(args: &BenchArgs, command: String) -> Result<Results> {
    let started = Instant::now();
    let planner_names = planners::parse_list(&args.planners)?;
    if args.views == 0 {
        bail!("--views must be at least 1");
    }
    if args.stride == 0 {
        bail!("--stride must be at least 1");
    }
    let mut sources = open_sources(&args.meshes, args.count)
        .with_context(|| format!("opening {}", args.meshes))?;
    if let Some(n) = args.limit {
        sources.truncate(n);
    }
    if sources.is_empty() {
        bail!("{} holds no mesh", args.meshes);
    }
    let positions = parse_positions(&args.positions)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let cfg = EnvConfig {
        fusion_stride: args.stride,
        ..EnvConfig::default()
    };
    let opts = PlannerOptions::prepare(&planner_names, args.model.as_deref())?;

    let jobs: Vec<Job> = sources
        .iter()
        .enumerate()
        .flat_map(|(mi, s)| {
            positions.iter().enumerate().map(move |(pi, p)| Job {
                mesh_index: mi,
                source: s.clone(),
                pos_index: pi,
                placement: *p,
            })
        })
        .collect();
    let total = (jobs.len() * planner_names.len()) as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} episodes  {per_sec}  ETA {eta}  {msg}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()?;
    let mut episodes: Vec<EpisodeRecord> = pool.install(|| {
        jobs.par_iter()
            .flat_map_iter(|job| {
                let recs = run_job(job, &planner_names, args, &cfg, &opts);
                bar.inc(recs.len() as u64);
                bar.set_message(job.source.name());
                recs
            })
            .collect()
    });
    bar.finish_and_clear();
    // Parallel collection keeps job order, but sort anyway so files never depend on it.
    episodes.sort_by(|a, b| {
        (&a.mesh, &a.planner).cmp(&(&b.mesh, &b.planner)).then(
            a.position
                .partial_cmp(&b.position)
                .unwrap_or(std::cmp::Ordering::Equal),
        )
    });
    let summary = report::summarise_all(&episodes, args.views);
    let results = Results {
        command,
        seed: args.seed,
        views: args.views,
        wall_s: started.elapsed().as_secs_f64(),
        episodes,
        summary,
    };
    report::write_json(&results, &args.out)?;
    report::write_csv(&results, &args.out)?;
    report::write_markdown(&results, &args.out)?;
    plot::write_curves(
        &results.episodes,
        args.views,
        &args.out.join("cr_curves.png"),
    )?;
    Ok(results)
}

/// All planners' episodes on one (mesh, position); a mesh that fails to load or place
/// fails each of them, with its reason.
fn run_job(
    job: &Job,
    planners: &[String],
    args: &BenchArgs,
    cfg: &EnvConfig,
    opts: &PlannerOptions,
) -> Vec<EpisodeRecord> {
    let name = job.source.name();
    let category = job.source.category().to_string();
    let pos = [job.placement.tx, job.placement.ty];
    let placed = job
        .source
        .load_placed(&job.placement)
        .map_err(|e| format!("mesh did not load: {e}"))
        .and_then(|mesh| {
            let topts = TruthOptions {
                seed: args.seed,
                ..TruthOptions::default()
            };
            PlacedScene::new(&mesh, &hestia_core::SceneBox::default(), &topts)
                .map_err(|e| format!("ground truth failed: {e}"))
        })
        .map(Arc::new);
    let placed = match placed {
        Ok(p) => p,
        Err(why) => {
            return planners
                .iter()
                .map(|p| EpisodeRecord::failed(&name, &category, pos, p, why.clone()))
                .collect();
        }
    };
    planners
        .iter()
        .enumerate()
        .map(|(k, planner_name)| {
            let seed = episode_seed(args.seed, job.mesh_index, job.pos_index, k);
            let t = Instant::now();
            let mut rec = EpisodeRecord::failed(&name, &category, pos, planner_name, String::new());
            let outcome =
                planners::build(planner_name, &placed, seed, opts).and_then(|mut planner| {
                    let mut env = EvalEnv::new(*cfg, args.views, seed)?;
                    env.reset_eval(placed.clone());
                    Ok(run_episode(&mut env, planner.as_mut(), seed, |_| {}))
                });
            match outcome {
                Ok(o) => {
                    rec.views = o.views;
                    rec.cd_cm = o.cd_cm;
                    rec.failure = o.error.map(|e| e.to_string());
                }
                Err(e) => rec.failure = Some(format!("{e:#}")),
            }
            rec.wall_s = t.elapsed().as_secs_f64();
            rec
        })
        .collect()
}
