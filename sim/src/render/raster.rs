//! The z-buffer rasteriser: triangles are moved to the optical frame, clipped against
//! the near plane, projected and filled by edge functions at pixel centres, with 1/z
//! interpolated linearly in screen space (perspective-correct z-depth).

use hestia_core::{CameraFrame, Intrinsics, SceneBox, Vec3};
use rayon::prelude::*;

use super::{
    CameraAxes, DepthRenderer, GROUND_ALBEDO, Ground, Image, NO_HIT, OBJECT_ALBEDO, RenderError,
    Surface, begin, shade,
};
use crate::mesh::TriMesh;

/// No triangle drawn at a pixel.
const NONE: u32 = u32::MAX;

/// Near clipping plane (optical z, metres). Closer geometry is cut off; the core
/// rejects depths below its minimum range anyway.
const NEAR: f32 = 1e-3;

/// A z-buffer rasteriser of one placed mesh plus the ground plane.
#[derive(Debug, Clone)]
pub struct Rasteriser {
    vertices: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    normals: Vec<Vec3>,
    ground: Ground,
}

/// A vertex in the optical frame with its projection (valid when `cam.z >= NEAR`).
#[derive(Debug, Clone, Copy, Default)]
struct ProjVert {
    cam: Vec3,
    sx: f32,
    sy: f32,
}

fn project(k: &Intrinsics, c: Vec3) -> ProjVert {
    let iz = 1.0 / c.z;
    ProjVert {
        cam: c,
        sx: k.fx * c.x * iz + k.cx,
        sy: k.fy * c.y * iz + k.cy,
    }
}

/// Rows `row0 .. row0 + depth.len() / width` of the image.
struct Band<'a> {
    row0: u32,
    rows: u32,
    width: u32,
    depth: &'a mut [f32],
    tri: &'a mut [u32],
}

impl Rasteriser {
    /// Prepares `mesh` (world frame) over `scene`. Triangles with invalid indices or
    /// non-finite vertices are dropped (they cannot be drawn).
    pub fn new(mesh: &TriMesh, scene: &SceneBox) -> Self {
        let triangles = mesh.drawable_triangles();
        let normals = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
                (b - a)
                    .cross(&(c - a))
                    .try_normalize(0.0)
                    .unwrap_or_else(Vec3::z)
            })
            .collect();
        Self {
            vertices: mesh.vertices.clone(),
            triangles,
            normals,
            ground: Ground { scene: *scene },
        }
    }

    /// Number of drawable triangles.
    pub fn triangles(&self) -> usize {
        self.triangles.len()
    }

    /// Z-buffers every triangle into the band's rows.
    fn draw(&self, k: &Intrinsics, verts: &[ProjVert], band: &mut Band<'_>) {
        for (t, idx) in self.triangles.iter().enumerate() {
            let p = idx.map(|i| verts[i as usize]);
            let near = p.map(|v| v.cam.z >= NEAR);
            if !near.iter().any(|&n| n) {
                continue;
            }
            // 1/z from the triangle's plane (exact, whatever the clipping did):
            // z = d / (n . r) for the pixel ray r = (x', y', 1).
            let n = (p[1].cam - p[0].cam).cross(&(p[2].cam - p[0].cam));
            let d = n.dot(&p[0].cam);
            if d == 0.0 || !d.is_finite() {
                continue; // seen edge-on
            }
            let (ax, ay, az) = (n.x / d, n.y / d, n.z / d);
            let plane = (
                ax / k.fx,
                ay / k.fy,
                az - ax * k.cx / k.fx - ay * k.cy / k.fy,
            );
            if near.iter().all(|&n| n) {
                raster_triangle(k, band, &p, plane, t as u32);
            } else {
                // Clip the polygon against z = NEAR (Sutherland-Hodgman, one plane).
                let mut poly = [Vec3::zeros(); 4];
                let mut n = 0;
                for i in 0..3 {
                    let a = p[i].cam;
                    let b = p[(i + 1) % 3].cam;
                    if a.z >= NEAR {
                        poly[n] = a;
                        n += 1;
                    }
                    if (a.z >= NEAR) != (b.z >= NEAR) {
                        let s = (NEAR - a.z) / (b.z - a.z);
                        let mut q = a + (b - a) * s;
                        q.z = NEAR;
                        poly[n] = q;
                        n += 1;
                    }
                }
                for i in 1..n.saturating_sub(1) {
                    let tri = [
                        project(k, poly[0]),
                        project(k, poly[i]),
                        project(k, poly[i + 1]),
                    ];
                    raster_triangle(k, band, &tri, plane, t as u32);
                }
            }
        }
    }

    /// Every vertex in the camera frame, projected (across threads when `parallel`).
    fn project_vertices(&self, k: &Intrinsics, cam: &CameraAxes, parallel: bool) -> Vec<ProjVert> {
        let one = |v| project(k, cam.world_to_cam(v));
        if parallel {
            self.vertices.par_iter().map(one).collect()
        } else {
            self.vertices.iter().map(one).collect()
        }
    }

    /// Draws and shades the rows from `row0` that `depth` holds: the whole frame, or one
    /// band of the parallel path.
    #[allow(clippy::too_many_arguments)]
    fn band(
        &self,
        k: &Intrinsics,
        cam: &CameraAxes,
        verts: &[ProjVert],
        row0: u32,
        depth: &mut [f32],
        tri: &mut [u32],
        gray: &mut [f32],
        surface: &mut [Surface],
    ) {
        let mut band = Band {
            row0,
            rows: depth.len() as u32 / k.width,
            width: k.width,
            depth: &mut *depth,
            tri: &mut *tri,
        };
        self.draw(k, verts, &mut band);
        self.finish(k, cam, row0, tri, depth, gray, surface);
    }

    /// Ground, shading and surface ids for one band; `depth` holds the object depth.
    #[allow(clippy::too_many_arguments)]
    fn finish(
        &self,
        k: &Intrinsics,
        cam: &CameraAxes,
        row0: u32,
        tri: &[u32],
        depth: &mut [f32],
        gray: &mut [f32],
        surface: &mut [Surface],
    ) {
        let w = k.width as usize;
        for i in 0..depth.len() {
            let (u, v) = ((i % w) as u32, row0 + (i / w) as u32);
            let dir = cam.ray(k, u, v);
            let obj = if tri[i] == NONE { NO_HIT } else { depth[i] };
            match self.ground.hit(&cam.pos, &dir) {
                Some(g) if g < obj => {
                    depth[i] = g;
                    gray[i] = shade(&Vec3::z(), &dir, GROUND_ALBEDO);
                    surface[i] = Surface::Ground;
                }
                _ if tri[i] != NONE => {
                    depth[i] = obj;
                    gray[i] = shade(&self.normals[tri[i] as usize], &dir, OBJECT_ALBEDO);
                    surface[i] = Surface::Object;
                }
                _ => {
                    depth[i] = NO_HIT;
                    gray[i] = 0.0;
                    surface[i] = Surface::None;
                }
            }
        }
    }
}

/// Fills one projected triangle (all vertices in front of the near plane).
/// `plane` gives 1/z as `a * px + b * py + c` at pixel centre `(px, py)`.
fn raster_triangle(
    k: &Intrinsics,
    band: &mut Band<'_>,
    p: &[ProjVert; 3],
    plane: (f32, f32, f32),
    id: u32,
) {
    let (x0, y0, x1, y1, x2, y2) = (p[0].sx, p[0].sy, p[1].sx, p[1].sy, p[2].sx, p[2].sy);
    let area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0);
    if area.is_nan() || area.abs() <= 1e-12 {
        return;
    }
    let min_x = x0.min(x1).min(x2);
    let max_x = x0.max(x1).max(x2);
    let min_y = y0.min(y1).min(y2);
    let max_y = y0.max(y1).max(y2);
    // Pixel u is covered when its centre u + 0.5 is inside.
    let u_lo = (min_x - 0.5).ceil().max(0.0);
    let u_hi = (max_x - 0.5).floor().min(k.width as f32 - 1.0);
    let v_lo = (min_y - 0.5).ceil().max(band.row0 as f32);
    let v_hi = (max_y - 0.5)
        .floor()
        .min((band.row0 + band.rows) as f32 - 1.0);
    if u_lo > u_hi || v_lo > v_hi {
        return;
    }
    let inv = 1.0 / area;
    // Barycentric weights as affine functions of the pixel centre: b = a*x + b*y + c.
    let edge = |ax: f32, ay: f32, bx: f32, by: f32| {
        // Weight of the vertex opposite edge a -> b.
        let dx = -(by - ay) * inv;
        let dy = (bx - ax) * inv;
        let c = ((bx - ax) * (-ay) - (by - ay) * (-ax)) * inv;
        (dx, dy, c)
    };
    let e0 = edge(x1, y1, x2, y2);
    let e1 = edge(x2, y2, x0, y0);
    let e2 = edge(x0, y0, x1, y1);
    let (zx, zy, zc) = plane;
    const EPS: f32 = -1e-6;
    let (u_lo, u_hi, v_lo, v_hi) = (u_lo as u32, u_hi as u32, v_lo as u32, v_hi as u32);
    for v in v_lo..=v_hi {
        let py = v as f32 + 0.5;
        let row = ((v - band.row0) * band.width) as usize;
        let px0 = u_lo as f32 + 0.5;
        let mut b0 = e0.0 * px0 + e0.1 * py + e0.2;
        let mut b1 = e1.0 * px0 + e1.1 * py + e1.2;
        let mut b2 = e2.0 * px0 + e2.1 * py + e2.2;
        let mut z = zx * px0 + zy * py + zc;
        for u in u_lo..=u_hi {
            if b0 >= EPS && b1 >= EPS && b2 >= EPS && z > 0.0 {
                let d = 1.0 / z;
                let i = row + u as usize;
                if d < band.depth[i] {
                    band.depth[i] = d;
                    band.tri[i] = id;
                }
            }
            b0 += e0.0;
            b1 += e1.0;
            b2 += e2.0;
            z += zx;
        }
    }
}

impl DepthRenderer for Rasteriser {
    fn render_frame_into(
        &self,
        k: &Intrinsics,
        pose: &CameraFrame,
        frame: &mut Image,
    ) -> Result<(), RenderError> {
        let cam = begin(k, pose, frame)?;
        let verts = self.project_vertices(k, &cam, false);
        let mut tri = vec![NONE; k.pixels()];
        self.band(
            k,
            &cam,
            &verts,
            0,
            &mut frame.depth,
            &mut tri,
            &mut frame.gray,
            &mut frame.surface,
        );
        Ok(())
    }

    fn render_frame_par_into(
        &self,
        k: &Intrinsics,
        pose: &CameraFrame,
        frame: &mut Image,
    ) -> Result<(), RenderError> {
        let cam = begin(k, pose, frame)?;
        let verts = self.project_vertices(k, &cam, true);
        let mut tri = vec![NONE; k.pixels()];
        let bands = (rayon::current_num_threads() * 2).max(1) as u32;
        let rows = k.height.div_ceil(bands).max(1);
        let chunk = (rows * k.width) as usize;
        frame
            .depth
            .par_chunks_mut(chunk)
            .zip(tri.par_chunks_mut(chunk))
            .zip(frame.gray.par_chunks_mut(chunk))
            .zip(frame.surface.par_chunks_mut(chunk))
            .enumerate()
            .for_each(|(i, (((depth, tri), gray), surface))| {
                self.band(k, &cam, &verts, i as u32 * rows, depth, tri, gray, surface);
            });
        Ok(())
    }
}
