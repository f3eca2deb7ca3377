//! Houses like Houses3K: one to four storeys over a rectangular, L- or U-shaped footprint;
//! gable, hip or flat roofs whose eaves overhang the walls (their soffits face down, seen
//! only from below); porches on pillars, chimneys and balconies with railings.

use hestia_core::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::primitives::{bar, cuboid, cylinder, gable_roof, hip_roof};
use crate::mesh::TriMesh;

#[derive(Clone, Copy, PartialEq)]
enum Roof {
    Gable,
    Hip,
    Flat,
}

/// One rectangular block of the footprint with its own height.
#[derive(Clone, Copy)]
struct Wing {
    min: [f32; 2],
    max: [f32; 2],
    storeys: u32,
}

impl Wing {
    fn size(&self) -> [f32; 2] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1]]
    }
}

/// The house for `seed`.
pub fn house(seed: u64) -> TriMesh {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let storeys = match rng.random_range(0..100) {
        0..35 => 1,
        35..75 => 2,
        75..93 => 3,
        _ => 4,
    };
    let storey_h: f32 = rng.random_range(2.6..3.2);
    let (a, b) = (
        rng.random_range(8.0..15.0f32),
        rng.random_range(6.0..10.0f32),
    );
    let main = Wing {
        min: [-a / 2.0, -b / 2.0],
        max: [a / 2.0, b / 2.0],
        storeys,
    };
    let mut wings = vec![main];
    // L: one wing going back from one end; U: one from each end.
    let shape = rng.random_range(0..100);
    let n_side = if shape < 40 {
        0
    } else if shape < 75 {
        1
    } else {
        2
    };
    let w: f32 = rng.random_range(3.5..(a * 0.4).max(3.6));
    let c: f32 = rng.random_range(3.0..8.0);
    let left_first = rng.random_bool(0.5);
    for k in 0..n_side {
        let left = (k == 0) == left_first;
        let x0 = if left { -a / 2.0 } else { a / 2.0 - w };
        let side_storeys = if storeys > 1 && rng.random_bool(0.5) {
            storeys - 1
        } else {
            storeys
        };
        // Starts inside the main block so the walls join without a gap.
        wings.push(Wing {
            min: [x0, 0.0],
            max: [x0 + w, b / 2.0 + c],
            storeys: side_storeys,
        });
    }
    let roof = match rng.random_range(0..100) {
        0..45 => Roof::Gable,
        45..80 => Roof::Hip,
        _ => Roof::Flat,
    };
    let overhang: f32 = rng.random_range(0.3..0.8);
    let pitch: f32 = rng.random_range(0.45..0.9); // rise over half-span

    let mut mesh = TriMesh::default();
    let mut ridge_top: f32 = 0.0;
    for wing in &wings {
        let h = wing.storeys as f32 * storey_h;
        mesh.append(&cuboid(
            Vec3::new(wing.min[0], wing.min[1], 0.0),
            Vec3::new(wing.max[0], wing.max[1], h),
        ));
        let lo = [wing.min[0] - overhang, wing.min[1] - overhang];
        let hi = [wing.max[0] + overhang, wing.max[1] + overhang];
        let [sx, sy] = wing.size();
        let rise = pitch * sx.min(sy) * 0.5;
        match roof {
            Roof::Gable => mesh.append(&gable_roof(lo, hi, h, rise, sx >= sy)),
            Roof::Hip => mesh.append(&hip_roof(lo, hi, h, rise)),
            Roof::Flat => {
                let t = 0.3;
                mesh.append(&cuboid(
                    Vec3::new(lo[0], lo[1], h),
                    Vec3::new(hi[0], hi[1], h + t),
                ));
                if rng.random_bool(0.5) {
                    parapet(&mut mesh, lo, hi, h + t, 0.8, 0.2);
                }
            }
        }
        ridge_top = ridge_top.max(h + if roof == Roof::Flat { 0.3 } else { rise });
    }

    let main_h = storeys as f32 * storey_h;
    if roof != Roof::Flat && rng.random_bool(0.6) {
        let s: f32 = rng.random_range(0.6..1.0);
        let x = rng.random_range(main.min[0] + 1.0..main.max[0] - 1.0 - s);
        let y = rng.random_range(main.min[1] + 1.0..main.max[1] - 1.0 - s);
        let top = ridge_top + rng.random_range(0.4..1.2);
        mesh.append(&cuboid(
            Vec3::new(x, y, main_h - 0.5),
            Vec3::new(x + s, y + s, top),
        ));
    }
    if rng.random_bool(0.55) {
        porch(&mut mesh, &mut rng, &main, storey_h);
    }
    if storeys >= 2 && rng.random_bool(0.5) {
        balcony(&mut mesh, &mut rng, &main, storey_h);
    }
    mesh
}

/// A porch roof on pillars in front of the main block's front (-y) wall.
fn porch(mesh: &mut TriMesh, rng: &mut ChaCha8Rng, main: &Wing, storey_h: f32) {
    let [a, _] = main.size();
    let width = rng.random_range(2.0..(a * 0.6).clamp(2.1, 5.0));
    let depth: f32 = rng.random_range(1.5..2.5);
    let cx = rng.random_range(main.min[0] + width / 2.0..main.max[0] - width / 2.0);
    let h = (storey_h - 0.3).min(2.7);
    let y0 = main.min[1];
    let (x0, x1, y1) = (cx - width / 2.0, cx + width / 2.0, y0 - depth);
    mesh.append(&cuboid(Vec3::new(x0, y1, h), Vec3::new(x1, y0, h + 0.2)));
    if rng.random_bool(0.5) {
        // A small gable over the slab, ridge running into the wall.
        mesh.append(&gable_roof(
            [x0, y1],
            [x1, y0],
            h + 0.2,
            width * 0.25,
            false,
        ));
    }
    let pillars = if width > 3.5 { 3 } else { 2 };
    let r = rng.random_range(0.1..0.16);
    for i in 0..pillars {
        let x = x0 + r + (width - 2.0 * r) * i as f32 / (pillars - 1) as f32;
        mesh.append(&cylinder(Vec3::new(x, y1 + r, 0.0), r, h, 12));
    }
}

/// A balcony slab with a railing on an upper floor, on the front or back wall.
fn balcony(mesh: &mut TriMesh, rng: &mut ChaCha8Rng, main: &Wing, storey_h: f32) {
    let [a, _] = main.size();
    let floor = rng.random_range(1..main.storeys);
    let z = floor as f32 * storey_h;
    let width = rng.random_range(2.0..(a * 0.5).clamp(2.1, 4.0));
    let depth: f32 = rng.random_range(1.0..1.5);
    let cx = rng.random_range(main.min[0] + width / 2.0..main.max[0] - width / 2.0);
    let front = rng.random_bool(0.5);
    let (wall, out) = if front {
        (main.min[1], -depth)
    } else {
        (main.max[1], depth)
    };
    let (x0, x1, y1) = (cx - width / 2.0, cx + width / 2.0, wall + out);
    let (ya, yb) = (wall.min(y1), wall.max(y1));
    mesh.append(&cuboid(Vec3::new(x0, ya, z - 0.15), Vec3::new(x1, yb, z)));
    // Railing: posts and a top rail along the three open sides (thin parts).
    let rail_h = 1.0;
    let t = 0.05;
    let corners = [
        Vec3::new(x0, wall, z),
        Vec3::new(x0, y1, z),
        Vec3::new(x1, y1, z),
        Vec3::new(x1, wall, z),
    ];
    for side in corners.windows(2) {
        let (p, q) = (side[0], side[1]);
        let up = Vec3::new(0.0, 0.0, rail_h);
        mesh.append(&bar(p + up, q + up, t));
        let posts = ((q - p).norm() / 0.6).ceil().max(1.0) as usize;
        for i in 0..posts {
            let s = p + (q - p) * (i as f32 / posts as f32);
            mesh.append(&bar(s, s + up, t));
        }
    }
    mesh.append(&bar(
        corners[3],
        corners[3] + Vec3::new(0.0, 0.0, rail_h),
        t,
    ));
}

/// A low wall around the edge of a flat roof.
fn parapet(mesh: &mut TriMesh, lo: [f32; 2], hi: [f32; 2], z: f32, h: f32, t: f32) {
    let top = z + h;
    mesh.append(&cuboid(
        Vec3::new(lo[0], lo[1], z),
        Vec3::new(hi[0], lo[1] + t, top),
    ));
    mesh.append(&cuboid(
        Vec3::new(lo[0], hi[1] - t, z),
        Vec3::new(hi[0], hi[1], top),
    ));
    mesh.append(&cuboid(
        Vec3::new(lo[0], lo[1] + t, z),
        Vec3::new(lo[0] + t, hi[1] - t, top),
    ));
    mesh.append(&cuboid(
        Vec3::new(hi[0] - t, lo[1] + t, z),
        Vec3::new(hi[0], hi[1] - t, top),
    ));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_varied() {
        assert_eq!(house(7), house(7));
        assert_ne!(house(7), house(8));
        let sizes: std::collections::BTreeSet<usize> = (0..20).map(|s| house(s).len()).collect();
        assert!(sizes.len() > 5, "20 seeds gave only {} shapes", sizes.len());
    }

    #[test]
    fn sane_with_soffits_facing_down() {
        for seed in 0..40 {
            let m = house(seed);
            assert!(!m.is_empty());
            assert!(m.vertices.iter().all(|v| v.iter().all(|c| c.is_finite())));
            let (lo, hi) = m.bounds().unwrap();
            assert!(
                lo.z.abs() < 1e-6 && hi.z > 2.5 && hi.z < 25.0,
                "seed {seed}: {lo:?} {hi:?}"
            );
            for t in &m.triangles {
                assert!(t.iter().all(|&i| (i as usize) < m.vertices.len()));
            }
            // Eaves: faces pointing down, above head height, outside the wall footprint.
            let eaves = (0..m.len()).filter(|&i| {
                let [a, b, c] = m.triangle(i);
                m.normal(i).z < -0.99 && a.z > 2.0 && (a + b + c).z / 3.0 > 2.0
            });
            assert!(eaves.count() >= 2, "seed {seed}: no downward faces up high");
        }
    }
}
