//! The observation contract: what the learned policy reads, byte for byte.
//!
//! The trainer, the simulator and the onboard program all build observations through
//! these functions and nothing else. Any change to the layout below bumps
//! [`CONTRACT_VERSION`]; a model records the version it was trained on and the onboard
//! program refuses a model whose version differs.
//!
//! # Version 2
//!
//! **Grid tensor** `[10, G, G, G]`, f32, index order (channel, x, y, z), i.e. element
//! `(c, x, y, z)` is at `((c * G + x) * G + y) * G + z`:
//!
//! | channel | content |
//! |---|---|
//! | 0 | tri-state occupancy `clamp(100 * logodds, -1, 1)`: -1 observed free, 0 unknown, +1 occupied |
//! | 1, 2, 3 | voxel centre x, y, z normalised to [-1, 1] over the scene box: `(i + 0.5) / G * 2 - 1` |
//! | 4 .. 9 | face bits, 0.0 or 1.0, in the order +x, -x, +y, -y, +z, -z |
//!
//! **Pose vector** `M_t`, 6 f32: `[x, y, z, pitch, yaw, H]` with the position mapped to
//! [-1, 1] over the scene box (`2 * (p - min) / extent - 1`), `pitch / (pi / 2)`,
//! `yaw / pi`, and `H` mapped like z. One normalisation everywhere: training,
//! evaluation and flight.
//!
//! **Image** `[1, h, w]` f32 in [0, 1]: grayscale, as the contract's camera (the paper's,
//! 82 degrees square, at `w x h`) would have seen it: each pixel's ray sampled bilinearly
//! in the camera's image, 0 outside the camera's field of view; non-finite source pixels
//! read as 0. The paper's camera's image is resized at pixel centres.
//!
//! **Candidates** `[CANDIDATES, CANDIDATE_FEATURES]` f32: the flyable viewpoints the
//! policy's head scores (sampled by `planner::candidates`), one row each, padded with
//! zero rows (feature 0 = 0). Per row, see [`CandidateStats`] and [`write_candidate`]:
//!
//! | feature | content |
//! |---|---|
//! | 0 | 1.0 for a real candidate, 0.0 for padding |
//! | 1, 2, 3 | position, mapped to [-1, 1] over the scene box like the pose |
//! | 4, 5, 6 | look-at point, mapped the same way |
//! | 7 | distance from the current camera position / scene diagonal |
//! | 8 | unseen exposed faces the ray bundle reaches / rays |
//! | 9 | unknown voxels near the object the bundle reaches / rays |
//! | 10 | occupied voxels the bundle reaches (seen or not) / rays |
//! | 11 | mean range of the bundle's occupied hits / scene diagonal (0 without hits) |
//! | 12 | distance to the nearest earlier capture position / scene diagonal, at most 1 |
//! | 13 | angle between this view direction and that capture's, / pi |
//! | 14 | views taken / view budget |
//!
//! Version 1 had channel 0 = `sigmoid(logodds)` (free 0.4975 against unknown 0.5: the
//! network could not tell them apart), no candidates, and a position-action output.

use core::f32::consts::{FRAC_PI_2, PI};

use thiserror::Error;

use crate::camera::{CameraPose, ImageView, Intrinsics};
use crate::grid::VoxelGrid;
use crate::scene::{SceneBox, Vec3, voxels};

/// Version of the layout documented above.
pub const CONTRACT_VERSION: u32 = 2;
/// Channels of the grid tensor.
pub const GRID_CHANNELS: usize = 10;
/// Length of the pose vector.
pub const POSE_LEN: usize = 6;
/// Rows of the candidate tensor (real candidates first, then padding); the sampler
/// asserts that it fits `frontier`'s bound.
pub const CANDIDATES: usize = 96;
/// Features per candidate row.
pub const CANDIDATE_FEATURES: usize = 15;
/// Gain of the log-odds in channel 0: one carve (-0.01) already reads -1.
pub const TRISTATE_GAIN: f32 = 100.0;

/// ONNX metadata key: the observation contract version a model was trained on
/// ([`CONTRACT_VERSION`], as a decimal string). The exporter writes it, the onboard
/// loader refuses a model without it or with another version.
pub const KEY_CONTRACT_VERSION: &str = "hestia.contract_version";
/// ONNX metadata key: the grid resolution `G` a model reads.
pub const KEY_GRID_SIZE: &str = "hestia.grid_size";
/// ONNX metadata key: the side of the square image a model reads.
pub const KEY_IMAGE_SIZE: &str = "hestia.image_size";

/// ONNX input: the grid tensor, `[1, GRID_CHANNELS, G, G, G]`.
pub const INPUT_GRID: &str = "grid";
/// ONNX input: the image, `[1, 1, s, s]`.
pub const INPUT_IMAGE: &str = "image";
/// ONNX input: the pose vector, `[1, POSE_LEN]`.
pub const INPUT_POSE: &str = "pose";
/// ONNX input: the candidate rows, `[1, CANDIDATES, CANDIDATE_FEATURES]`.
pub const INPUT_CANDIDATES: &str = "candidates";
/// ONNX output: the look-at in [0, 1]^3, `[1, 3]`.
pub const OUTPUT_LOOK_AT: &str = "look_at";
/// ONNX output: one score per candidate row, `[1, CANDIDATES]`.
pub const OUTPUT_SCORES: &str = "scores";
/// A model's inputs, in the order they are fed.
pub const INPUTS: [&str; 4] = [INPUT_GRID, INPUT_IMAGE, INPUT_POSE, INPUT_CANDIDATES];
/// A model's outputs, in the order the plan returns them.
pub const OUTPUTS: [&str; 2] = [OUTPUT_LOOK_AT, OUTPUT_SCORES];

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
/// the maximum flyable height `h`, and the grayscale image `camera` took (`None`: a
/// platform without one; the policy sees black), as the contract's camera would have
/// seen it ([`write_camera_image`]). The trainer, the simulator and the onboard program
/// all call this, so the three cannot drift apart.
pub fn write_observation<const G: usize>(
    grid: &VoxelGrid<G>,
    pose: &CameraPose,
    h: f32,
    camera: &Intrinsics,
    gray: Option<ImageView<'_>>,
    out: ObservationBuffers<'_>,
) -> Result<(), ObservationError> {
    write_grid_tensor(grid, out.grid)?;
    write_pose_vector(grid.scene(), pose, h, out.pose);
    match gray {
        Some(g) => write_camera_image(camera, &g, out.image, out.image_width, out.image_height),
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
        out[flat] = (TRISTATE_GAIN * grid.logodds(v)).clamp(-1.0, 1.0);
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

/// What the planner measured of one candidate viewpoint, before normalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateStats {
    /// Camera position of the candidate.
    pub position: Vec3,
    /// Its look-at point.
    pub look_at: Vec3,
    /// The current camera position.
    pub current: Vec3,
    /// Rays in the estimating bundle (> 0).
    pub rays: u32,
    /// Unseen exposed faces the bundle reaches.
    pub faces: u32,
    /// Unknown voxels near the object the bundle reaches.
    pub unknown: u32,
    /// Occupied voxels the bundle reaches.
    pub occupied: u32,
    /// Sum of the ranges of the bundle's occupied hits (m).
    pub range_sum: f32,
    /// Distance to the nearest earlier capture position (m; infinite without one).
    pub nearest_view: f32,
    /// Angle between this view direction and the nearest capture's (rad).
    pub nearest_angle: f32,
    /// Views taken so far.
    pub views_taken: usize,
    /// Views in the mission.
    pub budget: usize,
}

/// Writes one candidate row (see the module doc's table).
pub fn write_candidate(scene: &SceneBox, c: &CandidateStats, out: &mut [f32; CANDIDATE_FEATURES]) {
    let norm =
        |v: f32, ax: usize| 2.0 * (v - scene.min[ax]) / (scene.max[ax] - scene.min[ax]) - 1.0;
    let diag = scene.extent().norm().max(f32::EPSILON);
    let rays = c.rays.max(1) as f32;
    let range = if c.occupied > 0 {
        c.range_sum / c.occupied as f32 / diag
    } else {
        0.0
    };
    *out = [
        1.0,
        norm(c.position.x, 0),
        norm(c.position.y, 1),
        norm(c.position.z, 2),
        norm(c.look_at.x, 0),
        norm(c.look_at.y, 1),
        norm(c.look_at.z, 2),
        (c.position - c.current).norm() / diag,
        c.faces as f32 / rays,
        c.unknown as f32 / rays,
        c.occupied as f32 / rays,
        range,
        (c.nearest_view / diag).min(1.0),
        c.nearest_angle / PI,
        c.views_taken as f32 / c.budget.max(1) as f32,
    ];
}

/// The contract's camera for a policy image of `width x height`: the paper's, 82 degrees
/// square, whatever camera took the picture.
pub fn contract_camera(width: usize, height: usize) -> Intrinsics {
    Intrinsics::default().scaled(width as u32, height as u32)
}

/// Writes `gray`, taken by `camera`, into `dst` (`[1, dst_h, dst_w]`) as the contract's
/// camera ([`contract_camera`]) would have seen it: each pixel's ray sampled bilinearly in
/// the source, 0 (no return) where it falls outside the camera's field of view, values
/// clamped to [0, 1]. A camera with the contract's field of view is resized by
/// [`write_image`], bit for bit.
pub fn write_camera_image(
    camera: &Intrinsics,
    gray: &ImageView<'_>,
    dst: &mut [f32],
    dst_w: usize,
    dst_h: usize,
) -> Result<(), ObservationError> {
    let (src_w, src_h) = (gray.width, gray.height);
    if src_w == 0 || src_h == 0 || dst_w == 0 || dst_h == 0 {
        return Err(ObservationError::EmptyImage);
    }
    // The camera as it took this image (an image smaller than the intrinsics' is scaled).
    let k = camera.scaled(src_w as u32, src_h as u32);
    let pinhole = |k: &Intrinsics| (k.fx, k.fy, k.cx, k.cy);
    if pinhole(&k) == pinhole(&contract_camera(src_w, src_h)) {
        return write_image(gray.data, src_w, src_h, dst, dst_w, dst_h);
    }
    check_len(src_w * src_h, gray.data.len())?;
    check_len(dst_w * dst_h, dst.len())?;
    let c = contract_camera(dst_w, dst_h);
    // Source pixel coordinates (pixel centres at whole numbers) of a contract pixel's ray.
    let along =
        |i: usize, cc: f32, cf: f32, kc: f32, kf: f32| kf * ((i as f32 + 0.5 - cc) / cf) + kc - 0.5;
    let inside = |f: f32, n: usize| (-0.5..=n as f32 - 0.5).contains(&f);
    for y in 0..dst_h {
        let fy = along(y, c.cy, c.fy, k.cy, k.fy);
        for x in 0..dst_w {
            let fx = along(x, c.cx, c.fx, k.cx, k.fx);
            dst[y * dst_w + x] = if inside(fx, src_w) && inside(fy, src_h) {
                bilinear(gray.data, src_w, src_h, fx, fy)
            } else {
                0.0
            };
        }
    }
    Ok(())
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
    let sx = src_w as f32 / dst_w as f32;
    let sy = src_h as f32 / dst_h as f32;
    for y in 0..dst_h {
        let fy = (y as f32 + 0.5) * sy - 0.5;
        for x in 0..dst_w {
            let fx = (x as f32 + 0.5) * sx - 0.5;
            dst[y * dst_w + x] = bilinear(src, src_w, src_h, fx, fy);
        }
    }
    Ok(())
}

/// `src` (`w x h`, row-major) sampled bilinearly at pixel coordinates `(fx, fy)` (pixel
/// centres at whole numbers; clamped to the image), its values clamped to [0, 1] and
/// non-finite ones read as 0.
fn bilinear(src: &[f32], w: usize, h: usize, fx: f32, fy: f32) -> f32 {
    let px = |x: usize, y: usize| {
        let v = src[y * w + x];
        if v.is_finite() {
            v.clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    let fx = fx.clamp(0.0, (w - 1) as f32);
    let fy = fy.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (fx as usize, fy as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (wx, wy) = (fx - x0 as f32, fy - y0 as f32);
    let top = px(x0, y0) * (1.0 - wx) + px(x1, y0) * wx;
    let bot = px(x0, y1) * (1.0 - wx) + px(x1, y1) * wx;
    top * (1.0 - wy) + bot * wy
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Face, LOGODDS_HIT};

    #[test]
    fn grid_layout_is_channel_x_y_z() {
        let mut g = VoxelGrid::<4>::new(SceneBox::default());
        g.set([1, 2, 3], LOGODDS_HIT, Face::PosY.bit() | Face::NegZ.bit());
        g.set([0, 0, 1], crate::grid::LOGODDS_FREE, 0);
        let mut out = [0.0f32; grid_tensor_len::<4>()];
        write_grid_tensor(&g, &mut out).unwrap();
        let at = |c: usize, x: usize, y: usize, z: usize| out[((c * 4 + x) * 4 + y) * 4 + z];
        assert_eq!(at(0, 0, 0, 0), 0.0, "unknown");
        assert_eq!(at(0, 0, 0, 1), -1.0, "free after one carve");
        assert_eq!(at(0, 1, 2, 3), 1.0, "occupied");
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

    /// The paper's camera, at any size, is resized as before, bit for bit.
    #[test]
    fn the_contract_camera_image_is_resized_as_before() {
        let src: [f32; 36] = core::array::from_fn(|i| (i * 7 % 11) as f32 / 10.0);
        let gray = ImageView {
            width: 6,
            height: 6,
            data: &src,
        };
        let k = Intrinsics::default().scaled(6, 6);
        for n in [6, 4, 9] {
            let (mut a, mut b) = ([0.0f32; 81], [0.0f32; 81]);
            write_image(&src, 6, 6, &mut a[..n * n], n, n).unwrap();
            write_camera_image(&k, &gray, &mut b[..n * n], n, n).unwrap();
            assert_eq!(a, b, "{n}");
        }
    }

    /// A camera wider and flatter than the contract's (a D435's 90 x 59 degrees): what the
    /// contract sees above and below its field of view is no return, the rest is the
    /// camera's image where the rays point.
    #[test]
    fn another_camera_is_resampled_through_the_contracts_rays() {
        let k = Intrinsics {
            width: 212,
            height: 120,
            fx: 106.0,
            fy: 106.0,
            cx: 106.0,
            cy: 60.0,
            ..Intrinsics::default()
        };
        // Brightness is the ray's slope right: u = cx + fx * slope.
        let src: heapless::Vec<f32, { 212 * 120 }> = (0..212 * 120)
            .map(|i| ((i % 212) as f32 + 0.5 - 106.0) / 106.0 * 0.5 + 0.5)
            .collect();
        let gray = ImageView {
            width: 212,
            height: 120,
            data: &src,
        };
        let mut dst = [0.0f32; 30 * 30];
        write_camera_image(&k, &gray, &mut dst, 30, 30).unwrap();
        let c = contract_camera(30, 30);
        for y in 0..30 {
            let slope_y = (y as f32 + 0.5 - c.cy) / c.fy;
            for x in 0..30 {
                let slope_x = (x as f32 + 0.5 - c.cx) / c.fx;
                let v = dst[y * 30 + x];
                if slope_y.abs() > 60.0 / 106.0 {
                    assert_eq!(v, 0.0, "({x}, {y}) is outside the camera's view");
                } else if slope_y.abs() < 58.0 / 106.0 {
                    assert!((v - (slope_x * 0.5 + 0.5)).abs() < 2e-3, "({x}, {y}): {v}");
                }
            }
        }
        assert!(
            dst.iter().filter(|&&v| v == 0.0).count() >= 2 * 30,
            "rows cut"
        );
    }
}
