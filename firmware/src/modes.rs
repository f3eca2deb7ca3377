//! The autopilots' flight modes as their heartbeats spell them (`custom_mode`), and the
//! one the companion flies in. A leaf: the session sets and watches them, the start
//! interlock reads them, and neither needs the other for it.

use crate::report::Autopilot;

/// ArduCopter's GUIDED custom mode.
pub const ARDUPILOT_GUIDED: u32 = 4;
/// PX4's OFFBOARD main mode (custom mode = main << 16).
pub const PX4_OFFBOARD_MAIN: u32 = 6;
/// PX4's AUTO main mode and LOITER sub mode (hold).
pub const PX4_AUTO_MAIN: u32 = 4;
/// See [`PX4_AUTO_MAIN`].
pub const PX4_LOITER_SUB: u32 = 3;

/// The custom mode the companion flies in (the autopilot's offboard mode); ArduPilot's
/// until the autopilot is known.
pub fn control_mode(autopilot: Option<Autopilot>) -> u32 {
    match autopilot {
        Some(Autopilot::Px4) => PX4_OFFBOARD_MAIN << 16,
        _ => ARDUPILOT_GUIDED,
    }
}

/// [`control_mode`]'s name, as the autopilot's ground stations show it.
pub fn control_mode_name(autopilot: Option<Autopilot>) -> &'static str {
    match autopilot {
        Some(Autopilot::Px4) => "OFFBOARD",
        _ => "GUIDED",
    }
}
