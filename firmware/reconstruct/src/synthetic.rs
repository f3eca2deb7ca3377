//! Analytic scenes for the tests and the benchmark: a sphere over the ground plane,
//! ray-traced exactly, seen from rings of poses.

use hestia_core::{CameraPose, Intrinsics, Vec3};

/// A ray-traced z-depth image of the sphere (centre `c`, radius `r`) and (`plane`) the
/// ground z = 0 over x, y in [-10, 10].
pub fn render(pose: &CameraPose, k: &Intrinsics, c: Vec3, r: f32, plane: bool) -> Vec<f32> {
    let rot = pose.rotation();
    let o = pose.position;
    let mut out = vec![0.0; k.pixels()];
    for v in 0..k.height {
        for u in 0..k.width {
            let ray = k.pixel_ray(u, v);
            let dir = rot * ray;
            // |o + t dir - c| = r, t the z-depth (ray has optical z = 1).
            let oc = o - c;
            let (a, b, cc) = (dir.dot(&dir), 2.0 * dir.dot(&oc), oc.dot(&oc) - r * r);
            let disc = b * b - 4.0 * a * cc;
            let mut t = f32::INFINITY;
            if disc >= 0.0 {
                let t0 = (-b - disc.sqrt()) / (2.0 * a);
                if t0 > 0.0 {
                    t = t0;
                }
            }
            // The ground as the simulator has it: the 20 m scene's floor.
            if plane && dir.z < 0.0 {
                let g = -o.z / dir.z;
                let p = o + dir * g;
                if p.x.abs() <= 10.0 && p.y.abs() <= 10.0 {
                    t = t.min(g);
                }
            }
            out[(v * k.width + u) as usize] = if t.is_finite() { t } else { 0.0 };
        }
    }
    out
}

/// `n` poses on a circle of `radius` at `height`, each looking at `at`.
pub fn ring(n: usize, radius: f32, height: f32, at: Vec3) -> Vec<CameraPose> {
    (0..n)
        .map(|i| {
            let a = i as f32 / n as f32 * core::f32::consts::TAU;
            let p = Vec3::new(radius * a.cos(), radius * a.sin(), height);
            CameraPose::look_at(p, at).unwrap()
        })
        .collect()
}
