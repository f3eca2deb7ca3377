//! Which voxels a frame saw *wholly* free: the evidence a route needs.
//!
//! A ray carves every voxel it crosses, so a voxel that an object fills in part is carved
//! free by the rays that pass beside the object, and stays free when no ray hits the part
//! inside it (its surface faces away, or the object shadows itself). On the 1 m grid that
//! is a wing tip, a rail or a beam inside a "free" voxel: measured, a route flown through
//! such voxels came within 0.349 m of a wingnut's wing (body radius 0.35 m).
//!
//! A voxel is *seen clear* in a frame when its whole box lies at least `min_range` in front
//! of the camera and every pixel of its footprint (inside the image) saw farther than its
//! farthest corner: then every line of sight through it was empty, not just some. The part
//! of a voxel outside the image is judged as before, by the carve alone: the measured
//! failure is the shadow behind an object's edge, inside the image; a voxel wholly outside
//! the image was not carved by this frame at all.
//! The footprint is the bounding rectangle of the projected corners (the projection of a
//! box in front of the camera lies inside it), and its least depth is read from a fixed
//! grid of per-tile minima over all pixels, whatever the fusion's stride, so the test is
//! conservative twice: a tile partly outside the rectangle only lowers the minimum.
//! Pixels with no valid depth (non-finite, non-positive, nearer than `min_range`) count as
//! depth 0 (they saw nothing, so nothing behind them is clear); pixels beyond `max_range`
//! count as `max_range` (rays carve only that far).

use nalgebra::Matrix3;

use crate::camera::Intrinsics;
use crate::scene::{SceneBox, Vec3};

/// Tiles per image axis (at most): 64 x 64 minima, 16 kB, 5 x 5 pixels for the paper's
/// 300 x 300 camera, 14 x 8 for an 848 x 480 one.
pub const DEPTH_TILES: usize = 64;

/// The depth evidence one pixel gives (see the module's text).
fn evidence(d: f32, k: &Intrinsics) -> f32 {
    if d.is_finite() && d >= k.min_range {
        d.min(k.max_range)
    } else {
        0.0
    }
}

/// One frame's footprint test: the camera's view and the least depth of each tile.
#[derive(Debug, Clone)]
pub(crate) struct Footprint {
    cam: Vec3,
    /// World to optical frame.
    to_cam: Matrix3<f32>,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    min_range: f32,
    width: u32,
    height: u32,
    tile_w: u32,
    tile_h: u32,
    cols: u32,
    min: [f32; DEPTH_TILES * DEPTH_TILES],
}

impl Footprint {
    /// An empty footprint for camera `k` at `cam` with optical-to-world rotation `rot`
    /// (every tile at +inf until its rows are folded in).
    pub(crate) fn new(k: &Intrinsics, cam: Vec3, rot: &Matrix3<f32>) -> Self {
        let tile_w = k.width.div_ceil(DEPTH_TILES as u32).max(1);
        let tile_h = k.height.div_ceil(DEPTH_TILES as u32).max(1);
        Self {
            cam,
            to_cam: rot.transpose(),
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            min_range: k.min_range,
            width: k.width,
            height: k.height,
            tile_w,
            tile_h,
            cols: k.width.div_ceil(tile_w),
            min: [f32::INFINITY; DEPTH_TILES * DEPTH_TILES],
        }
    }

    /// Folds image row `v` (its `width` depths) into the tile minima.
    pub(crate) fn fold_row(&mut self, v: u32, row: &[f32], k: &Intrinsics) {
        let base = ((v / self.tile_h) * self.cols) as usize;
        for (c, chunk) in row.chunks(self.tile_w as usize).enumerate() {
            let m = chunk
                .iter()
                .fold(f32::INFINITY, |m, &d| m.min(evidence(d, k)));
            let t = &mut self.min[base + c];
            *t = t.min(m);
        }
    }

    /// Whether box `b` was seen clear: in range, and in front of every depth of its
    /// footprint inside the image.
    pub(crate) fn sees_clear(&self, b: &SceneBox) -> bool {
        let (mut lo_u, mut lo_v, mut hi_u, mut hi_v) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        let mut far = 0.0f32;
        for i in 0..8u8 {
            let corner = Vec3::new(
                if i & 1 == 0 { b.min.x } else { b.max.x },
                if i & 2 == 0 { b.min.y } else { b.max.y },
                if i & 4 == 0 { b.min.z } else { b.max.z },
            );
            let c = self.to_cam * (corner - self.cam);
            if c.z.is_nan() || c.z < self.min_range {
                return false;
            }
            let u = self.fx * c.x / c.z + self.cx;
            let v = self.fy * c.y / c.z + self.cy;
            lo_u = lo_u.min(u);
            hi_u = hi_u.max(u);
            lo_v = lo_v.min(v);
            hi_v = hi_v.max(v);
            far = far.max(c.z);
        }
        // Clipped to the image: what lies outside it this frame did not see, and is judged
        // by the carve alone, as before. Shadows inside the image are what this removes.
        let (w, h) = (self.width as f32, self.height as f32);
        // Finite: the pose is (fusion checks it) and every corner is in front.
        if hi_u < 0.0 || hi_v < 0.0 || lo_u >= w || lo_v >= h {
            return false;
        }
        let (lo_u, lo_v) = (lo_u.max(0.0), lo_v.max(0.0));
        let (hi_u, hi_v) = (hi_u.min(w - 1.0), hi_v.min(h - 1.0));
        let (c0, c1) = (lo_u as u32 / self.tile_w, hi_u as u32 / self.tile_w);
        let (r0, r1) = (lo_v as u32 / self.tile_h, hi_v as u32 / self.tile_h);
        (r0..=r1).all(|r| {
            let row = (r * self.cols) as usize;
            self.min[row + c0 as usize..=row + c1 as usize]
                .iter()
                .all(|&d| d > far)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraPose;

    /// A 64 x 64 camera, 90 degrees square.
    fn camera() -> Intrinsics {
        Intrinsics {
            width: 64,
            height: 64,
            fx: 32.0,
            fy: 32.0,
            cx: 32.0,
            cy: 32.0,
            ..Intrinsics::default()
        }
    }

    fn footprint(depth: impl Fn(u32, u32) -> f32) -> Footprint {
        let k = camera();
        // At the origin looking along +x: optical x is -y, optical y is -z.
        let pose = CameraPose::new(Vec3::zeros(), 0.0, 0.0).unwrap();
        let mut f = Footprint::new(&k, pose.position, &pose.rotation());
        for v in 0..k.height {
            let row: [f32; 64] = core::array::from_fn(|u| depth(u as u32, v));
            f.fold_row(v, &row, &k);
        }
        f
    }

    fn cube(x: f32, y: f32, z: f32) -> SceneBox {
        SceneBox::new(Vec3::new(x, y, z), Vec3::new(x + 1.0, y + 1.0, z + 1.0)).unwrap()
    }

    #[test]
    fn a_box_in_front_of_every_depth_of_its_footprint_is_seen_clear() {
        let f = footprint(|_, _| 10.0);
        assert!(f.sees_clear(&cube(3.0, -0.5, -0.5)));
        // Its far side at 10 m is not in front of a 10 m depth.
        assert!(!f.sees_clear(&cube(9.0, -0.5, -0.5)));
    }

    #[test]
    fn a_box_half_behind_an_edge_is_not_seen_clear() {
        // An object at 3 m filling the image's left half (u < 32 is +y).
        let f = footprint(|u, _| if u < 32 { 3.0 } else { 10.0 });
        assert!(!f.sees_clear(&cube(4.0, -0.5, -0.5)), "straddles the edge");
        assert!(f.sees_clear(&cube(4.0, -1.5, -0.5)), "wholly beside it");
        assert!(f.sees_clear(&cube(1.0, -0.5, -0.5)), "in front of it");
    }

    #[test]
    fn a_box_outside_the_image_behind_or_too_near_is_not_seen_clear() {
        let f = footprint(|u, _| if u < 4 { 2.0 } else { 50.0 });
        assert!(!f.sees_clear(&cube(3.0, 5.0, -0.5)), "beyond the left edge");
        assert!(
            f.sees_clear(&cube(2.5, -3.0, -0.5)),
            "across the right edge, clear inside"
        );
        assert!(
            !f.sees_clear(&cube(2.5, 2.0, -0.5)),
            "across the left edge, shadowed inside"
        );
        assert!(!f.sees_clear(&cube(-3.0, -0.5, -0.5)), "behind the camera");
        assert!(
            !f.sees_clear(&cube(0.05, -0.5, -0.5)),
            "nearer than min_range"
        );
    }

    #[test]
    fn pixels_without_depth_see_nothing_and_one_sample_is_enough_to_block() {
        for bad in [f32::NAN, 0.0, -1.0, 0.05] {
            let f = footprint(|u, v| if (u, v) == (33, 31) { bad } else { 10.0 });
            assert!(!f.sees_clear(&cube(3.0, -0.5, -0.5)), "{bad}");
            assert!(f.sees_clear(&cube(3.0, 0.5, -0.5)), "{bad} elsewhere");
        }
        // Beyond the range: carved only that far.
        let f = footprint(|_, _| 1e9);
        assert!(f.sees_clear(&cube(50.0, -0.5, -0.5)));
        assert!(!f.sees_clear(&cube(59.5, -0.5, -0.5)));
    }
}
