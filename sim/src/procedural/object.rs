//! Everyday objects: unions of boxes, cylinders, spheres and tori, drawn from a few
//! templates (table, chair, mug, lamp, mushroom, arch, ring on a stand, bridge) and a free
//! random stack, each with random proportions. Every template has at least one of an
//! overhang, a hole or a thin part, the cases a next-best-view planner must handle.

use std::f32::consts::FRAC_PI_2;

use hestia_core::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::primitives::{
    centred_box, cuboid, cylinder, ellipsoid, frustum, sphere, torus, transformed,
};
use crate::mesh::TriMesh;

const SEG: usize = 20;

/// The object for `seed`.
pub fn object(seed: u64) -> TriMesh {
    // Salted so object and house seeds draw unrelated streams.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6f62_6a65_6374_0000);
    let mut m = TriMesh::default();
    match rng.random_range(0..9) {
        0 => table(&mut m, &mut rng),
        1 => chair(&mut m, &mut rng),
        2 => mug(&mut m, &mut rng),
        3 => lamp(&mut m, &mut rng),
        4 => mushroom(&mut m, &mut rng),
        5 => arch(&mut m, &mut rng),
        6 => ring_on_stand(&mut m, &mut rng),
        7 => bridge(&mut m, &mut rng),
        _ => stack(&mut m, &mut rng),
    }
    m
}

/// Four legs (boxes or cylinders) at the corners of `[x, y]` half-sizes, height `h`.
fn legs(m: &mut TriMesh, rng: &mut ChaCha8Rng, hx: f32, hy: f32, h: f32, t: f32) {
    let round = rng.random_bool(0.5);
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        let c = Vec3::new(sx * (hx - t), sy * (hy - t), 0.0);
        if round {
            m.append(&cylinder(c, t * 0.6, h, 12));
        } else {
            m.append(&cuboid(
                c - Vec3::new(t / 2.0, t / 2.0, 0.0),
                c + Vec3::new(t / 2.0, t / 2.0, h),
            ));
        }
    }
}

fn table(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let (hx, hy) = (rng.random_range(0.5..1.2), rng.random_range(0.3..0.8));
    let h = rng.random_range(0.6..1.0);
    let top = rng.random_range(0.03..0.08);
    let over = rng.random_range(0.0..0.15);
    let t = rng.random_range(0.04..0.1);
    legs(m, rng, hx, hy, h, t);
    m.append(&cuboid(
        Vec3::new(-hx - over, -hy - over, h),
        Vec3::new(hx + over, hy + over, h + top),
    ));
    if rng.random_bool(0.4) {
        let z = h * rng.random_range(0.2..0.4);
        m.append(&cuboid(
            Vec3::new(-hx + t, -hy + t, z),
            Vec3::new(hx - t, hy - t, z + top),
        ));
    }
}

fn chair(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let s = rng.random_range(0.2..0.3);
    let h = rng.random_range(0.4..0.5);
    let t = rng.random_range(0.03..0.06);
    legs(m, rng, s, s, h, t);
    m.append(&cuboid(Vec3::new(-s, -s, h), Vec3::new(s, s, h + 0.05)));
    let back_h = rng.random_range(0.4..0.6);
    if rng.random_bool(0.5) {
        m.append(&cuboid(
            Vec3::new(-s, s - 0.04, h + 0.05),
            Vec3::new(s, s, h + back_h),
        ));
    } else {
        // Slatted back: thin uprights with gaps.
        for i in 0..4 {
            let x = -s + (2.0 * s - 0.04) * i as f32 / 3.0;
            m.append(&cuboid(
                Vec3::new(x, s - 0.04, h + 0.05),
                Vec3::new(x + 0.04, s, h + back_h),
            ));
        }
        m.append(&cuboid(
            Vec3::new(-s, s - 0.04, h + back_h),
            Vec3::new(s, s, h + back_h + 0.06),
        ));
    }
}

fn mug(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let r = rng.random_range(0.3..0.6);
    let h = rng.random_range(0.6..1.4);
    m.append(&cylinder(Vec3::zeros(), r, h, SEG * 2));
    // Upright handle (a torus turned about x), its hole open to the side.
    let major = h * rng.random_range(0.2..0.35);
    let minor = major * rng.random_range(0.15..0.3);
    let handle = transformed(
        torus(Vec3::zeros(), major, minor, SEG * 2, 10),
        Vec3::x(),
        FRAC_PI_2,
        Vec3::new(r + major * 0.7, 0.0, h * 0.55),
    );
    m.append(&handle);
}

fn lamp(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let base_r = rng.random_range(0.2..0.4);
    m.append(&cylinder(Vec3::zeros(), base_r, 0.06, SEG));
    let pole_h = rng.random_range(0.8..1.8);
    m.append(&cylinder(Vec3::new(0.0, 0.0, 0.06), 0.025, pole_h, 10));
    let top = 0.06 + pole_h;
    if rng.random_bool(0.5) {
        m.append(&sphere(
            Vec3::new(0.0, 0.0, top + 0.15),
            rng.random_range(0.15..0.3),
            SEG,
            12,
        ));
    } else {
        // Lampshade: a frustum wider at the bottom, hanging over the pole.
        let rb = rng.random_range(0.25..0.45);
        m.append(&frustum(
            Vec3::new(0.0, 0.0, top - 0.25),
            rb,
            rb * 0.6,
            0.35,
            SEG,
        ));
    }
}

fn mushroom(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let stem_r = rng.random_range(0.1..0.25);
    let stem_h = rng.random_range(0.4..1.0);
    m.append(&cylinder(Vec3::zeros(), stem_r, stem_h, SEG));
    let cap = rng.random_range(0.35..0.8);
    m.append(&ellipsoid(
        Vec3::new(0.0, 0.0, stem_h),
        Vec3::new(cap, cap, cap * rng.random_range(0.3..0.6)),
        SEG * 2,
        12,
    ));
}

fn arch(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let gap = rng.random_range(0.5..1.5);
    let h = rng.random_range(0.8..2.0);
    let w = rng.random_range(0.15..0.4);
    let d = rng.random_range(0.2..0.6);
    for sx in [-1.0, 1.0] {
        let x = sx * (gap / 2.0 + w / 2.0);
        m.append(&centred_box(Vec3::new(x, 0.0, h / 2.0), Vec3::new(w, d, h)));
    }
    let lintel_over = rng.random_range(0.0..0.3);
    m.append(&centred_box(
        Vec3::new(0.0, 0.0, h + w / 2.0),
        Vec3::new(gap + 2.0 * w + 2.0 * lintel_over, d + 0.1, w),
    ));
    if rng.random_bool(0.5) {
        m.append(&sphere(Vec3::new(0.0, 0.0, h + w + 0.2), 0.2, SEG, 10));
    }
}

fn ring_on_stand(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let major = rng.random_range(0.4..0.9);
    let minor = major * rng.random_range(0.1..0.3);
    let pedestal = rng.random_range(0.1..0.4f32).max(minor);
    m.append(&centred_box(
        Vec3::new(0.0, 0.0, pedestal / 2.0),
        Vec3::new(major * 1.2, minor * 4.0, pedestal),
    ));
    let ring = torus(Vec3::zeros(), major, minor, SEG * 2, 12);
    m.append(&transformed(
        ring,
        Vec3::x(),
        FRAC_PI_2,
        Vec3::new(0.0, 0.0, pedestal + major + minor * 0.5),
    ));
}

fn bridge(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let span = rng.random_range(1.0..2.5);
    let h = rng.random_range(0.4..1.2);
    let r = rng.random_range(0.05..0.2);
    for sx in [-1.0, 1.0] {
        let s = rng.random_range(0.2..0.4);
        m.append(&centred_box(
            Vec3::new(sx * span / 2.0, 0.0, h / 2.0),
            Vec3::new(s, s, h),
        ));
    }
    // A horizontal rod between the towers: thin, with free space under it.
    let rod = cylinder(Vec3::zeros(), r, span, SEG);
    m.append(&transformed(
        rod,
        Vec3::y(),
        FRAC_PI_2,
        Vec3::new(-span / 2.0, 0.0, h + r),
    ));
    if rng.random_bool(0.5) {
        for sx in [-1.0, 1.0] {
            m.append(&sphere(
                Vec3::new(sx * span / 2.0, 0.0, h + 2.0 * r + 0.15),
                0.2,
                SEG,
                10,
            ));
        }
    }
}

/// A random pile: each part rests on the one below, off-centre and often wider, so the
/// pile has overhangs.
fn stack(m: &mut TriMesh, rng: &mut ChaCha8Rng) {
    let parts = rng.random_range(3..7);
    let mut z = 0.0;
    for _ in 0..parts {
        let c = Vec3::new(
            rng.random_range(-0.3..0.3),
            rng.random_range(-0.3..0.3),
            0.0,
        );
        let s = rng.random_range(0.2..0.7);
        let h = match rng.random_range(0..4) {
            0 => {
                let size = Vec3::new(
                    s * 2.0,
                    rng.random_range(0.2..1.4),
                    rng.random_range(0.1..0.6),
                );
                m.append(&centred_box(
                    c + Vec3::new(0.0, 0.0, z + size.z / 2.0),
                    size,
                ));
                size.z
            }
            1 => {
                let h = rng.random_range(0.1..0.8);
                m.append(&cylinder(c + Vec3::new(0.0, 0.0, z), s, h, SEG));
                h
            }
            2 => {
                m.append(&sphere(c + Vec3::new(0.0, 0.0, z + s), s, SEG, 12));
                2.0 * s
            }
            _ => {
                let minor = s * 0.3;
                m.append(&torus(
                    c + Vec3::new(0.0, 0.0, z + minor),
                    s,
                    minor,
                    SEG * 2,
                    10,
                ));
                2.0 * minor
            }
        };
        z += h * 0.95;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_varied_and_sane() {
        assert_eq!(object(3), object(3));
        assert_ne!(object(3), object(4));
        let mut sizes = std::collections::BTreeSet::new();
        for seed in 0..60 {
            let m = object(seed);
            assert!(!m.is_empty(), "seed {seed}");
            assert!(m.vertices.iter().all(|v| v.iter().all(|c| c.is_finite())));
            assert!(
                m.triangles
                    .iter()
                    .flatten()
                    .all(|&i| (i as usize) < m.vertices.len())
            );
            let (lo, hi) = m.bounds().unwrap();
            assert!(
                lo.z > -0.01 && lo.z < 0.01 && hi.z > 0.3,
                "seed {seed}: {lo:?} {hi:?}"
            );
            // Something hangs over free space: a downward face clear of the ground.
            let overhang = (0..m.len())
                .any(|i| m.normal(i).z < -0.5 && m.triangle(i).iter().all(|v| v.z > 0.05));
            assert!(overhang, "seed {seed}: no overhang");
            sizes.insert(format!("{:?}", m.bounds()));
        }
        assert!(
            sizes.len() > 50,
            "60 seeds gave only {} shapes",
            sizes.len()
        );
    }
}
