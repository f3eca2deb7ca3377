//! The placed object's surface for exact geometric queries: the triangles themselves on
//! parry's BVH, not the voxels any planner saw. The vehicle's crash test
//! ([`crate::vehicle::collision`]) and the evaluation's transit check ([`crate::transit`])
//! both ask it, so a crash in SITL and a crash in the benchmark are the same contact.
//!
//! The ground is not the object. The renderers draw it themselves, the plane
//! `z = scene.min.z`, and the body rests on it; placed meshes carry no ground (the
//! procedural ones never; placement rests every object on the ground), but a file may
//! bring a ground quad, and every object resting on the ground has bottom faces there.
//! Triangles with all three corners within [`GROUND_EPS`] of the ground plane are left
//! out, so flight low over the ground is never counted against them. The object's own
//! bottom faces go with them: a body above the ground reaches one only through the
//! object's sides, which are kept, and the sides' bottom edges are where a bottom face's
//! edges were, so no distance changes.

use hestia_core::Vec3;
use parry3d::math::{Pose, Vector};
use parry3d::query::{PointQuery, Ray, RayCast};
use parry3d::shape::{Segment, TriMesh as ParryMesh};

use crate::mesh::TriMesh;

/// A triangle whose corners all lie within this of the ground plane (m) is ground, not
/// object.
pub const GROUND_EPS: f32 = 0.01;

/// Segments shorter than this (m) are asked as a point.
const POINT_SEGMENT: f32 = 1e-6;

/// Why a surface could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the scene mesh cannot be used for collision checks: {0}")]
pub struct SurfaceError(String);

/// The object's triangles, ground left out, ready for distance and crossing queries (scene
/// ENU, metres).
pub struct Surface {
    /// `None` when no triangle is left: nothing to meet.
    mesh: Option<ParryMesh>,
    ground: usize,
}

impl std::fmt::Debug for Surface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Surface")
            .field("triangles", &self.triangles())
            .field("ground", &self.ground)
            .finish()
    }
}

fn vector(v: Vec3) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn vec3(v: Vector) -> Vec3 {
    Vec3::new(v.x, v.y, v.z)
}

impl Surface {
    /// The placed `mesh` of a scene whose ground is the plane `z = ground_z`. Triangles
    /// with invalid indices or non-finite corners are dropped, as the renderers drop them,
    /// and so are ground triangles (the module doc).
    pub fn new(mesh: &TriMesh, ground_z: f32) -> Result<Self, SurfaceError> {
        let all = mesh.drawable_triangles();
        let on_ground = |t: &[u32; 3]| {
            t.iter()
                .all(|&i| (mesh.vertices[i as usize].z - ground_z).abs() <= GROUND_EPS)
        };
        let tris: Vec<[u32; 3]> = all.iter().filter(|t| !on_ground(t)).copied().collect();
        let ground = all.len() - tris.len();
        let mesh = if tris.is_empty() {
            None
        } else {
            let verts = mesh.vertices.iter().map(|&v| vector(v)).collect();
            Some(ParryMesh::new(verts, tris).map_err(|e| SurfaceError(format!("{e:?}")))?)
        };
        Ok(Self { mesh, ground })
    }

    /// Triangles asked against.
    pub fn triangles(&self) -> usize {
        self.mesh.as_ref().map_or(0, |m| m.indices().len())
    }

    /// Triangles left out as ground.
    pub fn ground_triangles(&self) -> usize {
        self.ground
    }

    /// Whether any triangle is left to meet.
    pub fn is_empty(&self) -> bool {
        self.mesh.is_none()
    }

    /// Distance (m) from `p` to the surface and the surface's nearest point; `None` when
    /// it is empty.
    pub fn nearest(&self, p: Vec3) -> Option<(f32, Vec3)> {
        let m = self.mesh.as_ref()?;
        let surface = vec3(m.project_local_point(vector(p), false).point);
        Some(((surface - p).norm(), surface))
    }

    /// Distance (m) from the segment `a`-`b` to the surface; `None` when it is empty.
    pub fn segment_distance(&self, a: Vec3, b: Vec3) -> Option<f32> {
        let m = self.mesh.as_ref()?;
        if (b - a).norm() < POINT_SEGMENT {
            return self.nearest(a).map(|(d, _)| d);
        }
        let seg = Segment::new(vector(a), vector(b));
        // A TriMesh against a segment is always supported (composite against support map).
        parry3d::query::distance(&Pose::identity(), m, &Pose::identity(), &seg)
            .map(|d| d.distance)
            .ok()
    }

    /// Whether the segment `a`-`b` meets a triangle (either face): a ray cast from `a`
    /// along `b - a`, no farther than `b`.
    pub fn segment_meets(&self, a: Vec3, b: Vec3) -> bool {
        let Some(m) = self.mesh.as_ref() else {
            return false;
        };
        if (b - a).norm() < POINT_SEGMENT {
            return self.nearest(a).is_some_and(|(d, _)| d == 0.0);
        }
        let ray = Ray::new(vector(a), vector(b - a));
        m.cast_local_ray(&ray, 1.0, false).is_some()
    }
}
