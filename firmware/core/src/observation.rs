//! The observation contract: what the learned policy reads, byte for byte.
//!
//! The trainer, the simulator and the onboard program all build observations through
//! these functions and nothing else. Any change to the layout below bumps
//! [`CONTRACT_VERSION`]; a model records the version it was trained on and the onboard
//! program refuses a model whose version differs.
//!
//! # Version 1
//!
//! **Grid tensor** `[10, G, G, G]`, f32, index order (channel, x, y, z), i.e. element
//! `(c, x, y, z)` is at `((c * G + x) * G + y) * G + z`:
//!
//! | channel | content |
//! |---|---|
//! | 0 | occupancy probability `sigmoid(logodds)`; exactly 0.5 when unknown |
//! | 1, 2, 3 | voxel centre x, y, z normalised to [-1, 1] over the scene box: `(i + 0.5) / G * 2 - 1` |
//! | 4 .. 9 | face bits, 0.0 or 1.0, in the order +x, -x, +y, -y, +z, -z |
//!
//! **Pose vector** `M_t`, 6 f32: `[x, y, z, pitch, yaw, H]` with the position mapped to
//! [-1, 1] over the scene box (`2 * (p - min) / extent - 1`), `pitch / (pi / 2)`,
//! `yaw / pi`, and `H` mapped like z. One normalisation everywhere: training,
//! evaluation and flight.
//!
//! **Image** `[1, h, w]` f32 in [0, 1]: grayscale, resized from the camera image by
//! bilinear sampling at pixel centres; non-finite source pixels read as 0.

use core::f32::consts::{FRAC_PI_2, PI};

use thiserror::Error;

use crate::camera::CameraPose;
use crate::grid::VoxelGrid;
use crate::planner::ImageView;
use crate::scene::{SceneBox, voxels};

/// Version of the layout documented above.
pub const CONTRACT_VERSION: u32 = 1;
/// Channels of the grid tensor.
pub const GRID_CHANNELS: usize = 10;
/// Length of the pose vector.
pub const POSE_LEN: usize = 6;

/// Why an observation could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ObservationError {
    /// The caller's buffer has the wrong length.
    #[error("buffer holds {got} values, the contract needs {expected}")]
    BufferSize {
        /// Length needed.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// An image dimension is zero.
    #[error("image dimensions must be non-zero")]
    EmptyImage,
}

/// Number of f32 in the grid tensor for a `G`-grid.
pub const fn grid_tensor_len<const G: usize>() -> usize {
    GRID_CHANNELS * G * G * G
}

fn check_len(expected: usize, got: usize) -> Result<(), ObservationError> {
    if expected == got {
        Ok(())
    } else {
        Err(ObservationError::BufferSize { expected, got })
    }
}

/// Where one observation goes: the policy's three inputs, in the caller's memory.
#[derive(Debug)]
pub struct ObservationBuffers<'a> {
    /// Grid tensor, [`grid_tensor_len`] values.
    pub grid: &'a mut [f32],
    /// Pose vector `M_t`.
    pub pose: &'a mut [f32; POSE_LEN],
    /// Image, `image_width * image_height` values.
    pub image: &'a mut [f32],
    /// Image width the policy reads.
    pub image_width: usize,
    /// Image height the policy reads.
    pub image_height: usize,
}

/// Writes the whole observation of a planning state: the grid, the camera `pose` and
/// the maximum flyable height `h`, and the camera's grayscale image (`None`: a platform
/// without one; the policy sees black). The trainer, the simulator and the onboard
/// program all call this, so the three cannot drift apart.
pub fn write_observation<const G: usize>(
    grid: &VoxelGrid<G>,
    pose: &CameraPose,
    h: f32,
    gray: Option<ImageView<'_>>,
    out: ObservationBuffers<'_>,
) -> Result<(), ObservationError> {
    write_grid_tensor(grid, out.grid)?;
    write_pose_vector(grid.scene(), pose, h, out.pose);
    match gray {
        Some(g) => write_image(
            g.data,
            g.width,
            g.height,
            out.image,
            out.image_width,
            out.image_height,
        ),
        None => {
            check_len(out.image_width * out.image_height, out.image.len())?;
            out.image.fill(0.0);
            Ok(())
        }
    }
}

/// Writes the grid tensor of `grid` into `out` (length [`grid_tensor_len`]).
pub fn write_grid_tensor<const G: usize>(
    grid: &VoxelGrid<G>,
    out: &mut [f32],
) -> Result<(), ObservationError> {
    check_len(grid_tensor_len::<G>(), out.len())?;
    let n = G * G * G;
    let enc = |i: usize| (i as f32 + 0.5) / G as f32 * 2.0 - 1.0;
    for (flat, v) in voxels::<G>().enumerate() {
        out[flat] = grid.probability(v);
        out[n + flat] = enc(v[0]);
        out[2 * n + flat] = enc(v[1]);
        out[3 * n + flat] = enc(v[2]);
        let faces = grid.faces(v);
        for bit in 0..6 {
            out[(4 + bit) * n + flat] = f32::from((faces >> bit) & 1);
        }
    }
    Ok(())
}

/// Writes the pose vector `M_t` for a camera `pose` and maximum flyable height `h`.
pub fn write_pose_vector(scene: &SceneBox, pose: &CameraPose, h: f32, out: &mut [f32; POSE_LEN]) {
    let norm =
        |v: f32, ax: usize| 2.0 * (v - scene.min[ax]) / (scene.max[ax] - scene.min[ax]) - 1.0;
    *out = [
        norm(pose.position.x, 0),
        norm(pose.position.y, 1),
        norm(pose.position.z, 2),
        pose.pitch / FRAC_PI_2,
        pose.yaw / PI,
        norm(h, 2),
    ];
}

/// Resizes a row-major grayscale image (`src_w x src_h`, values nominally in [0, 1])
/// into `dst` (`[1, dst_h, dst_w]`) by bilinear sampling at pixel centres, clamping to
/// [0, 1]. Equal sizes copy (clamped).
pub fn write_image(
    src: &[f32],
    src_w: usize,
    src_h: usize,
    dst: &mut [f32],
    dst_w: usize,
    dst_h: usize,
) -> Result<(), ObservationError> {
    if src_w == 0 || src_h == 0 || dst_w == 0 || dst_h == 0 {
        return Err(ObservationError::EmptyImage);
    }
    check_len(src_w * src_h, src.len())?;
    check_len(dst_w * dst_h, dst.len())?;
    let px = |x: usize, y: usize| {
        let v = src[y * src_w + x];
        if v.is_finite() {
            v.clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    let sx = src_w as f32 / dst_w as f32;
    let sy = src_h as f32 / dst_h as f32;
    for y in 0..dst_h {
        let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (src_h - 1) as f32);
        let y0 = fy as usize;
        let y1 = (y0 + 1).min(src_h - 1);
        let wy = fy - y0 as f32;
        for x in 0..dst_w {
            let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (src_w - 1) as f32);
            let x0 = fx as usize;
            let x1 = (x0 + 1).min(src_w - 1);
            let wx = fx - x0 as f32;
            let top = px(x0, y0) * (1.0 - wx) + px(x1, y0) * wx;
            let bot = px(x0, y1) * (1.0 - wx) + px(x1, y1) * wx;
            dst[y * dst_w + x] = top * (1.0 - wy) + bot * wy;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec3;
    use crate::grid::{Face, LOGODDS_HIT};

    #[test]
    fn grid_layout_is_channel_x_y_z() {
        let mut g = VoxelGrid::<4>::new(SceneBox::default());
        g.set([1, 2, 3], LOGODDS_HIT, Face::PosY.bit() | Face::NegZ.bit());
        let mut out = [0.0f32; grid_tensor_len::<4>()];
        write_grid_tensor(&g, &mut out).unwrap();
        let at = |c: usize, x: usize, y: usize, z: usize| out[((c * 4 + x) * 4 + y) * 4 + z];
        assert_eq!(at(0, 0, 0, 0), 0.5);
        assert!((at(0, 1, 2, 3) - 0.731_058_6).abs() < 1e-6);
        assert_eq!(at(1, 1, 2, 3), -0.25);
        assert_eq!(at(2, 1, 2, 3), 0.25);
        assert_eq!(at(3, 1, 2, 3), 0.75);
        let faces: [f32; 6] = core::array::from_fn(|b| at(4 + b, 1, 2, 3));
        assert_eq!(faces, [0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        let mut short = [0.0f32; 10];
        assert!(write_grid_tensor(&g, &mut short).is_err());
    }

    #[test]
    fn pose_vector_normalisation() {
        let s = SceneBox::default();
        let pose = CameraPose::new(Vec3::new(0.0, -9.0, 6.0), PI / 2.0, FRAC_PI_2 / 2.0).unwrap();
        let mut m = [0.0; POSE_LEN];
        write_pose_vector(&s, &pose, 10.0, &mut m);
        let expect = [0.0, -0.9, -0.4, 0.5, 0.5, 0.0];
        for (a, b) in m.iter().zip(expect) {
            assert!((a - b).abs() < 1e-6, "{m:?}");
        }
    }

    #[test]
    fn image_resize_and_sanitise() {
        let src = [0.0, 1.0, f32::NAN, 2.0];
        let mut dst = [0.0f32; 4];
        write_image(&src, 2, 2, &mut dst, 2, 2).unwrap();
        assert_eq!(dst, [0.0, 1.0, 0.0, 1.0]);
        let mut one = [0.0f32; 1];
        write_image(&src, 2, 2, &mut one, 1, 1).unwrap();
        assert!((one[0] - 0.5).abs() < 1e-6);
    }
}
