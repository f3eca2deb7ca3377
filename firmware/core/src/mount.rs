//! Where the camera sits on the vehicle and how it turns with it: the pose a frame is
//! fused at is the body's pose, times the mount, times the gimbal. The companion poses its
//! frames with it, and the simulator renders its camera with it.
//!
//! - `attitude = "gimbal"` (the default): a stabilised gimbal. The camera keeps no roll,
//!   turns with the vehicle's heading (plus the mount's yaw) and pitches as the gimbal
//!   reports (or a fixed pitch where none reports).
//! - `attitude = "body"`: the camera is fixed to the body, so it takes the body's whole
//!   attitude (roll, pitch and yaw from ATTITUDE) and the mount's own turn on top.
//!
//! Either way the lever arm (`offset_m`, body forward-right-down metres from the point the
//! autopilot reports) turns with the body's whole attitude: a camera 20 cm ahead of the
//! centre is 20 cm ahead of it wherever the vehicle points. A zero mount on a gimbal is the
//! 5-DoF pose bit for bit.

use nalgebra::{Matrix3, Rotation3};

use crate::camera::{CameraFrame, CameraPose, yaw_enu_ned};
use crate::scene::Vec3;

/// How the camera's orientation follows the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize),
    serde(rename_all = "lowercase")
)]
pub enum MountAttitude {
    /// A stabilised gimbal: no roll; heading from the body, pitch from the gimbal.
    #[default]
    Gimbal,
    /// Fixed to the body: the body's roll, pitch and yaw.
    Body,
}

/// The camera's mount, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    /// The optical centre from the autopilot's reported point, body FRD metres.
    pub offset_frd: Vec3,
    /// The camera's roll about its optical axis, radians (`body` only).
    pub roll: f32,
    /// The camera's pitch on the body, radians, positive down (`body` only; a gimbal's
    /// pitch is reported).
    pub pitch: f32,
    /// The camera's yaw from the body's heading, radians, positive to the right.
    pub yaw: f32,
    /// How the orientation follows the body.
    pub attitude: MountAttitude,
}

impl Default for Mount {
    fn default() -> Self {
        Self {
            offset_frd: Vec3::zeros(),
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
            attitude: MountAttitude::Gimbal,
        }
    }
}

/// A frame's pose both ways: the full frame it is fused at, and the 5-DoF view the
/// planners and the recording's pose stream read (the same pose, roll dropped).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Posed {
    /// What fusion uses.
    pub frame: CameraFrame,
    /// What the planners use.
    pub view: CameraPose,
}

impl From<&CameraPose> for Posed {
    /// A 5-DoF pose as a zero mount on a gimbal gives it.
    fn from(view: &CameraPose) -> Self {
        Self {
            frame: CameraFrame::from(view),
            view: *view,
        }
    }
}

/// The body's attitude as ATTITUDE reports it (roll and pitch of the FRD body, radians),
/// its heading in the scene's ENU convention (counter-clockwise from east, as the
/// telemetry keeps it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyAttitude {
    /// Roll, right side down positive.
    pub roll: f32,
    /// Pitch, nose up positive.
    pub pitch: f32,
    /// Heading, ENU yaw.
    pub yaw_enu: f32,
}

impl BodyAttitude {
    /// FRD body to ENU world.
    fn to_enu(self) -> Matrix3<f32> {
        let yaw_ned = yaw_enu_ned(self.yaw_enu);
        enu_from_ned() * frd_to_ned(self.roll, self.pitch, yaw_ned)
    }
}

/// NED to ENU (swap north and east, flip down).
fn enu_from_ned() -> Matrix3<f32> {
    Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
}

/// The aerospace Z-Y-X rotation from body FRD to NED.
fn frd_to_ned(roll: f32, pitch: f32, yaw: f32) -> Matrix3<f32> {
    Rotation3::from_euler_angles(roll, pitch, yaw).into_inner()
}

/// The optical frame (right, down, forward) of a camera looking along body forward.
fn optical_in_frd() -> Matrix3<f32> {
    Matrix3::from_columns(&[Vec3::y(), Vec3::z(), Vec3::x()])
}

impl Mount {
    /// The pose of a camera on this mount, on a body at `body_enu` (scene ENU, the point
    /// the autopilot reports) with attitude `att`; `gimbal_pitch` is the camera's pitch
    /// (radians, positive down) a gimbal reports or a fixed pitch gives (`gimbal` only).
    /// `None` for a value that is not finite.
    pub fn pose(&self, body_enu: Vec3, att: &BodyAttitude, gimbal_pitch: f32) -> Option<Posed> {
        let body = att.to_enu();
        // No lever arm, no use for the body's roll and pitch (a gimbal's frame does not
        // depend on them, even when they are not finite).
        let position = if self.offset_frd == Vec3::zeros() {
            body_enu
        } else {
            body_enu + body * self.offset_frd
        };
        match self.attitude {
            // The heading turned by the mount's yaw (to the right: clockwise, so down in
            // the ENU yaw); no roll, the gimbal's pitch.
            MountAttitude::Gimbal => {
                let view = CameraPose::new(position, att.yaw_enu - self.yaw, gimbal_pitch).ok()?;
                Some(Posed {
                    frame: CameraFrame::from(&view),
                    view,
                })
            }
            MountAttitude::Body => {
                // The mount's turn on the body: yaw right, then pitch down, then roll.
                let mount = frd_to_ned(self.roll, -self.pitch, self.yaw);
                let frame = CameraFrame {
                    position,
                    rotation: body * mount * optical_in_frd(),
                };
                let view = frame.is_finite().then(|| frame.view().ok()).flatten()?;
                Some(Posed { frame, view })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Matrix3<f32>, b: &Matrix3<f32>) -> bool {
        (a - b).norm() < 1e-5
    }

    #[test]
    fn a_zero_mount_on_a_gimbal_is_the_five_dof_pose_exactly() {
        let att = BodyAttitude {
            roll: 0.2,
            pitch: -0.1,
            yaw_enu: 0.7,
        };
        let at = Vec3::new(1.0, 2.0, 3.0);
        let f = Mount::default().pose(at, &att, 0.3).unwrap().frame;
        let pose = CameraPose::new(at, 0.7, 0.3).unwrap();
        assert_eq!(f, CameraFrame::from(&pose));
    }

    #[test]
    fn a_body_mount_on_a_level_body_is_the_pose_at_the_mount_pitch() {
        let mount = Mount {
            pitch: 0.4,
            attitude: MountAttitude::Body,
            ..Mount::default()
        };
        for yaw_enu in [0.0f32, 0.9, -2.5] {
            let att = BodyAttitude {
                yaw_enu,
                ..BodyAttitude::default()
            };
            let f = mount.pose(Vec3::zeros(), &att, 0.0).unwrap().frame;
            let pose = CameraPose::new(Vec3::zeros(), yaw_enu, 0.4).unwrap();
            assert!(close(&f.rotation, &pose.rotation()), "yaw {yaw_enu}");
        }
    }

    #[test]
    fn a_body_mount_rolls_and_pitches_with_the_body() {
        let mount = Mount {
            attitude: MountAttitude::Body,
            ..Mount::default()
        };
        // Heading north, rolled 90 degrees right side down: image right points down.
        let att = BodyAttitude {
            roll: core::f32::consts::FRAC_PI_2,
            yaw_enu: core::f32::consts::FRAC_PI_2,
            ..BodyAttitude::default()
        };
        let r = mount.pose(Vec3::zeros(), &att, 0.0).unwrap().frame.rotation;
        assert!((r.column(2) - Vec3::y()).norm() < 1e-5, "still looks north");
        assert!(
            (r.column(0) - (-Vec3::z())).norm() < 1e-5,
            "image right is down"
        );
        // Nose up 30 degrees: it looks 30 degrees up (pitch -30 in the camera's sense).
        let att = BodyAttitude {
            pitch: 30f32.to_radians(),
            ..BodyAttitude::default()
        };
        let view = mount
            .pose(Vec3::zeros(), &att, 0.0)
            .unwrap()
            .frame
            .view()
            .unwrap();
        assert!(
            (view.pitch - (-30f32).to_radians()).abs() < 1e-5,
            "{view:?}"
        );
    }

    #[test]
    fn the_lever_arm_turns_with_the_body() {
        let mount = Mount {
            offset_frd: Vec3::new(0.2, 0.0, 0.1),
            ..Mount::default()
        };
        // Heading east (ENU yaw 0): 20 cm ahead is 20 cm east, 10 cm down is down.
        let att = BodyAttitude::default();
        let p = mount
            .pose(Vec3::new(0.0, 0.0, 5.0), &att, 0.0)
            .unwrap()
            .frame
            .position;
        assert!((p - Vec3::new(0.2, 0.0, 4.9)).norm() < 1e-5, "{p:?}");
    }
}
