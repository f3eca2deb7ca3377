//! Fusing one depth image into the voxel-face grid.
//!
//! Each valid pixel is unprojected; free space is carved along the ray with an exact
//! voxel traversal from the camera to the hit voxel (hit voxel excluded); the hit voxel
//! is marked occupied and its faces seen from the camera are set (F_t = F_{t-1} OR f_t).
//! Each voxel changes at most once per frame: a voxel hit in this frame takes the hit
//! update only, one only crossed takes the free update once, however many rays cross it.
//! A voxel carved whose whole box the frame saw in front of its depth is also marked *seen
//! clear* ([`footprint`]): routes fly only there, since rays passing beside an object
//! carve the voxels it only partly fills.

mod footprint;

use thiserror::Error;

use crate::camera::{CameraFrame, Intrinsics, IntrinsicsError};
use crate::dda::{Bundle, Origin, index_of};
use crate::grid::{
    FLAG_FRAME_CARVED, FLAG_FRAME_HIT, FLAG_OBSERVED, FLAG_SEEN_CLEAR, LOGODDS_CLAMP, LOGODDS_FREE,
    LOGODDS_HIT, LOGODDS_OCCUPIED, VoxelGrid, faces_seen_from,
};
use crate::scene::{Vec3, grid_voxel};
use footprint::Footprint;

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
    /// Voxels the rays walked through (DDA steps, the hit voxels included): the work of
    /// a frame's ray walks, what a slower CPU's fusion time scales with.
    pub voxel_steps: u32,
    /// Voxels seen clear for the first time since they were last hit (routes may now
    /// cross them).
    pub voxels_newly_clear: u32,
}

impl FusionStats {
    /// Pixels rejected for any reason (beyond-range pixels are used, not rejected).
    pub fn rejected(&self) -> u32 {
        self.rejected_non_finite + self.rejected_non_positive + self.rejected_too_near
    }
}

/// One frame's fusion in progress: [`VoxelGrid::begin_fusion`] checks the frame,
/// [`VoxelGrid::fuse_rows`] walks its rays a few image rows at a time, and
/// [`VoxelGrid::finish_fusion`] applies them. Rays only OR marks into the grid, so a
/// frame fused in slices gives the grid bit for bit a whole fusion gives: a flight loop
/// can fuse between its setpoints, and a replay in one call.
#[derive(Debug, Clone)]
pub struct DepthFusion {
    cam: Vec3,
    origin: Origin,
    to_grid: nalgebra::Matrix3<f32>,
    inv_fx: f32,
    inv_fy: f32,
    stride: u32,
    /// The next image row to walk.
    next_row: u32,
    width: u32,
    height: u32,
    footprint: Footprint,
    stats: FusionStats,
}

impl DepthFusion {
    /// Whether every row was walked.
    pub fn rows_done(&self) -> bool {
        self.next_row >= self.height
    }
}

impl<const G: usize> VoxelGrid<G> {
    /// Fuses a depth image taken from `pose` (a 5-DoF [`crate::CameraPose`] or a full
    /// [`CameraFrame`]) with camera `k`, visiting every `stride`-th pixel in both
    /// directions. Bad pixels are counted, never fatal; a bad frame (size mismatch, bad
    /// pose) is refused whole.
    pub fn fuse_depth(
        &mut self,
        k: &Intrinsics,
        pose: impl Into<CameraFrame>,
        depth: &DepthImage<'_>,
        stride: u32,
    ) -> Result<FusionStats, FusionError> {
        let mut f = self.begin_fusion(k, pose, depth, stride)?;
        self.fuse_rows(&mut f, k, depth, u32::MAX);
        Ok(self.finish_fusion(f))
    }

    /// Checks a frame and prepares its fusion (the grid is not touched yet).
    pub fn begin_fusion(
        &self,
        k: &Intrinsics,
        pose: impl Into<CameraFrame>,
        depth: &DepthImage<'_>,
        stride: u32,
    ) -> Result<DepthFusion, FusionError> {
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
        let pose: CameraFrame = pose.into();
        if !pose.is_finite() {
            return Err(FusionError::BadPose);
        }
        let (cam, rot) = (pose.position, pose.rotation);
        let scene = *self.scene();
        // Per frame, not per pixel: camera-frame offsets straight to grid units, and the
        // focal lengths inverted (divisions were a third of a ray's setup).
        Ok(DepthFusion {
            cam,
            origin: Origin::new::<G>(&scene.to_grid::<G>(&cam)),
            to_grid: nalgebra::Matrix3::from_diagonal(&scene.voxel_size::<G>().map(|s| 1.0 / s))
                * rot,
            inv_fx: 1.0 / k.fx,
            inv_fy: 1.0 / k.fy,
            stride,
            next_row: 0,
            width: k.width,
            height: k.height,
            footprint: Footprint::new(k, cam, &rot),
            stats: FusionStats::default(),
        })
    }

    /// Walks the rays of up to `max_rows` more of the fusion's sampled image rows;
    /// `true` once every row is walked. `k` and `depth` must be the ones it began with
    /// (a different size walks nothing more).
    pub fn fuse_rows(
        &mut self,
        f: &mut DepthFusion,
        k: &Intrinsics,
        depth: &DepthImage<'_>,
        max_rows: u32,
    ) -> bool {
        if (k.width, k.height) != (f.width, f.height) || depth.data.len() != k.pixels() {
            f.next_row = f.height;
            return true;
        }
        // Marks are ORed, so the order rays are walked in does not matter.
        let flags = self.flags.as_flattened_mut().as_flattened_mut();
        let stats = &mut f.stats;
        // The rays are walked in bundles; the last, part-filled one before returning.
        let mut walks = Bundle::<G>::default();
        let mut rows = 0;
        while f.next_row < k.height && rows < max_rows {
            let v = f.next_row;
            f.next_row = f.next_row.saturating_add(f.stride);
            rows += 1;
            // Every row's depths bound the footprints, the rows the stride skips too.
            for r in v..f.next_row.min(k.height) {
                let start = (r * k.width) as usize;
                f.footprint
                    .fold_row(r, &depth.data[start..start + k.width as usize], k);
            }
            // `Intrinsics::pixel_ray`, by multiplication.
            let ray_y = (v as f32 + 0.5 - k.cy) * f.inv_fy;
            for u in (0..k.width).step_by(f.stride as usize) {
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
                let ray = Vec3::new((u as f32 + 0.5 - k.cx) * f.inv_fx, ray_y, 1.0);
                let end = f.origin.point() + f.to_grid * (ray * range);
                let hit_voxel = if is_hit { grid_voxel::<G>(&end) } else { None };
                if is_hit && hit_voxel.is_none() {
                    stats.hits_outside_grid += 1;
                }
                if let Some(h) = hit_voxel {
                    flags[index_of::<G>(h)] |= FLAG_FRAME_HIT;
                }
                // The walk marks the hit voxel carved too: a hit mark wins over a carve
                // in `apply_frame`, so the hit voxel is excluded without a test per step.
                let steps = walks.push(f.origin.to::<G>(&end), flags, FLAG_FRAME_CARVED);
                stats.voxel_steps = stats.voxel_steps.saturating_add(steps);
            }
        }
        let steps = walks.flush(flags, FLAG_FRAME_CARVED);
        stats.voxel_steps = stats.voxel_steps.saturating_add(steps);
        f.rows_done()
    }

    /// Applies the rays walked so far (all of them, once [`Self::fuse_rows`] said so):
    /// one log-odds update per touched voxel, face bits for hit voxels.
    pub fn finish_fusion(&mut self, f: DepthFusion) -> FusionStats {
        let mut stats = f.stats;
        self.apply_frame(&f.cam, &f.footprint, &mut stats);
        stats
    }

    /// Drops a fusion begun and not finished: its marks are cleared, the grid is as
    /// before it began.
    pub fn cancel_fusion(&mut self, _f: DepthFusion) {
        for f in self.flags.as_flattened_mut().as_flattened_mut() {
            *f &= !(FLAG_FRAME_CARVED | FLAG_FRAME_HIT);
        }
    }

    /// Applies the per-frame marks: one log-odds update per touched voxel, face bits for
    /// hit voxels. Clears the marks.
    fn apply_frame(&mut self, cam: &Vec3, footprint: &Footprint, stats: &mut FusionStats) {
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
            let mut clear = flags & FLAG_SEEN_CLEAR;
            let delta = if flags & FLAG_FRAME_HIT != 0 {
                let seen = faces_seen_from(cam, &scene.voxel_centre::<G>(v));
                let old = self.faces[x][y][z];
                stats.faces_newly_seen += (seen & !old).count_ones();
                self.faces[x][y][z] = old | seen;
                clear = 0;
                LOGODDS_HIT
            } else {
                if clear == 0 && footprint.sees_clear(&scene.voxel_bounds::<G>(v)) {
                    clear = FLAG_SEEN_CLEAR;
                    stats.voxels_newly_clear += 1;
                }
                LOGODDS_FREE
            };
            let l = (self.logodds[x][y][z] + delta).clamp(-LOGODDS_CLAMP, LOGODDS_CLAMP);
            self.logodds[x][y][z] = l;
            if !was_occupied && l >= LOGODDS_OCCUPIED {
                stats.voxels_newly_occupied += 1;
            }
            self.flags[x][y][z] = (flags & !(FLAG_FRAME_CARVED | FLAG_FRAME_HIT | FLAG_SEEN_CLEAR))
                | FLAG_OBSERVED
                | clear;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::SceneBox;
    use crate::{CameraPose, VoxelState};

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
    fn a_rolled_frame_fuses_the_wall_where_it_is() {
        // A 16 x 16 camera at (-9.5, 0.5, 5.5) looking east; a wall 3 m away fills the
        // image's left half, the right half sees 8 m.
        let k = Intrinsics {
            width: 16,
            height: 16,
            fx: 16.0,
            fy: 16.0,
            cx: 8.0,
            cy: 8.0,
            ..Intrinsics::default()
        };
        let data: [f32; 256] = core::array::from_fn(|i| if i % 16 < 8 { 3.0 } else { 8.0 });
        let image = DepthImage::new(&k, &data);
        let at = Vec3::new(-9.5, 0.5, 5.5);
        let occupied_z = |g: &VoxelGrid<20>, x: usize| {
            (0..20)
                .filter(|&z| (0..20).any(|y| g.state([x, y, z]) == VoxelState::Occupied))
                .collect::<heapless::Vec<usize, 20>>()
        };
        // Unrolled, image left is north: the near wall spans the image's height, 1.5 m
        // either side of the camera's.
        let mut level = VoxelGrid::<20>::new(SceneBox::default());
        let pose = CameraPose::new(at, 0.0, 0.0).unwrap();
        level.fuse_depth(&k, &pose, &image, 1).unwrap();
        assert_eq!(occupied_z(&level, 3), [4, 5, 6]);
        // Rolled 90 degrees (image right points down, image down points north): image
        // left is up, so the near wall lies wholly above the camera.
        let rolled = CameraFrame {
            position: at,
            rotation: nalgebra::Matrix3::from_columns(&[-Vec3::z(), Vec3::y(), Vec3::x()]),
        };
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        g.fuse_depth(&k, rolled, &image, 1).unwrap();
        assert_eq!(occupied_z(&g, 3), [5, 6]);
        // And north-south it spans the image's height about y = 0.5.
        assert!((0..20).all(|y| {
            (0..20).all(|z| g.state([3, y, z]) != VoxelState::Occupied) || (9..=11).contains(&y)
        }));
        // A 5-DoF pose fuses bit for bit as the frame made from it.
        let mut same = VoxelGrid::<20>::new(SceneBox::default());
        same.fuse_depth(&k, CameraFrame::from(&pose), &image, 1)
            .unwrap();
        assert!(same == level);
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

    #[test]
    fn a_frame_fused_in_slices_is_bit_for_bit_a_whole_fusion() {
        let k = Intrinsics {
            width: 16,
            height: 12,
            fx: 12.0,
            fy: 12.0,
            cx: 8.0,
            cy: 6.0,
            ..Intrinsics::default()
        };
        let data: [f32; 192] = core::array::from_fn(|i| 3.0 + (i % 7) as f32 * 0.8);
        let image = DepthImage {
            width: 16,
            height: 12,
            data: &data,
        };
        let pose = CameraPose::new(Vec3::new(-8.0, 1.0, 4.0), 0.2, -0.1).unwrap();
        for stride in [1, 2, 5] {
            let mut whole = VoxelGrid::<20>::new(SceneBox::default());
            let a = whole.fuse_depth(&k, &pose, &image, stride).unwrap();
            let mut sliced = VoxelGrid::<20>::new(SceneBox::default());
            let mut f = sliced.begin_fusion(&k, &pose, &image, stride).unwrap();
            let mut calls = 0;
            while !sliced.fuse_rows(&mut f, &k, &image, 1) {
                calls += 1;
            }
            let b = sliced.finish_fusion(f);
            assert_eq!(a, b, "stride {stride}");
            assert!(whole == sliced, "stride {stride}");
            assert_eq!(calls + 1, 12u32.div_ceil(stride), "one row a call");
        }
    }

    #[test]
    fn a_cancelled_fusion_leaves_the_grid_as_it_was() {
        let mut g = VoxelGrid::<20>::new(SceneBox::default());
        let pose = CameraPose::new(Vec3::new(-9.5, 0.0, 5.0), 0.0, 0.0).unwrap();
        fuse_tiny(&mut g, &pose, &flat(5.0)).unwrap();
        let before = g.clone();
        let data = flat(7.0);
        let image = DepthImage {
            width: 4,
            height: 4,
            data: &data,
        };
        let mut f = g.begin_fusion(&tiny_camera(), &pose, &image, 1).unwrap();
        g.fuse_rows(&mut f, &tiny_camera(), &image, 2);
        g.cancel_fusion(f);
        assert!(g == before);
    }
}
