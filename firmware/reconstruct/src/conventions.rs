//! A pose in each tool's convention (see the crate's documentation): ours
//! (camera-to-world, optical axes), COLMAP's (world-to-camera quaternion and
//! translation) and nerfstudio's (camera-to-world, OpenGL axes). Computed in f64 from the
//! pose's own rotation, so every export agrees with what fusion used.

use hestia_core::CameraFrame;

/// A rigid transform `x -> r x + t` (row-major `r`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Rotation, row-major.
    pub r: [[f64; 3]; 3],
    /// Translation.
    pub t: [f64; 3],
}

impl Rigid {
    /// The transform applied to `p`.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [0, 1, 2].map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + self.t[i])
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Self {
        let r = [0, 1, 2].map(|i| [0, 1, 2].map(|j| self.r[j][i]));
        let t =
            [0, 1, 2].map(|i| -(r[i][0] * self.t[0] + r[i][1] * self.t[1] + r[i][2] * self.t[2]));
        Self { r, t }
    }
}

/// Camera (optical: x right, y down, z forward) to world: columns right, down, forward;
/// the translation is the camera's position.
pub fn world_from_camera(pose: &CameraFrame) -> Rigid {
    let m = pose.rotation;
    Rigid {
        r: [0, 1, 2].map(|i| [0, 1, 2].map(|j| f64::from(m[(i, j)]))),
        t: [pose.position.x, pose.position.y, pose.position.z].map(f64::from),
    }
}

/// World to camera, as COLMAP's `images.txt` holds it: the unit quaternion
/// `[qw, qx, qy, qz]` (`qw >= 0`) of `R_cw` and `t_cw = -R_cw C`.
pub fn colmap_pose(pose: &CameraFrame) -> ([f64; 4], [f64; 3]) {
    let cw = world_from_camera(pose).inverse();
    (quaternion(&cw.r), cw.t)
}

/// nerfstudio's `transform_matrix`: camera-to-world with OpenGL camera axes (x right,
/// y up, z back), row-major 4x4.
pub fn nerfstudio_transform(pose: &CameraFrame) -> [[f64; 4]; 4] {
    let wc = world_from_camera(pose);
    // OpenGL's y and z are the optical frame's negated: negate those columns.
    let sign = [1.0, -1.0, -1.0];
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().take(3).enumerate() {
        for j in 0..3 {
            row[j] = wc.r[i][j] * sign[j];
        }
        row[3] = wc.t[i];
    }
    m[3][3] = 1.0;
    m
}

/// The unit quaternion `[w, x, y, z]` of a rotation matrix (Shepperd's method), `w >= 0`.
pub fn quaternion(r: &[[f64; 3]; 3]) -> [f64; 4] {
    let trace = r[0][0] + r[1][1] + r[2][2];
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (r[2][1] - r[1][2]) / s,
            (r[0][2] - r[2][0]) / s,
            (r[1][0] - r[0][1]) / s,
        ]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
        [
            (r[2][1] - r[1][2]) / s,
            0.25 * s,
            (r[0][1] + r[1][0]) / s,
            (r[0][2] + r[2][0]) / s,
        ]
    } else if r[1][1] > r[2][2] {
        let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
        [
            (r[0][2] - r[2][0]) / s,
            (r[0][1] + r[1][0]) / s,
            0.25 * s,
            (r[1][2] + r[2][1]) / s,
        ]
    } else {
        let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
        [
            (r[1][0] - r[0][1]) / s,
            (r[0][2] + r[2][0]) / s,
            (r[1][2] + r[2][1]) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// The rotation matrix of a unit quaternion `[w, x, y, z]`.
pub fn rotation_of(q: [f64; 4]) -> [[f64; 3]; 3] {
    let [w, x, y, z] = q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use hestia_core::{CameraPose, Vec3};

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    }

    /// A known pose worked by hand: at (1, 2, 3) looking east (yaw 0, pitch 0), the image's
    /// right is south (-y), its down is world down, forward is east.
    #[test]
    fn colmap_pose_of_a_known_pose() {
        let pose = CameraPose::new(Vec3::new(1.0, 2.0, 3.0), 0.0, 0.0).unwrap();
        let (q, t) = colmap_pose(&CameraFrame::from(&pose));
        let r = rotation_of(q);
        // R_cw's rows are the camera axes in the world: right, down, forward.
        assert!(close(r[0], [0.0, -1.0, 0.0], 1e-6));
        assert!(close(r[1], [0.0, 0.0, -1.0], 1e-6));
        assert!(close(r[2], [1.0, 0.0, 0.0], 1e-6));
        // t = -R C: the world origin in camera coordinates.
        assert!(close(t, [2.0, 3.0, -1.0], 1e-6));
        // A point 5 m ahead is on the optical axis at z = 5.
        let ahead = Rigid { r, t }.apply([6.0, 2.0, 3.0]);
        assert!(close(ahead, [0.0, 0.0, 5.0], 1e-6));
    }

    #[test]
    fn colmap_centre_and_direction_round_trip() {
        let pose = CameraPose::new(Vec3::new(-4.0, 7.5, 5.0), 2.3, 0.6).unwrap();
        let (q, t) = colmap_pose(&CameraFrame::from(&pose));
        let cw = Rigid {
            r: rotation_of(q),
            t,
        };
        let wc = cw.inverse();
        assert!(close(wc.t, [-4.0, 7.5, 5.0], 1e-5));
        let f = pose.forward();
        let dir = [wc.r[0][2], wc.r[1][2], wc.r[2][2]];
        assert!(close(dir, [f.x, f.y, f.z].map(f64::from), 1e-6));
    }

    #[test]
    fn nerfstudio_camera_looks_down_minus_z_with_y_up() {
        // Pitched straight down: forward is -z (world), image up (-down) is... the
        // camera's heading, east at yaw 0.
        let pose =
            CameraPose::new(Vec3::new(0.0, 0.0, 10.0), 0.0, core::f32::consts::FRAC_PI_2).unwrap();
        let m = nerfstudio_transform(&CameraFrame::from(&pose));
        let col = |j: usize| [m[0][j], m[1][j], m[2][j]];
        // -z of the camera is forward: world down.
        assert!(close(col(2), [0.0, 0.0, 1.0], 1e-6));
        assert!(close(col(1), [1.0, 0.0, 0.0], 1e-6));
        assert!(close(col(0), [0.0, -1.0, 0.0], 1e-6));
        assert!(close(col(3), [0.0, 0.0, 10.0], 1e-6));
    }
}
