//! Asking the autopilot for the telemetry the companion needs, from the moment it is
//! heard, idle or flying, and again while it does not come.
//!
//! An autopilot does not always stream unasked: ArduPilot's companion ports (SERIAL2 and
//! up) have stream rates of 0 by default, so only HEARTBEAT arrives until someone asks,
//! and a companion that waits for a position before it asks waits for ever. Each wanted
//! message is asked for with `MAV_CMD_SET_MESSAGE_INTERVAL`, and from ArduPilot also with
//! `REQUEST_DATA_STREAM` (the stream groups older builds honour where an interval is
//! refused), fire and forget: a refusal is not a failed mission command. A message still
//! silent after [`NOTE_AFTER`] requests is noted once in the log (ArduPilot 4.0 cannot
//! stream GIMBAL_DEVICE_ATTITUDE_STATUS) and asked for less often from then on.

// REQUEST_DATA_STREAM is deprecated in the MAVLink spec, and still what ArduPilot 4.0's
// companion ports honour.
#![allow(deprecated)]

use std::time::Duration;

use hestia_mavlink::ground::command_long;
use mavlink::dialects::ardupilotmega::{MavDataStream, MavMessage, REQUEST_DATA_STREAM_DATA};

use crate::messages;
use crate::report::Autopilot;
use crate::retry::{Backoff, Retry};

/// A wanted message counts as silent when it has not come for this long.
const SILENT_AFTER: Duration = Duration::from_secs(1);
/// Requests after which a message still silent is noted in the log.
pub const NOTE_AFTER: u32 = 5;
/// A silent message is asked for every second; once noted, every 10 s (an autopilot's
/// parameters may change, a gimbal may be powered later).
const ASK: Backoff = Backoff {
    fast: Duration::from_secs(1),
    fast_tries: NOTE_AFTER + 1,
    slow: Duration::from_secs(10),
};

/// One message the companion needs streamed.
#[derive(Debug, Clone, Copy)]
struct Wanted {
    id: u32,
    name: &'static str,
    interval_us: f32,
    /// ArduPilot's stream group that carries it, if any.
    group: Option<MavDataStream>,
    retry: Retry,
}

impl Wanted {
    const fn new(id: u32, name: &'static str, hz: f32, group: Option<MavDataStream>) -> Self {
        Self {
            id,
            name,
            interval_us: 1e6 / hz,
            group,
            retry: Retry::new(),
        }
    }

    /// Still silent after [`NOTE_AFTER`] requests: asked for seldom, noted in the log.
    fn noted(&self) -> bool {
        self.retry.asked() > NOTE_AFTER
    }
}

/// When each wanted message last came.
#[derive(Debug, Clone, Copy, Default)]
pub struct LastHeard {
    pub position: Option<Duration>,
    pub attitude: Option<Duration>,
    pub gimbal: Option<Duration>,
}

/// The stream requests, per wanted message.
#[derive(Debug, Clone)]
pub struct Streams {
    wanted: [Wanted; 3],
}

impl Default for Streams {
    fn default() -> Self {
        Self {
            wanted: [
                // LOCAL_POSITION_NED and ATTITUDE at 20 Hz, the gimbal's attitude at 10 Hz.
                Wanted::new(
                    32,
                    "LOCAL_POSITION_NED",
                    20.0,
                    Some(MavDataStream::MAV_DATA_STREAM_POSITION),
                ),
                Wanted::new(
                    30,
                    "ATTITUDE",
                    20.0,
                    Some(MavDataStream::MAV_DATA_STREAM_EXTRA1),
                ),
                Wanted::new(285, "GIMBAL_DEVICE_ATTITUDE_STATUS", 10.0, None),
            ],
        }
    }
}

impl Streams {
    /// The requests due at `now` to the autopilot `fc` ((system, component), of flavour
    /// `autopilot`), given when each wanted message `last` came.
    pub fn due(
        &mut self,
        now: Duration,
        fc: (u8, u8),
        autopilot: Autopilot,
        last: LastHeard,
    ) -> Vec<MavMessage> {
        let mut out = Vec::new();
        for w in &mut self.wanted {
            let heard = match w.id {
                32 => last.position,
                30 => last.attitude,
                _ => last.gimbal,
            };
            if heard.is_some_and(|t| now.saturating_sub(t) < SILENT_AFTER) {
                // Flowing: a later silence starts the count afresh.
                w.retry.answered();
                continue;
            }
            if !w.retry.due(now, &ASK) {
                continue;
            }
            if w.retry.asked() == NOTE_AFTER + 1 {
                log::warn!(
                    "the autopilot does not stream {} (id {}) after {NOTE_AFTER} requests: asking every {} s from now on",
                    w.name,
                    w.id,
                    ASK.slow.as_secs()
                );
            }
            let spec = messages::message_interval(w.id, w.interval_us);
            out.push(command_long(spec.command, spec.params, fc, 0));
            if let (Autopilot::Ardupilot, Some(group)) = (autopilot, w.group) {
                out.push(MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
                    req_message_rate: (1e6 / w.interval_us) as u16,
                    target_system: fc.0,
                    target_component: fc.1,
                    req_stream_id: group,
                    start_stop: 1,
                }));
            }
        }
        out
    }

    /// Messages noted as not streamed (by MAVLink id).
    pub fn noted(&self) -> impl Iterator<Item = u32> + '_ {
        self.wanted.iter().filter(|w| w.noted()).map(|w| w.id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(out: &[MavMessage]) -> Vec<u32> {
        out.iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(c) => Some(c.param1 as u32),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn silent_streams_are_asked_for_at_once_and_again_each_second() {
        let mut s = Streams::default();
        let none = LastHeard::default();
        let t = Duration::from_secs;
        let first = s.due(t(0), (1, 1), Autopilot::Ardupilot, none);
        assert_eq!(ids(&first), [32, 30, 285]);
        // ArduPilot: the stream groups too (POSITION and EXTRA1).
        assert_eq!(first.len(), 5);
        assert!(
            s.due(
                Duration::from_millis(500),
                (1, 1),
                Autopilot::Ardupilot,
                none
            )
            .is_empty()
        );
        assert_eq!(
            ids(&s.due(t(1), (1, 1), Autopilot::Px4, none)),
            [32, 30, 285]
        );
        assert_eq!(
            s.due(t(2), (1, 1), Autopilot::Px4, none).len(),
            3,
            "PX4: intervals only"
        );
    }

    #[test]
    fn flowing_streams_are_left_alone_and_a_silent_one_is_noted_once() {
        let mut s = Streams::default();
        let mut asked_285 = 0;
        for i in 0..40u64 {
            let now = Duration::from_secs(i);
            let flowing = LastHeard {
                position: Some(now),
                attitude: Some(now),
                gimbal: None,
            };
            let out = s.due(now, (1, 1), Autopilot::Ardupilot, flowing);
            assert!(ids(&out).iter().all(|&id| id == 285), "{out:?}");
            asked_285 += out.len();
        }
        assert_eq!(s.noted().collect::<Vec<_>>(), [285]);
        // Every second until noted, then every 10 s.
        assert!(
            asked_285 > NOTE_AFTER as usize && asked_285 < 10,
            "{asked_285}"
        );
    }
}
