//! The start interlock: the companion takes control of a vehicle only when nobody else
//! has it. Checked when a start command arrives (to answer it) and again when the session
//! is about to send its first mode command (the vehicle may have changed meanwhile).

use mavlink::dialects::ardupilotmega::MavLandedState;
use thiserror::Error;

use crate::modes::{ARDUPILOT_GUIDED, PX4_OFFBOARD_MAIN};
use crate::report::Autopilot;
use crate::telemetry::Telemetry;

/// ArduCopter's AUTO custom mode (flying its own mission).
const ARDUPILOT_AUTO: u32 = 3;
/// PX4's AUTO main mode with the MISSION sub mode.
const PX4_AUTO_MISSION: u32 = (4 << 16) | (4 << 24);

/// Why a start is refused. The text goes to the ground station as STATUSTEXT (at most 50
/// bytes survive there), so each reason is short and names what to fix.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum Refusal {
    /// No autopilot heartbeat yet.
    #[error("no flight controller heard")]
    NoFlightController,
    /// Several autopilots answer and none was configured.
    #[error("{0} autopilots heard: set mavlink.target_system")]
    SeveralAutopilots(usize),
    /// The vehicle is armed: someone else is flying it, or it is about to be.
    #[error("vehicle already armed")]
    Armed,
    /// The vehicle reports it is in the air.
    #[error("vehicle in the air ({0})")]
    Airborne(&'static str),
    /// The vehicle is in a mode that flies it without us (or under another companion).
    #[error("vehicle in {0} mode, not set by us")]
    ForeignMode(&'static str),
    /// A mission is already flying.
    #[error("mission already running")]
    Busy,
}

/// Whether the companion may take the vehicle now.
pub(crate) fn check(tel: &Telemetry) -> Result<(), Refusal> {
    let heard = tel.autopilots_heard().count();
    if heard > 1 && !tel.target_configured() {
        return Err(Refusal::SeveralAutopilots(heard));
    }
    let fc = tel.fc.ok_or(Refusal::NoFlightController)?;
    if fc.armed {
        return Err(Refusal::Armed);
    }
    match tel.landed_state {
        Some(MavLandedState::MAV_LANDED_STATE_IN_AIR) => return Err(Refusal::Airborne("in air")),
        Some(MavLandedState::MAV_LANDED_STATE_TAKEOFF) => {
            return Err(Refusal::Airborne("taking off"));
        }
        Some(MavLandedState::MAV_LANDED_STATE_LANDING) => {
            return Err(Refusal::Airborne("landing"));
        }
        _ => {}
    }
    let foreign = match fc.autopilot {
        Autopilot::Ardupilot => match fc.custom_mode {
            ARDUPILOT_GUIDED => Some("GUIDED"),
            ARDUPILOT_AUTO => Some("AUTO"),
            _ => None,
        },
        Autopilot::Px4 => match fc.custom_mode {
            m if m >> 16 & 0xff == PX4_OFFBOARD_MAIN => Some("OFFBOARD"),
            m if m == PX4_AUTO_MISSION => Some("MISSION"),
            _ => None,
        },
    };
    match foreign {
        Some(mode) => Err(Refusal::ForeignMode(mode)),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use mavlink::dialects::ardupilotmega::{
        EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState,
        MavType, MavVtolState,
    };
    use mavlink::{MavHeader, MavlinkVersion};

    use super::*;
    use crate::enu_ned::LocalFrame;
    use hestia_mavlink::mavparse::{Received, Via};

    fn heartbeat(sys: u8, autopilot: MavAutopilot, mode: u32, armed: bool) -> Received {
        let base_mode = if armed {
            MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        } else {
            MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        };
        frame(
            sys,
            MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: mode,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot,
                base_mode,
                system_status: MavState::MAV_STATE_STANDBY,
                mavlink_version: 3,
            }),
        )
    }

    fn frame(sys: u8, message: MavMessage) -> Received {
        Received {
            header: MavHeader {
                system_id: sys.into(),
                component_id: 1,
                sequence: 0,
            },
            message,
            version: MavlinkVersion::V2,
            via: Via::FlightController,
            from: None,
        }
    }

    fn telemetry(target_system: u8, frames: &[Received]) -> Telemetry {
        let mut t = Telemetry::new(LocalFrame::new(Default::default()), target_system, 1);
        for f in frames {
            t.on_mavlink(f, Duration::ZERO);
        }
        t
    }

    const ARDU: MavAutopilot = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
    const PX4: MavAutopilot = MavAutopilot::MAV_AUTOPILOT_PX4;

    #[test]
    fn a_disarmed_vehicle_on_the_ground_may_be_taken() {
        assert_eq!(
            check(&telemetry(0, &[heartbeat(1, ARDU, 0, false)])),
            Ok(())
        );
        // PX4 in POSCTL (main 3).
        assert_eq!(
            check(&telemetry(0, &[heartbeat(1, PX4, 3 << 16, false)])),
            Ok(())
        );
    }

    #[test]
    fn refusals_name_their_reason() {
        assert_eq!(check(&telemetry(0, &[])), Err(Refusal::NoFlightController));
        assert_eq!(
            check(&telemetry(0, &[heartbeat(1, ARDU, 5, true)])),
            Err(Refusal::Armed)
        );
        assert_eq!(
            check(&telemetry(
                0,
                &[heartbeat(1, ARDU, ARDUPILOT_GUIDED, false)]
            )),
            Err(Refusal::ForeignMode("GUIDED"))
        );
        assert_eq!(
            check(&telemetry(
                0,
                &[heartbeat(1, PX4, PX4_OFFBOARD_MAIN << 16, false)]
            )),
            Err(Refusal::ForeignMode("OFFBOARD"))
        );
        assert_eq!(
            check(&telemetry(0, &[heartbeat(1, PX4, PX4_AUTO_MISSION, false)])),
            Err(Refusal::ForeignMode("MISSION"))
        );
        let in_air = frame(
            1,
            MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
            }),
        );
        assert_eq!(
            check(&telemetry(0, &[heartbeat(1, ARDU, 0, false), in_air])),
            Err(Refusal::Airborne("in air"))
        );
    }

    #[test]
    fn two_autopilots_need_a_configured_target() {
        let both = [heartbeat(1, ARDU, 0, false), heartbeat(2, PX4, 0, false)];
        assert_eq!(
            check(&telemetry(0, &both)),
            Err(Refusal::SeveralAutopilots(2))
        );
        // Configured: the other one is ignored.
        assert_eq!(check(&telemetry(2, &both)), Ok(()));
    }

    #[test]
    fn reasons_fit_a_statustext() {
        for r in [
            Refusal::NoFlightController,
            Refusal::SeveralAutopilots(8),
            Refusal::Armed,
            Refusal::Airborne("taking off"),
            Refusal::ForeignMode("OFFBOARD"),
            Refusal::Busy,
        ] {
            assert!(r.to_string().len() <= 50, "{r}");
        }
    }

    fn on_ground(r: Received) -> Received {
        Received {
            via: Via::Ground,
            ..r
        }
    }

    #[test]
    fn a_spoofed_disarmed_flood_on_the_ground_link_does_not_unlock_an_armed_vehicle() {
        let mut t = Telemetry::new(LocalFrame::new(Default::default()), 0, 1);
        t.on_mavlink(&heartbeat(1, ARDU, 0, true), Duration::ZERO);
        for i in 0..100 {
            // 100 Hz of "disarmed, STABILIZE" claiming to be the autopilot itself.
            let at = Duration::from_millis(10 * i);
            t.on_mavlink(&on_ground(heartbeat(1, ARDU, 0, false)), at);
        }
        assert_eq!(check(&t), Err(Refusal::Armed));
        assert_eq!(t.ignored.from_ground, 100);
        // The same frames on the flight controller's link would have been believed: the
        // test can fail.
        t.on_mavlink(&heartbeat(1, ARDU, 0, false), Duration::from_secs(1));
        assert_eq!(check(&t), Ok(()));
    }

    #[test]
    fn a_stray_autopilot_is_forgotten_after_a_while() {
        let mut t = Telemetry::new(LocalFrame::new(Default::default()), 0, 1);
        t.on_mavlink(&heartbeat(1, ARDU, 0, false), Duration::ZERO);
        t.on_mavlink(&heartbeat(7, ARDU, 0, false), Duration::from_millis(100));
        assert_eq!(check(&t), Err(Refusal::SeveralAutopilots(2)));
        // The real one keeps beating; the stray one said one word.
        for s in 1..=6 {
            t.on_mavlink(&heartbeat(1, ARDU, 0, false), Duration::from_secs(s));
        }
        assert_eq!(check(&t), Ok(()));
    }

    #[test]
    fn telemetry_comes_only_from_the_pinned_autopilot() {
        use mavlink::dialects::ardupilotmega::LOCAL_POSITION_NED_DATA;
        let position = |x: f32| {
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: 1000,
                x,
                y: 0.0,
                z: -5.0,
                vx: 0.0,
                vy: 0.0,
                vz: 0.0,
            })
        };
        let mut t = Telemetry::new(LocalFrame::new(Default::default()), 0, 1);
        t.on_mavlink(&heartbeat(1, ARDU, 0, false), Duration::ZERO);
        // Another component of the autopilot's system, then the ground link.
        let mut other = frame(1, position(50.0));
        other.header.component_id = 2;
        t.on_mavlink(&other, Duration::ZERO);
        t.on_mavlink(&on_ground(frame(1, position(60.0))), Duration::ZERO);
        assert!(t.position.is_none(), "{:?}", t.position);
        assert_eq!((t.ignored.foreign, t.ignored.from_ground), (1, 1));
        t.on_mavlink(&frame(1, position(3.0)), Duration::ZERO);
        // NED north 3 is ENU y 3.
        assert_eq!(t.position.map(|p| p.enu.y), Some(3.0));
    }
}
