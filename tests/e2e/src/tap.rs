//! A passive tap on what the companion sends: the longest silences between its setpoints
//! and between its heartbeats, timed in real time as the datagrams reach the proxy (the
//! vehicle's own loop would add its render time to them). The companion's deadlines are
//! real time: PX4 drops OFFBOARD after 1 s without setpoints.

use std::time::Duration;

use mavlink::dialects::ardupilotmega::{MavMessage, MavType};

/// The longest gaps of the companion's streams (real seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GapReport {
    /// Longest time between two consecutive setpoints.
    pub max_setpoint_gap_s: f64,
    /// When that gap ended, after the first setpoint (s): where in the mission to look.
    pub max_setpoint_gap_at_s: f64,
    /// Setpoints seen.
    pub setpoints: u64,
    /// Longest time between two consecutive heartbeats of the companion.
    pub max_heartbeat_gap_s: f64,
    /// Companion heartbeats seen.
    pub heartbeats: u64,
}

/// Times the companion's streams on a clock the caller reads.
#[derive(Debug, Clone, Default)]
pub struct StreamGaps {
    last_setpoint: Option<Duration>,
    first_setpoint: Option<Duration>,
    last_heartbeat: Option<Duration>,
    report: GapReport,
}

fn longest(max: &mut f64, last: &mut Option<Duration>, now: Duration) {
    if let Some(l) = *last {
        *max = max.max(now.saturating_sub(l).as_secs_f64());
    }
    *last = Some(now);
}

impl StreamGaps {
    /// A datagram the companion sent, seen at `now`.
    pub fn observe(&mut self, now: Duration, datagram: &[u8]) {
        let mut r = mavlink::MavlinkReader::new(datagram);
        while let Ok((_, m)) = r.read_any_message::<MavMessage>() {
            match m {
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(_) => self.setpoint(now),
                MavMessage::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER => {
                    self.heartbeat(now)
                }
                _ => {}
            }
        }
    }

    /// A setpoint at `now`.
    pub fn setpoint(&mut self, now: Duration) {
        let r = &mut self.report;
        let before = r.max_setpoint_gap_s;
        longest(&mut r.max_setpoint_gap_s, &mut self.last_setpoint, now);
        let first = *self.first_setpoint.get_or_insert(now);
        if r.max_setpoint_gap_s > before {
            r.max_setpoint_gap_at_s = now.saturating_sub(first).as_secs_f64();
        }
        r.setpoints += 1;
    }

    /// A companion heartbeat at `now`.
    pub fn heartbeat(&mut self, now: Duration) {
        let r = &mut self.report;
        longest(&mut r.max_heartbeat_gap_s, &mut self.last_heartbeat, now);
        r.heartbeats += 1;
    }

    /// What was measured.
    pub fn report(&self) -> GapReport {
        self.report
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega as apm;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    fn frame(m: &MavMessage) -> Vec<u8> {
        let mut b = Vec::new();
        let h = MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 0,
        };
        mavlink::write_v2_msg(&mut b, h, m).unwrap();
        b
    }

    #[test]
    fn the_longest_silences_are_measured_from_real_frames() {
        let sp = frame(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            Default::default(),
        ));
        let hb = frame(&MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            ..Default::default()
        }));
        let fc_hb = frame(&MavMessage::HEARTBEAT(Default::default()));
        let mut g = StreamGaps::default();
        let mut both = sp.clone();
        both.extend_from_slice(&hb);
        g.observe(ms(0), &both);
        g.observe(ms(50), &sp);
        g.observe(ms(180), &sp);
        g.observe(ms(1000), &fc_hb); // not the companion's
        g.observe(ms(1500), &hb);
        g.observe(ms(1530), &sp);
        g.observe(ms(1531), b"junk");
        let r = g.report();
        assert!((r.max_setpoint_gap_s - 1.35).abs() < 1e-9, "{r:?}");
        assert!((r.max_setpoint_gap_at_s - 1.53).abs() < 1e-9, "{r:?}");
        assert!((r.max_heartbeat_gap_s - 1.5).abs() < 1e-9, "{r:?}");
        assert_eq!((r.setpoints, r.heartbeats), (4, 2));
    }
}
