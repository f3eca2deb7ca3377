//! A whole mission on each autopilot, commands that go unanswered, and a shutdown.

use super::*;

#[test]
#[allow(deprecated)] // DO_MOUNT_CONTROL
fn ardupilot_mission_completes_and_lands() {
    let cfg = config("[mission]\nviews = 4\n[scene]\norigin_ned = [1.0, -2.0, 0.0]");
    let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
    rig.run(120.0);
    let (ok, reason) = rig.subject.outcome().cloned().expect("mission ended");
    assert!(ok, "{reason}");
    assert!(
        reason.contains("view budget") && reason.contains("landed"),
        "{reason}"
    );
    let r = rig.subject.report();
    assert_eq!(r.views_taken, 4);
    assert_eq!(r.autopilot, Some(Autopilot::Ardupilot));
    assert!(r.landed && r.coverage_estimate > 0.05, "{r:?}");
    let cmds = rig.commands();
    let pos = |c: MavCmd| {
        cmds.iter()
            .position(|&x| x == c)
            .unwrap_or_else(|| panic!("{c:?} not sent: {cmds:?}"))
    };
    assert!(pos(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL) < pos(MavCmd::MAV_CMD_DO_SET_MODE));
    assert!(pos(MavCmd::MAV_CMD_DO_SET_MODE) < pos(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM));
    assert!(pos(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM) < pos(MavCmd::MAV_CMD_NAV_TAKEOFF));
    // The default finish: the route back, then a landing over the takeoff point.
    assert!(pos(MavCmd::MAV_CMD_NAV_TAKEOFF) < pos(MavCmd::MAV_CMD_NAV_LAND));
    assert!(!cmds.contains(&MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH));
    let mode = &rig.vehicle.commands[pos(MavCmd::MAV_CMD_DO_SET_MODE)].1;
    assert_eq!((mode.param1, mode.param2), (1.0, 4.0));
    let takeoff = &rig.vehicle.commands[pos(MavCmd::MAV_CMD_NAV_TAKEOFF)].1;
    assert_eq!(takeoff.param7, 4.0);
    // ArduPilot: no setpoints before the takeoff command.
    let t_takeoff = rig.vehicle.commands[pos(MavCmd::MAV_CMD_NAV_TAKEOFF)].0;
    assert!(
        rig.vehicle
            .setpoints
            .iter()
            .all(|(t, _, _)| *t >= t_takeoff)
    );
    assert_setpoints_safe(&rig);
    // At least 10 Hz while streaming.
    let ts: Vec<f64> = rig.vehicle.setpoints.iter().map(|(t, _, _)| *t).collect();
    assert!(
        ts.windows(2).all(|w| w[1] - w[0] <= 0.1 + 1e-9),
        "setpoint gap over 100 ms"
    );
    // Heartbeats at 1 Hz from the mission itself.
    let hbs: Vec<f64> = rig
        .sent
        .iter()
        .filter(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
        .map(|(t, _)| *t)
        .collect();
    assert!(hbs.windows(2).all(|w| (w[1] - w[0] - 1.0).abs() < 0.05));
    // No gimbal manager answers the rig's autopilot: the camera was pointed with
    // DO_MOUNT_CONTROL, after the manager's information was asked for.
    assert!(pos(MavCmd::MAV_CMD_REQUEST_MESSAGE) < pos(MavCmd::MAV_CMD_DO_MOUNT_CONTROL));
    assert!(!cmds.contains(&MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW));
}

/// The autopilot's RTL flies a straight line home, whatever is in the way: the mission
/// flies its own route back over the takeoff point first, and hands RTL over there.
#[test]
fn a_return_flies_the_route_back_over_the_takeoff_point_before_landing_or_rtl() {
    use MavCmd::{MAV_CMD_NAV_LAND as LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH as RTL};
    for (finish, end, back) in [
        ("home", LAND, true),
        ("rtl", RTL, true),
        ("land", LAND, false),
    ] {
        let cfg = config(&format!(
            "[mission]\nviews = 4\nfinish = \"{finish}\"\n[scene]\norigin_ned = [1.0, -2.0, 0.0]"
        ));
        let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
        let launch = LocalFrame::new(rig.cfg.scene.origin_ned).ned_to_enu(&rig.vehicle.ned);
        rig.run(120.0);
        let (ok, reason) = rig.subject.outcome().cloned().expect("mission ended");
        assert!(ok, "{finish}: {reason}");
        let (t_end, _) = rig
            .vehicle
            .commands
            .iter()
            .find(|(_, c)| c.command == end)
            .cloned()
            .expect("the finish was commanded");
        let (_, last, _) = rig
            .vehicle
            .setpoints
            .iter()
            .rev()
            .find(|(t, _, _)| *t <= t_end)
            .cloned()
            .expect("setpoints before the finish");
        let over_takeoff = rig.cfg.safety.takeoff_point(launch);
        let off = (setpoint_enu(&rig.cfg, &last) - over_takeoff).norm();
        assert_eq!(
            off <= rig.cfg.settle.position_m,
            back,
            "{finish}: the last setpoint before {end:?} is {off:.2} m from over the takeoff point"
        );
        assert_setpoints_safe(&rig);
    }
}

#[test]
fn px4_streams_setpoints_before_offboard() {
    let cfg = config("[mission]\nviews = 3\nfinish = \"land\"");
    let mut rig = Rig::frontier(cfg, Autopilot::Px4);
    rig.run(120.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(ok, "{reason}");
    let (t_mode, mode) = rig
        .vehicle
        .commands
        .iter()
        .find(|(_, c)| c.command == MavCmd::MAV_CMD_DO_SET_MODE)
        .cloned()
        .unwrap();
    assert_eq!((mode.param1, mode.param2), (1.0, 6.0));
    let before = rig
        .vehicle
        .setpoints
        .iter()
        .filter(|(t, _, _)| *t < t_mode)
        .count();
    assert!(before >= 10, "only {before} setpoints before OFFBOARD");
    assert!(rig.commands().contains(&MavCmd::MAV_CMD_NAV_LAND));
    assert!(!rig.commands().contains(&MavCmd::MAV_CMD_NAV_TAKEOFF));
    assert_setpoints_safe(&rig);
}

#[test]
fn unacknowledged_command_is_retried_then_fails_with_reason() {
    let mut cfg = config("");
    cfg.mavlink.request_streams = false;
    let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
    rig.vehicle.ack = false;
    rig.run(30.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(
        !ok && reason.contains("no COMMAND_ACK after 4 tries"),
        "{reason}"
    );
    let modes = rig
        .vehicle
        .commands
        .iter()
        .filter(|(_, c)| c.command == MavCmd::MAV_CMD_DO_SET_MODE)
        .count();
    assert_eq!(modes, 4, "sent once, resent three times");
    let confirmations: Vec<u8> = rig
        .vehicle
        .commands
        .iter()
        .map(|(_, c)| c.confirmation)
        .collect();
    assert_eq!(confirmations, vec![0, 1, 2, 3]);
}

#[test]
fn shutdown_finishes_the_command_then_holds() {
    let mut cfg = config("[mission]\nviews = 5");
    cfg.mavlink.request_streams = false;
    let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
    // Acks are held back and released one by one until the takeoff is in flight.
    rig.vehicle.hold_acks = true;
    for _ in 0..50 {
        rig.run(0.1);
        if rig.commands().contains(&MavCmd::MAV_CMD_NAV_TAKEOFF) {
            break;
        }
        for ack in std::mem::take(&mut rig.vehicle.held_acks) {
            let r = rx(MavMessage::COMMAND_ACK(ack));
            rig.feed(Input::Mavlink(&r));
        }
    }
    assert!(rig.commands().contains(&MavCmd::MAV_CMD_NAV_TAKEOFF));
    let n = rig.vehicle.setpoints.len();
    rig.feed(Input::Shutdown);
    rig.run(0.5);
    assert!(
        rig.subject.outcome().is_none(),
        "must not leave mid-command"
    );
    rig.vehicle.hold_acks = false;
    for ack in std::mem::take(&mut rig.vehicle.held_acks) {
        let r = rx(MavMessage::COMMAND_ACK(ack));
        rig.feed(Input::Mavlink(&r));
    }
    rig.run(1.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("holding"), "{reason}");
    assert_eq!(
        rig.vehicle.setpoints.len(),
        n + 1,
        "one hold setpoint after the ack"
    );

    // Mid-mission: the last thing sent is a hold setpoint where the vehicle is.
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 10");
    let n = rig.vehicle.setpoints.len();
    rig.feed(Input::Shutdown);
    rig.run(1.0);
    let (ok, reason) = rig.subject.outcome().cloned().unwrap();
    assert!(!ok && reason.contains("vehicle left holding"), "{reason}");
    let (_, last, at) = rig.vehicle.setpoints.last().unwrap();
    assert!(rig.vehicle.setpoints.len() > n);
    assert!((Vec3::new(last.x, last.y, last.z) - *at).norm() < 1e-4);
}

#[test]
fn a_takeoff_whose_ack_was_lost_is_not_taken_for_a_refusal() {
    let cfg = config("[mission]\nviews = 2");
    let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
    rig.vehicle.lose_takeoff_ack = true;
    rig.run(120.0);
    let (ok, reason) = rig.subject.outcome().cloned().expect("mission ended");
    assert!(ok, "{reason}");
    let takeoffs = rig
        .commands()
        .iter()
        .filter(|&&c| c == MavCmd::MAV_CMD_NAV_TAKEOFF)
        .count();
    assert_eq!(
        takeoffs, 2,
        "resent once, refused as already flying, and flown on"
    );
    assert_eq!(rig.subject.report().views_taken, 2);
}

#[test]
fn a_mode_change_whose_acks_were_all_lost_flies_on_the_heartbeats_word() {
    let cfg = config("[mission]\nviews = 2");
    let mut rig = Rig::frontier(cfg, Autopilot::Ardupilot);
    rig.vehicle.lose_mode_acks = true;
    rig.run(120.0);
    let (ok, reason) = rig.subject.outcome().cloned().expect("mission ended");
    assert!(ok, "{reason}");
    let modes = rig
        .commands()
        .iter()
        .filter(|&&c| c == MavCmd::MAV_CMD_DO_SET_MODE)
        .count();
    assert_eq!(
        modes, 4,
        "sent once, resent three times, then the heartbeat's mode taken"
    );
    assert_eq!(rig.subject.report().views_taken, 2);
}

#[test]
fn the_report_carries_the_longest_interval_between_setpoints_sent() {
    let cfg = config("[mission]\nviews = 3\nfinish = \"land\"");
    let mut rig = Rig::frontier(cfg, Autopilot::Px4);
    rig.run_until(60.0, |r| r.vehicle.setpoints.len() > 15);
    // The loop held 0.3 s (no input, no tick): the stream pauses with it.
    rig.clock.advance_secs(0.3);
    rig.t += 0.3;
    rig.run(120.0);
    assert!(rig.subject.over());
    let times: Vec<f64> = rig.vehicle.setpoints.iter().map(|(t, _, _)| *t).collect();
    let longest = times.windows(2).map(|w| w[1] - w[0]).fold(0.0f64, f64::max);
    let reported = rig.subject.report().longest_setpoint_interval_ms;
    assert!(longest >= 0.3, "{longest}");
    assert!(
        (reported - longest * 1e3).abs() < 1.0,
        "reported {reported} ms, the vehicle saw {longest} s"
    );
}
