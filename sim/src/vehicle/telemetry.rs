//! The vehicle's periodic MAVLink streams, scheduled on simulated time.

use super::autopilot::Autopilot;
use super::info;
use super::link::{self, AUTOPILOT_COMPONENT, GIMBAL_COMPONENT, Link};

/// One periodic stream: its period and next due time (simulated seconds).
#[derive(Debug, Clone, Copy)]
struct Schedule {
    period: f64,
    due: f64,
}

impl Schedule {
    const fn every(period: f64) -> Self {
        Self { period, due: 0.0 }
    }

    /// Whether the stream is due at `t`; if so, moves the due time on by one period but
    /// to no earlier than `t`, so a stream that fell behind sends no burst to catch up.
    fn take(&mut self, t: f64) -> bool {
        if t < self.due {
            return false;
        }
        self.due = (self.due + self.period).max(t);
        true
    }
}

/// The streams, each by name.
#[derive(Debug, Clone)]
pub struct Telemetry {
    /// HEARTBEAT and EXTENDED_SYS_STATE, 1 Hz.
    heartbeat: Schedule,
    /// LOCAL_POSITION_NED and ATTITUDE, 20 Hz; withheld in a dropout.
    position: Schedule,
    /// GIMBAL_DEVICE_ATTITUDE_STATUS, 10 Hz; withheld in a dropout.
    gimbal: Schedule,
    /// SYS_STATUS, 1 Hz.
    status: Schedule,
    /// HOME_POSITION, 0.5 Hz (ArduPilot sends it with stream rates 0 too).
    home: Schedule,
}

impl Default for Telemetry {
    fn default() -> Self {
        Self {
            heartbeat: Schedule::every(1.0),
            position: Schedule::every(0.05),
            gimbal: Schedule::every(0.1),
            status: Schedule::every(1.0),
            home: Schedule::every(2.0),
        }
    }
}

impl Telemetry {
    /// Sends every stream due at simulated time `t`, stamped with the flight controller's
    /// clock `boot_t` (`t` since it last booted); the pose streams stay silent (though
    /// still scheduled) while `in_dropout`.
    pub fn send_due(
        &mut self,
        mav: &mut Link,
        ap: &Autopilot,
        (t, boot_t): (f64, f64),
        in_dropout: bool,
    ) {
        if self.heartbeat.take(t) {
            mav.send(AUTOPILOT_COMPONENT, &link::heartbeat(ap));
            mav.send(AUTOPILOT_COMPONENT, &link::extended_state(ap));
            if ap.has_gimbal() {
                mav.send(GIMBAL_COMPONENT, &info::gimbal_heartbeat());
            }
        }
        if self.position.take(t) && !in_dropout {
            let on = ap.streams();
            if on.position {
                mav.send(AUTOPILOT_COMPONENT, &link::local_position(ap, boot_t));
            }
            if on.attitude {
                mav.send(AUTOPILOT_COMPONENT, &link::attitude(ap, boot_t));
            }
        }
        if self.gimbal.take(t) && !in_dropout && ap.has_gimbal() {
            mav.send(GIMBAL_COMPONENT, &link::gimbal_status(ap, boot_t));
        }
        if self.status.take(t) {
            mav.send(AUTOPILOT_COMPONENT, &link::sys_status());
        }
        if self.home.take(t) {
            mav.send(AUTOPILOT_COMPONENT, &info::home_position(ap));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schedule_keeps_its_rate_and_catches_up_without_bursts() {
        let mut s = Schedule::every(0.05);
        assert!(s.take(0.0));
        assert!(!s.take(0.04));
        assert!(s.take(0.05));
        // Far behind: no burst, due again from now.
        assert!(s.take(1.0));
        assert!(s.take(1.01));
        assert!(!s.take(1.04));
        assert!(s.take(1.06));
    }
}
