//! Message encoding: what the companion sends the flight controller, built from typed
//! values (a [`SafeSetpoint`], a command; the camera's pitch is [`crate::gimbal`]'s). No state, no decisions.

use std::time::Duration;

use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavFrame, MavMessage, MavModeFlag,
    MavResult, MavSeverity, MavState, MavType, PositionTargetTypemask,
    SET_POSITION_TARGET_LOCAL_NED_DATA, STATUSTEXT_DATA,
};

use crate::command::CommandSpec;
use crate::enu_ned::{self, LocalFrame};
use crate::safety::SafeSetpoint;

/// Position and yaw used; velocity, acceleration and yaw rate ignored.
pub const SETPOINT_TYPE_MASK: u16 = 8 | 16 | 32 | 64 | 128 | 256 | 2048;

/// Our heartbeat: a companion computer, not an autopilot.
pub fn heartbeat(status: MavState) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: status,
        mavlink_version: 3,
    })
}

/// A position target in the flight controller's local NED frame.
pub fn setpoint(
    frame: &LocalFrame,
    sp: &SafeSetpoint,
    now: Duration,
    (system, component): (u8, u8),
) -> MavMessage {
    let ned = frame.enu_to_ned(&sp.position());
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
        yaw: enu_ned::yaw_enu_to_ned(sp.yaw()),
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(SETPOINT_TYPE_MASK),
        target_system: system,
        target_component: component,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// `MAV_CMD_SET_MESSAGE_INTERVAL`: stream message `id` every `interval_us`.
pub fn message_interval(id: u32, interval_us: f32) -> CommandSpec {
    CommandSpec::new(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// `MAV_CMD_DO_SET_MODE` to a custom main (and sub) mode.
pub fn set_mode(main: u32, sub: u32) -> CommandSpec {
    let flag = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32;
    CommandSpec::new(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [flag, main as f32, sub as f32, 0.0, 0.0, 0.0, 0.0],
    )
}

/// `MAV_CMD_COMPONENT_ARM_DISARM`: arm.
pub fn arm() -> CommandSpec {
    CommandSpec::new(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

/// `MAV_CMD_NAV_TAKEOFF` to `altitude` metres above home, yaw unchanged.
pub fn takeoff(altitude: f32) -> CommandSpec {
    CommandSpec::new(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, altitude],
    )
}

/// The mission's end: `MAV_CMD_NAV_RETURN_TO_LAUNCH` or `MAV_CMD_NAV_LAND` here.
pub fn finish(cmd: MavCmd) -> CommandSpec {
    let params = match cmd {
        MavCmd::MAV_CMD_NAV_LAND => [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0],
        _ => [0.0; 7],
    };
    CommandSpec::new(cmd, params)
}

/// `COMMAND_ACK` answering the command that `to` (system, component) sent us. The
/// target is MAVLink 2's extension: two stations behind one router share its address,
/// and each takes only the answers addressed to it.
pub fn command_ack(command: MavCmd, result: MavResult, to: (u8, u8)) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        target_system: to.0,
        target_component: to.1,
        ..Default::default()
    })
}

/// Whether `ack` answers a command sent as `us` (system, component): its MAVLink 2 target
/// names us, or names nobody (a sender without the extension fields, ArduPilot 4.0's
/// autopilot among them). An autopilot passes its answers to other stations' commands to
/// every link, and stations behind one router share its address: their answers name them.
pub fn ack_is_for(ack: &COMMAND_ACK_DATA, us: (u8, u8)) -> bool {
    ack.target_system == 0 || (ack.target_system, ack.target_component) == us
}

/// `STATUSTEXT`, cut to the 50 bytes MAVLink carries (at a character boundary).
pub fn status_text(severity: MavSeverity, text: &str) -> MavMessage {
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text[..end].into(),
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_answer_is_ours_when_it_names_us_or_nobody() {
        let ack = |to| match command_ack(
            MavCmd::MAV_CMD_MISSION_START,
            MavResult::MAV_RESULT_ACCEPTED,
            to,
        ) {
            MavMessage::COMMAND_ACK(a) => a,
            _ => unreachable!(),
        };
        assert!(ack_is_for(&ack((255, 190)), (255, 190)));
        assert!(!ack_is_for(&ack((254, 190)), (255, 190)), "another station");
        assert!(
            !ack_is_for(&ack((255, 191)), (255, 190)),
            "another component"
        );
        assert!(
            ack_is_for(&ack((0, 0)), (255, 190)),
            "a sender without the fields"
        );
    }
}
