//! `hestia reconstruct REC.mcap|DIR --out DIR`: what a scan gives its user, from the
//! flight recordings (a folder of them, from flights of one object, merges into one):
//! `cloud.ply`, `mesh.ply`, the COLMAP and nerfstudio dataset (`hestia_reconstruct`'s
//! documentation has the conventions), `summary.json`, and with `--png` the mesh from
//! three sides (`--truth-mesh`: beside the ground truth's). A frame that does not decode, or does not fit the recorded camera, is
//! skipped and said; a recording cut off (a power loss, `kill -9`) gives the views it
//! holds.

pub mod render;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use hestia_core::SceneBox;
use hestia_firmware::config::Config;
use hestia_firmware::planners::PlannerName;
use hestia_firmware::recorder::Recording;
use hestia_reconstruct::cloud::cut_box;
use hestia_reconstruct::dataset::Dataset;
use hestia_reconstruct::{Cloud, CloudParams, Tsdf, TsdfParams, View, mesh, ply};
use hestia_sim::dataset::{DatasetEntry, MeshSource};
use hestia_sim::mesh::UpAxis;
use hestia_sim::placement::Placement;
use serde::Serialize;

use crate::replay::recorded_config;

/// Flags of `hestia reconstruct`.
#[derive(Debug, Clone, Args)]
pub struct ReconstructArgs {
    /// A recording (`hestia sitl --record`'s, or the companion's), or a folder of them.
    pub input: PathBuf,
    /// Where to write the results.
    #[arg(long)]
    pub out: PathBuf,
    /// The cloud's voxel, metres.
    #[arg(long, default_value_t = 0.01)]
    pub cloud_voxel_m: f32,
    /// The TSDF's voxel, metres.
    #[arg(long, default_value_t = 0.02)]
    pub tsdf_voxel_m: f32,
    /// The TSDF's truncation, in voxels.
    #[arg(long, default_value_t = 4.0)]
    pub trunc_voxels: f32,
    /// Also draw the mesh from three sides (`mesh-*.png`).
    #[arg(long)]
    pub png: bool,
    /// With `--png`: the object's mesh file (as `hestia sitl --mesh` flew it, placed at
    /// the scene's centre), drawn beside the reconstruction (`compare-*.png`).
    #[arg(long, requires = "png")]
    pub truth_mesh: Option<PathBuf>,
    /// Up axis of `--truth-mesh`: y or z (default: the format's; glTF is always y).
    #[arg(long, requires = "truth_mesh", value_parser = parse_up)]
    pub truth_up: Option<UpAxis>,
}

fn parse_up(s: &str) -> Result<UpAxis, String> {
    UpAxis::parse(s).ok_or_else(|| format!("{s:?}: expected y or z"))
}

/// The ground truth of `--truth-mesh`, placed as `hestia sitl` places it (base centre at
/// the scene's centre), as a reconstruction mesh.
fn truth_mesh(path: &Path, up: Option<UpAxis>) -> Result<mesh::Mesh> {
    let mut entry = DatasetEntry::from_file(path);
    if let Some(up) = up {
        entry.up = up;
    }
    let m = MeshSource::File(entry)
        .load_placed(&Placement::at(0.0, 0.0))
        .with_context(|| format!("loading {}", path.display()))?;
    Ok(mesh::Mesh {
        vertices: m.vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
        triangles: m.triangles,
    })
}

impl ReconstructArgs {
    /// The defaults' reconstruction of `input` into `out`.
    pub fn defaults(input: PathBuf, out: PathBuf) -> Self {
        Self {
            input,
            out,
            cloud_voxel_m: 0.01,
            tsdf_voxel_m: 0.02,
            trunc_voxels: 4.0,
            png: false,
            truth_mesh: None,
            truth_up: None,
        }
    }
}

/// What a reconstruction did (`summary.json`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Summary {
    /// The recordings read.
    pub recordings: Vec<String>,
    /// Recordings of the folder that could not be read at all, and why.
    pub recordings_skipped: Vec<String>,
    /// Frames fused.
    pub frames_used: usize,
    /// Frames left out.
    pub frames_skipped: usize,
    /// Why each was left out.
    pub skipped: Vec<String>,
    /// Recordings cut off, and where.
    pub truncated: Vec<String>,
    /// Points in `cloud.ply`.
    pub points: usize,
    /// Points the cloud's bound dropped.
    pub points_dropped: u64,
    /// Vertices in `mesh.ply`.
    pub mesh_vertices: usize,
    /// Triangles in `mesh.ply`.
    pub mesh_triangles: usize,
    /// TSDF blocks allocated (8^3 voxels each).
    pub tsdf_blocks: usize,
    /// TSDF block allocations refused at its bound.
    pub tsdf_blocks_refused: u64,
    /// Bytes the TSDF held at the end (its peak: it only grows).
    pub tsdf_bytes: usize,
    /// Bytes the cloud held at the end.
    pub cloud_bytes: usize,
    /// The process's peak resident memory (Linux), bytes.
    pub peak_rss_bytes: Option<u64>,
    /// TSDF integration, milliseconds per frame.
    pub tsdf_ms_per_frame: f64,
    /// Cloud accumulation, milliseconds per frame.
    pub cloud_ms_per_frame: f64,
    /// Meshing, milliseconds.
    pub mesh_ms: f64,
    /// Everything, milliseconds.
    pub total_ms: f64,
    /// The cloud's voxel, metres.
    pub cloud_voxel_m: f32,
    /// The TSDF's voxel, metres.
    pub tsdf_voxel_m: f32,
    /// The TSDF's truncation, metres.
    pub trunc_m: f32,
}

/// The recordings `input` names: itself, or a folder's `*.mcap` in name order.
fn recordings(input: &Path) -> Result<Vec<PathBuf>> {
    if !input.is_dir() {
        return Ok(vec![input.to_owned()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(input)
        .with_context(|| format!("reading {}", input.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("{} holds no .mcap recording", input.display());
    }
    Ok(files)
}

/// A recording and its configuration, read (an error: nothing in it can be used).
fn load(file: &Path) -> Result<(Recording, Config)> {
    let name = file.display().to_string();
    let bytes = std::fs::read(file).with_context(|| format!("reading {name}"))?;
    let rec = Recording::parse_skipping(&bytes).with_context(|| name.clone())?;
    let cfg = recorded_config(&rec, PlannerName::Frontier, None)
        .with_context(|| format!("{name}: the recorded config"))?;
    Ok((rec, cfg))
}

/// The reconstruction being built from one recording after another.
struct Build {
    cloud: Cloud,
    tsdf: Tsdf,
    dataset: Dataset,
    /// The scenes' union: the mesh is cut to it.
    scene: Option<SceneBox>,
    summary: Summary,
    tsdf_ms: f64,
    cloud_ms: f64,
}

impl Build {
    fn add_recording(&mut self, file: &Path, (rec, cfg): (Recording, Config)) -> Result<()> {
        let name = file.display().to_string();
        let k = cfg.camera.intrinsics;
        let b = cfg.scene.bounds;
        self.scene = Some(match self.scene {
            None => b,
            Some(s) => SceneBox {
                min: s.min.inf(&b.min),
                max: s.max.sup(&b.max),
            },
        });
        let views = rec.captures().count();
        if let Some(why) = &rec.truncated {
            println!(
                "reconstruct: {name} is cut off after view {views} ({why}); using the {views} views it holds"
            );
            self.summary.truncated.push(format!("{name}: {why}"));
        }
        for why in &rec.skipped {
            self.skip(format!("{name}: a capture that does not decode: {why}"));
        }
        for c in rec.captures() {
            let pose = c.capture.frame();
            let view = match View::new(pose, k, &c.frame.depth, &c.frame.gray) {
                Ok(v) => v,
                Err(e) => {
                    self.skip(format!("{name}: view {}: {e}", c.capture.view));
                    continue;
                }
            };
            let t = Instant::now();
            self.tsdf.integrate(&view);
            self.tsdf_ms += t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            self.cloud.add(&view);
            self.cloud_ms += t.elapsed().as_secs_f64() * 1e3;
            self.dataset.add(&view)?;
            self.summary.frames_used += 1;
        }
        self.summary.recordings.push(name);
        Ok(())
    }

    fn skip(&mut self, why: String) {
        println!("reconstruct: skipped {why}");
        self.summary.frames_skipped += 1;
        self.summary.skipped.push(why);
    }
}

/// Runs `hestia reconstruct`.
pub fn run(a: &ReconstructArgs) -> Result<Summary> {
    for (flag, v) in [
        ("--cloud-voxel-m", a.cloud_voxel_m),
        ("--tsdf-voxel-m", a.tsdf_voxel_m),
        ("--trunc-voxels", a.trunc_voxels),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{flag} must be positive, not {v}");
        }
    }
    let start = Instant::now();
    let files = recordings(&a.input)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let tsdf = TsdfParams {
        voxel_m: a.tsdf_voxel_m,
        trunc_voxels: a.trunc_voxels,
        ..TsdfParams::default()
    };
    let mut b = Build {
        cloud: Cloud::new(CloudParams {
            voxel_m: a.cloud_voxel_m,
            ..CloudParams::default()
        }),
        tsdf: Tsdf::new(tsdf),
        dataset: Dataset::create(&a.out)?,
        scene: None,
        summary: Summary::default(),
        tsdf_ms: 0.0,
        cloud_ms: 0.0,
    };
    for f in &files {
        match load(f) {
            Ok(r) => b.add_recording(f, r)?,
            // In a folder, one unreadable file does not stop the others.
            Err(e) if files.len() > 1 => {
                println!("reconstruct: skipped the recording {}: {e:#}", f.display());
                b.summary
                    .recordings_skipped
                    .push(format!("{}: {e:#}", f.display()));
            }
            Err(e) => return Err(e),
        }
    }
    if b.summary.frames_used == 0 {
        bail!(
            "no frame to reconstruct from ({} skipped)",
            b.summary.frames_skipped
        );
    }
    // Cut to the scenes' box as the companion's cloud is (which is bounded as it goes).
    let cut = b.scene.as_ref().map(cut_box);
    let mut points = b.cloud.points();
    if let Some(c) = &cut {
        points.retain(|p| c.contains(&p.position.into()));
    }
    let t = Instant::now();
    let m = mesh::extract(&b.tsdf, cut.as_ref());
    let mesh_ms = t.elapsed().as_secs_f64() * 1e3;
    write_file(&a.out.join("cloud.ply"), |w| ply::write_cloud(w, &points))?;
    write_file(&a.out.join("mesh.ply"), |w| ply::write_mesh(w, &m))?;
    b.dataset.finish(&points)?;
    if a.png {
        render::write_views(&m, &a.out)?;
        if let Some(path) = &a.truth_mesh {
            render::write_comparison(&m, &truth_mesh(path, a.truth_up)?, &a.out)?;
        }
    }
    let n = b.summary.frames_used as f64;
    let s = Summary {
        points: points.len(),
        points_dropped: b.cloud.dropped(),
        mesh_vertices: m.vertices.len(),
        mesh_triangles: m.triangles.len(),
        tsdf_blocks: b.tsdf.block_count(),
        tsdf_blocks_refused: b.tsdf.refused(),
        tsdf_bytes: b.tsdf.bytes(),
        cloud_bytes: b.cloud.bytes(),
        peak_rss_bytes: hestia_reconstruct::peak_rss_bytes(),
        tsdf_ms_per_frame: b.tsdf_ms / n,
        cloud_ms_per_frame: b.cloud_ms / n,
        mesh_ms,
        total_ms: start.elapsed().as_secs_f64() * 1e3,
        cloud_voxel_m: a.cloud_voxel_m,
        tsdf_voxel_m: a.tsdf_voxel_m,
        trunc_m: tsdf.trunc_m(),
        ..b.summary
    };
    std::fs::write(
        a.out.join("summary.json"),
        serde_json::to_string_pretty(&s)?,
    )?;
    print_summary(&s, &a.out);
    Ok(s)
}

fn write_file(
    path: &Path,
    f: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> Result<()> {
    use std::io::Write as _;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    f(&mut w)
        .and_then(|()| w.flush())
        .with_context(|| format!("writing {}", path.display()))
}

fn print_summary(s: &Summary, out: &Path) {
    let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
    println!("--- reconstruction ---");
    println!(
        "frames             {} used, {} skipped, from {} recording(s)",
        s.frames_used,
        s.frames_skipped,
        s.recordings.len()
    );
    println!(
        "cloud              {} points ({} m voxels)",
        s.points, s.cloud_voxel_m
    );
    println!(
        "mesh               {} vertices, {} triangles ({} m voxels, {} m truncation)",
        s.mesh_vertices, s.mesh_triangles, s.tsdf_voxel_m, s.trunc_m
    );
    println!(
        "tsdf               {} blocks, {:.1} MiB, {:.1} ms per frame (cloud {:.1} ms per frame, mesh {:.0} ms)",
        s.tsdf_blocks,
        mib(s.tsdf_bytes as u64),
        s.tsdf_ms_per_frame,
        s.cloud_ms_per_frame,
        s.mesh_ms
    );
    if let Some(p) = s.peak_rss_bytes {
        println!("peak memory        {:.1} MiB resident", mib(p));
    }
    println!(
        "wrote              {} (cloud.ply, mesh.ply, colmap/, transforms.json, summary.json)",
        out.display()
    );
}
