//! A truncated signed distance field in sparse blocks: a hash map of 8^3-voxel blocks,
//! allocated only within the truncation band of some return (the 20 m scene at 2 cm is
//! 10^9 voxels dense; a scan touches a few thousand blocks).
//!
//! Each frame touches the blocks within `trunc` of its returns and updates every voxel of
//! those blocks that projects into the image: `sdf = depth - z` (z-depth along the optical
//! axis, positive in front of the surface), skipped below `-trunc` (behind the surface,
//! unseen), clipped to `trunc`, and averaged into the voxel with weight 1 per frame, as
//! KinectFusion and Open3D's TSDFs do. Voxel `i` samples the field at `i * voxel` (as
//! Open3D's `VoxelBlockGrid` does, so the two sample the same places).

use hestia_core::{SceneBox, Vec3};

use crate::View;
use crate::hash::{CellMap, CellSet, cell_of};

/// Voxels along a block's edge.
pub const BLOCK: i32 = 8;
/// Voxels in a block.
pub const BLOCK_VOXELS: usize = (BLOCK * BLOCK * BLOCK) as usize;

/// How the field is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TsdfParams {
    /// Voxel edge, metres.
    pub voxel_m: f32,
    /// Truncation distance in voxels.
    pub trunc_voxels: f32,
    /// Most blocks allocated (each [`Block`] is 4 KiB); past it, new blocks are refused
    /// and counted.
    pub max_blocks: usize,
}

impl Default for TsdfParams {
    fn default() -> Self {
        Self {
            voxel_m: 0.02,
            trunc_voxels: 4.0,
            max_blocks: 250_000,
        }
    }
}

impl TsdfParams {
    /// The truncation distance, metres.
    pub fn trunc_m(&self) -> f32 {
        self.voxel_m * self.trunc_voxels
    }
}

/// One block: the truncated distance (in units of `trunc`, in [-1, 1]) and weight of each
/// voxel, x fastest.
#[derive(Debug, Clone)]
pub struct Block {
    /// Truncated signed distance over `trunc`.
    pub tsdf: [f32; BLOCK_VOXELS],
    /// Frames averaged in (0: never observed).
    pub weight: [f32; BLOCK_VOXELS],
}

impl Block {
    fn new() -> Box<Self> {
        Box::new(Self {
            tsdf: [1.0; BLOCK_VOXELS],
            weight: [0.0; BLOCK_VOXELS],
        })
    }
}

/// The index in a block of local voxel `(x, y, z)`.
pub fn local_index(x: i32, y: i32, z: i32) -> usize {
    (x + BLOCK * (y + BLOCK * z)) as usize
}

/// What integrating one frame did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Integrated {
    /// Blocks the frame's returns touched.
    pub blocks_touched: usize,
    /// Of those, newly allocated.
    pub blocks_new: usize,
    /// Blocks refused because the field was full.
    pub blocks_refused: usize,
    /// Voxels updated.
    pub voxels_updated: u64,
}

/// The field.
#[derive(Debug, Clone)]
pub struct Tsdf {
    params: TsdfParams,
    blocks: CellMap<Box<Block>>,
    refused: u64,
    /// Scratch: the blocks one frame touches (kept to reuse its allocation).
    touched: CellSet,
}

impl Tsdf {
    /// An empty field.
    pub fn new(params: TsdfParams) -> Self {
        Self {
            params,
            blocks: CellMap::default(),
            refused: 0,
            touched: CellSet::default(),
        }
    }

    /// Its parameters.
    pub fn params(&self) -> &TsdfParams {
        &self.params
    }

    /// Blocks allocated.
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// Block allocations refused because the field was full.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// Bytes the field holds: its blocks and its tables at capacity.
    pub fn bytes(&self) -> usize {
        let entry = std::mem::size_of::<([i32; 3], Box<Block>)>() + 1;
        self.blocks.len() * std::mem::size_of::<Block>()
            + self.blocks.capacity() * entry
            + self.touched.capacity() * (std::mem::size_of::<[i32; 3]>() + 1)
    }

    /// The allocated blocks' keys (block `b` holds voxels `b * BLOCK ..`).
    pub fn keys(&self) -> impl Iterator<Item = &[i32; 3]> {
        self.blocks.keys()
    }

    /// A block.
    pub fn block(&self, key: &[i32; 3]) -> Option<&Block> {
        self.blocks.get(key).map(|b| &**b)
    }

    /// The truncated distance (over `trunc`) at voxel `v`, when observed.
    pub fn sample(&self, v: [i32; 3]) -> Option<f32> {
        let key = v.map(|c| c.div_euclid(BLOCK));
        let [x, y, z] = v.map(|c| c.rem_euclid(BLOCK));
        let b = self.blocks.get(&key)?;
        let i = local_index(x, y, z);
        (b.weight[i] > 0.0).then_some(b.tsdf[i])
    }

    /// Fuses one frame.
    pub fn integrate(&mut self, view: &View<'_>) -> Integrated {
        self.integrate_in(view, None)
    }

    /// Fuses one frame, allocating blocks only around the returns inside `region` (when
    /// given): the voxels of those blocks are updated from every pixel, so free space
    /// seen past the region (the ground behind an object) still carves them, but no
    /// block is spent on returns outside it. The benchmark scores only the object above
    /// 1 m; the ground, most of every frame, is left out of the field this way.
    pub fn integrate_in(&mut self, view: &View<'_>, region: Option<&SceneBox>) -> Integrated {
        let trunc = self.params.trunc_m();
        let block_m = self.params.voxel_m * BLOCK as f32;
        let mut touched = std::mem::take(&mut self.touched);
        touched.clear();
        for v in 0..view.k.height {
            for u in 0..view.k.width {
                let Some(p) = view.point(u, v) else { continue };
                if region.is_some_and(|r| !r.contains(&p)) {
                    continue;
                }
                let lo = cell_of((p - Vec3::repeat(trunc)).into(), block_m);
                let hi = cell_of((p + Vec3::repeat(trunc)).into(), block_m);
                for z in lo[2]..=hi[2] {
                    for y in lo[1]..=hi[1] {
                        for x in lo[0]..=hi[0] {
                            touched.insert([x, y, z]);
                        }
                    }
                }
            }
        }
        let mut out = Integrated {
            blocks_touched: touched.len(),
            ..Integrated::default()
        };
        let projector = Projector::new(view, self.params.voxel_m, trunc);
        for key in &touched {
            let full = self.blocks.len() >= self.params.max_blocks;
            let block = match self.blocks.get_mut(key) {
                Some(b) => b,
                None if full => {
                    out.blocks_refused += 1;
                    continue;
                }
                None => {
                    out.blocks_new += 1;
                    self.blocks.entry(*key).or_insert_with(Block::new)
                }
            };
            out.voxels_updated += projector.integrate(block, key);
        }
        self.refused += out.blocks_refused as u64;
        self.touched = touched;
        out
    }
}

/// World to pixel for one frame, and the update of one block's voxels.
struct Projector<'v, 'a> {
    view: &'v View<'a>,
    /// World to camera rotation rows.
    rows: [Vec3; 3],
    voxel: f32,
    trunc: f32,
}

impl<'v, 'a> Projector<'v, 'a> {
    fn new(view: &'v View<'a>, voxel: f32, trunc: f32) -> Self {
        let r = view.pose.rotation;
        let rows = [0, 1, 2].map(|j| Vec3::new(r[(0, j)], r[(1, j)], r[(2, j)]));
        Self {
            view,
            rows,
            voxel,
            trunc,
        }
    }

    /// Updates every voxel of `block` (at `key`) the frame sees; how many.
    fn integrate(&self, block: &mut Block, key: &[i32; 3]) -> u64 {
        let k = &self.view.k;
        // The block's first voxel in camera coordinates, and one voxel's step along each
        // world axis: stepping replaces a rotation per voxel.
        let origin =
            Vec3::from(key.map(|b| (b * BLOCK) as f32)) * self.voxel - self.view.pose.position;
        let cam = |v: &Vec3| {
            Vec3::new(
                self.rows[0].dot(v),
                self.rows[1].dot(v),
                self.rows[2].dot(v),
            )
        };
        let base = cam(&origin);
        let step = [Vec3::x(), Vec3::y(), Vec3::z()].map(|a| cam(&(a * self.voxel)));
        let mut updated = 0;
        for z in 0..BLOCK {
            for y in 0..BLOCK {
                let row = base + step[1] * y as f32 + step[2] * z as f32;
                for x in 0..BLOCK {
                    let p = row + step[0] * x as f32;
                    if p.z <= 0.0 {
                        continue;
                    }
                    // Pixel u covers [u, u + 1) of the image coordinate fx x / z + cx.
                    let inv = 1.0 / p.z;
                    let uf = k.fx * p.x * inv + k.cx;
                    let vf = k.fy * p.y * inv + k.cy;
                    if !(uf >= 0.0 && vf >= 0.0) {
                        continue;
                    }
                    let Some(d) = self.view.depth_at(uf as u32, vf as u32) else {
                        continue;
                    };
                    let sdf = d - p.z;
                    if sdf < -self.trunc {
                        continue;
                    }
                    let t = (sdf / self.trunc).min(1.0);
                    let i = local_index(x, y, z);
                    let w = block.weight[i];
                    block.tsdf[i] = (block.tsdf[i] * w + t) / (w + 1.0);
                    block.weight[i] = w + 1.0;
                    updated += 1;
                }
            }
        }
        updated
    }
}
