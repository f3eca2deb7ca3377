//! The TSDF's zero level set as a triangle mesh, by surface nets: one vertex per cell (2^3
//! neighbouring voxels' samples, all observed) whose corners change sign, at the mean of
//! its edges' zero crossings; one quad (two triangles) per voxel edge that changes sign,
//! joining the four cells around it. Wound counter-clockwise seen from outside (positive
//! distance). Then cut to a box: triangles with a vertex outside are dropped.

use hestia_core::SceneBox;
use hestia_core::Vec3;

use crate::hash::CellMap;
use crate::tsdf::{BLOCK, Block, Tsdf, local_index};

/// A triangle mesh.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, metres.
    pub vertices: Vec<[f32; 3]>,
    /// Vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// Samples of one block and its +1 border: `(BLOCK + 1)^3` values, `NaN` where unobserved.
struct Patch {
    values: Vec<f32>,
}

const P: i32 = BLOCK + 1;

impl Patch {
    fn gather(tsdf: &Tsdf, key: &[i32; 3], own: &Block) -> Self {
        let mut values = vec![f32::NAN; (P * P * P) as usize];
        // The up to seven neighbours that hold the +1 border.
        let mut near: [Option<&Block>; 8] = [None; 8];
        for (n, slot) in near.iter_mut().enumerate().skip(1) {
            let d = [n & 1, (n >> 1) & 1, (n >> 2) & 1].map(|b| b as i32);
            *slot = tsdf.block(&[key[0] + d[0], key[1] + d[1], key[2] + d[2]]);
        }
        near[0] = Some(own);
        for z in 0..P {
            for y in 0..P {
                for x in 0..P {
                    let n = usize::from(x == BLOCK)
                        | usize::from(y == BLOCK) << 1
                        | usize::from(z == BLOCK) << 2;
                    let Some(b) = near[n] else { continue };
                    let i = local_index(x % BLOCK, y % BLOCK, z % BLOCK);
                    if b.weight[i] > 0.0 {
                        values[(x + P * (y + P * z)) as usize] = b.tsdf[i];
                    }
                }
            }
        }
        Self { values }
    }

    fn at(&self, x: i32, y: i32, z: i32) -> f32 {
        self.values[(x + P * (y + P * z)) as usize]
    }
}

/// The cube's 12 edges as corner pairs (corner `c` is at offset `(c & 1, c >> 1 & 1, c >> 2)`).
const EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

fn offset(c: usize) -> [f32; 3] {
    [c & 1, (c >> 1) & 1, (c >> 2) & 1].map(|b| b as f32)
}

/// Meshes the field's zero level set, keeping triangles inside `cut` when given.
pub fn extract(tsdf: &Tsdf, cut: Option<&SceneBox>) -> Mesh {
    let voxel = tsdf.params().voxel_m;
    let mut keys: Vec<[i32; 3]> = tsdf.keys().copied().collect();
    // Block order, so a mesh is the same file each time.
    keys.sort_unstable();
    let mut mesh = Mesh::default();
    let mut index: CellMap<u32> = CellMap::default();
    let mut patches = Vec::with_capacity(keys.len());
    for key in &keys {
        let Some(own) = tsdf.block(key) else { continue };
        let patch = Patch::gather(tsdf, key, own);
        cell_vertices(&patch, key, voxel, &mut mesh, &mut index);
        patches.push(patch);
    }
    for (key, patch) in keys.iter().zip(&patches) {
        quads(patch, key, &index, &mut mesh.triangles);
    }
    match cut {
        Some(b) => cut_to(&mesh, b),
        None => mesh,
    }
}

/// A vertex for every cell of the block whose observed corners change sign.
fn cell_vertices(
    patch: &Patch,
    key: &[i32; 3],
    voxel: f32,
    mesh: &mut Mesh,
    index: &mut CellMap<u32>,
) {
    for z in 0..BLOCK {
        for y in 0..BLOCK {
            for x in 0..BLOCK {
                let corners: [f32; 8] = std::array::from_fn(|c| {
                    let o = [c & 1, (c >> 1) & 1, (c >> 2) & 1].map(|b| b as i32);
                    patch.at(x + o[0], y + o[1], z + o[2])
                });
                if corners.iter().any(|v| v.is_nan()) {
                    continue;
                }
                let inside = corners.iter().filter(|v| **v < 0.0).count();
                if inside == 0 || inside == 8 {
                    continue;
                }
                let mut sum = [0.0f32; 3];
                let mut n = 0.0;
                for (a, b) in EDGES {
                    let (fa, fb) = (corners[a], corners[b]);
                    if (fa < 0.0) == (fb < 0.0) {
                        continue;
                    }
                    let t = fa / (fa - fb);
                    let (oa, ob) = (offset(a), offset(b));
                    for i in 0..3 {
                        sum[i] += oa[i] + t * (ob[i] - oa[i]);
                    }
                    n += 1.0;
                }
                let cell = [key[0] * BLOCK + x, key[1] * BLOCK + y, key[2] * BLOCK + z];
                // Cell corners are the voxels' sample points, `i * voxel`.
                let p: [f32; 3] = std::array::from_fn(|i| (cell[i] as f32 + sum[i] / n) * voxel);
                index.insert(cell, mesh.vertices.len() as u32);
                mesh.vertices.push(p);
            }
        }
    }
}

/// Two triangles for every voxel edge of the block that changes sign.
fn quads(patch: &Patch, key: &[i32; 3], index: &CellMap<u32>, out: &mut Vec<[u32; 3]>) {
    for z in 0..BLOCK {
        for y in 0..BLOCK {
            for x in 0..BLOCK {
                let f0 = patch.at(x, y, z);
                if f0.is_nan() {
                    continue;
                }
                let v = [key[0] * BLOCK + x, key[1] * BLOCK + y, key[2] * BLOCK + z];
                for axis in 0..3 {
                    let mut o = [0; 3];
                    o[axis] = 1;
                    let f1 = patch.at(x + o[0], y + o[1], z + o[2]);
                    if f1.is_nan() || (f0 < 0.0) == (f1 < 0.0) {
                        continue;
                    }
                    // The four cells around the edge, counter-clockwise seen from +axis
                    // ((axis, b, c) is right-handed).
                    let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
                    let cell = |db: i32, dc: i32| {
                        let mut k = v;
                        k[b] += db;
                        k[c] += dc;
                        index.get(&k).copied()
                    };
                    let ring = [cell(-1, -1), cell(0, -1), cell(0, 0), cell(-1, 0)];
                    let [Some(a), Some(bq), Some(cq), Some(d)] = ring else {
                        continue;
                    };
                    // Inside (negative) at the edge's low end: the outside is toward +axis.
                    if f0 < 0.0 {
                        out.push([a, bq, cq]);
                        out.push([a, cq, d]);
                    } else {
                        out.push([a, cq, bq]);
                        out.push([a, d, cq]);
                    }
                }
            }
        }
    }
}

/// The triangles of `mesh` with every vertex inside `b`, and only the vertices they use.
pub fn cut_to(mesh: &Mesh, b: &SceneBox) -> Mesh {
    let inside: Vec<bool> = mesh
        .vertices
        .iter()
        .map(|p| b.contains(&Vec3::from(*p)))
        .collect();
    let mut remap = vec![u32::MAX; mesh.vertices.len()];
    let mut out = Mesh::default();
    for t in &mesh.triangles {
        if !t.iter().all(|&i| inside[i as usize]) {
            continue;
        }
        let tri = t.map(|i| {
            let r = &mut remap[i as usize];
            if *r == u32::MAX {
                *r = out.vertices.len() as u32;
                out.vertices.push(mesh.vertices[i as usize]);
            }
            *r
        });
        out.triangles.push(tri);
    }
    out
}
