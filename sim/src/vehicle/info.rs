//! What the autopilot tells about itself when asked (`MAV_CMD_REQUEST_MESSAGE`) or when
//! it changes: its build (AUTOPILOT_VERSION), home (HOME_POSITION), the EKF origin
//! (GPS_GLOBAL_ORIGIN) and its gimbal manager (GIMBAL_MANAGER_INFORMATION).
//!
//! The EKF origin is the local NED frame's origin, placed at [`EKF_ORIGIN`] on the
//! Earth (ArduPilot SITL's default site); home's latitude and longitude are its local
//! offset from there, on a flat Earth.

use hestia_core::Vec3;
use mavlink::dialects::ardupilotmega::*;

use super::autopilot::Autopilot;

/// Component id of the autopilot (`MAV_COMP_ID_AUTOPILOT1`).
pub const AUTOPILOT_COMPONENT: u8 = 1;

/// Component id of the gimbal device (`MAV_COMP_ID_GIMBAL`).
pub const GIMBAL_COMPONENT: u8 = 154;

/// The EKF origin: latitude and longitude (degrees), altitude (m above MSL).
pub const EKF_ORIGIN: (f64, f64, f64) = (-35.363_262, 149.165_237, 584.0);

/// Mean Earth radius (m), as the companion's flat-earth offset takes it.
const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// The latitude, longitude (degrees * 1e7) and altitude (mm) of local NED point `ned`.
pub fn geodetic(ned: &Vec3) -> (i32, i32, i32) {
    let (lat0, lon0, alt0) = EKF_ORIGIN;
    let lat = lat0 + (f64::from(ned.x) / EARTH_RADIUS_M).to_degrees();
    let lon = lon0 + (f64::from(ned.y) / (EARTH_RADIUS_M * lat0.to_radians().cos())).to_degrees();
    let alt = alt0 - f64::from(ned.z);
    (
        (lat * 1e7).round() as i32,
        (lon * 1e7).round() as i32,
        (alt * 1e3).round() as i32,
    )
}

/// HOME_POSITION: its latitude, longitude and altitude, and its local position (zeros
/// where the profile reports positions from home, as ArduPilot's `send_home` does).
pub fn home_position(ap: &Autopilot) -> MavMessage {
    let h = ap.home_ned();
    let (latitude, longitude, altitude) = geodetic(&h);
    let local = if ap.config().profile.positions_from_home() {
        Vec3::zeros()
    } else {
        h
    };
    MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        latitude,
        longitude,
        altitude,
        x: local.x,
        y: local.y,
        z: local.z,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    })
}

/// GPS_GLOBAL_ORIGIN: the EKF origin.
pub fn gps_global_origin() -> MavMessage {
    let (latitude, longitude, altitude) = geodetic(&Vec3::zeros());
    MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
        latitude,
        longitude,
        altitude,
        ..Default::default()
    })
}

/// AUTOPILOT_VERSION: the profile's build, MAVLink 2 and local position targets, and
/// the gimbal-manager bit (19) where a manager runs.
pub fn autopilot_version(ap: &Autopilot) -> MavMessage {
    let mut caps = MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED;
    if ap.has_gimbal_manager() {
        caps |= MavProtocolCapability::from_bits_retain(1 << 19);
    }
    let c = ap.config();
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: caps,
        flight_sw_version: c.profile.version(c.flavour),
        ..Default::default()
    })
}

/// GIMBAL_MANAGER_INFORMATION: the manager (the autopilot) drives the gimbal device.
pub fn gimbal_manager_information(t_ms: u32) -> MavMessage {
    let limit = 90f32.to_radians();
    MavMessage::GIMBAL_MANAGER_INFORMATION(GIMBAL_MANAGER_INFORMATION_DATA {
        time_boot_ms: t_ms,
        cap_flags: GimbalManagerCapFlags::GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS,
        gimbal_device_id: GIMBAL_COMPONENT,
        pitch_min: -limit,
        pitch_max: limit,
        ..Default::default()
    })
}

/// The answer to `MAV_CMD_REQUEST_MESSAGE` for message `id`, if it is one sent here.
pub fn requested(ap: &Autopilot, id: u32, t_ms: u32) -> Option<MavMessage> {
    Some(match id {
        242 => home_position(ap),
        49 => gps_global_origin(),
        148 => autopilot_version(ap),
        280 if ap.has_gimbal_manager() => gimbal_manager_information(t_ms),
        _ => return None,
    })
}

/// The gimbal device's heartbeat.
pub fn gimbal_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GIMBAL,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_local_offset_becomes_latitude_and_longitude_and_back() {
        let (lat0, lon0, _) = geodetic(&Vec3::zeros());
        let (lat, lon, alt) = geodetic(&Vec3::new(9.0, -4.0, -2.0));
        let north = f64::from(lat - lat0) * 1e-7_f64.to_radians() * EARTH_RADIUS_M;
        let east = f64::from(lon - lon0)
            * 1e-7_f64.to_radians()
            * EARTH_RADIUS_M
            * EKF_ORIGIN.0.to_radians().cos();
        assert!((north - 9.0).abs() < 0.02 && (east + 4.0).abs() < 0.02);
        assert_eq!(alt, 586_000);
    }

    /// ArduPilot 4.0: home where it arms, positions from home, HOME_POSITION's local
    /// position zeros; the mock as it was: positions and home from the EKF origin.
    #[test]
    fn ardupilot_4_0_resets_home_at_arming_and_reports_positions_from_it() {
        use crate::vehicle::autopilot::tests::cfg;
        use crate::vehicle::autopilot::{Flavour, Profile};
        let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut c = cfg(Flavour::ArduPilot);
        c.profile = Profile::Ardupilot40Stock;
        let mut ap = Autopilot::new(c);
        // Moved 3 m north of where it booted (as after a landing elsewhere), then armed.
        ap.body.pos.x += 3.0;
        assert_eq!(
            ap.on_command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(ap.home_ned(), ap.body.pos);
        assert_eq!(ap.reported_position(), Vec3::zeros());
        let MavMessage::HOME_POSITION(h) = home_position(&ap) else {
            unreachable!()
        };
        assert_eq!((h.x, h.y, h.z), (0.0, 0.0, 0.0));
        assert_eq!(h.latitude, geodetic(&ap.body.pos).0);

        let mut now = Autopilot::new(cfg(Flavour::ArduPilot));
        let boot = now.home_ned();
        now.body.pos.x += 3.0;
        now.on_command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm);
        assert_eq!(now.home_ned(), boot);
        assert_eq!(now.reported_position(), now.body.pos);
    }
}
