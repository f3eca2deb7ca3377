//! The scene's ENU frame and the flight controller's local NED frame.
//!
//! The vehicle is NED-native, like a real autopilot; the scene (meshes, ground truth,
//! renderer, safe box) is ENU. `origin_ned` is where the scene origin lies in local NED,
//! the same number as the firmware config's `scene.origin_ned`.

use hestia_core::Vec3;

/// The mapping between scene ENU and local NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    /// Scene origin in local NED (metres).
    pub origin_ned: Vec3,
}

impl LocalFrame {
    /// Scene ENU point to local NED.
    pub fn enu_to_ned(&self, p: &Vec3) -> Vec3 {
        self.origin_ned + Vec3::new(p.y, p.x, -p.z)
    }

    /// Local NED point to scene ENU.
    pub fn ned_to_enu(&self, n: &Vec3) -> Vec3 {
        let d = n - self.origin_ned;
        Vec3::new(d.y, d.x, -d.z)
    }
}

/// ENU yaw (from east, counter-clockwise) to NED yaw (from north, clockwise); the map is
/// its own inverse.
pub use hestia_core::camera::yaw_enu_ned;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_axes() {
        let f = LocalFrame {
            origin_ned: Vec3::new(9.0, 0.0, 0.0),
        };
        let p = Vec3::new(1.0, 2.0, 3.0);
        assert_eq!(f.enu_to_ned(&p), Vec3::new(11.0, 1.0, -3.0));
        assert!((f.ned_to_enu(&f.enu_to_ned(&p)) - p).norm() < 1e-6);
        // Facing east in ENU (0) is yaw 90 degrees in NED; north is 0 in NED.
        assert!((yaw_enu_ned(0.0) - core::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!(yaw_enu_ned(core::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!((yaw_enu_ned(yaw_enu_ned(0.7)) - 0.7).abs() < 1e-6);
    }
}
