//! Frames: posed at their timestamp, faults and stale frames counted, a corrupt awaited frame asked for again.

use super::*;

/// A frontier mission that has heard the autopilot's heartbeat, and nothing else.
fn heard_mission() -> Mission<ManualClock> {
    heard_mission_with("")
}

/// [`heard_mission`] with `extra` in its config.
fn heard_mission_with(extra: &str) -> Mission<ManualClock> {
    let frontier = Box::new(crate::planners::frontier(1));
    let planning = PlannerWithFallback::new(PlannerName::Frontier, frontier, 0);
    let mut m = Mission::new(config(extra), ManualClock::new(), planning);
    let hb = Vehicle::new(Autopilot::Ardupilot).telemetry().remove(0);
    m.handle(Input::Mavlink(&hb));
    m
}

/// The mission hears a position 5 m up and `attitude`, both at its `time_boot_ms`.
fn hear_pose(m: &mut Mission<ManualClock>, attitude: ATTITUDE_DATA) {
    let p = rx(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: attitude.time_boot_ms,
        z: -5.0,
        ..Default::default()
    }));
    let a = rx(MavMessage::ATTITUDE(attitude));
    for r in [p, a] {
        m.handle(Input::Mavlink(&r));
    }
}

#[test]
fn frame_pose_is_interpolated_at_its_timestamp() {
    let mut m = heard_mission();
    for (ms, north, yaw) in [(1000u32, 0.0f32, 0.0f32), (1100, 1.0, 0.2)] {
        let p = rx(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            x: north,
            z: -5.0,
            ..Default::default()
        }));
        let a = rx(MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: ms,
            yaw,
            ..Default::default()
        }));
        let g = rx(MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(
            GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
                time_boot_ms: ms,
                q: enu_ned::pitch_quaternion(-0.4),
                ..Default::default()
            },
        ));
        for r in [p, a, g] {
            m.handle(Input::Mavlink(&r));
        }
    }
    let pose = m.telemetry.pose_at(1_050_000, &m.cfg.camera).unwrap().view;
    // Half-way north (ENU y), yaw half-way (NED 0.1 -> ENU pi/2 - 0.1), pitch 0.4 down.
    assert!(
        (pose.position - Vec3::new(0.0, 0.5, 5.0)).norm() < 1e-5,
        "{:?}",
        pose.position
    );
    assert!((pose.yaw - (core::f32::consts::FRAC_PI_2 - 0.1)).abs() < 1e-5);
    assert!((pose.pitch - 0.4).abs() < 1e-5);
    assert!(
        m.telemetry.pose_at(2_000_000, &m.cfg.camera).is_none(),
        "outside the history"
    );
}

/// Without gimbal reports the pitch is a fixed mount's, or there is no pose at all: a
/// commanded pitch is never taken for a measured one.
#[test]
fn without_gimbal_reports_a_frame_is_posed_at_the_fixed_mount_or_not_at_all() {
    let mut m = heard_mission();
    for ms in [1000u32, 1100] {
        let attitude = ATTITUDE_DATA {
            time_boot_ms: ms,
            ..Default::default()
        };
        hear_pose(&mut m, attitude);
    }
    let mut camera = m.cfg.camera.clone();
    camera.fixed_pitch = Some(0.35);
    let fixed = m.telemetry.pose_at(1_050_000, &camera).unwrap();
    assert!((fixed.view.pitch - 0.35).abs() < 1e-6);
    camera.fixed_pitch = None;
    assert!(m.telemetry.pose_at(1_050_000, &camera).is_none());
}

/// A camera fixed to the body, 20 cm ahead of the reported point and pitched 10 degrees
/// down on it, on a body rolled 0.3 rad right and heading east: posed at the interpolated
/// attitude, lever arm and roll included, as `Mount::pose` composes them.
#[test]
fn a_body_mounted_camera_is_posed_with_the_bodys_roll_and_its_lever_arm() {
    let mut m = heard_mission_with(
        "[camera.mount]\nattitude = \"body\"\noffset_m = [0.2, 0.0, 0.0]\npitch_deg = 10.0",
    );
    for (ms, roll) in [(1000u32, 0.2f32), (1100, 0.4)] {
        let attitude = ATTITUDE_DATA {
            time_boot_ms: ms,
            roll,
            yaw: core::f32::consts::FRAC_PI_2,
            ..Default::default()
        };
        hear_pose(&mut m, attitude);
    }
    let posed = m.telemetry.pose_at(1_050_000, &m.cfg.camera).unwrap();
    let at = posed.frame.position;
    let expected = m.cfg.camera.mount.pose(
        at - Vec3::new(0.2, 0.0, 0.0),
        &crate::mount::BodyAttitude {
            roll: 0.3,
            pitch: 0.0,
            yaw_enu: 0.0,
        },
        0.0,
    );
    // 20 cm east of the reported point (heading east), at its height (no pitch).
    assert!((at - Vec3::new(0.2, 0.0, 5.0)).norm() < 1e-5, "{at:?}");
    let expected = expected.unwrap();
    let r = posed.frame.rotation;
    assert!((r - expected.frame.rotation).norm() < 1e-5);
    // Rolled: image right is no longer level (it is for any 5-DoF pose).
    assert!(r.column(0).z.abs() > 0.25, "{r}");
    // Its view looks about east and down: the roll is the frame's alone.
    let v = posed.view;
    assert!(
        (v.yaw - expected.view.yaw).abs() < 1e-4 && v.yaw.abs() < 0.1,
        "{v:?}"
    );
    assert!(
        (v.pitch - expected.view.pitch).abs() < 1e-4 && v.pitch > 0.1,
        "{v:?}"
    );
}

#[test]
fn camera_faults_and_stale_frames_are_counted_not_fatal() {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 3");
    let e = CameraError::Corrupt(hestia_wire::WireError::HeaderCrc { skip: 1 });
    for _ in 0..5 {
        rig.feed(Input::CameraFault(&e));
    }
    let f = rig.vehicle.render(&rig.cfg, 9999);
    rig.feed(Input::DepthFrame(f));
    rig.run(120.0);
    let r = rig.subject.report();
    assert!(r.ok, "{}", r.reason);
    assert_eq!(r.malformed_camera, 5);
    assert_eq!(r.stale_frames, 1);
}

#[test]
fn corrupt_awaited_frame_is_requested_again_at_once() {
    let mut rig = Rig::frontier(config("[mission]\nviews = 3"), Autopilot::Ardupilot);
    rig.camera = false;
    rig.run_until(60.0, |r| r.subject.awaited_frame().is_some());
    let seq = rig.subject.awaited_frame().unwrap();
    let e = CameraError::Corrupt(hestia_wire::WireError::PayloadCrc { seq, skip: 100 });
    let outs = rig.subject.handle(Input::CameraFault(&e));
    assert!(
        outs.iter()
            .any(|o| matches!(o, Output::Capture { seq: s, .. } if *s != seq)),
        "no immediate new request: {outs:?}"
    );
    // A corrupt frame for another request changes nothing.
    let now_waiting = rig.subject.awaited_frame().unwrap();
    let other = CameraError::Corrupt(hestia_wire::WireError::PayloadCrc {
        seq: now_waiting + 50,
        skip: 100,
    });
    assert!(
        !rig.subject
            .handle(Input::CameraFault(&other))
            .iter()
            .any(|o| matches!(o, Output::Capture { .. }))
    );
    assert_eq!(rig.subject.report().malformed_camera, 2);
}

/// Airborne at a view of a 4-view mission, the camera silent: the rig, the frame the
/// mission awaits and the views taken so far.
fn awaiting_a_frame() -> (Rig, u32, usize) {
    let mut rig = airborne_at_a_view(Autopilot::Ardupilot, "[mission]\nviews = 4");
    rig.camera = false;
    rig.run_until(60.0, |r| r.subject.awaited_frame().is_some());
    let seq = rig.subject.awaited_frame().unwrap();
    let before = rig.subject.report().views_taken;
    (rig, seq, before)
}

#[test]
fn a_frame_newer_than_the_telemetry_waits_for_it_then_is_fused() {
    let (mut rig, seq, before) = awaiting_a_frame();
    // Telemetry delayed by the link: the frame is stamped 300 ms past the newest sample.
    let mut f = rig.vehicle.render(&rig.cfg, seq);
    f.timestamp_us += 300_000;
    rig.feed(Input::DepthFrame(f));
    assert_eq!(rig.subject.report().views_taken, before, "not posed yet");
    for _ in 0..25 {
        rig.step();
    }
    let r = rig.subject.report();
    assert_eq!(r.views_taken, before + 1, "{r:?}");
    assert_eq!(r.unposed_frames, 0);
}

#[test]
fn a_frame_is_fused_on_the_loops_ticks_not_on_every_input() {
    let (mut rig, seq, before) = awaiting_a_frame();
    let f = rig.vehicle.render(&rig.cfg, seq);
    rig.feed(Input::DepthFrame(f));
    // The manual clock stands still, so one slice would fuse the whole frame: any input
    // that fused would count the view.
    for r in rig.vehicle.telemetry() {
        rig.feed(Input::Mavlink(&r));
    }
    assert_eq!(
        rig.subject.report().views_taken,
        before,
        "fused on a frame or a MAVLink message"
    );
    rig.feed(Input::Tick);
    assert_eq!(
        rig.subject.report().views_taken,
        before + 1,
        "the tick fuses"
    );
}

/// A camera bridge's frame (stamped in the companion's monotonic clock, which a
/// `ManualClock` is to itself) is moved into the flight controller's clock by the
/// TIMESYNC answers the telemetry took in: here 37 s ahead, 1 ms each way.
#[test]
fn a_frame_in_the_companions_clock_is_moved_into_the_flight_controllers_by_timesync() {
    use crate::camera_source::StampClock;
    use mavlink::dialects::ardupilotmega::TIMESYNC_DATA;
    let mut m = heard_mission();
    let ms = Duration::from_millis;
    assert_eq!(
        m.telemetry
            .frame_time_us(12_000_000, StampClock::Monotonic, Duration::ZERO),
        None,
        "no estimate before TIMESYNC answers"
    );
    for i in 0..8 {
        let now = ms(10_000 + 250 * i);
        let ts1 = m.telemetry.timesync.request(now).unwrap();
        let tc1 = (now + ms(1)).as_nanos() as i64 + 37_000_000_000;
        let answer = rx(MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1,
            ts1,
            target_system: 1,
            target_component: 191,
        }));
        m.telemetry.on_mavlink(&answer, now + ms(2));
    }
    let fc = m
        .telemetry
        .frame_time_us(12_000_000, StampClock::Monotonic, Duration::ZERO)
        .unwrap();
    assert!((fc as i64 - 49_000_000).abs() <= 1, "{fc}");
    // The system clock's origin is taken off first: a stamp 5 s past it is our 5 s.
    let fc = m
        .telemetry
        .frame_time_us(105_000_000, StampClock::Monotonic, Duration::from_secs(100))
        .unwrap();
    assert!((fc as i64 - 42_000_000).abs() <= 1, "{fc}");
    assert_eq!(
        m.telemetry
            .frame_time_us(5, StampClock::Vehicle, Duration::ZERO),
        Some(5)
    );
}
