//! Normalisation and placement of an object in the scene, as in the reference: centre on
//! the bounding box, scale so the longest side is 8 m, rest on the ground (z = 0), then
//! translate by (tx, ty).
//!
//! The optional yaw turns the object about its vertical axis *before* normalising, so the
//! placed object always fits the 8 m box and its base centre is exactly (tx, ty, 0).

use hestia_core::Vec3;
use rand::Rng;

use crate::mesh::{TriMesh, UpAxis};

/// Longest side of a placed object's bounding box, in metres (`MAX_LEN` in the reference).
pub const OBJECT_SIZE: f32 = 8.0;

/// The five evaluation positions of the reference's `--trans`.
pub const EVAL_POSITIONS: [(f32, f32); 5] = [
    (0.0, 0.0),
    (4.0, 4.0),
    (4.0, -4.0),
    (-4.0, 4.0),
    (-4.0, -4.0),
];

/// Largest training offset on each axis (integers in `[-4, 4]`).
pub const TRAIN_OFFSET: i32 = 4;

/// Where and how an object is placed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Placement {
    /// Offset of the base centre along x (m).
    pub tx: f32,
    /// Offset of the base centre along y (m).
    pub ty: f32,
    /// Rotation about the vertical axis, radians, counter-clockwise seen from above.
    pub yaw: f32,
}

impl Placement {
    /// A placement at `(tx, ty)` without yaw.
    pub fn at(tx: f32, ty: f32) -> Self {
        Self { tx, ty, yaw: 0.0 }
    }

    /// The evaluation placements, in the reference's order.
    pub fn evaluation() -> [Placement; 5] {
        EVAL_POSITIONS.map(|(x, y)| Self::at(x, y))
    }

    /// A training placement: integer offsets uniform in `[-4, 4]` on x and y and, when
    /// `random_yaw`, a yaw uniform in `[0, 2 pi)`.
    pub fn random_training(rng: &mut impl Rng, random_yaw: bool) -> Self {
        let tx = rng.random_range(-TRAIN_OFFSET..=TRAIN_OFFSET) as f32;
        let ty = rng.random_range(-TRAIN_OFFSET..=TRAIN_OFFSET) as f32;
        let yaw = if random_yaw {
            rng.random_range(0.0..std::f32::consts::TAU)
        } else {
            0.0
        };
        Self { tx, ty, yaw }
    }
}

/// Converts `mesh` (in axes `up`) to z-up, turns it by `p.yaw`, normalises it (bbox centre
/// to the origin, longest side 8 m, bottom on z = 0) and moves it to `(p.tx, p.ty)`.
/// An empty mesh is returned empty; a mesh with zero extent is only moved.
pub fn place(mesh: &TriMesh, up: UpAxis, p: &Placement) -> TriMesh {
    let (s, c) = p.yaw.sin_cos();
    let mut out = mesh.clone();
    out.map_vertices(|v| {
        let v = up.to_z_up(v);
        Vec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
    });
    let Some((lo, hi)) = out.bounds() else {
        return out;
    };
    let centre = (lo + hi) * 0.5;
    let longest = (hi - lo).max();
    let scale = if longest > 0.0 {
        OBJECT_SIZE / longest
    } else {
        1.0
    };
    let offset = Vec3::new(p.tx, p.ty, (centre.z - lo.z) * scale);
    out.map_vertices(|v| (v - centre) * scale + offset);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn assert_placed(m: &TriMesh, p: &Placement) {
        let (lo, hi) = m.bounds().unwrap();
        let ext = hi - lo;
        assert!(
            (ext.max() - OBJECT_SIZE).abs() < 1e-4,
            "longest side {ext:?}"
        );
        assert!(lo.z.abs() < 1e-5, "base at {}", lo.z);
        assert!(((lo.x + hi.x) / 2.0 - p.tx).abs() < 1e-4);
        assert!(((lo.y + hi.y) / 2.0 - p.ty).abs() < 1e-4);
    }

    #[test]
    fn normalises_size_base_and_centre() {
        let box_ = TriMesh::cuboid(Vec3::new(1.0, 2.0, 3.0), Vec3::new(3.0, 3.0, 7.0));
        for p in Placement::evaluation().into_iter().chain([Placement {
            tx: 1.0,
            ty: -2.0,
            yaw: 0.7,
        }]) {
            let m = place(&box_, UpAxis::Z, &p);
            assert_placed(&m, &p);
            assert!(
                (m.area() / box_.area() - 4.0).abs() < 0.01 || p.yaw != 0.0,
                "scale 2 -> area x4"
            );
        }
    }

    #[test]
    fn y_up_is_turned_to_z_up() {
        // Tall along y in the file: must be tall along z once placed.
        let tall = TriMesh::cuboid(Vec3::zeros(), Vec3::new(1.0, 4.0, 2.0));
        let m = place(&tall, UpAxis::Y, &Placement::at(4.0, -4.0));
        let (lo, hi) = m.bounds().unwrap();
        assert!((hi.z - lo.z - 8.0).abs() < 1e-4);
        assert!((hi.y - lo.y - 4.0).abs() < 1e-4);
        assert_placed(&m, &Placement::at(4.0, -4.0));
        // The rotation keeps outward normals outward: the top face still points up.
        assert!((0..m.len()).any(|i| m.normal(i).z > 0.99 && m.triangle(i)[0].z > 7.9));
    }

    #[test]
    fn yaw_quarter_turn_swaps_extents() {
        let long_x = TriMesh::cuboid(Vec3::zeros(), Vec3::new(4.0, 1.0, 1.0));
        let p = Placement {
            tx: 0.0,
            ty: 0.0,
            yaw: std::f32::consts::FRAC_PI_2,
        };
        let (lo, hi) = place(&long_x, UpAxis::Z, &p).bounds().unwrap();
        assert!((hi.y - lo.y - 8.0).abs() < 1e-3 && (hi.x - lo.x - 2.0).abs() < 1e-3);
    }

    #[test]
    fn training_offsets_are_integers_in_range_and_seeded() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let draws: Vec<_> = (0..500)
            .map(|_| Placement::random_training(&mut rng, true))
            .collect();
        for p in &draws {
            assert!(
                p.tx.fract() == 0.0
                    && p.tx.abs() <= 4.0
                    && p.ty.fract() == 0.0
                    && p.ty.abs() <= 4.0
            );
            assert!((0.0..std::f32::consts::TAU).contains(&p.yaw));
        }
        assert!(draws.iter().any(|p| p.tx == -4.0) && draws.iter().any(|p| p.ty == 4.0));
        let mut again = ChaCha8Rng::seed_from_u64(3);
        assert_eq!(Placement::random_training(&mut again, true), draws[0]);
        assert_eq!(Placement::random_training(&mut rng, false).yaw, 0.0);
    }
}
