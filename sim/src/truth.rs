//! Ground truth for one placed object: occupancy, visible faces, the collision set and
//! the visible ground-truth point cloud.
//!
//! Occupancy is exact triangle-box overlap (separating axis test) at the planner's grid,
//! one rule on every side of a cell: a triangle marks the cells whose interior it
//! reaches into, so one that only ends on a cell plane does not mark the cell beyond;
//! a triangle lying in a cell plane marks the cell behind it (against its normal), the
//! cell its material is in. The evaluation grid ([`crate::evalgrid`]) is built by the
//! same voxelise-and-fill at its finer resolution.
//! The floor layer is solid; free space is flood-filled (6-connected) from the grid's
//! side and top faces; whatever the fill does not reach is solid (closed cavities and
//! the inside of soups). Surface voxels are solid voxels with a face toward reached free
//! space (a face on the grid's side or top boundary counts as such; the floor's
//! underside does not). The core counts coverage from the [`SurfaceTruth`] filled here.
//!
//! Point visibility (why a GT point counts): on the evaluation grid (`eval_subdiv` times
//! finer than the planner's) a sampled point counts when a cell in the 3x3x3
//! block around its fine cell is reached free space. A point in a closed cavity or in a
//! soup's interior is then dropped unless it is within about one fine cell (0.25 m by
//! default) of outside air: walls thinner than that cannot be resolved.

use hestia_core::coverage::SurfaceTruth;
use hestia_core::grid::Face;
use hestia_core::{DEFAULT_G, SceneBox, Vec3, Voxel};
use thiserror::Error;

use crate::evalgrid::{CUT_HEIGHT_M, EvalGrid};
use crate::mesh::TriMesh;
use crate::spatial::{CellIndex, KdTree, downsample};

/// Radius of the point CR, metres (the truth points are indexed for queries of it).
pub const POINT_CR_RADIUS: f32 = 0.1;
/// Cell of the downsampled clouds that Chamfer distance and point CR use, metres.
pub const CD_CELL_M: f32 = 0.02;

/// Why ground truth could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TruthError {
    /// The mesh has no triangle.
    #[error("mesh has no triangles")]
    EmptyMesh,
    /// A vertex used by a triangle is NaN or infinite.
    #[error("mesh vertex {index} is not finite")]
    NonFiniteVertex {
        /// Vertex index.
        index: usize,
    },
    /// A triangle refers to a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {index}, mesh has {len}")]
    BadIndex {
        /// Triangle index.
        triangle: usize,
        /// Offending vertex index.
        index: u32,
        /// Number of vertices.
        len: usize,
    },
    /// No triangle touches the scene box.
    #[error("no triangle of the mesh lies inside the scene box")]
    OutsideScene,
    /// parry refused the mesh for collision checks ([`crate::surface::Surface`]).
    #[error(transparent)]
    Surface(#[from] crate::surface::SurfaceError),
    /// An option is out of range.
    #[error("bad truth option: {0}")]
    BadOption(&'static str),
}

/// How ground truth is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TruthOptions {
    /// Area-weighted samples drawn on the surface before the visibility filter.
    pub points: usize,
    /// Seed of the point sampler.
    pub seed: u64,
    /// Cells per planner voxel edge of the evaluation grid (1..=16; 4 = 0.25 m cells),
    /// also the resolution of the point-visibility fill.
    pub eval_subdiv: usize,
}

impl Default for TruthOptions {
    fn default() -> Self {
        Self {
            points: 100_000,
            seed: 0,
            eval_subdiv: 4,
        }
    }
}

/// A dense runtime-sized boolean volume, x-major (index `(x * ny + y) * nz + z`).
#[derive(Debug, Clone)]
struct Volume {
    dims: [usize; 3],
    cells: Vec<bool>,
}

impl Volume {
    fn new(dims: [usize; 3]) -> Self {
        Self {
            dims,
            cells: vec![false; dims[0] * dims[1] * dims[2]],
        }
    }
    fn idx(&self, c: [usize; 3]) -> usize {
        (c[0] * self.dims[1] + c[1]) * self.dims[2] + c[2]
    }
    fn get(&self, c: [usize; 3]) -> bool {
        self.cells[self.idx(c)]
    }
    fn set(&mut self, c: [usize; 3]) {
        let i = self.idx(c);
        self.cells[i] = true;
    }
}

/// How far inside a cell (in cells) a triangle must reach to mark it; within this of a
/// cell plane a triangle counts as lying in that plane.
const PLANE_EPS: f32 = 1e-4;

/// Marks the cells of a `dims` grid over `scene` that hold a triangle (see the module
/// doc: interiors, and in-plane triangles to the cell behind them). Returns whether any
/// triangle touched the grid.
fn voxelise(mesh: &TriMesh, scene: &SceneBox, dims: [usize; 3], occ: &mut Volume) -> bool {
    let ext = scene.extent();
    let scale = Vec3::new(
        dims[0] as f32 / ext.x,
        dims[1] as f32 / ext.y,
        dims[2] as f32 / ext.z,
    );
    // The open cell, shrunk by PLANE_EPS: touching a cell's boundary does not mark it.
    let half = Vec3::repeat(0.5 - PLANE_EPS);
    let mut any = false;
    for t in 0..mesh.len() {
        let mut tri = mesh
            .triangle(t)
            .map(|p| (p - scene.min).component_mul(&scale));
        move_into_cell_behind(&mut tri);
        let lo = tri[0].inf(&tri[1]).inf(&tri[2]);
        let hi = tri[0].sup(&tri[1]).sup(&tri[2]);
        let mut range = [(0usize, 0usize); 3];
        let mut inside = true;
        for a in 0..3 {
            let n = dims[a] as f32;
            let (mut l, mut h) = ((lo[a] + PLANE_EPS).floor(), (hi[a] - PLANE_EPS).floor());
            if l > h {
                // Thinner than 2 PLANE_EPS along this axis but not on a plane.
                l = ((lo[a] + hi[a]) * 0.5).floor();
                h = l;
            }
            if h < 0.0 || l >= n {
                inside = false;
                break;
            }
            range[a] = (l.max(0.0) as usize, h.min(n - 1.0) as usize);
        }
        if !inside {
            continue;
        }
        let single = range.iter().all(|(l, h)| l == h);
        for x in range[0].0..=range[0].1 {
            for y in range[1].0..=range[1].1 {
                for z in range[2].0..=range[2].1 {
                    let c = [x, y, z];
                    if occ.get(c) {
                        any = true;
                        continue;
                    }
                    let centre = Vec3::new(x as f32 + 0.5, y as f32 + 0.5, z as f32 + 0.5);
                    if single || tri_box_overlap(&centre, &half, &tri) {
                        occ.set(c);
                        any = true;
                    }
                }
            }
        }
    }
    any
}

/// A triangle lying in a cell plane (all three vertices within [`PLANE_EPS`] of it) is
/// moved half a cell against its normal, into the cell behind the face: a closed
/// object's face on a grid plane then marks the object's own cell on every side (a
/// floored-sample rule would put the +x, +y and top faces one cell outside). A soup
/// with flipped winding can put such a face one cell out, no worse than that rule.
fn move_into_cell_behind(tri: &mut [Vec3; 3]) {
    let n = (tri[1] - tri[0]).cross(&(tri[2] - tri[0]));
    for a in 0..3 {
        let plane = tri[0][a].round();
        if n[a] != 0.0 && tri.iter().all(|v| (v[a] - plane).abs() <= PLANE_EPS) {
            let shift = if n[a] > 0.0 { -0.5 } else { 0.5 };
            for v in tri.iter_mut() {
                v[a] = plane + shift;
            }
            return;
        }
    }
}

/// Akenine-Moller's triangle / axis-aligned box overlap test (13 separating axes).
fn tri_box_overlap(centre: &Vec3, half: &Vec3, tri: &[Vec3; 3]) -> bool {
    let v = [tri[0] - centre, tri[1] - centre, tri[2] - centre];
    let e = [v[1] - v[0], v[2] - v[1], v[0] - v[2]];
    // The nine edge cross-product axes.
    for edge in &e {
        for a in 0..3 {
            let mut axis = Vec3::zeros();
            axis[a] = 1.0;
            let ax = axis.cross(edge);
            if ax.norm_squared() < 1e-12 {
                continue;
            }
            let p = [v[0].dot(&ax), v[1].dot(&ax), v[2].dot(&ax)];
            let mn = p[0].min(p[1]).min(p[2]);
            let mx = p[0].max(p[1]).max(p[2]);
            let r = half.x * ax.x.abs() + half.y * ax.y.abs() + half.z * ax.z.abs();
            if mn > r || mx < -r {
                return false;
            }
        }
    }
    // The box's face normals.
    for a in 0..3 {
        let mn = v[0][a].min(v[1][a]).min(v[2][a]);
        let mx = v[0][a].max(v[1][a]).max(v[2][a]);
        if mn > half[a] || mx < -half[a] {
            return false;
        }
    }
    // The triangle's plane.
    let n = e[0].cross(&e[1]);
    let d = n.dot(&v[0]);
    let r = half.x * n.x.abs() + half.y * n.y.abs() + half.z * n.z.abs();
    d.abs() <= r
}

/// Floor layer solid, 6-connected fill of free space from the side and top faces.
/// Returns the reached-free volume; `occ` is turned into the solid set.
fn fill_from_outside(occ: &mut Volume) -> Volume {
    let [nx, ny, nz] = occ.dims;
    for x in 0..nx {
        for y in 0..ny {
            occ.set([x, y, 0]);
        }
    }
    let mut reached = Volume::new(occ.dims);
    let mut stack: Vec<[usize; 3]> = Vec::new();
    let seed = |c: [usize; 3], reached: &mut Volume, stack: &mut Vec<[usize; 3]>| {
        if !occ.get(c) && !reached.get(c) {
            reached.set(c);
            stack.push(c);
        }
    };
    for x in 0..nx {
        for y in 0..ny {
            for z in 0..nz {
                let boundary = x == 0 || y == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1;
                if boundary {
                    seed([x, y, z], &mut reached, &mut stack);
                }
            }
        }
    }
    while let Some(c) = stack.pop() {
        for a in 0..3 {
            for s in [-1i64, 1] {
                let n = c[a] as i64 + s;
                if n < 0 || n >= occ.dims[a] as i64 {
                    continue;
                }
                let mut nb = c;
                nb[a] = n as usize;
                if !occ.get(nb) && !reached.get(nb) {
                    reached.set(nb);
                    stack.push(nb);
                }
            }
        }
    }
    // Everything not reached is solid.
    for (o, r) in occ.cells.iter_mut().zip(&reached.cells) {
        *o = !*r;
    }
    reached
}

/// Ground truth for one placed object on a `G`-grid.
#[derive(Clone)]
pub struct GroundTruth<const G: usize = DEFAULT_G> {
    scene: SceneBox,
    solid: Volume,
    reached: Volume,
    collision: Volume,
    /// Visible faces per voxel, floor layer included (the core excludes it when counting).
    surface: Box<SurfaceTruth<G>>,
    /// Visible ground-truth points above the metrics' height cut, bucketed for point
    /// coverage.
    points: CellIndex,
    /// The same points downsampled for Chamfer distance, as a tree.
    cd_points: KdTree,
    eval: EvalGrid,
    bounds: (Vec3, Vec3),
}

impl<const G: usize> std::fmt::Debug for GroundTruth<G> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GroundTruth")
            .field("surface", &self.surface)
            .field("points", &self.points.len())
            .field("eval_countable", &self.eval.countable())
            .field("bounds", &self.bounds)
            .finish()
    }
}

impl<const G: usize> GroundTruth<G> {
    /// Builds the ground truth of `mesh` (already placed in the world frame) over `scene`.
    pub fn build(
        mesh: &TriMesh,
        scene: &SceneBox,
        opts: &TruthOptions,
    ) -> Result<Self, TruthError> {
        validate_mesh(mesh)?;
        if !(1..=16).contains(&opts.eval_subdiv) {
            return Err(TruthError::BadOption("eval_subdiv must be in 1..=16"));
        }
        let bounds = mesh.bounds().ok_or(TruthError::EmptyMesh)?;

        let mut solid = Volume::new([G; 3]);
        if !voxelise(mesh, scene, [G; 3], &mut solid) {
            return Err(TruthError::OutsideScene);
        }
        let reached = fill_from_outside(&mut solid);

        let mut surface = Box::<SurfaceTruth<G>>::default();
        for v in hestia_core::scene::voxels::<G>() {
            if !solid.get(v) {
                continue;
            }
            let mut mask = 0u8;
            for f in Face::ALL {
                let open = match f.neighbour::<G>(v) {
                    Some(nb) => reached.get(nb),
                    // Off-grid: open air, except under the floor.
                    None => f != Face::NegZ,
                };
                if open {
                    mask |= f.bit();
                }
            }
            surface.set_faces(v, mask);
        }

        let mut collision = Volume::new([G; 3]);
        for v in hestia_core::scene::voxels::<G>() {
            if !solid.get(v) {
                continue;
            }
            for x in v[0].saturating_sub(1)..=(v[0] + 1).min(G - 1) {
                for y in v[1].saturating_sub(1)..=(v[1] + 1).min(G - 1) {
                    for z in v[2].saturating_sub(1)..=(v[2] + 1).min(G - 1) {
                        collision.set([x, y, z]);
                    }
                }
            }
        }

        let n = G * opts.eval_subdiv;
        let mut fine = Volume::new([n; 3]);
        voxelise(mesh, scene, [n; 3], &mut fine);
        let fine_reached = fill_from_outside(&mut fine);
        let eval = EvalGrid::from_volumes(scene, n, &fine.cells, &fine_reached.cells);
        let cut = scene.min.z + CUT_HEIGHT_M;
        let points: Vec<Vec3> = visible_points(mesh, scene, opts, &fine_reached)
            .into_iter()
            .filter(|p| p.z > cut)
            .collect();
        let cd_points = KdTree::new(&downsample(&points, CD_CELL_M));
        let points = CellIndex::new(&points, POINT_CR_RADIUS);
        Ok(Self {
            scene: *scene,
            solid,
            reached,
            collision,
            surface,
            points,
            cd_points,
            eval,
            bounds,
        })
    }

    /// The scene box the truth covers.
    pub fn scene(&self) -> &SceneBox {
        &self.scene
    }

    /// Visible faces per voxel, for the core's coverage counting.
    pub fn surface(&self) -> &SurfaceTruth<G> {
        &self.surface
    }

    /// Whether voxel `v` is solid (surface, cavity, interior or floor layer).
    pub fn is_solid(&self, v: Voxel) -> bool {
        self.solid.get(v)
    }

    /// Whether voxel `v` is free space reachable from outside.
    pub fn is_reached_free(&self, v: Voxel) -> bool {
        self.reached.get(v)
    }

    /// Whether `v` is a surface voxel (any visible face, floor layer included).
    pub fn is_surface(&self, v: Voxel) -> bool {
        self.surface.faces(v) != 0
    }

    /// Whether voxel `v` is in the collision set (solid dilated by one voxel, 26-neighbourhood).
    pub fn collides_voxel(&self, v: Voxel) -> bool {
        self.collision.get(v)
    }

    /// Whether the point `p` is in the collision set. Below the scene floor collides;
    /// elsewhere outside the grid does not (there is nothing there).
    pub fn collides(&self, p: &Vec3) -> bool {
        if !p.iter().all(|c| c.is_finite()) || p.z < self.scene.min.z {
            return true;
        }
        self.scene
            .voxel_of::<G>(p)
            .is_some_and(|v| self.collision.get(v))
    }

    /// The ground-truth surface points visible from outside and above the metrics'
    /// height cut (world frame), bucketed for radius queries.
    pub fn points(&self) -> &CellIndex {
        &self.points
    }

    /// The same points downsampled to [`CD_CELL_M`], for Chamfer distance.
    pub fn cd_points(&self) -> &KdTree {
        &self.cd_points
    }

    /// The evaluation grid's ground truth.
    pub fn eval_grid(&self) -> &EvalGrid {
        &self.eval
    }

    /// Axis-aligned bounds of the object's mesh.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.bounds
    }

    /// Centre of the object's footprint on the ground: `(cx, cy, min z)` of its bounds.
    pub fn base_centre(&self) -> Vec3 {
        let (lo, hi) = self.bounds;
        Vec3::new((lo.x + hi.x) * 0.5, (lo.y + hi.y) * 0.5, lo.z)
    }
}

fn validate_mesh(mesh: &TriMesh) -> Result<(), TruthError> {
    if mesh.is_empty() {
        return Err(TruthError::EmptyMesh);
    }
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for &i in tri {
            if i as usize >= mesh.vertices.len() {
                return Err(TruthError::BadIndex {
                    triangle: t,
                    index: i,
                    len: mesh.vertices.len(),
                });
            }
        }
    }
    if let Some(index) = mesh
        .vertices
        .iter()
        .position(|v| !v.iter().all(|c| c.is_finite()))
    {
        return Err(TruthError::NonFiniteVertex { index });
    }
    Ok(())
}

/// Area-weighted surface samples that pass the fine visibility fill (see the module
/// doc); `reached` is the evaluation grid's free space reached from outside.
fn visible_points(
    mesh: &TriMesh,
    scene: &SceneBox,
    opts: &TruthOptions,
    reached: &Volume,
) -> Vec<Vec3> {
    let n = reached.dims[0];
    let ext = scene.extent();
    let mut out = Vec::with_capacity(opts.points);
    for p in mesh.sample_area(opts.points, opts.seed) {
        if !scene.contains(&p) {
            continue;
        }
        let gcoord = (p - scene.min).component_div(&ext) * n as f32;
        let cell: [i64; 3] =
            std::array::from_fn(|i| (gcoord[i].floor() as i64).clamp(0, n as i64 - 1));
        let mut visible = false;
        'search: for dx in -1..=1i64 {
            for dy in -1..=1i64 {
                for dz in -1..=1i64 {
                    let c = [cell[0] + dx, cell[1] + dy, cell[2] + dz];
                    if c.iter().any(|&k| k < 0 || k >= n as i64) {
                        continue;
                    }
                    if reached.get([c[0] as usize, c[1] as usize, c[2] as usize]) {
                        visible = true;
                        break 'search;
                    }
                }
            }
        }
        if visible {
            out.push(p);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    type Gt = GroundTruth<20>;

    fn scene() -> SceneBox {
        SceneBox::default()
    }

    fn v3(x: f32, y: f32, z: f32) -> Vec3 {
        Vec3::new(x, y, z)
    }

    /// Grid voxel of a world point.
    fn vox(x: f32, y: f32, z: f32) -> Voxel {
        scene().voxel_of::<20>(&v3(x, y, z)).unwrap()
    }

    fn opts() -> TruthOptions {
        TruthOptions {
            points: 20_000,
            ..TruthOptions::default()
        }
    }

    #[test]
    fn cube_surface_voxels_and_faces() {
        // 3 x 3 x 3 voxels: x, y in [0.2, 2.8] -> voxels 10..=12, z in [0, 2.8] -> 0..=2.
        let m = TriMesh::cuboid(v3(0.2, 0.2, 0.0), v3(2.8, 2.8, 2.8));
        let gt = Gt::build(&m, &scene(), &opts()).unwrap();
        let s = gt.surface();
        // Counted layers z = 1, 2: 9 + 9 voxels (the centre of layer 1 is hidden).
        assert_eq!(s.surface_voxels(), 8 + 9);
        // Faces: 4 sides x 3 wide x 2 high + top 9 = 33.
        assert_eq!(s.total_faces(), 24 + 9);
        assert_eq!(s.faces(vox(1.5, 1.5, 2.5)), Face::PosZ.bit());
        assert_eq!(
            s.faces(vox(0.5, 0.5, 2.5)),
            Face::PosZ.bit() | Face::NegX.bit() | Face::NegY.bit()
        );
        assert_eq!(s.faces(vox(1.5, 1.5, 1.5)), 0);
        assert!(gt.is_solid(vox(1.5, 1.5, 1.5)));
        // Collision set: dilated by one voxel.
        assert!(gt.collides(&v3(3.5, 1.5, 2.5)));
        assert!(!gt.collides(&v3(4.5, 1.5, 2.5)));
        assert!(
            gt.collides(&v3(-5.0, -5.0, 1.5)),
            "floor layer dilated to z = 1"
        );
        assert!(!gt.collides(&v3(-5.0, -5.0, 2.5)));
        assert_eq!(gt.base_centre(), v3(1.5, 1.5, 0.0));
        assert!(!gt.points().is_empty());
    }

    #[test]
    fn faces_on_cell_planes_mark_the_object_s_own_cells() {
        // A box exactly on grid planes: x, y in [-2, 2], z in [0, 3]. Every side keeps
        // the object's own cells (voxels -2..=1 across, layers 1..=2), on the planner
        // grid and on the evaluation grid (0.25 m: 16 cells across, layers 4..=11).
        let m = TriMesh::cuboid(v3(-2.0, -2.0, 0.0), v3(2.0, 2.0, 3.0));
        let gt = Gt::build(&m, &scene(), &opts()).unwrap();
        let s = gt.surface();
        assert_eq!(
            s.surface_voxels(),
            2 * 12 + 4,
            "ring of 12 per layer + the top's inside"
        );
        assert!(gt.is_surface(vox(1.5, 0.5, 2.5)) && !gt.is_surface(vox(2.5, 0.5, 2.5)));
        assert!(gt.is_surface(vox(-1.5, 0.5, 2.5)) && !gt.is_surface(vox(-2.5, 0.5, 2.5)));
        assert!(gt.is_surface(vox(0.5, 0.5, 2.5)) && !gt.is_surface(vox(0.5, 0.5, 3.5)));
        let e = gt.eval_grid();
        let ring = 16 * 4 - 4;
        assert_eq!(
            e.countable(),
            8 * ring + 14 * 14,
            "8 counted layers + the top's inside"
        );
        assert!(e.surface_index(&v3(1.9, 0.1, 2.9)).is_some());
        assert!(e.surface_index(&v3(2.1, 0.1, 2.9)).is_none());
        assert!(e.surface_index(&v3(-1.9, 0.1, 2.9)).is_some());
        assert!(e.surface_index(&v3(0.1, 0.1, 3.1)).is_none());
        assert!(
            e.surface_index(&v3(0.1, 0.1, 0.9)).is_none(),
            "below the 1 m cut"
        );
        // Points are cut at 1 m too.
        assert!(gt.points().points().iter().all(|p| p.z > 1.0));
        assert!(!gt.points().is_empty() && !gt.cd_points().is_empty());
    }

    #[test]
    fn closed_hollow_box_interior_does_not_count() {
        // Outer shell [-3.8, 3.8] x [-3.8, 3.8] x [0, 5.8]; inner shell 2 voxels in.
        let mut m = TriMesh::cuboid(v3(-3.8, -3.8, 0.0), v3(3.8, 3.8, 5.8));
        m.append(&TriMesh::cuboid(v3(-1.8, -1.8, 2.2), v3(1.8, 1.8, 3.8)));
        let gt = Gt::build(&m, &scene(), &opts()).unwrap();
        let hollow_only_outer = TriMesh::cuboid(v3(-3.8, -3.8, 0.0), v3(3.8, 3.8, 5.8));
        let outer = Gt::build(&hollow_only_outer, &scene(), &opts()).unwrap();
        // The inner shell is invisible: same surface as the outer shell alone.
        assert_eq!(gt.surface(), outer.surface());
        assert!(gt.is_solid(vox(0.5, 0.5, 3.0)));
        assert_eq!(gt.surface().faces(vox(-1.5, 0.5, 3.0)), 0);
        // No GT point on the inner shell.
        assert!(
            gt.points()
                .points()
                .iter()
                .all(|p| p.x.abs() > 3.0 || p.y.abs() > 3.0 || p.z > 5.0)
        );
    }

    #[test]
    fn u_shape_inner_faces_count() {
        // Two walls and a base forming a U open to +z: x in [-3.8,3.8], y in [0.2,1.8].
        let mut m = TriMesh::cuboid(v3(-3.8, 0.2, 0.0), v3(3.8, 1.8, 1.8)); // base z 0..=1
        m.append(&TriMesh::cuboid(v3(-3.8, 0.2, 0.0), v3(-2.2, 1.8, 5.8))); // left wall x -4..=-3
        m.append(&TriMesh::cuboid(v3(2.2, 0.2, 0.0), v3(3.8, 1.8, 5.8))); // right wall x 2..=3
        let gt = Gt::build(&m, &scene(), &opts()).unwrap();
        // Inner face of the left wall (toward +x) at a height above the base.
        assert_ne!(
            gt.surface().faces(vox(-2.5, 1.0, 3.5)) & Face::PosX.bit(),
            0
        );
        assert_ne!(gt.surface().faces(vox(2.5, 1.0, 3.5)) & Face::NegX.bit(), 0);
        // Top of the base inside the U.
        assert_ne!(gt.surface().faces(vox(0.5, 1.0, 1.5)) & Face::PosZ.bit(), 0);
        assert!(gt.is_reached_free(vox(0.5, 1.0, 3.5)));
        // GT points exist on the inner wall face.
        assert!(
            gt.points()
                .points()
                .iter()
                .any(|p| (p.x + 2.2).abs() < 1e-3 && p.z > 2.5)
        );
    }

    #[test]
    fn overhang_underside_faces_exist() {
        // A pillar with a slab on top overhanging to +x.
        let mut m = TriMesh::cuboid(v3(-1.8, -0.8, 0.0), v3(-0.2, 0.8, 4.8));
        m.append(&TriMesh::cuboid(v3(-1.8, -0.8, 4.2), v3(3.8, 0.8, 4.8)));
        let gt = Gt::build(&m, &scene(), &opts()).unwrap();
        let under = vox(2.5, 0.5, 4.5);
        assert_ne!(gt.surface().faces(under) & Face::NegZ.bit(), 0);
        assert!(gt.is_reached_free(vox(2.5, 0.5, 2.5)));
    }

    #[test]
    fn soup_interior_points_are_dropped() {
        // A plate buried in the middle of a large box: none of its points count.
        let mut m = TriMesh::cuboid(v3(-3.8, -3.8, 0.0), v3(3.8, 3.8, 5.8));
        m.append(&TriMesh::cuboid(v3(-1.0, -1.0, 2.9), v3(1.0, 1.0, 3.1)));
        let gt = Gt::build(&m, &scene(), &opts()).unwrap();
        assert!(
            gt.points()
                .points()
                .iter()
                .all(|p| p.x.abs() > 3.0 || p.y.abs() > 3.0 || p.z > 5.0)
        );
        // Same seed, same points.
        let again = Gt::build(&m, &scene(), &opts()).unwrap();
        assert_eq!(gt.points().points(), again.points().points());
    }

    #[test]
    fn bad_meshes_are_errors() {
        assert_eq!(
            Gt::build(&TriMesh::default(), &scene(), &opts()).unwrap_err(),
            TruthError::EmptyMesh
        );
        let mut m = TriMesh::cuboid(v3(0.0, 0.0, 0.0), v3(1.0, 1.0, 1.0));
        m.vertices[0].x = f32::NAN;
        assert!(matches!(
            Gt::build(&m, &scene(), &opts()),
            Err(TruthError::NonFiniteVertex { .. })
        ));
        let mut m = TriMesh::cuboid(v3(0.0, 0.0, 0.0), v3(1.0, 1.0, 1.0));
        m.triangles[0][1] = 99;
        assert!(matches!(
            Gt::build(&m, &scene(), &opts()),
            Err(TruthError::BadIndex { .. })
        ));
        let far = TriMesh::cuboid(v3(50.0, 0.0, 0.0), v3(51.0, 1.0, 1.0));
        assert_eq!(
            Gt::build(&far, &scene(), &opts()).unwrap_err(),
            TruthError::OutsideScene
        );
    }

    #[test]
    fn sat_rejects_and_accepts() {
        let c = Vec3::repeat(0.5);
        let h = Vec3::repeat(0.5);
        let inside = [v3(0.2, 0.2, 0.5), v3(0.8, 0.2, 0.5), v3(0.5, 0.8, 0.5)];
        assert!(tri_box_overlap(&c, &h, &inside));
        // A diagonal triangle whose bbox overlaps the box but which passes by its corner.
        let by = [v3(1.2, -0.5, 0.5), v3(1.2, 1.2, -0.5), v3(1.2, 1.2, 1.5)];
        assert!(!tri_box_overlap(&c, &h, &by));
        let corner = [v3(0.9, 1.9, 0.5), v3(1.9, 0.9, 0.5), v3(1.9, 1.9, 0.5)];
        assert!(!tri_box_overlap(&c, &h, &corner));
    }
}
