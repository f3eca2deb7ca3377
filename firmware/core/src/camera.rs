//! The pinhole depth camera and the camera pose convention.
//!
//! Optical frame: x right, y down, z forward. A pose is a position plus yaw and pitch
//! (no roll), with the reference's convention: yaw = atan2(dy, dx) toward the look-at
//! point, positive pitch looks down, pitch clamped to [-60, +90] degrees.

use core::f32::consts::{FRAC_PI_2, FRAC_PI_3};

use nalgebra::Matrix3;
use thiserror::Error;

use crate::scene::Vec3;

/// Lowest pitch (looking up 60 degrees).
pub const PITCH_MIN: f32 = -FRAC_PI_3;
/// Highest pitch (looking straight down).
pub const PITCH_MAX: f32 = FRAC_PI_2;

/// Why intrinsics were refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum IntrinsicsError {
    /// Width or height is zero.
    #[error("image size must be non-zero")]
    EmptyImage,
    /// A focal length is not finite and positive, or a principal point not finite.
    #[error("focal lengths must be finite and positive, principal point finite")]
    BadProjection,
    /// The valid depth range is not `0 < min < max`, finite.
    #[error("depth range must satisfy 0 < min < max (finite)")]
    BadRange,
}

/// Pinhole intrinsics and the valid z-depth range.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize, serde::Serialize),
    serde(deny_unknown_fields)
)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels (pixel `u` has its centre at `u + 0.5`).
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Nearest valid z-depth, metres.
    pub min_range: f32,
    /// Farthest valid z-depth, metres.
    pub max_range: f32,
}

impl Default for Intrinsics {
    /// The paper's camera: 300 x 300, fx = fy = 172.5, 82 degree field of view, 0.1 .. 60 m.
    fn default() -> Self {
        Self {
            width: 300,
            height: 300,
            fx: 172.5,
            fy: 172.5,
            cx: 150.0,
            cy: 150.0,
            min_range: 0.1,
            max_range: 60.0,
        }
    }
}

impl Intrinsics {
    /// Checks the values; every constructor from outside data goes through here.
    pub fn validate(&self) -> Result<(), IntrinsicsError> {
        if self.width == 0 || self.height == 0 {
            return Err(IntrinsicsError::EmptyImage);
        }
        let finite_pos = |v: f32| v.is_finite() && v > 0.0;
        if !(finite_pos(self.fx)
            && finite_pos(self.fy)
            && self.cx.is_finite()
            && self.cy.is_finite())
        {
            return Err(IntrinsicsError::BadProjection);
        }
        if !(finite_pos(self.min_range)
            && self.max_range.is_finite()
            && self.max_range > self.min_range)
        {
            return Err(IntrinsicsError::BadRange);
        }
        Ok(())
    }

    /// The same camera with the image scaled by `factor` (keeps the field of view).
    pub fn scaled(&self, width: u32, height: u32) -> Self {
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            ..*self
        }
    }

    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Direction through the centre of pixel `(u, v)` in the optical frame, with z = 1,
    /// so that `ray * depth` is the point at that z-depth.
    pub fn pixel_ray(&self, u: u32, v: u32) -> Vec3 {
        Vec3::new(
            (u as f32 + 0.5 - self.cx) / self.fx,
            (v as f32 + 0.5 - self.cy) / self.fy,
            1.0,
        )
    }

    /// Horizontal field of view, radians.
    pub fn hfov(&self) -> f32 {
        2.0 * libm::atanf(self.width as f32 * 0.5 / self.fx)
    }
}

/// A borrowed grayscale image, row-major, values in [0, 1].
#[derive(Debug, Clone, Copy)]
pub struct ImageView<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` values.
    pub data: &'a [f32],
}

/// Why a pose was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum PoseError {
    /// Position, yaw or pitch is NaN or infinite.
    #[error("camera pose is not finite")]
    NotFinite,
}

/// A 5-DoF camera pose: position (ENU, metres), yaw and pitch (radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Optical centre in the world frame.
    pub position: Vec3,
    /// Heading: 0 looks along +x (east), pi/2 along +y (north).
    pub yaw: f32,
    /// Positive looks down; kept in `[PITCH_MIN, PITCH_MAX]` by the constructors.
    pub pitch: f32,
}

impl CameraPose {
    /// A pose from explicit angles; pitch is clamped, non-finite values are refused.
    pub fn new(position: Vec3, yaw: f32, pitch: f32) -> Result<Self, PoseError> {
        if !(position.iter().all(|v| v.is_finite()) && yaw.is_finite() && pitch.is_finite()) {
            return Err(PoseError::NotFinite);
        }
        Ok(Self {
            position,
            yaw: wrap_angle(yaw),
            pitch: pitch.clamp(PITCH_MIN, PITCH_MAX),
        })
    }

    /// The pose at `position` that looks toward `target` (the reference's rule).
    pub fn look_at(position: Vec3, target: Vec3) -> Result<Self, PoseError> {
        let (yaw, pitch) = yaw_pitch_towards(&position, &target);
        Self::new(position, yaw, pitch)
    }

    /// Unit viewing direction (optical z) in the world frame.
    pub fn forward(&self) -> Vec3 {
        let (sy, cy) = libm::sincosf(self.yaw);
        let (sp, cp) = libm::sincosf(self.pitch);
        Vec3::new(cp * cy, cp * sy, -sp)
    }

    /// Rotation from the optical frame to the world frame: columns right, down, forward.
    pub fn rotation(&self) -> Matrix3<f32> {
        let (sy, cy) = libm::sincosf(self.yaw);
        let forward = self.forward();
        let right = Vec3::new(sy, -cy, 0.0);
        let down = forward.cross(&right);
        Matrix3::from_columns(&[right, down, forward])
    }
}

/// A full camera pose: the optical centre and the rotation from the optical frame to the
/// world. What depth is fused at: a camera fixed to a banking vehicle rolls, which the
/// planners' 5-DoF [`CameraPose`] (the viewpoint they choose) cannot say.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraFrame {
    /// Optical centre in the world frame.
    pub position: Vec3,
    /// Optical frame to world: columns image right, image down, forward.
    pub rotation: Matrix3<f32>,
}

impl CameraFrame {
    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.position
            .iter()
            .chain(self.rotation.iter())
            .all(|v| v.is_finite())
    }

    /// The 5-DoF pose closest to it: the same centre, looking the same way (roll dropped;
    /// pitch clamped as [`CameraPose::new`] does).
    pub fn view(&self) -> Result<CameraPose, PoseError> {
        let f = self.rotation.column(2);
        let yaw = libm::atan2f(f.y, f.x);
        let pitch = -libm::atan2f(f.z, libm::hypotf(f.x, f.y));
        CameraPose::new(self.position, yaw, pitch)
    }
}

impl From<&CameraPose> for CameraFrame {
    fn from(p: &CameraPose) -> Self {
        Self {
            position: p.position,
            rotation: p.rotation(),
        }
    }
}

impl From<&CameraFrame> for CameraFrame {
    fn from(f: &CameraFrame) -> Self {
        *f
    }
}

/// Yaw and (clamped) pitch that look from `from` toward `to`, as the reference computes
/// them: `yaw = atan2(dy, dx)`, `pitch = -atan2(dz, hypot(dx, dy))`.
pub fn yaw_pitch_towards(from: &Vec3, to: &Vec3) -> (f32, f32) {
    // The reference's 1e-6 keeps atan2 defined when the points coincide.
    let d = to - from + Vec3::repeat(1e-6);
    let yaw = libm::atan2f(d.y, d.x);
    let pitch = -libm::atan2f(d.z, libm::hypotf(d.x, d.y));
    (yaw, pitch.clamp(PITCH_MIN, PITCH_MAX))
}

/// An ENU yaw (from east, counter-clockwise) as a NED yaw (from north, clockwise), or back:
/// `pi/2 - yaw`, wrapped to `(-pi, pi]` (the reflection is its own inverse).
pub fn yaw_enu_ned(yaw: f32) -> f32 {
    wrap_angle(core::f32::consts::FRAC_PI_2 - yaw)
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(a: f32) -> f32 {
    let two_pi = 2.0 * core::f32::consts::PI;
    let mut w = libm::fmodf(a + core::f32::consts::PI, two_pi);
    if w < 0.0 {
        w += two_pi;
    }
    let w = w - core::f32::consts::PI;
    if w <= -core::f32::consts::PI {
        w + two_pi
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_intrinsics_match_paper() {
        let k = Intrinsics::default();
        k.validate().unwrap();
        assert!((k.hfov().to_degrees() - 82.0).abs() < 0.1);
    }

    #[test]
    fn rotation_is_orthonormal_and_right_handed() {
        let p = CameraPose::new(Vec3::zeros(), 0.7, 0.4).unwrap();
        let r = p.rotation();
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-5);
        assert!((r.determinant() - 1.0).abs() < 1e-5);
        // Yaw 0, pitch 0: looks east, image right is south, image down is world down.
        let p0 = CameraPose::new(Vec3::zeros(), 0.0, 0.0).unwrap();
        assert!((p0.forward() - Vec3::x()).norm() < 1e-6);
        assert!((p0.rotation().column(0) - (-Vec3::y())).norm() < 1e-6);
        assert!((p0.rotation().column(1) - (-Vec3::z())).norm() < 1e-6);
    }

    #[test]
    fn a_frame_from_a_pose_views_as_that_pose() {
        for (yaw, pitch) in [(0.0, 0.0), (0.7, 0.4), (-2.9, -0.8), (1.0, 1.3)] {
            let p = CameraPose::new(Vec3::new(1.0, -2.0, 3.0), yaw, pitch).unwrap();
            let v = CameraFrame::from(&p).view().unwrap();
            assert_eq!(v.position, p.position);
            assert!((v.yaw - p.yaw).abs() < 1e-5 && (v.pitch - p.pitch).abs() < 1e-5);
        }
    }

    #[test]
    fn positive_pitch_looks_down() {
        let p = CameraPose::look_at(Vec3::new(0.0, 0.0, 10.0), Vec3::new(5.0, 0.0, 0.0)).unwrap();
        assert!(p.pitch > 0.0);
        assert!(p.forward().z < 0.0);
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0f32, -3.2, 0.0, 3.2, 7.0, core::f32::consts::PI] {
            let w = wrap_angle(a);
            assert!(w > -core::f32::consts::PI - 1e-6 && w <= core::f32::consts::PI + 1e-6);
            assert!((libm::sinf(w) - libm::sinf(a)).abs() < 1e-4);
        }
    }
}
