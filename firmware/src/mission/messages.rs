//! Messages to the flight controller: heartbeat, setpoints and gimbal.

use super::*;

impl<C: Clock> Mission<C> {
    pub(super) fn heartbeat(&self) -> MavMessage {
        let status = match (&self.outcome, self.phase) {
            (Some((false, _)), _) => MavState::MAV_STATE_CRITICAL,
            (_, Phase::Connecting) => MavState::MAV_STATE_STANDBY,
            _ => MavState::MAV_STATE_ACTIVE,
        };
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: status,
            mavlink_version: 3,
        })
    }

    pub(super) fn stream_setpoint(&mut self, now: Duration, out: &mut Vec<Output>) {
        if !self.streaming {
            return;
        }
        let period = Duration::from_secs_f64(1.0 / self.cfg.mavlink.setpoint_rate_hz);
        if self
            .last_setpoint_sent
            .is_some_and(|t| now.saturating_sub(t) < period)
        {
            return;
        }
        let (Some(p), Some(yaw)) = (self.position, self.yaw) else {
            return;
        };
        let (target, target_yaw) = if self.holding_since.is_some() {
            (p.enu, yaw)
        } else {
            self.target.unwrap_or((p.enu, yaw))
        };
        match self.guard.setpoint(target, target_yaw, p.enu, yaw) {
            Ok(sp) => {
                self.last_setpoint_sent = Some(now);
                self.report.setpoints_sent += 1;
                out.push(Output::Send(self.setpoint_message(&sp, now)));
            }
            Err(e) => log::warn!("no setpoint sent: {e}"),
        }
    }

    pub(super) fn setpoint_message(&self, sp: &SafeSetpoint, now: Duration) -> MavMessage {
        let ned = self.frame.enu_to_ned(&sp.position());
        let fc = self.fc.map_or((1, 1), |f| (f.system, f.component));
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: now.as_millis() as u32,
            x: ned.x,
            y: ned.y,
            z: ned.z,
            vx: 0.0,
            vy: 0.0,
            vz: 0.0,
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: frames::yaw_enu_to_ned(sp.yaw()),
            yaw_rate: 0.0,
            type_mask: PositionTargetTypemask::from_bits_truncate(SETPOINT_TYPE_MASK),
            target_system: fc.0,
            target_component: fc.1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        })
    }

    pub(super) fn send_gimbal(&mut self, pitch: f32, now: Duration, out: &mut Vec<Output>) {
        if self
            .last_gimbal_sent
            .is_some_and(|t| now.saturating_sub(t) < GIMBAL_INTERVAL)
        {
            return;
        }
        self.last_gimbal_sent = Some(now);
        let fc = self.fc.map_or((1, 1), |f| (f.system, f.component));
        out.push(Output::Send(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(
            GIMBAL_MANAGER_SET_PITCHYAW_DATA {
                // Yaw follows the vehicle: the camera looks where the vehicle heads.
                flags: GimbalManagerFlags::GIMBAL_MANAGER_FLAGS_YAW_IN_VEHICLE_FRAME,
                pitch: frames::camera_pitch_to_gimbal(pitch),
                yaw: 0.0,
                pitch_rate: f32::NAN,
                yaw_rate: f32::NAN,
                target_system: fc.0,
                target_component: fc.1,
                gimbal_device_id: 0,
            },
        )));
    }
}
