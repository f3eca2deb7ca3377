//! The gimbal as each profile commands it: a gimbal manager v2 that takes pitch from
//! anyone, one that takes it only from the station in primary control, or no manager
//! (`DO_MOUNT_CONTROL` only); and what can be asked of it (`MAV_CMD_REQUEST_MESSAGE`).

// MAV_CMD_DO_MOUNT_CONTROL (and its mount modes) are deprecated in the MAVLink spec, and
// still what ArduPilot before its gimbal manager takes.
#![allow(deprecated)]

use super::profile::GimbalControl;
use super::*;

impl Autopilot {
    /// A gimbal pitch request in MAVLink's convention (radians, positive up).
    pub fn on_gimbal_pitch(&mut self, mav_pitch: f32) {
        if self.cfg.fixed_mount.is_none() {
            self.gimbal.command(-mav_pitch);
        }
    }

    /// Whether a gimbal reports its attitude (none on a fixed mount).
    pub fn has_gimbal(&self) -> bool {
        self.cfg.fixed_mount.is_none()
    }

    /// Whether a gimbal manager runs here (and answers for its information).
    pub fn has_gimbal_manager(&self) -> bool {
        self.has_gimbal() && self.cfg.profile.gimbal() != GimbalControl::MountOnly
    }

    /// The station in primary control of the gimbal manager, if one claimed it.
    pub fn gimbal_primary(&self) -> Option<(u8, u8)> {
        self.gimbal_primary
    }

    /// The GIMBAL_MANAGER_SET_PITCHYAW message (MAVLink pitch, radians): only the open
    /// manager takes it (PX4 1.15 ignores it, ArduPilot 4.0 does not know it).
    pub fn on_gimbal_manager_message(&mut self, mav_pitch: f32) {
        if self.cfg.profile.gimbal() == GimbalControl::OpenManager && mav_pitch.is_finite() {
            self.on_gimbal_pitch(mav_pitch);
        }
    }

    /// The gimbal's commands from `from` (system, component); `None` for any other.
    pub(super) fn gimbal_command(
        &mut self,
        cmd: MavCmd,
        p: [f32; 7],
        from: (u8, u8),
    ) -> Option<MavResult> {
        use MavCmd::*;
        let control = self.cfg.profile.gimbal();
        Some(match (cmd, control) {
            (
                MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE | MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                GimbalControl::MountOnly,
            ) => MavResult::MAV_RESULT_UNSUPPORTED,
            (MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, _) => {
                // param1/2: the primary's ids; -1 leaves it, -2 the sender, -3 releases.
                self.gimbal_primary = match (p[0] as i32, p[1] as i32) {
                    (-1, _) => self.gimbal_primary,
                    (-2, _) => Some(from),
                    (-3, _) => None,
                    (s, c) => u8::try_from(s).ok().zip(u8::try_from(c).ok()),
                };
                MavResult::MAV_RESULT_ACCEPTED
            }
            (MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, _) if !p[0].is_finite() => {
                MavResult::MAV_RESULT_DENIED
            }
            (MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, GimbalControl::ClaimedManager)
                if self.gimbal_primary != Some(from) =>
            {
                self.say("GIMBAL_MANAGER_PITCHYAW denied, not in control");
                MavResult::MAV_RESULT_DENIED
            }
            (MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, _) => {
                self.on_gimbal_pitch(p[0].to_radians());
                MavResult::MAV_RESULT_ACCEPTED
            }
            (MAV_CMD_DO_MOUNT_CONTROL, GimbalControl::MountOnly) if p[0].is_finite() => {
                self.on_gimbal_pitch(p[0].to_radians());
                MavResult::MAV_RESULT_ACCEPTED
            }
            (MAV_CMD_DO_MOUNT_CONTROL, GimbalControl::MountOnly) => MavResult::MAV_RESULT_DENIED,
            (MAV_CMD_DO_MOUNT_CONTROL, _) => MavResult::MAV_RESULT_UNSUPPORTED,
            _ => return None,
        })
    }

    /// `MAV_CMD_REQUEST_MESSAGE` for message `id`: accepted when it can be sent
    /// (the link sends it with the answer).
    pub(super) fn on_request_message(&mut self, id: f32) -> MavResult {
        match id as u32 {
            242 | 49 | 148 => MavResult::MAV_RESULT_ACCEPTED,
            280 if self.has_gimbal_manager() => MavResult::MAV_RESULT_ACCEPTED,
            280 if self.cfg.profile == Profile::Ardupilot40Stock => {
                self.say("No ap_message for mavlink id (280)");
                MavResult::MAV_RESULT_FAILED
            }
            _ => MavResult::MAV_RESULT_FAILED,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::cfg;
    use super::*;

    fn ap(flavour: Flavour, profile: Profile) -> Autopilot {
        let mut c = cfg(flavour);
        c.profile = profile;
        Autopilot::new(c)
    }

    fn pitch_after(ap: &mut Autopilot) -> f32 {
        for i in 0..400 {
            ap.step(f64::from(i) * 0.01, 0.01);
        }
        ap.camera_pose_enu().2.to_degrees()
    }

    const US: (u8, u8) = (1, 191);

    #[test]
    fn px4_1_15_points_only_for_the_station_in_control() {
        use MavCmd::*;
        let mut a = ap(Flavour::Px4, Profile::Px4_1_15);
        a.on_gimbal_manager_message(-0.5);
        let pitch = [-30.0, 0.0, f32::NAN, f32::NAN, 0.0, 0.0, 0.0];
        assert_eq!(
            a.on_command_from(MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, pitch, US),
            MavResult::MAV_RESULT_DENIED
        );
        assert!(pitch_after(&mut a).abs() < 1e-3, "ignored until claimed");
        let claim = [1.0, 191.0, -1.0, -1.0, 0.0, 0.0, 0.0];
        assert_eq!(
            a.on_command_from(MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, claim, US),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(a.gimbal_primary(), Some(US));
        assert_eq!(
            a.on_command_from(MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, pitch, (255, 190)),
            MavResult::MAV_RESULT_DENIED,
            "another station"
        );
        assert_eq!(
            a.on_command_from(MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, pitch, US),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert!((pitch_after(&mut a) - 30.0).abs() < 1e-3);
        assert_eq!(
            a.on_command_from(MAV_CMD_DO_MOUNT_CONTROL, [0.0; 7], US),
            MavResult::MAV_RESULT_UNSUPPORTED
        );
    }

    #[test]
    fn ardupilot_4_0_has_no_manager_and_points_on_mount_control() {
        use MavCmd::*;
        let mut a = ap(Flavour::ArduPilot, Profile::Ardupilot40Stock);
        a.on_gimbal_manager_message(-0.5);
        for c in [
            MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
        ] {
            assert_eq!(
                a.on_command_from(c, [-30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], US),
                MavResult::MAV_RESULT_UNSUPPORTED
            );
        }
        assert_eq!(
            a.on_command_from(
                MAV_CMD_REQUEST_MESSAGE,
                [280.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                US
            ),
            MavResult::MAV_RESULT_FAILED
        );
        assert!(pitch_after(&mut a).abs() < 1e-3);
        let mount = [-20.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0];
        assert_eq!(
            a.on_command_from(MAV_CMD_DO_MOUNT_CONTROL, mount, US),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert!((pitch_after(&mut a) - 20.0).abs() < 1e-3);
    }

    #[test]
    fn the_default_manager_points_on_the_message_and_the_command_unclaimed() {
        let mut a = ap(Flavour::Px4, Profile::Default);
        a.on_gimbal_manager_message(-0.2);
        assert!((pitch_after(&mut a) - 0.2f32.to_degrees()).abs() < 1e-3);
        assert_eq!(
            a.on_command_from(
                MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                [-30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                US
            ),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert!((pitch_after(&mut a) - 30.0).abs() < 1e-3);
    }
}
