//! The evaluation-only grid: the headline coverage ratio on cells finer than the
//! planner's 1 m voxels, which saturate near 97% and cannot rank planners.
//!
//! The paper's formula is kept: ground-truth surface cells at or above 1 m whose fused
//! occupancy reaches p >= 0.6, over all counted ground-truth surface cells. Only the
//! cell size changes (`subdiv` cells per planner voxel edge; 4 = 0.25 m). The ground
//! truth is the same SAT voxelisation and outside flood fill as the planner grid's, at
//! that resolution (built in [`crate::truth`]). No planner ever sees this grid.
//!
//! **Layers cut.** Cells below 1 m (`subdiv` layers: 0.00-0.25 is the floor itself,
//! 0.25-1.00 the object's lowest metre) are not counted, so the fine CR counts the same
//! part of the object as the paper's 1 m CR (whose cut removes the floor layer
//! `z < 1 m`) and the two stay comparable. An object lower than 1 m has no countable
//! cell: [`EvalGrid::countable`] is 0 and the benchmark reports it and leaves it out of
//! its means.
//!
//! **Occupancy from hits.** With the core's log-odds constants a cell is occupied
//! (p >= 0.6) after its first hit and stays so for at least [`EXACT_VIEWS`] views: a
//! hit adds 1.0, each later frame can carve it by 0.01 at most, and 1.0 - 0.01 * 59 is
//! still above logit(0.6). So for episodes of up to [`EXACT_VIEWS`] views "fused
//! occupancy p >= 0.6" is exactly "hit by at least one depth sample", and the fine grid
//! only marks the cells its samples hit: no 512k-cell ray traversal per frame.

use hestia_core::grid::{LOGODDS_FREE, LOGODDS_HIT, LOGODDS_OCCUPIED};
use hestia_core::{SceneBox, Vec3};

/// Views for which "hit once" equals "p >= 0.6" (see the module doc): 60 with the
/// core's constants.
pub const EXACT_VIEWS: usize = ((LOGODDS_HIT - LOGODDS_OCCUPIED) / -LOGODDS_FREE) as usize + 1;

/// Height below which no cell is counted, metres above the scene floor.
pub const CUT_HEIGHT_M: f32 = 1.0;

/// A cell that is not a counted surface cell.
const NONE: u32 = u32::MAX;

/// The evaluation grid's ground truth: which fine cells are counted surface cells.
#[derive(Debug, Clone)]
pub struct EvalGrid {
    scene: SceneBox,
    /// Cells per metre along each axis.
    per_m: Vec3,
    dims: usize,
    /// Per fine cell (x-major), its counted-surface index or [`NONE`].
    surface_id: Vec<u32>,
    countable: usize,
}

impl EvalGrid {
    /// The grid of `dims` cells per axis over `scene` from the fine solid set and the
    /// free space reached from outside (both x-major, `dims^3` long). A solid cell is a
    /// surface cell when a 6-neighbour is reached free space (off the grid counts as
    /// open, except under the floor), as on the planner grid.
    pub(crate) fn from_volumes(
        scene: &SceneBox,
        dims: usize,
        solid: &[bool],
        reached: &[bool],
    ) -> Self {
        let n = dims;
        let idx = |x: usize, y: usize, z: usize| (x * n + y) * n + z;
        let cut = ((CUT_HEIGHT_M / scene.extent().z) * n as f32).round() as usize;
        let mut surface_id = vec![NONE; n * n * n];
        let mut countable = 0usize;
        for x in 0..n {
            for y in 0..n {
                for z in cut..n {
                    if !solid[idx(x, y, z)] {
                        continue;
                    }
                    let c = [x, y, z];
                    let open = (0..3).any(|a| {
                        [-1i64, 1].iter().any(|&s| {
                            let k = c[a] as i64 + s;
                            if k < 0 {
                                return a != 2;
                            }
                            if k >= n as i64 {
                                return true;
                            }
                            let mut nb = c;
                            nb[a] = k as usize;
                            reached[idx(nb[0], nb[1], nb[2])]
                        })
                    });
                    if open {
                        surface_id[idx(x, y, z)] = countable as u32;
                        countable += 1;
                    }
                }
            }
        }
        Self {
            scene: *scene,
            per_m: Vec3::repeat(n as f32).component_div(&scene.extent()),
            dims: n,
            surface_id,
            countable,
        }
    }

    /// Number of counted ground-truth surface cells (0: the object is not countable).
    pub fn countable(&self) -> usize {
        self.countable
    }

    /// The counted-surface index of the cell holding `p` (half-open cells, floored as
    /// fusion floors a hit), if it is one.
    pub fn surface_index(&self, p: &Vec3) -> Option<usize> {
        let n = self.dims;
        let mut c = [0usize; 3];
        for a in 0..3 {
            let g = ((p[a] - self.scene.min[a]) * self.per_m[a]).floor();
            if !(g >= 0.0 && g < n as f32) {
                return None;
            }
            c[a] = g as usize;
        }
        let id = self.surface_id[(c[0] * n + c[1]) * n + c[2]];
        (id != NONE).then_some(id as usize)
    }
}

/// Which counted surface cells have been hit in one episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvalCoverage {
    hit: Vec<u64>,
    count: usize,
    total: usize,
}

impl EvalCoverage {
    /// Nothing hit yet, for `grid`.
    pub fn new(grid: &EvalGrid) -> Self {
        Self {
            hit: vec![0; grid.countable.div_ceil(64)],
            count: 0,
            total: grid.countable,
        }
    }

    /// Records a depth sample that hit `p`.
    pub fn hit(&mut self, grid: &EvalGrid, p: &Vec3) {
        if let Some(i) = grid.surface_index(p) {
            let (w, b) = (i / 64, 1u64 << (i % 64));
            if let Some(word) = self.hit.get_mut(w)
                && *word & b == 0
            {
                *word |= b;
                self.count += 1;
            }
        }
    }

    /// Counted cells not hit yet among the cells holding `points` (each cell once): what
    /// a frame with these samples would add. Nothing is recorded.
    pub fn count_new(&self, grid: &EvalGrid, points: impl Iterator<Item = Vec3>) -> usize {
        let mut fresh: Vec<usize> = points
            .filter_map(|p| grid.surface_index(&p))
            .filter(|&i| {
                self.hit
                    .get(i / 64)
                    .is_some_and(|w| w & (1u64 << (i % 64)) == 0)
            })
            .collect();
        fresh.sort_unstable();
        fresh.dedup();
        fresh.len()
    }

    /// Counted cells hit.
    pub fn covered(&self) -> usize {
        self.count
    }

    /// Covered share of the counted cells in [0, 1]; `None` when nothing is countable.
    pub fn ratio(&self) -> Option<f32> {
        (self.total > 0).then(|| self.count as f32 / self.total as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_views_follow_the_core_constants() {
        assert_eq!(EXACT_VIEWS, 60);
        let worst = LOGODDS_HIT + LOGODDS_FREE * (EXACT_VIEWS - 1) as f32;
        assert!(worst >= LOGODDS_OCCUPIED);
        assert!(worst + LOGODDS_FREE < LOGODDS_OCCUPIED);
    }

    /// A solid 2 m cube standing on the floor at the centre of an 8 m, 8-cell grid.
    fn cube_grid() -> EvalGrid {
        let scene = SceneBox {
            min: Vec3::new(-4.0, -4.0, 0.0),
            max: Vec3::new(4.0, 4.0, 8.0),
        };
        let n = 8;
        let idx = |x: usize, y: usize, z: usize| (x * n + y) * n + z;
        let mut solid = vec![false; n * n * n];
        let mut reached = vec![true; n * n * n];
        for x in 0..n {
            for y in 0..n {
                for z in 0..n {
                    let inside = (3..5).contains(&x) && (3..5).contains(&y) && z < 3;
                    if inside || z == 0 {
                        solid[idx(x, y, z)] = true;
                        reached[idx(x, y, z)] = false;
                    }
                }
            }
        }
        EvalGrid::from_volumes(&scene, n, &solid, &reached)
    }

    #[test]
    fn counts_surface_cells_above_the_cut() {
        let g = cube_grid();
        // Layers 1 and 2 of the 2x2 column, all with a face to the air; layer 0 is cut.
        assert_eq!(g.countable(), 8);
        let mut cov = EvalCoverage::new(&g);
        assert_eq!(cov.ratio(), Some(0.0));
        cov.hit(&g, &Vec3::new(-0.5, -0.5, 2.99));
        cov.hit(&g, &Vec3::new(-0.4, -0.4, 2.5)); // same cell
        cov.hit(&g, &Vec3::new(-0.5, -0.5, 0.5)); // below the cut
        cov.hit(&g, &Vec3::new(2.5, 2.5, 2.5)); // free air
        cov.hit(&g, &Vec3::new(f32::NAN, 0.0, 2.0));
        assert_eq!(cov.covered(), 1);
        assert_eq!(cov.ratio(), Some(1.0 / 8.0));
        cov.hit(&g, &Vec3::new(0.5, 0.5, 1.5));
        assert_eq!(cov.covered(), 2);
    }
}
