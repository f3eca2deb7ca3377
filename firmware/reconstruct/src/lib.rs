//! What a scan gives its user: from depth frames at known poses, a point cloud
//! ([`cloud`], downsampled on a voxel grid), a mesh ([`tsdf`], a truncated signed distance
//! field in sparse blocks, meshed by [`mesh`]'s surface nets), both as binary PLY
//! ([`ply`]), and (feature `dataset`) a COLMAP text model and a nerfstudio
//! `transforms.json` with the images and depth maps beside them ([`dataset`]).
//!
//! # Conventions (each tool flips axes its own way; a sign error silently ruins the result)
//!
//! - **World**: the scene frame, ENU metres (x east, y north, z up), as every pose in a
//!   recording.
//! - **Our camera** (`hestia_core::camera`): optical frame x right, y down, z forward;
//!   pixel `(u, v)` (column, row from the top-left) has its centre at `(u + 0.5, v + 0.5)`,
//!   so the ray through it is `((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1)`. Depth is
//!   z-depth (along the optical axis, not along the ray), metres; 0 or non-finite is no
//!   return. [`conventions::world_from_camera`] is the rotation with columns right, down,
//!   forward (`CameraFrame::rotation`) and the camera's position.
//! - **COLMAP** (`cameras.txt`, `images.txt`): the same optical axes and the same pixel
//!   centres (COLMAP puts the top-left pixel's centre at (0.5, 0.5)), so a PINHOLE camera's
//!   `fx fy cx cy` are ours unchanged. `images.txt` holds world-to-camera:
//!   `R_cw = R_wc^T`, `t_cw = -R_cw C` as a unit quaternion `QW QX QY QZ` (Hamilton,
//!   `QW >= 0`) and `TX TY TZ`; the camera centre is `-R_cw^T t_cw`.
//! - **nerfstudio** (`transforms.json`): `transform_matrix` is camera-to-world with OpenGL
//!   camera axes (x right, y up, z back: the camera looks along -z), so its columns are
//!   `right, -down, -forward, C`. Its rays start at pixel centres (`+ 0.5`) too, so `cx`,
//!   `cy` are ours. Depth maps are 16-bit PNG z-depth in millimetres
//!   (`depth_unit_scale_factor` 0.001; 0 is no return), which is how nerfstudio's depth
//!   losses read them.
//! - **Open3D**: our optical axes; the extrinsic is world-to-camera. Its TSDF integration
//!   (`VoxelBlockGrid`) looks a voxel up in pixel `floor(fx x / z + cx)` as ours does, so
//!   `cx`, `cy` are ours there; its depth-to-point-cloud puts pixel centres on integers,
//!   so use `cx - 0.5`, `cy - 0.5` there.

#![warn(missing_docs)]

pub mod cloud;
pub mod conventions;
#[cfg(feature = "dataset")]
pub mod dataset;
mod hash;
pub mod mesh;
#[cfg(feature = "dataset")]
pub mod picture;
pub mod ply;
#[doc(hidden)]
pub mod synthetic;
pub mod tsdf;

use hestia_core::{CameraFrame, Intrinsics, Vec3};
use thiserror::Error;

pub use cloud::{Cloud, CloudParams, Point};
pub use mesh::Mesh;
pub use tsdf::{Tsdf, TsdfParams};

/// Why a view was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ViewError {
    /// The intrinsics are invalid.
    #[error("invalid intrinsics: {0}")]
    Intrinsics(#[from] hestia_core::camera::IntrinsicsError),
    /// The pose is not finite.
    #[error("the camera pose is not finite")]
    Pose,
    /// The images do not match the intrinsics' size.
    #[error("the frame has {depth} depths and {gray} intensities; the camera is {width}x{height}")]
    Size {
        /// Depth values.
        depth: usize,
        /// Gray values (0 is allowed: no image).
        gray: usize,
        /// The camera's width.
        width: u32,
        /// The camera's height.
        height: u32,
    },
}

/// One depth frame at its pose: what every part of the reconstruction reads.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Where the camera was, and how it was turned (roll included).
    pub pose: CameraFrame,
    /// The camera.
    pub k: Intrinsics,
    /// Row-major z-depths, metres.
    pub depth: &'a [f32],
    /// Row-major gray intensities (empty: none, then 128 is used).
    pub gray: &'a [u8],
}

impl<'a> View<'a> {
    /// A view, checked: valid intrinsics, a finite pose, images of the camera's size.
    pub fn new(
        pose: impl Into<CameraFrame>,
        k: Intrinsics,
        depth: &'a [f32],
        gray: &'a [u8],
    ) -> Result<Self, ViewError> {
        k.validate()?;
        let pose: CameraFrame = pose.into();
        if !pose.is_finite() {
            return Err(ViewError::Pose);
        }
        if depth.len() != k.pixels() || !(gray.is_empty() || gray.len() == k.pixels()) {
            return Err(ViewError::Size {
                depth: depth.len(),
                gray: gray.len(),
                width: k.width,
                height: k.height,
            });
        }
        Ok(Self {
            pose,
            k,
            depth,
            gray,
        })
    }

    /// The z-depth at `(u, v)` when it is a return in the camera's range.
    pub fn depth_at(&self, u: u32, v: u32) -> Option<f32> {
        if u >= self.k.width || v >= self.k.height {
            return None;
        }
        let d = self.depth[(v * self.k.width + u) as usize];
        (d.is_finite() && d >= self.k.min_range && d <= self.k.max_range).then_some(d)
    }

    /// The gray intensity at `(u, v)`.
    pub fn gray_at(&self, u: u32, v: u32) -> u8 {
        self.gray
            .get((v * self.k.width + u) as usize)
            .copied()
            .unwrap_or(128)
    }

    /// The world point pixel `(u, v)` sees, when it sees one.
    pub fn point(&self, u: u32, v: u32) -> Option<Vec3> {
        let d = self.depth_at(u, v)?;
        Some(self.pose.position + self.pose.rotation * (self.k.pixel_ray(u, v) * d))
    }
}

/// The peak resident memory of this process (Linux `VmHWM`), bytes; `None` elsewhere.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[cfg(test)]
mod tests;
