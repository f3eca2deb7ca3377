//! `hestia bench`'s command line, and the object positions it names.

use anyhow::{Context, Result, bail};
use clap::Args;
use hestia_sim::placement::{EVAL_POSITIONS, Placement};
use hestia_sim::profile::CameraProfile;
use std::path::PathBuf;

/// Arguments of `hestia bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// A mesh manifest (.tsv), a folder of meshes, or `procedural:houses` / `procedural:objects`.
    #[arg(long)]
    pub meshes: String,
    /// Comma-separated planners.
    #[arg(long, default_value = "orbit,frontier,oracle")]
    pub planners: String,
    /// Views per episode, the first included (at most 60).
    #[arg(long, default_value_t = 30)]
    pub views: usize,
    /// `all` (the five evaluation positions), `centre`, or `tx,ty[;tx,ty...]`.
    #[arg(long, default_value = "all")]
    pub positions: String,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Run seed (mixed into every episode's seed and the ground-truth point sampling).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Repetitions of each (mesh, position, planner) episode, each with its own seed.
    #[arg(long, default_value_t = 3)]
    pub seeds: usize,
    /// Repetitions for `oracle` (the slowest planner), default `--seeds`.
    #[arg(long)]
    pub oracle_seeds: Option<usize>,
    /// The planner every other one is paired against.
    #[arg(long, default_value = "frontier")]
    pub baseline: String,
    /// Cell edge of the evaluation grid, metres: 1/k of the planner's 1 m voxel, k in 1..=16.
    #[arg(long, default_value_t = 0.25)]
    pub eval_resolution: f32,
    /// Side of the square metric camera, pixels (its 82 degree field of view is kept;
    /// 900 is the reference's evaluation camera, and derives the planner's 300 x 300
    /// frame exactly).
    #[arg(long, default_value_t = 900)]
    pub eval_size: u32,
    /// Where per-placement ceilings are cached.
    #[arg(long, default_value = ".hestia-cache/ceiling")]
    pub ceiling_cache: PathBuf,
    /// Skip the per-placement ceiling (thousands of frames per placement when not cached).
    #[arg(long)]
    pub no_ceiling: bool,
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
    /// The planner's camera: `paper` (the paper's ideal one), or a stereo camera's
    /// resolution, field of view, range and depth errors: `d435`, `d455`, `oak-d`. The
    /// coverage is always measured with the exact metric camera.
    #[arg(long, default_value_t = CameraProfile::Paper)]
    pub camera: CameraProfile,
    /// Voxel of each episode's reconstruction (a TSDF of its captures, scored against the
    /// truth mesh at 5 and 2 cm), metres; truncation 4 voxels.
    #[arg(long, default_value_t = 0.02)]
    pub recon_voxel: f32,
    /// Skip the reconstruction and its F-scores.
    #[arg(long)]
    pub no_recon: bool,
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
