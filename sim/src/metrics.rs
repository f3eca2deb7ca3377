//! Reconstruction metrics, accumulated frame by frame over an episode.
//!
//! - **CR** (the headline): the share of the evaluation grid's counted surface cells that
//!   a depth sample hit ([`crate::evalgrid`]: 0.25 m cells, z >= 1 m, the paper's
//!   formula at a finer resolution).
//! - **CR at 1 m** and **face CR**: counted by the core on the planner's grid
//!   (`SurfaceTruth::coverage`), as the paper and the reward do.
//! - **Point CR**: as in the reference code, the share of ground-truth surface points
//!   within [`POINT_CR_RADIUS`] of a captured point, both clouds cut at z > 1 m (which
//!   also removes the unseeable rim under the object).
//! - **Chamfer distance**, split: accuracy (mean distance from each captured point to
//!   the truth) and completeness (from each truth point to the captured cloud), both
//!   over clouds downsampled to [`CD_CELL_M`] cells and cut at z > 1 m; CD is their sum
//!   (not squared, not halved), in cm.
//! - **AUC**: the mean CR over views 1..N, in percent.
//!
//! Captured points are the depth samples that hit the object (the simulator knows which
//! surface a ray hit). They are downsampled as they arrive, so the cloud's memory is
//! bounded by the object's surface area over the cell size, whatever the resolution and
//! number of frames; point CR is tracked on the same downsampled cloud.

use hestia_core::coverage::Coverage;
use hestia_core::{CameraFrame, CameraPose, Intrinsics, Vec3, VoxelGrid};

use crate::evalgrid::{CUT_HEIGHT_M, EvalCoverage};
use crate::render::{Image, Surface};
use crate::spatial::{Downsampler, KdTree};
use crate::truth::GroundTruth;

/// The point CR's radius and the Chamfer clouds' cell: the ground truth prepares its
/// clouds for them, so they are defined there.
pub use crate::truth::{CD_CELL_M, POINT_CR_RADIUS};

/// Mean of the per-view values (each in [0, 1]) over views 1..N, in percent.
pub fn auc_percent(per_view: &[f32]) -> f32 {
    if per_view.is_empty() {
        return 0.0;
    }
    per_view.iter().sum::<f32>() / per_view.len() as f32 * 100.0
}

/// The coverage figures after one view, in percent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CoverageFigures {
    /// Headline CR on the evaluation grid; `None` when the object has no counted cell.
    pub cr: Option<f32>,
    /// CR on the planner's 1 m grid (the paper's resolution).
    pub cr_1m: f32,
    /// Face CR on the planner's grid.
    pub face_cr: f32,
    /// Point CR at [`POINT_CR_RADIUS`].
    pub point_cr: f32,
}

/// Chamfer distance and its two sides, cm.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Chamfer {
    /// Captured -> truth: how far captured points lie from the surface.
    pub accuracy_cm: f32,
    /// Truth -> captured: how far the surface lies from what was captured.
    pub completeness_cm: f32,
}

impl Chamfer {
    /// The two sides summed (the reference's CD).
    pub fn total_cm(&self) -> f32 {
        self.accuracy_cm + self.completeness_cm
    }

    /// Both sides between two trees; `None` when either is empty.
    pub fn between(captured: &KdTree, truth: &KdTree) -> Option<Self> {
        if captured.is_empty() || truth.is_empty() {
            return None;
        }
        Some(Self {
            accuracy_cm: (mean_nearest(captured, truth) * 100.0) as f32,
            completeness_cm: (mean_nearest(truth, captured) * 100.0) as f32,
        })
    }
}

fn mean_nearest(from: &KdTree, to: &KdTree) -> f64 {
    let s: f64 = from
        .points()
        .iter()
        .map(|p| f64::from(to.nearest_distance(p).unwrap_or(0.0)))
        .sum();
    s / from.len() as f64
}

/// The depth samples of `frame` (taken with `k` from `pose`) whose depth lies in the
/// camera's range, as world points with the surface each one hit.
pub fn frame_hits<'a>(
    frame: &'a Image,
    k: &'a Intrinsics,
    pose: impl Into<CameraFrame>,
) -> impl Iterator<Item = (Vec3, Surface)> + 'a {
    let pose: CameraFrame = pose.into();
    let (rot, origin) = (pose.rotation, pose.position);
    let w = k.width as usize;
    let n = if frame.width == k.width && frame.height == k.height {
        frame.depth.len()
    } else {
        0
    };
    frame.depth[..n]
        .iter()
        .zip(&frame.surface)
        .enumerate()
        .filter(|(_, (d, _))| **d >= k.min_range && **d <= k.max_range)
        .map(move |(i, (&d, &s))| {
            let ray = k.pixel_ray((i % w) as u32, (i / w) as u32);
            (origin + rot * (ray * d), s)
        })
}

/// Every metric of one episode, updated with each captured frame.
#[derive(Debug, Clone)]
pub struct EpisodeMetrics {
    eval: EvalCoverage,
    cloud: Downsampler,
    covered_points: Vec<bool>,
    covered_count: usize,
    cut_z: f32,
}

impl EpisodeMetrics {
    /// Nothing captured yet, against `truth`.
    pub fn new<const G: usize>(truth: &GroundTruth<G>) -> Self {
        let (lo, hi) = truth.bounds();
        let margin = Vec3::repeat(CD_CELL_M);
        Self {
            eval: EvalCoverage::new(truth.eval_grid()),
            cloud: Downsampler::new(lo - margin, hi + margin, CD_CELL_M),
            covered_points: vec![false; truth.points().len()],
            covered_count: 0,
            cut_z: truth.scene().min.z + CUT_HEIGHT_M,
        }
    }

    /// Evaluation cells a frame taken with `k` from `pose` would newly hit (the headline
    /// CR's gain, in cells); nothing is recorded.
    pub fn new_cells<const G: usize>(
        &self,
        truth: &GroundTruth<G>,
        frame: &Image,
        k: &Intrinsics,
        pose: &CameraPose,
    ) -> usize {
        self.eval.count_new(
            truth.eval_grid(),
            frame_hits(frame, k, pose).map(|(p, _)| p),
        )
    }

    /// Adds a metric frame taken with `k` from `pose`: every pixel whose depth lies in
    /// the camera's range marks its evaluation cell; object hits above the cut join the
    /// captured cloud and cover the truth points near them.
    pub fn add_frame<const G: usize>(
        &mut self,
        truth: &GroundTruth<G>,
        frame: &Image,
        k: &Intrinsics,
        pose: impl Into<CameraFrame>,
    ) {
        let grid = truth.eval_grid();
        for (p, s) in frame_hits(frame, k, pose) {
            self.eval.hit(grid, &p);
            if s == Surface::Object && p.z > self.cut_z && self.cloud.insert(p) {
                let (covered, count) = (&mut self.covered_points, &mut self.covered_count);
                truth.points().for_each_within(&p, POINT_CR_RADIUS, |j| {
                    if !covered[j] {
                        covered[j] = true;
                        *count += 1;
                    }
                });
            }
        }
    }

    /// The coverage figures now, with `grid` the planner's fused grid.
    pub fn figures<const G: usize>(
        &self,
        truth: &GroundTruth<G>,
        grid: &VoxelGrid<G>,
    ) -> CoverageFigures {
        let c = truth.surface().coverage(grid);
        CoverageFigures {
            cr: self.eval.ratio().map(|r| r * 100.0),
            cr_1m: c.voxel_ratio() * 100.0,
            face_cr: c.face_ratio() * 100.0,
            point_cr: self.point_ratio() * 100.0,
        }
    }

    /// Share of truth points covered, in [0, 1] (0 when the truth has none).
    fn point_ratio(&self) -> f32 {
        if self.covered_points.is_empty() {
            0.0
        } else {
            self.covered_count as f32 / self.covered_points.len() as f32
        }
    }

    /// Chamfer distance between the captured cloud and the truth (a nearest-neighbour
    /// pass over both clouds: run it once per episode, not per view).
    pub fn chamfer<const G: usize>(&self, truth: &GroundTruth<G>) -> Option<Chamfer> {
        Chamfer::between(&KdTree::new(self.cloud.points()), truth.cd_points())
    }

    /// The captured cloud (downsampled object hits above the cut).
    pub fn captured(&self) -> &[Vec3] {
        self.cloud.points()
    }
}

/// The metrics of an episode (or a prefix of one), as SITL reports them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// Views taken.
    pub views: usize,
    /// Coverage figures after the last view.
    pub figures: CoverageFigures,
    /// Chamfer distance after the last view (`None` without captured object points).
    pub chamfer: Option<Chamfer>,
    /// Mean 1 m voxel CR over views 1..N, percent.
    pub auc_1m: f32,
    /// The core's counts after the last view.
    pub coverage: Coverage,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::TriMesh;
    use crate::render::DepthRenderer as _;
    use crate::truth::TruthOptions;
    use hestia_core::SceneBox;
    use hestia_core::grid::LOGODDS_HIT;

    fn v3(x: f32, y: f32, z: f32) -> Vec3 {
        Vec3::new(x, y, z)
    }

    fn box_truth() -> (TriMesh, GroundTruth<20>) {
        let m = TriMesh::cuboid(v3(-1.8, -1.8, 0.0), v3(1.8, 1.8, 2.8));
        let opts = TruthOptions {
            points: 20_000,
            ..TruthOptions::default()
        };
        let t = GroundTruth::<20>::build(&m, &SceneBox::default(), &opts).unwrap();
        (m, t)
    }

    #[test]
    fn chamfer_sides() {
        let (_, truth) = box_truth();
        let same = Chamfer::between(truth.cd_points(), truth.cd_points()).unwrap();
        assert_eq!(same.total_cm(), 0.0);
        // A cloud 3 cm above the top face: accuracy about 3 cm, completeness large
        // (the sides were not captured).
        let lifted: Vec<Vec3> = truth
            .cd_points()
            .points()
            .iter()
            .filter(|p| p.z > 2.79)
            .map(|p| p + v3(0.0, 0.0, 0.03))
            .collect();
        let c = Chamfer::between(&KdTree::new(&lifted), truth.cd_points()).unwrap();
        assert!((c.accuracy_cm - 3.0).abs() < 0.2, "{c:?}");
        assert!(c.completeness_cm > 10.0, "{c:?}");
        assert!((c.total_cm() - c.accuracy_cm - c.completeness_cm).abs() < 1e-4);
        assert_eq!(Chamfer::between(&KdTree::new(&[]), truth.cd_points()), None);
    }

    #[test]
    fn empty_and_perfect_grids() {
        let (_, truth) = box_truth();
        let s = *truth.scene();
        let m = EpisodeMetrics::new(&truth);
        let grid = VoxelGrid::<20>::new(s);
        let f = m.figures(&truth, &grid);
        assert_eq!(
            (f.cr, f.cr_1m, f.face_cr, f.point_cr),
            (Some(0.0), 0.0, 0.0, 0.0)
        );
        assert_eq!(m.chamfer(&truth), None);
        let mut grid = VoxelGrid::<20>::new(s);
        for v in hestia_core::scene::voxels::<20>() {
            let f = truth.surface().faces(v);
            if f != 0 {
                grid.set(v, LOGODDS_HIT, f);
            }
        }
        let f = m.figures(&truth, &grid);
        assert_eq!((f.cr_1m, f.face_cr), (100.0, 100.0));
        assert!((auc_percent(&[0.5, 1.0]) - 75.0).abs() < 1e-4);
    }

    #[test]
    fn frames_from_around_the_box_cover_it() {
        let (mesh, truth) = box_truth();
        let s = *truth.scene();
        let r = crate::render::Renderer::new(&mesh, &s);
        let k = Intrinsics::default().scaled(200, 200);
        let mut m = EpisodeMetrics::new(&truth);
        let mut last = 0.0;
        for (i, p) in [
            v3(0.0, -7.0, 5.0),
            v3(7.0, 0.0, 5.0),
            v3(0.0, 7.0, 5.0),
            v3(-7.0, 0.0, 5.0),
        ]
        .iter()
        .enumerate()
        {
            let pose = CameraPose::look_at(*p, v3(0.0, 0.0, 1.4)).unwrap();
            let frame = r.render(&k, &pose).unwrap();
            m.add_frame(&truth, &frame, &k, &pose);
            let f = m.figures(&truth, &VoxelGrid::<20>::new(s));
            let (cr, pcr) = (f.cr.unwrap(), f.point_cr);
            assert!(cr >= last, "CR is monotone");
            last = cr;
            if i == 0 {
                // One side and the top: well under half of each.
                assert!(cr > 15.0 && cr < 60.0 && pcr > 15.0 && pcr < 60.0, "{f:?}");
            }
        }
        let f = m.figures(&truth, &VoxelGrid::<20>::new(s));
        assert!(f.cr.unwrap() > 95.0 && f.point_cr > 95.0, "{f:?}");
        assert!(m.captured().iter().all(|p| p.z > 1.0));
        // Both sides are bounded by the spacing of 20k truth points (about 5 cm here),
        // against tens of cm with a side missing (`chamfer_sides`).
        let c = m.chamfer(&truth).unwrap();
        assert!(c.accuracy_cm < 4.0 && c.completeness_cm < 4.0, "{c:?}");
    }
}
