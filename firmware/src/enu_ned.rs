//! The one place where the planner's frame meets the flight controller's.
//!
//! Planner / scene frame: ENU metres (x east, y north, z up), yaw from +x (east)
//! counter-clockwise, camera pitch positive looking down (the core's convention).
//! MAVLink frame: the flight controller's local NED frame (x north, y east, z down),
//! yaw from north clockwise, gimbal pitch positive looking up.
//!
//! The scene frame's origin sits at `origin_ned` in the local NED frame (the scene need
//! not start at the flight controller's EKF origin). Nothing else in the program converts
//! between the two: every conversion goes through [`LocalFrame`] or the functions here.

use hestia_core::Vec3;

/// The scene frame (ENU) placed in the flight controller's local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    /// NED position (metres) of the scene frame's origin.
    pub origin_ned: Vec3,
}

impl LocalFrame {
    /// A frame whose scene origin is at `origin_ned` (north, east, down).
    pub fn new(origin_ned: Vec3) -> Self {
        Self { origin_ned }
    }

    /// Scene ENU point -> local NED point.
    pub fn enu_to_ned(&self, p: &Vec3) -> Vec3 {
        let o = &self.origin_ned;
        Vec3::new(o.x + p.y, o.y + p.x, o.z - p.z)
    }

    /// Local NED point -> scene ENU point.
    pub fn ned_to_enu(&self, n: &Vec3) -> Vec3 {
        let o = &self.origin_ned;
        Vec3::new(n.y - o.y, n.x - o.x, o.z - n.z)
    }

    /// NED velocity -> ENU velocity (no offset for vectors).
    pub fn ned_vector_to_enu(v: &Vec3) -> Vec3 {
        Vec3::new(v.y, v.x, -v.z)
    }

    /// Altitude above the local NED origin of a scene height `z_enu`: what
    /// `MAV_CMD_NAV_TAKEOFF` takes (the origin is the launch point's ground).
    pub fn altitude_of(&self, z_enu: f32) -> f32 {
        -(self.origin_ned.z - z_enu)
    }
}

/// ENU yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise).
pub use hestia_core::camera::yaw_enu_ned as yaw_enu_to_ned;
/// NED yaw -> ENU yaw (the same reflection: it is its own inverse).
pub use hestia_core::camera::yaw_enu_ned as yaw_ned_to_enu;

/// Camera pitch (positive down) -> gimbal pitch for MAVLink (positive up).
pub fn camera_pitch_to_gimbal(pitch: f32) -> f32 {
    -pitch
}

/// Gimbal pitch from MAVLink (positive up) -> camera pitch (positive down).
pub fn gimbal_pitch_to_camera(pitch: f32) -> f32 {
    -pitch
}

/// Pitch (positive up, radians) of a MAVLink attitude quaternion `[w, x, y, z]`
/// (FRD body relative to a horizontal frame, as `GIMBAL_DEVICE_ATTITUDE_STATUS.q`).
/// `None` for a non-finite or zero quaternion.
pub fn quaternion_pitch(q: [f32; 4]) -> Option<f32> {
    let [w, x, y, z] = q;
    let n = (w * w + x * x + y * y + z * z).sqrt();
    if !n.is_finite() || n < 1e-6 {
        return None;
    }
    let (w, x, y, z) = (w / n, x / n, y / n, z / n);
    Some((2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin())
}

/// The quaternion `[w, x, y, z]` of a pure pitch (positive up): the inverse of
/// [`quaternion_pitch`], for tests and simulated gimbals.
pub fn pitch_quaternion(pitch: f32) -> [f32; 4] {
    let (s, c) = (pitch * 0.5).sin_cos();
    [c, 0.0, s, 0.0]
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::{FRAC_PI_2, PI};
    use hestia_core::camera::wrap_angle;

    fn close(a: f32, b: f32) -> bool {
        (wrap_angle(a - b)).abs() < 1e-5
    }

    #[test]
    fn positions_round_trip_with_origin() {
        let f = LocalFrame::new(Vec3::new(5.0, -3.0, 0.5));
        let p = Vec3::new(1.0, 2.0, 3.0);
        let n = f.enu_to_ned(&p);
        // East 1 -> NED y, north 2 -> NED x, up 3 -> NED z negative.
        assert_eq!(n, Vec3::new(7.0, -2.0, -2.5));
        assert!((f.ned_to_enu(&n) - p).norm() < 1e-6);
        assert_eq!(
            LocalFrame::ned_vector_to_enu(&Vec3::new(1.0, 2.0, 3.0)),
            Vec3::new(2.0, 1.0, -3.0)
        );
        assert!((f.altitude_of(3.0) - 2.5).abs() < 1e-6);
    }

    #[test]
    fn yaw_conversion_matches_headings() {
        // ENU yaw 0 looks east: NED heading 90 degrees.
        assert!(close(yaw_enu_to_ned(0.0), FRAC_PI_2));
        // ENU yaw 90 looks north: NED heading 0.
        assert!(close(yaw_enu_to_ned(FRAC_PI_2), 0.0));
        // ENU yaw 180 looks west: NED heading 270 = -90.
        assert!(close(yaw_enu_to_ned(PI), -FRAC_PI_2));
        // South.
        assert!(close(yaw_enu_to_ned(-FRAC_PI_2), PI));
        for a in [-3.0f32, -1.0, 0.0, 0.4, 2.9] {
            assert!(close(yaw_ned_to_enu(yaw_enu_to_ned(a)), a));
        }
    }

    #[test]
    fn yaw_agrees_with_position_conversion() {
        // A heading computed in ENU must point the same way after conversion.
        let f = LocalFrame::new(Vec3::zeros());
        let (from, to) = (Vec3::new(1.0, 1.0, 0.0), Vec3::new(4.0, -2.0, 0.0));
        let yaw_enu = (to.y - from.y).atan2(to.x - from.x);
        let (a, b) = (f.enu_to_ned(&from), f.enu_to_ned(&to));
        let yaw_ned = (b.y - a.y).atan2(b.x - a.x);
        assert!(close(yaw_enu_to_ned(yaw_enu), yaw_ned));
    }

    #[test]
    fn pitch_signs_and_quaternions() {
        assert_eq!(camera_pitch_to_gimbal(0.5), -0.5);
        assert_eq!(gimbal_pitch_to_camera(camera_pitch_to_gimbal(0.3)), 0.3);
        for p in [-1.2f32, -0.3, 0.0, 0.7] {
            assert!((quaternion_pitch(pitch_quaternion(p)).unwrap() - p).abs() < 1e-5);
        }
        assert_eq!(quaternion_pitch([0.0; 4]), None);
        assert_eq!(quaternion_pitch([f32::NAN, 0.0, 0.0, 0.0]), None);
    }
}
