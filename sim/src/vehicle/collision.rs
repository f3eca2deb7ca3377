//! The vehicle's body against the scene: a sphere of [`Collider::radius`] swept along each
//! physics step and tested against the scene's triangle mesh, the mesh the SITL camera
//! renders.
//!
//! Everything here is in scene ENU (metres), the frame the placed mesh is in (see
//! [`crate::mesh::TriMesh`]); the autopilot converts its local-NED body position with its
//! [`LocalFrame`](super::enu_ned::LocalFrame) before asking. The ground plane is not part
//! of the [`Surface`] and is never a contact: the body rests on it.
//!
//! The test is continuous, not sampled: a sphere moving in a straight line from `from` to
//! `to` sweeps exactly the capsule of that segment and radius, so the step touches the mesh
//! if and only if the segment's distance to the mesh is at most the radius. A fast step
//! through a thin wall is caught however far it goes. Where it touches, the first contact
//! along the step is found by bisection on the same exact test.

use hestia_core::Vec3;

use crate::surface::{Surface, SurfaceError};

/// The body radius (m) when none is configured: `hestia-vehicle --body-radius`'s default,
/// and the SITL launcher's; the firmware's `safety.vehicle_radius_m` default, the one
/// constant both read.
pub const DEFAULT_BODY_RADIUS_M: f32 = hestia_core::route::DEFAULT_VEHICLE_RADIUS_M;

/// Bisection rounds that place the first contact along a step: the step's length over
/// 2^24, well under a micrometre for any step the vehicle takes.
const BISECTIONS: u32 = 24;

/// Why a collider could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ColliderError {
    /// The radius is not a finite number above zero.
    #[error("the body radius must be a finite number of metres above 0, not {0}")]
    Radius(f32),
    /// parry refused the mesh.
    #[error(transparent)]
    Mesh(#[from] SurfaceError),
}

/// Where a step first touched the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// The body's centre at first contact (scene ENU).
    pub centre: Vec3,
    /// The mesh's nearest point to [`Self::centre`] (scene ENU): what it hit.
    pub surface: Vec3,
    /// Distance from [`Self::centre`] to the mesh (m): the radius at a first touch,
    /// less where the step began already inside the radius.
    pub clearance: f32,
    /// How far along the step the contact came, in `[0, 1]`.
    pub fraction: f32,
}

/// The scene's surface, ready for the body's sweep tests.
#[derive(Debug)]
pub struct Collider {
    surface: Surface,
    radius: f32,
}

impl Collider {
    /// The placed scene `mesh` (scene ENU, its ground the plane `z = ground_z`) against a
    /// body of `radius` metres ([`Surface::new`]: the ground is never a contact).
    pub fn new(
        mesh: &crate::mesh::TriMesh,
        ground_z: f32,
        radius: f32,
    ) -> Result<Self, ColliderError> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(ColliderError::Radius(radius));
        }
        Ok(Self {
            surface: Surface::new(mesh, ground_z)?,
            radius,
        })
    }

    /// The body radius (m).
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// Distance (m) from `p` to the mesh and the mesh's nearest point; `None` with no mesh.
    pub fn nearest(&self, p: Vec3) -> Option<(f32, Vec3)> {
        self.surface.nearest(p)
    }

    /// Whether the body, moving in a straight line from `from` to `to`, touches the mesh
    /// anywhere along the way (the whole swept capsule, ends included), and if so where
    /// it first did.
    pub fn sweep(&self, from: Vec3, to: Vec3) -> Option<Contact> {
        let r = self.radius;
        let touches = |to: Vec3| {
            self.surface
                .segment_distance(from, to)
                .is_some_and(|d| d <= r)
        };
        if !touches(to) {
            return None;
        }
        let at = |s: f32| from + (to - from) * s;
        // [from, at(lo)] is clear, [from, at(hi)] touches.
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        if self.nearest(from).is_some_and(|(d, _)| d <= r) {
            hi = 0.0;
        } else {
            for _ in 0..BISECTIONS {
                let mid = 0.5 * (lo + hi);
                if touches(at(mid)) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
        }
        let centre = at(hi);
        let (clearance, surface) = self.nearest(centre)?;
        Some(Contact {
            centre,
            surface,
            clearance: clearance.min(r),
            fraction: hi,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::TriMesh;

    /// A 2 m cube on the ground, centred on (0, 0): x, y in [-1, 1], z in [0, 2].
    fn cube() -> Collider {
        let m = TriMesh::cuboid(Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, 1.0, 2.0));
        Collider::new(&m, 0.0, 0.35).unwrap()
    }

    /// A wall of no thickness: the plane y = 0, x in [-5, 5], z in [0, 10].
    fn thin_wall() -> Collider {
        let m = TriMesh {
            vertices: vec![
                Vec3::new(-5.0, 0.0, 0.0),
                Vec3::new(5.0, 0.0, 0.0),
                Vec3::new(5.0, 0.0, 10.0),
                Vec3::new(-5.0, 0.0, 10.0),
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        Collider::new(&m, 0.0, 0.35).unwrap()
    }

    #[test]
    fn a_body_within_its_radius_of_a_face_is_a_contact_and_just_beyond_is_not() {
        let c = cube();
        let eps = 1e-3;
        // Hovering by the +x face at 1 m up: the face is at x = 1.
        let touch = Vec3::new(1.0 + 0.35 - eps, 0.0, 1.0);
        let clear = Vec3::new(1.0 + 0.35 + eps, 0.0, 1.0);
        let hit = c.sweep(touch, touch).expect("within the radius: a contact");
        assert!(
            (hit.surface - Vec3::new(1.0, 0.0, 1.0)).norm() < 1e-4,
            "{hit:?}"
        );
        assert!((hit.clearance - (0.35 - eps)).abs() < 1e-4, "{hit:?}");
        assert_eq!(hit.fraction, 0.0);
        assert_eq!(c.sweep(clear, clear), None);
        // Flying past the face, parallel to it, at radius + eps: a miss; at radius - eps a hit.
        let along = Vec3::new(0.0, 4.0, 0.0);
        assert_eq!(c.sweep(clear - along, clear + along), None);
        assert!(c.sweep(touch - along, touch + along).is_some());
        // Past the top edge diagonally, and over the top.
        let over = Vec3::new(0.0, 0.0, 2.0 + 0.35 + eps);
        assert_eq!(
            c.sweep(over - Vec3::new(3.0, 0.0, 0.0), over + Vec3::x() * 3.0),
            None
        );
        let skim = Vec3::new(0.0, 0.0, 2.0 + 0.35 - eps);
        assert!(
            c.sweep(skim - Vec3::x() * 3.0, skim + Vec3::x() * 3.0)
                .is_some()
        );
    }

    #[test]
    fn the_first_contact_along_a_step_is_where_the_sphere_meets_the_face() {
        let c = cube();
        // Flying at -x towards the +x face from 5 m away, 1 m up.
        let (from, to) = (Vec3::new(6.0, 0.0, 1.0), Vec3::new(0.0, 0.0, 1.0));
        let hit = c.sweep(from, to).expect("it flies into the cube");
        assert!((hit.centre.x - 1.35).abs() < 1e-4, "{hit:?}");
        assert!((hit.clearance - 0.35).abs() < 1e-4, "{hit:?}");
        assert!((hit.surface - Vec3::new(1.0, 0.0, 1.0)).norm() < 1e-4);
        assert!((hit.fraction - (6.0 - 1.35) / 6.0).abs() < 1e-4);
        // Stopping short of it: no contact.
        assert_eq!(c.sweep(from, Vec3::new(1.36, 0.0, 1.0)), None);
    }

    #[test]
    fn one_step_through_a_thin_wall_is_caught() {
        let w = thin_wall();
        // 2 m in one step, from 1 m in front of the wall to 1 m behind it: neither end is
        // within the radius, only the path between is.
        let (from, to) = (Vec3::new(0.0, -1.0, 3.0), Vec3::new(0.0, 1.0, 3.0));
        assert_eq!(w.sweep(from, from), None);
        assert_eq!(w.sweep(to, to), None);
        let hit = w.sweep(from, to).expect("the path crosses the wall");
        assert!((hit.centre.y + 0.35).abs() < 1e-4, "{hit:?}");
        // Beside the wall's edge, by radius + eps: clear.
        let x = 5.0 + 0.35 + 1e-3;
        assert_eq!(
            w.sweep(Vec3::new(x, -1.0, 3.0), Vec3::new(x, 1.0, 3.0)),
            None
        );
    }

    #[test]
    fn a_mesh_with_nothing_to_hit_never_touches_and_bad_radii_are_refused() {
        let empty = Collider::new(&TriMesh::default(), 0.0, 0.35).unwrap();
        assert_eq!(empty.sweep(Vec3::zeros(), Vec3::x()), None);
        let m = TriMesh::cuboid(Vec3::zeros(), Vec3::repeat(1.0));
        for r in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert!(matches!(
                Collider::new(&m, 0.0, r),
                Err(ColliderError::Radius(_))
            ));
        }
    }
}
