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
