//! Closed, outward-wound primitive solids for the procedural scenes, in z-up metres.

use std::f32::consts::{PI, TAU};

use hestia_core::Vec3;
use nalgebra::{Rotation3, Vector3};

use crate::mesh::TriMesh;

/// An axis-aligned box.
pub fn cuboid(min: Vec3, max: Vec3) -> TriMesh {
    TriMesh::cuboid(min, max)
}

/// A box given by its centre and full sizes.
pub fn centred_box(centre: Vec3, size: Vec3) -> TriMesh {
    TriMesh::cuboid(centre - size * 0.5, centre + size * 0.5)
}

/// A closed cylinder on the z axis: base centre `base`, `segments` sides.
pub fn cylinder(base: Vec3, radius: f32, height: f32, segments: usize) -> TriMesh {
    frustum(base, radius, radius, height, segments)
}

/// A closed frustum (a cone when `top_radius` is 0) on the z axis.
pub fn frustum(base: Vec3, radius: f32, top_radius: f32, height: f32, segments: usize) -> TriMesh {
    let n = segments.max(3);
    let ring = |r: f32, z: f32| {
        (0..n).map(move |i| {
            let a = TAU * i as f32 / n as f32;
            base + Vec3::new(r * a.cos(), r * a.sin(), z)
        })
    };
    let mut vertices: Vec<Vec3> = ring(radius, 0.0).collect();
    let cone = top_radius <= 0.0;
    if cone {
        vertices.push(base + Vec3::new(0.0, 0.0, height));
    } else {
        vertices.extend(ring(top_radius, height));
    }
    let bottom = vertices.len() as u32;
    vertices.push(base);
    let top = vertices.len() as u32;
    vertices.push(base + Vec3::new(0.0, 0.0, height));
    let n32 = n as u32;
    let mut triangles = Vec::new();
    for i in 0..n32 {
        let j = (i + 1) % n32;
        triangles.push([bottom, j, i]);
        if cone {
            triangles.push([i, j, n32]);
        } else {
            triangles.push([i, j, n32 + j]);
            triangles.push([i, n32 + j, n32 + i]);
            triangles.push([top, n32 + i, n32 + j]);
        }
    }
    TriMesh {
        vertices,
        triangles,
    }
}

/// A UV sphere scaled to an ellipsoid with semi-axes `radii`.
pub fn ellipsoid(centre: Vec3, radii: Vec3, segments: usize, rings: usize) -> TriMesh {
    let (n, rings) = (segments.max(3), rings.max(2));
    let mut vertices = vec![centre + Vec3::new(0.0, 0.0, radii.z)];
    for k in 1..rings {
        let phi = PI * k as f32 / rings as f32;
        for i in 0..n {
            let a = TAU * i as f32 / n as f32;
            let d = Vec3::new(phi.sin() * a.cos(), phi.sin() * a.sin(), phi.cos());
            vertices.push(centre + d.component_mul(&radii));
        }
    }
    let south = vertices.len() as u32;
    vertices.push(centre - Vec3::new(0.0, 0.0, radii.z));
    let n32 = n as u32;
    let at = |k: u32, i: u32| 1 + k * n32 + i % n32;
    let mut triangles = Vec::new();
    for i in 0..n32 {
        triangles.push([0, at(0, i), at(0, i + 1)]);
        for k in 0..rings as u32 - 2 {
            triangles.push([at(k, i), at(k + 1, i), at(k + 1, i + 1)]);
            triangles.push([at(k, i), at(k + 1, i + 1), at(k, i + 1)]);
        }
        let last = rings as u32 - 2;
        triangles.push([south, at(last, i + 1), at(last, i)]);
    }
    TriMesh {
        vertices,
        triangles,
    }
}

/// A sphere.
pub fn sphere(centre: Vec3, radius: f32, segments: usize, rings: usize) -> TriMesh {
    ellipsoid(centre, Vec3::repeat(radius), segments, rings)
}

/// A torus around the z axis through `centre`: ring radius `major`, tube radius `minor`.
pub fn torus(
    centre: Vec3,
    major: f32,
    minor: f32,
    segments: usize,
    tube_segments: usize,
) -> TriMesh {
    let (n, m) = (segments.max(3) as u32, tube_segments.max(3) as u32);
    let mut vertices = Vec::new();
    for i in 0..n {
        let a = TAU * i as f32 / n as f32;
        for j in 0..m {
            let b = TAU * j as f32 / m as f32;
            let r = major + minor * b.cos();
            vertices.push(centre + Vec3::new(r * a.cos(), r * a.sin(), minor * b.sin()));
        }
    }
    let at = |i: u32, j: u32| (i % n) * m + j % m;
    let mut triangles = Vec::new();
    for i in 0..n {
        for j in 0..m {
            triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    TriMesh {
        vertices,
        triangles,
    }
}

/// A closed gable-roof prism over the rectangle `[min, max]` (x, y) with its base at `z0`
/// and the ridge `height` above it, running along x when `ridge_along_x`, else along y.
/// The base is a downward face: where it overhangs the walls it is the soffit.
pub fn gable_roof(
    min: [f32; 2],
    max: [f32; 2],
    z0: f32,
    height: f32,
    ridge_along_x: bool,
) -> TriMesh {
    hip_roof_inset(min, max, z0, height, ridge_along_x, 0.0)
}

/// A closed hip roof (all four sides sloped) over `[min, max]`; the ridge runs along the
/// longer side, a square gives a pyramid.
pub fn hip_roof(min: [f32; 2], max: [f32; 2], z0: f32, height: f32) -> TriMesh {
    let along_x = max[0] - min[0] >= max[1] - min[1];
    let half_span = if along_x {
        max[1] - min[1]
    } else {
        max[0] - min[0]
    } * 0.5;
    hip_roof_inset(min, max, z0, height, along_x, half_span)
}

/// A roof whose ridge ends are set back `inset` from the gable ends (0: gable).
fn hip_roof_inset(
    min: [f32; 2],
    max: [f32; 2],
    z0: f32,
    height: f32,
    along_x: bool,
    inset: f32,
) -> TriMesh {
    // Built with the ridge along local x over [0, len] x [-w, w], then turned into place.
    let (len, w) = if along_x {
        (max[0] - min[0], (max[1] - min[1]) * 0.5)
    } else {
        (max[1] - min[1], (max[0] - min[0]) * 0.5)
    };
    let inset = inset.min(len * 0.5);
    let pyramid = len - 2.0 * inset <= 1e-4;
    let mut vertices = vec![
        Vec3::new(0.0, -w, 0.0),
        Vec3::new(len, -w, 0.0),
        Vec3::new(len, w, 0.0),
        Vec3::new(0.0, w, 0.0),
        Vec3::new(inset, 0.0, height),
        Vec3::new(len - inset, 0.0, height),
    ];
    let mut triangles = vec![[0, 2, 1], [0, 3, 2], [0, 4, 3], [1, 2, 5]];
    if pyramid {
        vertices.truncate(5);
        vertices[4].x = len * 0.5;
        triangles[3] = [1, 2, 4];
        triangles.extend([[0, 1, 4], [2, 3, 4]]);
    } else {
        triangles.extend([[0, 1, 5], [0, 5, 4], [2, 3, 4], [2, 4, 5]]);
    }
    let mut m = TriMesh {
        vertices,
        triangles,
    };
    if along_x {
        m.map_vertices(|v| v + Vec3::new(min[0], (min[1] + max[1]) * 0.5, z0));
    } else {
        // A quarter turn (x -> y) keeps the winding, then move into place.
        m.map_vertices(|v| Vec3::new(-v.y + (min[0] + max[0]) * 0.5, v.x + min[1], v.z + z0));
    }
    m
}

/// `mesh` rotated by `angle` about `axis` through the origin, then moved by `offset`.
pub fn transformed(mut mesh: TriMesh, axis: Vec3, angle: f32, offset: Vec3) -> TriMesh {
    let r = Rotation3::from_axis_angle(
        &nalgebra::Unit::new_normalize(Vector3::new(axis.x, axis.y, axis.z)),
        angle,
    );
    mesh.map_vertices(|v| r * v + offset);
    mesh
}

/// A bar of square section `thickness` from `a` to `b` (railings, struts).
pub fn bar(a: Vec3, b: Vec3, thickness: f32) -> TriMesh {
    let d = b - a;
    let len = d.norm();
    let local = cuboid(
        Vec3::new(-thickness * 0.5, -thickness * 0.5, 0.0),
        Vec3::new(thickness * 0.5, thickness * 0.5, len),
    );
    let z = Vec3::z();
    let axis = z.cross(&d);
    if axis.norm() <= 1e-6 * len {
        // Vertical: no rotation axis, only up or down.
        let flip = if d.z < 0.0 { PI } else { 0.0 };
        return transformed(local, Vec3::x(), flip, a);
    }
    let angle = (d.z / len).clamp(-1.0, 1.0).acos();
    transformed(local, axis, angle, a)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed and outward: the signed volume (divergence theorem) matches, and every edge
    /// is used once in each direction.
    fn volume(m: &TriMesh) -> f32 {
        (0..m.len())
            .map(|i| {
                let [a, b, c] = m.triangle(i);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    fn closed(m: &TriMesh) -> bool {
        let mut edges = std::collections::HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0i32) += 1;
            }
        }
        edges
            .iter()
            .all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1))
    }

    #[test]
    fn solids_are_closed_with_the_right_volume() {
        let o = Vec3::new(1.0, 2.0, 3.0);
        let cases: Vec<(TriMesh, f32, f32)> = vec![
            (cylinder(o, 1.0, 2.0, 64), TAU, 0.01),
            (frustum(o, 1.0, 0.0, 3.0, 64), PI, 0.01),
            (sphere(o, 1.0, 64, 32), 4.0 / 3.0 * PI, 0.02),
            (torus(o, 2.0, 0.5, 64, 32), 2.0 * PI * PI * 2.0 * 0.25, 0.02),
            (
                gable_roof([0.0, 0.0], [4.0, 2.0], 1.0, 1.0, true),
                4.0,
                1e-4,
            ),
            (
                gable_roof([0.0, 0.0], [4.0, 2.0], 1.0, 1.0, false),
                4.0,
                1e-4,
            ),
            (hip_roof([0.0, 0.0], [2.0, 2.0], 1.0, 3.0), 4.0, 1e-4),
            // a hip roof of length 4, width 2: the prism minus two end pyramids
            (
                hip_roof([0.0, 0.0], [4.0, 2.0], 0.0, 1.0),
                2.0 + 4.0 / 3.0,
                1e-4,
            ),
            (
                bar(o, o + Vec3::new(1.0, 1.0, 0.0), 0.1),
                0.01 * 2f32.sqrt(),
                1e-4,
            ),
        ];
        for (i, (m, v, tol)) in cases.iter().enumerate() {
            assert!(closed(m), "case {i} not closed");
            assert!(
                (volume(m) - v).abs() / v < *tol,
                "case {i}: volume {} vs {v}",
                volume(m)
            );
        }
        // The gable along y spans the rectangle, ridge centred on x.
        let (lo, hi) = gable_roof([0.0, 0.0], [4.0, 2.0], 1.0, 1.0, false)
            .bounds()
            .unwrap();
        assert_eq!(
            (lo, hi),
            (Vec3::new(0.0, 0.0, 1.0), Vec3::new(4.0, 2.0, 2.0))
        );
    }
}
