//! The fused point cloud: every return of every view, averaged per voxel of a grid
//! (default 1 cm), with a normal (from the depth image's neighbours, turned toward the
//! camera) and the gray intensity. Bounded: past `max_points` voxels, points that would
//! open a new one are counted and dropped (the companion builds one at mission end).

use hestia_core::{SceneBox, Vec3};

use crate::View;
use crate::hash::{CellMap, cell_of};

/// How far past the scene box a reconstruction keeps what it sees: the ground is the
/// box's floor, and half its points would fall a rounding error below it.
pub const BOX_MARGIN_M: f32 = 0.05;

/// The scene box grown by [`BOX_MARGIN_M`]: what the cloud and the mesh are cut to.
pub fn cut_box(scene: &SceneBox) -> SceneBox {
    SceneBox {
        min: scene.min - Vec3::repeat(BOX_MARGIN_M),
        max: scene.max + Vec3::repeat(BOX_MARGIN_M),
    }
}

/// How the cloud is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudParams {
    /// Voxel edge, metres.
    pub voxel_m: f32,
    /// Points outside this box are left out (`None`: none are).
    pub bounds: Option<SceneBox>,
    /// Most voxels (so points) kept.
    pub max_points: usize,
}

impl Default for CloudParams {
    fn default() -> Self {
        Self {
            voxel_m: 0.01,
            bounds: None,
            max_points: 4_000_000,
        }
    }
}

/// One point of the cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// World position, metres.
    pub position: [f32; 3],
    /// Unit normal, toward the cameras that saw it.
    pub normal: [f32; 3],
    /// Gray intensity.
    pub gray: u8,
}

#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    sum: [f32; 3],
    normal: [f32; 3],
    gray: u32,
    n: u32,
}

/// The cloud being built.
#[derive(Debug, Clone)]
pub struct Cloud {
    params: CloudParams,
    cells: CellMap<Cell>,
    dropped: u64,
}

/// A depth jump over this share of the depth is an edge, not a surface: no normal across it.
const EDGE: f32 = 0.05;

impl Cloud {
    /// An empty cloud.
    pub fn new(params: CloudParams) -> Self {
        Self {
            params,
            cells: CellMap::default(),
            dropped: 0,
        }
    }

    /// Adds every return of `view`; how many points it added.
    pub fn add(&mut self, view: &View<'_>) -> usize {
        let mut added = 0;
        let to_camera = |p: &Vec3| view.pose.position - p;
        for v in 0..view.k.height {
            for u in 0..view.k.width {
                let Some(p) = view.point(u, v) else { continue };
                if let Some(b) = &self.params.bounds
                    && !b.contains(&p)
                {
                    continue;
                }
                let normal =
                    surface_normal(view, u, v, &p).unwrap_or_else(|| to_camera(&p).normalize());
                let normal = if normal.dot(&to_camera(&p)) < 0.0 {
                    -normal
                } else {
                    normal
                };
                let key = cell_of([p.x, p.y, p.z], self.params.voxel_m);
                let full = self.cells.len() >= self.params.max_points;
                let cell = match self.cells.get_mut(&key) {
                    Some(c) => c,
                    None if full => {
                        self.dropped += 1;
                        continue;
                    }
                    None => self.cells.entry(key).or_default(),
                };
                for i in 0..3 {
                    cell.sum[i] += p[i];
                    cell.normal[i] += normal[i];
                }
                cell.gray += u32::from(view.gray_at(u, v));
                cell.n += 1;
                added += 1;
            }
        }
        added
    }

    /// Points in the cloud.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// No points yet.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Points dropped because the cloud was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Bytes the cloud holds (its table at capacity).
    pub fn bytes(&self) -> usize {
        self.cells.capacity() * (std::mem::size_of::<([i32; 3], Cell)>() + 1)
    }

    /// The points, one per voxel, in voxel order (so a cloud is the same file each time).
    pub fn points(&self) -> Vec<Point> {
        let mut keys: Vec<_> = self.cells.keys().copied().collect();
        keys.sort_unstable();
        keys.iter()
            .map(|k| {
                let c = &self.cells[k];
                let n = c.n as f32;
                let normal = Vec3::from(c.normal);
                let normal = if normal.norm() > 0.0 {
                    normal.normalize()
                } else {
                    Vec3::z()
                };
                Point {
                    position: c.sum.map(|s| s / n),
                    normal: [normal.x, normal.y, normal.z],
                    gray: (c.gray / c.n) as u8,
                }
            })
            .collect()
    }
}

/// The unit normal of the surface at pixel `(u, v)` (point `p`) from its right and lower
/// neighbours (or left and upper, at the image's edge); `None` across a depth edge.
fn surface_normal(view: &View<'_>, u: u32, v: u32, p: &Vec3) -> Option<Vec3> {
    let d = view.depth_at(u, v)?;
    let near = |uu: u32, vv: u32| {
        let q = view.point(uu, vv)?;
        let dq = view.depth_at(uu, vv)?;
        ((dq - d).abs() <= EDGE * d).then_some(q - p)
    };
    let du = near(u + 1, v).or_else(|| u.checked_sub(1).and_then(|l| near(l, v)).map(|x| -x))?;
    let dv = near(u, v + 1).or_else(|| v.checked_sub(1).and_then(|t| near(u, t)).map(|x| -x))?;
    let n = du.cross(&dv);
    (n.norm() > 0.0).then(|| n.normalize())
}
