//! Reconstruction metrics: voxel CR, face CR, point CR at 0.1 m, Chamfer distance (cm)
//! and AUC, plus the bounded accumulator of observed object points.
//!
//! Voxel and face CR are counted by the core (`SurfaceTruth::coverage`). Point CR is the
//! share of ground-truth points within 0.1 m of an observed point. CD is the two-sided
//! mean nearest distance (not squared, not halved) between observed object points and
//! ground-truth points, in cm. AUC is the mean voxel CR over views 1..N, in percent.

use hestia_core::coverage::Coverage;
use hestia_core::{CameraPose, Intrinsics, Vec3, VoxelGrid};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::render::{Frame, Surface};
use crate::truth::GroundTruth;

/// Radius of the point CR, metres.
pub const POINT_CR_RADIUS: f32 = 0.1;
/// Default cap on the observed points kept for CD (the reference's 100k).
pub const OBSERVED_CAP: usize = 100_000;

/// A static 3-D tree for nearest-neighbour queries (implicit, median split).
#[derive(Debug, Clone, Default)]
pub struct KdTree {
    pts: Vec<Vec3>,
}

impl KdTree {
    /// Builds the tree over `points` (non-finite points are dropped).
    pub fn new(points: &[Vec3]) -> Self {
        let mut pts: Vec<Vec3> = points
            .iter()
            .copied()
            .filter(|p| p.iter().all(|c| c.is_finite()))
            .collect();
        build(&mut pts, 0);
        Self { pts }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    /// Whether the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// Distance from `q` to the nearest point, `None` when empty.
    pub fn nearest_distance(&self, q: &Vec3) -> Option<f32> {
        if self.pts.is_empty() {
            return None;
        }
        Some(nearest(&self.pts, q, f32::INFINITY).sqrt())
    }

    /// Calls `f` with the tree-order index of every point within `r` (inclusive) of `q`.
    pub fn for_each_within(&self, q: &Vec3, r: f32, mut f: impl FnMut(usize)) {
        within(&self.pts, 0, q, r * r, 0, &mut f);
    }

    /// Whether some point lies within `r` (inclusive) of `q`.
    pub fn any_within(&self, q: &Vec3, r: f32) -> bool {
        self.nearest_distance(q).is_some_and(|d| d <= r)
    }
}

fn build(pts: &mut [Vec3], depth: usize) {
    if pts.len() <= 1 {
        return;
    }
    let axis = depth % 3;
    let mid = pts.len() / 2;
    pts.select_nth_unstable_by(mid, |a, b| a[axis].total_cmp(&b[axis]));
    let (lo, hi) = pts.split_at_mut(mid);
    build(lo, depth + 1);
    build(&mut hi[1..], depth + 1);
}

/// Nearest-neighbour descent with the incremental box-distance bound of Arya & Mount:
/// `off` holds the query's offset from the current cell along each axis and `rd` their
/// squared sum, so a far subtree is skipped when its whole cell is farther than `best`,
/// not merely its splitting plane. Without it, queries far from a clustered cloud (early
/// views) visit most of the tree.
fn nearest_in(pts: &[Vec3], q: &Vec3, depth: usize, best: &mut f32, off: &mut [f32; 3], rd: f32) {
    if pts.is_empty() {
        return;
    }
    let mid = pts.len() / 2;
    let p = pts[mid];
    let d2 = (p - q).norm_squared();
    if d2 < *best {
        *best = d2;
    }
    let axis = depth % 3;
    let diff = q[axis] - p[axis];
    let (near, far) = if diff < 0.0 {
        (&pts[..mid], &pts[mid + 1..])
    } else {
        (&pts[mid + 1..], &pts[..mid])
    };
    nearest_in(near, q, depth + 1, best, off, rd);
    let old = off[axis];
    let far_rd = rd - old * old + diff * diff;
    if far_rd < *best {
        off[axis] = diff;
        nearest_in(far, q, depth + 1, best, off, far_rd);
        off[axis] = old;
    }
}

fn within(pts: &[Vec3], base: usize, q: &Vec3, r2: f32, depth: usize, f: &mut impl FnMut(usize)) {
    if pts.is_empty() {
        return;
    }
    let mid = pts.len() / 2;
    if (pts[mid] - q).norm_squared() <= r2 {
        f(base + mid);
    }
    let axis = depth % 3;
    let diff = q[axis] - pts[mid][axis];
    if diff <= 0.0 || diff * diff <= r2 {
        within(&pts[..mid], base, q, r2, depth + 1, f);
    }
    if diff >= 0.0 || diff * diff <= r2 {
        within(&pts[mid + 1..], base + mid + 1, q, r2, depth + 1, f);
    }
}

/// Point CR kept up to date frame by frame: which ground-truth points (in the truth's
/// tree order) lie within [`POINT_CR_RADIUS`] of any observed object point so far.
/// Exact over every observed point (no subsampling) and monotone over views.
#[derive(Debug, Clone, Default)]
pub struct PointCoverage {
    covered: Vec<bool>,
    count: usize,
}

impl PointCoverage {
    /// Nothing covered, for a truth of `n` points.
    pub fn new(n: usize) -> Self {
        Self {
            covered: vec![false; n],
            count: 0,
        }
    }

    /// Marks the ground-truth points near observed point `p`.
    pub fn add(&mut self, truth: &KdTree, p: &Vec3) {
        let (covered, count) = (&mut self.covered, &mut self.count);
        truth.for_each_within(p, POINT_CR_RADIUS, |i| {
            if let Some(c) = covered.get_mut(i)
                && !*c
            {
                *c = true;
                *count += 1;
            }
        });
    }

    /// Share of ground-truth points covered, in [0, 1].
    pub fn ratio(&self) -> f32 {
        if self.covered.is_empty() {
            0.0
        } else {
            self.count as f32 / self.covered.len() as f32
        }
    }
}

/// The object hits of `frame` (taken with `k` from `pose`) whose depth lies in the
/// camera's valid range, every `stride`-th pixel, as world points.
pub fn object_points<'a>(
    frame: &'a Frame,
    k: &'a Intrinsics,
    pose: &CameraPose,
    stride: u32,
) -> impl Iterator<Item = Vec3> + 'a {
    let stride = stride.max(1) as usize;
    let rot = pose.rotation();
    let origin = pose.position;
    let ok = frame.width == k.width && frame.height == k.height;
    (0..if ok { k.height } else { 0 })
        .step_by(stride)
        .flat_map(move |v| {
            (0..k.width).step_by(stride).filter_map(move |u| {
                let i = (v * k.width + u) as usize;
                let d = frame.depth[i];
                (frame.surface[i] == Surface::Object && d >= k.min_range && d <= k.max_range)
                    .then(|| origin + rot * (k.pixel_ray(u, v) * d))
            })
        })
}

/// Squared distance from `q` to the nearest point closer than `sqrt(bound)`, or `bound`.
fn nearest(pts: &[Vec3], q: &Vec3, bound: f32) -> f32 {
    let mut best = bound;
    nearest_in(pts, q, 0, &mut best, &mut [0.0; 3], 0.0);
    best
}

/// Share (in [0, 1]) of `truth` points within `radius` of an observed point; 0 when
/// either set is empty.
pub fn point_coverage(truth: &[Vec3], observed: &KdTree, radius: f32) -> f32 {
    if truth.is_empty() || observed.is_empty() {
        return 0.0;
    }
    let r2 = radius * radius;
    let hit = truth
        .iter()
        // Bounding the search by the radius prunes everything farther at once.
        .filter(|p| nearest(&observed.pts, p, r2 * (1.0 + 1e-6)) <= r2)
        .count();
    hit as f32 / truth.len() as f32
}

/// Two-sided mean nearest distance in centimetres; `None` when either set is empty.
pub fn chamfer_cm(a: &[Vec3], b: &[Vec3]) -> Option<f32> {
    let ta = KdTree::new(a);
    let tb = KdTree::new(b);
    chamfer_cm_trees(&ta, &tb)
}

fn mean_nearest(from: &KdTree, to: &KdTree) -> f64 {
    let s: f64 = from
        .pts
        .iter()
        .map(|p| f64::from(to.nearest_distance(p).unwrap_or(0.0)))
        .sum();
    s / from.len() as f64
}

/// [`chamfer_cm`] over prebuilt trees.
pub fn chamfer_cm_trees(a: &KdTree, b: &KdTree) -> Option<f32> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    Some(((mean_nearest(a, b) + mean_nearest(b, a)) * 100.0) as f32)
}

/// Mean of the per-view voxel CRs (each in [0, 1]) over views 1..N, in percent.
pub fn auc_percent(voxel_cr_per_view: &[f32]) -> f32 {
    if voxel_cr_per_view.is_empty() {
        return 0.0;
    }
    voxel_cr_per_view.iter().sum::<f32>() / voxel_cr_per_view.len() as f32 * 100.0
}

/// Observed object points with bounded memory: a seeded reservoir sample of every
/// object hit seen so far, at most `cap` points.
#[derive(Debug, Clone)]
pub struct ObservedCloud {
    cap: usize,
    seen: u64,
    points: Vec<Vec3>,
    rng: ChaCha8Rng,
}

impl ObservedCloud {
    /// An empty cloud keeping at most `cap` points, sampling with `seed`.
    pub fn new(cap: usize, seed: u64) -> Self {
        Self {
            cap,
            seen: 0,
            points: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Forgets everything (new episode), reseeding the sampler.
    pub fn reset(&mut self, seed: u64) {
        self.seen = 0;
        self.points.clear();
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Adds the object hits of `frame` (taken with `k` from `pose`) whose depth lies in
    /// the camera's valid range, every `stride`-th pixel in both directions.
    pub fn add_frame(&mut self, frame: &Frame, k: &Intrinsics, pose: &CameraPose, stride: u32) {
        for p in object_points(frame, k, pose, stride) {
            self.push(p);
        }
    }

    /// Offers one point to the reservoir.
    pub fn push(&mut self, p: Vec3) {
        self.seen += 1;
        if self.points.len() < self.cap {
            self.points.push(p);
        } else if self.cap > 0 {
            let j = self.rng.random_range(0..self.seen);
            if (j as usize) < self.cap {
                self.points[j as usize] = p;
            }
        }
    }

    /// The kept points.
    pub fn points(&self) -> &[Vec3] {
        &self.points
    }

    /// Object hits offered so far.
    pub fn seen(&self) -> u64 {
        self.seen
    }
}

/// The metrics of an episode (or a prefix of one).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// Views taken.
    pub views: usize,
    /// Voxel CR after the last view, percent.
    pub voxel_cr: f32,
    /// Face CR after the last view, percent.
    pub face_cr: f32,
    /// Point CR at 0.1 m, percent.
    pub point_cr: f32,
    /// Chamfer distance, cm (`None` without observed object points).
    pub cd_cm: Option<f32>,
    /// Mean voxel CR over views 1..N, percent.
    pub auc: f32,
    /// The core's counts after the last view.
    pub coverage: Coverage,
}

/// All metrics of `grid` against `truth`, with the observed cloud and the per-view voxel
/// CR history (fractions). Point CR is measured on the (subsampled) cloud.
pub fn compute<const G: usize>(
    truth: &GroundTruth<G>,
    grid: &VoxelGrid<G>,
    cloud: &ObservedCloud,
    voxel_cr_history: &[f32],
) -> Metrics {
    let obs = KdTree::new(cloud.points());
    let point_cr = point_coverage(truth.points(), &obs, POINT_CR_RADIUS);
    compute_with(truth, grid, &obs, point_cr, voxel_cr_history)
}

/// [`compute`] with the observed tree built and the point CR (a fraction) tracked by the
/// caller, e.g. with [`PointCoverage`].
pub fn compute_with<const G: usize>(
    truth: &GroundTruth<G>,
    grid: &VoxelGrid<G>,
    observed: &KdTree,
    point_cr: f32,
    voxel_cr_history: &[f32],
) -> Metrics {
    let coverage = truth.surface().coverage(grid);
    Metrics {
        views: voxel_cr_history.len(),
        voxel_cr: coverage.voxel_ratio() * 100.0,
        face_cr: coverage.face_ratio() * 100.0,
        point_cr: point_cr * 100.0,
        cd_cm: chamfer_cm_trees(observed, truth.points_tree()),
        auc: auc_percent(voxel_cr_history),
        coverage,
    }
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

    fn cloud(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| v3(rng.random(), rng.random(), rng.random()) * 5.0)
            .collect()
    }

    #[test]
    fn radius_search_and_tracked_point_coverage_match_brute_force() {
        let gt = cloud(3000, 3);
        let tree = KdTree::new(&gt);
        let obs = cloud(400, 4);
        let mut tracked = PointCoverage::new(tree.len());
        for (k, q) in obs.iter().enumerate() {
            let mut found = Vec::new();
            tree.for_each_within(q, 0.3, |i| found.push(i));
            let brute = gt.iter().filter(|p| (*p - q).norm() <= 0.3).count();
            assert_eq!(found.len(), brute);
            tracked.add(&tree, q);
            if k % 100 == 99 {
                let direct = point_coverage(&gt, &KdTree::new(&obs[..=k]), POINT_CR_RADIUS);
                assert!(
                    (tracked.ratio() - direct).abs() < 1e-6,
                    "{} vs {}",
                    tracked.ratio(),
                    direct
                );
            }
        }
        assert!(tracked.ratio() > 0.0);
    }

    #[test]
    fn kdtree_matches_brute_force() {
        let pts = cloud(2000, 1);
        let t = KdTree::new(&pts);
        for q in cloud(200, 2) {
            let brute = pts
                .iter()
                .map(|p| (p - q).norm())
                .fold(f32::INFINITY, f32::min);
            assert!((t.nearest_distance(&q).unwrap() - brute).abs() < 1e-6);
            assert_eq!(t.any_within(&q, 0.2), brute <= 0.2);
        }
        assert_eq!(KdTree::new(&[]).nearest_distance(&Vec3::zeros()), None);
    }

    #[test]
    fn chamfer_and_point_cr_identities() {
        let a = cloud(3000, 3);
        assert!(chamfer_cm(&a, &a).unwrap().abs() < 1e-6);
        assert_eq!(point_coverage(&a, &KdTree::new(&a), POINT_CR_RADIUS), 1.0);
        assert_eq!(point_coverage(&a, &KdTree::new(&[]), POINT_CR_RADIUS), 0.0);
        assert_eq!(chamfer_cm(&a, &[]), None);
        // Shifting every point by 3 cm along z: CD close to 3 + 3 cm (nearest may be closer).
        let b: Vec<Vec3> = a.iter().map(|p| p + v3(0.0, 0.0, 0.03)).collect();
        let cd = chamfer_cm(&a, &b).unwrap();
        assert!(cd > 0.5 && cd <= 6.0 + 1e-3, "{cd}");
        // A single point far away: point CR 0.
        assert_eq!(
            point_coverage(&a, &KdTree::new(&[v3(100.0, 0.0, 0.0)]), 0.1),
            0.0
        );
    }

    #[test]
    fn reservoir_is_bounded_and_seeded() {
        let mut c = ObservedCloud::new(100, 7);
        for p in cloud(10_000, 4) {
            c.push(p);
        }
        assert_eq!(c.points().len(), 100);
        assert_eq!(c.seen(), 10_000);
        let mut d = ObservedCloud::new(100, 7);
        for p in cloud(10_000, 4) {
            d.push(p);
        }
        assert_eq!(c.points(), d.points());
        // Late points get in: the reservoir is not just the first 100.
        let late = cloud(10_000, 4)[100..].to_vec();
        assert!(c.points().iter().any(|p| late.contains(p)));
    }

    #[test]
    fn perfect_and_empty_observations() {
        let m = TriMesh::cuboid(v3(-1.8, -1.8, 0.0), v3(1.8, 1.8, 2.8));
        let s = SceneBox::default();
        let truth = GroundTruth::<20>::build(
            &m,
            &s,
            &TruthOptions {
                points: 5000,
                ..TruthOptions::default()
            },
        )
        .unwrap();
        // Empty observation.
        let grid = VoxelGrid::<20>::new(s);
        let empty = compute(&truth, &grid, &ObservedCloud::new(OBSERVED_CAP, 0), &[0.0]);
        assert_eq!(
            (empty.voxel_cr, empty.face_cr, empty.point_cr),
            (0.0, 0.0, 0.0)
        );
        assert_eq!(empty.cd_cm, None);
        // Perfect observation: every GT face seen, every surface voxel occupied, the
        // observed cloud equals the GT points.
        let mut grid = VoxelGrid::<20>::new(s);
        for v in hestia_core::scene::voxels::<20>() {
            let f = truth.surface().faces(v);
            if f != 0 {
                grid.set(v, LOGODDS_HIT, f);
            }
        }
        let mut c = ObservedCloud::new(OBSERVED_CAP, 0);
        for &p in truth.points() {
            c.push(p);
        }
        let full = compute(&truth, &grid, &c, &[0.5, 1.0]);
        assert_eq!(
            (full.voxel_cr, full.face_cr, full.point_cr),
            (100.0, 100.0, 100.0)
        );
        assert!(full.cd_cm.unwrap() < 1e-4);
        assert!((full.auc - 75.0).abs() < 1e-4);
        assert_eq!(full.views, 2);
    }

    #[test]
    fn observed_cloud_from_a_rendered_box_lies_on_the_box() {
        let m = TriMesh::cuboid(v3(-1.0, -1.0, 0.0), v3(1.0, 1.0, 2.0));
        let s = SceneBox::default();
        let r = crate::render::Renderer::new(&m, &s);
        let k = Intrinsics::default().scaled(64, 64);
        let pose = CameraPose::look_at(v3(0.0, -6.0, 4.0), v3(0.0, 0.0, 1.0)).unwrap();
        let f = r.render(&k, &pose).unwrap();
        let mut c = ObservedCloud::new(OBSERVED_CAP, 0);
        c.add_frame(&f, &k, &pose, 1);
        assert_eq!(c.points().len(), f.count(Surface::Object));
        assert!(!c.points().is_empty());
        for p in c.points() {
            let on = (p.y + 1.0).abs() < 1e-3 || (p.z - 2.0).abs() < 1e-3;
            assert!(on && p.x.abs() <= 1.001, "{p:?}");
        }
    }
}
