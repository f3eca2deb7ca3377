//! Fusing one depth image into the voxel-face grid.
//!
//! Each valid pixel is unprojected; free space is carved along the ray with an exact
//! voxel traversal from the camera to the hit voxel (hit voxel excluded); the hit voxel
//! is marked occupied and its faces seen from the camera are set (F_t = F_{t-1} OR f_t).
//! Each voxel changes at most once per frame: a voxel hit in this frame takes the hit
//! update only, one only crossed takes the free update once, however many rays cross it.

use thiserror::Error;

use crate::camera::{CameraPose, Intrinsics, IntrinsicsError};
use crate::dda::traverse_grid;
use crate::grid::{
    FLAG_FRAME_CARVED, FLAG_FRAME_HIT, FLAG_OBSERVED, LOGODDS_CLAMP, LOGODDS_FREE, LOGODDS_HIT,
    LOGODDS_OCCUPIED, VoxelGrid, faces_seen_from,
};
use crate::scene::{Vec3, grid_voxel};

/// A borrowed row-major z-depth image (metres).
#[derive(Debug, Clone, Copy)]
pub struct DepthImage<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height` z-depths, row by row.
    pub data: &'a [f32],
}

impl<'a> DepthImage<'a> {
    /// A full image of camera `k` (sizes are checked when it is fused).
    pub fn new(k: &Intrinsics, data: &'a [f32]) -> Self {
        Self {
            width: k.width,
            height: k.height,
            data,
        }
    }
}

/// Why a frame could not be fused. Nothing is written to the grid in that case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FusionError {
    /// The intrinsics are invalid.
    #[error("invalid intrinsics: {0}")]
    Intrinsics(#[from] IntrinsicsError),
    /// The image size does not match the intrinsics, or the buffer its size.
    #[error(
        "depth image is {width}x{height} with {len} values; intrinsics expect {expected_w}x{expected_h}"
    )]
    SizeMismatch {
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// Buffer length.
        len: usize,
        /// Intrinsics width.
        expected_w: u32,
        /// Intrinsics height.
        expected_h: u32,
    },
    /// The pixel stride is zero.
    #[error("pixel stride must be at least 1")]
    ZeroStride,
    /// The camera pose is not finite.
    #[error("camera pose is not finite")]
    BadPose,
}

/// What one fused frame did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FusionStats {
    /// Pixels visited (after the stride).
    pub pixels_visited: u32,
    /// Pixels whose depth was in range and used as a hit.
    pub hits: u32,
    /// Pixels beyond the maximum range, carved up to the maximum range.
    pub beyond_range: u32,
    /// Hits whose point fell outside the grid (carved, not marked).
    pub hits_outside_grid: u32,
    /// Rejected: NaN or infinite.
    pub rejected_non_finite: u32,
    /// Rejected: zero or negative.
    pub rejected_non_positive: u32,
    /// Rejected: closer than the minimum range.
    pub rejected_too_near: u32,
    /// Voxels that became occupied in this frame.
    pub voxels_newly_occupied: u32,
    /// Voxels observed for the first time in this frame.
    pub voxels_newly_observed: u32,
    /// Face bits set for the first time in this frame.
    pub faces_newly_seen: u32,
}

impl FusionStats {
    /// Pixels rejected for any reason (beyond-range pixels are used, not rejected).
    pub fn rejected(&self) -> u32 {
        self.rejected_non_finite + self.rejected_non_positive + self.rejected_too_near
    }
}

impl<const G: usize> VoxelGrid<G> {
    /// Fuses a depth image taken from `pose` with camera `k`, visiting every `stride`-th
    /// pixel in both directions. Bad pixels are counted, never fatal; a bad frame (size
    /// mismatch, bad pose) is refused whole.
    pub fn fuse_depth(
        &mut self,
        k: &Intrinsics,
        pose: &CameraPose,
        depth: &DepthImage<'_>,
        stride: u32,
    ) -> Result<FusionStats, FusionError> {
        k.validate()?;
        if depth.width != k.width || depth.height != k.height || depth.data.len() != k.pixels() {
            return Err(FusionError::SizeMismatch {
                width: depth.width,
                height: depth.height,
                len: depth.data.len(),
                expected_w: k.width,
                expected_h: k.height,
            });
        }
        if stride == 0 {
            return Err(FusionError::ZeroStride);
        }
        let cam = pose.position;
        if !(cam.iter().all(|v| v.is_finite()) && pose.yaw.is_finite() && pose.pitch.is_finite()) {
            return Err(FusionError::BadPose);
        }
        let rot = pose.rotation();
        let scene = *self.scene();
        let cam_grid = scene.to_grid::<G>(&cam);
        // Per frame, not per pixel: camera-frame offsets straight to grid units, and the
        // focal lengths inverted (divisions were a third of a ray's setup).
        let to_grid =
            nalgebra::Matrix3::from_diagonal(&scene.voxel_size::<G>().map(|s| 1.0 / s)) * rot;
        let (inv_fx, inv_fy) = (1.0 / k.fx, 1.0 / k.fy);
        let mut stats = FusionStats::default();
        // Marks are ORed, so the order rays are walked in does not matter.
        let flags = self.flags.as_flattened_mut().as_flattened_mut();

        for v in (0..k.height).step_by(stride as usize) {
            // `Intrinsics::pixel_ray`, by multiplication.
            let ray_y = (v as f32 + 0.5 - k.cy) * inv_fy;
            for u in (0..k.width).step_by(stride as usize) {
                stats.pixels_visited += 1;
                let d = depth.data[(v * k.width + u) as usize];
                let (range, is_hit) = if !d.is_finite() {
                    stats.rejected_non_finite += 1;
                    continue;
                } else if d <= 0.0 {
                    stats.rejected_non_positive += 1;
                    continue;
                } else if d < k.min_range {
                    stats.rejected_too_near += 1;
                    continue;
                } else if d > k.max_range {
                    stats.beyond_range += 1;
                    (k.max_range, false)
                } else {
                    stats.hits += 1;
                    (d, true)
                };
                let ray = Vec3::new((u as f32 + 0.5 - k.cx) * inv_fx, ray_y, 1.0);
                let end = cam_grid + to_grid * (ray * range);
                let hit_voxel = if is_hit { grid_voxel::<G>(&end) } else { None };
                if is_hit && hit_voxel.is_none() {
                    stats.hits_outside_grid += 1;
                }
                if let Some(h) = hit_voxel {
                    flags[(h[0] * G + h[1]) * G + h[2]] |= FLAG_FRAME_HIT;
                }
                // The walk marks the hit voxel carved too: a hit mark wins over a carve
                // in `apply_frame`, so the hit voxel is excluded without a test per step.
                traverse_grid::<G>(&cam_grid, &end).for_each_index(|i| {
                    flags[i] |= FLAG_FRAME_CARVED;
                });
            }
        }
        self.apply_frame(&cam, &mut stats);
        Ok(stats)
    }

    /// Applies the per-frame marks: one log-odds update per touched voxel, face bits for
    /// hit voxels. Clears the marks.
    fn apply_frame(&mut self, cam: &Vec3, stats: &mut FusionStats) {
        let scene = *self.scene();
        for v in crate::scene::voxels::<G>() {
            let [x, y, z] = v;
            let flags = self.flags[x][y][z];
            if flags & (FLAG_FRAME_CARVED | FLAG_FRAME_HIT) == 0 {
                continue;
            }
            let was_occupied = self.logodds[x][y][z] >= LOGODDS_OCCUPIED;
            if flags & FLAG_OBSERVED == 0 {
                stats.voxels_newly_observed += 1;
            }
            let delta = if flags & FLAG_FRAME_HIT != 0 {
                let seen = faces_seen_from(cam, &scene.voxel_centre::<G>(v));
                let old = self.faces[x][y][z];
                stats.faces_newly_seen += (seen & !old).count_ones();
                self.faces[x][y][z] = old | seen;
                LOGODDS_HIT
            } else {
                LOGODDS_FREE
            };
            let l = (self.logodds[x][y][z] + delta).clamp(-LOGODDS_CLAMP, LOGODDS_CLAMP);
            self.logodds[x][y][z] = l;
            if !was_occupied && l >= LOGODDS_OCCUPIED {
                stats.voxels_newly_occupied += 1;
            }
            self.flags[x][y][z] = (flags & !(FLAG_FRAME_CARVED | FLAG_FRAME_HIT)) | FLAG_OBSERVED;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::VoxelState;
    use crate::scene::SceneBox;

    fn flat(d: f32) -> [f32; 16] {
        [d; 16]
    }

    /// Fuses a 4 x 4 image (`data`, row-major) taken from `pose` with the tiny camera.
    fn fuse_tiny(
        g: &mut VoxelGrid<20>,
        pose: &CameraPose,
        data: &[f32],
    ) -> Result<FusionStats, FusionError> {
        let image = DepthImage {
            width: 4,
            height: 4,
            data,
        };
        g.fuse_depth(&tiny_camera(), pose, &image, 1)
    }

    fn tiny_camera() -> Intrinsics {
        Intrinsics {
            width: 4,
            height: 4,
            fx: 4.0,
            fy: 4.0,
            cx: 2.0,
            cy: 2.0,
            ..Intrinsics::default()
        }
    }

    #[test]
    fn wall_ahead_is_occupied_and_path_free() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        let pose = CameraPose::new(Vec3::new(-9.5, 0.0, 5.0), 0.0, 0.0).unwrap();
        let data = flat(5.0);
        let s = fuse_tiny(&mut g, &pose, &data).unwrap();
        assert_eq!(s.hits, 16);
        assert_eq!(g.state([5, 10, 5]), VoxelState::Occupied);
        assert_eq!(g.state([2, 10, 5]), VoxelState::Free);
        assert_eq!(g.state([8, 10, 5]), VoxelState::Unknown);
        assert_eq!(
            g.faces([5, 10, 5]) & crate::Face::NegX.bit(),
            crate::Face::NegX.bit()
        );
    }

    #[test]
    fn bad_pixels_are_counted_and_skipped() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        let pose = CameraPose::new(Vec3::new(0.0, 0.0, 5.0), 0.0, 0.0).unwrap();
        let mut data = flat(f32::NAN);
        data[1] = f32::INFINITY;
        data[2] = 0.0;
        data[3] = -1.0;
        data[4] = 0.05;
        data[5] = 1e9;
        let s = fuse_tiny(&mut g, &pose, &data).unwrap();
        assert_eq!(s.rejected_non_finite, 12);
        assert_eq!(s.rejected_non_positive, 2);
        assert_eq!(s.rejected_too_near, 1);
        assert_eq!(s.beyond_range, 1);
        assert_eq!(s.voxels_newly_occupied, 0);
    }

    #[test]
    fn wrong_size_is_refused_untouched() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        let pose = CameraPose::new(Vec3::new(0.0, 0.0, 5.0), 0.0, 0.0).unwrap();
        let data = [1.0f32; 15];
        let r = fuse_tiny(&mut g, &pose, &data);
        assert!(matches!(r, Err(FusionError::SizeMismatch { .. })));
        assert_eq!(g.count(|s| s != VoxelState::Unknown), 0);
    }
}
