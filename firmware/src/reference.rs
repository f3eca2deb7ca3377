//! One frame of reference: the companion works in the EKF origin's local NED frame, the
//! one SET_POSITION_TARGET_LOCAL_NED is flown in, whatever LOCAL_POSITION_NED is
//! relative to.
//!
//! ArduCopter before 4.1 reports LOCAL_POSITION_NED relative to home, and resets home
//! at every arming, but flies position targets relative to the EKF origin: on the first
//! flight of a boot the two agree (home is set where the EKF origin was), on later ones
//! they differ by how far the vehicle landed from where it booted. The companion learns
//! home and the EKF origin as the autopilot reports them (HOME_POSITION, GPS_GLOBAL_ORIGIN,
//! asked for with `MAV_CMD_REQUEST_MESSAGE` until they come, home again at each arming)
//! and the build (AUTOPILOT_VERSION), and adds home's offset from the origin to each
//! position of an autopilot whose positions are home's. PX4 (and ArduPilot from 4.1)
//! report positions relative to the EKF origin: nothing to add.

use std::time::Duration;

use hestia_core::Vec3;
use mavlink::dialects::ardupilotmega::MavMessage;

use crate::gimbal::request_message;
use crate::report::Autopilot;
use crate::retry::{Backoff, Retry};

/// A message not heard yet is asked for every 2 s, after 5 requests every 10 s.
const ASK: Backoff = Backoff {
    fast: Duration::from_secs(2),
    fast_tries: 5,
    slow: Duration::from_secs(10),
};
/// Mean Earth radius (m): a flat-earth offset over a scene's tens of metres is exact to
/// well under a millimetre.
const EARTH_RADIUS_M: f64 = 6_371_000.0;
/// The first ArduPilot release whose LOCAL_POSITION_NED is the EKF origin's.
const ARDUPILOT_ORIGIN_RELATIVE: (u8, u8) = (4, 1);

/// A WGS84 position as MAVLink carries it: degrees * 1e7, millimetres above MSL.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geo {
    pub lat_e7: i32,
    pub lon_e7: i32,
    pub alt_mm: i32,
}

impl Geo {
    /// The NED offset (m) of `self` from `from` (flat earth at `from`).
    pub fn ned_from(&self, from: &Geo) -> Vec3 {
        let rad = |e7: i32| f64::from(e7) * 1e-7_f64.to_radians();
        let north = (rad(self.lat_e7) - rad(from.lat_e7)) * EARTH_RADIUS_M;
        let east = (rad(self.lon_e7) - rad(from.lon_e7)) * EARTH_RADIUS_M * rad(from.lat_e7).cos();
        let down = -f64::from(self.alt_mm - from.alt_mm) * 1e-3;
        Vec3::new(north as f32, east as f32, down as f32)
    }

    fn known(&self) -> bool {
        self.lat_e7 != 0 || self.lon_e7 != 0
    }
}

/// Home, the EKF origin and the build, as the autopilot reported them.
#[derive(Debug, Clone, Default)]
pub struct Reference {
    home: Option<(Geo, Vec3)>,
    origin: Option<Geo>,
    /// ArduPilot's (major, minor), from AUTOPILOT_VERSION.
    version: Option<(u8, u8)>,
    version_heard: bool,
    /// Home is to be asked for (none yet, or the vehicle armed since: a new one).
    home_wanted: bool,
    asks: [Retry; 3],
    armed: bool,
    /// The offset in use, logged when it changes.
    offset: Vec3,
}

impl Reference {
    /// Takes in a message from the autopilot itself. Whether it was one of these.
    pub fn observe(&mut self, m: &MavMessage, autopilot: Autopilot) -> bool {
        match m {
            MavMessage::HOME_POSITION(h) => {
                let geo = Geo {
                    lat_e7: h.latitude,
                    lon_e7: h.longitude,
                    alt_mm: h.altitude,
                };
                self.home = Some((geo, Vec3::new(h.x, h.y, h.z)));
                self.home_wanted = false;
            }
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                self.origin = Some(Geo {
                    lat_e7: o.latitude,
                    lon_e7: o.longitude,
                    alt_mm: o.altitude,
                });
            }
            MavMessage::AUTOPILOT_VERSION(v) => {
                self.version_heard = true;
                let [_, _, minor, major] = v.flight_sw_version.to_le_bytes();
                self.version = Some((major, minor));
                log::info!(
                    "autopilot version {major}.{minor}.{}",
                    v.flight_sw_version.to_le_bytes()[1]
                );
            }
            _ => return false,
        }
        self.update(autopilot);
        true
    }

    /// The autopilot's armed state from its heartbeat: an arming sets a new home.
    pub fn on_armed(&mut self, armed: bool) {
        if armed && !self.armed {
            self.home_wanted = true;
            // Asked for at once, not at the next round's turn.
            self.asks[0].now();
        }
        self.armed = armed;
    }

    /// The requests due at `now` to the autopilot `fc`: home while wanted, the EKF
    /// origin and the build until heard.
    pub fn requests(&mut self, now: Duration, fc: (u8, u8)) -> Vec<MavMessage> {
        let wanted = [
            (self.home.is_none() || self.home_wanted, 242.0),
            (self.origin.is_none(), 49.0),
            (!self.version_heard, 148.0),
        ];
        let mut out = Vec::new();
        for ((want, id), ask) in wanted.into_iter().zip(&mut self.asks) {
            if want && ask.due(now, &ASK) {
                out.push(request_message(id, fc));
            }
        }
        out
    }

    /// Whether `autopilot`'s LOCAL_POSITION_NED is relative to home (ArduPilot before
    /// 4.1). Until AUTOPILOT_VERSION is heard nothing is added: it is asked for with home
    /// and the origin, and on the ground before the first arming home is the origin.
    fn positions_from_home(&self, autopilot: Autopilot) -> bool {
        autopilot == Autopilot::Ardupilot
            && self.version.is_some_and(|v| v < ARDUPILOT_ORIGIN_RELATIVE)
    }

    /// Home's NED offset from the EKF origin: from their latitudes, longitudes and
    /// altitudes when both are known (ArduPilot sends home's local x, y, z as zeros),
    /// else home's local position as sent; zero when home is not known.
    fn home_from_origin(&self) -> Vec3 {
        match (self.home, self.origin) {
            (Some((geo, _)), Some(o)) if geo.known() && o.known() => geo.ned_from(&o),
            (Some((_, local)), _) if local.iter().all(|v| v.is_finite()) => local,
            _ => Vec3::zeros(),
        }
    }

    fn update(&mut self, autopilot: Autopilot) {
        let offset = if self.positions_from_home(autopilot) {
            self.home_from_origin()
        } else {
            Vec3::zeros()
        };
        if (offset - self.offset).norm() > 1e-3 {
            log::info!(
                "LOCAL_POSITION_NED is relative to home, {:.2} m N {:.2} m E {:.2} m D of the EKF origin: positions taken in the origin's frame",
                offset.x,
                offset.y,
                offset.z
            );
        }
        self.offset = offset;
    }

    /// What to add to a LOCAL_POSITION_NED to have it in the EKF origin's frame.
    pub fn offset(&self) -> Vec3 {
        self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        AUTOPILOT_VERSION_DATA, GPS_GLOBAL_ORIGIN_DATA, HOME_POSITION_DATA,
    };

    const ORIGIN: Geo = Geo {
        lat_e7: -353_632_620,
        lon_e7: 1_491_652_370,
        alt_mm: 584_000,
    };

    fn home_at(g: Geo) -> MavMessage {
        MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude: g.lat_e7,
            longitude: g.lon_e7,
            altitude: g.alt_mm,
            ..Default::default()
        })
    }

    fn origin() -> MavMessage {
        MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
            latitude: ORIGIN.lat_e7,
            longitude: ORIGIN.lon_e7,
            altitude: ORIGIN.alt_mm,
            ..Default::default()
        })
    }

    fn version(major: u8, minor: u8) -> MavMessage {
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            flight_sw_version: u32::from_le_bytes([255, 7, minor, major]),
            ..Default::default()
        })
    }

    #[test]
    fn a_flat_earth_offset_round_trips_at_the_millimetre() {
        // 5 m north, 3 m east, 1 m up of the origin, at -35 degrees.
        let lat = ORIGIN.lat_e7 + ((5.0 / EARTH_RADIUS_M).to_degrees() * 1e7).round() as i32;
        let east = 3.0 / (EARTH_RADIUS_M * (-35.363262f64).to_radians().cos());
        let lon = ORIGIN.lon_e7 + (east.to_degrees() * 1e7).round() as i32;
        let g = Geo {
            lat_e7: lat,
            lon_e7: lon,
            alt_mm: ORIGIN.alt_mm + 1000,
        };
        let d = g.ned_from(&ORIGIN);
        assert!((d - Vec3::new(5.0, 3.0, -1.0)).norm() < 0.02, "{d:?}");
    }

    #[test]
    fn ardupilot_4_0_positions_are_moved_from_home_to_the_origin_and_px4_s_are_not() {
        let moved = Geo {
            lat_e7: ORIGIN.lat_e7 + 450,
            ..ORIGIN
        };
        let mut r = Reference::default();
        r.observe(&version(4, 0), Autopilot::Ardupilot);
        r.observe(&origin(), Autopilot::Ardupilot);
        r.observe(&home_at(ORIGIN), Autopilot::Ardupilot);
        assert!(
            r.offset().norm() < 1e-3,
            "the first flight: home is the origin"
        );
        r.observe(&home_at(moved), Autopilot::Ardupilot);
        assert!((r.offset().x - 5.0).abs() < 0.01, "{:?}", r.offset());
        // From 4.1 on, positions are the origin's already.
        r.observe(&version(4, 5), Autopilot::Ardupilot);
        assert_eq!(r.offset(), Vec3::zeros());
        let mut p = Reference::default();
        p.observe(&origin(), Autopilot::Px4);
        p.observe(&home_at(moved), Autopilot::Px4);
        assert_eq!(p.offset(), Vec3::zeros());
    }

    /// Through the telemetry: an ArduPilot 4.0 position from a home 5 m north of the
    /// origin is the origin's position 5 m further north, in the scene too.
    #[test]
    fn telemetry_takes_positions_in_the_origin_s_frame() {
        use crate::enu_ned::LocalFrame;
        use crate::telemetry::Telemetry;
        use hestia_mavlink::mavparse::{Received, Via};
        use mavlink::dialects::ardupilotmega::{
            HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavAutopilot,
        };
        let rx = |message| Received {
            header: mavlink::MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            message,
            version: mavlink::MavlinkVersion::V2,
            via: Via::FlightController,
            from: None,
        };
        let mut tel = Telemetry::new(LocalFrame::new(Vec3::zeros()), 0, 0);
        let now = Duration::from_secs(1);
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            ..Default::default()
        });
        let north = Geo {
            lat_e7: ORIGIN.lat_e7 + 450,
            ..ORIGIN
        };
        for m in [hb, version(4, 0), origin(), home_at(north)] {
            tel.on_mavlink(&rx(m), now);
        }
        let p = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1000,
            x: 1.0,
            ..Default::default()
        });
        tel.on_mavlink(&rx(p), now);
        // NED north is ENU y.
        let enu = tel.position.expect("a position").enu;
        assert!((enu.y - 6.0).abs() < 0.01 && enu.x.abs() < 1e-3, "{enu:?}");
    }

    #[test]
    fn home_is_asked_for_until_heard_and_again_after_each_arming() {
        let mut r = Reference::default();
        let t = Duration::from_secs;
        let ids = |out: Vec<MavMessage>| -> Vec<u32> {
            out.iter()
                .filter_map(|m| match m {
                    MavMessage::COMMAND_LONG(c) => Some(c.param1 as u32),
                    _ => None,
                })
                .collect()
        };
        assert_eq!(ids(r.requests(t(0), (1, 1))), [242, 49, 148]);
        assert!(r.requests(t(1), (1, 1)).is_empty());
        r.observe(&home_at(ORIGIN), Autopilot::Ardupilot);
        r.observe(&origin(), Autopilot::Ardupilot);
        r.observe(&version(4, 0), Autopilot::Ardupilot);
        assert!(r.requests(t(10), (1, 1)).is_empty());
        r.on_armed(true);
        assert_eq!(ids(r.requests(t(11), (1, 1))), [242]);
        r.on_armed(true);
        assert!(r.requests(t(12), (1, 1)).is_empty(), "asked every 2 s");
        assert_eq!(ids(r.requests(t(13), (1, 1))), [242]);
    }
}
