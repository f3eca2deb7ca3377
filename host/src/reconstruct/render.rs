//! `hestia reconstruct --png`: the mesh from three sides (south, east, above) by a small
//! orthographic z-buffer rasteriser, framed on the object (what stands above the ground),
//! lit from over the viewer's shoulder; faces seen from behind are tinted red, so a hole
//! or an inside-out patch shows. With `--truth-mesh`, the same pictures of the ground
//! truth beside them (`compare-*.png`).

use std::path::Path;

use anyhow::Result;
use hestia_reconstruct::Mesh;
use hestia_reconstruct::picture::{PngFormat, write_png};

/// Pixels along each picture's edge.
const SIZE: usize = 640;

/// A side the mesh is seen from: the world axes across and up the picture, and the one
/// toward the viewer (with its sign).
struct Side {
    name: &'static str,
    across: (usize, f32),
    up: (usize, f32),
    toward: (usize, f32),
}

const SIDES: [Side; 3] = [
    // From the south, looking north: east is right, up is up.
    Side {
        name: "south",
        across: (0, 1.0),
        up: (2, 1.0),
        toward: (1, -1.0),
    },
    // From the east, looking west: north is right.
    Side {
        name: "east",
        across: (1, 1.0),
        up: (2, 1.0),
        toward: (0, 1.0),
    },
    // From above: east right, north up.
    Side {
        name: "top",
        across: (0, 1.0),
        up: (1, 1.0),
        toward: (2, 1.0),
    },
];

/// The box the pictures frame: the vertices a little above the lowest (the object on its
/// ground), else all of them.
fn frame(mesh: &Mesh) -> ([f32; 3], [f32; 3]) {
    let floor = mesh
        .vertices
        .iter()
        .map(|v| v[2])
        .fold(f32::INFINITY, f32::min);
    let bounds = |keep: &dyn Fn(&[f32; 3]) -> bool| {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in mesh.vertices.iter().filter(|v| keep(v)) {
            for i in 0..3 {
                lo[i] = lo[i].min(v[i]);
                hi[i] = hi[i].max(v[i]);
            }
        }
        (lo, hi)
    };
    let (mut lo, hi) = bounds(&|v| v[2] > floor + 0.1);
    if !lo[0].is_finite() {
        return bounds(&|_| true);
    }
    lo[2] = floor;
    (lo, hi)
}

/// One side's picture, RGB.
fn draw(mesh: &Mesh, side: &Side, (lo, hi): ([f32; 3], [f32; 3])) -> Vec<u8> {
    let mut rgb = vec![255u8; SIZE * SIZE * 3];
    let mut depth = vec![f32::NEG_INFINITY; SIZE * SIZE];
    let (a, sa) = side.across;
    let (b, sb) = side.up;
    let (c, sc) = side.toward;
    let span = (hi[a] - lo[a]).max(hi[b] - lo[b]).max(1e-3) * 1.2;
    let (ma, mb) = ((lo[a] + hi[a]) / 2.0, (lo[b] + hi[b]) / 2.0);
    let scale = SIZE as f32 / span;
    let to_px = |v: &[f32; 3]| {
        [
            (sa * (v[a] - ma)) * scale + SIZE as f32 / 2.0,
            SIZE as f32 / 2.0 - (sb * (v[b] - mb)) * scale,
            sc * v[c],
        ]
    };
    // Toward the viewer, raised and turned a little: the light over the shoulder.
    let mut light = [0.0f32; 3];
    light[c] = sc;
    light[b] += 0.6 * sb;
    light[a] += 0.3 * sa;
    let n = light.iter().map(|x| x * x).sum::<f32>().sqrt();
    let light = light.map(|x| x / n);
    for t in &mesh.triangles {
        let [p, q, r] = t.map(|i| mesh.vertices[i as usize]);
        let normal = cross(sub(q, p), sub(r, p));
        let len = dot(normal, normal).sqrt();
        if len == 0.0 {
            continue;
        }
        let facing = normal[c] * sc / len;
        let lit = 0.25 + 0.75 * (dot(normal, light) / len).abs();
        let colour = if facing >= 0.0 {
            [lit * 230.0, lit * 230.0, lit * 225.0]
        } else {
            [lit * 230.0, lit * 90.0, lit * 80.0]
        }
        .map(|x| x as u8);
        fill(
            &mut rgb,
            &mut depth,
            [to_px(&p), to_px(&q), to_px(&r)],
            colour,
        );
    }
    rgb
}

/// Fills one triangle (pixel coordinates, depth toward the viewer) where it is nearest.
fn fill(rgb: &mut [u8], depth: &mut [f32], v: [[f32; 3]; 3], colour: [u8; 3]) {
    let area =
        (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]);
    if area.abs() < 1e-9 {
        return;
    }
    let lo = |i: usize| {
        v.iter()
            .map(|p| p[i])
            .fold(f32::INFINITY, f32::min)
            .floor()
            .max(0.0) as usize
    };
    let hi = |i: usize| {
        v.iter()
            .map(|p| p[i])
            .fold(f32::NEG_INFINITY, f32::max)
            .ceil()
            .min(SIZE as f32 - 1.0)
    };
    let (x1, y1) = (hi(0), hi(1));
    if x1 < 0.0 || y1 < 0.0 {
        return;
    }
    for y in lo(1)..=y1 as usize {
        for x in lo(0)..=x1 as usize {
            let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
            let w: [f32; 3] = std::array::from_fn(|i| {
                let (p, q) = (v[(i + 1) % 3], v[(i + 2) % 3]);
                ((q[0] - p[0]) * (py - p[1]) - (px - p[0]) * (q[1] - p[1])) / area
            });
            if w.iter().any(|w| *w < 0.0) {
                continue;
            }
            let z = w[0] * v[0][2] + w[1] * v[1][2] + w[2] * v[2][2];
            let i = y * SIZE + x;
            if z > depth[i] {
                depth[i] = z;
                rgb[i * 3..i * 3 + 3].copy_from_slice(&colour);
            }
        }
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Writes `mesh-south.png`, `mesh-east.png` and `mesh-top.png` into `dir`.
pub fn write_views(mesh: &Mesh, dir: &Path) -> Result<()> {
    if mesh.triangles.is_empty() {
        return Ok(());
    }
    let f = frame(mesh);
    for side in &SIDES {
        let rgb = draw(mesh, side, f);
        let path = dir.join(format!("mesh-{}.png", side.name));
        write_png(&path, SIZE as u32, SIZE as u32, PngFormat::Rgb8, &rgb)?;
    }
    Ok(())
}

/// Writes `compare-south.png`, `compare-east.png` and `compare-top.png` into `dir`: the
/// reconstruction (left) beside the ground truth (right), each side framed alike on the
/// truth, so the two are at one scale.
pub fn write_comparison(mesh: &Mesh, truth: &Mesh, dir: &Path) -> Result<()> {
    if truth.triangles.is_empty() {
        return Ok(());
    }
    let f = frame(truth);
    for side in &SIDES {
        let (left, right) = (draw(mesh, side, f), draw(truth, side, f));
        let mut rgb = Vec::with_capacity(left.len() * 2);
        for (l, r) in left.chunks(SIZE * 3).zip(right.chunks(SIZE * 3)) {
            rgb.extend_from_slice(l);
            rgb.extend_from_slice(r);
        }
        let path = dir.join(format!("compare-{}.png", side.name));
        write_png(&path, 2 * SIZE as u32, SIZE as u32, PngFormat::Rgb8, &rgb)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box 2 m across and `h` tall on the ground, as a reconstruction mesh.
    fn cuboid(h: f32) -> Mesh {
        let m = hestia_sim::mesh::TriMesh::cuboid(
            hestia_core::Vec3::new(-1.0, -1.0, 0.0),
            hestia_core::Vec3::new(1.0, 1.0, h),
        );
        Mesh {
            vertices: m.vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
            triangles: m.triangles,
        }
    }

    #[test]
    fn the_comparison_puts_both_at_the_truth_s_scale() {
        let dir = tempfile::tempdir().unwrap();
        let (recon, truth) = (cuboid(1.0), cuboid(2.0));
        write_comparison(&recon, &truth, dir.path()).unwrap();
        for side in ["south", "east", "top"] {
            let bytes = std::fs::read(dir.path().join(format!("compare-{side}.png"))).unwrap();
            // The IHDR chunk's width and height, big-endian, after the 8-byte signature
            // and the chunk's length and type.
            let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
            assert_eq!((be(16), be(20)), (2 * SIZE as u32, SIZE as u32));
        }
        // From the south, framed on the 2 m truth: the half-height box covers half the
        // truth's drawn height, at one scale.
        let f = frame(&truth);
        let (left, right) = (draw(&recon, &SIDES[0], f), draw(&truth, &SIDES[0], f));
        let drawn = |rgb: &[u8]| {
            (0..SIZE)
                .filter(|y| {
                    let row = &rgb[y * SIZE * 3..(y + 1) * SIZE * 3];
                    row.chunks(3).any(|p| p != [255, 255, 255])
                })
                .count() as f32
        };
        let ratio = drawn(&left) / drawn(&right);
        assert!((ratio - 0.5).abs() < 0.02, "{ratio}");
        // Nothing to compare with: nothing written.
        let empty = tempfile::tempdir().unwrap();
        write_comparison(&recon, &Mesh::default(), empty.path()).unwrap();
        assert!(std::fs::read_dir(empty.path()).unwrap().next().is_none());
    }
}
