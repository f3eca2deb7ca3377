//! The vehicle's MAVLink 2 endpoints on UDP, the routing between them, and the telemetry
//! it sends.
//!
//! Like an autopilot's UDP port, the companion port listens on a fixed address and
//! answers whoever spoke last (the companion). With a ground-station port as well
//! ([`Link::bind_gcs`]), the vehicle routes between the two as ArduPilot and PX4 do
//! between their links: every datagram from one side goes to the other's last peer as
//! the bytes it was (so MAVLink 2 signatures and messages this dialect does not know
//! survive), and the autopilot handles only what is addressed to it. The companion has
//! one link, to the flight controller, so this is how a ground station reaches it.
//!
//! Datagrams are parsed with rust-mavlink's reader, which skips malformed frames;
//! nothing here panics on any input.

use std::io;
use std::net::{SocketAddr, UdpSocket};

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkReader, Message};

use super::autopilot::{Autopilot, Flavour};
use super::info;
pub use super::info::{AUTOPILOT_COMPONENT, GIMBAL_COMPONENT};

/// One UDP socket and the last address that sent to it.
#[derive(Debug)]
struct Port {
    sock: UdpSocket,
    peer: Option<SocketAddr>,
}

impl Port {
    fn bind(addr: SocketAddr) -> io::Result<Self> {
        let sock = UdpSocket::bind(addr)?;
        sock.set_nonblocking(true)?;
        Ok(Self { sock, peer: None })
    }

    /// The next datagram waiting, remembering its sender as the peer.
    fn recv<'b>(&mut self, buf: &'b mut [u8]) -> Option<&'b [u8]> {
        match self.sock.recv_from(buf) {
            Ok((n, from)) => {
                self.peer = Some(from);
                Some(&buf[..n])
            }
            // WouldBlock: drained. Other errors (ICMP port unreachable after the peer
            // went away) are not ours to act on: stop for this tick.
            Err(_) => None,
        }
    }

    /// Sends `bytes` to the peer, if one spoke yet. A lost datagram is what UDP does.
    fn send(&self, bytes: &[u8]) {
        if let Some(peer) = self.peer {
            let _ = self.sock.send_to(bytes, peer);
        }
    }
}

/// Whether a message is the autopilot's to handle: addressed to its system (or to all
/// systems) and to one of the components it plays (or to all), or addressed to nobody.
/// A command for the companion (component 191) is routed on, not acknowledged here.
pub fn for_autopilot(msg: &MavMessage, system_id: u8) -> bool {
    let system_ok = msg
        .target_system_id()
        .is_none_or(|s| s == 0 || s == system_id);
    let component_ok = msg
        .target_component_id()
        .is_none_or(|c| matches!(c, 0 | AUTOPILOT_COMPONENT | GIMBAL_COMPONENT));
    system_ok && component_ok
}

/// The vehicle's UDP MAVLink endpoints: the companion's, and optionally the ground
/// stations'.
#[derive(Debug)]
pub struct Link {
    companion: Port,
    gcs: Option<Port>,
    seq: u8,
    system_id: u8,
    /// Datagrams received from the companion side.
    pub datagrams: u64,
    /// Datagrams received from the ground-station side.
    pub gcs_datagrams: u64,
}

impl Link {
    /// Binds `addr` (use port 0 for a free port), non-blocking.
    pub fn bind(addr: SocketAddr, system_id: u8) -> io::Result<Self> {
        Ok(Self {
            companion: Port::bind(addr)?,
            gcs: None,
            seq: 0,
            system_id,
            datagrams: 0,
            gcs_datagrams: 0,
        })
    }

    /// Binds the ground-station port at `addr` (port 0: any free port) and routes
    /// between it and the companion port from now on.
    pub fn bind_gcs(&mut self, addr: SocketAddr) -> io::Result<()> {
        self.gcs = Some(Port::bind(addr)?);
        Ok(())
    }

    /// The bound (companion) address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.companion.sock.local_addr()
    }

    /// The ground-station port's bound address, if there is one.
    pub fn gcs_addr(&self) -> Option<io::Result<SocketAddr>> {
        self.gcs.as_ref().map(|g| g.sock.local_addr())
    }

    /// Every message for the autopilot waiting on either port. Each datagram is first
    /// forwarded, unchanged, to the other side's last peer.
    pub fn recv_all(&mut self) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        let mut buf = [0u8; 65536];
        while let Some(bytes) = self.companion.recv(&mut buf) {
            self.datagrams += 1;
            if let Some(g) = &self.gcs {
                g.send(bytes);
            }
            parse_for_autopilot(bytes, self.system_id, &mut out);
        }
        if let Some(g) = &mut self.gcs {
            while let Some(bytes) = g.recv(&mut buf) {
                self.gcs_datagrams += 1;
                self.companion.send(bytes);
                parse_for_autopilot(bytes, self.system_id, &mut out);
            }
        }
        out
    }

    /// Sends `msg` from `component` to the last peer of each port (nothing to a port
    /// before its peer spoke): both the companion and the ground station follow the
    /// autopilot.
    pub fn send(&mut self, component: u8, msg: &MavMessage) {
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: component,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut buf = Vec::with_capacity(280);
        if mavlink::write_v2_msg(&mut buf, header, msg).is_ok() {
            self.companion.send(&buf);
            if let Some(g) = &self.gcs {
                g.send(&buf);
            }
        }
    }
}

/// Appends the frames of `datagram` that are the autopilot's.
fn parse_for_autopilot(datagram: &[u8], system_id: u8, out: &mut Vec<(MavHeader, MavMessage)>) {
    let mut r = MavlinkReader::new(datagram);
    while let Ok(m) = r.read_any_message::<MavMessage>() {
        if for_autopilot(&m.1, system_id) {
            out.push(m);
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
        // Crashed: in trouble, and saying so, as no healthy vehicle would.
        system_status: if ap.crash().is_some() {
            MavState::MAV_STATE_EMERGENCY
        } else if ap.armed() {
            MavState::MAV_STATE_ACTIVE
        } else {
            MavState::MAV_STATE_STANDBY
        },
        mavlink_version: 3,
    })
}

/// LOCAL_POSITION_NED of the true state (from the EKF origin, or home: the profile's).
pub fn local_position(ap: &Autopilot, t: f64) -> MavMessage {
    let b = &ap.body;
    let p = ap.reported_position();
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: ms(t),
        x: p.x,
        y: p.y,
        z: p.z,
        vx: b.vel.x,
        vy: b.vel.y,
        vz: b.vel.z,
    })
}

/// ATTITUDE: the body leans into its acceleration (`Body::tilt`); the heading is its own.
pub fn attitude(ap: &Autopilot, t: f64) -> MavMessage {
    let (roll, pitch) = ap.body.tilt();
    MavMessage::ATTITUDE(ATTITUDE_DATA {
        time_boot_ms: ms(t),
        roll,
        pitch,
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
        ..Default::default()
    })
}

/// Applies one received message, from `h`'s sender, to the autopilot (at `t`, its
/// clock's seconds); returns the messages that answer it.
pub fn handle(ap: &mut Autopilot, h: &MavHeader, msg: &MavMessage, t: f64) -> Vec<MavMessage> {
    let from = (h.system_id as u8, h.component_id);
    match msg {
        MavMessage::COMMAND_LONG(c) => {
            let p = [
                c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
            ];
            let home = ap.home_ned();
            let result = ap.on_command_from(c.command, p, from);
            // No target in the answer, as ArduPilot 4.0 answers (it names nobody).
            let mut out = vec![MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: c.command,
                result,
                ..Default::default()
            })];
            let accepted = result == MavResult::MAV_RESULT_ACCEPTED;
            if c.command == MavCmd::MAV_CMD_REQUEST_MESSAGE && accepted {
                out.extend(info::requested(ap, c.param1 as u32, ms(t)));
            }
            if ap.home_ned() != home {
                // A new home is sent at once, as ArduPilot does when it sets one.
                out.push(info::home_position(ap));
            }
            out
        }
        MavMessage::COMMAND_INT(c) => {
            let p = [
                c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
            ];
            let result = ap.on_command_from(c.command, p, from);
            vec![MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: c.command,
                result,
                ..Default::default()
            })]
        }
        // Deprecated in favour of SET_MESSAGE_INTERVAL; ArduPilot still honours it.
        #[allow(deprecated)]
        MavMessage::REQUEST_DATA_STREAM(r) => {
            ap.on_request_data_stream(r.req_stream_id as u8, r.req_message_rate, r.start_stop == 1);
            Vec::new()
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
            ap.on_gimbal_manager_message(g.pitch);
            Vec::new()
        }
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hestia_core::Vec3;

    /// A ground station's header.
    const H: MavHeader = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };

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
        let out = handle(&mut a, &H, &long(MavCmd::MAV_CMD_DO_SET_SERVO, 1.0), 0.0);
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
            ack(&handle(&mut a, &H, &land, 0.0)).1,
            MavResult::MAV_RESULT_ACCEPTED
        );
        let arm = long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0);
        assert_eq!(
            ack(&handle(&mut a, &H, &arm, 0.0)).1,
            MavResult::MAV_RESULT_DENIED
        );
        let out = handle(
            &mut a,
            &H,
            &long(MavCmd::MAV_CMD_REQUEST_MESSAGE, 242.0),
            0.0,
        );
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
        handle(
            &mut a,
            &H,
            &sp(MavFrame::MAV_FRAME_LOCAL_NED, pos_only),
            0.0,
        );
        assert_eq!(a.last_setpoint, Some(Vec3::new(-8.0, 1.0, -4.0)));
        assert_eq!((a.audit.setpoints, a.audit.violations), (1, 0));
        handle(&mut a, &H, &sp(MavFrame::MAV_FRAME_BODY_FRD, pos_only), 0.0);
        assert_eq!(a.audit.unsupported_frames, 1);
        let ignored = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE;
        a.last_setpoint = None;
        handle(&mut a, &H, &sp(MavFrame::MAV_FRAME_LOCAL_NED, ignored), 0.0);
        assert_eq!(a.last_setpoint, None);
    }

    /// A socket on loopback that reads with a short timeout.
    fn peer() -> UdpSocket {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.set_read_timeout(Some(std::time::Duration::from_millis(20)))
            .unwrap();
        s
    }

    fn frame(system: u8, component: u8, msg: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: system.into(),
            component_id: component,
            sequence: 0,
        };
        let mut buf = Vec::new();
        mavlink::write_v2_msg(&mut buf, header, msg).unwrap();
        buf
    }

    /// Serves the link as the vehicle's loop does (handle what is for the autopilot,
    /// answer on both links) until `sock` has a datagram, or half a second passed; the
    /// datagrams it got.
    fn serve_until(link: &mut Link, a: &mut Autopilot, sock: &UdpSocket) -> Vec<Vec<u8>> {
        let start = std::time::Instant::now();
        let mut got = Vec::new();
        let mut buf = [0u8; 65536];
        while start.elapsed() < std::time::Duration::from_millis(500) {
            for (h, msg) in link.recv_all() {
                for reply in handle(a, &h, &msg, 0.0) {
                    link.send(AUTOPILOT_COMPONENT, &reply);
                }
            }
            while let Ok(n) = sock.recv(&mut buf) {
                got.push(buf[..n].to_vec());
            }
            if !got.is_empty() {
                // Whatever else is in flight on loopback arrives within a moment.
                std::thread::sleep(std::time::Duration::from_millis(30));
                while let Ok(n) = sock.recv(&mut buf) {
                    got.push(buf[..n].to_vec());
                }
                return got;
            }
        }
        got
    }

    fn messages(datagrams: &[Vec<u8>]) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        for d in datagrams {
            let mut r = MavlinkReader::new(&d[..]);
            while let Ok(m) = r.read_any_message::<MavMessage>() {
                out.push(m);
            }
        }
        out
    }

    fn acks(datagrams: &[Vec<u8>]) -> Vec<MavCmd> {
        messages(datagrams)
            .into_iter()
            .filter_map(|(_, m)| match m {
                MavMessage::COMMAND_ACK(a) => Some(a.command),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn the_vehicle_routes_between_ground_station_and_companion() {
        let mut a = ap(Flavour::ArduPilot);
        let mut link = Link::bind("127.0.0.1:0".parse().unwrap(), 1).unwrap();
        link.bind_gcs("127.0.0.1:0".parse().unwrap()).unwrap();
        let (fc, gcs_port) = (
            link.local_addr().unwrap(),
            link.gcs_addr().unwrap().unwrap(),
        );
        let (companion, gcs) = (peer(), peer());

        // The companion speaks first (its heartbeat): the vehicle learns its address.
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            ..Default::default()
        });
        companion.send_to(&frame(1, 191, &hb), fc).unwrap();
        let first = serve_until(&mut link, &mut a, &gcs);
        assert!(
            first.is_empty(),
            "no ground station yet: nothing to forward"
        );

        // A command for the companion: forwarded byte for byte, not acknowledged.
        let start = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_MISSION_START,
            target_system: 1,
            target_component: 191,
            ..Default::default()
        });
        let start_bytes = frame(255, 190, &start);
        gcs.send_to(&start_bytes, gcs_port).unwrap();
        let at_companion = serve_until(&mut link, &mut a, &companion);
        assert_eq!(at_companion, vec![start_bytes]);
        let heard = serve_until(&mut link, &mut a, &gcs);
        assert!(acks(&heard).is_empty(), "the autopilot acked {heard:?}");

        // A command for the autopilot from the ground station: answered on both links,
        // and still forwarded to the companion.
        let servo = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_DO_SET_SERVO,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        gcs.send_to(&frame(255, 190, &servo), gcs_port).unwrap();
        let at_gcs = serve_until(&mut link, &mut a, &gcs);
        assert_eq!(acks(&at_gcs), vec![MavCmd::MAV_CMD_DO_SET_SERVO]);
        let at_companion = messages(&serve_until(&mut link, &mut a, &companion));
        assert!(
            at_companion
                .iter()
                .any(|(_, m)| matches!(m, MavMessage::COMMAND_LONG(_))),
            "{at_companion:?}"
        );
        assert!(
            at_companion
                .iter()
                .any(|(h, m)| h.component_id == 1 && matches!(m, MavMessage::COMMAND_ACK(_))),
            "{at_companion:?}"
        );

        // From the companion: any bytes, a signed frame's or noise, go on unchanged.
        let mut signed = frame(1, 191, &statustext("sha256 1/2 00"));
        signed[2] |= 0x01;
        signed.extend_from_slice(&[0xA5; 13]);
        companion.send_to(&signed, fc).unwrap();
        assert_eq!(serve_until(&mut link, &mut a, &gcs), vec![signed]);
        assert_eq!((link.datagrams, link.gcs_datagrams), (2, 2));

        // The autopilot's own telemetry reaches both.
        link.send(AUTOPILOT_COMPONENT, &heartbeat(&a));
        for sock in [&companion, &gcs] {
            let got = messages(&serve_until(&mut link, &mut a, sock));
            assert!(
                matches!(got.as_slice(), [(h, MavMessage::HEARTBEAT(_))] if h.component_id == 1),
                "{got:?}"
            );
        }
    }

    #[test]
    fn only_messages_for_the_autopilot_are_handled() {
        let long = |s, c| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                target_system: s,
                target_component: c,
                ..Default::default()
            })
        };
        for (s, c) in [(1, 1), (0, 0), (1, 0), (0, 1), (1, GIMBAL_COMPONENT)] {
            assert!(for_autopilot(&long(s, c), 1), "({s}, {c})");
        }
        for (s, c) in [(1, 191), (2, 1), (255, 190)] {
            assert!(!for_autopilot(&long(s, c), 1), "({s}, {c})");
        }
        assert!(for_autopilot(&heartbeat(&ap(Flavour::Px4)), 1));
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
