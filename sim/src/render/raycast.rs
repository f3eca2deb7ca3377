//! parry3d BVH ray casting: one ray per pixel centre against the mesh's BVH, the
//! ground plane intersected analytically.

use hestia_core::{CameraFrame, Intrinsics, SceneBox, Vec3};
use parry3d::math::Vector;
use parry3d::query::{Ray, RayCast};
use rayon::prelude::*;

use super::{
    CameraAxes, DepthRenderer, GROUND_ALBEDO, Ground, Image, NO_HIT, OBJECT_ALBEDO, RenderError,
    Surface, begin, shade,
};
use crate::mesh::TriMesh;

/// Rays are cast this far at most (ray parameter = z-depth, metres).
const MAX_T: f32 = 1.0e6;

/// A ray caster of one placed mesh plus the ground plane.
pub struct RayCaster {
    /// `None` when the mesh has no drawable triangle (only the ground is rendered).
    mesh: Option<parry3d::shape::TriMesh>,
    ground: Ground,
}

impl std::fmt::Debug for RayCaster {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RayCaster")
            .field(
                "triangles",
                &self.mesh.as_ref().map_or(0, |m| m.indices().len()),
            )
            .finish()
    }
}

impl RayCaster {
    /// Builds the BVH of `mesh` (world frame) over `scene`. Triangles with invalid
    /// indices or non-finite vertices are dropped.
    pub fn new(mesh: &TriMesh, scene: &SceneBox) -> Self {
        let tris = mesh.drawable_triangles();
        let verts: Vec<Vector> = mesh
            .vertices
            .iter()
            .map(|v| Vector::new(v.x, v.y, v.z))
            .collect();
        let mesh = if tris.is_empty() {
            None
        } else {
            parry3d::shape::TriMesh::new(verts, tris).ok()
        };
        Self {
            mesh,
            ground: Ground { scene: *scene },
        }
    }

    fn pixel(&self, k: &Intrinsics, cam: &CameraAxes, u: u32, v: u32) -> (f32, f32, Surface) {
        let dir = cam.ray(k, u, v);
        let obj = self.mesh.as_ref().and_then(|m| {
            let ray = Ray::new(
                Vector::new(cam.pos.x, cam.pos.y, cam.pos.z),
                Vector::new(dir.x, dir.y, dir.z),
            );
            m.cast_local_ray_and_get_normal(&ray, MAX_T, false)
        });
        let g = self.ground.hit(&cam.pos, &dir);
        match (obj, g) {
            (Some(hit), g) if g.is_none_or(|g| hit.time_of_impact <= g) => {
                let n = Vec3::new(hit.normal.x, hit.normal.y, hit.normal.z);
                (
                    hit.time_of_impact,
                    shade(&n, &dir, OBJECT_ALBEDO),
                    Surface::Object,
                )
            }
            (_, Some(g)) => (g, shade(&Vec3::z(), &dir, GROUND_ALBEDO), Surface::Ground),
            _ => (NO_HIT, 0.0, Surface::None),
        }
    }

    fn row(
        &self,
        k: &Intrinsics,
        cam: &CameraAxes,
        v: u32,
        depth: &mut [f32],
        gray: &mut [f32],
        surface: &mut [Surface],
    ) {
        for u in 0..k.width {
            let (d, g, s) = self.pixel(k, cam, u, v);
            depth[u as usize] = d;
            gray[u as usize] = g;
            surface[u as usize] = s;
        }
    }
}

impl DepthRenderer for RayCaster {
    fn render_frame_into(
        &self,
        k: &Intrinsics,
        pose: &CameraFrame,
        frame: &mut Image,
    ) -> Result<(), RenderError> {
        let cam = begin(k, pose, frame)?;
        let w = k.width as usize;
        for (v, ((d, g), s)) in frame
            .depth
            .chunks_mut(w)
            .zip(frame.gray.chunks_mut(w))
            .zip(frame.surface.chunks_mut(w))
            .enumerate()
        {
            self.row(k, &cam, v as u32, d, g, s);
        }
        Ok(())
    }

    fn render_frame_par_into(
        &self,
        k: &Intrinsics,
        pose: &CameraFrame,
        frame: &mut Image,
    ) -> Result<(), RenderError> {
        let cam = begin(k, pose, frame)?;
        let w = k.width as usize;
        frame
            .depth
            .par_chunks_mut(w)
            .zip(frame.gray.par_chunks_mut(w))
            .zip(frame.surface.par_chunks_mut(w))
            .enumerate()
            .for_each(|(v, ((d, g), s))| self.row(k, &cam, v as u32, d, g, s));
        Ok(())
    }
}
