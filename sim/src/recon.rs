//! Reconstruction quality, as Tanks and Temples scores it: the TSDF mesh of an episode's
//! captures against the ground-truth mesh, both above the metrics' 1 m cut.
//!
//! - **Precision** (accuracy) at `d`: the share of points sampled on the reconstruction
//!   that lie within `d` of the ground-truth surface (point to triangle, parry's BVH:
//!   [`Surface`]).
//! - **Recall** (completeness) at `d`: the share of ground-truth surface points (the
//!   truth's visible points, [`GroundTruth::points`]) within `d` of the reconstruction
//!   (point to triangle, the reconstruction's own [`Surface`]).
//! - **F-score** at `d`: `2 P R / (P + R)`, 0 when both are 0. In percent, at
//!   [`F_DISTANCES_M`] (5 cm and 2 cm).
//!
//! Both point sets are uniform by area with fixed seeds: the reconstruction's
//! [`RECON_SAMPLES`] points by [`TriMesh::sample_area`] (seeded by [`SAMPLE_SEED`]), the
//! truth's drawn the same way when its ground truth was built (then cut to what is
//! visible from outside, above the cut), taken at most [`TRUTH_SAMPLES`] of them at an
//! even stride. A point counts when it lies above the cut; distances go to the other
//! side's whole surface, so nothing near the cut is penalised for a triangle just below it.
//!
//! The field ([`EpisodeRecon`]) fuses the planner's frames (the captures: the SITL
//! camera's 300 x 300, not the evaluation's 900 x 900 metric frames) with
//! `hestia-reconstruct`'s sparse TSDF, allocating blocks only around returns in the
//! object's box above the cut (the ground, most of every frame, would be most of the
//! cost and is never scored), and meshes it by surface nets, cut to the same box.

use hestia_core::{CameraPose, Intrinsics, SceneBox, Vec3};
use hestia_reconstruct::{Tsdf, TsdfParams, View};
use serde::{Deserialize, Serialize};

use crate::evalgrid::CUT_HEIGHT_M;
use crate::mesh::TriMesh;
use crate::render::Image;
use crate::surface::Surface;
use crate::truth::GroundTruth;

/// The F-score distances, metres: 5 cm and 2 cm.
pub const F_DISTANCES_M: [f32; 2] = [0.05, 0.02];
/// Points sampled on the reconstruction.
pub const RECON_SAMPLES: usize = 20_000;
/// At most this many ground-truth points are asked.
pub const TRUTH_SAMPLES: usize = 20_000;
/// Seed of the reconstruction's samples.
pub const SAMPLE_SEED: u64 = 0x7a4d_5eed;

/// How the episode's field is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReconConfig {
    /// TSDF voxel edge, metres.
    pub voxel_m: f32,
    /// Truncation, in voxels.
    pub trunc_voxels: f32,
}

impl Default for ReconConfig {
    /// 2 cm voxels, 4 voxels' truncation (`hestia reconstruct`'s defaults).
    fn default() -> Self {
        let d = TsdfParams::default();
        Self {
            voxel_m: d.voxel_m,
            trunc_voxels: d.trunc_voxels,
        }
    }
}

impl ReconConfig {
    /// Whether it can build a field: a finite voxel of at least 5 mm, a truncation of at
    /// least one voxel.
    pub fn is_valid(&self) -> bool {
        self.voxel_m.is_finite()
            && self.voxel_m >= 0.005
            && self.trunc_voxels.is_finite()
            && self.trunc_voxels >= 1.0
    }
}

/// Precision, recall and F-score at one distance, percent.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FScore {
    /// The distance, metres.
    pub d_m: f32,
    /// Share of reconstruction points within `d_m` of the truth.
    pub precision: f32,
    /// Share of truth points within `d_m` of the reconstruction.
    pub recall: f32,
    /// `2 P R / (P + R)`.
    pub f: f32,
}

impl FScore {
    /// From the two shares (fractions in [0, 1]), in percent.
    pub fn from_shares(d_m: f32, precision: f32, recall: f32) -> Self {
        let f = if precision + recall > 0.0 {
            2.0 * precision * recall / (precision + recall)
        } else {
            0.0
        };
        Self {
            d_m,
            precision: precision * 100.0,
            recall: recall * 100.0,
            f: f * 100.0,
        }
    }
}

/// The reconstruction's score after a view.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ReconScore {
    /// At each of [`F_DISTANCES_M`], in order.
    pub scores: Vec<FScore>,
    /// Triangles of the reconstruction above the cut.
    pub triangles: usize,
    /// Blocks the field holds.
    pub blocks: usize,
}

impl ReconScore {
    /// The score at distance `d_m` (one of [`F_DISTANCES_M`]).
    pub fn at(&self, d_m: f32) -> Option<&FScore> {
        self.scores.iter().find(|s| (s.d_m - d_m).abs() < 1e-6)
    }
}

/// Scores `recon` against `truth_surface` (the ground-truth mesh) and `truth_points` (its
/// surface samples), counting points above `cut_z` (see the module doc). An empty
/// reconstruction scores 0 everywhere.
pub fn score(
    recon: &TriMesh,
    truth_surface: &Surface,
    truth_points: &[Vec3],
    cut_z: f32,
) -> Vec<FScore> {
    let above = TriMesh {
        vertices: recon.vertices.clone(),
        triangles: recon
            .triangles
            .iter()
            .copied()
            .filter(|t| t.iter().any(|&i| recon.vertices[i as usize].z > cut_z))
            .collect(),
    };
    let samples: Vec<Vec3> = above
        .sample_area(RECON_SAMPLES, SAMPLE_SEED)
        .into_iter()
        .filter(|p| p.z > cut_z)
        .collect();
    let to_truth: Vec<f32> = samples
        .iter()
        .map(|p| truth_surface.nearest(*p).map_or(f32::INFINITY, |(d, _)| d))
        .collect();
    // The whole reconstruction (nothing is ground to it), as a surface to ask.
    let recon_surface = Surface::new(recon, f32::NEG_INFINITY).ok();
    let stride = truth_points.len().div_ceil(TRUTH_SAMPLES).max(1);
    let to_recon: Vec<f32> = truth_points
        .iter()
        .step_by(stride)
        .filter(|p| p.z > cut_z)
        .map(|p| {
            recon_surface
                .as_ref()
                .and_then(|s| s.nearest(*p))
                .map_or(f32::INFINITY, |(d, _)| d)
        })
        .collect();
    let share = |ds: &[f32], d: f32| {
        if ds.is_empty() {
            0.0
        } else {
            ds.iter().filter(|&&x| x <= d).count() as f32 / ds.len() as f32
        }
    };
    F_DISTANCES_M
        .iter()
        .map(|&d| FScore::from_shares(d, share(&to_truth, d), share(&to_recon, d)))
        .collect()
}

/// One episode's field, fused view by view, and its score on demand.
#[derive(Debug, Clone)]
pub struct EpisodeRecon {
    tsdf: Tsdf,
    /// Where blocks are allocated and the mesh is cut to: the object's box above the cut,
    /// grown by the truncation and a voxel.
    region: SceneBox,
    cut_z: f32,
}

impl EpisodeRecon {
    /// An empty field for the object of `truth`.
    pub fn new<const G: usize>(cfg: &ReconConfig, truth: &GroundTruth<G>) -> Self {
        let params = TsdfParams {
            voxel_m: cfg.voxel_m,
            trunc_voxels: cfg.trunc_voxels,
            ..TsdfParams::default()
        };
        let scene = truth.scene();
        let cut_z = scene.min.z + CUT_HEIGHT_M;
        let margin = Vec3::repeat(params.trunc_m() + params.voxel_m);
        let (lo, hi) = truth.bounds();
        let lo = Vec3::new(lo.x, lo.y, lo.z.max(cut_z)) - margin;
        let hi = hi + margin;
        let region = SceneBox {
            min: lo.sup(&scene.min),
            max: hi.inf(&scene.max).sup(&lo),
        };
        Self {
            tsdf: Tsdf::new(params),
            region,
            cut_z,
        }
    }

    /// Fuses a frame of `k` taken from `pose` (a frame of another size is skipped).
    pub fn add_frame(&mut self, frame: &Image, k: &Intrinsics, pose: &CameraPose) {
        if let Ok(view) = View::new(pose, *k, &frame.depth, &[]) {
            self.tsdf.integrate_in(&view, Some(&self.region));
        }
    }

    /// The field's mesh now, cut to the object's box.
    pub fn mesh(&self) -> TriMesh {
        let m = hestia_reconstruct::mesh::extract(&self.tsdf, Some(&self.region));
        TriMesh {
            vertices: m.vertices.into_iter().map(Vec3::from).collect(),
            triangles: m.triangles,
        }
    }

    /// The score now against `truth` and its `surface` (meshing and a nearest-point
    /// pass each way: call it at the checkpoints, not every view).
    pub fn score<const G: usize>(&self, truth: &GroundTruth<G>, surface: &Surface) -> ReconScore {
        let mesh = self.mesh();
        let scores = score(&mesh, surface, truth.points().points(), self.cut_z);
        ReconScore {
            scores,
            triangles: mesh.len(),
            blocks: self.tsdf.block_count(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v3(x: f32, y: f32, z: f32) -> Vec3 {
        Vec3::new(x, y, z)
    }

    /// A 2 m box standing on the ground, its truth points and its surface.
    fn cube() -> (TriMesh, Surface, Vec<Vec3>) {
        let m = TriMesh::cuboid(v3(-1.0, -1.0, 0.0), v3(1.0, 1.0, 2.0));
        let s = Surface::new(&m, 0.0).unwrap();
        let pts: Vec<Vec3> = m
            .sample_area(30_000, 1)
            .into_iter()
            .filter(|p| p.z > 1.0)
            .collect();
        (m, s, pts)
    }

    #[test]
    fn a_perfect_reconstruction_scores_100() {
        let (m, s, pts) = cube();
        let f = score(&m, &s, &pts, 1.0);
        assert_eq!(f.len(), 2);
        for x in &f {
            assert!(x.precision > 99.9 && x.recall > 99.9 && x.f > 99.9, "{x:?}");
        }
    }

    #[test]
    fn a_shifted_reconstruction_scores_lower() {
        let (mut m, s, pts) = cube();
        // 3 cm east: the east and west faces are 3 cm off, the rest slides in its plane.
        m.map_vertices(|v| v + v3(0.03, 0.0, 0.0));
        let f = score(&m, &s, &pts, 1.0);
        let (at5, at2) = (f[0], f[1]);
        assert!(at5.f > 99.0, "within 5 cm everywhere: {at5:?}");
        // The east and west faces (2 of the 5 faces above 1 m, by area 2 of 4 + 1...)
        // are beyond 2 cm: precision and recall both drop.
        assert!(at2.precision < 80.0 && at2.recall < 80.0, "{at2:?}");
        assert!(at2.f < at5.f);
        // 10 cm up: the top and every side's top rim off by 10 cm at the top face.
        let (mut up, _, _) = cube();
        up.map_vertices(|v| v + v3(0.0, 0.0, 0.1));
        let g = score(&up, &s, &pts, 1.0);
        assert!(g[0].f < 90.0, "{:?}", g[0]);
    }

    #[test]
    fn an_empty_reconstruction_scores_0() {
        let (_, s, pts) = cube();
        let f = score(&TriMesh::default(), &s, &pts, 1.0);
        for x in &f {
            assert_eq!((x.precision, x.recall, x.f), (0.0, 0.0, 0.0));
        }
        // Nothing above the cut counts as nothing.
        let low = TriMesh::cuboid(v3(-1.0, -1.0, 0.0), v3(1.0, 1.0, 0.5));
        let f = score(&low, &s, &pts, 1.0);
        assert_eq!((f[0].precision, f[0].f), (0.0, 0.0));
        // No truth points: recall 0, F 0, no panic.
        let (m, s, _) = cube();
        let f = score(&m, &s, &[], 1.0);
        assert_eq!((f[0].recall, f[0].f), (0.0, 0.0));
        assert!(f[0].precision > 99.9);
        assert_eq!(FScore::from_shares(0.05, 0.0, 0.0).f, 0.0);
        assert!((FScore::from_shares(0.05, 0.5, 1.0).f - 200.0 / 3.0).abs() < 1e-4);
    }

    #[test]
    fn a_fused_box_scores_high_and_more_views_do_not_hurt() {
        use crate::render::{DepthRenderer as _, Renderer};
        use crate::truth::TruthOptions;
        let m = TriMesh::cuboid(v3(-1.5, -1.5, 0.0), v3(1.5, 1.5, 2.5));
        let scene = SceneBox::default();
        let truth = GroundTruth::<20>::build(
            &m,
            &scene,
            &TruthOptions {
                points: 20_000,
                ..TruthOptions::default()
            },
        )
        .unwrap();
        let surface = Surface::new(&m, scene.min.z).unwrap();
        let r = Renderer::new(&m, &scene);
        let k = Intrinsics::default();
        let cfg = ReconConfig::default();
        let mut rec = EpisodeRecon::new(&cfg, &truth);
        let empty = rec.score(&truth, &surface);
        assert_eq!((empty.triangles, empty.scores[0].f), (0, 0.0));
        let mut last = None;
        for (i, p) in [
            v3(0.0, -7.0, 5.0),
            v3(7.0, 0.0, 5.0),
            v3(0.0, 7.0, 5.0),
            v3(-7.0, 0.0, 5.0),
        ]
        .iter()
        .enumerate()
        {
            let pose = CameraPose::look_at(*p, v3(0.0, 0.0, 1.2)).unwrap();
            let frame = r.render(&k, &pose).unwrap();
            rec.add_frame(&frame, &k, &pose);
            let s = rec.score(&truth, &surface);
            let at5 = s.at(0.05).unwrap();
            if i == 0 {
                // One side and the top: precise, half complete or less.
                assert!(at5.precision > 90.0 && at5.recall < 60.0, "{at5:?}");
            }
            last = Some(s);
        }
        let s = last.unwrap();
        let (at5, at2) = (s.at(0.05).unwrap(), s.at(0.02).unwrap());
        assert!(at5.f > 95.0, "{at5:?}");
        assert!(at2.f <= at5.f, "{at2:?}");
    }
}
