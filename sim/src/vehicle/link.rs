//! The vehicle's MAVLink 2 endpoint on UDP, and the telemetry it sends.
//!
//! Like an autopilot's UDP port, it listens on a fixed port and answers whoever spoke
//! last (the companion). Datagrams are parsed with rust-mavlink's reader, which skips
//! malformed frames; nothing here panics on any input.

use std::io;
use std::net::{SocketAddr, UdpSocket};

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkReader};

use super::autopilot::{Autopilot, Flavour};

/// Component id of the autopilot (`MAV_COMP_ID_AUTOPILOT1`).
pub const AUTOPILOT_COMPONENT: u8 = 1;

/// Component id of the gimbal device (`MAV_COMP_ID_GIMBAL`).
pub const GIMBAL_COMPONENT: u8 = 154;

/// A UDP MAVLink endpoint.
#[derive(Debug)]
pub struct Link {
    sock: UdpSocket,
    peer: Option<SocketAddr>,
    seq: u8,
    system_id: u8,
    /// Datagrams received.
    pub datagrams: u64,
}

impl Link {
    /// Binds `addr` (use port 0 for a free port), non-blocking.
    pub fn bind(addr: SocketAddr, system_id: u8) -> io::Result<Self> {
        let sock = UdpSocket::bind(addr)?;
        sock.set_nonblocking(true)?;
        Ok(Self {
            sock,
            peer: None,
            seq: 0,
            system_id,
            datagrams: 0,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// Every message waiting on the socket.
    pub fn recv_all(&mut self) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        let mut buf = [0u8; 65536];
        loop {
            match self.sock.recv_from(&mut buf) {
                Ok((n, from)) => {
                    self.datagrams += 1;
                    self.peer = Some(from);
                    let mut r = MavlinkReader::new(&buf[..n]);
                    while let Ok(m) = r.read_any_message::<MavMessage>() {
                        out.push(m);
                    }
                }
                // WouldBlock: drained. Other errors (ICMP port unreachable after the
                // companion went away) are not ours to act on: stop for this tick.
                Err(_) => return out,
            }
        }
    }

    /// Sends `msg` from `component` to the last peer (nothing before one spoke).
    pub fn send(&mut self, component: u8, msg: &MavMessage) {
        let Some(peer) = self.peer else { return };
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: component,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut buf = Vec::with_capacity(280);
        if mavlink::write_v2_msg(&mut buf, header, msg).is_ok() {
            // A lost datagram is what UDP does; the next tick sends fresh state.
            let _ = self.sock.send_to(&buf, peer);
        }
    }
}

fn ms(t: f64) -> u32 {
    (t * 1000.0) as u32
}

/// HEARTBEAT as the chosen autopilot.
pub fn heartbeat(ap: &Autopilot) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if ap.armed() {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    let autopilot = match ap.config().flavour {
        Flavour::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        Flavour::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: ap.mode().custom_mode(ap.config().flavour),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot,
        base_mode: base,
        system_status: if ap.armed() {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

/// LOCAL_POSITION_NED of the true state.
pub fn local_position(ap: &Autopilot, t: f64) -> MavMessage {
    let b = &ap.body;
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: ms(t),
        x: b.pos.x,
        y: b.pos.y,
        z: b.pos.z,
        vx: b.vel.x,
        vy: b.vel.y,
        vz: b.vel.z,
    })
}

/// ATTITUDE: a point mass flies level; the heading is the body's.
pub fn attitude(ap: &Autopilot, t: f64) -> MavMessage {
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: ms(t),
        roll: 0.0,
        pitch: 0.0,
        yaw: ap.body.yaw,
        rollspeed: 0.0,
        pitchspeed: 0.0,
        yawspeed: ap.body.yaw_rate,
    })
}

/// GIMBAL_DEVICE_ATTITUDE_STATUS: quaternion (w, x, y, z) of the gimbal pitch in the
/// vehicle frame (MAVLink sign: positive pitch up), yaw following the vehicle.
pub fn gimbal_status(ap: &Autopilot, t: f64) -> MavMessage {
    let mav_pitch = -ap.gimbal.pitch;
    let (s, c) = (mav_pitch * 0.5).sin_cos();
    MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
        time_boot_ms: ms(t),
        q: [c, 0.0, s, 0.0],
        flags: GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
        ..Default::default()
    })
}

/// SYS_STATUS: healthy sensors, a full battery.
pub fn sys_status() -> MavMessage {
    let s = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS;
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: s,
        onboard_control_sensors_enabled: s,
        onboard_control_sensors_health: s,
        voltage_battery: 16_000,
        current_battery: -1,
        battery_remaining: 100,
        ..Default::default()
    })
}

/// HOME_POSITION in local NED.
pub fn home_position(ap: &Autopilot) -> MavMessage {
    let h = ap.home_ned();
    MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        x: h.x,
        y: h.y,
        z: h.z,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    })
}

/// EXTENDED_SYS_STATE with the landed state.
pub fn extended_state(ap: &Autopilot) -> MavMessage {
    MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
        landed_state: ap.landed_state(),
    })
}

/// STATUSTEXT (cut to the 50 bytes MAVLink carries).
pub fn statustext(text: &str) -> MavMessage {
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity: MavSeverity::MAV_SEVERITY_INFO,
        text: text[..end].into(),
    })
}

/// Applies one received message to the autopilot; returns the messages that answer it.
pub fn handle(ap: &mut Autopilot, msg: &MavMessage) -> Vec<MavMessage> {
    match msg {
        MavMessage::COMMAND_LONG(c) => {
            let p = [
                c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
            ];
            let result = ap.on_command(c.command, p);
            let mut out = vec![MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: c.command,
                result,
            })];
            if c.command == MavCmd::MAV_CMD_REQUEST_MESSAGE && c.param1 as u32 == 242 {
                out.push(home_position(ap));
            }
            out
        }
        MavMessage::COMMAND_INT(c) => {
            let p = [
                c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
            ];
            let result = ap.on_command(c.command, p);
            vec![MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: c.command,
                result,
            })]
        }
        // Deprecated in favour of DO_SET_MODE, but autopilots still honour it.
        #[allow(deprecated)]
        MavMessage::SET_MODE(m) => {
            let (main, sub) = match ap.config().flavour {
                Flavour::ArduPilot => (m.custom_mode, 0),
                Flavour::Px4 => ((m.custom_mode >> 16) & 0xFF, m.custom_mode >> 24),
            };
            ap.on_set_mode(main, sub);
            Vec::new()
        }
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => {
            let mask = s.type_mask;
            let pos_ignored = mask.intersects(
                PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
                    | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
                    | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
            );
            let yaw_ignored =
                mask.contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE);
            ap.on_setpoint(
                s.coordinate_frame == MavFrame::MAV_FRAME_LOCAL_NED,
                (!pos_ignored).then(|| hestia_core::Vec3::new(s.x, s.y, s.z)),
                (!yaw_ignored).then_some(s.yaw),
            );
            Vec::new()
        }
        MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(g) => {
            ap.on_gimbal_pitch(g.pitch);
            Vec::new()
        }
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hestia_core::Vec3;

    fn ap(f: Flavour) -> Autopilot {
        Autopilot::new(crate::vehicle::autopilot::tests::cfg(f))
    }

    fn long(command: MavCmd, p1: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command,
            param1: p1,
            ..Default::default()
        })
    }

    fn ack(out: &[MavMessage]) -> (MavCmd, MavResult) {
        match out.first() {
            Some(MavMessage::COMMAND_ACK(a)) => (a.command, a.result),
            other => panic!("no COMMAND_ACK: {other:?}"),
        }
    }

    #[test]
    fn every_command_long_is_acknowledged() {
        let mut a = ap(Flavour::ArduPilot);
        let out = handle(&mut a, &long(MavCmd::MAV_CMD_DO_SET_SERVO, 1.0));
        assert_eq!(
            ack(&out),
            (
                MavCmd::MAV_CMD_DO_SET_SERVO,
                MavResult::MAV_RESULT_UNSUPPORTED
            )
        );
        // Arming in the boot mode (STABILIZE) is allowed on ArduPilot; in LAND it is not.
        let land = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            param1: 1.0,
            param2: 9.0,
            ..Default::default()
        });
        assert_eq!(
            ack(&handle(&mut a, &land)).1,
            MavResult::MAV_RESULT_ACCEPTED
        );
        let arm = long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0);
        assert_eq!(ack(&handle(&mut a, &arm)).1, MavResult::MAV_RESULT_DENIED);
        let out = handle(&mut a, &long(MavCmd::MAV_CMD_REQUEST_MESSAGE, 242.0));
        assert!(matches!(out.get(1), Some(MavMessage::HOME_POSITION(_))));
    }

    #[test]
    fn setpoint_type_mask_and_frame_are_honoured() {
        let mut a = ap(Flavour::Px4);
        let sp = |frame, mask| {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                x: -8.0,
                y: 1.0,
                z: -4.0,
                yaw: 0.5,
                type_mask: mask,
                coordinate_frame: frame,
                ..Default::default()
            })
        };
        let pos_only = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
        handle(&mut a, &sp(MavFrame::MAV_FRAME_LOCAL_NED, pos_only));
        assert_eq!(a.last_setpoint, Some(Vec3::new(-8.0, 1.0, -4.0)));
        assert_eq!((a.audit.setpoints, a.audit.violations), (1, 0));
        handle(&mut a, &sp(MavFrame::MAV_FRAME_BODY_FRD, pos_only));
        assert_eq!(a.audit.unsupported_frames, 1);
        let ignored = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE;
        a.last_setpoint = None;
        handle(&mut a, &sp(MavFrame::MAV_FRAME_LOCAL_NED, ignored));
        assert_eq!(a.last_setpoint, None);
    }

    #[test]
    fn telemetry_encodes_state() {
        let a = ap(Flavour::Px4);
        match heartbeat(&a) {
            MavMessage::HEARTBEAT(h) => {
                assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
                assert_eq!(h.custom_mode, 1 << 16);
            }
            m => panic!("{m:?}"),
        }
        match local_position(&a, 1.5) {
            MavMessage::LOCAL_POSITION_NED(p) => {
                assert_eq!((p.time_boot_ms, p.x, p.y), (1500, -9.0, 0.0))
            }
            m => panic!("{m:?}"),
        }
        assert!(matches!(
            statustext(&"x".repeat(80)),
            MavMessage::STATUSTEXT(_)
        ));
    }
}
