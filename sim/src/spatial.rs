//! Spatial indexes over point clouds: a k-d tree for nearest-neighbour queries (Chamfer
//! distance), a uniform cell index for fixed-radius queries (point coverage) and a
//! voxel downsampler (one representative point per cell).

use std::collections::HashSet;

use hestia_core::Vec3;

/// A static 3-D tree for nearest-neighbour queries (implicit, median split).
#[derive(Debug, Clone, Default)]
pub struct KdTree {
    pts: Vec<Vec3>,
}

impl KdTree {
    /// Builds the tree over `points` (non-finite points are dropped).
    pub fn new(points: &[Vec3]) -> Self {
        let mut pts = finite(points);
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

    /// The points, in tree order.
    pub fn points(&self) -> &[Vec3] {
        &self.pts
    }

    /// Distance from `q` to the nearest point, `None` when empty.
    pub fn nearest_distance(&self, q: &Vec3) -> Option<f32> {
        if self.pts.is_empty() {
            return None;
        }
        Some(nearest(&self.pts, q).sqrt())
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

/// Squared distance from `q` to the nearest point (infinite when there is none).
fn nearest(pts: &[Vec3], q: &Vec3) -> f32 {
    let mut best = f32::INFINITY;
    nearest_in(pts, q, 0, &mut best, &mut [0.0; 3], 0.0);
    best
}

/// The finite points of `points` (a NaN or infinite sample cannot be indexed).
fn finite(points: &[Vec3]) -> Vec<Vec3> {
    points
        .iter()
        .copied()
        .filter(|p| p.iter().all(|c| c.is_finite()))
        .collect()
}

/// Points bucketed in a uniform grid of cubic cells (compressed rows): fixed-radius
/// queries visit only the cells the query ball touches. Point indices are the
/// index's own order ([`CellIndex::points`]).
#[derive(Debug, Clone, Default)]
pub struct CellIndex {
    lo: Vec3,
    cell: f32,
    dims: [usize; 3],
    starts: Vec<u32>,
    pts: Vec<Vec3>,
}

impl CellIndex {
    /// Buckets the finite `points` in cells of side `cell` (> 0) over their bounds.
    pub fn new(points: &[Vec3], cell: f32) -> Self {
        let pts = finite(points);
        if pts.is_empty() || !(cell > 0.0 && cell.is_finite()) {
            return Self::default();
        }
        let lo = pts
            .iter()
            .fold(Vec3::repeat(f32::INFINITY), |a, p| a.inf(p));
        let hi = pts
            .iter()
            .fold(Vec3::repeat(f32::NEG_INFINITY), |a, p| a.sup(p));
        let dims: [usize; 3] = std::array::from_fn(|a| ((hi[a] - lo[a]) / cell) as usize + 1);
        let mut index = Self {
            lo,
            cell,
            dims,
            starts: vec![0; dims[0] * dims[1] * dims[2] + 1],
            pts: Vec::new(),
        };
        let keys: Vec<usize> = pts.iter().map(|p| index.flat(index.cell_of(p))).collect();
        for &k in &keys {
            index.starts[k + 1] += 1;
        }
        for i in 1..index.starts.len() {
            index.starts[i] += index.starts[i - 1];
        }
        let mut fill = index.starts.clone();
        index.pts = vec![Vec3::zeros(); pts.len()];
        for (p, &k) in pts.iter().zip(&keys) {
            index.pts[fill[k] as usize] = *p;
            fill[k] += 1;
        }
        index
    }

    fn cell_of(&self, p: &Vec3) -> [usize; 3] {
        std::array::from_fn(|a| {
            (((p[a] - self.lo[a]) / self.cell).max(0.0) as usize).min(self.dims[a] - 1)
        })
    }

    fn flat(&self, c: [usize; 3]) -> usize {
        (c[0] * self.dims[1] + c[1]) * self.dims[2] + c[2]
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.pts.len()
    }

    /// Whether the index holds no point.
    pub fn is_empty(&self) -> bool {
        self.pts.is_empty()
    }

    /// The points, in index order.
    pub fn points(&self) -> &[Vec3] {
        &self.pts
    }

    /// Calls `f` with the index of every point within `r` (inclusive) of `q`.
    pub fn for_each_within(&self, q: &Vec3, r: f32, mut f: impl FnMut(usize)) {
        if self.pts.is_empty() || !q.iter().all(|c| c.is_finite()) {
            return;
        }
        let r2 = r * r;
        let mut range = [(0usize, 0usize); 3];
        for a in 0..3 {
            let lo = ((q[a] - r - self.lo[a]) / self.cell).floor();
            let hi = ((q[a] + r - self.lo[a]) / self.cell).floor();
            if hi < 0.0 || lo > (self.dims[a] - 1) as f32 {
                return;
            }
            range[a] = (lo.max(0.0) as usize, (hi as usize).min(self.dims[a] - 1));
        }
        for x in range[0].0..=range[0].1 {
            for y in range[1].0..=range[1].1 {
                let row = self.flat([x, y, 0]);
                let (s, e) = (
                    self.starts[row + range[2].0] as usize,
                    self.starts[row + range[2].1 + 1] as usize,
                );
                for (i, p) in self.pts[s..e].iter().enumerate() {
                    if (p - q).norm_squared() <= r2 {
                        f(s + i);
                    }
                }
            }
        }
    }
}

/// Largest dense cell count a [`Downsampler`] allocates (one bit each, 32 MiB); a
/// larger box falls back to a hash set.
const DENSE_CELLS: usize = 1 << 28;

/// Keeps the first point that falls in each cubic cell of side `cell`: a voxel
/// downsampling that never moves a point (a kept point is a real sample).
#[derive(Debug, Clone)]
pub struct Downsampler {
    lo: Vec3,
    per_cell: f32,
    dims: [usize; 3],
    dense: Vec<u64>,
    sparse: HashSet<u64>,
    kept: Vec<Vec3>,
}

impl Downsampler {
    /// A downsampler of cell side `cell` (> 0) for points inside `[lo, hi]`; points
    /// outside are kept in a hash set of the same cells, so nothing is lost.
    pub fn new(lo: Vec3, hi: Vec3, cell: f32) -> Self {
        let cell = if cell > 0.0 && cell.is_finite() {
            cell
        } else {
            0.02
        };
        let dims: [usize; 3] =
            std::array::from_fn(|a| (((hi[a] - lo[a]) / cell).max(0.0) as usize) + 1);
        let n = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
        let dense = if n <= DENSE_CELLS {
            vec![0u64; n.div_ceil(64)]
        } else {
            Vec::new()
        };
        Self {
            lo,
            per_cell: 1.0 / cell,
            dims,
            dense,
            sparse: HashSet::new(),
            kept: Vec::new(),
        }
    }

    /// Offers `p`; returns whether it was kept (the first point of its cell).
    pub fn insert(&mut self, p: Vec3) -> bool {
        if !p.iter().all(|c| c.is_finite()) {
            return false;
        }
        let g: [f32; 3] = std::array::from_fn(|a| ((p[a] - self.lo[a]) * self.per_cell).floor());
        let inside =
            !self.dense.is_empty() && (0..3).all(|a| g[a] >= 0.0 && (g[a] as usize) < self.dims[a]);
        let new = if inside {
            let i = (g[0] as usize * self.dims[1] + g[1] as usize) * self.dims[2] + g[2] as usize;
            let (w, b) = (i / 64, 1u64 << (i % 64));
            let new = self.dense[w] & b == 0;
            self.dense[w] |= b;
            new
        } else {
            // 21 bits per axis, offset so that negative cells pack too.
            let key = g.iter().fold(0u64, |k, &c| {
                (k << 21) | ((c as i64 + (1 << 20)) as u64 & 0x1f_ffff)
            });
            self.sparse.insert(key)
        };
        if new {
            self.kept.push(p);
        }
        new
    }

    /// The kept points, in the order they were kept.
    pub fn points(&self) -> &[Vec3] {
        &self.kept
    }
}

/// The points of `points` that a [`Downsampler`] of cell `cell` keeps, in order.
pub fn downsample(points: &[Vec3], cell: f32) -> Vec<Vec3> {
    let finite = points.iter().filter(|p| p.iter().all(|c| c.is_finite()));
    let lo = finite
        .clone()
        .fold(Vec3::repeat(f32::INFINITY), |a, p| a.inf(p));
    let hi = finite.fold(Vec3::repeat(f32::NEG_INFINITY), |a, p| a.sup(p));
    if !(lo.iter().all(|c| c.is_finite())) {
        return Vec::new();
    }
    let mut d = Downsampler::new(lo, hi, cell);
    for &p in points {
        d.insert(p);
    }
    d.kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cloud(n: usize, seed: u64) -> Vec<Vec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| Vec3::new(rng.random(), rng.random(), rng.random()) * 5.0)
            .collect()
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
        }
        assert_eq!(KdTree::new(&[]).nearest_distance(&Vec3::zeros()), None);
    }

    #[test]
    fn radius_queries_match_brute_force() {
        let pts = cloud(3000, 3);
        let cells = CellIndex::new(&pts, 0.1);
        assert_eq!(cells.len(), pts.len());
        for (k, q) in cloud(300, 4).iter().enumerate() {
            // Radii below, at and above the cell size.
            let r = [0.05, 0.1, 0.3][k % 3];
            let brute = pts.iter().filter(|p| (*p - q).norm() <= r).count();
            let mut found = Vec::new();
            cells.for_each_within(q, r, |i| found.push(i));
            assert_eq!(found.len(), brute);
            assert!(found.iter().all(|&i| (cells.points()[i] - q).norm() <= r));
        }
        // Far away and non-finite queries find nothing.
        let mut n = 0;
        cells.for_each_within(&Vec3::repeat(100.0), 0.1, |_| n += 1);
        cells.for_each_within(&Vec3::repeat(f32::NAN), 0.1, |_| n += 1);
        assert_eq!(n, 0);
    }

    #[test]
    fn downsampling_keeps_one_real_point_per_cell() {
        let pts = cloud(20_000, 5);
        let mut dense = Downsampler::new(Vec3::zeros(), Vec3::repeat(5.0), 0.5);
        for &p in &pts {
            dense.insert(p);
        }
        let kept = dense.points().to_vec();
        // 5 m / 0.5 m = 10 cells per axis, all filled by 20k uniform points.
        assert_eq!(kept.len(), 1000);
        assert!(kept.iter().all(|k| pts.contains(k)));
        let auto = downsample(&pts, 0.5);
        assert!((1000..=1331).contains(&auto.len()) && auto.iter().all(|k| pts.contains(k)));
        // The dense and the sparse paths agree.
        let mut sparse = Downsampler::new(Vec3::repeat(10.0), Vec3::repeat(11.0), 0.5);
        for &p in &pts {
            sparse.insert(p);
        }
        assert_eq!(sparse.points(), &kept[..]);
        assert!(!sparse.insert(pts[0]));
        assert!(!sparse.insert(Vec3::repeat(f32::NAN)));
    }
}
