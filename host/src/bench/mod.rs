//! `hestia bench`: every (mesh, position, planner, repetition) episode of the
//! evaluation protocol, placements in parallel, with each placement's ceiling, written
//! to `results.json`, `results.csv`, `summary.md` and `cr_curves.png`. Same seed, same
//! numbers: each episode's seed derives from the run seed, the planner's and mesh's
//! names, the position and the repetition, never from the order of the inputs or from
//! scheduling, so any `--jobs` and any order of `--planners` or of the manifest give
//! the same results.

mod args;
pub mod files;
pub mod plot;
pub mod report;
pub mod stats;
pub mod summary;

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use hestia_core::{DEFAULT_G, Intrinsics};
use hestia_sim::ceiling::{Ceiling, ceiling};
use hestia_sim::dataset::{MeshSource, open_sources};
use hestia_sim::env::{EnvConfig, EvalEnv, PlacedScene};
use hestia_sim::episode::run_episode;
use hestia_sim::evalgrid::EXACT_VIEWS;
use hestia_sim::mesh::TriMesh;
use hestia_sim::placement::Placement;
use hestia_sim::recon::ReconConfig;
use hestia_sim::truth::TruthOptions;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::planner_arg::{self, PlannerOptions};
use report::{CeilingRecord, ChamferRecord, EpisodeRecord, Results};
use summary::SummaryContext;

pub use args::{BenchArgs, parse_positions};

/// FNV-1a, 64 bits: a stable hash (std's `DefaultHasher` may change between releases).
fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The seed of one episode, from what the episode is: never from the order of
/// `--planners`, of the manifest, or of scheduling.
pub fn episode_seed(
    run: u64,
    planner: &str,
    mesh: &str,
    position: [f32; 2],
    repetition: usize,
) -> u64 {
    let key = format!(
        "{planner}\0{mesh}\0{},{}\0{repetition}",
        position[0], position[1]
    );
    hestia_core::rng::SplitMix64::new(run ^ fnv1a(key.into_bytes())).next_u64()
}

/// The evaluation grid's subdivision for a cell edge of `res` metres.
fn eval_subdiv(res: f32) -> Result<usize> {
    let k = (1.0 / res).round();
    if !(res.is_finite() && res > 0.0 && (1.0..=16.0).contains(&k) && (k * res - 1.0).abs() < 1e-3)
    {
        bail!("--eval-resolution {res} must be 1/k m for k in 1..=16 (1, 0.5, 0.25, 0.2, ...)");
    }
    Ok(k as usize)
}

/// One placement: a mesh at a position, with every episode run on it.
struct Job {
    source: MeshSource,
    placement: Placement,
}

/// What one placement produced.
struct JobOutput {
    episodes: Vec<EpisodeRecord>,
    ceiling: Option<CeilingRecord>,
    /// The placement has no counted evaluation cell.
    uncountable: bool,
}

/// Runs the benchmark; returns the results it wrote.
pub fn run(args: &BenchArgs, command: String) -> Result<Results> {
    let started = Instant::now();
    let planner_names = check_args(args)?;
    let subdiv = eval_subdiv(args.eval_resolution)?;
    let sources = open_meshes(args)?;
    let positions = parse_positions(&args.positions)?;
    create_dirs(args)?;
    let cfg = env_config(args)?;
    let opts = PlannerOptions::prepare(&planner_names, args.model.as_deref())?;
    let repetitions = |p: &str| {
        if p == "oracle" {
            args.oracle_seeds.unwrap_or(args.seeds)
        } else {
            args.seeds
        }
    };
    let per_job: usize = planner_names.iter().map(|p| repetitions(p)).sum();

    let jobs = placements(&sources, &positions);
    let bar = progress_bar((jobs.len() * per_job) as u64);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()?;
    let ctx = JobContext {
        args,
        cfg: &cfg,
        opts: &opts,
        planners: &planner_names,
        repetitions: &repetitions,
        subdiv,
        bar: &bar,
    };
    let outputs: Vec<JobOutput> =
        pool.install(|| jobs.par_iter().map(|job| run_job(job, &ctx)).collect());
    bar.finish_and_clear();

    let (episodes, ceilings, excluded) = gather(&jobs, outputs);
    let results = assemble(args, command, started, episodes, ceilings, excluded);
    write_files(&results, &args.out)?;
    Ok(results)
}

/// Checks the numeric arguments; returns the planners' names.
fn check_args(args: &BenchArgs) -> Result<Vec<String>> {
    let planner_names = planner_arg::parse_list(&args.planners)?;
    if args.views == 0 {
        bail!("--views must be at least 1");
    }
    if args.views > EXACT_VIEWS {
        bail!(
            "--views must be at most {EXACT_VIEWS} (the evaluation grid's hit rule is exact up to there)"
        );
    }
    if args.stride == 0 {
        bail!("--stride must be at least 1");
    }
    if args.seeds == 0 || args.oracle_seeds == Some(0) {
        bail!("--seeds and --oracle-seeds must be at least 1");
    }
    Ok(planner_names)
}

/// The meshes of `--meshes`, cut to `--limit`; at least one.
fn open_meshes(args: &BenchArgs) -> Result<Vec<MeshSource>> {
    let mut sources = open_sources(&args.meshes, args.count)
        .with_context(|| format!("opening {}", args.meshes))?;
    if let Some(n) = args.limit {
        sources.truncate(n);
    }
    if sources.is_empty() {
        bail!("{} holds no mesh", args.meshes);
    }
    Ok(sources)
}

/// Creates the output folder and, unless ceilings are skipped, the ceiling cache.
fn create_dirs(args: &BenchArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    if !args.no_ceiling {
        std::fs::create_dir_all(&args.ceiling_cache)
            .with_context(|| format!("creating {}", args.ceiling_cache.display()))?;
    }
    Ok(())
}

/// The environment: the default one with `--stride`, a square `--eval-size` metric
/// camera and the reconstruction of `--recon-voxel` (none with `--no-recon`).
fn env_config(args: &BenchArgs) -> Result<EnvConfig> {
    if !(16..=4096).contains(&args.eval_size) {
        bail!("--eval-size must be in 16..=4096 pixels");
    }
    let d = EnvConfig::default();
    let recon = (!args.no_recon).then_some(ReconConfig {
        voxel_m: args.recon_voxel,
        ..ReconConfig::default()
    });
    if recon.is_some_and(|r| !r.is_valid()) {
        bail!("--recon-voxel must be at least 0.005 m");
    }
    Ok(EnvConfig {
        fusion_stride: args.stride,
        recon,
        eval_camera: Intrinsics {
            min_range: d.eval_camera.min_range,
            ..d.camera.scaled(args.eval_size, args.eval_size)
        },
        ..d
    }
    .with_camera(args.camera))
}

/// Every (mesh, position) placement, mesh-major.
fn placements(sources: &[MeshSource], positions: &[Placement]) -> Vec<Job> {
    sources
        .iter()
        .flat_map(|s| {
            positions.iter().map(move |p| Job {
                source: s.clone(),
                placement: *p,
            })
        })
        .collect()
}

/// The progress bar over `episodes` episodes.
fn progress_bar(episodes: u64) -> ProgressBar {
    let bar = ProgressBar::new(episodes);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} episodes  {per_sec}  ETA {eta}  {msg}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar
}

/// Every job's episodes and ceilings, sorted so that the files never depend on
/// scheduling or on the order of the inputs, and the meshes without a counted
/// evaluation cell (warned about).
fn gather(
    jobs: &[Job],
    outputs: Vec<JobOutput>,
) -> (Vec<EpisodeRecord>, Vec<CeilingRecord>, Vec<String>) {
    let mut episodes = Vec::new();
    let mut ceilings = Vec::new();
    let mut excluded: Vec<String> = Vec::new();
    for (job, out) in jobs.iter().zip(outputs) {
        episodes.extend(out.episodes);
        ceilings.extend(out.ceiling);
        let name = job.source.name();
        if out.uncountable && !excluded.contains(&name) {
            excluded.push(name);
        }
    }
    excluded.sort();
    for m in &excluded {
        eprintln!(
            "warning: {m} has no evaluation cell at or above 1 m (a flat object): reported, left out of the means"
        );
    }
    episodes.sort_by(|a, b| {
        (&a.mesh, &a.planner, a.repetition)
            .cmp(&(&b.mesh, &b.planner, b.repetition))
            .then(a.position[0].total_cmp(&b.position[0]))
            .then(a.position[1].total_cmp(&b.position[1]))
    });
    ceilings.sort_by(|a, b| {
        a.mesh
            .cmp(&b.mesh)
            .then(a.position[0].total_cmp(&b.position[0]))
            .then(a.position[1].total_cmp(&b.position[1]))
    });
    (episodes, ceilings, excluded)
}

/// The results of the run: its settings, the summaries and pairings, and the records.
fn assemble(
    args: &BenchArgs,
    command: String,
    started: Instant,
    episodes: Vec<EpisodeRecord>,
    ceilings: Vec<CeilingRecord>,
    excluded: Vec<String>,
) -> Results {
    let sctx = SummaryContext {
        views: args.views,
        ceilings: &ceilings,
        excluded: &excluded,
    };
    Results {
        command,
        seed: args.seed,
        views: args.views,
        seeds: args.seeds,
        eval_resolution: args.eval_resolution,
        recon_voxel_m: (!args.no_recon).then_some(args.recon_voxel),
        camera: args.camera.name().to_string(),
        baseline: args.baseline.clone(),
        wall_s: started.elapsed().as_secs_f64(),
        cost: summary::cost(&episodes, &ceilings),
        summary: summary::summarise_all(&episodes, &sctx),
        categories: summary::summarise_categories(&episodes, &sctx),
        paired: summary::pair_all(&episodes, &sctx, &args.baseline),
        excluded,
        ceilings,
        episodes,
    }
}

/// Writes `results.json`, `results.csv`, `summary.md` and `cr_curves.png` into `out`.
fn write_files(results: &Results, out: &Path) -> Result<()> {
    files::write_json(results, out)?;
    files::write_csv(results, out)?;
    files::write_markdown(results, out)?;
    plot::write_curves(results, &out.join("cr_curves.png"))
}

/// What every job shares.
struct JobContext<'a> {
    args: &'a BenchArgs,
    cfg: &'a EnvConfig,
    opts: &'a PlannerOptions,
    planners: &'a [String],
    repetitions: &'a (dyn Fn(&str) -> usize + Sync),
    subdiv: usize,
    bar: &'a ProgressBar,
}

/// Every episode on one placement; a mesh that fails to load or place fails each of
/// them, with its reason.
fn run_job(job: &Job, ctx: &JobContext<'_>) -> JobOutput {
    let name = job.source.name();
    let category = job.source.category().to_string();
    let pos = [job.placement.tx, job.placement.ty];
    let total: usize = ctx.planners.iter().map(|p| (ctx.repetitions)(p)).sum();
    let mesh = job
        .source
        .load_placed(&job.placement)
        .map_err(|e| format!("mesh did not load: {e}"));
    let placed = mesh.as_ref().map_err(Clone::clone).and_then(|mesh| {
        let topts = TruthOptions {
            seed: ctx.args.seed,
            eval_subdiv: ctx.subdiv,
            ..TruthOptions::default()
        };
        PlacedScene::new(mesh, &hestia_core::SceneBox::default(), &topts)
            .map(Arc::new)
            .map_err(|e| format!("ground truth failed: {e}"))
    });
    let placed = match placed {
        Ok(p) => p,
        Err(why) => {
            ctx.bar.inc(total as u64);
            return failed_job(&name, &category, pos, &why, ctx);
        }
    };
    ctx.bar.set_message(name.clone());
    let ceiling = match &mesh {
        Ok(mesh) if !ctx.args.no_ceiling => job_ceiling(mesh, &placed, &name, pos, ctx),
        _ => None,
    };
    let mut episodes = Vec::with_capacity(total);
    for planner_name in ctx.planners {
        for r in 0..(ctx.repetitions)(planner_name) {
            episodes.push(run_one(
                &placed,
                &name,
                &category,
                pos,
                planner_name,
                r,
                ctx,
            ));
            ctx.bar.inc(1);
        }
    }
    JobOutput {
        episodes,
        ceiling,
        uncountable: placed.truth().eval_grid().countable() == 0,
    }
}

/// Every episode of a placement that could not be set up, failed with `why`.
fn failed_job(
    name: &str,
    category: &str,
    pos: [f32; 2],
    why: &str,
    ctx: &JobContext<'_>,
) -> JobOutput {
    let episodes = ctx
        .planners
        .iter()
        .flat_map(|p| {
            (0..(ctx.repetitions)(p)).map(move |r| {
                let mut e = EpisodeRecord::failed(name, category, pos, p, why.to_string());
                e.repetition = r;
                e
            })
        })
        .collect();
    JobOutput {
        episodes,
        ceiling: None,
        uncountable: false,
    }
}

/// The placement's ceiling (cached); a failure is a warning, not a failed job.
fn job_ceiling(
    mesh: &TriMesh,
    placed: &PlacedScene<DEFAULT_G>,
    name: &str,
    pos: [f32; 2],
    ctx: &JobContext<'_>,
) -> Option<CeilingRecord> {
    match cached_ceiling(&ctx.args.ceiling_cache, mesh, placed, ctx.cfg, ctx.subdiv) {
        Ok((ceiling, wall_s, cached)) => Some(CeilingRecord {
            mesh: name.to_string(),
            position: pos,
            ceiling,
            wall_s,
            cached,
        }),
        Err(e) => {
            eprintln!("warning: no ceiling for {name} at {pos:?}: {e:#}");
            None
        }
    }
}

/// One episode.
fn run_one(
    placed: &Arc<PlacedScene<DEFAULT_G>>,
    mesh: &str,
    category: &str,
    pos: [f32; 2],
    planner_name: &str,
    repetition: usize,
    ctx: &JobContext<'_>,
) -> EpisodeRecord {
    let seed = episode_seed(ctx.args.seed, planner_name, mesh, pos, repetition);
    let t = Instant::now();
    let mut rec = EpisodeRecord::failed(mesh, category, pos, planner_name, String::new());
    rec.repetition = repetition;
    rec.seed = seed;
    let outcome =
        planner_arg::build(planner_name, placed, seed, ctx.opts).and_then(|mut planner| {
            let mut env = EvalEnv::new(*ctx.cfg, ctx.args.views)?;
            env.reset_eval(placed.clone());
            Ok(run_episode(&mut env, planner.as_mut(), seed, |_| {}))
        });
    match outcome {
        Ok(o) => {
            rec.views = o.views;
            rec.chamfer = o.chamfer.map(|(view, c)| ChamferRecord {
                view,
                accuracy_cm: c.accuracy_cm,
                completeness_cm: c.completeness_cm,
                cd_cm: c.total_cm(),
            });
            rec.chamfer_ms = o.chamfer_ms;
            rec.failure = o.error.map(|e| e.to_string());
        }
        Err(e) => rec.failure = Some(format!("{e:#}")),
    }
    rec.wall_s = t.elapsed().as_secs_f64();
    rec
}

/// Version of the ceiling's definition in its cache key: bump it when the capture or
/// the evaluation grid changes.
const CEILING_VERSION: u32 = 1;

/// The placement's ceiling from the cache, or computed and cached: `(ceiling, wall
/// seconds, cached)`. Keyed by the placed mesh's geometry, the metric camera and the
/// evaluation grid, so a changed mesh or setting never reads a stale value.
fn cached_ceiling(
    dir: &Path,
    mesh: &TriMesh,
    placed: &PlacedScene<DEFAULT_G>,
    cfg: &EnvConfig,
    subdiv: usize,
) -> Result<(Ceiling, f64, bool)> {
    let k = cfg.camera;
    let head = format!(
        "{CEILING_VERSION} {subdiv} {:?} {} {} {} {} {} {} {} {}",
        hestia_sim::ceiling::LAYERS,
        k.width,
        k.height,
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        k.min_range,
        k.max_range
    );
    let geometry = mesh
        .vertices
        .iter()
        .flat_map(|v| v.iter().flat_map(|c| c.to_le_bytes()))
        .chain(
            mesh.triangles
                .iter()
                .flat_map(|t| t.iter().flat_map(|i| i.to_le_bytes())),
        );
    let key = fnv1a(head.into_bytes().into_iter().chain(geometry));
    let path = dir.join(format!("{key:016x}.json"));
    if let Ok(text) = std::fs::read_to_string(&path)
        && let Ok(c) = serde_json::from_str::<Ceiling>(&text)
    {
        return Ok((c, 0.0, true));
    }
    let t = Instant::now();
    let c = ceiling(placed, &k)?;
    let wall = t.elapsed().as_secs_f64();
    // Write then rename: a reader never sees half a file.
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    std::fs::write(&tmp, serde_json::to_string(&c)?)
        .and_then(|()| std::fs::rename(&tmp, &path))
        .with_context(|| format!("caching {}", path.display()))?;
    Ok((c, wall, false))
}
