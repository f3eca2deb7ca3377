//! Coverage of the current grid against a ground-truth face mask.
//!
//! The simulator computes which faces of which voxels are visible surface; the core
//! only counts. The floor layers (`z < floor_layers`) are excluded, as in the paper.

use crate::grid::{VoxelGrid, VoxelState};
use crate::scene::{Voxel, voxels};

/// Ground truth for one placed object: per voxel, the mask of its faces that are
/// visible surface (faces toward free space reachable from outside). A voxel with a
/// non-zero mask is a surface voxel.
#[derive(Clone, PartialEq, Eq)]
pub struct SurfaceTruth<const G: usize> {
    faces: [[[u8; G]; G]; G],
    /// Layers `z < floor_layers` do not count (the ground).
    pub floor_layers: usize,
}

impl<const G: usize> core::fmt::Debug for SurfaceTruth<G> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SurfaceTruth")
            .field("surface_voxels", &self.surface_voxels())
            .field("faces", &self.total_faces())
            .finish()
    }
}

impl<const G: usize> Default for SurfaceTruth<G> {
    fn default() -> Self {
        Self {
            faces: [[[0; G]; G]; G],
            floor_layers: 1,
        }
    }
}

/// Counts behind the coverage ratios.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Coverage {
    /// Ground-truth faces seen.
    pub faces_seen: u32,
    /// Ground-truth faces.
    pub faces_total: u32,
    /// Ground-truth surface voxels held as occupied.
    pub voxels_covered: u32,
    /// Ground-truth surface voxels.
    pub voxels_total: u32,
}

impl Coverage {
    /// Face coverage ratio in [0, 1] (the training objective); 0 with no ground truth.
    pub fn face_ratio(&self) -> f32 {
        ratio(self.faces_seen, self.faces_total)
    }

    /// Voxel coverage ratio in [0, 1] (the paper's headline CR).
    pub fn voxel_ratio(&self) -> f32 {
        ratio(self.voxels_covered, self.voxels_total)
    }
}

fn ratio(a: u32, b: u32) -> f32 {
    if b == 0 { 0.0 } else { a as f32 / b as f32 }
}

impl<const G: usize> SurfaceTruth<G> {
    /// Sets the visible-face mask of voxel `v`.
    pub fn set_faces(&mut self, v: Voxel, mask: u8) {
        self.faces[v[0]][v[1]][v[2]] = mask & crate::grid::ALL_FACES;
    }

    /// Visible-face mask of voxel `v`.
    pub fn faces(&self, v: Voxel) -> u8 {
        self.faces[v[0]][v[1]][v[2]]
    }

    /// Whether `v` counts (above the floor layers).
    pub fn counts(&self, v: Voxel) -> bool {
        v[2] >= self.floor_layers
    }

    /// Number of counted surface voxels.
    pub fn surface_voxels(&self) -> usize {
        voxels::<G>()
            .filter(|&v| self.counts(v) && self.faces(v) != 0)
            .count()
    }

    /// Number of counted visible faces.
    pub fn total_faces(&self) -> usize {
        voxels::<G>()
            .filter(|&v| self.counts(v))
            .map(|v| self.faces(v).count_ones() as usize)
            .sum()
    }

    /// Ground-truth faces of `v` not yet seen in `grid` (0 below the floor layers).
    pub fn unseen_faces(&self, grid: &VoxelGrid<G>, v: Voxel) -> u8 {
        if self.counts(v) {
            self.faces(v) & !grid.faces(v)
        } else {
            0
        }
    }

    /// Coverage of `grid` against this ground truth.
    pub fn coverage(&self, grid: &VoxelGrid<G>) -> Coverage {
        let mut c = Coverage::default();
        for v in voxels::<G>() {
            let gt = self.faces(v);
            if gt == 0 || !self.counts(v) {
                continue;
            }
            c.faces_total += gt.count_ones();
            c.faces_seen += (gt & grid.faces(v)).count_ones();
            c.voxels_total += 1;
            if grid.state(v) == VoxelState::Occupied {
                c.voxels_covered += 1;
            }
        }
        c
    }

    /// The paper's ground-truth look-at: centroid of the voxels with unseen faces,
    /// weighted by their number of unseen faces. `None` once everything is seen.
    pub fn unseen_centroid(&self, grid: &VoxelGrid<G>) -> Option<crate::Vec3> {
        let mut sum = crate::Vec3::zeros();
        let mut w = 0u32;
        for v in voxels::<G>() {
            let n = self.unseen_faces(grid, v).count_ones();
            if n > 0 {
                sum += grid.scene().voxel_centre::<G>(v) * n as f32;
                w += n;
            }
        }
        (w > 0).then(|| sum / w as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Face, LOGODDS_HIT};
    use crate::scene::SceneBox;

    #[test]
    fn counts_faces_and_voxels() {
        let mut t = SurfaceTruth::<4>::default();
        t.set_faces([1, 1, 1], Face::PosX.bit() | Face::PosZ.bit());
        t.set_faces([2, 1, 0], Face::PosZ.bit()); // floor layer: excluded
        let mut g = VoxelGrid::<4>::new(SceneBox::default());
        assert_eq!(
            t.coverage(&g),
            Coverage {
                faces_seen: 0,
                faces_total: 2,
                voxels_covered: 0,
                voxels_total: 1
            }
        );
        g.set([1, 1, 1], LOGODDS_HIT, Face::PosX.bit() | Face::NegY.bit());
        let c = t.coverage(&g);
        assert_eq!(c.faces_seen, 1);
        assert_eq!(c.voxels_covered, 1);
        assert!((c.face_ratio() - 0.5).abs() < 1e-6);
        assert_eq!(c.voxel_ratio(), 1.0);
        let centroid = t.unseen_centroid(&g).unwrap();
        assert_eq!(centroid, g.scene().voxel_centre::<4>([1, 1, 1]));
    }
}
