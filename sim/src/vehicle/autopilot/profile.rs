//! Behaviours of particular autopilot builds (`hestia-vehicle --profile`), each written
//! from what the issue-30 runs against real SITL builds showed (observed) or from the
//! builds' source and documentation (assumed); see `deploy/README.md`.

use super::Flavour;

/// Behaviours of particular autopilot builds, reproduced (`hestia-vehicle --profile`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Profile {
    /// The mock as it was: streams its telemetry unasked, takes every message interval,
    /// reports positions from the EKF origin, and has a gimbal manager that points on
    /// either GIMBAL_MANAGER_SET_PITCHYAW or `DO_GIMBAL_MANAGER_PITCHYAW`, claimed or not.
    #[default]
    Default,
    /// ArduCopter 4.0 with stock parameters on a companion port (SERIAL2): stream rates
    /// 0, so only HEARTBEAT (and HOME_POSITION, SYS_STATUS) arrive until the companion
    /// asks for LOCAL_POSITION_NED and ATTITUDE (`SET_MESSAGE_INTERVAL` or
    /// `REQUEST_DATA_STREAM`); `SET_MESSAGE_INTERVAL` for GIMBAL_DEVICE_ATTITUDE_STATUS
    /// (285) fails ("No ap_message for mavlink id (285)"); RTL climbs to `RTL_ALT`'s
    /// default, 15 m, before it flies home (all observed on ArduCopter 4.0.7 SITL). No
    /// gimbal manager: GIMBAL_MANAGER_SET_PITCHYAW is not in its message set, the
    /// manager's commands are unsupported, its information cannot be requested; the
    /// gimbal moves on `MAV_CMD_DO_MOUNT_CONTROL` only (observed: the message did not
    /// point it; the rest from ArduPilot 4.0's source). Home is reset where the vehicle
    /// arms, LOCAL_POSITION_NED is relative to home, position targets to the EKF origin
    /// (observed: the second and third flights' errors), which is the local frame's
    /// origin (`--origin-ned` places the scene in it; a real one is where the vehicle
    /// first had GPS, so where it booted); HOME_POSITION carries home's latitude,
    /// longitude and altitude with x, y, z zero, as ArduPilot's `send_home` does
    /// (source). The gimbal device on the bus still streams its own status.
    #[value(name = "ardupilot-4.0-stock")]
    Ardupilot40Stock,
    /// PX4 1.15's gimbal manager v2 (with `--autopilot px4`): it ignores the
    /// GIMBAL_MANAGER_SET_PITCHYAW message and denies `DO_GIMBAL_MANAGER_PITCHYAW` from
    /// anyone but the station in primary control, which `DO_GIMBAL_MANAGER_CONFIGURE`
    /// sets (observed: every view "not settled within 20 s", captured level, until
    /// control was claimed; the denial's answer from PX4's source).
    #[value(name = "px4-1.15")]
    Px4_1_15,
}

/// How the vehicle's gimbal is commanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GimbalControl {
    /// A manager that takes the message and the command from anyone.
    OpenManager,
    /// A manager that takes the command only from the station in primary control.
    ClaimedManager,
    /// No manager: `DO_MOUNT_CONTROL` only.
    MountOnly,
}

impl Profile {
    /// How its gimbal is commanded.
    pub fn gimbal(self) -> GimbalControl {
        match self {
            Profile::Default => GimbalControl::OpenManager,
            Profile::Ardupilot40Stock => GimbalControl::MountOnly,
            Profile::Px4_1_15 => GimbalControl::ClaimedManager,
        }
    }

    /// Whether it streams nothing but heartbeats until asked.
    pub fn silent_until_asked(self) -> bool {
        self == Profile::Ardupilot40Stock
    }

    /// Whether it resets home where it arms and reports LOCAL_POSITION_NED from home
    /// (and HOME_POSITION's local x, y, z as zeros).
    pub fn positions_from_home(self) -> bool {
        self == Profile::Ardupilot40Stock
    }

    /// The return altitude (m) its RTL climbs to.
    pub fn rtl_height(self) -> f32 {
        match self {
            // ArduCopter's RTL_ALT default is 15 m; the mock's own is lower.
            Profile::Ardupilot40Stock => 15.0,
            Profile::Default | Profile::Px4_1_15 => 5.0,
        }
    }

    /// AUTOPILOT_VERSION's `flight_sw_version` (major, minor, patch, official): the mock
    /// as it was stands for current releases (ArduPilot 4.5.7, PX4 1.15.0), whose
    /// positions are the EKF origin's.
    pub fn version(self, flavour: Flavour) -> u32 {
        let (major, minor, patch) = match (self, flavour) {
            (Profile::Ardupilot40Stock, _) => (4, 0, 7),
            (_, Flavour::ArduPilot) => (4, 5, 7),
            (_, Flavour::Px4) => (1, 15, 0),
        };
        u32::from_le_bytes([255, patch, minor, major])
    }
}
