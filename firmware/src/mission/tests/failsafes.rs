//! Failsafes: heartbeat loss, a stale position, the autopilot leaving our mode.

use super::*;

#[test]
fn heartbeat_loss_stops_commanding_within_3_s() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 10");
    rig.vehicle.heartbeat = false;
    rig.vehicle.position = false;
    let lost_at = rig.t;
    let n = rig.sent.len();
    rig.run(5.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("heartbeat lost"), "{reason}");
    let last_command = rig.sent[n..]
        .iter()
        .filter(|(_, m)| !matches!(m, MavMessage::HEARTBEAT(_)))
        .map(|(t, _)| *t)
        .fold(lost_at, f64::max);
    assert!(
        last_command - lost_at <= 3.0 + 2.0 * STEP,
        "commanded {:.2} s after the loss",
        last_command - lost_at
    );
    // Nothing at all comes out once stopped.
    for _ in 0..100 {
        rig.clock.advance_secs(0.1);
        assert!(rig.subject.handle(Input::Tick).is_empty());
    }
}

#[test]
fn stale_position_holds_then_resumes() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 3");
    rig.camera = false;
    rig.vehicle.position = false;
    let last = rig.vehicle.ned;
    rig.run(1.5);
    assert!(rig.subject.holding());
    let since = rig.vehicle.setpoints.len();
    let views = rig.subject.report().views_taken;
    rig.run(3.0);
    let held = &rig.vehicle.setpoints[since..];
    assert!(
        held.len() >= 25,
        "hold setpoints keep streaming: {}",
        held.len()
    );
    for (_, s, _) in held {
        assert!(
            (Vec3::new(s.x, s.y, s.z) - last).norm() < 1e-4,
            "hold at the last known position"
        );
    }
    assert_eq!(rig.subject.report().views_taken, views);
    rig.vehicle.position = true;
    rig.camera = true;
    rig.run(120.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(ok, "{reason}");
}

#[test]
fn leaving_guided_stops_commanding() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 10");
    rig.vehicle.mode = 6; // RTL, e.g. a geofence breach
    rig.run(2.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("left GUIDED"), "{reason}");
}

#[test]
fn a_disarm_in_flight_stops_commanding() {
    // A crash, a kill switch or the autopilot's own failsafe: the motors are off.
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 10");
    let sent = rig.vehicle.setpoints.len();
    rig.vehicle.armed = false;
    rig.run(2.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("disarmed in flight"), "{reason}");
    let after = rig.vehicle.setpoints.len();
    rig.run(2.0);
    assert_eq!(rig.vehicle.setpoints.len(), after, "nothing streams after");
    assert!(after >= sent);
}

#[test]
fn a_flight_controller_reboot_ends_the_mission_and_nothing_is_sent_after() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 10");
    // Its clock restarts: every sample from now on is stamped from 2 s.
    rig.vehicle.time_us = 2_000_000;
    rig.run(1.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("rebooted"), "{reason}");
    for _ in 0..50 {
        rig.clock.advance_secs(0.1);
        assert!(rig.subject.handle(Input::Tick).is_empty());
    }
}

#[test]
fn one_delayed_position_is_dropped_not_taken_for_a_reboot() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 3");
    let ms = (rig.vehicle.time_us / 1000) as u32;
    let late = rx(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: ms - 3_000,
        x: 40.0,
        y: 40.0,
        z: -30.0,
        ..Default::default()
    }));
    rig.feed(Input::Mavlink(&late));
    assert_eq!(rig.subject.telemetry().stale_positions, 1);
    assert_eq!(rig.subject.telemetry().reboots(), 0);
    let p = rig.subject.telemetry().position.unwrap().enu;
    assert!(
        p.norm() < 30.0,
        "the stale sample was not taken as the position: {p:?}"
    );
    rig.run(120.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(ok, "{reason}");
}
