//! `hestia train` and `hestia export`: the learned policy's trainer and exporter.

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use clap::Args;
use hestia_core::observation::{CANDIDATE_FEATURES, CANDIDATES};
use hestia_train::onnx::{ExportInfo, export_policy};
use hestia_train::testing::{perturb_net, random, random_grid, run_tract, values};
use hestia_train::{PolicyConfig, PolicyNet, RunDir};

/// `hestia export`: write an ONNX policy.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// Output `.onnx` file.
    #[arg(long)]
    pub out: PathBuf,
    /// Export this training run's latest checkpoint (a `hestia train --out` directory).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Without `--run`: the tiny test network instead of the default widths.
    #[arg(long)]
    pub tiny: bool,
    /// Without `--run`: seed of the random (untrained) network.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Also write random inputs with burn's and tract's outputs (JSON) for interop checks.
    #[arg(long)]
    pub golden: Option<PathBuf>,
}

fn load_run(dir: &std::path::Path) -> anyhow::Result<(PolicyNet, PolicyConfig, ExportInfo)> {
    use hestia_train::burn::prelude::*;
    let run = RunDir::create(dir)?;
    let cfg = run.read_config()?;
    let state = run.read_state()?;
    let [m, _, _] = run.checkpoint_paths();
    let net = PolicyNet::new(&cfg.policy, &Device::flex())
        .try_load_file(&m)
        .map_err(|e| anyhow::anyhow!("{}: {e:?}", m.display()))?;
    // The training data's description is in the run's own export.
    let data = std::fs::read(run.path("model.onnx"))
        .ok()
        .and_then(|b| hestia_train::onnx::metadata(&b, hestia_train::onnx::keys::DATA))
        .unwrap_or_else(|| "see the run's config".into());
    let info = ExportInfo {
        algorithm: cfg.algo.name().into(),
        data,
        steps: state.samples,
        date: hestia_train::onnx::utc_now(),
    };
    Ok((net, cfg.policy, info))
}

/// Runs `hestia export`.
pub fn export(args: ExportArgs) -> anyhow::Result<()> {
    use hestia_train::burn::prelude::*;
    let d = Device::flex();
    let (net, cfg, info) = match &args.run {
        Some(dir) => load_run(dir)?,
        None => {
            let cfg = if args.tiny {
                PolicyConfig::tiny()
            } else {
                PolicyConfig::default()
            };
            d.seed(args.seed);
            let mut net = PolicyNet::new(&cfg, &d);
            // Non-trivial batch-norm statistics, so the export exercises the folding.
            perturb_net(&mut net, &d);
            (net, cfg, ExportInfo::untrained())
        }
    };
    let bytes = export_policy(&net, &cfg, &info)?;
    std::fs::write(&args.out, &bytes).with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {} ({} bytes)", args.out.display(), bytes.len());
    if let Some(golden) = &args.golden {
        let s = cfg.image_size;
        let g = cfg.grid;
        let (gt, gv) = random_grid(g, &d);
        let (it, iv) = random([1, 1, s, s], 0.0, 1.0, &d);
        let (pt, pv) = random([1, 6], -1.0, 1.0, &d);
        let (k, f) = (CANDIDATES, CANDIDATE_FEATURES);
        let (ct, cv) = random([1, k, f], -1.0, 1.0, &d);
        let (look, scores) = net.infer(gt, it, pt, ct);
        let tract = run_tract(
            &bytes,
            &[
                (vec![1, 10, g, g, g], gv.clone()),
                (vec![1, 1, s, s], iv.clone()),
                (vec![1, 6], pv.clone()),
                (vec![1, k, f], cv.clone()),
            ],
        )
        .map_err(|e| anyhow::anyhow!("tract: {e:#}"))?;
        if tract.len() != 2 {
            bail!("tract returned {} outputs", tract.len());
        }
        let doc = serde_json::json!({
            "model": args.out.file_name().map(|f| f.to_string_lossy().into_owned()),
            "inputs": {
                "grid": {"shape": [1, 10, g, g, g], "data": gv},
                "image": {"shape": [1, 1, s, s], "data": iv},
                "pose": {"shape": [1, 6], "data": pv},
                "candidates": {"shape": [1, k, f], "data": cv},
            },
            "burn": {"look_at": values(look), "scores": values(scores)},
            "tract": {"look_at": tract[0], "scores": tract[1]},
        });
        std::fs::write(golden, serde_json::to_vec(&doc)?)
            .with_context(|| format!("writing {}", golden.display()))?;
        println!("wrote {}", golden.display());
    }
    Ok(())
}

/// `hestia train`: train the policy in the simulator.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// `rank` (listwise ranking of the candidates against their true gains, DAgger) or
    /// `ppo` (the paper's recipe, over the candidate choice).
    #[arg(long, default_value = "rank")]
    pub algo: String,
    /// Run directory (config, curves, checkpoints with the replay, model.onnx).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from the run directory's checkpoint (replay included).
    #[arg(long)]
    pub resume: bool,
    /// Environment samples to train on.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Environments stepped together (spread over the cores).
    #[arg(long, default_value_t = 4)]
    pub envs: usize,
    /// Steps per environment per iteration.
    #[arg(long)]
    pub rollout: Option<usize>,
    /// PPO: passes over the data per iteration.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Ranker: times each label is fitted (updates per iteration = reuse x labels / batch).
    #[arg(long)]
    pub reuse: Option<f64>,
    /// Minibatch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Views per episode (every episode runs to this budget).
    #[arg(long, default_value_t = 30)]
    pub views: usize,
    /// Also train on this mesh manifest (repeatable); name its split in the model card.
    #[arg(long)]
    pub manifest: Vec<PathBuf>,
    /// Procedural scenes (houses and objects alternating; 0 for none).
    #[arg(long, default_value_t = 64)]
    pub procedural: usize,
    /// First procedural seed (the default scene and tests use small seeds; keep clear).
    #[arg(long, default_value_t = 1000)]
    pub procedural_seed: u64,
    /// Side of the label renders, pixels.
    #[arg(long, default_value_t = hestia_train::sim_env::DEFAULT_LABEL_SIZE)]
    pub label_size: u32,
    /// Side of the fused camera, pixels (the vehicle fuses 300); the paper's camera only.
    #[arg(long, default_value_t = 300)]
    pub render_size: u32,
    /// The camera the episodes are flown with: `paper`, or a stereo camera's resolution,
    /// field of view, range and depth errors (`d435`, `d455`, `oak-d`); the reward is
    /// measured with the exact camera either way.
    #[arg(long, default_value_t = hestia_sim::profile::CameraProfile::Paper)]
    pub camera: hestia_sim::profile::CameraProfile,
    /// The tiny test network.
    #[arg(long)]
    pub tiny: bool,
    /// Image side the network reads (default widths only).
    #[arg(long)]
    pub image_size: Option<usize>,
    /// Checkpoint every this many iterations.
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    /// Stop after this many minutes of wall time (checked after each iteration).
    #[arg(long)]
    pub minutes: Option<f64>,
    /// No progress bar (logs one line per iteration instead).
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `hestia train`.
pub fn train(args: TrainArgs) -> anyhow::Result<()> {
    use hestia_sim::env::EnvConfig;
    use hestia_train::TrainConfig;
    use hestia_train::run::Algo;
    use hestia_train::sim_env::{EpisodeMix, SimTrainEnv, procedural_sources};

    let algo = Algo::parse(&args.algo)
        .with_context(|| format!("unknown --algo {:?} (rank or ppo)", args.algo))?;
    let mut cfg = TrainConfig::for_algo(algo);
    cfg.policy = if args.tiny {
        PolicyConfig::tiny()
    } else {
        PolicyConfig::default()
    };
    if let Some(s) = args.image_size {
        cfg.policy.image_size = s;
    }
    cfg.seed = args.seed;
    macro_rules! set {
        ($($field:ident <- $arg:expr),*) => { $( if let Some(v) = $arg { cfg.$field = v; } )* };
    }
    set!(total_steps <- args.steps, rollout <- args.rollout, epochs <- args.epochs, batch <- args.batch,
         lr <- args.lr, checkpoint_every <- args.checkpoint_every, reuse <- args.reuse);
    if args.envs == 0 || args.views < 2 {
        bail!("--envs must be >= 1 and --views >= 2");
    }

    let mut sources = procedural_sources(args.procedural, args.procedural_seed);
    let mut data = vec![format!(
        "{} procedural scenes (seeds {}..{})",
        args.procedural,
        args.procedural_seed,
        args.procedural_seed + args.procedural as u64
    )];
    for m in &args.manifest {
        let ds = hestia_sim::dataset::Dataset::open(m)
            .with_context(|| format!("opening {}", m.display()))?;
        let found = ds.sources();
        data.push(format!("{} meshes of {}", found.len(), m.display()));
        sources.extend(found);
    }
    let data = data.join(" + ");
    eprintln!("loading {} training objects ...", sources.len());
    let mut env_cfg =
        EnvConfig::with_sizes(args.render_size, cfg.policy.image_size).with_camera(args.camera);
    // `with_camera` leaves the exact camera the reward is measured with at the paper's.
    env_cfg.max_images = args.views;
    let mix = EpisodeMix {
        budget: args.views,
        label_size: args.label_size,
        ..EpisodeMix::default()
    };
    let mut env =
        SimTrainEnv::new(env_cfg, mix, args.envs, &sources, data).map_err(anyhow::Error::msg)?;

    let run = RunDir::create(&args.out)?;
    let started = std::time::Instant::now();
    let summary = hestia_train::train(
        cfg,
        &mut env,
        run.clone(),
        args.resume,
        !args.quiet,
        args.minutes
            .map(|m| std::time::Duration::from_secs_f64(m * 60.0)),
    )?;
    let last = summary.curves.last();
    println!(
        "trained {} samples in {} iterations, {:.0} s (this session {:.0} s); last loss {:.4}, coverage {:.3}; model: {}",
        summary.state.samples,
        summary.state.iteration,
        summary.state.elapsed_s,
        started.elapsed().as_secs_f64(),
        last.map_or(f64::NAN, |r| r.loss),
        last.map_or(f64::NAN, |r| r.coverage),
        run.path("model.onnx").display()
    );
    Ok(())
}
